"""Packets of the live run (:mod:`bilateral.live.packets`): round trip, authentication, the
replay window, and a decoder that rejects (and counts) anything else without raising."""

from __future__ import annotations

import os
import stat

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.live.packets import (
    KEY_BYTES,
    LOCAL,
    PACKET_BYTES,
    REMOTE,
    Packet,
    PacketReceiver,
    encode,
    keygen,
    read_key,
)

KEY = bytes(range(32))
RUN = b"r" * 16


def _packet(seq, side=LOCAL, X=(0.1, -0.2), Xdot=(0.0, 1.5), t=0.001, run=RUN):
    return Packet(seq, t * seq, side, run, X, Xdot)


def test_round_trip_is_exact():
    rx = PacketReceiver(KEY, REMOTE, RUN)
    p = _packet(1, X=(0.5527054293945088, 0.5089323426232368, -1e-300), Xdot=(1e300, -0.0, 3.0))
    data = encode(p, KEY)
    assert len(data) == PACKET_BYTES == 128
    assert rx.accept(data) == p
    assert rx.counts == {"accepted": 1}


@pytest.mark.parametrize("name, make, reason", [
    ("wrong key", lambda: encode(_packet(1), bytes(32)), "forged"),
    ("bit flip", lambda: bytes([encode(_packet(1), KEY)[0] ^ 1]) + encode(_packet(1), KEY)[1:], "forged"),
    ("flipped tag", lambda: encode(_packet(1), KEY)[:-1] + bytes([encode(_packet(1), KEY)[-1] ^ 0x80]), "forged"),
    ("truncated", lambda: encode(_packet(1), KEY)[:-1], "malformed"),
    ("oversized", lambda: encode(_packet(1), KEY) + b"\0", "malformed"),
    ("empty", lambda: b"", "malformed"),
    ("reflected", lambda: encode(_packet(1, side=REMOTE), KEY), "reflected"),
    ("another run", lambda: encode(_packet(1, run=b"x" * 16), KEY), "wrong_run"),
    ("non-finite", lambda: encode(_packet(1, X=(float("nan"), 0.0)), KEY), "malformed"),
])
def test_bad_packets_are_rejected_and_counted(name, make, reason):
    rx = PacketReceiver(KEY, REMOTE, RUN)
    assert rx.accept(make()) is None
    assert rx.counts == {reason: 1}, name


def test_replays_and_stale_packets_are_never_acted_on():
    rx = PacketReceiver(KEY, REMOTE, RUN)
    d = {s: encode(_packet(s), KEY) for s in range(1, 200)}
    assert rx.accept(d[5]) is not None
    assert rx.accept(d[5]) is None  # replayed
    assert rx.accept(d[3]) is None  # authentic, unseen, older than the newest: stale
    assert rx.accept(d[3]) is None  # and now a replay
    assert rx.accept(d[6]) is not None
    assert rx.accept(d[150]) is not None  # a jump beyond the window
    assert rx.accept(d[80]) is None  # older than the window: dropped unseen, counted as late
    assert rx.accept(d[150]) is None  # replayed
    assert rx.counts == {"accepted": 3, "replayed": 3, "stale": 1, "late": 1}


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=0, max_size=300))
def test_random_bytes_never_raise_and_are_rejected(data):
    rx = PacketReceiver(KEY, REMOTE, RUN)
    assert rx.accept(data) is None
    assert sum(rx.counts.values()) == 1 and "accepted" not in rx.counts


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(st.integers(0, PACKET_BYTES - 1), st.integers(1, 255))
def test_every_single_byte_corruption_is_caught(position, flip):
    data = bytearray(encode(_packet(7), KEY))
    data[position] ^= flip
    rx = PacketReceiver(KEY, REMOTE, RUN)
    assert rx.accept(bytes(data)) is None
    assert rx.counts == {"forged": 1}


def test_keygen_writes_an_owner_only_key_and_refuses_to_overwrite(tmp_path):
    path = keygen(tmp_path / "link.key")
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = read_key(path)
    assert len(key) == KEY_BYTES and key != read_key(keygen(tmp_path / "other.key"))
    with pytest.raises(FileExistsError):
        keygen(path)
    os.chmod(path, 0o644)
    with pytest.raises(ValueError, match="accessible to others"):
        read_key(path)
    bad = tmp_path / "bad.key"
    bad.write_text("not hex")
    os.chmod(bad, 0o600)
    with pytest.raises(ValueError, match="expected a key of 32 bytes in hex"):
        read_key(bad)


def test_the_keygen_command(tmp_path, capsys):
    from bilateral.cli import main

    assert main(["keygen", str(tmp_path / "k")]) == 0
    assert len(read_key(tmp_path / "k")) == KEY_BYTES
    assert main(["keygen", str(tmp_path / "k")]) == 64
    assert "is never overwritten" in capsys.readouterr().err
