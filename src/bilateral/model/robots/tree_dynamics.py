"""The rigid-body terms of eq. (1) for a revolute/prismatic tree: ``M(q)``, the
Christoffel-symbol Coriolis matrix ``C(q, qd)``, ``g(q)`` and the end-effector point with its
frame Jacobian and Jacobian time variation -- the terms the URDF path needs at every
right-hand side.

:func:`tree_terms_into` is the documented algorithm in plain Python (the tests compare it with
Pinocchio); the compiled core runs the same arithmetic in the same order at every step
(``src/core/model/tree.hpp``) and, batched over samples, as ``bilateral._core.tree_terms``
(bit-identical to :func:`tree_terms_into`), which :class:`TreeTerms` calls. Anything that
needs the terms at many states should call ``bilateral._core.tree_terms`` on all of them at
once rather than :func:`tree_terms_into` in a loop.

The tree is a :class:`bilateral.model.robots.kinematic_tree.KinematicTree` (joint frames with the
joint axis along their z, bodies with mass, centre of mass and rotational inertia), packed by
:func:`pack_tree` into one float and one integer array. Everything is computed in world
coordinates, body by body (``n`` up to a dozen joints, O(n^3) sums):

* placements ``R_i = R_p(i) R0_i Rz(q_i)``, ``p_i = p_p(i) + R_p(i) t_i`` (plus ``a_i q_i``
  for a prismatic joint), joint axes ``a_i = R_p(i) R0_i e_z``, body angular velocities
  ``w_i = w_p(i) + a_i qd_i`` (revolute) and joint-origin velocities ``v_i``;
* the point Jacobian of a point ``x`` of body ``b``: column ``j`` (an ancestor of ``b``) is
  ``a_j x (x - p_j)`` (revolute) or ``a_j`` (prismatic), the angular column ``a_j`` or 0; its
  time derivative uses ``da_j/dt = w_j x a_j``;
* ``M = sum_b m_b Jv_b^T Jv_b + Jw_b^T I_b Jw_b`` (``I_b`` the body's inertia about its centre
  of mass in world axes), ``g = -sum_b m_b Jv_b^T gravity`` (``M qdd + C qd + g = tau``, the
  sign of eq. 1's ``G``);
* ``C = sum_b m_b Jv_b^T dJv_b/dt + Jw_b^T I_b dJw_b/dt + Jw_b^T B_b Jw_b`` with
  ``B_b = (S(w_b) I_b - I_b S(w_b) - S(I_b w_b)) / 2`` (``S`` the cross-product matrix): the
  Christoffel-consistent factorisation (Echeandia & Wensing, "Numerical methods to compute the
  Coriolis matrix and Christoffel symbols for rigid-body systems", 2021), so ``Mdot = C + C^T``
  (Property 2) and ``C`` equals Pinocchio's ``computeCoriolisMatrix`` (tested to round-off;
  the common choice ``B = S(w) I`` also gives a skew ``Mdot - 2C`` but another matrix).

The outputs have the layout of :meth:`bilateral.model.robots.urdf.UrdfChain.raw_terms` (Pinocchio's
buffers): ``X3`` the point in the world [m], ``J6``/``Jd6`` the 6 x n frame Jacobian and its
time variation with the linear rows 0-2 and the angular rows 3-5, world aligned
(``LOCAL_WORLD_ALIGNED``).
"""

from __future__ import annotations

import math

import numpy as np

from bilateral import _core

__all__ = ["TREE_JOINT_FLOATS", "TreeTerms", "pack_tree", "tree_terms_into", "tree_work_size"]

#: floats per joint in the packed tree: placement rotation (9), translation (3), mass (1),
#: centre of mass (3), rotational inertia about it (9)
TREE_JOINT_FLOATS = 25
_R0, _T0, _MASS, _COM, _INERTIA = 0, 9, 12, 13, 16


def pack_tree(tree) -> tuple[np.ndarray, np.ndarray]:
    """A :class:`bilateral.model.robots.kinematic_tree.KinematicTree` as ``(tf, ti)`` for
    :func:`tree_terms_into`: ``tf`` the joints' constants (:data:`TREE_JOINT_FLOATS` each, SI
    units), then the end-effector offset [m] and gravity [m/s^2]; ``ti`` ``[n, end_parent,
    parents..., kinds...]`` (kind 0 revolute, 1 prismatic)."""
    n = tree.dof
    inertias = tree.rotational_inertias if tree.rotational_inertias is not None else np.zeros((n, 3, 3))
    rows = [np.concatenate([np.ravel(tree.rotations[i]), tree.translations[i], [tree.masses[i]], tree.coms[i],
                            np.ravel(inertias[i])]) for i in range(n)]
    tf = np.concatenate([*rows, tree.end_offset, tree.gravity]).astype(float)
    kinds = [0 if k == "revolute" else 1 for k in tree.kinds]
    ti = np.array([n, tree.end_parent, *tree.parents, *kinds], dtype=np.int64)
    return np.ascontiguousarray(tf), ti


