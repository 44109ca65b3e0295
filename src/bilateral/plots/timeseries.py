"""Time-series figures of a run: operator force, end-effector positions, sub-task tracking
error, contact force, Lyapunov functional and joint torques.

Every curve is drawn through its :func:`~bilateral.plots.decimate.envelope` at the figure's
pixel width (the whole series when it has no more samples than pixels); limits and other
derived values are computed from the whole series.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Callable

import numpy as np
from matplotlib.figure import Figure

from . import style as st
from .context import Columns, FigureContext, joint_counts
from .decimate import envelope, run_ends

__all__ = ["STE_LOG_FLOOR", "draw_contact_force", "draw_lyapunov", "draw_operator_force",
           "draw_positions", "draw_ste", "draw_torques"]

#: Floor of the log-scale STE norm, so exact zeros stay on the plot.
STE_LOG_FLOOR = 1e-16


def _joint_color(k: int) -> str:
    return st.JOINT_COLORS[k % len(st.JOINT_COLORS)]


def _series(fig: Figure) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """``(t, y) -> (t, y)`` reduced to the pixel columns of ``fig``."""
    width = st.pixel_width(fig)
    return lambda t, y: envelope(t, y, width)


def draw_operator_force(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``operator_force.png`` (see :func:`bilateral.plots.plot_operator_force`)."""
    t = tr.t
    forces = [(a, tr[f"operator_f{a}"]) for a in ctx.task_axes]
    fig, ax = st.figure()
    series = _series(fig)
    for a, f in forces:
        ax.plot(*series(t, f), color=st.AXIS_COLORS[a], label=f"$F_{{h,{a}}}$")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set(xlabel=st.TIME_LABEL, ylabel="force [N]",
           title=f"{ctx.name}: operator force on the local end-effector")
    st.grid(ax)
    st.legend_outside(ax)
    return st.save(fig, path)


