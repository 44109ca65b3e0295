"""What a live side checks before it moves: that its tick rate suits the scenario's gains and
robots, and that its record fits in memory.

**The tick rate.** A node (or the console) is a digital controller: the torque of eq. (7) is
computed once per tick ``h = 1 / rate`` [s] and held. Its damping term ``-Sigma phi`` then acts
on the fastest damping mode, ``lambda = max eig(M^-1 Sigma)`` [1/s], as the map ``phi_{k+1} =
(1 - h lambda) phi_k``: for ``h lambda > 1`` the held damping torque overshoots and flips sign
from tick to tick (rings), for ``h lambda > 2`` it diverges. With ``lambda`` the largest over
both robots' sampled workspaces and initial configurations
(:func:`bilateral.sim.plan.fastest_modes`: the two sides of a pair run one rate), a rate with
``h lambda > 2`` is refused and one with ``h lambda > 1`` is run with a warning (the torque
rings in the part of the workspace where the mode is that fast: paper-s1's remote robot has
``lambda`` = 783 1/s at its initial configuration and 1442 1/s at its fastest, so 1 kHz runs
with the warning and the lowest rate accepted is 722 Hz). A simulated robot is also integrated
by RK4 over each tick with the torque held, and the wall's contact mode ``omega`` [rad/s] is
inside that integration: ``h omega`` must stay in RK4's stability interval
(``RK4_IMAG_LIMIT``). This is a necessary condition on the sampled loop, not a certificate of
it.

**The certificate.** A node then asks for Theorem 1's certificate of the loop it runs,
:func:`bilateral.analysis.stability.certify` with ``rate`` (``docs/sampled-loop.md``: the round trip
grows by the hold and the packet period, and each robot needs ``h lambda_k <= 1``). Nothing
moves unless it holds, or the user says otherwise (``bilateral node --uncertified``): the
record's ``summary.json`` keeps the certificate (``certificate``: rate, holds, the failing
conditions, the verdict) and whether the run was allowed without it.

**The record.** A node keeps every tick's row in memory (the loop never touches the disk); a
duration and rate whose record would exceed the memory limit (half the machine's memory, or
``BILATERAL_MAX_MEMORY`` GiB) are refused before the handshake, so the peer is never left alone
by a node that cannot run.
"""

from __future__ import annotations

import math

from bilateral.errors import NotCertifiedError, TickRateError
from bilateral.sim.budget import default_memory_limit
from bilateral.sim.plan import RK4_IMAG_LIMIT, fastest_modes

__all__ = ["MAX_RATE", "MIN_RATE", "NotCertifiedError", "TickRateError", "check_certified", "check_record_memory",
           "check_tick_rate", "minimum_rate"]

#: the range of tick rates a live side accepts [Hz]: above MAX_RATE a Python loop cannot hold its
#: deadlines; below MIN_RATE nothing is a real-time loop
MIN_RATE = 1.0
MAX_RATE = 10_000.0


def _damping_mode(sc) -> str:
    modes = fastest_modes(sc)
    return (f"the fastest damping mode, lambda = max eig(M^-1 Sigma) = {modes.damping_rate:.4g} 1/s "
            f"({modes.damping_robot} robot, over its workspace)")


def minimum_rate(sc, simulated: bool = True) -> tuple[float, str]:
    """The lowest tick rate [Hz] the scenario allows (module docstring) and why."""
    modes = fastest_modes(sc)
    need, why = 0.5 * modes.damping_rate, (f"{_damping_mode(sc)} needs h lambda <= 2 for the held damping torque "
                                           "not to diverge")
    if simulated and modes.contact_frequency > 0:
        contact = modes.contact_frequency / RK4_IMAG_LIMIT
        if contact > need:
            need, why = contact, (f"the wall's contact mode, omega = {modes.contact_frequency:.4g} rad/s, needs "
                                  f"h omega <= {RK4_IMAG_LIMIT:.3g} for the simulated robot's RK4 tick to be stable")
    return need, why


def check_tick_rate(sc, rate: float, simulated: bool = True, option: str = "--rate") -> list[str]:
    """Raise :class:`TickRateError` unless ``rate`` [Hz] is finite, within ``[MIN_RATE,
    MAX_RATE]`` and at least :func:`minimum_rate`; returns the warnings (``h lambda > 1``: the
    held damping torque rings)."""
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) \
            or not MIN_RATE <= rate <= MAX_RATE:
        raise TickRateError(f"{option} {rate!r}: expected ticks per second in [{MIN_RATE:g}, {MAX_RATE:g}]")
    need, why = minimum_rate(sc, simulated)
    if rate < need:
        raise TickRateError(f"{option} {rate:g}: {sc.name}: {why}: at least {math.ceil(need):g} Hz; raise {option} "
                            "or lower the damping gains sigma")
    lam = fastest_modes(sc).damping_rate
    if lam / rate > 1.0:
        return [f"{option} {rate:g}: {_damping_mode(sc)} gives h lambda = {lam / rate:.3g} > 1: the held damping "
                f"torque rings from tick to tick where the mode is that fast ({math.ceil(lam):g} Hz or more avoids "
                "it)"]
    return []


def check_record_memory(ticks: int, columns: int, duration: float, rate: float,
                        max_memory: int | None = None) -> int:
    """The bytes a record of ``ticks`` rows of ``columns`` float64 takes; raises
    :class:`TickRateError` above ``max_memory`` (default the memory limit)."""
    need = (ticks + 1) * columns * 8
    limit = default_memory_limit() if max_memory is None else max_memory
    if need > limit:
        raise TickRateError(f"--duration {duration:g} s at --rate {rate:g} Hz: the record of {ticks + 1:,} ticks would "
                            f"take {need / 2**30:.3g} GiB of memory, above the limit of {limit / 2**30:.3g} GiB: "
                            "shorten --duration (or raise BILATERAL_MAX_MEMORY)")
    return need


def check_certified(sc, rate: float, uncertified: bool = False, option: str = "--rate") -> dict:
    """The certificate of the sampled loop at ``rate`` [Hz] (:func:`bilateral.analysis.stability.certify`
    with ``rate``) as the record keeps it; raises :class:`NotCertifiedError` when it does not hold,
    unless ``uncertified`` (the user's ``--uncertified``, kept in the record)."""
    from bilateral.analysis.stability import certify

    cert = certify(sc, rate=rate)
    failing = [c.name for c in cert.conditions if c.required and not c.holds]
    if not cert.holds and not uncertified:
        raise NotCertifiedError(
            f"{sc.name} at {option} {rate:g}: the sampled loop is not certified: {cert.verdict}. "
            f"`bilateral stability {sc.name} --rate {rate:g}` shows each condition and `bilateral tune {sc.name} "
            f"--rate {rate:g}` gives gains that hold; --uncertified runs it anyway (the record says so)")
    return {"rate": float(rate), "holds": bool(cert.holds), "proof": bool(cert.proof), "failing": failing,
            "verdict": cert.verdict, "run_uncertified": bool(uncertified and not cert.holds)}
