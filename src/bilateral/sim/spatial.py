"""The simulation path for URDF manipulators (2- or 3-D task space): the robots' terms, the
closed loop and the step loops compiled.

Each right-hand side is one compiled call, :func:`tree_rhs`: both robots' rigid-body terms
from their kinematic trees (:func:`bilateral.robots.tree_dynamics.tree_terms_into`: ``M``,
the Christoffel ``C``, ``g``, the end-effector frame's position, Jacobian and its time
variation, equal to Pinocchio's ``crba``, ``computeCoriolisMatrix``,
``computeGeneralizedGravity`` and frame Jacobians to round-off; Pinocchio itself only parses
the URDF), then :func:`spatial_rhs`, which symmetrises ``M``, picks the task rows, evaluates
the sub-task (quadratic family or the spatial manipulability of
:func:`bilateral.subtask.spatial_manipulability_into`) and runs the same closed loop as the
planar kernel (:func:`bilateral.sim.kernel.coupled_rhs`: delays with the cubic Hermite
delay line, eq. 4; null-space terms, eqs. 5 and 45; the nP+D law, eq. 7; saturation, eq. 2;
operator and environment forces; the dynamics, eq. 1; the Lyapunov quadratures). Both step
loops are compiled, with no Python per step: :func:`spatial_adaptive_loop` (``"auto"``, the
default) is the algorithm of :func:`bilateral.sim.rosenbrock.adaptive_loop` step for step,
with the same compiled stiff terms, linear solves and error norm; :func:`spatial_rk4_loop`
(``"rk4"``) that of :func:`bilateral.sim.kernel.advance` (the RK4 stage states formed inside
the right-hand side, stage 1 of the next step giving the table penetration for the
contact-event split). :func:`spatial_rhs` also takes Pinocchio's buffers directly
(:meth:`bilateral.robots.urdf.UrdfChain.raw_terms`), which the benchmarks use as the baseline.
"""

from __future__ import annotations

import math
import time

import numpy as np

from bilateral.jit import njit
from bilateral.robots.tree_dynamics import pack_tree, tree_terms_into, tree_work_size
from bilateral.sim import kernel as K
from bilateral.sim import rosenbrock as R
from bilateral.sim.layout import (
    AUX,
    HISTORY,
    AuxSlot,
    StateSlot,
    flat_kernel_index,
    kernel_index,
    kernel_index_view,
    scratch_size,
    scratch_views,
)
from bilateral.subtask import cost_gradient_hessian_into, spatial_manipulability_into, spatial_manipulability_work_size

__all__ = ["pack_constants", "run_spatial_adaptive_plan", "run_spatial_plan", "seconds_per_rhs",
           "spatial_adaptive_loop", "spatial_rhs", "spatial_rk4_loop", "tree_rhs", "tree_terms_size", "workspace_size",
           "workspace_views"]


workspace_size = scratch_size  # floats of the flat scratch of one right-hand side (bilateral.sim.layout)


def workspace_views(work, n, m, z):
    """The scratch of :func:`bilateral.sim.kernel.coupled_rhs` as views of one flat buffer of
    :func:`workspace_size` floats (:func:`bilateral.sim.layout.scratch_views`): a single array
    crosses the Python/compiled boundary per call instead of fifty. Returns the local, remote
    and shared scratch and the number of floats they take."""
    local, remote, shared = scratch_views(work, kernel_index(n, m, z))
    return local, remote, shared, scratch_size(n, m, z)


@njit(cache=True, error_model="numpy")
def load_terms(Mu, Cp, Gp, X3, J6, Jd6, rows, q_off, qd_off, dof, y, ws):
    """Copy one robot's Pinocchio buffers into its kernel scratch ``ws``: ``M`` from its upper
    triangle, the task rows of ``X``, ``J`` and ``Jdot``; ``q``, ``qd`` from ``y[q_off:]``
    and ``y[qd_off:]``."""
    M, C, G, X, J, Jd, q, qd = ws.M, ws.C, ws.G, ws.X, ws.J, ws.Jdot, ws.q, ws.qd
    z = rows.shape[0]
    for i in range(dof):
        q[i] = y[q_off + i]
        qd[i] = y[qd_off + i]
        G[i] = Gp[i]
        for k in range(dof):
            M[i, k] = Mu[i, k] if k >= i else Mu[k, i]
            C[i, k] = Cp[i, k]
    for j in range(z):
        r = rows[j]
        X[j] = X3[r]
        for i in range(dof):
            J[j, i] = J6[r, i]
            Jd[j, i] = Jd6[r, i]


# layout of the packed constants of spatial_rhs (see pack_constants): _I_SCRATCH holds the
# floats of the kernel's scratch in `work` (the manipulability scratch follows), _I_INDEX the
# start in iconst of the run's flat KernelIndex (bilateral.sim.layout.flat_kernel_index)
_I_N, _I_M, _I_Z, _I_SHAPING, _I_SUB, _I_FWD, _I_BWD, _I_ENV, _I_SCRATCH, _I_INDEX, _I_OFFSETS = range(11)
_N_SEGMENTS = 15  # lB, lsigma, rB, rsigma, phi, Q, cvec, fwd, bwd, env, op0, op1, op2, (b, sub_gain), ctrl


