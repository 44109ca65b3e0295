"""The rules relating two tables of a scenario (bilateral.config.rules) hold for every Scenario
made, parsed or built with ``dataclasses.replace``, and a packet-network delay is bound to the
scenario's own network, seed and duration: before, ``replace(sc, duration=...)`` kept the delay
table drawn for the old run (a silent wrong result) and a list of the wrong length passed."""

from __future__ import annotations

import warnings
from collections import Counter
from dataclasses import replace
from pathlib import Path

import pytest

from bilateral.config import rules
from bilateral.config.scenario import ScenarioError, load_scenario
from bilateral.config.specs import DriverSpec, SubtaskSpec
from bilateral.model import channel as ch
from bilateral.model.forces import ConstantForce
from bilateral.model.network import BACKWARD_SEED_OFFSET, NetworkDelay

DATA = Path(__file__).parents[1] / "data"
#: a lossy, jittery packet network: its delay table depends on the seed
NETWORK = {"rate": 500.0, "jitter_shift": 0.001, "jitter_shape": 2.0, "jitter_scale": 0.002,
           "loss": {"kind": "bernoulli", "p": 0.2}}
NET = {"kind": "network", "delay": {"kind": "constant", "value": 0.05}}


def _network(duration: float = 1.0):
    """paper-s1 over a packet network both ways."""
    return load_scenario("paper-s1").with_duration(duration).with_changes(
        {"channel": {"forward": NET, "backward": NET}, "network": NETWORK})


# ----------------------------------------------------------------------------- the network delays' binding
def test_replacing_the_duration_redraws_the_network_delays_over_the_new_run():
    sc = _network(1.0)
    longer = replace(sc, duration=2.0)
    fresh = sc.with_duration(2.0)
    for direction in ("forward", "backward"):
        got, want = getattr(longer, direction), getattr(fresh, direction)
        assert isinstance(got, NetworkDelay) and got.horizon == 2.0
        assert got.points == want.points
        assert got.points[-1][0] == 2.0  # the table reaches the new end, not the old run's
        assert got.bounds(2.0) == want.bounds(2.0)
    assert longer == fresh


def test_replacing_the_seed_redraws_both_directions():
    sc = _network(1.0)
    other = replace(sc, seed=sc.seed + 5)
    assert other.forward.seed == sc.seed + 5
    assert other.backward.seed == sc.seed + 5 + BACKWARD_SEED_OFFSET
    fresh = sc.with_changes({"seed": sc.seed + 5})
    assert (other.forward.points, other.backward.points) == (fresh.forward.points, fresh.backward.points)
    assert other.forward.points != sc.forward.points  # the seed matters here (jitter, loss)


def test_replacing_the_network_redraws_the_delays_and_an_unrelated_change_keeps_them():
    sc = _network(1.0)
    slower = replace(sc, network=replace(sc.network, rate=100.0))
    assert slower.forward.network.rate == slower.backward.network.rate == 100.0
    assert slower.forward.points == sc.with_changes({"network.rate": 100.0}).forward.points
    renamed = replace(sc, name="renamed")
    assert renamed.forward is sc.forward and renamed.backward is sc.backward  # the drawn tables kept


# ----------------------------------------------------------------------------- each rule
def _s1():
    return load_scenario("paper-s1")


def _s3():
    return load_scenario("paper-s3")


def _urdf():
    pytest.importorskip("pinocchio")
    return load_scenario(DATA / "paper-s1-urdf.toml")


def _same_joints():
    """paper-s1 with its local arm on both sides and joint-space P+d."""
    sc = _s1()
    c = sc.controller
    return replace(sc, remote=sc.local, subtask=SubtaskSpec("none"),
                   controller=c.as_kind("pd-joint", joint_kp=5.0, sigma_remote=c.sigma_remote[:2]))


def _expression(sc, expr: str, duration: float):
    return replace(sc, duration=duration, forward=ch.ExpressionDelay(expr))


