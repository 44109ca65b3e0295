"""Work-precision of the integrators on the paper scenarios (150 s each): the adaptive default
(``solver.method = "auto"``, ROS34PW2) over a range of tolerances, the fixed-step RK4
kernel over a range of steps and, when installed (``pip install -e '.[bench]'``), jitcdde
over a range of tolerances (``benchmarks/jitcdde_loop.py``), each against RK4 at a 16x
smaller step than its default. Prints one JSON line per run:

    {"scenario", "method", "setting", "seconds" (kernel, warm), "nfev", "steps", "rejected",
     "max_dx" [m] (over the whole run, every output row), "final_dx" [m],
     "max_dx_small_delay" [m] (rows within 0.3 s of a time where d(t) < 0.02 s),
     "ratio_to_rk4_default" (kernel seconds)}

and writes the diagram (final-time error against kernel seconds: jitcdde returns the final
state only, so the final error is what all share) to ``benchmarks/work_precision.png``. The
``auto-final`` runs record only the first and last rows, jitcdde's work: the like-for-like
comparison with it.

    .venv/bin/python benchmarks/work_precision.py [--scenarios paper-s1,paper-s3]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from bilateral.config.scenario import load_scenario
from bilateral.model.channel import evaluate_delay
from bilateral.sim.run import simulate

TOLERANCES = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)  # rtol; atol = rtol * --atol-ratio (default / 100)
JITCDDE_TOLERANCES = (1e-5, 1e-6, 1e-8, 1e-10)  # rtol = atol
RK4_DIVISORS = (1, 2, 4)
RK4_DEFAULT_STEP = 1.25e-3  # s, the paper scenarios' default (benchmarks/RESULTS.md)


def positions(result) -> np.ndarray:
    tr = result.trajectory
    return np.stack([tr["local_x"], tr["local_y"], tr["remote_x"], tr["remote_y"]], axis=1)


def best_of(sc, repeats: int = 3):
    runs = [simulate(sc, progress=False) for _ in range(repeats)]
    return min(runs, key=lambda r: r.wall_seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="paper-s1,paper-s3")
    ap.add_argument("--plot", default=str(Path(__file__).with_name("work_precision.png")))
    ap.add_argument("--atol-ratio", type=float, default=0.01,
                    help="atol = rtol * this for the auto runs (the default's 1e-8 / 1e-6; the joint rates "
                         "start at 0, where atol sets the rates' scale)")
    ap.add_argument("--no-rk4", action="store_true", help="skip the RK4 runs (keep its default step as the "
                    "ratios' baseline only)")
    args = ap.parse_args()
    curves: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for name in args.scenarios.split(","):
        sc = load_scenario(name)
        simulate(sc.with_duration(1.0), progress=False)  # compile / load both kernels first
        simulate(sc.with_duration(1.0).with_step(RK4_DEFAULT_STEP), progress=False)
        ref_run = simulate(sc.with_step(RK4_DEFAULT_STEP / 16), progress=False)
        ref = positions(ref_run)
        t = ref_run.trajectory.t
        d = np.minimum(evaluate_delay(sc.forward, t), evaluate_delay(sc.backward, t))
        small = np.zeros_like(t, dtype=bool)
        for tz in t[d < 0.02]:
            small |= np.abs(t - tz) <= 0.3
        base_seconds = None
        divisors = RK4_DIVISORS[:1] if args.no_rk4 else RK4_DIVISORS
        runs = [("rk4", f"h = {RK4_DEFAULT_STEP / k:.4g} s", sc.with_step(RK4_DEFAULT_STEP / k)) for k in divisors]
        ratio = args.atol_ratio
        runs += [("auto", f"rtol = {r:g}, atol = {r * ratio:g}",
                  sc.with_changes({"solver.rtol": r, "solver.atol": r * ratio})) for r in TOLERANCES]
        for method, setting, variant in runs:
            res = best_of(variant)
            dx = np.abs(positions(res) - ref).max(axis=1)
            if base_seconds is None:
                base_seconds = res.wall_seconds
            line = {"scenario": name, "method": method, "setting": setting, "seconds": res.wall_seconds,
                    "nfev": res.nfev, "steps": res.steps, "rejected": res.rejected_steps,
                    "contact_events": res.contact_events, "max_dx": float(dx.max()), "final_dx": float(dx[-1]),
                    "max_dx_small_delay": float(dx[small].max()) if small.any() else None,
                    "ratio_to_rk4_default": res.wall_seconds / base_seconds}
            print(json.dumps(line), flush=True)
            curves.setdefault(name, {}).setdefault(method, []).append((res.wall_seconds, float(dx[-1])))
        # what jitcdde returns: the final state only (rows at 0 s and at the end), no dense outputs
        for r in TOLERANCES:
            final_only = {"solver.rtol": r, "solver.atol": r * ratio, "solver.record_every": sc.duration}
            res = best_of(sc.with_changes(final_only))
            final = float(np.abs(positions(res)[-1] - ref[-1]).max())
            print(json.dumps({"scenario": name, "method": "auto-final",
                              "setting": f"rtol = {r:g}, atol = {r * ratio:g}, final state only",
                              "seconds": res.wall_seconds, "nfev": res.nfev, "steps": res.steps, "final_dx": final,
                              "ratio_to_rk4_default": res.wall_seconds / base_seconds}), flush=True)
            curves[name].setdefault("auto-final", []).append((res.wall_seconds, final))
        try:
            sys.path.insert(0, str(Path(__file__).parent))
            from jitcdde_loop import run_scenario
        except ImportError:
            continue
        for tol in JITCDDE_TOLERANCES:
            jit = run_scenario(sc, tol, tol)
            final = float(np.abs(np.array(jit["x_final"]) - ref[-1]).max())
            print(json.dumps({"scenario": name, "method": "jitcdde", "setting": f"rtol = atol = {tol:g}",
                              "seconds": jit["seconds"], "steps": jit["steps"], "final_dx": final,
                              "compile_seconds": jit["compile_seconds"],
                              "ratio_to_rk4_default": jit["seconds"] / base_seconds}), flush=True)
            curves[name].setdefault("jitcdde", []).append((jit["seconds"], final))
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.6), squeeze=False)
        for ax, (name, by_method) in zip(axes[0], curves.items(), strict=True):
            for method, pts in by_method.items():
                s, e = zip(*pts, strict=True)
                ax.loglog(s, e, "o-", label={"auto": "auto (ROS34PW2), rtol 1e-4..1e-8",
                                              "auto-final": "auto, final state only (as jitcdde)",
                                              "rk4": "rk4, h = 1.25, 0.625, 0.3125 ms",
                                              "jitcdde": "jitcdde, rtol = atol 1e-5..1e-10"}[method])
            ax.axhline(1e-6, color="0.6", lw=0.8, ls="--")
            ax.set_title(f"{name}, 150 s")
            ax.set_xlabel("kernel time [s]")
            ax.set_ylabel("|X - X_ref| at 150 s [m]")
            ax.grid(True, which="both", lw=0.3)
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)


if __name__ == "__main__":
    main()
