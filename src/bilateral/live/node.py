"""A live node: one :class:`bilateral.live.side.Side` in a real-time loop, exchanging
authenticated packets (:mod:`bilateral.live.packets`) with the other node over UDP. Planar
chains and URDF robots alike, in the scenario's task space (x, y or x, y, z: the packets and the
record carry every axis).

Before it moves, a node checks its tick rate against the scenario's gains and robots and the
memory its record needs, and that Theorem 1 certifies its sampled loop at its rate
(:mod:`bilateral.live.preflight`; ``--uncertified`` overrides the last, and the record says so),
then binds its address. Start: the
fresh handshake of :mod:`bilateral.live.handshake` (a challenge from the remote node, the
scenario's digest and the rate compared, a common start shortly in the future on the monotonic
clock: ``CLOCK_MONOTONIC`` is shared by the processes of one host and by network namespaces; two
machines would need their clocks synchronised, e.g. PTP, for the ages to mean what they say).
Each tick (``1 / rate``): read every pending datagram and keep the newest valid data packet
(:class:`bilateral.live.link.PeerLink`), step the side against its position -- none when no
valid packet came for ``link_timeout`` or the newest is older than ``max_age`` (by default the
certified one-way delay, plus a tick for the hold and ``link_timeout``: the same tolerance the
watchdog grants a gap between packets, granted to their age): the watchdog drops the
coordination force, the side keeps
damping and gravity compensation, and resumes when fresh packets return -- send the new
position, sleep to the next tick. Nothing in the loop blocks: the socket is non-blocking and the
record is written at the end. The loop stops at the duration, on ``bye`` from the peer, on
SIGINT/SIGTERM, or when the state stops being finite (status ``diverged``); the summary says
which (``status``, ``message``). Where the kernel grants it (root or ``CAP_SYS_NICE``) the loop
runs under ``SCHED_FIFO`` (priority 20), so that other processes do not delay a tick; the
summary records the scheduling it got. A loop that falls more than :data:`MAX_BEHIND` behind
its schedule (a stalled machine) sleeps 1 ms every 8 ticks while it catches up, so that a
real-time process never takes a core from the emulator or the peer for long.

The node writes ``trajectory.parquet`` (per tick: time, joint state, position and rate,
commanded and applied torques, the force, the peer position the step used (NaN: none, the
watchdog's safe mode) with its packet's sequence number and age, whether the link was up, the
tick's lateness, and the passivity observer's: the peer's input energy the step used (NaN: none
received), this side's input and output energies, the observed energy and the damper of the
time-domain passivity approach, which acts with ``controller.kind = "tdpa"``), ``scenario.toml``
and ``summary.json`` (status, tick lateness p50 / p99 / max, missed deadlines, packets sent and
received by outcome and the handshake's, watchdog trips, ticks with a too old packet, the ages
of the packets used, the run id, the scenario's digest, the driver, any joint-limit breach and
the sampled loop's certificate at the node's rate, with whether ``--uncertified`` let it run).
"""

from __future__ import annotations

import gc
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bilateral.analysis.stability import certified_delay
from bilateral.io.records import lateness_summary, side_columns, write_side_record
from bilateral.live import packets as pk
from bilateral.live.handshake import handshake, scenario_digest
from bilateral.live.link import LinkSettings, PeerLink
from bilateral.live.preflight import check_certified, check_record_memory, check_tick_rate
from bilateral.live.side import Side, check_live_controller

__all__ = ["NodeConfig", "incoming_delay", "release_realtime", "request_realtime",
           "run_node"]

SPIN = 2e-4  # s before a tick spent spinning instead of sleeping (the sleep's granularity)
MAX_BEHIND = 0.02  # s behind schedule after which the loop yields the core now and then as it catches up
YIELD = 1e-3  # s slept every YIELD_EVERY ticks while behind (at most 1/8 of the core at 1 kHz)
YIELD_EVERY = 8


