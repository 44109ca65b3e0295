"""The adaptive default integrator (``solver.method = "auto"``): the Rosenbrock-W method
ROS34PW2 with an embedded error estimate and step control, compiled (no Python per step).

Why this method (measured, see ``benchmarks/RESULTS.md``): the closed loop is stiff only
through the joint damping ``-Sigma (qd - zeta)`` of eq. (7) (``eig(M^-1 Sigma)`` reaches
1.4e3 1/s on the paper's remote arm) and, in contact, the wall's spring and damper; the
solution's own time scales are seconds. A linearly implicit method needs one linear solve
per stage and no Newton iteration, and a *W*-method keeps its order with any approximation
``A`` of the Jacobian (Rang & Angermann 2005), so ``A`` holds exactly the stiff terms, in
closed form (no finite differences):

    A = [[0, I], [-M^-1 K, -M^-1 D]]     (state (q, qd) of each robot, eq. 1)
    D = Sigma (joints not saturated, eq. 2) + c J^T n n^T J  (wall in contact)
    K = k J^T n n^T J                                        (wall in contact)

with ``M``, ``J``, the saturation and the contact state taken at the start of the step.
``I - h gamma A`` is then solved robot by robot through the symmetric positive-definite
``M / (h gamma) + D + h gamma K`` (Cholesky), ``n x n`` and ``m x m``. The quadratures of
the Lyapunov functional are not stiff (their rows of ``A`` are 0).

ROS34PW2: 4 stages, order 3, embedded order 2, L-stable, stiffly accurate, W-method of
order 3 (J. Rang, L. Angermann, "New Rosenbrock W-methods of order 3 for partial
differential algebraic equations of index 1", BIT 45 (2005) 761-787, Table 4.1). It is
used in the transformed variables of Hairer & Wanner (Solving ODEs II, sec. IV.7, eq. 7.25),
so a stage needs no product with ``A``.

Step control: weighted RMS norm of the embedded error over the joint angles and rates,
``atol + rtol max(|y_n|, |y_n+1|)``; ``h_new = h min(5, max(0.2, 0.9 err^(-1/3)))``, no
growth right after a rejection. Steps land on every breakpoint (``Plan.knots``: force
profiles, piecewise-linear delays and traces, the end). A contact onset or release inside a
step is located on the cubic Hermite interpolant of the penetration and the step is retaken
up to it, as the RK4 kernel does.

Delays: delayed values come from the step history (cubic Hermite on accepted steps, exact
derivatives, :func:`bilateral.sim.kernel.delayed`). When the delayed time falls inside the
current step (the delay is shorter than the step; the paper's profile touches 0) the
interpolant of the last accepted interval is extended over the step, an O(h^4)
extrapolation that the error estimate does not see; its effect on the results is measured
against RK4 at a 16x smaller step in ``benchmarks/work_precision.py``. Outputs at
``solver.record_every`` are the cubic Hermite interpolant of the step (O(h^4)) with the
right-hand side evaluated there, so recorded rows need no step to land on them.
"""

from __future__ import annotations

import math

import numpy as np

from bilateral.jit import njit
from bilateral.sim import kernel as K
from bilateral.sim.layout import AuxSlot, StateSlot, scratch_views

__all__ = ["ROS34PW2", "advance_adaptive", "transformed_coefficients"]

# ROS34PW2 in the standard form (Rang & Angermann 2005, Table 4.1):
#   (I - h gamma A) k_i = h f(t + alpha_i h, y + sum_j alpha_ij k_j) + h A sum_j gamma_ij k_j
#   y_n+1 = y_n + sum_i b_i k_i, embedded y^_n+1 = y_n + sum_i bhat_i k_i
GAMMA = 4.3586652150845900e-01
ROS34PW2 = {
    "gamma": GAMMA,
    "alpha": np.array([[0.0, 0.0, 0.0, 0.0],
                       [8.7173304301691801e-01, 0.0, 0.0, 0.0],
                       [8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0],
                       [0.0, 0.0, 1.0, 0.0]]),
    "gammas": np.array([[GAMMA, 0.0, 0.0, 0.0],
                        [-8.7173304301691801e-01, GAMMA, 0.0, 0.0],
                        [-9.0338057013044082e-01, 5.4180672388095326e-02, GAMMA, 0.0],
                        [2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, GAMMA]]),
    "b": np.array([2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00, GAMMA]),
    "bhat": np.array([3.7810903145819369e-01, -9.6042292212423178e-02, 0.5, 2.1793326075422950e-01]),
}


