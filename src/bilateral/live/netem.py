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
"""

from __future__ import annotations

import heapq
import math
import selectors
import socket
import struct
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from bilateral.channel import ConstantDelay, evaluate_delay
from bilateral.live.packets import MAGIC, PACKET_BYTES, SEND_TIME_OFFSET

__all__ = ["Bernoulli", "GilbertElliott", "LinkEmulator", "LinkModel", "UdpRelay", "parse_address"]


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

    delay: object = field(default_factory=lambda: ConstantDelay(0.0))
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
        self.counts: Counter[str] = Counter()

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

    def deliveries(self, send_time: float) -> list[float]:
        """The times [s] at which a packet sent at ``send_time`` [s] arrives: none (lost), one,
        or two (duplicated). The same seed and send times give the same fates."""
        m = self.model
        self.counts["sent"] += 1
        if self._lost():
            self.counts["lost"] += 1
            return []
        base = send_time + max(0.0, float(evaluate_delay(m.delay, send_time)[0]))
        if m.reorder > 0 and self._rng.random() < m.reorder:
            base += m.reorder_delay
            self.counts["reordered"] += 1
        times = [base + self._jitter()]
        if m.duplicate > 0 and self._rng.random() < m.duplicate:
            times.append(base + self._jitter())
            self.counts["duplicated"] += 1
        self.counts["delivered"] += len(times)
        return times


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
    field for nothing else); a datagram without that layout is timed by its arrival at the
    relay. Either way the delay counts from the arrival at the relay."""

    def __init__(self, local: tuple[str, int], remote: tuple[str, int], bind_local: tuple[str, int],
                 bind_remote: tuple[str, int], forward: LinkModel, backward: LinkModel, seed: int = 0) -> None:
        self.local, self.remote = local, remote
        self.sock_local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_remote = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_local.bind(bind_local)
        self.sock_remote.bind(bind_remote)
        for s in (self.sock_local, self.sock_remote):
            s.setblocking(False)
        self.forward = LinkEmulator(forward, seed)
        self.backward = LinkEmulator(backward, seed + 1_000_003)
        self._queue: list[tuple[float, int, socket.socket, tuple[str, int], bytes]] = []
        self._order = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = time.monotonic()

    @property
    def addresses(self) -> tuple[tuple[str, int], tuple[str, int]]:
        """The bound ``(bind_local, bind_remote)`` addresses (ports resolved when 0 was asked)."""
        return self.sock_local.getsockname(), self.sock_remote.getsockname()

    def _schedule(self, link: LinkEmulator, now: float, out: socket.socket, dest: tuple[str, int], data: bytes):
        clock = now
        if len(data) == PACKET_BYTES and data[:4] == MAGIC:
            sent = struct.unpack_from("!d", data, SEND_TIME_OFFSET)[0]
            if math.isfinite(sent):
                clock = sent
        for at in link.deliveries(clock):
            heapq.heappush(self._queue, (now + (at - clock), self._order, out, dest, data))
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
