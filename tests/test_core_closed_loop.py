"""The offline planar closed loop on the compiled core (``bilateral._core.ClosedLoop``,
classical RK4) against the numba kernel it replaces (:func:`bilateral.sim.kernel.advance`): the
same algorithm on the same grid, so every recorded row and the final state agree to 1e-12 over
every shipped planar scenario, every controller kind and every delay kind (a differential test,
as MJX is held against MuJoCo). The core's layouts are checked against the Python tables."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bilateral import _core
from bilateral.compare import controller_variant
from bilateral.scenario import load_scenario
from bilateral.sim import kernel as K
from bilateral.sim.core_structures import closed_loop
from bilateral.sim.layout import AUX, HISTORY, ROW, STATE, kernel_index
from bilateral.sim.plan import StepWarning, compile_plan, fastest_modes
from bilateral.sim.trajectory import trajectory_columns

TOLERANCE = 1e-12  # m, rad, J: the same arithmetic in the same order


def _buffers(plan):
    N = plan.t_grid.shape[0] - 1
    columns = HISTORY.size(plan.n, plan.m, 2)
    out = np.full((plan.record_index.shape[0], len(trajectory_columns(plan.n, plan.m))), np.nan)
    return N, np.zeros((N + 1, columns)), np.zeros((N + 1, columns)), out, plan.y0.copy()


def _numba(plan, pauses=1):
    N, hv, hd, out, y = _buffers(plan)
    consts = (plan.lgeom, plan.lgrav, plan.lB, plan.lsigma, plan.rgeom, plan.rgrav, plan.rB, plan.rsigma,
              plan.phi, plan.shaping_code, plan.b, plan.ctrl, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain,
              plan.fwd_code, plan.fwd_params, plan.bwd_code, plan.bwd_params, plan.op_x, plan.op_y, plan.env_code,
              plan.env_params, plan.dmax_fwd, plan.dmax_bwd, plan.rate_limit, kernel_index(plan.n, plan.m, 2))
    status, step, rec, events = K.advance(0, N, True, y, plan.t_grid, hv, hd, plan.record_index, 0, out, *consts)
    return (status, step, rec, events), out[:rec], y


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


def _assert_same(plan, min_rows=10):
    core_outcome, core_rows, core_y = _core_run(plan)
    numba_outcome, numba_rows, numba_y = _numba(plan)
    assert core_outcome == numba_outcome
    assert core_rows.shape == numba_rows.shape and core_rows.shape[0] >= min_rows
    np.testing.assert_allclose(core_rows, numba_rows, rtol=0.0, atol=TOLERANCE)
    np.testing.assert_allclose(core_y, numba_y, rtol=0.0, atol=TOLERANCE)
    return core_outcome, core_rows


def test_the_core_uses_the_python_tables_slot_for_slot():
    assert tuple(_core.state_slot_names()) == STATE.names
    assert tuple(_core.history_slot_names()) == HISTORY.names
    assert tuple(_core.aux_slot_names()) == AUX.names
    assert tuple(_core.row_slot_names()) == ROW.names


@pytest.mark.parametrize("name", ["paper-s1", "paper-s2", "paper-s3"])
@pytest.mark.parametrize("kind", ["npd", "pd", "wave", "tdpa", "pd-joint"])
def test_core_rk4_matches_the_numba_kernel_for_every_scenario_and_controller(name, kind):
    sc = _rk4(load_scenario(name), 12.0 if name == "paper-s3" else 3.0)  # paper-s3 reaches the wall
    sc = _variant(sc, kind)
    outcome, _ = _assert_same(_plan(sc))
    assert outcome[0] == K.STATUS_FINISHED
    if name == "paper-s3" and kind in ("npd", "pd", "tdpa"):
        assert outcome[3] > 0  # the wall was reached: contact events located, identically


def test_core_rk4_matches_with_the_wave_scalings_and_the_drift_correction():
    sc = _rk4(load_scenario("paper-s1"))
    sc = sc.with_changes({"controller": {"kind": "wave", "impedance": 2.0, "scaling": "time-varying",
                                         "drift_gain": 1.5, "remote_kp": 20.0, "remote_kd": 2.0,
                                         "sigma_local": 1.86, "sigma_remote": 6.24}})
    _assert_same(_plan(sc))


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


@pytest.mark.parametrize("delay", sorted(DELAYS))
@pytest.mark.parametrize("kind", ["npd", "wave", "tdpa", "pd-joint"])
def test_core_rk4_matches_the_numba_kernel_for_every_delay_kind(delay, kind):
    changes = {"channel": {"forward": DELAYS[delay], "backward": DELAYS["sinusoid"]}}
    if delay == "network":
        changes["network"] = {"loss": {"kind": "bernoulli", "p": 0.05}}
    sc = _rk4(load_scenario("paper-s1")).with_changes(changes)
    sc = _variant(sc, kind)
    _assert_same(_plan(sc))


def test_core_rk4_stops_at_the_same_step_with_the_same_status_when_the_run_diverges():
    # ten times the remote damping and no torque limit: a joint-damping mode of ~1.4e4 1/s that
    # RK4 at 10 ms cannot follow (with saturated actuators the loop would only chatter)
    sc = _rk4(load_scenario("paper-s1")).with_changes({"controller.sigma_remote": 62.4, "remote.torque_limit": 1e6,
                                                      "solver.step": 0.01})
    with pytest.warns(StepWarning):
        plan = _plan(sc)
    outcome, _ = _assert_same(plan, min_rows=1)
    assert outcome[0] in (K.STATUS_NONFINITE, K.STATUS_EXPLODED)
    assert 0 < outcome[1] < 500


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
def _adaptive(plan, core: bool, capacity=None, pauses=1):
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
    consts = (plan.lgeom, plan.lgrav, plan.lB, plan.lsigma, plan.rgeom, plan.rgrav, plan.rB, plan.rsigma,
              plan.phi, plan.shaping_code, plan.b, plan.ctrl, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain,
              plan.fwd_code, plan.fwd_params, plan.bwd_code, plan.bwd_params, plan.op_x, plan.op_y, plan.env_code,
              plan.env_params, plan.dmax_fwd, plan.dmax_bwd, plan.rate_limit, plan.rtol, plan.atol, plan.max_step,
              kernel_index(plan.n, plan.m, 2))

    def advance(t_grid, hist_val, hist_der, pause):
        if core:
            return loop.advance_adaptive(y, fctl, ictl, t_grid, hist_val, hist_der, plan.record_times, out,
                                         plan.knots, pause, plan.rtol, plan.atol, plan.max_step)
        return R.advance_adaptive(y, fctl, ictl, t_grid, hist_val, hist_der, plan.record_times, out, plan.knots,
                                  pause, *consts)

    status, _ = R.run_in_pauses(advance, fctl, T, pauses, history, 1 << 33)
    return status, ictl.copy(), out[:ictl[1]], y


ADAPTIVE_TOLERANCE = 1e-9  # m, rad: the same algorithm at the same tolerances


def _assert_same_adaptive(sc, **kwargs):
    plan = compile_plan(sc)
    core = _adaptive(plan, True, **kwargs)
    reference = _adaptive(plan, False, **kwargs)
    assert core[0] == reference[0]
    np.testing.assert_array_equal(core[1], reference[1])  # steps, rows, events, nfev, rejections
    assert core[2].shape[0] > 10
    np.testing.assert_allclose(core[2], reference[2], rtol=0.0, atol=ADAPTIVE_TOLERANCE)
    np.testing.assert_allclose(core[3], reference[3], rtol=0.0, atol=ADAPTIVE_TOLERANCE)
    return core


def test_the_core_uses_the_python_ros34pw2_coefficients_to_the_last_bit():
    from bilateral.sim.rosenbrock import CC, EW, GAMMA, MW, A, C

    a, cc, c, m, e, gamma = _core.ClosedLoop.ros34pw2_tableau
    assert gamma == GAMMA
    for core, python in ((a, A), (cc, CC), (c, C), (m, MW), (e, EW)):
        np.testing.assert_array_equal(np.array(core), python)


@pytest.mark.parametrize("name", ["paper-s1", "paper-s2", "paper-s3"])
@pytest.mark.parametrize("kind", ["npd", "pd", "wave", "pd-joint"])
def test_core_adaptive_matches_the_numba_kernel_for_every_scenario_and_controller(name, kind):
    sc = _variant(load_scenario(name).with_duration(12.0 if name == "paper-s3" else 4.0), kind)
    status, counters, _, _ = _assert_same_adaptive(sc)
    assert status == K.STATUS_FINISHED
    if name == "paper-s3" and kind in ("npd", "pd"):
        assert counters[3] > 0  # contact events located, identically


@pytest.mark.parametrize("delay", sorted(DELAYS))
def test_core_adaptive_matches_the_numba_kernel_for_every_delay_kind(delay):
    changes = {"channel": {"forward": DELAYS[delay], "backward": DELAYS["random"]}}
    if delay == "network":
        changes["network"] = {"loss": {"kind": "bernoulli", "p": 0.05}}
    _assert_same_adaptive(load_scenario("paper-s1").with_duration(4.0).with_changes(changes))


def test_core_adaptive_continues_bit_for_bit_over_pauses_and_a_growing_history():
    sc = load_scenario("paper-s3").with_duration(10.0)
    plan = compile_plan(sc)
    whole = _adaptive(plan, True)
    paused = _adaptive(plan, True, capacity=64, pauses=9)  # the history doubles several times
    assert whole[0] == paused[0] == K.STATUS_FINISHED
    np.testing.assert_array_equal(whole[2], paused[2])


# ----------------------------------------------------------------------------- URDF robots
DATA = __import__("pathlib").Path(__file__).parent / "data"


def _urdf_numba(sc, plan):
    from bilateral.sim import spatial

    cols = trajectory_columns(plan.n, plan.m, sc.task_axes)
    if plan.method == "rk4":
        out = np.full((plan.record_index.shape[0], len(cols)), np.nan)
        status, _, rec, events, *_ = spatial.run_spatial_plan(plan, sc.local.chain(), sc.remote.chain(), out)
    else:
        out = np.full((plan.record_times.shape[0], len(cols)), np.nan)
        status, _, rec, events, *_ = spatial.run_spatial_adaptive_plan(plan, sc.local.chain(), sc.remote.chain(), out)
    return status, events, out[:rec]


def _urdf_core(sc, plan):
    from bilateral.sim.run import run_urdf_adaptive_plan, run_urdf_plan

    if plan.method == "rk4":
        status, _, rows, _, _, events, _, _ = run_urdf_plan(sc, plan)
    else:
        outcome = run_urdf_adaptive_plan(sc, plan)
        status, rows, events = outcome.status, outcome.rows, outcome.events
    return {"finished": K.STATUS_FINISHED}.get(status, status), events, rows


URDF_CASES = {
    "panda-wall": (lambda: load_scenario("panda-wall").with_duration(24.0), True),  # onto the table at ~21 s
    "paper-s1-urdf": (lambda: load_scenario(DATA / "paper-s1-urdf.toml").with_duration(4.0), False),
    "haptic-haptic": (lambda: load_scenario(DATA / "haptic-haptic.toml").with_duration(3.0), False),
    "panda-panda": (lambda: load_scenario(DATA / "panda-panda.toml").with_duration(3.0), False),
}


@pytest.mark.parametrize("method", ["rk4", "auto"])
@pytest.mark.parametrize("case", sorted(URDF_CASES))
def test_core_matches_the_numba_urdf_loops(case, method):
    make, contact = URDF_CASES[case]
    sc = make().with_changes({"solver.method": method})
    plan = compile_plan(sc)
    core = _urdf_core(sc, plan)
    reference = _urdf_numba(sc, plan)
    assert core[0] == reference[0] == K.STATUS_FINISHED
    assert core[1] == reference[1]
    if contact:
        assert core[1] > 0  # the table was reached: contact events located, identically
    assert core[2].shape == reference[2].shape and core[2].shape[0] > 10
    tol = TOLERANCE if method == "rk4" else ADAPTIVE_TOLERANCE
    np.testing.assert_allclose(core[2], reference[2], rtol=0.0, atol=tol)


@pytest.mark.parametrize("kind", ["wave", "tdpa"])
def test_core_matches_the_numba_urdf_loops_for_the_baselines(kind):
    sc = controller_variant(load_scenario("panda-wall").with_duration(3.0), kind)
    plan = compile_plan(sc)
    core = _urdf_core(sc, plan)
    reference = _urdf_numba(sc, plan)
    assert core[0] == reference[0] == K.STATUS_FINISHED
    np.testing.assert_allclose(core[2], reference[2], rtol=0.0,
                               atol=TOLERANCE if plan.method == "rk4" else ADAPTIVE_TOLERANCE)
