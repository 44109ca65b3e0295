"""The console attached to a live pair: the console as the local node, a `bilateral node remote`
in another process, the network emulator between them (the paper's delays), on loopback; a
planar pair and panda-wall's in 3-D."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.console.network import NetworkedConsoleLoop
from bilateral.console.realtime import MAX_BEHIND, RealTimeConsole
from bilateral.io.records import read_side_record
from bilateral.live.netem import free_udp_ports
from bilateral.live.node import NodeConfig
from bilateral.live.packets import keygen, read_key
from udp_ports import wait_until_bound


@pytest.mark.parametrize("name, drag", [("paper-s1", 0.12), ("panda-wall", 0.05)])
def test_a_person_at_the_console_drives_a_remote_node_over_the_emulated_network(tmp_path, name, drag):
    # the emulator in a process of its own, as the README runs it: in this process its thread
    # would share the interpreter with the console's real-time thread
    if name == "panda-wall":
        pytest.importorskip("pinocchio")
    local_port, remote_port, relay_l, relay_r = free_udp_ports(4)
    key = keygen(tmp_path / "link.key")
    sc = load_scenario(name)
    code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
    relay = subprocess.Popen([sys.executable, "-c", code, "netem", name, "--local", f"127.0.0.1:{local_port}",
                              "--remote", f"127.0.0.1:{remote_port}", "--bind-local", f"127.0.0.1:{relay_l}",
                              "--bind-remote", f"127.0.0.1:{relay_r}", "--duration", "300"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_until_bound(relay_r)
        _drive(sc, local_port, remote_port, relay_l, relay_r, key, tmp_path, drag)
    finally:
        relay.terminate()
        relay.communicate()


def _drive(sc, local_port, remote_port, relay_l, relay_r, key, tmp_path, drag):
    cfg = NodeConfig("local", ("127.0.0.1", local_port), ("127.0.0.1", relay_l), read_key(key),
                     tmp_path / "console", 1000.0, handshake_timeout=120.0)
    loop = NetworkedConsoleLoop(sc, cfg)  # its compiled code built (and cached) before the node starts
    code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
    remote = subprocess.Popen([sys.executable, "-c", code, "node", "remote", sc.name, "--bind",
                               f"127.0.0.1:{remote_port}", "--peer", f"127.0.0.1:{relay_r}", "--key", str(key),
                               "--out", str(tmp_path / "remote"), "--duration", "5", "--uncertified"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        start = loop.connect()
        console = RealTimeConsole(loop, start_at=start)
        console.start()
        try:
            time.sleep(max(0.0, start - time.monotonic()) + 1.0)
            console.submit(lambda lp: lp.start_recording()).result(timeout=2)
            x0 = loop.local.robot.X.copy()
            frames = []
            for i in range(150):  # drag +x for 1.5 s, as a page would (every 10 ms)
                console.set_input(x0 + drag * np.eye(sc.task_dim)[0], i)
                time.sleep(0.01)
                frames.append(console.latest_frame()[1])
            console.set_input(None, 1000)
            time.sleep(1.0)
            rows = console.submit(lambda lp: lp.stop_recording()).result(timeout=2)
            loop.record_to(rows, tmp_path / "console")
        finally:
            console.stop()
            loop.close()
        _, err = remote.communicate(timeout=60)
        assert remote.returncode == 0, err
    finally:
        if remote.poll() is None:
            remote.kill()
            remote.communicate()  # reaps it and closes its pipes
    # the console saw the link up and packets aged by the emulated delay (0 .. 0.2 s, plus a tick or two)
    assert np.mean([f["network"]["link_up"] for f in frames[20:]]) > 0.9
    ages = np.array([f["delays"][1] for f in frames[20:]])
    # the profile's 0.1 + 0.1 sin t plus a tick or two for the typical frame; the console's loop
    # may run up to MAX_BEHIND late on a loaded machine before it skips ahead, which the age
    # measured at its tick includes: the p99 and the max allow that
    assert np.all(ages > 0.0) and np.median(ages) < 0.2 + 0.01
    assert np.quantile(ages, 0.99) < 0.2 + MAX_BEHIND + 0.02 and ages.max() < 0.5
    assert max(f["operator_force"][0] for f in frames) > 0.5
    # the remote robot, in the other process, moved with the local one
    _, remote = read_side_record(tmp_path / "remote")
    rx, rt = remote["remote_x"], remote["t"]
    _, local = read_side_record(tmp_path / "console" / "local")
    lx, lt_t = local["local_x"], local["t"]
    assert np.ptp(lx) > 0.2 * drag
    during = (rt > lt_t[0]) & (rt < lt_t[-1])
    assert np.ptp(rx[during]) > 0.1 * drag
    if sc.task_dim == 3:  # the record carries every task axis
        assert {"local_z", "local_peer_z", "operator_fz"} <= set(local) and "remote_peer_z" in remote
    summary = json.loads((tmp_path / "remote" / "summary.json").read_text())
    # ~3.5 s of the console's 1 kHz stream reach the remote node; a loaded machine's console
    # skips ticks (measured 2 747 in a full test run, ~3 400 alone)
    assert summary["packets"]["received"]["accepted"] > 2000 and summary["peer_said_bye"]
    local_summary = json.loads((tmp_path / "console" / "local" / "summary.json").read_text())
    assert local_summary["operator"] == "console" and local_summary["link_up_fraction"] > 0.95
    assert local_summary["task_axes"] == list(sc.task_axes)
