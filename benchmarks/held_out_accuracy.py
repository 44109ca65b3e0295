"""Accuracy of the adaptive method's default tolerances on planar set-ups nobody tuned for: seeded
random variations of paper-s1 and paper-s3 (link lengths and masses, gains, delays, operator
push, initial pose), each run at the defaults (``solver.method = "auto"``) against RK4 at a 16x
smaller step than its default one. The promise is about the end effectors: ``max_dx`` [m] is
``max_t max(|X_l - X_l,ref|, |X_r - X_r,ref|)`` over the output samples, to stay <= 1e-6 m.

Prints one JSON line per set-up and a summary line; ``--rtol``/``--atol`` try other tolerances.

    .venv/bin/python benchmarks/held_out_accuracy.py [--cases 12] [--duration 30] [--seed 2026]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from bilateral.config.scenario import load_scenario
from bilateral.sim.plan import default_step
from bilateral.sim.run import simulate


def positions(result) -> np.ndarray:
    tr = result.trajectory
    return np.concatenate([tr.positions("local"), tr.positions("remote")], axis=1)


def held_out(rng, duration: float):
    """One random planar set-up, from paper-s1 (free motion) or paper-s3 (the wall)."""
    base = load_scenario(str(rng.choice(["paper-s1", "paper-s3"]))).with_duration(duration)
    lengths_l = rng.uniform(0.25, 0.55, 2)
    lengths_r = rng.uniform(0.2, 0.45, 3)
    delay = {"kind": "sinusoid", "offset": float(rng.uniform(0.05, 0.3)), "amplitude": 0.0,
             "frequency": float(rng.uniform(0.5, 2.0))}
    delay["amplitude"] = float(rng.uniform(0.0, delay["offset"]))
    changes = {
        "local.link_lengths": [float(v) for v in lengths_l],
        "local.link_masses": [float(v) for v in rng.uniform(0.2, 1.0, 2)],
        "remote.link_lengths": [float(v) for v in lengths_r],
        "remote.link_masses": [float(v) for v in rng.uniform(0.2, 1.0, 3)],
        "local.q0": [float(v) for v in np.asarray(base.local.q0) + rng.normal(0.0, 0.2, 2)],
        "remote.q0": [float(v) for v in np.asarray(base.remote.q0) + rng.normal(0.0, 0.2, 3)],
        "controller.phi": float(rng.uniform(0.5, 4.0)),
        "channel": {"forward": delay, "backward": dict(delay, phase=float(rng.uniform(0, 3)))},
    }
    return base.with_changes(changes)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=12)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--factor", type=int, default=16)
    ap.add_argument("--rtol", type=float, default=None)
    ap.add_argument("--atol", type=float, default=None)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    worst = 0.0
    steps = 0
    for k in range(args.cases):
        sc = held_out(rng, args.duration)
        auto = sc.with_changes({"solver.method": "auto", **({"solver.rtol": args.rtol} if args.rtol else {}),
                                **({"solver.atol": args.atol} if args.atol else {})})
        run = simulate(auto, progress=False)
        h = default_step(sc)
        ref = simulate(sc.with_step(h / args.factor), progress=False)
        dx = float(np.abs(positions(run) - positions(ref)).max()) if run.success and ref.success else float("nan")
        worst = max(worst, dx)
        steps += run.steps
        print(json.dumps({"case": k, "base": sc.name, "status": run.status, "steps": run.steps,
                          "kernel_seconds": round(run.wall_seconds, 4), "reference_step": h / args.factor,
                          "max_dx": dx, "contact_events": run.contact_events}), flush=True)
    print(json.dumps({"summary": True, "cases": args.cases, "worst_max_dx": worst, "steps": steps,
                      "rtol": args.rtol or "default", "atol": args.atol or "default",
                      "within_1e-6_m": worst <= 1e-6}), flush=True)


if __name__ == "__main__":
    main()
