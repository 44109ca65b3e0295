"""The figures of one run, from its :class:`~bilateral.sim.run.RunResult`.

Every ``plot_*`` function takes the result (its ``trajectory``; its ``scenario`` gives the
:class:`~bilateral.plots.context.FigureContext` unless ``context`` is passed) and a
destination ``path``; it writes one file and returns its path.  :func:`write_figures` writes
every applicable figure of a run into a directory.
"""

from __future__ import annotations

import contextlib
import gc
import pathlib
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

from . import animation, timeseries, workspace
from .context import Columns, FigureContext, joint_counts

if TYPE_CHECKING:
    from bilateral.sim.result import RunResult

__all__ = [
    "plot_animation",
    "plot_contact_force",
    "plot_lyapunov",
    "plot_operator_force",
    "plot_paths",
    "plot_positions",
    "plot_snapshots",
    "plot_ste",
    "plot_torques",
    "write_figures",
]

Draw = Callable[[Columns, FigureContext, "str | pathlib.Path"], pathlib.Path]

#: File name, drawing function and whether it needs a wall, in the order written.
FIGURES: tuple[tuple[str, Draw, bool], ...] = (
    ("operator_force.png", timeseries.draw_operator_force, False),
    ("positions.png", timeseries.draw_positions, False),
    ("paths.png", workspace.draw_paths, False),
    ("ste.png", timeseries.draw_ste, False),
    ("contact_force.png", timeseries.draw_contact_force, True),
    ("snapshots.png", workspace.draw_snapshots, False),
    ("lyapunov.png", timeseries.draw_lyapunov, False),
    ("torques.png", timeseries.draw_torques, False),
    ("animation.gif", animation.draw_animation, False),
)


def _draw(draw: Draw, result: RunResult, path: str | pathlib.Path,
          context: FigureContext | None) -> pathlib.Path:
    return draw(Columns.of(result), FigureContext.of(result, context), path)


@contextlib.contextmanager
def _collect_new_objects_only() -> Iterator[None]:
    """While inside, the garbage collector leaves alone the objects that existed before
    (:func:`gc.freeze`; :func:`gc.unfreeze` on exit).

    Figures are cyclic garbage, collected by the collector; its full collections would
    otherwise also walk every object of the process (the simulator, Pinocchio:
    ~160 000 objects after a run), which took about 10 % of :func:`write_figures`.  Nothing
    is changed when objects are already frozen (by the caller).
    """
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def required_columns(ctx: FigureContext, tr: Columns) -> list[str]:
    """Every column :func:`write_figures` reads for this context."""
    n, m = joint_counts(ctx, tr)
    axes = ctx.task_axes

    def seq(prefix: str, count: int) -> list[str]:
        return [f"{prefix}{k}" for k in range(1, count + 1)]

    names = ["t", *[f"operator_f{a}" for a in axes], *[f"local_{a}" for a in axes],
             *[f"remote_{a}" for a in axes],
             *seq("ste", m), *seq("local_q", n), *seq("remote_q", m), "lyapunov",
             *seq("local_tau", n), *seq("remote_tau", m),
             *seq("local_tau_cmd", n), *seq("remote_tau_cmd", m)]
    if ctx.wall is not None:
        names += [f"env_f{a}" for a in axes] + [f"coordination_f{a}" for a in axes]
    return names


def write_figures(result: RunResult, out_dir: str | pathlib.Path, *,
                  context: FigureContext | None = None) -> list[pathlib.Path]:
    """Write every applicable figure of a run, and its animation.

    Writes ``operator_force.png``, ``positions.png``, ``paths.png``, ``ste.png``,
    ``contact_force.png`` (only with a wall), ``snapshots.png``, ``lyapunov.png``,
    ``torques.png`` and ``animation.gif`` into ``out_dir`` (created if missing).  The same
    files are written for every task space; with three task axes ``paths.png``,
    ``snapshots.png`` and ``animation.gif`` are 3-D.

    Parameters
    ----------
    result : RunResult
        The run: its ``trajectory`` (the simulator's columns, at least 2 rows) and its
        ``scenario``.
    out_dir : str or path-like
        Directory to write into.
    context : FigureContext, optional
        What the figures need of the scenario; default
        ``FigureContext.from_scenario(result.scenario)``.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order above.

    Raises
    ------
    KeyError
        If a needed column is missing (the message names it); checked before any file is
        written.
    ValueError
        If the trajectory has fewer than 2 rows or repeats a column name, or the result has
        neither a scenario nor a ``context``.
    """
    tr = Columns.of(result)
    ctx = FigureContext.of(result, context)
    for name in required_columns(ctx, tr):
        tr[name]  # fail before writing anything
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _collect_new_objects_only():
        return [draw(tr, ctx, out / filename) for filename, draw, needs_wall in FIGURES
                if ctx.wall is not None or not needs_wall]


def plot_operator_force(result: RunResult, path: str | pathlib.Path, *,
                        context: FigureContext | None = None) -> pathlib.Path:
    """Plot the operator's force on the local end-effector against time, one curve per task
    axis (``operator_f<a>`` columns).

    Parameters
    ----------
    result : RunResult
        The run (see :func:`write_figures`).
    path : str or path-like
        PNG to write; missing parent directories are created.
    context : FigureContext, optional
        Default: from ``result.scenario``.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    KeyError
        If a needed column is missing (the message names it).
    """
    return _draw(timeseries.draw_operator_force, result, path, context)