def pack_constants(plan):
    """The plan's arrays and codes that :func:`spatial_rhs` reads, packed into one float and
    one integer array: ``(fconst, iconst)``. Two arrays cross the Python/compiled boundary
    per call instead of twenty-three. ``iconst`` ends with the run's layouts
    (:func:`bilateral.sim.layout.flat_kernel_index`)."""
    ops = plan.ops
    segments = [plan.lB, plan.lsigma, plan.rB, plan.rsigma, plan.phi, np.ravel(plan.Q), plan.cvec, plan.fwd_params,
                plan.bwd_params, plan.env_params, ops[0], ops[1], ops[2], np.array([plan.b, plan.sub_gain]), plan.ctrl]
    offsets = np.concatenate([[0], np.cumsum([len(x) for x in segments])])
    fconst = np.ascontiguousarray(np.concatenate([np.asarray(x, dtype=float).ravel() for x in segments]))
    n, m, z = plan.n, plan.m, plan.z
    head = [n, m, z, plan.shaping_code, plan.sub_code, plan.fwd_code, plan.bwd_code, plan.env_code,
            scratch_size(n, m, z)]
    rest = list(offsets) + list(plan.task_rows)
    head.append(len(head) + 1 + len(rest))  # _I_INDEX
    iconst = np.concatenate([np.array(head + rest, dtype=np.int64), flat_kernel_index(n, m, z)])
    return fconst, iconst


# no reference counting, as in the planar step loop (bilateral.sim.kernel._advance_loop): the
# views spatial_rhs makes of `work` and `iconst` (the scratch, the KernelIndex) live no longer
# than the call, and counting their references took half of its compiled time (~2.5 us)
@njit(cache=True, error_model="numpy", _nrt=False)
def spatial_rhs(t, y, dy, nstep, store, lMu, lCp, lGp, lX3, lJ6, lJd6, rMu, rCp, rGp, rX3, rJ6, rJd6,
                t_grid, hist_val, hist_der, fconst, iconst, work, aux, y_base, coef, y_next):
    """Right-hand side at ``(t, y)`` from both robots' Pinocchio buffers (see
    :meth:`bilateral.robots.urdf.UrdfChain.raw_terms`) and the plan's constants packed by
    :func:`pack_constants`. Writes ``dy`` and ``aux`` as
    :func:`bilateral.sim.kernel.closed_loop_rhs`, then the next RK4 stage's state
    ``y_next = y_base + coef dy`` (skipped when ``coef = 0``). ``work`` holds
    :func:`workspace_size` floats followed by the manipulability scratch. Returns the
    penetration rate ``-n . Xdot_r`` [m/s] of the wall (0 without one)."""
    n = iconst[_I_N]
    m = iconst[_I_M]
    z = iconst[_I_Z]
    o = iconst[_I_OFFSETS:_I_OFFSETS + _N_SEGMENTS + 1]
    rows = iconst[_I_OFFSETS + _N_SEGMENTS + 1:_I_OFFSETS + _N_SEGMENTS + 1 + z]
    lB = fconst[o[0]:o[1]]
    lsigma = fconst[o[1]:o[2]]
    rB = fconst[o[2]:o[3]]
    rsigma = fconst[o[3]:o[4]]
    phi = fconst[o[4]:o[5]]
    Q = fconst[o[5]:o[6]].reshape((m, m))
    cvec = fconst[o[6]:o[7]]
    fwd_params = fconst[o[7]:o[8]]
    bwd_params = fconst[o[8]:o[9]]
    env_params = fconst[o[9]:o[10]]
    ops = (fconst[o[10]:o[11]], fconst[o[11]:o[12]], fconst[o[12]:o[13]])
    b = fconst[o[13]]
    sub_gain = fconst[o[13] + 1]
    ctrl = fconst[o[14]:o[15]]
    env_code = iconst[_I_ENV]
    at = kernel_index_view(iconst[iconst[_I_INDEX]:])
    local, remote, shared = scratch_views(work, at)
    mwork = work[iconst[_I_SCRATCH]:]
    so = at.state
    load_terms(lMu, lCp, lGp, lX3, lJ6, lJd6, rows, so[StateSlot.local_q], so[StateSlot.local_qd], n, y, local)
    load_terms(rMu, rCp, rGp, rX3, rJ6, rJd6, rows, so[StateSlot.remote_q], so[StateSlot.remote_qd], m, y, remote)
    if iconst[_I_SUB] == 1:
        spatial_manipulability_into(sub_gain, rJ6, rows, remote.grad, remote.hess, mwork)
    else:
        # the quadratic family reads neither the geometry nor J: remote.J fills both places
        cost_gradient_hessian_into(0, Q, cvec, sub_gain, remote.J, remote.q, remote.J, remote.grad, remote.hess,
                                   remote.cost_work)
    K.coupled_rhs(t, y, dy, nstep, store, t_grid, hist_val, hist_der, lB, lsigma, rB, rsigma, phi,
                  iconst[_I_SHAPING], b, ctrl, iconst[_I_FWD], fwd_params, iconst[_I_BWD], bwd_params, ops, env_code,
                  env_params, local, remote, shared, aux, at)
    if coef != 0.0:
        for a in range(y.shape[0]):
            y_next[a] = y_base[a] + coef * dy[a]
    pend = 0.0
    if env_code == 1:
        rXd = remote.Xdot
        for j in range(z):
            pend -= env_params[1 + j] * rXd[j]
    return pend


