"""Wall time of the paper scenarios: our compiled kernel against a plain NumPy implementation of
the same closed loop and (when installed: ``pip install -e '.[bench]'``) jitcdde, all in
this process. Prints one JSON line per scenario and implementation:

    {"scenario", "impl", "simulated_seconds", "seconds", "seconds_per_simulated_second",
     "compile_seconds", "x_final", "agrees_1e-6"}

- ``kernel``: warm run (compile cached on disk); ``compile_seconds`` is the cold compile
  measured in a fresh subprocess with an empty numba cache directory.
- ``numpy``: :class:`bilateral.sim.reference.ReferenceLoop` on the same grid, run over a
  shortened horizon (``--numpy-horizon``, default 5 s) and scaled per simulated second; its
  ``x_final`` is compared with the kernel's at that horizon.
- ``jitcdde``: ``benchmarks/jitcdde_loop.py`` (adaptive, rtol = atol = 1e-10), compared
  with the kernel at the common time.
- ``ratio_to_kernel`` in each line is seconds per simulated second relative to the kernel.

    .venv/bin/python benchmarks/bench_scenarios.py [--numpy-horizon 5] [--jitcdde-horizon 150]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bilateral.config.scenario import load_scenario
from bilateral.sim.reference import ReferenceLoop
from bilateral.sim.run import simulate

SCENARIOS = ("paper-s1", "paper-s3")


def x_final_of(result) -> list[float]:
    tr = result.trajectory
    return [float(tr[c][-1]) for c in ("local_x", "local_y", "remote_x", "remote_y")]


def cold_compile_seconds() -> float:
    """Import + first run of a 0.01 s scenario in a fresh process, minus a second such run in
    that process: what a first call costs beyond a warm one (the core is compiled at install
    time, so this is import and first-touch cost only; under numba it was the JIT, ~50-120 s)."""
    code = ("import time; t=time.perf_counter(); from dataclasses import replace;"
            "from bilateral.config.scenario import load_scenario; from bilateral.sim.run import simulate;"
            "sc = replace(load_scenario('paper-s3'), duration=0.01); simulate(sc, progress=False);"
            "a=time.perf_counter()-t; t=time.perf_counter(); simulate(sc, progress=False);"
            "print(a - (time.perf_counter()-t))")
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)


def emit(**row) -> None:
    print(json.dumps(row), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--numpy-horizon", type=float, default=5.0)
    ap.add_argument("--jitcdde-horizon", type=float, default=150.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    compile_s = cold_compile_seconds()
    for name in SCENARIOS:
        # the fixed-step RK4 kernel here (the NumPy loop runs its grid); the adaptive default
        # has its own line and its work-precision in benchmarks/work_precision.py
        sc = load_scenario(name).with_changes({"solver.method": "rk4"})
        auto = load_scenario(name)
        simulate(replace(auto, duration=0.1), progress=False)  # warm (cache load)
        runs = [simulate(auto, progress=False) for _ in range(args.repeat)]
        fastest = min(runs, key=lambda r: r.wall_seconds)
        simulate(replace(sc, duration=0.1), progress=False)
        best = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            res = simulate(sc, progress=False)
            dt = time.perf_counter() - t0
            best = dt if best is None else min(best, dt)
        per_s = best / sc.duration
        emit(scenario=name, impl="kernel", simulated_seconds=sc.duration, seconds=best,
             seconds_per_simulated_second=per_s, compile_seconds=compile_s, x_final=x_final_of(res),
             kernel_only_seconds=res.wall_seconds, step=res.step, ratio_to_kernel=1.0)
        emit(scenario=name, impl="auto", simulated_seconds=auto.duration, seconds=fastest.wall_seconds,
             seconds_per_simulated_second=fastest.wall_seconds / auto.duration, x_final=x_final_of(fastest),
             steps=fastest.steps, nfev=fastest.nfev, max_dx_vs_kernel=float(np.max(np.abs(
                 np.array(x_final_of(fastest)) - x_final_of(res)))),
             ratio_to_kernel=fastest.wall_seconds / res.wall_seconds, note="kernel seconds, best of --repeat")
        # NumPy reference on a shortened horizon, same grid
        short = replace(sc, duration=args.numpy_horizon)
        kern_short = simulate(short, progress=False)
        loop = ReferenceLoop(short, kern_short.plan)
        t0 = time.perf_counter()
        _, Y = loop.run()
        dt = time.perf_counter() - t0
        xl = loop.local.terms(Y[-1, :2], Y[-1, 2:4])[3]
        xr = loop.remote.terms(Y[-1, 4:7], Y[-1, 7:10])[3]
        xf = [float(v) for v in (*xl, *xr)]
        agree = float(np.max(np.abs(np.array(xf) - x_final_of(kern_short))))
        emit(scenario=name, impl="numpy", simulated_seconds=short.duration, seconds=dt,
             seconds_per_simulated_second=dt / short.duration, compile_seconds=0.0, x_final=xf,
             max_dx_vs_kernel=agree, **{"agrees_1e-6": agree <= 1e-6},
             ratio_to_kernel=(dt / short.duration) / per_s,
             note=f"shortened to {short.duration:g} s, scaled per simulated second")
        try:
            sys.path.insert(0, str(Path(__file__).parent))
            from jitcdde_loop import run_jitcdde
        except ImportError as exc:
            emit(scenario=name, impl="jitcdde", skipped=f"jitcdde not available: {exc}")
            continue
        horizon = min(args.jitcdde_horizon, sc.duration)
        out = run_jitcdde(name, horizon)
        kern_h = x_final_of(simulate(replace(sc, duration=horizon), progress=False))
        agree = float(np.max(np.abs(np.array(out["x_final"]) - kern_h)))
        emit(scenario=name, impl="jitcdde", simulated_seconds=horizon, seconds=out["seconds"],
             seconds_per_simulated_second=out["seconds"] / horizon, compile_seconds=out["compile_seconds"],
             x_final=out["x_final"], max_dx_vs_kernel=agree, **{"agrees_1e-6": agree <= 1e-6},
             ratio_to_kernel=(out["seconds"] / horizon) / per_s)


if __name__ == "__main__":
    main()
