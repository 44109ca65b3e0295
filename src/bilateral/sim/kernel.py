"""The compiled closed loop and its fixed-step RK4 driver: no Python per step.

State ``y = [q_l (n), qd_l (n), q_r (m), qd_r (m), E_op, E_env, W_l, W1_l, W_r, W1_r]``:
the two robots (eq. 1) and six quadratures for the Lyapunov-Krasovskii functional,
``E_op = int -Xd_l . F_op`` and ``E_env = int -Xd_r . F_env`` (V2, eq. 16) and
``W_k = int w_k``, ``W1_k = int t w_k`` with ``w_k = Xd_k^T Phi P(Xd_k)`` (V4, eq. 18).
Its layout is the table :data:`bilateral.sim.layout.STATE`; the delay line, the outputs
``aux``, a recorded row and the scratch have theirs there too. The code here names slots, never
literal indices: it reads their places from the run's :class:`bilateral.sim.layout.KernelIndex`
``at`` (``at.state[StateSlot.remote_q]``), evaluated once per run from the tables.

The delay line keeps, at every grid time ``t_i``, the transmitted signals
``[X_l, X_r, W_l, W1_l, W_r, W1_r]`` and their exact time derivatives
``[Xd_l, Xd_r, w_l, t w_l, w_r, t w_r]`` (:data:`bilateral.sim.layout.HISTORY`). A delayed
value at ``s`` is the cubic Hermite interpolant on the grid interval containing ``s`` (error
O(h^4), so RK4 keeps its order); when ``s`` falls inside the current step (small delays, the
paper's profile touches 0) the interpolant of the last completed interval is extended, which
is still O(h^4). Before ``t = 0`` every signal holds its initial value.
"""

from __future__ import annotations

import math

import numpy as np

from bilateral.actuators import saturate_into
from bilateral.channel import delay_value_into
from bilateral.controllers.baselines import (
    CTRL_NPD,
    CTRL_PD_JOINT,
    CTRL_TDPA,
    CTRL_WAVE,
    delay_rate,
    passivity_gate,
    wave_local,
    wave_remote,
)
from bilateral.controllers.npd import npd_torque, task_space_torque
from bilateral.forces import force_value, wall_force
from bilateral.jit import njit
from bilateral.robots.planar import planar_terms
from bilateral.shaping import shape_integral, shape_value
from bilateral.sim.layout import AuxSlot, HistorySlot, RowSlot, StateSlot, scratch_views
from bilateral.subtask import cost_gradient_hessian_into, null_space_velocity

# The closed loop and its hot callees are declared ``inline="always"``: numba then inlines them
# at its IR level into each caller. Without it, a callee already in the disk cache (compiled
# earlier for another caller, e.g. the URDF path or a test) is linked as object code and LLVM
# cannot inline it; the planar kernel then ran 30 % slower depending on what had been compiled
# first. With it the kernel's speed no longer depends on the cache's history (paper-s1: 0.40 s
# either way) at the price of a longer cold compile, once per install. Numba copies an inlined
# function's IR once per block with all its variables (cost ~ blocks x variables), so the big
# shared part, coupled_rhs, is inlined as three parts (_inline_into_callers_of_coupled_rhs),
# the layouts are read from a per-run index (bilateral.sim.layout.KernelIndex) rather than
# computed inline, and closed_loop_rhs is compiled once, not once per literal `store`
# (_advance_loop): about 50 s cold for the planar kernel, 25 s for the URDF path.

STATUS_RUNNING = 0
STATUS_FINISHED = 1
STATUS_NONFINITE = 2
STATUS_EXPLODED = 3
STATUS_STEP_TOO_SMALL = 4  # the adaptive step collapsed (bilateral.sim.rosenbrock.MAX_TINY_STEPS)
STATUS_NEEDS_ROOM = 5  # the adaptive step history is full: the driver enlarges it and continues


@njit(cache=True, error_model="numpy", inline="always")
def cholesky_factor(A, L):
    """Lower Cholesky factor ``L`` of the symmetric ``A``; returns False when ``A`` is not
    (numerically) positive definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def cholesky_solve(L, b, x):
    """``x = (L L^T)^-1 b``."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True, error_model="numpy", inline="always")
def spd_solve(A, b, x, L):
    """Solve ``A x = b`` for symmetric positive-definite ``A`` by Cholesky (L is scratch); ``x``
    is NaN when ``A`` is not positive definite (the run then stops as diverged)."""
    if cholesky_factor(A, L):
        cholesky_solve(L, b, x)
    else:
        for i in range(x.shape[0]):
            x[i] = math.nan


@njit(cache=True, error_model="numpy", inline="always")
def gram_determinant(J):
    """``det(J J^T)`` of a 2 x n or 3 x n Jacobian [m^4] or [m^6]."""
    z = J.shape[0]
    n = J.shape[1]
    g00 = g01 = g02 = g11 = g12 = g22 = 0.0
    for i in range(n):
        g00 += J[0, i] * J[0, i]
        g01 += J[0, i] * J[1, i]
        g11 += J[1, i] * J[1, i]
        if z == 3:
            g02 += J[0, i] * J[2, i]
            g12 += J[1, i] * J[2, i]
            g22 += J[2, i] * J[2, i]
    if z == 2:
        return g00 * g11 - g01 * g01
    return (g00 * (g11 * g22 - g12 * g12) - g01 * (g01 * g22 - g12 * g02) + g02 * (g01 * g12 - g11 * g02))


@njit(cache=True, error_model="numpy", inline="always")
def history_interval(t_grid, nstep, s):
    """The grid interval ``k`` whose cubic Hermite interpolant the delay line evaluates at ``s``:
    ``t_k <= s < t_{k+1}``, ``k <= nstep - 1`` (the last completed interval past ``t_nstep``),
    for ``t_grid[0] < s`` and ``nstep >= 1``."""
    if s >= t_grid[nstep]:
        return nstep - 1
    # a guess from the first step (exact on a uniform grid), then bisection (adaptive steps)
    h0 = t_grid[1] - t_grid[0]
    k = int((s - t_grid[0]) / h0)
    k = min(k, nstep - 1)
    k = max(k, 0)
    if not (t_grid[k] <= s < t_grid[k + 1]):
        if k > 0 and t_grid[k - 1] <= s < t_grid[k]:
            k -= 1
        elif k < nstep - 1 and t_grid[k + 1] <= s < t_grid[k + 2]:
            k += 1
        else:
            lo = 0
            hi = nstep  # t_grid[lo] <= s < t_grid[hi]
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if t_grid[mid] <= s:
                    lo = mid
                else:
                    hi = mid
            k = lo
    return k


