"""The one driver loop: runs the compiled kernel over a Plan in chunks (for the progress
bar) and returns a result with its status, like scipy's ``OdeResult``."""

from __future__ import annotations

import math
import sys
import time
import warnings
from dataclasses import dataclass

import numpy as np

from bilateral.config.scenario import Scenario, ScenarioError, UrdfRobotSpec
from bilateral.sim import budget
from bilateral.sim import status as K
from bilateral.sim.core_structures import closed_loop
from bilateral.sim.layout import HISTORY
from bilateral.sim.plan import Plan, check_controller_and_method, compile_plan, default_step, fastest_modes
from bilateral.sim.result import RunResult
from bilateral.sim.trajectory import Trajectory, trajectory_columns

__all__ = ["RunResult", "run_plan", "simulate"]

STATUS_NAMES = {K.STATUS_FINISHED: "finished", K.STATUS_NONFINITE: "diverged", K.STATUS_EXPLODED: "diverged",
                K.STATUS_STEP_TOO_SMALL: "diverged"}


def _divergence_cause(status: int, plan: Plan, step: float | None = None) -> str:
    if status == K.STATUS_NONFINITE:
        return "non-finite state"
    if status == K.STATUS_EXPLODED:
        return f"a joint rate exceeded {plan.rate_limit:g} rad/s"
    from bilateral.sim.rosenbrock import MAX_TINY_STEPS, MIN_STEP_FRACTION, RECOVERED_FRACTION

    return (f"the adaptive step fell to {step:.3g} s: more than {MAX_TINY_STEPS} attempts at or below "
            f"{MIN_STEP_FRACTION:g} max(1, t) s without recovering above {RECOVERED_FRACTION:g} max(1, t) s (or a "
            f"step at round-off): the error control collapsed (rtol = {plan.rtol:g}, atol = {plan.atol:g})")


def _axes(plan: Plan) -> tuple[str, ...]:
    """The task axes of a plan (its task rows)."""
    return tuple("xyz"[r] for r in plan.task_rows)


def _pauses(chunks: int | None, bar, shown: int) -> int:
    """How many calls a driver splits its run into: ``chunks`` if given, else ``shown`` when a
    progress bar is shown and one when not (a pause costs ~0.1 ms: the loop's scratch is
    set up again and its arguments unboxed; 49 pauses made a 30 s sweep point 1.5x slower)."""
    if chunks is not None:
        return chunks
    return shown if bar is not None else 1


def _progress_bar(total: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, file=sys.stderr, leave=False)


