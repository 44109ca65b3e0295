"""A live node: one :class:`bilateral.live.side.Side` in a real-time loop, exchanging
authenticated packets (:mod:`bilateral.live.packets`) with the other node over UDP.

Start: the local node picks a run id and sends ``hello`` until the remote node answers
``ready``; it then sends ``start`` carrying the common start time, 0.5 s ahead, on the
monotonic clock (``CLOCK_MONOTONIC`` is shared by the processes of one host and by network
namespaces; two machines would need their clocks synchronised, e.g. PTP, for the ages to mean
what they say). Each tick (``1 / rate``): read every pending datagram and keep the newest valid
data packet, step the side against its position (none for ``link_timeout``: the watchdog drops
the coordination force, the side keeps damping and gravity compensation, and resumes when
packets return), send the new position, sleep to the next tick. Nothing in the loop blocks: the
socket is non-blocking and the record is written at the end. ``bye`` from the peer, the
duration or SIGINT/SIGTERM stop the loop. Where the kernel grants it (root or
``CAP_SYS_NICE``) the loop runs under ``SCHED_FIFO`` (priority 20), so that other processes do
not delay a tick; the summary records the scheduling it got.

The node writes ``trajectory.parquet`` (per tick: time, joint state, position and rate,
commanded and applied torques, the force, the peer position the step used (NaN: none, the
watchdog's safe mode) with its packet's sequence number and age, whether the link was up, the
tick's lateness, and the passivity observer's: the peer's input energy the step used (NaN: none
received), this side's input and output energies, the observed energy and the damper of the
time-domain passivity approach, which acts with ``controller.kind = "tdpa"``), ``scenario.toml``
and ``summary.json`` (tick lateness p50 / p99 / max, missed deadlines, packets sent and received
by outcome, watchdog trips).
"""

from __future__ import annotations

import gc
import json
import os
import secrets
import signal
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bilateral.live import packets as pk
from bilateral.live.side import Side

__all__ = ["NodeConfig", "NodeLink", "handshake", "release_realtime", "request_realtime", "run_node"]

START_LEAD = 0.5  # s between the start packet and the common start
HANDSHAKE_PERIOD = 0.05  # s between handshake packets
SPIN = 2e-4  # s before a tick spent spinning instead of sleeping (the sleep's granularity)


@dataclass(frozen=True)
class NodeConfig:
    """One node's settings: its side, addresses, key, output folder, tick rate [Hz],
    duration [s], link timeout [s], the longest wait for the peer at the start [s], and whether
    to ask the kernel for real-time scheduling (``SCHED_FIFO``) during the loop."""

    which: str
    bind: tuple[str, int]
    peer: tuple[str, int]
    key: bytes
    out: Path
    rate: float = 1000.0
    duration: float = 10.0
    link_timeout: float = 0.1
    handshake_timeout: float = 30.0
    realtime: bool = True  # ask for SCHED_FIFO during the loop (granted to root / CAP_SYS_NICE)


