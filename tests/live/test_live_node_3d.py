"""Live nodes for URDF robots in a 3-D task space (``bilateral node ... panda-wall``): the local
(haptic arm) and remote (Panda) nodes as two processes through the network emulator on
loopback, against the offline run of the same network as a packet channel; the record replays
to round-off and ``bilateral report`` draws every task axis."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.io.records import joint_states, read_side_record
from bilateral.sim.run import simulate

pytest.importorskip("pinocchio")


def _node(side, bind, peer, key, out, duration):
    code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, "node", side, "panda-wall", "--bind", f"127.0.0.1:{bind}",
                             "--peer", f"127.0.0.1:{peer}", "--key", str(key), "--out", str(out), "--duration",
                             str(duration), "--uncertified"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_panda_wall_nodes_follow_their_offline_network_twin_in_3d_and_replay(link, tmp_path):
    from bilateral.live.replay import replay_node

    local_port, remote_port, relay_l, relay_r, key, _ = link  # paper-s1's delays: panda-wall's too
    duration = 3.0
    remote = _node("remote", remote_port, relay_r, key, tmp_path / "remote", duration)
    local = _node("local", local_port, relay_l, key, tmp_path / "local", duration)
    for p in (local, remote):
        _, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
    for side in ("local", "remote"):
        s = json.loads((tmp_path / side / "summary.json").read_text())
        assert s["status"] == "finished" and s["task_axes"] == ["x", "y", "z"]
        assert s["ticks"] == 3001 and s["watchdog_trips"] == 0
        assert s["packets"]["received"]["accepted"] > 2500
    lt, rt = read_side_record(tmp_path / "local")[1], read_side_record(tmp_path / "remote")[1]
    assert {"local_z", "local_zd", "operator_fz", "local_peer_z"} <= set(lt)
    assert {"remote_z", "env_fz", "remote_peer_z"} <= set(rt)
    net = {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}}
    offline = simulate(load_scenario("panda-wall").with_changes({
        "duration": duration, "channel.forward": net, "channel.backward": net}), progress=False).trajectory
    rows = np.arange(len(offline.t)) * round(offline.t[1] / 1e-3)  # the node records every 1 ms tick
    live = np.stack([lt[f"local_{a}"][rows] for a in "xyz"] + [rt[f"remote_{a}"][rows] for a in "xyz"], axis=1)
    ref = np.concatenate([offline.positions("local"), offline.positions("remote")], axis=1)
    assert np.abs(live - ref).max() < 5e-3
    # the record is the run: the same side, the same inputs, the same trajectory
    for side, cols in (("local", lt), ("remote", rt)):
        _, _, states = replay_node(tmp_path / side)
        recorded = joint_states(cols, side)
        assert np.abs(states - recorded).max() <= 1e-9
    code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
    out = subprocess.run([sys.executable, "-c", code, "report", str(tmp_path / "local"), str(tmp_path / "remote"),
                          "--out", str(tmp_path / "report")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "report" / "positions.png").is_file()


def _write_scenario(sc, path):
    from bilateral.io.writers import write_scenario

    write_scenario(sc, path)
    return str(path)


def test_the_remote_panda_on_mujoco_follows_touches_mujocos_table_and_stays_in_its_limits(link, tmp_path):
    """The remote node on the MuJoCo driver: in free motion within 10 mm of the same pair on the
    simulated driver, then pressed down onto the table it touches MuJoCo's table with a bounded
    contact force, no joint limit breached; the record names the driver."""
    pytest.importorskip("mujoco")
    local_port, remote_port, relay_l, relay_r, key, _ = link
    duration = 4.0
    # panda-wall pressed down early: the push on z from 1 s, the table 2 cm below the hand
    sc = load_scenario("panda-wall").with_changes({
        "duration": duration, "environment.position": 0.57,
        "operator.z": {"kind": "piecewise-linear", "points": [[1.0, 0.0], [1.5, -3.0], [4.0, -3.0]]}})
    path = _write_scenario(sc, tmp_path / "pressed.toml")
    runs = {}
    # the local node runs until the remote's bye: a remote behind schedule on a loaded machine
    # still ends its own run (status finished), not at the local's bye
    for driver in ("simulated", "mujoco"):
        out = tmp_path / driver
        code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
        procs = [subprocess.Popen([sys.executable, "-c", code, "node", side, path, "--bind", f"127.0.0.1:{bind}",
                                   "--peer", f"127.0.0.1:{peer}", "--key", str(key), "--out", str(out / side),
                                   "--duration", str(duration if side == "remote" else duration + 5.0), "--uncertified",
                                   *(["--driver", driver] if side == "remote" else [])],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for side, bind, peer in (("remote", remote_port, relay_r), ("local", local_port, relay_l))]
        for p in procs:
            _, err = p.communicate(timeout=180)
            assert p.returncode == 0, err
        runs[driver] = {side: (json.loads((out / side / "summary.json").read_text()), read_side_record(out / side)[1])
                        for side in ("local", "remote")}
    summary, mj = runs["mujoco"]["remote"]
    assert summary["driver"]["kind"] == "mujoco" and summary["driver"]["version"]
    assert summary["driver"]["substeps"] >= 1 and summary["driver"]["wall"] is True
    assert runs["simulated"]["remote"][0]["driver"]["kind"] == "simulated"
    assert summary["joint_limit_breach"] is None and summary["status"] == "finished"
    sim = runs["simulated"]["remote"][1]
    free = mj["t"] < 1.0  # before the push down: free motion
    dx = np.max(np.abs(np.stack([mj[f"remote_{a}"][free] - sim[f"remote_{a}"][free] for a in "xyz"])))
    assert dx < 10e-3
    touching = mj["remote_contact_force"] > 0.0
    assert touching.any()  # MuJoCo's table was reached
    assert np.nanmax(mj["remote_contact_force"]) < 200.0  # pressed with ~3 N through the coupling: bounded
    assert np.all(np.isnan(sim["remote_contact_force"]))  # the simulated driver measures no contact
