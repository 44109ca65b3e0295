"""``animation.gif``: both robots moving, with their end-effector trails, the bases, the wall
and a time stamp; in the plane of two task axes or in 3-D from the fixed camera.

The frames are drawn on one figure on the Agg canvas.  Everything that does not move (axes,
ticks, labels, legend, the part of the scene under the arms) is rendered once into a
background; each frame restores it and draws only the artists that move and those stacked
above them, in matplotlib's own order (the same pixels as a full redraw; see
:func:`render_frames` with ``blit=False``).  The frames, read with ``canvas.buffer_rgba()``,
are mapped to one shared 64-colour palette, the pixels unchanged since the previous frame
made transparent, and assembled with Pillow (:func:`write_gif`).
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from PIL import Image

from . import style as st
from .context import Columns, FigureContext
from .workspace import coords, draw_plane, draw_wall, robot_handles, scene, setup_3d, wall_handles

__all__ = ["GIF_FRAME_MS", "GIF_MAX_FRAMES", "draw_animation", "render_frames", "write_gif"]

#: Upper bound on the number of GIF frames: a 150 s run is shown every 1.5 s of simulated
#: time, a 60 s one every 0.6 s (the paper's motions take several seconds, so the motion
#: stays readable); each frame costs about 6 ms to draw and encode.
GIF_MAX_FRAMES = 100
#: Display time of one GIF frame, milliseconds (about 14 frames per second; a multiple of
#: the GIF's 10 ms unit): 100 frames play in 7 s, as the former 150 frames at 50 ms did in
#: 7.5 s.
GIF_FRAME_MS = 70
#: The trails are drawn through at most about this many samples.
TRAIL_SAMPLES = 1500
#: Colours of the shared GIF palette.
GIF_COLORS = 64


@dataclass
class _Movie:
    """The animation's figure, its frame rows and how to show one of them."""

    canvas: FigureCanvasAgg
    ax: Axes
    rows: np.ndarray
    update: Callable[[int], None]
    moving: list[Artist]


def _movie(tr: Columns, ctx: FigureContext) -> _Movie:
    """Build the animation's figure with the moving artists empty."""
    dim, wall = ctx.dim, ctx.wall
    sc = scene(tr, ctx, GIF_MAX_FRAMES, every_row=True)
    trail_stride = max(1, tr.rows // TRAIL_SAMPLES)
    fig = Figure(figsize=st.GIF_FIGSIZE, dpi=st.GIF_DPI)
    canvas = FigureCanvasAgg(fig)
    stamp_box = {"boxstyle": "round", "facecolor": "white", "alpha": 0.85}
    title = f"{ctx.name}: local and remote robots"
    ax: Any
    if dim == 2:
        a, b = ctx.task_axes
        xlim, ylim = sc.view_2d()
        ax = fig.add_axes((0.11, 0.12, 0.64, 0.80))
        # Limits through the data limits (not set_xlim/set_ylim) so the equal aspect may
        # widen them to fill the axes; the arms' set_data later does not touch the data
        # limits, so the view stays fixed over the frames.
        ax.update_datalim([(xlim[0], ylim[0]), (xlim[1], ylim[1])])
        ax.margins(0.0)
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.set(xlabel=st.axis_label(a), ylabel=st.axis_label(b))
        ax.set_title(title, fontsize=st.TITLE_FONTSIZE)
        st.grid(ax)
        if wall is not None:
            draw_wall(ax, wall, sc.remote_tip[0])
        stamp = ax.text(0.03, 0.97, "", transform=ax.transAxes, va="top", ha="left",
                        family="monospace", zorder=7, bbox=stamp_box)
        legend_top = 0.92
    else:
        limits, aspect, view = sc.view_3d()
        ax = fig.add_axes((0.0, 0.02, 0.76, 0.88), projection="3d")
        if sc.corners is not None:
            draw_plane(ax, sc.corners)
        setup_3d(ax, limits, aspect, view, zoom=0.95)
        fig.suptitle(title, fontsize=st.TITLE_FONTSIZE)
        # In figure coordinates, above everything in the axes (as a figure text would be),
        # but an artist of the axes, so the frames redraw it with the arms.
        stamp = ax.text2D(0.03, 0.95, "", transform=fig.transFigure, va="top", ha="left",
                          family="monospace", zorder=7, bbox=stamp_box)
        fig.text(0.77, 0.08, f"camera\nelev {view[0]:.0f}°\nazim {view[1]:.0f}°",
                 fontsize="x-small", color="0.3")
        legend_top = 0.88
    empty: list[list[float]] = [[] for _ in range(dim)]
    (local_trail,) = ax.plot(*empty, color=st.LOCAL_COLOR, lw=1.0, alpha=0.5)
    (remote_trail,) = ax.plot(*empty, color=st.REMOTE_COLOR, lw=1.0, alpha=0.5, ls="--")
    (local_arm,) = ax.plot(*empty, "-o", color=st.LOCAL_COLOR, lw=3.0, ms=4, zorder=5)
    (remote_arm,) = ax.plot(*empty, "-o", color=st.REMOTE_COLOR, lw=3.0, ms=4, zorder=4)
    # Planar chains share their base (the origin): draw each distinct base once.
    ax.plot(*coords(np.unique(sc.bases, axis=0)), marker="^", ms=10 if dim == 2 else 9, color="k",
            ls="", zorder=6)
    handles = robot_handles(3.0, 4)
    if wall is not None:
        handles += wall_handles(dim)
    fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.77, legend_top),
               fontsize=st.LEGEND_FONTSIZE)

    def show(line: Line2D, pts: np.ndarray) -> None:
        if dim == 2:
            line.set_data(pts[:, 0], pts[:, 1])
        else:
            line.set_data_3d(*coords(pts))  # type: ignore[attr-defined]

    frame_of = {int(r): i for i, r in enumerate(sc.rows)}

    def update(r: int) -> None:
        i = frame_of[r]
        trail = np.r_[np.arange(0, r, trail_stride), r]
        show(local_trail, sc.local_tip[trail])
        show(remote_trail, sc.remote_tip[trail])
        show(local_arm, sc.local[i])
        show(remote_arm, sc.remote[i])
        stamp.set_text(f"t = {sc.t[r]:7.2f} s")

    return _Movie(canvas, ax, sc.rows, update,
                  [local_trail, remote_trail, local_arm, remote_arm, stamp])


