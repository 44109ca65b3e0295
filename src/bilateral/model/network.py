"""The packet network between the two sides, as pure seeded code: what a link does to each
packet (delay from a delay profile at the packet's send time, jitter, loss, duplication,
reordering) and the delay a controller sees through it (the channel kind ``network``).

The UDP relay that applies it to live packets is :mod:`bilateral.live.netem`; the offline
simulator reads the same model through :class:`NetworkDelay`. The link model is a pure function
of the send time and the seeded random stream (:class:`LinkEmulator`).
- **Delay**: ``d(t_send)`` of a channel delay profile (:mod:`bilateral.model.channel`) [s].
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
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bilateral.model.channel import ConstantDelay, evaluate_delay

__all__ = ["BACKWARD_SEED_OFFSET", "Bernoulli", "GilbertElliott", "LinkEmulator", "LinkModel", "NetworkDelay"]

#: the backward direction's seed is the forward's plus this: the two directions of one link draw
#: independent streams, the same in the relay, the in-process pair and the offline channel
BACKWARD_SEED_OFFSET = 1_000_003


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


@dataclass(frozen=True)
class NetworkDelay:
    """The delay the controller sees through a packet network, for the offline simulator: the
    channel kind ``network`` (``[channel.forward] kind = "network"`` with the network's one-way
    ``delay`` profile; rate, jitter, loss, duplication and reordering from ``[network]``).

    The sender sends its position every ``1 / rate`` s from t = 0; each packet meets the fate
    :class:`LinkEmulator` gives it (seeded as the relay's: ``seed`` forward, ``seed +
    BACKWARD_SEED_OFFSET`` backward); the receiver holds the newest packet (highest sequence number)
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
        from bilateral.model.channel import CODE_TABLE

        ts, ds = self._table
        return CODE_TABLE, np.concatenate([[float(len(ts))], ts, ds])

    def bounds(self, horizon: float):
        from bilateral.model.channel import DelayBounds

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


# the registry of delay profiles by name (bilateral.model.channel) gets the packet-network kind here:
# it needs the link model, which needs the channel's profiles (imported whenever the scenario
# schema is)

