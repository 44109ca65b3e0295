"""Tests of :mod:`bilateral.plots` for URDF-style robots and 3-D / non-(x, y) task spaces.

The trajectories are synthetic: a 3-joint local and a 7-joint remote robot given by
analytic link-point callables, task axes ("x", "y", "z") or ("x", "z"), and columns
named like :func:`bilateral.sim.trajectory.trajectory_columns` with the axes generalised.
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import replace

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from bilateral import plots
from bilateral.config.scenario import load_scenario
from bilateral.plots import FigureContext, WallPlane, animation, style, workspace
from bilateral.plots.context import Columns
from bilateral.sim.run import RunResult
from bilateral.sim.trajectory import Trajectory, trajectory_columns

N_LOCAL = 3
N_REMOTE = 7
ALL_NAMES = [
    "operator_force.png",
    "positions.png",
    "paths.png",
    "ste.png",
    "contact_force.png",
    "snapshots.png",
    "lyapunov.png",
    "torques.png",
    "animation.gif",
]
PNG_NAMES = [n for n in ALL_NAMES if n.endswith(".png")]
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


# --------------------------------------------------------------------------- #
# Synthetic robots and trajectories
# --------------------------------------------------------------------------- #
def local_link_points(q: np.ndarray) -> np.ndarray:
    """3-joint arm: yaw q1 about z at a 0.3 m column, then pitch q2, q3 (links 0.4, 0.3)."""
    q = np.asarray(q, dtype=float)
    assert q.shape == (N_LOCAL,) and np.all(np.isfinite(q)), q  # never called on NaN rows
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    p0 = np.zeros(3)
    p1 = np.array([0.0, 0.0, 0.3])
    a2, a3 = q[1], q[1] + q[2]
    p2 = p1 + 0.4 * np.array([c1 * math.cos(a2), s1 * math.cos(a2), math.sin(a2)])
    p3 = p2 + 0.3 * np.array([c1 * math.cos(a3), s1 * math.cos(a3), math.sin(a3)])
    return np.stack([p0, p1, p2, p3])


def remote_link_points(q: np.ndarray) -> np.ndarray:
    """7-joint chain of 0.12 m links, alternately yawing and pitching, based at (0.05, 0, 0.1)."""
    q = np.asarray(q, dtype=float)
    assert q.shape == (N_REMOTE,) and np.all(np.isfinite(q)), q
    pts = [np.array([0.05, 0.0, 0.1])]
    yaw = pitch = 0.0
    for k in range(N_REMOTE):
        if k % 2 == 0:
            yaw += q[k]
        else:
            pitch += q[k]
        d = np.array([math.cos(yaw) * math.cos(pitch), math.sin(yaw) * math.cos(pitch),
                      math.sin(pitch)])
        pts.append(pts[-1] + 0.12 * d)
    return np.stack(pts)


def columns_for(n: int, m: int, axes: tuple[str, ...]) -> tuple[str, ...]:
    """The simulator's column names for these robots and task axes."""
    return trajectory_columns(n, m, axes)


