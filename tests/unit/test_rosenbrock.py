"""The adaptive default integrator (ROS34PW2, :mod:`bilateral.sim.rosenbrock`): the method's
order on problems with known solutions (also with a wrong Jacobian: a W-method), and the
closed loop against fixed-step RK4 at a 16x smaller step."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bilateral.config.scenario import ScenarioError, load_scenario
from bilateral.sim import rosenbrock as R
from bilateral.sim.plan import compile_plan
from bilateral.sim.run import run_adaptive_plan, simulate
from conftest import shortened


def _ros_solve(f, A, y0, t_end, steps):
    """Fixed-step ROS34PW2 in NumPy from the module's own transformed coefficients (an
    independent driver: the stages of Hairer & Wanner IV.7.25). Returns the final state and
    the final embedded error estimate."""
    a, cc, c, mw, ew = R.transformed_coefficients(R.ROS34PW2)
    g = R.ROS34PW2["gamma"]
    h = t_end / steps
    y = np.array(y0, dtype=float)
    t = 0.0
    W = np.eye(len(y)) / (h * g) - A
    est = np.zeros_like(y)
    for _ in range(steps):
        u = []
        for i in range(4):
            ys = y + sum(a[i, j] * u[j] for j in range(i))
            r = f(t + c[i] * h, ys) + sum(cc[i, j] / h * u[j] for j in range(i))
            u.append(np.linalg.solve(W, r))
        est = sum(ew[i] * u[i] for i in range(4))
        y = y + sum(mw[i] * u[i] for i in range(4))
        t += h
    return y, est


def _observed_order(errors):
    return np.log2(np.asarray(errors[:-1]) / np.asarray(errors[1:]))


def test_transformed_tableau_is_the_standard_one():
    # stiffly accurate: the last stage's argument is the solution (alpha_4j = b_j - gamma_4j)
    tab = R.ROS34PW2
    assert np.allclose(tab["alpha"][3, :3] + tab["gammas"][3, :3], tab["b"][:3], atol=1e-15)
    assert tab["b"][3] == tab["gamma"]
    # consistency: sum b = 1, and the order conditions of a W-method up to order 3 that do not
    # involve the Jacobian (sum b_i alpha_i = 1/2, sum b_i alpha_i^2 = 1/3)
    alpha = tab["alpha"].sum(axis=1)
    assert tab["b"].sum() == pytest.approx(1.0, abs=1e-14)
    assert tab["b"] @ alpha == pytest.approx(0.5, abs=1e-14)
    assert tab["b"] @ alpha**2 == pytest.approx(1.0 / 3.0, abs=1e-14)
    assert tab["bhat"].sum() == pytest.approx(1.0, abs=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize("jacobian", ["exact", "zero", "wrong"])
def test_third_order_with_any_jacobian(jacobian):
    # a damped oscillator with time forcing: y = (x, v), x'' = -4 x - 0.5 v + cos(3 t); the
    # W-method keeps order 3 whether A is the exact Jacobian, zero (then it is explicit) or wrong
    Aex = np.array([[0.0, 1.0], [-4.0, -0.5]])
    A = {"exact": Aex, "zero": np.zeros((2, 2)), "wrong": np.array([[0.0, 1.0], [-1.0, -3.0]])}[jacobian]

    def f(t, y):
        return Aex @ y + np.array([0.0, np.cos(3 * t)])

    ref, _ = _ros_solve(f, Aex, [1.0, 0.0], 2.0, 4096)
    errors = [np.abs(_ros_solve(f, A, [1.0, 0.0], 2.0, s)[0] - ref).max() for s in (32, 64, 128, 256)]
    order = _observed_order(errors)
    assert np.all(order > 2.8), (errors, order)


def test_embedded_estimate_is_second_order_locally():
    # one step: the estimate (difference of the order-3 and order-2 solutions) shrinks as h^3
    Aex = np.array([[-2.0, 1.0], [0.0, -1.0]])

    def f(t, y):
        return Aex @ y + np.array([np.sin(t), 0.0])

    ests = [np.abs(_ros_solve(f, Aex, [1.0, 1.0], h, 1)[1]).max() for h in (0.08, 0.04, 0.02, 0.01)]
    assert np.all(np.abs(_observed_order(ests) - 3.0) < 0.3), ests


def test_l_stable_on_a_very_stiff_mode():
    # y' = -1e6 (y - cos t): one step of h = 0.1 lands on the slow manifold (no oscillation)
    lam = -1e6

    def f(t, y):
        return lam * (y - np.cos(t))

    y, _ = _ros_solve(f, np.array([[lam]]), [2.0], 0.1, 1)
    assert abs(y[0] - np.cos(0.1)) < 1e-4


def _positions(tr):
    return np.stack([tr["local_x"], tr["local_y"], tr["remote_x"], tr["remote_y"]], axis=1)


def _reference(sc):
    return simulate(sc.with_step(1.25e-3 / 16), progress=False)


@pytest.mark.slow
@pytest.mark.parametrize("name,duration,longer", [("paper-s1", 20.0, 5), ("paper-s2", 20.0, 2), ("paper-s3", 12.0, 2)])
def test_closed_loop_agrees_with_fine_rk4_within_a_micrometre(name, duration, longer):
    sc = shortened(name, duration)
    assert sc.solver.method == "auto"
    res = simulate(sc, progress=False)
    ref = _reference(sc)
    assert res.status == ref.status == "finished"
    assert res.method == "auto" and ref.method == "rk4"
    assert np.allclose(res.trajectory.t, ref.trajectory.t, rtol=0, atol=1e-12)
    dx = np.abs(_positions(res.trajectory) - _positions(ref.trajectory)).max()
    assert dx < 1e-6, dx
    # the steps are set by accuracy, not by the damping mode (RK4 is stable below 1.93 ms)
    assert res.step > longer * 1.93e-3
    assert res.nfev < ref.nfev / (20 * longer)
    # the same located contact events (paper-s3 reaches the wall at ~4.8 s)
    assert res.contact_events == ref.contact_events


@pytest.mark.slow
def test_tighter_tolerances_give_smaller_errors_and_more_steps():
    sc = shortened("paper-s1", 10.0)
    ref = _positions(_reference(sc).trajectory)
    errs, steps = [], []
    for rtol in (1e-4, 1e-6, 1e-8):
        res = simulate(sc.with_changes({"solver.rtol": rtol, "solver.atol": rtol * 1e-2}), progress=False)
        errs.append(np.abs(_positions(res.trajectory) - ref).max())
        steps.append(res.steps)
    assert errs[0] > 10 * errs[1] > 100 * errs[2] * 0.1, errs
    assert steps[0] < steps[1] < steps[2]


def test_pauses_and_history_growth_change_nothing():
    sc = shortened("paper-s3", 8.0)
    plan = compile_plan(sc)
    one = run_adaptive_plan(plan, progress=False, chunks=1)
    many = run_adaptive_plan(plan, progress=False, chunks=37, capacity=16)  # grows 16 -> 32 -> ... steps
    assert one.status == many.status == "finished"
    assert np.array_equal(one.rows, many.rows)
    assert np.array_equal(one.step_times, many.step_times)
    assert (one.steps, one.rejected, one.events) == (many.steps, many.rejected, many.events)


def test_a_few_nanosecond_steps_where_the_delay_touches_zero_are_taken_not_a_collapse():
    # paper-s3 at rtol 1e-8: where d(t) touches 0 (t = 3 pi / 2) the step falls below a
    # nanosecond for a few attempts and recovers; a floor on the step alone stopped this run
    # there (the collapse rule counts such attempts, bilateral.sim.rosenbrock.MAX_TINY_STEPS)
    sc = shortened("paper-s3", 6.0).with_changes({"solver.rtol": 1e-8, "solver.atol": 1e-10})
    out = run_adaptive_plan(compile_plan(sc), progress=False)
    assert out.status == "finished"
    dt = np.diff(out.step_times)
    at = np.argmin(dt)
    assert dt[at] <= R.MIN_STEP_FRACTION * out.step_times[at] and abs(out.step_times[at] - 1.5 * np.pi) < 1e-3
    assert np.count_nonzero(dt <= R.MIN_STEP_FRACTION * np.maximum(1.0, out.step_times[:-1])) < R.MAX_TINY_STEPS


def test_steps_land_on_every_breakpoint():
    # paper-s2's operator pushes from t = 10 s; a piecewise-linear delay adds its knots
    sc = shortened("paper-s2", 30.0).with_changes({
        "channel.forward": {"kind": "piecewise-linear", "points": [[0.0, 0.1], [7.3, 0.3], [21.1, 0.05]]}})
    plan = compile_plan(sc)
    out = run_adaptive_plan(plan, progress=False)
    assert out.status == "finished"
    for knot in plan.knots:
        assert np.min(np.abs(out.step_times - knot)) < 1e-12, knot
    assert 7.3 in plan.knots and 21.1 in plan.knots and plan.knots[-1] == 30.0


@pytest.mark.slow
def test_saturation_and_a_delay_shorter_than_the_step_stay_accurate():
    # torque limits that bind (the damping Jacobian drops a saturated joint) and a delay that
    # touches 0 every pi s, far shorter than the steps there (the delayed values inside the
    # step are extrapolated), against RK4 at a short step
    sc = shortened("paper-s1", 10.0).with_changes({
        "local.torque_limit": [2.0, 2.0], "remote.torque_limit": [4.0, 4.0, 4.0],
        "channel.backward": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 2.0}})
    res = simulate(sc, progress=False)
    ref = _reference(sc)
    assert (np.abs(ref.trajectory.block("remote_tau_cmd", 3)) > 4.0).any()
    assert (np.abs(ref.trajectory.block("local_tau_cmd", 2)) > 2.0).any()
    assert np.abs(_positions(res.trajectory) - _positions(ref.trajectory)).max() < 2e-6


def test_a_diverging_run_stops_with_a_status():
    sc = load_scenario("paper-s1").with_changes({"duration": 20.0, "solver.divergence_rate": 0.2})
    res = simulate(sc, progress=False)
    assert res.status == "diverged"
    assert "a joint rate exceeded 0.2 rad/s" in res.message
    assert 1 < len(res.trajectory) < 2001


def test_a_step_with_the_adaptive_method_is_refused():
    sc = load_scenario("paper-s1")
    with pytest.raises(ScenarioError, match=r"solver\.step = 0\.001: expected no fixed step with method = \"auto\""):
        sc.with_changes({"solver.method": "auto", "solver.step": 1e-3})
    assert sc.with_step(1e-3).solver.method == "rk4"  # a step selects RK4
    assert replace(sc.solver).method == "auto"


DATA = __import__("pathlib").Path(__file__).parents[1] / "data"


def test_the_urdf_driver_takes_the_compiled_drivers_steps():
    # the same method through the 2R/3R URDF arms (their compiled tree terms, the URDF loop)
    # and through the closed-form planar model (the planar loop): the same steps, the same run
    urdf = load_scenario(DATA / "paper-s1-urdf.toml").with_duration(20.0)
    planar = load_scenario("paper-s1").with_duration(20.0)
    a, b = simulate(urdf, progress=False), simulate(planar, progress=False)
    assert a.method == b.method == "auto"
    assert (a.steps, a.rejected_steps) == (b.steps, b.rejected_steps)
    assert a.nfev == b.nfev  # one driver: the same right-hand sides
    assert np.nanmax(np.abs(a.trajectory.data - b.trajectory.data)) < 1e-9


def test_urdf_loop_pauses_and_history_growth_change_nothing():
    from bilateral.sim.run import run_adaptive_plan

    sc = load_scenario("panda-wall").with_duration(3.0)
    plan = compile_plan(sc)
    trees = (sc.local.chain().kinematic_tree(), sc.remote.chain().kinematic_tree())
    one = run_adaptive_plan(plan, chunks=1, trees=trees)
    many = run_adaptive_plan(plan, chunks=37, capacity=16, trees=trees)  # 16 -> 32 -> ... steps
    assert one.status == many.status == "finished"
    assert one.rows.shape[0] == many.rows.shape[0] == plan.record_times.shape[0]  # every row
    assert np.array_equal(one.rows, many.rows)
    assert (one.steps, one.events, one.rejected) == (many.steps, many.events, many.rejected)
    assert np.array_equal(one.step_times, many.step_times)
    growths = int(np.ceil(np.log2((one.steps + 1) / 16)))
    assert one.steps + one.rejected > 256 and growths >= 5
    assert many.nfev - one.nfev == 36 + growths  # stage 1 again at each of 36 more pauses and each growth


@pytest.mark.slow
def test_panda_wall_agrees_with_fine_rk4():
    sc = load_scenario("panda-wall").with_duration(6.0)
    res = simulate(sc, progress=False)
    ref = simulate(sc.with_changes({"solver.method": "rk4"}).with_step(1.0 / 700 / 8), progress=False)
    assert res.status == ref.status == "finished"
    for who in ("local", "remote"):
        assert np.abs(res.trajectory.positions(who) - ref.trajectory.positions(who)).max() < 1e-6
    assert res.nfev < ref.nfev / 10


@pytest.mark.slow
def test_a_four_link_remote_with_stiffer_damping_agrees_with_fine_rk4():
    # a stiffer problem than the paper's: 4 light links and 3x the damping (eig(M^-1 Sigma) up
    # to 2.1e4 1/s, RK4 stable below 0.13 ms); the adaptive steps (17.5 ms on average) do not see it
    sc = shortened("paper-s2", 12.0).with_changes({
        "remote.link_lengths": [0.3, 0.3, 0.25, 0.2], "remote.link_masses": [0.3, 0.2, 0.15, 0.1],
        "remote.q0": [0.5, 0.5, -0.5, 0.3], "remote.qd0": [0.0] * 4, "remote.torque_limit": 20.0,
        "subtask": {"kind": "none"}, "controller.sigma_remote": 18.7})
    res = simulate(sc, progress=False)
    ref = simulate(sc.with_step(2e-5), progress=False)
    assert res.status == ref.status == "finished"
    assert np.abs(_positions(res.trajectory) - _positions(ref.trajectory)).max() < 1e-6
    assert res.step > 100 * 1.3e-4
