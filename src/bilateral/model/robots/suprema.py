"""Numeric suprema of the model bounds over a joint-limit box.

Theorem 1 needs three model constants per robot:

* ``Omega_i = sup_q |g_i(q)|`` [N m], the gravity bound of Property 4, used through
  ``Omega_max = max_i Omega_i`` in condition (38);
* ``J_max = max_{j,i} sup_q |J_ji(q)|`` [m], defined below (38) (task-space Jacobian ``J``,
  shape ``(z, n)``), used in (30) and (38);
* ``J2_max = sup_q max_{i,a} |(J^T J)_ia(q)|`` [m^2], the bound ``J^(2)_max`` of ``J^(2) = J^T J``
  used in (30) and (31); the appendix gives its closed form for the planar arms of Section 6
  (eqs. (A.20)-(A.21) and (A.24)-(A.26)).

For planar chains these are closed forms (:meth:`bilateral.model.robots.planar.PlanarChain.gravity_bounds`
and :meth:`~bilateral.model.robots.planar.PlanarChain.jacobian_bounds`). For a general manipulator
(e.g. a URDF arm through Pinocchio) :func:`numeric_suprema` estimates them over the box
``lower <= q <= upper`` of joint limits: a dense quasi-random sample of the box followed by a
bounded local optimisation from the best samples.

The result is an *estimate from below*: every reported value is attained at the reported
configuration, so it never exceeds the true supremum, but a global maximum missed by the
sample and by the local searches would be underestimated. A certificate built on it is as
trustworthy as that search; add a margin where that matters.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import cKDTree
from scipy.stats import qmc

__all__ = ["Suprema", "numeric_suprema", "robot_suprema"]

#: the box corners are added to the sample up to this many joints (2**n corners)
MAX_CORNER_DOF = 10
#: a J or J^T J element is refined if its best sample is within this fraction of its matrix's best
ELEMENT_WINDOW = 0.1
#: the bounded local optimiser of :func:`scipy.optimize.minimize` and its options. SLSQP rather
#: than L-BFGS-B: equally accurate here, but L-BFGS-B calls multi-threaded BLAS on its tiny
#: matrices, which made it 5-10x slower in wall time on a loaded machine.
LOCAL_METHOD = "SLSQP"
LOCAL_OPTIONS = {"ftol": 1e-15, "maxiter": 200}


@dataclass(frozen=True)
class Suprema:
    """Numeric estimates of the model bounds of Theorem 1 over a joint-limit box.

    Attributes
    ----------
    omega : (n,) float array
        ``Omega_i ~ sup_q |g_i(q)|`` per joint [N m] (Property 4).
    jacobian_max : float
        ``J_max ~ sup_q max_{j,i} |J_ji(q)|`` [m] (definition below (38)).
    jacobian2_max : float
        ``J2_max ~ sup_q max_{i,a} |(J^T J)_ia(q)|`` [m^2] (``J^(2)_max`` of (30)-(31)).
    method : str
        How the values were computed (sample, seed, refinement); they are estimates, i.e.
        lower bounds of the true suprema.
    argmax : dict of str to (n,) float array
        The configuration [rad] attaining each reported value, keys ``"omega1"`` ...
        ``"omega<n>"``, ``"jacobian_max"`` and ``"jacobian2_max"``.
    """

    omega: np.ndarray
    jacobian_max: float
    jacobian2_max: float
    method: str
    argmax: dict[str, np.ndarray]

    @property
    def omega_max(self) -> float:
        """``Omega_max = max_i Omega_i`` [N m], as used in (38)."""
        return float(np.max(self.omega))


def _box(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """Validated float copies of the joint-limit box."""
    arrays = []
    for name, value in (("lower", lower), ("upper", upper)):
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{name} = {value!r}: expected a sequence of joint limits [rad]") from None
        if arr.ndim != 1 or arr.size < 1:
            raise ValueError(f"{name} = {value!r}: expected a non-empty 1-D sequence of joint limits [rad]")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} = {arr.tolist()}: joint limits must be finite")
        arrays.append(arr)
    lo, hi = arrays
    if lo.shape != hi.shape:
        raise ValueError(f"lower has {lo.size} joints but upper has {hi.size}: lower = {lo.tolist()}, "
                         f"upper = {hi.tolist()}")
    bad = np.flatnonzero(~(lo < hi))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"lower[{i}] = {float(lo[i])!r} must be < upper[{i}] = {float(hi[i])!r} "
                         f"(lower = {lo.tolist()}, upper = {hi.tolist()})")
    return lo, hi


def _count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} = {value!r}: expected an integer >= {minimum}")
    return int(value)


def _sobol(n: int, samples: int, seed: int) -> np.ndarray:
    """The first ``samples`` points of a scrambled Sobol' sequence in ``[0, 1)^n``."""
    key = "rng" if "rng" in inspect.signature(qmc.Sobol).parameters else "seed"
    engine = qmc.Sobol(n, scramble=True, **{key: np.random.default_rng(seed)})
    return engine.random_base2(max(0, math.ceil(math.log2(samples))))[:samples]


