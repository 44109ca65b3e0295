"""Figures of a live pair (``bilateral report LOCAL_DIR REMOTE_DIR``): positions, torques and the
operator force by a run's own drawers, the position error, what the network did (the age of the
packet each tick used; the link state) and each node's tick lateness."""

from __future__ import annotations

import pathlib

import numpy as np

from bilateral.plots import style as st
from bilateral.plots.context import Columns, FigureContext
from bilateral.plots.timeseries import draw_operator_force, draw_positions, draw_torques
from bilateral.sim.trajectory import Trajectory, position_error

__all__ = ["draw_live_report"]


def draw_live_report(pair: Trajectory, ctx: FigureContext, out: pathlib.Path) -> list[pathlib.Path]:
    """Write the figures of a live pair into ``out`` from its two records joined tick by tick
    (``pair``: :func:`bilateral.io.records.pair_trajectory`, their common ticks), in the context
    ``ctx`` (the scenario's axes, torque limits and geometry; its ``name`` heads the titles):
    ``positions.png``, ``torques.png`` and ``operator_force.png`` by the drawers a run's figures
    use (the records carry the run's names), then ``position_error.png`` and what the network and
    the hosts did, ``packet_age.png`` and ``lateness.png``. Returns the paths."""
    out = pathlib.Path(out)
    cols = Columns(pair.columns, pair.data)
    t = pair.t
    paths = [draw_positions(cols, ctx, out / "positions.png"), draw_torques(cols, ctx, out / "torques.png"),
             draw_operator_force(cols, ctx, out / "operator_force.png")]

    fig, ax = st.figure()
    err = position_error(pair)
    ax.semilogy(t, np.maximum(err, 1e-9), color="0.2")
    ax.set_xlabel(st.TIME_LABEL)
    ax.set_ylabel("|X_l - X_r| [m]")
    st.grid(ax)
    fig.suptitle(f"{ctx.name}: position error (both at the same tick)")
    paths.append(st.save(fig, out / "position_error.png"))

    fig, panels = st.figure(2, 1, sharex=True)
    for ax, (side, color) in zip(panels, (("local", st.LOCAL_COLOR), ("remote", st.REMOTE_COLOR)), strict=True):
        age = pair[f"{side}_peer_age"]
        ax.plot(t, age * 1e3, color=color, lw=0.8, label="age of the packet used")
        down = pair[f"{side}_link_up"] == 0.0
        if down.any():
            ax.fill_between(t, 0, np.nanmax(np.nan_to_num(age, nan=0.0)) * 1e3, where=down, color="0.85",
                            step="mid", label="link down (watchdog)")
        ax.set_ylabel(f"{side} [ms]")
        st.grid(ax)
        st.legend_outside(ax)
    panels[-1].set_xlabel(st.TIME_LABEL)
    fig.suptitle(f"{ctx.name}: delay seen by each side (network delay + packet age)")
    paths.append(st.save(fig, out / "packet_age.png"))

    fig, ax = st.figure()
    lateness = {side: np.sort(np.maximum(pair[f"{side}_lateness"], 1e-7)) * 1e6 for side in ("local", "remote")}
    low, high = min(v[0] for v in lateness.values()), max(v[-1] for v in lateness.values())
    ax.set_xscale("log")
    if high <= low:  # every tick on time (a console recording's ticks are not paced): a decade around it
        ax.set_xlim(low / 3.0, high * 3.0)
        ax.set_autoscalex_on(False)
    for side, color in (("local", st.LOCAL_COLOR), ("remote", st.REMOTE_COLOR)):
        late = lateness[side]
        ax.plot(late, np.linspace(0.0, 1.0, late.shape[0]), color=color, label=side)
    ax.set_xlabel("tick lateness [us]")
    ax.set_ylabel("fraction of ticks")
    st.grid(ax)
    st.legend_outside(ax)
    fig.suptitle(f"{ctx.name}: tick lateness (cumulative)")
    paths.append(st.save(fig, out / "lateness.png"))
    return paths
