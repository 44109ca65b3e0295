"""The scenario file (TOML): schema, validation on load, and the resolved form.

Every table rejects unknown keys; every value is checked for type, length and range, and
an error names the field (``ScenarioError: remote.link_masses[1] = -0.3: expected a number
> 0 (kg)``). Nothing in a scenario file is executed: delay expressions go through the
whitelisted parser of :mod:`bilateral.expression`.
"""

from __future__ import annotations

import difflib
import functools
import math
import warnings
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from bilateral import channel as ch
from bilateral import forces as fo
from bilateral.expression import ExpressionError, parse_expression
from bilateral.robots.planar import PlanarChain
from bilateral.shaping import LINEAR, SHAPING_CODES
from bilateral.subtask import SUBTASK_CODES

__all__ = [
    "SCENARIOS",
    "ControllerSpec",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "SolverSpec",
    "UrdfRobotSpec",
    "SubtaskSpec",
    "load_scenario",
    "parse_scenario",
    "scenario_to_dict",
]

ROBOT_MODELS = ("planar", "planar-rods", "urdf")
TASK_AXES = ("x", "y", "z")
CONTROLLER_KINDS = ("npd", "pd")
SCENARIOS = ("paper-s1", "paper-s2", "paper-s3", "panda-wall")
MAX_FILE_BYTES = 16 * 2**20  # a scenario file is a few kB; beyond this it is not one


class ScenarioError(ValueError):
    """An invalid scenario file; the message names the field, the value and what was expected."""


# ----------------------------------------------------------------------------- checking helpers
def _fail(path: str, value: Any, expected: str) -> None:
    raise ScenarioError(f"{path} = {value!r}: expected {expected}")


def _table(raw: Any, path: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
    where = path or "scenario"
    if not isinstance(raw, dict):
        _fail(where, raw, "a table")
    unknown = sorted(set(raw) - allowed)
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), sorted(allowed), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ScenarioError(f"{where}: unknown key {unknown[0]!r}{hint}; allowed keys: {', '.join(sorted(allowed))}")
    missing = sorted(required - set(raw))
    if missing:
        raise ScenarioError(f"{where}: missing required key {missing[0]!r}")
    return raw


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _number(raw: Any, path: str, *, lo: float | None = None, lo_open: bool = False,
            hi: float | None = None, unit: str = "") -> float:
    u = f" ({unit})" if unit else ""
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        _fail(path, raw, f"a number{u}")
    try:
        v = float(raw)
    except OverflowError:
        _fail(path, raw, f"a finite number{u}")
    if not math.isfinite(v):
        _fail(path, raw, f"a finite number{u}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        _fail(path, raw, f"a number {'>' if lo_open else '>='} {lo:g}{u}")
    if hi is not None and v > hi:
        _fail(path, raw, f"a number <= {hi:g}{u}")
    return v


def _int(raw: Any, path: str, *, lo: int = 0, hi: int = 2**63 - 1) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int) or not lo <= raw <= hi:
        shown = raw if not isinstance(raw, int) or abs(raw) < 10**30 else f"<an integer of {len(str(abs(raw)))} digits>"
        raise ScenarioError(f"{path} = {shown}: expected an integer in [{lo}, {hi}]")
    return int(raw)


