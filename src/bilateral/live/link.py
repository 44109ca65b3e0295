"""A live side's link to its peer, written once for the nodes and the attached console: the UDP
socket, the authenticated sender and receivers (:mod:`bilateral.live.packets`), and, once the run
has started, the newest valid packet with its watchdog.

Each tick :meth:`PeerLink.poll` reads every pending datagram and keeps the newest valid data
packet. The link is **up** when both hold:

- a valid packet arrived within ``link_timeout`` [s] (a peer that stopped sending, or a network
  that stopped delivering);
- the newest packet is not older than ``max_age`` [s]: its age, ``(now - start) - send time``,
  is the delay the controller would see, and a position older than the delay the certificate
  covers (Theorem 1's ``d_max`` of this direction, plus one tick for the hold between arrival and
  use) is not acted on.

Down, :meth:`PeerLink.peer_position` is None: the side drops the coordination force and keeps its
damping and gravity compensation, and the link comes back up by itself when fresh packets
return. Before the first packet is due (the longest delay after the start) the peer holds its
initial position, as every signal does before ``t = 0`` offline.
"""

from __future__ import annotations

import math
import socket
from collections import Counter
from dataclasses import dataclass

import numpy as np

from bilateral.errors import BindError, LinkError
from bilateral.live import packets as pk

__all__ = ["BindError", "LinkError", "LinkSettings", "PeerLink"]


@dataclass(frozen=True)
class LinkSettings:
    """One end of a link: its side (``"local"`` or ``"remote"``), the address it binds, the
    peer's address, the shared key, the watchdog's ``link_timeout`` [s] and the largest packet
    age acted on, ``max_age`` [s]."""

    which: str
    bind: tuple[str, int]
    peer: tuple[str, int]
    key: bytes
    link_timeout: float = 0.1
    max_age: float = math.inf


class PeerLink:
    """The socket, sender and receivers of one side, and the watchdog of the run (see the module
    docstring). Binding raises :class:`LinkError` naming the address and the reason."""

    def __init__(self, settings: LinkSettings) -> None:
        self.settings = settings
        self.side = pk.LOCAL if settings.which == "local" else pk.REMOTE
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(settings.bind)
        except socket.gaierror as exc:
            self.sock.close()
            raise BindError(f"--bind {settings.bind[0]}:{settings.bind[1]}: the host cannot be resolved "
                            f"({exc.strerror}); expected an address of this machine, e.g. 127.0.0.1") from None
        except OSError as exc:
            self.sock.close()
            hint = (" (another node or program uses it: stop it or choose another port)"
                    if exc.errno == 98 else "")
            raise BindError(f"--bind {settings.bind[0]}:{settings.bind[1]}: cannot bind: {exc.strerror}{hint}") \
                from None
        self.sock.setblocking(False)
        self.run_id: bytes | None = None
        self.rx = pk.PacketReceiver(settings.key, self.side, None)  # the handshake's until begin()
        self.handshake_counts: Counter[str] = self.rx.counts
        self.seq = 0
        self.sent = 0
        # the run's watchdog (begin())
        self.t_start = math.nan
        self.newest: pk.Packet | None = None
        self.last_valid = math.nan
        self.up = False
        self.trips = 0
        self.too_old_ticks = 0
        self.age = math.nan
        self.peer_gone = False

    # -- sending and receiving --------------------------------------------------------------
    def send(self, kind: int, send_time: float, X=(0.0, 0.0), Xdot=(0.0, 0.0), energy_in: float = 0.0, *,
             run_id: bytes | None = None, challenge: bytes = pk.NO_CHALLENGE, digest: bytes = pk.NO_DIGEST,
             rate: float = 0.0) -> None:
        """Send one packet (``run_id`` None: the run's, after :meth:`begin`)."""
        rid = self.run_id if run_id is None else run_id
        assert rid is not None
        self.seq += 1
        data = pk.encode(pk.Packet(self.seq, send_time, self.side, rid, tuple(X), tuple(Xdot), kind, energy_in,
                                   challenge, digest, rate), self.settings.key)
        try:
            self.sock.sendto(data, self.settings.peer)
            self.sent += 1
        except OSError:
            self.rx.counts["send_errors"] += 1

    def pending(self) -> list[pk.Packet]:
        """Every valid packet waiting in the socket, oldest first."""
        out: list[pk.Packet] = []
        while True:
            try:
                data, _ = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                self.rx.counts["receive_errors"] += 1
                return out
            p = self.rx.accept(data)
            if p is not None:
                out.append(p)

    def close(self) -> None:
        self.sock.close()

    # -- the run ------------------------------------------------------------------------------
    def begin(self, run_id: bytes, hello_id: bytes, t_start: float, first_due: float) -> None:
        """The handshake is done: from now on packets are of ``run_id`` (a fresh receiver and
        replay window; the handshake's late packets, of ``hello_id``, are counted apart), the
        run starts at ``t_start`` and the first packet is due at ``first_due`` (monotonic
        clock [s])."""
        self.handshake_counts = self.rx.counts
        self.rx = pk.PacketReceiver(self.settings.key, self.side, run_id, hello_id)
        self.run_id = run_id
        self.t_start = t_start
        self.last_valid = first_due

    def poll(self, now: float) -> bool:
        """Read what arrived by ``now`` (monotonic clock [s]); returns whether the link is up
        (module docstring), counting a trip when it goes down and a too-old tick when the newest
        packet is older than ``max_age``."""
        for p in self.pending():
            if p.kind == pk.DATA and (self.newest is None or p.seq > self.newest.seq):
                self.newest = p
                self.last_valid = now
            elif p.kind == pk.BYE:
                self.peer_gone = True
        s = self.settings
        self.age = math.nan if self.newest is None else (now - self.t_start) - self.newest.send_time
        too_old = self.newest is not None and self.age > s.max_age
        self.too_old_ticks += too_old
        ok = now - self.last_valid <= s.link_timeout and not too_old
        if self.up and not ok:
            self.trips += 1
        self.up = ok
        return ok

    def peer_position(self, initial: np.ndarray) -> np.ndarray | None:
        """The position the step uses [m]: the newest packet's, the peer's ``initial`` one before
        the first, None when the link is down."""
        if not self.up:
            return None
        return initial if self.newest is None else np.array(self.newest.X)

    def peer_energy(self) -> float | None:
        """The peer's input energy [J] in the newest packet (None: nothing received)."""
        return None if self.newest is None else self.newest.energy_in

    def counts(self) -> dict:
        """Packets sent, received by outcome, and the handshake's, for a summary."""
        return {"sent": self.sent, "received": dict(self.rx.counts), "handshake": dict(self.handshake_counts)}
