"""``bilateral replay``: re-run a live pair offline from its records and compare the replay with them."""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

from bilateral.cli.common import read_pair
from bilateral.cli.exit_codes import EXIT_OK, EXIT_REPLAY_DIFFERS, EXIT_USAGE


def run(args) -> int:
    import numpy as np

    from bilateral.io.records import joint_names, joint_states, write_side_record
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
        summary, cols, states = replay_node(Path(folder))
        names = joint_names(name, states.shape[1] // 2)
        gap = np.abs(states - joint_states(cols, name))
        finite = bool(np.all(np.isfinite(gap)))
        diff = float(gap.max()) if finite else math.inf
        where = np.unravel_index(np.argmax(np.where(np.isfinite(gap), gap, np.inf)), gap.shape)
        worst = max(worst, diff)
        with atomic_folder(out / name) as tmp:
            # the record with the replayed joint states in place of the live ones (the rest is
            # what the replay was given: the same schema, so report and replay read it too)
            replayed = cols | {c: states[:, i] for i, c in enumerate(names)}
            write_side_record(tmp, name, replayed, summary | {
                "replayed_from": str(folder), "max_joint_difference": diff if finite else None,
                "tolerance": args.tolerance})
            shutil.copyfile(Path(folder) / "scenario.toml", tmp / "scenario.toml")
        at = f" ({names[where[1]]} at t = {cols['t'][where[0]]:.6g} s)" if diff > 0 else ""
        print(f"{name}: replayed {states.shape[0]} ticks; largest joint difference from the live record "
              f"{'non-finite' if not finite else f'{diff:.3g}'}{at}")
    print(f"wrote {out}/local and {out}/remote")
    if not worst <= args.tolerance:
        print(f"bilateral replay: the replay differs from the record by {worst:.3g} (rad, rad/s), above --tolerance "
              f"{args.tolerance:g}: the record does not reproduce", file=sys.stderr)
        return EXIT_REPLAY_DIFFERS
    return EXIT_OK
