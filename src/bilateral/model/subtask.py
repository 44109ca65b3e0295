"""Null-space sub-task of the redundant remote robot, eqs. (5) and (45).

Costs ``f(q)`` (registered by name) have exact gradient and Hessian:

* ``"quadratic"``: ``f = 1/2 q^T Q q + c^T q`` (the paper's ``f = 0.005 (q1 - 2 q2 + q3)^2``
  is ``Q = 0.01 [1,-2,1]^T [1,-2,1]``, ``c = 0``);
* ``"joint-centering"``: ``f = 1/2 sum_i w_i (q_i - center_i)^2`` (a quadratic);
* ``"manipulability"``: ``f = -gain sqrt(det(J J^T))`` (Yoshikawa's measure, to be maximised);
  planar chains via :func:`cost_gradient_hessian_into`, any serial revolute chain (2- or 3-D
  task space) from its 6-row frame Jacobian via :func:`spatial_manipulability_into`;
* ``"none"``: ``f = 0``.

``Psi = -grad f``; ``zeta = (I - J^+ J) Psi`` with ``J^+ = J^T (J J^T)^{-1}``; and the exact
``zetadot = Ndot Psi + N Psidot`` with ``Psidot = -hess f qd``,
``d(J^+)/dt = Jdot^T A^{-1} - J^T A^{-1} (Jdot J^T + J Jdot^T) A^{-1}``, ``A = J J^T``.

The functions here are the documented algorithms in plain Python, writing into the caller's
arrays (the ``_into`` forms take their scratch from the caller too), for the tests and
analysis; they cost tens of microseconds to a few milliseconds a call (7 joints), fine once
per analysis sample but not per time step. The simulation runs the same arithmetic, in the
same order, in the compiled core at every step: ``src/core/law/subtask.hpp`` (the costs,
:func:`null_space_velocity`, the Gauss-Jordan inverse of ``src/core/law/linear_algebra.hpp``)
and ``src/core/law/spatial_manipulability.hpp``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "SUBTASK_CODES",
    "cost_gradient_hessian",
    "cost_gradient_hessian_into",
    "null_space_terms",
    "null_space_velocity",
    "quadratic_cost_matrices",
    "small_inverse",
    "small_inverse_into",
    "spatial_manipulability",
    "spatial_manipulability_into",
    "spatial_manipulability_work_size",
]

SUBTASK_CODES = {"quadratic": 0, "joint-centering": 0, "none": 0, "manipulability": 1}


def small_inverse_into(A, out):
    """Inverse of a small square matrix by Gauss-Jordan with partial pivoting, into ``out``:
    ``A`` is destroyed (used as scratch). Returns the determinant (0.0 when singular;
    ``out`` is then undefined)."""
    z = A.shape[0]
    if z == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        if det == 0.0:
            return 0.0
        a00 = A[0, 0]
        out[0, 0] = A[1, 1] / det
        out[1, 1] = a00 / det
        out[0, 1] = -A[0, 1] / det
        out[1, 0] = -A[1, 0] / det
        return det
    for i in range(z):
        for j in range(z):
            out[i, j] = 1.0 if i == j else 0.0
    det = 1.0
    for col in range(z):
        piv = col
        for r in range(col + 1, z):
            if abs(A[r, col]) > abs(A[piv, col]):
                piv = r
        if A[piv, col] == 0.0:
            return 0.0
        if piv != col:
            det = -det
            for j in range(z):
                tmp = A[col, j]
                A[col, j] = A[piv, j]
                A[piv, j] = tmp
                tmp = out[col, j]
                out[col, j] = out[piv, j]
                out[piv, j] = tmp
        p = A[col, col]
        det *= p
        for j in range(z):
            A[col, j] /= p
            out[col, j] /= p
        for r in range(z):
            if r != col:
                f = A[r, col]
                if f != 0.0:
                    for j in range(z):
                        A[r, j] -= f * A[col, j]
                        out[r, j] -= f * out[col, j]
    return det


def small_inverse(A, out):
    """Inverse of a small square matrix (``A`` is kept). Returns the determinant (0.0 when
    singular; ``out`` is then undefined)."""
    return small_inverse_into(A.copy(), out)


def cost_gradient_hessian(code, Q, cvec, gain, geometry, q, J, grad, hess):
    """Gradient and Hessian of the sub-task cost ``f(q)``; see :func:`cost_gradient_hessian_into`."""
    return cost_gradient_hessian_into(code, Q, cvec, gain, geometry, q, J, grad, hess, np.empty(4 * q.shape[0] + 4))


def cost_gradient_hessian_into(code, Q, cvec, gain, geometry, q, J, grad, hess, work):
    """Gradient and Hessian of the sub-task cost ``f(q)``, into ``grad`` and ``hess``.

    Parameters
    ----------
    code : int
        0 quadratic ``1/2 q^T Q q + c^T q``; 1 manipulability ``-gain sqrt(det(J J^T))``.
    Q : (m, m) float array; cvec : (m,) float array
        Quadratic cost coefficients [1/rad^2], [1/rad].
    gain : float
        Manipulability weight [1/m^2].
    geometry : (4, m) float array
        Geometry of the planar chain, row 0 the link lengths [m] (manipulability only).
    q : (m,) float array
        Joint angles [rad].
    J : (2, m) float array
        End-effector Jacobian at ``q`` [m/rad].
    grad : (m,) float array, written; hess : (m, m) float array, written
    work : (>= 4m + 4,) float array
        Scratch space.

    Returns
    -------
    float
        ``f(q)``.

    Notes
    -----
    Manipulability ``w = sqrt(D)``, ``D = det(A)``, ``A = J J^T`` (2x2) so
    ``D = a00 a11 - a01^2``. For a planar chain with suffix sums
    ``S_a = sum_{b >= a} L_b (cos theta_b, sin theta_b)``:
    ``dJ/dq_k [:, i] = -S_{max(i,k)}`` and ``d2J/dq_k dq_l [:, i] = R S_{max(i,k,l)}`` with
    ``R (x, y) = (y, -x)``; the derivatives of ``A`` and ``D`` follow by the product rule.
    """
    m = q.shape[0]
    if code == 0:
        val = 0.0
        for i in range(m):
            acc = cvec[i]
            for j in range(m):
                acc += Q[i, j] * q[j]
                hess[i, j] = Q[i, j]
            grad[i] = acc
            val += q[i] * (0.5 * (acc - cvec[i]) + cvec[i])
        return val
    # suffix sums of the tip position
    sx = work[0:m + 1]
    sy = work[m + 1:2 * m + 2]
    dD = work[2 * m + 2:3 * m + 2]
    th = 0.0
    sx[m] = 0.0
    sy[m] = 0.0
    for a in range(m):
        th += q[a]
        work[3 * m + 2 + a] = th
    for a in range(m - 1, -1, -1):
        L = geometry[0, a]
        sx[a] = sx[a + 1] + L * math.cos(work[3 * m + 2 + a])
        sy[a] = sy[a + 1] + L * math.sin(work[3 * m + 2 + a])
    a00 = 0.0
    a01 = 0.0
    a11 = 0.0
    for i in range(m):
        a00 += J[0, i] * J[0, i]
        a01 += J[0, i] * J[1, i]
        a11 += J[1, i] * J[1, i]
    D = a00 * a11 - a01 * a01
    if D <= 0.0:
        for i in range(m):
            grad[i] = 0.0
            for j in range(m):
                hess[i, j] = 0.0
        return 0.0
    wv = math.sqrt(D)
    for k in range(m):
        # dA_k = dJ_k J^T + J dJ_k^T, dJ_k[:, i] = -S_{max(i,k)}
        d00 = 0.0
        d01 = 0.0
        d11 = 0.0
        for i in range(m):
            a = max(i, k)
            dx = -sx[a]
            dy = -sy[a]
            d00 += 2.0 * dx * J[0, i]
            d11 += 2.0 * dy * J[1, i]
            d01 += dx * J[1, i] + J[0, i] * dy
        dD[k] = d00 * a11 + a00 * d11 - 2.0 * a01 * d01
        grad[k] = -gain * dD[k] / (2.0 * wv)
    for k in range(m):
        for l in range(k, m):
            dk00 = 0.0
            dk01 = 0.0
            dk11 = 0.0
            dl00 = 0.0
            dl01 = 0.0
            dl11 = 0.0
            e00 = 0.0
            e01 = 0.0
            e11 = 0.0
            for i in range(m):
                ak = max(i, k)
                al = max(i, l)
                akl = max(ak, l)
                kx = -sx[ak]
                ky = -sy[ak]
                lx = -sx[al]
                ly = -sy[al]
                hx = sy[akl]
                hy = -sx[akl]
                jx = J[0, i]
                jy = J[1, i]
                dk00 += 2.0 * kx * jx
                dk11 += 2.0 * ky * jy
                dk01 += kx * jy + jx * ky
                dl00 += 2.0 * lx * jx
                dl11 += 2.0 * ly * jy
                dl01 += lx * jy + jx * ly
                # ddA = ddJ J^T + dJ_k dJ_l^T + dJ_l dJ_k^T + J ddJ^T
                e00 += 2.0 * hx * jx + 2.0 * kx * lx
                e11 += 2.0 * hy * jy + 2.0 * ky * ly
                e01 += hx * jy + kx * ly + lx * ky + jx * hy
            d2D = e00 * a11 + dk00 * dl11 + dl00 * dk11 + a00 * e11 - 2.0 * (dk01 * dl01 + a01 * e01)
            h = -gain * (d2D / (2.0 * wv) - dD[k] * dD[l] / (4.0 * wv * wv * wv))
            hess[k, l] = h
            hess[l, k] = h
    return -gain * wv


SINGULAR_DET = 1e-14  # m^4: det(J J^T) at or below this is treated as a singularity


def gram_inverse(J, A, Ai):
    """``Ai = (J J^T)^{-1}`` (``A`` is scratch, destroyed); returns ``det(J J^T)``."""
    z = J.shape[0]
    m = J.shape[1]
    for a in range(z):
        for b in range(z):
            acc = 0.0
            for i in range(m):
                acc += J[a, i] * J[b, i]
            A[a, b] = acc
    return small_inverse_into(A, Ai)


def null_space_terms(J, Jdot, psi, psid, qd, A, Ai, Jp, Jpd, Nmat, Nd, zeta, zetad, ste):
    """Null-space projector, ``zeta``, ``zetadot`` and the sub-task tracking error.

    Parameters
    ----------
    J, Jdot : (z, m) float arrays
        Jacobian [m/rad] and its time derivative [m/(rad s)].
    psi, psid : (m,) float arrays
        ``Psi = -grad f`` [rad/s] and ``Psidot = -hess f qd`` [rad/s^2].
    qd : (m,) float array
        Joint rates [rad/s].
    A, Ai : (z, z) scratch; Jp, Jpd : (m, z) scratch; Nmat, Nd : (m, m) written
        ``N = I - J^+ J`` and its time derivative.
    zeta, zetad : (m,) written
        ``zeta = N Psi`` (eq. 5) [rad/s] and its exact time derivative [rad/s^2].
    ste : (m,) written
        Sub-task tracking error ``N (qd - Psi)``, eq. (45) [rad/s].

    Returns
    -------
    float
        ``det(J J^T)`` [m^4]; 0.0 at a singularity, where ``zeta`` is set to zero.
    """
    z = J.shape[0]
    m = J.shape[1]
    det = gram_inverse(J, A, Ai)
    if det <= SINGULAR_DET:
        for i in range(m):
            zeta[i] = 0.0
            zetad[i] = 0.0
            ste[i] = 0.0
            for j in range(m):
                Nmat[i, j] = 1.0 if i == j else 0.0
                Nd[i, j] = 0.0
        return det
    # Jp = J^T Ai
    for i in range(m):
        for b in range(z):
            acc = 0.0
            for a in range(z):
                acc += J[a, i] * Ai[a, b]
            Jp[i, b] = acc
    # Ad = Jdot J^T + J Jdot^T  (stored in A), then T = Ai Ad Ai (stored in A via temp)
    for a in range(z):
        for b in range(z):
            acc = 0.0
            for i in range(m):
                acc += Jdot[a, i] * J[b, i] + J[a, i] * Jdot[b, i]
            A[a, b] = acc
    # Jpd = Jdot^T Ai - Jp Ad Ai
    for i in range(m):
        for b in range(z):
            acc = 0.0
            for a in range(z):
                acc += Jdot[a, i] * Ai[a, b]
                s = 0.0
                for c in range(z):
                    s += Jp[i, c] * A[c, a]
                acc -= s * Ai[a, b]
            Jpd[i, b] = acc
    for i in range(m):
        for j in range(m):
            acc = 0.0
            accd = 0.0
            for a in range(z):
                acc += Jp[i, a] * J[a, j]
                accd += Jpd[i, a] * J[a, j] + Jp[i, a] * Jdot[a, j]
            Nmat[i, j] = (1.0 if i == j else 0.0) - acc
            Nd[i, j] = -accd
    for i in range(m):
        acc = 0.0
        accd = 0.0
        e = 0.0
        for j in range(m):
            acc += Nmat[i, j] * psi[j]
            accd += Nd[i, j] * psi[j] + Nmat[i, j] * psid[j]
            e += Nmat[i, j] * (qd[j] - psi[j])
        zeta[i] = acc
        zetad[i] = accd
        ste[i] = e
    return det


def quadratic_cost_matrices(kind: str, m: int, params: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, c)`` of a quadratic-family cost named ``kind`` for an ``m``-joint robot."""
    if kind == "none":
        return np.zeros((m, m)), np.zeros(m)
    if kind == "quadratic":
        Q = np.asarray(params.get("Q", np.zeros((m, m))), dtype=float)
        c = np.asarray(params.get("c", np.zeros(m)), dtype=float)
        return Q, c
    if kind == "joint-centering":
        w = np.broadcast_to(np.asarray(params.get("weight", 1.0), dtype=float), (m,))
        center = np.broadcast_to(np.asarray(params.get("center", 0.0), dtype=float), (m,))
        return np.diag(w), -w * center
    raise ValueError(f"subtask kind {kind!r} is not a quadratic-family cost")