@njit(cache=True, error_model="numpy", inline="always")
def delayed(hist_val, hist_der, t_grid, nstep, s, ch0, nch, out):
    """Value of history channels ``ch0 .. ch0+nch-1`` at time ``s`` (see module docstring)."""
    if s <= t_grid[0] or nstep == 0:
        ds = s - t_grid[0]
        ds = max(ds, 0.0)
        for c in range(nch):
            out[c] = hist_val[0, ch0 + c]
            if nstep == 0:
                out[c] += hist_der[0, ch0 + c] * ds
        return
    k = history_interval(t_grid, nstep, s)
    t0 = t_grid[k]
    h = t_grid[k + 1] - t0
    th = (s - t0) / h
    om = 1.0 - th
    h00 = (1.0 + 2.0 * th) * om * om
    h10 = th * om * om
    h01 = th * th * (3.0 - 2.0 * th)
    h11 = th * th * (th - 1.0)
    for c in range(nch):
        out[c] = (h00 * hist_val[k, ch0 + c] + h10 * h * hist_der[k, ch0 + c]
                  + h01 * hist_val[k + 1, ch0 + c] + h11 * h * hist_der[k + 1, ch0 + c])


@njit(cache=True, error_model="numpy")
def delayed_values(hist_val, hist_der, t_grid, nstep, s, ch0, nch, out):
    """:func:`delayed`, compiled once and called (not inlined): for the code off the nP+D path
    (the baseline schemes, the observers at recorded times), whose inlined copies of it would add
    to every cold compile."""
    delayed(hist_val, hist_der, t_grid, nstep, s, ch0, nch, out)


@njit(cache=True, error_model="numpy")
def history_rate(hist_val, hist_der, t_grid, nstep, s, ch0, nch, out):
    """Time derivative at ``s`` of the interpolant :func:`delayed` evaluates (its extension past
    ``t_grid[nstep]`` included); 0 before ``t_grid[0]``, where the signals hold their initial
    values. Used for signals sent as integrals (the wave channel's ``U, V``)."""
    if s <= t_grid[0] or nstep == 0:
        for c in range(nch):
            out[c] = 0.0 if s <= t_grid[0] else hist_der[0, ch0 + c]
        return
    if s >= t_grid[nstep]:
        # past the last stored time (a delay shorter than the step): the last two stored rates
        # extrapolated linearly. Extending the cubic's derivative instead multiplies the stored
        # rates by up to 8 at the step's end, and a stiff wave channel (b = 50 N s/m) then
        # diverged where the delay touches 0
        w = (s - t_grid[nstep]) / (t_grid[nstep] - t_grid[nstep - 1])
        for c in range(nch):
            out[c] = hist_der[nstep, ch0 + c] + w * (hist_der[nstep, ch0 + c] - hist_der[nstep - 1, ch0 + c])
        return
    k = history_interval(t_grid, nstep, s)
    t0 = t_grid[k]
    h = t_grid[k + 1] - t0
    th = (s - t0) / h
    d00 = (6.0 * th * th - 6.0 * th) / h
    d10 = 3.0 * th * th - 4.0 * th + 1.0
    d11 = 3.0 * th * th - 2.0 * th
    for c in range(nch):
        out[c] = (d00 * (hist_val[k, ch0 + c] - hist_val[k + 1, ch0 + c]) + d10 * hist_der[k, ch0 + c]
                  + d11 * hist_der[k + 1, ch0 + c])


@njit(cache=True, error_model="numpy", inline="always")
def _copy(dst, dst_start, src, src_start, count):
    """``dst[dst_start:dst_start + count] = src[src_start:src_start + count]``."""
    for i in range(count):
        dst[dst_start + i] = src[src_start + i]


@njit(cache=True, error_model="numpy", inline="always")
def store_baseline_history(y, nstep, ctrl, hist_val, hist_der, local, remote, at):
    """The delay line's columns of the baseline schemes and of the passivity observers at grid
    index ``nstep`` (:data:`bilateral.sim.layout.HISTORY`): the joint angles (sent by joint-space
    P+d) with their rates, the sent wave integrals ``[U_l, V_r]`` and the input energies
    ``[E_in_l, E_in_r]``. The derivatives of the last two (the waves ``u_l, v_r``, the input
    powers) are known only once the controllers have run (:func:`baseline_torques`,
    :func:`port_energy_rates` write them); until then they hold the previous grid time's, which
    only a delay shorter than the current step reads."""
    ho = at.history
    so = at.state
    h_in = ho[HistorySlot.energy_in]
    y_E = so[StateSlot.port_energy]  # [E_ch, E_in_l, E_out_l, E_in_r, E_out_r]
    hist_val[nstep, h_in] = y[y_E + 1]
    hist_val[nstep, h_in + 1] = y[y_E + 3]
    prev = max(nstep - 1, 0)
    hist_der[nstep, h_in] = hist_der[prev, h_in]
    hist_der[nstep, h_in + 1] = hist_der[prev, h_in + 1]
    if ctrl[0] == CTRL_NPD:
        return
    n = local.q.shape[0]
    m = remote.q.shape[0]
    h_ql = ho[HistorySlot.local_joint_q]
    h_qr = ho[HistorySlot.remote_joint_q]
    for i in range(n):
        hist_val[nstep, h_ql + i] = local.q[i]
        hist_der[nstep, h_ql + i] = local.qd[i]
    for i in range(m):
        hist_val[nstep, h_qr + i] = remote.q[i]
        hist_der[nstep, h_qr + i] = remote.qd[i]
    h_ws = ho[HistorySlot.wave_sent]
    y_ws = so[StateSlot.wave_sent]
    for c in range(ho[HistorySlot.wave_sent + 1] - h_ws):
        hist_val[nstep, h_ws + c] = y[y_ws + c]
        hist_der[nstep, h_ws + c] = hist_der[prev, h_ws + c]


