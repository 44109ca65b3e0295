"""The scenario file (TOML): loading, the resolved form, and writing it back.

The fields of every table (keys, types, ranges, units, defaults) are declared once in
:mod:`bilateral.config.declarations`, walked by the engine :mod:`bilateral.config.schema` for
parsing (:func:`parse_scenario`) and write-back (:func:`scenario_to_dict`); the same
declarations give the sweep's override rules and ``bilateral list``. The rules relating two
tables are :mod:`bilateral.config.rules`, checked by every :class:`Scenario` when it is made
(parsed, or built with ``dataclasses.replace``). This module holds the resolved, immutable
:class:`Scenario` and composes the specs of :mod:`bilateral.config.specs`.

Every table rejects unknown keys; every value is checked for type, length and range, and
an error names the field (``ScenarioError: remote.link_masses[1] = -0.3: expected a number
> 0 (kg)``). Nothing in a scenario file is executed: delay expressions go through the
whitelisted parser of :mod:`bilateral.model.expression`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from bilateral.config import rules, schema
from bilateral.config.declarations import TABLES, top_level
from bilateral.config.schema import TASK_AXES, ScenarioError
from bilateral.config.specs import (
    ControllerSpec,
    DriverSpec,
    NetworkSpec,
    RobotSpec,
    SolverSpec,
    SubtaskSpec,
    UrdfRobotSpec,
)
from bilateral.model import forces as fo
from bilateral.model.controllers import controller as controller_entry
from bilateral.model.network import BACKWARD_SEED_OFFSET, NetworkDelay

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
    "load_scenario",
    "parse_scenario",
    "scenario_to_dict",
]

ROBOT_MODELS = TABLES["robot"].kind_names  # ("planar", "planar-rods", "urdf")
CONTROLLER_KINDS = TABLES["controller"].kind_names  # ("npd", "pd", "wave", "tdpa", "pd-joint")
SCENARIOS = ("paper-s1", "paper-s2", "paper-s3", "panda-wall", "panda-wall-lan")  # the reproduction's
#: shipped scenarios made for a live pair on a real arm (loaded by name like the others)
LIVE_SCENARIOS = ("haptic-fr3",)
MAX_FILE_BYTES = 16 * 2**20  # a scenario file is a few kB; beyond this it is not one


@dataclass(frozen=True)
class Scenario:
    """A complete, validated scenario (SI units). Immutable.

    Made, whether by :func:`parse_scenario` or by ``dataclasses.replace``, it binds its
    packet-network delays (:class:`bilateral.model.network.NetworkDelay`) to its own
    ``network``, ``seed`` and ``duration``, and meets every rule relating two tables
    (:func:`bilateral.config.rules.check_scenario`, :class:`ScenarioError` naming the field
    otherwise). Each field's own type and range are the parser's: an object built around it is
    trusted for those."""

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

    def __post_init__(self) -> None:
        # a packet-network channel is drawn from [network], the seed and the duration (the relay's
        # seeds: the scenario's forward, + BACKWARD_SEED_OFFSET backward), never from stale ones
        for attr, offset in (("forward", 0), ("backward", BACKWARD_SEED_OFFSET)):
            d = getattr(self, attr)
            if not isinstance(d, NetworkDelay):
                continue
            seed = self.seed + offset
            if (d.network, d.seed, d.horizon) != (self.network, seed, self.duration):  # else keep its drawn table
                object.__setattr__(self, attr, dataclasses.replace(d, network=self.network, seed=seed,
                                                                   horizon=self.duration))
        rules.check_scenario(self)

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
    against :mod:`bilateral.config.declarations` (each table) and :mod:`bilateral.config.rules`
    (between tables, when the :class:`Scenario` is made); :class:`ScenarioError` naming the field
    otherwise."""
    ctx = schema.Context(base_dir=base_dir)
    top = schema.parse("scenario", raw, "", ctx)
    channel, operator = top["channel"], top["operator"]
    sc = Scenario(top["name"], top["duration"], top["seed"],
                  _solver_for_controller(top["solver"], top["controller"], ctx.method_given),
                  top["local"], top["remote"], channel["forward"], channel["backward"], top["controller"],
                  top["subtask"], operator["x"], operator["y"], top["environment"], source, operator["z"],
                  top["network"])
    _warn_likely_slips(sc)
    return sc


def _solver_for_controller(solver: SolverSpec, controller: ControllerSpec, method_given: bool) -> SolverSpec:
    """The solver settings with the method the controller's kind needs
    (:data:`bilateral.model.controllers.CONTROLLERS`: ``"tdpa"`` needs ``"rk4"``) when the file
    does not set ``solver.method`` (RK4's step: ``solver.step``, or chosen per scenario). A file
    setting another is refused by the rule :func:`bilateral.config.rules.solver_method_fits_controller`."""
    need = controller_entry(controller.kind).method
    if method_given or need is None or solver.method == need:
        return solver
    return dataclasses.replace(solver, method=need)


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
    ctx = schema.Context(seed=sc.seed, duration=sc.duration, local=sc.local, remote=sc.remote,
                         controller=sc.controller)
    return schema.dump("scenario", top_level(sc), ctx)
