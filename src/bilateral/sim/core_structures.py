"""A scenario's sides as the compiled core's structures (:mod:`bilateral._core`, built from
``src/core`` when the package is installed): one :class:`~bilateral._core.SideModel` per robot
(a planar chain from the plan's arrays, or a URDF robot's kinematic tree) with the law's gains
beside it, and the offline closed loop of both (:func:`closed_loop`). Every per-step
computation runs there: the offline integrators, the live sides and the console."""

from __future__ import annotations

import numpy as np

from bilateral._core import ClosedLoop, SideLaw, SideModel
from bilateral.model.robots.tree_dynamics import pack_tree
from bilateral.sim.layout import kernel_index

__all__ = ["closed_loop", "side_law", "side_model"]


def _array(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def side_model(plan, which: str, operator_encodings, tree=None, gravity_compensation: bool = True) -> SideModel:
    """The core's model of side ``which`` (``"local"`` or ``"remote"``) of a compiled ``plan``
    (:func:`bilateral.sim.plan.compile_plan`), with the operator's force profile per task axis
    in ``operator_encodings`` (:func:`bilateral.model.forces.encode_axis`): the plan's planar chain,
    or the :class:`bilateral.model.robots.kinematic_tree.KinematicTree` ``tree`` in the plan's task
    rows; ``gravity_compensation = False`` for a live robot that adds gravity itself (the law then
    leaves ``G`` out of eq. 7's ``-Theta``)."""
    remote = which == "remote"
    geometry, gravity, torque_limit = ((plan.rgeom, plan.rgrav, plan.rB) if remote
                                       else (plan.lgeom, plan.lgrav, plan.lB))
    robot: dict = {"geometry": _array(geometry)}
    if tree is not None:
        tf, ti = pack_tree(tree)
        robot = {"geometry": None, "tree_constants": tf, "tree_indices": ti,
                 "task_rows": np.array(plan.task_rows, dtype=np.int64)}
    return SideModel(**robot, gravity=float(gravity), is_remote=remote, gravity_compensation=gravity_compensation,
                           torque_limit=_array(torque_limit), subtask_code=int(plan.sub_code), Q=_array(plan.Q),
                           c=_array(plan.cvec), subtask_gain=float(plan.sub_gain), environment=int(plan.env_code),
                           environment_params=_array(plan.env_params),
                           operator_force=[_array(e) for e in operator_encodings])


def side_law(plan, which: str, operator_encodings, tree=None, gravity_compensation: bool = True) -> SideLaw:
    """The core's law (eq. 7) of side ``which`` with the plan's gains (``tree``,
    ``gravity_compensation``: as :func:`side_model`)."""
    sigma = plan.rsigma if which == "remote" else plan.lsigma
    return SideLaw(model=side_model(plan, which, operator_encodings, tree, gravity_compensation), phi=_array(plan.phi),
                           sigma=_array(sigma), shaping=int(plan.shaping_code), b=float(plan.b),
                   width=float(plan.width))


def closed_loop(plan, local_tree=None, remote_tree=None) -> ClosedLoop:
    """The core's offline closed loop of a ``plan``: both sides (the plan's planar chains, or the
    kinematic trees ``local_tree``, ``remote_tree`` of URDF robots:
    :meth:`bilateral.model.robots.urdf.UrdfChain.kinematic_tree`), the law's gains, the controller (its
    encoding ``plan.ctrl``), the two delay profiles, the run's limits and the layouts of
    :mod:`bilateral.sim.layout` evaluated for the plan's ``(n, m, z)``."""
    operator = tuple(plan.ops[:plan.z])
    at = kernel_index(plan.n, plan.m, plan.z)
    return ClosedLoop(
        local=side_model(plan, "local", operator, local_tree), remote=side_model(plan, "remote", operator, remote_tree),
        phi=_array(plan.phi), local_sigma=_array(plan.lsigma), remote_sigma=_array(plan.rsigma),
        shaping=int(plan.shaping_code), b=float(plan.b), width=float(plan.width), controller=_array(plan.ctrl),
        forward_code=int(plan.fwd_code), forward_params=_array(plan.fwd_params), backward_code=int(plan.bwd_code),
        backward_params=_array(plan.bwd_params), dmax_forward=float(plan.dmax_fwd),
        dmax_backward=float(plan.dmax_bwd), rate_limit=float(plan.rate_limit),
        state_offsets=at.state, history_offsets=at.history, aux_offsets=at.aux, row_offsets=at.row)