def transformed_coefficients(tableau: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The method in the variables ``u_i = sum_j gamma_ij k_j`` (Hairer & Wanner IV.7.25):

        (1/(h gamma) I - A) u_i = f(t + c_i h, y + sum_j a_ij u_j) + sum_j (cc_ij / h) u_j
        y_n+1 = y_n + sum_i m_i u_i,  error = sum_i e_i u_i

    Returns ``(a, cc, c, m, e)``: ``a = alpha Gamma^-1``, ``cc = diag(1/gamma) - Gamma^-1``
    (both strictly lower triangular), the stage times ``c = alpha 1``, ``m = b Gamma^-1`` and
    ``e = (b - bhat) Gamma^-1``."""
    ginv = np.linalg.inv(tableau["gammas"])
    a = tableau["alpha"] @ ginv
    cc = np.diag(1.0 / np.diag(tableau["gammas"])) - ginv
    c = tableau["alpha"].sum(axis=1)
    m = tableau["b"] @ ginv
    e = (tableau["b"] - tableau["bhat"]) @ ginv
    return np.tril(a, -1), np.tril(cc, -1), c, m, e


A, CC, C, MW, EW = transformed_coefficients(ROS34PW2)  # the compiled loops read these
STAGES = 4
ERROR_ORDER = 3.0  # the embedded error is O(h^3): the controller's exponent is 1/3
GROW_MAX = 5.0
SHRINK_MIN = 0.2
SAFETY = 0.9
KNOT_STRETCH = 1.05  # a step that would end within 5 % before a knot is stretched onto it
# a collapse of the error control: more than MAX_TINY_STEPS attempts whose step is at or below
# MIN_STEP_FRACTION max(1, t) [s] (a nanosecond, far below any time scale of a teleoperator)
# since the step was last above RECOVERED_FRACTION max(1, t) (a microsecond). A run whose steps
# collapse for good (a stiff wave channel where its delay touches 0 took millions of steps of
# 1e-12 s) stops soon with that status; the few such steps where the contact force switches on
# at a tight tolerance (paper-s3 at rtol 1e-8 goes down to 3.5e-9 s at an impact, then recovers)
# are taken. A step shortened to land on a knot is only held to round-off.
MIN_STEP_FRACTION = 1e-9
RECOVERED_FRACTION = 1e-6
MAX_TINY_STEPS = 1000



@njit(cache=True, error_model="numpy")
def stiff_terms_into(robot, B, sigma, wall, env_params, Mc, D, Kw):
    """The stiff part of one robot's closed loop at its current scratch (``robot.M``,
    ``robot.J``, ``robot.tau_cmd``): ``Mc = M``, ``D = Sigma`` on the joints whose commanded
    torque is inside its limit ``B`` (a saturated joint's torque does not depend on its rate,
    eq. 2) plus the wall damper ``c J^T n n^T J``, ``Kw = k J^T n n^T J`` (``wall``: the
    wall's force is on). ``env_params = [position, n_1..n_z, k, c]`` as in
    :func:`bilateral.forces.wall_force`. Units: kg m^2, N m s/rad, N m/rad."""
    n = robot.M.shape[0]
    J = robot.J
    z = J.shape[0]
    for i in range(n):
        for k in range(n):
            Mc[i, k] = robot.M[i, k]
            D[i, k] = 0.0
            Kw[i, k] = 0.0
        if abs(robot.tau_cmd[i]) < B[i]:
            D[i, i] = sigma[i]
    if wall:
        stiffness = env_params[1 + z]
        damping = env_params[2 + z]
        for i in range(n):
            ai = 0.0
            for j in range(z):
                ai += env_params[1 + j] * J[j, i]
            for k in range(n):
                ak = 0.0
                for j in range(z):
                    ak += env_params[1 + j] * J[j, k]
                D[i, k] += damping * ai * ak
                Kw[i, k] = stiffness * ai * ak


@njit(cache=True, error_model="numpy")
def factor_iteration_matrix(hg, Mc, D, Kw, W, L):
    """Cholesky factor ``L`` of ``W = M / (h gamma) + D + h gamma K`` (``hg = h gamma`` [s]);
    returns False when it is not positive definite."""
    n = Mc.shape[0]
    for i in range(n):
        for k in range(n):
            W[i, k] = Mc[i, k] / hg + D[i, k] + hg * Kw[i, k]
    return K.cholesky_factor(W, L)


@njit(cache=True, error_model="numpy", inline="always")
def _solve_robot(hg, r, u, q0, qd0, Mc, Kw, L, s, x):
    """One robot's block of ``(I/(h gamma) - A) u = r``: ``u_qd`` from
    ``(M/(h gamma) + D + h gamma K) u_qd = M r_qd - h gamma K r_q``, ``u_q = h gamma (r_q + u_qd)``."""
    n = Mc.shape[0]
    for i in range(n):
        a = 0.0
        for k in range(n):
            a += Mc[i, k] * r[qd0 + k] - hg * Kw[i, k] * r[q0 + k]
        s[i] = a
    K.cholesky_solve(L, s, x)
    for i in range(n):
        u[qd0 + i] = x[i]
        u[q0 + i] = hg * (r[q0 + i] + x[i])


@njit(cache=True, error_model="numpy")
def solve_stage(hg, r, u, at, lM, lK, lL, rM, rK, rL, sl, xl, sr, xr):
    """``u = (I/(h gamma) - A)^-1 r`` for the whole state (the Lyapunov quadratures have
    ``A = 0``: ``u = h gamma r``)."""
    for a in range(r.shape[0]):
        u[a] = hg * r[a]
    so = at.state
    _solve_robot(hg, r, u, so[StateSlot.local_q], so[StateSlot.local_qd], lM, lK, lL, sl, xl)
    _solve_robot(hg, r, u, so[StateSlot.remote_q], so[StateSlot.remote_qd], rM, rK, rL, sr, xr)


@njit(cache=True, error_model="numpy")
def error_norm(err, y0, y1, rtol, atol, at, n, m):
    """Weighted RMS of the error estimate ``err`` over the joint angles and rates of both
    robots and the wave scheme's states, scale ``atol + rtol max(|y0|, |y1|)`` (rad, rad/s, m)."""
    so = at.state
    total = 0.0
    for r in range(2):
        first = so[StateSlot.local_q] if r == 0 else so[StateSlot.remote_q]
        count = 2 * (n if r == 0 else m)  # q then qd, adjacent in the state
        for a in range(first, first + count):
            sc = atol + rtol * max(abs(y0[a]), abs(y1[a]))
            v = err[a] / sc
            total += v * v
    # the wave scheme's states (its remote command and the sent wave integrals, constant for
    # every other scheme): counted when they move
    count = 2 * (n + m)
    for a in range(so[StateSlot.wave_target], so[StateSlot.port_energy]):
        if y1[a] != y0[a]:
            sc = atol + rtol * max(abs(y0[a]), abs(y1[a]))
            v = err[a] / sc
            total += v * v
            count += 1
    return math.sqrt(total / count)


@njit(cache=True, error_model="numpy", inline="always")
def hermite_state(y0, f0, y1, f1, theta, h, out):
    """Cubic Hermite interpolant of the step ``(y0, f0) -> (y1, f1)`` of length ``h`` at
    ``t0 + theta h``."""
    om = 1.0 - theta
    h00 = (1.0 + 2.0 * theta) * om * om
    h10 = theta * om * om * h
    h01 = theta * theta * (3.0 - 2.0 * theta)
    h11 = theta * theta * (theta - 1.0) * h
    for a in range(y0.shape[0]):
        out[a] = h00 * y0[a] + h10 * f0[a] + h01 * y1[a] + h11 * f1[a]


def advance_adaptive(y, fctl, ictl, t_grid, hist_val, hist_der, rec_t, out, knots, t_pause,
                     lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                     sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                     op_x, op_y, env_code, env_params, dmax_fwd, dmax_bwd, rate_limit,
                     rtol, atol, max_step, at):
    """Integrate the planar closed loop with adaptive ROS34PW2 steps from ``t = fctl[0]``
    (proposed step ``fctl[1]``) until ``t >= t_pause`` after an accepted step, the last knot
    (the end), a divergence, or a full history.

    ``ictl = [step index, rows recorded, knot index, contact events, right-hand sides,
    accepted steps, rejected steps, contact regime (1 inside the wall, 0 outside, -1 at the
    start: from the initial penetration)]`` carries the counters between calls; ``t_grid``,
    ``hist_val``, ``hist_der`` are the step history (filled up to the step index), ``rec_t``
    the output times of the rows ``out``, ``knots`` the breakpoints ending with the
    duration. Returns the status (:data:`bilateral.sim.kernel.STATUS_FINISHED`, a divergence
    status, :data:`~bilateral.sim.kernel.STATUS_STEP_TOO_SMALL`, :data:`~bilateral.sim.kernel.STATUS_NEEDS_ROOM` or
    ``STATUS_RUNNING`` at ``t_pause``). Calling it again continues bit for bit as one call
    would (the first right-hand side of a call is re-evaluated, no more).

    Plain Python around the compiled loop: it allocates the scratch (a compiled function
    around the loop only to allocate would be optimised again with the whole loop linked in,
    ~9 s more of the cold compile)."""
    work = np.zeros(int(at.shared[at.shared.shape[0] - 1, 0]))
    local, remote, shared = scratch_views(work, at)
    ny = y.shape[0]
    n = lgeom.shape[1]
    m = rgeom.shape[1]
    aux = np.zeros(int(at.aux[at.aux.shape[0] - 1]))
    vec = np.zeros((8, ny))  # f0, f1, fs, ys, y1, r, err, the positions at the step's end
    aux1 = np.zeros(aux.shape[0])  # the outputs at the step's end
    stages = np.zeros((STAGES, ny))
    mats_l = np.zeros((8, n, n))  # M, D, K (current, next), W, L
    mats_r = np.zeros((8, m, m))
    small = np.zeros((4, max(n, m)))
    vbuf = np.zeros(2)
    return adaptive_loop(y, fctl, ictl, t_grid, hist_val, hist_der, rec_t, out, knots, t_pause,
                          lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                          sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                          op_x, op_y, env_code, env_params, dmax_fwd, dmax_bwd, rate_limit,
                          rtol, atol, max_step, at, local, remote, shared, aux, aux1, vec, stages, mats_l,
                          mats_r, small, vbuf)


@njit(cache=True, error_model="numpy", inline="always")
def step_to_try(t, h, max_step, knots, kp, tol_t, tiny_run):
    """The step to try from ``t`` [s]: the proposed ``h`` capped by ``max_step``, then cut (or
    stretched by up to :data:`KNOT_STRETCH`) to end on the next knot ``knots[kp]`` (``kp``
    advanced past the knots already reached). Returns ``(kp, h, wanted, land, tiny_run,
    too_small)``: ``wanted`` the error control's step before the landing; ``tiny_run`` the
    count of attempts at or below :data:`MIN_STEP_FRACTION` ``max(1, t)`` since the step was
    last above :data:`RECOVERED_FRACTION` ``max(1, t)``, updated from the caller's
    ``tiny_run`` (the loop stops beyond :data:`MAX_TINY_STEPS`); ``too_small`` whether the
    step is at round-off (the loop stops at once)."""
    nk = knots.shape[0]
    while kp < nk - 1 and knots[kp] <= t + tol_t:
        kp += 1
    h = min(h, max_step)
    wanted = h
    land = False
    if t + KNOT_STRETCH * h >= knots[kp] - tol_t:
        h = knots[kp] - t
        land = True
    scale = max(1.0, abs(t))
    if wanted <= MIN_STEP_FRACTION * scale:
        tiny_run += 1
    elif wanted > RECOVERED_FRACTION * scale:
        tiny_run = 0
    too_small = h <= 1e-14 * scale or wanted <= 1e-14 * scale
    return kp, h, wanted, land, tiny_run, too_small


@njit(cache=True, error_model="numpy", inline="always")
def retry_step(h, en):
    """The step [s] to retry after one rejected with error norm ``en`` (NaN or inf: the
    smallest factor)."""
    return h * (SHRINK_MIN if not math.isfinite(en) else max(SHRINK_MIN, SAFETY * en ** (-1.0 / ERROR_ORDER)))


@njit(cache=True, error_model="numpy", inline="always")
def next_step(en, hs, after_reject, land, split, wanted):
    """The step [s] proposed after an accepted step ``hs`` with error norm ``en``: grown by
    at most :data:`GROW_MAX`, not grown right after a rejection, and after a step that landed
    on a knot at least the step the error control wanted before the landing."""
    fac = GROW_MAX if en == 0.0 else min(GROW_MAX, max(SHRINK_MIN, SAFETY * en ** (-1.0 / ERROR_ORDER)))
    if after_reject:
        fac = min(fac, 1.0)
    h_next = hs * fac
    if land and not split:
        h_next = max(h_next, min(wanted, hs * GROW_MAX))
    return h_next


def run_in_pauses(advance, fctl, T, chunks, history, limit, on_pause=None):
    """Drive a resumable adaptive loop to its end: ``advance(t_grid, hist_val, hist_der,
    t_pause) -> status`` is called with pauses every ``T / chunks`` of simulated time [s]
    (``on_pause(t)`` after each, e.g. a progress bar), and with the step ``history`` (``t_grid,
    hist_val, hist_der``) doubled whenever the loop returns
    :data:`~bilateral.sim.kernel.STATUS_NEEDS_ROOM`, up to ``limit`` bytes for both histories
    (beyond: :data:`~bilateral.sim.kernel.STATUS_STEP_TOO_SMALL`). Returns ``(status, history)``."""
    t_grid, hist_val, hist_der = history
    cols = hist_val.shape[1]
    pause = 0.0
    while True:
        pause = min(T, pause + T / chunks) if fctl[0] >= pause else pause
        status = advance(t_grid, hist_val, hist_der, pause)
        if on_pause is not None:
            on_pause(float(fctl[0]))
        if status == K.STATUS_NEEDS_ROOM:
            new = 2 * t_grid.shape[0]
            if 2 * new * cols * 8 > limit:
                return K.STATUS_STEP_TOO_SMALL, (t_grid, hist_val, hist_der)
            t_grid = np.concatenate([t_grid, np.zeros(new - t_grid.shape[0])])
            hist_val = np.concatenate([hist_val, np.zeros((new - hist_val.shape[0], cols))])
            hist_der = np.concatenate([hist_der, np.zeros((new - hist_der.shape[0], cols))])
            continue
        if status != K.STATUS_RUNNING:
            return status, (t_grid, hist_val, hist_der)


@njit(cache=True, error_model="numpy", inline="always")
def save_counters(fctl, ictl, t, h, nstep, rec_ptr, kp, events, nfev, accepted, rejected, inside):
    """Where an adaptive loop stopped, for the call that continues it: ``fctl = [t, h]``,
    ``ictl`` the counters (see :func:`advance_adaptive`)."""
    fctl[0] = t
    fctl[1] = h
    ictl[0] = nstep
    ictl[1] = rec_ptr
    ictl[2] = kp
    ictl[3] = events
    ictl[4] = nfev
    ictl[5] = accepted
    ictl[6] = rejected
    ictl[7] = 1 if inside else 0


@njit(cache=True, error_model="numpy", inline="always")
def _finite(v):
    """Whether every entry of ``v`` is finite."""
    ok = True
    for a in range(v.shape[0]):
        ok = ok and math.isfinite(v[a])
    return ok


@njit(cache=True, error_model="numpy", inline="always")
def _wall_on(shared):
    """Whether the wall pushes (its force is not zero)."""
    on = False
    for j in range(shared.F_env.shape[0]):
        if shared.F_env[j] != 0.0:
            on = True
    return on


@njit(cache=True, error_model="numpy", inline="always")
def _penetration_rate(env_params, Xd):
    """``d/dt (position - n . X) = -n . Xdot`` [m/s]."""
    r = 0.0
    for j in range(Xd.shape[0]):
        r -= env_params[1 + j] * Xd[j]
    return r


@njit(cache=True, error_model="numpy", _nrt=False)
def adaptive_loop(y, fctl, ictl, t_grid, hist_val, hist_der, rec_t, out, knots, t_pause,
                   lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                   sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                   op_x, op_y, env_code, env_params, dmax_fwd, dmax_bwd, rate_limit,
                   rtol, atol, max_step, at, local, remote, shared, aux, aux1, vec, stages, mats_l, mats_r,
                   small, vbuf):
    """The compiled step loop of :func:`advance_adaptive`: no allocation and no reference counting."""
    ny = y.shape[0]
    n = lgeom.shape[1]
    m = rgeom.shape[1]
    z = local.X.shape[0]
    na = aux.shape[0]
    f0, f1, fs, ys, y1, r, err, xcopy = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5], vec[6], vec[7]
    lM, lD, lK, lM1, lD1, lK1, lW, lL = (mats_l[0], mats_l[1], mats_l[2], mats_l[3], mats_l[4], mats_l[5],
                                         mats_l[6], mats_l[7])
    rM, rD, rK, rM1, rD1, rK1, rW, rL = (mats_r[0], mats_r[1], mats_r[2], mats_r[3], mats_r[4], mats_r[5],
                                         mats_r[6], mats_r[7])
    sl, xl, sr, xr = small[0, :n], small[1, :n], small[2, :m], small[3, :m]
    lX1 = xcopy[0:z]
    rX1 = xcopy[z:2 * z]
    store = np.bool_(True)
    no_store = np.bool_(False)
    a_pen = at.aux[AuxSlot.penetration]
    so = at.state
    y_qdl = so[StateSlot.local_qd]
    y_qdr = so[StateSlot.remote_qd]
    nrec = rec_t.shape[0]
    nk = knots.shape[0]
    t_end = knots[nk - 1]
    cap = hist_val.shape[0]
    t = fctl[0]
    h = fctl[1]
    nstep, rec_ptr, kp, events, nfev, accepted, rejected = (ictl[0], ictl[1], ictl[2], ictl[3], ictl[4], ictl[5],
                                                            ictl[6])
    gamma = GAMMA
    tol_t = 1e-12 * max(1.0, abs(t_end))
    # stage 1 at (t, y), stored in the history at nstep (again, on a call that continues a run)
    t_grid[nstep] = t
    K.closed_loop_rhs(t, y, f0, nstep, store, t_grid, hist_val, hist_der,
                      lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                      sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                      op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
    nfev += 1
    wall = env_code == 1 and _wall_on(shared)
    stiff_terms_into(local, lB, lsigma, False, env_params, lM, lD, lK)
    stiff_terms_into(remote, rB, rsigma, wall, env_params, rM, rD, rK)
    pen0 = aux[a_pen]
    pend0 = _penetration_rate(env_params, remote.Xdot)
    inside = ictl[7] != 0 if ictl[7] >= 0 else pen0 > 0.0  # the contact regime (-1: not yet known)
    while rec_ptr < nrec and rec_t[rec_ptr] <= t + tol_t:
        K.record_row(t, nstep, y, out[rec_ptr], aux, local.X, remote.X, hist_val, hist_der, t_grid, dmax_fwd,
                     dmax_bwd, at, vbuf)
        rec_ptr += 1
    status = K.divergence_status(y, y_qdl, n, y_qdr, m, rate_limit)
    if status == K.STATUS_RUNNING and not _finite(f0):
        status = K.STATUS_NONFINITE
    split = False
    after_reject = False
    tiny_run = 0  # attempts with a tiny step since the step was last normal (counted within one call)
    while status == K.STATUS_RUNNING:
        if t >= t_end - tol_t:
            status = K.STATUS_FINISHED
            break
        if t >= t_pause:
            break
        if nstep + 1 >= cap:
            status = K.STATUS_NEEDS_ROOM
            break
        kp, h, wanted, land, tiny_run, too_small = step_to_try(t, h, max_step, knots, kp, tol_t, tiny_run)
        if too_small or tiny_run > MAX_TINY_STEPS:
            status = K.STATUS_STEP_TOO_SMALL
            break
        hg = h * gamma
        if not (factor_iteration_matrix(hg, lM, lD, lK, lW, lL) and factor_iteration_matrix(hg, rM, rD, rK, rW, rL)):
            h *= SHRINK_MIN
            rejected += 1
            after_reject = True
            continue
        # the four stages in transformed variables (Hairer & Wanner IV.7.25)
        solve_stage(hg, f0, stages[0], at, lM, lK, lL, rM, rK, rL, sl, xl, sr, xr)
        for i in range(1, STAGES):
            for a in range(ny):
                v = y[a]
                for j in range(i):
                    v += A[i, j] * stages[j, a]
                ys[a] = v
            K.closed_loop_rhs(t + C[i] * h, ys, fs, nstep, no_store, t_grid, hist_val, hist_der,
                              lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                              sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                              op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
            nfev += 1
            for a in range(ny):
                v = fs[a]
                for j in range(i):
                    v += CC[i, j] / h * stages[j, a]
                r[a] = v
            solve_stage(hg, r, stages[i], at, lM, lK, lL, rM, rK, rL, sl, xl, sr, xr)
        for a in range(ny):
            v = y[a]
            e = 0.0
            for i in range(STAGES):
                v += MW[i] * stages[i, a]
                e += EW[i] * stages[i, a]
            y1[a] = v
            err[a] = e
        en = error_norm(err, y, y1, rtol, atol, at, n, m)
        if not en <= 1.0:  # also NaN: a stage left the finite numbers
            h = retry_step(h, en)
            rejected += 1
            after_reject = True
            continue
        t1 = knots[kp] if land else t + h
        t_grid[nstep + 1] = t1
        K.closed_loop_rhs(t1, y1, f1, nstep + 1, store, t_grid, hist_val, hist_der,
                          lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                          sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                          op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
        nfev += 1
        if env_code == 1 and not split:
            # contact onset or release inside the step: retake it up to the located root. The
            # regime is `inside` (after a located event, the side it led to, whatever the sign
            # of the round-off left at the root), so one crossing splits one step
            pen1 = aux[a_pen]
            if (pen1 > 0.0) != inside and (pen0 > 0.0) == inside:
                pend1 = _penetration_rate(env_params, remote.Xdot)
                theta = K.hermite_root(pen0, pend0 * h, pen1, pend1 * h)
                if 1e-9 < theta < 1.0 - 1e-9:
                    h = theta * h
                    split = True
                    continue
        health = K.divergence_status(y1, y_qdl, n, y_qdr, m, rate_limit)
        if health == K.STATUS_RUNNING and not _finite(f1):
            health = K.STATUS_NONFINITE  # a finite state whose dynamics are not (M singular there)
        if health != K.STATUS_RUNNING:
            for a in range(ny):
                y[a] = y1[a]
            t = t1
            nstep += 1
            status = health
            break
        accepted += 1
        if split:
            events += 1
            inside = not inside
        elif env_code == 1:
            inside = aux[a_pen] > 0.0
        # what the next step needs from the scratch at (t1, y1), before outputs overwrite it
        wall = env_code == 1 and _wall_on(shared)
        stiff_terms_into(local, lB, lsigma, False, env_params, lM1, lD1, lK1)
        stiff_terms_into(remote, rB, rsigma, wall, env_params, rM1, rD1, rK1)
        pen0 = aux[a_pen]
        pend0 = _penetration_rate(env_params, remote.Xdot)
        for a in range(na):
            aux1[a] = aux[a]
        for j in range(z):
            lX1[j] = local.X[j]
            rX1[j] = remote.X[j]
        # rows inside the step: the step's cubic Hermite interpolant, the right-hand side there
        hs = t1 - t
        while rec_ptr < nrec and rec_t[rec_ptr] < t1 - tol_t:
            tau = rec_t[rec_ptr]
            hermite_state(y, f0, y1, f1, (tau - t) / hs, hs, ys)
            K.closed_loop_rhs(tau, ys, fs, nstep + 1, no_store, t_grid, hist_val, hist_der,
                              lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                              sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                              op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
            nfev += 1
            K.lyapunov_v1_v3_into(local, remote, phi, shaping_code, b, aux, at)
            K.observed_energies_into(tau, ys, nstep + 1, t_grid, hist_val, hist_der, aux[at.aux[AuxSlot.d_forward]],
                                     aux[at.aux[AuxSlot.d_backward]], shared.delayed_position, aux, at)
            K.record_row(tau, nstep + 1, ys, out[rec_ptr], aux, local.X, remote.X, hist_val, hist_der, t_grid,
                         dmax_fwd, dmax_bwd, at, vbuf)
            rec_ptr += 1
        if rec_ptr < nrec and rec_t[rec_ptr] <= t1 + tol_t:
            K.record_row(t1, nstep + 1, y1, out[rec_ptr], aux1, lX1, rX1, hist_val, hist_der, t_grid, dmax_fwd,
                         dmax_bwd, at, vbuf)
            rec_ptr += 1
        # the next step
        h_next = next_step(en, hs, after_reject, land, split, wanted)
        for a in range(ny):
            y[a] = y1[a]
            f0[a] = f1[a]
        for i in range(n):
            for k in range(n):
                lM[i, k] = lM1[i, k]
                lD[i, k] = lD1[i, k]
                lK[i, k] = lK1[i, k]
        for i in range(m):
            for k in range(m):
                rM[i, k] = rM1[i, k]
                rD[i, k] = rD1[i, k]
                rK[i, k] = rK1[i, k]
        t = t1
        h = h_next
        nstep += 1
        split = False
        after_reject = False
    save_counters(fctl, ictl, t, h, nstep, rec_ptr, kp, events, nfev, accepted, rejected, inside)
    return status
