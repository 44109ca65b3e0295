"""Workspace figures of a run: the end-effector paths and link snapshots of both robots, in
the plane of two task axes or in 3-D, with the wall; and the geometry they (and the
animation) share.

With two task axes the figures are drawn in their plane; with three, with
:mod:`mpl_toolkits.mplot3d` from a fixed camera (see :func:`camera`).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the "3d" projection)
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from . import style as st
from .context import AXIS_NAMES, Columns, FigureContext, WallPlane, joint_counts

__all__ = ["CAMERA_AZIM", "CAMERA_ELEV", "SNAPSHOT_COUNT", "SNAPSHOT_COUNT_3D", "draw_paths",
           "draw_snapshots"]

#: Number of snapshot instants in ``snapshots.png``.
SNAPSHOT_COUNT = 8
#: Number of snapshot instants in ``snapshots.png`` with three task axes.
SNAPSHOT_COUNT_3D = 5
#: Fixed camera of the 3-D figures, degrees (see :func:`camera`).
CAMERA_ELEV = 20.0
CAMERA_AZIM = -60.0
#: Angle, degrees, between the camera's horizontal direction and a vertical wall.
CAMERA_GRAZE = 15.0
#: "Infinite" length at robot scale [m] of the drawn 2-D wall (clipped to the axes).
_WALL_REACH = 1e3


# --------------------------------------------------------------------------- #
# Robot geometry
# --------------------------------------------------------------------------- #
def forward_kinematics(q: np.ndarray, lengths: Sequence[float]) -> np.ndarray:
    """Joint positions of a planar serial arm based at the origin.

    Parameters
    ----------
    q : ndarray, shape (rows, k)
        Joint angles, rad; the absolute angle of link i is ``q1 + .. + qi``.
    lengths : sequence of float, length k
        Link lengths, m.

    Returns
    -------
    ndarray, shape (rows, k + 1, 2)
        Base (the origin), the k - 1 intermediate joints and the end-effector.
    """
    lengths_arr = np.asarray(lengths, dtype=np.float64)
    theta = np.cumsum(q, axis=1)
    links = np.stack([lengths_arr * np.cos(theta), lengths_arr * np.sin(theta)], axis=-1)
    base = np.zeros((q.shape[0], 1, 2))
    return np.concatenate([base, np.cumsum(links, axis=1)], axis=1)


class Robot:
    """Joint positions of one robot in task-axes coordinates.

    With link points the callable is evaluated only at the rows asked for (rows with a
    non-finite ``q`` give NaN points) and the end-effector path is read from the
    ``<side>_<axis>`` columns.  Otherwise the planar chain of the link lengths is evaluated
    at every row (its two coordinates are the first two task axes; a third is 0).
    """

    def __init__(self, tr: Columns, ctx: FigureContext, side: str) -> None:
        n, m = joint_counts(ctx, tr)
        self.q = tr.joints(f"{side}_q", n if side == "local" else m)
        self.dim = ctx.dim
        self._select = [AXIS_NAMES.index(a) for a in ctx.task_axes]
        self._fn = ctx.link_points(side)
        self.all_points: np.ndarray | None
        if self._fn is not None:
            self.all_points = None
            self.tip = tr.block([f"{side}_{a}" for a in ctx.task_axes])
        else:
            planar = forward_kinematics(self.q, ctx.link_lengths(side) or ())
            if self.dim == 3:
                planar = np.concatenate([planar, np.zeros((*planar.shape[:2], 1))], axis=2)
            self.all_points = planar
            self.tip = planar[:, -1]

    def points(self, rows: np.ndarray) -> np.ndarray:
        """Joint positions at ``rows``, shape (len(rows), k, dim)."""
        rows = np.asarray(rows, dtype=int).reshape(-1)
        if self.all_points is not None:
            return self.all_points[rows]
        fn = self._fn
        assert fn is not None
        evaluated: list[np.ndarray | None] = []
        for r in rows:
            q = self.q[r]
            if not np.all(np.isfinite(q)):
                evaluated.append(None)  # a diverged row: nothing to draw
                continue
            with np.errstate(all="ignore"):
                pts = np.asarray(fn(q.copy()), dtype=np.float64)
            if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
                raise ValueError(f"link_points must return a (k, 3) array, got shape {pts.shape}")
            evaluated.append(pts[:, self._select])
        first = next((p.shape[0] for p in evaluated if p is not None), None)
        if first is None:  # every row diverged: the shape from the zero configuration
            first = np.asarray(fn(np.zeros(self.q.shape[1])), dtype=np.float64).reshape(-1, 3).shape[0]
        k = first
        out = np.full((rows.size, k, self.dim), np.nan)
        for i, found in enumerate(evaluated):
            if found is not None:
                out[i] = found
        return out

    def points_for_bounds(self, drawn: np.ndarray) -> np.ndarray:
        """Every row's joints of a planar chain (cheap); else the ``drawn`` ones."""
        return self.all_points if self.all_points is not None else drawn


