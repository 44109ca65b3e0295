"""The console attached to a live pair: the person drives the local side, the remote robot is a
``bilateral node remote`` in another process, reached over UDP (through ``bilateral netem`` or
directly).

:class:`NetworkedConsoleLoop` is a :class:`~bilateral.console.loop.ConsoleLoop` whose remote half
is the network: it plays the local node's part of the live protocol (:mod:`bilateral.live.node`:
the fresh handshake of :mod:`bilateral.live.handshake` with the scenario's digest and the rate,
a common start on the monotonic clock, the newest valid packet per tick and the watchdog of
:class:`bilateral.live.link.PeerLink`, which drops the coordination force after ``link_timeout``
without a packet or when the newest is older than the certified delay, its own position sent
every tick, ``bye`` at the end). The page then shows the
remote robot as it arrives (its position, from the packets, with their age) -- its joints and
torques live in the other process, which records them itself -- and the delay is the network's,
so the delay sliders do nothing; ``phi`` and ``sigma_local`` still apply to this side.
"""

from __future__ import annotations

import time

import numpy as np

from bilateral.config.scenario import Scenario
from bilateral.console.loop import (
    ConsoleLoop,
    ConsoleSettings,
    VirtualCoupling,
    chain_points,
    console_scenario,
    starting_from,
)
from bilateral.io.records import lateness_summary, side_columns, write_side_record
from bilateral.live import packets as pk
from bilateral.live.handshake import handshake
from bilateral.live.link import PeerLink
from bilateral.live.node import NodeConfig, incoming_delay
from bilateral.live.preflight import check_tick_rate
from bilateral.live.side import Side

__all__ = ["NetworkedConsoleLoop"]


