"""Invariants over every shipped scenario (as dm_control's suite tests), and the paper's
claims on the full-length runs (Section 6)."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral.analysis.lyapunov import largest_increase
from bilateral.analysis.paper import check_claims
from bilateral.analysis.summary import summarize
from bilateral.config.scenario import SCENARIOS, load_scenario
from bilateral.sim.run import simulate
from conftest import shortened


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_scenario_is_finite_bounded_and_deterministic(name):
    sc = shortened(name, 6.0)
    a = simulate(sc, progress=False)
    b = simulate(sc, progress=False)
    assert a.status == "finished"
    assert np.all(np.isfinite(a.trajectory.data))
    assert np.array_equal(a.trajectory.data, b.trajectory.data)
    tr = a.trajectory
    for side, limit, dof in (("local", sc.local.torque_limit, sc.local.dof),
                             ("remote", sc.remote.torque_limit, sc.remote.dof)):
        assert np.all(np.abs(tr.block(f"{side}_tau", dof)) <= np.asarray(limit) + 1e-12)


@pytest.fixture(scope="module")
def full_runs():
    """The three paper scenarios at full length (150 s each, ~2 s of kernel time each)."""
    out = {}
    for name in SCENARIOS:
        res = simulate(load_scenario(name), progress=False)
        out[name] = (res, summarize(res))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_full_run_agrees_with_the_papers_claims(full_runs, name):
    res, summary = full_runs[name]
    claims = check_claims(name, res.trajectory, summary)
    assert claims
    failed = [f"{c.claim}: {c.measured}" for c in claims if not c.holds]
    assert not failed, failed


@pytest.mark.parametrize("name", ["paper-s1", "paper-s3"])
def test_lyapunov_functional_is_non_increasing_under_theorem_1(full_runs, name):
    res, summary = full_runs[name]
    assert summary["certificate"]["holds"]
    v = res.trajectory["lyapunov"]
    # "up to integration error": the RK4 error on V is ~1e-10 J at the default step
    assert largest_increase(v) <= 1e-9 * abs(v[0])
    assert v[-1] < v[0]


def test_s3_wall_force_tracks_coordination_force_in_steady_contact(full_runs):
    tr = full_runs["paper-s3"][0].trajectory
    steady = (tr.t >= 60) & (tr.t <= 90)
    assert np.all(tr["penetration"][steady] > 0)
    rel = np.abs(tr["env_fx"][steady] - tr["coordination_fx"][steady]) / np.abs(tr["coordination_fx"][steady])
    assert rel.max() < 0.10
    # the coordination force is capped at phi pi / 2 (the local arm stretches instead)
    assert np.all(np.abs(tr["coordination_fx"]) <= 2.0 * np.pi / 2)