def base_of(arm: np.ndarray) -> np.ndarray:
    """First finite base point (joint 0) of ``arm`` (rows, k, dim); else the origin."""
    base = arm[:, 0]
    finite = np.all(np.isfinite(base), axis=1)
    return base[int(np.argmax(finite))] if finite.any() else np.zeros(arm.shape[2])


def evenly_spaced_rows(t: np.ndarray, count: int) -> np.ndarray:
    """Row indices nearest to ``count`` instants evenly spaced in time."""
    count = max(1, min(count, t.size))
    finite = np.isfinite(t)
    if not finite.all() or np.any(np.diff(t) < 0):
        return np.unique(np.linspace(0, t.size - 1, count).round().astype(int))
    targets = np.linspace(t[0], t[-1], count)
    idx = np.searchsorted(t, targets).clip(0, t.size - 1)
    # searchsorted gives the first row >= target; take the nearer neighbour.
    prev = (idx - 1).clip(0, t.size - 1)
    nearer_prev = np.abs(t[prev] - targets) < np.abs(t[idx] - targets)
    idx = np.where(nearer_prev, prev, idx)
    return np.unique(idx)


@dataclass(frozen=True)
class Scene:
    """Both robots at ``count`` evenly spaced rows, their whole tip paths and the view.

    ``local``/``remote`` are (len(rows), k, dim) link points at ``rows``; ``bases`` (2, dim);
    ``xlim``/``ylim`` (two task axes) or ``limits``/``aspect``/``corners``/``view`` (three)
    frame every drawn arm, the bases, the tip paths and the wall.
    """

    t: np.ndarray
    rows: np.ndarray
    local: np.ndarray
    remote: np.ndarray
    local_tip: np.ndarray
    remote_tip: np.ndarray
    bases: np.ndarray
    wall: WallPlane | None
    bounds: np.ndarray  # every point the view must cover, (p, dim)
    corners: np.ndarray | None = None  # the wall plane patch, three task axes

    def view_2d(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return finite_bounds(self.bounds)

    def view_3d(self) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
        limits, aspect = finite_box(self.bounds)
        return limits, aspect, camera(self.wall, self.remote_tip[0])


def scene(tr: Columns, ctx: FigureContext, count: int, *, every_row: bool = False) -> Scene:
    """The :class:`Scene` of ``count`` rows; with ``every_row`` the view also covers the
    planar chains' joints at every row (an animation frames them all)."""
    robot_l, robot_r = Robot(tr, ctx, "local"), Robot(tr, ctx, "remote")
    rows = evenly_spaced_rows(tr.t, count)
    local, remote = robot_l.points(rows), robot_r.points(rows)
    bases = np.stack([base_of(local), base_of(remote)])
    dim, wall = ctx.dim, ctx.wall
    arms = [robot_l.points_for_bounds(local), robot_r.points_for_bounds(remote)] if every_row \
        else [local, remote]
    pts = [p.reshape(-1, dim) for p in (*arms, robot_l.tip, robot_r.tip, bases)]
    corners = None
    if wall is not None and dim == 2:
        pts.append(wall_projection(wall, robot_r.tip).reshape(1, 2))
    elif wall is not None:
        # Under the paths and the drawn arms, so the plane is seen in context.
        corners = wall_patch(wall, np.concatenate([robot_l.tip, robot_r.tip, local.reshape(-1, 3),
                                                   remote.reshape(-1, 3)]))
        pts.append(corners)
    return Scene(tr.t, rows, local, remote, robot_l.tip, robot_r.tip, bases, wall,
                 np.concatenate(pts), corners)


# --------------------------------------------------------------------------- #
# 2-D drawing helpers
# --------------------------------------------------------------------------- #
def wall_geometry(wall: WallPlane) -> tuple[np.ndarray, np.ndarray, float]:
    """Unit normal, unit tangent and offset of the wall line (two task axes)."""
    n_hat = wall.n_hat
    return n_hat, np.array([-n_hat[1], n_hat[0]]), wall.position


def free_normal(wall: WallPlane, free_point: np.ndarray) -> np.ndarray:
    """Unit wall normal pointing to the side of ``free_point`` (the free side).

    When ``free_point`` is on the wall or not finite, the normal is taken to point into
    free space.
    """
    free_point = np.asarray(free_point, dtype=np.float64).reshape(-1)
    side = float(free_point @ wall.n_hat) - wall.position
    return -wall.n_hat if side < 0.0 else wall.n_hat


def wall_projection(wall: WallPlane, points: np.ndarray) -> np.ndarray:
    """Foot, on the wall, of the finite point of ``points`` closest to it."""
    n_hat, offset = wall.n_hat, wall.position
    pts = points[np.all(np.isfinite(points), axis=1)]
    if pts.size == 0:
        return offset * n_hat
    dist = pts @ n_hat - offset
    p = pts[int(np.argmin(np.abs(dist)))]
    return p - (float(p @ n_hat) - offset) * n_hat


def _wall_line(wall: WallPlane) -> np.ndarray:
    n_hat, tangent, offset = wall_geometry(wall)
    p0 = offset * n_hat
    return np.array([p0 - _WALL_REACH * tangent, p0 + _WALL_REACH * tangent])


def draw_wall(ax: Axes, wall: WallPlane, free_point: np.ndarray) -> None:
    """Draw the wall as an infinite line with the solid side hatched.

    The solid side is the one not containing ``free_point`` (the remote end-effector's
    start).  Neither artist changes the data limits; add the wall's relevant point to them
    (see :func:`wall_projection`) to keep it in view.
    """
    ends = _wall_line(wall)
    # add_artist, unlike axline and add_line/add_patch, leaves the data limits alone, so the
    # wall never stretches the view.
    ax.add_artist(Line2D(ends[:, 0], ends[:, 1], color=st.WALL_COLOR, lw=2.0, zorder=3))
    into_solid = -_WALL_REACH * free_normal(wall, free_point)
    corners = np.array([ends[0], ends[1], ends[1] + into_solid, ends[0] + into_solid])
    ax.add_artist(Polygon(corners, closed=True, facecolor=st.WALL_SOLID_COLOR, edgecolor="0.55",
                          hatch="///", linewidth=0.0, zorder=0))


def draw_wall_reference(ax: Axes, wall: WallPlane) -> None:
    """Draw the wall's line only, thin and dashed, without changing limits."""
    ends = _wall_line(wall)
    ax.add_artist(Line2D(ends[:, 0], ends[:, 1], color="0.35", lw=1.2, ls=(0, (4, 3)), zorder=1))


def finite_bounds(points: np.ndarray, margin: float = 0.08,
                  min_span: float = 0.1) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis limits covering the finite (x, y) ``points`` with a relative margin."""
    pts = points.reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.size == 0:
        return (-1.0, 1.0), (-1.0, 1.0)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = max(float(np.max(hi - lo)), min_span)
    center = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo), 0.5 * min_span) + margin * span
    return ((center[0] - half[0], center[0] + half[0]),
            (center[1] - half[1], center[1] + half[1]))


# --------------------------------------------------------------------------- #
# 3-D drawing helpers (three task axes: x, y, z)
# --------------------------------------------------------------------------- #
def plane_basis(n_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane normal to ``n_hat`` (3,).

    Axis-aligned when ``n_hat`` is: the first is built from the world axis least aligned
    with the normal.
    """
    helper = np.zeros(3)
    helper[int(np.argmin(np.abs(n_hat)))] = 1.0
    t1 = np.cross(n_hat, helper)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(n_hat, t1)


def wall_patch(wall: WallPlane, points: np.ndarray, margin: float = 0.1,
               min_span: float = 0.1) -> np.ndarray:
    """Corners (4, 3) of the piece of the wall plane under ``points``.

    The rectangle, in the plane's own axes, covers the projection of the finite ``points``
    onto the plane with a relative margin.
    """
    n_hat, offset = wall.n_hat, wall.position
    t1, t2 = plane_basis(n_hat)
    pts = points.reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.size:
        u, v = pts @ t1, pts @ t2
        lo = np.array([u.min(), v.min()])
        hi = np.array([u.max(), v.max()])
    else:
        lo = hi = np.zeros(2)
    span = max(float(np.max(hi - lo)), min_span)
    half = np.maximum(0.5 * (hi - lo), 0.5 * min_span) + margin * span
    c = 0.5 * (lo + hi)
    p0 = offset * n_hat
    uv = [(c[0] - half[0], c[1] - half[1]), (c[0] + half[0], c[1] - half[1]),
          (c[0] + half[0], c[1] + half[1]), (c[0] - half[0], c[1] + half[1])]
    return np.array([p0 + a * t1 + b * t2 for a, b in uv])


def finite_box(points: np.ndarray, margin: float = 0.08, min_span: float = 0.1,
               flat: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Limits (3, 2) and box aspect (3,) covering the finite (x, y, z) ``points``.

    The box aspect equals the limits' spans, so the data aspect is equal; each span is at
    least ``flat`` times the largest one (no flat slabs).
    """
    pts = points.reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.size == 0:
        return np.array([[-1.0, 1.0]] * 3), np.ones(3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = max(float(np.max(hi - lo)), min_span)
    half = np.maximum(np.maximum(0.5 * (hi - lo), 0.5 * min_span), 0.5 * flat * span)
    half = half + margin * span
    center = 0.5 * (lo + hi)
    return np.column_stack([center - half, center + half]), 2.0 * half


def camera(wall: WallPlane | None, free_point: np.ndarray) -> tuple[float, float]:
    """Fixed camera ``(elev, azim)``, degrees, of the 3-D figures.

    Without a wall: ``(CAMERA_ELEV, CAMERA_AZIM)`` = (20, -60).  With a wall the camera
    looks nearly along the plane from its free side (the side of ``free_point``), so the
    plane is seen almost edge-on: for a wall with a horizontal normal component
    (``hypot(n_x, n_y) >= 0.3``), elevation 20 and azimuth ``atan2(n_y, n_x) + 90 -
    CAMERA_GRAZE`` (the camera's horizontal direction 15 degrees off the plane, on its free
    side); for a (nearly) horizontal wall, azimuth -60 and elevation +-20, the sign of the
    free side's ``z``.
    """
    if wall is None:
        return CAMERA_ELEV, CAMERA_AZIM
    n_free = free_normal(wall, free_point)
    horizontal = float(np.hypot(n_free[0], n_free[1]))
    if horizontal < 0.3:
        return math.copysign(CAMERA_ELEV, n_free[2]), CAMERA_AZIM
    azim = math.degrees(math.atan2(n_free[1], n_free[0])) + 90.0 - CAMERA_GRAZE
    return CAMERA_ELEV, (azim + 180.0) % 360.0 - 180.0


def setup_3d(ax: Any, limits: np.ndarray, aspect: np.ndarray, view: tuple[float, float],
             zoom: float = 0.88) -> None:
    """Fixed limits, equal-ish box aspect, camera and axis labels.

    ``zoom`` < 1 shrinks the box inside its axes so the tick and axis labels stay inside
    the figure.
    """
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    ax.set_zlim(*limits[2])
    ax.set_box_aspect(tuple(float(a) for a in aspect), zoom=zoom)
    ax.view_init(elev=view[0], azim=view[1])
    ax.set_xlabel(st.axis_label("x"))
    ax.set_ylabel(st.axis_label("y"))
    ax.set_zlabel(st.axis_label("z"))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        # Few ticks: a short axis seen nearly end-on would crowd its labels.
        axis.set_major_locator(MaxNLocator(nbins=4))
    ax.tick_params(labelsize="small")


def draw_plane(ax: Any, corners: np.ndarray, faint: bool = False) -> None:
    """The wall plane patch: translucent face, dark edge (dashed if ``faint``)."""
    face = (*st.WALL_FACE_RGB, st.WALL_ALPHA * (0.4 if faint else 1.0))
    poly = Poly3DCollection([corners], facecolors=[face],
                            edgecolors="0.45" if faint else st.WALL_EDGE_COLOR,
                            linewidths=1.2, linestyles="--" if faint else "-")
    ax.add_collection3d(poly, autolim=False)


# --------------------------------------------------------------------------- #
# Legend entries shared by the workspace figures and the animation
# --------------------------------------------------------------------------- #
def robot_handles(lw: float, ms: float, base_ms: float = 8.0) -> list[Any]:
    """Legend entries of the two arms and the base marker."""
    return [
        Line2D([], [], color=st.LOCAL_COLOR, lw=lw, marker="o", ms=ms, label="local"),
        Line2D([], [], color=st.REMOTE_COLOR, lw=lw, marker="o", ms=ms, label="remote"),
        Line2D([], [], marker="^", ms=base_ms, color="k", ls="", label="base"),
    ]


def wall_handles(dim: int, *, reference: bool = False) -> list[Any]:
    """Legend entries of the wall (a line, or a plane patch in 3-D) and, with ``reference``,
    of its faint copy on the operator's side."""
    if dim == 2:
        handles: list[Any] = [Line2D([], [], color=st.WALL_COLOR, lw=2.0, label="wall")]
        if reference:
            handles.append(Line2D([], [], color="0.35", lw=1.2, ls=(0, (4, 3)),
                                  label="wall position (remote side)"))
        return handles
    handles = [Polygon(np.zeros((3, 2)), facecolor=(*st.WALL_FACE_RGB, st.WALL_ALPHA),
                       edgecolor=st.WALL_EDGE_COLOR, label="wall")]
    if reference:
        handles.append(Polygon(np.zeros((3, 2)), facecolor=(*st.WALL_FACE_RGB, 0.4 * st.WALL_ALPHA),
                               edgecolor="0.45", ls="--", label="wall position (remote side)"))
    return handles


def coords(points: np.ndarray) -> list[np.ndarray]:
    """The coordinate arrays of ``points`` (..., dim), for ``ax.plot(*coords(p))``."""
    return [points[..., k] for k in range(points.shape[-1])]


# --------------------------------------------------------------------------- #
# Figures
# --------------------------------------------------------------------------- #
def _path_handles(ms: float) -> list[Any]:
    return [
        Line2D([], [], color=st.LOCAL_COLOR, label="local end-effector"),
        Line2D([], [], color=st.REMOTE_COLOR, ls="--", label="remote end-effector"),
        Line2D([], [], ls="", marker="o", mfc="w", mec="k", ms=ms, label="start"),
        Line2D([], [], ls="", marker="s", mfc="w", mec="k", ms=ms, label="end"),
    ]


def draw_paths(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``paths.png``: both end-effector paths in task space (see :func:`bilateral.plots.plot_paths`)."""
    axes, wall, dim = ctx.task_axes, ctx.wall, ctx.dim
    local = tr.block([f"local_{a}" for a in axes])
    remote = tr.block([f"remote_{a}" for a in axes])
    ms = 8 if dim == 2 else 7
    fig, ax = st.figure(subplot_kw={"projection": "3d"} if dim == 3 else {})
    ax.plot(*coords(local), color=st.LOCAL_COLOR, lw=1.5)
    ax.plot(*coords(remote), color=st.REMOTE_COLOR, lw=1.5, ls="--")
    for pts, color in ((local, st.LOCAL_COLOR), (remote, st.REMOTE_COLOR)):
        finite = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
        if finite.size:  # start and last finite sample (a diverged run ends in NaN)
            for r, marker in ((finite[0], "o"), (finite[-1], "s")):
                ax.plot(*coords(pts[r:r + 1]), marker, ms=ms, mfc=color, mec="k", zorder=4)
    handles = _path_handles(ms)
    if wall is not None:
        handles += wall_handles(dim)
    if dim == 2:
        a, b = axes
        if wall is not None:
            # Keep the wall in view: include its point nearest to the remote path.
            ax.update_datalim([wall_projection(wall, remote)])
            draw_wall(ax, wall, remote[0])
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.set(xlabel=st.axis_label(a), ylabel=st.axis_label(b),
               title=f"{ctx.name}: end-effector paths in the {a.upper()}–{b.upper()} plane")
        st.grid(ax)
        anchor = (1.01, 1.0)
    else:
        bounds = [local, remote]
        if wall is not None:
            corners = wall_patch(wall, np.concatenate([local, remote]))
            draw_plane(ax, corners)
            bounds.append(corners)
        limits, aspect = finite_box(np.concatenate(bounds))
        view = camera(wall, remote[0])
        setup_3d(ax, limits, aspect, view, zoom=0.8)
        ax.set_title(f"{ctx.name}: end-effector paths in X–Y–Z\n"
                     f"(camera elev {view[0]:.0f}°, azim {view[1]:.0f}°)", fontsize=st.TITLE_FONTSIZE)
        anchor = (1.05, 1.0)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=anchor, borderaxespad=0.0,
              fontsize=st.LEGEND_FONTSIZE)
    return st.save(fig, path)


def draw_snapshots(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``snapshots.png``: link snapshots of both robots (see :func:`bilateral.plots.plot_snapshots`)."""
    dim = ctx.dim
    sc = scene(tr, ctx, SNAPSHOT_COUNT if dim == 2 else SNAPSHOT_COUNT_3D)
    wall, rows = sc.wall, sc.rows
    if dim == 2:
        fig, panels = st.figure(1, 2)
        alphas, lw, ms, base_ms, tip_alpha = np.linspace(0.2, 1.0, rows.size), 2.2, 3.5, 11, 0.35
        xlim, ylim = sc.view_2d()
    else:
        fig, panels = st.figure(1, 2, subplot_kw={"projection": "3d"})
        alphas, lw, ms, base_ms, tip_alpha = np.linspace(0.25, 1.0, rows.size), 2.0, 3.0, 9, 0.4
        limits, aspect, view = sc.view_3d()
    for ax, side in zip(panels, ("local", "remote")):
        arm, tip = (sc.local, sc.local_tip) if side == "local" else (sc.remote, sc.remote_tip)
        base = sc.bases[0 if side == "local" else 1]
        color = st.LOCAL_COLOR if side == "local" else st.REMOTE_COLOR
        ax.plot(*coords(tip), color=color, lw=0.8, alpha=tip_alpha, zorder=1)
        for alpha, i in zip(alphas, range(rows.size)):
            ax.plot(*coords(arm[i]), "-o", color=color, alpha=float(alpha), lw=lw, ms=ms, zorder=2)
        ax.plot(*coords(base[None]), marker="^", ms=base_ms, color="k", ls="", zorder=4)
        if dim == 2:
            if wall is not None and side == "remote":
                draw_wall(ax, wall, sc.remote_tip[0])
            elif wall is not None:
                # No wall on the operator's side: mark where the remote one is.
                draw_wall_reference(ax, wall)
            ax.set_xlim(*xlim)
            ax.set_ylim(*ylim)
            ax.set_aspect("equal", adjustable="box")
            ax.set(xlabel=st.axis_label(ctx.task_axes[0]), ylabel=st.axis_label(ctx.task_axes[1]),
                   title=f"{side} robot")
            st.grid(ax)
        else:
            if sc.corners is not None:
                # The operator's side has no wall: its position is drawn faint, dashed.
                draw_plane(ax, sc.corners, faint=side == "local")
            setup_3d(ax, limits, aspect, view)
            ax.set_title(f"{side} robot", fontsize=st.TITLE_FONTSIZE)
    handles = robot_handles(lw, ms)
    handles.insert(2, Line2D([], [], color="0.3", lw=0.8, label="end-effector path"))
    if wall is not None:
        handles += wall_handles(dim, reference=True)
    # Below the panels: equal-aspect panels are width-limited in this figure.
    fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=st.LEGEND_FONTSIZE)
    title = (f"{ctx.name}: {rows.size} snapshots, t = {sc.t[rows[0]]:.3g}–{sc.t[rows[-1]]:.3g} s "
             "(fainter = earlier")
    if dim == 2:
        fig.suptitle(title + ")")
    else:
        fig.suptitle(title + f"; camera elev {view[0]:.0f}°, azim {view[1]:.0f}°)",
                     fontsize=st.TITLE_FONTSIZE)
    return st.save(fig, path)
