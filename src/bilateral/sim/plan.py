"""Compiling a Scenario into a Plan: flat arrays and integer codes for the compiled core.

Also chooses the default step. The closed loop is mildly stiff: the joint-damping mode
``eig(M^{-1} Sigma)`` reaches ~1.4e3 1/s on the paper's remote arm and a wall adds an
undamped mode ``omega = sqrt(k n^T J M^{-1} J^T n)``. Classical RK4 is stable for real
eigenvalues with ``h lambda <= 2.785`` and imaginary ones with ``h omega <= 2.828``; the
default step keeps a safety factor below both (``STEP_SAFETY``), resolves the wall
oscillation (``CONTACT_PHASE_PER_STEP``) and is then shortened so
that every force breakpoint and every output time falls on a step boundary.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from bilateral import _core
from bilateral.config.declarations import SOLVER_METHODS
from bilateral.config.scenario import Scenario, ScenarioError
from bilateral.config.specs import PdJointSpec
from bilateral.model import forces as fo
from bilateral.model.controllers import UnknownControllerError
from bilateral.model.controllers.baselines import controller_code, encode_controller
from bilateral.model.shaping import ALL_SHAPING_CODES, shape_integral
from bilateral.model.subtask import SUBTASK_CODES, quadratic_cost_matrices
from bilateral.sim.layout import STATE

__all__ = ["Plan", "StepWarning", "compile_plan", "damping_rates", "default_step", "fastest_modes", "step_reason"]

RK4_REAL_LIMIT = 2.785
RK4_IMAG_LIMIT = 2.828
STEP_SAFETY = 0.65
CONTACT_PHASE_PER_STEP = 0.25  # rad of the wall oscillation per step (accuracy)
WORKSPACE_SAMPLES = 4096


class StepWarning(UserWarning):
    """A user-set step is beyond the stability limit of the integrator."""


@dataclass(frozen=True)
class Modes:
    """Fastest linear modes over the workspace: damping rate [1/s], contact frequency [rad/s]."""

    damping_rate: float
    contact_frequency: float
    damping_robot: str = ""  # "local" or "remote": whose damping mode is the fastest

    def stability_limit(self) -> float:
        """Largest RK4 step [s] that is stable on both modes."""
        lim = RK4_REAL_LIMIT / self.damping_rate
        if self.contact_frequency > 0:
            lim = min(lim, RK4_IMAG_LIMIT / self.contact_frequency)
        return lim


def _mass_and_jacobians(geometry, qs, Ms, Js):
    """``M(q)`` [kg m^2] and ``J(q)`` [m/rad] of a planar chain (``geometry`` as
    :func:`bilateral.model.robots.planar.planar_terms`) for every row of ``qs`` (samples x n) [rad],
    written into ``Ms`` (samples x n x n) and ``Js`` (samples x 2 x n): one batched call of the
    compiled core (``bilateral._core.planar_terms``, at rest and without gravity)."""
    qs = np.ascontiguousarray(qs, dtype=np.float64)
    M, _, _, _, J, _ = _core.planar_terms(np.ascontiguousarray(geometry, dtype=np.float64), 0.0, qs,
                                          np.zeros_like(qs))
    Ms[...] = M
    Js[...] = J


def fastest_modes(sc: Scenario, samples: int = WORKSPACE_SAMPLES) -> Modes:
    """``max_q max eig(M^{-1} Sigma)`` over both robots and the wall's ``omega`` (sampled
    workspace, seeded, plus the initial configurations and the stretched poses). Cached on the
    parameters it depends on (sweeps vary other fields most of the time)."""
    return _fastest_modes(sc.local, sc.remote, sc.controller.sigma_local, sc.controller.sigma_remote,
                          sc.environment, samples)


def damping_rates(sc: Scenario, samples: int = WORKSPACE_SAMPLES) -> dict[str, float]:
    """``max_q max eig(M_k^{-1} Sigma_k)`` [1/s] of each robot ``k`` (``"local"``, ``"remote"``)
    over the same sampled workspace as :func:`fastest_modes` (whose ``damping_rate`` is the
    larger of the two): a sampled maximum, not a proven bound."""
    rl, rr = _damping_rates(sc.local, sc.remote, sc.controller.sigma_local, sc.controller.sigma_remote, samples)
    return {"local": rl, "remote": rr}


def _robot_workspace(spec, sigma, rng, samples: int):
    """One robot's sampled workspace (drawn from ``rng``, plus its initial configuration and the
    stretched or mid-range pose): its largest ``eig(M^{-1} Sigma)`` [1/s], ``M^{-1}`` and ``J`` at
    every sample."""
    chain = spec.chain()
    n = chain.dof
    if spec.model == "urdf":
        # inside the joint limits, through Pinocchio (a few microseconds per sample)
        lower, upper = chain.position_limits
        qs = rng.uniform(lower, upper, (samples, n))
        qs[0] = spec.q0
        qs[1] = 0.5 * (lower + upper)
        Ms = np.empty((samples, n, n))
        Js = np.empty((samples, chain.task_dim, n))
        zero = np.zeros(n)
        data = chain.create_data()  # this computation's own Pinocchio buffers
        for k in range(samples):
            Ms[k], _, _, _, Js[k], _ = chain.terms(qs[k], zero, data=data)
    else:
        qs = rng.uniform(-np.pi, np.pi, (samples, n))
        qs[0] = spec.q0
        qs[1] = 0.0
        Ms = np.empty((samples, n, n))
        Js = np.empty((samples, 2, n))
        _mass_and_jacobians(chain.geometry, qs, Ms, Js)
    Minv = np.linalg.inv(Ms)
    s_half = np.sqrt(np.asarray(sigma, dtype=float))
    # eig(M^{-1} Sigma) = eig(S^{1/2} M^{-1} S^{1/2}), symmetric
    sym = s_half[None, :, None] * Minv * s_half[None, None, :]
    return float(np.linalg.eigvalsh(sym)[:, -1].max()), Minv, Js


@functools.lru_cache(maxsize=256)
def _damping_rates(local, remote, sigma_local, sigma_remote, samples: int) -> tuple[float, float]:
    rng = np.random.default_rng(12345)  # the same draws, in the same order, as _fastest_modes
    rl = _robot_workspace(local, sigma_local, rng, samples)[0]
    rr = _robot_workspace(remote, sigma_remote, rng, samples)[0]
    return rl, rr


@functools.lru_cache(maxsize=256)
def _fastest_modes(local, remote, sigma_local, sigma_remote, environment, samples: int) -> Modes:
    rng = np.random.default_rng(12345)
    rate = 0.0
    omega = 0.0
    fastest = ""
    for spec, sigma, is_remote in ((local, sigma_local, False), (remote, sigma_remote, True)):
        robot_rate, Minv, Js = _robot_workspace(spec, sigma, rng, samples)
        if robot_rate > rate:
            rate, fastest = robot_rate, ("remote" if is_remote else "local")
        if is_remote and environment is not None:
            nrm = np.asarray(environment.normal, dtype=float)
            nrm = nrm / np.linalg.norm(nrm)
            Jn = np.einsum("j,kji->ki", nrm, Js)
            inv_mass = np.einsum("ki,kij,kj->k", Jn, Minv, Jn)
            omega = max(omega, float(np.sqrt(environment.stiffness * inv_mass.max())))
    return Modes(rate, omega, fastest)


def default_step(sc: Scenario, modes: Modes | None = None) -> float:
    """The default RK4 step [s]: ``STEP_SAFETY`` times the stability limit, at most
    ``CONTACT_PHASE_PER_STEP / omega`` on a wall mode (accuracy) and ``record_every``,
    shortened to divide ``record_every``."""
    modes = modes or fastest_modes(sc)
    h = min(STEP_SAFETY * modes.stability_limit(), sc.solver.record_every)
    if modes.contact_frequency > 0:
        h = min(h, CONTACT_PHASE_PER_STEP / modes.contact_frequency)
    per = math.ceil(sc.solver.record_every / h - 1e-9)
    return sc.solver.record_every / per


def step_reason(sc: Scenario, step: float, modes: Modes | None = None) -> str:
    """Why the step is what it is, in words: which limit binds (the RK4 stability of which
    robot's joint-damping mode ``eig(M^{-1} Sigma)``, the wall's contact mode, the output
    interval or the user's ``solver.step``)."""
    if sc.solver.step is not None:
        return f"solver.step = {sc.solver.step:g} s, as set"
    modes = modes or fastest_modes(sc)
    damping = STEP_SAFETY * RK4_REAL_LIMIT / modes.damping_rate
    contact = math.inf
    if modes.contact_frequency > 0:
        contact = min(STEP_SAFETY * RK4_IMAG_LIMIT, CONTACT_PHASE_PER_STEP) / modes.contact_frequency
    if sc.solver.record_every <= min(damping, contact):
        return f"solver.record_every = {sc.solver.record_every:g} s (the output interval)"
    if contact < damping:
        return (f"the wall's contact mode on the remote arm, omega = sqrt(k n^T J M^-1 J^T n) = "
                f"{modes.contact_frequency:.3g} rad/s ({CONTACT_PHASE_PER_STEP:g} rad per step)")
    return (f"RK4 stability on the {modes.damping_robot} arm's joint-damping mode, max eig(M^-1 Sigma) = "
            f"{modes.damping_rate:.3g} 1/s over the workspace (h lambda <= {STEP_SAFETY:g} x {RK4_REAL_LIMIT:g}); "
            "lower sigma or heavier links allow a longer step")


def breakpoints(sc: Scenario) -> list[float]:
    """Times [s] where a force profile is not smooth (in ``(0, duration)``)."""
    pts = set()
    for axis in sc.task_axes:
        pts |= set(sc.operator_force(axis).breakpoints())
    return sorted(p for p in pts if 0.0 < p < sc.duration)


def delay_breakpoints(sc: Scenario) -> list[float]:
    """Times [s] in ``(0, duration)`` where a delay profile's slope jumps (the points of a
    piecewise-linear profile or a trace)."""
    pts: set[float] = set()
    for profile in (sc.forward, sc.backward):
        points = getattr(profile, "points", None)
        if points is not None:
            pts |= {float(p[0]) for p in points}
    return sorted(p for p in pts if 0.0 < p < sc.duration)


def adaptive_knots(sc: Scenario) -> np.ndarray:
    """Where the adaptive method's steps must end (:mod:`bilateral.sim.rosenbrock`): the force
    and delay breakpoints, then the duration."""
    pts = sorted(set(breakpoints(sc)) | set(delay_breakpoints(sc)))
    return np.array([*pts, float(sc.duration)], dtype=float)


def time_grid(duration: float, step: float, record_every: float, extra_knots: list[float]):
    """Step boundaries: uniform steps of at most ``step`` between consecutive knots (output
    times and breakpoints). Returns ``(t_grid, record_index)``."""
    n_rec = math.floor(duration / record_every + 1e-9)
    rec_t = np.arange(n_rec + 1) * record_every
    knots = np.unique(np.concatenate([rec_t, np.asarray(extra_knots, dtype=float), [duration]]))
    tol = 1e-9 * max(duration, 1.0)
    keep = np.concatenate([[True], np.diff(knots) > tol])
    knots = knots[keep]
    gaps = np.diff(knots)
    counts = np.maximum(1, np.ceil(gaps / step - 1e-6)).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)])
    seg = np.repeat(np.arange(len(gaps)), counts)
    j = np.arange(starts[-1]) - starts[seg]
    grid = np.concatenate([knots[seg] + gaps[seg] * (j / counts[seg]), [knots[-1]]])
    # output rows at the knots that are output times
    knot_of_rec = np.searchsorted(knots, rec_t - tol)
    return grid, starts[knot_of_rec].astype(np.int64)