def make_run(axes: tuple[str, ...] = ("x", "y", "z"), rows: int = 300, t_end: float = 6.0,
             with_wall: bool = True, wall_normal=None, diverge: int = 0):
    """A synthetic run (a RunResult without a scenario) and its FigureContext, with
    link-point callables.

    The remote end-effector crosses the wall part of the time (penalty force along
    the normal, ``penetration = position - n . X``); with ``diverge > 0`` the last
    ``diverge`` rows are NaN except ``t``, as a diverged simulation writes them.
    """
    t = np.linspace(0.0, t_end, rows)
    w = 2.0 * np.pi / 4.0
    ql = np.column_stack([0.4 * np.sin(w * t), 0.5 + 0.3 * np.sin(1.3 * w * t),
                          -0.9 + 0.4 * np.cos(w * t)])
    k = np.arange(N_REMOTE)
    qr = 0.3 * np.sin(w * (t[:, None] - 0.1) + 0.5 * k) + 0.2 * (k % 2)
    tip_l = np.stack([local_link_points(q)[-1] for q in ql])
    tip_r = np.stack([remote_link_points(q)[-1] for q in qr])
    sel = [AXIS_INDEX[a] for a in axes]
    xl, xr = tip_l[:, sel], tip_r[:, sel]
    d = len(axes)

    if wall_normal is None:
        wall_normal = [1.0, 0.0, 0.25] if d == 3 else [0.0, 1.0]
    n_hat = np.asarray(wall_normal, float) / np.linalg.norm(wall_normal)
    position = float(np.quantile(xr @ n_hat, 0.25))
    pen = position - xr @ n_hat
    env = (2000.0 * np.maximum(pen, 0.0))[:, None] * n_hat if with_wall else np.zeros((rows, d))

    values: dict[str, np.ndarray] = {"t": t}

    def put(prefix: str, block: np.ndarray) -> None:
        for i in range(block.shape[1]):
            values[f"{prefix}{i + 1}"] = block[:, i]

    put("local_q", ql)
    put("local_qd", np.gradient(ql, t, axis=0))
    put("remote_q", qr)
    put("remote_qd", np.gradient(qr, t, axis=0))
    for i, a in enumerate(axes):
        values[f"local_{a}"] = xl[:, i]
        values[f"remote_{a}"] = xr[:, i]
        values[f"operator_f{a}"] = (3.0 + i) * np.sin(w * t + i)
        values[f"env_f{a}"] = env[:, i]
        values[f"coordination_f{a}"] = env[:, i] * 1.05 + 0.1 * np.sin(w * t)
    cmd_l = 8.0 * np.sin(1.1 * w * t[:, None] + np.arange(N_LOCAL))
    cmd_r = 12.0 * np.sin(0.9 * w * t[:, None] + k)
    put("local_tau_cmd", cmd_l)
    put("remote_tau_cmd", cmd_r)
    put("local_tau", np.clip(cmd_l, -6.0, 6.0))
    put("remote_tau", np.clip(cmd_r, -10.0, 10.0))
    put("ste", 0.4 * np.exp(-t[:, None]) * np.sin(3.0 * t[:, None] + k))
    values["d_forward"] = 0.1 + 0.02 * np.sin(t)
    values["d_backward"] = 0.12 + 0.02 * np.cos(t)
    values["penetration"] = pen if with_wall else np.full(rows, -1.0)
    values["dissipation_remote"] = np.abs(np.sin(t))
    values["local_manip_det"] = 0.01 + 0.005 * np.sin(t) ** 2
    values["remote_manip_det"] = 0.02 + 0.005 * np.cos(t) ** 2
    values["channel_energy"] = 0.5 + 0.1 * np.sin(t)
    values["observed_energy_local"] = 0.2 + 0.1 * np.sin(t)
    values["observed_energy_remote"] = 0.3 + 0.1 * np.cos(t)
    parts = [1.0 * np.exp(-0.3 * t), 0.2 * (1 + np.sin(t)), 0.1 * np.exp(-t), 0.05 + 0 * t]
    values["lyapunov"] = sum(parts)
    put("lyapunov_v", np.column_stack(parts))

    columns = columns_for(N_LOCAL, N_REMOTE, axes)
    data = np.column_stack([values[c] for c in columns]).astype(np.float64)
    if diverge:
        data[-diverge:, 1:] = np.nan
    ctx = FigureContext(
        name=f"synthetic-{''.join(axes)}",
        task_axes=axes,
        local_link_points=local_link_points,
        remote_link_points=remote_link_points,
        wall=WallPlane(position, tuple(wall_normal)) if with_wall else None,
        torque_limit_local=(6.0,) * N_LOCAL,
        torque_limit_remote=(10.0,),  # one value for every joint
    )
    return result_of(columns, data), ctx


def result_of(columns, data) -> RunResult:
    return RunResult(status="finished", message="finished", trajectory=Trajectory(tuple(columns), data),
                     step=1e-3, steps=len(data), nfev=4 * len(data), wall_seconds=0.0)


