"""``bilateral replay``: re-run a live pair offline from its records and compare the replay with them."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from bilateral.cli.common import read_pair
from bilateral.cli.exit_codes import EXIT_OK, EXIT_REPLAY_DIFFERS, EXIT_USAGE


def run(args) -> int:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from bilateral.io.results import atomic_folder
    from bilateral.live.replay import replay_node

    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        print(f"bilateral replay: --tolerance {args.tolerance!r}: expected a finite number >= 0 (rad, rad/s)",
              file=sys.stderr)
        return EXIT_USAGE
    if read_pair("replay", args) is None:
        return EXIT_USAGE
    worst = 0.0
    out = Path(args.out)
    for folder, name in ((args.local, "local"), (args.remote, "remote")):
        _, cols, states = replay_node(Path(folder))
        n = states.shape[1] // 2
        names = [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)]
        recorded = np.stack([cols[c] for c in names], axis=1)
        gap = np.abs(states - recorded)
        finite = bool(np.all(np.isfinite(gap)))
        diff = float(gap.max()) if finite else math.inf
        where = np.unravel_index(np.argmax(np.where(np.isfinite(gap), gap, np.inf)), gap.shape)
        worst = max(worst, diff)
        with atomic_folder(out / name) as tmp:
            table = {"t": cols["t"]} | {c: states[:, i] for i, c in enumerate(names)}
            pq.write_table(pa.table(table), tmp / "trajectory.parquet")
            (tmp / "summary.json").write_text(json.dumps({"side": name, "replayed_from": str(folder),
                                                          "max_joint_difference": diff if finite else None,
                                                          "tolerance": args.tolerance}, indent=2) + "\n")
        at = f" ({names[where[1]]} at t = {cols['t'][where[0]]:.6g} s)" if diff > 0 else ""
        print(f"{name}: replayed {states.shape[0]} ticks; largest joint difference from the live record "
              f"{'non-finite' if not finite else f'{diff:.3g}'}{at}")
    print(f"wrote {out}/local and {out}/remote")
    if not worst <= args.tolerance:
        print(f"bilateral replay: the replay differs from the record by {worst:.3g} (rad, rad/s), above --tolerance "
              f"{args.tolerance:g}: the record does not reproduce", file=sys.stderr)
        return EXIT_REPLAY_DIFFERS
    return EXIT_OK