@dataclass(frozen=True)
class NodeConfig:
    """One node's settings: its side, addresses, key, output folder, tick rate [Hz],
    duration [s], link timeout [s], the longest wait for the peer at the start [s], whether to
    ask the kernel for real-time scheduling (``SCHED_FIFO``) during the loop, and the largest
    packet age acted on [s] (None: the certified one-way delay, plus one tick and
    ``link_timeout``: on loopback with the emulator on two loaded cores packets arrive 1.1 ms
    older than the profile's delay at p50, 2.3-6 ms at p99, so a limit of one tick above the
    certified delay drops the coupling on every delay peak and the tracking is lost (72 mm off
    the offline twin in 4 s of paper-s1). The tolerance is outside the certificate: the summary
    counts the ticks that used a packet older than the certified delay, and ``max_age`` sets the
    limit itself, e.g. to the certified delay exactly)."""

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
    max_age: float | None = None
    driver: str | None = None  # the robot driver's kind (None: the scenario's [local|remote.driver])
    uncertified: bool = False  # run even when the sampled loop is not certified at ``rate`` (the record says so)

    def link_settings(self, sc) -> LinkSettings:
        """The link's settings, ``max_age`` resolved for scenario ``sc``."""
        max_age = (self.max_age if self.max_age is not None
                   else incoming_delay(sc, self.which) + 1.0 / self.rate + self.link_timeout)
        return LinkSettings(self.which, self.bind, self.peer, self.key, self.link_timeout, max_age)


def incoming_delay(sc, which: str) -> float:
    """The largest delay [s] the certificate covers on the direction into side ``which`` (the
    remote side receives through the forward channel, the local through the backward one)."""
    return certified_delay(sc.forward if which == "remote" else sc.backward, sc.duration).maximum


def run_node(sc, cfg: NodeConfig) -> dict:
    """Run one node to the end; returns its summary (also written to ``cfg.out``). Raises
    :class:`bilateral.live.preflight.TickRateError` (rate, duration),
    :class:`bilateral.live.preflight.NotCertifiedError` (the sampled loop at ``cfg.rate`` is not
    certified and ``cfg.uncertified`` is not set), :class:`LinkError` (address, peer) before
    moving, KeyboardInterrupt when stopped during the handshake."""
    from bilateral.io.results import check_output_dir

    check_output_dir(Path(cfg.out))  # refused before the run, not after it
    warnings_ = check_tick_rate(sc, cfg.rate)
    check_live_controller(sc)  # a scheme no node runs is refused as such, before its certificate
    certificate = check_certified(sc, cfg.rate, cfg.uncertified)
    if certificate["run_uncertified"]:
        warnings_.append(f"--uncertified: the sampled loop at {cfg.rate:g} Hz is not certified "
                         f"({', '.join(certificate['failing'])} fail(s))")
    ticks = round(cfg.duration * cfg.rate)
    driver = node_driver(sc, cfg)
    side = Side(sc, cfg.which, cfg.rate, driver=driver)
    width = side.record_width
    check_record_memory(ticks, width, cfg.duration, cfg.rate)
    record = np.full((ticks + 1, width), np.nan)  # every page touched now
    for w in warnings_:
        print(f"bilateral node: warning: {w}", file=sys.stderr, flush=True)
    # until the first packet arrives the peer holds its initial position, as offline (every
    # signal holds its initial value before t = 0); the watchdog waits for the longest delay
    peer_start = Side(sc, "remote" if cfg.which == "local" else "local", cfg.rate).robot.X.copy()
    settings = cfg.link_settings(sc)
    stop = {"now": False}

    def _stop(signum, frame):
        stop["now"] = True

    link = PeerLink(settings)  # an address that cannot be bound is refused before the handlers change
    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        started = handshake(link, sc, cfg.rate, cfg.handshake_timeout, lambda: stop["now"])
        link.begin(started.run_id, started.hello_id, started.start, started.start + incoming_delay(sc, cfg.which))
        # no garbage collection inside the real-time loop (a full collection of the loaded
        # modules stalls a tick by tens of ms); the loop allocates little and it runs after.
        # The collector is left as found: enabled or not, a caller's frozen objects frozen
        was_enabled, froze = gc.isenabled(), gc.get_freeze_count() == 0
        if froze:
            gc.freeze()
        gc.disable()
        scheduling = request_realtime(cfg.realtime)
        try:
            limits = JointLimits.of(sc, cfg.which)
            rows, columns, status, message, hold_ticks = _loop(side, link, cfg, started.start, stop, peer_start,
                                                               sc.task_axes, limits, record)
        finally:
            if was_enabled:
                gc.enable()
            if froze:
                gc.unfreeze()
            release_realtime(scheduling)
        summary = _write(sc, cfg, columns, rows, link, 1.0 / cfg.rate, status, message, warnings_, scheduling[0],
                         driver, limits, certificate, hold_ticks)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        link.close()
    return summary


STOP_RAMP = 0.05  # s: the torque's ramp to zero when a node is stopped by a signal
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


