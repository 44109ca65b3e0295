"""Running a sweep on Dask, resumably: results written incrementally, atomically.

Execution: points go to workers in batches (``run_batch``) through ``dask.distributed`` --
a ``LocalCluster`` with one single-threaded worker process per core by default, or an
existing scheduler (``scheduler="tcp://host:8786"``, which must answer within
:data:`SCHEDULER_TIMEOUT` seconds). A lost worker's batches are recomputed by Dask; a point
that raises records ``status = "failed"`` and the sweep goes on. Batches are generated from
the points' indices as they are submitted, a bounded number in flight, so a large grid is
never held in memory as a whole.

Options are checked before anything is written: ``workers`` and ``batch_size`` are integers
>= 1 (or None: the defaults), ``scheduler`` an address ``SCHEME://HOST:PORT``.

Storage (``out_dir``):

* ``sweep.lock``: an exclusive ``flock`` held for the whole run; a second sweep into the same
  directory while one runs fails at once (``SweepError``) instead of mixing its results in;
* ``sweep.json``: the sweep's fingerprint (base scenario, axes, seeds), created atomically
  (written to a unique temporary name and hard-linked into place, so it exists whole or not
  at all); a rerun with other inputs into the same directory is refused;
* ``parts/part-<point_id>-<unique>.parquet``: one file per finished batch, written to a unique
  temporary name (pid and random), fsynced and renamed (atomic on POSIX), so a ``kill -9``
  leaves either the whole part or nothing; its metadata names the sweep that wrote it. The
  parts are the durable record. A part that
  cannot be read (truncated, corrupt) is set aside as ``<name>.corrupt`` with a
  :class:`SweepWarning`, and its points are recomputed;
* ``results.parquet``: all finished rows, one per point, sorted by ``point``: kept in memory as
  the batches finish and rewritten atomically at most every :data:`RESULTS_EVERY` seconds and
  at the end. A rerun reads the parts once, skips finished points and never duplicates a row:
  rows are keyed by ``point_id`` (a hash of the whole resolved point). A part that another
  sweep wrote (another fingerprint in its metadata, or none) counts for a point only where its
  row's key is the one this sweep gives that point.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import secrets
import sys
import time
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bilateral.batch.sweep import Point, SweepError, SweepSpec, run_batch

__all__ = ["RESULTS_EVERY", "SCHEDULER_TIMEOUT", "SweepWarning", "read_results", "results_table", "run_sweep"]

SCHEDULER_TIMEOUT = 5.0  # s: an existing scheduler that does not answer within this is an error
RESULTS_EVERY = 5.0  # s: results.parquet is rewritten at most this often while the sweep runs
LOCK_NAME = "sweep.lock"
SWEEP_KEY = b"bilateral.sweep"  # parquet metadata of a part: the fingerprint of the sweep that wrote it
MAX_BATCH = 64


class SweepWarning(UserWarning):
    """Something in a sweep directory was set aside (an unreadable part); the sweep goes on."""


def _unique_tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write_table(table: pa.Table, path: Path) -> None:
    tmp = _unique_tmp(path)
    try:
        pq.write_table(table, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _rows_to_table(rows: list[dict]) -> pa.Table:
    cols = list(rows[0])
    return pa.table({c: [r[c] for r in rows] for c in cols})


def _concat(tables: list[pa.Table]) -> pa.Table:
    return tables[0] if len(tables) == 1 else pa.concat_tables(tables, promote_options="default")


def _read_part(part: Path) -> pa.Table:
    """The rows of one part; raises ValueError if it is not a whole part file."""
    try:
        table = pq.read_table(part)
    except (pa.ArrowException, OSError) as exc:
        raise ValueError(f"{type(exc).__name__}: {exc}") from None
    missing = {"point", "point_id"} - set(table.column_names)
    if missing or table.num_rows == 0:
        raise ValueError(f"no rows with the columns 'point' and 'point_id' (missing: {sorted(missing)})")
    return table


def _iter_parts(out_dir: Path, set_aside: bool, ignored: list[str] | None = None) -> Iterator[pa.Table]:
    """Each readable part; an unreadable one is skipped with a SweepWarning (and renamed to
    ``<name>.corrupt`` if ``set_aside``), its message appended to ``ignored``."""
    for part in sorted((Path(out_dir) / "parts").glob("part-*.parquet")):
        try:
            table = _read_part(part)
        except ValueError as exc:
            note = "ignored"
            if set_aside:
                aside = part.with_name(part.name + ".corrupt")
                os.replace(part, aside)
                note = f"set aside as {aside.name}; its points are recomputed"
            message = f"sweep part {part} cannot be read ({exc}): {note}"
            if ignored is not None:
                ignored.append(message)
            warnings.warn(message, SweepWarning, stacklevel=3)
            continue
        yield table


def read_results(out_dir: Path) -> list[dict]:
    """Every finished row in ``out_dir/parts``, one per ``point_id`` (first occurrence kept),
    sorted by ``point``. An unreadable part is skipped with a :class:`SweepWarning`."""
    rows: dict[str, dict] = {}
    for table in _iter_parts(Path(out_dir), set_aside=False):
        for row in table.to_pylist():
            rows.setdefault(row["point_id"], row)
    return sorted(rows.values(), key=lambda r: r["point"])


def _check_int_option(flag: str, value) -> None:
    """``value`` is None or an integer >= 1; else SweepError naming the option (``--flag``)."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise SweepError(f"{flag} {value!r}: expected an integer >= 1")


