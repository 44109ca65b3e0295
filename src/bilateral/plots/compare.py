"""Figures of one scenario run under several controllers, overlaid: one colour per
controller (:data:`~bilateral.plots.style.CONTROLLER_COLORS`).

::

    compare_positions.png   each task coordinate of both end-effectors
    compare_error.png       |X_l - X_r| against t (log scale)
    compare_torques.png     applied torque of every joint, with the +-B_i limits
    compare_lyapunov.png    V(t)
    compare_energy.png      the two-port's energy E_ch(t) and the smaller observed energy
                            (bilateral.model.controllers.baselines): below 0, the channel generated energy

A diverged run is plotted as far as it got; its end is marked with a cross.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.lines import Line2D

from bilateral.sim.trajectory import position_error

from . import style as st
from .context import FigureContext, count_columns

if TYPE_CHECKING:
    from bilateral.sim.result import RunResult

__all__ = ["COMPARISON_FIGURES", "write_comparison_figures"]

#: The files :func:`write_comparison_figures` writes, in order.
COMPARISON_FIGURES = ("compare_positions.png", "compare_error.png", "compare_torques.png",
                      "compare_lyapunov.png", "compare_energy.png")
#: Floor of the log-scale position error [m], so an exact zero stays on the plot.
ERROR_LOG_FLOOR = 1e-12


class _Run:
    """One controller's run as the figures need it: name, colour, label, samples."""

    def __init__(self, name: str, result: RunResult, index: int) -> None:
        self.name = name
        self.result = result
        self.traj = result.trajectory
        self.rows = len(self.traj)
        self.color = st.CONTROLLER_COLORS.get(name, st.EXTRA_COLORS[index % len(st.EXTRA_COLORS)])
        self.diverged = result.status != "finished"
        # Earlier runs drawn wider, so identical curves stay visible under later ones.
        self.lw = max(1.0, 2.8 - 0.6 * index)
        if self.rows == 0:
            self.label = f"{name} (no samples: {result.message})"
        elif self.diverged:
            # "diverged at t = 12.3 s" from the message: the instant, not the last sample's
            self.label = f"{name} ({result.message.split(':')[0]})"
        else:
            self.label = name

    def column(self, name: str) -> np.ndarray:
        return self.traj[name]

    def mark_end(self, ax: Any, x: np.ndarray, y: np.ndarray) -> None:
        """A cross at the last finite sample of a diverged run (also shows a 1-row run)."""
        if not self.diverged or x.size == 0:
            return
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            i = np.nonzero(ok)[0][-1]
            ax.plot([x[i]], [y[i]], ls="", marker="x", ms=8, mew=2.0, color=self.color, zorder=5)

    def plot(self, ax: Any, column: str | None, y: np.ndarray | None = None, **kw: Any) -> bool:
        """Plot ``column`` (or ``y``) against t and mark a diverged end; a run without samples
        only gets its legend entry. Returns whether anything was drawn."""
        if self.rows == 0:
            if "label" in kw:
                ax.plot([], [], color=self.color, label=kw["label"])
            return False
        t = self.traj.t
        if y is not None:
            values = y
        elif column is not None:
            values = self.column(column)
        else:
            raise ValueError("plot needs a column name or the values y")
        ax.plot(t, values, color=self.color, lw=self.lw, **kw)
        self.mark_end(ax, t, values)
        return True


def _title(ctx: FigureContext, what: str) -> str:
    return f"{ctx.name}: {what} by controller"


def _plot_positions(ctx: FigureContext, runs: list[_Run], path: Path) -> Path:
    axes_names = ctx.task_axes
    # Two panels fit the default size; a third adds height.
    width, height = st.FIGSIZE
    fig, axs = st.figure(len(axes_names), 1, sharex=True,
                         figsize=(width, height * max(1.0, len(axes_names) / 2)))
    for ax, coord in zip(axs, axes_names):
        for run in runs:
            run.plot(ax, f"local_{coord}", label=run.label)
            run.plot(ax, f"remote_{coord}", ls="--")
        ax.plot([], [], color="0.3", lw=1.4, label="local (solid)")
        ax.plot([], [], color="0.3", lw=1.4, ls="--", label="remote (dashed)")
        ax.set_ylabel(st.axis_label(coord))
        st.grid(ax)
    st.legend_outside(axs[0])
    axs[-1].set_xlabel(st.TIME_LABEL)
    fig.suptitle(_title(ctx, "end-effector positions"))
    return st.save(fig, path)


def _plot_error(ctx: FigureContext, runs: list[_Run], path: Path) -> Path:
    fig, ax = st.figure()
    for run in runs:
        err = None
        if run.rows:
            err = position_error(run.traj)
            err = np.where(np.isfinite(err), np.maximum(err, ERROR_LOG_FLOOR), np.nan)
        run.plot(ax, None, err, label=run.label)
    ax.axhline(1e-3, color="k", lw=1.0, ls="--", label="1 mm")
    ax.set_yscale("log")
    ax.set(xlabel=st.TIME_LABEL, ylabel=r"$\|X_l - X_r\|$ [m]",
           title=_title(ctx, "end-effector position error"))
    st.grid(ax)
    st.legend_outside(ax)
    return st.save(fig, path)


def _joint_count(ctx: FigureContext, side: str, runs: list[_Run]) -> int:
    lengths = ctx.link_lengths(side)
    if lengths is not None:
        return len(lengths)
    return count_columns(runs[0].traj.columns, f"{side}_tau")


