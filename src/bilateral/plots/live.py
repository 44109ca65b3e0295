"""Figures of a live pair (``bilateral report LOCAL_DIR REMOTE_DIR``): positions and their
error, what the network did (the age of the packet each tick used, against the delay
profile; the link state) and each node's tick lateness."""

from __future__ import annotations

import pathlib

import numpy as np

from bilateral.plots import style as st
from bilateral.sim.trajectory import Trajectory, position_error

__all__ = ["draw_live_report"]


def draw_live_report(pair: Trajectory, names: dict, out: pathlib.Path) -> list[pathlib.Path]:
    """Write ``positions.png``, ``position_error.png``, ``packet_age.png`` and ``lateness.png``
    into ``out`` from the two nodes' records joined tick by tick (``pair``:
    :func:`bilateral.io.records.pair_trajectory`, their common ticks; ``names``:
    ``{"scenario": ...}``). Returns the paths."""
    out = pathlib.Path(out)
    t, axes = pair.t, pair.task_axes
    paths = []
    fig, panels = st.figure(len(axes), 1, sharex=True)
    for ax, a in zip(panels, axes, strict=True):
        ax.plot(t, pair[f"local_{a}"], color=st.LOCAL_COLOR, label=f"local ${a}_l$")
        ax.plot(t, pair[f"remote_{a}"], color=st.REMOTE_COLOR, ls="--", label=f"remote ${a}_r$")
        ax.set_ylabel(st.axis_label(a))
        st.grid(ax)
        st.legend_outside(ax)
    panels[-1].set_xlabel(st.TIME_LABEL)
    fig.suptitle(f"{names['scenario']} live: end-effector positions")
    paths.append(st.save(fig, out / "positions.png"))

    fig, ax = st.figure()
    err = position_error(pair)
    ax.semilogy(t, np.maximum(err, 1e-9), color="0.2")
    ax.set_xlabel(st.TIME_LABEL)
    ax.set_ylabel("|X_l - X_r| [m]")
    st.grid(ax)
    fig.suptitle(f"{names['scenario']} live: position error (both at the same tick)")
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
    fig.suptitle(f"{names['scenario']} live: delay seen by each side (network delay + packet age)")
    paths.append(st.save(fig, out / "packet_age.png"))

    fig, ax = st.figure()
    for side, color in (("local", st.LOCAL_COLOR), ("remote", st.REMOTE_COLOR)):
        late = np.sort(np.maximum(pair[f"{side}_lateness"], 1e-7)) * 1e6
        ax.semilogx(late, np.linspace(0.0, 1.0, late.shape[0]), color=color, label=side)
    ax.set_xlabel("tick lateness [us]")
    ax.set_ylabel("fraction of ticks")
    st.grid(ax)
    st.legend_outside(ax)
    fig.suptitle(f"{names['scenario']} live: tick lateness (cumulative)")
    paths.append(st.save(fig, out / "lateness.png"))
    return paths
