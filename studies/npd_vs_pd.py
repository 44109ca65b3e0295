"""nP+D against P+D as the remote torque limit approaches its gravity bound (6.71 N m).

Sweep (local torque limit 4 N m, just above its gravity bound 3.355 N m; the same gain
phi = K_p for both laws):

    bilateral sweep paper-s1 --vary remote.torque_limit=6.8:12:14 --vary controller.phi=2,6,20 \\
        --vary controller.kind=npd,pd --set local.torque_limit=4 --out sweeps/npd-vs-pd
    python studies/npd_vs_pd.py sweeps/npd-vs-pd
"""

from __future__ import annotations

import sys
from pathlib import Path

import pyarrow.parquet as pq


def main(out_dir: str) -> None:
    rows = pq.read_table(Path(out_dir) / "results.parquet").to_pylist()
    print("| gain | law | B_r range [N m] | statuses | time to 1 mm [s] (B_r = 6.8 → 12) "
          "| max saturated fraction local / remote | largest rise of V [J] | Theorem 1 / P+D condition |")
    print("|---|---|---|---|---|---|---|---|")
    for gain in sorted({r["controller.phi"] for r in rows}):
        for law in ("npd", "pd"):
            sel = sorted((r for r in rows if r["controller.phi"] == gain and r["controller.kind"] == law),
                         key=lambda r: r["remote.torque_limit"])
            if not sel:
                continue
            st = {}
            for r in sel:
                st[r["status"]] = st.get(r["status"], 0) + 1
            tc = [r["time_to_converge_1mm"] for r in sel]
            fmt = lambda x: "—" if x != x else f"{x:.1f}"
            print(f"| {gain:g} | {law} | {sel[0]['remote.torque_limit']:g}–{sel[-1]['remote.torque_limit']:g} | "
                  + ", ".join(f"{k} {v}" for k, v in sorted(st.items()))
                  + f" | {fmt(tc[0])} → {fmt(tc[-1])} | {max(r['saturated_fraction_local'] for r in sel):.3f} / "
                  f"{max(r['saturated_fraction_remote'] for r in sel):.3f} | "
                  f"{max(r['lyapunov_largest_increase'] for r in sel):.3g} | "
                  f"{sum(bool(r['theorem1_holds']) for r in sel)}/{len(sel)} certified |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "sweeps/npd-vs-pd")
