"""The live pair offline: the two :class:`bilateral.live.side.Side` objects the nodes run,
coupled through the packet network model in one process, tick by tick. Each side sends its
position every tick; each packet meets the fate the relay would give it
(:class:`bilateral.model.network.LinkEmulator`, seeded as the relay: the scenario's seed forward,
``+ BACKWARD_SEED_OFFSET`` backward); at each tick a side uses the newest packet arrived by then (the
peer's initial position before the first), and drops the coordination force when none has
arrived for ``link_timeout``, as a node does. The same compiled sides and the same schedule
as a live run, without its sockets and clocks: what a live run on an ideal host would record.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from bilateral.live.side import Side
from bilateral.model.network import BACKWARD_SEED_OFFSET, LinkEmulator

__all__ = ["PairRun", "simulate_pair"]


@dataclass(frozen=True)
class PairRun:
    """Per tick ``t`` [s] and the two sides' positions ``X_local``, ``X_remote`` [m], whether
    each side's link was up, the packets lost per direction and each side's observed energy
    [J] (the time-domain passivity approach's observer, :meth:`bilateral.live.side.Side.passivity_step`),
    and each robot's joint state at the tick: ``q_local``, ``q_remote`` [rad] and ``qd_local``,
    ``qd_remote`` [rad/s] (ticks x n, ticks x m), what the Lyapunov-Krasovskii functional along
    the run needs (:func:`bilateral.analysis.lyapunov.sampled_functional`)."""

    t: np.ndarray
    X_local: np.ndarray
    X_remote: np.ndarray
    link_up: np.ndarray  # (ticks, 2): local, remote
    lost: tuple[int, int]
    observed_energy: np.ndarray | None = None  # (ticks, 2): local, remote
    q_local: np.ndarray | None = None  # (ticks, n) [rad]
    qd_local: np.ndarray | None = None  # (ticks, n) [rad/s]
    q_remote: np.ndarray | None = None  # (ticks, m) [rad]
    qd_remote: np.ndarray | None = None  # (ticks, m) [rad/s]


def simulate_pair(sc, rate: float | None = None, link_timeout: float = 0.1) -> PairRun:
    """Run the scenario's two sides through its ``[network]`` for ``sc.duration`` at ``rate``
    ticks per second (default ``network.rate``)."""
    rate = sc.network.rate if rate is None else rate
    h = 1.0 / rate
    ticks = round(sc.duration * rate)
    sides = (Side(sc, "local", rate), Side(sc, "remote", rate))
    # direction 0 carries the local position to the remote side, direction 1 the way back
    links = (LinkEmulator(sc.network.link_model(sc.forward), sc.seed),
             LinkEmulator(sc.network.link_model(sc.backward), sc.seed + BACKWARD_SEED_OFFSET))
    start = (sides[1].robot.X.copy(), sides[0].robot.X.copy())  # what each side holds first
    grace = (sc.backward.bounds(sc.duration).maximum, sc.forward.bounds(sc.duration).maximum)
    in_flight: tuple[list, list] = ([], [])  # per receiving side: (arrival, seq, X, energy_in)
    newest: list[tuple | None] = [None, None]  # (seq, X, energy_in) of each side's newest packet
    last_valid = [grace[0], grace[1]]
    out = np.empty((ticks + 1, 4))
    up = np.zeros((ticks + 1, 2), dtype=bool)
    observed = np.empty((ticks + 1, 2))
    joints = (np.empty((ticks + 1, sides[0].y.size)), np.empty((ticks + 1, sides[1].y.size)))  # [q, qd] per tick
    for k in range(ticks + 1):
        t = k * h
        peers = []
        for r in (0, 1):
            q = in_flight[r]
            while q and q[0][0] <= t:
                _, seq, X, energy = heapq.heappop(q)
                held = newest[r]
                if held is None or seq > held[0]:
                    newest[r] = (seq, X, energy)
                    last_valid[r] = t
            ok = t - last_valid[r] <= link_timeout
            up[k, r] = ok
            held = newest[r]
            peers.append(None if not ok else (start[r] if held is None else held[1]))
        out[k] = (*sides[0].robot.X, *sides[1].robot.X)
        observed[k] = (sides[0].observed_energy, sides[1].observed_energy)
        joints[0][k], joints[1][k] = sides[0].y, sides[1].y
        for s, side in enumerate(sides):  # send: local -> remote (receiver 1), remote -> local (receiver 0)
            for arrival in links[s].deliveries(t):
                heapq.heappush(in_flight[1 - s], (arrival, k + 1, side.robot.X.copy(), side.energy_in))
        if k == ticks:
            break
        for r, side in enumerate(sides):
            held = newest[r]
            side.step(peers[r], None if held is None else held[2])
    n, m = sides[0].n, sides[1].n
    return PairRun(np.arange(ticks + 1) * h, out[:, :2], out[:, 2:], up,
                   (links[0].counts["lost"], links[1].counts["lost"]), observed,
                   joints[0][:, :n], joints[0][:, n:], joints[1][:, :m], joints[1][:, m:])
