"""A manipulator as a kinematic tree of constants, and its gravity torques and Jacobian
enclosed over boxes of joint configurations.

Theorem 1 needs, per robot, bounds of the gravity torques ``g_i(q)`` (Property 4) and of the
elements of the task-space Jacobian ``J(q)`` over the joint limits. :class:`KinematicTree`
writes a revolute/prismatic tree (a URDF through Pinocchio, or a planar chain) as constants:

* joint ``i`` hangs from joint ``parents[i]`` (``-1``: the base, the world frame); its frame is
  the parent body's frame moved by ``(rotations[i], translations[i])``; the joint turns about
  (revolute) or slides along (prismatic) that frame's **z axis** -- any other axis ``a`` is made
  z by a constant rotation ``Q`` with ``Q e_z = a`` folded into the constants;
* body ``i`` (the joint frame after the joint's motion) carries ``masses[i]`` [kg] at
  ``coms[i]`` [m] (its own frame);
* the end-effector point is ``end_offset`` [m] in the frame of body ``end_parent``.

:func:`enclose_terms` evaluates, for a batch of boxes, interval enclosures (with gradient
enclosures, :mod:`bilateral.model.robots.interval`) of

* ``g_i(q) = -e_z . (h_i x g^(i))`` for a revolute joint, ``-m_i^sub g^(i)_z`` for a prismatic
  one, with ``h_i = sum_{b in subtree(i)} m_b (c_b - p_i)`` and the gravity vector ``g^(i)``
  both in body ``i``'s frame (``h_i`` depends only on the joints after ``i``, ``g^(i)`` only on
  those up to ``i``: the form with the least repetition of variables);
* the Jacobian columns ``J_i = R_0i (e_z x r_i)`` (revolute) or ``R_0i e_z`` (prismatic), ``r_i``
  the end-effector position in body ``i``'s frame, restricted to the task axes;
* ``|J_i|^2`` (squared column norms), whose maximum over ``i`` is ``J2_max``: by
  Cauchy-Schwarz ``|(J^T J)_ia| = |J_i . J_a| <= max(|J_i|^2, |J_a|^2)``, so the largest element
  of ``J^T J`` in modulus is always a diagonal one.

The same code with degenerate boxes gives point values (:meth:`KinematicTree.point_terms`),
which the tests compare with Pinocchio's ``computeGeneralizedGravity`` and frame Jacobian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bilateral.model.robots.interval import Interval, sin_cos

__all__ = ["KinematicTree", "TreeTerms", "enclose_terms"]

REVOLUTE, PRISMATIC = "revolute", "prismatic"
_PIN_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _to_z(axis: np.ndarray) -> np.ndarray:
    """A rotation ``Q`` with ``Q e_z = axis`` (unit); exact permutations for the coordinate axes."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    for k, sign in ((2, 1.0), (2, -1.0), (0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
        if a[k] == sign and np.count_nonzero(a) == 1:
            if k == 2:
                return np.diag([1.0, sign, sign])  # +z: identity; -z: turn about x by pi
            Q = np.zeros((3, 3))
            if k == 0:  # e_z -> sign e_x: (x, y, z) -> (sign z, y, -sign x)
                Q[0, 2], Q[1, 1], Q[2, 0] = sign, 1.0, -sign
            else:  # e_z -> sign e_y: (x, y, z) -> (x, sign z, -sign y)
                Q[0, 0], Q[1, 2], Q[2, 1] = 1.0, sign, -sign
            return Q
    # general axis: Rodrigues rotation taking e_z onto a
    v = np.cross([0.0, 0.0, 1.0], a)
    s, c = np.linalg.norm(v), a[2]
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]) / s
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """A revolute/prismatic manipulator as constants (see the module docstring); SI units.

    Attributes
    ----------
    name : str
        What it describes (for messages).
    parents : tuple of int
        Parent joint of each joint (``-1``: the base); parents come before their children.
    kinds : tuple of str
        ``"revolute"`` (about the joint frame's z) or ``"prismatic"`` (along it).
    rotations, translations : (n, 3, 3), (n, 3) float arrays
        Placement of each joint frame in its parent body's frame [1], [m].
    masses : (n,) float array
        Body masses [kg] (fixed links merged into their joint's body).
    coms : (n, 3) float array
        Centres of mass in the body frames [m].
    end_parent : int
        Body carrying the end-effector point.
    end_offset : (3,) float array
        The end-effector point in that body's frame [m].
    gravity : (3,) float array
        Gravity in the world frame [m/s^2].
    task_rows : tuple of int
        World axes of the task space (0, 1, 2 = x, y, z).
    lower, upper : (n,) float arrays
        The joint-limit box [rad] or [m]; a revolute joint whose limits span a full turn (or
        none) gets ``[-pi, pi]``, which covers every configuration.
    rotational_inertias : (n, 3, 3) float array, optional
        Inertia tensors about the centres of mass, in the body frames [kg m^2] (``None``: point
        masses). The bounds do not need them; the rigid-body dynamics
        (:mod:`bilateral.model.robots.tree_dynamics`) do.
    """

    name: str
    parents: tuple[int, ...]
    kinds: tuple[str, ...]
    rotations: np.ndarray
    translations: np.ndarray
    masses: np.ndarray
    coms: np.ndarray
    end_parent: int
    end_offset: np.ndarray
    gravity: np.ndarray
    task_rows: tuple[int, ...]
    lower: np.ndarray
    upper: np.ndarray
    rotational_inertias: np.ndarray | None = None

    @property
    def dof(self) -> int:
        return len(self.parents)

    @property
    def task_dim(self) -> int:
        return len(self.task_rows)

    @property
    def ancestors(self) -> tuple[int, ...]:
        """Joints moving the end effector, base first."""
        chain, j = [], self.end_parent
        while j >= 0:
            chain.append(j)
            j = self.parents[j]
        return tuple(reversed(chain))

    def scales(self) -> tuple[float, float]:
        """``(torque, length)``: total mass x |gravity| x reach [N m] and the reach [m] (sum of
        the lengths of all placements and the end offset): natural scales of the bounds, for
        absolute tolerances of quantities whose supremum is 0."""
        reach = float(np.sum(np.linalg.norm(self.translations, axis=1)) + np.linalg.norm(self.end_offset)
                      + np.max(np.linalg.norm(self.coms, axis=1), initial=0.0))
        return float(np.sum(self.masses) * np.linalg.norm(self.gravity) * max(reach, 1e-3)), max(reach, 1e-3)

    # -- constructors ----------------------------------------------------------------
    @classmethod
    def from_planar(cls, chain) -> KinematicTree:
        """A :class:`bilateral.model.robots.planar.PlanarChain`: joints about z, link ``a`` along its
        body's x axis, its mass at ``r_a`` on it, gravity ``-g e_y``, task axes x, y. Planar
        chains have no joint limits: the box is ``[-pi, pi]^n``. Each link's inertia ``I_a`` about
        its mass point is its moment about z (the plane's normal; the others never act)."""
        n = chain.dof
        lengths = np.asarray(chain.lengths, dtype=float)
        translations = np.zeros((n, 3))
        translations[1:, 0] = lengths[:-1]
        coms = np.zeros((n, 3))
        coms[:, 0] = np.asarray(chain.levers, dtype=float)
        return cls(name=f"planar chain {tuple(lengths.tolist())} m", parents=tuple(range(-1, n - 1)),
                   kinds=(REVOLUTE,) * n, rotations=np.tile(np.eye(3), (n, 1, 1)), translations=translations,
                   masses=np.asarray(chain.masses, dtype=float).copy(), coms=coms, end_parent=n - 1,
                   end_offset=np.array([lengths[-1], 0.0, 0.0]), gravity=np.array([0.0, -float(chain.gravity), 0.0]),
                   task_rows=(0, 1), lower=np.full(n, -math.pi), upper=np.full(n, math.pi),
                   rotational_inertias=np.einsum("a,jk->ajk", np.asarray(chain.inertias, dtype=float),
                                                 np.diag([0.0, 0.0, 1.0])))

    @classmethod
    def from_pinocchio(cls, model, frame_id: int, task_rows, name: str) -> KinematicTree:
        """A Pinocchio model of revolute/prismatic joints (``RX``/``RY``/``RZ``/``PX``/``PY``/``PZ``
        and the unaligned kinds), its frame ``frame_id`` as the end effector.

        Raises
        ------
        ValueError
            A joint of another kind (spherical, planar, free, ...), naming it.
        """
        n = model.njoints - 1
        parents, kinds, Qs = [], [], []
        for j in range(1, model.njoints):
            short = model.joints[j].shortname().removeprefix("JointModel")
            if short in ("RevoluteUnaligned", "PrismaticUnaligned"):
                axis = np.array(model.joints[j].extract().axis, dtype=float)
                kind = REVOLUTE if short.startswith("Revolute") else PRISMATIC
            elif len(short) == 2 and short[0] in "RP" and short[1] in _PIN_AXES:
                axis = np.array(_PIN_AXES[short[1]])
                kind = REVOLUTE if short[0] == "R" else PRISMATIC
            else:
                raise ValueError(f"{name}: joint {model.names[j]!r} is a {short} joint: proven bounds cover "
                                 "revolute and prismatic joints only")
            parents.append(int(model.parents[j]) - 1)
            kinds.append(kind)
            Qs.append(_to_z(axis))
        R = np.empty((n, 3, 3))
        t = np.empty((n, 3))
        for i in range(n):
            M = model.jointPlacements[i + 1]
            Qp = np.eye(3) if parents[i] < 0 else Qs[parents[i]]
            R[i] = Qp.T @ np.array(M.rotation) @ Qs[i]  # parent body (aligned) -> this joint (aligned)
            t[i] = Qp.T @ np.array(M.translation)
        masses = np.array([model.inertias[j].mass for j in range(1, model.njoints)], dtype=float)
        coms = np.array([Qs[j - 1].T @ np.array(model.inertias[j].lever) for j in range(1, model.njoints)])
        inertias = np.array([Qs[j - 1].T @ np.array(model.inertias[j].inertia) @ Qs[j - 1]
                             for j in range(1, model.njoints)])
        frame = model.frames[frame_id]
        parent = int(frame.parentJoint) - 1
        if parent < 0:
            raise ValueError(f"{name}: the end-effector frame {frame.name!r} is fixed to the base")
        offset = Qs[parent].T @ np.array(frame.placement.translation)
        lo = np.array(model.lowerPositionLimit, dtype=float)
        hi = np.array(model.upperPositionLimit, dtype=float)
        for i, kind in enumerate(kinds):
            full = not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and abs(lo[i]) < 1e10 and abs(hi[i]) < 1e10
                        and lo[i] < hi[i])
            if kind == REVOLUTE and (full or hi[i] - lo[i] >= 2 * math.pi):
                lo[i], hi[i] = -math.pi, math.pi
            elif full:
                raise ValueError(f"{name}: prismatic joint {model.names[i + 1]!r} has no finite limits "
                                 f"[{lo[i]}, {hi[i]}]: a bound over its travel needs them")
        return cls(name=name, parents=tuple(parents), kinds=tuple(kinds), rotations=R, translations=t, masses=masses,
                   coms=coms, end_parent=parent, end_offset=offset, gravity=np.array(model.gravity.linear, dtype=float),
                   task_rows=tuple(int(r) for r in task_rows), lower=lo, upper=hi, rotational_inertias=inertias)

    # -- point values --------------------------------------------------------------------
    def point_terms(self, q) -> tuple[np.ndarray, np.ndarray]:
        """``(g(q), J(q))`` [N m], [m/rad or 1] at one configuration (midpoints of the degenerate
        enclosures; for tests against Pinocchio and the planar closed forms)."""
        q = np.asarray(q, dtype=float)[None, :]
        terms = enclose_terms(self, q, q, gradients=False)
        G = np.array([0.5 * (g.lo[0] + g.hi[0]) for g in terms.gravity])
        J = np.array([[0.5 * (e.lo[0] + e.hi[0]) for e in row] for row in terms.jacobian])
        return G, J