def node_driver(sc, cfg: NodeConfig):
    """The robot driver of a node: ``cfg.driver`` when given, else the scenario's
    ``[local.driver]`` / ``[remote.driver]`` with its options (:func:`bilateral.live.drivers.make_driver`)."""
    from bilateral.live.drivers import make_driver

    spec = (sc.remote if cfg.which == "remote" else sc.local).driver
    kind = cfg.driver or spec.kind
    return make_driver(sc, cfg.which, cfg.rate, kind, **(spec.options() if kind == spec.kind else {}))


@dataclass
class JointLimits:
    """The joint position limits [rad] and rate limits [rad/s] a remote node watches (its URDF's;
    none for a planar chain or a local side), and the first breach: from it on the side runs
    uncoupled (its damping and gravity compensation hold the robot) to the end of the run."""

    lower: np.ndarray | None
    upper: np.ndarray | None
    rate: np.ndarray | None = None
    breach: dict | None = None

    @classmethod
    def of(cls, sc, which: str) -> JointLimits:
        spec = sc.remote if which == "remote" else sc.local
        if which != "remote" or spec.model != "urdf":
            return cls(None, None)
        chain = spec.chain()
        lower, upper = chain.position_limits
        rate = np.asarray(chain.velocity_limits, dtype=float)
        rate = np.where(rate > 0.0, rate, np.inf)  # a URDF without a velocity limit: none
        return cls(np.asarray(lower, dtype=float), np.asarray(upper, dtype=float), rate)

    def check(self, t: float, q: np.ndarray, qd: np.ndarray | None = None) -> bool:
        """Whether the robot is held; records the first joint outside its position limits or
        faster than its rate limit."""
        if self.breach is None and self.lower is not None and self.upper is not None:
            out = np.flatnonzero((q < self.lower) | (q > self.upper))
            if out.size:
                j = int(out[0])
                self.breach = {"t": float(t), "joint": j + 1, "q": float(q[j]),
                               "limits": [float(self.lower[j]), float(self.upper[j])]}
            elif qd is not None and self.rate is not None:
                fast = np.flatnonzero(np.abs(qd) > self.rate)
                if fast.size:
                    j = int(fast[0])
                    self.breach = {"t": float(t), "joint": j + 1, "qd": float(qd[j]), "rate_limit": float(self.rate[j])}
        return self.breach is not None


