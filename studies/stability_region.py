"""Empirical stability region of paper-s1 over (round-trip delay T, phi) against Theorem 1.

Sweep (constant delays: d_r = 0.1 s, d_l varied, so T = d_l + 0.1 s):

    bilateral sweep paper-s1 --vary channel.forward.value=0:0.9:16 --vary controller.phi=0.25:6:24 \\
        --set channel.forward.kind=constant --set channel.forward.value=0.1 \\
        --set channel.backward.kind=constant --set channel.backward.value=0.1 --out sweeps/phi-delay
    python studies/stability_region.py sweeps/phi-delay

Prints, per T: the largest phi up to which no run diverged (the empirical stability bound;
``>= max`` when none did), the smallest phi whose run converged within the horizon, the
largest phi Theorem 1 certifies, and the ratio of the areas (grid cells) of the regions.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pyarrow.parquet as pq

BACKWARD = 0.1


def main(out_dir: str) -> None:
    rows = pq.read_table(Path(out_dir) / "results.parquet").to_pylist()
    d_f = sorted({r["channel.forward.value"] for r in rows})
    phis = sorted({r["controller.phi"] for r in rows})
    by = {(r["channel.forward.value"], r["controller.phi"]): r for r in rows}
    table = []
    emp_cells = thm_cells = both = 0
    for d in d_f:
        conv = [by[(d, p)]["status"] == "converged" for p in phis]
        thm = [bool(by[(d, p)]["theorem1_holds"]) for p in phis]
        emp_cells += sum(conv)
        thm_cells += sum(thm)
        both += sum(c and t for c, t in zip(conv, thm))
        stable = [by[(d, p)]["status"] in ("converged", "bounded") for p in phis]
        k = next((i for i, c in enumerate(stable) if not c), len(phis))
        crit_emp = phis[k - 1] if k > 0 else None
        first_conv = min((p for p, c in zip(phis, conv) if c), default=None)
        crit_thm = max((p for p, t in zip(phis, thm) if t), default=None)
        statuses = {s: sum(by[(d, p)]["status"] == s for p in phis)
                    for s in ("converged", "bounded", "diverged", "failed")}
        table.append({"T": round(d + BACKWARD, 6), "stable_up_to": crit_emp, "all_stable": k == len(phis),
                      "smallest_phi_converged": first_conv, "critical_phi_theorem1": crit_thm,
                      "ratio": None if not (crit_emp and crit_thm) else crit_emp / crit_thm, "statuses": statuses})
    stable_cells = sum(r["status"] in ("converged", "bounded") for r in rows)
    print("| T [s] | no divergence up to φ | smallest φ converged in 150 s | largest φ certified | ratio "
          "| converged / bounded / diverged |")
    print("|---|---|---|---|---|---|")
    for t in table:
        s = t["statuses"]
        ratio = "—" if t["ratio"] is None else f"{'≥ ' if t['all_stable'] else ''}{t['ratio']:.1f}"
        up = f"{'≥ ' if t['all_stable'] else ''}{t['stable_up_to']}"
        print(f"| {t['T']:.2f} | {up} | {t['smallest_phi_converged']} | {t['critical_phi_theorem1']} | {ratio} | "
              f"{s['converged']} / {s['bounded']} / {s['diverged']} |")
    print(json.dumps({"cells": len(rows), "stable_cells": stable_cells, "converged_cells": emp_cells,
                      "theorem1_cells": thm_cells,
                      "area_ratio_stable_to_theorem1": stable_cells / thm_cells if thm_cells else None,
                      "theorem1_cells_converged": both,
                      "area_ratio_converged_to_theorem1": emp_cells / thm_cells if thm_cells else None}))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "sweeps/phi-delay")
