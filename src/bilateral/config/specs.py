"""The resolved, immutable parts of a scenario: its robots, driver, solver, network,
controller and sub-task specs (SI units). The declarations (:mod:`bilateral.config.declarations`)
build them from a file's tables; :class:`bilateral.config.scenario.Scenario` composes them."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from bilateral.model.network import Bernoulli, LinkModel
from bilateral.model.robots.planar import PlanarChain

__all__ = ["CONTROLLER_SPECS", "ControllerSpec", "DriverSpec", "NetworkSpec", "NpdSpec", "PdJointSpec", "PdSpec",
           "RobotSpec", "SolverSpec", "SubtaskSpec", "TdpaSpec", "UrdfRobotSpec", "WaveSpec"]


# ----------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class DriverSpec:
    """The robot a live node drives (``[local.driver]``, ``[remote.driver]``): ``kind`` one of
    :data:`bilateral.live.drivers.DRIVER_KINDS`; ``substeps``: MuJoCo steps per tick; ``host``,
    ``torque_rate`` [N m/s]: a Franka arm's address and torque-rate limit."""

    kind: str = "simulated"
    substeps: int = 4
    host: str = "127.0.0.1"
    torque_rate: float = 1000.0

    def options(self) -> dict:
        """The keyword options of the driver kind (:func:`bilateral.live.drivers.make_driver`)."""
        if self.kind == "mujoco":
            return {"substeps": self.substeps}
        if self.kind == "franka":
            return {"host": self.host, "torque_rate": self.torque_rate}
        return {}


@dataclass(frozen=True)
class RobotSpec:
    """One manipulator: model, geometry [m], masses [kg], gravity [m/s^2], torque limits
    ``B_i`` [N m], initial joint angles [rad] and rates [rad/s], the driver of a live node."""

    model: str
    link_lengths: tuple[float, ...]
    link_masses: tuple[float, ...]
    gravity: float
    torque_limit: tuple[float, ...]
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    driver: DriverSpec = DriverSpec()

    @property
    def dof(self) -> int:
        return len(self.link_lengths)

    @property
    def task_axes(self) -> tuple[str, ...]:
        """World axes of the task space: a planar chain moves in the vertical (x, y) plane."""
        return ("x", "y")

    def chain(self) -> PlanarChain:
        """The robot model (immutable: its arrays are read-only, so one is shared by every spec
        with the same parameters; a sweep builds it once, not once per point and use)."""
        return _planar_chain(self.link_lengths, self.link_masses, self.gravity, self.model)


@functools.lru_cache(maxsize=256)
def _planar_chain(link_lengths: tuple[float, ...], link_masses: tuple[float, ...], gravity: float,
                  model: str) -> PlanarChain:
    return PlanarChain(link_lengths, link_masses, gravity, model)


@dataclass(frozen=True)
class UrdfRobotSpec:
    """A manipulator from a URDF file (``model = "urdf"``), through Pinocchio.

    ``urdf`` is the resolved path of the file; ``end_effector`` the frame whose position is
    ``X``; ``task_axes`` the world axes of the task space; ``gravity`` the world gravity vector
    [m/s^2]; ``torque_limit`` ``B_i`` [N m] (the URDF's ``<limit effort>`` when the file says
    ``"urdf"``); ``q0`` [rad], ``qd0`` [rad/s]. Joint limits come from the URDF.
    """

    model: str
    urdf: str
    end_effector: str
    task_axes: tuple[str, ...]
    gravity: tuple[float, float, float]
    torque_limit: tuple[float, ...]
    q0: tuple[float, ...]
    qd0: tuple[float, ...]
    driver: DriverSpec = DriverSpec()
    torque_limit_from_urdf: bool = False

    @property
    def dof(self) -> int:
        return len(self.q0)

    def chain(self):
        """The robot model (a :class:`bilateral.model.robots.urdf.UrdfChain`, loaded once per file
        version). Immutable and possibly shared (both robots from one file get the same
        object); each computation makes its own Pinocchio Data (``chain.create_data()``)."""
        return _urdf_chain(self.urdf, self.end_effector, self.task_axes, self.gravity)


def _urdf_chain(urdf: str, end_effector: str, task_axes: tuple[str, ...], gravity: tuple[float, float, float]):
    """The :class:`bilateral.model.robots.urdf.UrdfChain` of a URDF robot, cached: a chain is a model
    only (a Pinocchio Model, no Data), so sharing it between robots and runs is safe. The key
    includes the file's modification time and size, so an edited file is loaded again."""
    try:
        st = Path(urdf).stat()
        version = (st.st_mtime_ns, st.st_size)
    except OSError:
        version = None  # UrdfChain reports the missing file
    return _load_urdf_chain(urdf, end_effector, task_axes, gravity, version)


@functools.lru_cache(maxsize=32)
def _load_urdf_chain(urdf: str, end_effector: str, task_axes: tuple[str, ...], gravity: tuple[float, float, float],
                     version: tuple[int, int] | None):
    from bilateral.model.robots.urdf import UrdfChain

    return UrdfChain(urdf, end_effector, task_axes, gravity)


