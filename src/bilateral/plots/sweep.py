"""Figures of a parameter sweep: outcome (or metric) maps, metric-versus-parameter lines and
Monte Carlo distributions.

Every function reads a results *table*: a mapping of column name to a 1-D array with one
entry per sweep point. The columns read are::

    status                      str: "converged", "bounded", "diverged" or "failed"
    final_position_error        m, |X_l - X_r| at the end (nan when failed)
    time_to_converge_1mm        s, first time after which the error stays < 1 mm (nan: never)
    peak_position_error         m
    theorem1_holds              bool, the Theorem 1 certificate of the point
    <varied parameter path>     float (or str for a categorical parameter), e.g.
                                "controller.phi", "channel.forward.amplitude"

and, for a heatmap coloured by a metric, that column (any numeric column: ``margin_38``,
``saturated_fraction_local``, ...). A missing column raises ``KeyError`` naming it.

Figures follow :mod:`bilateral.plots.style`. NaN values, tables where every point failed,
single-point and empty tables are drawn without errors or warnings (a panel with nothing to
show says so).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.colors import LogNorm, Normalize, to_rgba
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import LogFormatterSciNotation, LogLocator, NullFormatter

from . import style as st
from .style import STATUS_COLORS, THEOREM_COLOR

__all__ = [
    "COLOR_CHOICES",
    "STATUSES",
    "STATUS_COLORS",
    "plot_sweep_distributions",
    "plot_sweep_heatmap",
    "plot_sweep_line",
    "write_sweep_figures",
]

#: Outcome of a sweep point, in display order.
STATUSES = ("converged", "bounded", "diverged", "failed")
#: The ``color`` of a heatmap: ``"status"`` or one of the numeric columns of a sweep's
#: ``results.parquet`` (any other numeric column of a table works too).
COLOR_CHOICES = (
    "status", "final_position_error", "time_to_converge_1mm", "peak_position_error",
    "saturated_fraction_local", "saturated_fraction_remote", "lyapunov_largest_increase",
    "margin_31_local", "margin_31_remote", "margin_38", "margin_38_per_joint", "point_seconds",
)
#: At most this many tick labels per heatmap axis.
MAX_TICKS = 12
#: Cells annotated with their value in the heatmap (metric or fraction converged), at most.
MAX_ANNOTATED_CELLS = 144
#: Cell borders are drawn on heatmaps with at most this many cells per axis.
MAX_GRID_LINES = 25
#: Number of histogram bins, at most.
HIST_BINS = 30
#: A positive parameter is drawn on a log axis when max / min reaches this ratio.
LOG_AXIS_RATIO = 100.0
#: A positive heatmap metric gets a log colour scale when max / min exceeds this ratio.
LOG_COLOR_RATIO = 100.0
#: Colour of a heatmap cell whose points have no value of the metric (nan).
NO_VALUE_COLOR = "0.78"

_MIN_DECADES = 1.2

_METRICS = (
    ("final_position_error", "final $\\|X_l - X_r\\|$ [m]", True),
    ("time_to_converge_1mm", "time to 1 mm [s]", False),
    ("peak_position_error", "peak $\\|X_l - X_r\\|$ [m]", False),
)
#: Axis and colour-bar labels of the known metrics; other columns are labelled by name.
METRIC_LABELS = {
    **{name: label for name, label, _ in _METRICS},
    "saturated_fraction_local": "fraction of samples saturated (local)",
    "saturated_fraction_remote": "fraction of samples saturated (remote)",
    "lyapunov_largest_increase": "largest rise of $V$ [J]",
    "margin_31_local": "margin of condition (31), local",
    "margin_31_remote": "margin of condition (31), remote",
    "margin_38": "margin of condition (38)",
    "margin_38_per_joint": "margin of condition (38) per joint",
    "point_seconds": "seconds per point [s]",
}
_FILES = {"heatmap": "sweep_heatmap.png", "line": "sweep_line.png",
          "distributions": "sweep_distributions.png"}


# ----------------------------------------------------------------------------- reading the table
class _Table:
    """Columns of a sweep table, checked for equal length, looked up by name."""

    def __init__(self, table: Mapping[str, Any]) -> None:
        if not isinstance(table, Mapping):
            raise TypeError(f"table must be a mapping of column name to array, got {type(table).__name__}")
        self._raw = table
        lengths = {name: np.asarray(col).reshape(-1).shape[0] for name, col in table.items()}
        if len(set(lengths.values())) > 1:
            detail = ", ".join(f"{k}: {v}" for k, v in lengths.items())
            raise ValueError(f"table columns differ in length ({detail})")
        self.size = next(iter(lengths.values()), 0)

    def _get(self, name: str) -> np.ndarray:
        try:
            col = self._raw[name]
        except KeyError:
            raise KeyError(f"sweep table has no column {name!r}") from None
        return np.asarray(col).reshape(-1)

    def status(self) -> np.ndarray:
        s = np.asarray([str(v) for v in self._get("status")], dtype=object)
        unknown = sorted(set(s) - set(STATUSES))
        if unknown:
            raise ValueError(f"status {unknown[0]!r} is not one of {', '.join(STATUSES)}")
        return s

    def numbers(self, name: str) -> np.ndarray:
        """A numeric column as float64; None and non-numbers become nan."""
        col = self._get(name)
        if col.dtype.kind in "fiub":
            return col.astype(np.float64)
        return np.array([_to_float(v) for v in col], dtype=np.float64)

    def holds(self) -> np.ndarray:
        """``theorem1_holds`` as bool (nan or None count as False)."""
        col = self._get("theorem1_holds")
        if col.dtype.kind == "b":
            return col.copy()
        return np.array([bool(v) if _to_float(v) == _to_float(v) else False for v in col], dtype=bool)

    def parameter(self, name: str) -> tuple[np.ndarray, list, bool]:
        """A varied column: (position of each point in ``levels``, ``levels``, numeric).

        ``levels`` are the sorted unique values (nan or None dropped; their points get
        position -1). A column whose every value converts to a float is numeric.
        """
        col = self._get(name)
        values = [None if _is_missing(v) else v for v in col]
        numeric = all(v is None or _is_number(v) for v in values)
        if numeric:
            present = sorted({float(v) for v in values if v is not None})
            index = {v: i for i, v in enumerate(present)}
            pos = np.array([-1 if v is None else index[float(v)] for v in values], dtype=np.int64)
        else:
            labels = sorted({str(v) for v in values if v is not None})
            by_label = {v: i for i, v in enumerate(labels)}
            pos = np.array([-1 if v is None else by_label[str(v)] for v in values], dtype=np.int64)
            return pos, labels, numeric
        return pos, present, numeric


def _to_float(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _is_number(v: Any) -> bool:
    if isinstance(v, (bool, np.bool_)):
        return False
    if isinstance(v, (int, float, np.integer, np.floating)):
        return True
    if isinstance(v, str):
        return not math.isnan(_to_float(v)) if v.strip() else False
    return False


def _is_missing(v: Any) -> bool:
    if v is None:
        return True
    if isinstance(v, (float, np.floating)):
        return math.isnan(float(v))
    return False


def _points(n: int) -> str:
    return f"{n} point" if n == 1 else f"{n} points"


def _labels(levels: Sequence[Any]) -> list[str]:
    """Tick labels of sorted unique values: 3 significant digits, more if two would read
    the same."""
    if not levels or not isinstance(levels[0], float):
        return [str(v) for v in levels]
    for digits in range(3, 13):
        labels = [f"{v:.{digits}g}" for v in levels]
        if len(set(labels)) == len(labels):
            break
    return labels


# ----------------------------------------------------------------------------- drawing helpers
def _status_handles(counts: Mapping[str, int] | None = None) -> list[Patch]:
    def label(s: str) -> str:
        return s if counts is None else f"{s} ({counts.get(s, 0)})"

    return [Patch(facecolor=STATUS_COLORS[s], edgecolor="0.3", label=label(s)) for s in STATUSES]


def _theorem_handle() -> Patch:
    return Patch(facecolor="none", edgecolor=THEOREM_COLOR, hatch="///", lw=2.0, label="Theorem 1 holds")


def _tick_positions(count: int) -> np.ndarray:
    step = max(1, math.ceil(count / MAX_TICKS))
    return np.arange(0, count, step)


def _use_log(values: np.ndarray) -> bool:
    """Log axis for positive values spanning at least :data:`LOG_AXIS_RATIO`."""
    v = values[np.isfinite(values)]
    return bool(v.size >= 2 and v.min() > 0.0 and v.max() / v.min() >= LOG_AXIS_RATIO)


def _cells_per_point(*positions: np.ndarray) -> int:
    """Largest number of points sharing one combination of positions (0 if none)."""
    if not positions:
        return 0
    valid = np.all(np.stack(positions) >= 0, axis=0)
    keys = np.stack([p[valid] for p in positions], axis=1)
    if keys.shape[0] == 0:
        return 0
    _, counts = np.unique(keys, axis=0, return_counts=True)
    return int(counts.max())


# ----------------------------------------------------------------------------- heatmap
def colorable_columns(table: Mapping[str, Any]) -> list[str]:
    """What a heatmap can be coloured by: ``"status"`` and every numeric column of ``table``
    (numbers, nan or None; not booleans), in table order."""
    tb = _Table(table)
    names = ["status"]
    for name in table:
        if name == "status":
            continue
        col = tb._get(name)
        if col.dtype.kind in "fiu" or (col.dtype.kind == "O" and
                                      all(_is_missing(v) or _is_number(v) for v in col)):
            names.append(name)
    return names


def _check_color(table: Mapping[str, Any], color: str) -> None:
    """``ValueError`` naming ``color`` and the available columns unless a heatmap can be
    coloured by it."""
    available = colorable_columns(table)
    if color in available:
        return
    why = "is not numeric" if color in table else "is not a column of the sweep table"
    raise ValueError(f"color {color!r} {why}; available: {', '.join(available)}")


def _title(scenario_name: str | None, text: str) -> str:
    """``text`` (a title starting with "sweep"), preceded by the scenario's name if given."""
    return f"{scenario_name} {text}" if scenario_name else text


