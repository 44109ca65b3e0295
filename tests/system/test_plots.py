"""Tests of :mod:`bilateral.plots` (the figures of one run) on a synthetic trajectory of a
planar two-link / three-link pair, and on a short simulated run."""

from __future__ import annotations

import pathlib
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from PIL import Image

from bilateral import plots
from bilateral.config.scenario import load_scenario
from bilateral.model import forces
from bilateral.plots import animation, style
from bilateral.plots.context import Columns
from bilateral.plots.decimate import envelope, run_ends
from bilateral.plots.workspace import forward_kinematics
from bilateral.sim.run import RunResult, simulate
from bilateral.sim.trajectory import Trajectory
from conftest import capture_figures as _capture_figures

LOCAL_LINKS = [0.5, 0.4]
REMOTE_LINKS = [0.4, 0.35, 0.25]
TORQUE_LIMIT_LOCAL = [10.0, 8.0]
TORQUE_LIMIT_REMOTE = [15.0, 10.0, 5.0]

PNG_NAMES = [
    "operator_force.png",
    "positions.png",
    "paths.png",
    "ste.png",
    "contact_force.png",
    "snapshots.png",
    "lyapunov.png",
    "torques.png",
]
ALL_NAMES = [*PNG_NAMES, "animation.gif"]


def _fk_tip(q: np.ndarray, lengths: list[float]) -> np.ndarray:
    theta = np.cumsum(q, axis=1)
    return np.column_stack([(np.asarray(lengths) * np.cos(theta)).sum(axis=1),
                            (np.asarray(lengths) * np.sin(theta)).sum(axis=1)])


def make_trajectory(rows: int = 2000, t_end: float = 20.0, with_wall: bool = True):
    """Synthetic trajectory with every simulator column: ``(columns, data, wall_x)``.

    Joints move sinusoidally; end-effector positions are the forward
    kinematics of the joint angles; with a wall, the remote end-effector
    penetrates it part of the time and a penalty force pushes it back.
    """
    t = np.linspace(0.0, t_end, rows)
    w = 2.0 * np.pi / 10.0
    ql = np.column_stack([0.6 + 0.5 * np.sin(w * t), 1.4 + 0.4 * np.sin(1.5 * w * t + 0.3)])
    td = t - 0.2
    qr = np.column_stack([0.7 + 0.5 * np.sin(w * td), 0.9 + 0.3 * np.sin(1.5 * w * td),
                          0.5 + 0.3 * np.cos(0.7 * w * t)])
    qld = np.gradient(ql, t, axis=0)
    qrd = np.gradient(qr, t, axis=0)
    pl = _fk_tip(ql, LOCAL_LINKS)
    pr = _fk_tip(qr, REMOTE_LINKS)

    k = np.arange(1, 4)
    remote_cmd = 14.0 * np.sin(0.9 * w * t[:, None] + k) * np.array([1.0, 0.9, 0.6])
    local_cmd = 11.0 * np.sin(1.1 * w * t[:, None] + k[:2]) * np.array([1.0, 0.8])
    local_tau = np.clip(local_cmd, -np.array(TORQUE_LIMIT_LOCAL), TORQUE_LIMIT_LOCAL)
    remote_tau = np.clip(remote_cmd, -np.array(TORQUE_LIMIT_REMOTE), TORQUE_LIMIT_REMOTE)
    ste = 0.5 * np.exp(-t[:, None]) * np.sin(3.0 * t[:, None] + k)
    op = np.column_stack([5.0 * np.sin(w * t), 3.0 * np.cos(w * t)])

    wall_x = float(np.quantile(pr[:, 0], 0.25))
    if with_wall:
        depth = np.maximum(0.0, wall_x - pr[:, 0])
        env = np.column_stack([2000.0 * depth, np.zeros(rows)])
    else:
        env = np.zeros((rows, 2))
    coord = env * (1.0 + 0.05 * np.sin(3.0 * t))[:, None] + 0.2 * np.sin(w * t)[:, None]
    delays = np.column_stack([0.1 + 0.05 * np.sin(t), 0.12 + 0.04 * np.cos(t)])
    lyap = 2.0 * np.exp(-0.3 * t) + 0.1 * (1.0 + np.sin(t))

    blocks = [
        ("t", t[:, None]),
        ("local_q", ql), ("local_qd", qld), ("local_x", pl[:, :1]), ("local_y", pl[:, 1:]),
        ("remote_q", qr), ("remote_qd", qrd), ("remote_x", pr[:, :1]), ("remote_y", pr[:, 1:]),
        ("local_tau", local_tau), ("remote_tau", remote_tau),
        ("local_tau_cmd", local_cmd), ("remote_tau_cmd", remote_cmd),
        ("ste", ste),
        ("operator_fx", op[:, :1]), ("operator_fy", op[:, 1:]),
        ("env_fx", env[:, :1]), ("env_fy", env[:, 1:]),
        ("d_forward", delays[:, :1]), ("d_backward", delays[:, 1:]),
        ("lyapunov", lyap[:, None]),
        ("coordination_fx", coord[:, :1]), ("coordination_fy", coord[:, 1:]),
    ]
    columns: list[str] = []
    for name, block in blocks:
        if block.shape[1] == 1 and not name.endswith(("_q", "_qd", "_tau", "_tau_cmd", "ste")):
            columns.append(name)
        else:
            columns.extend(f"{name}{i}" for i in range(1, block.shape[1] + 1))
    data = np.column_stack([b for _, b in blocks]).astype(np.float64)
    return tuple(columns), data, (wall_x if with_wall else None)