def tree_terms_size(dof: int) -> int:
    """Floats of one robot's block in the terms buffer of :func:`tree_rhs`: ``M``, ``C``
    (``dof^2`` each), ``g`` (``dof``), ``X3`` (3), ``J6``, ``Jd6`` (``6 dof`` each) and the
    scratch of :func:`bilateral.robots.tree_dynamics.tree_terms_into`."""
    return 2 * dof * dof + 13 * dof + 3 + tree_work_size(dof)


@njit(cache=True, error_model="numpy", _nrt=False)
def _robot_terms(tf, ti, y, q_off, qd_off, buf):
    """One robot's rigid-body terms at its joint state in ``y`` into its block ``buf`` of the
    terms buffer (:func:`tree_terms_size`); returns the views ``(M, C, g, X3, J6, Jd6)``."""
    d = ti[0]
    M = buf[0:d * d].reshape((d, d))
    C = buf[d * d:2 * d * d].reshape((d, d))
    o = 2 * d * d
    G = buf[o:o + d]
    X3 = buf[o + d:o + d + 3]
    o += d + 3
    J6 = buf[o:o + 6 * d].reshape((6, d))
    Jd6 = buf[o + 6 * d:o + 12 * d].reshape((6, d))
    o += 12 * d
    tree_terms_into(tf, ti, y[q_off:q_off + d], y[qd_off:qd_off + d], M, C, G, X3, J6, Jd6, buf[o:])
    return M, C, G, X3, J6, Jd6


@njit(cache=True, error_model="numpy", _nrt=False)
def tree_rhs(t, y, dy, nstep, store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der, fconst, iconst,
             work, aux, y_base, coef, y_next):
    """:func:`spatial_rhs` with both robots' terms computed in compiled code from their packed
    trees (:func:`bilateral.robots.tree_dynamics.pack_tree`) into the blocks ``lterms``,
    ``rterms`` (:func:`tree_terms_size` floats each): one call per right-hand side, no
    Pinocchio."""
    at = kernel_index_view(iconst[iconst[_I_INDEX]:])
    so = at.state
    lM, lC, lG, lX3, lJ6, lJd6 = _robot_terms(ltf, lti, y, so[StateSlot.local_q], so[StateSlot.local_qd], lterms)
    rM, rC, rG, rX3, rJ6, rJd6 = _robot_terms(rtf, rti, y, so[StateSlot.remote_q], so[StateSlot.remote_qd], rterms)
    return spatial_rhs(t, y, dy, nstep, store, lM, lC, lG, lX3, lJ6, lJd6, rM, rC, rG, rX3, rJ6, rJd6, t_grid,
                       hist_val, hist_der, fconst, iconst, work, aux, y_base, coef, y_next)


@njit(cache=True, error_model="numpy", _nrt=False)
def spatial_stiff_terms(work, iconst, fconst, mats_l, mats_r):
    """After a :func:`spatial_rhs`, the stiff part of both robots
    (:func:`bilateral.sim.rosenbrock.stiff_terms_into`) into ``mats_*[0:3]`` (``M, D, K``),
    and V1, V3 (eqs. 15, 17) into the outputs; returns the wall's penetration rate [m/s]."""
    o = iconst[_I_OFFSETS:_I_OFFSETS + _N_SEGMENTS + 1]
    at = kernel_index_view(iconst[iconst[_I_INDEX]:])
    local, remote, shared = scratch_views(work, at)
    env_params = fconst[o[9]:o[10]]
    wall = False
    if iconst[_I_ENV] == 1:
        for j in range(shared.F_env.shape[0]):
            if shared.F_env[j] != 0.0:
                wall = True
    R.stiff_terms_into(local, fconst[o[0]:o[1]], fconst[o[1]:o[2]], False, env_params, mats_l[0], mats_l[1],
                       mats_l[2])
    R.stiff_terms_into(remote, fconst[o[2]:o[3]], fconst[o[3]:o[4]], wall, env_params, mats_r[0], mats_r[1],
                       mats_r[2])
    rate = 0.0
    if iconst[_I_ENV] == 1:
        for j in range(remote.Xdot.shape[0]):
            rate -= env_params[1 + j] * remote.Xdot[j]
    return rate


@njit(cache=True, error_model="numpy", _nrt=False)
def spatial_lyapunov(work, iconst, fconst, aux, t, y, nstep, t_grid, hist_val, hist_der):
    """V1 and V3 (eqs. 15, 17) and the observed energies
    (:func:`bilateral.sim.kernel.observed_energies_into`) into ``aux`` from the scratch of the
    last :func:`spatial_rhs` at ``(t, y)``, a row between grid times."""
    o = iconst[_I_OFFSETS:_I_OFFSETS + _N_SEGMENTS + 1]
    at = kernel_index_view(iconst[iconst[_I_INDEX]:])
    local, remote, shared = scratch_views(work, at)
    K.lyapunov_v1_v3_into(local, remote, fconst[o[4]:o[5]], iconst[_I_SHAPING], fconst[o[13]], aux, at)
    K.observed_energies_into(t, y, nstep, t_grid, hist_val, hist_der, aux[at.aux[AuxSlot.d_forward]],
                             aux[at.aux[AuxSlot.d_backward]], shared.delayed_position, aux, at)


