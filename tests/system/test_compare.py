"""Tests of :mod:`bilateral.batch.compare`: controller variants, runs side by side, written files."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from bilateral.batch.compare import CONTROLLER_VARIANTS as ALL_VARIANTS
from bilateral.batch.compare import compare, controller_variant, write_comparison
from bilateral.config.scenario import SubtaskSpec, load_scenario
from bilateral.plots import COMPARISON_FIGURES, FigureContext, style, write_comparison_figures
from bilateral.sim.run import simulate

FIGURES = ("compare_positions.png", "compare_error.png", "compare_torques.png", "compare_lyapunov.png",
           "compare_energy.png")
RUN_FILES = ("trajectory.parquet", "summary.json", "scenario.toml")
ENTRY_KEYS = {"status", "message", "final_position_error", "time_to_converge_1mm", "saturated_fraction",
              "max_saturated_fraction", "lyapunov_largest_increase", "certificate_verdict",
              "certificate_holds", "controller", "subtask", "tracking"}

# every variant the paper's pair (2 + 3 joints) takes: joint-space P+d needs the same joints
CONTROLLER_VARIANTS = tuple(v for v in ALL_VARIANTS if v != "pd-joint")


@pytest.fixture(scope="module")
def sc():
    return replace(load_scenario("paper-s1"), duration=3.0)


@pytest.fixture(scope="module")
def results(sc):
    return compare(sc, CONTROLLER_VARIANTS)


def _check_png(path, controllers=()):
    """A PNG with drawn data: coloured pixels (none in a figure of only axes and text) and
    the colour of each controller in ``controllers``."""
    with Image.open(path) as im:
        im.load()
        assert im.format == "PNG"
        assert im.width > 400 and im.height > 300
        rgb = np.asarray(im.convert("RGB"), dtype=np.int64)
    assert ((rgb.max(axis=-1) - rgb.min(axis=-1)) > 60).mean() > 0.001, path.name
    for name in controllers:
        target = np.round(np.asarray(to_rgb(style.CONTROLLER_COLORS[name])) * 255)
        assert np.all(np.abs(rgb - target) <= 12, axis=-1).sum() > 100, (path.name, name)


# ----------------------------------------------------------------------------- variants
def test_npd_variant_keeps_an_npd_controller(sc):
    v = controller_variant(sc, "npd")
    assert v.controller == sc.controller
    assert v.subtask == sc.subtask
    assert v.local == sc.local and v.remote == sc.remote and v.forward == sc.forward


def test_npd_variant_keeps_tanh_shaping_and_b(sc):
    base = replace(sc, controller=replace(sc.controller, shaping="tanh", b=0.5, phi=(3.0, 1.5)))
    c = controller_variant(base, "npd").controller
    assert (c.kind, c.shaping, c.b, c.phi) == ("npd", "tanh", 0.5, (3.0, 1.5))


def test_pd_variant_uses_phi_as_kp(sc):
    base = replace(sc, controller=replace(sc.controller, shaping="tanh", b=0.5, phi=(3.0, 1.5)))
    v = controller_variant(base, "pd")
    c = v.controller
    assert (c.kind, c.shaping, c.b, c.phi) == ("pd", "linear", 1.0, (3.0, 1.5))
    assert c.sigma_local == sc.controller.sigma_local
    assert c.sigma_remote == sc.controller.sigma_remote
    assert v.subtask == sc.subtask


def test_npd_nosubtask_variant(sc):
    v = controller_variant(sc, "npd-nosubtask")
    assert sc.subtask.kind == "quadratic"
    assert v.subtask == SubtaskSpec("none")
    assert v.controller == controller_variant(sc, "npd").controller


def test_variants_of_a_pd_scenario(sc):
    pd = controller_variant(sc, "pd")
    npd = controller_variant(pd, "npd").controller
    assert (npd.kind, npd.shaping, npd.b, npd.phi) == ("npd", "atan", 1.0, sc.controller.phi)
    assert controller_variant(pd, "pd").controller == pd.controller
    assert controller_variant(pd, "npd-nosubtask").controller == npd


def test_unknown_variant_names_it_and_lists_the_known_ones(sc):
    with pytest.raises(ValueError, match="'p-d'") as info:
        controller_variant(sc, "p-d")
    for name in CONTROLLER_VARIANTS:
        assert name in str(info.value)


def test_compare_checks_names_before_running(sc):
    with pytest.raises(ValueError, match="'bogus'"):
        compare(sc, ["npd", "bogus"])
    with pytest.raises(ValueError, match="more than once"):
        compare(sc, ["pd", "pd"])
    with pytest.raises(ValueError, match="no controller variant"):
        compare(sc, [])


# ----------------------------------------------------------------------------- runs and files
def test_compare_runs_every_variant(sc, results):
    assert list(results) == list(CONTROLLER_VARIANTS)
    for name, r in results.items():
        assert r.status == "finished", r.message
        assert r.scenario == controller_variant(sc, name)
        assert len(r.trajectory) > 100


@pytest.mark.slow
def test_write_comparison_writes_every_file(sc, results, tmp_path):
    paths = write_comparison(sc, results, tmp_path / "cmp")
    out = tmp_path / "cmp"
    expected = [out / n / f for n in CONTROLLER_VARIANTS for f in RUN_FILES]
    expected += [out / f for f in FIGURES] + [out / "comparison.md", out / "comparison.json"]
    assert paths == expected
    for p in expected:
        assert p.is_file() and p.stat().st_size > 0, p
    for f in FIGURES:
        _check_png(out / f, CONTROLLER_VARIANTS)
    report = json.loads((out / "comparison.json").read_text())
    assert report["scenario"] == sc.name
    assert list(report["controllers"]) == list(CONTROLLER_VARIANTS)
    assert report["figures"] == list(FIGURES)
    for name, entry in report["controllers"].items():
        assert set(entry) == ENTRY_KEYS
        assert entry["status"] == "finished"
        assert entry["final_position_error"] > 0.0
        assert 0.0 <= entry["max_saturated_fraction"] <= 1.0
        assert entry["certificate_verdict"]
        summary = json.loads((out / name / "summary.json").read_text())
        assert summary["controller_variant"] == name
        assert summary["final_position_error"] == entry["final_position_error"]
    assert report["controllers"]["pd"]["controller"]["kind"] == "pd"
    assert report["controllers"]["npd-nosubtask"]["subtask"] == "none"
    assert report["controllers"]["npd"]["certificate_verdict"].startswith("Theorem 1")
    assert report["controllers"]["pd"]["certificate_verdict"].startswith("P+D")


@pytest.mark.slow
def test_diverged_runs_are_written_and_plotted(sc, results, tmp_path):
    def diverging(name, rate):
        v = controller_variant(sc, name)
        return simulate(replace(v, solver=replace(v.solver, divergence_rate=rate)), progress=False)

    mixed = {"npd": results["npd"], "pd": diverging("pd", 0.3), "npd-nosubtask": diverging("npd-nosubtask", 0.05)}
    assert mixed["pd"].status == "diverged" and 1 < len(mixed["pd"].trajectory) < 100
    assert mixed["npd-nosubtask"].status == "diverged"
    write_comparison(sc, mixed, tmp_path)
    for f in FIGURES:
        _check_png(tmp_path / f)
    report = json.loads((tmp_path / "comparison.json").read_text())
    assert report["controllers"]["pd"]["status"] == "diverged"
    assert "diverged at t" in report["controllers"]["pd"]["message"]
    assert (tmp_path / "pd" / "trajectory.parquet").is_file()


@pytest.mark.slow
def test_torque_limited_local_robot(sc, tmp_path):
    limited = replace(sc, local=replace(sc.local, torque_limit=(4.0, 4.0)))
    res = compare(limited, ["npd", "pd"])
    for r in res.values():
        assert r.status == "finished", r.message
        assert r.scenario.local.torque_limit == (4.0, 4.0)
        assert abs(r.trajectory.block("local_tau", 2)).max() <= 4.0 + 1e-9
    write_comparison(limited, res, tmp_path)
    _check_png(tmp_path / "compare_torques.png")
    report = json.loads((tmp_path / "comparison.json").read_text())
    assert set(report["controllers"]) == {"npd", "pd"}


def test_write_comparison_rejects_bad_input(sc, results, tmp_path):
    with pytest.raises(ValueError, match="empty"):
        write_comparison(sc, {}, tmp_path)
    with pytest.raises(ValueError, match="folder name"):
        write_comparison(sc, {"a/b": results["npd"]}, tmp_path)


@pytest.mark.slow
def test_comparison_figures_from_the_results_alone(sc, results, tmp_path):
    """The figures read the runs' scenarios: no base scenario needed; the title names it."""
    paths = write_comparison_figures(results, tmp_path)
    assert [p.name for p in paths] == list(COMPARISON_FIGURES) == list(FIGURES)
    for p in paths:
        _check_png(p, CONTROLLER_VARIANTS)
    ctx = FigureContext.from_scenario(replace(sc, name="renamed"))
    only_pd = write_comparison_figures({"pd": results["pd"]}, tmp_path / "pd", context=ctx)
    _check_png(only_pd[0], ["pd"])
    with pytest.raises(ValueError, match="empty"):
        write_comparison_figures({}, tmp_path)
