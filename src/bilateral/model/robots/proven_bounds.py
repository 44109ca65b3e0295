"""Proven upper bounds of Theorem 1's model constants over a joint-limit box.

For every quantity Theorem 1 needs of a robot,

* ``Omega_i = sup_q |g_i(q)|`` [N m] per joint (Property 4),
* ``J_i,max = max_j sup_q |J_ji(q)|`` [m] per joint (column ``i`` of the task Jacobian; the
  paper's ``J_max`` is their maximum, the per-joint form of (38) uses each),
* ``J2_max = sup_q max_{i,a} |(J^T J)_ia(q)|`` [m^2] (``= sup_q max_i |J_i(q)|^2``, see
  :mod:`bilateral.model.robots.kinematic_tree`),

:func:`proven_bounds` returns a value *attained* at a configuration it names (a lower bound of
the supremum) and an *upper bound proven over the whole box*, refined until their gap is below a
relative tolerance (default 1 %):

1. *Enclose.* On a box ``X`` every element is enclosed by interval arithmetic on the kinematic
   tree (outward rounding; :mod:`bilateral.model.robots.interval`), intersected with its mean-value form
   ``f(c) + f'(X) (X - c)``; the box's upper bound of a quantity is the largest ``|f|`` of its
   elements' enclosures.
2. *Attain.* Attained values come from a Sobol' sample of the box, batched gradient ascents
   from its best points (exact gradients from the same engine on degenerate boxes) and the
   centres of the boxes enclosed.
3. *Branch and bound.* A box is settled for a quantity when its upper bound is at most
   ``(1 + rtol) * best attained + atol``; a box settled for every quantity is dropped, any other
   is bisected along the variable contributing most to the widths of its unsettled quantities'
   enclosures (``|f'_k(X)| * width_k``; a variable the quantity does not depend on is never
   split for it). Boxes are processed best first (largest bound above the attained value) in
   batches, so that a budget that runs out leaves the tightest bound it could.
4. *Report.* The proven bound is the largest upper bound of any dropped box (or of a box left when
   ``max_boxes`` runs out: still a proof, with a gap that is then stated as above the tolerance).

The result is a proof about the float model of the robot (its URDF numbers as read), up to the
accuracy of ``numpy``'s ``sin``/``cos`` allowed for in :data:`~bilateral.model.robots.interval.TRIG_SLACK`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from bilateral.model.robots.interval import mean_value_bounds
from bilateral.model.robots.kinematic_tree import KinematicTree, enclose_terms

__all__ = ["BoundPair", "ProvenBounds", "proven_bounds"]

#: boxes enclosed per vectorised batch
BATCH = 1024
#: default budget of enclosed boxes, and of Sobol' points that start the attained values
MAX_BOXES = 2_000_000
SAMPLES = 4096
#: local ascents per quantity from its best samples, and their iterations
ASCENTS = 4
ASCENT_STEPS = 80
#: absolute tolerance, as a fraction of the quantity's natural scale (mass x g x reach, reach,
#: reach^2), for quantities whose supremum is 0 (e.g. the gravity torque of a vertical first axis)
ATOL_FRACTION = 1e-9


@dataclass(frozen=True)
class BoundPair:
    """One quantity: ``attained <= sup <= proven`` (same unit as the quantity)."""

    name: str
    attained: float
    proven: float
    argmax: tuple[float, ...]

    @property
    def gap(self) -> float:
        """``(proven - attained) / attained`` (0 when both are 0; inf when only ``attained`` is)."""
        if self.proven == self.attained:
            return 0.0
        return (self.proven - self.attained) / self.attained if self.attained > 0 else math.inf


@dataclass(frozen=True)
class ProvenBounds:
    """Proven bounds of one robot over its joint-limit box (see the module docstring).

    Attributes
    ----------
    omega : tuple of BoundPair
        ``Omega_i`` [N m], per joint.
    column : tuple of BoundPair
        ``J_i,max = max_j sup |J_ji|`` [m/rad], per joint.
    jacobian2 : BoundPair
        ``J2_max`` [m^2].
    rtol : float
        The gap asked for.
    boxes : int
        Boxes enclosed.
    seconds : float
        Wall time.
    complete : bool
        Whether every gap met ``rtol`` (``False``: ``max_boxes`` ran out; the bounds are still
        proven, only looser).
    lower, upper : tuple of float
        The box [rad] or [m].
    """

    omega: tuple[BoundPair, ...]
    column: tuple[BoundPair, ...]
    jacobian2: BoundPair
    rtol: float
    boxes: int
    seconds: float
    complete: bool
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    cached: bool = False  # read back from the disk cache (bilateral.model.robots.bounds_cache)

    @property
    def jacobian_max(self) -> BoundPair:
        """``J_max = max_i J_i,max`` [m] (definition below (38))."""
        best = max(self.column, key=lambda b: b.attained)
        return BoundPair("J_max", best.attained, max(b.proven for b in self.column), best.argmax)

    @property
    def worst_gap(self) -> float:
        return max(b.gap for b in (*self.omega, *self.column, self.jacobian2) if b.proven > 0 or b.attained > 0)

    def describe(self) -> str:
        state = (f"gaps <= {self.rtol:.3g}" if self.complete
                 else f"box budget exhausted: largest gap {self.worst_gap:.3g} > {self.rtol:.3g}")
        took = f"{self.seconds:.2f} s" + (", cached" if self.cached else "")
        return f"proven by interval branch-and-bound over the joint-limit box ({state}; {self.boxes} boxes, {took})"


def _quantity_elements(n: int, z: int) -> tuple[list[str], list[np.ndarray], list[np.ndarray], list[str], int]:
    """Names, direct element indices, decoupled element indices and the decoupled bound's kind
    of every quantity, and the offset of the distance forms, over the element vector ``[g (n),
    J (z rows of n), |J_i|^2 (n), |h_i,perp|^2 (n), |e_z x r_i|^2 (n), |h_i|^2 (n), |r_i|^2 (n)]``
    (see :class:`~bilateral.model.robots.kinematic_tree.TreeTerms`; a decoupled element's distance form is
    ``2 n`` further on).

    A quantity's bound on a box is the smaller of the largest ``|f|`` of its direct elements and
    its decoupled bound: ``|gravity| sqrt(|h_i,perp|^2)`` for ``Omega_i``, ``sqrt(|e_z x r_i|^2)``
    for ``J_i,max``, ``max_i |e_z x r_i|^2`` for ``J2_max``."""
    G0, J0, N0, H0, R0 = 0, n, n + z * n, 2 * n + z * n, 3 * n + z * n
    D = 2 * n  # offset of the distance forms (|h_i|^2, |r_i|^2) from the perpendicular ones
    names = [f"Omega_{i + 1}" for i in range(n)] + [f"J_{i + 1},max" for i in range(n)] + ["J2_max"]
    direct = [np.array([G0 + i]) for i in range(n)]
    direct += [np.array([J0 + j * n + i for j in range(z)]) for i in range(n)]
    direct += [np.arange(N0, N0 + n)]
    decoupled = [np.array([H0 + i]) for i in range(n)] + [np.array([R0 + i]) for i in range(n)]
    decoupled += [np.arange(R0, R0 + n)]
    kinds = ["moment"] * n + ["sqrt"] * n + ["plain"]
    return names, direct, decoupled, kinds, D


def _stack(terms) -> list:
    return [*terms.gravity, *[e for row in terms.jacobian for e in row], *terms.column_norm2, *terms.moment_norm2,
            *terms.reach_norm2, *terms.moment_dist2, *terms.reach_dist2]


def _point_values(tree: KinematicTree, Q: np.ndarray) -> np.ndarray:
    """Lower bounds of ``|f_e|`` at the points ``Q`` (rows): ``(P, E)``."""
    out = []
    for k in range(0, Q.shape[0], 4 * BATCH):
        part = Q[k:k + 4 * BATCH]
        out.append(np.stack([e.mignitude() for e in _stack(enclose_terms(tree, part, part, gradients=False))], axis=1))
    return np.concatenate(out)


def _ascend(tree: KinematicTree, Q: np.ndarray, elem: np.ndarray, sign: np.ndarray, lo0: np.ndarray,
            hi0: np.ndarray, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Batched projected gradient ascent of ``sign_b f_{elem_b}(q)`` from the rows ``q`` of ``Q``
    inside the box (exact gradients: the interval engine on degenerate boxes), with a trust
    radius per point that grows by 1.5 on success and shrinks by 0.3 on failure. Returns the final
    points and ``|f|`` there (lower bounds: attained values)."""
    rows = np.arange(Q.shape[0])

    def evaluate(points):
        stacked = _stack(enclose_terms(tree, points, points, gradients=True))
        value = np.array([0.5 * (stacked[e].lo[b] + stacked[e].hi[b]) for b, e in zip(rows, elem)])
        grad = np.array([0.5 * (stacked[e].dlo[b] + stacked[e].dhi[b]) if stacked[e].dlo is not None
                         else np.zeros(Q.shape[1]) for b, e in zip(rows, elem)])
        low = np.array([stacked[e].mignitude()[b] for b, e in zip(rows, elem)])
        return sign * value, sign[:, None] * grad, low

    q = Q.copy()
    f, g, low = evaluate(q)
    radius = np.full(q.shape[0], 0.2)
    for _ in range(iterations):
        norm = np.linalg.norm(g, axis=1)
        step = np.where(norm[:, None] > 0, g / np.maximum(norm, 1e-300)[:, None], 0.0) * radius[:, None]
        trial = np.clip(q + step, lo0, hi0)
        f_t, g_t, low_t = evaluate(trial)
        ok = f_t > f
        q[ok], f[ok], g[ok], low[ok] = trial[ok], f_t[ok], g_t[ok], low_t[ok]
        radius = np.where(ok, 1.5 * radius, 0.3 * radius)
        if np.all(radius < 1e-9):
            break
    return q, low


