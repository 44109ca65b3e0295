"""Cost of the URDF simulation path next to the planar kernel, and against its Pinocchio
baseline in the same process.

Prints, for ``panda-wall`` (3-DOF haptic arm + 7-DOF Panda, 3-D task space) and for
``paper-s1`` through the paper's arms as URDFs (``tests/data/paper-s1-urdf.toml``):

* each robot's terms (``M``, ``C``, ``g``, frame position, Jacobian, its time variation) from
  the compiled tree (:func:`bilateral.robots.tree_dynamics.tree_terms_into`) and from
  Pinocchio (:meth:`bilateral.robots.urdf.UrdfChain.raw_terms`, six calls through its bindings);
* one right-hand side of the path as it runs (:func:`bilateral.sim.spatial.tree_rhs`, one
  compiled call) and as it ran before (both robots' Pinocchio calls, then
  :func:`bilateral.sim.spatial.spatial_rhs`), and the ratio;
* the whole run with the default adaptive method and with RK4.

Run: ``.venv/bin/python benchmarks/bench_urdf.py``.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bilateral.robots.tree_dynamics import TreeTerms
from bilateral.scenario import load_scenario
from bilateral.sim.plan import compile_plan
from bilateral.sim.run import simulate
from bilateral.sim.spatial import _Loop, seconds_per_rhs, spatial_rhs

ROOT = Path(__file__).resolve().parents[1]


def best_seconds(f, repeats=5000) -> float:
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            f()
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def pinocchio_rhs_seconds(plan, loc, rem) -> float:
    """One right-hand side the way the path ran before the compiled tree terms."""
    loop = _Loop(plan, loc, rem)
    y = plan.y0.copy()
    dy = np.empty_like(y)
    n, m = plan.n, plan.m
    ld, rd = loc.create_data(), rem.create_data()

    def rhs():
        lt = loc.raw_terms(ld, y[:n], y[n:2 * n])
        rt = rem.raw_terms(rd, y[2 * n:2 * n + m], y[2 * n + m:2 * n + 2 * m])
        spatial_rhs(0.0, y, dy, 0, False, *lt, *rt, *loop.constants, y, 0.0, dy)

    rhs()
    return best_seconds(rhs, 2000)


def main() -> None:
    planar = load_scenario("paper-s1")
    simulate(replace(planar, duration=1.0), progress=False)  # compile
    res = simulate(planar, progress=False)
    planar_rhs = res.wall_seconds / res.nfev
    print(f"planar kernel paper-s1 (150 s, auto): {res.wall_seconds:.3f} s, {res.nfev} RHS, "
          f"{planar_rhs * 1e6:.3f} us per RHS in the run")
    for name in ("panda-wall", str(ROOT / "tests/data/paper-s1-urdf.toml")):
        sc = load_scenario(name)
        plan = compile_plan(sc)
        loc, rem = sc.local.chain(), sc.remote.chain()
        simulate(replace(sc, duration=0.05), progress=False)  # compile the compiled part
        n, m = sc.local.dof, sc.remote.dof
        y = plan.y0
        states = ((loc, y[:n], y[n:2 * n]), (rem, y[2 * n:2 * n + m], y[2 * n + m:2 * n + 2 * m]))
        tree_s, pin_s = [], []
        for chain, q, qd in states:
            terms, data = TreeTerms(chain.kinematic_tree()), chain.create_data()
            q, qd = q.copy(), qd.copy()
            tree_s.append(best_seconds(lambda t=terms, q=q, qd=qd: t.evaluate(q, qd)))
            pin_s.append(best_seconds(lambda c=chain, d=data, q=q, qd=qd: c.raw_terms(d, q, qd)))
        rhs = seconds_per_rhs(plan, loc, rem)
        rhs_pin = pinocchio_rhs_seconds(plan, loc, rem)
        print(f"{sc.name}:")
        print(f"  robot terms: compiled tree {tree_s[0] * 1e6:.2f} + {tree_s[1] * 1e6:.2f} us (local + remote, "
              f"one Python call each), Pinocchio {pin_s[0] * 1e6:.2f} + {pin_s[1] * 1e6:.2f} us")
        print(f"  one RHS: compiled tree path {rhs * 1e6:.2f} us, Pinocchio path {rhs_pin * 1e6:.2f} us "
              f"(ratio {rhs_pin / rhs:.1f}); {rhs / planar_rhs:.1f}x the planar kernel's RHS")
        for method in ("auto", "rk4"):
            run_sc = sc.with_changes({"solver.method": method})
            simulate(replace(run_sc, duration=0.05), progress=False)
            best = np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                run = simulate(run_sc, progress=False)
                best = min(best, time.perf_counter() - t0)
            print(f"  {method}: {run.message}; {run.steps} steps, {run.nfev} RHS, contact events "
                  f"{run.contact_events}; whole simulate() {best:.3f} s (best of 3), "
                  f"{best / run.nfev * 1e6:.1f} us per RHS in the whole run")


if __name__ == "__main__":
    main()
