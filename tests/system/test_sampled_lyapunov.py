"""The Lyapunov-Krasovskii functional V (eqs. 15-18) along the sampled loop (docs/sampled-loop.md,
"Validation: V along the sampled loop"): the live pair's joint record, V4's quadrature, V against
the offline kernel's, V never rising where ``certify(sc, rate=...)`` holds and rising in the
control groups that it does not certify (h lambda > 1, a round trip too long for (31))."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bilateral.analysis.lyapunov import delay_term, sampled_functional
from bilateral.analysis.stability import certify, tune
from bilateral.live.pair import simulate_pair

ROOT = Path(__file__).resolve().parents[2]


def _study():
    spec = importlib.util.spec_from_file_location("sampled_loop_validation",
                                                  ROOT / "studies" / "sampled_loop_validation.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def study():
    return _study()


@pytest.mark.parametrize("d_max", [0.05, 0.37, 1.0])
def test_delay_term_of_a_constant_integrand_is_the_closed_form(d_max):
    """w = c: 2 int_{t-d}^t (eta - t + d) c d eta = c d^2 once t >= d; before, with w = 0 for
    eta < 0, 2 c int_0^t (eta - t + d) d eta = c (2 d t - t^2)."""
    t = np.linspace(0.0, 2.0, 401)
    c = 1.7
    expected = c * np.where(t >= d_max, d_max ** 2, 2 * d_max * t - t ** 2)
    assert np.allclose(delay_term(t, np.full_like(t, c), d_max), expected, rtol=0, atol=1e-13)


def test_delay_term_integrates_the_piecewise_linear_integrand_exactly():
    """Against Simpson's rule on each piece of the window (exact here: on a piece the weight
    ``eta - t + d`` times the linear interpolant is a quadratic), on an uneven grid, with windows
    that start before t = 0 and inside an interval."""
    rng = np.random.default_rng(4)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.005, 0.02, 150))])
    w = np.abs(np.sin(3 * t)) + rng.uniform(0, 0.1, t.size)
    d = 0.2345
    for k in (3, 40, t.size - 1):
        lo = max(t[k] - d, 0.0)
        knots = np.unique(np.concatenate([[lo], t[(t > lo) & (t <= t[k])]]))
        a, b = knots[:-1], knots[1:]
        f = lambda x, tk=t[k]: (x - tk + d) * np.interp(x, t, w)
        simpson = 2 * np.sum((b - a) / 6 * (f(a) + 4 * f(0.5 * (a + b)) + f(b)))
        assert delay_term(t, w, d)[k] == pytest.approx(simpson, rel=1e-12, abs=1e-15), k


def test_the_pair_records_the_joint_states_behind_its_positions(study):
    """q at t = 0 is the scenario's start; the recorded end-effector positions are the forward
    kinematics of the recorded q; qd is q's rate: over a tick (smooth motion, the torque held)
    q(t + h) - q(t) = h (qd(t) + qd(t + h)) / 2 to the trapezoid's O(h^3) (measured 1.3e-9 rad)."""
    sc = study.free_motion_base(0.5)
    rate = 1000.0
    run = simulate_pair(sc, rate)
    assert np.array_equal(run.q_local[0], sc.local.q0) and np.array_equal(run.q_remote[0], sc.remote.q0)
    assert run.q_local.shape == (run.t.size, 2) and run.qd_remote.shape == (run.t.size, 3)
    for spec, q, qd, X in ((sc.local, run.q_local, run.qd_local, run.X_local),
                           (sc.remote, run.q_remote, run.qd_remote, run.X_remote)):
        chain = spec.chain()
        fk = np.array([chain.terms(qi, np.zeros(spec.dof))[3] for qi in q])
        assert np.allclose(fk, X, rtol=0, atol=1e-12)
        assert np.abs(qd).max() > 0.05
        assert np.allclose(np.diff(q, axis=0), (qd[1:] + qd[:-1]) / (2 * rate), rtol=0, atol=1e-8)


def test_sampled_v_matches_the_offline_kernels_v(study):
    """The offline closed loop (continuous time, adaptive steps at rtol 1e-6) records V from its
    own quadratures; sampled_functional on its recorded states (every 2 ms) with the continuous
    delay bounds gives V1, V3 to round-off and V4 to the two quadratures' errors (measured
    3.5e-7 J of a V4 that peaks at 0.016 J, the same at 1 ms: the kernel's part)."""
    from bilateral.sim.run import simulate

    sc = study.free_motion_base(6.0)
    sc = replace(sc, solver=replace(sc.solver, record_every=0.002))
    tr = simulate(sc, progress=False).trajectory
    cert = certify(sc)
    terms = sampled_functional(sc, tr.t, tr.block("local_q", 2), tr.block("local_qd", 2), tr.block("remote_q", 3),
                               tr.block("remote_qd", 3), (cert.delay_forward_max, cert.delay_backward_max))
    assert np.allclose(terms.v1, tr["lyapunov_v1"], rtol=0, atol=1e-12)
    assert np.allclose(terms.v3, tr["lyapunov_v3"], rtol=0, atol=1e-12)
    assert np.all(np.asarray(tr["lyapunov_v2"]) == 0.0) and np.all(terms.v2 == 0.0)
    assert np.max(tr["lyapunov_v4"]) > 0.01
    assert np.allclose(terms.v4, tr["lyapunov_v4"], rtol=0, atol=1e-6)
    assert np.allclose(terms.V, tr["lyapunov"], rtol=0, atol=1e-6)