def _metric_label(name: str) -> str:
    return METRIC_LABELS.get(name, name)


def _metric_norm(values: np.ndarray) -> tuple[Normalize, bool]:
    """Colour scale of a metric grid: log when the finite values are positive and span more
    than :data:`LOG_COLOR_RATIO`, linear otherwise; ``(norm, log)``."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return Normalize(0.0, 1.0), False
    lo, hi = float(v.min()), float(v.max())
    if lo > 0.0 and hi / lo > LOG_COLOR_RATIO:
        return LogNorm(lo, hi), True
    if hi == lo:
        half = 0.5 * abs(lo) if lo != 0.0 else 0.5
        lo, hi = lo - half, hi + half
    return Normalize(lo, hi), False


def plot_sweep_heatmap(table: Mapping[str, Any], x: str, y: str, path: str | pathlib.Path, *,
                       color: str = "status", scenario_name: str | None = None) -> pathlib.Path:
    """Outcome or metric map over two varied parameters.

    The axes are the sorted unique values of columns ``x`` and ``y`` (one cell each, evenly
    spaced whatever the values: a log-spaced sweep reads as a regular grid), labelled with
    the parameter paths. With ``color="status"`` and one point per cell, a cell's colour is
    its status (:data:`STATUS_COLORS`, with a legend); with several (seeds, or parameters
    not on the axes), it is the fraction of its points that converged (0..1 colour scale).
    With ``color`` a numeric column, a cell's colour is the value of its point (the median
    of its points' finite values), on a colour bar with a log scale when the values are
    positive and span more than two decades; a cell whose points have no value (nan) is
    grey. Small grids are annotated with the cells' values. Cells where ``theorem1_holds``
    is True for every point are hatched and the region is outlined. Cells without a point
    stay blank.

    Parameters
    ----------
    table : mapping of str to array_like
        The sweep table (see the module docstring); needs ``status``,
        ``theorem1_holds``, ``x``, ``y`` and ``color``.
    x, y : str
        Columns of the horizontal and the vertical axis (parameter paths).
    path : str or path-like
        PNG to write; missing parent directories are created.
    color : str, optional
        ``"status"`` (default) or a numeric column (:data:`COLOR_CHOICES`, e.g.
        ``"final_position_error"``, ``"margin_38"``).
    scenario_name : str, optional
        Named in the title.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    KeyError
        If a needed column is missing.
    ValueError
        If ``x == y``, the columns differ in length, a status is unknown or ``color`` is not
        a column a heatmap can be coloured by (the message lists those).
    """
    if x == y:
        raise ValueError(f"x and y are the same column {x!r}; a heatmap needs two parameters")
    tb = _Table(table)
    status, holds = tb.status(), tb.holds()
    _check_color(table, color)
    px, xlevels, _ = tb.parameter(x)
    py, ylevels, _ = tb.parameter(y)
    nx, ny = max(len(xlevels), 1), max(len(ylevels), 1)
    on_grid = (px >= 0) & (py >= 0)
    cell_of: dict[tuple[int, int], list[int]] = {}
    for i in np.nonzero(on_grid)[0]:
        cell_of.setdefault((int(py[i]), int(px[i])), []).append(int(i))
    count = np.zeros((ny, nx), dtype=np.int64)
    holds_all = np.zeros((ny, nx), dtype=bool)
    for (r, c), members in cell_of.items():
        count[r, c] = len(members)
        holds_all[r, c] = bool(np.all(holds[members]))
    several = int(count.max(initial=0)) > 1

    fig, ax = st.figure()
    extent = (-0.5, nx - 0.5, -0.5, ny - 0.5)
    handles: list[Any] = []
    if color == "status" and not several:
        rgba = np.ones((ny, nx, 4))
        for (r, c), members in cell_of.items():
            rgba[r, c] = to_rgba(STATUS_COLORS[status[members[-1]]])
        ax.imshow(rgba, origin="lower", extent=extent, aspect="auto", interpolation="nearest")
        title = "outcome"
        handles += _status_handles({s: int(np.sum(status == s)) for s in STATUSES})
    else:
        grid = np.full((ny, nx), np.nan)
        if color == "status":
            for (r, c), members in cell_of.items():
                grid[r, c] = float(np.mean(status[members] == "converged"))
            norm, log, label = Normalize(0.0, 1.0), False, "fraction of points converged"
            title = f"fraction converged (up to {_points(int(count.max()))} per cell)"
        else:
            values = tb.numbers(color)
            for (r, c), members in cell_of.items():
                finite = values[members][np.isfinite(values[members])]
                if finite.size:
                    grid[r, c] = float(np.median(finite))
            norm, log = _metric_norm(grid)
            label = _metric_label(color)
            title = (f"median {color} (up to {_points(int(count.max()))} per cell)" if several
                     else color)
            if np.any((count > 0) & ~np.isfinite(grid)):
                handles.append(Patch(facecolor=NO_VALUE_COLOR, edgecolor="0.6", label="no value (nan)"))
        cmap = matplotlib.colormaps[st.SEQUENTIAL_CMAP].with_extremes(bad=NO_VALUE_COLOR)
        image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", extent=extent, aspect="auto",
                          interpolation="nearest", cmap=cmap, norm=norm)
        fig.colorbar(image, ax=ax, label=label + (" (log scale)" if log else ""), pad=0.02)
        # Cells without a point stay blank, not "no value".
        blank = np.zeros((ny, nx, 4))
        blank[count == 0] = (1.0, 1.0, 1.0, 1.0)
        ax.imshow(blank, origin="lower", extent=extent, aspect="auto", interpolation="nearest")
        if nx * ny <= MAX_ANNOTATED_CELLS:
            _annotate_cells(ax, grid, count, norm, cmap, fraction=color == "status")
    _draw_cell_grid(ax, nx, ny)
    _draw_theorem_region(ax, holds_all)

    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    for axis, levels, n in ((ax.xaxis, xlevels, nx), (ax.yaxis, ylevels, ny)):
        ticks = _tick_positions(n)
        labels = _labels(levels)
        axis.set_ticks(ticks, [labels[k] if k < len(labels) else "" for k in ticks])
    ax.tick_params(axis="x", labelrotation=45 if nx > 6 else 0)
    ax.set(xlabel=x, ylabel=y)
    ax.set_title(_title(scenario_name, f"sweep: {title}, {int(on_grid.sum())} of {_points(tb.size)}"),
                 fontsize=st.TITLE_FONTSIZE)

    handles.append(_theorem_handle())
    if np.any(count == 0):
        handles.append(Patch(facecolor="white", edgecolor="0.6", label="no point"))
    if not on_grid.any():
        st.note(ax, "no point with both parameters set", clear_x=True)
    # Beside the axes (right of the colorbar when there is one), so no cell is hidden.
    fig.legend(handles=handles, loc="outside right upper", fontsize=st.LEGEND_FONTSIZE)
    return st.save(fig, path)


def _annotate_cells(ax: Axes, grid: np.ndarray, count: np.ndarray, norm: Normalize, cmap: Any,
                    *, fraction: bool) -> None:
    """Write each cell's value in it, dark on light colours and light on dark ones."""
    for r, c in zip(*np.nonzero(count)):
        v = grid[r, c]
        if not math.isfinite(v):
            continue
        red, green, blue, _ = cmap(norm(v))
        light = 0.299 * red + 0.587 * green + 0.114 * blue > 0.5
        ax.text(c, r, f"{v:.2f}" if fraction else f"{v:.2g}", ha="center", va="center",
                fontsize="x-small", color="black" if light else "white", zorder=5)


