"""The console's loop under hostile use: drag targets of the wrong dimension, a scenario switch
with a drag held, the scenario's own per-joint gains, recordings begun after the robots moved
(the server's side of the same campaign is in test_console.py)."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.console.loop import ConsoleLoop, ConsoleSettings, scaled_gains, settings_of
from bilateral.console.messages import MessageError, TargetDimensionError, parse_message
from bilateral.console.realtime import RealTimeConsole
from bilateral.io.records import joint_states
from bilateral.live.replay import replay_node


def _replay_error(folder: Path) -> tuple[float, np.ndarray]:
    """Max |replayed - recorded| joint state of the node record in ``folder``, and its first
    recorded state ``[q, qd]``."""
    summary, cols, states = replay_node(folder)
    recorded = joint_states(cols, summary["side"])
    return float(np.max(np.abs(states - recorded))), recorded[0]


def _fastest_damping(loop: ConsoleLoop, which: str) -> float:
    """``h lambda``, ``lambda = max eig(M^-1 Sigma)`` [1/s] of one side at its current state."""
    side = getattr(loop, which)
    sigma = getattr(loop.sc.controller, f"sigma_{which}")
    lam = float(np.max(np.linalg.eigvals(np.linalg.solve(side.robot.M, np.diag(sigma))).real))
    return loop.h * lam


# ----------------------------------------------------------------------------- 1. dimensions
def test_a_drag_target_must_have_the_scenes_dimension():
    with pytest.raises(TargetDimensionError, match=r"target = \[0.3, 0.1\]: expected 3 coordinates \[x, y, z\]"):
        parse_message('{"type": "drag", "id": 2, "target": [0.3, 0.1]}', task_dim=3)
    with pytest.raises(TargetDimensionError, match="expected 2 coordinates"):
        parse_message('{"type": "drag", "id": 2, "target": [0.3, 0.1, 0.0]}', task_dim=2)
    assert parse_message('{"type": "drag", "id": 2, "target": [0.3, 0.1, 0.2]}', task_dim=3).fields["target"] == (
        0.3, 0.1, 0.2)
    assert parse_message('{"type": "drag", "id": 2, "target": null}', task_dim=3).fields["target"] is None
    assert issubclass(TargetDimensionError, MessageError)


def test_a_tick_refuses_a_target_of_another_dimension_and_changes_nothing():
    loop = ConsoleLoop(load_scenario("paper-s1"))
    for _ in range(20):
        loop.tick(loop.local.robot.X + np.array([0.1, 0.0]))
    k, y_l, y_r, count = loop.k, loop.local.y.copy(), loop.remote.y.copy(), loop._hist_l.count
    for bad in ([0.1, 0.2, 0.3], [0.1]):  # a 3-D target was cut to its first two coordinates before
        with pytest.raises(ValueError, match=r"expected 2 coordinates \[m\] \(the scene's task space is 2-D\)"):
            loop.tick(bad)
    assert loop.k == k and loop._hist_l.count == count
    assert np.array_equal(loop.local.y, y_l) and np.array_equal(loop.remote.y, y_r)


def test_a_scenario_switch_drops_the_held_input():
    paper = ConsoleLoop(load_scenario("paper-s1"), 500.0)
    console = RealTimeConsole(paper)
    console.set_input([0.4, 0.3], 5)
    other = ConsoleLoop(load_scenario("paper-s2"), 500.0)
    console.switch_to(other)
    target, _, input_id, _ = console._input
    assert console.loop is other and target is None and input_id == 5


# ----------------------------------------------------------------------------- 2. gains
def test_scaled_gains_keep_the_ratios_and_the_largest_is_the_slider():
    base = (20.0, 20.0, 15.0, 15.0, 2.0, 2.0, 1.0)
    assert scaled_gains(base, 20.0) == list(base)
    assert scaled_gains(base, 10.0) == [10.0, 10.0, 7.5, 7.5, 1.0, 1.0, 0.5]


def test_the_console_runs_panda_walls_own_per_joint_gains_and_the_sliders_scale_them():
    pytest.importorskip("pinocchio")
    sc = load_scenario("panda-wall")
    loop = ConsoleLoop(sc)
    c = loop.sc.controller
    assert c.sigma_remote == (20.0, 20.0, 15.0, 15.0, 2.0, 2.0, 1.0) and c.sigma_local == (0.3, 0.3, 0.15)
    assert np.array_equal(loop.remote._sigma, c.sigma_remote) and np.array_equal(loop.local._sigma, c.sigma_local)
    # the wrist modes at the scenario's gains: h lambda = 0.157 at 1 kHz (3.07 with every joint at 20)
    assert _fastest_damping(loop, "remote") == pytest.approx(0.157, abs=0.005)
    assert _fastest_damping(loop, "local") < 0.2
    assert loop.warnings == []
    assert loop.settings.sigma_remote == 20.0 and settings_of(loop.sc) == loop.settings
    # a slider is the largest joint's sigma: the other joints scale with it
    s = loop.settings
    half = loop.apply(ConsoleSettings(s.delay_offset, s.delay_amplitude, s.delay_frequency, 10.0, 0.6, 10.0))
    assert half.controller.sigma_remote == (10.0, 10.0, 7.5, 7.5, 1.0, 1.0, 0.5)
    assert half.controller.sigma_local == (0.6, 0.6, 0.3) and half.controller.phi == (10.0, 10.0, 10.0)
    assert np.array_equal(loop.remote._sigma, half.controller.sigma_remote)
    assert np.array_equal(loop.local._phi, [10.0, 10.0, 10.0])
    # twenty times the scenario's sigma: h lambda ~ 3.1, the ringing (and unstable) warning
    loop.apply(ConsoleSettings(s.delay_offset, s.delay_amplitude, s.delay_frequency, 20.0, 0.3, 400.0))
    assert _fastest_damping(loop, "remote") == pytest.approx(20 * 0.157, rel=0.05)
    assert len(loop.warnings) == 1 and loop.warnings[0].startswith("remote: the fastest damping mode")
    assert "unstable" in loop.warnings[0]
    loop.apply(s)
    assert loop.warnings == [] and loop.sc.controller.sigma_remote == c.sigma_remote


def test_the_networked_console_scales_the_local_gains_per_joint(tmp_path):
    from bilateral.console.network import NetworkedConsoleLoop
    from bilateral.live.node import NodeConfig

    sc = load_scenario("paper-s1").with_changes({"controller.sigma_local": [1.86, 0.93]})
    cfg = NodeConfig("local", ("127.0.0.1", 0), ("127.0.0.1", 9), b"k" * 32, tmp_path, 1000.0)
    loop = NetworkedConsoleLoop(sc, cfg)
    assert np.array_equal(loop.local._sigma, [1.86, 0.93])
    s = loop.settings
    loop.apply(ConsoleSettings(s.delay_offset, s.delay_amplitude, s.delay_frequency, 4.0, 3.72, s.sigma_remote))
    assert np.array_equal(loop.local._sigma, [3.72, 1.86]) and np.array_equal(loop.local._phi, [4.0, 4.0])


# ----------------------------------------------------------------------------- 3. replays
def _drag_then_record(loop: ConsoleLoop, push) -> None:
    """300 ticks dragging by ``push`` [m], then 300 recorded ticks (200 dragging, 100 released)."""
    for _ in range(300):
        loop.tick(loop.local.robot.X + np.array(push))
    loop.start_recording()
    for k in range(300):
        loop.tick(loop.local.robot.X + np.array(push) if k < 200 else None)


@pytest.mark.slow
@pytest.mark.parametrize("name, push", [("paper-s1", (0.12, 0.05)), ("panda-wall", (0.04, 0.0, 0.02))])
def test_a_recording_begun_after_the_robots_moved_replays(tmp_path, name, push):
    if name == "panda-wall":
        pytest.importorskip("pinocchio")
    sc = load_scenario(name)
    loop = ConsoleLoop(sc)
    _drag_then_record(loop, push)
    out = loop.record_to(loop.stop_recording(), tmp_path / "rec")
    for which in ("local", "remote"):
        err, first = _replay_error(out / which)
        assert err <= 1e-9, f"{which}: replayed {err:.3g} rad from the record"
        spec = getattr(sc, which)
        moved = np.max(np.abs(first - np.r_[spec.q0, spec.qd0]))
        assert moved > 0.01  # the record did not begin at the scenario's initial state
        written = load_scenario(out / which / "scenario.toml")
        assert np.array_equal(np.r_[getattr(written, which).q0, getattr(written, which).qd0], first)
    ids = {json.loads((out / which / "summary.json").read_text())["run_id"] for which in ("local", "remote")}
    assert len(ids) == 1 and len(next(iter(ids))) == 32  # one run: report and replay pair them
    if name == "paper-s1":  # and the command a person runs reproduces it (exit 0: within 1e-9)
        from bilateral.cli import main

        assert main(["replay", str(out / "local"), str(out / "remote"), "--out", str(tmp_path / "replayed")]) == 0


def test_a_networked_console_recording_begun_after_it_moved_replays(tmp_path):
    """The console as a live pair's local node, its link up and no packet due for an hour: the
    peer held at its initial position (as before a first packet), the local robot dragged."""
    from bilateral.console.network import NetworkedConsoleLoop
    from bilateral.live.link import PeerLink
    from bilateral.live.node import NodeConfig

    sc = load_scenario("paper-s1")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:  # the packets sent go here, unread
        sink.bind(("127.0.0.1", 0))
        cfg = NodeConfig("local", ("127.0.0.1", 0), sink.getsockname(), b"k" * 32, tmp_path, 1000.0)
        loop = NetworkedConsoleLoop(sc, cfg)
        loop.link = PeerLink(cfg.link_settings(sc))
        try:
            loop.t_start = now = time.monotonic()
            loop.link.begin(b"r" * 16, b"h" * 16, now, now + 3600.0)
            _drag_then_record(loop, (0.12, 0.05))
        finally:
            loop.link.close()
    out = loop.record_to(loop.stop_recording(), tmp_path / "rec")
    err, first = _replay_error(out / "local")
    assert err <= 1e-9
    assert np.max(np.abs(first - np.r_[sc.local.q0, sc.local.qd0])) > 0.01