@njit(cache=True, error_model="numpy")
def spatial_stage(i, h, f, y, u, ys, iconst, mats_l, mats_r, small):
    """Stage ``i`` of ROS34PW2 (:mod:`bilateral.sim.rosenbrock`) after its right-hand side
    ``f``: ``u[i]`` from the stage system (:func:`bilateral.sim.rosenbrock.solve_stage`; at
    ``i = 0`` the iteration matrices ``mats_*[3]`` are factored first, into ``mats_*[4]``),
    then the argument ``ys`` of the next stage, or the new state when ``i`` is the last.
    Returns False when an iteration matrix is not positive definite. The layouts come from
    the packed ``iconst`` (a flat array crosses the boundary faster than the KernelIndex)."""
    at = kernel_index_view(iconst[iconst[_I_INDEX]:])
    n = mats_l.shape[1]
    m = mats_r.shape[1]
    hg = h * R.GAMMA
    if i == 0 and not (R.factor_iteration_matrix(hg, mats_l[0], mats_l[1], mats_l[2], mats_l[3], mats_l[4])
                       and R.factor_iteration_matrix(hg, mats_r[0], mats_r[1], mats_r[2], mats_r[3], mats_r[4])):
        return False
    ny = y.shape[0]
    r = small[4, :ny]
    for a in range(ny):
        v = f[a]
        for j in range(i):
            v += R.CC[i, j] / h * u[j, a]
        r[a] = v
    R.solve_stage(hg, r, u[i], at, mats_l[0], mats_l[2], mats_l[4], mats_r[0], mats_r[2], mats_r[4], small[0, :n],
                  small[1, :n], small[2, :m], small[3, :m])
    for a in range(ny):
        v = y[a]
        for j in range(i + 1):
            v += (R.A[i + 1, j] if i + 1 < R.STAGES else R.MW[j]) * u[j, a]
        ys[a] = v
    return True


@njit(cache=True, error_model="numpy")
def spatial_error_norm(u, y0, y1, rtol, atol, iconst, err):
    """:func:`bilateral.sim.rosenbrock.error_norm` of the step's embedded error estimate from
    the stages ``u``, with the layouts from the packed ``iconst``."""
    at = kernel_index_view(iconst[iconst[_I_INDEX]:])
    for a in range(y0.shape[0]):
        e = 0.0
        for i in range(R.STAGES):
            e += R.EW[i] * u[i, a]
        err[a] = e
    return R.error_norm(err, y0, y1, rtol, atol, at, iconst[_I_N], iconst[_I_M])


class _Loop:
    """The buffers and constants of one run over a :class:`bilateral.sim.plan.Plan` of URDF
    robots (the compiled loops' arguments that do not change during the run), and one
    right-hand side from Python (:meth:`rhs`, for measurements and tests)."""

    def __init__(self, plan, local, remote):
        self.p = plan
        # both robots' rigid-body terms in compiled code (bilateral.robots.tree_dynamics), each
        # with its own block of one buffer: the robots may share one model, never their buffers
        self.trees = (*pack_tree(local.kinematic_tree()), *pack_tree(remote.kinematic_tree()))
        n, m, z = plan.n, plan.m, plan.z
        self.terms = (np.zeros(tree_terms_size(n)), np.zeros(tree_terms_size(m)))
        N = plan.t_grid.shape[0] - 1
        self.hist_val = np.zeros((N + 1, HISTORY.size(n, m, z)))
        self.hist_der = np.zeros((N + 1, HISTORY.size(n, m, z)))
        self.work = np.zeros(scratch_size(n, m, z) + spatial_manipulability_work_size(m, z))
        self.aux = np.zeros(AUX.size(n, m, z))
        self.nfev = 0
        fconst, iconst = pack_constants(plan)
        # the arguments of tree_rhs that do not change during a run, in its order
        self.constants = (plan.t_grid, self.hist_val, self.hist_der, fconst, iconst, self.work, self.aux)

    def rhs(self, t, y, dy, i, store):
        """One right-hand side (see :func:`tree_rhs`); returns the penetration rate."""
        self.nfev += 1
        return tree_rhs(t, y, dy, i, store, *self.trees, *self.terms, *self.constants, y, 0.0, dy)


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _loop_layout(iconst, work):
    """What a step loop reads from the packed layouts: ``(at, lX, rX, n, m, env_code, y_qdl,
    y_qdr, pen_col)`` -- the KernelIndex, the views of both end-effector positions in
    ``work``, the joint counts, the environment code, the offsets of the joint rates in the
    state and of the penetration in the outputs."""
    at = kernel_index_view(iconst[iconst[_I_INDEX]:])
    local, remote, _ = scratch_views(work, at)
    so = at.state
    return (at, local.X, remote.X, iconst[_I_N], iconst[_I_M], iconst[_I_ENV], so[StateSlot.local_qd],
            so[StateSlot.remote_qd], at.aux[AuxSlot.penetration])