def drop(result: RunResult, name: str) -> RunResult:
    columns = result.trajectory.columns
    i = columns.index(name)
    return result_of(columns[:i] + columns[i + 1:], np.delete(result.trajectory.data, i, axis=1))


def planar_run(rows: int = 200, task_axes=None):
    """A planar two-link / three-link run described by link lengths, as before."""
    t = np.linspace(0.0, 4.0, rows)
    lengths_l, lengths_r = [0.5, 0.4], [0.4, 0.35, 0.25]
    ql = np.column_stack([0.6 + 0.5 * np.sin(t), 1.4 + 0.3 * np.cos(t)])
    qr = np.column_stack([0.7 + 0.5 * np.sin(t - 0.1), 0.9 + 0.2 * np.sin(t), 0.5 + 0 * t])
    tips = []
    for q, lengths in ((ql, lengths_l), (qr, lengths_r)):
        th = np.cumsum(q, axis=1)
        tips.append(np.column_stack([(lengths * np.cos(th)).sum(1), (lengths * np.sin(th)).sum(1)]))
    columns = columns_for(2, 3, ("x", "y"))
    rng = np.random.default_rng(0)
    data = rng.normal(size=(rows, len(columns))) * 0.1
    index = {c: i for i, c in enumerate(columns)}
    data[:, index["t"]] = t
    for prefix, q in (("local_q", ql), ("remote_q", qr)):
        for i in range(q.shape[1]):
            data[:, index[f"{prefix}{i + 1}"]] = q[:, i]
    for side, tip in (("local", tips[0]), ("remote", tips[1])):
        data[:, index[f"{side}_x"]], data[:, index[f"{side}_y"]] = tip[:, 0], tip[:, 1]
    wall_x = float(np.quantile(tips[1][:, 0], 0.3))
    data[:, index["env_fx"]] = 2000.0 * np.maximum(0.0, wall_x - tips[1][:, 0])
    ctx = dict(name="planar", local_link_lengths=lengths_l, remote_link_lengths=lengths_r,
               wall=WallPlane(wall_x, (1.0, 0.0)), torque_limit_local=(1.0, 1.0),
               torque_limit_remote=(1.0, 1.0, 1.0))
    if task_axes is not None:
        ctx["task_axes"] = task_axes
    return result_of(columns, data), FigureContext(**ctx)


# --------------------------------------------------------------------------- #
# Helpers
# --------------------------------------------------------------------------- #
@pytest.fixture
def few_frames(monkeypatch):
    """Cap the GIF at 20 frames: keeps the slow animation tests short."""
    monkeypatch.setattr(animation, "GIF_MAX_FRAMES", 20)
    return 20


def _count_near(rgb: np.ndarray, color, tol: int = 12) -> int:
    target = np.round(np.asarray(to_rgb(color)) * 255).astype(np.int64)
    return int(np.all(np.abs(rgb - target) <= tol, axis=-1).sum())


#: Figures that draw both robots (or both end-effectors) in their own colours.
BOTH_ROBOTS = {"positions.png", "paths.png", "snapshots.png"}


def _check_png(path: pathlib.Path) -> None:
    """A PNG of the standard size with drawn data: coloured pixels (a figure of only axes,
    grid and text has none) and, where both robots are drawn, both robots' colours."""
    with Image.open(path) as im:
        assert im.format == "PNG"
        im.verify()
    with Image.open(path) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.int64)
    height, width, _ = rgb.shape
    assert 800 <= width <= 960 and 440 <= height <= 560, (path.name, rgb.shape)
    colored = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 60
    assert colored.mean() > 0.001, (path.name, colored.mean())
    if path.name in BOTH_ROBOTS:
        for color in (style.LOCAL_COLOR, style.REMOTE_COLOR):
            assert _count_near(rgb, color) > 100, (path.name, color)


def _check_gif(path: pathlib.Path) -> int:
    with Image.open(path) as im:
        assert im.format == "GIF"
        frames = im.n_frames
        assert 1 < frames <= animation.GIF_MAX_FRAMES
        width, height = im.size
        assert 320 <= width <= 800 and 240 <= height <= 600
        im.seek(frames - 1)
        im.load()
    assert path.stat().st_size < 3_000_000
    return frames


