"""The compiled core under AddressSanitizer and UndefinedBehaviorSanitizer (``make sanitize``,
part of ``make test``): loads the core built with ``-DBILATERAL_SANITIZE=ON`` from the folder
given, drives every entry point over valid, extreme and malformed input (random states, NaN
and huge numbers, wrong sizes, views outliving their objects), and exits non-zero on a
sanitizer report (it aborts the process) or a failed check. Run as a script, not collected by
pytest: the sanitizer runtime must be preloaded into the interpreter.

    .venv/bin/python tests/sanitized_core.py --write-cases build/sanitize/closed_loops.npz
    LD_PRELOAD=$(gcc -print-file-name=libasan.so) ASAN_OPTIONS=detect_leaks=0 \\
        .venv/bin/python tests/sanitized_core.py build/sanitize

The first command (the plain interpreter) writes the arguments of a few offline closed loops
(every controller kind, a wall, the expression and packet-network delays) from shipped
scenarios, as arrays; the second drives the sanitized core's closed loop over them.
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


CLOSED_LOOP_CASES = "closed_loops.npz"
LOOP_KEYS = ("phi", "local_sigma", "remote_sigma", "shaping", "b", "width", "controller", "forward_code",
             "forward_params", "backward_code", "backward_params", "dmax_forward", "dmax_backward", "rate_limit",
             "state_offsets", "history_offsets", "aux_offsets", "row_offsets")
SIDE_KEYS = ("geometry", "gravity", "is_remote", "torque_limit", "subtask_code", "Q", "c", "subtask_gain",
             "environment", "environment_params")


def write_cases(path: Path) -> None:
    """The arguments of short offline closed loops from shipped scenarios, as plain arrays."""
    from bilateral.batch.compare import controller_variant
    from bilateral.config.scenario import load_scenario
    from bilateral.sim.layout import kernel_index
    from bilateral.sim.plan import compile_plan, fastest_modes

    net = {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}}
    expr = {"kind": "expression", "expr": "0.1 + 0.05*sin(3*t)"}
    base = {name: load_scenario(name).with_duration(0.5).with_changes({"solver.method": "rk4"})
            for name in ("paper-s1", "paper-s3")}
    scenarios = [base["paper-s1"], base["paper-s3"], controller_variant(base["paper-s1"], "wave"),
                 controller_variant(base["paper-s3"], "tdpa"), controller_variant(base["paper-s1"], "pd"),
                 base["paper-s1"].with_changes({"channel": {"forward": net, "backward": expr}})]
    arrays: dict[str, np.ndarray] = {}
    for k, sc in enumerate(scenarios):
        plan = compile_plan(sc, fastest_modes(sc))
        at = kernel_index(plan.n, plan.m, 2)
        width = plan.width if k % 2 == 0 else 0.05  # a width other than 1 m on every other case
        values = dict(phi=plan.phi, local_sigma=plan.lsigma, remote_sigma=plan.rsigma, shaping=plan.shaping_code,
                      b=plan.b, width=width, controller=plan.ctrl, forward_code=plan.fwd_code,
                      forward_params=plan.fwd_params,
                      backward_code=plan.bwd_code, backward_params=plan.bwd_params, dmax_forward=plan.dmax_fwd,
                      dmax_backward=plan.dmax_bwd, rate_limit=plan.rate_limit, state_offsets=at.state,
                      history_offsets=at.history, aux_offsets=at.aux, row_offsets=at.row, t_grid=plan.t_grid,
                      record_index=plan.record_index, y0=plan.y0, op_x=plan.op_x, op_y=plan.op_y)
        if sc.controller.kind != "tdpa":  # the adaptive method's arguments (TDPA runs on RK4)
            auto = compile_plan(sc.with_changes({"solver.method": "auto"}))
            values.update(knots=auto.knots, record_times=auto.record_times, rtol=auto.rtol, atol=auto.atol,
                          max_step=auto.max_step)
        for side, (geometry, gravity, limit) in (("local", (plan.lgeom, plan.lgrav, plan.lB)),
                                                 ("remote", (plan.rgeom, plan.rgrav, plan.rB))):
            values.update({f"{side}.{key}": v for key, v in zip(SIDE_KEYS, (
                geometry, gravity, side == "remote", limit, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain,
                plan.env_code, plan.env_params), strict=True)})
        arrays.update({f"{k}:{key}": np.asarray(v) for key, v in values.items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def _scalar(a: np.ndarray):
    return a.item() if a.ndim == 0 else np.ascontiguousarray(a)


def _malformed_calls(loop, N, y, t_grid, hist, index, out):
    """Calls of the closed loop's entry points with arrays that do not fit (each must raise)."""
    return (lambda: loop.advance_rk4(0, N + 3, True, y, t_grid, *hist, index, 0, out),
            lambda: loop.advance_rk4(0, N, True, y[:-1].copy(), t_grid, *hist, index, 0, out),
            lambda: loop.advance_rk4(0, N, True, y, t_grid, hist[0][:, :2].copy(), hist[1][:, :2].copy(), index, 0,
                                     out),
            lambda: loop.advance_rk4(0, N, True, y, t_grid, *hist, index, index.shape[0] + 1, out),
            lambda: loop.rhs(0.0, y, N + 1, True, t_grid, *hist))


