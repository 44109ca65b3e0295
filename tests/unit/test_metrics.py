"""One run's metrics (``bilateral.analysis.metrics``): the convergence time against closed forms, the
saturation fractions, the certificate with the run's dissipation, and ``summary.json`` and a
sweep row agreeing on every number and on Theorem 1 for the same scenario.

The scenarios are paper-s1 cut to 4 s (a few tenths of a second each once compiled).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bilateral.analysis.metrics import run_metrics, time_to_converge
from bilateral.analysis.stability import certify
from bilateral.analysis.summary import summarize
from bilateral.batch.sweep import apply_overrides, base_table, evaluate_point
from bilateral.config.scenario import parse_scenario
from bilateral.sim.plan import StepWarning
from bilateral.sim.run import simulate
from conftest import shortened

DURATION = 4.0
# phi just below the (38) bound without the run's dissipation (phi_fixed = 2.06156 with these
# sigma), above it with the dissipation the run produces (phi_diss ~ 9e-5): the certificate
# holds only if the dissipation is left out
NEAR_38 = {"controller.sigma_local": 3.0, "controller.sigma_remote": 8.0, "controller.phi": 2.06155}
# a stiff gain against weak remote joints 2 and 3: they saturate, at different samples
SATURATING = {"controller.phi": 20.0, "remote.torque_limit": [20.0, 5.0, 2.0]}


@pytest.fixture(scope="module")
def base() -> dict:
    return base_table(shortened("paper-s1", DURATION))


@pytest.fixture(scope="module")
def runs(base) -> dict:
    out = {}
    for name, overrides in (("near-38", NEAR_38), ("saturating", SATURATING)):
        raw = apply_overrides(base, overrides)
        out[name] = (raw, simulate(parse_scenario(raw), progress=False))
    return out


# ------------------------------------------------------------------------- time to converge


def test_time_to_converge_of_an_exponential_is_the_first_sample_past_ln_1000():
    t = np.arange(0, 1001) * 0.01  # 0 .. 10 s
    # e^-t < 1e-3 from t = ln(1000) = 6.9078 s on: the first sample after it is 6.91 s
    assert time_to_converge(t, np.exp(-t)) == pytest.approx(6.91, abs=1e-12)
    assert time_to_converge(t, 1e-4 * np.ones_like(t)) == 0.0  # inside from the start
    assert time_to_converge(t, 1e-2 * np.exp(-t / 10)) is None  # 3.7e-3 m at the end: never


def test_time_to_converge_counts_a_non_finite_error_as_outside():
    t = np.arange(5.0)
    assert time_to_converge(t, np.array([1.0, 0.0, 0.0, 0.0, np.nan])) is None
    assert time_to_converge(t, np.array([np.nan, 1.0, 0.0, 0.0, 0.0])) == 2.0


# ----------------------------------------------------------------- saturation and certificate


def test_any_joint_saturated_fraction_counts_samples_with_at_least_one_saturated_joint(runs):
    _, res = runs["saturating"]
    m = run_metrics(res)
    assert m.saturated_fraction_local == (0.0, 0.0)
    per_joint = np.array(m.saturated_fraction_remote)
    assert per_joint[0] == 0.0 and per_joint[1] > 0 and per_joint[2] > 0
    # at least the worst joint, at most the sum; here joints 2 and 3 saturate at different
    # samples, so the robot's fraction is the sum (0.25 % + 0.75 % of the 401 samples)
    assert per_joint.max() < m.saturated_any_remote <= per_joint.sum() + 1e-15
    assert m.saturated_any_remote == pytest.approx(4 / 401, abs=1e-15)
    assert m.saturated_any_local == 0.0


def test_certificate_uses_the_runs_dissipation(runs):
    raw, res = runs["near-38"]
    m = run_metrics(res)
    assert m.max_dissipation_remote == float(np.max(res.trajectory["dissipation_remote"]))
    assert 1e-4 < m.max_dissipation_remote < 1e-3  # N m: small, but enough to move the (38) bound
    without = certify(parse_scenario(raw))
    assert without.holds  # phi_diss = 0
    by = {c.name: c for c in m.certificate.conditions}
    assert not m.certificate.holds and not by["(38)"].holds
    assert -1e-4 < by["(38)"].margin < 0 < {c.name: c for c in without.conditions}["(38)"].margin
    assert "(38)" in m.certificate.verdict


def test_a_diverged_run_has_no_convergence_time(base):
    raw = apply_overrides(base, {"controller.sigma_remote": 62.4, "remote.torque_limit": 1e6, "solver.step": 0.01})
    with pytest.warns(StepWarning, match="exceeds the RK4 stability limit"):
        res = simulate(parse_scenario(raw), progress=False)
    assert res.status == "diverged"
    assert run_metrics(res).time_to_converge_1mm is None


# ------------------------------------------------------------- summary.json == the sweep's row


@pytest.mark.parametrize("name", ["near-38", "saturating"])
def test_summary_and_sweep_row_agree_on_theorem1_and_every_metric(runs, name):
    raw, res = runs[name]
    summary = summarize(res)
    row = evaluate_point(raw)  # runs the same scenario again: the same run, bit for bit
    cert = summary["certificate"]
    assert row["theorem1_holds"] == cert["holds"]
    assert row["theorem1_verdict"] == cert["verdict"]
    margins = {c["name"]: c["margin"] for c in cert["conditions"]}
    assert row["margin_31_local"] == margins["(31) local"]
    assert row["margin_31_remote"] == margins["(31) remote"]
    assert row["margin_38"] == margins["(38)"]
    assert row["final_position_error"] == summary["final_position_error"]
    assert row["peak_position_error"] == summary["max_position_error"] == summary["peak_position_error"]
    assert row["lyapunov_largest_increase"] == summary["lyapunov_largest_increase"]
    tc = summary["time_to_converge_1mm"]
    assert (math.isnan(row["time_to_converge_1mm"]) and tc is None) or row["time_to_converge_1mm"] == tc
    for robot in ("local", "remote"):
        assert row[f"saturated_fraction_{robot}"] == summary["saturated_fraction_any"][robot]
        assert max(summary["saturated_fraction"][robot]) <= summary["saturated_fraction_any"][robot]
    if name == "near-38":
        assert not row["theorem1_holds"] and "(38)" in row["theorem1_verdict"]
    else:
        assert row["saturated_fraction_remote"] > max(summary["saturated_fraction"]["remote"])
