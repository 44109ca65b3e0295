"""The robot drivers of a live node (bilateral.live.drivers): chosen per side in the scenario
(``[remote.driver]``) or by ``bilateral node --driver``, listed by ``bilateral list``, refused by
name where they cannot run; the MuJoCo driver against the core's simulated robot."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral.config.scenario import ScenarioError, load_scenario
from bilateral.live.drivers import DRIVER_KINDS, DriverError, MujocoRobot, make_driver


def test_the_cli_offers_exactly_the_driver_kinds():
    from bilateral.cli import DRIVER_CHOICES

    assert tuple(DRIVER_KINDS) == DRIVER_CHOICES


def test_bilateral_list_lists_the_drivers(capsys):
    from bilateral.cli import main

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "robot drivers" in out and "mujoco" in out and "simulated" in out


@pytest.mark.slow
def test_a_scenario_chooses_its_driver_per_side_and_bad_ones_are_refused_by_name():
    sc = load_scenario("panda-wall").with_changes({"remote.driver": {"kind": "mujoco", "substeps": 8}})
    assert sc.remote.driver.kind == "mujoco" and sc.remote.driver.substeps == 8
    assert sc.local.driver.kind == "simulated"
    with pytest.raises(ScenarioError, match=r"remote.driver.kind = .mujoco.: expected a URDF robot"):
        load_scenario("paper-s1").with_changes({"remote.driver": {"kind": "mujoco"}})
    with pytest.raises(ScenarioError, match=r"remote.driver.kind = 'franky': expected one of 'simulated', 'mujoco'"):
        sc.with_changes({"remote.driver": {"kind": "franky"}})
    with pytest.raises(ScenarioError, match=r"remote.driver.substeps = 0: expected an integer in \[1, 1000\]"):
        sc.with_changes({"remote.driver": {"kind": "mujoco", "substeps": 0}})
    with pytest.raises(DriverError, match="driver = 'franky': expected one of simulated, mujoco"):
        make_driver(sc, "remote", 1000.0, "franky")
    with pytest.raises(DriverError, match="driver 'mujoco': unknown option"):
        make_driver(sc, "remote", 1000.0, "mujoco", stiffness=3)
    with pytest.raises(DriverError, match="expected a URDF robot"):
        MujocoRobot(load_scenario("paper-s1"), "remote")


def test_mujoco_holds_the_panda_like_the_core_and_refuses_a_non_finite_torque():
    """Gravity compensated and damped, uncoupled for 2 s: MuJoCo's Panda (its own dynamics from the
    URDF) and the core's agree to micrometres; the end effector MuJoCo reports is the scenario's."""
    pytest.importorskip("mujoco")
    from bilateral.live.side import Side

    sc = load_scenario("panda-wall")
    mj = Side(sc, "remote", 1000.0, driver=MujocoRobot(sc, "remote", 1000.0))
    core = Side(sc, "remote", 1000.0)
    assert np.abs(mj.driver.end_effector() - np.asarray(core.robot.X)).max() < 1e-12
    for _ in range(2000):
        mj.step(None)
        core.step(None)
    assert np.abs(np.asarray(mj.robot.X) - np.asarray(core.robot.X)).max() < 1e-4  # measured 6.8e-6 m
    info = mj.driver.info()
    assert info["kind"] == "mujoco" and info["timestep"] == pytest.approx(1e-3 / info["substeps"])
    with pytest.raises(DriverError, match="expected 7 finite values"):
        mj.driver.write(np.full(7, np.nan))


def test_a_remote_node_holds_at_the_first_joint_limit_breach_and_records_it():
    """JointLimits (bilateral.live.node): the remote URDF robot's limits, the first joint outside
    them recorded (time, joint, angle, limits) and the hold kept from then on; none for a local
    side or a planar chain."""
    from bilateral.live.node import JointLimits

    sc = load_scenario("panda-wall")
    limits = JointLimits.of(sc, "remote")
    lower, upper = sc.remote.chain().position_limits
    q = np.asarray(sc.remote.q0, dtype=float)
    assert not limits.check(0.5, q) and limits.breach is None
    q_out = q.copy()
    q_out[3] = upper[3] + 0.01  # joint 4 past its upper limit
    assert limits.check(1.25, q_out)
    assert limits.breach == {"t": 1.25, "joint": 4, "q": pytest.approx(upper[3] + 0.01),
                             "limits": [pytest.approx(lower[3]), pytest.approx(upper[3])]}
    assert limits.check(1.5, q)  # held to the end, the first breach kept
    assert limits.breach["t"] == 1.25
    assert JointLimits.of(sc, "local").lower is None and not JointLimits.of(sc, "local").check(0.0, q_out)
    assert JointLimits.of(load_scenario("paper-s1"), "remote").lower is None


def test_a_remote_node_holds_when_a_joint_turns_faster_than_its_urdf_rate_limit():
    from bilateral.live.node import JointLimits

    sc = load_scenario("panda-wall")
    limits = JointLimits.of(sc, "remote")
    rate = sc.remote.chain().velocity_limits
    assert rate.shape == (7,) and np.all(rate > 0)  # panda.urdf: 2.175-2.61 rad/s
    q = np.asarray(sc.remote.q0, dtype=float)
    qd = np.zeros(7)
    assert not limits.check(0.1, q, qd)
    qd[6] = -1.01 * rate[6]
    assert limits.check(0.2, q, qd)
    assert limits.breach == {"t": 0.2, "joint": 7, "qd": pytest.approx(qd[6]), "rate_limit": pytest.approx(rate[6])}


def test_a_franka_driver_without_a_robot_is_refused_by_name_before_anything_moves():
    pytest.importorskip("pylibfranka")
    sc = load_scenario("haptic-fr3")
    with pytest.raises(DriverError, match=r"franka: no robot at 127\.0\.0\.251"):
        make_driver(sc, "remote", 1000.0, "franka", host="127.0.0.251")
    with pytest.raises(DriverError, match="runs at libfranka's 1000 Hz"):
        make_driver(sc, "remote", 500.0, "franka", host="127.0.0.251")
    with pytest.raises(DriverError, match="expected a 7-joint URDF robot"):
        make_driver(sc, "local", 1000.0, "franka")  # the haptic arm is no Franka


@pytest.mark.slow
def test_the_fr3_scenario_loads_runs_offline_and_its_rate_is_safe_at_1_khz():
    """haptic-fr3 (the live scenario for a Franka arm): loaded by name, its damping safe for a 1 kHz
    hold (h lambda <= 1, no warning), and offline the FR3 reaches the haptic stylus it starts
    8.6 cm from."""
    from bilateral.config.scenario import LIVE_SCENARIOS
    from bilateral.live.preflight import check_tick_rate
    from bilateral.sim.run import simulate

    assert "haptic-fr3" in LIVE_SCENARIOS
    sc = load_scenario("haptic-fr3")
    assert sc.remote.dof == 7 and sc.task_axes == ("x", "y", "z")
    assert check_tick_rate(sc, 1000.0) == []
    tr = simulate(sc.with_duration(3.0), progress=False).trajectory
    gap = np.linalg.norm(tr.positions("local") - tr.positions("remote"), axis=1)
    assert gap[0] == pytest.approx(0.0864, abs=5e-4) and gap[-1] < 1e-3
