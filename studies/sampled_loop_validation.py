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

    .venv/bin/python studies/sampled_loop_validation.py             # 8 variations, 20 s each
    .venv/bin/python studies/sampled_loop_validation.py 24 30        # 24 variations, 30 s each
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numpy as np

from bilateral.channel import SinusoidDelay
from bilateral.live.pair import simulate_pair
from bilateral.scenario import load_scenario
from bilateral.stability import certify

RATES = (200.0, 500.0, 1000.0, 2000.0)
SPEED_LIMIT = 20.0  # m/s: far above what the push gives (well under 1 m/s), far below a ringing blow-up
ERROR_GROWTH = 0.05  # m
CALM_SPEED = 1.0  # m/s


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


def main(count: int = 8, duration: float = 20.0, seed: int = 2026) -> None:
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


if __name__ == "__main__":
    args = sys.argv[1:]
    main(int(args[0]) if args else 8, float(args[1]) if len(args) > 1 else 20.0)
