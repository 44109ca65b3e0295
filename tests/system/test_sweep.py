"""Sweeps: the grid and its validation, overrides and seeds, point statuses, and ``run_sweep`` on
Dask -- a LocalCluster, a scheduler and workers as separate processes, a worker killed mid-sweep,
the sweep itself killed with SIGKILL and resumed, two sweeps into one folder, unreadable parts,
the bookkeeping of a long sweep and the options that are refused.

Every point runs paper-s1 cut to a few seconds (~0.01 s a point on the compiled core, which
worker processes load at import: nothing compiles at run time).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bilateral.batch.sweep import (
    BACKWARD_SEED_OFFSET,
    METRIC_COLUMNS,
    Axis,
    SweepError,
    apply_overrides,
    base_table,
    build_points,
    evaluate_point,
    make_spec,
    parse_vary,
    run_batch,
)
from bilateral.batch.sweep_runner import SweepWarning, read_results, run_sweep
from bilateral.cli import main
from bilateral.config.scenario import load_scenario, parse_scenario
from bilateral.model.channel import RandomDelay, evaluate_delay
from bilateral.sim.plan import StepWarning
from bilateral.sim.run import simulate
from conftest import shortened

DURATION = 3.0
DASK = Path(sys.executable).with_name("dask")  # the venv's `dask` command
LOOPBACK = "127.0.0.1"
CLI_SWEEP = ["sweep", "paper-s1", "--duration", "3", "--vary", "controller.phi=0.5:4:30", "--workers", "1",
             "--batch-size", "2", "--quiet", "--no-figures"]


# --------------------------------------------------------------------------------------- helpers


@pytest.fixture(scope="module")
def base() -> dict:
    return base_table(shortened("paper-s1", DURATION))


@pytest.fixture(scope="module")
def kernels(base):
    """One point evaluated here first (the imports warm) before any worker process starts."""
    assert evaluate_point(base)["status"] == "bounded"


def _canon(row: dict, drop=("point_seconds",)) -> dict:
    """A row with floats as their exact bits (NaN == NaN), without the timing column."""
    return {k: (v.hex() if isinstance(v, float) else v) for k, v in row.items() if k not in drop}


def _exact(rows: list[dict]) -> list[dict]:
    return [_canon(r, drop=()) for r in rows]


def _metrics(row: dict) -> dict:
    return _canon({k: row[k] for k in METRIC_COLUMNS})


def _parts(out: Path) -> list[Path]:
    return sorted((out / "parts").glob("part-*.parquet")) if (out / "parts").is_dir() else []


def _part_rows(out: Path) -> list[dict]:
    """Every row of every part file (each must be a whole, readable parquet file)."""
    return [row for part in _parts(out) for row in pq.read_table(part).to_pylist()]


def _results(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


def _assert_one_row_per_point(out: Path, spec) -> list[dict]:
    rows = _results(out)
    expected = [spec.point_id(p) for p in spec.points()]
    assert [r["point"] for r in rows] == list(range(len(expected)))
    assert [r["point_id"] for r in rows] == expected  # unique: the grid's ids are distinct
    assert len(set(expected)) == len(expected)
    # the parts hold every point exactly once too (no batch was written twice)
    part_ids = [r["point_id"] for r in _part_rows(out)]
    assert sorted(part_ids) == sorted(expected)
    return rows


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def _popen(cmd: list, log: Path, err: Path | None = None) -> subprocess.Popen:
    """Start ``cmd`` in its own session (so its process group can be signalled), output to files."""
    with open(log, "wb") as out, open(err or os.devnull, "wb") as errfh:  # the child keeps its own copies
        return subprocess.Popen([str(c) for c in cmd], stdout=out, stderr=errfh if err else subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)


def _run(cmd: list, tmp: Path, name: str, timeout: float = 150.0) -> tuple[int, str, str]:
    """Run ``cmd`` to completion (bounded); on a timeout its whole process group is killed."""
    out, err = tmp / f"{name}.out", tmp / f"{name}.err"
    proc = _popen(cmd, out, err)
    try:
        rc = proc.wait(timeout=timeout)
    finally:
        _stop([proc])
    return rc, out.read_text(), err.read_text()


def _group_alive(pgid: int) -> bool:
    """Whether any non-zombie process of the process group ``pgid`` still runs."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            return True
    return False


def _stop(procs: list[subprocess.Popen], timeout: float = 10.0) -> None:
    """SIGTERM each process group, wait (bounded), then SIGKILL what is left."""
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for p in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=timeout)