def synthetic_scenario(wall_x: float | None):
    """paper-s3 with the synthetic robots' link lengths and torque limits, and a wall at
    ``x = wall_x`` (none if None)."""
    sc = load_scenario("paper-s3")
    local = replace(sc.local, link_lengths=tuple(LOCAL_LINKS), link_masses=(0.3,) * 2,
                    torque_limit=tuple(TORQUE_LIMIT_LOCAL), q0=(0.0,) * 2, qd0=(0.0,) * 2)
    remote = replace(sc.remote, link_lengths=tuple(REMOTE_LINKS), link_masses=(0.3,) * 3,
                     torque_limit=tuple(TORQUE_LIMIT_REMOTE), q0=(0.0,) * 3, qd0=(0.0,) * 3)
    wall = None if wall_x is None else forces.Wall(wall_x, (2.0, 0.0), 1.0e4)  # normal not unit
    return replace(sc, name="synthetic", local=local, remote=remote, environment=wall)


def as_result(columns, data, scenario) -> RunResult:
    return RunResult(status="finished", message="finished", trajectory=Trajectory(tuple(columns), data),
                     step=1e-3, steps=len(data), nfev=4 * len(data), wall_seconds=0.0, scenario=scenario)


def make_result(rows: int = 2000, t_end: float = 20.0, with_wall: bool = True) -> RunResult:
    columns, data, wall_x = make_trajectory(rows, t_end, with_wall)
    return as_result(columns, data, synthetic_scenario(wall_x))


def _drop(result: RunResult, name: str) -> RunResult:
    columns = result.trajectory.columns
    i = columns.index(name)
    trajectory = Trajectory(columns[:i] + columns[i + 1:], np.delete(result.trajectory.data, i, axis=1))
    return replace(result, trajectory=trajectory)


# --------------------------------------------------------------------------- #
# Reading the drawn pixels
# --------------------------------------------------------------------------- #
def _rgb(path: pathlib.Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.int64)


def _near(rgb: np.ndarray, color, tol: int = 40) -> np.ndarray:
    """Mask of the pixels within ``tol`` (per channel) of ``color``."""
    target = np.round(np.asarray(to_rgb(color)) * 255).astype(np.int64)
    return np.all(np.abs(rgb - target) <= tol, axis=-1)


def _pixel(fig: Figure, ax, x: float, y: float) -> tuple[int, int]:
    """(row, column) in the saved PNG of the data point (x, y) of ``ax`` (after the save,
    so the constrained layout is final; the PNG is saved at the figure's dpi)."""
    px, py = ax.transData.transform((x, y))
    height = round(fig.get_figheight() * fig.dpi)
    return height - 1 - round(py), round(px)


