"""The franka driver against franky-sim (a MuJoCo FR3 with its hand speaking the libfranka
protocol on loopback, started here): the remote node of ``haptic-fr3`` drives it in 1 kHz torque
control through the network emulator, follows the local haptic arm, never exceeds the
torque-rate limit (the driver measures what it sent), a reflex is recovered and held with damping
only, and a simulator killed mid-run ends the node as ``robot_error`` with its record written, not
with a traceback. franky-sim runs slower
than real time on two cores: the remote node's run is counted in the robot's ticks."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pylibfranka")
pytest.importorskip("franky_sim")

from bilateral.config.scenario import load_scenario
from bilateral.io.records import read_side_record
from bilateral.live.netem import free_loopback_host

CLI = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"


@pytest.fixture
def franky_sim(tmp_path):
    host = free_loopback_host(1337)
    exe = Path(sys.executable).parent / "franky-sim"
    log = open(tmp_path / "franky-sim.log", "w")  # noqa: SIM115 - closed after the simulator
    proc = subprocess.Popen([str(exe), "-s", "mujoco", "--hostname", host], stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex((host, 1337)) == 0:
                break
        if proc.poll() is not None:
            log.close()
            raise RuntimeError(f"franky-sim exited: {(tmp_path / 'franky-sim.log').read_text()}")
        time.sleep(0.2)
    else:
        raise RuntimeError("franky-sim did not listen on 1337 within 60 s")
    yield host, proc
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    log.close()


def _robot_connected(host: str, port: int = 1337) -> bool:
    """Whether a TCP connection to the robot's command port ``host:port`` is established (from
    ``/proc/net/tcp``: little-endian IPv4, state 01)."""
    want = "".join(f"{int(b):02X}" for b in reversed(host.split("."))) + f":{port:04X}"
    with open("/proc/net/tcp") as f:
        rows = [line.split() for line in f.readlines()[1:]]
    return any(r[1] == want and r[3] == "01" for r in rows)


def _scenario_file(tmp_path, host) -> Path:
    from bilateral.io.writers import write_scenario

    # a stiffer coupling than the shipped one: the simulated FR3 (MuJoCo Menagerie's, with its hand,
    # joint armature and damping) is more sluggish than its URDF, and the test has 5 s of it. The
    # operator's push at 5 s of the local's time, not 3: franky-sim's robot time runs 0.3-2x the wall
    # clock here, and the push must reach the arm after it is drawn in (by ~0.8 s of robot time)
    sc = load_scenario("haptic-fr3").with_changes({"remote.driver": {"kind": "franka", "host": host},
                                                   "controller.phi": 150.0,
                                                   "operator.y": {"kind": "hann", "amplitude": 1.0, "start": 5.0,
                                                                  "width": 3.0}})
    path = tmp_path / "haptic-fr3.toml"
    write_scenario(sc, path)
    return path


def _pair(link, tmp_path, host, local_s, remote_s, sides=("remote", "local")):
    local_port, remote_port, relay_l, relay_r, key, _ = link
    path = _scenario_file(tmp_path, host)
    procs = {}
    for side, bind, peer, duration in (("remote", remote_port, relay_r, remote_s),
                                       ("local", local_port, relay_l, local_s)):
        if side not in sides:
            continue
        procs[side] = subprocess.Popen([sys.executable, "-c", CLI, "node", side, str(path), "--bind",
                                        f"127.0.0.1:{bind}", "--peer", f"127.0.0.1:{peer}", "--key", str(key),
                                        "--out", str(tmp_path / side), "--duration", str(duration), "--uncertified"],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return procs


def test_the_remote_node_drives_franky_sim_in_torque_control_and_follows(link, tmp_path, franky_sim):
    host, _ = franky_sim
    # the local node runs until the remote one, 5 s of the robot's ticks, says bye
    procs = _pair(link, tmp_path, host, local_s=60.0, remote_s=5.0)
    outs = {side: p.communicate(timeout=240) for side, p in procs.items()}
    assert procs["remote"].returncode == 0, outs["remote"][1]
    assert json.loads((tmp_path / "local" / "summary.json").read_text())["status"] == "peer_stopped"
    summary = json.loads((tmp_path / "remote" / "summary.json").read_text())
    driver = summary["driver"]
    assert driver["kind"] == "franka" and driver["client"] == "pylibfranka" and driver["host"] == host
    assert driver["errors"] == 0 and driver["error"] is None and driver["nonfinite_ticks"] == 0
    assert driver["max_torque_rate"] <= 1000.0 * (1 + 1e-9)  # never beyond libfranka's limit
    assert summary["status"] == "finished" and summary["ticks"] == 5001
    assert driver["robot_time"] > 4.99  # counted in the robot's time, however slow the simulator runs
    # a robot-paced tick's lateness is the loop's own time over it (its wall time less the wait for
    # the robot's cycle), not its distance behind a wall-clock schedule the simulator cannot keep
    assert summary["lateness_kind"].startswith("the loop's own time per tick")
    assert summary["lateness"]["p50"] < 1e-3
    rt, lt = read_side_record(tmp_path / "remote")[1], read_side_record(tmp_path / "local")[1]
    x_r = np.stack([rt[f"remote_{a}"] for a in "xyz"], axis=1)
    start_gap = np.linalg.norm(x_r[0] - np.stack([lt[f"local_{a}"] for a in "xyz"], axis=1)[0])
    peer = np.stack([rt[f"remote_peer_{a}"] for a in "xyz"], axis=1)
    used = ~np.isnan(peer[:, 0])
    gap = np.linalg.norm(x_r[used] - peer[used], axis=1)
    assert start_gap > 0.05  # the haptic stylus starts 8.6 cm from the flange
    assert gap[-1] < 0.5 * start_gap  # the arm was drawn toward the local side and follows it
    assert np.all(np.isfinite(x_r))
    # drawn in, it holds, then follows the operator's push. The push begins at a tick of the local
    # side (its first operator force) and reaches the remote arm with the first peer packet of that
    # tick or later (remote_peer_seq): at a robot time set by franky-sim's pace (measured: 1.0, 1.8
    # and 2.4 s of robot time for a push at 3 s of the local's)
    force = np.stack([lt[f"operator_f{a}"] for a in "xyz"], axis=1)
    push = int(np.flatnonzero(np.linalg.norm(force, axis=1) > 0.0)[0])
    t, seq = rt["t"], rt["remote_peer_seq"]
    reached = np.flatnonzero(seq >= push)
    arrival = float(t[reached[0]]) if reached.size else float(t[-1]) + 1e-3
    assert arrival >= 1.3, f"the push reached the arm at {arrival:.3f} s of robot time, before it was drawn in"
    before = (t >= arrival - 0.5) & (t < arrival)  # drawn in by ~0.8 s: the arm holds to 0.2 mm
    assert np.all(np.ptp(x_r[before], axis=0) < 1e-3)
    if arrival < 4.0:  # a second or more of robot time after it: the arm moves with the stylus
        assert np.ptp(x_r[t >= arrival], axis=0).max() > 5e-4


def test_a_killed_simulator_ends_the_remote_node_as_a_robot_error_not_a_traceback(link, tmp_path, franky_sim):
    host, sim = franky_sim
    procs = _pair(link, tmp_path, host, local_s=60.0, remote_s=30.0)
    # the node's preflight (the certificate, the driver's connection) takes seconds on a loaded
    # machine: kill the simulator once the node controls it, not after a fixed time
    deadline = time.monotonic() + 60
    while not _robot_connected(host) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _robot_connected(host), "the remote node never connected to franky-sim"
    time.sleep(2.0)  # the handshake, then a few hundred ticks of control
    os.killpg(sim.pid, signal.SIGKILL)
    _, err = procs["remote"].communicate(timeout=120)
    procs["local"].communicate(timeout=120)
    assert procs["remote"].returncode == 7, err  # the link's exit code: the robot's link is gone
    assert "Traceback" not in err
    summary = json.loads((tmp_path / "remote" / "summary.json").read_text())
    assert summary["status"] == "robot_error" and "the robot stopped" in summary["message"]
    assert summary["driver"]["errors"] >= 1


def test_a_reflex_is_recovered_held_with_damping_only_and_counted(tmp_path, franky_sim, monkeypatch):
    """franky-sim never raises a reflex: at the robot's 600th cycle one write gets libfranka's own
    ControlException instead (what a collision reflex raises), and the rest is real: the recovery
    and the new torque control run against the simulator. The remote node runs in this process (to
    inject it); the emulator and the local node in their own."""
    import pylibfranka as pf

    from bilateral.live import drivers
    from bilateral.live.netem import free_udp_ports
    from bilateral.live.node import NodeConfig, run_node
    from bilateral.live.packets import keygen, read_key

    host, _ = franky_sim
    original, calls = drivers.FrankaRobot._cycle, {"n": 0}

    class Reflex:
        """The robot's answer to one write: a reflex (the motion ends: its control is released,
        as libfranka's is when the robot aborts it)."""

        def __init__(self, control):
            self.control = control

        def writeOnce(self, command):
            self.control = None
            raise pf.ControlException('libfranka: Move command aborted: motion aborted by reflex! ["cartesian_reflex"]')

    def cycle(self, tau, finished):
        calls["n"] += 1
        if calls["n"] == 600:
            self._control = Reflex(self._control)
        return original(self, tau, finished)

    monkeypatch.setattr(drivers.FrankaRobot, "_cycle", cycle)
    path = _scenario_file(tmp_path, host)
    key = keygen(tmp_path / "link.key")
    lp, rp, bl, br = free_udp_ports(4)
    relay = subprocess.Popen([sys.executable, "-c", CLI, "netem", str(path), "--local", f"127.0.0.1:{lp}", "--remote",
                              f"127.0.0.1:{rp}", "--bind-local", f"127.0.0.1:{bl}", "--bind-remote", f"127.0.0.1:{br}",
                              "--duration", "180"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    local = subprocess.Popen([sys.executable, "-c", CLI, "node", "local", str(path), "--bind", f"127.0.0.1:{lp}",
                              "--peer", f"127.0.0.1:{bl}", "--key", str(key), "--out", str(tmp_path / "local"),
                              "--duration", "60", "--uncertified"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        cfg = NodeConfig("remote", ("127.0.0.1", rp), ("127.0.0.1", br), read_key(key), tmp_path / "remote", 1000.0,
                         2.0, realtime=False, uncertified=True)
        summary = run_node(load_scenario(path), cfg)
    finally:
        local.communicate(timeout=120)
        relay.kill()
        relay.wait()
    driver = summary["driver"]
    assert summary["status"] == "finished" and summary["ticks"] == 2001, summary["message"]  # the run went on
    assert driver["reflexes"] == 1 and driver["recoveries"] == 1 and driver["errors"] == 1 and driver["error"] is None
    assert driver["last_reflex"]["t"] == pytest.approx(0.599, abs=2e-3) and "reflex" in driver["last_reflex"]["message"]
    # the link-down path for REFLEX_HOLD of robot time: damping only, counted; the link itself stayed up
    assert summary["robot_hold_ticks"] == pytest.approx(drivers.REFLEX_HOLD * 1000, abs=2)
    assert summary["watchdog_trips"] == 0
    # the new torque control started from zero torque within the rate limit
    assert driver["max_torque_rate"] <= 1000.0 * (1 + 1e-9)
    rt = read_side_record(tmp_path / "remote")[1]
    x_r = np.stack([rt[f"remote_{a}"] for a in "xyz"], axis=1)
    peer = np.stack([rt[f"remote_peer_{a}"] for a in "xyz"], axis=1)
    assert np.all(np.isfinite(x_r)) and np.all(np.isfinite(peer[1200:]))
    # during the hold the law commands damping and the sub-task only (|tau_cmd| 0.30 N m here); the
    # coupling's torque comes back with it (0.75-0.77 N m: the arm holds a 1 cm offset to the stylus)
    tau = np.linalg.norm(np.stack([rt[f"remote_tau_cmd{i + 1}"] for i in range(7)], axis=1), axis=1)
    assert tau[650:1095].max() < 0.6 * tau[1110:].min()