def _wait_for_workers(addr: str, n: int, procs: list[subprocess.Popen], logs: Path, timeout: float = 90.0) -> None:
    from distributed import Client

    deadline = time.monotonic() + timeout
    while True:
        dead = [p.args for p in procs if p.poll() is not None]
        if dead:
            raise RuntimeError(f"dask process exited early: {dead}; logs in {logs}")
        try:
            with Client(addr, timeout="3s") as client:
                client.wait_for_workers(n, timeout=max(1.0, deadline - time.monotonic()))
                return
        except (OSError, TimeoutError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


@contextlib.contextmanager
def dask_processes(tmp: Path, n_workers: int = 2):
    """A `dask scheduler` and ``n_workers`` `dask worker` processes on loopback; yields
    ``(address, worker processes)`` and always stops them."""
    port = _free_port()
    addr = f"tcp://{LOOPBACK}:{port}"
    logs = tmp / "dask-logs"
    logs.mkdir(parents=True, exist_ok=True)
    procs: list[subprocess.Popen] = []
    try:
        # --no-dashboard still serves /health etc. on 0.0.0.0 (8787 for the scheduler) unless told
        # where: keep that HTTP server on loopback too, on a free port
        http = ["--no-dashboard", "--dashboard-address", f"{LOOPBACK}:0"]
        procs.append(_popen([DASK, "scheduler", "--host", LOOPBACK, "--port", port, *http], logs / "scheduler.log"))
        for i in range(n_workers):
            procs.append(_popen([DASK, "worker", addr, "--nthreads", 1, "--nworkers", 1, "--no-nanny",
                                 *http, "--host", LOOPBACK, "--name", f"w{i}", "--death-timeout", 60,
                                 "--local-directory", tmp / f"worker-{i}"], logs / f"worker-{i}.log"))
        _wait_for_workers(addr, n_workers, procs, logs)
        yield addr, procs[1:]
    finally:
        # workers first, while the scheduler is up: a worker whose scheduler closes under it may
        # hang in its own close until it is killed
        _stop(procs[1:])
        _stop(procs[:1])


@pytest.fixture(scope="module")
def remote_scheduler(tmp_path_factory, kernels):
    with dask_processes(tmp_path_factory.mktemp("dask")) as (addr, _):
        yield addr


# ------------------------------------------------------------------------------- 1. spec parsing


def test_linear_axis_has_count_values_with_both_ends():
    axis = parse_vary("controller.phi=0.5:4:8")
    assert axis.path == "controller.phi"
    assert axis.values == (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)  # both ends, evenly spaced
    # values are shown as typed (12 significant digits): 0.2:1:5 gives 0.6, not 0.6000000000000001
    assert parse_vary("controller.phi=0.2:1:5").values == (0.2, 0.4, 0.6, 0.8, 1.0)
    assert all(type(v) is float for v in axis.values)


def test_list_axis_parses_numbers_and_strings():
    axis = parse_vary("channel.forward.kind=1,2.5,foo")
    assert axis.values == (1, 2.5, "foo")
    assert [type(v) for v in axis.values] == [int, float, str]


def test_grid_is_the_product_first_axis_slowest_each_point_repeated_over_seeds(base):
    spec = make_spec(base, ["controller.phi=1,2,3", "controller.b=0.5,1"], [], 3)
    points = spec.points()
    expected = [(phi, b, s) for phi, b in itertools.product((1, 2, 3), (0.5, 1)) for s in (0, 1, 2)]
    assert [(*p.values, p.seed) for p in points] == expected
    assert [p.index for p in points] == list(range(18))
    assert spec.overrides(points[7]) == {"controller.phi": 2, "controller.b": 0.5}
    assert len({spec.point_id(p) for p in points}) == 18
    # without --seeds: one point per grid value, the scenario's own seed
    assert [p.seed for p in make_spec(base, ["controller.phi=1,2"], [], None).points()] == [None, None]


BAD_SPECS = [
    pytest.param(["controler.phi=1,2"], [], None, "unknown path 'controler.phi'", id="unknown-path"),
    pytest.param(["controller.gain=1"], [], None, "controller.gain=1.*unknown key 'gain'", id="unknown-key"),
    pytest.param(["controller.phi=a"], [], None, "controller.phi = 'a': expected a number", id="wrong-type"),
    # only the last point is invalid: still refused before the first one runs
    pytest.param(["controller.phi=1,2,a"], [], None, r"point 2 \(controller.phi='a'\)", id="last-point-invalid"),
    pytest.param(["controller.phi=1,2", "controller.phi=3"], [], None, "varied twice.*'controller.phi'",
                 id="varied-twice"),
    pytest.param([], [], 0, "--seeds 0: expected an integer >= 1", id="seeds-0"),
    pytest.param([], ["controler.phi=1"], None, "unknown path 'controler.phi'", id="set-unknown-path"),
    # each value is valid with the other axis at its first value; only the pair is not (a small
    # grid checks every point)
    pytest.param(["channel.forward.offset=0.3,0.05", "channel.forward.amplitude=0.05,0.2"], [], None,
                 r"point 3 \(channel.forward.offset=0.05, channel.forward.amplitude=0.2\).*delay cannot be negative",
                 id="invalid-combination"),
]


@pytest.fixture
def nothing_runs(monkeypatch):
    """Any simulation or sweep execution fails the test."""
    def boom(*args, **kwargs):
        raise AssertionError("something ran before the sweep was validated")

    monkeypatch.setattr("bilateral.batch.sweep.simulate", boom)
    monkeypatch.setattr("bilateral.batch.sweep.evaluate_point", boom)
    monkeypatch.setattr("bilateral.batch.sweep_runner.run_sweep", boom)


@pytest.mark.parametrize(("vary", "sets", "seeds", "message"), BAD_SPECS)
def test_invalid_spec_raises_sweep_error_before_anything_runs(base, nothing_runs, vary, sets, seeds, message):
    with pytest.raises(SweepError, match=message):
        make_spec(base, vary, sets, seeds)


# --seeds 0 on the command line is a usage error of the argument parser (cli.py), not of make_spec
BAD_SWEEP_COMMANDS = [p for p in BAD_SPECS if p.id != "seeds-0"]


@pytest.mark.parametrize(("vary", "sets", "seeds", "message"), BAD_SWEEP_COMMANDS)
def test_invalid_sweep_command_exits_2_and_writes_nothing(tmp_path, capsys, nothing_runs, vary, sets, seeds,
                                                          message):
    out = tmp_path / "out"
    argv = ["sweep", "paper-s1", "--duration", "3", "--out", str(out), "--quiet", "--no-figures"]
    argv += [a for v in vary for a in ("--vary", v)] + [a for s in sets for a in ("--set", s)]
    argv += [] if seeds is None else ["--seeds", str(seeds)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bilateral sweep: ") and re.search(message, err)
    assert not out.exists()


def test_an_axis_with_repeated_values_is_refused_or_gives_one_row_per_point(base, kernels, tmp_path):
    try:
        spec = make_spec(base, ["controller.phi=2:2:3"], [], None)
    except SweepError:
        return  # refusing the grid up front is a fix too
    points = spec.points()
    assert len(points) == 3
    # what run_sweep does with one batch: a part, then read_results
    (tmp_path / "parts").mkdir()
    pq.write_table(pa.Table.from_pylist(run_batch(spec.base, spec.axes, points)),
                   tmp_path / "parts" / "part-0.parquet")
    assert [r["point"] for r in read_results(tmp_path)] == [0, 1, 2]


# ---------------------------------------------------------------------- 2. overrides and seeds


def test_switching_a_sinusoid_to_random_keeps_offset_and_amplitude_and_drops_the_rest(base):
    raw = apply_overrides(base, {"channel.forward.kind": "random"})
    assert raw["channel"]["forward"] == {"kind": "random", "offset": 0.1, "amplitude": 0.1}
    assert raw["channel"]["backward"] == base["channel"]["backward"]  # untouched
    assert base["channel"]["forward"]["kind"] == "sinusoid"  # the base is not modified
    assert parse_scenario(raw).forward == RandomDelay(offset=0.1, amplitude=0.1, seed=base["seed"])


def test_seeds_reach_the_random_profiles(base, kernels):
    spec = make_spec(base, [], ["channel.forward.kind=random", "channel.backward.kind=random"], 3)
    for point in spec.points():
        s = point.seed
        sc = parse_scenario(apply_overrides(spec.base, spec.overrides(point), s))
        assert sc.seed == s
        assert sc.forward == RandomDelay(offset=0.1, amplitude=0.1, seed=s)
        assert sc.backward == RandomDelay(offset=0.1, amplitude=0.1, seed=s + BACKWARD_SEED_OFFSET)
    # and into the run: the recorded delays are those profiles (here seed 2)
    assert point.seed == 2
    tr = simulate(sc, progress=False).trajectory
    assert tr["d_forward"] == pytest.approx(evaluate_delay(RandomDelay(0.1, 0.1, seed=2), tr.t), abs=1e-12)
    assert tr["d_backward"] == pytest.approx(
        evaluate_delay(RandomDelay(0.1, 0.1, seed=2 + BACKWARD_SEED_OFFSET), tr.t), abs=1e-12)
    assert not np.allclose(tr["d_forward"], tr["d_backward"])


def test_different_seeds_give_different_rows_the_same_seed_the_same_row(base, kernels):
    spec = make_spec(base, [], ["channel.forward.kind=random", "channel.backward.kind=random"], 3)
    first = run_batch(spec.base, spec.axes, spec.points())
    again = run_batch(spec.base, spec.axes, spec.points())
    assert [r["seed"] for r in first] == [0, 1, 2]
    assert all(r["status"] == "bounded" for r in first)
    assert [_canon(r) for r in first] == [_canon(r) for r in again]  # bit for bit
    finals = [r["final_position_error"] for r in first]
    assert len(set(finals)) == 3, finals
    assert len({tuple(_metrics(r).items()) for r in first}) == 3


# ------------------------------------------------------------------------------------- 3. statuses


def test_full_length_paper_s1_point_converges(kernels):
    row = evaluate_point(base_table(load_scenario("paper-s1")))
    assert row["status"] == "converged", row
    assert 0 < row["time_to_converge_1mm"] < 150 and row["final_position_error"] < 1e-3
    assert row["message"] == "finished at t = 150 s"


def test_short_point_is_bounded(base, kernels):
    row = evaluate_point(base)
    assert row["status"] == "bounded", row
    assert math.isnan(row["time_to_converge_1mm"]) and math.isfinite(row["final_position_error"])
    assert set(row) == set(METRIC_COLUMNS)


def test_diverging_point_is_diverged(base, kernels):
    raw = apply_overrides(base, {"controller.sigma_remote": 62.4, "remote.torque_limit": 1e6, "solver.step": 0.01})
    # the plan warns that this step is beyond the RK4 stability limit -- that is the point
    with pytest.warns(StepWarning, match="exceeds the RK4 stability limit"):
        row = evaluate_point(raw)
    assert row["status"] == "diverged", row
    assert row["message"].startswith("diverged at t = ")


def test_point_that_raises_is_failed_with_the_message(base):
    row = evaluate_point(dict(base, duration=-1.0))
    assert row["status"] == "failed"
    assert row["message"].startswith("ScenarioError: duration = -1") and "expected a number > 0" in row["message"]
    assert set(row) == set(METRIC_COLUMNS) and math.isnan(row["final_position_error"])


def test_a_failed_point_does_not_stop_its_batch(base, kernels):
    axes = (Axis("duration", (DURATION, -1.0, 2.0)),)  # not validated: run_batch gets it as is
    rows = run_batch(base, axes, build_points(axes, None))
    assert [r["status"] for r in rows] == ["bounded", "failed", "bounded"]
    assert "duration" in rows[1]["message"]


# ------------------------------------------------------------------------- 4. run_sweep, LocalCluster


# run_sweep's LocalCluster(dashboard_address=None) still starts the scheduler's HTTP server on
# 127.0.0.1:8787. When another Dask scheduler on this machine holds that port (a concurrent sweep),
# distributed moves it to a random port and says so with a UserWarning, and the socket of the
# failed bind (unbound: laddr 0.0.0.0:0) is left to the garbage collector, a ResourceWarning that
# pytest reports as unraisable. Both harmless (nothing here uses that server); filtered this narrowly.
PORT_8787_BUSY = "ignore:Port 8787 is already in use:UserWarning"
FAILED_BIND_SOCKET = (r"ignore:Exception ignored in. <socket.socket fd=\d+, family=2, type=1, proto=6, "
                      r"laddr=\('0.0.0.0', 0\)>:pytest.PytestUnraisableExceptionWarning")


@pytest.mark.slow
@pytest.mark.filterwarnings(PORT_8787_BUSY)
@pytest.mark.filterwarnings(FAILED_BIND_SOCKET)
def test_run_sweep_on_a_local_cluster_writes_one_row_per_point_and_resumes(base, kernels, tmp_path):
    spec = make_spec(base, ["controller.phi=1:3:3", "controller.sigma_remote=6:9:4"], [], None)
    out = tmp_path / "sweep"
    summary = run_sweep(spec, out, workers=2, progress=False)
    assert summary["points"] == 12 and summary["computed"] == 12 and summary["resumed"] == 0
    rows = _assert_one_row_per_point(out, spec)
    table = pq.read_table(out / "results.parquet")
    for col in ("point", "point_id", "seed", "controller.phi", "controller.sigma_remote", *METRIC_COLUMNS):
        assert col in table.column_names, col
    assert [(r["controller.phi"], r["controller.sigma_remote"]) for r in rows] == \
        list(itertools.product((1.0, 2.0, 3.0), (6.0, 7.0, 8.0, 9.0)))
    assert {r["status"] for r in rows} == {"bounded"} and summary["statuses"] == {"bounded": 12}
    assert _exact(read_results(out)) == _exact(rows)

    again = run_sweep(spec, out, workers=2, progress=False)
    assert again["computed"] == 0 and again["resumed"] == 12
    assert _exact(_results(out)) == _exact(rows)  # identical rows (not recomputed: even point_seconds)

    other = make_spec(base, ["controller.phi=1:3:4", "controller.sigma_remote=6:9:4"], [], None)
    with pytest.raises(SweepError, match=r"holds another sweep.*fingerprint"):
        run_sweep(other, out, workers=2, progress=False)
    assert _exact(_results(out)) == _exact(rows)


# ------------------------------------------------- 5./6. a scheduler and workers as separate processes


@pytest.mark.slow
def test_run_sweep_on_a_remote_scheduler_runs_every_point_once(base, remote_scheduler, tmp_path):
    spec = make_spec(base, ["controller.phi=0.5:4:10", "controller.b=0.25,0.5,0.75,1"], [], None)
    out = tmp_path / "sweep"
    summary = run_sweep(spec, out, scheduler=remote_scheduler, batch_size=2, progress=False)
    assert summary["points"] == 40 and summary["computed"] == 40 and summary["resumed"] == 0
    assert len(_parts(out)) == 20
    _assert_one_row_per_point(out, spec)


@pytest.mark.slow
def test_sweeps_sharing_a_scheduler_do_not_share_results(base, remote_scheduler, tmp_path):
    from distributed import Client

    first = make_spec(base, ["controller.phi=1,2"], [], None)  # 3 s points
    second = make_spec(dict(base, duration=4.0), ["controller.phi=1,2"], [], None)  # same grid, 4 s points
    assert first.fingerprint() != second.fingerprint()
    with Client(remote_scheduler, timeout="30s") as other:
        # the first sweep, still running on the shared scheduler: exactly the task run_sweep submits
        points = first.points()
        held = other.submit(run_batch, first.base, first.axes, points, pure=False,
                            key=f"bilateral-batch-{first.point_id(points[0])}")
        assert [r["message"] for r in held.result(timeout=60)] == ["finished at t = 3 s"] * 2
        run_sweep(second, tmp_path / "second", scheduler=remote_scheduler, batch_size=2, progress=False)
    assert [r["message"] for r in _results(tmp_path / "second")] == ["finished at t = 4 s"] * 2


@pytest.mark.slow
def test_sweep_survives_a_worker_killed_mid_sweep(base, kernels, tmp_path):
    # 20 s points (~0.15 s each) so that the sweep is still running when the worker dies
    spec = make_spec(dict(base, duration=20.0), ["controller.phi=0.5:4:20", "controller.b=0.5,1"], [], None)
    out = tmp_path / "sweep"
    with dask_processes(tmp_path) as (addr, workers):
        outcome: dict = {}

        def target():
            try:
                outcome["summary"] = run_sweep(spec, out, scheduler=addr, batch_size=2, progress=False)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the test thread
                outcome["error"] = exc

        thread = threading.Thread(target=target, daemon=True)
        thread.start()
        deadline = time.monotonic() + 90
        while not _parts(out) and thread.is_alive():
            assert time.monotonic() < deadline, "no part written in 90 s"
            time.sleep(0.01)
        workers[0].send_signal(signal.SIGKILL)
        parts_at_kill = len(_parts(out))
        assert workers[0].wait(timeout=10) == -signal.SIGKILL
        thread.join(timeout=120)
        assert not thread.is_alive(), "the sweep did not finish after the worker was killed"
    if "error" in outcome:
        raise outcome["error"]
    assert 1 <= parts_at_kill < 20, "the worker was not killed mid-sweep"
    assert outcome["summary"]["computed"] == 40
    _assert_one_row_per_point(out, spec)


# ------------------------------------------------------------------- 7. kill -9 the sweep and resume


@pytest.mark.slow
def test_sweep_killed_with_sigkill_resumes_to_the_uninterrupted_result(kernels, tmp_path):
    def command(out: Path) -> list:
        return [sys.executable, "-m", "bilateral.cli", *CLI_SWEEP, "--out", str(out)]

    ref, out = tmp_path / "reference", tmp_path / "resumed"
    rc, _, err = _run(command(ref), tmp_path, "reference")
    assert rc == 0, err
    reference = _results(ref)
    assert len(reference) == 30

    proc = _popen(command(out), tmp_path / "killed.log")  # its own session: the cluster's workers too
    try:
        deadline = time.monotonic() + 120
        while len(_parts(out)) < 2:
            assert proc.poll() is None, (tmp_path / "killed.log").read_text()
            assert time.monotonic() < deadline, "fewer than 2 parts in 120 s"
            time.sleep(0.002)
        os.killpg(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    deadline = time.monotonic() + 10
    while _group_alive(proc.pid):  # the LocalCluster's nanny and worker processes are gone too
        assert time.monotonic() < deadline, "processes of the killed sweep survived"
        time.sleep(0.05)

    killed_rows = _part_rows(out)  # whole parts only: every one reads
    assert 4 <= len(killed_rows) < 30, "the sweep was not killed mid-way"
    # leftovers of an interrupted write are not parts
    (out / "parts" / ".part-0123456789abcdef.parquet.99999.tmp").write_bytes(b"PAR1 half a file")
    (out / "parts" / "part-0123456789abcdef.parquet.tmp").write_bytes(b"PAR1 half a file")

    rc, stdout, err = _run(command(out), tmp_path, "resume")
    assert rc == 0, err
    assert stdout.startswith(f"30 points ({len(killed_rows)} already done, {30 - len(killed_rows)} computed)")

    rows = _results(out)
    assert len(rows) == 30 and [r["point"] for r in rows] == list(range(30))
    assert len({r["point_id"] for r in rows}) == 30
    part_rows = _part_rows(out)
    assert len(part_rows) == 30 and {r["point_id"] for r in part_rows} == {r["point_id"] for r in rows}
    assert [_canon(r) for r in rows] == [_canon(r) for r in reference]


def test_switching_the_subtask_off_drops_its_fields(base):
    raw = apply_overrides(base, {"subtask.kind": "none"})
    assert raw["subtask"] == {"kind": "none"}
    assert parse_scenario(raw).subtask.kind == "none"


# ------------------------------------------------------------------- 8. two sweeps, one folder


def test_point_id_is_a_hash_of_the_whole_resolved_point(base):
    three = make_spec(base, ["controller.phi=1,2"], [], None)
    four = make_spec(dict(base, duration=4.0), ["controller.phi=1,2"], [], None)  # same grid, other base
    ids3, ids4 = [three.point_id(p) for p in three.points()], [four.point_id(p) for p in four.points()]
    assert len(set(ids3 + ids4)) == 4
    assert ids3 == [make_spec(base, ["controller.phi=1,2"], [], None).point_id(p) for p in three.points()]
    # the same resolved scenario has the same key, however the sweep reached it
    via_set = make_spec(base, ["controller.b=1"], ["controller.phi=1.0"], None)  # b = 1 is the base's own
    assert via_set.point_id(via_set.point(0)) == ids3[0]


@pytest.mark.slow
def test_a_second_sweep_into_a_folder_in_use_fails_at_once_and_the_first_is_intact(base, remote_scheduler,
                                                                                   tmp_path):
    # 20 s points (~0.15 s each) one at a time: the first sweep is still running when the second starts
    spec = make_spec(dict(base, duration=20.0), ["controller.phi=0.5:4:16"], [], None)
    out = tmp_path / "sweep"
    outcome: dict = {}

    def first():
        try:
            outcome["summary"] = run_sweep(spec, out, scheduler=remote_scheduler, batch_size=1, progress=False)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the test thread
            outcome["error"] = exc

    thread = threading.Thread(target=first, daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not _parts(out) and thread.is_alive():
        assert time.monotonic() < deadline, "no part written in 60 s"
        time.sleep(0.01)
    with pytest.raises(SweepError, match=r"another sweep holds .*sweep"):
        run_sweep(spec, out, scheduler=remote_scheduler, batch_size=1, progress=False)  # the very same sweep
    # refused while the first still runs: it did not wait for the first's lock
    assert thread.is_alive(), "the first sweep had finished: nothing was tested"
    thread.join(timeout=120)
    if "error" in outcome:
        raise outcome["error"]
    assert outcome["summary"]["computed"] == 16
    _assert_one_row_per_point(out, spec)  # no point computed or written twice


def test_a_resume_never_takes_another_sweeps_rows_for_its_own(base, remote_scheduler, tmp_path):
    three = make_spec(base, ["controller.phi=1,2"], [], None)
    four = make_spec(dict(base, duration=4.0), ["controller.phi=1,2"], [], None)  # same varied values
    out = tmp_path / "sweep"
    # rows of the 3 s sweep in the folder of the 4 s one, as two sweeps started at once leave them
    (out / "parts").mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(run_batch(three.base, three.axes, three.points())),
                   out / "parts" / "part-0.parquet")
    summary = run_sweep(four, out, scheduler=remote_scheduler, progress=False)
    assert summary["resumed"] == 0 and summary["computed"] == 2
    assert [r["message"] for r in _results(out)] == ["finished at t = 4 s"] * 2
    assert [r["point_id"] for r in _results(out)] == [four.point_id(p) for p in four.points()]


def test_an_unreadable_part_is_ignored_with_a_warning_and_its_points_recomputed(base, remote_scheduler, tmp_path):
    spec = make_spec(base, ["controller.phi=1:3:6"], [], None)
    out = tmp_path / "sweep"
    run_sweep(spec, out, scheduler=remote_scheduler, batch_size=2, progress=False)
    reference = _results(out)
    parts = _parts(out)
    assert len(parts) == 3
    truncated, garbage = parts[0], parts[1]
    truncated.write_bytes(truncated.read_bytes()[: truncated.stat().st_size // 2])  # a half-written file
    garbage.write_bytes(b"PAR1 not a parquet file PAR1")
    with pytest.warns(SweepWarning, match="cannot be read.*its points are recomputed") as caught:
        summary = run_sweep(spec, out, scheduler=remote_scheduler, batch_size=2, progress=False)
    assert len([w for w in caught if issubclass(w.category, SweepWarning)]) == 2
    assert summary["resumed"] == 2 and summary["computed"] == 4 and len(summary["ignored_parts"]) == 2
    assert [_metrics(r) for r in _assert_one_row_per_point(out, spec)] == [_metrics(r) for r in reference]
    assert sorted(p.name for p in (out / "parts").glob("*.corrupt")) == sorted(
        p.name + ".corrupt" for p in (truncated, garbage))


# ---------------------------------------------------------- 9. bookkeeping of a long sweep


def test_parts_are_read_once_per_run_and_results_rewritten_at_most_every_few_seconds(base, remote_scheduler,
                                                                                     tmp_path, monkeypatch):
    import bilateral.batch.sweep_runner as runner

    spec = make_spec(base, ["controller.phi=0.5:4:8"], [], None)
    out = tmp_path / "sweep"
    reads: list[str] = []
    writes: list[str] = []
    read_table, write_table = pq.read_table, runner._atomic_write_table

    def counting_read(source, *args, **kwargs):
        reads.append(Path(source).name)
        return read_table(source, *args, **kwargs)

    def counting_write(table, path):
        writes.append(Path(path).name)
        return write_table(table, path)

    monkeypatch.setattr(pq, "read_table", counting_read)
    monkeypatch.setattr(runner, "_atomic_write_table", counting_write)
    monkeypatch.setattr(runner, "RESULTS_EVERY", 3600.0, raising=False)
    summary = run_sweep(spec, out, scheduler=remote_scheduler, batch_size=1, progress=False)
    assert summary["computed"] == 8
    assert reads == []  # a fresh sweep keeps its rows; it never reads its own parts back
    assert writes.count("results.parquet") <= 2  # after the first batch, then only at the end
    assert len([w for w in writes if w.startswith("part-")]) == 8
    _assert_one_row_per_point(out, spec)

    reads.clear()
    hashed = []
    point_id = type(spec).point_id
    monkeypatch.setattr(type(spec), "point_id", lambda self, p: hashed.append(p) or point_id(self, p))
    again = run_sweep(spec, out, scheduler=remote_scheduler, batch_size=1, progress=False)
    assert again["resumed"] == 8
    assert sorted(reads) == sorted(p.name for p in _parts(out))  # each part read once
    assert hashed == []  # its own parts (their metadata names the sweep) are not re-hashed point by point


@pytest.mark.slow
def test_a_million_point_grid_is_validated_per_axis_value_without_parsing_every_point(base, monkeypatch):
    calls = []
    parse = parse_scenario

    def counting_parse(raw):
        calls.append(1)
        assert len(calls) <= 5000, "make_spec parses every point of a 10^6-point grid"
        return parse(raw)

    monkeypatch.setattr("bilateral.batch.sweep.parse_scenario", counting_parse)
    spec = make_spec(base, ["controller.phi=0.5:4:1000", "controller.sigma_remote=6:9:1000"], [], None)
    assert spec.n_points == 10**6
    assert len(calls) <= 1 + 2000  # the base, then each value of each axis once
    phi, sigma = spec.axes[0].values, spec.axes[1].values
    assert spec.point(999_999).values == (4.0, 9.0) and spec.point(1000).values == (phi[1], 6.0)
    assert spec.point(123_456).values == (phi[123], sigma[456])

    # an invalid value deep in an axis is still refused before anything runs, naming its point
    values = [f"{0.001 * k:.3f}" for k in range(1, 1001)]
    values[500] = "x"
    with pytest.raises(SweepError, match=r"point 500 \(controller.phi=0.5, controller.b='x'\).*controller.b"):
        make_spec(base, ["controller.phi=0.5:4:1000", "controller.b=" + ",".join(values)], [], None)


def test_in_a_large_grid_a_combination_invalid_only_together_fails_its_point_and_the_rest_run(base, kernels,
                                                                                               monkeypatch):
    # these 4 points count as a large grid
    monkeypatch.setattr("bilateral.batch.sweep.FULL_CHECK_POINTS", 3, raising=False)
    spec = make_spec(base, ["channel.forward.offset=0.3,0.05", "channel.forward.amplitude=0.05,0.2"], [], None)
    rows = run_batch(spec.base, spec.axes, spec.points())
    assert [r["status"] for r in rows] == ["bounded", "bounded", "bounded", "failed"]
    assert rows[3]["message"].startswith("ScenarioError: channel.forward: offset 0.05 - amplitude 0.2 < 0")
    assert "expected offset >= amplitude" in rows[3]["message"]


# ---------------------------------------------------------------- 10. options that are refused


@pytest.fixture
def no_cluster(monkeypatch):
    """Starting or connecting to any Dask cluster fails the test."""
    def boom(*args, **kwargs):
        raise AssertionError("a Dask cluster was started or contacted before the options were checked")

    monkeypatch.setattr("dask.distributed.LocalCluster", boom)
    monkeypatch.setattr("dask.distributed.Client", boom)


BAD_OPTIONS = [
    pytest.param({"workers": -1}, r"--workers -1: expected an integer >= 1", id="workers--1"),
    pytest.param({"workers": 0}, r"--workers 0: expected an integer >= 1", id="workers-0"),
    pytest.param({"workers": 1.5}, r"--workers 1.5: expected an integer >= 1", id="workers-float"),
    pytest.param({"batch_size": -1}, r"--batch-size -1: expected an integer >= 1", id="batch-size--1"),
    pytest.param({"batch_size": 0}, r"--batch-size 0: expected an integer >= 1", id="batch-size-0"),
    pytest.param({"scheduler": "not-an-address"}, r"--scheduler 'not-an-address': expected .*SCHEME://HOST:PORT",
                 id="scheduler-no-port"),
    pytest.param({"scheduler": "tcp://host:notaport"},
                 r"--scheduler 'tcp://host:notaport': expected .*SCHEME://HOST:PORT", id="scheduler-bad-port"),
    pytest.param({"scheduler": "tcp://127.0.0.1:99999"}, r"PORT = 99999: expected an integer 1..65535",
                 id="scheduler-port-range"),
    pytest.param({"scheduler": "udp://127.0.0.1:8786"}, r"unknown scheme 'udp'", id="scheduler-scheme"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("options", "message"), BAD_OPTIONS)
def test_invalid_option_raises_sweep_error_before_anything_starts(base, tmp_path, no_cluster, options, message):
    spec = make_spec(base, ["controller.phi=1,2"], [], None)
    out = tmp_path / "sweep"
    with pytest.raises(SweepError, match=message):
        run_sweep(spec, out, progress=False, **options)
    assert not out.exists()


@pytest.mark.parametrize("address", ["not-an-address", "tcp://host:notaport"])
def test_a_malformed_scheduler_address_on_the_command_line_fails_with_the_message(tmp_path, capsys, no_cluster,
                                                                                   address):
    # (--workers and --batch-size below 1 are refused by the argument parser itself)
    out = tmp_path / "sweep"
    argv = ["sweep", "paper-s1", "--duration", "3", "--vary", "controller.phi=1,2", "--out", str(out), "--quiet",
            "--no-figures", "--scheduler", address]
    assert main(argv) != 0
    err = capsys.readouterr().err
    assert f"bilateral sweep: --scheduler {address!r}: expected the address of a Dask scheduler" in err, err
    assert not out.exists()


@pytest.mark.slow
def test_an_unreachable_scheduler_fails_within_seconds_with_a_clear_message(base, tmp_path):
    spec = make_spec(base, ["controller.phi=1,2"], [], None)
    address = f"tcp://{LOOPBACK}:{_free_port()}"  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(SweepError, match=rf"--scheduler '{address}': no Dask scheduler answered within 5 s"):
        run_sweep(spec, tmp_path / "sweep", scheduler=address, progress=False)
    assert time.monotonic() - t0 < 60.0  # gave up at its own 5 s, not hung (a bound that holds under load)


def test_an_out_path_that_is_a_file_is_refused_naming_it(base, tmp_path, no_cluster):
    spec = make_spec(base, ["controller.phi=1,2"], [], None)
    out = tmp_path / "a-file"
    out.write_text("not a folder")
    with pytest.raises(SweepError, match=rf"--out {re.escape(str(out))}: cannot create the directory"):
        run_sweep(spec, out, progress=False)
    assert out.read_text() == "not a folder"