# --------------------------------------------------------------------------- #
# Three task axes
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def xyz_run(tmp_path_factory):
    result, ctx = make_run(("x", "y", "z"))
    out = tmp_path_factory.mktemp("xyz")
    return out, plots.write_figures(result, out, context=ctx)


@pytest.mark.slow
def test_xyz_writes_every_file(xyz_run):
    out, written = xyz_run
    assert [p.name for p in written] == ALL_NAMES
    for p in written:
        assert p.parent == out
        if p.suffix == ".png":
            _check_png(p)
    assert _check_gif(out / "animation.gif") > 1


@pytest.mark.slow
def test_xyz_paths_and_snapshots_are_3d(tmp_path, captured):
    result, ctx = make_run(("x", "y", "z"), rows=120)
    plots.plot_paths(result, tmp_path / "paths.png", context=ctx)
    plots.plot_snapshots(result, tmp_path / "snapshots.png", context=ctx)
    (ax,) = captured["paths.png"].axes
    assert ax.name == "3d"
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("X [m]", "Y [m]", "Z [m]")
    # Two end-effector paths plus the start/end markers; one wall plane patch.
    assert len(ax.collections) == 1
    snap_axes = captured["snapshots.png"].axes
    assert [a.name for a in snap_axes] == ["3d", "3d"]
    for a in snap_axes:
        assert a.get_zlabel() == "Z [m]"
        # path + SNAPSHOT_COUNT_3D arms + base
        assert len(a.lines) == 1 + workspace.SNAPSHOT_COUNT_3D + 1
    # Same limits in both panels, covering the data.
    assert snap_axes[0].get_xlim3d() == snap_axes[1].get_xlim3d()
    assert snap_axes[0].get_zlim3d() == snap_axes[1].get_zlim3d()


def test_xyz_camera_sees_the_wall_nearly_edge_on(tmp_path, captured):
    result, ctx = make_run(("x", "y", "z"), rows=80, wall_normal=[1.0, 0.0, 0.0])
    plots.plot_paths(result, tmp_path / "paths.png", context=ctx)
    (ax,) = captured["paths.png"].axes
    elev, azim = math.radians(ax.elev), math.radians(ax.azim)
    eye = np.array([math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim),
                    math.sin(elev)])
    grazing = math.degrees(math.asin(abs(float(eye @ np.array([1.0, 0.0, 0.0])))))
    assert 0.0 < grazing < 25.0
    # From the free side: the remote end-effector starts there (n . X - position > 0).
    assert (result.trajectory["remote_x"][0] - ctx.wall.position) * float(eye[0]) > 0.0
    # A floor: looked at from above, at a grazing elevation; from below for a ceiling.
    floor = WallPlane(0.0, (0.0, 0.0, 1.0))
    assert workspace.camera(floor, np.array([0, 0, 1.0])) == (workspace.CAMERA_ELEV, workspace.CAMERA_AZIM)
    assert workspace.camera(floor, np.array([0, 0, -1.0])) == (-workspace.CAMERA_ELEV, workspace.CAMERA_AZIM)
    assert workspace.camera(None, np.zeros(3)) == (workspace.CAMERA_ELEV, workspace.CAMERA_AZIM)


@pytest.mark.slow
def test_xyz_time_series_loop_over_axes(tmp_path, captured):
    result, ctx = make_run(("x", "y", "z"), rows=100)
    plots.plot_positions(result, tmp_path / "positions.png", context=ctx)
    plots.plot_operator_force(result, tmp_path / "operator_force.png", context=ctx)
    plots.plot_torques(result, tmp_path / "torques.png", context=ctx)
    plots.plot_contact_force(result, tmp_path / "contact_force.png", context=ctx)
    assert [a.get_ylabel() for a in captured["positions.png"].axes] == ["X [m]", "Y [m]", "Z [m]"]
    (ax,) = captured["operator_force.png"].axes
    labels = [line.get_label() for line in ax.lines if not line.get_label().startswith("_")]
    assert labels == ["$F_{h,x}$", "$F_{h,y}$", "$F_{h,z}$"]
    # Joint counts come from the columns when there are no link lengths.
    local_ax, remote_ax = captured["torques.png"].axes
    assert sum(1 for line in remote_ax.lines if line.get_label().startswith(r"$\tau_")) == N_REMOTE
    assert sum(1 for line in local_ax.lines if line.get_label().startswith(r"$\tau_")) == N_LOCAL
    (ax,) = captured["contact_force.png"].axes
    assert ax.get_ylabel().count(",") == 2  # the 3-component unit normal


