"""Runs that cannot fit are refused before anything is allocated, with the fields to change."""

from __future__ import annotations

import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from bilateral.cli import main
from bilateral.config.scenario import load_scenario
from bilateral.config.specs import SubtaskSpec
from bilateral.model import channel as ch
from bilateral.sim import budget
from bilateral.sim.plan import compile_plan
from bilateral.sim.run import run_plan, simulate


def test_the_estimate_bounds_what_a_run_really_allocates():
    sc = load_scenario("paper-s1").with_changes({"duration": 20.0, "solver.method": "rk4"})
    run_plan(compile_plan(sc.with_duration(1.0)), progress=False)  # first use: the imports' memory is not the run's
    plan = compile_plan(sc)
    est = budget.estimate(sc, plan.step)
    assert est.steps >= plan.t_grid.size - 1
    assert est.steps <= 1.01 * (plan.t_grid.size - 1) + 10
    tracemalloc.start()
    run_plan(plan, progress=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # the delay history, the output and the grid dominate: the estimate is within 2x of the peak
    assert 0.5 * peak <= est.total - est.parts["workspace sampling"] <= 2.0 * peak + 2**20


@pytest.mark.parametrize(("change", "named"), [
    (lambda sc: sc.with_duration(1e9), "duration = 1e+09 s"),
    (lambda sc: replace(sc, remote=replace(sc.remote, link_lengths=(0.01,) * 20000, link_masses=(0.01,) * 20000,
                                           torque_limit=(20.0,) * 20000, q0=(0.0,) * 20000, qd0=(0.0,) * 20000),
                        # the lists sized by the remote's joints follow it (bilateral.config.rules)
                        controller=replace(sc.controller, sigma_remote=(6.24,) * 20000),
                        subtask=SubtaskSpec("none")),
     "remote 20000 joints"),
    (lambda sc: replace(sc, forward=ch.RandomDelay(0.2, 0.1, 1.0, 0, 10**10)), "random delay"),
])
@pytest.mark.slow
def test_a_run_that_cannot_fit_is_refused_before_allocating(change, named):
    sc = change(load_scenario("paper-s1"))
    tracemalloc.start()
    with pytest.raises(budget.ResourceError, match="above the limit") as info:
        simulate(sc, progress=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert named in str(info.value)
    assert peak < 64 * 2**20


def test_the_limit_can_be_raised_and_lowered():
    sc = load_scenario("paper-s1")
    assert budget.check(sc, 1e-3, max_memory=2**40).total > 0
    with pytest.raises(budget.ResourceError, match="limit of 1 MiB"):
        budget.check(sc, 1e-3, max_memory=2**20)


def test_environment_variable_sets_the_limit(monkeypatch):
    monkeypatch.setenv("BILATERAL_MAX_MEMORY", "0.5")
    assert budget.default_memory_limit() == 2**29
    monkeypatch.setenv("BILATERAL_MAX_MEMORY", "lots")
    with pytest.raises(budget.ScenarioError, match="BILATERAL_MAX_MEMORY = 'lots'"):
        budget.default_memory_limit()


def test_cli_reports_a_run_that_cannot_fit_as_invalid_input(tmp_path, capsys):
    assert main(["run", "paper-s1", "--duration", "1e9", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "needs about" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_time_estimate_scales_with_steps():
    sc = load_scenario("paper-s1")
    short, long = budget.estimate(sc.with_duration(10.0), 1e-3), budget.estimate(sc.with_duration(100.0), 1e-3)
    assert long.seconds / short.seconds == pytest.approx(10.0, rel=0.02)
    assert np.isclose(long.steps / short.steps, 10.0, rtol=0.02)
