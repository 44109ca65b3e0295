"""The operator's console loop: the two compiled sides of the live work, coupled through a delay
line in one process, with the operator force coming from a person instead of a profile.

Each tick of ``h = 1 / rate`` [s] (deterministic: no clock here; :mod:`bilateral.console.realtime`
paces it):

1. both sides' positions at ``t`` are stored in the delay line (rings of the last
   :data:`HISTORY` seconds of ticks);
2. each side gets the other's position through its delay (eq. 4): the local side
   ``X_r(t - d_r(t))``, the remote side ``X_l(t - d_l(t))``, linearly interpolated between
   ticks (before ``t = 0``: the initial position); the console's delays are sinusoids
   ``d(t) = offset + amplitude sin(frequency t)`` [s] (the scenario's when it has sinusoids or
   constants, else its bounds' middle and half range), changed live by the page;
3. the operator force: a virtual spring-damper between the local end effector and the point the
   person drags (:class:`VirtualCoupling`: ``F = k (target - X_l) - c Xdot_l``, its norm capped at
   ``max_force``; zero when nobody drags), held over the tick;
4. each :class:`bilateral.live.side.Side` steps once (eq. 7, saturation, its robot over the tick).

:meth:`ConsoleLoop.frame` is what the page draws (both robots, the remote as the operator sees it
-- its configuration ``d_r`` ago -- the force, the signals and V); :meth:`ConsoleLoop.record_to`
writes the recorded ticks as a pair of live-node records (``local/`` and ``remote/``, each with
``trajectory.parquet``, ``summary.json`` and ``scenario.toml``), which ``bilateral report`` and
``bilateral replay`` read (in the one record schema of :mod:`bilateral.io.records`: the local
record carries the operator force of every tick, ``operator_fx``/``operator_fy``, each record the
peer positions its side used and a ``scenario.toml`` that
starts its robot in the state of the first recorded tick, so a replay reproduces the run to
round-off however late the recording began).
"""

from __future__ import annotations

import json
import math
import secrets
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bilateral.config.scenario import Scenario
from bilateral.io.records import lateness_summary, side_columns, write_side_record
from bilateral.live.side import Side
from bilateral.model.shaping import ALL_SHAPING_CODES, shape, shape_integral

__all__ = ["HISTORY", "ConsoleLoop", "ConsoleSettings", "VirtualCoupling", "chain_points", "console_scenario",
           "scaled_gains", "starting_from"]

#: seconds of past ticks kept by the delay line (the largest delay the console allows is less)
HISTORY = 2.5
#: the largest delay offset + amplitude a page may set [s]
MAX_DELAY = 2.0
#: recorded ticks at most (10 minutes at 1 kHz); recording stops there
MAX_RECORD_TICKS = 600_000


@dataclass(frozen=True)
class VirtualCoupling:
    """The spring-damper through which the person's drag becomes a force on the local end
    effector: ``F = stiffness (target - X) - damping Xdot`` [N], its norm capped at ``max_force``.
    A spring to a point the hand holds plus a damper on the robot's velocity: bounded, and passive
    for a target at rest."""

    stiffness: float = 40.0  # N/m
    damping: float = 4.0  # N s/m
    max_force: float = 10.0  # N

    def force(self, target, X, Xdot) -> np.ndarray:
        F = self.stiffness * (np.asarray(target, dtype=float) - X) - self.damping * np.asarray(Xdot, dtype=float)
        norm = float(np.linalg.norm(F))
        return F * (self.max_force / norm) if norm > self.max_force else F


@dataclass(frozen=True)
class ConsoleSettings:
    """What the page may change while the loop runs: both delays' ``offset`` and ``amplitude``
    [s] (``frequency`` [rad/s] stays the scenario's), the gain ``phi`` [N/m] and the damping
    ``sigma_local``, ``sigma_remote`` [N m s/rad].

    Each gain is the *largest* entry of its vector: the scenario's per-axis ``phi`` and per-joint
    ``sigma`` keep their ratios and scale with it (:func:`scaled_gains`). A slider showing
    ``sigma_remote = 20`` on panda-wall runs its ``[20, 20, 15, 15, 2, 2, 1]``; moved to 10, it
    runs ``[10, 10, 7.5, 7.5, 1, 1, 0.5]``."""

    delay_offset: float
    delay_amplitude: float
    delay_frequency: float
    phi: float
    sigma_local: float
    sigma_remote: float