def _draw_cell_grid(ax: Axes, nx: int, ny: int) -> None:
    """Thin white lines between cells (left out on a dense grid, where they would dominate)."""
    if max(nx, ny) > MAX_GRID_LINES:
        return
    segs = [[(c - 0.5, -0.5), (c - 0.5, ny - 0.5)] for c in range(1, nx)]
    segs += [[(-0.5, r - 0.5), (nx - 0.5, r - 0.5)] for r in range(1, ny)]
    if segs:
        ax.add_collection(LineCollection(segs, colors="white", linewidths=0.6, zorder=2))


def _draw_theorem_region(ax: Axes, region: np.ndarray) -> None:
    """Hatch the cells of ``region`` (rows = y, columns = x) and outline its border."""
    ny, nx = region.shape
    segs = []
    for r, c in zip(*np.nonzero(region)):
        ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1.0, 1.0, fill=False, hatch="///", lw=0.0,
                               edgecolor=to_rgba(THEOREM_COLOR, 0.55), zorder=3))
        if r == 0 or not region[r - 1, c]:
            segs.append([(c - 0.5, r - 0.5), (c + 0.5, r - 0.5)])
        if r == ny - 1 or not region[r + 1, c]:
            segs.append([(c - 0.5, r + 0.5), (c + 0.5, r + 0.5)])
        if c == 0 or not region[r, c - 1]:
            segs.append([(c - 0.5, r - 0.5), (c - 0.5, r + 0.5)])
        if c == nx - 1 or not region[r, c + 1]:
            segs.append([(c + 0.5, r - 0.5), (c + 0.5, r + 0.5)])
    if segs:
        ax.add_collection(LineCollection(segs, colors=THEOREM_COLOR, linewidths=2.5, zorder=4,
                                         capstyle="projecting"))