@pytest.mark.slow
def test_xyz_animation_frame_count(tmp_path, few_frames):
    result, ctx = make_run(("x", "y", "z"), rows=15, t_end=3.0)
    path = plots.plot_animation(result, tmp_path / "a.gif", context=ctx)
    with Image.open(path) as im:
        assert im.n_frames == 15  # fewer rows than GIF_MAX_FRAMES: one frame per row
    result, ctx = make_run(("x", "y", "z"), rows=400, with_wall=False)
    path = plots.plot_animation(result, tmp_path / "b.gif", context=ctx)
    with Image.open(path) as im:
        assert im.n_frames == few_frames
        assert im.info["duration"] == animation.GIF_FRAME_MS


@pytest.mark.slow
@pytest.mark.parametrize("with_wall", [True, False])
def test_xyz_blitted_frames_equal_full_redraws(monkeypatch, with_wall):
    """In 3-D the wall plane is drawn between the trails and the arms (its depth-sorted
    zorder): the blitted frames redraw it with them and equal full redraws pixel for pixel."""
    monkeypatch.setattr(animation, "GIF_MAX_FRAMES", 5)
    result, ctx = make_run(("x", "y", "z"), rows=200, with_wall=with_wall)
    tr = Columns.of(result)
    fast = list(animation.render_frames(tr, ctx))
    slow = list(animation.render_frames(tr, ctx, blit=False))
    assert len(fast) == len(slow) == 5
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------- #
# Two task axes other than (x, y)
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def xz_run(tmp_path_factory):
    result, ctx = make_run(("x", "z"))
    out = tmp_path_factory.mktemp("xz")
    return out, plots.write_figures(result, out, context=ctx)


@pytest.mark.slow
def test_xz_writes_every_file(xz_run):
    out, written = xz_run
    assert [p.name for p in written] == ALL_NAMES
    for p in written:
        if p.suffix == ".png":
            _check_png(p)
    assert _check_gif(out / "animation.gif") > 1


@pytest.mark.slow
def test_xz_planar_figures_are_labelled_by_axis(tmp_path, captured):
    result, ctx = make_run(("x", "z"), rows=120)
    plots.plot_paths(result, tmp_path / "paths.png", context=ctx)
    plots.plot_snapshots(result, tmp_path / "snapshots.png", context=ctx)
    plots.plot_positions(result, tmp_path / "positions.png", context=ctx)
    (ax,) = captured["paths.png"].axes
    assert ax.name == "rectilinear"
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("X [m]", "Z [m]")
    assert "X–Z plane" in ax.get_title()
    for a in captured["snapshots.png"].axes:
        assert a.name == "rectilinear"
        assert (a.get_xlabel(), a.get_ylabel()) == ("X [m]", "Z [m]")
    assert [a.get_ylabel() for a in captured["positions.png"].axes] == ["X [m]", "Z [m]"]