@dataclass(frozen=True)
class Plan:
    """Everything the compiled core reads, as flat arrays (:func:`bilateral.sim.core_structures.closed_loop`)."""

    t_grid: np.ndarray
    record_index: np.ndarray
    step: float
    step_limit: float
    y0: np.ndarray
    lgeom: np.ndarray
    lgrav: float
    lB: np.ndarray
    lsigma: np.ndarray
    rgeom: np.ndarray
    rgrav: float
    rB: np.ndarray
    rsigma: np.ndarray
    phi: np.ndarray
    shaping_code: int
    b: float
    width: float  # the shaping's width [m] (bilateral.model.shaping)
    ctrl: np.ndarray  # the controller's kind and parameters (bilateral.model.controllers.baselines.encode_controller)
    sub_code: int
    Q: np.ndarray
    cvec: np.ndarray
    sub_gain: float
    fwd_code: int
    fwd_params: np.ndarray
    bwd_code: int
    bwd_params: np.ndarray
    op_x: np.ndarray
    op_y: np.ndarray
    env_code: int
    env_params: np.ndarray
    dmax_fwd: float
    dmax_bwd: float
    rate_limit: float
    n: int
    m: int
    z: int = 2
    task_rows: tuple[int, ...] = (0, 1)
    ops: tuple[np.ndarray, ...] | None = None  # one encoded operator force per task axis, padded to 3
    step_reason: str = ""
    method: str = "rk4"
    rtol: float = 1e-6
    atol: float = 1e-8
    max_step: float = math.inf
    knots: np.ndarray | None = None  # "auto": breakpoints, then the duration
    record_times: np.ndarray | None = None  # "auto": output times [s]


