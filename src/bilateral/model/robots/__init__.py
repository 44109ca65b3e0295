"""The robots: planar chains in closed form, URDF robots through Pinocchio as kinematic trees,
their terms in NumPy, and their model bounds (proven over the joint limits, or sampled)."""

from __future__ import annotations

import functools

__all__ = ["robot_terms"]


def robot_terms(robot):
    """``robot.terms`` for one computation: a :class:`UrdfChain`'s bound to a Data of its own
    (:meth:`UrdfChain.create_data`), any other robot's (e.g. a planar chain, pure) as it is.

    Returns
    -------
    callable
        ``(q, qd) -> M, C, G, X, J, Jdot``.
    """
    create = getattr(robot, "create_data", None)
    if create is None:
        return robot.terms
    return functools.partial(robot.terms, data=create())
