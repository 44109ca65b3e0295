"""The ways in a user takes: the README's import paths, ``python -m bilateral.cli``, the scenario
template ``bilateral init`` writes, and ``bilateral report``'s drawer on a small live pair."""

from __future__ import annotations

import importlib
import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario, parse_scenario
from bilateral.io.records import pair_trajectory, side_columns
from bilateral.plots.context import FigureContext
from bilateral.plots.live import draw_live_report

#: the README's import paths and the module each re-exports
README_PATHS = {"bilateral.scenario": "bilateral.config.scenario",
                "bilateral.stability": "bilateral.analysis.stability",
                "bilateral.summary": "bilateral.analysis.summary"}


@pytest.mark.parametrize("path, module", README_PATHS.items())
def test_the_readme_import_paths_give_the_modules_own_objects(path, module):
    api, real = importlib.import_module(path), importlib.import_module(module)
    names = [n for n in real.__all__ if hasattr(api, n)]
    assert set(names) == set(real.__all__), f"{path} lacks {set(real.__all__) - set(names)}"
    assert all(getattr(api, n) is getattr(real, n) for n in names)


def test_python_dash_m_runs_the_command_line():
    proc = subprocess.run([sys.executable, "-m", "bilateral.cli", "--help"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and "usage: bilateral" in proc.stdout and "reproduce" in proc.stdout


def test_the_init_template_is_a_valid_scenario_once_named():
    text = resources.files("bilateral.templates").joinpath("scenario.toml").read_text().replace("__NAME__", "mine")
    sc = parse_scenario(tomllib.loads(text))
    assert sc.name == "mine" and sc.duration > 0


def test_the_live_report_draws_a_pair_with_a_runs_drawers(tmp_path):
    # ~2 s and not marked slow: the fast tests import every module, plots.live included
    sc = load_scenario("paper-s1")
    ticks = 50
    t = np.arange(ticks) * 1e-3
    records = {}
    for side, spec in (("local", sc.local), ("remote", sc.remote)):
        cols = {c: np.zeros(ticks) for c in side_columns(side, spec.dof, sc.task_axes)}
        cols["t"] = t
        cols[f"{side}_x"] = 0.5 + (0.01 if side == "local" else 0.0) * np.sin(t)
        cols[f"{side}_peer_age"] = np.full(ticks, 0.1)
        cols[f"{side}_link_up"] = np.ones(ticks)
        records[side] = cols
    paths = draw_live_report(pair_trajectory(records["local"], records["remote"]), FigureContext.from_scenario(sc),
                             tmp_path)
    assert [p.name for p in paths] == ["positions.png", "torques.png", "operator_force.png", "position_error.png",
                                       "packet_age.png", "lateness.png"]
    assert all(p.stat().st_size > 1000 for p in paths)
