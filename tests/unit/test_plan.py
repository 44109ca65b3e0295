"""The plan: the default step and why it is what it is."""

from __future__ import annotations

from bilateral.config.scenario import load_scenario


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


def test_workspace_sampling_fills_the_mass_matrices_and_jacobians_of_every_sample():
    """``_mass_and_jacobians`` (the core's batch, at rest and without gravity) writes ``M(q)``
    and ``J(q)`` of every row, the very bits of :func:`bilateral.model.robots.planar.planar_terms`."""
    import numpy as np

    from bilateral.model.robots.planar import PlanarChain, planar_terms
    from bilateral.sim.plan import _mass_and_jacobians

    chain = PlanarChain((0.5, 0.3, 0.2), (1.0, 0.5, 0.7), 9.81, "planar-rods")
    n = chain.dof
    qs = np.random.default_rng(8).uniform(-np.pi, np.pi, (50, n))
    Ms, Js = np.full((50, n, n), np.nan), np.full((50, 2, n), np.nan)
    _mass_and_jacobians(chain.geometry, qs, Ms, Js)
    M, C, G, X, J, Jd = np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty(2), np.empty((2, n)), np.empty((2, n))
    for k in range(len(qs)):
        planar_terms(chain.geometry, 0.0, qs[k], np.zeros(n), np.empty(7 * n), M, C, G, X, J, Jd)
        np.testing.assert_array_equal(Ms[k], M)
        np.testing.assert_array_equal(Js[k], J)
