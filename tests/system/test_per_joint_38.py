"""The per-joint form of condition (38) (docs/per-joint-saturation.md): its value by hand, its
relation to the paper's (38), the certificate and tune using it, and V non-increasing on random
scenarios that it certifies and the paper's (38) does not."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.analysis.stability import certify, tune
from bilateral.batch.sweep import evaluate_point
from bilateral.config.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def _with_limits(sc, local=None, remote=None):
    out = sc
    if local is not None:
        out = replace(out, local=replace(out.local, torque_limit=tuple(local)))
    if remote is not None:
        out = replace(out, remote=replace(out.remote, torque_limit=tuple(remote)))
    return out


def test_per_joint_38_equals_the_papers_when_the_joints_are_alike():
    """paper-s1/s2/s3: equal limits; joint 1 has both Omega_max and J_max, so both forms agree."""
    for name in ("paper-s1", "paper-s2", "paper-s3"):
        by = {c.name: c for c in certify(load_scenario(name)).conditions}
        assert by["(38) per joint"].bound == pytest.approx(by["(38)"].bound, rel=1e-12)
        assert by["(38) per joint"].required and not by["(38)"].required


def test_per_joint_38_by_hand_for_a_weak_wrist():
    """paper-s1's remote with limits (20, 6, 1.5) N m: joint 3's own limit and load decide.

    omega = 1, T = 0.4 s, z = 2, N_max = pi/2 (atan, b = 1); Omega = (6.7082, 3.3541, 1.1180) N m
    (0.3 kg at 0.38/0.76/1.14 m), J_i,max = (1.14, 0.76, 0.38) m:
    joint 3: (1.5 - 1.1180) / (2 * 0.38 * pi/2 * 1.8) = 0.17775...
    """
    sc = _with_limits(load_scenario("paper-s1"), remote=(20.0, 6.0, 1.5))
    cert = certify(sc)
    g = 9.81 * 0.3
    omega3 = g * 0.38
    expected = (1.5 - omega3) / (2 * 0.38 * math.pi / 2 * (1 + 2 * 0.4))
    by = {c.name: c for c in cert.conditions}
    assert by["(38) per joint"].bound == pytest.approx(expected, rel=1e-12)
    assert "remote joint 3" in by["(38) per joint"].detail
    # the paper's: B_min - Omega_max = 1.5 - 6.708 < 0: no gain at all
    assert by["(38)"].bound < 0
    assert not cert.verdict.startswith("no gains")  # the per-joint form leaves gains
    assert not cert.holds  # phi = 2 is above 0.178


@settings(max_examples=40, deadline=None)
@given(limits=st.lists(st.floats(7.0, 60.0), min_size=3, max_size=3), phi=st.floats(0.1, 3.0))
def test_the_papers_38_implies_the_per_joint_form(limits, phi):
    sc = _with_limits(load_scenario("paper-s1"), remote=limits)
    sc = replace(sc, controller=replace(sc.controller, phi=(phi, phi)))
    by = {c.name: c for c in certify(sc).conditions}
    assert by["(38) per joint"].bound >= by["(38)"].bound * (1 - 1e-12)
    if by["(38)"].holds:
        assert by["(38) per joint"].holds


def test_tune_uses_the_per_joint_form_and_certifies_where_the_paper_cannot():
    sc = _with_limits(load_scenario("paper-s1"), remote=(20.0, 6.0, 1.5))
    tuned, cert = tune(sc, margin=0.05)
    assert cert.holds and cert.proof
    assert cert.verdict.startswith("Theorem 1 holds with (38) per joint")
    assert tuned.controller.phi[0] == pytest.approx(cert.quantities["bound38_per_joint"] / 1.05, rel=1e-12)


pytest.importorskip("pinocchio")


@pytest.mark.slow
def test_a_sampled_certificate_says_it_is_not_a_proof():
    sampled = certify(load_scenario("panda-wall"), bounds="sampled")
    assert not sampled.proof and sampled.verdict.endswith("not a proof)")
    assert {r.bounds_kind for r in sampled.robots} == {"sampled"}
    proven = certify(load_scenario("panda-wall"))
    assert proven.proof and "not a proof" not in proven.verdict
    # the proven bounds are never below the sampled (attained) estimates
    for a, b in zip(sampled.robots, proven.robots):
        assert all(x <= y for x, y in zip(a.omega, b.omega))
        assert a.jacobian2_max <= b.jacobian2_max and a.jacobian_max <= b.jacobian_max
    with pytest.raises(ValueError, match="bounds = 'guess'"):
        certify(load_scenario("panda-wall"), bounds="guess")


def test_the_certificate_uses_the_proven_upper_bound_not_the_attained_value():
    cert = certify(load_scenario("panda-wall"))
    remote = cert.robots[1]
    gravity2 = next(c for c in cert.conditions if c.name == "gravity remote joint 2")
    assert gravity2.value == remote.omega[1] > remote.omega_attained[1]


def _study():
    spec = importlib.util.spec_from_file_location("per_joint_saturation", ROOT / "studies" / "per_joint_saturation.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_v_never_rises_on_random_scenarios_only_the_per_joint_form_certifies():
    """A small sample of the study (studies/per_joint_saturation.py runs hundreds): every run is
    certified by (38) per joint and not by the paper's (38), some saturate, and V never rises; the
    comparison group with (31) broken shows that the same check does see V rise."""
    study = _study()
    rows = [evaluate_point(raw) for raw in study.draw_scenarios(8, seed=3)]
    assert all(r["theorem1_holds"] and r["margin_38"] < 0 for r in rows)
    assert all(r["status"] in ("converged", "bounded") for r in rows)
    assert any(r["saturated_fraction_local"] > 0 or r["saturated_fraction_remote"] > 0 for r in rows)
    rises = np.array([r["lyapunov_largest_increase"] for r in rows])
    assert np.all(rises <= study.V_TOL)
    broken = [evaluate_point(raw) for raw in study.draw_scenarios(4, seed=3, control="sigma-below")]
    assert max(r["lyapunov_largest_increase"] for r in broken) > 100 * study.V_TOL