# ----------------------------------------------------------------------------- line
def plot_sweep_line(table: Mapping[str, Any], x: str, path: str | pathlib.Path, *,
                    scenario_name: str | None = None) -> pathlib.Path:
    """Metrics against one varied parameter.

    Three panels sharing the horizontal axis: the final position error (log scale when
    positive values exist), the time to converge within 1 mm and the peak position error,
    each point a marker coloured by its status. With several points per value of ``x``,
    a grey line joins the medians. A point without a value (nan: failed, or never
    converged) is drawn as a hollow marker at the top edge of its panel. Values of ``x``
    where ``theorem1_holds`` is True for every point are shaded. A positive ``x`` spanning
    two decades or more gets a log axis; a categorical ``x`` is drawn at evenly spaced
    positions labelled with its values.

    Parameters
    ----------
    table : mapping of str to array_like
        The sweep table; needs ``status``, ``theorem1_holds``, the three metrics and ``x``.
    x : str
        The varied parameter (column name = parameter path).
    path : str or path-like
        PNG to write.
    scenario_name : str, optional
        Named in the title.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    KeyError
        If a needed column is missing.
    """
    tb = _Table(table)
    status, holds = tb.status(), tb.holds()
    pos, levels, numeric = tb.parameter(x)
    if numeric:
        xv = np.array([levels[p] if p >= 0 else np.nan for p in pos], dtype=np.float64)
        centers = np.asarray(levels, dtype=np.float64)
    else:
        xv = np.where(pos >= 0, pos, -1).astype(np.float64)
        xv[pos < 0] = np.nan
        centers = np.arange(len(levels), dtype=np.float64)
    logx = numeric and _use_log(centers)
    level_holds = np.array([bool(np.all(holds[pos == k])) for k in range(len(levels))], dtype=bool)

    fig, axes = st.figure(3, 1, sharex=True, figsize=st.LINE_FIGSIZE)
    several = _cells_per_point(pos) > 1
    for ax, (name, label, log) in zip(axes, _METRICS):
        values = tb.numbers(name)
        ok = np.isfinite(values) & np.isfinite(xv)
        positive = ok & (values > 0.0)
        use_log = log and bool(positive.any())
        shown = positive if use_log else ok
        _shade_theorem(ax, centers, level_holds, logx)
        # Grey line through the median of each value of x (the values themselves, one per x).
        med_x, med_y = [], []
        for k, cx in enumerate(centers):
            sel = shown & (pos == k)
            if sel.any():
                med_x.append(cx)
                med_y.append(float(np.median(values[sel])))
        if numeric and len(med_x) > 1:
            ax.plot(med_x, med_y, color="0.45", lw=1.0, zorder=2)
        elif med_x and several:  # categories: a bar at each median, not a line across them
            ax.plot(med_x, med_y, ls="", marker="_", ms=22, mew=1.5, color="0.45", zorder=2)
        for s in STATUSES:
            sel = shown & (status == s)
            if sel.any():
                ax.plot(xv[sel], values[sel], ls="", marker="o", ms=5,
                        mfc=STATUS_COLORS[s], mec="0.2", mew=0.5, zorder=3)
            missing = ~ok & np.isfinite(xv) & (status == s)
            if missing.any():
                ax.plot(xv[missing], np.full(missing.sum(), 0.96), ls="", marker="^", ms=6, mfc="none",
                        mec=STATUS_COLORS[s], mew=1.4, transform=ax.get_xaxis_transform(), zorder=3,
                        clip_on=False)
        if use_log:
            ax.set_yscale("log")
        if not shown.any():
            st.note(ax, "no finite value")
        elif np.any(~ok & np.isfinite(xv)):
            _headroom(ax, use_log)  # keep the nan markers at the top edge clear of the data
        ax.set_ylabel(label, fontsize="small")
        st.grid(ax)
    if logx:
        axes[-1].set_xscale("log")
    if not numeric:
        axes[-1].set_xticks(centers, [str(v) for v in levels])
    _set_xlimits(axes[-1], centers, logx)
    axes[-1].set_xlabel(x)

    handles: list[Any] = _status_handles({s: int(np.sum(status == s)) for s in STATUSES})
    handles.append(Patch(facecolor=to_rgba(THEOREM_COLOR, 0.15), edgecolor="none", label="Theorem 1 holds"))
    handles.append(Line2D([], [], ls="", marker="^", ms=6, mfc="none", mec="0.3", mew=1.4,
                          label="no value (nan)\nat the top edge"))
    if numeric:
        handles.append(Line2D([], [], color="0.45", lw=1.0,
                              label="median per value" if several else "points joined"))
    elif several:
        handles.append(Line2D([], [], ls="", marker="_", ms=14, mew=1.5, color="0.45",
                              label="median per value"))
    st.legend_outside(axes[0], handles=handles)
    fig.suptitle(_title(scenario_name, f"sweep over {x}: {_points(tb.size)}"))
    return st.save(fig, path)