def _sample_points(lo: np.ndarray, hi: np.ndarray, samples: int, seed: int) -> np.ndarray:
    """Sobol' points scaled to the box, then the centre and (for small n) the corners."""
    n = lo.size
    pts = [lo + _sobol(n, samples, seed) * (hi - lo), 0.5 * (lo + hi)[None, :]]
    if n <= MAX_CORNER_DOF:
        bits = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1
        pts.append(np.where(bits == 1, hi, lo))
    return np.concatenate(pts)


def _starts(values: np.ndarray, U: np.ndarray, tree: cKDTree, k: int) -> np.ndarray:
    """Indices of the ``k`` best *topographical peaks* among the samples, best first.

    A sample is a peak when its value is not below that of any of its ``2 n`` nearest
    neighbours in box units (``U``, the samples mapped to [0, 1]^n; ``tree`` indexes ``U``), a
    sample estimate of a local maximum (Toern's topographical multistart). Starting from
    distinct peaks rather than from the best samples, which tend to crowd on one hill, spreads
    the local searches over distinct local maxima. At most the ``64 k`` best samples are
    examined; if they hold fewer than ``k`` peaks the best non-peaks fill the list.
    """
    S, n = U.shape
    k = min(k, S)
    m = min(S, 64 * k)
    cand = np.argpartition(-values, m - 1)[:m] if m < S else np.arange(S)
    cand = cand[np.argsort(-values[cand], kind="stable")]
    nb = min(S, 2 * n + 1)  # the point itself and its 2n neighbours
    if nb == 1:
        return cand[:k]
    peaks: list[np.ndarray] = []
    found = 0
    for lo in range(0, m, 8 * k):  # the best candidates first: usually one chunk suffices
        chunk = cand[lo:lo + 8 * k]
        _, idx = tree.query(U[chunk], k=nb)
        peaks.append(chunk[values[chunk] >= values[idx].max(axis=1)])
        found += peaks[-1].size
        if found >= k:
            break
    peaks_all = np.concatenate(peaks)[:k]
    return np.concatenate([peaks_all, cand[~np.isin(cand, peaks_all)]])[:k]


def _fd_objective(elements: Callable[[np.ndarray], np.ndarray], e: int, factor: float,
                  upper: np.ndarray) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """``q -> (factor * elements(q)[e], gradient)`` by forward differences inside the box.

    The step is ``sqrt(eps) * max(1, |q_i|)``, taken backwards where a forward step would leave
    the box through ``upper`` (the box is wider than any such step).
    """
    root_eps = math.sqrt(np.finfo(float).eps)

    def fun(q):
        q = np.array(q, dtype=float)
        f0 = factor * float(elements(q)[e])
        grad = np.empty(q.size)
        for i in range(q.size):
            qi = q[i]
            h = root_eps * max(1.0, abs(qi))
            if qi + h > upper[i]:
                h = -h
            q[i] = qi + h
            grad[i] = (factor * float(elements(q)[e]) - f0) / (q[i] - qi)
            q[i] = qi
        return f0, grad

    return fun



