"""Time of the figures and GIF of a run (``write_figures``), per figure, against a baseline
drawn in the same process.

For ``paper-s3`` (150 s, planar, 15 001 rows) and ``panda-wall`` (60 s, URDF robots, 3-D
figures), prints per file the best of ``--repeats`` timings of

- **fast**: the drawing functions ``write_figures`` calls (``bilateral.plots.figures.FIGURES``);
- **baseline**: the same figures drawn the way they were before: every curve through every
  sample (no :func:`~bilateral.plots.decimate.envelope`, the contact shading through every
  sample), ``savefig`` running the constrained layout in its own extra draw, and every GIF
  frame a full redraw of the figure (``render_frames(blit=False)``, the same frames, pixel for
  pixel) encoded with Pillow's per-frame palette optimisation;

their ratio, and the time of ``write_figures`` itself, cold (the first figures drawn in this
process: font and mathtext caches empty) and warm.  The two sides alternate, so a busy
machine slows both alike; the ratios are the numbers to compare between machines.

Run: ``.venv/bin/python benchmarks/bench_figures.py [--repeats N] [scenario ...]``.
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import tempfile
import time
from collections.abc import Callable, Iterator

import numpy as np
from PIL import Image

from bilateral.config.scenario import load_scenario
from bilateral.plots import animation, style, timeseries, write_figures
from bilateral.plots.context import Columns, FigureContext
from bilateral.plots.figures import FIGURES
from bilateral.sim.run import simulate

SCENARIOS = ("paper-s3", "panda-wall")


def _baseline_save(fig, path):
    """``style.save`` as it was: ``savefig`` with the layout engine on (one more draw)."""
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=style.DPI, format="png")
    return out


def _baseline_gif(tr: Columns, ctx: FigureContext, path) -> pathlib.Path:
    """Every frame a full redraw; one palette, each frame quantized and optimised by Pillow."""
    palette = None
    images = []
    for frame in animation.render_frames(tr, ctx, blit=False):
        image = Image.fromarray(np.ascontiguousarray(frame[..., :3]))
        if palette is None:
            palette = image.quantize(colors=animation.GIF_COLORS, method=Image.Quantize.MEDIANCUT)
            images.append(palette)
        else:
            images.append(image.quantize(palette=palette, dither=Image.Dither.NONE))
    out = pathlib.Path(path)
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:],
                   duration=animation.GIF_FRAME_MS, loop=0)
    return out


@contextlib.contextmanager
def baseline() -> Iterator[None]:
    """Decimation off and the old ``save`` while inside."""
    saved = timeseries.envelope, timeseries.run_ends, style.save
    timeseries.envelope = lambda x, y, buckets: (x, y)  # type: ignore[assignment]
    timeseries.run_ends = lambda x, mask: (x, mask)  # type: ignore[assignment]
    style.save = _baseline_save  # type: ignore[assignment]
    try:
        yield
    finally:
        timeseries.envelope, timeseries.run_ends, style.save = saved


def _best(best: float, fn: Callable[..., object], *args: object) -> float:
    """The smaller of ``best`` and the time of ``fn(*args)``."""
    t0 = time.perf_counter()
    fn(*args)
    return min(best, time.perf_counter() - t0)


def bench(name: str, repeats: int) -> None:
    t0 = time.perf_counter()
    result = simulate(load_scenario(name), progress=False)
    print(f"\n{name}: {result.trajectory.data.shape[0]} rows, {result.message} "
          f"(simulated in {time.perf_counter() - t0:.1f} s)")
    tr, ctx = Columns.of(result), FigureContext.of(result)
    out = pathlib.Path(tempfile.mkdtemp(prefix=f"bench-figures-{name}-"))
    cold = _best(np.inf, write_figures, result, out / "cold")
    figures = [(f, draw) for f, draw, needs_wall in FIGURES if ctx.wall is not None or not needs_wall]
    fast = dict.fromkeys([f for f, _ in figures], np.inf)
    base = dict(fast)
    whole = np.inf
    for _ in range(repeats):
        for filename, draw in figures:
            with baseline():
                reference = _baseline_gif if filename == "animation.gif" else draw
                base[filename] = _best(base[filename], reference, tr, ctx, out / f"base-{filename}")
            fast[filename] = _best(fast[filename], draw, tr, ctx, out / filename)
        whole = _best(whole, write_figures, result, out / "warm")
    print(f"{'file':<20} {'baseline s':>10} {'fast s':>8} {'ratio':>7}")
    for filename, _ in figures:
        print(f"{filename:<20} {base[filename]:>10.3f} {fast[filename]:>8.3f} "
              f"{base[filename] / fast[filename]:>6.1f}x")
    total_base, total_fast = sum(base.values()), sum(fast.values())
    print(f"{'sum':<20} {total_base:>10.3f} {total_fast:>8.3f} {total_base / total_fast:>6.1f}x")
    print(f"write_figures: cold {cold:.3f} s, warm {whole:.3f} s (best of {repeats}); GIF: at most "
          f"{animation.GIF_MAX_FRAMES} frames at {1000 / animation.GIF_FRAME_MS:.0f} fps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--repeats", type=int, default=3, help="best of N (default 3)")
    args = parser.parse_args()
    for name in args.scenarios:
        bench(name, args.repeats)


if __name__ == "__main__":
    main()