def test_xz_snapshots_project_the_link_points(tmp_path, captured):
    result, ctx = make_run(("x", "z"), rows=50)
    columns, data = result.trajectory.columns, result.trajectory.data
    plots.plot_snapshots(result, tmp_path / "s.png", context=ctx)
    _, ax_r = captured["s.png"].axes
    arms = [line for line in ax_r.lines if len(line.get_xdata()) == N_REMOTE + 1]
    assert len(arms) == workspace.SNAPSHOT_COUNT
    rows = workspace.evenly_spaced_rows(data[:, 0], workspace.SNAPSHOT_COUNT)
    q = data[rows[-1], [columns.index(f"remote_q{i + 1}") for i in range(N_REMOTE)]]
    expected = remote_link_points(q)[:, [0, 2]]
    np.testing.assert_allclose(arms[-1].get_xdata(), expected[:, 0])
    np.testing.assert_allclose(arms[-1].get_ydata(), expected[:, 1])
    # The last link point is the end-effector of the trajectory's columns.
    np.testing.assert_allclose(expected[-1], data[rows[-1], [columns.index("remote_x"),
                                                             columns.index("remote_z")]])


# --------------------------------------------------------------------------- #
# Diverged runs, validation, planar runs
# --------------------------------------------------------------------------- #
@pytest.mark.slow
@pytest.mark.parametrize("axes", [("x", "y", "z"), ("x", "z")])
def test_diverged_run_nan_tail(tmp_path, axes, few_frames):
    result, ctx = make_run(axes, rows=200, diverge=40)
    written = plots.write_figures(result, tmp_path, context=ctx)  # callables assert finite q
    assert [p.name for p in written] == ALL_NAMES
    for p in written:
        if p.suffix == ".png":
            _check_png(p)
    _check_gif(tmp_path / "animation.gif")


@pytest.mark.parametrize("name", ["remote_z", "env_fz", "coordination_fx", "remote_q7", "ste7"])
def test_missing_3d_column_raises_before_writing(tmp_path, name):
    result, ctx = make_run(("x", "y", "z"), rows=30)
    with pytest.raises(KeyError, match=name):
        plots.write_figures(drop(result, name), tmp_path, context=ctx)
    assert list(tmp_path.iterdir()) == []


def test_bad_task_axes_wall_normal_and_geometry_are_refused_by_the_context():
    _, ctx = make_run(("x", "y", "z"), rows=30)
    with pytest.raises(ValueError, match="task_axes"):
        replace(ctx, task_axes=("z", "x"))
    with pytest.raises(ValueError, match="task_axes"):
        replace(ctx, task_axes=("x",))
    with pytest.raises(ValueError, match="3 components"):
        replace(ctx, wall=WallPlane(0.0, (1.0, 0.0)))
    with pytest.raises(ValueError, match="remote_link_points or remote_link_lengths"):
        replace(ctx, remote_link_points=None)
    with pytest.raises(ValueError, match="torque_limit_local has 2 entries, expected 3"):
        replace(ctx, torque_limit_local=(1.0, 2.0)).torque_limits("local", 3)


@pytest.mark.slow
def test_planar_context_defaults_to_the_x_y_plane(tmp_path, few_frames):
    """A link-length context without ``task_axes`` is the (x, y) plane, and draws every figure."""
    result, ctx = planar_run()
    assert ctx == planar_run(task_axes=("x", "y"))[1]
    assert ctx.task_axes == ("x", "y")
    written = plots.write_figures(result, tmp_path, context=ctx)
    assert [p.name for p in written] == ALL_NAMES
    for p in written:
        if p.suffix == ".png":
            _check_png(p)


def test_context_of_a_urdf_scenario_uses_its_link_points():
    """panda-wall: the URDF robots' ``chain().link_points``, three task axes, a unit normal."""
    sc = load_scenario("panda-wall")
    ctx = FigureContext.from_scenario(sc)
    assert ctx.task_axes == ("x", "y", "z")
    assert ctx.local_link_lengths is None and ctx.remote_link_lengths is None
    assert math.isclose(float(np.linalg.norm(ctx.wall.normal)), 1.0)
    assert ctx.wall.position == sc.environment.position
    assert ctx.torque_limit_remote == tuple(sc.remote.torque_limit)
    pts = ctx.remote_link_points(np.asarray(sc.remote.q0))
    assert pts.shape == (sc.remote.dof + 1, 3)
    np.testing.assert_allclose(pts[-1], sc.remote.chain().link_points(np.asarray(sc.remote.q0))[-1])