@njit(cache=True, error_model="numpy")
def baseline_torques(t, y, nstep, store, t_grid, hist_val, hist_der, ctrl, phi, shaping_code, b, lsigma, rsigma, d_f,
                     d_b, fwd_code, fwd_params, bwd_code, bwd_params, local, remote, shared, at):
    """The commanded torques of a baseline scheme (:mod:`bilateral.controllers.baselines`:
    ``ctrl[0]`` is ``CTRL_WAVE``, ``CTRL_TDPA`` or ``CTRL_PD_JOINT``) into ``local.tau_cmd`` and
    ``remote.tau_cmd``, their task-space coupling forces (as ``Phi P(e)`` enters eq. 7:
    ``tau = -Theta - J^T coordination - Sigma phi``) into ``coordination``, the wave scheme's
    state rates into ``shared.controller_rates[:3 z]`` and, at a stored grid time, the sent waves'
    derivatives into the delay line. Reads the errors ``e`` (eq. 4), ``Xdot`` and the remote
    sub-task's ``zeta``, ``zetadot``. Any other code (a plan refuses to carry one:
    :func:`bilateral.controllers.baselines.encode_controller`) gives NaN torques, forces and
    powers, so the run stops as not finite instead of running another scheme.

    Returns
    -------
    (p_l, p_r, dissipation_remote) : floats
        The power each robot puts into the coupling [W] (``Xdot_k . coordination_k``, or
        ``qd_k . K (q_k - q_peer)`` in the joints) and the Remark 5 term of the remote side [N m].
    """
    code = ctrl[0]
    lXd, rXd, lc, rc = local.Xdot, remote.Xdot, local.coordination, remote.coordination
    rates, buf, stack = shared.controller_rates, shared.delayed_position, shared.stack
    z = lXd.shape[0]
    n = local.q.shape[0]
    m = remote.q.shape[0]
    ho = at.history
    so = at.state
    for a in range(3 * z):
        rates[a] = 0.0
    p_l = 0.0
    p_r = 0.0
    if code == CTRL_PD_JOINT:
        # Nuno et al. (2008): tau_k = G_k - K (q_k - q_peer(t - d)) - B_k qd_k, every joint coupled
        kq = ctrl[1]
        dj = shared.delayed_joints
        # q_r(t - d_r), then q_l(t - d_l)
        delayed_values(hist_val, hist_der, t_grid, nstep, t - d_b, ho[HistorySlot.remote_joint_q], m, dj)
        for i in range(n):
            c = kq * (local.q[i] - dj[i])
            local.tau_cmd[i] = local.G[i] - c - lsigma[i] * local.qd[i]
            p_l += local.qd[i] * c
        delayed_values(hist_val, hist_der, t_grid, nstep, t - d_f, ho[HistorySlot.local_joint_q], n, dj)
        for i in range(m):
            c = kq * (remote.q[i] - dj[i])
            remote.tau_cmd[i] = remote.G[i] - c - rsigma[i] * remote.qd[i]
            p_r += remote.qd[i] * c
        for j in range(z):
            lc[j] = 0.0
            rc[j] = 0.0
        return p_l, p_r, 0.0
    if code == CTRL_WAVE:
        wb, drift_rate, kp, kd = ctrl[1], ctrl[2], ctrl[3], ctrl[4]
        s_b = 1.0
        s_f = 1.0
        if ctrl[5] != 0.0:  # Lozano, Chopra & Spong (2002): u_r(t) = sqrt(1 - d_l'(t)) u_l(t - d_l(t))
            s_b = math.sqrt(max(1.0 - delay_rate(bwd_code, bwd_params, t, stack), 0.0))
            s_f = math.sqrt(max(1.0 - delay_rate(fwd_code, fwd_params, t, stack), 0.0))
        h_ws = ho[HistorySlot.wave_sent]  # U_l, then V_r
        y_target = so[StateSlot.wave_target]
        # a delay shorter than the last step reads the waves being computed now (at d = 0 the
        # channel is an algebraic loop): at a stored grid time the two ends are then evaluated
        # twice, the second time with the other end's wave of this time (a fixed-point correction)
        passes = 1
        if store and nstep > 0 and min(d_f, d_b) < t - t_grid[nstep - 1]:
            passes = 2
        for _ in range(passes):
            p_l = 0.0
            p_r = 0.0
            history_rate(hist_val, hist_der, t_grid, nstep, t - d_b, h_ws + z, z, buf)  # v_r(t - d_r)
            for j in range(z):
                F, u = wave_local(wb, lXd[j], s_b * buf[j])
                lc[j] = F  # the robot feels -F
                rates[z + j] = u
                p_l += lXd[j] * F
                if store:
                    hist_der[nstep, h_ws + j] = u
            history_rate(hist_val, hist_der, t_grid, nstep, t - d_f, h_ws, z, buf)  # u_l(t - d_l)
            for j in range(z):
                X_rd = y[y_target + j]
                F, xd_cmd, v = wave_remote(wb, kp, kd, s_f * buf[j], rXd[j], X_rd - remote.X[j])
                rc[j] = -F  # the PD's force on the robot
                # the drift correction (Chopra, Spong & Lozano 2006): the command is drawn to the
                # delayed local position X_l(t - d_l) = X_r - e_r at the rate drift_rate
                xd_target = xd_cmd + drift_rate * (remote.X[j] - remote.e[j] - X_rd)
                rates[j] = xd_target
                rates[2 * z + j] = v
                p_r -= xd_target * F  # the channel's remote port is (Xd_rd, F)
                if store:
                    hist_der[nstep, h_ws + z + j] = v
    elif code == CTRL_TDPA:  # the coupling of eq. (7), observed and damped (Ryu, Artigas & Preusche 2010)
        eps = ctrl[1]
        for j in range(z):
            lc[j] = phi[j] * shape_value(shaping_code, b, local.e[j])
            rc[j] = phi[j] * shape_value(shaping_code, b, remote.e[j])
            p_l += lXd[j] * lc[j]
            p_r += rXd[j] * rc[j]
        h_in = ho[HistorySlot.energy_in]
        y_E = so[StateSlot.port_energy]  # [E_ch, E_in_l, E_out_l, E_in_r, E_out_r]
        for r in range(2):
            p = p_l if r == 0 else p_r
            if not p < 0.0:
                continue
            # W_l = E_in_r(t - d_r) - E_out_l(t), W_r = E_in_l(t - d_l) - E_out_r(t)
            s = t - d_b if r == 0 else t - d_f
            delayed_values(hist_val, hist_der, t_grid, nstep, s, h_in + 1 - r, 1, buf)
            W = buf[0] - y[y_E + 2 + 2 * r]
            g = passivity_gate(W, eps)
            Xd = lXd if r == 0 else rXd
            c = lc if r == 0 else rc
            v2 = 0.0
            for j in range(z):
                v2 += Xd[j] * Xd[j]
            if v2 > 0.0 and g < 1.0:
                alpha = (1.0 - g) * (-p) / v2  # the variable damper [N s/m]
                for j in range(z):
                    c[j] += alpha * Xd[j]
                if r == 0:
                    p_l = g * p
                else:
                    p_r = g * p
    else:  # not a code of CONTROLLER_CODES: no scheme runs, the state turns NaN (STATUS_NONFINITE)
        for i in range(n):
            local.tau_cmd[i] = math.nan
        for i in range(m):
            remote.tau_cmd[i] = math.nan
        for j in range(z):
            lc[j] = math.nan
            rc[j] = math.nan
        return math.nan, math.nan, math.nan
    task_space_torque(local.M, local.C, local.G, local.J, shared.zero_zeta, shared.zero_zeta, local.qd, lc, lsigma,
                      local.tau_cmd)
    diss = task_space_torque(remote.M, remote.C, remote.G, remote.J, remote.zeta, remote.zetad, remote.qd, rc,
                             rsigma, remote.tau_cmd)
    return p_l, p_r, diss