def _plot_torques(ctx: FigureContext, runs: list[_Run], path: Path) -> Path:
    n, m = _joint_count(ctx, "local", runs), _joint_count(ctx, "remote", runs)
    cols = max(n, m)
    fig, axes = st.figure(2, cols, figsize=st.TORQUE_FIGSIZE, sharex=True, squeeze=False)
    for row, (side, count) in enumerate((("local", n), ("remote", m))):
        limits = ctx.torque_limits(side, count)
        for k in range(cols):
            ax = axes[row, k]
            if k >= count:
                ax.set_axis_off()
                continue
            limit = abs(float(limits[k]))
            top = limit if math.isfinite(limit) else 0.0
            for run in runs:
                if run.plot(ax, f"{side}_tau{k + 1}"):
                    tau = run.column(f"{side}_tau{k + 1}")
                    finite = tau[np.isfinite(tau)]
                    if finite.size:
                        top = max(top, float(np.max(np.abs(finite))))
            if math.isfinite(limit):
                for sign in (1.0, -1.0):
                    ax.axhline(sign * limit, color="k", lw=1.0, ls="--")
            top = 1.15 * top if top > 0.0 else 1.0
            ax.set_ylim(-top, top)
            ax.set_title(rf"{side} $\tau_{k + 1}$", fontsize=st.TITLE_FONTSIZE)
            if k == 0:
                ax.set_ylabel(f"{side} torque [N·m]")
            if row == 1 or k >= m:  # no panel below this one
                ax.set_xlabel(st.TIME_LABEL)
                ax.xaxis.set_tick_params(labelbottom=True)
            st.grid(ax)
    handles = [Line2D([], [], color=run.color, lw=run.lw, label=run.label) for run in runs]
    handles.append(Line2D([], [], color="k", lw=1.0, ls="--", label=r"$\pm B_i$ (torque limit)"))
    if any(run.diverged and run.rows for run in runs):
        handles.append(Line2D([], [], color="0.3", ls="", marker="x", ms=8, mew=2.0, label="run diverged"))
    fig.legend(handles=handles, loc="outside lower center", ncols=min(len(handles), 4),
               fontsize=st.LEGEND_FONTSIZE)
    fig.suptitle(_title(ctx, "applied joint torques"))
    return st.save(fig, path)


def _plot_lyapunov(ctx: FigureContext, runs: list[_Run], path: Path) -> Path:
    from bilateral.analysis.lyapunov import largest_increase

    fig, ax = st.figure()
    finite_all = []
    for run in runs:
        label = run.label
        if run.rows:
            v = run.column("lyapunov")
            finite = v[np.isfinite(v)]
            finite_all.append(finite)
            rise = largest_increase(finite) if finite.size else math.nan
            label = f"{run.label}\n  largest rise {rise:.3g} J"
        run.plot(ax, "lyapunov", label=label)
    values = np.concatenate(finite_all) if finite_all else np.empty(0)
    # Log scale only for a positive V spanning decades (a diverged run, or a long decay).
    if values.size and values.min() > 0.0 and values.max() / values.min() > 1e3:
        ax.set_yscale("log")
    ax.set(xlabel=st.TIME_LABEL, ylabel="$V$ [J]",
           title=_title(ctx, "Lyapunov–Krasovskii functional V(t)"))
    st.grid(ax)
    st.legend_outside(ax)
    return st.save(fig, path)


def _plot_energy(ctx: FigureContext, runs: list[_Run], path: Path) -> Path:
    fig, axs = st.figure(2, 1, sharex=True, figsize=(st.FIGSIZE[0], st.FIGSIZE[1] * 1.4))
    for run in runs:
        label = run.label
        if run.rows:
            e = run.column("channel_energy")
            finite = e[np.isfinite(e)]
            label = f"{run.label}\n  generated {max(0.0, -finite.min()) if finite.size else math.nan:.3g} J"
        run.plot(axs[0], "channel_energy", label=label)
        observed = None
        if run.rows:
            observed = np.minimum(run.column("observed_energy_local"), run.column("observed_energy_remote"))
        run.plot(axs[1], None, y=observed)
    for ax in axs:
        ax.axhline(0.0, color="black", lw=0.8, zorder=1)  # under the curves: a passive wave channel's E_ch lies on it
        st.grid(ax)
    axs[0].set(ylabel="$E_{ch}$ [J]", title=_title(ctx, "energy in the two-port between the robots"))
    axs[1].set(xlabel=st.TIME_LABEL, ylabel="min observed [J]",
               title="passivity observers: min of $E_{in,r}(t-d_r)-E_{out,l}$ and the remote's")
    st.legend_outside(axs[0])
    return st.save(fig, path)


def write_comparison_figures(results: Mapping[str, RunResult], out_dir: str | Path, *,
                             context: FigureContext | None = None) -> list[Path]:
    """Write the overlaid comparison figures of several runs of one scenario.

    Parameters
    ----------
    results : mapping of str to RunResult
        Controller name to run (:func:`bilateral.batch.compare.compare`), in drawing order. A run
        may have diverged (drawn as far as it got) or have no samples (legend only).
    out_dir : str or path-like
        Directory to write into (created if missing).
    context : FigureContext, optional
        Title name, task axes and torque limits; default: from the first result's scenario.

    Returns
    -------
    list of pathlib.Path
        :data:`COMPARISON_FIGURES` in ``out_dir``, in that order.

    Raises
    ------
    ValueError
        If ``results`` is empty, or no context is given and the first result has no
        scenario.
    """
    if not results:
        raise ValueError("results is empty: nothing to plot")
    runs = [_Run(name, r, i) for i, (name, r) in enumerate(results.items())]
    ctx = FigureContext.of(runs[0].result, context)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    draws = (_plot_positions, _plot_error, _plot_torques, _plot_lyapunov, _plot_energy)
    return [draw(ctx, runs, out / name) for draw, name in zip(draws, COMPARISON_FIGURES)]