def null_space_velocity(J, Jdot, psi, psid, qd, A, Ai, work, zeta, zetad, ste):
    """``zeta``, ``zetadot`` and the STE by matrix-vector products (the compiled core's path).

    Same results as :func:`null_space_terms` without forming ``N`` or ``Ndot``:
    ``zeta = Psi - J^T u`` with ``u = A^{-1} J Psi``, ``A = J J^T``;
    ``zetadot = Psidot - Jdot^T u - J^T udot`` with
    ``udot = A^{-1} (Jdot Psi + J Psidot - (Jdot J^T + J Jdot^T) u)``;
    ``ste = w - J^T A^{-1} J w`` with ``w = qd - Psi`` (eq. 45).

    ``A``, ``Ai`` are (z, z) scratch and ``work`` has at least ``5 z + 2 m`` floats.
    Returns ``det(J J^T)`` [m^4]; 0.0 at a singularity (``zeta`` set to zero).
    """
    z = J.shape[0]
    m = J.shape[1]
    V, VD, VW, U, UW = 0, z, 2 * z, 3 * z, 4 * z  # offsets in work
    JTU, JDTU = 5 * z, 5 * z + m
    det = gram_inverse(J, A, Ai)
    if det <= SINGULAR_DET:
        for i in range(m):
            zeta[i] = 0.0
            zetad[i] = 0.0
            ste[i] = 0.0
        return det
    for a in range(z):
        v = 0.0
        vd = 0.0
        vw = 0.0
        for i in range(m):
            v += J[a, i] * psi[i]
            vd += Jdot[a, i] * psi[i] + J[a, i] * psid[i]
            vw += J[a, i] * (qd[i] - psi[i])
        work[V + a] = v
        work[VD + a] = vd
        work[VW + a] = vw
    for a in range(z):
        u = 0.0
        uw = 0.0
        for c in range(z):
            u += Ai[a, c] * work[V + c]
            uw += Ai[a, c] * work[VW + c]
        work[U + a] = u
        work[UW + a] = uw
    for i in range(m):
        jtu = 0.0
        jdtu = 0.0
        jtuw = 0.0
        for a in range(z):
            jtu += J[a, i] * work[U + a]
            jdtu += Jdot[a, i] * work[U + a]
            jtuw += J[a, i] * work[UW + a]
        work[JTU + i] = jtu
        work[JDTU + i] = jdtu
        zeta[i] = psi[i] - jtu
        ste[i] = qd[i] - psi[i] - jtuw
    # r = Jdot (J^T u) + J (Jdot^T u), stored in VW; udot = Ai (vd - r), stored in V
    for a in range(z):
        r = 0.0
        for i in range(m):
            r += Jdot[a, i] * work[JTU + i] + J[a, i] * work[JDTU + i]
        work[VW + a] = work[VD + a] - r
    for a in range(z):
        ud = 0.0
        for c in range(z):
            ud += Ai[a, c] * work[VW + c]
        work[V + a] = ud
    for i in range(m):
        jtud = 0.0
        for a in range(z):
            jtud += J[a, i] * work[V + a]
        zetad[i] = psid[i] - work[JDTU + i] - jtud
    return det