def _window(rgb: np.ndarray, row: int, col: int, half: int = 2) -> np.ndarray:
    return rgb[max(row - half, 0):row + half + 1, max(col - half, 0):col + half + 1]


#: Colours each figure must show in quantity (its data, not its frame or text).
DATA_COLORS = {
    "operator_force.png": [style.AXIS_COLORS["x"], style.AXIS_COLORS["y"]],
    "positions.png": [style.LOCAL_COLOR, style.REMOTE_COLOR],
    "paths.png": [style.LOCAL_COLOR, style.REMOTE_COLOR],
    "ste.png": list(style.JOINT_COLORS[:3]),
    "contact_force.png": ["tab:orange"],
    "snapshots.png": [style.LOCAL_COLOR, style.REMOTE_COLOR],
    "lyapunov.png": ["tab:purple"],
    "torques.png": list(style.JOINT_COLORS[:3]),
}
#: Pixels of each data colour a figure must show (a curve across the panel has thousands).
MIN_PIXELS_PER_COLOR = 150
#: Fraction of coloured (not grey) pixels: 0 in a figure with only axes, grid, ticks and text.
MIN_COLORED_FRACTION = 0.001




@pytest.fixture(scope="module")
def with_wall(tmp_path_factory):
    """Every figure of the synthetic run with a wall, and the matplotlib figure of each PNG."""
    out = tmp_path_factory.mktemp("figures")
    result = make_result()
    with pytest.MonkeyPatch.context() as mp:
        figures = _capture_figures(mp)
        written = plots.write_figures(result, out)
    return out, written, figures, result


# --------------------------------------------------------------------------- #
# Files
# --------------------------------------------------------------------------- #
@pytest.mark.slow
def test_write_figures_returns_every_file(with_wall):
    out, written, _, _ = with_wall
    assert [p.name for p in written] == ALL_NAMES
    assert all(p.parent == out and p.is_file() for p in written)


@pytest.mark.slow
@pytest.mark.parametrize("name", PNG_NAMES)
def test_png_has_the_size_and_the_data_colours_of_its_figure(with_wall, name):
    out, _, _, _ = with_wall
    path = out / name
    with Image.open(path) as im:
        assert im.format == "PNG"
        im.verify()
    rgb = _rgb(path)
    # figsize 8 x 4.5 in at 110 dpi = 880 x 495 px.
    assert rgb.shape == (495, 880, 3)
    colored = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 60
    assert colored.mean() > MIN_COLORED_FRACTION, f"{name}: {colored.mean():.4f} of the pixels coloured"
    for color in DATA_COLORS[name]:
        assert _near(rgb, color, tol=12).sum() > MIN_PIXELS_PER_COLOR, (name, color)


def test_paths_draw_the_wall_line_at_its_position(with_wall):
    """The black wall line is where the wall is (x = wall_x), over the whole plot height,
    and the solid side (hatched grey) is left of it: the remote end-effector starts right."""
    out, _, figures, result = with_wall
    fig = figures["paths.png"]
    (ax,) = fig.axes
    rgb = _rgb(out / "paths.png")
    wall_x = result.scenario.environment.position
    assert result.trajectory["remote_x"][0] > wall_x
    y0, y1 = ax.get_ylim()
    for y in np.linspace(y0, y1, 9)[1:-1]:
        row, col = _pixel(fig, ax, wall_x, y)
        assert _near(_window(rgb, row, col, 1), "k", tol=60).any(), (y, row, col)
        # Off the line: the solid side is shaded, the free side is white (or a grid line).
        _, col_solid = _pixel(fig, ax, wall_x - 0.05 * (ax.get_xlim()[1] - ax.get_xlim()[0]), y)
        solid = _window(rgb, row, col_solid, 3)
        assert not np.all(solid >= 250), (y, "solid side not shaded")