def _row(f, i: int, q: np.ndarray) -> np.ndarray:
    """Element ``i`` of ``f(q)``, as a one-element array (one signed element to maximise)."""
    return f(q)[i:i + 1]

def numeric_suprema(
    gravity: Callable[[np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], np.ndarray],
    lower,
    upper,
    *,
    samples: int = 20000,
    seed: int = 0,
    refine: int = 8,
) -> Suprema:
    """Estimate ``Omega_i``, ``J_max`` and ``J2_max`` over the box ``lower <= q <= upper``.

    ``Omega_i = sup_q |g_i(q)|`` [N m] is the gravity bound of Property 4; ``J_max =
    max_{j,i} sup_q |J_ji(q)|`` [m] and ``J2_max = sup_q max_{i,a} |(J^T J)_ia(q)|`` [m^2] are the
    Jacobian bounds of conditions (30), (31) and (38) (closed forms for the planar arms in
    eqs. (A.21) and (A.26)).

    Method:

    1. *Sample.* The callables are evaluated on the first ``samples`` points of a scrambled
       Sobol' sequence (``scipy.stats.qmc.Sobol``, scrambling seeded by ``seed``) scaled to the
       box, on its centre and, for ``n <= 10``, on its ``2**n`` corners.
    2. *Refine.* ``|g_i|`` and the maxima of moduli of the elements of ``J`` and ``J^T J`` are
       not smooth, so the searches run on the smooth *signed* elements ``+-g_i``, ``+-J_ji``
       and ``+-(J^T J)_ia`` (``i <= a``). Every signed element whose best sample is within
       ``ELEMENT_WINDOW`` (10 %) of the best sample of its quantity gets ``refine`` bounded
       local searches (``scipy.optimize.minimize``, method ``LOCAL_METHOD``, the box as bounds,
       forward-difference gradients), started from its best sampled local maxima (samples not
       below any of their ``2 n`` nearest neighbours: topographical multistart) or, failing
       enough of those, its best samples.
    3. *Keep the best.* The quantity is re-evaluated at every local optimum (clipped to the
       box) and the largest value found, sampled or refined, is reported with its
       configuration; it is never below the best sample.

    Parameters
    ----------
    gravity : callable
        ``gravity(q) -> (n,)``: the gravity torque vector ``G(q)`` [N m] at joint
        configuration ``q`` [rad], e.g. Pinocchio's ``computeGeneralizedGravity``.
    jacobian : callable
        ``jacobian(q) -> (z, n)``: the task-space Jacobian ``J(q)`` [m/rad] (``z`` = 2 or 3).
    lower, upper : (n,) array_like
        Joint limits [rad]: finite, ``lower < upper`` element-wise, ``n >= 1``.
    samples : int, default 20000
        Number of quasi-random sample configurations (>= 1).
    seed : int, default 0
        Seed of the Sobol' scrambling (>= 0); the result is a deterministic function of the
        inputs and the seed.
    refine : int, default 8
        Local searches per scalar function (>= 0; 0 reports the best sample).

    Returns
    -------
    Suprema
        The estimates, their argmax configurations and a description of the method. Every
        value is attained at its ``argmax``, hence a *lower bound* of the true supremum.

    Raises
    ------
    ValueError
        Invalid ``lower``/``upper``/``samples``/``seed``/``refine``, or callables whose outputs
        have the wrong shape or are not finite.

    Notes
    -----
    Cost: ``samples + 1 + 2**n`` calls of each callable for the sample, then typically
    20-40 SLSQP iterations of ``n + 1`` calls of one of them per local search, about
    ``2 (n + 2) refine`` searches. Measured with the defaults: ~0.8 s for a 7-joint
    Pinocchio arm with ~3 us gravity and ~5 us Jacobian calls (192 searches), ~0.5 s for
    the Panda URDF, ~0.2 s for the 3-link planar chain.
    """
    lo, hi = _box(lower, upper)
    samples = _count("samples", samples, 1)
    refine = _count("refine", refine, 0)
    seed = _count("seed", seed, 0)
    n = lo.size

    def eval_g(q: np.ndarray) -> np.ndarray:
        g = np.asarray(gravity(q), dtype=float)
        if g.shape != (n,):
            raise ValueError(f"gravity(q) returned shape {g.shape}: expected ({n},) for n = {n} joints")
        return g

    z_dim: list[int] = []

    def eval_j(q: np.ndarray) -> np.ndarray:
        J = np.asarray(jacobian(q), dtype=float)
        if J.ndim != 2 or J.shape[1] != n or J.shape[0] < 1 or (z_dim and J.shape[0] != z_dim[0]):
            want = f"({z_dim[0]}, {n})" if z_dim else f"(z, {n})"
            raise ValueError(f"jacobian(q) returned shape {J.shape}: expected {want} for n = {n} joints")
        return J

    # ---- 1. sample ---------------------------------------------------------------------------
    Q = _sample_points(lo, hi, samples, seed)
    U = (Q - lo) / (hi - lo)
    tree = cKDTree(U)
    S = Q.shape[0]
    z_dim.append(eval_j(Q[0]).shape[0])
    z = z_dim[0]
    G = np.empty((S, n))
    JJ = np.empty((S, z, n))
    for s in range(S):
        q = Q[s]
        G[s] = eval_g(q)
        JJ[s] = eval_j(q)
    for name, arr in (("gravity", G), ("jacobian", JJ)):
        finite = np.all(np.isfinite(arr.reshape(S, -1)), axis=1)
        if not finite.all():
            q_bad = Q[int(np.flatnonzero(~finite)[0])]
            raise ValueError(f"{name}(q) is not finite at q = {q_bad.tolist()}")
    iu, ia = np.triu_indices(n)
    J2 = np.einsum("sji,sja->sia", JJ, JJ)[:, iu, ia]  # (S, n(n+1)/2): J^T J is symmetric

    # ---- 2. refine ---------------------------------------------------------------------------
    bounds = list(zip(lo.tolist(), hi.tolist()))
    n_searches = 0

    def maximise(elements: Callable[[np.ndarray], np.ndarray], sampled: np.ndarray) -> tuple[float, np.ndarray]:
        """``sup_q max_e |elements(q)_e|`` from the samples ``sampled[s, e] = elements(Q[s])_e``.

        The candidates are the smooth signed functions ``+-elements(q)_e``: every one whose best
        sample is within ``ELEMENT_WINDOW`` of the best sample overall gets ``refine`` local
        searches from its best sampled peaks. Returns the largest value found (sampled or
        refined) and its configuration.
        """
        nonlocal n_searches
        absvals = np.abs(sampled)
        per_sample = absvals.max(axis=1)
        best = int(np.argmax(per_sample))
        best_v, best_q = float(per_sample[best]), Q[best].copy()
        if refine == 0 or best_v == 0.0:
            return best_v, best_q
        signed = np.concatenate([sampled, -sampled], axis=1)  # columns e and m + e: +f_e and -f_e
        m = sampled.shape[1]
        tops = signed.max(axis=0)
        for c in np.argsort(-tops, kind="stable"):
            if tops[c] < (1.0 - ELEMENT_WINDOW) * best_v:
                break
            e, sign, scale = int(c % m), (1.0 if c < m else -1.0), float(tops[c])
            objective = _fd_objective(elements, e, -sign / scale, hi)  # ~ -1 near the maximum
            for s in _starts(signed[:, c], U, tree, refine):
                res = minimize(objective, Q[s], jac=True, method=LOCAL_METHOD, bounds=bounds,
                               options=LOCAL_OPTIONS)
                n_searches += 1
                x = np.clip(res.x, lo, hi)
                v = float(np.max(np.abs(elements(x))))
                if v > best_v:
                    best_v, best_q = v, x
        return best_v, best_q

    omega = np.empty(n)
    argmax: dict[str, np.ndarray] = {}
    for i in range(n):
        omega[i], argmax[f"omega{i + 1}"] = maximise(functools.partial(_row, eval_g, i), G[:, i:i + 1])

    def j2_elements(q):
        J = eval_j(q)
        return (J.T @ J)[iu, ia]

    results = {"jacobian_max": maximise(lambda q: eval_j(q).ravel(), JJ.reshape(S, -1)),
               "jacobian2_max": maximise(j2_elements, J2)}
    jmax, argmax["jacobian_max"] = results["jacobian_max"]
    j2max, argmax["jacobian2_max"] = results["jacobian2_max"]
    for arr in (omega, *argmax.values()):
        arr.flags.writeable = False

    corners = f", its centre and its {2**n} corners" if n <= MAX_CORNER_DOF else " and its centre"
    method = (f"numeric estimate, a lower bound of the true supremum (attained at argmax): best of "
              f"{samples} scrambled Sobol' points (scipy.stats.qmc, seed {seed}) of the joint-limit box"
              f"{corners} ({S} configurations), refined by bounded {LOCAL_METHOD} searches "
              f"(forward-difference gradients) from the {min(refine, S)} best sampled local maxima (peaks among "
              f"{min(S, 2 * n + 1) - 1} nearest neighbours) of each signed element +-g_i, +-J_ji, "
              f"+-(J^T J)_ia within {ELEMENT_WINDOW:.0%} of its quantity's best sample "
              f"({n_searches} local searches)")
    return Suprema(omega=omega, jacobian_max=float(jmax), jacobian2_max=float(j2max), method=method,
                   argmax=argmax)


