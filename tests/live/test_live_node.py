"""Live nodes on loopback (:mod:`bilateral.live.node`): the local and remote nodes as two real
processes, the network emulator between them with the paper's delays, against the offline
run; the watchdog when the remote node is killed."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter

import numpy as np

from bilateral.config.scenario import load_scenario
from bilateral.io.records import joint_states, read_side_record
from bilateral.live.netem import LinkEmulator, LinkModel, UdpRelay, free_udp_ports
from bilateral.live.packets import keygen
from bilateral.sim.run import simulate
from udp_ports import wait_until_bound


def _node(side, bind, peer, key, out, duration, *extra):
    code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, "node", side, "paper-s1", "--bind", f"127.0.0.1:{bind}",
                             "--peer", f"127.0.0.1:{peer}", "--key", str(key), "--out", str(out), "--duration",
                             str(duration), "--uncertified", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)



def test_two_nodes_over_the_emulated_network_follow_the_offline_run(link, tmp_path):
    local_port, remote_port, relay_l, relay_r, key, _ = link
    duration = 4.0
    remote = _node("remote", remote_port, relay_r, key, tmp_path / "remote", duration)
    local = _node("local", local_port, relay_l, key, tmp_path / "local", duration)
    for p in (local, remote):
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    summaries = {s: json.loads((tmp_path / s / "summary.json").read_text()) for s in ("local", "remote")}
    for s in summaries.values():
        assert s["ticks"] == 4001 and s["watchdog_trips"] == 0
        assert s["packets"]["received"]["accepted"] > 3500  # 4000 sent, the first ~0.1-0.2 s in flight
        # in order: nothing stale or late without reordering; the start packets sent until the
        # start and arriving after it are counted as the handshake's, apart
        assert set(s["packets"]["received"]) <= {"accepted", "handshake"}
        assert s["status"] == "finished" and s["run_id"] is not None
        # the record keeps that this run went without the sampled loop's certificate, and why
        cert = s["certificate"]
        assert cert["rate"] == 1000.0 and not cert["holds"] and cert["run_uncertified"]
        assert "(ZOH) remote" in cert["failing"] and any("--uncertified" in w for w in s["warnings"])
    lt, rt = read_side_record(tmp_path / "local")[1], read_side_record(tmp_path / "remote")[1]
    # the offline twin: the same network as a packet channel (1 kHz, the newest packet held)
    net = {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}}
    offline = simulate(load_scenario("paper-s1").with_changes({
        "duration": duration, "channel.forward": net, "channel.backward": net}), progress=False).trajectory
    rows = np.arange(len(offline.t)) * 10  # the node records every 1 ms tick, the run every 10 ms
    live = np.stack([lt["local_x"][rows], lt["local_y"][rows], rt["remote_x"][rows], rt["remote_y"][rows]], axis=1)
    ref = np.stack([offline["local_x"], offline["local_y"], offline["remote_x"], offline["remote_y"]], axis=1)
    # measured 0.3 mm on this machine (1.2 mm against the continuous delay line): a packet is
    # used at the first tick after it arrives, up to 1 ms after the offline twin uses it
    assert np.abs(live - ref).max() < 2e-3
    # the ages: the profile's delay (<= 0.2 s) plus less than a few ticks for 99 % of them; a
    # loaded CI machine may stall a process for ~0.1 s now and then, which the max allows
    age = lt["local_peer_age"][~np.isnan(lt["local_peer_age"])]
    assert age.min() > 0.0 and np.quantile(age, 0.99) < 0.2 + 0.02 and age.max() < 0.5


def test_a_blackout_longer_than_the_link_timeout_trips_the_watchdog_and_recovers(link, tmp_path):
    local_port, remote_port, relay_l, relay_r, key, relay = link

    class Blackout(LinkEmulator):
        """The remote node's packets sent in [1.0, 1.4) s of the run are all lost."""

        def deliveries(self, send_time, in_order=True):
            if in_order and 1.0 <= send_time < 1.4:
                self.counts["lost"] += 1
                return []
            return super().deliveries(send_time, in_order)

    relay.backward = Blackout(LinkModel(load_scenario("paper-s1").backward), 1)
    remote = _node("remote", remote_port, relay_r, key, tmp_path / "remote", 3.0)
    local = _node("local", local_port, relay_l, key, tmp_path / "local", 3.0)
    for p in (local, remote):
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    s = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert s["watchdog_trips"] == 1
    lt = read_side_record(tmp_path / "local")[1]
    down = lt["t"][lt["local_link_up"] == 0.0]
    # down from the timeout after the last packet before the blackout to the first after it:
    # packets sent at 1.0 s would arrive at ~1.0 + d(1.0) = 1.18 s
    assert 1.2 < down.min() < 1.35 and 1.45 < down.max() < 1.65
    assert np.all(np.isnan(lt["local_peer_x"][lt["local_link_up"] == 0.0]))  # uncoupled while down
    assert lt["local_link_up"][-1] == 1.0 and np.all(np.isfinite(lt["local_x"]))


