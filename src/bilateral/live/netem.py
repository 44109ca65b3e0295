"""An application-level network emulator for the live run: what a link does to each packet
(delay from a delay profile at the packet's send time, jitter, loss, duplication, reordering),
seeded, and a UDP relay that applies it in both directions.

The kernel's ``netem`` queueing discipline is not available on every machine and teleoperation
test beds use an application relay anyway. The link model is a pure function of the send
time and the seeded random stream (:class:`LinkEmulator`), so the same model drives the relay
and can drive an offline packet channel.

- **Delay**: ``d(t_send)`` of a channel delay profile (:mod:`bilateral.channel`) [s].
- **Jitter**: a shifted gamma ``shift + Gamma(shape, scale)`` [s] added to each packet (mean
  ``shift + shape scale``); gamma jitter is the usual fit of measured one-way delays.
- **Loss**: Bernoulli with probability ``p``, or Gilbert-Elliott (a two-state Markov chain per
  packet: good -> bad with ``p_gb``, bad -> good with ``p_bg``; a packet is lost with
  ``loss_good`` in the good state and ``loss_bad`` in the bad one). With ``loss_bad = 1`` and
  ``loss_good = 0`` a burst of losses is geometric, ``P(burst >= L) = (1 - p_bg)^(L-1)``.
- **Duplication**: a delivered packet is sent twice with probability ``duplicate``, the copy
  after its own jitter.
- **Reordering**: with probability ``reorder`` a packet is held ``reorder_delay`` [s] more, so
  packets sent after it overtake it.
- **Order**: every other packet leaves in the order it was sent, as from a FIFO queue: its
  arrival is at least the previous in-order packet's (jitter then delays the packets behind a
  late one instead of letting them overtake it). Without ``reorder`` nothing arrives out of
  order, whatever the delay profile and the jitter.
"""

from __future__ import annotations

import functools
import heapq
import math
import selectors
import socket
import struct
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bilateral.channel import DELAY_PROFILES, ConstantDelay, evaluate_delay
from bilateral.live.packets import BYE, DATA, MAGIC, PACKET_BYTES, SEND_TIME_OFFSET, START

__all__ = ["Bernoulli", "GilbertElliott", "LinkEmulator", "LinkModel", "NetworkDelay", "UdpRelay", "free_udp_ports",
           "parse_address"]


@dataclass(frozen=True)
class Bernoulli:
    """Each packet lost independently with probability ``p``."""

    p: float = 0.0

    def burst_probability(self, length: int) -> float:
        """``P(a given loss starts a burst of at least length losses) = p^(length-1)``."""
        return self.p ** max(length - 1, 0)


@dataclass(frozen=True)
class GilbertElliott:
    """Two-state Markov loss: good -> bad with ``p_gb``, bad -> good with ``p_bg`` per packet;
    loss probability ``loss_good`` / ``loss_bad`` in each state."""

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    @property
    def mean_loss(self) -> float:
        """Stationary loss rate ``(p_bg loss_good + p_gb loss_bad) / (p_gb + p_bg)``."""
        return (self.p_bg * self.loss_good + self.p_gb * self.loss_bad) / (self.p_gb + self.p_bg)

    def burst_probability(self, length: int) -> float:
        """With ``loss_good = 0`` and ``loss_bad = 1``: ``P(burst >= length) = (1 - p_bg)^(length-1)``."""
        return (1.0 - self.p_bg) ** max(length - 1, 0)


@dataclass(frozen=True)
class LinkModel:
    """What one direction of the link does to a packet (see the module docstring); times [s]."""

    delay: Any = field(default_factory=lambda: ConstantDelay(0.0))
    jitter_shift: float = 0.0
    jitter_shape: float = 0.0  # 0: no gamma part
    jitter_scale: float = 0.0
    loss: Bernoulli | GilbertElliott = field(default_factory=Bernoulli)
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_delay: float = 0.0

    def __post_init__(self) -> None:
        for name in ("jitter_shift", "jitter_shape", "jitter_scale", "reorder_delay"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} = {value!r}: expected a finite number >= 0")
        for name in ("duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} = {value!r}: expected a probability in [0, 1]")


