"""Live nodes on two hosts: two network namespaces joined by a veth pair (192.0.2.1 and
192.0.2.2, TEST-NET-1), the local node and the emulator on one, the remote node on the other,
so every packet to and from the remote node crosses a (virtual) link. Needs root and
iproute2; skipped with the reason otherwise."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.io.records import pair_trajectory, read_side_record
from bilateral.live.packets import keygen
from bilateral.sim.run import simulate

CLI = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"


def _ip(*args):
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=False)


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    if shutil.which("ip") is None:
        pytest.skip("iproute2's ip is not installed")
    tag = f"blt{os.getpid() % 100000}"
    a, b = f"{tag}a", f"{tag}b"
    made = _ip("netns", "add", a)
    if made.returncode != 0:
        pytest.skip(f"cannot create a network namespace here: {made.stderr.strip()}")
    try:
        _ip("netns", "add", b)
        steps = [("link", "add", f"{tag}x", "type", "veth", "peer", "name", f"{tag}y"),
                 ("link", "set", f"{tag}x", "netns", a), ("link", "set", f"{tag}y", "netns", b),
                 ("-n", a, "addr", "add", "192.0.2.1/24", "dev", f"{tag}x"),
                 ("-n", b, "addr", "add", "192.0.2.2/24", "dev", f"{tag}y"),
                 ("-n", a, "link", "set", f"{tag}x", "up"), ("-n", b, "link", "set", f"{tag}y", "up"),
                 ("-n", a, "link", "set", "lo", "up"), ("-n", b, "link", "set", "lo", "up")]
        for step in steps:
            r = _ip(*step)
            if r.returncode != 0:
                pytest.skip(f"ip {' '.join(step)}: {r.stderr.strip()}")
        yield a, b
    finally:
        _ip("netns", "del", a)
        _ip("netns", "del", b)


def _in(ns, *args):
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-c", CLI, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("name, tolerance", [("paper-s1", 2e-3), ("panda-wall", 5e-3)])
def test_two_hosts_over_a_veth_link_follow_the_offline_twin(hosts, tmp_path, name, tolerance):
    """A planar pair, and panda-wall's haptic arm and Panda in a 3-D task space."""
    if name == "panda-wall":
        pytest.importorskip("pinocchio")
    a, b = hosts
    key = keygen(tmp_path / "link.key")
    relay = _in(a, "netem", name, "--local", "192.0.2.1:9001", "--remote", "192.0.2.2:9002", "--bind-local",
                "192.0.2.1:9101", "--bind-remote", "192.0.2.1:9102", "--duration", "60")
    try:
        remote = _in(b, "node", "remote", name, "--bind", "192.0.2.2:9002", "--peer", "192.0.2.1:9102",
                     "--key", str(key), "--out", str(tmp_path / "remote"), "--duration", "3", "--uncertified")
        local = _in(a, "node", "local", name, "--bind", "192.0.2.1:9001", "--peer", "192.0.2.1:9101",
                    "--key", str(key), "--out", str(tmp_path / "local"), "--duration", "3", "--uncertified")
        for p in (local, remote):
            _, err = p.communicate(timeout=120)
            assert p.returncode == 0, err
    finally:
        relay.terminate()
        relay.communicate()
    tables = {}
    for side in ("local", "remote"):
        s = json.loads((tmp_path / side / "summary.json").read_text())
        assert s["ticks"] == 3001 and s["watchdog_trips"] == 0 and s["packets"]["received"]["accepted"] > 2500
        tables[side] = read_side_record(tmp_path / side)[1]
    net = {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}}
    sc = load_scenario(name)
    twin = simulate(sc.with_changes({"duration": 3.0, "channel.forward": net, "channel.backward": net}),
                    progress=False).trajectory
    rows = np.arange(len(twin.t)) * round(twin.t[1] / 1e-3)  # the nodes record every 1 ms tick
    pair = pair_trajectory(tables["local"], tables["remote"])  # the two records tick by tick
    live = np.concatenate([pair.positions("local")[rows], pair.positions("remote")[rows]], axis=1)
    ref = np.concatenate([twin.positions("local"), twin.positions("remote")], axis=1)
    assert np.abs(live - ref).max() < tolerance