def test_positions_draw_the_local_curve_through_its_samples(with_wall):
    out, _, figures, result = with_wall
    fig = figures["positions.png"]
    ax_x = fig.axes[0]
    rgb = _rgb(out / "positions.png")
    tr = result.trajectory
    t, lx, rx = tr.t, tr["local_x"], tr["remote_x"]
    span = np.ptp(np.r_[lx, rx])
    samples = [i for i in range(50, len(t) - 50, 97) if abs(lx[i] - rx[i]) > 0.1 * span]
    assert len(samples) >= 5
    for i in samples:
        row, col = _pixel(fig, ax_x, t[i], lx[i])
        assert _near(_window(rgb, row, col), style.LOCAL_COLOR, tol=45).any(), (i, t[i])
    # and not where there is no curve: between the curves, halfway, is background
    i = max(samples, key=lambda k: abs(lx[k] - rx[k]))
    row, col = _pixel(fig, ax_x, t[i], 0.5 * (lx[i] + rx[i]))
    assert not _near(_window(rgb, row, col, 1), style.LOCAL_COLOR, tol=45).any()


def test_gif_is_animated(with_wall):
    out, _, _, _ = with_wall
    path = out / "animation.gif"
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert 1 < im.n_frames <= animation.GIF_MAX_FRAMES
        width, height = im.size
        assert 320 <= width <= 800
        assert 240 <= height <= 600
        first = np.asarray(im.convert("RGB"), dtype=np.int64)
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"), dtype=np.int64)
    assert path.stat().st_size < 3_000_000
    for frame in (first, last):
        assert _near(frame, style.LOCAL_COLOR, tol=40).sum() > 50
        assert _near(frame, style.REMOTE_COLOR, tol=40).sum() > 50
    assert np.any(first != last)  # the robots moved


@pytest.mark.slow
def test_no_wall_skips_contact_force(tmp_path):
    result = make_result(rows=60, t_end=3.0, with_wall=False)
    written = plots.write_figures(result, tmp_path)
    assert [p.name for p in written] == [n for n in ALL_NAMES if n != "contact_force.png"]
    assert not (tmp_path / "contact_force.png").exists()
    with Image.open(tmp_path / "animation.gif") as im:
        assert im.n_frames == 60


def test_contact_force_requires_wall(tmp_path):
    with pytest.raises(ValueError, match="wall"):
        plots.plot_contact_force(make_result(rows=50, with_wall=False), tmp_path / "c.png")


@pytest.mark.parametrize("name", ["remote_q2", "lyapunov", "ste3", "coordination_fy"])
def test_missing_column_raises_key_error(tmp_path, name):
    with pytest.raises(KeyError, match=name):
        plots.write_figures(_drop(make_result(rows=50), name), tmp_path)
    assert list(tmp_path.iterdir()) == []  # checked before anything is written


@pytest.mark.parametrize(
    ("func", "name"),
    [
        (plots.plot_operator_force, "operator_fy"),
        (plots.plot_positions, "remote_y"),
        (plots.plot_paths, "local_x"),
        (plots.plot_ste, "ste1"),
        (plots.plot_contact_force, "env_fx"),
        (plots.plot_snapshots, "local_q2"),
        (plots.plot_lyapunov, "lyapunov"),
        (plots.plot_torques, "remote_tau_cmd3"),
        (plots.plot_animation, "remote_q3"),
    ],
)
def test_single_plot_missing_column(tmp_path, func, name):
    with pytest.raises(KeyError, match=name):
        func(_drop(make_result(rows=50), name), tmp_path / "x.png")


@pytest.mark.slow
def test_single_plot_writes_requested_path(tmp_path):
    target = tmp_path / "sub" / "v.png"
    assert plots.plot_lyapunov(make_result(rows=200), target) == target
    with Image.open(target) as im:
        assert im.format == "PNG"