def _headroom(ax: Axes, log: bool, fraction: float = 0.86) -> None:
    """Raise the top of the y range so the data fill only its lower ``fraction``."""
    lo, hi = ax.get_ylim()
    if log:
        a, b = math.log10(lo), math.log10(hi)
        ax.set_ylim(lo, 10.0 ** (a + (b - a) / fraction))
    else:
        ax.set_ylim(lo, lo + (hi - lo) / fraction)


def _shade_theorem(ax: Axes, centers: np.ndarray, holds: np.ndarray, logx: bool) -> None:
    """Shade the parameter intervals around the values where Theorem 1 holds."""
    if centers.size == 0 or not holds.any():
        return
    coord = np.log10(centers) if logx else centers
    if coord.size > 1:
        gaps = np.diff(coord)
        mids = coord[:-1] + 0.5 * gaps
        lo = np.r_[coord[0] - 0.5 * gaps[0], mids]
        hi = np.r_[mids, coord[-1] + 0.5 * gaps[-1]]
    else:
        half = 0.5 if logx or coord[0] == 0.0 else 0.5 * abs(coord[0])
        lo, hi = coord - half, coord + half
    k = 0
    while k < holds.size:
        if not holds[k]:
            k += 1
            continue
        j = k
        while j + 1 < holds.size and holds[j + 1]:
            j += 1
        a, b = lo[k], hi[j]
        if logx:
            a, b = 10.0 ** a, 10.0 ** b
        ax.axvspan(a, b, color=THEOREM_COLOR, alpha=0.15, lw=0.0, zorder=0)
        k = j + 1


