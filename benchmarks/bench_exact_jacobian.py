"""The alternative the default integrator was chosen against: a 4th-order Rosenbrock method
(RODAS4, Hairer & Wanner, Solving ODEs II, sec. IV.7, its transformed coefficients) with the
*exact* Jacobian of the whole closed loop by finite differences (the robots' joint angles and
rates, and the time), against the default ``solver.method = "auto"`` (ROS34PW2, a W-method of
order 3 whose Jacobian holds only the stiff damping and wall terms), on the same compiled
right-hand side (:func:`bilateral.sim.kernel.closed_loop_rhs`), final state only, in the same
process. Measurement only: the loop below has no contact-event location, no recorded rows and no
pause/resume, which is why it is not part of the package.

RODAS4 is a Rosenbrock method, not a W-method: with the default's stiff-part Jacobian its error
estimate is order-reduced (measured: 77x more steps on paper-s1, 42x on paper-s3, see
``benchmarks/RESULTS.md``); with the exact Jacobian it costs 11 right-hand sides of Jacobian and
5 of stages per step.

Prints one JSON line per scenario and tolerance: ``{"scenario", "rtol", "method", "seconds",
"steps", "rejected", "nfev", "final_dx" [m] (against RK4 at h/16), "ratio_to_default"}``.

    .venv/bin/python benchmarks/bench_exact_jacobian.py [--scenarios paper-s1,paper-s3] [--rtols 1e-5,1e-6,1e-7]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from numba import njit

from bilateral.scenario import load_scenario
from bilateral.sim import kernel as K
from bilateral.sim import rosenbrock as R
from bilateral.sim.layout import HISTORY, StateSlot, kernel_index, scratch_views
from bilateral.sim.plan import compile_plan
from bilateral.sim.run import simulate

# RODAS4 in the variables u_i = sum_j gamma_ij k_j (the same form as bilateral.sim.rosenbrock):
# (I/(h gamma) - J) u_i = f(t + c_i h, y + sum_j a_ij u_j) + sum_j (C_ij/h) u_j + h d_i df/dt
GAM = 0.25  # gamma
A4 = np.array([[0, 0, 0, 0, 0, 0], [1.544, 0, 0, 0, 0, 0], [0.9466785280815826, 0.2557011698983284, 0, 0, 0, 0],
               [3.314825187068521, 2.896124015972201, 0.9986419139977817, 0, 0, 0],
               [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 0, 0],
               [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1, 0]], dtype=float)
C4 = np.array([[0, 0, 0, 0, 0, 0], [-5.6688, 0, 0, 0, 0, 0], [-2.430093356833875, -0.2063599157091915, 0, 0, 0, 0],
               [-0.1073529058151375, -9.594562251023355, -20.47028614809616, 0, 0, 0],
               [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616, 0, 0],
               [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054, 0]])
c4 = np.array([0, 0.386, 0.21, 0.63, 1, 1.0])
d4 = np.array([0.25, -0.1043, 0.1035, -0.0362, 0, 0])
b4 = np.array([1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1, 1])


@njit(_nrt=False, error_model="numpy")
def lu_factor(W, piv):
    """In-place LU factors of ``W`` with partial pivoting (rows swapped as ``piv`` says)."""
    n = W.shape[0]
    for k in range(n):
        p = k
        big = abs(W[k, k])
        for i in range(k + 1, n):
            if abs(W[i, k]) > big:
                big = abs(W[i, k])
                p = i
        piv[k] = p
        if big == 0.0:
            return False
        if p != k:
            for j in range(n):
                W[k, j], W[p, j] = W[p, j], W[k, j]
        for i in range(k + 1, n):
            W[i, k] /= W[k, k]
            l = W[i, k]
            if l != 0.0:
                for j in range(k + 1, n):
                    W[i, j] -= l * W[k, j]
    return True


@njit(_nrt=False, error_model="numpy")
def lu_solve(W, piv, b, x):
    """``x = W^-1 b`` from :func:`lu_factor`'s factors."""
    n = W.shape[0]
    for i in range(n):
        x[i] = b[i]
    for k in range(n):
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for i in range(n):
        s = x[i]
        for j in range(i):
            s -= W[i, j] * x[j]
        x[i] = s
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= W[i, j] * x[j]
        x[i] = s / W[i, i]