def drive_closed_loops(core, path: Path, rng) -> int:
    """Each case's closed loop run whole with RK4, then its right-hand side at hostile states and
    its entry points with malformed arrays."""
    data = np.load(path, allow_pickle=False)
    cases = sorted({int(key.split(":")[0]) for key in data.files})
    checks = 0
    for k in cases:
        get = {key.split(":", 1)[1]: _scalar(data[key]) for key in data.files if key.startswith(f"{k}:")}
        sides = {side: core.SideModel(**{key: get[f"{side}.{key}"] for key in SIDE_KEYS},
                                      operator_force=[get["op_x"], get["op_y"]]) for side in ("local", "remote")}
        loop = core.ClosedLoop(local=sides["local"], remote=sides["remote"],
                                     **{key: get[key] for key in LOOP_KEYS})
        t_grid, index = get["t_grid"], get["record_index"].astype(np.int64)
        N = t_grid.shape[0] - 1
        hist = [np.zeros((N + 1, loop.history_columns)) for _ in range(2)]
        out = np.full((index.shape[0], int(get["row_offsets"][-1])), np.nan)
        y = get["y0"].astype(float).copy()
        status, _, rec, _ = loop.advance_rk4(0, N, True, y, t_grid, *hist, index, 0, out)
        assert status == 1 and rec == index.shape[0] and np.all(np.isfinite(out)), (k, status, rec)
        checks += 1
        for j in range(100):
            state = rng.uniform(-4, 4, loop.state_size)
            if j % 7 == 0:
                state[rng.integers(state.size)] = np.nan if j % 2 else 1e300
            loop.rhs(float(rng.uniform(0, 0.5)), state, int(rng.integers(0, N + 1)), bool(j % 2), t_grid, *hist)
            checks += 1
        for bad in _malformed_calls(loop, N, y, t_grid, hist, index, out):
            try:
                bad()
            except ValueError:
                checks += 1
            else:
                raise AssertionError(f"case {k}: accepted malformed arrays")
        if "knots" in get:
            cap = 64  # small: the history grows through the needs-room status
            history = [np.zeros(cap), np.zeros((cap, loop.history_columns)), np.zeros((cap, loop.history_columns))]
            rows = np.full((get["record_times"].shape[0], out.shape[1]), np.nan)
            y = get["y0"].astype(float).copy()
            fctl, ictl = np.array([0.0, 1e-3]), np.array([0, 0, 0, 0, 0, 0, 0, -1], dtype=np.int64)
            while True:
                status = loop.advance_adaptive(y, fctl, ictl, *history, get["record_times"], rows, get["knots"],
                                               1e9, get["rtol"], get["atol"], get["max_step"])
                if status != 5:
                    break
                history = [np.concatenate([a, np.zeros_like(a)]) for a in history]
            assert status == 1 and ictl[1] == rows.shape[0] and np.all(np.isfinite(rows)), (k, status, ictl)
            checks += 1
            for bad_ictl in ([10**6, 0, 0, 0, 0, 0, 0, -1], [0, -1, 0, 0, 0, 0, 0, -1], [0, 0, 10**6, 0, 0, 0, 0, -1]):
                try:
                    loop.advance_adaptive(y, fctl, np.array(bad_ictl, dtype=np.int64), *history, get["record_times"],
                                          rows, get["knots"], 1e9, get["rtol"], get["atol"], get["max_step"])
                except ValueError:
                    checks += 1
                else:
                    raise AssertionError(f"case {k}: accepted counters that do not fit: {bad_ictl}")
        aux = loop.aux
        del loop
        assert np.all(np.isfinite(aux) | np.isnan(aux))  # the view kept its owner alive
    return checks


def main() -> int:
    if sys.argv[1] == "--write-cases":
        write_cases(Path(sys.argv[2]))
        return 0
    core = load(Path(sys.argv[1]))
    rng = np.random.default_rng(0)
    checks = 0
    for n in (1, 2, 3, 5, 8):
        for remote in (False, True):
            for manipulability in (False, True):
                limit, m = model(core, n, remote, rng, wall=remote, manipulability=manipulability)
                law = core.SideLaw(model=m, phi=np.array([2.0, 3.0]), sigma=rng.uniform(0.5, 5.0, n), shaping=n % 3,
                                     b=0.8, width=1.0 if remote else 0.05)
                plant = core.SimulatedPlant(model=m)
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
    checks += drive_closed_loops(core, Path(sys.argv[1]) / CLOSED_LOOP_CASES, rng)
    print(f"sanitized core: {checks} checks, no sanitizer report")
    return 0


if __name__ == "__main__":
    sys.exit(main())