def _string(raw: Any, path: str, choices: tuple[str, ...] | None = None) -> str:
    if not isinstance(raw, str):
        _fail(path, raw, "a string" + (f", one of {', '.join(choices)}" if choices else ""))
    if choices is not None and raw not in choices:
        close = difflib.get_close_matches(raw, choices, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        _fail(path, raw, f"one of {', '.join(repr(c) for c in choices)}{hint}")
    return raw


def _vector(raw: Any, path: str, length: int | None = None, **kw) -> tuple[float, ...]:
    if not isinstance(raw, list):
        _fail(path, raw, f"a list of {length if length is not None else ''} numbers".replace("  ", " "))
    if length is not None and len(raw) != length:
        _fail(path, raw, f"a list of {length} numbers, got {len(raw)}")
    if len(raw) == 0:
        _fail(path, raw, "a non-empty list of numbers")
    return tuple(_number(v, f"{path}[{i}]", **kw) for i, v in enumerate(raw))


def _scalar_or_vector(raw: Any, path: str, length: int, **kw) -> tuple[float, ...]:
    if isinstance(raw, list):
        return _vector(raw, path, length, **kw)
    return (_number(raw, path, **kw),) * length


def _points(raw: Any, path: str, unit_t: str, unit_v: str, *, v_lo: float | None = None) -> tuple:
    if not isinstance(raw, list) or len(raw) < 1:
        _fail(path, raw, "a list of [t, value] pairs")
    pts = []
    for i, p in enumerate(raw):
        if not isinstance(p, list) or len(p) != 2:
            _fail(f"{path}[{i}]", p, "a pair [t, value]")
        t = _number(p[0], f"{path}[{i}][0]", unit=unit_t)
        v = _number(p[1], f"{path}[{i}][1]", lo=v_lo, unit=unit_v)
        if pts and t <= pts[-1][0]:
            _fail(f"{path}[{i}][0]", p[0], f"a time > the previous one ({pts[-1][0]:g} s)")
        pts.append((t, v))
    return tuple(pts)


# ----------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class RobotSpec:
    """One manipulator: model, geometry [m], masses [kg], gravity [m/s^2], torque limits
    ``B_i`` [N m], initial joint angles [rad] and rates [rad/s]."""

    model: str
    link_lengths: tuple[float, ...]
    link_masses: tuple[float, ...]
    gravity: float
    torque_limit: tuple[float, ...]
    q0: tuple[float, ...]
    qd0: tuple[float, ...]

    @property
    def dof(self) -> int:
        return len(self.link_lengths)

    @property
    def task_axes(self) -> tuple[str, ...]:
        """World axes of the task space: a planar chain moves in the vertical (x, y) plane."""
        return ("x", "y")

    def chain(self) -> PlanarChain:
        """The robot model."""
        return PlanarChain(self.link_lengths, self.link_masses, self.gravity, self.model)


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
    torque_limit_from_urdf: bool = False

    @property
    def dof(self) -> int:
        return len(self.q0)

    def chain(self):
        """The robot model (a :class:`bilateral.robots.urdf.UrdfChain`, loaded once per file
        version). Immutable and possibly shared (both robots from one file get the same
        object); each computation makes its own Pinocchio Data (``chain.create_data()``)."""
        return _urdf_chain(self.urdf, self.end_effector, self.task_axes, self.gravity)


def _urdf_chain(urdf: str, end_effector: str, task_axes: tuple[str, ...], gravity: tuple[float, float, float]):
    """The :class:`bilateral.robots.urdf.UrdfChain` of a URDF robot, cached: a chain is a model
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
    from bilateral.robots.urdf import UrdfChain

    return UrdfChain(urdf, end_effector, task_axes, gravity)


@dataclass(frozen=True)
class SolverSpec:
    """Integration settings: ``step`` [s] (None: chosen per scenario), ``record_every`` [s],
    ``method`` (``"rk4"``) and the joint-rate bound [rad/s] beyond which a run is declared
    diverged."""

    step: float | None = None
    record_every: float = 0.01
    method: str = "rk4"
    divergence_rate: float = 1.0e3


@dataclass(frozen=True)
class ControllerSpec:
    """The control law: ``"npd"`` (eq. 7) with ``phi`` per task axis [N/m], shaping ``P`` and
    its amplitude ``b``; or ``"pd"``, the classical task-space P+D law ``tau = -Theta - J^T K_p e
    - Sigma phi``, stored as ``phi = K_p`` [N/m] with a linear ``P`` (shaping ``"linear"``).
    Damping ``sigma_local``/``sigma_remote`` per joint [N m s/rad]."""

    kind: str
    phi: tuple[float, ...]
    shaping: str
    b: float
    sigma_local: tuple[float, ...]
    sigma_remote: tuple[float, ...]


@dataclass(frozen=True)
class SubtaskSpec:
    """The remote robot's sub-task cost ``f(q_r)`` (see :mod:`bilateral.subtask`)."""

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
    forward: Any  # a delay profile of bilateral.channel
    backward: Any
    controller: ControllerSpec
    subtask: SubtaskSpec
    operator_x: Any  # a force profile of bilateral.forces
    operator_y: Any
    environment: fo.Wall | None
    source: str = field(default="", compare=False)
    operator_z: Any = fo.ConstantForce(0.0)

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
        """Whether a robot comes from a URDF (simulated by :mod:`bilateral.sim.spatial`)."""
        return self.local.model == "urdf" or self.remote.model == "urdf"

    def with_step(self, step: float | None) -> Scenario:
        """A copy with another integration step [s] (None: chosen per scenario), validated as
        ``solver.step`` in a file is (:class:`ScenarioError` otherwise)."""
        return self.with_changes({"solver.step": step})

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
def _urdf_robot(t: dict, path: str, base_dir: Path | None) -> UrdfRobotSpec:
    from bilateral.robots.urdf import UrdfError

    t = _table(t, path, {"model", "urdf", "end_effector", "task_axes", "gravity", "torque_limit", "q0", "qd0"},
               {"urdf", "end_effector", "torque_limit", "q0"})
    file = _string(t["urdf"], _join(path, "urdf"))
    resolved = Path(file) if Path(file).is_absolute() or base_dir is None else base_dir / file
    if not resolved.is_file():
        _fail(_join(path, "urdf"), file, f"an existing URDF file (relative to the scenario file; looked at {resolved})")
    frame = _string(t["end_effector"], _join(path, "end_effector"))
    axes_raw = t.get("task_axes", ["x", "y", "z"])
    if (not isinstance(axes_raw, list) or not 2 <= len(axes_raw) <= 3 or len(set(map(str, axes_raw))) != len(axes_raw)
            or any(a not in TASK_AXES for a in axes_raw)):
        _fail(_join(path, "task_axes"), axes_raw, "2 or 3 distinct axes among 'x', 'y', 'z' in that order")
    axes = tuple(a for a in TASK_AXES if a in axes_raw)
    if list(axes) != axes_raw:
        _fail(_join(path, "task_axes"), axes_raw, f"the axes in x, y, z order ({list(axes)})")
    gravity = _vector(t.get("gravity", [0.0, 0.0, -9.81]), _join(path, "gravity"), 3, unit="m/s^2")
    try:
        chain = _urdf_chain(str(resolved), frame, axes, gravity)
    except UrdfError as exc:
        raise ScenarioError(f"{_join(path, exc.argument)}: {exc}") from None
    n = chain.dof
    lower, upper = chain.position_limits
    missing = [i for i in range(n) if not (math.isfinite(lower[i]) and math.isfinite(upper[i])
                                           and abs(lower[i]) < 1e10 and abs(upper[i]) < 1e10 and lower[i] < upper[i])]
    if missing:
        i = missing[0]
        raise ScenarioError(f"{path}.urdf: {resolved}: joint {chain.joint_names[i]!r} has no <limit lower upper> "
                            f"(lower = {lower[i]:g}, upper = {upper[i]:g}): the joint limits bound the workspace for "
                            "the stability certificate and the sub-task")
    limit_raw = t["torque_limit"]
    from_urdf = limit_raw == "urdf"
    if from_urdf:
        eff = chain.effort_limits
        bad = [chain.joint_names[i] for i in range(n) if not eff[i] > 0]
        if bad:
            raise ScenarioError(f"{path}.torque_limit = 'urdf': {resolved}: joint {bad[0]!r} has no positive "
                                "<limit effort>; give the limits as numbers")
        limit = tuple(float(x) for x in eff)
    else:
        if isinstance(limit_raw, str):
            _fail(_join(path, "torque_limit"), limit_raw, "'urdf', a number or a list of numbers (N m)")
        limit = _scalar_or_vector(limit_raw, _join(path, "torque_limit"), n, lo=0.0, lo_open=True, unit="N m")
    q0 = _vector(t["q0"], _join(path, "q0"), n, unit="rad")
    for i, v in enumerate(q0):
        if not lower[i] <= v <= upper[i]:
            _fail(f"{path}.q0[{i}]", v, f"an angle inside the URDF limits of joint {chain.joint_names[i]!r} "
                                         f"[{lower[i]:g}, {upper[i]:g}] rad")
    try:
        chain.check_mass_matrix(q0)  # positive definite at the start, not only at sampled poses
    except UrdfError as exc:
        raise ScenarioError(f"{_join(path, 'q0')} = {list(q0)}: {exc}") from None
    qd0 = _vector(t.get("qd0", [0.0] * n), _join(path, "qd0"), n, unit="rad/s")
    return UrdfRobotSpec("urdf", str(resolved), frame, axes, gravity, limit, q0, qd0, from_urdf)


def _robot(raw: Any, path: str, base_dir: Path | None = None) -> RobotSpec | UrdfRobotSpec:
    if isinstance(raw, dict) and raw.get("model") == "urdf":
        return _urdf_robot(raw, path, base_dir)
    t = _table(raw, path, {"model", "link_lengths", "link_masses", "gravity", "torque_limit", "q0", "qd0"},
               {"link_lengths", "link_masses", "torque_limit", "q0"})
    model = _string(t.get("model", "planar"), _join(path, "model"), ROBOT_MODELS)
    lengths = _vector(t["link_lengths"], _join(path, "link_lengths"), lo=0.0, lo_open=True, unit="m")
    n = len(lengths)
    masses = _vector(t["link_masses"], _join(path, "link_masses"), n, lo=0.0, lo_open=True, unit="kg")
    gravity = _number(t.get("gravity", 9.81), _join(path, "gravity"), lo=0.0, unit="m/s^2")
    limit = _scalar_or_vector(t["torque_limit"], _join(path, "torque_limit"), n, lo=0.0, lo_open=True, unit="N m")
    q0 = _vector(t["q0"], _join(path, "q0"), n, unit="rad")
    qd0 = _vector(t.get("qd0", [0.0] * n), _join(path, "qd0"), n, unit="rad/s")
    spec = RobotSpec(model, lengths, masses, gravity, limit, q0, qd0)
    _check_planar_mass_matrix(spec, path)
    return spec


def _check_planar_mass_matrix(spec: RobotSpec, path: str) -> None:
    """``M(q0)`` must be numerically positive definite: lengths and masses so small (or so
    disparate) that ``M`` underflows or loses rank would make the dynamics (eq. 1) singular."""
    import numpy as np

    M = spec.chain().terms(spec.q0, [0.0] * spec.dof)[0]
    eig = np.linalg.eigvalsh(M) if np.all(np.isfinite(M)) else np.array([math.nan])
    if not (np.all(np.isfinite(eig)) and eig[0] > 1e-12 * eig[-1] > 0):
        raise ScenarioError(
            f"{path}.link_lengths = {list(spec.link_lengths)}, {path}.link_masses = {list(spec.link_masses)}: "
            f"the joint-space mass matrix M(q0) is singular or ill-conditioned (eigenvalues {eig[0]:.3g} .. "
            f"{eig[-1]:.3g} kg m^2); expected lengths [m] and masses [kg] of a physical arm")


def _delay(raw: Any, path: str, seed: int, base_dir: Path | None, horizon: float):
    if not isinstance(raw, dict) or "kind" not in raw:
        _fail(path, raw, "a table with a 'kind' (one of " + ", ".join(ch.DELAY_PROFILES) + ")")
    kind = _string(raw["kind"], _join(path, "kind"), tuple(ch.DELAY_PROFILES))
    p = lambda k: _join(path, k)
    nonneg = {"lo": 0.0, "unit": "s"}
    if kind == "constant":
        t = _table(raw, path, {"kind", "value"}, {"value"})
        return ch.ConstantDelay(_number(t["value"], p("value"), **nonneg))
    if kind == "sinusoid":
        t = _table(raw, path, {"kind", "offset", "amplitude", "frequency", "phase"}, {"offset", "amplitude", "frequency"})
        prof = ch.SinusoidDelay(_number(t["offset"], p("offset"), unit="s"),
                                _number(t["amplitude"], p("amplitude"), lo=0.0, unit="s"),
                                _number(t["frequency"], p("frequency"), lo=0.0, unit="rad/s"),
                                _number(t.get("phase", 0.0), p("phase"), unit="rad"))
        if prof.offset - prof.amplitude < -1e-15:
            raise ScenarioError(f"{path}: offset {prof.offset:g} - amplitude {prof.amplitude:g} < 0: "
                                "a delay cannot be negative (expected offset >= amplitude)")
        return prof
    if kind == "piecewise-linear":
        t = _table(raw, path, {"kind", "points"}, {"points"})
        return ch.PiecewiseLinearDelay(_points(t["points"], p("points"), "s", "s", v_lo=0.0))
    if kind == "random":
        t = _table(raw, path, {"kind", "offset", "amplitude", "bandwidth", "seed", "components"}, {"offset", "amplitude"})
        prof = ch.RandomDelay(_number(t["offset"], p("offset"), lo=0.0, unit="s"),
                              _number(t["amplitude"], p("amplitude"), lo=0.0, unit="s"),
                              _number(t.get("bandwidth", 1.0), p("bandwidth"), lo=0.0, lo_open=True, unit="rad/s"),
                              _int(t.get("seed", seed), p("seed")),
                              _int(t.get("components", 8), p("components"), lo=1))
        if prof.offset < prof.amplitude:
            raise ScenarioError(f"{path}: offset {prof.offset:g} < amplitude {prof.amplitude:g}: "
                                "a delay cannot be negative (expected offset >= amplitude)")
        return prof
    if kind == "trace":
        t = _table(raw, path, {"kind", "file"}, {"file"})
        fname = Path(_string(t["file"], p("file")))
        if not fname.is_absolute() and base_dir is not None:
            fname = base_dir / fname
        if not fname.is_file():
            _fail(p("file"), str(t["file"]), f"an existing CSV file (looked for {fname})")
        try:
            prof = ch.TraceDelay.from_csv(fname)
        except ValueError as exc:
            raise ScenarioError(f"{p('file')}: {exc}") from None
        if min(d for _, d in prof.points) < 0:
            raise ScenarioError(f"{p('file')}: the trace has a negative delay; delays must be >= 0 s")
        return prof
    t = _table(raw, path, {"kind", "expr"}, {"expr"})
    expr = _string(t["expr"], p("expr"))
    try:
        parse_expression(expr)
    except ExpressionError as exc:
        raise ScenarioError(f"{p('expr')} = {expr!r}: {exc}") from None
    prof = ch.ExpressionDelay(expr)
    try:
        bounds = prof.bounds(horizon)
    except ValueError as exc:
        raise ScenarioError(f"{p('expr')} = {expr!r}: {exc}") from None
    if bounds.minimum < 0:
        raise ScenarioError(f"{p('expr')} = {expr!r}: the delay reaches {bounds.minimum:.4g} s < 0 on "
                            f"[0, {horizon:g}] s; delays must be >= 0")
    return prof


def _force(raw: Any, path: str):
    if not isinstance(raw, dict) or "kind" not in raw:
        _fail(path, raw, "a table with a 'kind' (one of " + ", ".join(fo.FORCE_PROFILES) + ")")
    kind = _string(raw["kind"], _join(path, "kind"), tuple(fo.FORCE_PROFILES))
    p = lambda k: _join(path, k)
    if kind == "constant":
        t = _table(raw, path, {"kind", "value"}, {"value"})
        return fo.ConstantForce(_number(t["value"], p("value"), unit="N"))
    if kind == "piecewise-linear":
        t = _table(raw, path, {"kind", "points"}, {"points"})
        return fo.PiecewiseLinearForce(_points(t["points"], p("points"), "s", "N"))
    if kind == "hann":
        t = _table(raw, path, {"kind", "amplitude", "start", "width"}, {"amplitude", "width"})
        return fo.HannPulse(_number(t["amplitude"], p("amplitude"), unit="N"),
                            _number(t.get("start", 0.0), p("start"), lo=0.0, unit="s"),
                            _number(t["width"], p("width"), lo=0.0, lo_open=True, unit="s"))
    t = _table(raw, path, {"kind", "terms"}, {"terms"})
    if not isinstance(t["terms"], list) or not t["terms"]:
        _fail(p("terms"), t["terms"], "a non-empty list of force profiles")
    return fo.SumForce(tuple(_force(term, f"{p('terms')}[{i}]") for i, term in enumerate(t["terms"])))


def _environment(raw: Any, path: str, z: int = 2) -> fo.Wall | None:
    if raw is None:
        return None
    if not isinstance(raw, dict) or "kind" not in raw:
        _fail(path, raw, "a table with kind = 'none' or 'wall'")
    kind = _string(raw["kind"], _join(path, "kind"), ("none", "wall"))
    if kind == "none":
        _table(raw, path, {"kind"})
        return None
    t = _table(raw, path, {"kind", "position", "normal", "stiffness", "damping"}, {"position", "normal", "stiffness"})
    normal = _vector(t["normal"], _join(path, "normal"), z)
    if math.hypot(*normal) == 0.0:
        _fail(_join(path, "normal"), list(normal), "a non-zero vector")
    return fo.Wall(_number(t["position"], _join(path, "position"), unit="m"), normal,
                   _number(t["stiffness"], _join(path, "stiffness"), lo=0.0, lo_open=True, unit="N/m"),
                   _number(t.get("damping", 0.0), _join(path, "damping"), lo=0.0, unit="N s/m"))


def _subtask(raw: Any, remote) -> SubtaskSpec:
    """The sub-task table; for a URDF robot ``joint-centering`` defaults to the middle of the
    joint limits with weights ``1 / (upper - lower)^2`` (a dimensionless cost)."""
    m = remote.dof
    if raw is None:
        return SubtaskSpec("none")
    kind = _string(raw.get("kind") if isinstance(raw, dict) else raw, "subtask.kind", tuple(SUBTASK_CODES))
    if kind == "none":
        _table(raw, "subtask", {"kind"})
        return SubtaskSpec("none")
    if kind == "quadratic":
        t = _table(raw, "subtask", {"kind", "Q", "c"}, {"Q"})
        if not isinstance(t["Q"], list) or len(t["Q"]) != m:
            _fail("subtask.Q", t["Q"], f"a {m}x{m} matrix (list of {m} rows)")
        Q = tuple(_vector(row, f"subtask.Q[{i}]", m) for i, row in enumerate(t["Q"]))
        for i in range(m):
            for j in range(i):
                if abs(Q[i][j] - Q[j][i]) > 1e-12 * max(1.0, abs(Q[i][j])):
                    _fail(f"subtask.Q[{i}][{j}]", Q[i][j], f"a symmetric matrix (Q[{j}][{i}] = {Q[j][i]!r})")
        c = _vector(t.get("c", [0.0] * m), "subtask.c", m)
        return SubtaskSpec("quadratic", Q=Q, c=c)
    if kind == "joint-centering":
        t = _table(raw, "subtask", {"kind", "center", "weight"})
        center, weight = 0.0, 0.01
        if remote.model == "urdf":
            lower, upper = remote.chain().position_limits
            center = [float(v) for v in 0.5 * (lower + upper)]
            weight = [float(v) for v in 1.0 / (upper - lower) ** 2]
        return SubtaskSpec("joint-centering",
                           center=_scalar_or_vector(t.get("center", center), "subtask.center", m, unit="rad"),
                           weight=_scalar_or_vector(t.get("weight", weight), "subtask.weight", m, lo=0.0))
    t = _table(raw, "subtask", {"kind", "gain"})
    return SubtaskSpec("manipulability", gain=_number(t.get("gain", 1.0), "subtask.gain", lo=0.0))


def parse_scenario(raw: dict, *, source: str = "", base_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as a parsed TOML table."""
    top = _table(raw, "", {"name", "duration", "seed", "solver", "local", "remote", "channel", "controller",
                           "subtask", "operator", "environment"},
                 {"duration", "local", "remote", "channel", "controller"})
    name = _string(top.get("name", "scenario"), "name")
    duration = _number(top["duration"], "duration", lo=0.0, lo_open=True, unit="s")
    seed = _int(top.get("seed", 0), "seed")
    st = _table(top.get("solver", {}), "solver", {"step", "record_every", "method", "divergence_rate"})
    solver = SolverSpec(
        step=None if st.get("step") is None else _number(st["step"], "solver.step", lo=0.0, lo_open=True, unit="s"),
        record_every=_number(st.get("record_every", 0.01), "solver.record_every", lo=0.0, lo_open=True, unit="s"),
        method=_string(st.get("method", "rk4"), "solver.method", ("rk4",)),
        divergence_rate=_number(st.get("divergence_rate", 1.0e3), "solver.divergence_rate", lo=0.0, lo_open=True,
                                unit="rad/s"),
    )
    if solver.step is not None and solver.step > duration:
        _fail("solver.step", solver.step, f"a value <= duration ({duration:g} s)")
    if solver.record_every > duration:
        _fail("solver.record_every", solver.record_every, f"a value <= duration ({duration:g} s)")
    local = _robot(top["local"], "local", base_dir)
    remote = _robot(top["remote"], "remote", base_dir)
    if (local.model == "urdf") != (remote.model == "urdf"):
        which = "local" if local.model != "urdf" else "remote"
        _fail(f"{which}.model", getattr(top[which], "get", lambda k, d=None: d)("model", "planar"),
              "'urdf' like the other robot: a scenario couples two URDF robots or two planar chains "
              "(the planar arms exist as URDFs: tests/data/planar2r.urdf, planar3r.urdf)")
    if local.task_axes != remote.task_axes:
        _fail("remote.task_axes", list(remote.task_axes),
              f"the local robot's task axes {list(local.task_axes)}: e_l = X_l - X_r needs a shared task space")
    axes = local.task_axes
    z = len(axes)
    cht = _table(top["channel"], "channel", {"forward", "backward"}, {"forward", "backward"})
    forward = _delay(cht["forward"], "channel.forward", seed, base_dir, duration)
    backward = _delay(cht["backward"], "channel.backward", seed, base_dir, duration)
    kind = _string(top["controller"].get("kind", "npd") if isinstance(top["controller"], dict) else None,
                   "controller.kind", CONTROLLER_KINDS)
    if kind == "pd":
        ct = _table(top["controller"], "controller", {"kind", "kp", "sigma_local", "sigma_remote"},
                    {"kp", "sigma_local", "sigma_remote"})
        gain = _scalar_or_vector(ct["kp"], "controller.kp", z, lo=0.0, lo_open=True, unit="N/m")
        shaping, b = LINEAR, 1.0
    else:
        ct = _table(top["controller"], "controller", {"kind", "phi", "shaping", "b", "sigma_local", "sigma_remote"},
                    {"phi", "sigma_local", "sigma_remote"})
        gain = _scalar_or_vector(ct["phi"], "controller.phi", z, lo=0.0, lo_open=True, unit="N/m")
        shaping = _string(ct.get("shaping", "atan"), "controller.shaping", tuple(SHAPING_CODES))
        b = _number(ct.get("b", 1.0), "controller.b", lo=0.0, lo_open=True, hi=1.0)
    controller = ControllerSpec(
        kind=kind,
        phi=gain,
        shaping=shaping,
        b=b,
        sigma_local=_scalar_or_vector(ct["sigma_local"], "controller.sigma_local", local.dof, lo=0.0, lo_open=True,
                                      unit="N m s/rad"),
        sigma_remote=_scalar_or_vector(ct["sigma_remote"], "controller.sigma_remote", remote.dof, lo=0.0,
                                       lo_open=True, unit="N m s/rad"),
    )
    subtask = _subtask(top.get("subtask"), remote)
    ot = _table(top.get("operator", {}), "operator", set(axes))
    zero = {"kind": "constant", "value": 0.0}
    operator = {a: _force(ot.get(a, zero), f"operator.{a}") for a in TASK_AXES}
    environment = _environment(top.get("environment"), "environment", z)
    sc = Scenario(name, duration, seed, solver, local, remote, forward, backward, controller, subtask,
                  operator["x"], operator["y"], environment, source, operator["z"])
    _warn_likely_slips(sc)
    return sc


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
    if key in SCENARIOS:
        folder = resources.files("bilateral.scenarios")
        text = folder.joinpath(f"{key}.toml").read_text()
        source, base_dir = key, Path(str(folder))
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ScenarioError(f"scenario {key!r}: neither a shipped scenario ({', '.join(SCENARIOS)}) nor a file")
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
def _delay_dict(p) -> dict:
    if isinstance(p, ch.ConstantDelay):
        return {"kind": "constant", "value": p.value}
    if isinstance(p, ch.SinusoidDelay):
        return {"kind": "sinusoid", "offset": p.offset, "amplitude": p.amplitude, "frequency": p.frequency,
                "phase": p.phase}
    if isinstance(p, ch.TraceDelay):
        return {"kind": "trace", "file": str(Path(p.source).resolve())}
    if isinstance(p, ch.PiecewiseLinearDelay):
        return {"kind": "piecewise-linear", "points": [list(x) for x in p.points]}
    if isinstance(p, ch.RandomDelay):
        return {"kind": "random", "offset": p.offset, "amplitude": p.amplitude, "bandwidth": p.bandwidth,
                "seed": p.seed, "components": p.components}
    return {"kind": "expression", "expr": p.expr}


def _force_dict(f) -> dict:
    if isinstance(f, fo.ConstantForce):
        return {"kind": "constant", "value": f.value}
    if isinstance(f, fo.PiecewiseLinearForce):
        return {"kind": "piecewise-linear", "points": [list(x) for x in f.points]}
    if isinstance(f, fo.HannPulse):
        return {"kind": "hann", "amplitude": f.amplitude, "start": f.start, "width": f.width}
    return {"kind": "sum", "terms": [_force_dict(t) for t in f.terms_]}


def scenario_to_dict(sc: Scenario) -> dict:
    """The resolved scenario as a TOML-ready table; ``parse_scenario`` of it gives ``sc`` back."""
    def robot(r: RobotSpec | UrdfRobotSpec) -> dict:
        if r.model == "urdf":
            return {"model": "urdf", "urdf": str(Path(r.urdf).resolve()), "end_effector": r.end_effector,
                    "task_axes": list(r.task_axes), "gravity": list(r.gravity),
                    "torque_limit": "urdf" if r.torque_limit_from_urdf else list(r.torque_limit),
                    "q0": list(r.q0), "qd0": list(r.qd0)}
        return {"model": r.model, "link_lengths": list(r.link_lengths), "link_masses": list(r.link_masses),
                "gravity": r.gravity, "torque_limit": list(r.torque_limit), "q0": list(r.q0), "qd0": list(r.qd0)}

    solver: dict[str, Any] = {"record_every": sc.solver.record_every, "method": sc.solver.method,
                              "divergence_rate": sc.solver.divergence_rate}
    if sc.solver.step is not None:
        solver["step"] = sc.solver.step
    s = sc.subtask
    sub: dict[str, Any] = {"kind": s.kind}
    if s.kind == "quadratic":
        sub |= {"Q": [list(r) for r in s.Q], "c": list(s.c)}
    elif s.kind == "joint-centering":
        sub |= {"center": list(s.center), "weight": list(s.weight)}
    elif s.kind == "manipulability":
        sub["gain"] = s.gain
    c = sc.controller
    out: dict[str, Any] = {
        "name": sc.name, "duration": sc.duration, "seed": sc.seed, "solver": solver,
        "local": robot(sc.local), "remote": robot(sc.remote),
        "channel": {"forward": _delay_dict(sc.forward), "backward": _delay_dict(sc.backward)},
        "controller": ({"kind": c.kind, "phi": list(c.phi), "shaping": c.shaping, "b": c.b,
                        "sigma_local": list(c.sigma_local), "sigma_remote": list(c.sigma_remote)}
                       if c.kind == "npd" else
                       {"kind": c.kind, "kp": list(c.phi),
                        "sigma_local": list(c.sigma_local), "sigma_remote": list(c.sigma_remote)}),
        "subtask": sub,
        "operator": {a: _force_dict(sc.operator_force(a)) for a in sc.task_axes},
    }
    w = sc.environment
    out["environment"] = ({"kind": "none"} if w is None else
                          {"kind": "wall", "position": w.position, "normal": list(w.normal),
                           "stiffness": w.stiffness, "damping": w.damping})
    return out
