"""``animation.gif``: both robots moving, with their end-effector trails, the bases, the wall
and a time stamp; in the plane of two task axes or in 3-D from the fixed camera.

Frames are rendered on the Agg canvas, read with ``canvas.buffer_rgba()``, quantized to one
shared 64-colour palette and assembled with Pillow.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from PIL import Image

from . import style as st
from .context import Columns, FigureContext
from .workspace import coords, draw_plane, draw_wall, robot_handles, scene, setup_3d, wall_handles

__all__ = ["GIF_FRAME_MS", "GIF_MAX_FRAMES", "draw_animation"]

#: Upper bound on the number of GIF frames.
GIF_MAX_FRAMES = 150
#: Display time of one GIF frame, milliseconds (20 frames per second).
GIF_FRAME_MS = 50
#: The trails are drawn through at most about this many samples.
TRAIL_SAMPLES = 1500


def write_gif(canvas: FigureCanvasAgg, frames_rows: np.ndarray, update: Callable[[int], None],
              path: str | pathlib.Path) -> pathlib.Path:
    """Render one frame per row of ``frames_rows`` (``update(row)`` first) into a GIF."""
    palette: Image.Image | None = None
    frames: list[Image.Image] = []
    for r in frames_rows:
        update(int(r))
        canvas.draw()
        rgb = np.asarray(canvas.buffer_rgba())[..., :3]
        image = Image.fromarray(np.ascontiguousarray(rgb))
        if palette is None:
            # One palette for all frames (no flicker); the first frame has every colour
            # used (arms, trails, wall, text).
            palette = image.quantize(colors=64, method=Image.Quantize.MEDIANCUT)
            frames.append(palette)
        else:
            frames.append(image.quantize(palette=palette, dither=Image.Dither.NONE))
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(out, format="GIF", save_all=True, append_images=frames[1:],
                   duration=GIF_FRAME_MS, loop=0)
    return out


def draw_animation(tr: Columns, ctx: FigureContext, path: str | pathlib.Path) -> pathlib.Path:
    """``animation.gif`` (see :func:`bilateral.plots.plot_animation`)."""
    dim, wall = ctx.dim, ctx.wall
    sc = scene(tr, ctx, GIF_MAX_FRAMES, every_row=True)
    trail_stride = max(1, tr.rows // TRAIL_SAMPLES)
    fig = Figure(figsize=st.GIF_FIGSIZE, dpi=st.GIF_DPI)
    canvas = FigureCanvasAgg(fig)
    stamp_box = {"boxstyle": "round", "facecolor": "white", "alpha": 0.85}
    title = f"{ctx.name}: local and remote robots"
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
        stamp = fig.text(0.03, 0.95, "", va="top", ha="left", family="monospace", bbox=stamp_box)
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

    return write_gif(canvas, sc.rows, update, path)