def _set_xlimits(ax: Axes, centers: np.ndarray, logx: bool) -> None:
    if centers.size == 0:
        ax.set_xlim(-1.0, 1.0)
        return
    if logx:
        lc = np.log10(centers)
        span = max(lc[-1] - lc[0], 1.0)
        ax.set_xlim(10.0 ** (lc[0] - 0.06 * span), 10.0 ** (lc[-1] + 0.06 * span))
        return
    span = float(centers[-1] - centers[0])
    if span == 0.0:
        half = 0.6 if centers[0] == 0.0 else 0.6 * abs(centers[0])
        ax.set_xlim(centers[0] - half, centers[0] + half)
    else:
        ax.set_xlim(centers[0] - 0.06 * span, centers[-1] + 0.06 * span)


# ----------------------------------------------------------------------------- distributions
def plot_sweep_distributions(table: Mapping[str, Any], path: str | pathlib.Path, *,
                             scenario_name: str | None = None) -> pathlib.Path:
    """Distributions over all points of a sweep (a Monte Carlo study).

    Four panels: histograms of the time to converge within 1 mm, of the final position
    error (logarithmic bins) and of the peak position error, and the count of each status.
    Histograms use the finite values only; each panel title says how many points that is.

    Parameters
    ----------
    table : mapping of str to array_like
        The sweep table; needs ``status`` and the three metrics.
    path : str or path-like
        PNG to write.
    scenario_name : str, optional
        Named in the title.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    KeyError
        If a needed column is missing.
    """
    tb = _Table(table)
    status = tb.status()
    fig, axes = st.figure(2, 2, figsize=st.DISTRIBUTION_FIGSIZE)
    panels = (
        (axes[0, 0], "time_to_converge_1mm", "time to converge within 1 mm [s]", False, "never converged"),
        (axes[0, 1], "final_position_error", "final $\\|X_l - X_r\\|$ [m]", True, "no value"),
        (axes[1, 0], "peak_position_error", "peak $\\|X_l - X_r\\|$ [m]", False, "no value"),
    )
    for ax, name, label, log, missing_label in panels:
        values = tb.numbers(name)
        finite = values[np.isfinite(values)]
        dropped = 0
        use_log = False
        positive = finite[finite > 0.0]
        # log bins only when the values span more than a decade: narrow spreads (every
        # Monte Carlo point within 10 %) read better on linear bins
        if log and positive.size and positive.max() > 10.0 * positive.min():
            use_log = True
            dropped = int(np.sum(finite <= 0.0))
            finite = positive
        if finite.size:
            bins = _bins(finite, use_log)
            ax.hist(finite, bins=bins, color="tab:blue", edgecolor="white", lw=0.5)
            if use_log:
                ax.set_xscale("log")
                _widen_log_axis(ax, bins)
        else:
            st.note(ax, "no finite value", clear_x=True)
        missing = tb.size - finite.size - dropped
        extra = f", {missing} {missing_label}" if missing else ""
        if dropped:
            extra += f", {dropped} <= 0 not shown"
        ax.set_title(f"{finite.size} of {_points(tb.size)}{extra}", fontsize="small")
        ax.set(xlabel=label, ylabel="points")
        st.grid(ax)
    ax = axes[1, 1]
    counts = [int(np.sum(status == s)) for s in STATUSES]
    bars = ax.bar(range(len(STATUSES)), counts, color=[STATUS_COLORS[s] for s in STATUSES],
                  edgecolor="0.3", lw=0.6)
    ax.bar_label(bars, labels=[str(c) for c in counts], fontsize="small", padding=2)
    ax.set_xticks(range(len(STATUSES)), list(STATUSES))
    ax.set_ylim(0.0, max(max(counts), 1) * 1.18)
    ax.set(ylabel="points", title="outcome")
    ax.title.set_fontsize("small")
    st.grid(ax)
    fig.suptitle(_title(scenario_name, f"sweep distributions: {_points(tb.size)}"))
    return st.save(fig, path)


