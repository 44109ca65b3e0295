"""Cost of the URDF simulation path (Pinocchio per right-hand side) next to the planar kernel.

Prints, for ``panda-wall`` (3-DOF haptic arm + 7-DOF Panda, 3-D task space) and for
``paper-s1`` through the paper's arms as URDFs (``tests/data/paper-s1-urdf.toml``):
the cost of one right-hand side split into Pinocchio's part and the compiled rest, the
total run time, and the ratio to the compiled planar kernel's right-hand side measured in
the same process. Run: ``.venv/bin/python benchmarks/bench_urdf.py``.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bilateral.scenario import load_scenario
from bilateral.sim.plan import compile_plan
from bilateral.sim.run import simulate
from bilateral.sim.spatial import seconds_per_rhs

ROOT = Path(__file__).resolve().parents[1]


def pinocchio_seconds(chain, q, qd, repeats=5000) -> float:
    best = np.inf
    data = chain.create_data()
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            chain.raw_terms(data, q, qd)
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def main() -> None:
    planar = load_scenario("paper-s1")
    simulate(replace(planar, duration=1.0), progress=False)  # compile
    res = simulate(planar, progress=False)
    planar_rhs = res.wall_seconds / res.nfev
    print(f"planar kernel paper-s1 (150 s): {res.wall_seconds:.3f} s, {res.nfev} RHS, "
          f"{planar_rhs * 1e6:.3f} us per RHS")
    for name in ("panda-wall", str(ROOT / "tests/data/paper-s1-urdf.toml")):
        sc = load_scenario(name)
        plan = compile_plan(sc)
        loc, rem = sc.local.chain(), sc.remote.chain()
        simulate(replace(sc, duration=0.05), progress=False)  # compile the compiled part
        rhs = seconds_per_rhs(plan, loc, rem)
        n = sc.local.dof
        y = plan.y0
        pin_l = pinocchio_seconds(loc, y[:n], y[n:2 * n])
        m = sc.remote.dof
        pin_r = pinocchio_seconds(rem, y[2 * n:2 * n + m], y[2 * n + m:2 * n + 2 * m])
        t0 = time.perf_counter()
        run = simulate(sc, progress=False)
        total = time.perf_counter() - t0
        label = sc.name
        print(f"{label}: {run.message}; step {run.step * 1e3:.4g} ms, {run.steps} steps, {run.nfev} RHS, "
              f"contact events {run.contact_events}")
        print(f"  one RHS {rhs * 1e6:.1f} us = Pinocchio local {pin_l * 1e6:.1f} us + remote {pin_r * 1e6:.1f} us "
              f"+ compiled part and call overhead {max(rhs - pin_l - pin_r, 0) * 1e6:.1f} us; "
              f"{rhs / planar_rhs:.0f}x the planar kernel's RHS")
        print(f"  total run {total:.2f} s ({total / run.nfev * 1e6:.1f} us per RHS including the Python step loop)")


if __name__ == "__main__":
    main()