@njit(cache=True, error_model="numpy", _nrt=False)
def _rk4_step(t, h, y, k1, i, out, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der, fconst, iconst,
              work, aux, vec):
    """Classical RK4 from ``(t, y)`` with stage 1 ``k1`` given, into ``out``; each stage's
    state is formed inside the previous stage's :func:`tree_rhs`. Returns whether the new
    state is finite."""
    k2, k3, k4, ys, ys2 = vec[0], vec[1], vec[2], vec[3], vec[4]
    for a in range(y.shape[0]):
        ys[a] = y[a] + 0.5 * h * k1[a]
    no_store = np.bool_(False)
    tree_rhs(t + 0.5 * h, ys, k2, i, no_store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der, fconst,
             iconst, work, aux, y, 0.5 * h, ys2)
    tree_rhs(t + 0.5 * h, ys2, k3, i, no_store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der,
             fconst, iconst, work, aux, y, h, ys)
    tree_rhs(t + h, ys, k4, i, no_store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der, fconst,
             iconst, work, aux, ys, 0.0, k4)
    ok = True
    for a in range(y.shape[0]):
        v = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])
        out[a] = v
        if not math.isfinite(v):
            ok = False
    return ok


@njit(cache=True, error_model="numpy", _nrt=False)
def spatial_rk4_loop(start, stop, y, k1, fctl, ictl, t_grid, hist_val, hist_der, rec_idx, out, ltf, lti, rtf, rti,
                     lterms, rterms, fconst, iconst, work, aux, vec, vbuf, rate_limit, dmax_fwd, dmax_bwd):
    """Classical RK4 over the grid steps ``start .. stop - 1`` of a plan of URDF robots,
    compiled: the algorithm of :func:`bilateral.sim.kernel.advance` (rows at the recorded grid
    indices, contact onset/release located by the Hermite root of the penetration and the
    step split there, divergence statuses) with :func:`tree_rhs` as the right-hand side.
    ``k1`` holds stage 1 at ``(t_grid[start], y)``, stored in the history, ``fctl[0]`` the
    wall's penetration rate there; ``ictl = [rows recorded, contact events, right-hand
    sides]``. The row at the last grid index is recorded when ``stop`` is it. Returns
    ``(status, grid index)``: ``STATUS_RUNNING`` at ``stop`` before the end."""
    at, lX, rX, n, m, env_code, y_qdl, y_qdr, pen_col = _loop_layout(iconst, work)
    ny = y.shape[0]
    N = t_grid.shape[0] - 1
    nrec = rec_idx.shape[0]
    y_new, k1_new, y_mid, k1_mid = vec[5], vec[6], vec[7], vec[8]
    rec_ptr, events, nfev = ictl[0], ictl[1], ictl[2]
    pend = fctl[0]
    store = np.bool_(True)
    no_store = np.bool_(False)
    status = K.STATUS_RUNNING
    where = stop
    for i in range(start, stop + 1):
        t = t_grid[i]
        if i == stop:
            if stop == N:
                if rec_ptr < nrec and rec_idx[rec_ptr] == i:
                    K.record_row(t, i, y, out[rec_ptr], aux, lX, rX, hist_val, hist_der, t_grid, dmax_fwd, dmax_bwd,
                                 at, vbuf)
                    rec_ptr += 1
                status = K.STATUS_FINISHED
            break
        if rec_ptr < nrec and rec_idx[rec_ptr] == i:
            K.record_row(t, i, y, out[rec_ptr], aux, lX, rX, hist_val, hist_der, t_grid, dmax_fwd, dmax_bwd, at, vbuf)
            rec_ptr += 1
        h = t_grid[i + 1] - t
        pen0 = aux[pen_col]
        pend0 = pend
        ok = _rk4_step(t, h, y, k1, i, y_new, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der, fconst,
                       iconst, work, aux, vec)
        nfev += 3
        if not ok:
            status, where = K.STATUS_NONFINITE, i + 1
            break
        # stage 1 of the next step (stores the history at i + 1 and gives the penetration there)
        pend = tree_rhs(t + h, y_new, k1_new, i + 1, store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val,
                        hist_der, fconst, iconst, work, aux, y_new, 0.0, k1_new)
        nfev += 1
        if env_code == 1:
            pen1 = aux[pen_col]
            if (pen0 > 0.0) != (pen1 > 0.0):
                # contact onset/release inside the step: split it there, as the planar kernel does
                theta = K.hermite_root(pen0, pend0 * h, pen1, pend * h)
                if 1e-9 < theta < 1.0 - 1e-9:
                    h1 = theta * h
                    _rk4_step(t, h1, y, k1, i, y_mid, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der,
                              fconst, iconst, work, aux, vec)
                    tree_rhs(t + h1, y_mid, k1_mid, i, no_store, ltf, lti, rtf, rti, lterms, rterms, t_grid,
                             hist_val, hist_der, fconst, iconst, work, aux, y_mid, 0.0, k1_mid)
                    ok = _rk4_step(t + h1, h - h1, y_mid, k1_mid, i, y_new, ltf, lti, rtf, rti, lterms, rterms,
                                   t_grid, hist_val, hist_der, fconst, iconst, work, aux, vec)
                    nfev += 7
                    if not ok:
                        status, where = K.STATUS_NONFINITE, i + 1
                        break
                    pend = tree_rhs(t + h, y_new, k1_new, i + 1, store, ltf, lti, rtf, rti, lterms, rterms, t_grid,
                                    hist_val, hist_der, fconst, iconst, work, aux, y_new, 0.0, k1_new)
                    nfev += 1
                    events += 1
        for a in range(ny):
            y[a] = y_new[a]
            k1[a] = k1_new[a]
        if K.divergence_status(y, y_qdl, n, y_qdr, m, rate_limit) == K.STATUS_EXPLODED:
            status, where = K.STATUS_EXPLODED, i + 1
            break
    fctl[0] = pend
    ictl[0] = rec_ptr
    ictl[1] = events
    ictl[2] = nfev
    return status, where


