"""The start of a live run: a fresh handshake between the local and the remote side, under the
shared key, that no recording of an earlier run can play back.

1. The local side draws a **hello id** ``h`` (16 random bytes) and sends ``hello(h, D_l, r_l)``
   every :data:`HANDSHAKE_PERIOD`: ``D`` is the SHA-256 digest of the sender's resolved scenario
   (:func:`scenario_digest`), ``r`` its tick rate [Hz].
2. The remote side answers each authentic hello with ``ready(h, c, D_r, r_r)``, its
   **challenge** ``c = HMAC(s, h)`` (16 bytes) under a secret ``s`` it drew when it started. It
   stores nothing per hello, so a flood of replayed hellos costs it one answer each and cannot
   displace a genuine one; a replayed hello only earns a ready nobody can answer.
3. The local side takes the ready that carries its own ``h`` (an earlier run's ready carries
   another), refuses a peer whose digest or rate differs from its own (:class:`LinkError`,
   naming what differs), chooses the common start ``t0 = now + lead`` on the monotonic clock
   (``lead`` = :data:`START_LEAD` plus the scenario's largest forward delay, so that the start
   packet reaches the remote side before ``t0``) and sends ``start(h, c, D_l, r_l, t0)`` until
   ``t0``.
4. The remote side starts on a start packet whose challenge is its own for that ``h``, whose
   digest and rate are its own, and whose ``t0`` lies in the future by at most the same lead
   (plus :data:`START_SLACK`).

Both sides then use the **run id** ``HMAC(key, "bilateral run" | h | c)`` (16 bytes) for every
data and bye packet: bound to this exchange, unknown to anyone without the key, never an
earlier run's. Each side's receiver gets a fresh replay window at the start.

A side that gets no answer within ``timeout`` raises :class:`LinkError` saying what did arrive:
nothing, packets that failed authentication (another key on the other side), or a peer with
another scenario or rate. ``stop()`` returning true (SIGINT, SIGTERM) ends the wait with
:class:`KeyboardInterrupt`.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass

import tomli_w

from bilateral.analysis.stability import certified_delay
from bilateral.config.scenario import scenario_to_dict
from bilateral.live import packets as pk
from bilateral.live.link import LinkError, PeerLink

__all__ = ["HANDSHAKE_PERIOD", "START_LEAD", "START_SLACK", "Started", "handshake", "run_id_of", "scenario_digest",
           "start_lead"]

#: seconds between the start packet and the common start, beyond the largest forward delay
START_LEAD = 0.5
#: how much later than the lead a start time may lie [s] (the two sides' clocks read apart)
START_SLACK = 0.25
#: seconds between handshake packets
HANDSHAKE_PERIOD = 0.05


@dataclass(frozen=True)
class Started:
    """A handshake's outcome: the common start on the monotonic clock [s], the run id and the
    hello id it was derived from."""

    start: float
    run_id: bytes
    hello_id: bytes


def scenario_digest(sc) -> bytes:
    """SHA-256 of the resolved scenario as written to a record (every default filled in): two
    sides agree on it only if they run the same robots, gains, channels, operator and name."""
    return hashlib.sha256(tomli_w.dumps(scenario_to_dict(sc)).encode()).digest()


def start_lead(sc) -> float:
    """The lead [s] of the common start over the start packet: :data:`START_LEAD` plus the
    largest forward delay the scenario's certificate takes (the start packet travels it)."""
    return START_LEAD + certified_delay(sc.forward, sc.duration).maximum


def run_id_of(key: bytes, hello_id: bytes, challenge: bytes) -> bytes:
    """The run id of the exchange ``(hello_id, challenge)`` under ``key``."""
    return hmac.new(key, b"bilateral run" + hello_id + challenge, hashlib.sha256).digest()[:16]


def _challenge(secret: bytes, hello_id: bytes) -> bytes:
    return hmac.new(secret, hello_id, hashlib.sha256).digest()[:16]


def _mismatch(p: pk.Packet, digest: bytes, rate: float) -> str:
    """What differs between the peer's handshake packet and this side ("" if nothing)."""
    what = []
    if p.digest != digest:
        what.append("another scenario (its resolved scenario's digest differs: the robots, gains, channels or name "
                    "are not the same; run both with the same file)")
    if p.rate != rate:
        what.append(f"another tick rate ({p.rate:g} Hz against {rate:g} Hz here; give both the same --rate)")
    return "; ".join(what)


