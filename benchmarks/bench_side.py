"""The cost of one tick of a live side (:meth:`bilateral.live.side.Side.step`: the law at the
state, the plant over the tick, the law at the new state), in this process, for the planar
paper-s1 and the URDF panda-wall, each side coupled to a held peer position.

Prints one JSON line per side: ``{"scenario", "side", "driver", "us_per_tick", "ratio_to_planar_local"}``
(the ratio against paper-s1's local side measured in the same process), best of 5 runs of
``--ticks`` ticks each.

    .venv/bin/python benchmarks/bench_side.py [--ticks 2000]
"""

from __future__ import annotations

import argparse
import json
import time

from bilateral.config.scenario import load_scenario
from bilateral.live.side import Side


def us_per_tick(side: Side, ticks: int) -> float:
    peer = side.robot.X.copy()
    for _ in range(50):  # compile / load, warm the caches
        side.step(peer, 0.0)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(ticks):
            side.step(peer, 0.0)
        best = min(best, time.perf_counter() - t0)
    return 1e6 * best / ticks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=2000)
    args = ap.parse_args()
    baseline = None
    for name in ("paper-s1", "panda-wall"):
        sc = load_scenario(name)
        for which in ("local", "remote"):
            us = us_per_tick(Side(sc, which), args.ticks)
            baseline = baseline or us
            print(json.dumps({"scenario": name, "side": which, "driver": "simulated", "us_per_tick": us,
                              "ratio_to_planar_local": us / baseline}), flush=True)
    try:  # the Panda on MuJoCo (the mujoco extra): its own dynamics, 4 substeps per tick
        from bilateral.live.drivers import MujocoRobot

        sc = load_scenario("panda-wall")
        us = us_per_tick(Side(sc, "remote", driver=MujocoRobot(sc, "remote")), args.ticks)
        print(json.dumps({"scenario": "panda-wall", "side": "remote", "driver": "mujoco", "us_per_tick": us,
                          "ratio_to_planar_local": us / baseline}), flush=True)
    except ValueError as exc:  # DriverError: the mujoco extra is not installed
        print(json.dumps({"driver": "mujoco", "skipped": str(exc)}), flush=True)


if __name__ == "__main__":
    main()
