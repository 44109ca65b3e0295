"""The rules that relate two tables of a scenario (or a table and the top-level duration), in
one place.

Each rule is a small function of the resolved :class:`bilateral.config.scenario.Scenario` that
raises :class:`ScenarioError` naming the field path, its value and what was expected;
:data:`RULES` lists them and :func:`check_scenario` runs them. ``Scenario.__post_init__`` calls
it, so a scenario parsed from a file and one made with ``dataclasses.replace`` (a sweep,
``stability.tune``, a comparison's variant, a test) meet the same rules, once each.

What a rule presumes: each field it relates is valid on its own. A field's type, range and
length within its table are checked when a file is parsed (:mod:`bilateral.config.declarations`);
inside the library objects are trusted for those, and what runs a scenario checks the few
fields a ``replace`` commonly gets wrong by name (the duration and the step:
:func:`bilateral.sim.run.simulate`; the controller's kind: its registry). So a rule relating a
value to the duration waits for a finite duration > 0, and a rule on a controller kind skips a
kind that is not one (refused by name where it is used).

Adding a rule: a function here over the scenario, named for what it requires, raising through
:func:`bilateral.config.schema.fail` with the path of the field to change; its place in
:data:`RULES` (after the rules it presumes); and a case in ``tests/unit/test_rules.py`` that
builds the violating scenario with ``dataclasses.replace``. Keep it cheap: sweeps and
``stability.tune`` create many scenarios (what samples is cached).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from bilateral.config.declarations import TABLES, top_level
from bilateral.config.schema import (
    Context,
    Field,
    Length,
    Matrix,
    Scope,
    Sub,
    SubList,
    fail,
    field_value,
    join,
)
from bilateral.config.specs import WaveSpec
from bilateral.errors import ScenarioError
from bilateral.model import channel as ch
from bilateral.model.controllers import CONTROLLERS
from bilateral.model.forces import ConstantForce
from bilateral.model.network import NetworkDelay

if TYPE_CHECKING:
    from bilateral.config.scenario import Scenario

__all__ = [
    "RULES",
    "check_scenario",
    "drivers_fit_robots",
    "expression_delays_nonnegative",
    "lists_follow_the_robots",
    "operator_on_task_axes",
    "pd_joint_same_joints",
    "pd_joint_without_subtask",
    "robots_coupled",
    "solver_method_fits_controller",
    "solver_times_within_duration",
    "wave_scaling_without_packets",
]

#: the robot drivers that need a URDF robot (MuJoCo reads the file; a Franka arm's model is one)
URDF_DRIVERS = ("mujoco", "franka")


def _valid_duration(d: Any) -> bool:
    return not isinstance(d, bool) and isinstance(d, (int, float)) and math.isfinite(d) and d > 0


# ----------------------------------------------------------------------------- the robots
def robots_coupled(sc: Scenario) -> None:
    """``local.model``, ``remote.model``, ``remote.task_axes``: both robots URDF or both planar
    chains, with the same task axes (the coupling ``e_l = X_l - X_r`` needs one task space)."""
    local, remote = sc.local, sc.remote
    if (local.model == "urdf") != (remote.model == "urdf"):
        side, robot = ("local", local) if local.model != "urdf" else ("remote", remote)
        fail(f"{side}.model", robot.model, "'urdf' like the other robot: a scenario couples two URDF robots or two "
             "planar chains (the planar arms exist as URDFs: tests/data/planar2r.urdf, planar3r.urdf)")
    if local.task_axes != remote.task_axes:
        fail("remote.task_axes", list(remote.task_axes),
             f"the local robot's task axes {list(local.task_axes)}: e_l = X_l - X_r needs a shared task space")


def drivers_fit_robots(sc: Scenario) -> None:
    """``local.driver.kind``, ``remote.driver.kind``: the MuJoCo and Franka drivers need a URDF
    robot (MuJoCo simulates the robot from its file; a Franka arm's model is its URDF)."""
    for side in ("local", "remote"):
        robot = getattr(sc, side)
        if robot.model != "urdf" and robot.driver.kind in URDF_DRIVERS:
            fail(f"{side}.driver.kind", robot.driver.kind, "a URDF robot (model = \"urdf\") for this driver: MuJoCo "
                 "simulates the robot from its URDF file, a Franka arm's model is its URDF")


# ----------------------------------------------------------------------------- lists sized by the robots
def _robot_length(f: Field) -> Length | None:
    n = f.type.declared_length()
    return n if isinstance(n, Length) and n.of_robots else None


def _sized(f: Field, tables: set[str] | frozenset[str]) -> bool:
    """Whether ``f`` is sized by the robots or is a table (a list of tables) among ``tables``."""
    return _robot_length(f) is not None or (isinstance(f.type, (Sub, SubList)) and f.type.name in tables)


def _tables_sized_by_the_robots() -> frozenset[str]:
    """The declared tables with a field whose length is read from the robots, directly or in a
    nested table (the controller, the sub-task, the environment, and the top level holding them)."""
    found: set[str] = set()
    grew = True
    while grew:
        grew = False
        for name, t in TABLES.items():
            if name not in found and any(_sized(f, found) for k in t.kinds for f in k.fields):
                found.add(name)
                grew = True
    return frozenset(found)


_SIZED = _tables_sized_by_the_robots()
#: per table and kind, the fields that are sized by the robots or lead to a table that has some
_SIZED_FIELDS: dict[tuple[str, str | None], tuple[Field, ...]] = {
    (name, k.name): tuple(f for f in k.fields if _sized(f, _SIZED))
    for name, t in TABLES.items() if name in _SIZED for k in t.kinds}


def _check_sizes(name: str, obj: Any, path: str, scope: Scope) -> None:
    try:
        kind = TABLES[name].kind_of(obj)
    except (ScenarioError, TypeError):
        return  # an unknown kind (made around the parser): refused by name where it is used
    for f in _SIZED_FIELDS[name, kind.name]:
        if f.when is not None and not f.when(scope.ctx):
            continue
        value = field_value(obj, f.name)
        fpath = join(path, f.key)
        if value is None:
            continue
        if isinstance(f.type, Sub):
            _check_sizes(f.type.name, value, fpath, scope)
        elif isinstance(f.type, SubList):
            for i, item in enumerate(value):
                _check_sizes(f.type.name, item, f"{fpath}[{i}]", scope)
        else:
            length = _robot_length(f)
            assert length is not None
            n = length.of(scope)
            if isinstance(f.type, Matrix):
                if len(value) != n or any(len(row) != n for row in value):
                    fail(fpath, [list(row) for row in value], f"a {n}x{n} matrix ({length.text})")
            elif len(value) != n:
                fail(fpath, list(value), f"a list of {n} numbers ({length.text}), got {len(value)}")


def lists_follow_the_robots(sc: Scenario) -> None:
    """Every list declared with one entry per joint of a robot or per task axis (a
    :class:`bilateral.config.schema.Length` ``of_robots``: ``controller.phi``, ``.sigma_local``,
    ``.sigma_remote``, ``subtask.Q``, ``subtask.center``, ``environment.normal``, ...) has that
    many, read from the declarations."""
    ctx = Context(seed=sc.seed, duration=sc.duration, local=sc.local, remote=sc.remote, controller=sc.controller)
    _check_sizes("scenario", top_level(sc), "", Scope("", ctx))
    # the coupling's gains are every law's (ControllerSpec): declared by the kinds that set them,
    # built as zeros by the others (wave, pd-joint), one per task axis either way
    phi = sc.controller.phi
    if len(phi) != len(sc.task_axes):
        fail("controller.phi", list(phi), f"{len(sc.task_axes)} values (one per task axis "
             f"{', '.join(sc.task_axes)}; the {sc.controller.kind} law's)")


def operator_on_task_axes(sc: Scenario) -> None:
    """``operator.z``: an operator force only along a task axis (a planar scene has no z to push
    along: a force there would be dropped without a word)."""
    for axis in ("x", "y", "z"):
        force = sc.operator_force(axis)
        if axis not in sc.task_axes and force != ConstantForce(0.0):
            fail(f"operator.{axis}", repr(force), f"no force (the task axes are {', '.join(sc.task_axes)})")


# ----------------------------------------------------------------------------- the controller
def pd_joint_same_joints(sc: Scenario) -> None:
    """``controller.kind = "pd-joint"``: joint-space P+d couples joint i of one robot to joint i
    of the other, so both have the same number of joints."""
    n, m = sc.local.dof, sc.remote.dof
    if sc.controller.kind == "pd-joint" and n != m:
        fail("controller.kind", "pd-joint", f"two robots with the same number of joints (local {n}, remote {m}): "
             "joint-space P+d couples q_l,i to q_r,i, which a heterogeneous pair does not have; use a task-space "
             'scheme ("npd", "pd", "wave", "tdpa")')


def pd_joint_without_subtask(sc: Scenario) -> None:
    """``subtask.kind``: "none" with joint-space P+d (no null space is left for a sub-task)."""
    if sc.controller.kind == "pd-joint" and sc.subtask.kind != "none":
        fail("subtask.kind", sc.subtask.kind, '"none" with controller.kind = "pd-joint" (joint-space P+d couples '
             "every joint of the remote robot to the local one: no null space is left for a sub-task)")


def solver_method_fits_controller(sc: Scenario) -> None:
    """``solver.method``: the method the controller's kind needs
    (:data:`bilateral.model.controllers.CONTROLLERS`: ``"tdpa"`` needs ``"rk4"``). A file that
    leaves the method out gets that one (:func:`bilateral.config.scenario.parse_scenario`); here
    the method counts as set."""
    kind = sc.controller.kind
    unit = CONTROLLERS.get(kind) if isinstance(kind, str) else None
    if unit is None or unit.method is None or sc.solver.method == unit.method:
        return
    fail("solver.method", sc.solver.method, f'"{unit.method}" with controller.kind = "{kind}" ({unit.method_reason}); '
         f'leave solver.method out (the kind then runs with "{unit.method}") or set solver.method = '
         f'"{unit.method}"')


def wave_scaling_without_packets(sc: Scenario) -> None:
    """``controller.scaling``: the wave scheme's time-varying scaling is for continuous delays,
    not for a packet-network channel."""
    c = sc.controller
    if (isinstance(c, WaveSpec) and c.wave_scaling == "time-varying"
            and any(isinstance(d, NetworkDelay) for d in (sc.forward, sc.backward))):
        raise ScenarioError('controller.scaling = "time-varying": expected "none" with a "network" channel (a held '
                            "packet's delay grows at rate 1, where sqrt(1 - d') closes the channel, and drops at each "
                            "arrival: the scaling is for continuous delays; over packets the waves are held as they "
                            "arrive)")


# ----------------------------------------------------------------------------- the duration
def solver_times_within_duration(sc: Scenario) -> None:
    """``solver.step``, ``solver.record_every``, ``solver.max_step``: at most the duration."""
    d = sc.duration
    if not _valid_duration(d):
        return
    for key in ("step", "record_every", "max_step"):
        value = getattr(sc.solver, key)
        if value is not None and value > d:
            fail(f"solver.{key}", value, f"a value <= duration ({d:g} s)")


def _delay_profiles(sc: Scenario) -> Iterator[tuple[str, Any]]:
    """``(path, profile)`` of each direction's delay profile, a packet network's own one inside it."""
    for path, prof in (("channel.forward", sc.forward), ("channel.backward", sc.backward)):
        while isinstance(prof, NetworkDelay):
            path, prof = f"{path}.delay", prof.delay
        yield path, prof


def _expression_minimum(prof: ch.ExpressionDelay, horizon: float) -> float | str:
    """The smallest delay of ``prof`` on ``[0, horizon]`` (sampled, and cached by the profile:
    sweeps and ``stability.tune`` make many scenarios with the same delays), or why it has none."""
    try:
        return prof.bounds(horizon).minimum
    except ValueError as exc:
        return str(exc)


def expression_delays_nonnegative(sc: Scenario) -> None:
    """``channel.forward.expr``, ``channel.backward.expr`` (``....delay.expr`` inside a packet
    network): an expression delay stays >= 0 over the run's duration."""
    horizon = sc.duration
    if not _valid_duration(horizon):
        return
    for path, prof in _delay_profiles(sc):
        if not isinstance(prof, ch.ExpressionDelay):
            continue
        minimum = _expression_minimum(prof, float(horizon))
        if isinstance(minimum, str):
            raise ScenarioError(f"{path}.expr = {prof.expr!r}: {minimum}")
        if minimum < 0:
            raise ScenarioError(f"{path}.expr = {prof.expr!r}: the delay reaches {minimum:.4g} s < 0 on "
                                f"[0, {horizon:g}] s; delays must be >= 0")


#: every rule relating two tables, in the order they run (a rule may presume the ones before it)
RULES: tuple[Callable[[Scenario], None], ...] = (
    robots_coupled,
    drivers_fit_robots,
    lists_follow_the_robots,
    operator_on_task_axes,
    pd_joint_same_joints,
    pd_joint_without_subtask,
    solver_method_fits_controller,
    wave_scaling_without_packets,
    solver_times_within_duration,
    expression_delays_nonnegative,
)


def check_scenario(sc: Scenario) -> None:
    """Run every rule of :data:`RULES` on ``sc``.

    Raises
    ------
    ScenarioError
        From the first rule ``sc`` breaks, naming the field path, its value and what was expected.
    """
    for rule in RULES:
        rule(sc)
