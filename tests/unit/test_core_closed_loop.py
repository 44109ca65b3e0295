"""The offline closed loop on the compiled core (``bilateral._core.ClosedLoop``, RK4 and
ROS34PW2) as a component: its layouts are the Python tables slot for slot, its tableau the
Python one to the last bit, a run in pauses (and with a growing step history) continues bit for
bit, a diverging run stops with a status, and malformed input is refused by name.

Before numba left, this file held the differential test of the core against the numba kernels
it replaced (every shipped scenario, every controller kind, every delay kind, both methods,
planar and URDF robots: 79 cases, all equal to 1e-12 for RK4 and 1e-9 for the adaptive method,
bit-identical on this machine). The oracles now are the NumPy reference loop
(``bilateral.sim.reference``, ``tests/unit/test_kernel.py``, ``tests/unit/test_spatial.py``) and the
independent derivations of ``tests/unit/test_core_side.py``."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bilateral import _core
from bilateral.batch.compare import controller_variant
from bilateral.config.scenario import load_scenario
from bilateral.sim import status as K
from bilateral.sim.core_structures import closed_loop
from bilateral.sim.layout import AUX, HISTORY, ROW, STATE
from bilateral.sim.plan import StepWarning, compile_plan, fastest_modes
from bilateral.sim.trajectory import trajectory_columns


def _buffers(plan):
    N = plan.t_grid.shape[0] - 1
    columns = HISTORY.size(plan.n, plan.m, 2)
    out = np.full((plan.record_index.shape[0], len(trajectory_columns(plan.n, plan.m))), np.nan)
    return N, np.zeros((N + 1, columns)), np.zeros((N + 1, columns)), out, plan.y0.copy()


def _core_run(plan, pauses=1):
    N, hv, hd, out, y = _buffers(plan)
    loop = closed_loop(plan)
    index = plan.record_index.astype(np.int64)
    rec = 0
    events = 0
    bounds = np.linspace(0, N, pauses + 1).astype(int)
    for start, stop in itertools.pairwise(bounds):
        status, step, rec, ev = loop.advance_rk4(int(start), int(stop), bool(stop == N), y, plan.t_grid, hv, hd,
                                                 index, rec, out)
        events += ev
        if status != 0:
            break
    return (status, step, rec, events), out[:rec], y


TWO_LINK_REMOTE = {"model": "planar", "link_lengths": [0.38, 0.38], "link_masses": [0.3, 0.3], "gravity": 9.81,
                   "torque_limit": 20.0, "q0": [0.5235987755982988, 1.0471975511965976], "qd0": [0.0, 0.0]}


def _variant(sc, kind):
    """``sc`` under controller ``kind``; joint-space P+d on a pair of equal arms (its condition)."""
    if kind == "npd":
        return sc
    if kind == "pd-joint":
        return sc.with_changes({"controller": {"kind": "pd-joint", "kp": 12.0, "sigma_local": 1.86,
                                               "sigma_remote": 6.24},
                                "subtask": {"kind": "none"}, "remote": TWO_LINK_REMOTE})
    return controller_variant(sc, kind)


def _rk4(sc, duration=3.0):
    return sc.with_duration(duration).with_changes({"solver.method": "rk4"})


def _plan(sc):
    return compile_plan(sc, fastest_modes(sc))


def test_the_core_uses_the_python_tables_slot_for_slot():
    assert tuple(_core.state_slot_names()) == STATE.names
    assert tuple(_core.history_slot_names()) == HISTORY.names
    assert tuple(_core.aux_slot_names()) == AUX.names
    assert tuple(_core.row_slot_names()) == ROW.names


DELAYS = {
    "constant": {"kind": "constant", "value": 0.05},
    "constant-zero": {"kind": "constant", "value": 0.0},
    "sinusoid": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0},
    "piecewise-linear": {"kind": "piecewise-linear", "points": [[0.0, 0.0], [1.0, 0.2], [2.0, 0.05]]},
    "random": {"kind": "random", "offset": 0.1, "amplitude": 0.08, "bandwidth": 3.0, "seed": 7},
    "expression": {"kind": "expression", "expr": "0.1 + 0.05*sin(3*t) + 0.02*max(cos(t), 0)"},
    "network": {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1,
                                             "frequency": 1.0}},
}


@pytest.mark.slow
@pytest.mark.parametrize("delay", sorted(DELAYS))
@pytest.mark.parametrize("kind", ["npd", "wave", "tdpa", "pd-joint"])
def test_every_controller_over_every_delay_kind_runs_to_the_end_with_the_energies_recorded(delay, kind):
    changes = {"channel": {"forward": DELAYS[delay], "backward": DELAYS["sinusoid"]}}
    if delay == "network":
        changes["network"] = {"loss": {"kind": "bernoulli", "p": 0.05}}
    sc = _variant(_rk4(load_scenario("paper-s1")).with_changes(changes), kind)
    plan = _plan(sc)
    outcome, rows, y = _core_run(plan)
    assert outcome[0] == K.STATUS_FINISHED and rows.shape[0] == plan.record_index.shape[0]
    assert np.all(np.isfinite(rows)) and np.all(np.isfinite(y))
    cols = trajectory_columns(plan.n, plan.m)
    d_f = rows[:, cols.index("d_forward")]
    if delay == "constant-zero":
        assert np.all(d_f == 0.0)
    else:
        assert d_f.max() > 0.0  # the profile the plan encodes is the one the core evaluates


def test_core_rk4_stops_with_a_status_when_the_run_diverges():
    # ten times the remote damping and no torque limit: a joint-damping mode of ~1.4e4 1/s that
    # RK4 at 10 ms cannot follow (with saturated actuators the loop would only chatter)
    sc = _rk4(load_scenario("paper-s1")).with_changes({"controller.sigma_remote": 62.4, "remote.torque_limit": 1e6,
                                                      "solver.step": 0.01})
    with pytest.warns(StepWarning):
        plan = _plan(sc)
    outcome, rows, _ = _core_run(plan)
    assert outcome[0] in (K.STATUS_NONFINITE, K.STATUS_EXPLODED)
    assert 0 < outcome[1] < 500
    assert rows.shape[0] >= 1 and np.all(np.isfinite(rows))


def test_core_rk4_in_pauses_equals_one_call():
    plan = _plan(_rk4(load_scenario("paper-s3")))
    whole = _core_run(plan)
    paused = _core_run(plan, pauses=7)
    assert whole[0] == paused[0]
    np.testing.assert_array_equal(whole[1], paused[1])


def test_the_core_refuses_what_it_cannot_run_by_name():
    plan = _plan(_rk4(load_scenario("paper-s1")))
    bad = plan.ctrl.copy()
    bad[0] = 9
    with pytest.raises(ValueError, match="controller code 9"):
        closed_loop(type(plan)(**{**plan.__dict__, "ctrl": bad}))
    with pytest.raises(ValueError, match="delay code 5"):
        closed_loop(type(plan)(**{**plan.__dict__, "fwd_code": 5}))
    with pytest.raises(ValueError, match="expression program"):
        closed_loop(type(plan)(**{**plan.__dict__, "fwd_code": 2, "fwd_params": np.array([2.0, 0.0])}))
    loop = closed_loop(plan)
    N, hv, hd, out, y = _buffers(plan)
    with pytest.raises(ValueError, match="hist_val columns"):
        loop.advance_rk4(0, N, True, y, plan.t_grid, hv[:, :3].copy(), hd[:, :3].copy(),
                         plan.record_index.astype(np.int64), 0, out)
    with pytest.raises(ValueError, match="y: expected"):
        loop.advance_rk4(0, N, True, y[:3].copy(), plan.t_grid, hv, hd, plan.record_index.astype(np.int64), 0, out)
    with pytest.raises(ValueError, match="rows up to index"):
        loop.advance_rk4(0, N + 5, True, y, plan.t_grid, hv, hd, plan.record_index.astype(np.int64), 0, out)


# ----------------------------------------------------------------------------- the adaptive method
def _adaptive(plan, capacity=None, pauses=1):
    from bilateral.sim import rosenbrock as R

    T = float(plan.knots[-1])
    columns = HISTORY.size(plan.n, plan.m, 2)
    cap = capacity or max(1024, plan.record_times.shape[0] + 16)
    history = (np.zeros(cap), np.zeros((cap, columns)), np.zeros((cap, columns)))
    out = np.full((plan.record_times.shape[0], len(trajectory_columns(plan.n, plan.m))), np.nan)
    y = plan.y0.copy()
    fctl = np.array([0.0, min(1e-3, plan.max_step, T)])
    ictl = np.zeros(8, dtype=np.int64)
    ictl[7] = -1
    loop = closed_loop(plan)


    def advance(t_grid, hist_val, hist_der, pause):
        return loop.advance_adaptive(y, fctl, ictl, t_grid, hist_val, hist_der, plan.record_times, out,
                                     plan.knots, pause, plan.rtol, plan.atol, plan.max_step)

    status, _ = R.run_in_pauses(advance, fctl, T, pauses, history, 1 << 33)
    return status, ictl.copy(), out[:ictl[1]], y


def test_the_core_uses_the_python_ros34pw2_coefficients_to_the_last_bit():
    from bilateral.sim.rosenbrock import CC, EW, GAMMA, MW, A, C

    a, cc, c, m, e, gamma = _core.ClosedLoop.ros34pw2_tableau
    assert gamma == GAMMA
    for core, python in ((a, A), (cc, CC), (c, C), (m, MW), (e, EW)):
        np.testing.assert_array_equal(np.array(core), python)


def test_core_adaptive_continues_bit_for_bit_over_pauses_and_a_growing_history():
    sc = load_scenario("paper-s3").with_duration(10.0)
    plan = compile_plan(sc)
    whole = _adaptive(plan)
    paused = _adaptive(plan, capacity=64, pauses=9)  # the history doubles several times
    assert whole[0] == paused[0] == K.STATUS_FINISHED
    np.testing.assert_array_equal(whole[2], paused[2])