def tree_work_size(n: int) -> int:
    """Floats of scratch :func:`tree_terms_into` needs for ``n`` joints."""
    return n * 21 + 12 * n + 27


def _cross_into(a0, a1, a2, b0, b1, b2, out, k):
    out[0, k] = a1 * b2 - a2 * b1
    out[1, k] = a2 * b0 - a0 * b2
    out[2, k] = a0 * b1 - a1 * b0


def _body_point(tf, off, b, R, p, w, v, pt, ptd):
    """The point ``tf[off:off + 3]`` of body ``b`` (body coordinates) in the world, ``pt`` [m],
    and its velocity ``ptd`` [m/s]."""
    for r in range(3):
        s = p[b, r]
        for k in range(3):
            s += R[b, r, k] * tf[off + k]
        pt[r] = s
    r0, r1, r2 = pt[0] - p[b, 0], pt[1] - p[b, 1], pt[2] - p[b, 2]
    ptd[0] = v[b, 0] + w[b, 1] * r2 - w[b, 2] * r1
    ptd[1] = v[b, 1] + w[b, 2] * r0 - w[b, 0] * r2
    ptd[2] = v[b, 2] + w[b, 0] * r1 - w[b, 1] * r0


def _point_jacobian(ti, n, body, x, xd, p, a, w, v, jv, jw, jvd, jwd):
    """Columns of the point ``x`` (velocity ``xd``) of ``body``: linear ``jv``, angular ``jw``
    and their time derivatives, zero for the joints that do not move the body."""
    for k in range(n):
        for r in range(3):
            jv[r, k] = 0.0
            jw[r, k] = 0.0
            jvd[r, k] = 0.0
            jwd[r, k] = 0.0
    j = body
    while j >= 0:
        a0, a1, a2 = a[j, 0], a[j, 1], a[j, 2]
        # da_j/dt = w_j x a_j (the axis is fixed in body j and in its parent)
        ad0 = w[j, 1] * a2 - w[j, 2] * a1
        ad1 = w[j, 2] * a0 - w[j, 0] * a2
        ad2 = w[j, 0] * a1 - w[j, 1] * a0
        if ti[2 + n + j] == 0:
            r0, r1, r2 = x[0] - p[j, 0], x[1] - p[j, 1], x[2] - p[j, 2]
            s0, s1, s2 = xd[0] - v[j, 0], xd[1] - v[j, 1], xd[2] - v[j, 2]
            _cross_into(a0, a1, a2, r0, r1, r2, jv, j)
            _cross_into(ad0, ad1, ad2, r0, r1, r2, jvd, j)
            jvd[0, j] += a1 * s2 - a2 * s1
            jvd[1, j] += a2 * s0 - a0 * s2
            jvd[2, j] += a0 * s1 - a1 * s0
            jw[0, j], jw[1, j], jw[2, j] = a0, a1, a2
            jwd[0, j], jwd[1, j], jwd[2, j] = ad0, ad1, ad2
        else:
            jv[0, j], jv[1, j], jv[2, j] = a0, a1, a2
            jvd[0, j], jvd[1, j], jvd[2, j] = ad0, ad1, ad2
        j = ti[2 + j]


