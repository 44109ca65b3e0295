"""The plan: the default step and why it is what it is."""

from __future__ import annotations

from bilateral.scenario import load_scenario


def test_the_default_step_says_which_robot_and_mode_set_it():
    from bilateral.sim.plan import compile_plan

    free = compile_plan(load_scenario("paper-s1").with_duration(1.0))
    assert "remote arm's joint-damping mode" in free.step_reason and "1.44e+03 1/s" in free.step_reason
    wall = compile_plan(load_scenario("paper-s3").with_duration(1.0))
    assert wall.step <= free.step
    assert compile_plan(load_scenario("paper-s1").with_duration(1.0).with_step(1e-3)).step_reason == \
        "solver.step = 0.001 s, as set"