@njit(cache=True, error_model="numpy", _nrt=False)
def spatial_adaptive_loop(y, fctl, ictl, t_grid, hist_val, hist_der, rec_t, out, knots, t_pause, ltf, lti, rtf, rti,
                          lterms, rterms, fconst, iconst, work, aux, aux1, vec, u, cur_l, cur_r, nxt_l, nxt_r, small,
                          vbuf, rtol, atol, max_step, rate_limit, dmax_fwd, dmax_bwd):
    """The adaptive ROS34PW2 step loop over a plan of URDF robots, compiled: the algorithm of
    :func:`bilateral.sim.rosenbrock.adaptive_loop` (stages, step control, knots, contact
    events, dense outputs, pauses and growth of the history with the same ``fctl``/``ictl``
    counters), with :func:`tree_rhs` as the right-hand side and the stage, error and
    Lyapunov helpers of this module. Returns the kernel's status; a call that continues a
    run goes on bit for bit as one call would."""
    at, lX, rX, n, m, env_code, y_qdl, y_qdr, pen_col = _loop_layout(iconst, work)
    z = iconst[_I_Z]
    ny = y.shape[0]
    na = aux.shape[0]
    f0, f1, fs, ys, err, y1, yo, xcopy = vec[0], vec[1], vec[2], vec[3], vec[4], vec[5], vec[6], vec[7]
    lX1 = xcopy[0:z]
    rX1 = xcopy[z:2 * z]
    nrec = rec_t.shape[0]
    T = knots[knots.shape[0] - 1]
    tol_t = 1e-12 * max(1.0, abs(T))
    cap = t_grid.shape[0]
    t = fctl[0]
    h = fctl[1]
    nstep, rec_ptr, kp, events, nfev, accepted, rejected = (ictl[0], ictl[1], ictl[2], ictl[3], ictl[4], ictl[5],
                                                            ictl[6])
    store = np.bool_(True)
    no_store = np.bool_(False)
    # stage 1 at (t, y), stored in the history at nstep (again, on a call that continues a run)
    t_grid[nstep] = t
    tree_rhs(t, y, f0, nstep, store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der, fconst, iconst,
             work, aux, y, 0.0, f0)
    nfev += 1
    pend0 = spatial_stiff_terms(work, iconst, fconst, cur_l, cur_r)
    pen0 = aux[pen_col]
    inside = ictl[7] != 0 if ictl[7] >= 0 else pen0 > 0.0  # the contact regime (-1: not yet known)
    while rec_ptr < nrec and rec_t[rec_ptr] <= t + tol_t:
        K.record_row(t, nstep, y, out[rec_ptr], aux, lX, rX, hist_val, hist_der, t_grid, dmax_fwd, dmax_bwd, at,
                     vbuf)
        rec_ptr += 1
    status = K.divergence_status(y, y_qdl, n, y_qdr, m, rate_limit)
    if status == K.STATUS_RUNNING and not R._finite(f0):
        status = K.STATUS_NONFINITE
    split = False
    after_reject = False
    tiny_run = 0  # attempts with a tiny step since the step was last normal (counted within one call)
    while status == K.STATUS_RUNNING:
        if t >= T - tol_t:
            status = K.STATUS_FINISHED
            break
        if t >= t_pause:
            break
        if nstep + 1 >= cap:
            status = K.STATUS_NEEDS_ROOM
            break
        kp, h, wanted, land, tiny_run, too_small = R.step_to_try(t, h, max_step, knots, kp, tol_t, tiny_run)
        if too_small or tiny_run > R.MAX_TINY_STEPS:
            status = K.STATUS_STEP_TOO_SMALL
            break
        if not spatial_stage(0, h, f0, y, u, ys, iconst, cur_l, cur_r, small):
            h *= R.SHRINK_MIN
            rejected += 1
            after_reject = True
            continue
        for i in range(1, R.STAGES):
            tree_rhs(t + R.C[i] * h, ys, fs, nstep, no_store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val,
                     hist_der, fconst, iconst, work, aux, ys, 0.0, fs)
            nfev += 1
            spatial_stage(i, h, fs, y, u, ys if i + 1 < R.STAGES else y1, iconst, cur_l, cur_r, small)
        en = spatial_error_norm(u, y, y1, rtol, atol, iconst, err)
        if not en <= 1.0:  # also NaN: a stage left the finite numbers
            h = R.retry_step(h, en)
            rejected += 1
            after_reject = True
            continue
        t1 = knots[kp] if land else t + h
        t_grid[nstep + 1] = t1
        pend1 = tree_rhs(t1, y1, f1, nstep + 1, store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val, hist_der,
                         fconst, iconst, work, aux, y1, 0.0, f1)
        nfev += 1
        if env_code == 1 and not split:
            # contact onset or release inside the step: retake it up to the located root
            pen1 = aux[pen_col]
            if (pen1 > 0.0) != inside and (pen0 > 0.0) == inside:
                theta = K.hermite_root(pen0, pend0 * h, pen1, pend1 * h)
                if 1e-9 < theta < 1.0 - 1e-9:
                    h *= theta
                    split = True
                    continue
        health = K.divergence_status(y1, y_qdl, n, y_qdr, m, rate_limit)
        if health == K.STATUS_RUNNING and not R._finite(f1):
            health = K.STATUS_NONFINITE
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
            inside = aux[pen_col] > 0.0
        # what the next step needs from the scratch at (t1, y1), before the rows overwrite it
        pend0 = spatial_stiff_terms(work, iconst, fconst, nxt_l, nxt_r)
        pen0 = aux[pen_col]
        for a in range(na):
            aux1[a] = aux[a]
        for j in range(z):
            lX1[j] = lX[j]
            rX1[j] = rX[j]
        # rows inside the step: the step's cubic Hermite interpolant, the right-hand side there
        hs = t1 - t
        while rec_ptr < nrec and rec_t[rec_ptr] < t1 - tol_t:
            tau = rec_t[rec_ptr]
            R.hermite_state(y, f0, y1, f1, (tau - t) / hs, hs, yo)
            tree_rhs(tau, yo, fs, nstep + 1, no_store, ltf, lti, rtf, rti, lterms, rterms, t_grid, hist_val,
                     hist_der, fconst, iconst, work, aux, yo, 0.0, fs)
            nfev += 1
            spatial_lyapunov(work, iconst, fconst, aux, tau, yo, nstep + 1, t_grid, hist_val, hist_der)
            K.record_row(tau, nstep + 1, yo, out[rec_ptr], aux, lX, rX, hist_val, hist_der, t_grid, dmax_fwd,
                         dmax_bwd, at, vbuf)
            rec_ptr += 1
        if rec_ptr < nrec and rec_t[rec_ptr] <= t1 + tol_t:
            K.record_row(t1, nstep + 1, y1, out[rec_ptr], aux1, lX1, rX1, hist_val, hist_der, t_grid, dmax_fwd,
                         dmax_bwd, at, vbuf)
            rec_ptr += 1
        h_next = R.next_step(en, hs, after_reject, land, split, wanted)
        for a in range(ny):
            y[a] = y1[a]
            f0[a] = f1[a]
        for k in range(3):  # M, D, K at the new state (the iteration matrices are refactored)
            for i in range(n):
                for c in range(n):
                    cur_l[k, i, c] = nxt_l[k, i, c]
            for i in range(m):
                for c in range(m):
                    cur_r[k, i, c] = nxt_r[k, i, c]
        t = t1
        h = h_next
        nstep += 1
        split = False
        after_reject = False
    R.save_counters(fctl, ictl, t, h, nstep, rec_ptr, kp, events, nfev, accepted, rejected, inside)
    return status


