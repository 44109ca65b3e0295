"""A node (:func:`bilateral.live.node.run_node`) never moves on data it cannot trust and says
why it stopped: packets older than the certified delay drop the coordination force and are
counted, the peer's bye ends the run, and a state that stops being finite ends it with the
status ``diverged``. The node runs in this process; its peer is a link driven by the test."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.io.records import read_side_record
from bilateral.live import packets as pk
from bilateral.live.handshake import handshake
from bilateral.live.link import LinkSettings, PeerLink
from bilateral.live.netem import free_udp_ports
from bilateral.live.node import NodeConfig, incoming_delay, run_node
from bilateral.live.side import Side

KEY = bytes(range(32))
HOST = "127.0.0.1"


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper-s1")


def _peer(sc, local_port, remote_port, after_start):
    """A remote side that does the handshake, then ``after_start(link, start)`` in a thread."""
    link = PeerLink(LinkSettings("remote", (HOST, remote_port), (HOST, local_port), KEY))

    def run():
        try:
            started = handshake(link, sc, 1000.0, 30.0)
            link.begin(started.run_id, started.hello_id, started.start, started.start)
            after_start(link, started.start)
        finally:
            link.close()
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _run_local(sc, tmp_path, duration, **kwargs):
    lp, rp = free_udp_ports(2)
    return lp, rp, NodeConfig("local", (HOST, lp), (HOST, rp), KEY, tmp_path / "local", 1000.0, duration,
                              realtime=False, uncertified=True, **kwargs)


def test_packets_older_than_the_certified_delay_are_never_used(sc, tmp_path):
    lp, rp, cfg = _run_local(sc, tmp_path, 1.5)

    def stale_then_fresh(link, start):
        # 1.0 s old positions for the first 0.8 s of the run, then fresh ones
        while (now := time.monotonic()) < start + 1.4:
            t = now - start
            age = 1.0 if t < 0.8 else 0.0
            link.send(pk.DATA, t - age, (0.5, 0.6), (0.0, 0.0))
            time.sleep(1e-3)
    thread = _peer(sc, lp, rp, stale_then_fresh)
    summary = run_node(sc, cfg)
    thread.join(10)
    limit = incoming_delay(sc, "local") + 1e-3 + cfg.link_timeout
    assert summary["max_age"] == pytest.approx(limit) and 0.3 < limit < 0.31  # 0.2 s certified + a tick + 0.1 s
    cols = read_side_record(tmp_path / "local")[1]
    t, up = cols["t"], cols["local_link_up"]
    early = (t > 0.05) & (t < 0.75)
    assert np.all(up[early] == 0.0) and np.all(np.isnan(cols["local_peer_x"][early]))  # uncoupled, never the old X
    assert summary["too_old_ticks"] >= 650
    late = (t > 0.9) & (t < 1.35)
    assert np.all(up[late] == 1.0) and np.allclose(cols["local_peer_x"][late], 0.5)  # fresh again: coupled
    assert summary["peer_age"]["max"] <= limit


def test_the_peers_bye_ends_the_run_with_its_status(sc, tmp_path):
    lp, rp, cfg = _run_local(sc, tmp_path, 10.0)

    def bye_at_half_a_second(link, start):
        while (now := time.monotonic()) < start + 0.5:
            link.send(pk.DATA, now - start, (0.5, 0.6), (0.0, 0.0))
            time.sleep(1e-3)
        for _ in range(3):
            link.send(pk.BYE, 0.5)
    thread = _peer(sc, lp, rp, bye_at_half_a_second)
    summary = run_node(sc, cfg)
    thread.join(10)
    assert summary["status"] == "peer_stopped" and summary["peer_said_bye"]
    assert 0.49 < summary["t_final"] < 0.6  # the bye goes at 0.5 s, direct: the node stopped there
    saved = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert saved["status"] == "peer_stopped" and saved["ticks"] == summary["ticks"]


def test_a_state_that_stops_being_finite_stops_the_node_as_diverged(sc, tmp_path, monkeypatch):
    lp, rp, cfg = _run_local(sc, tmp_path, 2.0)
    original = Side.step

    def step(self, peer_X=None, peer_energy_in=None):
        original(self, peer_X, peer_energy_in)
        if self.t >= 0.3 - 1e-9:  # the robot's state is lost from t = 0.3 s on
            self.y[0] = np.nan
    monkeypatch.setattr(Side, "step", step)

    def quiet(link, start):
        time.sleep(0.1)
    thread = _peer(sc, lp, rp, quiet)
    summary = run_node(sc, cfg)
    thread.join(10)
    assert summary["status"] == "diverged" and "stopped being finite at t = 0.3 s" in summary["message"]
    cols = read_side_record(tmp_path / "local")[1]
    assert len(cols["t"]) == 301 and np.isnan(cols["local_q1"][-1]) and np.all(np.isfinite(cols["local_q1"][:-1]))


def test_a_node_leaves_the_garbage_collector_as_it_found_it(sc, tmp_path):
    import gc

    lp, rp, cfg = _run_local(sc, tmp_path, 0.2)
    thread = _peer(sc, lp, rp, lambda link, start: time.sleep(0.1))
    assert gc.get_freeze_count() == 0 and gc.isenabled()
    run_node(sc, cfg)
    thread.join(10)
    assert gc.get_freeze_count() == 0 and gc.isenabled()