def draw_positions(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``positions.png`` (see :func:`bilateral.plots.plot_positions`)."""
    t = tr.t
    curves = [(a, tr[f"local_{a}"], tr[f"remote_{a}"]) for a in ctx.task_axes]
    fig, panels = st.figure(ctx.dim, 1, sharex=True)
    series = _series(fig)
    for ax, (a, local, remote) in zip(panels, curves):
        ax.plot(*series(t, local), color=st.LOCAL_COLOR, label=f"local ${a}_l$")
        ax.plot(*series(t, remote), color=st.REMOTE_COLOR, ls="--", label=f"remote ${a}_r$")
        ax.set_ylabel(st.axis_label(a))
        st.grid(ax)
        st.legend_outside(ax)
    panels[-1].set_xlabel(st.TIME_LABEL)
    fig.suptitle(f"{ctx.name}: end-effector positions")
    return st.save(fig, path)


def draw_ste(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``ste.png`` (see :func:`bilateral.plots.plot_ste`)."""
    _, m = joint_counts(ctx, tr)
    t = tr.t
    ste = tr.joints("ste", m)
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.sqrt(np.sum(ste * ste, axis=1))
    norm = np.maximum(norm, STE_LOG_FLOOR)  # NaN stays NaN
    fig, (ax, ax_log) = st.figure(2, 1, sharex=True)
    series = _series(fig)
    for k in range(m):
        ax.plot(*series(t, ste[:, k]), color=_joint_color(k), label=f"STE$_{k + 1}$")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_ylabel("STE [rad/s]")
    st.grid(ax)
    st.legend_outside(ax)
    ax_log.semilogy(*series(t, norm), color="k", label=r"$\|\mathrm{STE}\|$")
    ax_log.axhline(1e-6, color="tab:green", ls=":", lw=1.2, label="$10^{-6}$")
    ax_log.set(xlabel=st.TIME_LABEL, ylabel=r"$\|\mathrm{STE}\|$ [rad/s]")
    st.grid(ax_log)
    ax_log.grid(True, which="minor", alpha=0.12)
    st.legend_outside(ax_log)
    fig.suptitle(f"{ctx.name}: sub-task tracking error (bottom: Euclidean norm, log scale)")
    return st.save(fig, path)


def draw_contact_force(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``contact_force.png`` (see :func:`bilateral.plots.plot_contact_force`)."""
    wall = ctx.wall
    if wall is None:
        raise ValueError("contact_force needs a wall (FigureContext.wall is None)")
    t = tr.t
    env_n = tr.block([f"env_f{a}" for a in ctx.task_axes]) @ wall.n_hat
    coord_n = tr.block([f"coordination_f{a}" for a in ctx.task_axes]) @ wall.n_hat
    fig, ax = st.figure()
    series = _series(fig)
    magnitude = np.abs(env_n)
    peak = float(np.nanmax(magnitude)) if np.any(np.isfinite(magnitude)) else 0.0
    contact = magnitude > 1e-9 * peak if peak > 0.0 else np.zeros(t.size, dtype=bool)
    if contact.any():
        spans, where = run_ends(t, contact)  # the same rectangles through fewer points
        ax.fill_between(spans, 0.0, 1.0, where=where, transform=ax.get_xaxis_transform(),
                        color="0.6", alpha=0.18, lw=0.0, label="in contact")
    ax.plot(*series(t, env_n), color="k", lw=1.6, label=r"wall force $F_e\cdot\hat n$")
    ax.plot(*series(t, coord_n), color="tab:orange", ls="--", lw=1.4,
            label=r"coordination $\varphi_1 p_1(e_{r1})\cdot\hat n$")
    ax.axhline(0.0, color="0.5", lw=0.8)
    components = ", ".join(f"{c:.2g}" for c in wall.normal)
    ax.set(xlabel=st.TIME_LABEL, ylabel=f"force along $\\hat n$ = ({components}) [N]",
           title=f"{ctx.name}: wall force vs coordination force (wall normal)")
    if not contact.any():
        ax.text(0.5, 0.95, "no contact", transform=ax.transAxes, ha="center", va="top")
    st.grid(ax)
    st.legend_outside(ax)
    return st.save(fig, path)


def draw_lyapunov(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``lyapunov.png`` (see :func:`bilateral.plots.plot_lyapunov`)."""
    t, v = tr.t, tr["lyapunov"]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        dv = np.gradient(v, t)
    dv = np.where(np.isfinite(dv), dv, np.nan)
    fig, (ax_v, ax_d) = st.figure(2, 1, sharex=True)
    series = _series(fig)
    ax_v.plot(*series(t, v), color="k", label="$V(t)$")
    ax_v.set_ylabel("$V$ [J]")
    st.grid(ax_v)
    st.legend_outside(ax_v)
    ax_d.plot(*series(t, dv), color="tab:purple", lw=1.0, label=r"$\mathrm{d}V/\mathrm{d}t$")
    ax_d.axhline(0.0, color="k", lw=1.0, ls="--", label="0")
    ax_d.set(xlabel=st.TIME_LABEL, ylabel=r"$\mathrm{d}V/\mathrm{d}t$ [W]")
    st.grid(ax_d)
    st.legend_outside(ax_d)
    fig.suptitle(f"{ctx.name}: Lyapunov–Krasovskii functional (bottom: finite-difference derivative)")
    return st.save(fig, path)


def draw_torques(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``torques.png`` (see :func:`bilateral.plots.plot_torques`)."""
    n, m = joint_counts(ctx, tr)
    t = tr.t
    fig, axes = st.figure(2, 1, sharex=True)
    series = _series(fig)
    for ax, side, count in zip(axes, ("local", "remote"), (n, m)):
        applied, commanded = tr.joints(f"{side}_tau", count), tr.joints(f"{side}_tau_cmd", count)
        limits = ctx.torque_limits(side, count)
        for k in range(count):
            color = _joint_color(k)
            ax.plot(*series(t, commanded[:, k]), color=color, lw=0.8, ls=":", alpha=0.7)
            ax.plot(*series(t, applied[:, k]), color=color, lw=1.4, label=rf"$\tau_{k + 1}$")
            if math.isfinite(limits[k]):
                for sign in (1.0, -1.0):
                    ax.axhline(sign * abs(limits[k]), color=color, ls="--", lw=1.0,
                               label=rf"$\pm\bar\tau_{k + 1}$" if sign > 0 else None)
        ax.plot([], [], color="0.3", lw=0.8, ls=":", label="commanded")
        finite = applied[np.isfinite(applied)]
        top = max(float(np.max(np.abs(finite))) if finite.size else 0.0,
                  float(np.nanmax(np.abs(limits))) if np.any(np.isfinite(limits)) else 0.0)
        top = 1.15 * top if top > 0.0 else 1.0
        ax.set_ylim(-top, top)  # commanded torques beyond the limits are clipped
        ax.set_ylabel(f"{side} torque [N·m]")
        st.grid(ax)
        st.legend_outside(ax)
    axes[-1].set_xlabel(st.TIME_LABEL)
    fig.suptitle(f"{ctx.name}: applied joint torques (dashed: ±limit, dotted: commanded)")
    return st.save(fig, path)