class LinkEmulator:
    """The seeded fate of each packet sent through one direction of a :class:`LinkModel`."""

    def __init__(self, model: LinkModel, seed: int) -> None:
        self.model = model
        self._rng = np.random.default_rng(seed)
        self._bad = False
        self._last = -math.inf  # the latest arrival of an in-order packet [s]
        self.counts: Counter[str] = Counter()

    def restart_order(self) -> None:
        """Start a new FIFO (a new run through the same link: its send times start again)."""
        self._last = -math.inf

    def _jitter(self) -> float:
        m = self.model
        extra = self._rng.gamma(m.jitter_shape, m.jitter_scale) if m.jitter_shape > 0 and m.jitter_scale > 0 else 0.0
        return m.jitter_shift + float(extra)

    def _lost(self) -> bool:
        loss = self.model.loss
        if isinstance(loss, GilbertElliott):
            self._bad = (self._rng.random() >= loss.p_bg) if self._bad else (self._rng.random() < loss.p_gb)
            return bool(self._rng.random() < (loss.loss_bad if self._bad else loss.loss_good))
        return bool(self._rng.random() < loss.p)

    def deliveries(self, send_time: float, in_order: bool = True) -> list[float]:
        """The times [s] at which a packet sent at ``send_time`` [s] arrives: none (lost), one,
        or two (duplicated). Packets are given in the order they were sent (``in_order``: the
        packet keeps its place in the FIFO; False for one timed on another clock, which neither
        waits for the queue nor moves it). The same seed and send times give the same fates."""
        m = self.model
        self.counts["sent"] += 1
        if self._lost():
            self.counts["lost"] += 1
            return []
        base = send_time + max(0.0, float(evaluate_delay(m.delay, send_time)[0]))
        held = m.reorder > 0 and self._rng.random() < m.reorder
        if held:
            base += m.reorder_delay
            self.counts["reordered"] += 1
        times = [base + self._jitter()]
        if m.duplicate > 0 and self._rng.random() < m.duplicate:
            times.append(base + self._jitter())
            self.counts["duplicated"] += 1
        if in_order and not held:  # first in, first out (module docstring)
            times = sorted(max(t, self._last) for t in times)
            self._last = max(times)
        self.counts["delivered"] += len(times)
        return times


def free_udp_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """``count`` UDP ports free on ``host`` now (bound together, then released; for tests and
    benchmarks that start nodes)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for s in socks:
            s.bind((host, 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def parse_address(text: str) -> tuple[str, int]:
    """``"HOST:PORT"`` as a socket address; ValueError naming the text otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r}: expected HOST:PORT, e.g. 127.0.0.1:9001")
    return host.strip("[]"), int(port)