def starting_from(sc: Scenario, states: dict[str, np.ndarray]) -> Scenario:
    """``sc`` with the initial state of each robot in ``states`` (``{"local": [q, qd], ...}``
    [rad, rad/s]) as its ``q0``, ``qd0``: the scenario a record that began in that state replays
    (``bilateral replay`` starts each side from its scenario's initial state)."""
    changes: dict = {}
    for which, y in states.items():
        n = getattr(sc, which).dof
        y = np.asarray(y, dtype=float)
        if y.shape != (2 * n,):
            raise ValueError(f"{which} state of {y.size} values: expected q and qd, {2 * n} values")
        changes[f"{which}.q0"] = y[:n].tolist()
        changes[f"{which}.qd0"] = y[n:].tolist()
    return sc.with_changes(changes)


def _sinusoid_of(profile, horizon: float) -> tuple[float, float, float]:
    from bilateral.model import channel as ch

    if isinstance(profile, ch.SinusoidDelay):
        return profile.offset, abs(profile.amplitude), profile.frequency
    if isinstance(profile, ch.ConstantDelay):
        return profile.value, 0.0, 1.0
    b = profile.bounds(horizon)
    return 0.5 * (b.minimum + b.maximum), 0.5 * (b.maximum - b.minimum), 1.0


def scaled_gains(base, largest: float) -> list[float]:
    """The gain vector ``base`` scaled so that its largest entry is ``largest`` (the entries keep
    their ratios); ``base`` itself when ``largest`` is already its largest entry."""
    top = max(base)
    if largest == top:
        return [float(g) for g in base]
    return [float(g) * (largest / top) for g in base]


def chain_points(chain, q) -> list:
    """A robot's joints, base to tip, then its end effector [m] (2-D planar or 3-D URDF), as lists
    for a page."""
    return (chain.link_points(q) if hasattr(chain, "link_points") else chain.joint_points(q)).tolist()


def console_scenario(sc: Scenario, settings: ConsoleSettings | None = None) -> Scenario:
    """The scenario the console runs: its operator profiles replaced by constants (the console
    sets their value every tick), its delays by the console's sinusoids and, with ``settings``,
    its gains scaled to theirs (:func:`scaled_gains`: per-axis ``phi`` and per-joint ``sigma``
    keep the scenario's ratios; without ``settings`` they are the scenario's own). Planar or URDF
    robots (a 2-D or 3-D task space), the nP+D or P+D law."""
    from bilateral.live.side import check_live_controller

    check_live_controller(sc, ("npd", "pd"), "the console's delay line carries positions only; TDPA runs on two "
                                             "`bilateral node` processes, the wave scheme and joint-space P+d offline")
    changes: dict = {f"operator.{a}": {"kind": "constant", "value": 0.0} for a in ("x", "y", "z")[:sc.task_dim]}
    if settings is None:
        fo, fa, ff = _sinusoid_of(sc.forward, sc.duration)
        bo, ba, _ = _sinusoid_of(sc.backward, sc.duration)
        settings = ConsoleSettings(max(fo, bo), max(fa, ba), ff, max(sc.controller.phi),
                                   max(sc.controller.sigma_local), max(sc.controller.sigma_remote))
    for direction in ("forward", "backward"):
        changes[f"channel.{direction}"] = {"kind": "sinusoid", "offset": settings.delay_offset,
                                           "amplitude": settings.delay_amplitude,
                                           "frequency": settings.delay_frequency}
    c = sc.controller
    changes["controller.phi"] = scaled_gains(c.phi, settings.phi)
    changes["controller.sigma_local"] = scaled_gains(c.sigma_local, settings.sigma_local)
    changes["controller.sigma_remote"] = scaled_gains(c.sigma_remote, settings.sigma_remote)
    return sc.with_changes(changes)