def run_spatial_adaptive_plan(plan, local, remote, out, bar=None, capacity: int | None = None, chunks: int = 50,
                              max_memory: int | None = None) -> tuple:
    """Integrate a plan of URDF robots with the adaptive method into the preallocated rows
    ``out`` (:func:`spatial_adaptive_loop`), in ``chunks`` pauses of simulated time for the
    progress ``bar`` (200 units); the step history starts with room for ``capacity`` steps
    (default one per output interval) and doubles when full, up to ``max_memory`` bytes
    (default :func:`bilateral.sim.budget.default_memory_limit`). The first call in a process
    compiles the loop (or loads it from the disk cache) before the clock starts, with the
    ``bar`` saying so. Returns ``(status, steps, rows_recorded, contact_events, seconds, nfev,
    rejected, t_end, last_step, compile_seconds)`` with the kernel's status codes."""
    from bilateral.sim import budget

    loop = _Loop(plan, local, remote)
    n, m, z, ny = plan.n, plan.m, plan.z, plan.y0.shape[0]
    T = float(plan.knots[-1])
    cols = HISTORY.size(n, m, z)
    cap = capacity if capacity is not None else max(1024, plan.record_times.shape[0] + 16)
    t_grid, hist_val, hist_der = np.zeros(cap), np.zeros((cap, cols)), np.zeros((cap, cols))
    y = plan.y0.copy()
    fctl = np.array([0.0, min(1e-3, plan.max_step, T)])
    ictl = np.zeros(8, dtype=np.int64)
    ictl[7] = -1
    ltf, lti, rtf, rti = loop.trees
    fconst, iconst = loop.constants[3], loop.constants[4]
    buffers = (loop.work, loop.aux, np.zeros(loop.aux.shape[0]), np.zeros((8, ny)), np.zeros((R.STAGES, ny)),
               np.zeros((5, n, n)), np.zeros((5, m, m)), np.zeros((5, n, n)), np.zeros((5, m, m)),
               np.zeros((5, max(n, m, ny))), np.zeros(2))
    limit = budget.default_memory_limit() if max_memory is None else max_memory
    def advance(t_grid, hist_val, hist_der, pause, y=y, fctl=fctl, ictl=ictl, out=out):
        return spatial_adaptive_loop(y, fctl, ictl, t_grid, hist_val, hist_der, plan.record_times, out, plan.knots,
                                     pause, ltf, lti, rtf, rti, *loop.terms, fconst, iconst, *buffers, plan.rtol,
                                     plan.atol, plan.max_step, plan.rate_limit, plan.dmax_fwd, plan.dmax_bwd)

    compile_seconds = 0.0
    if not spatial_adaptive_loop.signatures:  # first call in this process: compile (or load from the disk cache)
        if bar is not None:
            bar.set_description("compiling (once)")
        tc = time.perf_counter()
        advance(t_grid.copy(), hist_val.copy(), hist_der.copy(), -1.0, y.copy(), fctl.copy(), ictl.copy(), out.copy())
        compile_seconds = time.perf_counter() - tc
        if bar is not None:
            bar.set_description("simulating")

    def progress(t):
        if bar is not None:
            bar.update(min(int(200 * t / T), 200) - bar.n)

    t0 = time.perf_counter()
    status, _ = R.run_in_pauses(advance, fctl, T, chunks, (t_grid, hist_val, hist_der), limit, progress)
    seconds = time.perf_counter() - t0
    _, rec_ptr, _, events, nfev, accepted, rejected, _ = (int(v) for v in ictl)
    return (status, accepted, rec_ptr, events, seconds, nfev, rejected, float(fctl[0]), float(fctl[1]),
            compile_seconds)