@njit(cache=True, error_model="numpy", inline="always")
def port_energy_rates(t, y, nstep, store, t_grid, hist_val, hist_der, p_l, p_r, d_f, d_b, shared, aux, at):
    """The two-port's energy bookkeeping, for every scheme: the rates of
    ``[E_ch, E_in_l, E_out_l, E_in_r, E_out_r]`` into ``shared.controller_rates[3 z:]`` from the
    port powers ``p_l, p_r`` [W]; with ``store`` (a grid time, where rows are recorded) the input
    powers into the delay line and the outputs of :func:`observed_energies_into`."""
    rates = shared.controller_rates
    e0 = rates.shape[0] - 5
    rates[e0] = p_l + p_r
    rates[e0 + 1] = max(p_l, 0.0)
    rates[e0 + 2] = max(-p_l, 0.0)
    rates[e0 + 3] = max(p_r, 0.0)
    rates[e0 + 4] = max(-p_r, 0.0)
    if store:
        h_in = at.history[HistorySlot.energy_in]
        hist_der[nstep, h_in] = rates[e0 + 1]
        hist_der[nstep, h_in + 1] = rates[e0 + 3]
        observed_energies_into(t, y, nstep, t_grid, hist_val, hist_der, d_f, d_b, shared.delayed_position, aux, at)


@njit(cache=True, error_model="numpy")  # not inlined: two more history reads would double the caller's IR
def observed_energies_into(t, y, nstep, t_grid, hist_val, hist_der, d_f, d_b, buf, aux, at):
    """The outputs ``channel_energy`` and the observed energies ``E_in,r(t - d_r) - E_out,l(t)``,
    ``E_in,l(t - d_l) - E_out,r(t)`` [J] into ``aux`` (``buf``: scratch of one float)."""
    h_in = at.history[HistorySlot.energy_in]
    y_E = at.state[StateSlot.port_energy]
    ao = at.aux
    aux[ao[AuxSlot.channel_energy]] = y[y_E]
    delayed_values(hist_val, hist_der, t_grid, nstep, t - d_b, h_in + 1, 1, buf)
    aux[ao[AuxSlot.observed_energy_local]] = buf[0] - y[y_E + 2]
    delayed_values(hist_val, hist_der, t_grid, nstep, t - d_f, h_in, 1, buf)
    aux[ao[AuxSlot.observed_energy_remote]] = buf[0] - y[y_E + 4]


@njit(cache=True, error_model="numpy", _nrt=False)
def closed_loop_rhs(t, y, dy, nstep, store, t_grid, hist_val, hist_der,
                    lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                    sub_code, Q, cvec, sub_gain,
                    fwd_code, fwd_params, bwd_code, bwd_params,
                    op_x, op_y, env_code, env_params,
                    local, remote, shared, aux, at):
    """Right-hand side of the closed loop of two planar chains at ``(t, y)``: their terms
    (eqs. 1, 3), the sub-task gradient (eq. 45), then :func:`coupled_rhs`. ``local``,
    ``remote``, ``shared`` are the scratch of :func:`bilateral.sim.layout.scratch_views`,
    ``at`` the run's :class:`bilateral.sim.layout.KernelIndex`."""
    n = local.M.shape[0]
    m = remote.M.shape[0]
    so = at.state
    y_ql = so[StateSlot.local_q]
    y_qdl = so[StateSlot.local_qd]
    y_qr = so[StateSlot.remote_q]
    y_qdr = so[StateSlot.remote_qd]
    ql, qdl, qr, qdr = local.q, local.qd, remote.q, remote.qd
    for i in range(n):
        ql[i] = y[y_ql + i]
        qdl[i] = y[y_qdl + i]
    for i in range(m):
        qr[i] = y[y_qr + i]
        qdr[i] = y[y_qdr + i]
    planar_terms(lgeom, lgrav, ql, qdl, local.terms_work, local.M, local.C, local.G, local.X, local.J, local.Jdot)
    planar_terms(rgeom, rgrav, qr, qdr, remote.terms_work, remote.M, remote.C, remote.G, remote.X, remote.J,
                 remote.Jdot)
    cost_gradient_hessian_into(sub_code, Q, cvec, sub_gain, rgeom, qr, remote.J, remote.grad, remote.hess,
                               remote.cost_work)
    coupled_rhs(t, y, dy, nstep, store, t_grid, hist_val, hist_der, lB, lsigma, rB, rsigma, phi, shaping_code, b, ctrl,
                fwd_code, fwd_params, bwd_code, bwd_params, (op_x, op_y, op_y), env_code, env_params,
                local, remote, shared, aux, at)


def _inline_into_callers_of_coupled_rhs(expr, caller_ir, callee_ir):
    """numba inlining cost model of the three parts of :func:`coupled_rhs`: inlined into every
    function but ``coupled_rhs`` itself, whose callers (:func:`closed_loop_rhs`,
    :func:`bilateral.sim.spatial.spatial_rhs`) then inline the parts one by one.

    Numba inlines a function by copying its IR once per block, with all of its variables each
    time: the cost grows as the blocks times the variables of the inlined function. As one
    function (some 300 blocks and 3400 variables) ``coupled_rhs`` was the costliest step of the
    cold compile; as three parts its callers copy about a third of that, and the compiled code
    is the same."""
    return caller_ir.func_id.func_qualname != "coupled_rhs"


