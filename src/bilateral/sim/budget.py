"""What a simulation will cost before it allocates anything: memory [bytes] and an estimate of
its time [s], so that a run that cannot fit stops with an error naming the fields to change
instead of a ``MemoryError`` traceback (or an hour-long run with no warning).

The estimate counts the arrays that grow with the scenario (the delay line and the rows the
drivers of :mod:`bilateral.sim.run` allocate for the core):

* the workspace sampling of :func:`bilateral.sim.plan.fastest_modes`: ``samples`` mass matrices,
  their inverses and the scaled symmetric matrices, ``3 samples n^2`` floats per robot;
* the time grid and its construction (``5 (N + 1)`` floats/integers for ``N`` steps);
* the delay line: values and derivatives, ``2 (N + 1) (2 z + 4)`` floats;
* the recorded trajectory: one row of every column per output sample;
* a random delay's ``3 components`` floats.

The time estimate uses measured costs per step on this project's reference machine
(``SECONDS_PER_STEP_*``, ``benchmarks/RESULTS.md``); it is an order of magnitude, not a promise.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from bilateral.config.scenario import Scenario, ScenarioError
from bilateral.errors import ResourceError
from bilateral.sim.trajectory import trajectory_columns

__all__ = ["Budget", "LongRunWarning", "ResourceError", "check", "default_memory_limit", "estimate"]

FLOAT = 8  # bytes
WORKSPACE_SAMPLES = 4096  # as bilateral.sim.plan.WORKSPACE_SAMPLES
SECONDS_PER_STEP_PLANAR = 3.5e-6  # paper-s1: 0.40 s for 120 000 RK4 steps
SECONDS_PER_STEP_URDF = 8.0e-5  # panda-wall: 4 right-hand sides of ~19 us per step
SECONDS_PER_COMPONENT_EVAL = 2.0e-8  # one sine of a random delay, per right-hand side
LONG_RUN_SECONDS = 600.0


class LongRunWarning(UserWarning):
    """The run will take long (more than ``LONG_RUN_SECONDS`` by the estimate)."""


def default_memory_limit() -> int:
    """Half of the machine's physical memory [bytes] (``BILATERAL_MAX_MEMORY`` in GiB overrides)."""
    env = os.environ.get("BILATERAL_MAX_MEMORY")
    if env:
        try:
            value = float(env)
        except ValueError:
            raise ScenarioError(f"BILATERAL_MAX_MEMORY = {env!r}: expected a number of GiB") from None
        if not (math.isfinite(value) and value > 0):
            raise ScenarioError(f"BILATERAL_MAX_MEMORY = {env!r}: expected a number of GiB > 0")
        return int(value * 2**30)
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2)
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 8 * 2**30


@dataclass(frozen=True)
class Budget:
    """Estimated cost of one run: ``bytes`` by part, total, steps and seconds."""

    parts: dict[str, int]
    steps: int
    seconds: float

    @property
    def total(self) -> int:
        return sum(self.parts.values())

    def describe(self) -> str:
        big = sorted(self.parts.items(), key=lambda kv: -kv[1])
        return ", ".join(f"{k} {_gib(v)}" for k, v in big if v > 0)


def _gib(b: float) -> str:
    return f"{b / 2**30:.3g} GiB" if b >= 2**27 else f"{b / 2**20:.3g} MiB"


def _steps(sc: Scenario, step: float) -> int:
    """Steps of :func:`bilateral.sim.plan.time_grid`: ``ceil(gap / step)`` between consecutive
    knots (output times and force breakpoints), so one more per knot unless ``step`` divides
    ``record_every``."""
    records = math.floor(sc.duration / sc.solver.record_every + 1e-9) + 1
    ratio = sc.solver.record_every / step
    extra = 0 if abs(ratio - round(ratio)) < 1e-6 * max(1.0, ratio) else records
    knots = sum(len(sc.operator_force(a).breakpoints()) for a in sc.task_axes)
    return math.ceil(sc.duration / step * (1 + 1e-9)) + extra + knots + 1


def estimate(sc: Scenario, step: float | None = None) -> Budget:
    """The memory and time of simulating ``sc`` with RK4 step ``step`` [s] (default: the
    scenario's own step, or ``record_every`` when it is chosen per scenario, a lower bound)."""
    h = step if step is not None else (sc.solver.step or sc.solver.record_every)
    n, m, z = sc.local.dof, sc.remote.dof, len(sc.task_axes)
    N = _steps(sc, h)
    records = math.floor(sc.duration / sc.solver.record_every + 1e-9) + 2
    columns = len(trajectory_columns(n, m, sc.task_axes))
    components = sum(getattr(p, "components", 0) for p in (sc.forward, sc.backward))
    parts = {
        "workspace sampling": WORKSPACE_SAMPLES * 3 * (n * n + m * m) * FLOAT,
        "time grid": 5 * (N + 1) * FLOAT,
        "delay history": 2 * (N + 1) * (2 * z + 4) * FLOAT,
        "trajectory": records * columns * FLOAT,
        "random delay": 3 * components * FLOAT,
    }
    per_step = SECONDS_PER_STEP_URDF if sc.uses_urdf else SECONDS_PER_STEP_PLANAR
    per_step *= max(1.0, (n + m) / 5.0) ** 2  # the robot terms grow with the joints
    per_step += 4 * components * SECONDS_PER_COMPONENT_EVAL
    return Budget(parts, N, N * per_step)


def check(sc: Scenario, step: float | None = None, max_memory: int | None = None) -> Budget:
    """:func:`estimate`, raising :class:`ResourceError` above ``max_memory`` [bytes]
    (default :func:`default_memory_limit`)."""
    budget = estimate(sc, step)
    limit = default_memory_limit() if max_memory is None else max_memory
    if budget.total > limit:
        h = step if step is not None else (sc.solver.step or sc.solver.record_every)
        drivers = {"trajectory": "duration, solver.record_every", "delay history": "duration, solver.step",
                   "time grid": "duration, solver.step", "workspace sampling": "local/remote.link_lengths",
                   "random delay": "channel.forward/backward.components"}
        largest = max(budget.parts, key=budget.parts.__getitem__)
        steps = f"{budget.steps:,}" if budget.steps < 10**15 else f"{budget.steps:.3g}"
        raise ResourceError(
            f"{drivers[largest]}: the run needs about {_gib(budget.total)} ({budget.describe()}; {steps} steps of "
            f"{h:.3g} s over duration = {sc.duration:g} s, local {sc.local.dof} and remote {sc.remote.dof} "
            f"joints), above the limit of {_gib(limit)}: shorten duration, raise solver.record_every or "
            "solver.step, use fewer links or random-delay components, or raise the limit (--max-memory GiB, "
            "BILATERAL_MAX_MEMORY)")
    return budget