@dataclass(frozen=True)
class TreeTerms:
    """Enclosures over a batch of boxes: ``gravity[i]`` of ``g_i`` [N m], ``jacobian[j][i]`` of
    ``J_ji`` (task row ``j``) and ``column_norm2[i]`` of ``|J_i|^2`` (task rows) [m^2]; and two
    *decoupled* bounds that depend only on the joints after ``i``: ``moment_norm2[i]`` of
    ``|h_i,perp|^2`` [kg^2 m^2] (the subtree's mass moment across axis ``i``:
    ``|g_i| <= |h_i,perp| |gravity|``; for a prismatic joint the subtree mass squared, ``|g_i| =
    m_i^sub |g_z| <=`` it times ``|gravity|``) and ``reach_norm2[i]`` of ``|e_z x r_i|^2`` [m^2]
    (``|J_ji| <= |J_i| = |e_z x r_i|``; 1 for a prismatic joint); and the looser but often
    lower-dimensional ``moment_dist2[i]`` of ``|h_i|^2 >= |h_i,perp|^2`` and ``reach_dist2[i]`` of
    ``|r_i|^2 >= |e_z x r_i|^2``, enclosed through ``|w + R v|^2 = |w|^2 + |v|^2 + 2 w . R v`` joint
    by joint (an offset along the next axis makes that joint drop out exactly)."""

    gravity: list[Interval]
    jacobian: list[list[Interval]]
    column_norm2: list[Interval]
    moment_norm2: list[Interval]
    reach_norm2: list[Interval]
    moment_dist2: list[Interval]
    reach_dist2: list[Interval]