def proven_bounds(tree: KinematicTree, *, rtol: float = 0.01, max_boxes: int = MAX_BOXES, samples: int = SAMPLES,
                  seed: int = 0) -> ProvenBounds:
    """Proven upper bounds of ``Omega_i``, ``J_i,max`` and ``J2_max`` over ``tree``'s box.

    Parameters
    ----------
    tree : KinematicTree
        The robot (its ``lower``/``upper`` are the box).
    rtol : float, default 0.01
        Relative gap ``(proven - attained) / attained`` to reach for every quantity (> 0).
    max_boxes : int
        Budget of enclosed boxes; when it runs out the bounds of the boxes left are used (still
        proven, looser; ``complete`` is then False).
    samples : int
        Sobol' points of the box whose values start the attained bounds.
    seed : int
        Scrambling seed of that sample.

    Returns
    -------
    ProvenBounds
    """
    if not (isinstance(rtol, (int, float)) and rtol > 0 and math.isfinite(rtol)):
        raise ValueError(f"rtol = {rtol!r}: expected a finite number > 0")
    start = time.perf_counter()
    n, z = tree.dof, tree.task_dim
    names, elements, decoupled, kinds, dist_offset = _quantity_elements(n, z)
    g_norm = float(np.linalg.norm(tree.gravity))
    nq = len(names)
    torque_scale, length_scale = tree.scales()
    scale = np.array([torque_scale] * n + [length_scale] * n + [length_scale**2])
    atol = ATOL_FRACTION * scale
    lo0, hi0 = np.asarray(tree.lower, dtype=float), np.asarray(tree.upper, dtype=float)
    width0 = hi0 - lo0

    # ---- attained values from a sample, the centre and the corners (small n) ----------------
    engine = qmc.Sobol(n, scramble=True, rng=np.random.default_rng(seed))
    Q = [lo0 + engine.random_base2(max(0, math.ceil(math.log2(max(samples, 1))))) * width0, 0.5 * (lo0 + hi0)[None]]
    if n <= 10:
        bits = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
        Q.append(np.where(bits == 1, hi0, lo0))
    Qs = np.concatenate(Q)
    vals = _point_values(tree, Qs)
    best = np.zeros(nq)
    best_q = np.tile(0.5 * (lo0 + hi0), (nq, 1))
    starts, s_elem, s_sign, s_q = [], [], [], []
    for k, idx in enumerate(elements):
        per = vals[:, idx].max(axis=1)  # attained values: the direct elements only
        j = int(np.argmax(per))
        best[k], best_q[k] = per[j], Qs[j]
        if best[k] > atol[k]:  # local ascents from the best samples of every quantity
            for j in np.argsort(-per, kind="stable")[:ASCENTS]:
                e = int(idx[np.argmax(vals[j, idx])])
                starts.append(Qs[j])
                s_elem.append(e)
                s_q.append(k)
                raw = _stack(enclose_terms(tree, Qs[j:j + 1], Qs[j:j + 1], gradients=False))[e]
                s_sign.append(1.0 if raw.lo[0] + raw.hi[0] >= 0 else -1.0)
    if starts:
        q_end, v_end = _ascend(tree, np.array(starts), np.array(s_elem), np.array(s_sign), lo0, hi0, ASCENT_STEPS)
        for b, k in enumerate(s_q):
            if v_end[b] > best[k]:
                best[k], best_q[k] = v_end[b], q_end[b]

    # ---- the problems: maximise s * f_e over the box, one per element e and sign s ------------
    prob_elem, prob_sign, prob_q, prob_alt, prob_kind = [], [], [], [], []
    for k, idx in enumerate(elements):
        for c, e in enumerate(idx):
            for sgn in ((1.0,) if kinds[k] == "plain" else (1.0, -1.0)):  # |J_i|^2 >= 0: one sign
                prob_elem.append(int(e))
                prob_sign.append(sgn)
                prob_q.append(k)
                # the decoupled bound of this element: its quantity's (Omega_i, J_i,max), or for
                # |J_i|^2 (J2_max) the column's own |e_z x r_i|^2
                prob_alt.append(int(decoupled[k][c] if kinds[k] == "plain" else decoupled[k][0]))
                prob_kind.append({"moment": 0, "sqrt": 1, "plain": 2}[kinds[k]])
    P_elem, P_sign, P_q, P_alt, P_kind = (np.array(prob_elem), np.array(prob_sign), np.array(prob_q),
                                          np.array(prob_alt), np.array(prob_kind))

    # ---- branch and bound --------------------------------------------------------------
    closed = np.zeros(nq)  # largest upper bound of any box settled, per quantity
    m = P_elem.size
    pool_lo, pool_hi = np.tile(lo0, (m, 1)), np.tile(hi0, (m, 1))
    pool_prob = np.arange(m)
    pool_upper = np.full(m, np.inf)  # the parent's bound, valid for a box not yet enclosed
    boxes = 0
    while pool_lo.shape[0]:
        if boxes >= max_boxes:
            np.maximum.at(closed, P_q[pool_prob], pool_upper)
            break
        # best first: the boxes whose bounds stand furthest above their quantity's attained value
        qk = P_q[pool_prob]
        excess = (pool_upper - best[qk]) / (best[qk] + atol[qk])
        take = min(BATCH, pool_lo.shape[0])
        if take < pool_lo.shape[0]:
            pick = np.argpartition(-excess, take - 1)[:take]
            rest = np.ones(pool_lo.shape[0], dtype=bool)
            rest[pick] = False
        else:
            pick, rest = np.arange(take), np.zeros(take, dtype=bool)
        lo, hi, prob = pool_lo[pick], pool_hi[pick], pool_prob[pick]
        pool_lo, pool_hi, pool_prob, pool_upper = pool_lo[rest], pool_hi[rest], pool_prob[rest], pool_upper[rest]
        boxes += take
        centre = 0.5 * (lo + hi)
        radius = np.nextafter(0.5 * (hi - lo), np.inf)
        on_box = _stack(enclose_terms(tree, lo, hi, gradients=True))
        at_centre = _stack(enclose_terms(tree, centre, centre, gradients=False))
        # attained values at the centres, for every quantity
        cvals = np.stack([e.mignitude() for e in at_centre], axis=1)
        for k, idx in enumerate(elements):
            cand = cvals[:, idx].max(axis=1)
            j = int(np.argmax(cand))
            if cand[j] > best[k]:
                best[k], best_q[k] = cand[j], centre[j]
        rows = np.arange(take)
        elem, sign, qk, alt = P_elem[prob], P_sign[prob], P_q[prob], P_alt[prob]
        # each box's own element: natural enclosure intersected with the mean-value form
        f_lo, f_hi = np.empty(take), np.empty(take)
        d_lo, d_hi = np.zeros((take, n)), np.zeros((take, n))
        a_hi = np.full(take, np.inf)
        a_spread = np.zeros((take, n))
        alt2 = alt + dist_offset
        for e in np.unique(elem):
            sel = elem == e
            lo_e, hi_e = mean_value_bounds(on_box[e], at_centre[e], radius)
            f_lo[sel], f_hi[sel] = lo_e[sel], hi_e[sel]
            if on_box[e].dlo is not None:
                d_lo[sel], d_hi[sel] = on_box[e].dlo[sel], on_box[e].dhi[sel]
        for a in np.unique(np.concatenate([alt, alt2])):  # the tighter of the two decoupled forms
            for which in (alt, alt2):
                sel = which == a
                if not sel.any():
                    continue
                _, hi_a = mean_value_bounds(on_box[a], at_centre[a], radius)
                better = sel & (hi_a < a_hi)
                a_hi[better] = hi_a[better]
                if on_box[a].dlo is not None:
                    a_spread[better] = (np.maximum(np.abs(on_box[a].dlo), np.abs(on_box[a].dhi)) * radius)[better]
                elif better.any():
                    a_spread[better] = 0.0
        upper = np.where(sign > 0, f_hi, -f_lo)
        kind = P_kind[prob]
        root = np.nextafter(np.sqrt(np.maximum(a_hi, 0.0)), np.inf)
        alt_upper = np.where(kind == 0, np.nextafter(g_norm * root, np.inf),  # |g_i| <= |gravity| |h_i,perp|
                             np.where(kind == 1, root, a_hi))  # |J_ji| <= |J_i|; |J_i|^2 <= |e_z x r_i|^2
        use_alt = alt_upper < upper
        upper = np.minimum(upper, alt_upper)
        # settled: no better than the tolerance above the attained value
        settled = upper <= (1.0 + rtol) * best[qk] + atol[qk]
        np.maximum.at(closed, qk[settled], upper[settled])
        # monotonicity: s f_e increasing (decreasing) in q_k over the whole box puts its maximum on
        # the face q_k = hi_k (lo_k): drop the box if that face is shared with a neighbour (which
        # holds it), else keep only the face
        g_lo = np.where(sign[:, None] > 0, d_lo, -d_hi)
        g_hi = np.where(sign[:, None] > 0, d_hi, -d_lo)
        inc, dec = g_lo > 0.0, g_hi < 0.0
        interior_hi, interior_lo = hi < hi0, lo > lo0
        drop = ((inc & interior_hi) | (dec & interior_lo)).any(axis=1)
        go = ~settled & ~drop
        collapse = go[:, None] & ((inc & ~interior_hi & (lo < hi)) | (dec & ~interior_lo & (lo < hi)))
        collapsed = collapse.any(axis=1)
        lo = np.where(collapse & inc, hi, lo)
        hi = np.where(collapse & dec, lo, hi)
        # split the others along the variable contributing most to the width of their bound
        split = go & ~collapsed
        spread = np.where(use_alt[:, None], a_spread, np.maximum(np.abs(d_lo), np.abs(d_hi)) * radius)
        spread = spread + 1e-300 * (hi - lo) / width0  # no gradient information: the widest side
        dim = np.argmax(spread, axis=1)
        r = rows[split]
        mid = 0.5 * (lo[r, dim[split]] + hi[r, dim[split]])
        lo_a, hi_a = lo[split].copy(), hi[split].copy()
        hi_a[np.arange(r.size), dim[split]] = mid
        lo_b, hi_b = lo[split].copy(), hi[split].copy()
        lo_b[np.arange(r.size), dim[split]] = mid
        pool_lo = np.concatenate([pool_lo, lo[collapsed], lo_a, lo_b])
        pool_hi = np.concatenate([pool_hi, hi[collapsed], hi_a, hi_b])
        pool_prob = np.concatenate([pool_prob, prob[collapsed], prob[split], prob[split]])
        pool_upper = np.concatenate([pool_upper, upper[collapsed], upper[split], upper[split]])
    complete = bool(np.all(closed <= (1.0 + rtol) * best + atol))
    proven = np.maximum(closed, best)
    pairs = [BoundPair(names[k], float(best[k]), float(proven[k]), tuple(float(x) for x in best_q[k]))
             for k in range(nq)]
    return ProvenBounds(omega=tuple(pairs[:n]), column=tuple(pairs[n:2 * n]), jacobian2=pairs[-1], rtol=float(rtol),
                        boxes=boxes, seconds=time.perf_counter() - start, complete=complete,
                        lower=tuple(lo0.tolist()), upper=tuple(hi0.tolist()))