@dataclass(frozen=True)
class SolverSpec:
    """Integration settings: ``method`` (``"auto"``: adaptive ROS34PW2 with tolerances
    ``rtol`` and ``atol`` [rad, rad/s] and at most ``max_step`` [s] per step,
    :mod:`bilateral.sim.rosenbrock`; ``"rk4"``: fixed step ``step`` [s], None: chosen per
    scenario), the output interval ``record_every`` [s] and the joint-rate bound [rad/s]
    beyond which a run is declared diverged."""

    step: float | None = None
    record_every: float = 0.01
    method: str = "auto"
    rtol: float = 1.0e-6
    atol: float = 1.0e-8
    max_step: float | None = None
    divergence_rate: float = 1.0e3


@dataclass(frozen=True)
class NetworkSpec:
    """The packet network of a live run (``[network]``; :mod:`bilateral.model.network`): each
    side sends ``rate`` packets per second [Hz]; each direction adds to its delay profile a
    shifted-gamma jitter (``jitter_shift`` [s] + Gamma(``jitter_shape``, ``jitter_scale`` [s])),
    loses packets by ``loss`` (Bernoulli or Gilbert-Elliott), duplicates with probability
    ``duplicate`` and holds a packet ``reorder_delay`` [s] more with probability ``reorder``."""

    rate: float = 1000.0
    jitter_shift: float = 0.0
    jitter_shape: float = 0.0
    jitter_scale: float = 0.0
    loss: Any = field(default_factory=lambda: Bernoulli(0.0))
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_delay: float = 0.0

    def link_model(self, delay: Any):
        """The :class:`bilateral.model.network.LinkModel` of one direction whose delay profile is ``delay``."""
        return LinkModel(delay, self.jitter_shift, self.jitter_shape, self.jitter_scale, self.loss,
                         self.duplicate, self.reorder, self.reorder_delay)


@dataclass(frozen=True)
class ControllerSpec:
    """What every control law has: the task-space coupling ``phi P(e)`` of eq. (7) (``phi`` per
    task axis [N/m], the shaping ``P``, its amplitude ``b`` and width ``width`` [m]; zero for the
    laws without one) and the joint damping ``sigma_local``, ``sigma_remote`` per joint
    [N m s/rad]. Each controller kind is a subclass holding its own fields and saying its
    ``kind`` (:data:`CONTROLLER_SPECS`); :meth:`as_kind` makes another kind from the same gains."""

    phi: tuple[float, ...]
    shaping: str
    b: float
    sigma_local: tuple[float, ...]
    sigma_remote: tuple[float, ...]
    width: float = 1.0  # the shaping's width w [m]: P(e) = b w atan(e / w) (docs/shaping-width.md)
    kind: str = field(default="", init=False)  # set by each kind's class, never by a caller

    def as_kind(self, kind: str, **changes: Any) -> ControllerSpec:
        """A controller of ``kind`` with this one's coupling and damping, and ``changes`` (its own
        fields, or other gains); a field of another kind is refused (``TypeError``)."""
        common = {f.name: getattr(self, f.name) for f in fields(ControllerSpec) if f.init}
        return CONTROLLER_SPECS[kind](**(common | changes))


@dataclass(frozen=True)
class NpdSpec(ControllerSpec):
    """``"npd"``: the paper's law, eq. (7), with a bounded ``P`` (``"atan"``, ``"tanh"``)."""

    kind: str = field(default="npd", init=False)


@dataclass(frozen=True)
class PdSpec(ControllerSpec):
    """``"pd"``: the classical task-space P+D law ``tau = -Theta - J^T K_p e - Sigma phi``, stored
    as ``phi = K_p`` [N/m] with a linear ``P`` (shaping ``"linear"``, ``b`` = 1)."""

    kind: str = field(default="pd", init=False)


@dataclass(frozen=True)
class WaveSpec(ControllerSpec):
    """``"wave"``: wave variables in the task space (:mod:`bilateral.model.controllers.baselines`;
    ``phi`` = 0): the wave impedance [N s/m], the drift correction's rate [1/s], the remote PD
    tracking the velocity command [N/m, N s/m] and the received waves' scaling."""

    wave_impedance: float = 2.0
    drift_gain: float = 0.0
    remote_kp: float = 20.0
    remote_kd: float = 2.0
    wave_scaling: str = "time-varying"  # "time-varying" (sqrt(1 - d')) or "none"
    kind: str = field(default="wave", init=False)


@dataclass(frozen=True)
class TdpaSpec(ControllerSpec):
    """``"tdpa"``: eq. (7)'s coupling made passive by the time-domain passivity approach, with the
    passivity controller's energy margin [J]."""

    energy_margin: float = 0.01
    kind: str = field(default="tdpa", init=False)


@dataclass(frozen=True)
class PdJointSpec(ControllerSpec):
    """``"pd-joint"``: joint-space P+d (``phi`` = 0) with the joint stiffness ``joint_kp`` [N m/rad]."""

    joint_kp: float = 0.0
    kind: str = field(default="pd-joint", init=False)


#: the spec class of each controller kind (the declarations build these; ``as_kind`` looks here)
CONTROLLER_SPECS: dict[str, type[ControllerSpec]] = {
    "npd": NpdSpec, "pd": PdSpec, "wave": WaveSpec, "tdpa": TdpaSpec, "pd-joint": PdJointSpec}


@dataclass(frozen=True)
class SubtaskSpec:
    """The remote robot's sub-task cost ``f(q_r)`` (see :mod:`bilateral.model.subtask`)."""

    kind: str = "none"
    Q: tuple[tuple[float, ...], ...] | None = None
    c: tuple[float, ...] | None = None
    center: tuple[float, ...] | None = None
    weight: tuple[float, ...] | None = None
    gain: float = 1.0
