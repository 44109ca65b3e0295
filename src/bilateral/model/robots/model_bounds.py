"""Theorem 1's model constants of a robot, each with how it was obtained.

Per robot the certificate needs ``Omega_i = sup_q |g_i(q)|`` [N m] (Property 4), the per-joint
column bounds ``J_i,max = max_j sup_q |J_ji(q)|`` [m] (whose maximum is the paper's ``J_max``,
defined below (38)), and ``J2_max = sup_q max_{i,a} |(J^T J)_ia(q)|`` [m^2] (the ``J^(2)_max`` of
(30)-(31)). :func:`model_bounds` gives them in one of three ways, stated in
:attr:`ModelBounds.kind`:

* ``"closed form"`` -- a planar chain (no joint limits): every supremum is attained with the chain
  stretched (:meth:`bilateral.model.robots.planar.PlanarChain.gravity_bounds`, ``jacobian_bounds``;
  ``J_i,max = sum_{a >= i} L_a``, attained with links ``i..n`` vertical);
* ``"proven"`` -- any URDF robot: an upper bound proven over the joint-limit box by interval
  branch-and-bound (:func:`bilateral.model.robots.proven_bounds.proven_bounds`), with the best value
  attained beside it and the gap between them below ``rtol`` (default 1 %);
* ``"sampled"`` -- only when asked for speed: the attained values of that computation without the
  branch-and-bound (a Sobol' sample and local ascents): estimates from below, **not a proof**.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["BOUND_KINDS", "ModelBounds", "model_bounds"]

#: the ways a URDF robot's bounds can be asked for (a planar chain's are always closed forms)
BOUND_KINDS = ("proven", "sampled")


@dataclass(frozen=True)
class ModelBounds:
    """The model constants of one robot: the value used by the certificate and the largest value
    attained at some configuration (equal for closed forms; ``attained <= sup <= bound``)."""

    omega: tuple[float, ...]
    omega_attained: tuple[float, ...]
    column: tuple[float, ...]
    column_attained: tuple[float, ...]
    jacobian2: float
    jacobian2_attained: float
    kind: str
    method: str
    gap: float

    @property
    def jacobian_max(self) -> float:
        """``J_max = max_i J_i,max`` [m]."""
        return max(self.column)

    @property
    def is_proof(self) -> bool:
        return self.kind in ("closed form", "proven")


def _planar(chain) -> ModelBounds:
    omega = tuple(float(x) for x in chain.gravity_bounds())
    jmax, j2max = chain.jacobian_bounds()
    lengths = np.asarray(chain.lengths, dtype=float)
    column = tuple(float(np.sum(lengths[i:])) for i in range(lengths.size))
    assert abs(column[0] - jmax) <= 1e-12 * jmax
    return ModelBounds(omega, omega, column, column, float(j2max), float(j2max), "closed form",
                       "closed form (planar chain: suprema attained with the chain stretched)", 0.0)


@functools.lru_cache(maxsize=32)
def _urdf(chain, kind: str, rtol: float) -> ModelBounds:
    from bilateral.model.robots import bounds_cache
    from bilateral.model.robots.proven_bounds import MAX_BOXES, SAMPLES, proven_bounds

    tree = chain.kinematic_tree()
    if kind == "sampled":
        pb = proven_bounds(tree, rtol=rtol, max_boxes=0)
        pick = "attained"
        method = ("sampled estimate over the URDF joint limits (Sobol' sample and local ascents; values attained, "
                  "a bound missed by the sample is underestimated): not a proof")
    else:
        arguments: dict = {"rtol": rtol, "max_boxes": MAX_BOXES, "samples": SAMPLES, "seed": 0}
        key = bounds_cache.cache_key(tree, **arguments)
        cached = bounds_cache.load(key)
        pb = cached if cached is not None else proven_bounds(tree, **arguments)
        if cached is None:
            bounds_cache.store(key, pb)
        pick = "proven"
        method = pb.describe()
    return ModelBounds(
        omega=tuple(getattr(b, pick) for b in pb.omega), omega_attained=tuple(b.attained for b in pb.omega),
        column=tuple(getattr(b, pick) for b in pb.column), column_attained=tuple(b.attained for b in pb.column),
        jacobian2=getattr(pb.jacobian2, pick), jacobian2_attained=pb.jacobian2.attained, kind=kind, method=method,
        gap=0.0 if kind == "sampled" else float(pb.worst_gap))


def model_bounds(chain, kind: str = "proven", rtol: float = 0.01) -> ModelBounds:
    """The model constants of ``chain`` (a :class:`~bilateral.model.robots.planar.PlanarChain` or a
    :class:`~bilateral.model.robots.urdf.UrdfChain`).

    Parameters
    ----------
    chain : PlanarChain or UrdfChain
    kind : {"proven", "sampled"}
        For a URDF robot: proven upper bounds (default) or sampled estimates (fast, not a proof).
        A planar chain's closed forms are exact either way.
    rtol : float
        Relative gap between attained and proven values the branch-and-bound closes (> 0).

    Returns
    -------
    ModelBounds
        Cached per chain, kind and ``rtol`` (the chain is an immutable model).
    """
    if kind not in BOUND_KINDS:
        raise ValueError(f"bounds = {kind!r}: expected one of {', '.join(map(repr, BOUND_KINDS))}")
    if not hasattr(chain, "kinematic_tree"):
        return _planar(chain)
    return _urdf(chain, kind, float(rtol))
