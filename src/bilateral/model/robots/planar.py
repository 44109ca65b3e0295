"""n-link planar revolute chains in a vertical plane (gravity along -Y).

Joint ``i`` rotates link ``i``; the absolute angle of link ``a`` is
``theta_a = q_1 + ... + q_a`` measured from +X. Link ``a`` has length ``L_a`` and
carries one mass ``m_a`` at distance ``r_a`` from its proximal joint, with moment of
inertia ``I_a`` about that mass point:

* ``"planar"`` -- point masses at the distal end (``r_a = L_a``, ``I_a = 0``), the model of
  the paper's Section 6;
* ``"planar-rods"`` -- uniform rods (``r_a = L_a / 2``, ``I_a = m_a L_a^2 / 12``).

The kinetic energy is ``T = 1/2 sum_a (m_a |J_a qd|^2 + I_a (sum_{i<=a} qd_i)^2)`` with
``J_a`` the Jacobian of mass point ``a``. Hence ``M = sum_a m_a J_a^T J_a + I_a 1_a 1_a^T``
and the Christoffel-symbol matrix is exactly ``C = sum_a m_a J_a^T Jdot_a`` (the rotational
part of ``M`` is constant), so ``Mdot - 2C`` is skew-symmetric (Property 2).

:func:`planar_terms` is the documented algorithm in plain Python, writing into the caller's
arrays; the compiled core runs the same arithmetic in the same order at every step
(``src/core/model/planar.hpp``) and, batched over samples, behind :meth:`PlanarChain.terms`
(``bilateral._core.planar_terms``, bit-identical to :func:`planar_terms`), which the tests,
the NumPy reference loop and the analysis code call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bilateral import _core

__all__ = [
    "ROW_INERTIA",
    "ROW_LENGTH",
    "ROW_LEVER",
    "ROW_MASS",
    "PlanarChain",
    "planar_forward_kinematics",
    "planar_terms",
]


# rows of the geometry array read by :func:`planar_terms`
ROW_LENGTH, ROW_LEVER, ROW_MASS, ROW_INERTIA = range(4)


def planar_terms(geometry, gravity, q, qd, work, M, C, G, X, J, Jdot):
    """Dynamic and kinematic terms of a planar chain, eq. (1) and (3).

    Parameters
    ----------
    geometry : (4, n) float array
        Rows ``ROW_LENGTH`` link lengths ``L_a`` [m], ``ROW_LEVER`` distance of each mass
        from its joint ``r_a`` [m], ``ROW_MASS`` masses ``m_a`` [kg], ``ROW_INERTIA``
        inertias about the mass point ``I_a`` [kg m^2].
    gravity : float
        Gravitational acceleration along -Y [m/s^2].
    q, qd : (n,) float arrays
        Joint angles [rad] and rates [rad/s].
    work : (>= 7n,) float array
        Scratch space.
    M, C : (n, n) float arrays, written
        Inertia matrix [kg m^2] and Christoffel Coriolis matrix [kg m^2/s].
    G : (n,) float array, written
        Gravity torques [N m].
    X : (2,) float array, written
        End-effector position ``h(q)`` [m].
    J, Jdot : (2, n) float arrays, written
        End-effector Jacobian [m/rad] and its time derivative [m/(rad s)].
    """
    n = q.shape[0]
    # work layout: cos theta | sin theta | theta dot | jx | jy | jdx | jdy
    C0, S0, W0, JX, JY, JDX, JDY = 0, n, 2 * n, 3 * n, 4 * n, 5 * n, 6 * n
    th = 0.0
    om = 0.0
    for a in range(n):
        th += q[a]
        om += qd[a]
        work[C0 + a] = math.cos(th)
        work[S0 + a] = math.sin(th)
        work[W0 + a] = om
    for i in range(n):
        G[i] = 0.0
        for j in range(n):
            M[i, j] = 0.0
            C[i, j] = 0.0
    # mass points: columns i <= k of the Jacobian of mass k and of its time derivative
    for k in range(n):
        r = geometry[ROW_LEVER, k]
        ax = -r * work[S0 + k]
        ay = r * work[C0 + k]
        adx = -r * work[C0 + k] * work[W0 + k]
        ady = -r * work[S0 + k] * work[W0 + k]
        for i in range(k, -1, -1):
            if i < k:
                L = geometry[ROW_LENGTH, i]
                ax -= L * work[S0 + i]
                ay += L * work[C0 + i]
                adx -= L * work[C0 + i] * work[W0 + i]
                ady -= L * work[S0 + i] * work[W0 + i]
            work[JX + i] = ax
            work[JY + i] = ay
            work[JDX + i] = adx
            work[JDY + i] = ady
        mk = geometry[ROW_MASS, k]
        ik = geometry[ROW_INERTIA, k]
        for i in range(k + 1):
            G[i] += gravity * mk * work[JY + i]
            for j in range(k + 1):
                M[i, j] += mk * (work[JX + i] * work[JX + j] + work[JY + i] * work[JY + j]) + ik
                C[i, j] += mk * (work[JX + i] * work[JDX + j] + work[JY + i] * work[JDY + j])
    # end effector
    ex = 0.0
    ey = 0.0
    ax = 0.0
    ay = 0.0
    adx = 0.0
    ady = 0.0
    for i in range(n - 1, -1, -1):
        L = geometry[ROW_LENGTH, i]
        ex += L * work[C0 + i]
        ey += L * work[S0 + i]
        ax -= L * work[S0 + i]
        ay += L * work[C0 + i]
        adx -= L * work[C0 + i] * work[W0 + i]
        ady -= L * work[S0 + i] * work[W0 + i]
        J[0, i] = ax
        J[1, i] = ay
        Jdot[0, i] = adx
        Jdot[1, i] = ady
    X[0] = ex
    X[1] = ey


def planar_forward_kinematics(lengths, q, points) -> None:
    """Joint positions of the chain, base first.

    Parameters
    ----------
    lengths : (n,) float array
        Link lengths [m].
    q : (n,) float array
        Joint angles [rad].
    points : (n + 1, 2) float array, written
        Base (origin) and the distal end of every link [m].
    """
    th = 0.0
    points[0, 0] = 0.0
    points[0, 1] = 0.0
    for a in range(q.shape[0]):
        th += q[a]
        points[a + 1, 0] = points[a, 0] + lengths[a] * math.cos(th)
        points[a + 1, 1] = points[a, 1] + lengths[a] * math.sin(th)


@dataclass(frozen=True)
class PlanarChain:
    """An n-link planar revolute chain (model only; state is passed in).

    Parameters
    ----------
    link_lengths : tuple of float
        ``L_a`` [m], all > 0.
    link_masses : tuple of float
        ``m_a`` [kg], all > 0.
    gravity : float
        Gravitational acceleration along -Y [m/s^2].
    kind : {"planar", "planar-rods"}
        Point masses at the distal ends, or uniform rods.
    """

    link_lengths: tuple[float, ...]
    link_masses: tuple[float, ...]
    gravity: float = 9.81
    kind: str = "planar"
    geometry: np.ndarray = field(init=False, repr=False, compare=False)
    lengths: np.ndarray = field(init=False, repr=False, compare=False)
    levers: np.ndarray = field(init=False, repr=False, compare=False)
    masses: np.ndarray = field(init=False, repr=False, compare=False)
    inertias: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lengths = np.array(self.link_lengths, dtype=float)
        masses = np.array(self.link_masses, dtype=float)
        if self.kind == "planar":
            levers = lengths.copy()
            inertias = np.zeros_like(lengths)
        elif self.kind == "planar-rods":
            levers = 0.5 * lengths
            inertias = masses * lengths**2 / 12.0
        else:
            raise ValueError(f"model kind {self.kind!r}: expected 'planar' or 'planar-rods'")
        for name, arr in (("lengths", lengths), ("levers", levers), ("masses", masses), ("inertias", inertias)):
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        geometry = np.ascontiguousarray(np.stack([lengths, levers, masses, inertias]))
        geometry.flags.writeable = False
        object.__setattr__(self, "geometry", geometry)

    @property
    def dof(self) -> int:
        """Number of joints ``n``."""
        return len(self.link_lengths)

    @property
    def task_dim(self) -> int:
        """Dimension ``z`` of the task space (2: X and Y)."""
        return 2

    def terms(self, q, qd):
        """``M, C, G, X, J, Jdot`` at ``(q, qd)``; see :func:`planar_terms` for units.

        Evaluated by the compiled core (``bilateral._core.planar_terms`` on one sample,
        bit-identical to :func:`planar_terms`); new arrays at every call.
        """
        n = self.dof
        q = np.ascontiguousarray(q, dtype=float).reshape(1, n)
        qd = np.ascontiguousarray(qd, dtype=float).reshape(1, n)
        M, C, G, X, J, Jdot = _core.planar_terms(self.geometry, float(self.gravity), q, qd)
        return M[0], C[0], G[0], X[0], J[0], Jdot[0]

    def joint_points(self, q) -> np.ndarray:
        """Base and link end points, shape ``(n + 1, 2)`` [m]."""
        pts = np.empty((self.dof + 1, 2))
        planar_forward_kinematics(self.lengths, np.ascontiguousarray(q, dtype=float), pts)
        return pts

    def potential_energy(self, q) -> float:
        """Gravitational potential energy ``sum_a m_a g y_a`` [J] (reference: base height)."""
        q = np.asarray(q, dtype=float)
        th = np.cumsum(q)
        y_joint = np.concatenate([[0.0], np.cumsum(self.lengths * np.sin(th))])
        y_mass = y_joint[:-1] + self.levers * np.sin(th)
        return float(self.gravity * np.sum(self.masses * y_mass))

    def kinetic_energy(self, q, qd) -> float:
        """``1/2 qd^T M(q) qd`` [J]."""
        M = self.terms(q, np.zeros_like(np.asarray(q, dtype=float)))[0]
        qd = np.asarray(qd, dtype=float)
        return float(0.5 * qd @ M @ qd)

    def gravity_bounds(self) -> np.ndarray:
        """``Omega_i = sup_q |g_i(q)|`` per joint [N m] (Property 4), closed form.

        ``g_i = g sum_{k >= i} m_k dy_k/dq_i`` with ``dy_k/dq_i = sum_{a=i}^{k-1} L_a cos theta_a
        + r_k cos theta_k``: every term is maximal at ``theta_a = 0`` for all ``a`` (the chain
        stretched horizontally), which is reachable, so the supremum is attained there.
        """
        n = self.dof
        out = np.zeros(n)
        for i in range(n):
            tot = 0.0
            for k in range(i, n):
                tot += self.masses[k] * (np.sum(self.lengths[i:k]) + self.levers[k])
            out[i] = self.gravity * tot
        return out

    def jacobian_bounds(self) -> tuple[float, float]:
        """``(J_max, J2_max)``: sup over q of ``|J_ji|`` [m] and of ``|(J^T J)_ia|`` [m^2].

        Closed form: ``|J_ji| <= sum_{a >= i} L_a`` attained for i = 1 with the chain
        stretched (A.21, A.26); ``(J^T J)_ia = J_i . J_a <= |J_i||J_a| <= (sum L)^2``, attained
        at i = a = 1 with the chain stretched.
        """
        total = float(np.sum(self.lengths))
        return total, total**2