def test_a_killed_remote_leaves_the_local_side_at_rest(link, tmp_path):
    local_port, remote_port, relay_l, relay_r, key, _ = link
    remote = _node("remote", remote_port, relay_r, key, tmp_path / "remote", 6.0)
    local = _node("local", local_port, relay_l, key, tmp_path / "local", 6.0, "--link-timeout", "0.1")
    time.sleep(5.0)  # start-up and handshake (~3 s), then ~2 s of run
    os.kill(remote.pid, signal.SIGKILL)
    remote.communicate()
    _, err = local.communicate(timeout=120)
    assert local.returncode == 0, err
    s = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert s["watchdog_trips"] == 1 and 0.0 < s["link_up_fraction"] < 1.0
    lt = read_side_record(tmp_path / "local")[1]
    assert np.all(np.isfinite(lt["local_x"])) and lt["local_link_up"][-1] == 0.0
    # without the coordination force the arm keeps its damping and gravity compensation: the
    # operator's push is all that moves it, and nothing diverges
    assert np.abs(lt["local_qd1"][-1]) < 5.0 and np.abs(lt["local_qd2"][-1]) < 5.0


def test_loss_and_jitter_live_match_their_offline_twin(tmp_path):
    # 5 % Bernoulli loss and gamma jitter of 20 ms mean on both directions, the relay seeded as
    # the scenario's network channel: the offline twin draws the same fate for each packet
    network = {"network.loss": {"kind": "bernoulli", "p": 0.05}, "network.jitter_shape": 2.0,
               "network.jitter_scale": 0.01}
    base = load_scenario("paper-s1").with_changes(network)
    local_port, remote_port, relay_l, relay_r = free_udp_ports(4)
    key = keygen(tmp_path / "link.key")
    relay = UdpRelay(("127.0.0.1", local_port), ("127.0.0.1", remote_port), ("127.0.0.1", relay_l),
                     ("127.0.0.1", relay_r), base.network.link_model(base.forward),
                     base.network.link_model(base.backward), seed=base.seed).start()
    try:
        remote = _node("remote", remote_port, relay_r, key, tmp_path / "remote", 4.0)
        local = _node("local", local_port, relay_l, key, tmp_path / "local", 4.0)
        for p in (local, remote):
            _, err = p.communicate(timeout=120)
            assert p.returncode == 0, err
    finally:
        relay.stop()
    lost = relay.forward.counts["lost"] / relay.forward.counts["sent"]
    assert 0.03 < lost < 0.07
    s = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert s["watchdog_trips"] == 0 and s["packets"]["received"]["stale"] > 0  # jitter reorders
    net = {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}}
    twin = simulate(base.with_changes({"duration": 4.0, "channel.forward": net, "channel.backward": net}),
                    progress=False).trajectory
    lt, rt = read_side_record(tmp_path / "local")[1], read_side_record(tmp_path / "remote")[1]
    rows = np.arange(len(twin.t)) * 10
    live = np.stack([lt["local_x"][rows], lt["local_y"][rows], rt["remote_x"][rows], rt["remote_y"][rows]], axis=1)
    ref = np.stack([twin["local_x"], twin["local_y"], twin["remote_x"], twin["remote_y"]], axis=1)
    assert np.abs(live - ref).max() < 3e-3


