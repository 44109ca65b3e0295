"""The live handshake (:mod:`bilateral.live.handshake`) against an attacker who holds recordings
of earlier runs under the same key: replayed packets never start a node, never block a genuine
pair, and a mismatched or wrongly keyed peer is named, not waited for in silence."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.live import packets as pk
from bilateral.live.handshake import handshake, scenario_digest
from bilateral.live.link import LinkError, LinkSettings, PeerLink
from bilateral.live.netem import free_udp_ports

KEY = bytes(range(32))
HOST = "127.0.0.1"


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper-s1")


class Tap:
    """A UDP forwarder that records every datagram it forwards (the attacker's capture)."""

    def __init__(self, to: tuple[str, int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.settimeout(0.05)
        self.to, self.captured, self._stop = to, [], threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @property
    def address(self):
        return self.sock.getsockname()

    def _run(self):
        while not self._stop.is_set():
            try:
                data, _ = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            self.captured.append(data)
            self.sock.sendto(data, self.to)

    def close(self):
        self._stop.set()
        self.thread.join()
        self.sock.close()


def _links(key_local=KEY, key_remote=KEY):
    lp, rp = free_udp_ports(2)
    local = PeerLink(LinkSettings("local", (HOST, lp), (HOST, rp), key_local))
    remote = PeerLink(LinkSettings("remote", (HOST, rp), (HOST, lp), key_remote))
    return local, remote


def _in_thread(fn, *args, **kwargs):
    out: dict = {}

    def run():
        try:
            out["value"] = fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            out["error"] = exc
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t, out


def test_a_genuine_pair_starts_together_on_a_fresh_run_id(sc):
    local, remote = _links()
    try:
        t, out = _in_thread(handshake, remote, sc, 1000.0, 10.0)
        started = handshake(local, sc, 1000.0, 10.0)
        t.join(10)
        theirs = out["value"]
        assert theirs.start == started.start and theirs.run_id == started.run_id
        assert started.run_id != started.hello_id  # bound to the exchange, not the local's choice alone
        assert time.monotonic() < started.start + 0.1  # the start lies ahead of the handshake's end
    finally:
        local.close()
        remote.close()


def test_a_replayed_handshake_never_starts_a_remote_and_its_data_is_another_runs(sc):
    # capture a genuine run's first packets from the local side, as an attacker on the path would
    lp, rp = free_udp_ports(2)
    first_remote = PeerLink(LinkSettings("remote", (HOST, rp), (HOST, lp), KEY))
    tap = Tap((HOST, rp))
    local = PeerLink(LinkSettings("local", (HOST, lp), tap.address, KEY))
    try:
        t, out = _in_thread(handshake, first_remote, sc, 1000.0, 10.0)
        started = handshake(local, sc, 1000.0, 10.0)
        t.join(10)
        local.begin(started.run_id, started.hello_id, started.start, started.start)
        for k in range(50):
            local.send(pk.DATA, k * 1e-3, (0.5, 0.5), (0.0, 0.0))
        time.sleep(0.2)
    finally:
        tap.close()
        first_remote.close()
        local.close()
    captured = tap.captured
    kinds = [d[7] for d in captured]
    assert pk.HELLO in kinds and pk.START in kinds and kinds.count(pk.DATA) == 50
    # a new remote node waits; the attacker plays the recording back to it, twice
    lp2, rp2 = free_udp_ports(2)
    victim = PeerLink(LinkSettings("remote", (HOST, rp2), (HOST, lp2), KEY))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        t, out = _in_thread(handshake, victim, sc, 1000.0, 2.0)
        for _ in range(2):
            for data in captured:
                attacker.sendto(data, (HOST, rp2))
                time.sleep(0.002)
        t.join(5)
        assert isinstance(out.get("error"), LinkError), out  # no start: it times out, saying so
        assert victim.rx.counts["unchallenged_start"] > 0
        # and were it started by a genuine local, the recorded data would be another run's
        rx = pk.PacketReceiver(KEY, pk.REMOTE, b"\x01" * 16, b"\x02" * 16)
        assert all(rx.accept(d) is None for d in captured)
        assert rx.counts["wrong_run"] == len(captured)
    finally:
        attacker.close()
        victim.close()


def test_replayed_hellos_before_a_genuine_local_do_not_block_its_handshake(sc):
    local, remote = _links()
    old = pk.encode(pk.Packet(1, 123.0, pk.LOCAL, b"o" * 16, (0.0, 0.0), (0.0, 0.0), pk.HELLO,
                              digest=scenario_digest(sc), rate=1000.0), KEY)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        t, out = _in_thread(handshake, remote, sc, 1000.0, 10.0)
        for _ in range(20):  # a flood of one earlier run's hello, before and while the genuine one runs
            attacker.sendto(old, remote.settings.bind)
        flood, _ = _in_thread(lambda: [attacker.sendto(old, remote.settings.bind) or time.sleep(0.001)
                                       for _ in range(300)])
        started = handshake(local, sc, 1000.0, 10.0)
        t.join(10)
        flood.join(10)
        assert out["value"].run_id == started.run_id
    finally:
        attacker.close()
        local.close()
        remote.close()


@pytest.mark.parametrize("change, rate, match", [
    ({"controller.phi": [2.5, 2.5]}, 1000.0, "another scenario"),
    ({"name": "paper-s1-copy"}, 1000.0, "another scenario"),
    ({}, 200.0, r"another tick rate \(1000 Hz against 200 Hz here"),
])
def test_a_peer_with_another_scenario_or_rate_is_refused_by_name(sc, change, rate, match):
    local, remote = _links()
    try:
        t, out = _in_thread(handshake, remote, sc, 1000.0, 1.5)
        with pytest.raises(LinkError, match=match):
            handshake(local, sc.with_changes(change) if change else sc, rate, 5.0)
        t.join(5)
        assert isinstance(out.get("error"), LinkError)  # and the remote never started
    finally:
        local.close()
        remote.close()


def test_a_wrong_key_is_reported_as_such_not_as_silence(sc):
    local, remote = _links(key_remote=bytes(32))
    try:
        t, out = _in_thread(handshake, remote, sc, 1000.0, 1.0)
        with pytest.raises(LinkError, match=r"no answer .* and the same --key file"):
            handshake(local, sc, 1000.0, 1.0)  # the remote never answers what it cannot verify
        t.join(5)
        assert "none verified under this key" in str(out["error"])
    finally:
        local.close()
        remote.close()


def test_a_stop_request_ends_the_wait_at_once(sc):
    local, remote = _links()
    remote.close()  # nobody answers
    asked = time.monotonic() + 0.2
    try:
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            handshake(local, sc, 1000.0, 30.0, stop=lambda: time.monotonic() > asked)
        assert time.monotonic() - t0 < 1.0
    finally:
        local.close()


def test_binding_a_used_port_or_an_unknown_host_is_a_link_error():
    used = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    used.bind((HOST, 0))
    try:
        with pytest.raises(LinkError, match=r"cannot bind: Address already in use"):
            PeerLink(LinkSettings("local", used.getsockname(), (HOST, 9), KEY))
        with pytest.raises(LinkError, match="cannot be resolved"):
            PeerLink(LinkSettings("local", ("no-such-host.invalid", 9001), (HOST, 9), KEY))
    finally:
        used.close()


def test_one_emulator_serves_consecutive_runs_alike(sc):
    """The README's emulator runs until Ctrl-C: pairs started one after the other through it get
    the same delays; the second run's packets are neither held behind the first's nor early."""
    from bilateral.live.netem import LinkModel, UdpRelay
    from bilateral.model.channel import ConstantDelay

    lp, rp = free_udp_ports(2)
    relay = UdpRelay((HOST, lp), (HOST, rp), (HOST, 0), (HOST, 0), LinkModel(delay=ConstantDelay(0.03)),
                     LinkModel(delay=ConstantDelay(0.03))).start()
    to_remote, to_local = relay.addresses
    try:
        for run in range(2):
            local = PeerLink(LinkSettings("local", (HOST, lp), to_remote, KEY, max_age=1.0))
            remote = PeerLink(LinkSettings("remote", (HOST, rp), to_local, KEY, max_age=1.0))
            try:
                t, out = _in_thread(handshake, remote, sc, 1000.0, 10.0)
                started = handshake(local, sc, 1000.0, 10.0)
                t.join(10)
                theirs = out["value"]
                local.begin(started.run_id, started.hello_id, started.start, started.start)
                remote.begin(theirs.run_id, theirs.hello_id, theirs.start, theirs.start)
                ages = []
                for k in range(300):  # 0.3 s of a 1 kHz stream, local -> remote
                    target = started.start + k * 1e-3
                    while time.monotonic() < target:
                        time.sleep(2e-4)
                    local.send(pk.DATA, k * 1e-3, (0.5, 0.5), (0.0, 0.0))
                    if remote.poll(time.monotonic()) and remote.newest is not None:
                        ages.append(remote.age)
                assert remote.rx.counts["accepted"] > 250, (run, remote.rx.counts)
                assert 0.03 - 1e-3 < np.median(ages) < 0.03 + 0.01, run
            finally:
                local.close()
                remote.close()
    finally:
        relay.stop()


def test_a_start_in_the_past_is_refused_and_named(sc):
    """A start packet whose start time has passed (a delay beyond the scenario's, or another
    host's clock) never starts a remote node; its timeout says why."""
    local, remote = _links()
    try:
        t, out = _in_thread(handshake, remote, sc, 1000.0, 1.0)
        hello_id = b"h" * 16
        digest = scenario_digest(sc)
        deadline = time.monotonic() + 0.6
        while time.monotonic() < deadline:  # a local side that answers every ready with a start already past
            local.send(pk.HELLO, time.monotonic(), run_id=hello_id, digest=digest, rate=1000.0)
            time.sleep(0.02)
            for p in local.pending():
                if p.kind == pk.READY:
                    local.send(pk.START, time.monotonic() - 0.5, run_id=hello_id, challenge=p.challenge,
                               digest=digest, rate=1000.0)
        t.join(5)
        assert isinstance(out.get("error"), LinkError)
        assert "arrived after the start time they carried" in str(out["error"])
        assert remote.rx.counts["start_out_of_time"] > 0
    finally:
        local.close()
        remote.close()
