"""Sweep throughput: a 1024-point sweep of paper-s1 cut to 30 s of simulated time (phi x a
constant backward delay, 32 x 32) through a Dask LocalCluster of single-threaded worker
processes, with the per-point costs measured in this process.

Prints JSON lines:

* ``{"part": "per_point", ...}``: the median cost of one point in this process, by part:
  ``resolve`` (the point's table and key), ``parse`` (scenario validation), ``plan`` (budget,
  workspace modes, the plan and the driver around the kernel: ``simulate`` minus the kernel),
  ``kernel`` (the compiled loop), ``metrics`` (``run_metrics`` minus the certificate),
  ``certificate`` (Theorem 1 with the run's dissipation), ``serialise`` (pickling the batch's
  rows for the trip back, per point),
  ``part_write`` (a batch's parquet part, fsynced, per point); ``non_kernel`` is their sum
  without the kernel, ``non_kernel_fraction`` its share;
* one line per sweep: ``{"workers", "points", "batch_size", "seconds", "points_per_second",
  "per_point_seconds_in_sweep", "overhead_per_point", ...}`` where ``overhead_per_point`` =
  ``workers * seconds / points - per_point_seconds_in_sweep`` (cluster start, worker warm-up,
  scheduling, the tail of the last batches) and the ratios against the baselines measured in
  this process: ``ratio_to_kernel_bound`` (points/s over ``workers / kernel``, the rate if a
  point cost only its kernel and nothing waited), ``per_point_ratio_to_single`` (a point inside
  the sweep against the same point here) and, with ``--baseline-batch-size N``,
  ``ratio_to_baseline`` (points/s over those of the same sweep with N points per task, run
  first).

``seconds`` is the whole ``run_sweep`` call (cluster start, batches, parquet parts).
``per_point_seconds_in_sweep`` is the median of the points' own ``point_seconds``
(validation, certificate, simulation, metrics) measured inside the workers.

    .venv/bin/python benchmarks/bench_sweep.py [--points-per-axis 32] [--duration 30] [--workers 2]
        [--batch-size N] [--baseline-batch-size N]
"""

from __future__ import annotations

import argparse
import json
import pickle
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from bilateral.analysis.metrics import run_metrics
from bilateral.analysis.stability import certify
from bilateral.batch.sweep import base_table, evaluate_point, make_spec, resolve_point, run_batch
from bilateral.batch.sweep_runner import _atomic_write_table, _rows_to_table, read_results, run_sweep
from bilateral.config.scenario import load_scenario, parse_scenario
from bilateral.sim.run import simulate


def per_point_costs(spec, count: int = 12) -> dict:
    """Median cost [s] of each part of a point, over ``count`` points spread over the grid."""
    points = spec.points()
    chosen = [points[i * (len(points) - 1) // max(1, count - 1)] for i in range(count)]
    evaluate_point(spec.resolve(chosen[0]))  # warm: compiled code loaded, caches as in a running worker
    parts: dict[str, list[float]] = {k: [] for k in ("resolve", "parse", "plan", "kernel", "metrics", "certificate",
                                                     "serialise", "part_write")}
    t = time.perf_counter
    for point in chosen:
        a = t()
        raw, _, _ = resolve_point(spec.base, spec.axes, point)
        parts["resolve"].append(t() - a)
        a = t()
        sc = parse_scenario(raw)
        parts["parse"].append(t() - a)
        a = t()
        res = simulate(sc, progress=False)
        sim = t() - a
        parts["kernel"].append(res.wall_seconds)
        parts["plan"].append(sim - res.wall_seconds)
        a = t()
        m = run_metrics(res)
        metrics = t() - a
        a = t()
        certify(sc, dissipation={"local": 0.0, "remote": m.max_dissipation_remote or 0.0})
        cert = t() - a
        parts["certificate"].append(cert)
        parts["metrics"].append(metrics - cert)
    batch = run_batch(spec.base, spec.axes, chosen)
    a = t()
    pickle.loads(pickle.dumps(batch))
    parts["serialise"] = [(t() - a) / len(batch)]
    with tempfile.TemporaryDirectory() as tmp:
        a = t()
        _atomic_write_table(_rows_to_table(batch), Path(tmp) / "part.parquet")
        parts["part_write"] = [(t() - a) / len(batch)]
    out = {k: statistics.median(v) for k, v in parts.items()}
    out["non_kernel"] = sum(v for k, v in out.items() if k != "kernel")
    out["non_kernel_fraction"] = out["non_kernel"] / (out["non_kernel"] + out["kernel"])
    return out


def timed_sweep(spec, workers: int, batch_size: int | None) -> tuple[float, list[dict]]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        t0 = time.perf_counter()
        run_sweep(spec, out, workers=workers, batch_size=batch_size, progress=False)
        dt = time.perf_counter() - t0
        return dt, read_results(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points-per-axis", type=int, default=32)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--workers", type=int, nargs="*", default=[2])
    ap.add_argument("--batch-size", type=int, default=None, help="default: run_sweep's own choice")
    ap.add_argument("--baseline-batch-size", type=int, default=None,
                    help="also run the sweep with this many points per task first, as the baseline")
    args = ap.parse_args()
    sc = replace(load_scenario("paper-s1"), duration=args.duration)
    k = args.points_per_axis
    # phi and a constant backward delay: neither changes the integration step, so every point
    # costs what the single run costs
    spec = make_spec(base_table(sc), [f"controller.phi=0.25:6:{k}", f"channel.backward.value=0:0.3:{k}"],
                     ["channel.backward.kind=constant", "channel.backward.value=0.1"], None)
    costs = per_point_costs(spec)
    print(json.dumps({"part": "per_point", **costs}), flush=True)
    single = costs["kernel"] + costs["non_kernel"]
    for n in args.workers:
        baseline = None
        if args.baseline_batch_size:
            dt, rows = timed_sweep(spec, n, args.baseline_batch_size)
            baseline = len(rows) / dt
            print(json.dumps({"workers": n, "points": len(rows), "batch_size": args.baseline_batch_size,
                              "baseline": True,
                              "seconds": dt, "points_per_second": baseline}), flush=True)
        dt, rows = timed_sweep(spec, n, args.batch_size)
        per_point = statistics.median(r["point_seconds"] for r in rows)
        rate = len(rows) / dt
        line = {"workers": n, "points": len(rows), "batch_size": args.batch_size or "default", "seconds": dt,
                "points_per_second": rate, "per_point_seconds_in_sweep": per_point,
                "overhead_per_point": n * dt / len(rows) - per_point,
                "single_point_seconds": single, "per_point_ratio_to_single": per_point / single,
                "ratio_to_kernel_bound": rate / (n / costs["kernel"]), "simulated_seconds": args.duration}
        if baseline is not None:
            line["ratio_to_baseline"] = rate / baseline
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()
