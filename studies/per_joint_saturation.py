"""Numerical validation of the per-joint form of condition (38) (docs/per-joint-saturation.md).

Draws random planar teleoperation scenarios (2-link local, 3-link redundant remote, random link
lengths and masses, per-joint torque limits that differ by joint, random asymmetric sinusoidal
delays, random operator pushes and initial velocities) whose gains meet (31) and the per-joint
(38) but **not** the paper's (38), runs each through the sweep's point evaluation
(:func:`bilateral.batch.sweep.evaluate_point`: simulation, metrics, certificate) on a Dask cluster, and
checks that the Lyapunov-Krasovskii functional V (eqs. 15-18) never rises:
``max_t (V(t) - min_{s<=t} V(s)) <= V_TOL`` J, in runs where actuators do saturate.

    python studies/per_joint_saturation.py --runs 400 --workers 2 --out sweeps/per-joint

prints a JSON summary (also written to OUT/summary.json, with every row in OUT/rows.json).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from bilateral.analysis.stability import certify
from bilateral.batch.sweep import base_table, evaluate_point
from bilateral.config.scenario import load_scenario, parse_scenario
from bilateral.model.robots.planar import PlanarChain
from bilateral.model.shaping import shaping_bound

#: V may rise by at most this much [J] (integration error of the quadratures at rtol 1e-6)
V_TOL = 1e-6
DURATION = 20.0  # s


def draw_scenario(rng: np.random.Generator, index: int, control: str = "") -> dict | None:
    """One random scenario table meeting (31) and (38) per joint but not the paper's (38); None if
    the draw leaves no such gain (then the caller draws again). ``control``: comparison groups
    that Theorem 1 does not cover: ``"phi-above"``, ``phi`` 2-6 times above the per-joint bound
    ((31) still met); ``"sigma-below"``, ``phi`` inside the per-joint bound but the damping 5-20
    times below what (31) asks (the group in which the same check must see V rise)."""
    raw = base_table(load_scenario("paper-s1"))
    raw["name"] = f"per-joint-{index}"
    raw["duration"] = DURATION
    raw["seed"] = index
    chains = {}
    for side, n in (("local", 2), ("remote", 3)):
        lengths = rng.uniform(0.25, 0.5, n).round(4)
        masses = rng.uniform(0.3, 1.5, n).round(4)
        chain = PlanarChain(tuple(lengths), tuple(masses), 9.81)
        omega = chain.gravity_bounds()
        # the proximal joint strong, the distal ones weaker than the proximal gravity load
        limits = np.empty(n)
        limits[0] = omega[0] * rng.uniform(1.5, 4.0)
        limits[1:] = omega[1:] + rng.uniform(0.3, 1.0, n - 1) * omega[0] * rng.uniform(0.2, 0.8)
        raw[side].update(link_lengths=lengths.tolist(), link_masses=masses.tolist(),
                         torque_limit=limits.round(4).tolist(), q0=rng.uniform(-math.pi, math.pi, n).round(4).tolist(),
                         qd0=rng.uniform(-4.0, 4.0, n).round(4).tolist())
        chains[side] = chain
    for direction in ("forward", "backward"):
        offset = float(rng.uniform(0.02, 0.15))
        raw["channel"][direction] = {"kind": "sinusoid", "offset": round(offset, 4),
                                     "amplitude": round(offset * float(rng.uniform(0.0, 1.0)), 4),
                                     "frequency": round(float(rng.uniform(0.2, 2.0)), 4)}
    raw["operator"] = {axis: {"kind": "hann", "amplitude": round(float(rng.uniform(-40, 40)), 3),
                              "start": round(float(rng.uniform(0, 3)), 3), "width": round(float(rng.uniform(4, 16)), 3)}
                       for axis in ("x", "y")}
    raw["subtask"] = {"kind": "none"}
    # gains: uniform damping (omega_k = 1), phi between the paper's and the per-joint bound
    raw["controller"].update(phi=1.0, sigma_local=1.0, sigma_remote=1.0)
    cert = certify(parse_scenario(raw))
    q = cert.quantities
    lo, hi = max(q["bound38"], 0.0), q["bound38_per_joint"]
    if not hi > 0 or lo >= hi:
        return None
    if control == "phi-above":
        phi = float(hi * rng.uniform(2.0, 6.0))
    else:
        phi = float(lo + (hi - lo) * rng.uniform(0.3, 0.98))
    margin = float(rng.uniform(1.02, 1.5)) if control != "sigma-below" else 1.0 / float(rng.uniform(5.0, 20.0))
    raw["controller"].update(phi=round(phi, 6), sigma_local=round(margin * q["sigma_over_phi_local"] * phi, 6),
                             sigma_remote=round(margin * q["sigma_over_phi_remote"] * phi, 6))
    check = certify(parse_scenario(raw))
    by = {c.name: c for c in check.conditions}
    if control == "phi-above":
        raw["name"] = f"phi-above-{index}"
        return raw if by["(31) local"].holds and by["(31) remote"].holds and not by["(38) per joint"].holds else None
    if control == "sigma-below":
        raw["name"] = f"sigma-below-{index}"
        broken = not by["(31) local"].holds and not by["(31) remote"].holds
        return raw if broken and by["(38) per joint"].holds else None
    if not (check.holds and not by["(38)"].holds and by["(38) per joint"].holds):
        return None
    assert shaping_bound("atan", 1.0) == q["N_max"]
    return raw


def draw_scenarios(runs: int, seed: int = 0, control: str = "") -> list[dict]:
    """``runs`` scenario tables from a seeded generator (deterministic); ``control`` as in
    :func:`draw_scenario`."""
    rng = np.random.default_rng([seed, ("", "phi-above", "sigma-below").index(control)])
    out: list[dict] = []
    index = 0
    while len(out) < runs:
        raw = draw_scenario(rng, index, control)
        index += 1
        if raw is not None:
            out.append(raw)
    return out


def summarize_rows(rows: list[dict]) -> dict:
    rises = np.array([r["lyapunov_largest_increase"] for r in rows], dtype=float)
    sat_l = np.array([r["saturated_fraction_local"] for r in rows], dtype=float)
    sat_r = np.array([r["saturated_fraction_remote"] for r in rows], dtype=float)
    saturating = (sat_l > 0) | (sat_r > 0)
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    return {
        "runs": len(rows), "statuses": statuses,
        "runs_with_v_rising": int(np.sum(~(rises <= V_TOL))),
        "certified_by_per_joint_38_only": sum(1 for r in rows if r["theorem1_holds"] and r["margin_38"] < 0),
        "runs_with_saturation": int(saturating.sum()),
        "saturated_fraction_remote_max": float(np.nanmax(sat_r)),
        "saturated_fraction_local_max": float(np.nanmax(sat_l)),
        "lyapunov_largest_increase_max": float(np.nanmax(rises)),
        "lyapunov_largest_increase_max_saturating": float(np.nanmax(rises[saturating])) if saturating.any() else None,
        "v_tolerance": V_TOL, "v_non_increasing": int(np.sum(rises <= V_TOL)),
        "violations": [r["name"] for r, x in zip(rows, rises) if not x <= V_TOL],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--controls", type=int, default=100, help="runs of the comparison group (phi above the bound)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="sweeps/per-joint")
    args = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    tables = draw_scenarios(args.runs, args.seed)
    above = draw_scenarios(args.controls, args.seed, control="phi-above")
    below = draw_scenarios(args.controls, args.seed, control="sigma-below")
    everything = tables + above + below
    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True)
    with cluster, Client(cluster) as client:
        rows = client.gather(client.map(evaluate_point, everything, pure=False))
    for raw, row in zip(everything, rows):
        row["name"] = raw["name"]
    a, b = len(tables), len(tables) + len(above)
    summary = {"certified_by_the_per_joint_form_only": summarize_rows(rows[:a]),
               "control_phi_2_to_6_times_above_the_per_joint_bound": summarize_rows(rows[a:b]) if above else None,
               "control_sigma_5_to_20_times_below_31": summarize_rows(rows[b:]) if below else None,
               "seconds": time.perf_counter() - t0, "seed": args.seed}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "rows.json").write_text(json.dumps(rows, indent=1, default=str))
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