def test_bad_shapes_raise_value_error(tmp_path):
    result = make_result(rows=50)
    with pytest.raises(ValueError, match="rows"):
        plots.write_figures(replace(result, trajectory=Trajectory(result.trajectory.columns,
                                                                  result.trajectory.data[:1])), tmp_path)
    columns = list(result.trajectory.columns)
    columns[-1] = columns[0]
    with pytest.raises(ValueError, match="duplicate column name 't'"):
        plots.write_figures(replace(result, trajectory=Trajectory(tuple(columns), result.trajectory.data)),
                            tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_forward_kinematics_matches_columns():
    columns, data, _ = make_trajectory(rows=20)
    idx = {c: i for i, c in enumerate(columns)}
    q = data[:, [idx["remote_q1"], idx["remote_q2"], idx["remote_q3"]]]
    joints = forward_kinematics(q, REMOTE_LINKS)
    assert joints.shape == (20, 4, 2)
    np.testing.assert_allclose(joints[:, 0], 0.0)
    np.testing.assert_allclose(joints[:, -1, 0], data[:, idx["remote_x"]])
    np.testing.assert_allclose(joints[:, -1, 1], data[:, idx["remote_y"]])
    np.testing.assert_allclose(np.linalg.norm(joints[:, 1], axis=1), REMOTE_LINKS[0])


def test_paths_accepts_path_string(tmp_path: pathlib.Path):
    out = plots.plot_paths(make_result(rows=100), str(tmp_path / "p.png"))
    assert isinstance(out, pathlib.Path) and out.is_file()


# --------------------------------------------------------------------------- #
# Decimation and the blitted animation (what makes the figures fast)
# --------------------------------------------------------------------------- #
def _signal(seed: int, n: int, gaps: bool) -> tuple[np.ndarray, np.ndarray]:
    """A random walk with spikes (and NaN / inf gaps) on a non-uniform time grid."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    y = np.cumsum(rng.normal(size=n))
    y[rng.integers(0, n, 5)] += rng.normal(scale=50.0, size=5)
    if gaps:
        y[rng.integers(0, n, 4)] = np.nan
        y[rng.integers(n // 2, n, 10)[:3]] = np.inf
        y[n // 3: n // 3 + rng.integers(1, 200)] = np.nan
    return t, y


@settings(max_examples=40, deadline=None)
@given(seed=hst.integers(0, 2**32 - 1), n=hst.integers(1000, 20000), buckets=hst.integers(50, 900),
       gaps=hst.booleans())
@pytest.mark.slow
def test_envelope_keeps_the_extrema_of_every_pixel_column(seed, n, buckets, gaps):
    """Each slice of the time axis keeps its smallest and largest finite value, its first and
    last sample, and every gap; the result is a subsequence of the samples, at most 4 per
    slice (more only where a gap splits a slice)."""
    t, y = _signal(seed, n, gaps)
    td, yd = envelope(t, y, buckets)
    keep = np.searchsorted(t, td)
    np.testing.assert_array_equal(t[keep], td)  # samples of the original, in order
    np.testing.assert_array_equal(y[keep], yd)
    assert np.all(np.diff(keep) > 0)
    assert keep[0] == 0 and keep[-1] == n - 1
    slice_of = np.minimum(((t - t[0]) * (buckets / (t[-1] - t[0]))).astype(int), buckets - 1)
    finite = np.isfinite(y)
    for b in np.unique(slice_of):
        orig, kept = y[(slice_of == b) & finite], yd[(slice_of[keep] == b) & np.isfinite(yd)]
        assert orig.size == 0 or (kept.min() == orig.min() and kept.max() == orig.max()), b
    # A gap between two samples of the original is still a gap (never bridged).
    def changes(v: np.ndarray) -> int:
        return int(np.count_nonzero(np.diff(np.isfinite(v).astype(int)) != 0))

    assert changes(yd) == changes(y)
    assert yd.size <= 4 * buckets + 5 * changes(y)
    assert np.nanmax(np.where(np.isfinite(yd), yd, np.nan)) == np.nanmax(np.where(finite, y, np.nan))


def test_envelope_is_the_whole_series_up_to_one_sample_per_pixel():
    t, y = _signal(1, 880, gaps=True)
    td, yd = envelope(t, y, 880)
    assert td is t and yd is y  # no more samples than pixels: nothing removed
    td, yd = envelope(t, y, 879)
    assert td.size < t.size
    # nor for a time axis it cannot slice (not sorted, not finite, or of zero span)
    for bad in (t[::-1], np.where(np.arange(t.size) == 5, np.nan, t), np.zeros_like(t)):
        assert envelope(bad, y, 10)[0] is bad


def test_run_ends_fill_the_same_rectangles():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.5, 1.5, 500))
    for mask in (rng.random(500) < 0.3, np.ones(500, bool), np.zeros(500, bool), np.arange(500) == 499):
        xs, where = run_ends(t, mask)
        edges = np.diff(np.r_[0, mask.astype(int), 0])
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
        np.testing.assert_array_equal(xs[where][0::2], t[starts])
        np.testing.assert_array_equal(xs[where][1::2], t[ends])
        assert not np.any(where[2::3])  # one break between runs


@pytest.mark.slow
@pytest.mark.parametrize("rows", [300, 20_000])
def test_time_series_are_decimated_only_beyond_the_pixel_width(tmp_path, monkeypatch, rows):
    """A curve is drawn through every sample when there are no more samples than pixels, and
    through its envelope otherwise: fewer points, the same extrema and the same limits."""
    result = make_result(rows=rows, t_end=20.0)
    figures = _capture_figures(monkeypatch)
    plots.plot_positions(result, tmp_path / "positions.png")
    fig = figures["positions.png"]
    width = style.pixel_width(fig)
    assert width == 880
    line = fig.axes[0].lines[0]  # local x
    t, lx = result.trajectory.t, result.trajectory["local_x"]
    x_drawn, y_drawn = (np.asarray(v) for v in line.get_data())
    if rows <= width:
        np.testing.assert_array_equal(x_drawn, t)
        np.testing.assert_array_equal(y_drawn, lx)
    else:
        assert x_drawn.size <= 4 * width < rows
        assert (y_drawn.min(), y_drawn.max()) == (lx.min(), lx.max())
        assert (x_drawn[0], x_drawn[-1]) == (t[0], t[-1])
        lo, hi = fig.axes[0].get_ylim()
        span = np.ptp(np.r_[lx, result.trajectory["remote_x"]])
        assert lo < lx.min() and hi > lx.max() and hi - lo < 1.2 * span  # default 5 % margins


@pytest.mark.slow
def test_blitted_frames_equal_full_redraws(monkeypatch):
    """The GIF's frames (still background once, the moving artists and those above them
    redrawn) are pixel for pixel the frames of a full redraw of the figure."""
    monkeypatch.setattr(animation, "GIF_MAX_FRAMES", 6)
    result = make_result(rows=400)
    tr, ctx = Columns.of(result), plots.FigureContext.of(result)
    fast = list(animation.render_frames(tr, ctx))
    slow = list(animation.render_frames(tr, ctx, blit=False))
    assert len(fast) == len(slow) == 6
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a, b)
    assert np.any(fast[0] != fast[-1])


@pytest.mark.slow
def test_write_figures_leaves_the_garbage_collector_as_it_found_it(tmp_path, monkeypatch):
    import gc

    monkeypatch.setattr(animation, "GIF_MAX_FRAMES", 3)
    result = make_result(rows=60, with_wall=False)
    assert gc.get_freeze_count() == 0
    plots.write_figures(result, tmp_path / "a")
    assert gc.get_freeze_count() == 0 and gc.isenabled()
    gc.freeze()  # a caller's frozen objects stay frozen
    try:
        frozen = gc.get_freeze_count()
        plots.write_figures(result, tmp_path / "b")
        # not unfrozen (frozen objects freed meanwhile leave the count)
        assert frozen - 1000 < gc.get_freeze_count() <= frozen
    finally:
        gc.unfreeze()


# --------------------------------------------------------------------------- #
# The result-object API
# --------------------------------------------------------------------------- #
def test_figure_context_from_scenario_reads_wall_limits_and_geometry():
    sc = synthetic_scenario(0.1)
    ctx = plots.FigureContext.from_scenario(sc)
    assert ctx.name == "synthetic"
    assert ctx.task_axes == ("x", "y")
    assert ctx.wall == plots.WallPlane(0.1, (1.0, 0.0))  # normal (2, 0) normalised, position kept
    assert ctx.torque_limit_local == tuple(TORQUE_LIMIT_LOCAL)
    assert ctx.torque_limit_remote == tuple(TORQUE_LIMIT_REMOTE)
    assert ctx.local_link_lengths == tuple(LOCAL_LINKS)
    assert ctx.remote_link_lengths == tuple(REMOTE_LINKS)
    assert ctx.local_link_points is None and ctx.remote_link_points is None
    assert plots.FigureContext.from_scenario(synthetic_scenario(None)).wall is None
    with pytest.raises(AttributeError):
        ctx.name = "other"  # frozen


def test_wall_plane_normalises_and_rejects_a_zero_normal():
    wall = plots.WallPlane(0.3, (3.0, 4.0))
    assert wall.normal == pytest.approx((0.6, 0.8))
    assert wall.position == 0.3
    with pytest.raises(ValueError, match="non-zero"):
        plots.WallPlane(0.0, (0.0, 0.0))


def test_figure_titles_name_the_scenario_of_the_result(with_wall):
    _, _, figures, _ = with_wall
    fig = figures["operator_force.png"]
    assert fig.axes[0].get_title().startswith("synthetic: ")
    assert figures["torques.png"].get_suptitle().startswith("synthetic: ")


@pytest.mark.slow
def test_explicit_context_overrides_the_scenario(tmp_path, monkeypatch):
    monkeypatch.setattr(animation, "GIF_MAX_FRAMES", 10)
    result = make_result(rows=80)
    ctx = replace(plots.FigureContext.from_scenario(result.scenario), name="renamed", wall=None)
    figures = _capture_figures(monkeypatch)
    written = plots.write_figures(result, tmp_path, context=ctx)
    assert "contact_force.png" not in [p.name for p in written]
    assert figures["positions.png"].get_suptitle().startswith("renamed: ")
    with Image.open(tmp_path / "animation.gif") as im:
        assert im.n_frames == 10


def test_result_without_scenario_needs_a_context(tmp_path):
    result = replace(make_result(rows=50), scenario=None)
    with pytest.raises(ValueError, match="context"):
        plots.write_figures(result, tmp_path)
    ctx = plots.FigureContext(name="bare", local_link_lengths=LOCAL_LINKS, remote_link_lengths=REMOTE_LINKS)
    assert plots.plot_positions(result, tmp_path / "p.png", context=ctx).is_file()


@pytest.mark.slow
def test_write_figures_of_a_simulated_run(tmp_path):
    """The real path: simulate a short paper-s3 run and draw it from the RunResult alone."""
    sc = load_scenario("paper-s3").with_changes({"duration": 0.3})
    result = simulate(sc, progress=False)
    written = plots.write_figures(result, tmp_path)
    assert [p.name for p in written] == ALL_NAMES
    rgb = _rgb(tmp_path / "paths.png")
    assert _near(rgb, style.REMOTE_COLOR, tol=12).sum() > MIN_PIXELS_PER_COLOR


# --------------------------------------------------------------------------- #
# The core library does not import matplotlib
# --------------------------------------------------------------------------- #
_PROBE = """
import sys
for name in sys.argv[1:]:
    __import__(name)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("matplotlib", "mpl_toolkits"))
print(" ".join(loaded))
"""


def _plotting_modules_imported_by(*modules: str) -> list[str]:
    """The matplotlib modules in ``sys.modules`` of a fresh interpreter after importing
    ``modules`` (nothing else imported first)."""
    done = subprocess.run([sys.executable, "-c", _PROBE, *modules], capture_output=True, text=True,
                          timeout=120, check=True)
    return done.stdout.split()


@pytest.mark.slow
def test_core_library_does_not_import_matplotlib():
    assert _plotting_modules_imported_by("bilateral.config.scenario", "bilateral.sim.run",
                                         "bilateral.analysis.stability", "bilateral.batch.compare") == []


@pytest.mark.slow
def test_the_import_probe_sees_matplotlib_and_the_plots_never_import_pyplot():
    """The probe above can fail: importing the plots package shows matplotlib (with the Agg
    backend), and it is not pyplot, so no figure is ever registered with pyplot."""
    loaded = _plotting_modules_imported_by("bilateral.plots")
    assert "matplotlib" in loaded and "matplotlib.backends.backend_agg" in loaded
    assert "matplotlib.pyplot" not in loaded