def settings_of(sc: Scenario) -> ConsoleSettings:
    """The console settings a console scenario (:func:`console_scenario`) runs with: its delays
    and the largest entry of each gain vector."""
    f = sc.forward
    return ConsoleSettings(f.offset, abs(f.amplitude), f.frequency, max(sc.controller.phi),
                           max(sc.controller.sigma_local), max(sc.controller.sigma_remote))


class _History:
    """The last ``capacity`` ticks of a signal (rows of ``width``), read at any past time by
    linear interpolation between ticks."""

    def __init__(self, capacity: int, width: int, h: float, initial: np.ndarray) -> None:
        self.data = np.zeros((capacity, width))
        self.capacity, self.h = capacity, h
        self.initial = np.array(initial, dtype=float)
        self.count = 0  # ticks stored; tick k lives in row k % capacity

    def push(self, row) -> None:
        self.data[self.count % self.capacity] = row
        self.count += 1

    def at(self, t: float) -> np.ndarray:
        """The signal at time ``t`` [s] (``t`` within the kept window; before 0: the initial row)."""
        if t <= 0.0:
            return self.initial.copy()
        f = t / self.h
        k0 = min(math.floor(f), self.count - 1)
        k1 = min(k0 + 1, self.count - 1)
        k0 = max(k0, self.count - self.capacity)
        a = f - k0 if k1 > k0 else 0.0
        r0, r1 = self.data[k0 % self.capacity], self.data[k1 % self.capacity]
        return (1.0 - a) * r0 + a * r1

    def window(self, ticks: int) -> np.ndarray:
        """The last ``ticks`` rows, oldest first."""
        ticks = min(ticks, self.count, self.capacity)
        idx = np.arange(self.count - ticks, self.count) % self.capacity
        return self.data[idx]