def _initial_position(spec) -> np.ndarray:
    """End-effector position [m] of a robot at its initial joint angles."""
    q0 = np.asarray(spec.q0, dtype=float)
    return np.asarray(spec.chain().terms(q0, np.zeros_like(q0))[3], dtype=float)


def initial_coupling_energy(sc: Scenario) -> float:
    """The energy stored in the coupling between the robots at ``t = 0`` [J], where every delayed
    signal holds its initial value: ``sum_j phi_j int_0^{e_j(0)} P`` with ``e(0) = X_l(0) - X_r(0)``
    for the task-space laws (eq. 17's V3 at ``t = 0``), ``K |q_l(0) - q_r(0)|^2 / 2`` for joint-space
    P+d, 0 for the wave scheme (its channel and its remote PD start at rest). The two-port's
    energy ``E_ch`` starts there and each passivity observer gets half of it as its initial input
    energy (:mod:`bilateral.model.controllers.baselines`).

    Raises
    ------
    bilateral.model.controllers.UnknownControllerError
        If the controller's kind is not a known one.
    """
    c = sc.controller
    if c.kind == "wave":
        return 0.0
    if isinstance(c, PdJointSpec):
        dq = np.asarray(sc.local.q0, dtype=float) - np.asarray(sc.remote.q0, dtype=float)
        return 0.5 * c.joint_kp * float(dq @ dq)
    if c.kind in ("npd", "pd", "tdpa"):  # the task-space coupling phi P(e) of eq. (7)
        e0 = _initial_position(sc.local) - _initial_position(sc.remote)
        code = ALL_SHAPING_CODES[c.shaping]
        return float(sum(p * shape_integral(code, c.b, float(e), c.width) for p, e in zip(c.phi, e0, strict=True)))
    controller_code(c.kind)  # raises, naming the kind: a known kind without its energy here
    raise UnknownControllerError(f"controller.kind = {c.kind!r}: no initial coupling energy for this kind")


