"""The steppable side (:mod:`bilateral.live.side`) against the offline closed loop: the same
law (torques to round-off at a common state) and, two sides coupled through a delay line of
held packets, the offline trajectory to within what holding the packet and the torque over a
tick explains; the hardware boundary (the driver interface) with a driver of its own."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.live.side import Side
from bilateral.sim.run import simulate


@pytest.mark.parametrize("name", ["paper-s1", "paper-s3"])
def test_a_side_applies_the_offline_law(name):
    # at t = 0 the offline kernel's delayed positions are the peers' initial positions
    sc = load_scenario(name).with_changes({"duration": 0.5, "solver.method": "rk4"})
    row = simulate(sc, progress=False).trajectory
    local, remote = Side(sc, "local"), Side(sc, "remote")
    local.outputs(remote.robot.X.copy())
    remote.outputs(local.robot.X.copy())
    assert np.allclose(local.robot.tau_cmd, row.block("local_tau_cmd", 2)[0], rtol=0, atol=1e-12)
    assert np.allclose(remote.robot.tau_cmd, row.block("remote_tau_cmd", 3)[0], rtol=0, atol=1e-12)
    assert np.allclose(remote.robot.ste, row.block("ste", 3)[0], rtol=0, atol=1e-12)


def _pair_through_held_packets(sc, delay_ticks: int, steps: int):
    """Two sides coupled through a constant delay of ``delay_ticks`` ticks; returns them and the
    positions ``[X_l, X_r]`` per tick."""
    local, remote = Side(sc, "local"), Side(sc, "remote")
    sent_l = deque([local.robot.X.copy()] * delay_ticks)
    sent_r = deque([remote.robot.X.copy()] * delay_ticks)
    xs = [np.concatenate([local.robot.X, remote.robot.X])]
    for _ in range(steps):
        local.step(sent_r.popleft())
        remote.step(sent_l.popleft())
        sent_l.append(local.robot.X.copy())
        sent_r.append(remote.robot.X.copy())
        xs.append(np.concatenate([local.robot.X, remote.robot.X]))
    return local, remote, np.array(xs)


def test_two_sides_through_held_packets_follow_the_offline_run():
    sc = load_scenario("paper-s1").with_changes({  # a constant 0.1 s delay, 1 kHz
        "duration": 10.0, "channel.forward": {"kind": "constant", "value": 0.1},
        "channel.backward": {"kind": "constant", "value": 0.1}})
    local, _, xs = _pair_through_held_packets(sc, 100, 10000)
    live = xs[::10]  # the offline rows every 10 ms
    offline = simulate(sc.with_step(1e-3), progress=False).trajectory
    ref = np.stack([offline["local_x"], offline["local_y"], offline["remote_x"], offline["remote_y"]], axis=1)
    # the packet and the torque held over each 1 ms tick (a digital controller's zero-order
    # hold) against the offline loop's continuous law and delay line: measured 6.5e-4 m
    assert np.abs(live - ref).max() < 1e-3
    assert abs(local.t - 10.0) < 1e-9


def test_uncoupled_side_keeps_damping_and_gravity_compensation_only():
    sc = load_scenario("paper-s1").with_changes({"subtask": {"kind": "none"}})  # no null-space motion either
    remote = Side(sc, "remote")
    x0 = remote.robot.X.copy()
    for _ in range(2000):
        remote.step(None)  # the watchdog's safe mode: no coordination force
    assert np.allclose(remote.robot.coordination, 0.0)
    assert np.abs(remote.robot.X - x0).max() < 1e-9  # at rest and gravity-compensated: it stays


def test_a_urdf_side_applies_the_offline_law():
    """panda-wall (haptic arm and Panda through Pinocchio, 3-D task space, manipulability-free
    joint centering on the Panda): a side's torques at t = 0 equal the offline URDF path's."""
    pytest.importorskip("pinocchio")
    sc = load_scenario("panda-wall").with_changes({"duration": 0.3, "solver.method": "rk4"})
    row = simulate(sc, progress=False).trajectory
    local, remote = Side(sc, "local"), Side(sc, "remote")
    local.outputs(remote.robot.X.copy())
    remote.outputs(local.robot.X.copy())
    assert local.robot.X.shape == (3,)
    assert np.allclose(local.robot.tau_cmd, row.block("local_tau_cmd", 3)[0], rtol=0, atol=1e-12)
    assert np.allclose(remote.robot.tau_cmd, row.block("remote_tau_cmd", 7)[0], rtol=0, atol=1e-12)
    assert np.allclose(remote.robot.ste, row.block("ste", 7)[0], rtol=0, atol=1e-12)


def test_two_urdf_sides_through_held_packets_follow_the_offline_run():
    pytest.importorskip("pinocchio")
    sc = load_scenario("panda-wall").with_changes({
        "duration": 1.5, "channel.forward": {"kind": "constant", "value": 0.05},
        "channel.backward": {"kind": "constant", "value": 0.05}})
    _, _, live = _pair_through_held_packets(sc, 50, 1500)
    offline = simulate(sc.with_changes({"solver.record_every": 1e-3}), progress=False).trajectory
    cols = ("local_x", "local_y", "local_z", "remote_x", "remote_y", "remote_z")
    ref = np.stack([offline[c] for c in cols], axis=1)
    k = min(ref.shape[0], live.shape[0])
    assert np.ptp(ref[:k, 0]) > 0.01  # the operator's push moves the arms
    assert np.abs(live[:k] - ref[:k]).max() < 1e-3  # the zero-order hold over 1 ms ticks


def test_a_driver_of_its_own_sees_the_laws_torques_once_per_tick():
    # the hardware boundary: a recording driver wrapped around the simulated robot gets the
    # saturated law torque each tick and is read back; the side runs as with the default
    from bilateral.live.side import SimulatedRobot

    sc = load_scenario("paper-s1")

    class Recording:
        def __init__(self):
            self.inner = SimulatedRobot(sc, "local")
            self.period = self.inner.period
            self.written = []

        def read(self):
            return self.inner.read()

        def write(self, tau):
            self.written.append(np.array(tau))
            self.inner.write(tau)

    driver = Recording()
    side, plain = Side(sc, "local", driver=driver), Side(sc, "local")
    peer = np.array([0.8, 0.7])
    for _ in range(50):
        side.step(peer)
        plain.step(peer)
    assert len(driver.written) == 50
    assert np.array_equal(side.y, plain.y)
    assert np.all(np.abs(np.array(driver.written)) <= np.array(sc.local.torque_limit) + 1e-12)