def tree_terms_into(tf, ti, q, qd, M, C, G, X3, J6, Jd6, work):
    """``M(q)`` [kg m^2] (full, symmetric), ``C(q, qd)`` [kg m^2/s], ``g(q)`` [N m], the
    end-effector point ``X3`` [m] and its 6 x n frame Jacobian ``J6`` and time variation
    ``Jd6`` (linear rows 0-2, angular 3-5, world aligned) of the tree ``(tf, ti)``
    (:func:`pack_tree`) at joint positions ``q`` [rad or m] and rates ``qd``; ``work`` holds
    :func:`tree_work_size` floats. See the module docstring for the algorithm."""
    n = ti[0]
    R = work[0:9 * n].reshape((n, 3, 3))
    p = work[9 * n:12 * n].reshape((n, 3))
    a = work[12 * n:15 * n].reshape((n, 3))
    w = work[15 * n:18 * n].reshape((n, 3))
    v = work[18 * n:21 * n].reshape((n, 3))
    jv = work[21 * n:24 * n].reshape((3, n))
    jw = work[24 * n:27 * n].reshape((3, n))
    jvd = work[27 * n:30 * n].reshape((3, n))
    jwd = work[30 * n:33 * n].reshape((3, n))
    base = 33 * n
    Iw = work[base:base + 9].reshape((3, 3))
    B = work[base + 9:base + 18].reshape((3, 3))
    pt = work[base + 18:base + 21]  # a point, its velocity, a product
    ptd = work[base + 21:base + 24]
    tmp = work[base + 24:base + 27]
    end = n * TREE_JOINT_FLOATS
    for i in range(n):
        for k in range(n):
            M[i, k] = 0.0
            C[i, k] = 0.0
        G[i] = 0.0
    # placements and velocities, base to tip (parents come first)
    for i in range(n):
        c0 = i * TREE_JOINT_FLOATS
        par = ti[2 + i]
        cq, sq = math.cos(q[i]), math.sin(q[i])
        prismatic = ti[2 + n + i] == 1
        for r in range(3):
            # the joint frame before its motion: R_par R0_i; its z column is the axis
            f0 = 0.0
            f1 = 0.0
            f2 = 0.0
            tr = 0.0
            for k in range(3):
                rp = (1.0 if r == k else 0.0) if par < 0 else R[par, r, k]
                f0 += rp * tf[c0 + _R0 + 3 * k]
                f1 += rp * tf[c0 + _R0 + 3 * k + 1]
                f2 += rp * tf[c0 + _R0 + 3 * k + 2]
                tr += rp * tf[c0 + _T0 + k]
            a[i, r] = f2
            p[i, r] = tr + (0.0 if par < 0 else p[par, r])
            if prismatic:
                R[i, r, 0], R[i, r, 1], R[i, r, 2] = f0, f1, f2
                p[i, r] += f2 * q[i]
            else:  # times Rz(q)
                R[i, r, 0] = f0 * cq + f1 * sq
                R[i, r, 1] = -f0 * sq + f1 * cq
                R[i, r, 2] = f2
        for r in range(3):
            wp = 0.0 if par < 0 else w[par, r]
            w[i, r] = wp + (0.0 if prismatic else a[i, r] * qd[i])
        if par < 0:
            for r in range(3):
                v[i, r] = a[i, r] * qd[i] if prismatic else 0.0
        else:
            d0, d1, d2 = p[i, 0] - p[par, 0], p[i, 1] - p[par, 1], p[i, 2] - p[par, 2]
            w0, w1, w2 = w[par, 0], w[par, 1], w[par, 2]
            v[i, 0] = v[par, 0] + w1 * d2 - w2 * d1
            v[i, 1] = v[par, 1] + w2 * d0 - w0 * d2
            v[i, 2] = v[par, 2] + w0 * d1 - w1 * d0
            if prismatic:
                for r in range(3):
                    v[i, r] += a[i, r] * qd[i]
    # body by body: M, C and g from the Jacobians of its centre of mass
    for b in range(n):
        c0 = b * TREE_JOINT_FLOATS
        mb = tf[c0 + _MASS]
        _body_point(tf, c0 + _COM, b, R, p, w, v, pt, ptd)
        _point_jacobian(ti, n, b, pt, ptd, p, a, w, v, jv, jw, jvd, jwd)
        # I_b in world axes: R I R^T
        for r in range(3):
            for c in range(3):
                s = 0.0
                for k in range(3):
                    for ll in range(3):
                        s += R[b, r, k] * tf[c0 + _INERTIA + 3 * k + ll] * R[b, c, ll]
                Iw[r, c] = s
        # B = (S(w) I - I S(w) - S(I w)) / 2
        w0, w1, w2 = w[b, 0], w[b, 1], w[b, 2]
        for r in range(3):
            tmp[r] = Iw[r, 0] * w0 + Iw[r, 1] * w1 + Iw[r, 2] * w2
        for c in range(3):
            # column c of S(w) I and of I S(w) (S(w) e_c = w x e_c)
            sw0 = w1 * Iw[2, c] - w2 * Iw[1, c]
            sw1 = w2 * Iw[0, c] - w0 * Iw[2, c]
            sw2 = w0 * Iw[1, c] - w1 * Iw[0, c]
            if c == 0:
                e0, e1, e2 = 0.0, w2, -w1
            elif c == 1:
                e0, e1, e2 = -w2, 0.0, w0
            else:
                e0, e1, e2 = w1, -w0, 0.0
            for r in range(3):
                isw = Iw[r, 0] * e0 + Iw[r, 1] * e1 + Iw[r, 2] * e2
                B[r, c] = 0.5 * ((sw0, sw1, sw2)[r] - isw)
            # - S(I w) column c: -(I w) x e_c
            B[0, c] -= 0.5 * (tmp[1] * (1.0 if c == 2 else 0.0) - tmp[2] * (1.0 if c == 1 else 0.0))
            B[1, c] -= 0.5 * (tmp[2] * (1.0 if c == 0 else 0.0) - tmp[0] * (1.0 if c == 2 else 0.0))
            B[2, c] -= 0.5 * (tmp[0] * (1.0 if c == 1 else 0.0) - tmp[1] * (1.0 if c == 0 else 0.0))
        g0, g1, g2 = tf[end + 3], tf[end + 4], tf[end + 5]
        j = b
        while j >= 0:
            G[j] -= mb * (jv[0, j] * g0 + jv[1, j] * g1 + jv[2, j] * g2)
            # row j of Jw^T I and Jw^T B
            iw0 = jw[0, j] * Iw[0, 0] + jw[1, j] * Iw[1, 0] + jw[2, j] * Iw[2, 0]
            iw1 = jw[0, j] * Iw[0, 1] + jw[1, j] * Iw[1, 1] + jw[2, j] * Iw[2, 1]
            iw2 = jw[0, j] * Iw[0, 2] + jw[1, j] * Iw[1, 2] + jw[2, j] * Iw[2, 2]
            bw0 = jw[0, j] * B[0, 0] + jw[1, j] * B[1, 0] + jw[2, j] * B[2, 0]
            bw1 = jw[0, j] * B[0, 1] + jw[1, j] * B[1, 1] + jw[2, j] * B[2, 1]
            bw2 = jw[0, j] * B[0, 2] + jw[1, j] * B[1, 2] + jw[2, j] * B[2, 2]
            k = b
            while k >= 0:
                M[j, k] += (mb * (jv[0, j] * jv[0, k] + jv[1, j] * jv[1, k] + jv[2, j] * jv[2, k])
                            + iw0 * jw[0, k] + iw1 * jw[1, k] + iw2 * jw[2, k])
                C[j, k] += (mb * (jv[0, j] * jvd[0, k] + jv[1, j] * jvd[1, k] + jv[2, j] * jvd[2, k])
                            + iw0 * jwd[0, k] + iw1 * jwd[1, k] + iw2 * jwd[2, k]
                            + bw0 * jw[0, k] + bw1 * jw[1, k] + bw2 * jw[2, k])
                k = ti[2 + k]
            j = ti[2 + j]
    # the end-effector point, its frame Jacobian and time variation
    eb = ti[1]
    _body_point(tf, end, eb, R, p, w, v, pt, ptd)
    for r in range(3):
        X3[r] = pt[r]
    _point_jacobian(ti, n, eb, pt, ptd, p, a, w, v, jv, jw, jvd, jwd)
    for k in range(n):
        for r in range(3):
            J6[r, k] = jv[r, k]
            J6[3 + r, k] = jw[r, k]
            Jd6[r, k] = jvd[r, k]
            Jd6[3 + r, k] = jwd[r, k]