def test_sampled_functional_refuses_an_operator_force():
    from bilateral.config.scenario import load_scenario

    sc = replace(load_scenario("paper-s1"), duration=0.1)  # the operator's push
    run = simulate_pair(sc, 1000.0)
    with pytest.raises(ValueError, match="free motion"):
        sampled_functional(sc, run.t, run.q_local, run.qd_local, run.q_remote, run.qd_remote, (0.2, 0.2))


@pytest.mark.slow
@pytest.mark.parametrize("rate", [200.0, 1000.0])
def test_v_never_rises_after_the_first_tick_where_the_sampled_certificate_holds(study, rate):
    """Two seeded free-motion variations, tuned for the rate (the sampled certificate holds):
    from the first tick on, V's largest rise over 10 s of ticks is within the study's tolerance
    (1e-8 V(0), above the quadrature noise the check also measures), while V falls by a good part
    of V(0). (The first tick itself is the start-up exception of the next test.)"""
    base = study.free_motion_base(10.0)
    rng = np.random.default_rng([7, int(rate)])
    checked = 0
    while checked < 2:
        sc, _ = study.free_motion(base, rng)
        try:
            tuned, _ = tune(sc, rate=rate)
        except ValueError:  # a torque limit below the gravity load: no gains
            continue
        r = study.v_check(tuned, rate)
        assert r["holds"], r["fails"]
        assert r["noise"] < study.V_TOL_REL
        assert r["after"] <= study.V_TOL_REL * r["V0"], r
        assert r["V_end"] < 0.5 * r["V0"]
        checked += 1


@pytest.mark.slow
def test_from_rest_without_a_subtask_v_rises_over_the_first_tick_only(study):
    """The start-up exception (docs/sampled-loop.md): from rest with no sub-task, phi_k(0) = 0,
    so the damping torque held over the first tick, -Sigma_k phi_k(0), is zero and nothing pays
    for V4's growth over it (2 d_max int_0^h w, with w ~ t^2: O(h^3)). Certified gains (tuned
    at 1000 Hz, certified at 2000 Hz too): V rises over the first tick, the rise and its V4 part
    shrink as h^3 (x 1/8 from 1000 to 2000 Hz), and from the second tick on V never rises."""
    base = study.free_motion_base(3.0)
    sc, _ = study.free_motion(replace(base, subtask=replace(base.subtask, kind="none")), np.random.default_rng(99))
    tuned, _ = tune(sc, rate=1000.0)
    runs = {rate: study.v_check(tuned, rate) for rate in (1000.0, 2000.0)}
    for r in runs.values():
        assert r["holds"], r["fails"]
        assert r["first"] > 0 and r["first_v4"] > 0
        assert r["after"] <= study.V_TOL_REL * r["V0"], r
        assert r["rise"] == pytest.approx(r["first"], rel=1e-6)
    assert 6.0 < runs[1000.0]["first_v4"] / runs[2000.0]["first_v4"] < 10.0
    assert 6.0 < runs[1000.0]["first"] / runs[2000.0]["first"] < 10.0


@pytest.mark.slow
def test_v_never_rises_at_2000_hz_on_drawn_gains_that_the_certificate_holds(study):
    """A drawn variation (no tuning) that certify(rate=2000) certifies: V non-increasing from the
    first tick on; the same robots at 200 Hz (h lambda > 4: the held damping rings) see V rise by
    a clear part of V(0)."""
    base = study.free_motion_base(8.0)
    rng = np.random.default_rng(12)
    while True:
        sc, _ = study.free_motion(base, rng)
        if certify(sc, rate=2000.0).holds:
            break
    r = study.v_check(sc, 2000.0)
    assert r["holds"] and r["after"] <= study.V_TOL_REL * r["V0"], r
    slow = study.v_check(sc, 200.0)
    assert not slow["holds"] and "(ZOH) remote" in slow["fails"] and slow["h_lambda"] > 4
    assert slow["rise_rel"] > study.CLEAR_RISE_REL


@pytest.mark.slow
def test_v_rises_in_the_control_groups(study):
    """The study's control groups, seeded: the check sees V rise by more than 1e-3 V(0) where the
    certificate fails on purpose, both for h lambda > 1 and for a round trip too long for (31)."""
    base = study.free_motion_base(12.0)
    rng = np.random.default_rng(3)
    sc, _ = study.free_motion(base, rng)
    fast, rate = study.zoh_control(sc, rng)
    zoh = study.v_check(fast, rate)
    assert not zoh["holds"] and zoh["h_lambda"] > 2 and any(f.startswith("(ZOH)") for f in zoh["fails"])
    long_sc, long_rate = study.delay_control(sc, rng)
    long = study.v_check(long_sc, long_rate)
    assert not long["holds"] and "(31) remote" in long["fails"]
    assert not any(f.startswith("(ZOH)") for f in long["fails"])
    assert zoh["after_rel"] > study.CLEAR_RISE_REL and long["after_rel"] > study.CLEAR_RISE_REL
    assert math.isfinite(zoh["rise"]) and math.isfinite(long["rise"])
