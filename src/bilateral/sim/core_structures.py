"""A scenario's sides as the compiled core's structures (:mod:`bilateral._core`, built from
``src/core`` when the package is installed): one :class:`~bilateral._core.SideModel` per robot
from the plan's arrays, the law's gains beside it. Planar robots only, for now: the live side's
path is the first to run on the core (URDF robots and the offline loops still run on the
numba kernels, behind the differential tests of ``tests/test_core_side.py``)."""

from __future__ import annotations

import numpy as np

from bilateral._core import PlanarLaw, SideModel

__all__ = ["planar_law", "side_model"]


def _array(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def side_model(plan, which: str, operator_encodings) -> SideModel:
    """The core's model of side ``which`` (``"local"`` or ``"remote"``) of a compiled ``plan``
    (:func:`bilateral.sim.plan.compile_plan`), with the operator's force profile per task axis
    in ``operator_encodings`` (:func:`bilateral.forces.encode_axis`)."""
    remote = which == "remote"
    geometry, gravity, torque_limit = ((plan.rgeom, plan.rgrav, plan.rB) if remote
                                       else (plan.lgeom, plan.lgrav, plan.lB))
    return SideModel(geometry=_array(geometry), gravity=float(gravity), is_remote=remote,
                           torque_limit=_array(torque_limit), subtask_code=int(plan.sub_code), Q=_array(plan.Q),
                           c=_array(plan.cvec), subtask_gain=float(plan.sub_gain), environment=int(plan.env_code),
                           environment_params=_array(plan.env_params),
                           operator_force=[_array(e) for e in operator_encodings])


def planar_law(plan, which: str, operator_encodings) -> PlanarLaw:
    """The core's law (eq. 7) of side ``which`` with the plan's gains."""
    sigma = plan.rsigma if which == "remote" else plan.lsigma
    return PlanarLaw(model=side_model(plan, which, operator_encodings), phi=_array(plan.phi),
                           sigma=_array(sigma), shaping=int(plan.shaping_code), b=float(plan.b))