def _foreground(ax: Axes, moving: list[Artist]) -> list[Artist]:
    """The artists of ``ax`` a frame redraws, in drawing order: the moving ones and every
    artist the axes draws after the first of them.

    The axes draws its artists sorted by zorder, ties in the order they were added (a
    stable sort of :meth:`~matplotlib.axes.Axes.get_children`); everything before the
    first moving artist is the same in every frame.  Call after a draw, so computed
    zorders (the 3-D axes' collections) are final.
    """
    own = {id(a) for group in (ax.lines, ax.collections, ax.patches, ax.texts, ax.artists)
           for a in group}
    ordered = sorted((a for a in ax.get_children() if id(a) in own and a.get_visible()),
                     key=lambda a: a.get_zorder())
    ids = {id(a) for a in moving}
    first = next(i for i, a in enumerate(ordered) if id(a) in ids)
    return ordered[first:]


def render_frames(tr: Columns, ctx: FigureContext, *, blit: bool = True) -> Iterator[np.ndarray]:
    """The animation's frames, copies of the canvas's RGBA buffer (``uint8``, shape
    (height, width, 4), opaque), one per frame row.

    With ``blit`` (the default) the still part of the figure is rendered once and each
    frame redraws only its foreground (see :func:`_foreground`) over it; without, every
    frame is a full redraw of the figure (the reference the blitted frames equal, pixel
    for pixel: the figure's own artists, drawn after the axes, are the legend, the title
    and the camera note, none over the moving artists, so all of them are background).
    """
    movie = _movie(tr, ctx)
    canvas, ax = movie.canvas, movie.ax
    if not blit:
        for r in movie.rows:
            movie.update(int(r))
            canvas.draw()
            yield np.array(canvas.buffer_rgba())
        return
    movie.update(int(movie.rows[0]))  # the foreground is found with the artists in place
    canvas.figure.draw_without_rendering()
    foreground = _foreground(ax, movie.moving)
    for a in foreground:
        a.set_animated(True)
    canvas.draw()  # the background: every artist but the foreground
    background = canvas.copy_from_bbox(canvas.figure.bbox)
    for r in movie.rows:
        movie.update(int(r))
        canvas.restore_region(background)
        for a in foreground:
            ax.draw_artist(a)
        yield np.array(canvas.buffer_rgba())


def write_gif(frames: Iterable[np.ndarray], path: str | pathlib.Path) -> pathlib.Path:
    """Assemble RGB or opaque RGBA frames (``uint8``, (height, width, 3 or 4)) into a looping
    GIF, each frame lasting :data:`GIF_FRAME_MS` ms.

    The palette (:data:`GIF_COLORS` colours, median cut) is made once from the first frame,
    which has every colour used (arms, trails, wall, text), and shared by all frames (no
    flicker).  After the first frame, a pixel equal to the previous frame's is written as
    the transparent index (index :data:`GIF_COLORS`, outside the palette's colours), so the
    decoder keeps what it shows and the frames compress well; Pillow's own per-frame
    palette optimisation is not needed and is off.
    """
    palette: Image.Image | None = None
    colors: list[int] = []
    images: list[Image.Image] = []
    previous: np.ndarray | None = None
    transparent = np.uint8(GIF_COLORS)
    for frame in frames:
        image = Image.fromarray(np.ascontiguousarray(frame))
        if image.mode == "RGBA":
            image = image.convert("RGB")  # cheaper than slicing the array
        if palette is None:
            palette = image.quantize(colors=GIF_COLORS, method=Image.Quantize.MEDIANCUT)
            # The palette's colours, then black up to 2 * GIF_COLORS entries (the size the
            # GIF stores anyway); the transparent index is the first padding entry.
            colors = list(palette.getpalette() or [])[:3 * GIF_COLORS]
            colors += [0] * (3 * 2 * GIF_COLORS - len(colors))
            index = np.asarray(palette)
            delta = index
        else:
            index = np.asarray(image.quantize(palette=palette, dither=Image.Dither.NONE))
            delta = np.where(index != previous, index, transparent)
        previous = index
        out = Image.fromarray(delta, mode="P")
        out.putpalette(colors)
        images.append(out)
    target = pathlib.Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(target, format="GIF", save_all=True, append_images=images[1:],
                   duration=GIF_FRAME_MS, loop=0, optimize=False, transparency=GIF_COLORS,
                   disposal=1)
    return target


def draw_animation(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``animation.gif`` (see :func:`bilateral.plots.plot_animation`)."""
    return write_gif(render_frames(tr, ctx), path)
