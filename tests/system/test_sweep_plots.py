"""Tests of :mod:`bilateral.plots.sweep` on synthetic sweep tables."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import LogNorm, to_rgba
from matplotlib.figure import Figure
from PIL import Image

from bilateral import cli
from bilateral.plots import style
from bilateral.plots import sweep as sp

PHI, AMP = "controller.phi", "channel.forward.amplitude"
METRICS = ("final_position_error", "time_to_converge_1mm", "peak_position_error")


def _table(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "status": np.array(["converged"] * n, dtype=object),
        "final_position_error": rng.lognormal(np.log(1e-4), 1.5, n),
        "time_to_converge_1mm": rng.uniform(5.0, 60.0, n),
        "peak_position_error": rng.uniform(0.05, 0.3, n),
        "saturated_fraction_local": rng.uniform(0.0, 1.0, n),
        "saturated_fraction_remote": rng.uniform(0.0, 1.0, n),
        "lyapunov_largest_increase": rng.uniform(0.0, 0.1, n),
        "margin_38": rng.uniform(-0.5, 0.5, n),
        "message": np.array(["finished"] * n, dtype=object),
        "theorem1_holds": np.zeros(n, dtype=bool),
        "seed": np.zeros(n, dtype=np.int64),
    }


def _with_statuses(t: dict, status: np.ndarray) -> dict:
    t["status"] = status.astype(object)
    for k in METRICS:
        t[k] = np.where(status == "failed", np.nan, t[k])
    t["time_to_converge_1mm"] = np.where(status == "converged", t["time_to_converge_1mm"], np.nan)
    return t


def grid_table(seeds: int = 1) -> dict:
    """6 x 5 grid (phi log-spaced, amplitude linear), all four statuses, a theorem corner."""
    rng = np.random.default_rng(0)
    X, Y, S = np.meshgrid(np.geomspace(0.5, 16.0, 6), np.linspace(0.0, 0.2, 5), np.arange(seeds), indexing="ij")
    X, Y, S = X.ravel(), Y.ravel(), S.ravel()
    t = _table(X.size, rng)
    t[PHI], t[AMP], t["seed"] = X, Y, S
    score = np.log2(X) / 5.0 + Y / 0.2 + rng.normal(0.0, 0.25 if seeds > 1 else 0.05, X.size)
    status = np.select([score < 0.8, score < 1.3, score < 1.8], ["converged", "bounded", "diverged"], "failed")
    t["theorem1_holds"] = (X <= 4.1) & (Y <= 0.11)
    return _with_statuses(t, status)


def line_table(seeds: int = 1) -> dict:
    rng = np.random.default_rng(1)
    x = np.repeat(np.linspace(0.5, 12.0, 12), seeds)
    t = _table(x.size, rng)
    t[PHI], t["seed"] = x, np.tile(np.arange(seeds), 12)
    t["theorem1_holds"] = x <= 4.5
    t["final_position_error"] = 1e-5 * np.exp(x)
    status = np.select([x < 6, x < 9, x < 11], ["converged", "bounded", "diverged"], "failed")
    return _with_statuses(t, status)


def monte_carlo_table(n: int = 200) -> dict:
    rng = np.random.default_rng(2)
    t = _table(n, rng)
    t["seed"] = np.arange(n)
    t["theorem1_holds"][:] = True
    u = rng.uniform(size=n)
    status = np.select([u < 0.8, u < 0.9, u < 0.97], ["converged", "bounded", "diverged"], "failed")
    return _with_statuses(t, status)


def all_failed_table() -> dict:
    t = _with_statuses(_table(8, np.random.default_rng(3)), np.array(["failed"] * 8))
    for k in ("saturated_fraction_local", "saturated_fraction_remote", "lyapunov_largest_increase"):
        t[k][:] = np.nan
    t[PHI] = np.repeat([1.0, 2.0], 4)
    t[AMP] = np.tile([0.0, 0.1, 0.2, 0.3], 2)
    return t


def single_point_table() -> dict:
    t = _table(1, np.random.default_rng(4))
    t["theorem1_holds"][:] = True
    t[PHI], t[AMP] = np.array([2.0]), np.array([0.1])
    return t


def _check_png(path, size=None):
    assert path.is_file()
    with Image.open(path) as im:
        im.load()
        assert im.format == "PNG"
        if size is not None:
            assert im.size == size
        assert np.asarray(im.convert("L"), dtype=float).std() > 5.0  # not a blank canvas


HEATMAP_SIZE = (880, 495)  # FIGSIZE at DPI
LINE_SIZE = (880, 616)
DISTRIBUTION_SIZE = (990, 660)

CASES = {
    "grid": (grid_table, [PHI, AMP], ["sweep_heatmap.png"]),
    "grid-seeds": (lambda: grid_table(seeds=8), [PHI, AMP], ["sweep_heatmap.png", "sweep_distributions.png"]),
    "line": (line_table, [PHI], ["sweep_line.png"]),
    "line-seeds": (lambda: line_table(seeds=6), [PHI], ["sweep_line.png", "sweep_distributions.png"]),
    "monte-carlo": (monte_carlo_table, [], ["sweep_distributions.png"]),
    "all-failed-2d": (all_failed_table, [PHI, AMP], ["sweep_heatmap.png"]),
    "all-failed-1d": (all_failed_table, [PHI], ["sweep_line.png", "sweep_distributions.png"]),
    "all-failed-0d": (all_failed_table, [], ["sweep_distributions.png"]),
    "single-2d": (single_point_table, [PHI, AMP], ["sweep_heatmap.png"]),
    "single-1d": (single_point_table, [PHI], ["sweep_line.png"]),
    "single-0d": (single_point_table, [], ["sweep_distributions.png"]),
}
SIZES = {"sweep_heatmap.png": HEATMAP_SIZE, "sweep_line.png": LINE_SIZE,
         "sweep_distributions.png": DISTRIBUTION_SIZE}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_write_sweep_figures(case, tmp_path):
    make, varied, names = CASES[case]
    paths = sp.write_sweep_figures(make(), varied, tmp_path / case)
    assert [p.name for p in paths] == names
    for p in paths:
        assert p.parent == tmp_path / case
        _check_png(p, SIZES[p.name])


@pytest.mark.slow
def test_each_plot_function_returns_its_path(tmp_path):
    t = grid_table()
    assert sp.plot_sweep_heatmap(t, PHI, AMP, tmp_path / "a" / "h.png") == tmp_path / "a" / "h.png"
    assert sp.plot_sweep_line(t, PHI, tmp_path / "l.png") == tmp_path / "l.png"
    assert sp.plot_sweep_distributions(t, tmp_path / "d.png") == tmp_path / "d.png"
    for name in ("a/h.png", "l.png", "d.png"):
        _check_png(tmp_path / name)


def test_heatmap_swapped_axes_and_lists(tmp_path):
    t = {k: list(v) for k, v in grid_table().items()}  # plain lists work too
    _check_png(sp.plot_sweep_heatmap(t, AMP, PHI, tmp_path / "h.png"), HEATMAP_SIZE)


@pytest.mark.slow
def test_nan_in_varied_column_and_holds(tmp_path):
    t = grid_table()
    t[PHI] = t[PHI].copy()
    t[PHI][3] = np.nan  # that point is left off the grid: its cell stays blank
    t["theorem1_holds"] = t["theorem1_holds"].astype(float)
    t["theorem1_holds"][0] = np.nan
    _check_png(sp.plot_sweep_heatmap(t, PHI, AMP, tmp_path / "h.png"))
    _check_png(sp.plot_sweep_line(t, PHI, tmp_path / "l.png"))


@pytest.mark.slow
def test_categorical_parameter(tmp_path):
    t = line_table(seeds=3)
    t["controller.shaping"] = np.array(["atan", "tanh", "linear", "atan"] * 9, dtype=object)
    paths = sp.write_sweep_figures(t, ["controller.shaping"], tmp_path)
    assert [p.name for p in paths] == ["sweep_line.png", "sweep_distributions.png"]
    t["controller.shaping"] = np.array(["atan", "tanh", "linear"] * 12, dtype=object)
    _check_png(sp.plot_sweep_heatmap(t, "controller.shaping", PHI, tmp_path / "h.png"))


@pytest.mark.slow
def test_more_than_two_varied_parameters_use_the_first_two(tmp_path):
    t = grid_table(seeds=2)
    t["controller.b"] = np.where(t["seed"] == 0, 0.5, 1.0)
    paths = sp.write_sweep_figures(t, [PHI, AMP, "controller.b"], tmp_path)
    assert [p.name for p in paths] == ["sweep_heatmap.png", "sweep_distributions.png"]


@pytest.mark.slow
def test_empty_table(tmp_path):
    t = {k: np.asarray(v)[:0] for k, v in grid_table().items()}
    for varied in ([PHI, AMP], [PHI], []):
        for p in sp.write_sweep_figures(t, varied, tmp_path / str(len(varied))):
            _check_png(p)


@pytest.mark.slow
def test_log_axis_sweep(tmp_path):
    t = line_table()
    t[PHI] = np.geomspace(0.01, 100.0, 12)
    _check_png(sp.plot_sweep_line(t, PHI, tmp_path / "l.png"), LINE_SIZE)


def test_errors(tmp_path):
    t = grid_table()
    with pytest.raises(KeyError, match=r"'controller\.sigma_local'"):
        sp.write_sweep_figures(t, ["controller.sigma_local"], tmp_path)
    assert not list(tmp_path.iterdir())  # checked before writing
    with pytest.raises(ValueError, match="same column"):
        sp.plot_sweep_heatmap(t, PHI, PHI, tmp_path / "h.png")
    with pytest.raises(ValueError, match="repeats"):
        sp.write_sweep_figures(t, [PHI, PHI], tmp_path)
    bad = dict(t, status=np.array(["converged", "exploded"] * 15, dtype=object))
    with pytest.raises(ValueError, match="'exploded'"):
        sp.plot_sweep_distributions(bad, tmp_path / "d.png")
    short = dict(t, seed=np.arange(3))
    with pytest.raises(ValueError, match="differ in length"):
        sp.plot_sweep_line(short, PHI, tmp_path / "l.png")
    missing = {k: v for k, v in t.items() if k != "peak_position_error"}
    with pytest.raises(KeyError, match="'peak_position_error'"):
        sp.plot_sweep_line(missing, PHI, tmp_path / "l.png")


# ----------------------------------------------------------------------------- heatmap colour
def _cell_values(t: dict, name: str, reduce=np.median) -> np.ndarray:
    """The (amplitude, phi) grid of ``reduce`` over each cell's finite values of ``name``."""
    xs, ys = np.unique(t[PHI]), np.unique(t[AMP])
    grid = np.full((ys.size, xs.size), np.nan)
    for r, y in enumerate(ys):
        for c, x in enumerate(xs):
            v = np.asarray(t[name], dtype=float)[(t[PHI] == x) & (t[AMP] == y)]
            v = v[np.isfinite(v)]
            if v.size:
                grid[r, c] = reduce(v)
    return grid


