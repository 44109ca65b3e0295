"""The scenario file (TOML): loading, the resolved form, and writing it back.

The fields of every table (keys, types, ranges, units, defaults, the cross-field rules) are
declared once in :mod:`bilateral.config.schema`, which drives parsing (:func:`parse_scenario`),
write-back (:func:`scenario_to_dict`), the sweep's override rules and ``bilateral list``. This
module holds the resolved, immutable classes (:class:`Scenario`, :class:`RobotSpec`, ...) and
composes them.

Every table rejects unknown keys; every value is checked for type, length and range, and
an error names the field (``ScenarioError: remote.link_masses[1] = -0.3: expected a number
> 0 (kg)``). Nothing in a scenario file is executed: delay expressions go through the
whitelisted parser of :mod:`bilateral.model.expression`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from bilateral.config import schema
from bilateral.config.schema import TASK_AXES, ScenarioError
from bilateral.model import forces as fo
from bilateral.model.controllers import controller as controller_entry
from bilateral.model.network import Bernoulli, LinkModel, NetworkDelay
from bilateral.model.robots.planar import PlanarChain

__all__ = [
    "CONTROLLER_KINDS",
    "LIVE_SCENARIOS",
    "ROBOT_MODELS",
    "SCENARIOS",
    "TASK_AXES",
    "ControllerSpec",
    "DriverSpec",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "SolverSpec",
    "SubtaskSpec",
    "UrdfRobotSpec",
    "check_solver_for_controller",
    "load_scenario",
    "parse_scenario",
    "scenario_to_dict",
]

ROBOT_MODELS = schema.kinds("local")  # ("planar", "planar-rods", "urdf")
CONTROLLER_KINDS = schema.kinds("controller")  # ("npd", "pd")
SCENARIOS = ("paper-s1", "paper-s2", "paper-s3", "panda-wall", "panda-wall-lan")  # the reproduction's
#: shipped scenarios made for a live pair on a real arm (loaded by name like the others)
LIVE_SCENARIOS = ("haptic-fr3",)
MAX_FILE_BYTES = 16 * 2**20  # a scenario file is a few kB; beyond this it is not one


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
    """The control law: ``"npd"`` (eq. 7) with ``phi`` per task axis [N/m], shaping ``P``,
    its amplitude ``b`` and width ``width`` [m]; or ``"pd"``, the classical task-space P+D law
    ``tau = -Theta - J^T K_p e - Sigma phi``, stored as ``phi = K_p`` [N/m] with a linear ``P``
    (shaping ``"linear"``); or a baseline scheme of :mod:`bilateral.model.controllers.baselines`:
    ``"wave"`` (``phi`` = 0), ``"tdpa"`` (eq. 7's coupling with ``phi``, ``P``, ``b``, made passive) or
    ``"pd-joint"`` (``phi`` = 0). Damping ``sigma_local``/``sigma_remote`` per joint [N m s/rad]."""

    kind: str
    phi: tuple[float, ...]
    shaping: str
    b: float
    sigma_local: tuple[float, ...]
    sigma_remote: tuple[float, ...]
    # the baseline schemes (bilateral.model.controllers.baselines); unused by "npd" and "pd"
    wave_impedance: float = 0.0  # "wave": b [N s/m]
    drift_gain: float = 0.0  # "wave": rate of the drift correction of the remote command [1/s]
    remote_kp: float = 0.0  # "wave": the remote PD tracking the velocity command [N/m]
    remote_kd: float = 0.0  # [N s/m]
    wave_scaling: str = "time-varying"  # "wave": "time-varying" (sqrt(1 - d')) or "none"
    energy_margin: float = 0.0  # "tdpa": the passivity controller's margin eps [J]
    joint_kp: float = 0.0  # "pd-joint": the joint stiffness K [N m/rad]
    width: float = 1.0  # "npd", "tdpa": the shaping's width w [m]: P(e) = b w atan(e / w)


@dataclass(frozen=True)
class SubtaskSpec:
    """The remote robot's sub-task cost ``f(q_r)`` (see :mod:`bilateral.model.subtask`)."""

    kind: str = "none"
    Q: tuple[tuple[float, ...], ...] | None = None
    c: tuple[float, ...] | None = None
    center: tuple[float, ...] | None = None
    weight: tuple[float, ...] | None = None
    gain: float = 1.0


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario (SI units). Immutable."""

    name: str
    duration: float
    seed: int
    solver: SolverSpec
    local: RobotSpec
    remote: RobotSpec
    forward: Any  # a delay profile of bilateral.model.channel
    backward: Any
    controller: ControllerSpec
    subtask: SubtaskSpec
    operator_x: Any  # a force profile of bilateral.model.forces
    operator_y: Any
    environment: fo.Wall | None
    source: str = field(default="", compare=False)
    operator_z: Any = fo.ConstantForce(0.0)  # noqa: RUF009 - a frozen (immutable) profile, safe to share
    network: NetworkSpec = field(default_factory=NetworkSpec)

    @property
    def task_axes(self) -> tuple[str, ...]:
        """World axes of the shared task space (the two robots have the same)."""
        return self.local.task_axes

    @property
    def task_dim(self) -> int:
        return len(self.local.task_axes)

    def operator_force(self, axis: str):
        """The operator force profile along a task axis (``"x"``, ``"y"`` or ``"z"``)."""
        return {"x": self.operator_x, "y": self.operator_y, "z": self.operator_z}[axis]

    @property
    def uses_urdf(self) -> bool:
        """Whether a robot comes from a URDF (its kinematic tree simulated by the core)."""
        return self.local.model == "urdf" or self.remote.model == "urdf"

    def with_step(self, step: float | None) -> Scenario:
        """A copy with another integration step [s], validated as ``solver.step`` in a file is
        (:class:`ScenarioError` otherwise). A step selects the fixed-step ``"rk4"`` method;
        None keeps the method (RK4's step is then chosen per scenario)."""
        if step is None:
            return self.with_changes({"solver.step": None})
        return self.with_changes({"solver.step": step, "solver.method": "rk4"})

    def with_duration(self, duration: float) -> Scenario:
        """A copy with another duration [s], validated as the file's ``duration`` is, with
        everything that depends on it (an expression delay must stay >= 0 over the new run,
        ``solver.record_every`` must not exceed it)."""
        return self.with_changes({"duration": duration})

    def with_changes(self, changes: dict[str, Any]) -> Scenario:
        """A copy with fields changed by their dotted file paths (``{"duration": 10.0,
        "solver.step": 1e-3}``; the value None removes an optional field), validated by the
        same parser as a scenario file: an override can never skip a check the file gets."""
        raw = scenario_to_dict(self)
        for path, value in changes.items():
            *tables, key = path.split(".")
            node = raw
            for name in tables:
                node = node.setdefault(name, {})
            if value is None:
                node.pop(key, None)
            else:
                node[key] = value
        return parse_scenario(raw, source=self.source)


# ----------------------------------------------------------------------------- parsing
def parse_scenario(raw: dict, *, source: str = "", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as a parsed TOML table (file names relative to ``base_dir``)
    against :mod:`bilateral.config.schema`; :class:`ScenarioError` naming the field otherwise."""
    ctx = schema.Context(base_dir=base_dir)
    top = schema.parse("scenario", raw, "", ctx)
    top["solver"] = _solver_for_controller(top["solver"], top["controller"], ctx.method_given)
    channel, operator = top["channel"], top["operator"]
    forward, backward = channel["forward"], channel["backward"]
    # a packet-network channel is drawn from [network], the seed and the duration (the
    # relay's seeds: the scenario's forward, + 1_000_003 backward)
    if isinstance(forward, NetworkDelay):
        forward = dataclasses.replace(forward, network=top["network"], seed=top["seed"], horizon=top["duration"])
    if isinstance(backward, NetworkDelay):
        backward = dataclasses.replace(backward, network=top["network"], seed=top["seed"] + 1_000_003,
                                       horizon=top["duration"])
    sc = Scenario(top["name"], top["duration"], top["seed"], top["solver"], top["local"], top["remote"],
                  forward, backward, top["controller"], top["subtask"],
                  operator["x"], operator["y"], top["environment"], source, operator["z"], top["network"])
    if sc.controller.kind == "pd-joint" and sc.subtask.kind != "none":
        raise ScenarioError(f'subtask.kind = {sc.subtask.kind!r}: expected "none" with controller.kind = "pd-joint" '
                            "(joint-space P+d couples every joint of the remote robot to the local one: no null "
                            "space is left for a sub-task)")
    if (sc.controller.kind == "wave" and sc.controller.wave_scaling == "time-varying"
            and any(isinstance(d, NetworkDelay) for d in (forward, backward))):
        raise ScenarioError('controller.scaling = "time-varying": expected "none" with a "network" channel (a held '
                            "packet's delay grows at rate 1, where sqrt(1 - d') closes the channel, and drops at each "
                            "arrival: the scaling is for continuous delays; over packets the waves are held as they "
                            "arrive)")
    _warn_likely_slips(sc)
    return sc


def _solver_for_controller(solver: SolverSpec, controller: ControllerSpec, method_given: bool) -> SolverSpec:
    """The solver settings with the method the controller's kind needs
    (:data:`bilateral.model.controllers.CONTROLLERS`: ``"tdpa"`` needs ``"rk4"``): chosen when the file
    does not set ``solver.method`` (RK4's step: ``solver.step``, or chosen per scenario), refused
    (:class:`ScenarioError` naming the field) when it sets another."""
    check_solver_for_controller(solver, controller, method_given)
    need = controller_entry(controller.kind).method
    return solver if need is None or solver.method == need else dataclasses.replace(solver, method=need)


def check_solver_for_controller(solver: SolverSpec, controller: ControllerSpec, method_given: bool = True) -> None:
    """Refuse a ``solver.method`` set against the one the controller's kind needs (see
    :func:`_solver_for_controller`); ``method_given`` False: the method is the default, which the
    kind may still choose. Also for a scenario built with ``dataclasses.replace`` (the simulation
    calls it), where the method counts as set.

    Raises
    ------
    ScenarioError
        For an unknown controller kind, or a method the kind cannot run with.
    """
    unit = controller_entry(controller.kind)
    if unit.method is None or solver.method == unit.method or not method_given:
        return
    raise ScenarioError(f'solver.method = {solver.method!r}: expected "{unit.method}" with controller.kind = '
                        f'"{controller.kind}" ({unit.method_reason}); leave solver.method out (the kind then runs '
                        f'with "{unit.method}") or set solver.method = "{unit.method}"')


class ScenarioWarning(UserWarning):
    """A valid scenario with a value that is probably a slip (units, degrees)."""


def _warn_likely_slips(sc: Scenario) -> None:
    """Warnings for valid values that are likely slips: a delay longer than the run (given in
    milliseconds?), an initial joint angle beyond +-2 pi (given in degrees?)."""
    for path, prof in (("channel.forward", sc.forward), ("channel.backward", sc.backward)):
        d_max = prof.bounds(sc.duration).maximum
        if d_max >= sc.duration:
            warnings.warn(f"{path}: the delay reaches {d_max:g} s, not shorter than the run ({sc.duration:g} s): "
                          "delays are in seconds (milliseconds?)", ScenarioWarning, stacklevel=3)
    for side, robot in (("local", sc.local), ("remote", sc.remote)):
        for i, q in enumerate(robot.q0):
            if abs(q) > 2 * math.pi:
                warnings.warn(f"{side}.q0[{i}] = {q:g} rad is beyond +-2 pi: angles are in radians (degrees?)",
                              ScenarioWarning, stacklevel=3)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (``"paper-s3"``) or a scenario file by path."""
    text: str
    base_dir: Path | None
    key = str(name_or_path)
    if key in SCENARIOS or key in LIVE_SCENARIOS:
        folder = resources.files("bilateral.scenarios")
        text = folder.joinpath(f"{key}.toml").read_text()
        source, base_dir = key, Path(str(folder))
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ScenarioError(f"scenario {key!r}: neither a shipped scenario "
                                f"({', '.join(SCENARIOS + LIVE_SCENARIOS)}) nor a file")
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ScenarioError(f"{path}: {path.stat().st_size} bytes; expected a scenario file of at most "
                                f"{MAX_FILE_BYTES} bytes")
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason}); "
                                "expected a UTF-8 TOML file") from None
        source, base_dir = str(path), path.parent
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    except ValueError as exc:  # e.g. an integer beyond Python's 4300-digit conversion limit
        raise ScenarioError(f"{source}: not valid TOML here: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: not valid TOML here: nested too deeply (a scenario nests at most a "
                            "few levels)") from None
    return parse_scenario(raw, source=source, base_dir=base_dir)


# ----------------------------------------------------------------------------- writing back
def scenario_to_dict(sc: Scenario) -> dict:
    """The resolved scenario as a TOML-ready table (every default written out, file names
    absolute); ``parse_scenario`` of it gives ``sc`` back."""
    top = {"name": sc.name, "duration": sc.duration, "seed": sc.seed, "solver": sc.solver,
           "local": sc.local, "remote": sc.remote,
           "channel": {"forward": sc.forward, "backward": sc.backward},
           "controller": sc.controller, "subtask": sc.subtask,
           "operator": {a: sc.operator_force(a) for a in TASK_AXES}, "environment": sc.environment,
           "network": sc.network}
    ctx = schema.Context(seed=sc.seed, duration=sc.duration, local=sc.local, remote=sc.remote,
                         controller=sc.controller)
    return schema.dump("scenario", top, ctx)