def _widen_log_axis(ax: Axes, bins: np.ndarray) -> None:
    """Readable ticks on a log x axis: at least :data:`_MIN_DECADES` in view and, on an
    axis spanning few decades, labels at 1, 2 and 5 times the powers of 10 only (the
    default labels every minor tick there, and the labels collide)."""
    a, b = math.log10(bins[0]), math.log10(bins[-1])
    if b - a < _MIN_DECADES:
        mid = 0.5 * (a + b)
        a, b = mid - 0.5 * _MIN_DECADES, mid + 0.5 * _MIN_DECADES
        ax.set_xlim(10.0 ** a, 10.0 ** b)
    if b - a < 3.0:
        ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _bins(values: np.ndarray, log: bool) -> np.ndarray:
    """Histogram bin edges covering ``values`` (finite; positive when ``log``)."""
    lo, hi = float(values.min()), float(values.max())
    count = int(min(HIST_BINS, max(5, math.ceil(math.sqrt(values.size)))))
    if log:
        a, b = math.log10(lo), math.log10(hi)
        if b - a < 1e-9:
            a, b = a - 0.1, b + 0.1
        return np.logspace(a, b, count + 1)
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        half = 0.5 * abs(lo) if lo != 0.0 else 0.5
        lo, hi = lo - half, hi + half
    return np.linspace(lo, hi, count + 1)