def _main_axes(fig: Figure):
    """The heatmap's axes and, if there is one, its colour bar's."""
    main = [a for a in fig.axes if a.get_label() != "<colorbar>"]
    bars = [a for a in fig.axes if a.get_label() == "<colorbar>"]
    assert len(main) == 1
    return main[0], (bars[0] if bars else None)


@pytest.mark.parametrize("metric", ["final_position_error", "time_to_converge_1mm", "peak_position_error",
                                    "margin_38"])
@pytest.mark.slow
def test_heatmap_colored_by_a_metric_shows_each_cells_value_on_a_colour_bar(tmp_path, captured, metric):
    t = grid_table()
    sp.plot_sweep_heatmap(t, PHI, AMP, tmp_path / "h.png", color=metric)
    ax, bar = _main_axes(captured["h.png"])
    assert bar is not None and bar.get_ylabel().startswith(sp.METRIC_LABELS[metric])
    image = ax.images[0]
    shown = np.ma.filled(image.get_array().astype(float), np.nan)
    np.testing.assert_array_equal(np.isnan(shown), np.isnan(_cell_values(t, metric)))
    np.testing.assert_allclose(shown, _cell_values(t, metric), equal_nan=True)
    assert metric in ax.get_title()


@pytest.mark.slow
def test_metric_colour_scale_is_log_only_for_positive_values_over_two_decades(tmp_path, captured):
    t = grid_table()
    spread = np.linspace(0.0, 1.0, t[PHI].size)
    cases = {
        "wide": (10.0 ** (-6.0 + 4.0 * spread), True),  # four decades
        "two-decades": (10.0 ** (2.0 * spread), False),  # max / min = 100 exactly: not more
        "signed": (1e-3 * (spread - 0.5), False),  # spans decades but crosses zero
    }
    for case, (values, log) in cases.items():
        t["final_position_error"] = values
        sp.plot_sweep_heatmap(t, PHI, AMP, tmp_path / f"{case}.png", color="final_position_error")
        ax, bar = _main_axes(captured[f"{case}.png"])
        assert isinstance(ax.images[0].norm, LogNorm) is log, case
        assert bar.get_ylabel().endswith("(log scale)") is log, case