@njit(_nrt=False, error_model="numpy")
def rodas4_exact_jacobian(y, t_grid, hv, hd, knots, rtol, atol, max_step, h0, cols, A4, C4, c4, d4, b4,
                          lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                          sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params, op_x, op_y,
                          env_code, env_params, local, remote, shared, aux, at, J, W, piv, U, f0, f1, fs, ys, y1,
                          rhs, ft, yp, fp, out):
    """Adaptive RODAS4 steps from ``t = 0`` to the last knot, landing on every knot: the Jacobian
    columns ``cols`` (joint angles and rates) and ``df/dt`` by forward differences once per
    accepted step, ``W = I/(h gamma) - J`` factored per attempt, the error estimate ``u_6`` in
    :func:`bilateral.sim.rosenbrock.error_norm`, ``h_new = h min(5, max(0.2, 0.9 err^(-1/4)))``.
    The delay line is the step history as in the package's loops. Returns ``(status, accepted,
    rejected, right-hand sides)``; status 5: the history is full."""
    n = lgeom.shape[1]
    m = rgeom.shape[1]
    ny = y.shape[0]
    nk = knots.shape[0]
    t_end = knots[nk - 1]
    cap = t_grid.shape[0]
    t = 0.0
    h = h0
    nstep = 0
    kp = 0
    t_grid[0] = 0.0
    K.closed_loop_rhs(t, y, f0, 0, True, t_grid, hv, hd, lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi,
                      shaping_code, b, ctrl, sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                      op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
    nfev = 1
    acc = 0
    rej = 0
    need_jac = True
    status = 0
    while t < t_end - 1e-12 * t_end:
        if nstep + 2 >= cap:
            status = 5
            break
        while kp < nk - 1 and knots[kp] <= t + 1e-12 * max(1.0, t):
            kp += 1
        h = min(h, max_step)
        land = False
        if t + 1.05 * h >= knots[kp]:
            h = knots[kp] - t
            land = True
        if need_jac:
            for a in range(ny):
                for c in range(ny):
                    J[a, c] = 0.0
            for ci in range(cols.shape[0]):
                c = cols[ci]
                for a in range(ny):
                    yp[a] = y[a]
                dl = 1.4901161193847656e-08 * max(abs(y[c]), 1e-3)
                yp[c] += dl
                K.closed_loop_rhs(t, yp, fp, nstep, False, t_grid, hv, hd, lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB,
                                  rsigma, phi, shaping_code, b, ctrl, sub_code, Q, cvec, sub_gain, fwd_code, fwd_params,
                                  bwd_code, bwd_params, op_x, op_y, env_code, env_params, local, remote, shared, aux,
                                  at)
                nfev += 1
                for a in range(ny):
                    J[a, c] = (fp[a] - f0[a]) / dl
            dt = 1.4901161193847656e-08 * max(t, 1.0)
            K.closed_loop_rhs(t + dt, y, fp, nstep, False, t_grid, hv, hd, lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB,
                              rsigma, phi, shaping_code, b, ctrl, sub_code, Q, cvec, sub_gain, fwd_code, fwd_params,
                              bwd_code, bwd_params, op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
            nfev += 1
            for a in range(ny):
                ft[a] = (fp[a] - f0[a]) / dt
            need_jac = False
        hg = h * GAM
        for a in range(ny):
            for c in range(ny):
                W[a, c] = -J[a, c]
            W[a, a] += 1.0 / hg
        if not lu_factor(W, piv):
            h *= 0.2
            rej += 1
            continue
        for i in range(6):
            if i == 0:
                for a in range(ny):
                    fs[a] = f0[a]
            else:
                for a in range(ny):
                    v = y[a]
                    for j in range(i):
                        v += A4[i, j] * U[j, a]
                    ys[a] = v
                K.closed_loop_rhs(t + c4[i] * h, ys, fs, nstep, False, t_grid, hv, hd, lgeom, lgrav, lB, lsigma, rgeom,
                                  rgrav, rB, rsigma, phi, shaping_code, b, ctrl, sub_code, Q, cvec, sub_gain, fwd_code,
                                  fwd_params, bwd_code, bwd_params, op_x, op_y, env_code, env_params, local, remote,
                                  shared, aux, at)
                nfev += 1
            for a in range(ny):
                v = fs[a] + h * d4[i] * ft[a]
                for j in range(i):
                    v += C4[i, j] / h * U[j, a]
                rhs[a] = v
            lu_solve(W, piv, rhs, out)
            for a in range(ny):
                U[i, a] = out[a]
        for a in range(ny):
            v = y[a]
            for i in range(6):
                v += b4[i] * U[i, a]
            y1[a] = v
        en = R.error_norm(U[5], y, y1, rtol, atol, at, n, m)
        if not en <= 1.0:
            h *= 0.2 if not math.isfinite(en) else max(0.2, 0.9 * en ** -0.25)
            rej += 1
            continue
        t1 = knots[kp] if land else t + h
        t_grid[nstep + 1] = t1
        K.closed_loop_rhs(t1, y1, f1, nstep + 1, True, t_grid, hv, hd, lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB,
                          rsigma, phi, shaping_code, b, ctrl, sub_code, Q, cvec, sub_gain, fwd_code, fwd_params,
                          bwd_code, bwd_params, op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
        nfev += 1
        hs = t1 - t
        for a in range(ny):
            y[a] = y1[a]
            f0[a] = f1[a]
        t = t1
        nstep += 1
        acc += 1
        need_jac = True
        fac = 5.0 if en == 0.0 else min(5.0, max(0.2, 0.9 * en ** -0.25))
        h = hs * fac
    return status, acc, rej, nfev


def _final_positions(sc, plan, y) -> np.ndarray:
    """Both end effectors' positions [m] at the state ``y``."""
    so = kernel_index(plan.n, plan.m, 2).state
    ql = y[so[StateSlot.local_q]:so[StateSlot.local_q] + plan.n]
    qr = y[so[StateSlot.remote_q]:so[StateSlot.remote_q] + plan.m]
    return np.concatenate([sc.local.chain().terms(ql, np.zeros(plan.n))[3],
                           sc.remote.chain().terms(qr, np.zeros(plan.m))[3]])


def run_rodas4(sc, rtol: float, atol: float) -> tuple[float, int, int, int, np.ndarray]:
    """(seconds, accepted steps, rejected, right-hand sides, final positions [m])."""
    plan = compile_plan(sc)
    cap = 400_000
    columns = HISTORY.size(plan.n, plan.m, 2)
    t_grid, hv, hd = np.zeros(cap), np.zeros((cap, columns)), np.zeros((cap, columns))
    at = kernel_index(plan.n, plan.m, 2)
    work = np.zeros(int(at.shared[at.shared.shape[0] - 1, 0]))
    local, remote, shared = scratch_views(work, at)
    aux = np.zeros(int(at.aux[at.aux.shape[0] - 1]))
    y = plan.y0.copy()
    ny = y.shape[0]
    so = at.state
    cols = np.array([so[StateSlot.local_q] + i for i in range(2 * plan.n)]
                    + [so[StateSlot.remote_q] + i for i in range(2 * plan.m)], dtype=np.int64)
    bufs = (np.zeros((ny, ny)), np.zeros((ny, ny)), np.zeros(ny, dtype=np.int64), np.zeros((6, ny)),
            *(np.zeros(ny) for _ in range(10)))
    consts = (plan.lgeom, plan.lgrav, plan.lB, plan.lsigma, plan.rgeom, plan.rgrav, plan.rB, plan.rsigma,
              plan.phi, plan.shaping_code, plan.b, plan.ctrl, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain,
              plan.fwd_code, plan.fwd_params, plan.bwd_code, plan.bwd_params, plan.op_x, plan.op_y, plan.env_code,
              plan.env_params)
    t0 = time.perf_counter()
    status, steps, rejected, nfev = rodas4_exact_jacobian(y, t_grid, hv, hd, plan.knots, rtol, atol, plan.max_step,
                                                           1e-4, cols, A4, C4, c4, d4, b4, *consts, local, remote,
                                                           shared, aux, at, *bufs)
    seconds = time.perf_counter() - t0
    if status != 0:
        raise RuntimeError(f"{sc.name}: the history of {cap} steps is full at rtol {rtol:g}")
    return seconds, steps, rejected, nfev, _final_positions(sc, plan, y)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="paper-s1,paper-s3")
    ap.add_argument("--rtols", default="1e-5,1e-6,1e-7")
    args = ap.parse_args()
    for name in args.scenarios.split(","):
        sc = load_scenario(name)
        ref = simulate(sc.with_step(1.25e-3 / 16), progress=False).trajectory
        x_ref = np.array([ref["local_x"][-1], ref["local_y"][-1], ref["remote_x"][-1], ref["remote_y"][-1]])
        run_rodas4(sc.with_duration(1.0), 1e-3, 1e-5)  # compile first
        for rtol in (float(r) for r in args.rtols.split(",")):
            final_only = sc.with_changes({"solver.rtol": rtol, "solver.atol": rtol / 100,
                                          "solver.record_every": sc.duration})
            default = min((simulate(final_only, progress=False) for _ in range(3)), key=lambda r: r.wall_seconds)
            tr = default.trajectory
            x_default = np.array([tr["local_x"][-1], tr["local_y"][-1], tr["remote_x"][-1], tr["remote_y"][-1]])
            print(json.dumps({"scenario": name, "rtol": rtol, "method": "auto (ROS34PW2, stiff-part Jacobian)",
                              "seconds": default.wall_seconds, "steps": default.steps,
                              "rejected": default.rejected_steps, "nfev": default.nfev,
                              "final_dx": float(np.abs(x_default - x_ref).max()), "ratio_to_default": 1.0}),
                  flush=True)
            runs = [run_rodas4(sc, rtol, rtol / 100) for _ in range(3)]
            seconds, steps, rejected, nfev, x = min(runs, key=lambda r: r[0])
            print(json.dumps({"scenario": name, "rtol": rtol, "method": "RODAS4, exact Jacobian (finite differences)",
                              "seconds": seconds, "steps": steps, "rejected": rejected, "nfev": nfev,
                              "final_dx": float(np.abs(x - x_ref).max()),
                              "ratio_to_default": seconds / default.wall_seconds}), flush=True)


if __name__ == "__main__":
    main()
