"""The plan: the default step and why it is what it is."""

from __future__ import annotations

from bilateral.scenario import load_scenario


def test_the_default_step_says_which_robot_and_mode_set_it():
    from bilateral.sim.plan import compile_plan

    free = compile_plan(load_scenario("paper-s1").with_changes({"duration": 1.0, "solver.method": "rk4"}))
    assert "remote arm's joint-damping mode" in free.step_reason and "1.44e+03 1/s" in free.step_reason
    wall = compile_plan(load_scenario("paper-s3").with_changes({"duration": 1.0, "solver.method": "rk4"}))
    assert wall.step <= free.step
    assert compile_plan(load_scenario("paper-s1").with_duration(1.0).with_step(1e-3)).step_reason == \
        "solver.step = 0.001 s, as set"


def test_workspace_modes_are_computed_once_across_sweep_points():
    """``fastest_modes`` is cached on what it depends on: a sweep point whose scenario is parsed
    anew but varies neither robot, the damping gains nor the wall reuses the sampling."""
    from dataclasses import replace

    from bilateral.sim.plan import _fastest_modes, fastest_modes

    a = load_scenario("paper-s3")
    b = load_scenario("paper-s3")  # parsed again: equal, not the same objects
    b = replace(b, controller=replace(b.controller, phi=tuple(2 * p for p in b.controller.phi)))
    modes = fastest_modes(a)
    hits = _fastest_modes.cache_info().hits
    assert fastest_modes(b) is modes
    assert _fastest_modes.cache_info().hits == hits + 1
