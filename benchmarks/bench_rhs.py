"""Where the adaptive method's time goes on a planar scenario: the closed-loop right-hand side
against its compiled pieces in the same process, and where in simulated time the steps fall.

Prints JSON lines:

* ``{"part": "rhs", ...}``: microseconds per call of :func:`bilateral.sim.kernel.closed_loop_rhs`
  (called from a compiled loop, as the step loop does, with the history of a real run up to
  ``--at`` seconds) and of each piece it runs, measured with the scratch of that call: both
  robots' terms (:func:`bilateral.robots.planar.planar_terms`), the sub-task gradient and
  Hessian, the null-space velocity (eqs. 5, 45), the nP+D torque (eq. 7, per robot), a delay
  profile, an operator force axis, the remote arm's SPD solve, one delayed read of the task
  position (two channels); ``pieces`` is what one right-hand side spends in them (each piece
  times its calls per right-hand side) and ``pieces_fraction`` its share of the whole call;
* ``{"part": "steps", ...}``: the accepted steps of the default run per 10 s of simulated
  time, the 1st/50th/99th percentile of the step [s], and the 1 s window with the most steps.

    .venv/bin/python benchmarks/bench_rhs.py [--scenario paper-s3] [--at 50] [--calls 200000]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from numba import njit

from bilateral.channel import delay_value_into
from bilateral.controllers.npd import npd_torque
from bilateral.forces import force_value
from bilateral.robots.planar import planar_terms
from bilateral.scenario import load_scenario
from bilateral.sim import kernel as K
from bilateral.sim import rosenbrock as R
from bilateral.sim.layout import HISTORY, HistorySlot, kernel_index, scratch_views
from bilateral.sim.plan import compile_plan
from bilateral.sim.run import run_adaptive_plan, trajectory_columns
from bilateral.subtask import cost_gradient_hessian_into, null_space_velocity


@njit(_nrt=False, error_model="numpy")
def _rhs_calls(calls, t, y, dy, nstep, t_grid, hist_val, hist_der, lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma,
               phi, shaping_code, b, ctrl, sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
               op_x, op_y, env_code, env_params, local, remote, shared, aux, at):
    s = 0.0
    for k in range(calls):
        K.closed_loop_rhs(t + 1e-9 * k, y, dy, nstep, False, t_grid, hist_val, hist_der, lgeom, lgrav, lB, lsigma,
                          rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl, sub_code, Q, cvec, sub_gain, fwd_code,
                          fwd_params, bwd_code, bwd_params, op_x, op_y, env_code, env_params, local, remote, shared,
                          aux, at)
        s += dy[0]
    return s


@njit(_nrt=False, error_model="numpy")
def _terms_calls(calls, geom, grav, r):
    s = 0.0
    for _ in range(calls):
        r.q[0] += 1e-15
        planar_terms(geom, grav, r.q, r.qd, r.terms_work, r.M, r.C, r.G, r.X, r.J, r.Jdot)
        s += r.M[0, 0]
    return s


@njit(_nrt=False, error_model="numpy")
def _subtask_calls(calls, code, Q, cvec, gain, geom, r):
    s = 0.0
    for _ in range(calls):
        r.q[0] += 1e-15
        cost_gradient_hessian_into(code, Q, cvec, gain, geom, r.q, r.J, r.grad, r.hess, r.cost_work)
        s += r.grad[0]
    return s


@njit(_nrt=False, error_model="numpy")
def _null_space_calls(calls, r):
    s = 0.0
    for _ in range(calls):
        r.qd[0] += 1e-15
        s += null_space_velocity(r.J, r.Jdot, r.psi, r.psid, r.qd, r.gram, r.gram_inverse, r.null_space_work, r.zeta,
                                 r.zetad, r.ste)
    return s


@njit(_nrt=False, error_model="numpy")
def _npd_calls(calls, r, phi, code, b, sigma):
    s = 0.0
    for _ in range(calls):
        r.qd[0] += 1e-15
        s += npd_torque(r.M, r.C, r.G, r.J, r.zeta, r.zetad, r.qd, r.e, phi, code, b, sigma, r.tau_cmd,
                        r.coordination)
    return s


@njit(_nrt=False, error_model="numpy")
def _delay_calls(calls, code, params, t, stack):
    s = 0.0
    for k in range(calls):
        s += delay_value_into(code, params, t + 1e-9 * k, stack)
    return s


@njit(_nrt=False, error_model="numpy")
def _force_calls(calls, enc, t):
    s = 0.0
    for k in range(calls):
        s += force_value(enc, t + 1e-9 * k)
    return s


@njit(_nrt=False, error_model="numpy")
def _solve_calls(calls, r):
    s = 0.0
    for _ in range(calls):
        r.dynamics_rhs[0] += 1e-15
        K.spd_solve(r.M, r.dynamics_rhs, r.qdd, r.cholesky)
        s += r.qdd[0]
    return s


@njit(_nrt=False, error_model="numpy")
def _delayed_calls(calls, hist_val, hist_der, t_grid, nstep, s0, ch0, nch, out):
    s = 0.0
    for k in range(calls):
        K.delayed(hist_val, hist_der, t_grid, nstep, s0 + 1e-9 * k, ch0, nch, out)
        s += out[0]
    return s


def _microseconds(fn, calls: int, *args) -> float:
    fn(1, *args)  # compile (or load) first
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        fn(calls, *args)
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-s3")
    ap.add_argument("--at", type=float, default=50.0, help="simulated time [s] of the measured state")
    ap.add_argument("--calls", type=int, default=200_000)
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    plan = compile_plan(sc)
    # the state and history of the default run at --at seconds
    cap = 200_000
    columns = HISTORY.size(plan.n, plan.m, 2)
    t_grid, hist_val, hist_der = np.zeros(cap), np.zeros((cap, columns)), np.zeros((cap, columns))
    out = np.full((plan.record_times.shape[0], len(trajectory_columns(plan.n, plan.m))), np.nan)
    y, fctl = plan.y0.copy(), np.array([0.0, 1e-3])
    ictl = np.zeros(8, dtype=np.int64)
    ictl[7] = -1
    at = kernel_index(plan.n, plan.m, 2)
    consts = (plan.lgeom, plan.lgrav, plan.lB, plan.lsigma, plan.rgeom, plan.rgrav, plan.rB, plan.rsigma,
              plan.phi, plan.shaping_code, plan.b, plan.ctrl, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain,
              plan.fwd_code, plan.fwd_params, plan.bwd_code, plan.bwd_params, plan.op_x, plan.op_y, plan.env_code,
              plan.env_params)
    R.advance_adaptive(y, fctl, ictl, t_grid, hist_val, hist_der, plan.record_times, out, plan.knots, args.at,
                       *consts, plan.dmax_fwd, plan.dmax_bwd, plan.rate_limit, plan.rtol, plan.atol, plan.max_step, at)
    t, nstep = float(fctl[0]), int(ictl[0])
    work = np.zeros(int(at.shared[at.shared.shape[0] - 1, 0]))
    local, remote, shared = scratch_views(work, at)
    aux = np.zeros(int(at.aux[at.aux.shape[0] - 1]))
    rhs_args = (t, y, np.zeros_like(y), nstep, t_grid, hist_val, hist_der, *consts, local, remote, shared, aux, at)
    n = args.calls
    whole = _microseconds(_rhs_calls, n, *rhs_args)  # also leaves the scratch of a real call
    d_b = float(K.delay_value_into(plan.bwd_code, plan.bwd_params, t, shared.stack))
    pieces = {  # (microseconds per call, calls per right-hand side)
        "terms_local": (_microseconds(_terms_calls, n, plan.lgeom, plan.lgrav, local), 1),
        "terms_remote": (_microseconds(_terms_calls, n, plan.rgeom, plan.rgrav, remote), 1),
        "subtask_gradient_hessian": (_microseconds(_subtask_calls, n, plan.sub_code, plan.Q, plan.cvec,
                                                   plan.sub_gain, plan.rgeom, remote), 1),
        "null_space_velocity": (_microseconds(_null_space_calls, n, remote), 1),
        "npd_torque": (_microseconds(_npd_calls, n, remote, plan.phi, plan.shaping_code, plan.b, plan.rsigma), 2),
        "delay_profile": (_microseconds(_delay_calls, n, plan.fwd_code, plan.fwd_params, t, shared.stack), 2),
        "operator_force_axis": (_microseconds(_force_calls, n, plan.op_x, t), 2),
        "spd_solve_remote": (_microseconds(_solve_calls, n, remote), 2),
        "delayed_read": (_microseconds(_delayed_calls, n, hist_val, hist_der, t_grid, nstep, t - d_b,
                                       at.history[HistorySlot.remote_position], 2, shared.delayed_position), 2),
    }
    spent = sum(us * k for us, k in pieces.values())
    print(json.dumps({"part": "rhs", "scenario": sc.name, "t": t, "history_steps": nstep,
                      "closed_loop_rhs_us": whole, **{f"{k}_us": v[0] for k, v in pieces.items()},
                      "pieces_us": spent, "pieces_fraction": spent / whole}), flush=True)
    res = run_adaptive_plan(plan, progress=False)
    times = res.step_times
    h = np.diff(times)
    per10, _ = np.histogram(times[1:], np.arange(0.0, sc.duration + 10.0, 10.0))
    per1, edges = np.histogram(times[1:], np.arange(0.0, sc.duration + 1.0, 1.0))
    busiest = int(np.argmax(per1))
    print(json.dumps({"part": "steps", "scenario": sc.name, "steps": res.steps, "rejected": res.rejected,
                      "per_10_s": per10.tolist(), "step_p01_p50_p99": np.quantile(h, [0.01, 0.5, 0.99]).tolist(),
                      "busiest_second": [float(edges[busiest]), float(edges[busiest + 1])],
                      "steps_in_busiest_second": int(per1[busiest])}), flush=True)


if __name__ == "__main__":
    main()