def _loop(side: Side, link: PeerLink, cfg: NodeConfig, t_start: float, stop: dict,
          peer_start: np.ndarray, axes: tuple[str, ...], limits: JointLimits, rows: np.ndarray) -> tuple:
    """The real-time loop to the end of the run, writing one row of ``rows`` (allocated, and
    touched, before the handshake: a large record allocated here made the first ticks late by
    up to 0.2 s) per tick."""
    h = 1.0 / cfg.rate
    ticks = rows.shape[0] - 1
    n = side.n
    columns = side_columns(cfg.which, n, axes)
    status, message = "finished", f"ran {cfg.duration:g} s"
    k = hold_ticks = 0
    # a robot that paces the loop (a Franka arm: each write waits for its next cycle) sets the
    # ticks itself; the schedule is then the robot's (franky-sim runs slower than real time), and
    # a tick's lateness is the loop's own time over it: its wall time less the wait for the robot
    paced = getattr(side.driver, "paced_by_robot", False)
    previous = math.nan
    while time.monotonic() < t_start - SPIN:
        time.sleep(min(0.01, max(0.0, t_start - SPIN - time.monotonic())))
    for k in range(ticks + 1):
        target = t_start + k * h
        while not paced and (now := time.monotonic()) < target:
            if target - now > SPIN:
                time.sleep(target - now - SPIN)
        now = time.monotonic()
        if paced:
            lateness = 0.0 if k == 0 else max(0.0, now - previous - getattr(side.driver, "last_wait", 0.0))
            previous = now
        else:
            lateness = now - target
        if not paced and lateness > MAX_BEHIND and k % YIELD_EVERY == 0:
            time.sleep(YIELD)  # behind: leave the core to the others now and then while catching up
        link_ok = link.poll(now)
        peer = link.peer_position(peer_start)
        newest = link.newest
        peer_energy = link.peer_energy()
        seq, age = (newest.seq, link.age) if link_ok and newest is not None else (np.nan, np.nan)
        # the peer position the step uses (bilateral replay reads it); the passivity observer
        # (TDPA): the peer's input energy the step uses (None: its initial one, nothing received),
        # then this side's energies and damper after the previous tick
        side.write_row(rows[k], peer=peer, peer_seq=seq, peer_age=age, link_up=link_ok, lateness=lateness,
                       peer_energy=peer_energy, contact_force=getattr(side.driver, "contact_force", np.nan))
        if not np.all(np.isfinite(side.y)):
            status, message = "diverged", f"the state stopped being finite at t = {side.t:.6g} s"
            break
        # stamped with the tick's time on the shared clock; a robot-paced node (slower than its
        # schedule) with the time the packet leaves, so that its age at the peer is the network's
        link.send(pk.DATA, time.monotonic() - t_start if paced else side.t, side.robot.X, side.robot.Xdot,
                  side.energy_in)
        if k == ticks:
            break
        if stop["now"]:
            status, message = "interrupted", f"stopped by a signal at t = {side.t:.6g} s"
            break
        if link.peer_gone:
            status, message = "peer_stopped", f"the peer said bye at t = {side.t:.6g} s"
            break
        if limits.check(side.t, side.y[:n], side.y[n:]):
            peer = None  # held: a joint left its limits, the law stops (damping and gravity compensation)
        elif getattr(side.driver, "holding", False):
            peer = None  # the link-down path after a robot's reflex: damping only, for a while
            hold_ticks += 1
        side.step(peer, peer_energy)
        error = getattr(side.driver, "error", None)
        if error is not None:  # the robot's control ended (a reflex, a lost connection)
            status, message = "robot_error", f"the robot stopped at t = {side.t:.6g} s: {error}"
            break
    if hasattr(side.driver, "stop"):
        side.driver.stop()  # the torque ramped to zero within the robot's rate limit
    elif status == "interrupted":  # stopped by a signal: the held torque ramped to zero over 50 ms
        tau = np.array(side.robot.tau)
        ramp = max(1, round(STOP_RAMP * cfg.rate))
        for k in range(1, ramp + 1):
            side.driver.write(tau * (1.0 - k / ramp))
    for _ in range(3):
        link.send(pk.BYE, side.t)
    return rows[:k + 1], columns, status, message, hold_ticks


def _write(sc, cfg: NodeConfig, columns, rows, link: PeerLink, h: float, status: str, message: str,
           warnings_: list[str], scheduling: str, driver, limits: JointLimits, certificate: dict,
           hold_ticks: int) -> dict:
    from bilateral.io.results import atomic_folder
    from bilateral.io.writers import write_scenario

    side = cfg.which
    late = rows[:, columns.index(f"{side}_lateness")]
    ages = rows[:, columns.index(f"{side}_peer_age")]
    ages = ages[np.isfinite(ages)]
    certified = incoming_delay(sc, cfg.which)
    summary = {
        "side": cfg.which, "scenario": sc.name, "task_axes": list(sc.task_axes), "status": status,
        "message": message, "rate": cfg.rate,
        "ticks": int(rows.shape[0]), "t_final": float(rows[-1, 0]),
        "lateness_kind": ("the loop's own time per tick: its wall time less the wait for the robot's cycle (the robot "
                          "paces the loop)" if getattr(driver, "paced_by_robot", False)
                          else "behind the tick's time on the monotonic clock"),
        **lateness_summary(late, h),
        "packets": link.counts(),
        "watchdog_trips": link.trips, "link_up_fraction": float(np.mean(rows[:, columns.index(f"{side}_link_up")])),
        "link_timeout": cfg.link_timeout, "max_age": link.settings.max_age, "too_old_ticks": link.too_old_ticks,
        "certified_delay": certified, "beyond_certified_ticks": int(np.sum(ages > certified)),
        "peer_age": ({"p50": float(np.percentile(ages, 50)), "p99": float(np.percentile(ages, 99)),
                      "max": float(ages.max())} if ages.size else None),
        "peer_said_bye": link.peer_gone, "run_id": link.run_id.hex() if link.run_id else None,
        "scenario_digest": scenario_digest(sc).hex(), "warnings": warnings_, "scheduling": scheduling,
        "driver": driver.info(), "joint_limit_breach": limits.breach, "robot_hold_ticks": hold_ticks,
        "certificate": certificate,
    }
    with atomic_folder(cfg.out) as folder:
        write_side_record(folder, side, {c: rows[:, i] for i, c in enumerate(columns)}, summary)
        write_scenario(sc, folder / "scenario.toml")
    return summary