def _check_scheduler_address(address) -> str:
    """``address`` as given if it reads ``SCHEME://HOST:PORT`` (or ``HOST:PORT``); else SweepError."""
    from distributed.comm import registry
    from distributed.comm.addressing import parse_address, parse_host_port

    expected = "expected the address of a Dask scheduler, SCHEME://HOST:PORT (e.g. tcp://127.0.0.1:8786)"
    if not isinstance(address, str) or not address.strip():
        raise SweepError(f"--scheduler {address!r}: {expected}")
    try:
        scheme, loc = parse_address(address.strip())
        host, port = parse_host_port(loc)
    except (ValueError, TypeError) as exc:
        raise SweepError(f"--scheduler {address!r}: {expected} ({exc})") from None
    schemes = sorted(k for k in registry.backends if k != "inproc")
    if scheme not in schemes:
        raise SweepError(f"--scheduler {address!r}: unknown scheme {scheme!r}; {expected}, SCHEME one of {schemes}")
    if not host:
        raise SweepError(f"--scheduler {address!r}: no HOST; {expected}")
    if not 1 <= port <= 65535:
        raise SweepError(f"--scheduler {address!r}: PORT = {port}: expected an integer 1..65535")
    return address.strip()


@contextlib.contextmanager
def _exclusive(out_dir: Path) -> Iterator[None]:
    """Hold the directory's lock (non-blocking: SweepError at once if another sweep holds it)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"--out {out_dir}: cannot create the directory ({exc}); expected a directory path") from None
    lock = out_dir / LOCK_NAME
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"another sweep holds {out_dir} (its lock {lock} is taken): "
                             "wait for it to finish or use another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)  # releases the lock


def _check_fingerprint(spec: SweepSpec, out_dir: Path, fingerprint: str) -> None:
    """Create ``sweep.json`` atomically, or check that the one there is this sweep's."""
    meta = out_dir / "sweep.json"
    if not meta.exists():
        tmp = _unique_tmp(meta)
        try:
            with open(tmp, "x") as fh:
                fh.write(json.dumps({"fingerprint": fingerprint,
                                     "axes": [[a.path, list(a.values)] for a in spec.axes],
                                     "seeds": spec.seeds, "base": spec.base}, indent=2, default=str) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            try:
                os.link(tmp, meta)  # fails if it exists: never replaces another sweep's
                _fsync_dir(out_dir)
                return
            except FileExistsError:
                pass
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
    try:
        old = json.loads(meta.read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError) as exc:
        raise SweepError(f"{meta} cannot be read ({type(exc).__name__}: {exc}): "
                         "expected the sweep.json of a sweep; use another --out") from None
    if old != fingerprint:
        raise SweepError(f"{out_dir} holds another sweep (fingerprint {old}, this one {fingerprint}): "
                         "use another --out or delete it")


def _load_done(spec: SweepSpec, fingerprint: str, out_dir: Path,
               ignored: list[str]) -> tuple[list[pa.Table], set[int]]:
    """The finished rows of this sweep in the parts (tables) and their point indices, first one
    kept. A part this sweep wrote (its fingerprint in the file's metadata) is taken as it is;
    in any other part a row counts only if its ``point_id`` is the one this sweep gives its
    point (recomputed, ~0.1 ms a row)."""
    tables: list[pa.Table] = []
    done: set[int] = set()
    n = spec.n_points
    for table in _iter_parts(out_dir, set_aside=True, ignored=ignored):
        ours = (table.schema.metadata or {}).get(SWEEP_KEY) == fingerprint.encode()
        keep = []
        for i, pid in zip(table["point"].to_pylist(), table["point_id"].to_pylist()):
            ok = isinstance(i, int) and 0 <= i < n and i not in done and (ours or pid == spec.point_id(spec.point(i)))
            keep.append(ok)
            if ok:
                done.add(i)
        if any(keep):
            tables.append(table if all(keep) else table.filter(pa.array(keep)))
    return tables, done


def _remove_leftovers(out_dir: Path) -> None:
    """Temporary files of an interrupted run (only called with the directory's lock held)."""
    for folder in (out_dir, out_dir / "parts"):
        for tmp in folder.glob(".*.tmp"):
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()


def _batch_size(todo: int, n_workers: int, batch_size: int | None) -> int:
    return batch_size or max(1, min(MAX_BATCH, math.ceil(todo / (4 * max(1, n_workers)))))


def _batches(points: Iterable[Point], size: int) -> Iterator[list[Point]]:
    batch: list[Point] = []
    for p in points:
        batch.append(p)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def _progress(total: int, initial: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="point", file=sys.stderr, dynamic_ncols=True)


class _Results:
    """The finished rows (as the parts' tables, in memory); ``results.parquet`` rewritten at
    most every ``RESULTS_EVERY`` seconds (and never more than a fifth of the time), and at the
    end."""

    def __init__(self, path: Path, tables: list[pa.Table], done: set[int]):
        self.path = path
        self.tables = tables
        self.done = done
        self.dirty = True
        self.next_write = 0.0

    def add(self, table: pa.Table) -> None:
        self.tables.append(table)
        self.done.update(table["point"].to_pylist())
        self.dirty = True
        if time.monotonic() >= self.next_write:
            self.write()

    def write(self) -> None:
        if not self.dirty or not self.tables:
            return
        t0 = time.monotonic()
        table = _concat(self.tables).sort_by("point")
        self.tables = [table]
        _atomic_write_table(table, self.path)
        took = time.monotonic() - t0
        self.dirty = False
        self.next_write = time.monotonic() + max(RESULTS_EVERY, 4 * took)

    def statuses(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for table in self.tables:
            for status in table["status"].to_pylist():
                out[status] = out.get(status, 0) + 1
        return out


def _connect(scheduler: str | None, workers: int | None):
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT:g}s"), None
        except OSError as exc:  # TimeoutError included
            raise SweepError(f"--scheduler {scheduler!r}: no Dask scheduler answered within {SCHEDULER_TIMEOUT:g} s "
                             f"({exc}); expected the address of a running scheduler") from None
    n = workers or os.cpu_count() or 1
    # loopback only: a local sweep opens no port on other interfaces
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=40)
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def run_sweep(spec: SweepSpec, out_dir: Path, *, scheduler: str | None = None, workers: int | None = None,
              batch_size: int | None = None, progress: bool | None = None) -> dict:
    """Run (or resume) a sweep into ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
        From :func:`bilateral.batch.sweep.make_spec`.
    out_dir : path
        The sweep's directory (created if missing).
    scheduler : str, optional
        Address of a running Dask scheduler; default: a LocalCluster.
    workers : int >= 1, optional
        LocalCluster worker processes (default: one per core).
    batch_size : int >= 1, optional
        Points per task (default: about four tasks per worker, at most 64 points).
    progress : bool, optional
        A progress bar on stderr (default: when stderr is a terminal).

    Returns
    -------
    dict
        ``points``, ``computed``, ``resumed``, ``seconds``, ``statuses`` (count per status),
        ``out`` and ``ignored_parts`` (unreadable parts set aside).

    Raises
    ------
    SweepError
        An invalid option, a directory in use by another sweep or holding another sweep, an
        unreachable scheduler.
    """
    _check_int_option("--workers", workers)
    _check_int_option("--batch-size", batch_size)
    if scheduler is not None:
        scheduler = _check_scheduler_address(scheduler)
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    fingerprint = spec.fingerprint()
    with _exclusive(out_dir):
        _check_fingerprint(spec, out_dir, fingerprint)
        (out_dir / "parts").mkdir(exist_ok=True)
        _remove_leftovers(out_dir)
        ignored: list[str] = []
        tables, done = _load_done(spec, fingerprint, out_dir, ignored)
        results = _Results(out_dir / "results.parquet", tables, done)
        n_points, resumed = spec.n_points, len(done)
        todo = n_points - resumed
        written = 0
        try:
            if todo:
                client, cluster = _connect(scheduler, workers)
                try:
                    written = _execute(client, spec, fingerprint, out_dir, results, todo,
                                       workers, batch_size, _progress(n_points, resumed, progress))
                finally:
                    client.close()
                    if cluster is not None:
                        cluster.close()
        finally:
            results.dirty = True
            results.write()  # whatever finished, also when the sweep stops on an error
        statuses = results.statuses()
    return {"points": n_points, "computed": written, "resumed": resumed, "seconds": time.perf_counter() - t0,
            "statuses": statuses, "out": str(out_dir), "ignored_parts": ignored}


