"""The network emulator of a live run: a UDP relay between the two nodes that gives each packet
the fate of the seeded link model of :mod:`bilateral.model.network` (delay, jitter, loss,
duplication, reordering), in both directions. The kernel's ``netem`` queueing discipline is not
available on every machine, and teleoperation test beds use an application relay anyway.
"""

from __future__ import annotations

import heapq
import math
import selectors
import socket
import struct
import threading
import time

from bilateral.live.packets import BYE, DATA, MAGIC, PACKET_BYTES, SEND_TIME_OFFSET, START
from bilateral.model.network import (
    BACKWARD_SEED_OFFSET,
    Bernoulli,
    GilbertElliott,
    LinkEmulator,
    LinkModel,
    NetworkDelay,
)

__all__ = ["Bernoulli", "GilbertElliott", "LinkEmulator", "LinkModel", "NetworkDelay", "UdpRelay", "free_udp_ports",
           "parse_address"]


def free_udp_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """``count`` UDP ports free on ``host`` now (bound together, then released; for tests and
    benchmarks that start nodes)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for s in socks:
            s.bind((host, 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def free_loopback_host(port: int) -> str:
    """A loopback address 127.0.0.x (x from 40) on which nobody listens on TCP ``port`` now (for
    tests and benchmarks that start a robot simulator on its own address: franky-sim serves the
    libfranka protocol on 1337 and 1338)."""
    for last in range(40, 250):
        host = f"127.0.0.{last}"
        with socket.socket() as s:
            if s.connect_ex((host, port)) != 0:
                return host
    raise RuntimeError(f"no loopback address 127.0.0.40-249 is free on TCP port {port}")


def parse_address(text: str) -> tuple[str, int]:
    """``"HOST:PORT"`` as a socket address; ValueError naming the text otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r}: expected HOST:PORT, e.g. 127.0.0.1:9001")
    return host.strip("[]"), int(port)


class UdpRelay:
    """The emulator between the two nodes: the local node sends to ``bind_local``, the relay
    forwards to ``remote`` through ``forward`` (local -> remote) from its ``bind_remote``
    socket, and back the same way through ``backward``. The delay profile is evaluated at the
    packet's send time on the run's clock, read from the packet's plain header
    (:mod:`bilateral.live.packets`, no key needed: the relay verifies nothing and trusts the
    header for timing only). Once it has seen a start packet go by (whose send time is the
    common start on the monotonic clock, shared by the processes of one host), a data packet
    leaves at ``start + send time + d + jitter``: the delay counts from the moment the packet
    was sent, so the hop to the relay and the relay's own wake-ups are inside it, not added to
    it (never earlier than its arrival). Before that, and for a datagram without the layout,
    the delay counts from the arrival at the relay."""

    def __init__(self, local: tuple[str, int], remote: tuple[str, int], bind_local: tuple[str, int],
                 bind_remote: tuple[str, int], forward: LinkModel, backward: LinkModel, seed: int = 0) -> None:
        self.local, self.remote = local, remote
        self.sock_local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock_remote = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock_local.bind(bind_local)
            self.sock_remote.bind(bind_remote)
        except OSError:
            self.sock_local.close()
            self.sock_remote.close()
            raise
        for s in (self.sock_local, self.sock_remote):
            s.setblocking(False)
        self.forward = LinkEmulator(forward, seed)
        self.backward = LinkEmulator(backward, seed + BACKWARD_SEED_OFFSET)
        self._queue: list[tuple[float, int, socket.socket, tuple[str, int], bytes]] = []
        self._order = 0
        self._common_start: float | None = None  # the run's start on the relay's clock, from a start packet
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.t0 = time.monotonic()

    @property
    def addresses(self) -> tuple[tuple[str, int], tuple[str, int]]:
        """The bound ``(bind_local, bind_remote)`` addresses (ports resolved when 0 was asked)."""
        return self.sock_local.getsockname(), self.sock_remote.getsockname()

    def _schedule(self, link: LinkEmulator, now: float, out: socket.socket, dest: tuple[str, int], data: bytes):
        """Queue ``data``, arrived at ``now`` [s on the relay's clock], for its deliveries."""
        clock, origin = now, now  # the profile's time of the packet and where its delay counts from
        in_order = False  # a run's signal keeps the FIFO order; handshakes and foreign datagrams are timed apart
        if len(data) == PACKET_BYTES and data[:4] == MAGIC:
            sent = struct.unpack_from("!d", data, SEND_TIME_OFFSET)[0]
            kind = data[7]
            if kind == START and math.isfinite(sent) and abs(sent - self.t0 - now) < 60.0:
                start = sent - self.t0
                if self._common_start is None or abs(start - self._common_start) > 1e-6:
                    # a new run through this relay: its send times start again from 0
                    self._common_start = start
                    self.forward.restart_order()
                    self.backward.restart_order()
            if kind in (DATA, BYE) and math.isfinite(sent):
                clock = sent
                if self._common_start is None:
                    in_order = True  # no start seen: the delay counts from the arrival
                elif -1.0 < now - (self._common_start + sent) < 60.0:
                    origin, in_order = self._common_start + sent, True
                # else: a packet of an earlier run (its send time on another start): timed by its arrival
            elif math.isfinite(sent):
                clock = sent
        for at in link.deliveries(clock, in_order):
            heapq.heappush(self._queue, (max(now, origin + (at - clock)), self._order, out, dest, data))
            self._order += 1

    def run(self, duration: float | None = None) -> None:
        """Relay until :meth:`stop` (or ``duration`` [s])."""
        sel = selectors.DefaultSelector()
        sel.register(self.sock_local, selectors.EVENT_READ, "forward")
        sel.register(self.sock_remote, selectors.EVENT_READ, "backward")
        end = math.inf if duration is None else self.t0 + duration
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= end:
                    break
                while self._queue and self._queue[0][0] <= now - self.t0:
                    _, _, out, dest, data = heapq.heappop(self._queue)
                    try:
                        out.sendto(data, dest)
                    except OSError:
                        self.forward.counts["send_errors"] += 1
                wait = 0.05 if not self._queue else max(0.0, self._queue[0][0] - (time.monotonic() - self.t0))
                for key, _ in sel.select(timeout=min(wait, 0.05)):
                    sock = key.fileobj
                    while True:
                        try:
                            data, _ = sock.recvfrom(65536)  # type: ignore[union-attr]
                        except (BlockingIOError, InterruptedError):
                            break
                        except OSError:
                            break
                        t = time.monotonic() - self.t0
                        if key.data == "forward":
                            self._schedule(self.forward, t, self.sock_remote, self.remote, data)
                        else:
                            self._schedule(self.backward, t, self.sock_local, self.local, data)
        finally:
            sel.close()

    def start(self) -> UdpRelay:
        """Run in a background thread."""
        self._thread = threading.Thread(target=self.run, name="bilateral-netem", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.sock_local.close()
        self.sock_remote.close()
