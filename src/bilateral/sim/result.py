"""The outcome of a simulation, :class:`RunResult`: a leaf data type of the simulation layer
(the driver, :func:`bilateral.sim.run.simulate`, makes it; analysis, plots and files read it)."""

from __future__ import annotations

from dataclasses import dataclass

from bilateral.config.scenario import Scenario
from bilateral.sim.plan import Plan
from bilateral.sim.trajectory import Trajectory

__all__ = ["RunResult"]


@dataclass(frozen=True)
class RunResult:
    """Outcome of a simulation.

    Attributes
    ----------
    status : str
        ``"finished"`` or ``"diverged"``.
    message : str
        Human-readable outcome (``"diverged at t = 12.3 s: non-finite state"``).
    trajectory : Trajectory
        Recorded rows up to the end (or up to the divergence).
    step : float
        The RK4 step [s], or the mean accepted step of the adaptive method.
    steps : int
        Steps taken (accepted steps of the adaptive method).
    nfev : int
        Right-hand-side evaluations (RK4: 4 per step, plus one per recorded row at the end;
        adaptive: 4 per attempted step, plus one per output row inside a step).
    wall_seconds : float
        Wall-clock time of the compiled core's integration [s].
    contact_events : int
        Steps split at a wall contact onset or release.
    compile_seconds : float
        Time spent compiling at run time [s]: always 0 (the core is built when the package is
        installed); kept so that summaries and scripts written for the former JIT still read it.
    method : str
        ``"rk4"`` or ``"auto"`` (:mod:`bilateral.sim.rosenbrock`).
    rejected_steps : int
        Steps the adaptive method rejected and retook shorter (0 for RK4).
    """

    status: str
    message: str
    trajectory: Trajectory
    step: float
    steps: int
    nfev: int
    wall_seconds: float
    contact_events: int = 0
    scenario: Scenario | None = None
    plan: Plan | None = None
    compile_seconds: float = 0.0
    method: str = "rk4"
    rejected_steps: int = 0

    @property
    def success(self) -> bool:
        return self.status == "finished"

    def save(self, out, *, figures: bool = True) -> dict:
        """Write the run into the folder ``out`` atomically: ``trajectory.parquet``,
        ``summary.json``, ``scenario.toml`` and the figures (:func:`bilateral.io.results.save_run`).
        Returns the summary.

        The one import up the layers (``tests/unit/test_architecture.py`` allows it by name): a result
        knows how to save itself, as the README shows, and the saving is the io layer's."""
        from bilateral.io.results import save_run

        return save_run(self, out, figures=figures)
