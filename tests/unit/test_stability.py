"""The Theorem 1 certificate against the paper's own numbers (Section 6)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bilateral.analysis.stability import certify, tune
from bilateral.config.scenario import load_scenario
from bilateral.sim.run import simulate


def truncate2(x: float) -> float:
    """The paper truncates to two decimals (3.355 -> 3.35)."""
    return math.floor(x * 100) / 100


@pytest.fixture(scope="module")
def paper_cert():
    return certify(load_scenario("paper-s3"))


def test_gravity_bounds_are_the_papers(paper_cert):
    local, remote = paper_cert.robots
    assert truncate2(local.omega_max) == 3.35
    assert truncate2(remote.omega_max) == 6.71
    # independent arithmetic: g (m1 + m2) L1 + g m2 L2 etc. for point masses (Section 6)
    assert local.omega_max == pytest.approx(9.81 * 0.38 * (0.6 + 0.3))
    assert remote.omega_max == pytest.approx(9.81 * 0.38 * (0.9 + 0.6 + 0.3))


def test_damping_coefficients_are_the_papers(paper_cert):
    q = paper_cert.quantities
    assert truncate2(q["sigma_over_phi_local"]) == 0.92
    assert truncate2(q["sigma_over_phi_remote"]) == 3.11


def test_min_phi_fixed_is_the_papers(paper_cert):
    assert truncate2(paper_cert.quantities["min_phi_fixed"]) == 2.06
    assert paper_cert.round_trip_delay == pytest.approx(0.4)


def test_paper_gains_satisfy_theorem_1(paper_cert):
    assert paper_cert.holds
    by_name = {c.name: c for c in paper_cert.conditions}
    assert by_name["(31) remote"].margin == pytest.approx(6.24 - 3.11904, rel=1e-9) or by_name["(31) remote"].margin > 0
    assert by_name["(38)"].value == 2.0 and by_name["(38)"].bound == pytest.approx(2.0615622, rel=1e-6)
    assert paper_cert.quantities["remark2_b_max"] == 1.0


def test_planar_bounds_are_true_suprema():
    # "verified": random configurations never exceed the closed form, the stretched pose attains it
    chain = load_scenario("paper-s3").remote.chain()
    rng = np.random.default_rng(0)
    om = chain.gravity_bounds()
    jmax, j2max = chain.jacobian_bounds()
    worst_g, worst_j, worst_j2 = np.zeros(3), 0.0, 0.0
    for q in rng.uniform(-np.pi, np.pi, (5000, 3)):
        _, _, G, _, J, _ = chain.terms(q, np.zeros(3))
        worst_g = np.maximum(worst_g, np.abs(G))
        worst_j = max(worst_j, np.abs(J).max())
        worst_j2 = max(worst_j2, np.abs(J.T @ J).max())
    assert np.all(worst_g <= om + 1e-12) and worst_j <= jmax + 1e-12 and worst_j2 <= j2max + 1e-12
    _, _, G0, _, J0, _ = chain.terms(np.zeros(3), np.zeros(3))
    assert np.allclose(np.abs(G0), om) and np.abs(J0).max() == pytest.approx(jmax)


def test_torque_limit_below_gravity_means_no_gains_and_still_runs():
    sc = load_scenario("paper-s1")
    weak = replace(sc, remote=replace(sc.remote, torque_limit=(5.0, 20.0, 20.0)), duration=1.0)
    cert = certify(weak)
    assert not cert.holds
    assert cert.verdict.startswith("no gains satisfy Theorem 1")
    assert "remote joint 1" in cert.verdict
    with pytest.raises(ValueError, match="no gains satisfy Theorem 1"):
        tune(weak)
    assert simulate(weak, progress=False).status == "finished"


def test_violated_damping_condition_fails_with_negative_margin():
    sc = load_scenario("paper-s1")
    low = replace(sc, controller=replace(sc.controller, sigma_remote=(3.0, 3.0, 3.0)))
    cert = certify(low)
    c31 = {c.name: c for c in cert.conditions}["(31) remote"]
    assert not c31.holds and c31.margin < 0 and not cert.holds


@pytest.mark.parametrize("margin", [0.0, 0.05, 0.3])
def test_tune_meets_both_conditions_with_the_margin(margin):
    sc = load_scenario("paper-s2")
    tuned, cert = tune(sc, margin)
    assert cert.holds
    q = cert.quantities
    c = tuned.controller
    assert c.sigma_local[0] >= (1 + margin) * q["sigma_over_phi_local"] * max(c.phi) * (1 - 1e-12)
    assert max(c.phi) * (1 + margin) <= q["min_phi_fixed"] * (1 + 1e-12)


def test_dissipation_from_a_run_tightens_condition_38():
    sc = load_scenario("paper-s3")
    base = certify(sc)
    with_diss = certify(sc, dissipation={"local": 0.0, "remote": 0.5})
    b0 = {c.name: c for c in base.conditions}["(38)"].bound
    b1 = {c.name: c for c in with_diss.conditions}["(38)"].bound
    # phi_diss = omega diss / (z J N (omega + 2T)) = 0.5 / (2 * 1.14 * pi/2 * 1.8)
    assert b0 - b1 == pytest.approx(0.5 / (2 * 1.14 * math.pi / 2 * 1.8))


def test_pd_certificate_has_only_the_delay_condition():
    from bilateral.config.specs import PdSpec

    sc = load_scenario("paper-s1")
    pd = replace(sc, controller=PdSpec((2.0, 2.0), "linear", 1.0, (1.86,) * 2, (6.24,) * 3))
    cert = certify(pd)
    names = [c.name for c in cert.conditions]
    assert "(38)" not in names and "(31) remote" in names
    assert cert.holds and "saturation is not covered" in cert.verdict
    with pytest.raises(ValueError, match="tune designs the nP\\+D law"):
        tune(pd)


def test_cached_robot_bounds_equal_a_fresh_computation():
    """The bounds are cached on (robot, gains): a second scenario with the same robot gets the
    very numbers a computation from scratch gives, for each shipped planar scenario."""
    from bilateral.analysis.stability import _robot_bounds, robot_bounds

    for name in ("paper-s1", "paper-s2", "paper-s3"):
        sc = load_scenario(name)
        for label, spec, sigma in (("local", sc.local, sc.controller.sigma_local),
                                   ("remote", sc.remote, sc.controller.sigma_remote)):
            fresh = _robot_bounds.__wrapped__(label, spec, sigma)
            assert robot_bounds(label, spec, sigma) == fresh
            assert robot_bounds(label, load_scenario(name).remote if label == "remote" else
                                load_scenario(name).local, list(sigma)) == fresh


def test_certificate_of_a_reparsed_scenario_is_unchanged():
    """A sweep's points parse the scenario again: the cached bounds give the same certificate."""
    from bilateral.analysis.stability import _robot_bounds

    first = certify(load_scenario("paper-s3")).to_dict()
    _robot_bounds.cache_clear()
    fresh = certify(load_scenario("paper-s3")).to_dict()
    again = certify(load_scenario("paper-s3")).to_dict()
    assert first == fresh == again


def test_a_shaping_width_scales_the_phi_bound_of_38_and_leaves_31_alone():
    # (38) bounds phi N_max and N_max = b w pi / 2, so its bound on phi grows as 1 / w; (31) has no N
    base = certify(load_scenario("paper-s1"))
    narrow = certify(load_scenario("paper-s1").with_changes({"controller.width": 0.1}))
    assert narrow.shaping_bound == pytest.approx(0.1 * base.shaping_bound, rel=1e-15)
    assert narrow.quantities["bound38_per_joint"] == pytest.approx(10 * base.quantities["bound38_per_joint"], rel=1e-12)
    assert narrow.quantities["sigma_over_phi_local"] == base.quantities["sigma_over_phi_local"]