class TreeTerms:
    """One robot's terms at one state at a time, into buffers of its own (one evaluator per
    robot and per computation, as a ``pinocchio.Data``).

    ``evaluate(q, qd)`` returns the views ``(M, C, g, X3, J6, Jd6)`` of :func:`tree_terms_into`'s
    outputs at ``(q, qd)`` (the layout and units of the module docstring), evaluated by the
    compiled core (``bilateral._core.tree_terms`` on one sample) and overwritten by the next
    call.

    Parameters
    ----------
    tree : bilateral.model.robots.kinematic_tree.KinematicTree
        The robot.
    """

    def __init__(self, tree) -> None:
        n = tree.dof
        self.tf, self.ti = pack_tree(tree)
        self.buffers = (np.zeros((n, n)), np.zeros((n, n)), np.zeros(n), np.zeros(3), np.zeros((6, n)),
                        np.zeros((6, n)))

    def evaluate(self, q, qd) -> tuple[np.ndarray, ...]:
        """The terms at joint positions ``q`` [rad or m] and rates ``qd`` [rad/s or m/s], (n,)
        each: ``(M, C, g, X3, J6, Jd6)``, this evaluator's buffers."""
        n = self.buffers[2].shape[0]
        q = np.ascontiguousarray(q, dtype=float).reshape(1, n)
        qd = np.ascontiguousarray(qd, dtype=float).reshape(1, n)
        for buffer, value in zip(self.buffers, _core.tree_terms(self.tf, self.ti, q, qd), strict=True):
            buffer[...] = value[0]
        return self.buffers