@njit(cache=True, error_model="numpy", inline=_inline_into_callers_of_coupled_rhs)
def _send_and_receive(t, y, nstep, store, t_grid, hist_val, hist_der, phi, shaping_code, b, ctrl,
                      fwd_code, fwd_params, bwd_code, bwd_params, local, remote, shared, at):
    """First part of :func:`coupled_rhs`: the task velocities ``Xdot = J qd`` and the V4
    integrands ``w_k`` (eq. 18), the history at ``nstep`` (with ``store``), the delays and the
    position errors (eq. 4). Returns ``(w_l, w_r, d_l(t), d_r(t))``."""
    lX, lJ, qdl, lXd, le = local.X, local.J, local.qd, local.Xdot, local.e
    rX, rJ, qdr, rXd, re = remote.X, remote.J, remote.qd, remote.Xdot, remote.e
    xdel, stack = shared.delayed_position, shared.stack
    n = lJ.shape[1]
    m = rJ.shape[1]
    z = lX.shape[0]
    wl = 0.0
    wr = 0.0
    for j in range(z):
        a = 0.0
        for i in range(n):
            a += lJ[j, i] * qdl[i]
        lXd[j] = a
        wl += phi[j] * a * shape_value(shaping_code, b, a)
        a = 0.0
        for i in range(m):
            a += rJ[j, i] * qdr[i]
        rXd[j] = a
        wr += phi[j] * a * shape_value(shaping_code, b, a)
    ho = at.history
    h_Xl = ho[HistorySlot.local_position]
    h_Xr = ho[HistorySlot.remote_position]
    if store:
        for j in range(z):
            hist_val[nstep, h_Xl + j] = lX[j]
            hist_der[nstep, h_Xl + j] = lXd[j]
            hist_val[nstep, h_Xr + j] = rX[j]
            hist_der[nstep, h_Xr + j] = rXd[j]
        y_Wl = at.state[StateSlot.local_W]  # [W_l, W1_l]
        y_Wr = at.state[StateSlot.remote_W]  # [W_r, W1_r]
        h_Wl = ho[HistorySlot.local_W]
        h_Wr = ho[HistorySlot.remote_W]
        hist_val[nstep, h_Wl] = y[y_Wl]
        hist_der[nstep, h_Wl] = wl
        hist_val[nstep, h_Wl + 1] = y[y_Wl + 1]
        hist_der[nstep, h_Wl + 1] = t * wl
        hist_val[nstep, h_Wr] = y[y_Wr]
        hist_der[nstep, h_Wr] = wr
        hist_val[nstep, h_Wr + 1] = y[y_Wr + 1]
        hist_der[nstep, h_Wr + 1] = t * wr
        store_baseline_history(y, nstep, ctrl, hist_val, hist_der, local, remote, at)
    # delays and errors, eq. (4)
    d_f = delay_value_into(fwd_code, fwd_params, t, stack)
    d_b = delay_value_into(bwd_code, bwd_params, t, stack)
    delayed(hist_val, hist_der, t_grid, nstep, t - d_b, h_Xr, z, xdel)  # X_r(t - d_r)
    for j in range(z):
        le[j] = lX[j] - xdel[j]
    delayed(hist_val, hist_der, t_grid, nstep, t - d_f, h_Xl, z, xdel)  # X_l(t - d_l)
    for j in range(z):
        re[j] = rX[j] - xdel[j]
    return wl, wr, d_f, d_b


@njit(cache=True, error_model="numpy", inline=_inline_into_callers_of_coupled_rhs)
def _torques_and_forces(t, y, nstep, store, t_grid, hist_val, hist_der, lB, lsigma, rB, rsigma, phi, shaping_code,
                        b, ctrl, ops, env_code, env_params, d_f, d_b, fwd_code, fwd_params, bwd_code, bwd_params,
                        local, remote, shared, aux, at):
    """Second part of :func:`coupled_rhs`: the remote sub-task (eqs. 5, 45), both controllers
    (eq. 7) and their saturation (eq. 2), the operator and environment forces. Returns
    ``(det(J_r J_r^T), dissipation_remote, penetration)``."""
    lM, lC, lG, lJ, qdl = local.M, local.C, local.G, local.J, local.qd
    rM, rC, rG, rX, rJ, rJd, qdr, rXd = (remote.M, remote.C, remote.G, remote.X, remote.J, remote.Jdot, remote.qd,
                                         remote.Xdot)
    grad, hess, psi, psid, zeta, zetad = remote.grad, remote.hess, remote.psi, remote.psid, remote.zeta, remote.zetad
    Fop, Fenv, lzero = shared.F_op, shared.F_env, shared.zero_zeta
    m = rM.shape[0]
    z = rX.shape[0]
    # remote sub-task, eqs. (5), (45)
    for i in range(m):
        psi[i] = -grad[i]
        a = 0.0
        for k in range(m):
            a += hess[i, k] * qdr[k]
        psid[i] = -a
    det_r = null_space_velocity(rJ, rJd, psi, psid, qdr, remote.gram, remote.gram_inverse, remote.null_space_work,
                                zeta, zetad, remote.ste)
    # controllers, eq. (7) (or a baseline scheme, bilateral.controllers.baselines), and saturation, eq. (2)
    if ctrl[0] == CTRL_NPD:
        npd_torque(lM, lC, lG, lJ, lzero, lzero, qdl, local.e, phi, shaping_code, b, lsigma, local.tau_cmd,
                   local.coordination)
        diss = npd_torque(rM, rC, rG, rJ, zeta, zetad, qdr, remote.e, phi, shaping_code, b, rsigma,
                          remote.tau_cmd, remote.coordination)
        rates = shared.controller_rates
        for a in range(3 * z):
            rates[a] = 0.0
        p_l = 0.0
        p_r = 0.0
        for j in range(z):
            p_l += local.Xdot[j] * local.coordination[j]
            p_r += rXd[j] * remote.coordination[j]
    else:
        p_l, p_r, diss = baseline_torques(t, y, nstep, store, t_grid, hist_val, hist_der, ctrl, phi, shaping_code, b,
                                          lsigma, rsigma, d_f, d_b, fwd_code, fwd_params, bwd_code, bwd_params,
                                          local, remote, shared, at)
    port_energy_rates(t, y, nstep, store, t_grid, hist_val, hist_der, p_l, p_r, d_f, d_b, shared, aux, at)
    saturate_into(local.tau_cmd, lB, local.tau)
    saturate_into(remote.tau_cmd, rB, remote.tau)
    # operator and environment
    for j in range(z):
        Fop[j] = force_value(ops[j], t)
    pen = 0.0
    if env_code == 1:
        pen = wall_force(env_params, rX, rXd, Fenv)
    else:
        for j in range(z):
            Fenv[j] = 0.0
    return det_r, diss, pen


@njit(cache=True, error_model="numpy", inline="always")
def lyapunov_v1_v3_into(local, remote, phi, shaping_code, b, aux, at):
    """V1 (eq. 15) and V3 (eq. 17) into ``aux`` from the scratch of the last right-hand side
    (``M``, ``qd``, ``zeta``, ``X`` of both robots) [J]."""
    n = local.M.shape[0]
    m = remote.M.shape[0]
    v1 = 0.0
    for i in range(n):
        for k in range(n):
            v1 += 0.5 * local.qd[i] * local.M[i, k] * local.qd[k]
    for i in range(m):
        for k in range(m):
            v1 += 0.5 * (remote.qd[i] - remote.zeta[i]) * remote.M[i, k] * (remote.qd[k] - remote.zeta[k])
    v3 = 0.0
    for j in range(local.X.shape[0]):
        v3 += phi[j] * shape_integral(shaping_code, b, local.X[j] - remote.X[j])
    aux[at.aux[AuxSlot.lyapunov_v1]] = v1
    aux[at.aux[AuxSlot.lyapunov_v3]] = v3