def check_controller_and_method(sc: Scenario) -> None:
    """The controller's kind and the integration method of a scenario, also of one built with
    ``dataclasses.replace`` around the parser: each known (that the method is one the kind runs
    with is a rule every :class:`Scenario` meets when it is made:
    :func:`bilateral.config.rules.solver_method_fits_controller`). Nothing unknown is run as
    another kind or method.

    Raises
    ------
    bilateral.config.scenario.ScenarioError
        Naming the field and its value (:class:`bilateral.model.controllers.UnknownControllerError`
        for the kind).
    """
    controller_code(sc.controller.kind)
    if sc.solver.method not in SOLVER_METHODS:
        raise ScenarioError(f"solver.method = {sc.solver.method!r}: expected one of "
                            f"{', '.join(repr(m) for m in SOLVER_METHODS)}")


def compile_plan(sc: Scenario, modes: Modes | None = None) -> Plan:
    """Compile a validated scenario. Warns (:class:`StepWarning`) when a user-set step is
    beyond the RK4 stability limit of the fastest mode.

    Raises
    ------
    bilateral.config.scenario.ScenarioError
        If the controller's kind or the method is not a known one, or the kind cannot run with
        the method (a scenario built with ``dataclasses.replace``;
        :func:`check_controller_and_method`): a plan never carries a controller code the kernel
        does not run.
    """
    check_controller_and_method(sc)  # before anything is computed for them
    adaptive = sc.solver.method == "auto"
    record_times = None
    if adaptive:
        # no step to choose, so no workspace modes to sample; rows at the output times
        limit, step = math.inf, 0.0
        n_rec = math.floor(sc.duration / sc.solver.record_every + 1e-9)
        record_times = np.arange(n_rec + 1) * sc.solver.record_every
        grid, rec = np.array([0.0, float(sc.duration)]), np.zeros(0, dtype=np.int64)
    else:
        modes = modes or fastest_modes(sc)
        limit = modes.stability_limit()
        if sc.solver.step is None:
            step = default_step(sc, modes)
        else:
            step = sc.solver.step
            if step > limit:
                warnings.warn(
                    f"solver.step = {step:g} s exceeds the RK4 stability limit {limit:.3g} s of the fastest mode "
                    f"(damping {modes.damping_rate:.3g} 1/s, contact {modes.contact_frequency:.3g} rad/s); "
                    "the run may diverge where the arm reaches that configuration. Omit solver.step to use the "
                    "default.", StepWarning, stacklevel=2)
        grid, rec = time_grid(sc.duration, step, sc.solver.record_every, breakpoints(sc))
    n, m = sc.local.dof, sc.remote.dof
    y0 = np.zeros(STATE.size(n, m, len(sc.task_axes)))  # the quadratures of V2 and V4 start at 0
    for slot, values in (("local_q", sc.local.q0), ("local_qd", sc.local.qd0), ("remote_q", sc.remote.q0),
                         ("remote_qd", sc.remote.qd0)):
        y0[STATE.slice(slot, n, m, len(sc.task_axes))] = values
    # the wave scheme's remote position command starts at the remote end effector
    z = len(sc.task_axes)
    if sc.controller.kind == "wave":  # the remote command starts at the remote end effector
        y0[STATE.slice("wave_target", n, m, z)] = _initial_position(sc.remote)
    stored = initial_coupling_energy(sc)
    y0[STATE.slice("port_energy", n, m, z)] = [stored, stored / 2, 0.0, stored / 2, 0.0]
    st = sc.subtask
    if st.kind == "manipulability":
        Q, c = np.zeros((m, m)), np.zeros(m)
    else:
        Q, c = quadratic_cost_matrices(st.kind, m, {"Q": st.Q, "c": st.c, "center": st.center, "weight": st.weight})
    fwd_code, fwd_params = sc.forward.encode()
    bwd_code, bwd_params = sc.backward.encode()
    env = sc.environment
    axes = sc.task_axes
    ops = [fo.encode_axis(sc.operator_force(a)) for a in axes]
    ops += [ops[-1]] * (3 - len(ops))

    def geometry(spec):
        return np.array(spec.chain().geometry) if spec.model != "urdf" else np.zeros((4, spec.dof))

    def scalar_gravity(spec):
        return float(spec.gravity) if spec.model != "urdf" else 0.0

    return Plan(
        t_grid=grid, record_index=rec, step=step, step_limit=limit, y0=y0.astype(float),
        lgeom=geometry(sc.local), lgrav=scalar_gravity(sc.local),
        lB=np.array(sc.local.torque_limit, dtype=float), lsigma=np.array(sc.controller.sigma_local, dtype=float),
        rgeom=geometry(sc.remote), rgrav=scalar_gravity(sc.remote),
        rB=np.array(sc.remote.torque_limit, dtype=float), rsigma=np.array(sc.controller.sigma_remote, dtype=float),
        phi=np.asarray(sc.controller.phi, dtype=float), shaping_code=ALL_SHAPING_CODES[sc.controller.shaping],
        b=float(sc.controller.b), width=float(sc.controller.width), ctrl=encode_controller(sc.controller),
        sub_code=SUBTASK_CODES[st.kind],
        Q=np.ascontiguousarray(Q, dtype=float),
        cvec=np.ascontiguousarray(c, dtype=float), sub_gain=float(st.gain),
        fwd_code=fwd_code, fwd_params=np.ascontiguousarray(fwd_params, dtype=float),
        bwd_code=bwd_code, bwd_params=np.ascontiguousarray(bwd_params, dtype=float),
        op_x=fo.encode_axis(sc.operator_x), op_y=fo.encode_axis(sc.operator_y),
        env_code=0 if env is None else 1, env_params=np.zeros(5) if env is None else env.encode(),
        dmax_fwd=sc.forward.bounds(sc.duration).maximum, dmax_bwd=sc.backward.bounds(sc.duration).maximum,
        rate_limit=float(sc.solver.divergence_rate), n=n, m=m,
        z=len(axes), task_rows=tuple("xyz".index(a) for a in axes), ops=tuple(ops),
        step_reason=(f"the adaptive method (ROS34PW2, rtol = {sc.solver.rtol:g}, atol = {sc.solver.atol:g})"
                     if adaptive else step_reason(sc, step, modes)),
        method="auto" if adaptive else "rk4", rtol=float(sc.solver.rtol), atol=float(sc.solver.atol),
        max_step=math.inf if sc.solver.max_step is None else float(sc.solver.max_step),
        knots=adaptive_knots(sc) if adaptive else None, record_times=record_times,
    )