def run_plan(plan: Plan, *, progress: bool | None = None, chunks: int | None = None,
             trees: tuple = (None, None)) -> tuple[str, str, np.ndarray, int, float, int, float]:
    """Integrate a planar plan with classical RK4 on the compiled core
    (:class:`bilateral._core.ClosedLoop`); returns ``(status, message, rows, steps,
    seconds, contact_events, compile_seconds)``: ``seconds`` is the core's time,
    ``compile_seconds`` 0 (the core is built when the package is installed). The core runs in
    ``chunks`` calls (default: 50 when a progress bar is shown, else one). ``trees``: both
    robots' kinematic trees for a plan of URDF robots (:func:`run_urdf_plan`)."""
    N = plan.t_grid.shape[0] - 1
    columns = HISTORY.size(plan.n, plan.m, plan.z)
    hist_val = np.zeros((N + 1, columns))
    hist_der = np.zeros((N + 1, columns))
    cols = trajectory_columns(plan.n, plan.m, _axes(plan))
    out = np.full((plan.record_index.shape[0], len(cols)), np.nan)
    y = plan.y0.copy()
    record_index = np.ascontiguousarray(plan.record_index, dtype=np.int64)
    bar = _progress_bar(N, progress)
    chunk = max(1, -(-N // _pauses(chunks, bar, 50)))
    rec_ptr = 0
    start = 0
    status = K.STATUS_RUNNING
    where = 0
    events = 0
    t0 = time.perf_counter()
    loop = closed_loop(plan, *trees)
    try:
        while True:
            stop = min(N, start + chunk)
            final = stop == N
            status, where, rec_ptr, ev = loop.advance_rk4(start, stop, final, y, plan.t_grid, hist_val, hist_der,
                                                          record_index, rec_ptr, out)
            events += ev
            if bar is not None:
                bar.update(min(where, N) - bar.n)
            if status != K.STATUS_RUNNING or final:
                break
            start = stop
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    rows = out[:rec_ptr]
    if status == K.STATUS_FINISHED:
        return "finished", f"finished at t = {plan.t_grid[-1]:g} s", rows, N, seconds, events, 0.0
    cause = _divergence_cause(status, plan)
    return ("diverged", f"diverged at t = {plan.t_grid[where]:.6g} s: {cause}", rows, where, seconds, events, 0.0)


@dataclass(frozen=True)
class AdaptiveOutcome:
    """What :func:`run_adaptive_plan` returns."""

    status: str
    message: str
    rows: np.ndarray
    steps: int
    rejected: int
    nfev: int
    events: int
    seconds: float
    compile_seconds: float
    step_times: np.ndarray  # the accepted step boundaries [s]


INITIAL_STEP = 1e-3  # s; the controller grows it by up to 5x per step


def run_adaptive_plan(plan: Plan, *, progress: bool | None = None, chunks: int | None = None,
                      max_memory: int | None = None, capacity: int | None = None,
                      trees: tuple = (None, None)) -> AdaptiveOutcome:
    """Integrate a planar plan with the adaptive method on the compiled core
    (:meth:`bilateral._core.ClosedLoop.advance_adaptive`, ROS34PW2: :mod:`bilateral.sim.rosenbrock`)
    in ``chunks`` pauses of simulated time (default: 50 when the progress bar is shown, else
    none); the step history starts with room for one step per output interval and doubles when
    full, up to ``max_memory`` bytes (default :func:`bilateral.sim.budget.default_memory_limit`).
    ``capacity``: the history's first size in steps (tests); ``trees``: both robots' kinematic
    trees for a plan of URDF robots (:func:`run_urdf_adaptive_plan`)."""
    from bilateral.sim import rosenbrock as R

    assert plan.knots is not None and plan.record_times is not None
    T = float(plan.knots[-1])
    columns = HISTORY.size(plan.n, plan.m, plan.z)
    cap = capacity if capacity is not None else max(1024, plan.record_times.shape[0] + 16)
    t_grid = np.zeros(cap)
    hist_val = np.zeros((cap, columns))
    hist_der = np.zeros((cap, columns))
    cols = trajectory_columns(plan.n, plan.m, _axes(plan))
    out = np.full((plan.record_times.shape[0], len(cols)), np.nan)
    y = plan.y0.copy()
    fctl = np.array([0.0, min(INITIAL_STEP, plan.max_step, T)])
    ictl = np.zeros(8, dtype=np.int64)
    ictl[7] = -1
    limit = budget.default_memory_limit() if max_memory is None else max_memory
    record_times = np.ascontiguousarray(plan.record_times, dtype=float)
    knots = np.ascontiguousarray(plan.knots, dtype=float)
    bar = _progress_bar(1000, progress)
    t0 = time.perf_counter()
    loop = closed_loop(plan, *trees)

    def advance(t_grid, hist_val, hist_der, pause):
        return loop.advance_adaptive(y, fctl, ictl, t_grid, hist_val, hist_der, record_times, out, knots, pause,
                                     plan.rtol, plan.atol, plan.max_step)

    def on_pause(t):
        if bar is not None:
            bar.update(int(1000 * t / T) - bar.n)

    try:
        status, (t_grid, hist_val, hist_der) = R.run_in_pauses(advance, fctl, T, _pauses(chunks, bar, 50),
                                                               (t_grid, hist_val, hist_der),
                                                               limit, on_pause)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    nstep, rec_ptr, _, events, nfev, accepted, rejected, _ = (int(v) for v in ictl)
    rows = out[:rec_ptr]
    if status == K.STATUS_FINISHED:
        message = f"finished at t = {T:g} s"
        name = "finished"
    else:
        name = "diverged"
        if status == K.STATUS_STEP_TOO_SMALL and 2 * 2 * t_grid.shape[0] * columns * 8 > limit:
            cause = (f"more than {t_grid.shape[0]:,} steps would exceed the memory limit of "
                     f"{limit / 2**30:.3g} GiB (the step fell to {fctl[1]:.3g} s)")
        else:
            cause = _divergence_cause(status, plan, float(fctl[1]))
        message = f"diverged at t = {fctl[0]:.6g} s: {cause}"
    return AdaptiveOutcome(name, message, rows, accepted, rejected, nfev, events, seconds, 0.0,
                           t_grid[:nstep + 1].copy())


def run_urdf_adaptive_plan(sc: Scenario, plan: Plan, *, progress: bool | None = None,
                           max_memory: int | None = None) -> AdaptiveOutcome:
    """Integrate a plan of URDF robots with the adaptive method: :func:`run_adaptive_plan` over
    both robots' kinematic trees (:meth:`bilateral.model.robots.urdf.UrdfChain.kinematic_tree`)."""
    return run_adaptive_plan(plan, progress=progress, max_memory=max_memory, trees=_trees(sc))


def run_urdf_plan(sc: Scenario, plan: Plan, *, progress: bool | None = None):
    """Integrate a plan of URDF robots with RK4 (:func:`run_plan` over both robots' kinematic
    trees); returns ``(status, message, rows, steps, seconds, contact_events, nfev,
    compile_seconds)``."""
    status, message, rows, steps, seconds, events, compile_seconds = run_plan(plan, progress=progress,
                                                                              trees=_trees(sc))
    return status, message, rows, steps, seconds, events, 4 * steps + 5 * events + len(rows), compile_seconds


def _trees(sc: Scenario) -> tuple:
    """Both robots' kinematic trees (None for a planar chain: the core runs it in closed form)."""
    return tuple(spec.chain().kinematic_tree() if isinstance(spec, UrdfRobotSpec) else None
                 for spec in (sc.local, sc.remote))


def _check_runnable(sc: Scenario) -> None:
    """The time settings, the controller's kind and the integration method a simulation needs,
    also for a Scenario built with ``dataclasses.replace`` instead of
    :meth:`Scenario.with_changes`: an unknown kind or method is refused by name, never run as
    another one, and a method the kind cannot run with is refused
    (:func:`bilateral.sim.plan.check_controller_and_method`)."""
    check_controller_and_method(sc)
    d, step = sc.duration, sc.solver.step
    if isinstance(d, bool) or not isinstance(d, (int, float)) or not (math.isfinite(d) and d > 0):
        raise ScenarioError(f"duration = {d!r}: expected a finite number > 0 (s)")
    if step is not None and (isinstance(step, bool) or not isinstance(step, (int, float))
                             or not (math.isfinite(step) and 0 < step <= d)):
        raise ScenarioError(f"solver.step = {step!r}: expected a finite number > 0 and <= duration ({d:g} s)")


def simulate(sc: Scenario, *, progress: bool | None = None, plan: Plan | None = None,
             max_memory: int | None = None) -> RunResult:
    """Simulate a scenario. Raises only for invalid input (:class:`ScenarioError`, and its
    :class:`bilateral.sim.budget.ResourceError` when the run would need more than
    ``max_memory`` bytes, default half the machine's memory); divergence is a status.

    Planar chains and URDF robots (their kinematic trees) run on the compiled core
    (:func:`bilateral.sim.core_structures.closed_loop`)."""
    _check_runnable(sc)
    adaptive = sc.solver.method == "auto"
    if plan is None and adaptive:
        budget.check(sc, max_memory=max_memory)
        plan = compile_plan(sc)
    if plan is None:
        budget.check(sc, max_memory=max_memory)  # before the workspace sampling allocates
        modes = fastest_modes(sc)
        cost = budget.check(sc, sc.solver.step or default_step(sc, modes), max_memory)
        if cost.seconds > budget.LONG_RUN_SECONDS:
            warnings.warn(f"{sc.name}: {cost.steps:,} steps, estimated {cost.seconds / 60:.0f} min of simulation",
                          budget.LongRunWarning, stacklevel=2)
        plan = compile_plan(sc, modes)
    if adaptive:
        if sc.uses_urdf:
            res = run_urdf_adaptive_plan(sc, plan, progress=progress, max_memory=max_memory)
        else:
            res = run_adaptive_plan(plan, progress=progress, max_memory=max_memory)
        traj = Trajectory(trajectory_columns(plan.n, plan.m, sc.task_axes), res.rows)
        t_end = float(res.rows[-1, 0]) if len(res.rows) else 0.0
        mean_step = t_end / res.steps if res.steps else 0.0
        return RunResult(res.status, res.message, traj, mean_step, res.steps, res.nfev, res.seconds, res.events, sc,
                         plan, res.compile_seconds, method="auto", rejected_steps=res.rejected)
    if sc.uses_urdf:
        status, message, rows, steps, seconds, events, nfev, compile_seconds = run_urdf_plan(sc, plan,
                                                                                          progress=progress)
    else:
        status, message, rows, steps, seconds, events, compile_seconds = run_plan(plan, progress=progress)
        nfev = 4 * steps + 5 * events + len(rows)
    traj = Trajectory(trajectory_columns(plan.n, plan.m, sc.task_axes), rows)
    return RunResult(status, message, traj, plan.step, steps, nfev, seconds, events, sc, plan, compile_seconds)