def _lin(coeffs, items):
    """``sum_c coeffs[c] * items[c]`` skipping exact zeros (items: Interval or 0.0)."""
    out = 0.0
    for c, x in zip(coeffs, items):
        if c != 0.0 and not (isinstance(x, float) and x == 0.0):
            out = out + float(c) * x
    return out


def _mat_vec(A, v):
    """Constant 3 x 3 matrix ``A`` times an interval 3-vector."""
    return [_lin(A[r], v) for r in range(3)]


def _mat_t_vec(A, v):
    """``A^T v`` for a constant ``A``."""
    return [_lin(A[:, r], v) for r in range(3)]


def _add(u, v):
    return [a + b for a, b in zip(u, v)]


def _times(x, y):
    """Product of two entries that may be intervals or the float 0.0."""
    if (isinstance(x, float) and x == 0.0) or (isinstance(y, float) and y == 0.0):
        return 0.0
    return x * y


def _rot_z(c, s, v):
    """``Rz(q) v`` with ``c, s`` the enclosures of ``cos q, sin q``."""
    return [_times(c, v[0]) - _times(s, v[1]), _times(s, v[0]) + _times(c, v[1]), v[2]]


def _rot_z_t(c, s, v):
    """``Rz(q)^T v``."""
    return [_times(c, v[0]) + _times(s, v[1]), _times(c, v[1]) - _times(s, v[0]), v[2]]


