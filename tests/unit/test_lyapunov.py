"""The core's Lyapunov-Krasovskii functional against an independent evaluation."""

from __future__ import annotations

import numpy as np

from bilateral.analysis.lyapunov import largest_increase, reference_v1_v3
from bilateral.sim.run import simulate
from conftest import shortened


def test_kernel_v1_v3_match_numpy_evaluation():
    sc = shortened("paper-s3", 8.0, record_every=0.05)
    tr = simulate(sc, progress=False).trajectory
    v1, v3 = reference_v1_v3(sc, tr)
    assert np.allclose(tr["lyapunov_v1"], v1, rtol=1e-9, atol=1e-13)
    assert np.allclose(tr["lyapunov_v3"], v3, rtol=1e-9, atol=1e-13)
    assert np.all(tr["lyapunov_v3"] >= 0) and np.all(tr["lyapunov_v4"] >= -1e-15)
    # V4 and the total V against independent quadratures of the recorded states:
    # tests/system/test_sampled_lyapunov.py::test_sampled_v_matches_the_offline_kernels_v


def test_v2_accumulates_operator_power():
    # V2 = -int Xdot_l . F_op dt (no wall contact before ~4 s)
    sc = shortened("paper-s1", 3.0, record_every=0.001)
    tr = simulate(sc, progress=False).trajectory
    dx = np.gradient(tr["local_x"], tr.t)
    dy = np.gradient(tr["local_y"], tr.t)
    power = dx * tr["operator_fx"] + dy * tr["operator_fy"]
    v2 = -np.concatenate([[0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(tr.t))])
    # trapezoid on 1 ms samples with finite-difference velocities: ~1e-6 J
    assert np.max(np.abs(v2 - tr["lyapunov_v2"])) < 1e-5


def test_largest_increase_measures_rises_only():
    assert largest_increase(np.array([3.0, 2.0, 2.0, 1.0])) == 0.0
    assert largest_increase(np.array([3.0, 1.0, 1.5, 0.5, 2.5])) == 2.0


def test_v_rises_when_theorem_1_is_violated():
    # the monotonicity check can fail: low damping, high gain and long delays break (31), (38)
    from dataclasses import replace

    from bilateral.analysis.stability import certify
    from bilateral.model import channel as ch

    sc = shortened("paper-s1", 20.0)
    bad = replace(sc, controller=replace(sc.controller, sigma_local=(0.3,) * 2, sigma_remote=(0.3,) * 3,
                                         phi=(6.0, 6.0)),
                  forward=ch.SinusoidDelay(0.5, 0.5, 1.0), backward=ch.SinusoidDelay(0.5, 0.5, 1.0))
    assert not certify(bad).holds
    assert largest_increase(simulate(bad, progress=False).trajectory["lyapunov"]) > 1.0