@njit(cache=True, error_model="numpy", inline=_inline_into_callers_of_coupled_rhs)
def _dynamics_and_outputs(t, y, dy, store, phi, shaping_code, b, ctrl, local, remote, shared, aux, at, wl, wr, d_f, d_b,
                          det_r, diss, pen):
    """Third part of :func:`coupled_rhs`: the dynamics (eq. 1) into ``dy`` with the Lyapunov
    quadratures, the outputs ``aux``, and V1, V3 (eqs. 15, 17) with ``store``; ``wl`` to
    ``pen`` are what the first two parts return."""
    lM, lC, lG, lX, lJ, qdl = local.M, local.C, local.G, local.X, local.J, local.qd
    lXd, ltc, lta, lb, lL, lqdd = (local.Xdot, local.tau_cmd, local.tau, local.dynamics_rhs, local.cholesky,
                                   local.qdd)
    rM, rC, rG, rJ, qdr = remote.M, remote.C, remote.G, remote.J, remote.qd
    rXd, rtc, rta, rb, rL, rcoord, rqdd = (remote.Xdot, remote.tau_cmd, remote.tau, remote.dynamics_rhs,
                                           remote.cholesky, remote.coordination, remote.qdd)
    Fop, Fenv = shared.F_op, shared.F_env
    n = lM.shape[0]
    m = rM.shape[0]
    z = lX.shape[0]
    so, ao = at.state, at.aux
    y_ql = so[StateSlot.local_q]
    y_qdl = so[StateSlot.local_qd]
    y_qr = so[StateSlot.remote_q]
    y_qdr = so[StateSlot.remote_qd]
    y_E_op = so[StateSlot.E_op]
    y_E_env = so[StateSlot.E_env]
    y_Wl = so[StateSlot.local_W]  # [W_l, W1_l]
    y_Wr = so[StateSlot.remote_W]  # [W_r, W1_r]
    # dynamics, eq. (1): M qdd = S(tau) + J^T F - C qd - G
    for i in range(n):
        a = lta[i] - lG[i]
        for j in range(z):
            a += lJ[j, i] * Fop[j]
        for k in range(n):
            a -= lC[i, k] * qdl[k]
        lb[i] = a
    spd_solve(lM, lb, lqdd, lL)
    for i in range(m):
        a = rta[i] - rG[i]
        for j in range(z):
            a += rJ[j, i] * Fenv[j]
        for k in range(m):
            a -= rC[i, k] * qdr[k]
        rb[i] = a
    spd_solve(rM, rb, rqdd, rL)
    for i in range(n):
        dy[y_ql + i] = qdl[i]
        dy[y_qdl + i] = lqdd[i]
    for i in range(m):
        dy[y_qr + i] = qdr[i]
        dy[y_qdr + i] = rqdd[i]
    pop = 0.0
    penv = 0.0
    for j in range(z):
        pop += lXd[j] * Fop[j]
        penv += rXd[j] * Fenv[j]
    dy[y_E_op] = -pop
    dy[y_E_env] = -penv
    dy[y_Wl] = wl
    dy[y_Wl + 1] = t * wl
    dy[y_Wr] = wr
    dy[y_Wr + 1] = t * wr
    # the baseline schemes' states and the two-port's energies, as port_energy_rates left them
    _copy(dy, so[StateSlot.wave_target], shared.controller_rates, 0, so[StateSlot.port_energy + 1]
          - so[StateSlot.wave_target])
    # outputs
    _copy(aux, ao[AuxSlot.local_tau], lta, 0, n)
    _copy(aux, ao[AuxSlot.remote_tau], rta, 0, m)
    _copy(aux, ao[AuxSlot.local_tau_cmd], ltc, 0, n)
    _copy(aux, ao[AuxSlot.remote_tau_cmd], rtc, 0, m)
    _copy(aux, ao[AuxSlot.ste], remote.ste, 0, m)
    _copy(aux, ao[AuxSlot.operator_force], Fop, 0, z)
    _copy(aux, ao[AuxSlot.env_force], Fenv, 0, z)
    aux[ao[AuxSlot.d_forward]] = d_f
    aux[ao[AuxSlot.d_backward]] = d_b
    _copy(aux, ao[AuxSlot.coordination_force], rcoord, 0, z)
    aux[ao[AuxSlot.penetration]] = pen
    aux[ao[AuxSlot.dissipation_remote]] = diss
    aux[ao[AuxSlot.local_manip_det]] = gram_determinant(lJ)  # det(J_l J_l^T)
    aux[ao[AuxSlot.remote_manip_det]] = det_r
    # V1 (eq. 15) and V3 (eq. 17), at grid times only (where rows are recorded); V2 and V4
    # are assembled by the caller
    if store:
        lyapunov_v1_v3_into(local, remote, phi, shaping_code, b, aux, at)


@njit(cache=True, error_model="numpy", inline="always")
def coupled_rhs(t, y, dy, nstep, store, t_grid, hist_val, hist_der, lB, lsigma, rB, rsigma, phi, shaping_code, b, ctrl,
                fwd_code, fwd_params, bwd_code, bwd_params, ops, env_code, env_params, local, remote, shared, aux,
                at):
    """Right-hand side of the closed loop (eqs. 1, 2, 4, 5, 7) at ``(t, y)`` given both robots'
    terms ``M, C, G, X, J, Jdot`` and joint states ``q, qd`` (in the scratch ``local`` and
    ``remote``) and the sub-task gradient and Hessian (``remote.grad``, ``remote.hess``): the
    part shared by every robot model. The task dimension ``z`` is ``X.shape[0]`` (2 or 3);
    ``ops[j]`` is the encoded operator force along task axis ``j``.

    ``nstep`` is the index of the last grid time whose history is known; with ``store``
    the transmitted signals of ``y`` are written to the history at ``nstep`` first (the
    first RK4 stage is evaluated at the grid time). ``aux`` receives the outputs of
    :data:`bilateral.sim.layout.AUX`. ``at`` is the run's :class:`bilateral.sim.layout.KernelIndex`.

    Three parts, inlined one by one into the caller (:func:`_inline_into_callers_of_coupled_rhs`).
    """
    wl, wr, d_f, d_b = _send_and_receive(t, y, nstep, store, t_grid, hist_val, hist_der, phi, shaping_code, b, ctrl,
                                         fwd_code, fwd_params, bwd_code, bwd_params, local, remote, shared, at)
    det_r, diss, pen = _torques_and_forces(t, y, nstep, store, t_grid, hist_val, hist_der, lB, lsigma, rB, rsigma,
                                           phi, shaping_code, b, ctrl, ops, env_code, env_params, d_f, d_b,
                                           fwd_code, fwd_params, bwd_code, bwd_params, local, remote, shared, aux,
                                           at)
    _dynamics_and_outputs(t, y, dy, store, phi, shaping_code, b, ctrl, local, remote, shared, aux, at, wl, wr, d_f, d_b,
                          det_r, diss, pen)


