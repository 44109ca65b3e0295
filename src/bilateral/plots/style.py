"""The one style of every figure: the Agg backend, sizes, colours, fonts and the helpers
that create, decorate and save a figure.

Figures are drawn with matplotlib's object-oriented API on the Agg canvas: no figure is
registered with :mod:`matplotlib.pyplot`, so none is left open, and importing this module
selects the non-interactive Agg backend.
"""

from __future__ import annotations

import math
import pathlib
from typing import Any

import matplotlib

matplotlib.use("Agg")

from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = [
    "AXIS_COLORS",
    "CONTROLLER_COLORS",
    "DPI",
    "FIGSIZE",
    "LOCAL_COLOR",
    "REMOTE_COLOR",
    "STATUS_COLORS",
    "THEOREM_COLOR",
    "axis_label",
    "figure",
    "grid",
    "legend_outside",
    "note",
    "pixel_width",
    "save",
]

# ----------------------------------------------------------------------------- sizes
#: Resolution of every PNG, dots per inch.
DPI = 110
#: Size of every PNG, inches (880 x 495 pixels at :data:`DPI`).
FIGSIZE = (8.0, 4.5)
#: Size of the three-panel sweep line chart, inches.
LINE_FIGSIZE = (8.0, 5.6)
#: Size of the 2 x 2 sweep distribution figure, inches.
DISTRIBUTION_FIGSIZE = (9.0, 6.0)
#: Size of ``compare_torques.png``, inches (one panel per joint needs more room).
TORQUE_FIGSIZE = (9.6, 5.4)
#: Size of a GIF frame, inches, and its resolution (576 x 396 pixels).
GIF_FIGSIZE = (6.4, 4.4)
GIF_DPI = 90

# ----------------------------------------------------------------------------- fonts
#: Font size of legends and small annotations.
LEGEND_FONTSIZE = "small"
#: Font size of titles that share a figure with a suptitle or a long text.
TITLE_FONTSIZE = "medium"

# ----------------------------------------------------------------------------- colours
#: Colour of the local (operator) robot in every figure.
LOCAL_COLOR = "tab:blue"
#: Colour of the remote robot in every figure.
REMOTE_COLOR = "tab:red"
#: Colour of joint k (cycled) in the per-joint figures.
JOINT_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")
#: Colour of each task axis in the per-axis figures.
AXIS_COLORS = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
#: Colour of the wall: its line (2-D), the edge and face of its plane (3-D), its solid side.
WALL_COLOR = "k"
WALL_EDGE_COLOR = "0.25"
WALL_FACE_RGB = (0.45, 0.45, 0.45)
WALL_SOLID_COLOR = "0.9"
#: Opacity of the wall plane in the 3-D figures.
WALL_ALPHA = 0.25
#: Colour of each sweep outcome.
STATUS_COLORS = {"converged": "#2ca02c", "bounded": "#f0b400", "diverged": "#d62728", "failed": "#8c8c8c"}
#: Colour of the Theorem 1 region (hatching, outline, shading) in the sweep figures.
THEOREM_COLOR = "#1f4e99"
#: Colour of each known controller in the comparison figures; others cycle through
#: :data:`EXTRA_COLORS`.
CONTROLLER_COLORS = {"npd": "tab:blue", "pd": "tab:red", "npd-nosubtask": "tab:green", "wave": "tab:purple",
                     "tdpa": "tab:orange", "pd-joint": "tab:brown"}
EXTRA_COLORS = ("tab:pink", "tab:olive", "tab:cyan", "tab:gray")
#: Colour map of the numeric sweep heatmaps.
SEQUENTIAL_CMAP = "viridis"
#: Grid opacity.
GRID_ALPHA = 0.35

#: Label of every time axis.
TIME_LABEL = "time $t$ [s]"


# ----------------------------------------------------------------------------- helpers
def axis_label(axis: str) -> str:
    """Label of a task-space axis: ``"x"`` -> ``"X [m]"``."""
    return f"{axis.upper()} [m]"


def figure(nrows: int = 1, ncols: int = 1, figsize: tuple[float, float] = FIGSIZE,
           **subplot_kw: Any) -> tuple[Figure, Any]:
    """A constrained-layout figure on the Agg canvas and its axes (``fig.subplots``
    keywords, ``squeeze=True`` unless given)."""
    fig = Figure(figsize=figsize, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **{"squeeze": True, **subplot_kw})


def pixel_width(fig: Figure) -> int:
    """Width of ``fig`` in pixels at its resolution (an upper bound on any axes' width)."""
    return math.ceil(fig.get_figwidth() * fig.dpi)


def save(fig: Figure, path: str | pathlib.Path) -> pathlib.Path:
    """Write ``fig`` as a PNG at :data:`DPI` (missing parent directories are created)."""
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, format="png")
    return out


def legend_outside(ax: Axes, **kw: Any) -> None:
    """Legend to the right of the axes, so it never hides data.

    ``loc="best"`` is avoided on purpose: it is slow (and warns) on long trajectories.
    """
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              fontsize=LEGEND_FONTSIZE, **kw)


def grid(ax: Axes) -> None:
    """The light grid of every 2-D panel."""
    ax.grid(True, alpha=GRID_ALPHA)


def note(ax: Axes, text: str, *, clear_y: bool = True, clear_x: bool = False) -> None:
    """A centred message in an otherwise empty panel; its meaningless ticks removed."""
    if clear_y:
        ax.set_yticks([])
    if clear_x:
        ax.set_xticks([])
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.35",
            fontsize=TITLE_FONTSIZE, wrap=True)
