"""The compiled core under AddressSanitizer and UndefinedBehaviorSanitizer (``make sanitize``,
part of ``make test``): loads the core built with ``-DBILATERAL_SANITIZE=ON`` from the folder
given, drives every entry point over valid, extreme and malformed input (random states, NaN
and huge numbers, wrong sizes, views outliving their objects), and exits non-zero on a
sanitizer report (it aborts the process) or a failed check. Run as a script, not collected by
pytest: the sanitizer runtime must be preloaded into the interpreter.

    LD_PRELOAD=$(gcc -print-file-name=libasan.so) ASAN_OPTIONS=detect_leaks=0 \\
        .venv/bin/python tests/sanitized_core.py build/sanitize
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np


def load(folder: Path):
    path = next(folder.glob("_core*.so"))
    spec = importlib.util.spec_from_file_location("_core", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def model(core, n: int, remote: bool, rng, *, wall: bool = False, manipulability: bool = False):
    geometry = np.vstack([rng.uniform(0.2, 1.0, n), rng.uniform(0.1, 1.0, n), rng.uniform(0.5, 2.0, n),
                          rng.uniform(0.0, 0.1, n)])
    table = np.array([1.0, 1.0, 7.0, 3.0, 0.0, 1.0, 2.0, 0.0, 1.0, -1.0])  # a 3-point table
    hann = np.array([2.0, 2.0, 3.0, 1.5, 0.5, 1.0, 0.0, 1.0, 0.25])  # a Hann pulse plus a constant
    limit = rng.uniform(1, 20, n)
    return limit, core.SideModel(geometry=geometry, gravity=9.81, is_remote=remote, torque_limit=limit,
                          subtask_code=1 if manipulability else 0, Q=np.eye(n), c=rng.uniform(-1, 1, n),
                          subtask_gain=0.5, environment=1 if wall else 0,
                          environment_params=np.array([0.8, 1.0, 0.0, 5000.0, 10.0]), operator_force=[table, hann])


def main() -> int:
    core = load(Path(sys.argv[1]))
    rng = np.random.default_rng(0)
    checks = 0
    for n in (1, 2, 3, 5, 8):
        for remote in (False, True):
            for manipulability in (False, True):
                limit, m = model(core, n, remote, rng, wall=remote, manipulability=manipulability)
                law = core.PlanarLaw(model=m, phi=np.array([2.0, 3.0]), sigma=rng.uniform(0.5, 5.0, n), shaping=n % 3,
                                     b=0.8)
                plant = core.SimulatedPlanar(model=m)
                views = (law.X, law.tau, law.M, law.J, law.coordination, law.operator_encoding(0))
                for k in range(200):
                    y = rng.uniform(-4, 4, 2 * n)
                    if k % 17 == 0:
                        y[rng.integers(2 * n)] = np.nan if k % 2 else 1e300
                    peer = None if k % 5 == 0 else rng.uniform(-2, 2, 2)
                    law.outputs(rng.uniform(0, 10), y, peer)
                    tau = np.array(law.tau)
                    finite = np.isfinite(tau)
                    assert np.all(np.abs(tau[finite]) <= limit[finite])  # eq. (2), whatever the state
                    assert np.all(finite) or not np.all(np.isfinite(y))  # non-finite only from a non-finite state
                    state = rng.uniform(-1, 1, 2 * n)
                    plant.step(k * 1e-3, 1e-3, state, tau if np.all(np.isfinite(tau)) else np.zeros(n))
                    checks += 1
                law.operator_encoding(0)[3] = 4.0  # a table point set in place, through a view
                del law, plant, m
                assert all(np.all(np.isfinite(v) | np.isnan(v)) for v in views)  # the views kept their owner alive
    for bad in (dict(geometry=np.zeros((4, 0))), dict(torque_limit=np.zeros(2)),
                dict(operator_force=[np.array([5.0, 0.0, 1.0, 1.0]), np.array([1.0, 0.0, 1.0, 1.0])]),
                dict(operator_force=[np.array([1.0, 1.0, 99.0, 2.0]), np.array([1.0, 0.0, 1.0, 1.0])])):
        kwargs = dict(geometry=np.ones((4, 2)), gravity=9.81, is_remote=False, torque_limit=np.ones(2),
                      subtask_code=0, Q=np.eye(2), c=np.zeros(2), subtask_gain=0.0, environment=0,
                      environment_params=np.zeros(5),
                      operator_force=[np.array([1.0, 0.0, 1.0, 0.0]), np.array([1.0, 0.0, 1.0, 0.0])])
        kwargs.update(bad)
        try:
            core.SideModel(**kwargs)
        except ValueError:
            checks += 1
        else:
            raise AssertionError(f"accepted a malformed model: {bad}")
    print(f"sanitized core: {checks} checks, no sanitizer report")
    return 0


if __name__ == "__main__":
    sys.exit(main())