def spatial_manipulability_work_size(m: int, z: int = 3) -> int:
    """Floats of scratch :func:`spatial_manipulability_into` needs for an ``m``-joint chain:
    ``6 m^2 + 12 m + 18`` (the same for every task dimension ``z`` in {2, 3})."""
    return 6 * m * m + 12 * m + 18


def spatial_manipulability_into(gain, J6, rows, grad, hess, work):
    """Manipulability cost ``f = -gain sqrt(det(J J^T))`` of any serial revolute chain, with
    its exact gradient and Hessian, into ``grad`` and ``hess``.

    Parameters
    ----------
    gain : float
        Manipulability weight [1/m^z].
    J6 : (6, m) float array
        Frame Jacobian of the end-effector point in the world-aligned frame (Pinocchio's
        ``getFrameJacobian(..., LOCAL_WORLD_ALIGNED)``): rows 0-2 the linear velocity
        ``v_i = w_i x (p - o_i)`` [m/rad], rows 3-5 the angular velocity ``w_i`` (the world
        joint axis) [1/rad]. Every joint revolute, joints numbered base to tip (Pinocchio
        order: a joint's ancestors have lower indices; joints off the frame's support have
        zero columns and are handled exactly).
    rows : (z,) int64 array
        Distinct task rows, a subset of {0, 1, 2} with ``z`` = 2 or 3; ``J = J6[rows]``.
    grad : (m,) float array, written
        ``df/dq``.
    hess : (m, m) float array, written
        ``d2f/dq2`` (symmetric).
    work : (>= 6 m^2 + 12 m + 18,) float array
        Scratch space; see :func:`spatial_manipulability_work_size`.

    Returns
    -------
    float
        ``f(q) = -gain sqrt(D)``, ``D = det(J J^T)``. When ``D <= SINGULAR_DET`` (1e-14 m^4)
        the configuration is treated as singular: ``f = -gain sqrt(max(D, 0))`` is returned
        and ``grad`` and ``hess`` are set to zero (as :func:`null_space_terms` does with
        ``zeta``).

    Notes
    -----
    *Column derivatives.* With ``p`` the point, ``o_i`` and ``w_i`` joint ``i``'s origin and
    axis, ``dp/dq_k = v_k``, ``dw_i/dq_k = [k < i] w_k x w_i`` and
    ``do_i/dq_k = [k < i] w_k x (o_i - o_k)``. For ``k < i``, with ``r = p - o_i``,
    ``dv_i/dq_k = (w_k x w_i) x r + w_i x (w_k x r) = w_k x (w_i x r) = w_k x v_i`` (Jacobi
    identity); for ``k >= i`` only ``p`` moves and ``dv_i/dq_k = w_i x v_k``. Hence

        ``dv_i/dq_k = w_a x v_b``,  ``(a, b) = sorted(i, k)``,

    symmetric in ``(i, k)``. Differentiating again, ``T_ikl = d2v_i/dq_k dq_l`` is symmetric
    in ``(i, k)`` (from the line above) and in ``(k, l)`` (mixed partials), so fully
    symmetric; evaluating it with ``a <= b <= c`` the sorted indices, as
    ``d/dq_b (w_a x v_c)`` with ``dw_a/dq_b = 0`` (``b >= a``) and ``dv_c/dq_b = w_b x v_c``
    (``b <= c``):

        ``d2v_i/dq_k dq_l = w_a x (w_b x v_c)``,  ``(a, b, c) = sorted(i, k, l)``.

    (For a planar chain ``w = e_z`` and these reduce to the ``-S_max``, ``R S_max`` rules of
    :func:`cost_gradient_hessian_into`.)

    *Determinant.* Let ``V`` be the (3, m) linear part, ``E`` the (z, 3) row selector, so
    ``J = E V``, ``A = J J^T``, ``B = A^{-1}`` (adjugate / ``D``) and ``B3 = E^T B E`` (3x3,
    zero outside the task rows). With ``dV_k`` the (3, m) matrix of columns ``dv_i/dq_k``,
    ``M_k = dV_k V^T + V dV_k^T`` (so ``dA/dq_k = E M_k E^T``) and ``G_k = B3 M_k``:

        ``t_k = d(ln D)/dq_k = tr(B dA_k) = tr(G_k) = 2 sum_i dv_i/dq_k . P_i``,  ``P = B3 V``,
        ``df/dq_k = f t_k / 2``,
        ``dt_k/dq_l = tr(B d2A_kl) - tr(B dA_l B dA_k)
                    = 2 sum_i (T_ikl . P_i + (dv_i/dq_k)^T B3 (dv_i/dq_l)) - tr(G_l G_k)``,
        ``d2f/dq_k dq_l = f (t_k t_l / 4 + dt_k/dq_l / 2)``,

    from ``dD = D tr(A^{-1} dA)``, ``d(A^{-1}) = -A^{-1} dA A^{-1}`` and
    ``d2A_kl = d2J_kl J^T + dJ_k dJ_l^T + dJ_l dJ_k^T + J d2J_kl^T``. Cost ``O(m^3)``.
    """
    m = J6.shape[1]
    z = rows.shape[0]
    if J6.shape[0] != 6:
        raise ValueError("J6 must have 6 rows")
    if z < 2 or z > 3:
        raise ValueError("rows must have length 2 or 3")
    for a in range(z):
        if rows[a] < 0 or rows[a] > 2:
            raise ValueError("rows must be a subset of {0, 1, 2}")
        for b in range(a):
            if rows[a] == rows[b]:
                raise ValueError("rows must be distinct")
    if grad.shape[0] != m or hess.shape[0] != m or hess.shape[1] != m:
        raise ValueError("grad must be (m,) and hess (m, m)")
    if work.shape[0] < 6 * m * m + 12 * m + 18:
        raise ValueError("work is too small: needs 6 m^2 + 12 m + 18 floats")
    DV = 0  # dv_i/dq_k at DV + 3 (k m + i)
    BDV = 3 * m * m  # B3 dv_i/dq_k, same indexing
    P = 6 * m * m  # P_i = B3 v_i at P + 3 i
    G = P + 3 * m  # G_k (3x3, row-major) at G + 9 k
    AA = G + 9 * m  # A (z x z, row-major in 3x3 slots)
    B3 = AA + 9  # B3 (3x3, row-major)
    # A = J J^T
    for a in range(z):
        for b in range(z):
            acc = 0.0
            for i in range(m):
                acc += J6[rows[a], i] * J6[rows[b], i]
            work[AA + 3 * a + b] = acc
    # D and B = adj(A) / D, scattered into B3
    for c in range(9):
        work[B3 + c] = 0.0
    if z == 2:
        a00 = work[AA]
        a01 = work[AA + 1]
        a11 = work[AA + 4]
        D = a00 * a11 - a01 * a01
        if D > SINGULAR_DET:
            r0 = rows[0]
            r1 = rows[1]
            work[B3 + 3 * r0 + r0] = a11 / D
            work[B3 + 3 * r1 + r1] = a00 / D
            work[B3 + 3 * r0 + r1] = -a01 / D
            work[B3 + 3 * r1 + r0] = -a01 / D
    else:
        a00 = work[AA]
        a01 = work[AA + 1]
        a02 = work[AA + 2]
        a11 = work[AA + 4]
        a12 = work[AA + 5]
        a22 = work[AA + 8]
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        D = a00 * c00 + a01 * c01 + a02 * c02
        if D > SINGULAR_DET:
            cof = (c00, c01, c02, c01, c11, c12, c02, c12, c22)
            for a in range(3):
                for b in range(3):
                    work[B3 + 3 * rows[a] + rows[b]] = cof[3 * a + b] / D
    val = -gain * math.sqrt(max(D, 0.0))
    if not (D > SINGULAR_DET):
        for i in range(m):
            grad[i] = 0.0
            for j in range(m):
                hess[i, j] = 0.0
        return val
    # first derivatives of the linear columns, dv_i/dq_k = w_a x v_b, (a, b) = sorted(i, k)
    for k in range(m):
        for i in range(k, m):
            wx = J6[3, k]
            wy = J6[4, k]
            wz = J6[5, k]
            vx = J6[0, i]
            vy = J6[1, i]
            vz = J6[2, i]
            cx = wy * vz - wz * vy
            cy = wz * vx - wx * vz
            cz = wx * vy - wy * vx
            o1 = DV + 3 * (k * m + i)
            o2 = DV + 3 * (i * m + k)
            work[o1] = cx
            work[o1 + 1] = cy
            work[o1 + 2] = cz
            work[o2] = cx
            work[o2 + 1] = cy
            work[o2 + 2] = cz
    # B3 dv, P = B3 v
    for n in range(m * m):
        for a in range(3):
            acc = 0.0
            for b in range(3):
                acc += work[B3 + 3 * a + b] * work[DV + 3 * n + b]
            work[BDV + 3 * n + a] = acc
    for i in range(m):
        for a in range(3):
            acc = 0.0
            for b in range(3):
                acc += work[B3 + 3 * a + b] * J6[b, i]
            work[P + 3 * i + a] = acc
    # G_k = B3 M_k, M_k = dV_k V^T + V dV_k^T; t_k = tr(G_k); grad
    for k in range(m):
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for c in range(3):
                    mcb = 0.0
                    for i in range(m):
                        o = DV + 3 * (k * m + i)
                        mcb += work[o + c] * J6[b, i] + J6[c, i] * work[o + b]
                    acc += work[B3 + 3 * a + c] * mcb
                work[G + 9 * k + 3 * a + b] = acc
        grad[k] = 0.5 * val * (work[G + 9 * k] + work[G + 9 * k + 4] + work[G + 9 * k + 8])
    # Hessian
    for k in range(m):
        tk = work[G + 9 * k] + work[G + 9 * k + 4] + work[G + 9 * k + 8]
        for l in range(k, m):
            tl = work[G + 9 * l] + work[G + 9 * l + 4] + work[G + 9 * l + 8]
            s = 0.0
            for i in range(m):
                # sorted (i, k, l) with k <= l
                if i <= k:
                    ia, ib, ic = i, k, l
                elif i <= l:
                    ia, ib, ic = k, i, l
                else:
                    ia, ib, ic = k, l, i
                # u = w_b x v_c, T = w_a x u
                wx = J6[3, ib]
                wy = J6[4, ib]
                wz = J6[5, ib]
                ux = wy * J6[2, ic] - wz * J6[1, ic]
                uy = wz * J6[0, ic] - wx * J6[2, ic]
                uz = wx * J6[1, ic] - wy * J6[0, ic]
                wx = J6[3, ia]
                wy = J6[4, ia]
                wz = J6[5, ia]
                tx = wy * uz - wz * uy
                ty = wz * ux - wx * uz
                tz = wx * uy - wy * ux
                op = P + 3 * i
                s += tx * work[op] + ty * work[op + 1] + tz * work[op + 2]
                ok = DV + 3 * (k * m + i)
                ol = BDV + 3 * (l * m + i)
                s += work[ok] * work[ol] + work[ok + 1] * work[ol + 1] + work[ok + 2] * work[ol + 2]
            tr = 0.0
            for a in range(3):
                for b in range(3):
                    tr += work[G + 9 * l + 3 * a + b] * work[G + 9 * k + 3 * b + a]
            dt = 2.0 * s - tr
            h = val * (0.25 * tk * tl + 0.5 * dt)
            hess[k, l] = h
            hess[l, k] = h
    return val


def spatial_manipulability(gain, J6, rows):
    """``(f, grad, hess)`` of ``f = -gain sqrt(det(J J^T))``, ``J = J6[rows]``, for a serial
    revolute chain (allocating wrapper of :func:`spatial_manipulability_into`)."""
    J6 = np.ascontiguousarray(J6, dtype=np.float64)
    rows = np.ascontiguousarray(rows, dtype=np.int64)
    m = J6.shape[1]
    grad = np.empty(m)
    hess = np.empty((m, m))
    work = np.empty(spatial_manipulability_work_size(m, rows.shape[0]))
    f = spatial_manipulability_into(float(gain), J6, rows, grad, hess, work)
    return f, grad, hess