CASES = [
    (rules.robots_coupled, lambda: replace(_urdf(), local=_s1().local),
     r"local\.model = 'planar': expected 'urdf' like the other robot"),
    (rules.robots_coupled, lambda: replace(_urdf(), remote=replace(_urdf().remote, task_axes=("x", "y", "z"))),
     r"remote\.task_axes = \['x', 'y', 'z'\]: expected the local robot's task axes \['x', 'y'\]"),
    (rules.drivers_fit_robots, lambda: replace(_s1(), remote=replace(_s1().remote, driver=DriverSpec("mujoco"))),
     r"remote\.driver\.kind = 'mujoco': expected a URDF robot"),
    (rules.lists_follow_the_robots, lambda: replace(_s1(), controller=replace(_s1().controller, sigma_local=(1.0,))),
     r"controller\.sigma_local = \[1\.0\]: expected a list of 2 numbers \(one per local joint\), got 1"),
    (rules.lists_follow_the_robots, lambda: replace(_s1(), controller=replace(_s1().controller, phi=(2.0,) * 3)),
     r"controller\.phi = \[2\.0, 2\.0, 2\.0\]: expected a list of 2 numbers \(one per task axis\), got 3"),
    (rules.lists_follow_the_robots, lambda: replace(_s1(), remote=_s1().local),  # the damping, the sub-task
     r"controller\.sigma_remote = \[.*\]: expected a list of 2 numbers \(one per remote joint\), got 3"),
    (rules.lists_follow_the_robots,
     lambda: replace(_s3(), subtask=replace(_s3().subtask, Q=((1.0, 0.0), (0.0, 1.0)), c=(0.0, 0.0))),
     r"subtask\.Q = \[\[1\.0, 0\.0\], \[0\.0, 1\.0\]\]: expected a 3x3 matrix \(one per remote joint\)"),
    (rules.lists_follow_the_robots, lambda: replace(_s3(), environment=replace(_s3().environment, normal=(1.0,))),
     r"environment\.normal = \[1\.0\]: expected a list of 2 numbers \(one per task axis\), got 1"),
    (rules.lists_follow_the_robots,  # the wave law's phi is built, not declared: checked all the same
     lambda: replace(_s1(), controller=_s1().controller.as_kind("wave", phi=(0.0,) * 3)),
     r"controller\.phi = \[0\.0, 0\.0, 0\.0\]: expected 2 values \(one per task axis x, y; the wave law's\)"),
    (rules.operator_on_task_axes, lambda: replace(_s1(), operator_z=ConstantForce(1.0)),
     r"operator\.z = .*ConstantForce\(value=1\.0\).*: expected no force \(the task axes are x, y\)"),
    (rules.pd_joint_same_joints, lambda: replace(_same_joints(), remote=_s1().remote,
                                                 controller=replace(_same_joints().controller,
                                                                    sigma_remote=_s1().controller.sigma_remote)),
     r"controller\.kind = 'pd-joint': expected two robots with the same number of joints \(local 2, remote 3\)"),
    (rules.pd_joint_without_subtask, lambda: replace(_same_joints(), subtask=SubtaskSpec("manipulability")),
     r"subtask\.kind = 'manipulability': expected \"none\" with controller\.kind = \"pd-joint\""),
    (rules.solver_method_fits_controller, lambda: replace(_s1(), controller=_s1().controller.as_kind("tdpa")),
     r"solver\.method = 'auto': expected \"rk4\" with controller\.kind = \"tdpa\""),
    (rules.wave_scaling_without_packets,
     lambda: replace(_network(), controller=_network().controller.as_kind("wave", wave_scaling="time-varying")),
     r"controller\.scaling = \"time-varying\": expected \"none\" with a \"network\" channel"),
    (rules.solver_times_within_duration, lambda: replace(_s1(), duration=0.005),
     r"solver\.record_every = 0\.01: expected a value <= duration \(0\.005 s\)"),
    (rules.solver_times_within_duration,
     lambda: replace(_s1(), duration=1.0, solver=replace(_s1().solver, method="rk4", step=2.0)),
     r"solver\.step = 2\.0: expected a value <= duration \(1 s\)"),
    (rules.expression_delays_nonnegative, lambda: _expression(_s1(), "0.5 - 0.1*t", 10.0),
     r"channel\.forward\.expr = '0\.5 - 0\.1\*t': the delay reaches -0\.5 s < 0 on \[0, 10\] s"),
    (rules.expression_delays_nonnegative,
     lambda: replace(_network(), duration=10.0, backward=replace(_network().backward,
                                                                 delay=ch.ExpressionDelay("0.5 - 0.1*t"))),
     r"channel\.backward\.delay\.expr = '0\.5 - 0\.1\*t': the delay reaches -0\.5 s < 0"),
]


def test_every_rule_has_a_case():
    assert {rule for rule, _, _ in CASES} == set(rules.RULES)


@pytest.mark.parametrize(("rule", "build", "match"), CASES,
                         ids=[f"{rule.__name__}-{i}" for i, (rule, _, _) in enumerate(CASES)])
def test_a_scenario_made_with_replace_meets_each_rule(rule, build, match):
    with pytest.raises(ScenarioError, match=match):
        build()


def test_a_valid_duration_the_expression_delay_outlives_is_refused_also_through_the_parser():
    sc = _expression(_s1(), "0.5 - 0.1*t", 4.0)  # >= 0.1 s on [0, 4]
    with pytest.raises(ScenarioError, match=r"channel\.forward\.expr = '0\.5 - 0\.1\*t': the delay reaches -0\.5"):
        sc.with_duration(10.0)


def test_an_invalid_duration_is_left_to_its_own_check():
    """A rule relating a value to the duration presumes a valid duration; the run names a bad one
    (tests/unit/test_overrides.py)."""
    assert replace(_s1(), duration=-1.0).duration == -1.0


# ----------------------------------------------------------------------------- the cost
def test_the_rules_run_once_per_scenario_made(monkeypatch):
    calls: Counter[str] = Counter()

    def counted(rule):
        def run(sc):
            calls[rule.__name__] += 1
            rule(sc)
        return run

    once = {rule.__name__: 1 for rule in rules.RULES}
    monkeypatch.setattr(rules, "RULES", tuple(counted(rule) for rule in rules.RULES))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario("paper-s3")
    assert calls == once  # the parser adds no check of its own
    calls.clear()
    sc.with_duration(5.0)
    assert calls == once
    calls.clear()
    replace(sc, duration=2 * sc.duration)
    assert calls == once


def test_an_expression_delay_is_sampled_once_for_many_scenarios(monkeypatch):
    """Once per expression and horizon: the parse (its rule and its slip warnings), then 20
    scenarios made from it, sample it once."""
    sampled: list[float] = []
    sample = ch._sampled_bounds

    def counted(value, derivative, horizon, *args):
        sampled.append(horizon)
        return sample(value, derivative, horizon, *args)

    monkeypatch.setattr(ch, "_sampled_bounds", counted)
    sc = _expression(_s1(), "0.1 + 0.0271828*sin(3*t)", 3.0)  # an expression no other test uses
    for _ in range(20):
        replace(sc, duration=3.0, name="again")
    assert sampled == [3.0]
