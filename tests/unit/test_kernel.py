"""The compiled closed loop against independent references: a NumPy loop, closed-form
convergence order, an ODE solver for zero delay, and its own status reporting."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bilateral.model import channel as ch
from bilateral.model.controllers.npd import npd_torque_numpy
from bilateral.model.forces import force_value
from bilateral.sim.plan import StepWarning, compile_plan, fastest_modes, time_grid
from bilateral.sim.reference import ReferenceLoop
from bilateral.sim.run import simulate
from conftest import shortened as _shortened


def shortened(name: str, duration: float, **solver):
    """The scenario shortened, run by the fixed-step RK4 kernel this file tests (the adaptive
    default is tested in test_rosenbrock.py)."""
    return _shortened(name, duration, method="rk4", **solver)


def _positions(result) -> np.ndarray:
    tr = result.trajectory
    return np.stack([tr["local_x"], tr["local_y"], tr["remote_x"], tr["remote_y"]], axis=1)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-s1", "paper-s2", "paper-s3", "paper-s1 width 0.02 m"])
def test_kernel_matches_numpy_reference_loop(name):
    # same grid, same delay interpolation, independent code: agreement to round-off
    sc = shortened(name.split()[0], 0.4, record_every=0.001)
    if "width" in name:  # a shaping width other than 1 m: the coupling saturates at 2 cm
        sc = sc.with_changes({"controller.width": 0.02})
    res = simulate(sc, progress=False)
    t, Y = ReferenceLoop(sc, res.plan).run()
    rows = Y[res.plan.record_index]
    q = np.hstack([res.trajectory.block("local_q", 2), res.trajectory.block("local_qd", 2),
                   res.trajectory.block("remote_q", 3), res.trajectory.block("remote_qd", 3)])
    assert np.allclose(res.trajectory.t, t[res.plan.record_index], atol=0, rtol=0)
    assert np.max(np.abs(q - rows)) < 1e-10


@pytest.mark.slow
def test_rk4_converges_at_fourth_order_on_smooth_scenario():
    # S1 is smooth (Hann pulse with breakpoints on the grid, sinusoidal delays)
    base = shortened("paper-s1", 4.0)
    ref = _positions(simulate(base.with_step(1e-3 / 32), progress=False))
    errs = [np.abs(_positions(simulate(base.with_step(h), progress=False)) - ref).max() for h in (1e-3, 5e-4, 2.5e-4)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(o > 3.6 for o in orders), (errs, orders)


def _zero_delay_ode(sc):
    """The closed loop with d = 0 is an ODE: e_l = X_l - X_r, e_r = -e_l."""
    loop = ReferenceLoop(sc)
    p, ctrl = loop.plan, sc.controller
    n, m = loop.n, loop.m

    def f(t, y):
        ql, qdl, qr, qdr = y[:n], y[n:2 * n], y[2 * n:2 * n + m], y[2 * n + m:]
        Ml, Cl, Gl, Xl, Jl, _ = loop.local.terms(ql, qdl)
        Mr, Cr, Gr, Xr, Jr, Jdr = loop.remote.terms(qr, qdr)
        zeta, zetad = loop.zeta_terms(qr, qdr, Jr, Jdr)
        tl = npd_torque_numpy(Ml, Cl, Gl, Jl, 0 * ql, 0 * ql, qdl, Xl - Xr, loop.phi, ctrl.shaping, ctrl.b,
                              np.asarray(ctrl.sigma_local))
        tr = npd_torque_numpy(Mr, Cr, Gr, Jr, zeta, zetad, qdr, Xr - Xl, loop.phi, ctrl.shaping, ctrl.b,
                              np.asarray(ctrl.sigma_remote))
        F = np.array([force_value(p.op_x, t), force_value(p.op_y, t)])
        return np.concatenate([qdl, np.linalg.solve(Ml, np.clip(tl, -p.lB, p.lB) + Jl.T @ F - Cl @ qdl - Gl),
                               qdr, np.linalg.solve(Mr, np.clip(tr, -p.rB, p.rB) - Cr @ qdr - Gr)])
    return f, p.y0[: 2 * n + 2 * m]


@pytest.mark.slow
def test_zero_delay_inside_the_step_gives_the_undelayed_loop():
    # d = 0: every delayed time falls inside the current step (t - d = t)
    sc = shortened("paper-s1", 1.0)
    sc = replace(sc, forward=ch.ConstantDelay(0.0), backward=ch.ConstantDelay(0.0))
    res = simulate(sc, progress=False)
    f, y0 = _zero_delay_ode(sc)
    sol = solve_ivp(f, (0, 1.0), y0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=res.trajectory.t)
    q = np.hstack([res.trajectory.block("local_q", 2), res.trajectory.block("remote_q", 3)])
    ref = np.hstack([sol.y[0:2].T, sol.y[4:7].T])
    # the stages extrapolate the delay line (O(h^4)): ~2e-9 rad at the default 1.25 ms step
    assert np.max(np.abs(q - ref)) < 1e-8
    half = simulate(sc.with_step(res.step / 2), progress=False).trajectory
    q2 = np.hstack([half.block("local_q", 2), half.block("remote_q", 3)])
    assert np.max(np.abs(q2 - ref)) < np.max(np.abs(q - ref)) / 8


@pytest.mark.slow
def test_delay_touching_zero_keeps_fourth_order():
    # the paper's profile 0.1 + 0.1 sin t touches 0 at t = 3 pi / 2; run across it
    base = shortened("paper-s1", 6.0)
    ref = _positions(simulate(base.with_step(2.5e-4 / 8), progress=False))
    e1 = np.abs(_positions(simulate(base.with_step(5e-4), progress=False)) - ref).max()
    e2 = np.abs(_positions(simulate(base.with_step(2.5e-4), progress=False)) - ref).max()
    assert math.log2(e1 / e2) > 3.5


def test_transmitted_signal_holds_initial_value_before_time_zero():
    sc = shortened("paper-s1", 1.0, record_every=0.01)
    sc = replace(sc, forward=ch.ConstantDelay(0.5), backward=ch.ConstantDelay(0.5))
    tr = simulate(sc, progress=False).trajectory
    early = tr.t < 0.5
    x_l0 = tr["local_x"][0]
    # coordination force on the remote side = phi atan(X_r(t) - X_l(t - 0.5)) with X_l(t<0) = X_l(0)
    expected = sc.controller.phi[0] * np.arctan(tr["remote_x"][early] - x_l0)
    assert np.allclose(tr["coordination_fx"][early], expected, rtol=0, atol=1e-12)


def test_step_beyond_stability_limit_warns_and_divergence_is_a_status():
    # ten times the paper's remote damping makes its joint-damping mode ~1.4e4 1/s; with
    # saturated actuators the explicit loop only chatters, so lift the torque limit too
    sc = shortened("paper-s1", 5.0).with_step(1e-2)
    sc = replace(sc, controller=replace(sc.controller, sigma_remote=(62.4,) * 3),
                 remote=replace(sc.remote, torque_limit=(1e6,) * 3))
    with pytest.warns(StepWarning, match="stability limit"):
        res = simulate(sc, progress=False)
    assert res.status == "diverged"
    assert "diverged at t = " in res.message
    assert np.all(np.isfinite(res.trajectory.data))
    assert res.trajectory.t[-1] < 5.0


def test_default_step_from_fastest_modes():
    # issue/paper numbers: damping mode ~1.4e3 1/s on the remote arm, wall ~180 rad/s
    modes = fastest_modes(shortened("paper-s3", 1.0))
    assert 1.3e3 < modes.damping_rate < 1.6e3
    assert 150 < modes.contact_frequency < 220
    plan = compile_plan(shortened("paper-s3", 1.0))
    assert plan.step < plan.step_limit
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        compile_plan(shortened("paper-s3", 1.0))  # the default never warns


def test_breakpoints_and_output_times_fall_on_step_boundaries():
    grid, rec = time_grid(1.0, 3e-3, 0.1, [0.3333, 0.71])
    for b in (0.3333, 0.71):
        assert np.min(np.abs(grid - b)) < 1e-15
    assert np.allclose(grid[rec], np.arange(11) * 0.1, atol=1e-12)
    assert np.max(np.diff(grid)) <= 3e-3 + 1e-15


def test_same_seed_gives_the_same_run_bit_for_bit():
    base = shortened("paper-s1", 1.0)
    sc = replace(base, forward=ch.RandomDelay(0.1, 0.08, seed=7), backward=ch.RandomDelay(0.1, 0.08, seed=8))
    a = simulate(sc, progress=False).trajectory.data
    b = simulate(sc, progress=False).trajectory.data
    assert np.array_equal(a, b)
    other = replace(sc, forward=ch.RandomDelay(0.1, 0.08, seed=9))
    assert not np.array_equal(a, simulate(other, progress=False).trajectory.data)


@pytest.mark.slow
def test_contact_onset_is_located_inside_the_step():
    sc = shortened("paper-s3", 8.0)
    res = simulate(sc, progress=False)
    assert res.contact_events >= 1
    # with event location the default step is accurate to well below 1e-6 m through the impact
    ref = simulate(sc.with_step(res.step / 16), progress=False)
    assert np.abs(_positions(res) - _positions(ref)).max() < 1e-6


@pytest.mark.slow
def test_kernel_matches_numpy_reference_through_wall_impacts():
    # S3 hits the wall at ~4.5 s and bounces; both implementations split the step at each
    # contact onset/release, so they agree to round-off through the impacts
    sc = shortened("paper-s3", 6.0)
    res = simulate(sc, progress=False)
    assert res.contact_events >= 3
    _, Y = ReferenceLoop(sc, res.plan).run()
    q = np.hstack([res.trajectory.block("local_q", 2), res.trajectory.block("local_qd", 2),
                   res.trajectory.block("remote_q", 3), res.trajectory.block("remote_qd", 3)])
    assert np.max(np.abs(q - Y[res.plan.record_index])) < 1e-10


def _general_scenario(subtask):

    sc = shortened("paper-s1", 2.0)
    local = replace(sc.local, model="planar-rods", link_lengths=(0.3, 0.25, 0.2), link_masses=(0.5, 0.4, 0.3),
                    torque_limit=(15.0, 10.0, 5.0), q0=(1.9, 0.9, 0.4), qd0=(0.0, 0.1, -0.1))
    remote = replace(sc.remote, link_lengths=(0.3, 0.3, 0.25, 0.2), link_masses=(0.4, 0.3, 0.3, 0.2),
                     torque_limit=(25.0,) * 4, q0=(0.4, 0.5, -0.3, 0.2), qd0=(0.0,) * 4)
    ctrl = replace(sc.controller, sigma_local=(1.5, 1.2, 1.0), sigma_remote=(6.0, 5.0, 4.0, 3.0), phi=(2.0, 1.5))
    return replace(sc, local=local, remote=remote, controller=ctrl, subtask=subtask,
                   forward=ch.ExpressionDelay("0.05 + 0.05*abs(sin(0.7*t))"),
                   backward=ch.RandomDelay(0.1, 0.05, seed=3))


@pytest.mark.slow
def test_any_number_of_links_and_rods_match_the_reference_loop():
    from bilateral.config.scenario import SubtaskSpec

    Q = tuple(tuple(0.02 if i == j else 0.0 for j in range(4)) for i in range(4))
    sc = _general_scenario(SubtaskSpec("quadratic", Q=Q, c=(0.0, -0.01, 0.0, 0.01)))
    res = simulate(sc, progress=False)
    assert res.status == "finished"
    _, Y = ReferenceLoop(sc, res.plan).run()
    q = np.hstack([res.trajectory.block("local_q", 3), res.trajectory.block("local_qd", 3),
                   res.trajectory.block("remote_q", 4), res.trajectory.block("remote_qd", 4)])
    assert np.max(np.abs(q - Y[res.plan.record_index])) < 1e-10


def test_manipulability_subtask_raises_manipulability_and_its_ste_decays():
    from bilateral.config.scenario import SubtaskSpec

    res = simulate(replace(_general_scenario(SubtaskSpec("manipulability", gain=0.5)), duration=12.0), progress=False)
    none = simulate(replace(_general_scenario(SubtaskSpec("none")), duration=12.0), progress=False)
    assert res.status == "finished" and np.all(np.isfinite(res.trajectory.data))
    ste = np.linalg.norm(res.trajectory.block("ste", 4), axis=1)
    assert ste[-1] < 0.05 * ste[0]
    # the null-space motion climbs det(J_r J_r^T): ~0.125 against ~0.107 without the sub-task
    assert res.trajectory["remote_manip_det"][-1] > 1.1 * none.trajectory["remote_manip_det"][-1]


def test_progress_bar_is_shown_when_asked(capsys):
    simulate(shortened("paper-s1", 0.5), progress=True)
    assert "step" in capsys.readouterr().err


@pytest.mark.slow
def test_pd_controller_matches_the_reference_loop_and_round_trips():
    from bilateral.config.scenario import parse_scenario, scenario_to_dict
    from bilateral.config.specs import PdSpec

    sc = shortened("paper-s3", 6.0)
    sc = replace(sc, controller=PdSpec((2.5, 2.5), "linear", 1.0, (1.86,) * 2, (6.24,) * 3))
    assert parse_scenario(scenario_to_dict(sc)) == sc
    res = simulate(sc, progress=False)
    _, Y = ReferenceLoop(sc, res.plan).run()
    q = np.hstack([res.trajectory.block("local_q", 2), res.trajectory.block("local_qd", 2),
                   res.trajectory.block("remote_q", 3), res.trajectory.block("remote_qd", 3)])
    assert np.max(np.abs(q - Y[res.plan.record_index])) < 1e-10
    # V3 of the P+D law is the spring energy 1/2 sum k_p (X_l - X_r)^2
    tr = res.trajectory
    dx = np.stack([tr["local_x"] - tr["remote_x"], tr["local_y"] - tr["remote_y"]], 1)
    assert np.allclose(tr["lyapunov_v3"], 0.5 * 2.5 * (dx**2).sum(1), rtol=1e-12)
