"""``bilateral report``: figures and a merged summary of a live pair's records."""

from __future__ import annotations

import json
from pathlib import Path

from bilateral.cli.common import read_pair
from bilateral.cli.exit_codes import EXIT_OK, EXIT_USAGE


def run(args) -> int:
    import dataclasses

    from bilateral.config.scenario import load_scenario
    from bilateral.io.records import pair_trajectory
    from bilateral.io.results import atomic_folder
    from bilateral.plots.context import FigureContext
    from bilateral.plots.live import draw_live_report

    records = read_pair("report", args)
    if records is None:
        return EXIT_USAGE
    (ls, lc), (rs, rc) = records
    out = Path(args.out)
    with atomic_folder(out) as tmp:
        sc = load_scenario(Path(args.local) / "scenario.toml")  # the axes, limits and geometry the pair ran
        ctx = dataclasses.replace(FigureContext.from_scenario(sc), name=f"{ls.get('scenario') or sc.name} live")
        paths = draw_live_report(pair_trajectory(lc, rc), ctx, tmp)
        (tmp / "summary.json").write_text(json.dumps({"local": ls, "remote": rs}, indent=2) + "\n")
    print(f"wrote {out}/: " + ", ".join(p.name for p in paths) + ", summary.json")
    return EXIT_OK