def _no_answer(link: PeerLink, which: str, timeout: float, mismatch: str, late_starts: int) -> LinkError:
    peer = "remote" if which == "local" else "local"
    address = f"{link.settings.peer[0]}:{link.settings.peer[1]}"
    counts = link.rx.counts
    if mismatch:
        return LinkError(f"the {peer} node at {address} answered but runs {mismatch}")
    if counts["forged"]:
        return LinkError(f"{counts['forged']} packet(s) arrived from {address} within {timeout:g} s but none verified "
                         "under this key: the other node was given another --key file")
    if late_starts:
        return LinkError(f"{late_starts} start packet(s) arrived after the start time they carried: the one-way delay "
                         "is longer than the scenario's largest forward delay allows, or the two nodes' clocks differ "
                         "(the start is on the monotonic clock, which only the processes of one host and its network "
                         f"namespaces share); no run within {timeout:g} s")
    return LinkError(f"no answer from the {peer} node at {address} within {timeout:g} s (is it running, with this "
                     "address as its --peer, through the emulator if there is one, and the same --key file? a node "
                     "does not answer packets under another key; its own message then says so)")


def handshake(link: PeerLink, sc, rate: float, timeout: float, stop: Callable[[], bool] = lambda: False) -> Started:
    """Run the handshake of ``link``'s side (module docstring) for scenario ``sc`` at ``rate``
    [Hz]; returns when the run may start (the local side: at the common start, having sent its
    start packets until then). Raises :class:`LinkError` (no answer, a wrong key, a mismatched
    peer) or KeyboardInterrupt (``stop()``)."""
    digest = scenario_digest(sc)
    lead = start_lead(sc)
    deadline = time.monotonic() + timeout
    if link.settings.which == "local":
        return _local(link, digest, rate, lead, deadline, timeout, stop)
    return _remote(link, digest, rate, lead, deadline, timeout, stop)


def _local(link: PeerLink, digest: bytes, rate: float, lead: float, deadline: float, timeout: float,
           stop: Callable[[], bool]) -> Started:
    hello_id = secrets.token_bytes(16)
    next_send = 0.0
    while (now := time.monotonic()) < deadline:
        if stop():
            raise KeyboardInterrupt
        for p in link.pending():
            if p.kind != pk.READY or p.run_id != hello_id:
                continue  # an earlier run's answer, or not an answer
            if why := _mismatch(p, digest, rate):
                raise _no_answer(link, "local", timeout, why, 0)
            return _start(link, hello_id, p.challenge, digest, rate, now + lead, stop)
        if now >= next_send:
            next_send = now + HANDSHAKE_PERIOD
            link.send(pk.HELLO, now, run_id=hello_id, digest=digest, rate=rate)
        time.sleep(0.002)
    raise _no_answer(link, "local", timeout, "", 0)


def _start(link: PeerLink, hello_id: bytes, challenge: bytes, digest: bytes, rate: float, start: float,
           stop: Callable[[], bool]) -> Started:
    """Send the start packet every period until the common start."""
    while time.monotonic() < start - HANDSHAKE_PERIOD:
        if stop():
            raise KeyboardInterrupt
        link.send(pk.START, start, run_id=hello_id, challenge=challenge, digest=digest, rate=rate)
        time.sleep(HANDSHAKE_PERIOD)
    link.send(pk.START, start, run_id=hello_id, challenge=challenge, digest=digest, rate=rate)
    return Started(start, run_id_of(link.settings.key, hello_id, challenge), hello_id)


def _remote(link: PeerLink, digest: bytes, rate: float, lead: float, deadline: float, timeout: float,
            stop: Callable[[], bool]) -> Started:
    secret = secrets.token_bytes(32)  # this process's: no earlier run's start carries its challenges
    mismatch = ""
    late_starts = 0
    while (now := time.monotonic()) < deadline:
        if stop():
            raise KeyboardInterrupt
        for p in link.pending():
            challenge = _challenge(secret, p.run_id)
            if p.kind == pk.HELLO:
                # answered whatever it carries: a genuine local side with another scenario learns so
                mismatch = _mismatch(p, digest, rate) or mismatch
                link.send(pk.READY, now, run_id=p.run_id, challenge=challenge, digest=digest, rate=rate)
            elif p.kind == pk.START and hmac.compare_digest(p.challenge, challenge):
                if _mismatch(p, digest, rate):
                    link.rx.counts["mismatched_start"] += 1
                elif not now < p.send_time <= now + lead + START_SLACK:
                    late_starts += p.send_time <= now
                    link.rx.counts["start_out_of_time"] += 1
                else:
                    return Started(p.send_time, run_id_of(link.settings.key, p.run_id, challenge), p.run_id)
            elif p.kind == pk.START:
                link.rx.counts["unchallenged_start"] += 1  # a start this process never asked for: a replay
        time.sleep(0.002)
    raise _no_answer(link, "remote", timeout, mismatch, late_starts)