def robot_suprema(robot, lower=None, upper=None, **kwargs) -> Suprema:
    """:func:`numeric_suprema` of a robot with the ``terms(q, qd) -> M, C, G, X, J, Jdot`` interface.

    Parameters
    ----------
    robot : PlanarChain or UrdfChain
        Anything with ``dof`` and ``terms``; ``G`` [N m] and ``J`` [m/rad] are taken at ``qd = 0``
        (a URDF robot's through a Pinocchio Data of this computation's own).
    lower, upper : (n,) array_like, optional
        Joint limits [rad]; default: ``robot.position_limits`` (e.g. a URDF's ``<limit>``).
    **kwargs
        ``samples``, ``seed``, ``refine`` of :func:`numeric_suprema`.
    """
    if lower is None or upper is None:
        if not hasattr(robot, "position_limits"):
            raise ValueError(f"lower = {lower!r}, upper = {upper!r}: {type(robot).__name__} has no "
                             f"position_limits, give both joint-limit vectors")
        plo, phi = robot.position_limits
        lower = plo if lower is None else lower
        upper = phi if upper is None else upper
    from bilateral.model.robots import robot_terms

    zero = np.zeros(robot.dof)
    robot_terms_at = robot_terms(robot)
    cache: dict[str, object] = {"q": None, "terms": None}

    def terms(q):
        key = np.asarray(q, dtype=float).tobytes()
        if cache["q"] != key:  # the sample loop asks for G and J at the same q in turn
            cache["q"], cache["terms"] = key, robot_terms_at(q, zero)
        return cache["terms"]

    return numeric_suprema(lambda q: terms(q)[2], lambda q: terms(q)[4], lower, upper, **kwargs)
