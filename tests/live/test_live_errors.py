"""Bad input on the live path gets a message and its exit code, and never costs a record:
`report` and `replay` refuse an --out that would replace or alter an input, records of two runs
and folders that are not records; `replay` fails when it does not reproduce; a node refuses a
rate, a duration or an address it cannot run with before it moves, and stops on a signal during
the handshake."""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bilateral.cli import (
    EXIT_INTERRUPTED,
    EXIT_LINK,
    EXIT_NOT_CERTIFIED,
    EXIT_OK,
    EXIT_REPLAY_DIFFERS,
    EXIT_USAGE,
    main,
)
from bilateral.config.scenario import load_scenario
from bilateral.console.loop import ConsoleLoop
from bilateral.live.netem import free_udp_ports
from bilateral.live.packets import keygen
from udp_ports import wait_until_bound


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """Two console recordings of paper-s1 (two runs), each a local/ and a remote/ record."""
    base = tmp_path_factory.mktemp("recordings")
    loop = ConsoleLoop(load_scenario("paper-s1"), 1000.0)
    out = []
    for name in ("first", "second"):
        loop.start_recording()
        for _ in range(150):
            loop.tick((0.45, 0.55))
        out.append(loop.record_to(loop.stop_recording(), base / name))
    return out


def _digest(folder):
    return {p.relative_to(folder): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_replay_reproduces_a_console_recording_and_says_by_how_much(recordings, tmp_path, capsys):
    rec = recordings[0]
    assert main(["replay", str(rec / "local"), str(rec / "remote"), "--out", str(tmp_path / "re")]) == EXIT_OK
    text = capsys.readouterr().out
    assert "largest joint difference" in text
    diff = json.loads((tmp_path / "re" / "local" / "summary.json").read_text())["max_joint_difference"]
    assert diff <= 1e-9


@pytest.mark.parametrize("command", ["replay", "report"])
@pytest.mark.parametrize("where", ["the recording", "the local record", "inside the remote record"])
def test_an_out_that_overlaps_a_record_is_refused_and_the_record_kept(recordings, tmp_path, capsys, command, where):
    rec = _copy(recordings[0], tmp_path / "rec")
    before = _digest(rec)
    out = {"the recording": rec, "the local record": rec / "local", "inside the remote record": rec / "remote" / "x"}
    code = main([command, str(rec / "local"), str(rec / "remote"), "--out", str(out[where])])
    assert code == EXIT_USAGE
    assert "overlaps the record" in capsys.readouterr().err
    assert _digest(rec) == before


@pytest.mark.parametrize("command", ["replay", "report"])
def test_records_of_two_runs_are_not_merged(recordings, tmp_path, capsys, command):
    first, second = recordings
    code = main([command, str(first / "local"), str(second / "remote"), "--out", str(tmp_path / "out")])
    assert code == EXIT_USAGE
    assert "are not one run: run ids" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("damage, match", [
    (lambda f: (f / "summary.json").unlink(), "not a node record: no summary.json"),
    (lambda f: (f / "summary.json").write_text("{not json"), "summary.json: not valid JSON"),
    (lambda f: (f / "summary.json").write_text("[1, 2]"), "not a node summary"),
    (lambda f: (f / "trajectory.parquet").write_bytes((f / "trajectory.parquet").read_bytes()[:200]),
     "trajectory.parquet: not a readable parquet file"),
    (lambda f: (f / "trajectory.parquet").write_bytes(b"garbage" * 100), "not a readable parquet file"),
    (lambda f: pq.write_table(pa.table({"t": [0.0]}), f / "trajectory.parquet"), "not a node trajectory"),
])
def test_a_folder_that_is_not_a_record_is_named(recordings, tmp_path, capsys, damage, match):
    rec = _copy(recordings[0], tmp_path / "rec")
    damage(rec / "remote")
    assert main(["replay", str(rec / "local"), str(rec / "remote"), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert match in err and "remote" in err
    assert main(["report", str(tmp_path / "nowhere"), str(rec / "remote"), "--out", str(tmp_path / "o")]) \
        == EXIT_USAGE
    assert "not a folder" in capsys.readouterr().err


@pytest.mark.parametrize("value", [1e-3, float("nan")])
def test_a_replay_that_does_not_reproduce_fails_with_its_difference(recordings, tmp_path, capsys, value):
    rec = _copy(recordings[0], tmp_path / "rec")
    path = rec / "remote" / "trajectory.parquet"
    table = pq.read_table(path)
    cols = {c: table.column(c).to_numpy().copy() for c in table.column_names}
    cols["remote_q2"][100] += value  # one tick of one joint no longer what the law gives
    pq.write_table(pa.table(cols).replace_schema_metadata(table.schema.metadata), path)
    code = main(["replay", str(rec / "local"), str(rec / "remote"), "--out", str(tmp_path / "out")])
    assert code == EXIT_REPLAY_DIFFERS
    captured = capsys.readouterr()
    assert "above --tolerance 1e-09" in captured.err
    assert ("q2 at t = 0.1 s" in captured.out) if value == value else "non-finite" in captured.out


def _node(*args, **kwargs):
    code = "import sys; from bilateral.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, "node", *args, "--uncertified"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


@pytest.mark.parametrize("extra, match", [
    (["--rate", "50"], "needs h lambda <= 2 for the held damping torque not to diverge: at least 722 Hz"),
    (["--rate", "5"], "at least 722 Hz"),
    (["--rate", "1e9"], "--rate 1000000000.0: expected ticks per second in [1, 10000]"),
    (["--duration", "28800"], "the record of 28,800,001 ticks would take"),
    (["--bind", "no-such-host.invalid:9001"], "the host cannot be resolved"),
])
def test_a_node_refuses_what_it_cannot_run_before_it_moves(tmp_path, capsys, monkeypatch, extra, match):
    key = keygen(tmp_path / "k")
    monkeypatch.setenv("BILATERAL_MAX_MEMORY", "2")  # 8 h at 1 kHz: ~9 GB of record
    argv = ["node", "local", "paper-s1", "--uncertified", "--bind", "127.0.0.1:0", "--peer", "127.0.0.1:9", "--key",
            str(key), "--out", str(tmp_path / "out"), "--handshake-timeout", "0.2", *extra]
    t0 = time.monotonic()
    assert main(argv) == EXIT_USAGE
    assert match in capsys.readouterr().err
    assert time.monotonic() - t0 < 30 and not (tmp_path / "out").exists()


def test_a_node_started_twice_on_one_port_says_so(tmp_path, capsys):
    import socket

    key = keygen(tmp_path / "k")
    used = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    used.bind(("127.0.0.1", 0))
    port = used.getsockname()[1]
    try:
        assert main(["node", "local", "paper-s1", "--uncertified", "--bind", f"127.0.0.1:{port}", "--peer",
                     "127.0.0.1:9", "--key", str(key), "--out", str(tmp_path / "out")]) == EXIT_USAGE
    finally:
        used.close()
    assert "cannot bind: Address already in use (another node or program uses it" in capsys.readouterr().err


def test_no_peer_is_a_link_failure_with_its_own_exit_code(tmp_path, capsys):
    key = keygen(tmp_path / "k")
    port, peer = free_udp_ports(2)
    assert main(["node", "local", "paper-s1", "--uncertified", "--bind", f"127.0.0.1:{port}", "--peer",
                 f"127.0.0.1:{peer}", "--key", str(key), "--out", str(tmp_path / "out"), "--handshake-timeout",
                 "0.5"]) == EXIT_LINK
    assert "no answer from the remote node" in capsys.readouterr().err


def test_nothing_moves_unless_the_sampled_loop_is_certified_at_the_nodes_rate(tmp_path, capsys):
    # paper-s1's gains are certified for the continuous controller, not for the loop a node runs at
    # 1 kHz ((ZOH) remote: h lambda = 1.44): refused before the handshake, the ways out named
    key = keygen(tmp_path / "k")
    port, peer = free_udp_ports(2)
    argv = ["node", "local", "paper-s1", "--bind", f"127.0.0.1:{port}", "--peer", f"127.0.0.1:{peer}", "--key",
            str(key), "--out", str(tmp_path / "out"), "--handshake-timeout", "0.5"]
    assert main(argv) == EXIT_NOT_CERTIFIED
    err = capsys.readouterr().err
    assert "paper-s1 at --rate 1000: the sampled loop is not certified" in err and "(ZOH) remote" in err
    assert "bilateral tune paper-s1 --rate 1000" in err and "--uncertified" in err
    assert not (tmp_path / "out").exists()
    # with --uncertified it goes on to the handshake (here: no peer, the link's exit code)
    assert main([*argv, "--uncertified"]) == EXIT_LINK
    # a scenario certified at that rate needs no flag
    assert main(["node", "local", "panda-wall-lan", *argv[3:]]) == EXIT_LINK


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_handshake_stops_the_node_at_once(tmp_path, sig):
    key = keygen(tmp_path / "k")
    port, peer = free_udp_ports(2)
    p = _node("remote", "paper-s1", "--bind", f"127.0.0.1:{port}", "--peer", f"127.0.0.1:{peer}", "--key", str(key),
              "--out", str(tmp_path / "out"))
    wait_until_bound(port)  # it listens: the handshake has begun
    time.sleep(0.3)
    t0 = time.monotonic()
    p.send_signal(sig)
    _, err = p.communicate(timeout=20)
    assert p.returncode == EXIT_INTERRUPTED, err
    assert time.monotonic() - t0 < 2.0 and "interrupted" in err
    assert not (tmp_path / "out").exists()


def test_summaries_of_console_recordings_carry_one_run_id(recordings):
    ids = [[json.loads((r / s / "summary.json").read_text())["run_id"] for s in ("local", "remote")]
           for r in recordings]
    assert ids[0][0] == ids[0][1] and ids[1][0] == ids[1][1] and ids[0][0] != ids[1][0]
    assert all(isinstance(i, str) and len(i) == 32 for pair in ids for i in pair)
    assert np.isfinite(json.loads((recordings[0] / "local" / "summary.json").read_text())["t_final"])


def test_a_refused_bind_leaves_the_signal_handlers_as_they_were(tmp_path):
    import socket

    from bilateral.live.link import BindError
    from bilateral.live.node import NodeConfig, run_node

    used = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    used.bind(("127.0.0.1", 0))
    before = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    try:
        cfg = NodeConfig("local", used.getsockname(), ("127.0.0.1", 9), bytes(32), tmp_path / "out", realtime=False,
                         uncertified=True)
        with pytest.raises(BindError):
            run_node(load_scenario("paper-s1"), cfg)
    finally:
        used.close()
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