def plot_positions(result: RunResult, path: str | pathlib.Path, *,
                   context: FigureContext | None = None) -> pathlib.Path:
    """Plot each task coordinate of both end-effectors against time: one panel per task
    axis, the local end-effector solid, the remote one dashed.

    Parameters, returns and errors as :func:`plot_operator_force`; reads ``t``,
    ``local_<a>`` and ``remote_<a>``.
    """
    return _draw(timeseries.draw_positions, result, path, context)


def plot_paths(result: RunResult, path: str | pathlib.Path, *,
               context: FigureContext | None = None) -> pathlib.Path:
    """Plot the paths of both end-effectors in task space (equal aspect).

    With two task axes, in their plane: starts are marked with circles, ends (the last
    finite sample) with squares; the wall, if any, is drawn as a line with its solid side
    hatched (the side opposite the remote end-effector's start).  With three task axes, in
    a 3-D axes with the same markers and the wall as a translucent plane patch over the
    paths' extent, seen from the fixed camera of :func:`bilateral.plots.workspace.camera`.

    Parameters, returns and errors as :func:`plot_operator_force`; reads ``local_<a>`` and
    ``remote_<a>``.
    """
    return _draw(workspace.draw_paths, result, path, context)


def plot_ste(result: RunResult, path: str | pathlib.Path, *,
             context: FigureContext | None = None) -> pathlib.Path:
    """Plot the sub-task tracking error components ``ste1..m`` [rad/s] and their norm on a
    log scale (floored at :data:`~bilateral.plots.timeseries.STE_LOG_FLOOR`; a dotted line
    marks 1e-6).

    Parameters, returns and errors as :func:`plot_operator_force`.
    """
    return _draw(timeseries.draw_ste, result, path, context)


def plot_contact_force(result: RunResult, path: str | pathlib.Path, *,
                       context: FigureContext | None = None) -> pathlib.Path:
    """Plot the wall force and the coordination force ``phi_1 p_1(e_r1)`` along the unit wall
    normal; intervals where the wall force is non-zero are shaded.

    Parameters, returns and errors as :func:`plot_operator_force`; reads ``t``,
    ``env_f<a>`` and ``coordination_f<a>``.

    Raises
    ------
    ValueError
        If the scenario has no wall.
    """
    return _draw(timeseries.draw_contact_force, result, path, context)


def plot_snapshots(result: RunResult, path: str | pathlib.Path, *,
                   context: FigureContext | None = None) -> pathlib.Path:
    """Draw link snapshots of both robots at instants evenly spaced in time.

    The local robot (left panel) and the remote robot (right panel) share the same
    equal-aspect limits covering the snapshots and the whole end-effector paths (drawn
    thin); the configurations are drawn with opacity increasing with time and the base is
    marked with a triangle.  The wall, if any, is drawn in the remote panel; the local
    panel shows its position as a dashed reference only.  With two task axes,
    :data:`~bilateral.plots.workspace.SNAPSHOT_COUNT` configurations in their plane; with
    three, :data:`~bilateral.plots.workspace.SNAPSHOT_COUNT_3D` in 3-D axes from the fixed
    camera.

    Parameters, returns and errors as :func:`plot_operator_force`; reads ``t``,
    ``local_q1..n``, ``remote_q1..m`` and, for a robot given by link points, its
    ``<side>_<a>`` columns.
    """
    return _draw(workspace.draw_snapshots, result, path, context)


def plot_lyapunov(result: RunResult, path: str | pathlib.Path, *,
                  context: FigureContext | None = None) -> pathlib.Path:
    """Plot the Lyapunov–Krasovskii functional V(t) [J] and its time derivative [W]
    (:func:`numpy.gradient`, non-uniform ``t`` allowed); a dashed line marks 0.

    Parameters, returns and errors as :func:`plot_operator_force`.
    """
    return _draw(timeseries.draw_lyapunov, result, path, context)


def plot_torques(result: RunResult, path: str | pathlib.Path, *,
                 context: FigureContext | None = None) -> pathlib.Path:
    """Plot the applied torques of both robots with their saturation limits.

    Top panel: local joints; bottom: remote joints.  Each joint has one colour: applied
    torque solid, commanded torque dotted, ±limit dashed.  The vertical range is set by the
    applied torques and the limits, so a commanded torque far beyond saturation runs off
    the panel.

    Parameters, returns and errors as :func:`plot_operator_force`; reads ``t``,
    ``<side>_tau<k>`` and ``<side>_tau_cmd<k>``.
    """
    return _draw(timeseries.draw_torques, result, path, context)


def plot_animation(result: RunResult, path: str | pathlib.Path, *,
                   context: FigureContext | None = None) -> pathlib.Path:
    """Write an animated GIF of both robots moving.

    Both arms are drawn in one pair of fixed, equal-aspect axes covering the whole motion,
    with their end-effector trails, the bases, the wall (if any) and a time stamp; with
    three task axes in 3-D axes from the fixed camera.  At most
    :data:`~bilateral.plots.animation.GIF_MAX_FRAMES` rows, evenly spaced in time, are
    rendered; each frame lasts :data:`~bilateral.plots.animation.GIF_FRAME_MS` ms and the
    GIF loops.

    Parameters, returns and errors as :func:`plot_operator_force` (``path``: the GIF).
    """
    return _draw(animation.draw_animation, result, path, context)
