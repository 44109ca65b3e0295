"""``bilateral compare``: one scenario under several controllers, figures overlaid."""

from __future__ import annotations

import sys
from pathlib import Path

from bilateral.cli.common import load


def run(args) -> int:
    from bilateral.batch.compare import compare, write_comparison
    from bilateral.batch.sweep import SweepError, apply_overrides, base_table, parse_assignment
    from bilateral.config.scenario import parse_scenario
    from bilateral.sim.trajectory import position_error

    sc = load(args.scenario, args.duration)
    try:
        overrides = dict(parse_assignment(s) for s in (args.set or []))
        sc = parse_scenario(apply_overrides(base_table(sc), overrides))
    except SweepError as exc:
        print(f"bilateral compare: {exc}", file=sys.stderr)
        return 2
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    from bilateral.io.results import check_output_dir

    check_output_dir(Path(args.out), "comparison.json")
    try:
        results = compare(sc, names, progress=None if not args.quiet else False)
    except ValueError as exc:
        print(f"bilateral compare: {exc}", file=sys.stderr)
        return 2
    paths = write_comparison(sc, results, Path(args.out))
    for name, res in results.items():
        tr = res.trajectory
        err = float("nan") if not len(tr) else float(position_error(tr)[-1])
        print(f"  {name:14s} {res.message}; final |X_l - X_r| = {err * 1e3:.3f} mm")
    print((Path(args.out) / "comparison.md").read_text(encoding="utf-8"), end="")
    print(f"  wrote {len(paths)} files to {args.out}/")
    return 0