class NodeLink:
    """A node's socket, sender and receiver (also the console's, attached to a remote node)."""

    def __init__(self, cfg: NodeConfig, run_id: bytes | None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(cfg.bind)
        self.sock.setblocking(False)
        self.cfg = cfg
        self.side = pk.LOCAL if cfg.which == "local" else pk.REMOTE
        self.run_id = run_id
        self.rx = pk.PacketReceiver(cfg.key, self.side, run_id)
        self.seq = 0
        self.sent = 0

    def send(self, kind: int, send_time: float, X=(0.0, 0.0), Xdot=(0.0, 0.0), energy_in: float = 0.0) -> None:
        assert self.run_id is not None
        self.seq += 1
        data = pk.encode(pk.Packet(self.seq, send_time, self.side, self.run_id, tuple(X), tuple(Xdot), kind,
                                   energy_in), self.cfg.key)
        try:
            self.sock.sendto(data, self.cfg.peer)
            self.sent += 1
        except OSError:
            self.rx.counts["send_errors"] += 1

    def pending(self):
        """Every valid packet waiting in the socket, oldest first."""
        out = []
        while True:
            try:
                data, _ = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                self.rx.counts["receive_errors"] += 1
                return out
            p = self.rx.accept(data)
            if p is not None:
                out.append(p)


def handshake(link: NodeLink, cfg: NodeConfig) -> float:
    """The common start time on the monotonic clock [s]; raises TimeoutError if the peer
    does not answer within ``cfg.handshake_timeout``."""
    deadline = time.monotonic() + cfg.handshake_timeout
    next_send = 0.0
    start = None
    while time.monotonic() < deadline:
        now = time.monotonic()
        for p in link.pending():
            if cfg.which == "local" and p.kind == pk.READY and start is None:
                start = now + START_LEAD
            elif cfg.which == "remote" and p.kind == pk.HELLO:
                link.run_id = link.rx._run_id  # adopted from the local node's hello
            elif cfg.which == "remote" and p.kind == pk.START:
                return p.send_time
        if now >= next_send:
            next_send = now + HANDSHAKE_PERIOD
            if cfg.which == "local":
                if start is None:
                    link.send(pk.HELLO, now)
                else:
                    for _ in range(3):
                        link.send(pk.START, start)
                    return start
            elif link.run_id is not None:
                link.send(pk.READY, now)
        time.sleep(0.002)
    raise TimeoutError(f"no answer from the {('remote' if cfg.which == 'local' else 'local')} node at "
                       f"{cfg.peer[0]}:{cfg.peer[1]} within {cfg.handshake_timeout:g} s")


def run_node(sc, cfg: NodeConfig) -> dict:
    """Run one node to the end; returns its summary (also written to ``cfg.out``)."""
    from bilateral.results import check_output_dir

    check_output_dir(Path(cfg.out))  # refused before the run, not after it
    if sc.task_dim != 2:
        from bilateral.scenario import ScenarioError

        raise ScenarioError(f"task_axes = {list(sc.task_axes)}: a live node records a planar task space (x, y); "
                            "3-D task spaces run in the console (bilateral console) and offline")
    side = Side(sc, cfg.which, cfg.rate)
    # until the first packet arrives the peer holds its initial position, as offline (every
    # signal holds its initial value before t = 0); the watchdog waits for the longest delay
    peer_start = Side(sc, "remote" if cfg.which == "local" else "local", cfg.rate).robot.X.copy()
    delay = (sc.forward if cfg.which == "remote" else sc.backward).bounds(sc.duration).maximum
    link = NodeLink(cfg, secrets.token_bytes(16) if cfg.which == "local" else None)
    stop = {"now": False}

    def _stop(signum, frame):
        stop["now"] = True

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        t_start = handshake(link, cfg)
        # no garbage collection inside the real-time loop (a full collection of the loaded
        # modules stalls a tick by tens of ms); the loop allocates little and it runs after
        gc.freeze()
        gc.disable()
        scheduling = request_realtime(cfg.realtime)
        try:
            rows, columns, trips, peer_gone = _loop(side, link, cfg, t_start, stop, peer_start, delay)
        finally:
            gc.enable()
            release_realtime(scheduling)
        summary = _write(sc, cfg, columns, rows, link, trips, peer_gone, 1.0 / cfg.rate)
        summary["scheduling"] = scheduling[0]
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        link.sock.close()
    return summary


REALTIME_PRIORITY = 20  # SCHED_FIFO priority of the loop (1..99; the kernel's own threads run at 50)


def request_realtime(wanted: bool) -> tuple[str, tuple[int, os.sched_param] | None]:
    """Ask for ``SCHED_FIFO`` for the calling thread (on Linux; the whole process when it has one
    thread): ``(description, previous policy and parameters)``.
    Without the permission the loop runs at the normal policy and the summary says so."""
    if not wanted or not hasattr(os, "sched_setscheduler"):
        return "SCHED_OTHER (real-time scheduling not asked)", None
    previous = (os.sched_getscheduler(0), os.sched_getparam(0))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except OSError as exc:
        return f"SCHED_OTHER (SCHED_FIFO refused: {exc.strerror})", None
    return f"SCHED_FIFO {REALTIME_PRIORITY}", previous


def release_realtime(scheduling: tuple[str, tuple[int, os.sched_param] | None]) -> None:
    if scheduling[1] is not None:
        policy, param = scheduling[1]
        os.sched_setscheduler(0, policy, param)


def _loop(side: Side, link: NodeLink, cfg: NodeConfig, t_start: float, stop: dict, peer_start: np.ndarray,
          delay: float) -> tuple:
    h = 1.0 / cfg.rate
    ticks = round(cfg.duration * cfg.rate)
    n = side.n
    columns = (["t"] + [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)] + ["x", "y", "xd", "yd"]
               + [f"tau_cmd{i + 1}" for i in range(n)] + [f"tau{i + 1}" for i in range(n)] + ["fx", "fy"]
               + ["peer_x", "peer_y", "peer_seq", "peer_age", "link_up", "lateness"]
               + ["peer_energy_in", "energy_in", "energy_out", "observed_energy", "damper"])
    rows = np.full((ticks + 1, len(columns)), np.nan)
    newest: pk.Packet | None = None
    last_valid = t_start + delay  # the first packet is due after the longest delay
    trips = 0
    up = False
    peer_gone = False
    k = 0
    while time.monotonic() < t_start - SPIN:
        time.sleep(min(0.01, max(0.0, t_start - SPIN - time.monotonic())))
    for k in range(ticks + 1):
        target = t_start + k * h
        while (now := time.monotonic()) < target:
            if target - now > SPIN:
                time.sleep(target - now - SPIN)
        lateness = now - target
        for p in link.pending():
            if p.kind == pk.DATA and (newest is None or p.seq > newest.seq):
                newest = p
                last_valid = now
            elif p.kind == pk.BYE:
                peer_gone = True
        link_ok = now - last_valid <= cfg.link_timeout
        if up and not link_ok:
            trips += 1
        up = link_ok
        peer = None if not link_ok else (peer_start if newest is None else np.array(newest.X))
        r = side.robot
        row = rows[k]
        row[0] = side.t
        row[1:1 + 2 * n] = side.y
        row[1 + 2 * n:3 + 2 * n] = r.X
        row[3 + 2 * n:5 + 2 * n] = r.Xdot
        row[5 + 2 * n:5 + 3 * n] = r.tau_cmd
        row[5 + 3 * n:5 + 4 * n] = r.tau
        row[5 + 4 * n:7 + 4 * n] = side.F
        if peer is not None:
            row[7 + 4 * n:9 + 4 * n] = peer  # the position the step uses (bilateral replay reads it)
        if newest is not None and link_ok:
            row[9 + 4 * n] = newest.seq
            row[10 + 4 * n] = (now - t_start) - newest.send_time
        row[11 + 4 * n] = 1.0 if link_ok else 0.0
        row[12 + 4 * n] = lateness
        peer_energy = None if newest is None else newest.energy_in
        # the passivity observer (TDPA): the peer's input energy the step uses (NaN: its initial
        # one, nothing received), then this side's energies and damper after the previous tick
        row[13 + 4 * n] = np.nan if peer_energy is None else peer_energy
        row[14 + 4 * n:18 + 4 * n] = (side.energy_in, side.energy_out, side.observed_energy, side.damper)
        link.send(pk.DATA, side.t, r.X, r.Xdot, side.energy_in)
        if k == ticks or stop["now"]:
            break
        side.step(peer, peer_energy)
    for _ in range(3):
        link.send(pk.BYE, side.t)
    return rows[:k + 1], columns, trips, peer_gone


def _write(sc, cfg: NodeConfig, columns, rows, link: NodeLink, trips: int, peer_gone: bool, h: float) -> dict:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from bilateral.results import atomic_folder
    from bilateral.writers import write_scenario

    late = rows[:, columns.index("lateness")]
    summary = {
        "side": cfg.which, "scenario": sc.name, "rate": cfg.rate, "ticks": int(rows.shape[0]),
        "t_final": float(rows[-1, 0]),
        "lateness": {"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
                     "max": float(late.max())},
        "missed_deadlines": int(np.sum(late > h)),
        "packets": {"sent": link.sent, "received": dict(link.rx.counts)},
        "watchdog_trips": trips, "link_up_fraction": float(np.mean(rows[:, columns.index("link_up")])),
        "peer_said_bye": peer_gone, "run_id": link.run_id.hex() if link.run_id else None,
    }
    with atomic_folder(cfg.out) as folder:
        pq.write_table(pa.table({c: rows[:, i] for i, c in enumerate(columns)}), folder / "trajectory.parquet")
        (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        write_scenario(sc, folder / "scenario.toml")
    return summary