def test_metric_heatmap_with_several_points_per_cell_shows_the_median(tmp_path, captured):
    t = grid_table(seeds=8)
    sp.plot_sweep_heatmap(t, PHI, AMP, tmp_path / "h.png", color="peak_position_error")
    ax, _ = _main_axes(captured["h.png"])
    shown = np.ma.filled(ax.images[0].get_array().astype(float), np.nan)
    np.testing.assert_allclose(shown, _cell_values(t, "peak_position_error"), equal_nan=True)
    assert not np.allclose(shown, _cell_values(t, "peak_position_error", np.mean), equal_nan=True)
    assert "median" in ax.get_title()


def test_status_colour_stays_categorical(tmp_path, captured):
    t = grid_table()
    sp.plot_sweep_heatmap(t, PHI, AMP, tmp_path / "h.png", color="status")
    ax, bar = _main_axes(captured["h.png"])
    assert bar is None
    rgba = ax.images[0].get_array()
    xs, ys = np.unique(t[PHI]), np.unique(t[AMP])
    for i in range(t[PHI].size):
        r, c = int(np.searchsorted(ys, t[AMP][i])), int(np.searchsorted(xs, t[PHI][i]))
        np.testing.assert_allclose(rgba[r, c], to_rgba(style.STATUS_COLORS[t["status"][i]]))
    labels = [text.get_text() for text in captured["h.png"].legends[0].get_texts()]
    assert [lab.split(" ")[0] for lab in labels[:4]] == list(sp.STATUSES)