def _execute(client, spec: SweepSpec, fingerprint: str, out_dir: Path, results: _Results, todo: int,
             workers: int | None, batch_size: int | None, bar) -> int:
    """Submit the unfinished points in batches (a bounded number in flight), write a part per
    finished batch; returns the number of rows written."""
    from dask.distributed import as_completed

    n_workers = max(1, len(client.scheduler_info().get("workers", {})) or (workers or 1))
    size = _batch_size(todo, n_workers, batch_size)
    pending = _batches((p for p in spec.iter_points() if p.index not in results.done), size)
    in_flight = max(8, 4 * n_workers)

    def submit(batch: list[Point]):
        # the key names the sweep and the batch: two sweeps sharing a scheduler never share results
        return client.submit(run_batch, spec.base, spec.axes, batch, pure=False, retries=2,
                             key=f"bilateral-{fingerprint}-{batch[0].index}-{len(batch)}")

    queue = as_completed([submit(b) for b in _take(pending, in_flight)])
    written = 0
    for fut in queue:
        rows = fut.result()
        table = _rows_to_table(rows).replace_schema_metadata({SWEEP_KEY: fingerprint.encode()})
        part = out_dir / "parts" / f"part-{rows[0]['point_id']}-{os.getpid()}{secrets.token_hex(4)}.parquet"
        _atomic_write_table(table, part)
        results.add(table)
        written += len(rows)
        if bar is not None:
            bar.update(len(rows))
        for batch in _take(pending, 1):
            queue.add(submit(batch))
        fut.release()
    if bar is not None:
        bar.close()
    return written


def _take(it: Iterator, n: int) -> list:
    out = []
    for x in it:
        out.append(x)
        if len(out) == n:
            break
    return out


def results_table(out_dir: Path) -> dict[str, np.ndarray]:
    """``results.parquet`` as columns of numpy arrays (for the figures)."""
    table = pq.read_table(Path(out_dir) / "results.parquet")
    return {c: np.asarray(table[c].to_pylist()) for c in table.column_names}
