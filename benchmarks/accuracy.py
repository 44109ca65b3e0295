"""Accuracy of the default step: each shipped scenario at its default RK4 step against the same
run with a 16x smaller step. Prints one JSON line per scenario:
``{"scenario", "step", "reference_step", "max_dx", "final_dx", "contact_events"}`` with
``max_dx = max_t max(|X_l - X_l,ref|, |X_r - X_r,ref|)`` [m] over the output samples.

    .venv/bin/python benchmarks/accuracy.py [--duration 150] [--factor 16]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from bilateral.config.scenario import SCENARIOS, load_scenario
from bilateral.sim.plan import default_step
from bilateral.sim.run import simulate


def positions(result) -> np.ndarray:
    tr = result.trajectory
    return np.concatenate([tr.positions("local"), tr.positions("remote")], axis=1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--factor", type=int, default=16)
    ap.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    args = ap.parse_args()
    for name in args.scenarios:
        sc = load_scenario(name)
        if args.duration:
            sc = replace(sc, duration=args.duration)
        h = default_step(sc)
        run = simulate(sc.with_step(h), progress=False)  # RK4 at its default step
        ref = simulate(sc.with_step(h / args.factor), progress=False)
        dx = np.abs(positions(run) - positions(ref))
        print(json.dumps({"scenario": name, "duration": sc.duration, "step": h, "reference_step": h / args.factor,
                          "max_dx": float(dx.max()), "final_dx": float(dx[-1].max()),
                          "contact_events": run.contact_events}), flush=True)


if __name__ == "__main__":
    main()