def test_unknown_or_non_numeric_colour_is_refused_before_writing(tmp_path):
    t = grid_table()
    with pytest.raises(ValueError, match="'margin_99' is not a column") as info:
        sp.write_sweep_figures(t, [PHI, AMP], tmp_path, color="margin_99")
    for available in ("status", "final_position_error", "time_to_converge_1mm", "margin_38"):
        assert available in str(info.value)
    assert "theorem1_holds" not in str(info.value)  # booleans are drawn as the hatched region
    with pytest.raises(ValueError, match="'message' is not numeric"):
        sp.write_sweep_figures(t, [PHI], tmp_path, color="message")
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_sweep_figures_name_their_scenario(tmp_path, captured):
    sp.write_sweep_figures(grid_table(seeds=2), [PHI, AMP], tmp_path, color="margin_38", scenario_name="paper-s1")
    ax, _ = _main_axes(captured["sweep_heatmap.png"])
    assert ax.get_title().startswith("paper-s1 sweep: ")
    assert captured["sweep_distributions.png"].get_suptitle().startswith("paper-s1 sweep distributions")
    sp.write_sweep_figures(line_table(), [PHI], tmp_path / "line", scenario_name="paper-s2")
    assert captured["sweep_line.png"].get_suptitle().startswith("paper-s2 sweep over controller.phi")
    sp.write_sweep_figures(line_table(), [PHI], tmp_path / "unnamed")
    assert captured["sweep_line.png"].get_suptitle().startswith("sweep over")


@pytest.mark.slow
def test_empty_and_all_failed_tables_colored_by_a_metric(tmp_path):
    empty = {k: np.asarray(v)[:0] for k, v in grid_table().items()}
    _check_png(sp.plot_sweep_heatmap(empty, PHI, AMP, tmp_path / "e.png", color="final_position_error"))
    _check_png(sp.plot_sweep_heatmap(all_failed_table(), PHI, AMP, tmp_path / "f.png",
                                     color="time_to_converge_1mm"))


# ----------------------------------------------------------------------------- the CLI's --color
def _sweep_parser_color():
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    return next(a for a in sub.choices["sweep"]._actions if a.dest == "color")


def test_cli_color_choices_are_the_library_choices_and_named_in_the_help():
    action = _sweep_parser_color()
    assert tuple(action.choices) == sp.COLOR_CHOICES
    assert action.default == "status"
    for choice in sp.COLOR_CHOICES:
        assert choice in action.help


def test_cli_sweep_rejects_an_unknown_color(tmp_path, capsys):
    code = cli.main(["sweep", "paper-s1", "--vary", f"{PHI}=1,2", "--out", str(tmp_path / "s"),
                     "--color", "margin_99"])
    assert code == cli.EXIT_USAGE
    assert "margin_99" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_cli_sweep_draws_the_heatmap_in_the_chosen_color_with_the_scenario_name(tmp_path, monkeypatch, captured):
    """``bilateral sweep ... --color margin_38``: the heatmap of the sweep's results table is
    coloured by ``margin_38`` and titled with the scenario (the sweep itself is stubbed)."""
    from bilateral.batch import sweep_runner

    table = grid_table()
    monkeypatch.setattr(sweep_runner, "run_sweep", lambda spec, out, **kw: {
        "points": 30, "resumed": 0, "computed": 30, "seconds": 0.0, "statuses": {"converged": 30}})
    monkeypatch.setattr(sweep_runner, "results_table", lambda out: table)
    code = cli.main(["sweep", "paper-s1", "--vary", f"{PHI}=0.5,1,2,4,8,16", "--vary", f"{AMP}=0:0.2:5",
                     "--set", "channel.forward.offset=0.3", "--out", str(tmp_path), "--color", "margin_38",
                     "--quiet"])
    assert code == 0
    ax, bar = _main_axes(captured["sweep_heatmap.png"])
    assert bar.get_ylabel().startswith(sp.METRIC_LABELS["margin_38"])
    assert ax.get_title().startswith("paper-s1 sweep: margin_38")
    np.testing.assert_allclose(np.ma.filled(ax.images[0].get_array().astype(float), np.nan),
                               _cell_values(table, "margin_38"))
