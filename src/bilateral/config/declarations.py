"""The tables of the scenario file, declared once: each table's kinds and fields, the builders
of the resolved objects and each field's own checks (types, ranges, lengths within the table, a
URDF's limits, a delay that cannot go negative by its own parameters).

Importing this module declares the tables (:func:`bilateral.config.schema.declare`) in the
engine's :data:`TABLES`, which it also names: every user of the tables imports it, from here
(:mod:`bilateral.config.scenario`, :mod:`bilateral.config.rules`,
:mod:`bilateral.config.listing`, :mod:`bilateral.config.sweep_rules`).

What relates two tables (the robots coupled, a list with one entry per joint of the other
robot, a solver time within the duration, a controller kind's needs) is not here: it is a rule
of :mod:`bilateral.config.rules`, checked on every resolved :class:`bilateral.config.scenario.Scenario`.
A field's own check may still read the context (``scope.ctx``) to parse its value: a list's
length per joint of a robot read earlier, a default from the scenario's seed.

Adding a field: its :class:`bilateral.config.schema.Field` in its kind below (and the attribute in
the resolved class, :mod:`bilateral.config.specs` or the model's); a kind: a
:class:`bilateral.config.schema.Kind` in its table.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bilateral.config import specs
from bilateral.config.schema import (
    PER_JOINT,
    PER_LOCAL_JOINT,
    PER_REMOTE_JOINT,
    PER_TASK_AXIS,
    TABLES,
    TASK_AXES,
    Choice,
    Context,
    Expression,
    Field,
    File,
    Integer,
    Kind,
    Matrix,
    Number,
    PerItem,
    Points,
    Scope,
    Sub,
    SubList,
    TableSchema,
    TaskAxes,
    Text,
    UrdfTorqueLimit,
    Vector,
    declare,
    fail,
    join,
)
from bilateral.errors import ScenarioError
from bilateral.model import channel as ch
from bilateral.model import forces as fo
from bilateral.model import network as netem
from bilateral.model.controllers import controller
from bilateral.model.shaping import LINEAR

__all__ = ["SOLVER_METHODS", "TABLES", "default_method", "top_level"]


def _scenario_class(name: str):
    """A builder calling the resolved class ``name`` of :mod:`bilateral.config.specs`."""
    cls = getattr(specs, name)

    def build(values: dict, scope: Scope):
        return cls(**values)

    return build


#: ``solver.method``: the integration methods (:mod:`bilateral.sim.rosenbrock`, the RK4 kernel).
SOLVER_METHODS = {"auto": "adaptive Rosenbrock-W ROS34PW2 (order 3), steps set by rtol/atol",
                  "rk4": "classical 4th-order Runge-Kutta, fixed step solver.step"}


def default_method(step: float | None, controller_kind: str | None) -> str:
    """The ``solver.method`` of a file that does not set it: "rk4" when it sets ``solver.step``
    (the fixed step is RK4's) or when the controller's kind needs RK4
    (:data:`bilateral.model.controllers.CONTROLLERS`: ``"tdpa"``, its step then chosen per scenario
    as any RK4 step), "auto" otherwise. ``controller_kind`` None: not known yet."""
    if step is not None:
        return "rk4"
    if controller_kind is not None:
        return controller(controller_kind).method or "auto"
    return "auto"


def _dump_method(solver: Any, ctx: Context) -> str | None:
    """``solver.method`` written back only where it is not what the file's step and controller
    imply (:func:`default_method`), so that an override of ``solver.step`` or of
    ``controller.kind`` on a written-back scenario selects the method as in a file."""
    kind = ctx.controller.kind if ctx.controller is not None else None
    return None if solver.method == default_method(solver.step, kind) else solver.method


def _build_solver(values: dict, scope: Scope):
    """``solver.method`` defaults to "auto", or to "rk4" when the file sets ``solver.step`` (the
    fixed step is RK4's); "auto" with a step is refused rather than ignoring the step. Whether
    the file sets the method goes to ``scope.ctx.method_given``: the controller, read later, may
    need RK4 (:func:`bilateral.config.scenario.parse_scenario` then chooses it)."""
    scope.ctx.method_given = values.get("method") is not None
    if values.get("method") is None:
        values = {**values, "method": default_method(values.get("step"), None)}
    elif values["method"] != "rk4" and values.get("step") is not None:
        fail(scope.at("step"), values["step"], f'no fixed step with method = "{values["method"]}" (only "rk4" has '
             'one; bound the adaptive step with solver.max_step, or set method = "rk4")')
    return specs.SolverSpec(**values)


def _not_a_network_delay(value: Any, scope: Scope) -> None:
    if isinstance(value, netem.NetworkDelay):
        fail(scope.at("delay"), "network", "a delay profile of the network (constant, sinusoid, ...), not another "
             "network")


def _set_ctx(attr: str):
    def check(value: Any, scope: Scope) -> None:
        setattr(scope.ctx, attr, value)

    return check


def _count_links(lengths: tuple[float, ...], scope: Scope) -> None:
    scope.facts["dof"] = len(lengths)


def _planar_mass_matrix(spec: Any, scope: Scope) -> None:
    """``M(q0)`` must be numerically positive definite: lengths and masses so small (or so
    disparate) that ``M`` underflows or loses rank would make the dynamics (eq. 1) singular."""
    import numpy as np

    M = spec.chain().terms(spec.q0, [0.0] * spec.dof)[0]
    eig = np.linalg.eigvalsh(M) if np.all(np.isfinite(M)) else np.array([math.nan])
    if not (np.all(np.isfinite(eig)) and eig[0] > 1e-12 * eig[-1] > 0):
        raise ScenarioError(
            f"{scope.at('link_lengths')} = {list(spec.link_lengths)}, {scope.at('link_masses')} = "
            f"{list(spec.link_masses)}: the joint-space mass matrix M(q0) is singular or ill-conditioned "
            f"(eigenvalues {eig[0]:.3g} .. {eig[-1]:.3g} kg m^2); expected lengths [m] and masses [kg] of a "
            "physical arm")


def _load_urdf(gravity: tuple[float, ...], scope: Scope) -> None:
    """Load the URDF once its file, frame, task axes and gravity are read; its joints give the
    robot's joint count and limits (which must be finite: they bound the workspace)."""
    from bilateral.model.robots.urdf import UrdfError

    v, path = scope.values, scope.path
    try:
        chain = specs._urdf_chain(v["urdf"], v["end_effector"], v["task_axes"], (gravity[0], gravity[1], gravity[2]))
    except UrdfError as exc:
        raise ScenarioError(f"{join(path, exc.argument)}: {exc}") from None
    n = chain.dof
    lower, upper = chain.position_limits
    missing = [i for i in range(n) if not (math.isfinite(lower[i]) and math.isfinite(upper[i])
                                           and abs(lower[i]) < 1e10 and abs(upper[i]) < 1e10 and lower[i] < upper[i])]
    if missing:
        i = missing[0]
        raise ScenarioError(f"{path}.urdf: {v['urdf']}: joint {chain.joint_names[i]!r} has no <limit lower upper> "
                            f"(lower = {lower[i]:g}, upper = {upper[i]:g}): the joint limits bound the workspace for "
                            "the stability certificate and the sub-task")
    scope.facts.update(chain=chain, dof=n, file=v["urdf"])


def _inside_urdf_limits(q0: tuple[float, ...], scope: Scope) -> None:
    from bilateral.model.robots.urdf import UrdfError

    chain = scope.facts["chain"]
    lower, upper = chain.position_limits
    for i, v in enumerate(q0):
        if not lower[i] <= v <= upper[i]:
            fail(f"{scope.path}.q0[{i}]", v, f"an angle inside the URDF limits of joint {chain.joint_names[i]!r} "
                                             f"[{lower[i]:g}, {upper[i]:g}] rad")
    try:
        chain.check_mass_matrix(q0)  # positive definite at the start, not only at sampled poses
    except UrdfError as exc:
        raise ScenarioError(f"{scope.at('q0')} = {list(q0)}: {exc}") from None


_SHAPING_WIDTH = Field("width", Number(lo=0.0, lo_open=True, unit="m"),
                       "width w of P: the error at which the coupling bends from the spring phi b e to its bound "
                       "phi N (1: the paper's b atan(e), e in m; docs/shaping-width.md)", default=1.0)
_SIGMA_LOCAL = Field("sigma_local", PerItem(PER_LOCAL_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                     "joint damping Sigma_l (B_l) of the local robot")
_SIGMA_REMOTE = Field("sigma_remote", PerItem(PER_REMOTE_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                      "joint damping Sigma_r (B_r) of the remote robot")


def _without_task_gain(cls: type):
    """A builder of the wave scheme or joint-space P+d: no task-space proportional gain (``phi`` = 0)."""

    def build(values: dict, scope: Scope):
        return cls(**values, phi=(0.0,) * len(scope.ctx.axes), shaping=LINEAR, b=1.0)

    return build


def _of_class(cls: type) -> Callable[[Any], bool]:
    return lambda obj: type(obj) is cls


def _build_urdf_robot(values: dict, scope: Scope):
    return specs.UrdfRobotSpec(**values, torque_limit_from_urdf=scope.facts["from_urdf"])


def _zeros(scope: Scope) -> list[float]:
    return [0.0] * scope.facts["dof"]


def _sinusoid_nonnegative(p: ch.SinusoidDelay, scope: Scope) -> None:
    if p.offset - p.amplitude < -1e-15:
        raise ScenarioError(f"{scope.path}: offset {p.offset:g} - amplitude {p.amplitude:g} < 0: "
                            "a delay cannot be negative (expected offset >= amplitude)")


def _random_nonnegative(p: ch.RandomDelay, scope: Scope) -> None:
    if p.offset < p.amplitude:
        raise ScenarioError(f"{scope.path}: offset {p.offset:g} < amplitude {p.amplitude:g}: "
                            "a delay cannot be negative (expected offset >= amplitude)")


def _read_trace(values: dict, scope: Scope) -> ch.TraceDelay:
    path = scope.at("file")
    try:
        prof = ch.TraceDelay.from_csv(Path(values["source"]))
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    if min(d for _, d in prof.points) < 0:
        raise ScenarioError(f"{path}: the trace has a negative delay; delays must be >= 0 s")
    return prof


def _symmetric(Q: tuple[tuple[float, ...], ...], scope: Scope) -> None:
    for i in range(len(Q)):
        for j in range(i):
            if abs(Q[i][j] - Q[j][i]) > 1e-12 * max(1.0, abs(Q[i][j])):
                fail(f"{scope.at('Q')}[{i}][{j}]", Q[i][j], f"a symmetric matrix (Q[{j}][{i}] = {Q[j][i]!r})")


def _remote_zeros(scope: Scope) -> list[float]:
    return [0.0] * scope.ctx.remote.dof


def _urdf_limits(scope: Scope):
    remote = scope.ctx.remote
    return remote.chain().position_limits if remote.model == "urdf" else None


def _center_default(scope: Scope):
    limits = _urdf_limits(scope)
    return 0.0 if limits is None else [float(v) for v in 0.5 * (limits[0] + limits[1])]


def _weight_default(scope: Scope):
    limits = _urdf_limits(scope)
    return 0.01 if limits is None else [float(v) for v in 1.0 / (limits[1] - limits[0]) ** 2]


def _nonzero_normal(normal: tuple[float, ...], scope: Scope) -> None:
    if math.hypot(*normal) == 0.0:
        fail(scope.at("normal"), list(normal), "a non-zero vector")


def _on_axis(axis: str) -> Callable[[Context], bool]:
    return lambda ctx: axis in ctx.axes


_SECONDS_NONNEG = Number(lo=0.0, unit="s")  # a time or a delay, >= 0
_PROBABILITY = Number(lo=0.0, hi=1.0)
_ZERO_FORCE = {"kind": "constant", "value": 0.0}

_PLANAR_FIELDS = (
    Field("link_lengths", Vector(lo=0.0, lo_open=True, unit="m"), "link lengths, base to tip; their number is the "
          "joint count", check=_count_links),
    Field("link_masses", Vector(PER_JOINT, lo=0.0, lo_open=True, unit="kg"), "link masses"),
    Field("gravity", Number(lo=0.0, unit="m/s^2"), "gravitational acceleration, along -Y", default=9.81),
    Field("torque_limit", PerItem(PER_JOINT, lo=0.0, lo_open=True, unit="N m"),
          "actuator limits B_i of the saturation S(tau) (eq. 2)"),
    Field("q0", Vector(PER_JOINT, unit="rad"), "initial joint angles (q1 from +X, q_i from link i-1)"),
    Field("qd0", Vector(PER_JOINT, unit="rad/s"), "initial joint rates", default=_zeros, default_text="zeros"),
    Field("driver", Sub("driver"), "the robot a live node drives (bilateral node)", default={"kind": "simulated"}),
)

declare(
    TableSchema("scenario", "scenario file, top level", "", kind_key=None, kinds=(Kind(None, "", (
        Field("name", Text(), "the scenario's name (results, figures)", default="scenario"),
        Field("duration", Number(lo=0.0, lo_open=True, unit="s"), "simulated time", check=_set_ctx("duration")),
        Field("seed", Integer(), "default seed of every random part", default=0, check=_set_ctx("seed")),
        Field("solver", Sub("solver"), "integration settings", default={}),
        Field("local", Sub("robot"), "the local (operator) manipulator", check=_set_ctx("local")),
        Field("remote", Sub("robot"), "the remote (redundant) manipulator", check=_set_ctx("remote")),
        Field("channel", Sub("channel"), "the delays of the communication channel"),
        Field("controller", Sub("controller"), "the control law of both sides"),
        Field("subtask", Sub("subtask"), "the remote robot's null-space sub-task cost", default={"kind": "none"}),
        Field("operator", Sub("operator"), "the operator force on the local end-effector", default={}),
        Field("environment", Sub("environment"), "what the remote end-effector touches", default={"kind": "none"}),
        Field("network", Sub("network"), "the packet network of live runs (bilateral netem)", default={}),
    )),)),
    TableSchema("solver", "solver", "solver", kind_key=None, kinds=(Kind(None, "", (
        Field("step", Number(lo=0.0, lo_open=True, unit="s"), 'fixed RK4 step (selects method = "rk4"), <= duration',
              default=None,
              default_text="chosen per scenario"),
        Field("record_every", Number(lo=0.0, lo_open=True, unit="s"), "output sample interval, <= duration",
              default=0.01),
        Field("method", Choice(SOLVER_METHODS),
              "integration method", default=None,
              default_text='"auto" ("rk4" when solver.step is set or controller.kind = "tdpa")',
              dump=_dump_method),
        Field("rtol", Number(lo=0.0, lo_open=True, hi=0.1), "relative tolerance of the adaptive method",
              default=1.0e-6),
        Field("atol", Number(lo=0.0, lo_open=True, unit="rad, rad/s"),
              "absolute tolerance of the adaptive method (joint angles and rates)", default=1.0e-8),
        Field("max_step", Number(lo=0.0, lo_open=True, unit="s"), "longest adaptive step, <= duration",
              default=None, default_text="unbounded"),
        Field("divergence_rate", Number(lo=0.0, lo_open=True, unit="rad/s"),
              "a joint faster than this stops the run (diverged)", default=1.0e3),
    ), build=_build_solver),)),
    TableSchema("robot", "robot models", "local, remote", kind_key="model", kind_default="planar", kind_attr="model",
                kinds=(
        Kind("planar", "n-link planar revolute chain in the vertical X-Y plane, point masses at the link ends "
             "(the paper's model)", _PLANAR_FIELDS, build=_scenario_class("RobotSpec"), check=_planar_mass_matrix),
        Kind("planar-rods", "n-link planar revolute chain in the vertical X-Y plane, uniform rods", _PLANAR_FIELDS,
             build=_scenario_class("RobotSpec"), check=_planar_mass_matrix),
        Kind("urdf", "a serial revolute manipulator from a URDF file (Pinocchio); joint limits from the file", (
            Field("urdf", File("URDF", "an existing URDF file (relative to the scenario file; looked at {resolved})"),
                  "the URDF file"),
            Field("end_effector", Text(), "frame whose origin is the end-effector position X"),
            Field("task_axes", TaskAxes(), "world axes of the task space", default=["x", "y", "z"]),
            Field("gravity", Vector(3, unit="m/s^2"), "gravity vector in the world frame", default=[0.0, 0.0, -9.81],
                  check=_load_urdf),
            Field("torque_limit", UrdfTorqueLimit(PER_JOINT, lo=0.0, lo_open=True, unit="N m"),
                  "actuator limits B_i of the saturation S(tau) (eq. 2)",
                  dump=lambda r, ctx: "urdf" if r.torque_limit_from_urdf else list(r.torque_limit)),
            Field("q0", Vector(PER_JOINT, unit="rad"), "initial joint angles, inside the URDF's joint limits",
                  check=_inside_urdf_limits),
            Field("qd0", Vector(PER_JOINT, unit="rad/s"), "initial joint rates", default=_zeros, default_text="zeros"),
            Field("driver", Sub("driver"), "the robot a live node drives (bilateral node)",
                  default={"kind": "simulated"}),
        ), build=_build_urdf_robot),
    )),
    TableSchema("channel", "channel", "channel", kind_key=None, kinds=(Kind(None, "", (
        Field("forward", Sub("delay"), "d_l(t), local -> remote"),
        Field("backward", Sub("delay"), "d_r(t), remote -> local"),
    )),)),
    TableSchema("delay", "delay profiles", "channel.forward, channel.backward", kinds=(
        Kind("constant", "d = value", (
            Field("value", _SECONDS_NONNEG, "the delay"),
        ), build=ch.ConstantDelay),
        Kind("sinusoid", "d = offset + amplitude sin(frequency t + phase), offset >= amplitude", (
            Field("offset", Number(unit="s"), "mean delay"),
            Field("amplitude", _SECONDS_NONNEG, "amplitude of the variation"),
            Field("frequency", Number(lo=0.0, unit="rad/s"), "angular frequency"),
            Field("phase", Number(unit="rad"), "phase at t = 0", default=0.0),
        ), build=ch.SinusoidDelay, check=_sinusoid_nonnegative),
        Kind("piecewise-linear", "linear between the points, held outside", (
            Field("points", Points("s", "s", v_lo=0.0), "breakpoints [t, d]"),
        ), build=ch.PiecewiseLinearDelay),
        Kind("random", "smooth seeded random: offset + a sum of sinusoids with sum |a_i| = amplitude, "
             "bounded by offset +- amplitude", (
            Field("offset", _SECONDS_NONNEG, "mean delay, >= amplitude"),
            Field("amplitude", _SECONDS_NONNEG, "largest deviation from the offset"),
            Field("bandwidth", Number(lo=0.0, lo_open=True, unit="rad/s"), "highest frequency of the components",
                  default=1.0),
            Field("seed", Integer(), "seed of the components", default=lambda s: s.ctx.seed,
                  default_text="the scenario's seed"),
            Field("components", Integer(lo=1), "number of sinusoids", default=8),
        ), build=ch.RandomDelay, check=_random_nonnegative),
        Kind("trace", "a recorded trace: CSV rows 't, delay', linear in between", (
            Field("file", File("CSV", "an existing CSV file (looked for {resolved})"), "the CSV file [s, s]",
                  attr="source"),
        ), build=_read_trace, matches=lambda p: type(p) is ch.TraceDelay),
        Kind("expression", "a math expression of t, >= 0 over the run (never executed: a whitelisted parser)", (
            Field("expr", Expression(), "d(t) [s] as an expression of t [s]"),
        ), build=ch.ExpressionDelay),
        Kind("network", "a packet network: [network]'s rate, jitter, loss, duplication and reordering on top of "
             "a delay profile, the newest packet held (delay + the packet's age)", (
            Field("delay", Sub("delay"), "the network's one-way delay at a packet's send time",
                  check=_not_a_network_delay),
        ), build=netem.NetworkDelay),
    )),
    # each kind its own spec class, told apart by its type (the class sets its kind itself)
    TableSchema("controller", "controllers", "controller", kind_default="npd", kinds=(
        Kind("npd", "the paper's nP+D law, eq. (7): bounded proportional term phi P(e) plus damping", (
            Field("phi", PerItem(PER_TASK_AXIS, lo=0.0, lo_open=True, unit="N/m"), "proportional gain Phi"),
            Field("shaping", Choice({"atan": "P(e) = b w atan(e / w), bound N = b w pi/2",
                                     "tanh": "P(e) = b w tanh(e / w), bound N = b w"}, title="shaping functions"),
                  "the bounded function P", default="atan"),
            Field("b", Number(lo=0.0, lo_open=True, hi=1.0), "amplitude of P", default=1.0),
            _SHAPING_WIDTH,
            Field("sigma_local", PerItem(PER_LOCAL_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_l of the local robot"),
            Field("sigma_remote", PerItem(PER_REMOTE_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_r of the remote robot"),
        ), build=specs.NpdSpec),
        Kind("pd", "classical task-space P+D with gravity compensation, eq. (7) with a linear P: "
             "tau = -Theta - J^T K_p e - Sigma phi", (
            Field("kp", PerItem(PER_TASK_AXIS, lo=0.0, lo_open=True, unit="N/m"), "proportional gain K_p",
                  attr="phi"),
            Field("sigma_local", PerItem(PER_LOCAL_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_l of the local robot"),
            Field("sigma_remote", PerItem(PER_REMOTE_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_r of the remote robot"),
        ), build=specs.PdSpec, fixed={"shaping": LINEAR, "b": 1.0}),
        Kind("wave", "wave variables in the task space (Niemeyer & Slotine 1991) with the time-varying-delay "
             "scaling (Lozano, Chopra & Spong 2002) and a remote PD on the velocity command: a passive channel; "
             "the drift correction of Chopra, Spong & Lozano (2006) is an opt-in outside that", (
            Field("impedance", Number(lo=0.0, lo_open=True, unit="N s/m"), "wave impedance b",
                  attr="wave_impedance", default=2.0),
            Field("drift_gain", Number(lo=0.0, unit="1/s"),
                  "rate lambda of the drift correction d/dt X_rd = Xd_rd + lambda (X_l(t - d_l) - X_rd). 0 (the "
                  "default): none, the channel is passive and the remote keeps an initial offset and drifts. > 0: "
                  "removes the drift but injects energy without bound: NOT passive (the certificate says so)",
                  default=0.0),
            Field("remote_kp", Number(lo=0.0, lo_open=True, unit="N/m"), "remote PD: stiffness tracking X_rd",
                  default=20.0),
            Field("remote_kd", Number(lo=0.0, unit="N s/m"), "remote PD: damping tracking Xd_rd", default=2.0),
            Field("scaling", Choice({"time-varying": "u_r(t) = sqrt(1 - d_l'(t)) u_l(t - d_l): passive for d' < 1",
                                     "none": "u_r(t) = u_l(t - d_l): the constant-delay channel"},
                                    title="wave scalings"), "the received waves' scaling", attr="wave_scaling",
                  default="time-varying"),
            _SIGMA_LOCAL, _SIGMA_REMOTE,
        ), build=_without_task_gain(specs.WaveSpec), matches=_of_class(specs.WaveSpec)),
        Kind("tdpa", "the time-domain passivity approach (Ryu, Artigas & Preusche 2010) around eq. (7)'s coupling "
             "phi P(e): passivity observers on each side, a variable damper when the observed energy runs out", (
            Field("phi", PerItem(PER_TASK_AXIS, lo=0.0, lo_open=True, unit="N/m"), "proportional gain Phi"),
            Field("shaping", Choice({"atan": "P(e) = b w atan(e / w)", "tanh": "P(e) = b w tanh(e / w)",
                                     LINEAR: "P(e) = e (classical P+D)"}, title="TDPA couplings"),
                  "the function P", default=LINEAR),
            Field("b", Number(lo=0.0, lo_open=True, hi=1.0), "amplitude of P (atan, tanh)", default=1.0),
            _SHAPING_WIDTH,
            Field("energy_margin", Number(lo=0.0, lo_open=True, unit="J"),
                  "the observed energy below which the damper acts", default=0.01),
            _SIGMA_LOCAL, _SIGMA_REMOTE,
        ), build=specs.TdpaSpec),
        Kind("pd-joint", "joint-space P+d (Nuno, Ortega, Barabanov & Basanez 2008): tau = G - K (q - q_peer(t - d)) "
             "- B qd, for two robots with the same joints and no sub-task", (
            Field("kp", Number(lo=0.0, lo_open=True, unit="N m/rad"), "joint stiffness K", attr="joint_kp"),
            _SIGMA_LOCAL, _SIGMA_REMOTE,
        ), build=_without_task_gain(specs.PdJointSpec), matches=_of_class(specs.PdJointSpec)),
    )),
    TableSchema("subtask", "sub-task costs", "subtask", kind_attr="kind", kinds=(
        Kind("quadratic", "f = 1/2 q^T Q q + c^T q", (
            Field("Q", Matrix(PER_REMOTE_JOINT), "symmetric weight matrix", check=_symmetric),
            Field("c", Vector(PER_REMOTE_JOINT), "linear term", default=_remote_zeros, default_text="zeros"),
        ), build=_scenario_class("SubtaskSpec")),
        Kind("joint-centering", "f = 1/2 sum_i w_i (q_i - c_i)^2", (
            Field("center", PerItem(PER_REMOTE_JOINT, unit="rad"), "joint angles c_i to stay near",
                  default=_center_default, default_text="0, or the middle of the URDF limits"),
            Field("weight", PerItem(PER_REMOTE_JOINT, lo=0.0), "weights w_i [1/rad^2]", default=_weight_default,
                  default_text="0.01, or 1/(upper - lower)^2 for a URDF robot"),
        ), build=_scenario_class("SubtaskSpec")),
        Kind("none", "f = 0: no sub-task", (), build=_scenario_class("SubtaskSpec")),
        Kind("manipulability", "f = -gain sqrt(det(J J^T)) (Yoshikawa's measure, maximised)", (
            Field("gain", Number(lo=0.0), "weight of the measure", default=1.0),
        ), build=_scenario_class("SubtaskSpec")),
    )),
    TableSchema("operator", "operator", "operator", kind_key=None, kinds=(Kind(None, "", tuple(
        Field(a, Sub("force"), f"force along {a} on the local end-effector", default=_ZERO_FORCE,
              when=_on_axis(a), when_text=f"when {a} is a task axis") for a in TASK_AXES),
    ),)),
    TableSchema("force", "force profiles", "operator.x, operator.y, operator.z", kinds=(
        Kind("constant", "F = value", (
            Field("value", Number(unit="N"), "the force"),
        ), build=fo.ConstantForce),
        Kind("piecewise-linear", "linear between the points, held outside", (
            Field("points", Points("s", "N"), "breakpoints [t, F]"),
        ), build=fo.PiecewiseLinearForce),
        Kind("hann", "amplitude sin^2(pi (t - start) / width) for start <= t <= start + width, 0 outside", (
            Field("amplitude", Number(unit="N"), "peak force"),
            Field("start", _SECONDS_NONNEG, "start of the pulse", default=0.0),
            Field("width", Number(lo=0.0, lo_open=True, unit="s"), "duration of the pulse"),
        ), build=fo.HannPulse),
        Kind("sum", "the sum of the terms", (
            Field("terms", SubList("force"), "force profiles to add", attr="terms_"),
        ), build=fo.SumForce),
    )),
    TableSchema("network", "packet network (live runs: bilateral netem)", "network", kind_key=None,
                kinds=(Kind(None, "", (
        Field("rate", Number(lo=0.0, lo_open=True, hi=1.0e5, unit="Hz"), "packets each side sends per second",
              default=1000.0),
        Field("jitter_shift", _SECONDS_NONNEG, "jitter = shift + Gamma(shape, scale), added to the delay",
              default=0.0),
        Field("jitter_shape", Number(lo=0.0), "gamma shape k of the jitter (0: no gamma part)", default=0.0),
        Field("jitter_scale", _SECONDS_NONNEG, "gamma scale theta of the jitter", default=0.0),
        Field("loss", Sub("loss"), "packet loss, each direction", default={"kind": "bernoulli"}),
        Field("duplicate", _PROBABILITY, "probability that a packet arrives twice", default=0.0),
        Field("reorder", _PROBABILITY, "probability that a packet is held reorder_delay more", default=0.0),
        Field("reorder_delay", _SECONDS_NONNEG, "extra delay of a reordered packet", default=0.0),
    ), build=_scenario_class("NetworkSpec")),)),
    TableSchema("loss", "loss models", "network.loss", kinds=(
        Kind("bernoulli", "each packet lost independently with probability p", (
            Field("p", _PROBABILITY, "loss probability per packet", default=0.0),
        ), build=netem.Bernoulli),
        Kind("gilbert-elliott", "two-state Markov bursts: good -> bad p_gb, bad -> good p_bg per packet", (
            Field("p_gb", _PROBABILITY, "probability of going from the good to the bad state"),
            Field("p_bg", Number(lo=0.0, lo_open=True, hi=1.0), "probability of going back to the good state"),
            Field("loss_good", _PROBABILITY, "loss probability in the good state", default=0.0),
            Field("loss_bad", _PROBABILITY, "loss probability in the bad state", default=1.0),
        ), build=netem.GilbertElliott),
    )),
    TableSchema("driver", "robot drivers", "local.driver, remote.driver", kind_default="simulated", kind_attr="kind",
                kinds=(
        Kind("simulated", "the scenario's robot integrated by the compiled core (RK4 over each tick, torque held)",
             (), build=_scenario_class("DriverSpec")),
        Kind("mujoco", "MuJoCo simulates the URDF robot: its dynamics, joint limits, integrator and contact with the "
             "scenario's wall (the mujoco extra)", (
            Field("substeps", Integer(lo=1, hi=1000), "MuJoCo steps per tick", default=4),
        ), build=_scenario_class("DriverSpec")),
        Kind("franka", "a Franka arm over the libfranka protocol (pylibfranka: an FR3, or franky-sim), 1 kHz "
             "torque control, gravity added by the robot (the franka extra)", (
            Field("host", Text(), "the robot's address (franky-sim: 127.0.0.x)", default="127.0.0.1"),
            Field("torque_rate", Number(lo=0.0, lo_open=True, hi=1000.0, unit="N m/s"),
                  "largest change of a joint torque per second (libfranka's limit: 1000)", default=1000.0),
        ), build=_scenario_class("DriverSpec")),
    )),
    TableSchema("environment", "environments", "environment", kinds=(
        Kind("none", "free motion", (), build=lambda values, scope: None, matches=lambda w: w is None),
        Kind("wall", "a stiff spring-damper half-space n . X <= position, acting while penetrated", (
            Field("position", Number(unit="m"), "the wall's offset along the normal"),
            Field("normal", Vector(PER_TASK_AXIS), "outward normal (normalised by the simulator), non-zero",
                  check=_nonzero_normal),
            Field("stiffness", Number(lo=0.0, lo_open=True, unit="N/m"), "spring constant"),
            Field("damping", Number(lo=0.0, unit="N s/m"), "damping, only while penetrated", default=0.0),
        ), build=fo.Wall),
    )),
)


def top_level(sc: Any) -> dict[str, Any]:
    """A resolved scenario (:class:`bilateral.config.scenario.Scenario`) as the values of the
    top-level table, by field: ``channel`` and ``operator`` are tables of one kind, their
    values the scenario's ``forward``/``backward`` and ``operator_x``/``_y``/``_z``."""
    return {"name": sc.name, "duration": sc.duration, "seed": sc.seed, "solver": sc.solver,
            "local": sc.local, "remote": sc.remote,
            "channel": {"forward": sc.forward, "backward": sc.backward},
            "controller": sc.controller, "subtask": sc.subtask,
            "operator": {a: sc.operator_force(a) for a in TASK_AXES}, "environment": sc.environment,
            "network": sc.network}