@njit(cache=True, error_model="numpy")
def rk4_finish(t, h, i, y, k1, k2, k3, k4, ys, t_grid, hist_val, hist_der,
               lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
               sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
               op_x, op_y, env_code, env_params, local, remote, shared, aux, at):
    """Stages 2-4 of classical RK4 from ``(t, y)`` with stage 1 ``k1`` given; updates ``y``."""
    ny = y.shape[0]
    no_store = np.bool_(False)  # run-time, not literal: see _advance_loop
    for a in range(ny):
        ys[a] = y[a] + 0.5 * h * k1[a]
    closed_loop_rhs(t + 0.5 * h, ys, k2, i, no_store, t_grid, hist_val, hist_der,
                    lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                    sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                    op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
    for a in range(ny):
        ys[a] = y[a] + 0.5 * h * k2[a]
    closed_loop_rhs(t + 0.5 * h, ys, k3, i, no_store, t_grid, hist_val, hist_der,
                    lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                    sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                    op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
    for a in range(ny):
        ys[a] = y[a] + h * k3[a]
    closed_loop_rhs(t + h, ys, k4, i, no_store, t_grid, hist_val, hist_der,
                    lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                    sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                    op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
    for a in range(ny):
        y[a] = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


@njit(cache=True, error_model="numpy")
def tip_penetration(geometry, y, q_off, qd_off, env_params, buf):
    """Wall penetration ``position - n . X`` [m] and its rate [m/s] of a planar chain's tip
    whose joint angles and rates start at ``y[q_off]`` and ``y[qd_off]``."""
    m = geometry.shape[1]
    th = 0.0
    om = 0.0
    x = 0.0
    yy = 0.0
    vx = 0.0
    vy = 0.0
    for a in range(m):
        th += y[q_off + a]
        om += y[qd_off + a]
        L = geometry[0, a]
        c = math.cos(th)
        s = math.sin(th)
        x += L * c
        yy += L * s
        vx -= L * s * om
        vy += L * c * om
    pen = env_params[0] - (env_params[1] * x + env_params[2] * yy)
    pend = -(env_params[1] * vx + env_params[2] * vy)
    return pen, pend


@njit(cache=True, error_model="numpy")
def hermite_root(p0, m0, p1, m1):
    """Root in (0, 1) of the cubic Hermite ``p(theta)`` with values ``p0, p1`` and scaled
    slopes ``m0, m1`` (``p0, p1`` of opposite signs), by bisection to 1e-14."""
    lo = 0.0
    hi = 1.0
    flo = p0
    for _ in range(60):
        th = 0.5 * (lo + hi)
        om = 1.0 - th
        f = ((1.0 + 2.0 * th) * om * om * p0 + th * om * om * m0 + th * th * (3.0 - 2.0 * th) * p1
             + th * th * (th - 1.0) * m1)
        if (f > 0.0) == (flo > 0.0):
            lo = th
            flo = f
        else:
            hi = th
        if hi - lo < 1e-14:
            break
    return 0.5 * (lo + hi)


@njit(cache=True, error_model="numpy")
def advance(start, stop, final, y, t_grid, hist_val, hist_der, rec_idx, rec_ptr, out,
            lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
            sub_code, Q, cvec, sub_gain,
            fwd_code, fwd_params, bwd_code, bwd_params,
            op_x, op_y, env_code, env_params, dmax_fwd, dmax_bwd, rate_limit, at):
    """Integrate the closed loop with classical RK4 over grid steps ``start .. stop - 1``.

    Records a row of ``out`` whenever the grid index equals ``rec_idx[rec_ptr]``; with
    ``final`` the state at ``t_grid[stop]`` is evaluated and recorded too. ``at`` is the
    run's :class:`bilateral.sim.layout.KernelIndex` (:func:`bilateral.sim.layout.kernel_index`
    for the plan's ``n``, ``m`` and ``z = 2``).

    Returns
    -------
    (status, step, rec_ptr, events) : (int, int, int, int)
        ``STATUS_RUNNING`` or ``STATUS_FINISHED``, or a divergence status with the grid
        index at which it was detected; the number of contact events located.
    """
    # scratch of closed_loop_rhs (bilateral.sim.layout.scratch_views); the last row of at.shared
    # holds the end of the scratch, the last offset of at.aux the length of aux
    work = np.zeros(at.shared[at.shared.shape[0] - 1, 0])
    local, remote, shared = scratch_views(work, at)
    ny = y.shape[0]
    aux = np.zeros(at.aux[at.aux.shape[0] - 1])
    k1 = np.zeros(ny)
    k2 = np.zeros(ny)
    k3 = np.zeros(ny)
    k4 = np.zeros(ny)
    ys = np.zeros(ny)
    y0s = np.zeros(ny)
    vbuf = np.zeros(2)
    tipbuf = np.zeros(4)
    return _advance_loop(start, stop, final, y, t_grid, hist_val, hist_der, rec_idx, rec_ptr, out,
            lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
            sub_code, Q, cvec, sub_gain,
            fwd_code, fwd_params, bwd_code, bwd_params,
            op_x, op_y, env_code, env_params, dmax_fwd, dmax_bwd, rate_limit,
                         local, remote, shared, aux, at, k1, k2, k3, k4, ys, y0s, vbuf, tipbuf)


@njit(cache=True, error_model="numpy", inline="always")
def divergence_status(y, y_qdl, n, y_qdr, m, rate_limit):
    """``STATUS_NONFINITE`` if the state ``y`` is not finite, ``STATUS_EXPLODED`` if a joint
    rate (``n`` local from ``y[y_qdl]``, ``m`` remote from ``y[y_qdr]``) exceeds
    ``rate_limit`` [rad/s], else ``STATUS_RUNNING``."""
    for a in range(y.shape[0]):
        if not math.isfinite(y[a]):
            return STATUS_NONFINITE
    for a in range(n):
        if abs(y[y_qdl + a]) > rate_limit:
            return STATUS_EXPLODED
    for a in range(m):
        if abs(y[y_qdr + a]) > rate_limit:
            return STATUS_EXPLODED
    return STATUS_RUNNING


@njit(cache=True, error_model="numpy", inline="always")
def _copy_slot(dst, dst_start, src, offsets, slot):
    """Copy the slot ``slot`` of the layout whose offsets are ``offsets`` (a field of a
    :class:`bilateral.sim.layout.KernelIndex`) from ``src`` to ``dst[dst_start:]``."""
    first = offsets[slot]
    _copy(dst, dst_start, src, first, offsets[slot + 1] - first)


@njit(cache=True, error_model="numpy")
def record_row(t, i, y, row, aux, lX, rX, hist_val, hist_der, t_grid, dmax_fwd, dmax_bwd, at, vbuf):
    """One output row (:data:`bilateral.sim.layout.ROW`, the order of
    :func:`bilateral.sim.trajectory.trajectory_columns`) from the state ``y``, the outputs
    ``aux`` of the right-hand side at ``t`` and the positions ``lX``, ``rX``, with
    ``V = V1 + V2 + V3 + V4`` (eqs. 15-18) as the planar kernel records it; ``at`` is the
    run's :class:`bilateral.sim.layout.KernelIndex`."""
    so, ho, ao, ro = at.state, at.history, at.aux, at.row
    z = lX.shape[0]
    row[ro[RowSlot.t]] = t
    _copy_slot(row, ro[RowSlot.local_q], y, so, StateSlot.local_q)
    _copy_slot(row, ro[RowSlot.local_qd], y, so, StateSlot.local_qd)
    _copy(row, ro[RowSlot.local_position], lX, 0, z)
    _copy_slot(row, ro[RowSlot.remote_q], y, so, StateSlot.remote_q)
    _copy_slot(row, ro[RowSlot.remote_qd], y, so, StateSlot.remote_qd)
    _copy(row, ro[RowSlot.remote_position], rX, 0, z)
    # V4, eq. (18): 2 (W1_k(t) - W1_k(t - d) - (t - d) (W_k(t) - W_k(t - d))) with the delay
    # bound d of the channel each side's signal travels
    v4 = 0.0
    for r in range(2):
        d = dmax_fwd if r == 0 else dmax_bwd
        h_W = ho[HistorySlot.local_W] if r == 0 else ho[HistorySlot.remote_W]
        y_W = so[StateSlot.local_W] if r == 0 else so[StateSlot.remote_W]
        delayed(hist_val, hist_der, t_grid, i, t - d, h_W, 2, vbuf)
        W = y[y_W]
        W1 = y[y_W + 1]
        v4 += 2.0 * (W1 - vbuf[1] - (t - d) * (W - vbuf[0]))
    v1 = aux[ao[AuxSlot.lyapunov_v1]]
    v3 = aux[ao[AuxSlot.lyapunov_v3]]
    v2 = y[so[StateSlot.E_op]] + y[so[StateSlot.E_env]]
    # the recorded outputs lead aux and follow the positions in a row, in one order
    # (bilateral.sim.layout.RECORDED_OUTPUTS)
    first = ao[AuxSlot.local_tau]
    _copy(row, ro[RowSlot.local_tau], aux, first, ao[AuxSlot.lyapunov_v1] - first)
    row[ro[RowSlot.lyapunov]] = v1 + v2 + v3 + v4
    row[ro[RowSlot.lyapunov_v1]] = v1
    row[ro[RowSlot.lyapunov_v2]] = v2
    row[ro[RowSlot.lyapunov_v3]] = v3
    row[ro[RowSlot.lyapunov_v4]] = v4


@njit(cache=True, error_model="numpy", _nrt=False)
def _advance_loop(start, stop, final, y, t_grid, hist_val, hist_der, rec_idx, rec_ptr, out,
            lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
            sub_code, Q, cvec, sub_gain,
            fwd_code, fwd_params, bwd_code, bwd_params,
            op_x, op_y, env_code, env_params, dmax_fwd, dmax_bwd, rate_limit,
                  local, remote, shared, aux, at, k1, k2, k3, k4, ys, y0s, vbuf, tipbuf):
    """The step loop of :func:`advance`: no allocation and no reference counting."""
    n = lgeom.shape[1]
    m = rgeom.shape[1]
    ny = y.shape[0]
    a_pen = at.aux[AuxSlot.penetration]
    y_qdl = at.state[StateSlot.local_qd]
    y_qr = at.state[StateSlot.remote_q]
    y_qdr = at.state[StateSlot.remote_qd]
    # `store` as run-time booleans: numba compiles a function once per literal argument value,
    # and closed_loop_rhs (the costliest function to compile) called with a literal True here
    # and False elsewhere was compiled twice
    store, no_store = np.bool_(True), np.bool_(False)
    events = 0
    last = stop + 1 if final else stop
    for i in range(start, last):
        t = t_grid[i]
        closed_loop_rhs(t, y, k1, i, store, t_grid, hist_val, hist_der,
                        lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                        sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                        op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
        if rec_ptr < rec_idx.shape[0] and rec_idx[rec_ptr] == i:
            record_row(t, i, y, out[rec_ptr], aux, local.X, remote.X, hist_val, hist_der, t_grid, dmax_fwd,
                       dmax_bwd, at, vbuf)
            rec_ptr += 1
        if i == stop:
            break
        h = t_grid[i + 1] - t
        for a in range(ny):
            y0s[a] = y[a]
        pen0 = aux[a_pen]
        pend0 = -(env_params[1] * remote.Xdot[0] + env_params[2] * remote.Xdot[1])  # stage 1: -n . Xdot_r
        rk4_finish(t, h, i, y, k1, k2, k3, k4, ys, t_grid, hist_val, hist_der,
                   lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                   sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                   op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
        if env_code == 1:
            # contact event: split the step where the penetration changes sign
            pen1, pend1 = tip_penetration(rgeom, y, y_qr, y_qdr, env_params, tipbuf)
            if (pen0 > 0.0) != (pen1 > 0.0):
                theta = hermite_root(pen0, pend0 * h, pen1, pend1 * h)
                if 1e-9 < theta < 1.0 - 1e-9:
                    for a in range(ny):
                        y[a] = y0s[a]
                    h1 = theta * h
                    rk4_finish(t, h1, i, y, k1, k2, k3, k4, ys, t_grid, hist_val, hist_der,
                               lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                               sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                               op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
                    closed_loop_rhs(t + h1, y, k1, i, no_store, t_grid, hist_val, hist_der,
                                    lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                                    sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                                    op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
                    rk4_finish(t + h1, h - h1, i, y, k1, k2, k3, k4, ys, t_grid, hist_val, hist_der,
                               lgeom, lgrav, lB, lsigma, rgeom, rgrav, rB, rsigma, phi, shaping_code, b, ctrl,
                               sub_code, Q, cvec, sub_gain, fwd_code, fwd_params, bwd_code, bwd_params,
                               op_x, op_y, env_code, env_params, local, remote, shared, aux, at)
                    events += 1
        health = divergence_status(y, y_qdl, n, y_qdr, m, rate_limit)
        if health != STATUS_RUNNING:
            return health, i + 1, rec_ptr, events
    return (STATUS_FINISHED if final else STATUS_RUNNING), last - 1, rec_ptr, events