def test_hostile_datagrams_during_a_run_are_rejected_and_counted(link, tmp_path):
    import secrets as _secrets

    from bilateral.live import packets as pk

    local_port, remote_port, relay_l, relay_r, key, _ = link
    remote = _node("remote", remote_port, relay_r, key, tmp_path / "remote", 3.0)
    local = _node("local", local_port, relay_l, key, tmp_path / "local", 3.0)
    wait_until_bound(local_port)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    right_key = pk.read_key(key)
    hostile = [_secrets.token_bytes(pk.PACKET_BYTES) for _ in range(20)]  # forged
    hostile += [_secrets.token_bytes(n) for n in (0, 1, pk.PACKET_BYTES - 1, pk.PACKET_BYTES + 1, 500)]  # malformed
    hostile += [pk.encode(pk.Packet(10**6, 1.0, pk.REMOTE, b"x" * 16, (0.0, 0.0), (0.0, 0.0)), bytes(32))]  # wrong key
    hostile += [pk.encode(pk.Packet(7, 1.0, pk.LOCAL, b"x" * 16, (0.0, 0.0), (0.0, 0.0)), right_key)]  # reflected
    hostile += [pk.encode(pk.Packet(10**6, 1.0, pk.REMOTE, b"x" * 16, (9.0, 9.0), (0.0, 0.0)), right_key)]  # other run
    for data in hostile:
        attacker.sendto(data, ("127.0.0.1", local_port))
    attacker.close()
    for p in (local, remote):
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    s = json.loads((tmp_path / "local" / "summary.json").read_text())
    # they arrive during the handshake or the run: counted by the receiver of either phase
    received = Counter(s["packets"]["received"]) + Counter(s["packets"]["handshake"])
    assert received["forged"] == 21 and received["malformed"] == 5
    assert received["reflected"] == 1 and received["wrong_run"] + received["early"] == 1
    assert s["watchdog_trips"] == 0
    lt = read_side_record(tmp_path / "local")[1]
    assert np.nanmax(np.abs(lt["local_peer_x"])) < 2.0  # the forged (9, 9) was never used


def test_tdpa_nodes_keep_their_observed_energy_over_a_lossy_network(link, tmp_path):
    """The time-domain passivity approach on two live nodes, with 20 % of the packets lost each
    way: each side's observed energy (the peer's input energy from its newest packet minus its
    own output) stays >= 0 at every tick, the damper acts, and the record replays."""
    import tomli_w

    from bilateral.config.scenario import scenario_to_dict
    from bilateral.live.netem import Bernoulli
    from bilateral.live.replay import replay_node

    local_port, remote_port, relay_l, relay_r, key, relay = link
    sc = load_scenario("paper-s1").with_changes({
        "controller": {"kind": "tdpa", "phi": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24},
        "solver.method": "rk4"})
    path = tmp_path / "tdpa.toml"
    path.write_bytes(tomli_w.dumps(scenario_to_dict(sc)).encode())
    relay.forward = LinkEmulator(LinkModel(sc.forward, loss=Bernoulli(0.2)), 3)
    relay.backward = LinkEmulator(LinkModel(sc.backward, loss=Bernoulli(0.2)), 4)
    code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
    procs = [subprocess.Popen([sys.executable, "-c", code, "node", side, str(path), "--bind", f"127.0.0.1:{bind}",
                               "--peer", f"127.0.0.1:{peer}", "--key", str(key), "--out", str(tmp_path / side),
                               "--duration", "4", "--uncertified"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
             for side, bind, peer in (("remote", remote_port, relay_r), ("local", local_port, relay_l))]
    for p in procs:
        _, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
    damped = 0
    for side in ("local", "remote"):
        t = read_side_record(tmp_path / side)[1]
        assert np.min(t[f"observed_energy_{side}"]) > -1e-12, side
        # the energy bookkeeping recomputed from the record: each tick's port power is Xdot . (phi P(e)
        # + damper Xdot) with e = X - the peer position the tick used (TDPA's coupling, linear P),
        # and E_in, E_out grow by its positive and negative parts times h (the row holds the
        # energies and the damper after the previous tick)
        x = np.stack([t[f"{side}_x"], t[f"{side}_y"]], axis=1)
        xd = np.stack([t[f"{side}_xd"], t[f"{side}_yd"]], axis=1)
        e = x - np.stack([t[f"{side}_peer_x"], t[f"{side}_peer_y"]], axis=1)
        damper = t[f"{side}_damper"][1:]
        power = np.sum(xd[:-1] * (2.0 * e[:-1]), axis=1) + damper * np.sum(xd[:-1] ** 2, axis=1)
        used = np.isfinite(power)  # a tick with no peer position: no coupling, nothing recorded for it
        h = 1e-3
        energy_in, energy_out = t[f"{side}_energy_in"], t[f"{side}_energy_out"]
        assert np.allclose(np.diff(energy_in)[used], np.maximum(power, 0.0)[used] * h, rtol=1e-9, atol=1e-15)
        assert np.allclose(np.diff(energy_out)[used], np.maximum(-power, 0.0)[used] * h, rtol=1e-9, atol=1e-15)
        damped += int(np.sum(t[f"{side}_damper"] > 0))
        _, cols, states = replay_node(tmp_path / side)
        assert np.abs(states - joint_states(cols, side)).max() < 1e-9, side
    assert damped > 0  # the passivity controller did act
