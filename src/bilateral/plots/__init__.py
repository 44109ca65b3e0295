"""Figures, by family, in one style (:mod:`bilateral.plots.style`).

- :mod:`~bilateral.plots.figures`: the figures of one run, from its
  :class:`~bilateral.sim.run.RunResult` (:func:`write_figures`, ``plot_*``), drawing
  :mod:`~bilateral.plots.timeseries` (operator force, positions, STE, contact force,
  Lyapunov, torques), :mod:`~bilateral.plots.workspace` (paths and snapshots, 2-D and 3-D)
  and :mod:`~bilateral.plots.animation` (the GIF);
- :mod:`~bilateral.plots.context`: :class:`FigureContext`, what the figures read of the
  scenario;
- :mod:`~bilateral.plots.sweep`: sweep heatmaps, line charts and distributions;
- :mod:`~bilateral.plots.compare`: one scenario under several controllers, overlaid.

Importing this package selects matplotlib's Agg backend; no figure is registered with
:mod:`matplotlib.pyplot`.
"""

from __future__ import annotations

from . import style  # first: selects the Agg backend
from .compare import COMPARISON_FIGURES, write_comparison_figures
from .context import FigureContext, WallPlane
from .figures import (
    plot_animation,
    plot_contact_force,
    plot_lyapunov,
    plot_operator_force,
    plot_paths,
    plot_positions,
    plot_snapshots,
    plot_ste,
    plot_torques,
    write_figures,
)
from .sweep import (
    COLOR_CHOICES,
    STATUSES,
    plot_sweep_distributions,
    plot_sweep_heatmap,
    plot_sweep_line,
    write_sweep_figures,
)

__all__ = [
    "COLOR_CHOICES",
    "COMPARISON_FIGURES",
    "STATUSES",
    "FigureContext",
    "WallPlane",
    "plot_animation",
    "plot_contact_force",
    "plot_lyapunov",
    "plot_operator_force",
    "plot_paths",
    "plot_positions",
    "plot_snapshots",
    "plot_ste",
    "plot_sweep_distributions",
    "plot_sweep_heatmap",
    "plot_sweep_line",
    "plot_torques",
    "style",
    "write_comparison_figures",
    "write_figures",
    "write_sweep_figures",
]