# ----------------------------------------------------------------------------- everything
def write_sweep_figures(table: Mapping[str, Any], varied: Sequence[str],
                        out_dir: str | pathlib.Path, *, color: str = "status",
                        scenario_name: str | None = None) -> list[pathlib.Path]:
    """Write the figures that suit a sweep into ``out_dir``.

    * two or more varied parameters: ``sweep_heatmap.png`` over the first two, coloured by
      ``color`` (points differing only in the others share a cell), plus
      ``sweep_distributions.png`` when a cell holds several points;
    * one varied parameter (numeric or categorical): ``sweep_line.png``, plus
      ``sweep_distributions.png`` when a value holds several points (seeds);
    * none: ``sweep_distributions.png``.

    Parameters
    ----------
    table : mapping of str to array_like
        The sweep table (see the module docstring).
    varied : sequence of str
        Paths of the varied parameters, each a column of ``table``.
    out_dir : str or path-like
        Directory to write into (created if missing).
    color : str, optional
        What the heatmap's cells show: ``"status"`` (default: the outcome, or the fraction
        converged with several points per cell) or a numeric column such as
        ``"final_position_error"``, ``"time_to_converge_1mm"``, ``"peak_position_error"``,
        ``"margin_38"`` (see :data:`COLOR_CHOICES`). Checked whatever the number of varied
        parameters.
    scenario_name : str, optional
        The swept scenario, named in every title.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order above.

    Raises
    ------
    KeyError
        If a varied parameter or a needed column is missing from ``table`` (checked
        before anything is written).
    ValueError
        If ``varied`` repeats a parameter, or ``color`` is not ``"status"`` nor a numeric
        column of ``table`` (the message names it and the available ones); checked before
        anything is written.
    """
    varied = list(varied)
    if len(set(varied)) != len(varied):
        raise ValueError(f"varied repeats a parameter: {varied!r}")
    tb = _Table(table)
    tb.status()
    for name in [*varied, "theorem1_holds", *(m for m, _, _ in _METRICS)]:
        tb._get(name)  # fail before writing anything
    _check_color(table, color)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[pathlib.Path] = []
    if len(varied) >= 2:
        px, _, _ = tb.parameter(varied[0])
        py, _, _ = tb.parameter(varied[1])
        written.append(plot_sweep_heatmap(table, varied[0], varied[1], out / _FILES["heatmap"],
                                          color=color, scenario_name=scenario_name))
        several = _cells_per_point(px, py) > 1
    elif len(varied) == 1:
        pos, _, _ = tb.parameter(varied[0])
        written.append(plot_sweep_line(table, varied[0], out / _FILES["line"], scenario_name=scenario_name))
        several = _cells_per_point(pos) > 1
    else:
        several = True
    if several:
        written.append(plot_sweep_distributions(table, out / _FILES["distributions"],
                                                scenario_name=scenario_name))
    return written