def _as_interval(x, B: int) -> Interval:
    return Interval.constant(0.0, B) if isinstance(x, float) else x


def enclose_terms(tree: KinematicTree, lo: np.ndarray, hi: np.ndarray, gradients: bool = True) -> TreeTerms:
    """Enclosures of ``g``, ``J`` and the squared column norms of ``J`` over boxes.

    Parameters
    ----------
    tree : KinematicTree
    lo, hi : (B, n) float arrays
        The boxes ``lo <= q <= hi`` [rad] or [m] (equal for point evaluations).
    gradients : bool
        Also enclose the gradients with respect to ``q`` (for the mean-value form).

    Returns
    -------
    TreeTerms
    """
    B, n = lo.shape
    trig: list[tuple[Interval, Interval] | None] = []
    slide: list[Interval | None] = []
    for i, kind in enumerate(tree.kinds):
        if kind == REVOLUTE:
            trig.append(sin_cos(lo[:, i], hi[:, i], i if gradients else None, n))
            slide.append(None)
        else:
            trig.append(None)
            d = None
            if gradients:
                d = np.zeros((B, n))
                d[:, i] = 1.0
            slide.append(Interval(lo[:, i].copy(), hi[:, i].copy(), d, None if d is None else d.copy()))

    def constant_vector(v) -> list:
        return [Interval.constant(float(x), B) if x != 0.0 else 0.0 for x in v]

    def child_to_parent(i: int, v: list) -> tuple[list, list]:
        """A vector of body ``i``'s frame in its joint frame, ``Rz(q_i) v`` (revolute; ``v`` for a
        prismatic joint), and in its parent body's frame, ``P_i`` times that; a point also gets
        the joint's origin (``t_i``, plus ``q_i P_i e_z`` for a prismatic joint) -- added by the
        caller with the right weight."""
        if tree.kinds[i] == REVOLUTE:
            s, c = trig[i]  # type: ignore[misc]
            v = _rot_z(c, s, v)
        return v, _mat_vec(tree.rotations[i], v)

    def norm2(v: list) -> Interval:
        out = 0.0
        for x in v:
            if not isinstance(x, float):
                out = out + x.square()
        return _as_interval(out, B)

    def dot(u: list, v: list):
        out = 0.0
        for a, b in zip(u, v):
            out = out + _times(a, b)
        return out

    def norm2_through(i: int, w: list, child_norm2: Interval, rotated: list) -> Interval:
        """``|w + P_i Rz(q_i) v|^2 = |w|^2 + |v|^2 + 2 (P_i^T w) . (Rz(q_i) v)`` for a revolute
        joint ``i``: the rotation enters once, through a dot product, not through the vector's
        box (no wrapping); ``w`` constant, ``child_norm2`` encloses ``|v|^2``."""
        cross = dot(_mat_t_vec(tree.rotations[i], w), rotated)
        out = norm2(w) + child_norm2
        if not isinstance(cross, float):
            out = out + 2.0 * cross
        return out

    # ---- forward: gravity in every body frame ------------------------------------------
    g_body: list[list] = [None] * n  # type: ignore[list-item]
    for i in range(n):
        p = tree.parents[i]
        gp = constant_vector(tree.gravity) if p < 0 else g_body[p]
        gj = _mat_t_vec(tree.rotations[i], gp)
        if tree.kinds[i] == REVOLUTE:
            s, c = trig[i]  # type: ignore[misc]
            gj = _rot_z_t(c, s, gj)
        g_body[i] = gj

    # ---- backward: subtree mass moments h_i and subtree masses ----------------------------
    h: list[list] = [None] * n  # type: ignore[list-item]
    msub: list[Interval] = [None] * n  # type: ignore[list-item]
    hn2: list[Interval] = [None] * n  # type: ignore[list-item]  # |h_i|^2
    children = [sum(1 for c in tree.parents if c == i) for i in range(n)]
    for i in range(n):
        h[i] = constant_vector(tree.coms[i])
        h[i] = [_times(x, Interval.constant(float(tree.masses[i]), B)) if not isinstance(x, float) else 0.0
                for x in h[i]]
        msub[i] = Interval.constant(float(tree.masses[i]), B)
    for i in range(n - 1, -1, -1):
        if hn2[i] is None:  # a leaf or a branching body: from the vector's own box
            hn2[i] = norm2(h[i])
        p = tree.parents[i]
        if p < 0:
            continue
        rotated, moved = child_to_parent(i, h[i])
        origin = [_times(msub[i], x) for x in constant_vector(tree.translations[i])]
        if tree.kinds[i] == PRISMATIC:
            axis = tree.rotations[i][:, 2]
            origin = _add(origin, [_times(msub[i] * slide[i], Interval.constant(float(a), B)) if a != 0.0 else 0.0
                                   for a in axis])
        elif children[p] == 1:  # h_p = w + P_i Rz(q_i) h_i with w constant
            hn2[p] = norm2_through(i, _add(h[p], origin), hn2[i], rotated)
        h[p] = _add(h[p], _add(moved, origin))
        msub[p] = msub[p] + msub[i]
    gravity: list[Interval] = []
    moment_norm2: list[Interval] = []
    for i in range(n):
        if tree.kinds[i] == REVOLUTE:
            m2 = 0.0
            for x in (h[i][0], h[i][1]):
                if not isinstance(x, float):
                    m2 = m2 + x.square()
            moment_norm2.append(_as_interval(m2, B))
        else:
            moment_norm2.append(msub[i].square())
    for i in range(n):
        gb = g_body[i]
        if tree.kinds[i] == REVOLUTE:
            val = _times(h[i][0], gb[1]) - _times(h[i][1], gb[0])
            gravity.append(_as_interval(-val if not isinstance(val, float) else 0.0, B))
        else:
            gravity.append(_as_interval(-_times(msub[i], gb[2]) if not isinstance(gb[2], float) else 0.0, B))

    # ---- the end-effector chain: r_i backward, R_0i forward ---------------------------------
    chain = tree.ancestors
    r: dict[int, list] = {tree.end_parent: constant_vector(tree.end_offset)}
    rn2: dict[int, Interval] = {tree.end_parent: norm2(r[tree.end_parent])}  # |r_i|^2
    for k in range(len(chain) - 1, 0, -1):
        i, p = chain[k], chain[k - 1]
        rotated, moved = child_to_parent(i, r[i])
        origin = constant_vector(tree.translations[i])
        if tree.kinds[i] == PRISMATIC:
            axis = tree.rotations[i][:, 2]
            origin = _add(origin, [_times(slide[i], Interval.constant(float(a), B)) if a != 0.0 else 0.0
                                   for a in axis])
            r[p] = _add(moved, origin)
            rn2[p] = norm2(r[p])
        else:
            r[p] = _add(moved, origin)
            rn2[p] = norm2_through(i, origin, rn2[i], rotated)
    zero = Interval.constant(0.0, B)
    columns: dict[int, list] = {}
    norms2: dict[int, Interval] = {}
    reach2: dict[int, Interval] = {}
    R_prev: list[list] | None = None  # R_0p as rows of entries (Interval or float)
    full_task = sorted(tree.task_rows) == [0, 1, 2]
    for i in chain:
        P = tree.rotations[i]
        if R_prev is None:
            A = [[float(P[a, b]) for b in range(3)] for a in range(3)]
        else:
            A = [[_lin(P[:, b], [R_prev[a][k] for k in range(3)]) for b in range(3)] for a in range(3)]
        if tree.kinds[i] == REVOLUTE:
            s, c = trig[i]  # type: ignore[misc]
            R_i = [[_times(c, row[0]) + _times(s, row[1]), _times(c, row[1]) - _times(s, row[0]), row[2]] for row in A]
            ri = r[i]
            # J_i = R_0i (e_z x r_i) = R_0i (-r_y, r_x, 0)
            col = [_times(R_i[a][0], -ri[1] if not isinstance(ri[1], float) else 0.0) + _times(R_i[a][1], ri[0])
                   for a in range(3)]
            n2 = 0.0  # |e_z x r_i|^2 = r_x^2 + r_y^2, free of the joints up to i
            for x in (ri[0], ri[1]):
                if not isinstance(x, float):
                    n2 = n2 + x.square()
            reach2[i] = _as_interval(n2, B)
        else:
            R_i = A
            col = [row[2] for row in R_i]
            reach2[i] = Interval.constant(1.0, B)
        if full_task:  # the column's norm is rotation invariant
            norms2[i] = reach2[i]
        col = [_as_interval(x, B) if isinstance(x, float) else x for x in col]
        columns[i] = col
        if not full_task:
            n2 = 0.0
            for a in tree.task_rows:
                n2 = n2 + col[a].square()
            norms2[i] = _as_interval(n2, B)
        R_prev = R_i
    jacobian = [[columns[i][a] if i in columns else zero for i in range(n)] for a in tree.task_rows]
    column_norm2 = [norms2.get(i, zero) for i in range(n)]
    reach_norm2 = [reach2.get(i, zero) for i in range(n)]
    reach_dist2 = [rn2[i] if tree.kinds[i] == REVOLUTE else Interval.constant(1.0, B) if i in rn2 else zero
                   for i in range(n)]
    moment_dist2 = [hn2[i] if tree.kinds[i] == REVOLUTE else msub[i].square() for i in range(n)]
    return TreeTerms(gravity, jacobian, column_norm2, moment_norm2, reach_norm2, moment_dist2, reach_dist2)
