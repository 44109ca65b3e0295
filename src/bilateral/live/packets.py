"""The packets the two sides of a live run exchange: a versioned, fixed-layout binary format
authenticated with HMAC-SHA256 under a shared key, with a replay window on the sequence
number.

Layout (network byte order, 128 bytes)::

    offset size  field
    0      4     magic b"BLTP"
    4      1     version (3)
    5      1     sender side (0 local, 1 remote)
    6      1     task dimension z (2 or 3)
    7      1     kind (0 data, 1 hello, 2 ready, 3 start, 4 bye)
    8      8     sequence number (uint64, from 1, +1 per packet sent)
    16     8     send time [s] (float64: the sender's clock since the common start; a start
                 packet: the common start on the monotonic clock)
    24     16    run id (data and bye: the run's, derived from the handshake; hello, ready
                 and start: the local node's fresh hello id)
    data and bye:
    40     24    X [m] (3 float64; the unused axis 0)
    64     24    Xdot [m/s] (3 float64)
    88     8     energy_in [J] (float64): the sender's input energy into the coupling, which the
                 time-domain passivity approach's observer on the other side reads
                 (:mod:`bilateral.model.controllers.baselines`); every side sends it
    hello, ready and start (:mod:`bilateral.live.handshake`):
    40     16    challenge (ready and start: the remote node's challenge for this hello id)
    56     32    digest of the sender's resolved scenario (SHA-256)
    88     8     the sender's tick rate [Hz] (float64)
    96     32    HMAC-SHA256 of bytes 0..95 under the shared key

A receiver (:class:`PacketReceiver`) never raises on what the network delivers: each datagram
is accepted or rejected with a reason that is counted (``malformed``: wrong size, magic,
version, dimension or a non-finite number; ``forged``: the tag does not verify, which is also
what a wrong key gives; ``reflected``: the receiver's own side; ``wrong_run``: authentic but of
another run; ``handshake``: this run's own handshake packets arriving after it started;
``replayed``: a sequence number seen before; ``late``: older than the replay window, so it
cannot be told from a replay and is dropped unseen; ``stale``: authentic and new, but older
than the newest accepted, so not acted on). The tag is checked before any field is trusted.
The replay window is a 64-packet sliding bitmap as in IPsec's anti-replay service (RFC 4303,
sec. 3.4.3). A receiver built without a run id is the handshake's: it accepts authentic hello,
ready and start packets of any hello id, without a replay window (their freshness is the
challenge's, :mod:`bilateral.live.handshake`), and counts everything else as ``early``.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import secrets
import stat
import struct
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

__all__ = ["BYE", "DATA", "HANDSHAKE_KINDS", "HELLO", "KEY_BYTES", "PACKET_BYTES", "READY", "START", "Packet",
           "PacketReceiver", "encode", "keygen", "read_key"]

MAGIC = b"BLTP"
VERSION = 3  # 2: energy_in added; 3: the handshake's challenge, scenario digest and rate
LOCAL, REMOTE = 0, 1
KEY_BYTES = 32
_HEADER = struct.Struct("!4sBBBBQd16s")
_SIGNAL = struct.Struct("!3d3dd")
_HANDSHAKE = struct.Struct("!16s32sd")
_BODY_BYTES = _HEADER.size + _SIGNAL.size
DATA, HELLO, READY, START, BYE = range(5)  # packet kinds: the signal, then the start handshake and the stop
HANDSHAKE_KINDS = (HELLO, READY, START)
NO_CHALLENGE = bytes(16)
NO_DIGEST = bytes(32)
SEND_TIME_OFFSET = 16  # bytes: where the send time sits (read by the network emulator)
TAG_BYTES = 32
PACKET_BYTES = _BODY_BYTES + TAG_BYTES
REPLAY_WINDOW = 64
REJECTIONS = ("malformed", "forged", "reflected", "wrong_run", "handshake", "early", "replayed", "late", "stale")


@dataclass(frozen=True)
class Packet:
    """One side's signal at one tick: ``X`` [m] and ``Xdot`` [m/s] (``z`` entries used), its
    ``send_time`` [s] on the sender's clock since the run's common start, its sequence number,
    the sender's side (0 local, 1 remote) and its input energy ``energy_in`` [J]. A handshake
    packet (hello, ready, start) carries instead the remote's ``challenge`` (16 bytes), the
    sender's scenario ``digest`` (32 bytes) and its tick ``rate`` [Hz]; its ``X`` and ``Xdot``
    are zeros of the task dimension."""

    seq: int
    send_time: float
    side: int
    run_id: bytes
    X: tuple[float, ...]
    Xdot: tuple[float, ...]
    kind: int = DATA
    energy_in: float = 0.0
    challenge: bytes = NO_CHALLENGE
    digest: bytes = NO_DIGEST
    rate: float = 0.0


def encode(packet: Packet, key: bytes) -> bytes:
    """The authenticated datagram of ``packet`` under ``key``."""
    z = len(packet.X)
    if z not in (2, 3) or len(packet.Xdot) != z:
        raise ValueError(f"a packet carries 2 or 3 task coordinates and as many rates, got {z} and "
                         f"{len(packet.Xdot)}")
    if len(packet.run_id) != 16:
        raise ValueError(f"run id: expected 16 bytes, got {len(packet.run_id)}")
    header = _HEADER.pack(MAGIC, VERSION, packet.side, z, packet.kind, packet.seq, packet.send_time, packet.run_id)
    if packet.kind in HANDSHAKE_KINDS:
        if len(packet.challenge) != 16 or len(packet.digest) != 32:
            raise ValueError(f"challenge and digest: expected 16 and 32 bytes, got {len(packet.challenge)} and "
                             f"{len(packet.digest)}")
        body = header + _HANDSHAKE.pack(packet.challenge, packet.digest, float(packet.rate))
    else:
        pad = (0.0,) * (3 - z)
        body = header + _SIGNAL.pack(*packet.X, *pad, *packet.Xdot, *pad, float(packet.energy_in))
    return body + hmac.new(key, body, hashlib.sha256).digest()


class PacketReceiver:
    """Accepts the peer's packets for one side of one run; :attr:`counts` holds the accepted
    and every rejection by reason (see the module docstring). ``run_id`` None: the handshake's
    receiver (authentic hello, ready and start packets of any hello id, no replay window);
    otherwise the run's, which also recognises the run's own late handshake packets by its
    ``hello_id``. Not thread-safe: one receive loop owns it."""

    def __init__(self, key: bytes, own_side: int, run_id: bytes | None, hello_id: bytes | None = None) -> None:
        self._key = key
        self._own_side = own_side
        self.run_id = run_id
        self.hello_id = hello_id
        self._highest = 0  # highest authentic sequence number seen
        self._window = 0  # bit k: sequence number highest - k seen
        self._newest_accepted = 0
        self.counts: Counter[str] = Counter()

    def _reject(self, reason: str) -> None:
        self.counts[reason] += 1

    def accept(self, data: bytes) -> Packet | None:
        """The packet in ``data`` if it is authentic, from the peer, of this run, not seen
        before and newer than every packet accepted so far (the handshake's receiver: an
        authentic handshake packet from the peer); None (and the reason counted) otherwise."""
        if len(data) != PACKET_BYTES:
            self._reject("malformed")
            return None
        body, tag = data[:_BODY_BYTES], data[_BODY_BYTES:]
        if not hmac.compare_digest(hmac.new(self._key, body, hashlib.sha256).digest(), tag):
            self._reject("forged")
            return None
        magic, version, side, z, kind, seq, send_time, run_id = _HEADER.unpack_from(body)
        if magic != MAGIC or version != VERSION or z not in (2, 3) or side not in (LOCAL, REMOTE) or seq < 1 \
                or kind > BYE or not math.isfinite(send_time):
            self._reject("malformed")
            return None
        handshake = kind in HANDSHAKE_KINDS
        if handshake:
            challenge, digest, rate = _HANDSHAKE.unpack_from(body, _HEADER.size)
            values: tuple = (0.0,) * 7
            if not math.isfinite(rate):
                self._reject("malformed")
                return None
        else:
            challenge, digest, rate = NO_CHALLENGE, NO_DIGEST, 0.0
            values = _SIGNAL.unpack_from(body, _HEADER.size)
            if not all(math.isfinite(v) for v in values):
                self._reject("malformed")
                return None
        if side == self._own_side:
            self._reject("reflected")
            return None
        packet = Packet(seq, send_time, side, run_id, tuple(values[:z]), tuple(values[3:3 + z]), kind, values[6],
                        challenge, digest, rate)
        if self.run_id is None:  # the handshake's receiver
            if not handshake:
                self._reject("early")
                return None
            self.counts["accepted"] += 1
            return packet
        if run_id != self.run_id:
            self._reject("handshake" if handshake and run_id == self.hello_id else "wrong_run")
            return None
        seen = self._mark(seq)
        if seen is not None:
            self._reject(seen)
            return None
        if seq < self._newest_accepted:
            self._reject("stale")
            return None
        self._newest_accepted = seq
        self.counts["accepted"] += 1
        return packet

    def _mark(self, seq: int) -> str | None:
        """Record ``seq`` in the replay window; the reason to drop it (``replayed``: seen;
        ``late``: older than the window) or None."""
        if seq > self._highest:
            shift = seq - self._highest
            self._window = ((self._window << shift) | 1) & ((1 << REPLAY_WINDOW) - 1) if shift < REPLAY_WINDOW else 1
            self._highest = seq
            return None
        age = self._highest - seq
        if age >= REPLAY_WINDOW:
            return "late"
        if self._window >> age & 1:
            return "replayed"
        self._window |= 1 << age
        return None


def keygen(path: str | Path) -> Path:
    """Write a new random key of :data:`KEY_BYTES` bytes (hex, one line) to ``path``, readable
    and writable by its owner only; refuses to overwrite an existing file."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(secrets.token_hex(KEY_BYTES) + "\n")
    return path


def read_key(path: str | Path) -> bytes:
    """The key in ``path`` (written by :func:`keygen`). Raises ValueError naming the file when
    it is readable by others than its owner or is not a key."""
    path = Path(path)
    mode = path.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ValueError(f"{path}: the key file is accessible to others (mode {stat.filemode(mode)}); expected "
                         f"owner-only access (chmod 600 {path})")
    text = path.read_text().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ValueError(f"{path}: expected a key of {KEY_BYTES} bytes in hex (bilateral keygen writes one)") from None
    if len(key) < KEY_BYTES:
        raise ValueError(f"{path}: the key has {len(key)} bytes; expected at least {KEY_BYTES}")
    return key