def run_spatial_plan(plan, local, remote, out, bar=None, chunks: int = 200) -> tuple:
    """Integrate a plan of URDF robots with RK4 into the preallocated rows ``out``
    (:func:`spatial_rk4_loop`, in ``chunks`` calls for the progress ``bar``, whose total is the
    number of grid steps).

    ``local`` and ``remote`` are :class:`bilateral.robots.urdf.UrdfChain` models (possibly the
    same object: the same URDF on both sides); each robot gets buffers of its own.

    The first call in a process compiles the loop (or loads it from the disk cache) before the
    clock starts, with the ``bar`` saying so. Returns ``(status, step_index, rows_recorded,
    contact_events, seconds, nfev, compile_seconds)`` with the kernel's status codes."""
    loop = _Loop(plan, local, remote)
    N = plan.t_grid.shape[0] - 1
    ny = plan.y0.shape[0]
    y, k1 = plan.y0.copy(), np.zeros(ny)
    t_grid, hist_val, hist_der, fconst, iconst, work, aux = loop.constants
    fctl = np.zeros(1)
    ictl = np.zeros(3, dtype=np.int64)
    vec, vbuf = np.zeros((9, ny)), np.zeros(2)
    chunk = max(1, -(-N // chunks))
    compile_seconds = 0.0
    if not spatial_rk4_loop.signatures:  # first call in this process: compile (or load from the disk cache)
        if bar is not None:
            bar.set_description("compiling (once)")
        tc = time.perf_counter()
        spatial_rk4_loop(0, 0, y.copy(), k1.copy(), fctl.copy(), ictl.copy(), t_grid, hist_val.copy(),
                         hist_der.copy(), plan.record_index, out.copy(), *loop.trees, *loop.terms, fconst, iconst,
                         work.copy(), aux.copy(), vec, vbuf, plan.rate_limit, plan.dmax_fwd, plan.dmax_bwd)
        compile_seconds = time.perf_counter() - tc
        if bar is not None:
            bar.set_description("simulating")
    t0 = time.perf_counter()
    fctl[0] = loop.rhs(t_grid[0], y, k1, 0, True)  # stage 1 of the first step, stored in the history
    ictl[2] = loop.nfev
    start, status, where = 0, K.STATUS_RUNNING, 0
    while status == K.STATUS_RUNNING:
        stop = min(N, start + chunk)
        status, where = spatial_rk4_loop(start, stop, y, k1, fctl, ictl, t_grid, hist_val, hist_der,
                                         plan.record_index, out, *loop.trees, *loop.terms, fconst, iconst, work, aux,
                                         vec, vbuf, plan.rate_limit, plan.dmax_fwd, plan.dmax_bwd)
        if bar is not None:
            bar.update(where - bar.n)
        start = stop
    return status, where, int(ictl[0]), int(ictl[1]), time.perf_counter() - t0, int(ictl[2]), compile_seconds


def seconds_per_rhs(plan, local, remote, repeats: int = 2000) -> float:
    """Measured cost of one right-hand side [s] (:func:`tree_rhs`: both robots' terms and the
    closed loop, one call from Python) at the plan's initial state."""
    loop = _Loop(plan, local, remote)
    y = plan.y0.copy()
    dy = np.empty_like(y)
    loop.rhs(0.0, y, dy, 0, True)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            loop.rhs(0.0, y, dy, 0, False)
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best