class UdpRelay:
    """The emulator between the two nodes: the local node sends to ``bind_local``, the relay
    forwards to ``remote`` through ``forward`` (local -> remote) from its ``bind_remote``
    socket, and back the same way through ``backward``. The delay profile is evaluated at the
    packet's send time on the run's clock, read from the packet's plain header
    (:mod:`bilateral.live.packets`, no key needed: the relay verifies nothing and trusts the
    header for timing only). Once it has seen a start packet go by (whose send time is the
    common start on the monotonic clock, shared by the processes of one host), a data packet
    leaves at ``start + send time + d + jitter``: the delay counts from the moment the packet
    was sent, so the hop to the relay and the relay's own wake-ups are inside it, not added to
    it (never earlier than its arrival). Before that, and for a datagram without the layout,
    the delay counts from the arrival at the relay."""

    def __init__(self, local: tuple[str, int], remote: tuple[str, int], bind_local: tuple[str, int],
                 bind_remote: tuple[str, int], forward: LinkModel, backward: LinkModel, seed: int = 0) -> None:
        self.local, self.remote = local, remote
        self.sock_local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_remote = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock_local.bind(bind_local)
            self.sock_remote.bind(bind_remote)
        except OSError:
            self.sock_local.close()
            self.sock_remote.close()
            raise
        for s in (self.sock_local, self.sock_remote):
            s.setblocking(False)
        self.forward = LinkEmulator(forward, seed)
        self.backward = LinkEmulator(backward, seed + 1_000_003)
        self._queue: list[tuple[float, int, socket.socket, tuple[str, int], bytes]] = []
        self._order = 0
        self._common_start: float | None = None  # the run's start on the relay's clock, from a start packet
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = time.monotonic()

    @property
    def addresses(self) -> tuple[tuple[str, int], tuple[str, int]]:
        """The bound ``(bind_local, bind_remote)`` addresses (ports resolved when 0 was asked)."""
        return self.sock_local.getsockname(), self.sock_remote.getsockname()

    def _schedule(self, link: LinkEmulator, now: float, out: socket.socket, dest: tuple[str, int], data: bytes):
        """Queue ``data``, arrived at ``now`` [s on the relay's clock], for its deliveries."""
        clock, origin = now, now  # the profile's time of the packet and where its delay counts from
        in_order = False  # a run's signal keeps the FIFO order; handshakes and foreign datagrams are timed apart
        if len(data) == PACKET_BYTES and data[:4] == MAGIC:
            sent = struct.unpack_from("!d", data, SEND_TIME_OFFSET)[0]
            kind = data[7]
            if kind == START and math.isfinite(sent) and abs(sent - self.t0 - now) < 60.0:
                start = sent - self.t0
                if self._common_start is None or abs(start - self._common_start) > 1e-6:
                    # a new run through this relay: its send times start again from 0
                    self._common_start = start
                    self.forward.restart_order()
                    self.backward.restart_order()
            if kind in (DATA, BYE) and math.isfinite(sent):
                clock = sent
                if self._common_start is None:
                    in_order = True  # no start seen: the delay counts from the arrival
                elif -1.0 < now - (self._common_start + sent) < 60.0:
                    origin, in_order = self._common_start + sent, True
                # else: a packet of an earlier run (its send time on another start): timed by its arrival
            elif math.isfinite(sent):
                clock = sent
        for at in link.deliveries(clock, in_order):
            heapq.heappush(self._queue, (max(now, origin + (at - clock)), self._order, out, dest, data))
            self._order += 1

    def run(self, duration: float | None = None) -> None:
        """Relay until :meth:`stop` (or ``duration`` [s])."""
        sel = selectors.DefaultSelector()
        sel.register(self.sock_local, selectors.EVENT_READ, "forward")
        sel.register(self.sock_remote, selectors.EVENT_READ, "backward")
        end = math.inf if duration is None else self.t0 + duration
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= end:
                    break
                while self._queue and self._queue[0][0] <= now - self.t0:
                    _, _, out, dest, data = heapq.heappop(self._queue)
                    try:
                        out.sendto(data, dest)
                    except OSError:
                        self.forward.counts["send_errors"] += 1
                wait = 0.05 if not self._queue else max(0.0, self._queue[0][0] - (time.monotonic() - self.t0))
                for key, _ in sel.select(timeout=min(wait, 0.05)):
                    sock = key.fileobj
                    while True:
                        try:
                            data, _ = sock.recvfrom(65536)  # type: ignore[union-attr]
                        except (BlockingIOError, InterruptedError):
                            break
                        except OSError:
                            break
                        t = time.monotonic() - self.t0
                        if key.data == "forward":
                            self._schedule(self.forward, t, self.sock_remote, self.remote, data)
                        else:
                            self._schedule(self.backward, t, self.sock_local, self.local, data)
        finally:
            sel.close()

    def start(self) -> UdpRelay:
        """Run in a background thread."""
        self._thread = threading.Thread(target=self.run, name="bilateral-netem", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.sock_local.close()
        self.sock_remote.close()


@dataclass(frozen=True)
class NetworkDelay:
    """The delay the controller sees through a packet network, for the offline simulator: the
    channel kind ``network`` (``[channel.forward] kind = "network"`` with the network's one-way
    ``delay`` profile; rate, jitter, loss, duplication and reordering from ``[network]``).

    The sender sends its position every ``1 / rate`` s from t = 0; each packet meets the fate
    :class:`LinkEmulator` gives it (seeded as the relay's: ``seed`` forward, ``seed +
    1_000_003`` backward); the receiver holds the newest packet (highest sequence number)
    arrived, the peer's initial position before the first. The controller's delayed position is
    then ``X(t - d(t))`` with ``d(t) = t - (send time of that packet)``: a sawtooth of slope 1
    that drops at each arrival of a newer packet, the network delay plus the packet's age. It is
    encoded as a table with a double point at each drop, and its drops are breakpoints where
    the steps land. ``max d`` is exact for this seed and horizon; the model's bound (the
    largest profile delay and jitter plus ``(longest loss burst + 1) / rate``) is what
    :meth:`model_bound` states."""

    delay: Any
    network: Any = None  # the scenario's NetworkSpec, bound by the scenario parser
    seed: int = 0
    horizon: float = 0.0

    @functools.cached_property
    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        if self.network is None or self.horizon <= 0:
            raise ValueError("a network delay needs its [network] and the run's duration (bound by parse_scenario)")
        link = LinkEmulator(self.network.link_model(self.delay), self.seed)
        period = 1.0 / self.network.rate
        sends = np.arange(math.floor(self.horizon / period) + 1) * period
        events: list[tuple[float, float]] = []  # (arrival, send time)
        for s in sends:
            events.extend((a, float(s)) for a in link.deliveries(float(s)) if a <= self.horizon)
        events.sort()
        ts, ds = [0.0], [0.0]
        newest = -1.0  # the send time held (-1: the initial position, sent "at" t = 0)
        held = 0.0
        for arrival, sent in events:
            if sent <= newest:
                continue  # older than the held packet: not acted on
            if arrival > ts[-1]:
                ts.append(arrival)
                ds.append(arrival - held)
            else:  # several packets at the same instant: keep the newest
                ds.pop()
                ts.pop()
            ts.append(arrival)
            ds.append(arrival - sent)
            newest = held = sent
        if ts[-1] < self.horizon:
            ts.append(self.horizon)
            ds.append(self.horizon - held)
        return np.array(ts), np.array(ds)

    @property
    def points(self) -> tuple[tuple[float, float], ...]:
        """The table ``((t, d), ...)`` [s] (a double point at each drop)."""
        ts, ds = self._table
        return tuple(zip(ts.tolist(), ds.tolist(), strict=True))

    def encode(self) -> tuple[int, np.ndarray]:
        from bilateral.channel import CODE_TABLE

        ts, ds = self._table
        return CODE_TABLE, np.concatenate([[float(len(ts))], ts, ds])

    def bounds(self, horizon: float):
        from bilateral.channel import DelayBounds

        _, ds = self._table
        return DelayBounds(float(ds.min()), float(ds.max()), 1.0,
                           "exact for this seed: network delay plus the held packet's age (slope 1, drops at arrivals)")

    def model_bound(self, horizon: float, probability: float = 1e-6) -> tuple[float, str]:
        """An upper bound [s] of ``d`` from the model (not this seed's draw) and how it holds:
        the profile's largest delay, the jitter's shift plus its gamma quantile ``1 -
        probability`` per packet, and ``(L + 1) / rate`` for the longest loss burst ``L``
        (Gilbert-Elliott or Bernoulli: the burst length exceeded with at most ``probability``
        per burst)."""
        from scipy.stats import gamma

        net = self.network
        jitter = net.jitter_shift
        if net.jitter_shape > 0 and net.jitter_scale > 0:
            jitter += float(gamma.ppf(1.0 - probability, net.jitter_shape, scale=net.jitter_scale))
        burst = 0
        if not (isinstance(net.loss, Bernoulli) and net.loss.p == 0.0):
            while net.loss.burst_probability(burst + 1) > probability and burst < 10**6:
                burst += 1
        reorder = net.reorder_delay if net.reorder > 0 else 0.0
        d = self.delay.bounds(horizon).maximum + jitter + reorder + (burst + 1) / net.rate
        how = (f"profile max {self.delay.bounds(horizon).maximum:g} s + jitter {jitter:g} s + reordering "
               f"{reorder:g} s + (burst {burst} + 1) / {net.rate:g} Hz; exceeded with probability <= {probability:g} "
               "per packet and per burst" if burst or jitter > net.jitter_shift else "deterministic")
        return d, how


# the registry of delay profiles by name (bilateral.channel) gets the packet-network kind here:
# it needs the link model, which needs the channel's profiles (imported whenever the scenario
# schema is)
DELAY_PROFILES["network"] = NetworkDelay
