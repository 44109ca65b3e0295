"""The sampled-loop certificate (docs/sampled-loop.md) against offline sampled-loop runs.

Random planar variations of paper-s1 (seeded: link masses, damping sigma, gain phi and the delay
offset scaled at random), each run through :func:`bilateral.live.pair.simulate_pair` (the two
live sides, ticking with the torque held, through the scenario's network) at 200, 500, 1000 and
2000 Hz, and certified with ``certify(sc, rate=...)``. A run is **bounded** when every recorded
position is finite, the end-effector speed stays below ``SPEED_LIMIT`` and the final
end-effector error is no larger than the initial one plus ``ERROR_GROWTH``; it is **calm** when,
besides, the end-effector speed stays below ``CALM_SPEED`` (the held damping does not ring: with
the torque limits the ringing stays bounded, so boundedness alone rarely separates the cases).
The table counts bounded and calm runs split by whether the sampled certificate holds (and by
the ZOH conditions alone).

The **V check** (docs/sampled-loop.md, "Validation: V along the sampled loop") runs the same kind
of variations in free motion (no operator force, from rest, each joint moved by up to
``OFFSET`` rad from paper-s1's start: an initial task-space offset) and evaluates the
Lyapunov-Krasovskii functional V (eqs. 15-18) at every tick
(:func:`bilateral.analysis.lyapunov.sampled_functional`, ``V4`` with the sampled delay bounds
``d + 2 h``). For each variation x rate: the change of V over the first tick, the largest rise
of V after it and over the whole run (:func:`bilateral.analysis.lyapunov.largest_increase`) [J] and
relative to ``V(0)``, a rise after the first tick counting when above ``V_TOL_REL V(0)``,
tabulated split by certified / not certified at that rate. Groups: ``variations`` (the drawn
gains), ``tuned`` (the same robots and delays with ``tune(sc, rate=...)``'s gains, certified by
construction), ``tuned f=0`` (the same without the sub-task: the loop starts with ``phi_k = 0``)
and two control groups uncertified on purpose: ``control ZOH`` (a rate with ``h lambda`` 2-8,
the rest as drawn) and ``control T`` (a round trip 10-20 times the longest (31) allows, at a
rate where the ZOH conditions hold).

    .venv/bin/python studies/sampled_loop_validation.py             # 8 variations, 20 s each
    .venv/bin/python studies/sampled_loop_validation.py 24 30        # 24 variations, 30 s each
    .venv/bin/python studies/sampled_loop_validation.py --only lyapunov   # the V check alone
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from bilateral.analysis.lyapunov import FunctionalTerms, delay_term, largest_increase, sampled_functional
from bilateral.analysis.stability import certify, tune
from bilateral.config.scenario import load_scenario
from bilateral.live.pair import simulate_pair
from bilateral.model.channel import SinusoidDelay
from bilateral.model.forces import ConstantForce

RATES = (200.0, 500.0, 1000.0, 2000.0)
SPEED_LIMIT = 20.0  # m/s: far above what the push gives (well under 1 m/s), far below a ringing blow-up
ERROR_GROWTH = 0.05  # m
CALM_SPEED = 1.0  # m/s
#: a rise of V after the first tick counts when above V_TOL_REL V(0): the noise of the sampled V
#: is the V4 quadrature's (V1, V3 are exact at the ticks to round-off, ~1e-15 V(0)), measured at
#: most 4.2e-9 V(0) in the certified runs (column "noise"; docs/sampled-loop.md)
V_TOL_REL = 1e-8
#: a clear rise (the control groups): 1e5 times the tolerance
CLEAR_RISE_REL = 1e-3
OFFSET = 0.4  # rad: each joint's start moved by U(-OFFSET, OFFSET) in the V check


def variation(base, rng):
    """paper-s1 with masses x U(0.5, 4), sigma x U(0.8, 1.6), phi x U(0.3, 1), delay offset
    (and amplitude) x U(0.25, 1)."""
    m = rng.uniform(0.5, 4.0)
    s = rng.uniform(0.8, 1.6)
    p = rng.uniform(0.3, 1.0)
    d = rng.uniform(0.25, 1.0)
    c = base.controller
    ctrl = replace(c, phi=tuple(p * x for x in c.phi), sigma_local=tuple(s * x for x in c.sigma_local),
                   sigma_remote=tuple(s * x for x in c.sigma_remote))
    local = replace(base.local, link_masses=tuple(m * x for x in base.local.link_masses))
    remote = replace(base.remote, link_masses=tuple(m * x for x in base.remote.link_masses))
    delay = SinusoidDelay(0.1 * d, 0.1 * d, 1.0)
    sc = replace(base, local=local, remote=remote, controller=ctrl, forward=delay, backward=delay)
    return sc, f"m x{m:.2f} sigma x{s:.2f} phi x{p:.2f} d x{d:.2f}"


def bounded(run, rate) -> tuple[bool, float, float]:
    X = np.hstack([run.X_local, run.X_remote])
    if not np.all(np.isfinite(X)):
        return False, float("inf"), float("inf")
    speed = float(max(np.abs(np.diff(run.X_local, axis=0)).max(), np.abs(np.diff(run.X_remote, axis=0)).max()) * rate)
    err = np.linalg.norm(run.X_local - run.X_remote, axis=1)
    return bool(speed < SPEED_LIMIT and err[-1] <= err[0] + ERROR_GROWTH), speed, float(err[-1])


def bounded_table(count: int, duration: float, seed: int) -> None:
    """The bounded / calm runs (paper-s1's push) split by the certificate and the ZOH conditions."""
    base = replace(load_scenario("paper-s1"), duration=duration)
    rng = np.random.default_rng(seed)
    table = {(rate, holds): [0, 0, 0] for rate in RATES for holds in (True, False)}  # [bounded, calm, runs]
    zoh_table = {(rate, holds): [0, 0, 0] for rate in RATES for holds in (True, False)}
    start = time.perf_counter()
    print(f"{count} variations of paper-s1, {duration:g} s each, seed {seed}")
    print(f"{'variation':40s} {'rate':>6s} {'cert':>5s} {'ZOH':>4s} {'h lam_r':>8s} {'bounded':>8s} "
          f"{'peak v':>9s} {'final e':>8s}")
    for _ in range(count):
        sc, label = variation(base, rng)
        for rate in RATES:
            cert = certify(sc, rate=rate)
            zoh = all(c.holds for c in cert.conditions if c.name.startswith("(ZOH)"))
            ok, speed, err = bounded(simulate_pair(sc, rate), rate)
            calm = ok and speed < CALM_SPEED
            for tab, key in ((table, cert.holds), (zoh_table, zoh)):
                tab[rate, key][0] += ok
                tab[rate, key][1] += calm
                tab[rate, key][2] += 1
            print(f"{label:40s} {rate:6g} {'yes' if cert.holds else 'no':>5s} {'yes' if zoh else 'no':>4s} "
                  f"{cert.quantities['h_lambda']['remote']:8.3g} {'yes' if ok else 'NO':>8s} {speed:9.3g} {err:8.3g}")
    print(f"\nbounded / calm / runs ({time.perf_counter() - start:.0f} s)")
    print("| rate [Hz] | sampled certificate holds | does not hold | ZOH conditions hold | ZOH fails |")
    print("|---|---|---|---|---|")
    for rate in RATES:
        cells = ["/".join(map(str, table[rate, h])) for h in (True, False)]
        cells += ["/".join(map(str, zoh_table[rate, h])) for h in (True, False)]
        print(f"| {rate:g} | " + " | ".join(cells) + " |")


def free_motion_base(duration: float):
    """paper-s1 without its operator push (free motion: V2 = 0), for ``duration`` s."""
    zero = ConstantForce(0.0)
    return replace(load_scenario("paper-s1"), duration=duration, operator_x=zero, operator_y=zero)


def free_motion(base, rng):
    """:func:`variation` of the free-motion ``base``, from rest, each joint's start moved by
    U(-OFFSET, OFFSET) rad (the arms start apart: paper-s1's offset of about 1.5 m, varied)."""
    sc, label = variation(base, rng)
    local, remote = (replace(spec, q0=tuple(q + rng.uniform(-OFFSET, OFFSET) for q in spec.q0),
                             qd0=(0.0,) * spec.dof) for spec in (sc.local, sc.remote))
    return replace(sc, local=local, remote=remote), label


def functional(sc, run, delays) -> FunctionalTerms:
    """V (eqs. 15-18) at every tick of ``run`` with the delay bounds ``delays`` [s] in ``V4``."""
    return sampled_functional(sc, run.t, run.q_local, run.qd_local, run.q_remote, run.qd_remote, delays)


def v_check(sc, rate: float) -> dict:
    """One sampled run of ``sc`` at ``rate`` [Hz] and the rises of V along it, [J] and relative to
    V(0) (``*_rel``): ``rise`` over the whole run (:func:`largest_increase`), ``first`` the change
    of V over the first tick (signed; ``first_v4`` its ``V4`` part), ``after`` the largest rise
    from ``t = h`` on; ``rise_continuous`` the whole run's with ``V4`` at the continuous delay
    bounds; ``noise``, the largest change over two ticks (from ``t = 2 h`` on) of the ``V4``
    quadrature error estimated from the grid of every other tick (Richardson,
    ``(V4_h - V4_2h) / 3``), / V(0)."""
    cert, cont = certify(sc, rate=rate), certify(sc)
    run = simulate_pair(sc, rate)
    terms = functional(sc, run, (cert.delay_forward_max, cert.delay_backward_max))
    V = terms.V
    v0 = float(V[0])
    finite = bool(np.all(np.isfinite(V)))
    inf, nan = float("inf"), float("nan")
    v4_cont = (delay_term(terms.t, terms.w_local, cont.delay_forward_max)
               + delay_term(terms.t, terms.w_remote, cont.delay_backward_max))
    coarse = (delay_term(terms.t[::2], terms.w_local[::2], cert.delay_forward_max)
              + delay_term(terms.t[::2], terms.w_remote[::2], cert.delay_backward_max))
    r = {"holds": cert.holds, "fails": [c.name for c in cert.conditions if c.required and not c.holds],
         "h_lambda": max(cert.quantities["h_lambda"].values()), "T": cert.round_trip_delay, "rate": rate,
         "V0": v0, "V_end": float(V[-1]),
         "rise": largest_increase(V) if finite else inf,
         "first": float(V[1] - V[0]), "first_v4": float(terms.v4[1] - terms.v4[0]),
         "after": largest_increase(V[1:]) if finite else inf,
         "rise_continuous": largest_increase(V - terms.v4 + v4_cont) if finite else inf,
         "noise": float(np.max(np.abs(np.diff((terms.v4[::2] - coarse) / 3.0)[1:]))) / v0 if finite else nan}
    for key in ("rise", "first", "after"):
        r[f"{key}_rel"] = r[key] / v0
    return r


def largest_lambda(sc) -> float:
    """``max_k lambda_k`` [1/s] of the ZOH conditions (independent of the rate)."""
    return max(certify(sc, rate=1000.0).quantities["lambda"].values())


def zoh_control(sc, rng):
    """``sc`` at a rate where ``h lambda`` (the larger robot's) is U(2, 8): (ZOH) fails."""
    return sc, largest_lambda(sc) / rng.uniform(2.0, 8.0)


def delay_control(sc, rng):
    """``sc`` with its round trip (sampled) 10-20 times the longest that (31) allows at its gains,
    at a rate where the ZOH conditions hold (2000 Hz, or ``lambda / 0.9`` if that is faster)."""
    rate = max(2000.0, largest_lambda(sc) / 0.9)
    cert, c = certify(sc, rate=rate), sc.controller
    # (31): sigma_k,min >= 2 T beta_k phi_max J2_k,max
    allowed = min(min(sig) / (2 * robot.dof * max(c.phi) * robot.jacobian2_max)
                  for sig, robot in zip((c.sigma_local, c.sigma_remote), cert.robots))
    one_way = 0.5 * rng.uniform(10.0, 20.0) * allowed - 2.0 / rate  # d_max + 2 h per direction
    delay = SinusoidDelay(0.5 * one_way, 0.5 * one_way, 1.0)
    return replace(sc, forward=delay, backward=delay), rate


def _row(label: str, group: str, r: dict) -> str:
    fails = ", ".join(f.replace("gravity ", "g ") for f in r["fails"]) or "-"
    return (f"{group:10s} {label:40s} {r['rate']:7.0f} {'yes' if r['holds'] else 'no':>4s} {r['h_lambda']:6.2f} "
            f"{r['T']:6.3f} {r['V0']:7.3g} {r['first_rel']:+10.2e} {r['after_rel']:9.2e} {r['rise']:9.2e} "
            f"{r['rise_continuous']:9.2e} {r['noise']:8.1e}  {fails}")


def summary_table(rows: list[tuple[str, dict]]) -> None:
    """The table of the V check: per group, rate and verdict of the sampled certificate."""
    print(f"| group | rate [Hz] | sampled certificate | runs | V rises over the first tick: runs | largest first-tick "
          f"rise / V(0) | V rises after the first tick (> {V_TOL_REL:g} V(0)): runs | largest rise after the first "
          "tick / V(0) | largest rise over the run [J] | / V(0) | largest quadrature noise / V(0) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    keys = [(g, rate, h) for g in ("variations", "tuned", "tuned f=0") for rate in RATES for h in (True, False)]
    keys += [(g, None, h) for g in ("control ZOH", "control T") for h in (True, False)]
    for group, rate, holds in keys:
        sel = [r for g, r in rows if g == group and (rate is None or r["rate"] == rate) and r["holds"] == holds]
        if not sel:
            continue
        first = [max(r["first_rel"], 0.0) for r in sel]
        after = np.array([r["after_rel"] for r in sel])
        worst = max(sel, key=lambda r: r["rise_rel"])
        label = f"{rate:g}" if rate is not None else "random"
        print(f"| {group} | {label} | {'holds' if holds else 'does not hold'} | {len(sel)} | "
              f"{sum(f > 0 for f in first)} | {max(first):.2g} | {int(np.sum(~(after <= V_TOL_REL)))} | "
              f"{np.max(after):.3g} | {worst['rise']:.3g} | {worst['rise_rel']:.3g} | "
              f"{max(r['noise'] for r in sel):.2g} |")


def lyapunov_tables(count: int, duration: float, seed: int, controls: int) -> list[tuple[str, dict]]:
    """The V check (module docstring): prints every run and the table; returns ``(group, row)``."""
    base = free_motion_base(duration)
    rng = np.random.default_rng([seed, 1])
    start = time.perf_counter()
    print(f"\nV along the sampled loop: {count} free-motion variations of paper-s1 x {len(RATES)} rates (and tuned), "
          f"{controls} + {controls} controls, {duration:g} s each, seed {seed}; a rise after the first tick counts "
          f"above {V_TOL_REL:g} V(0)")
    print(f"{'group':10s} {'variation':40s} {'rate':>7s} {'cert':>4s} {'h lam':>6s} {'T [s]':>6s} {'V(0)':>7s} "
          f"{'tick 1/V0':>10s} {'after/V0':>9s} {'rise [J]':>9s} {'rise cont':>9s} {'noise':>8s}  failing conditions")
    rows: list[tuple[str, dict]] = []
    drawn = [free_motion(base, rng) for _ in range(count)]
    for sc, label in drawn:
        for rate in RATES:
            rows.append(("variations", v_check(sc, rate)))
            print(_row(label, "variations", rows[-1][1]))
            try:
                tuned, _ = tune(sc, margin=float(rng.uniform(0.05, 0.5)), rate=rate)
            except ValueError:  # no gains (a torque limit at or below the gravity bound)
                continue
            rows.append(("tuned", v_check(tuned, rate)))
            print(_row(label, "tuned", rows[-1][1]))
            flat = replace(tuned, subtask=replace(tuned.subtask, kind="none"))
            rows.append(("tuned f=0", v_check(flat, rate)))
            print(_row(label, "tuned f=0", rows[-1][1]))
    for group, make in (("control ZOH", zoh_control), ("control T", delay_control)):
        for _ in range(controls):
            sc, label = free_motion(base, rng)
            sc, rate = make(sc, rng)
            rows.append((group, v_check(sc, rate)))
            print(_row(label, group.split()[1], rows[-1][1]))
    print(f"\nlargest rise of V along the run, split by the sampled certificate ({time.perf_counter() - start:.0f} s)")
    summary_table(rows)
    return rows


def main(count: int = 8, duration: float = 20.0, seed: int = 2026, only: str = "", controls: int | None = None) -> None:
    if only != "lyapunov":
        bounded_table(count, duration, seed)
    if only != "bounded":
        lyapunov_tables(count, duration, seed, count if controls is None else controls)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("count", nargs="?", type=int, default=8, help="variations of paper-s1")
    ap.add_argument("duration", nargs="?", type=float, default=20.0, help="seconds of each run")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--only", choices=("bounded", "lyapunov"), default="", help="one part of the study")
    ap.add_argument("--controls", type=int, default=None, help="runs per control group (default: count)")
    args = ap.parse_args()
    main(args.count, args.duration, args.seed, args.only, args.controls)