class ConsoleLoop:
    """The closed loop with the operator at the console (see the module docstring).

    Parameters
    ----------
    sc : Scenario
        Planar robots; its operator profiles and delays are replaced (:func:`console_scenario`).
    rate : float
        Ticks per second [Hz].
    coupling : VirtualCoupling
        How a drag becomes a force.
    """

    def __init__(self, sc: Scenario, rate: float = 1000.0, coupling: VirtualCoupling | None = None) -> None:
        if not (isinstance(rate, (int, float)) and 50.0 <= rate <= 10_000.0):
            raise ValueError(f"rate = {rate!r}: expected ticks per second in [50, 10000]")
        self.original = sc
        self.rate, self.h = float(rate), 1.0 / float(rate)
        self.coupling = coupling or VirtualCoupling()
        self.sc = console_scenario(sc)
        self.settings = settings_of(self.sc)
        self.reset()
        self.warnings = self.damping_warnings()

    def damping_warnings(self) -> list[str]:
        """The digital controller's limit: the damping ``sigma (qdot - zeta)`` is held over a tick,
        which rings (the commanded torque alternates sign from tick to tick) when ``h lambda > 1``
        and is unstable when ``h lambda > 2``, ``lambda`` the largest eigenvalue of ``M^-1 Sigma``
        [1/s] (at the initial configuration). One message per robot where that happens."""
        out = []
        pairs = ((self.local, self.sc.controller.sigma_local), (self.remote, self.sc.controller.sigma_remote))
        for side, sigma in pairs:
            if side is None:  # a live pair's remote side runs in another process
                continue
            M = side.robot.M
            lam = float(np.max(np.linalg.eigvals(np.linalg.solve(M, np.diag(sigma))).real))
            if self.h * lam > 1.0:
                out.append(f"{side.which}: the fastest damping mode, {lam:.3g} 1/s, is faster than the "
                           f"{self.rate:g} Hz tick (h lambda = {self.h * lam:.2f} > 1): the held damping torque rings "
                           "from tick to tick" + (" and is unstable" if self.h * lam > 2 else "")
                           + "; raise --rate or lower sigma")
        return out

    # -- state ----------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the scenario's initial state (settings kept)."""
        self.local, self.remote = Side(self.sc, "local", self.rate), Side(self.sc, "remote", self.rate)
        self.k = 0
        self.z = z = self.sc.task_dim
        self.operator_force = np.zeros(z)
        self.target: np.ndarray | None = None
        cap = math.ceil(HISTORY * self.rate) + 2
        n_r = self.remote.n
        self._hist_l = _History(cap, 2 * z, self.h, np.r_[self.local.robot.X, self.local.robot.Xdot])
        self._hist_r = _History(cap, 2 * z + n_r, self.h, np.r_[self.remote.robot.X, self.remote.robot.Xdot,
                                                                   self.remote.y[:n_r]])
        self._power = _History(cap, 2, self.h, np.zeros(2))  # Xdot^T Phi P(Xdot) per side, for V4
        self.v2 = 0.0  # -int qdot^T tau_e dt (eq. 16 without its constant)
        self.last_peers = (self.remote.robot.X.copy(), self.local.robot.X.copy())
        self.delays = (self.settings.delay_offset, self.settings.delay_offset)
        self._record: list[np.ndarray] | None = None

    @property
    def t(self) -> float:
        return self.k * self.h

    def delay(self, t: float) -> float:
        """The console's delay ``d(t)`` [s], both directions."""
        s = self.settings
        return max(0.0, s.delay_offset + s.delay_amplitude * math.sin(s.delay_frequency * t))

    def apply(self, settings: ConsoleSettings) -> Scenario:
        """Take new settings from the next tick on; returns the scenario they describe (for its
        certificate)."""
        if not (0.0 <= settings.delay_amplitude <= settings.delay_offset
                and settings.delay_offset + settings.delay_amplitude <= MAX_DELAY):
            raise ValueError(f"delay offset {settings.delay_offset} s, amplitude {settings.delay_amplitude} s: "
                             f"expected 0 <= amplitude <= offset and offset + amplitude <= {MAX_DELAY} s")
        sc = console_scenario(self.original, settings)  # validated like a scenario file
        self.settings, self.sc = settings, sc
        c = sc.controller
        for side, sigma in ((self.local, c.sigma_local), (self.remote, c.sigma_remote)):
            side.set_gains(phi=c.phi, sigma=sigma)
        self.warnings = self.damping_warnings()
        return sc

    # -- one tick ---------------------------------------------------------------------
    def tick(self, target=None) -> None:
        """Advance one tick with the person dragging towards ``target`` [m] (None: not dragging).

        Raises
        ------
        ValueError
            If ``target`` does not have one coordinate per task axis; nothing has changed then.
        """
        z = self.z
        if target is not None:
            target = np.asarray(target, dtype=float)
            if target.shape != (z,):
                raise ValueError(f"target {target.tolist()}: expected {z} coordinates [m] (the scene's task space "
                                 f"is {z}-D)")
        t = self.t
        L, R = self.local.robot, self.remote.robot
        self._hist_l.push(np.r_[L.X, L.Xdot])
        self._hist_r.push(np.r_[R.X, R.Xdot, self.remote.y[:self.remote.n]])
        d = self.delay(t)  # the same profile both ways
        self.delays = (d, d)
        peer_for_local = self._hist_r.at(t - d)[:z]
        peer_for_remote = self._hist_l.at(t - d)[:z]
        self.target = target
        F = np.zeros(z) if self.target is None else self.coupling.force(self.target, L.X, L.Xdot)
        self.operator_force = F
        self.local.set_operator_force(F)
        # V's integrals, by the rectangle rule over the tick (eqs. 16, 18)
        kind, b, phi = self.sc.controller.shaping, self.sc.controller.b, np.asarray(self.sc.controller.phi)
        w = self.sc.controller.width
        self.v2 -= (float(L.Xdot @ F) + float(R.Xdot @ self.remote.F)) * self.h
        self._power.push([float(L.Xdot @ (phi * shape(kind, b, L.Xdot, w))),
                          float(R.Xdot @ (phi * shape(kind, b, R.Xdot, w)))])
        if self._record is not None and len(self._record) < MAX_RECORD_TICKS:
            self._record.append(self._row(peer_for_local, peer_for_remote))
        self.last_peers = (peer_for_local, peer_for_remote)
        self.local.step(peer_for_local)
        self.remote.step(peer_for_remote)
        self.k += 1

    # -- what the page shows ----------------------------------------------------------
    def lyapunov(self) -> float:
        """V = V1 + V2 + V3 + V4 (eqs. 15-18) now [J]: V1 from the sides' mass matrices and
        ``phi = qdot - zeta``, V2 and V4 by the rectangle rule over the ticks (V4 with the
        current ``d_max = offset + amplitude``), V3 in closed form; V3 and V4 with the per-axis
        gains ``Phi`` the loop runs."""
        code, b, phi = ALL_SHAPING_CODES[self.sc.controller.shaping], self.sc.controller.b, self.sc.controller.phi
        v1 = 0.0
        for side in (self.local, self.remote):
            r = side.robot
            qd = side.y[side.n:]
            vphi = qd - (r.zeta if side.is_remote else 0.0)
            v1 += 0.5 * float(vphi @ r.M @ vphi)
        e = self.local.robot.X - self.remote.robot.X
        v3 = sum(p * shape_integral(code, b, float(x), self.sc.controller.width) for p, x in zip(phi, e, strict=True))
        dmax = self.settings.delay_offset + self.settings.delay_amplitude
        ticks = round(dmax * self.rate)
        v4 = 0.0
        if ticks > 0:
            w = self._power.window(ticks)  # oldest first: eta = t - (m - i) h
            m = w.shape[0]
            weight = (np.arange(m) + 1.0) * self.h  # eta - (t - d_max), for the window's ticks
            v4 = 2.0 * float(np.sum(weight[:, None] * w)) * self.h
        return v1 + self.v2 + v3 + v4

    def frame(self) -> dict:
        """A snapshot for the page: SI units, lists of floats."""
        L, R = self.local.robot, self.remote.robot
        lchain, rchain = self.sc.local.chain(), self.sc.remote.chain()
        z = self.z

        points = chain_points
        d_r = self.delays[1]
        now = np.r_[R.X, R.Xdot, self.remote.y[:self.remote.n]]
        seen = self._hist_r.at(self.t - d_r) if self._hist_r.count else now
        q_seen = seen[2 * z:]
        wall = self.sc.environment
        return {
            "t": self.t,
            "dim": z,
            "local": {"points": points(lchain, self.local.y[:self.local.n]), "X": L.X.tolist(),
                      "tau_cmd": L.tau_cmd.tolist(), "tau": L.tau.tolist(),
                      "limit": list(self.sc.local.torque_limit)},
            "remote": {"points": points(rchain, self.remote.y[:self.remote.n]), "X": R.X.tolist(),
                       "seen_points": points(rchain, q_seen), "seen_X": seen[:z].tolist(),
                       "tau_cmd": R.tau_cmd.tolist(), "tau": R.tau.tolist(),
                       "limit": list(self.sc.remote.torque_limit)},
            "operator_force": self.operator_force.tolist(),
            "target": None if self.target is None else self.target.tolist(),
            "error": float(np.linalg.norm(L.X - R.X)),
            "delays": list(self.delays),
            "wall_force": float(np.linalg.norm(self.remote.F)) if wall is not None else 0.0,
            "wall": None if wall is None else {"position": wall.position, "normal": list(wall.normal)},
            "V": self.lyapunov(),
            "warnings": getattr(self, "warnings", []),
        }

    # -- recording --------------------------------------------------------------------
    def start_recording(self) -> None:
        self._record = []

    @property
    def recording(self) -> bool:
        return self._record is not None

    def _row(self, peer_l, peer_r) -> np.ndarray:
        """One recorded tick: the local side's row of its record, then the remote side's (each in
        the record schema's layout, :data:`bilateral.io.records.SIDE_ROW`). The local robot's
        force is the page's, held from this tick; each side's packet is the tick's own (its
        sequence number the tick's), aged by the delay it went through."""
        L, R = self.local, self.remote
        row = np.empty(L.record_width + R.record_width)
        k = float(len(self._record or ()))
        L.write_row(row[:L.record_width], peer=peer_l, force=self.operator_force, peer_seq=k,
                    peer_age=self.delays[1])
        R.write_row(row[L.record_width:], peer=peer_r, peer_seq=k, peer_age=self.delays[0])
        return row

    def stop_recording(self) -> np.ndarray | None:
        """The recorded ticks (rows of :meth:`_row`), recording stopped."""
        rows, self._record = self._record, None
        return None if not rows else np.array(rows)

    def split_record(self, rows: np.ndarray, lateness: np.ndarray | None = None) -> dict[str, dict[str, np.ndarray]]:
        """Recorded ``rows`` as the two side records' columns (``{"local": {"t": ..., "local_x":
        ..., "operator_fx": ...}, "remote": {...}}``; :func:`bilateral.io.records.side_columns`),
        with each tick's ``lateness`` [s] (the real-time pacing's; default 0)."""
        ticks = rows.shape[0]
        late = np.zeros(ticks) if lateness is None else np.asarray(lateness, dtype=float)[:ticks]
        out, start = {}, 0
        for side in (self.local, self.remote):
            names = side_columns(side.which, side.n, self.sc.task_axes)
            block = rows[:, start:start + side.record_width]
            out[side.which] = {c: block[:, i] for i, c in enumerate(names)}
            out[side.which][f"{side.which}_lateness"] = late
            start += side.record_width
        return out

    def record_to(self, rows: np.ndarray, out: Path, lateness: np.ndarray | None = None) -> Path:
        """Write recorded ``rows`` as a pair of live-node records under ``out`` (``local/``,
        ``remote/``: ``trajectory.parquet``, ``summary.json``, ``scenario.toml``) and a
        ``console.json``; returns ``out``. Both summaries carry one fresh ``run_id`` (32 hex
        digits), by which ``bilateral report`` and ``bilateral replay`` know them for one run.
        Each side's ``scenario.toml`` is the console scenario with that robot's ``q0``, ``qd0``
        the state of the first recorded tick (:func:`starting_from`), so a record begun at any
        time replays from its own start."""
        from bilateral.io.results import atomic_folder
        from bilateral.io.writers import write_scenario

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        run_id = secrets.token_hex(16)  # the pair's two records are one run (bilateral report/replay check it)
        ticks = rows.shape[0]
        records = self.split_record(rows, lateness)
        for side in (self.local, self.remote):
            cols = records[side.which]
            late = cols[f"{side.which}_lateness"]
            summary = {"side": side.which, "scenario": self.original.name, "task_axes": list(self.sc.task_axes),
                       "rate": self.rate, "ticks": int(ticks), "t_final": float(rows[-1, 0]), "operator": "console",
                       **lateness_summary(late, self.h), "watchdog_trips": 0, "link_up_fraction": 1.0,
                       "packets": None, "peer_said_bye": False, "run_id": run_id}
            y0 = np.r_[[cols[f"{side.which}_q{i + 1}"][0] for i in range(side.n)],
                       [cols[f"{side.which}_qd{i + 1}"][0] for i in range(side.n)]]
            with atomic_folder(out / side.which) as folder:
                write_side_record(folder, side.which, cols, summary)
                write_scenario(starting_from(self.sc, {side.which: y0}), folder / "scenario.toml")
        (out / "console.json").write_text(json.dumps({"scenario": self.original.name, "rate": self.rate,
                                                       "run_id": run_id,
                                                       "ticks": int(ticks), "settings": self.settings.__dict__,
                                                       "coupling": self.coupling.__dict__}, indent=2) + "\n")
        return out


def with_settings(settings: ConsoleSettings, **changes) -> ConsoleSettings:
    """``settings`` with some fields changed."""
    return replace(settings, **changes)