class NetworkedConsoleLoop(ConsoleLoop):
    """The console as the local node of a live pair (see the module docstring).

    Parameters
    ----------
    sc : Scenario
        The pair's scenario (planar or URDF robots, 2-D or 3-D), the same file the remote node runs.
    cfg : NodeConfig
        ``which = "local"``, this end's UDP ``bind``, the ``peer`` to send to, the shared ``key``,
        ``link_timeout`` and ``handshake_timeout``; its ``rate`` is the loop's.
    coupling : VirtualCoupling, optional
    """

    def __init__(self, sc: Scenario, cfg: NodeConfig, coupling: VirtualCoupling | None = None) -> None:
        if cfg.which != "local":
            raise ValueError(f"which = {cfg.which!r}: the console is the local side of a live pair")
        check_tick_rate(sc, cfg.rate)  # as a node does, before it moves
        self.cfg = cfg
        self.link: PeerLink | None = None
        self.t_start: float | None = None
        super().__init__(sc, cfg.rate, coupling)

    # -- state ----------------------------------------------------------------------
    def reset(self) -> None:
        if getattr(self, "link", None) is not None:
            raise ValueError("the remote robot runs in its own process: a live pair cannot be reset from the console")
        self.local = Side(self.sc, "local", self.rate)
        self.remote = None  # type: ignore[assignment]
        self.k = 0
        self.operator_force = np.zeros(self.sc.task_dim)
        self.target = None
        # until the first packet the peer holds its initial position (as a node does)
        self.peer_start = Side(self.sc, "remote", self.rate).robot.X.copy()
        self.link_up = False
        self.peer_age = float("nan")
        self.delays = (float("nan"), float("nan"))
        self.last_peers = (self.peer_start, self.local.robot.X.copy())
        self._record = None

    @property
    def newest(self) -> pk.Packet | None:
        """The newest valid packet from the remote node (None: none yet)."""
        return None if self.link is None else self.link.newest

    @property
    def peer_gone(self) -> bool:
        return self.link is not None and self.link.peer_gone

    @property
    def trips(self) -> int:
        return 0 if self.link is None else self.link.trips

    def connect(self) -> float:
        """The handshake with the remote node; returns the common start time on the monotonic
        clock [s] (:class:`bilateral.live.link.LinkError` if the node does not answer within
        ``handshake_timeout``, answers under another key, or runs another scenario or rate)."""
        self.link = PeerLink(self.cfg.link_settings(self.original))
        try:
            started = handshake(self.link, self.original, self.rate, self.cfg.handshake_timeout)
        except BaseException:
            self.link.close()
            self.link = None
            raise
        # the watchdog waits for the longest delay before the first packet is due
        self.link.begin(started.run_id, started.hello_id, started.start,
                        started.start + incoming_delay(self.original, "local"))
        self.t_start = started.start
        return self.t_start

    def close(self) -> None:
        """Say ``bye`` to the remote node and close the socket."""
        if self.link is not None:
            for _ in range(3):
                self.link.send(pk.BYE, self.local.t)
            self.link.close()

    def apply(self, settings: ConsoleSettings) -> Scenario:
        """``phi`` and ``sigma_local`` for this side (the largest entries: the scenario's per-axis
        and per-joint gains scale with them, see :class:`ConsoleSettings`); the delays are the
        network's."""
        old = self.settings
        kept = ConsoleSettings(old.delay_offset, old.delay_amplitude, old.delay_frequency, settings.phi,
                               settings.sigma_local, old.sigma_remote)

        self.sc = console_scenario(self.original, kept)
        self.settings = kept
        self.local.set_gains(phi=self.sc.controller.phi, sigma=self.sc.controller.sigma_local)
        return self.sc

    # -- one tick ---------------------------------------------------------------------
    def tick(self, target=None) -> None:
        if self.link is None or self.t_start is None:
            raise RuntimeError("connect() first: the handshake with the remote node")
        link = self.link
        now = time.monotonic()
        ok = link.poll(now)
        self.link_up = ok
        peer = link.peer_position(self.peer_start)
        self.peer_age = link.age
        self.delays = (float("nan"), self.peer_age)
        L = self.local.robot
        self.target = None if target is None else np.asarray(target, dtype=float)
        F = np.zeros(self.sc.task_dim) if self.target is None else self.coupling.force(self.target, L.X, L.Xdot)
        self.operator_force = F
        self.local.set_operator_force(F)
        peer_energy = link.peer_energy()
        if self._record is not None:
            row = np.empty(self.local.record_width)
            newest = link.newest
            self.local.write_row(row, peer=peer, force=F, peer_seq=newest.seq if ok and newest is not None else np.nan,
                                 peer_age=self.peer_age, link_up=ok, peer_energy=peer_energy)
            self._record.append(row)
        self.last_peers = (peer, L.X.copy())
        self.local.step(peer, peer_energy)
        # stamped with the time since the start it leaves at: the console's loop skips ticks when the
        # machine stalls, so its simulated time may lag, and the peer measures the age from this stamp
        link.send(pk.DATA, now - self.t_start, self.local.robot.X, self.local.robot.Xdot, self.local.energy_in)
        self.k += 1

    # -- what the page shows ----------------------------------------------------------
    def lyapunov(self) -> float:
        return float("nan")  # the remote robot's state is in the other process

    def frame(self) -> dict:
        L = self.local.robot
        received = None if self.newest is None else list(self.newest.X)
        X_r = np.array(received) if received is not None else self.peer_start
        return {
            "t": self.t,
            "local": {"points": chain_points(self.sc.local.chain(), self.local.y[:self.local.n]),
                      "X": L.X.tolist(), "tau_cmd": L.tau_cmd.tolist(), "tau": L.tau.tolist(),
                      "limit": list(self.sc.local.torque_limit)},
            "remote": {"points": None, "X": X_r.tolist(), "seen_points": None, "seen_X": X_r.tolist(),
                       "tau_cmd": [], "tau": [], "limit": []},
            "operator_force": self.operator_force.tolist(),
            "target": None if self.target is None else self.target.tolist(),
            "error": float(np.linalg.norm(L.X - X_r)),
            "delays": [None, None if not np.isfinite(self.peer_age) else self.peer_age],
            "wall_force": 0.0, "wall": None, "V": None,
            "network": {"link_up": self.link_up, "peer_gone": self.peer_gone, "watchdog_trips": self.trips,
                        "packets": dict(self.link.rx.counts) if self.link is not None else {}},
        }

    def stop_recording(self) -> np.ndarray | None:
        rows, self._record = self._record, None
        return None if not rows else np.array(rows)

    def split_record(self, rows: np.ndarray, lateness: np.ndarray | None = None) -> dict[str, dict[str, np.ndarray]]:
        """Recorded ``rows`` as the local side record's columns (``{"local": {...}}``; the remote
        node writes its own), with each tick's ``lateness`` [s] (default 0)."""
        ticks = rows.shape[0]
        names = side_columns("local", self.local.n, self.sc.task_axes)
        cols = {c: rows[:, i] for i, c in enumerate(names)}
        cols["local_lateness"] = np.zeros(ticks) if lateness is None else np.asarray(lateness, dtype=float)[:ticks]
        return {"local": cols}

    def record_to(self, rows: np.ndarray, out, lateness=None):
        """The local side's record (the remote node writes its own); its ``scenario.toml`` starts
        the local robot in the state of the first recorded tick (:func:`starting_from`)."""
        from pathlib import Path

        from bilateral.io.results import atomic_folder
        from bilateral.io.writers import write_scenario

        n = self.local.n
        cols = self.split_record(rows, lateness)["local"]
        ticks = rows.shape[0]
        summary = {"side": "local", "scenario": self.original.name, "task_axes": list(self.sc.task_axes),
                   "rate": self.rate, "ticks": int(ticks), "t_final": float(rows[-1, 0]), "operator": "console",
                   **lateness_summary(cols["local_lateness"], self.h), "watchdog_trips": self.trips,
                   "link_up_fraction": float(np.mean(cols["local_link_up"])),
                   "packets": {"sent": self.link.sent if self.link else 0,
                               "received": dict(self.link.rx.counts) if self.link else {}},
                   "peer_said_bye": self.peer_gone, "run_id": self.link.run_id.hex() if self.link and self.link.run_id
                   else None}
        out = Path(out)
        with atomic_folder(out / "local") as folder:
            write_side_record(folder, "local", cols, summary)
            write_scenario(starting_from(self.sc, {"local": rows[0, 1:1 + 2 * n]}), folder / "scenario.toml")
        return out
