"""``bilateral sweep``: a parameter sweep or Monte Carlo on Dask, resumable, and its figures."""

from __future__ import annotations

import sys
from pathlib import Path

from bilateral.cli.common import load


def run(args) -> int:
    from bilateral.batch.sweep import SweepError, base_table, make_spec
    from bilateral.batch.sweep_runner import results_table, run_sweep

    sc = load(args.scenario, args.duration)
    try:
        spec = make_spec(base_table(sc), args.vary or [], args.set or [], args.seeds)
        summary = run_sweep(spec, Path(args.out), scheduler=args.scheduler, workers=args.workers,
                            batch_size=args.batch_size, progress=None if not args.quiet else False)
    except SweepError as exc:
        print(f"bilateral sweep: {exc}", file=sys.stderr)
        return 2
    print(f"{summary['points']} points ({summary['resumed']} already done, {summary['computed']} computed) "
          f"in {summary['seconds']:.1f} s: " + ", ".join(f"{k} {v}" for k, v in sorted(summary["statuses"].items())))
    if not args.no_figures:
        from bilateral.plots import write_sweep_figures

        paths = write_sweep_figures(results_table(Path(args.out)), [a.path for a in spec.axes], Path(args.out),
                                    color=args.color, scenario_name=sc.name)
        print("  figures: " + ", ".join(p.name for p in paths))
    print(f"  wrote {args.out}/results.parquet")
    return 0
