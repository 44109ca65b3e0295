"""Saving a run: one folder with ``trajectory.parquet``, ``summary.json``, ``scenario.toml`` and
the figures, written atomically.

The folder is written as a hidden temporary sibling (``.NAME.partial-<pid>-<random>``) and
renamed into place when complete, so

* a reader never sees a half-written run: a ``kill -9`` while saving leaves the previous run
  (or nothing) under ``NAME`` and a ``.partial`` sibling that the next save removes;
* no file of an earlier run survives beside the new ones (stale figures, an old GIF).

A folder is replaced only if it is empty or holds a run (``summary.json``); any other folder
or a file at that path is refused before simulating (:func:`check_output_dir`), so
``--out ~/Documents`` cannot wipe anything.

``RunResult.save(folder)`` calls :func:`save_run`; the CLI, ``compare`` and Python users all go
through it. Reading back: :func:`bilateral.io.records.read_trajectory` (pyarrow; no pandas needed).
"""

from __future__ import annotations

import contextlib
import glob
import os
import secrets
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from bilateral.errors import OutputError

if TYPE_CHECKING:  # an annotation only: RunResult.save imports this module
    from bilateral.sim.result import RunResult

__all__ = ["OutputError", "atomic_folder", "check_output_dir", "save_run", "write_run_files"]

RUN_MARKER = "summary.json"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - someone else's process
        return True
    return True


def _remove_stale_siblings(out: Path) -> None:
    """Partial or replaced copies of ``out`` left by a killed save (their process is gone)."""
    for p in out.parent.glob(f".{glob.escape(out.name)}.*-*-*"):
        kind, _, rest = p.name[len(out.name) + 2:].partition("-")
        pid = rest.split("-")[0]
        if kind in ("partial", "old") and pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)


def check_output_dir(out: Path, marker: str = RUN_MARKER) -> Path:
    """Check, before simulating, that ``out`` can receive a run (or a comparison: ``marker`` is
    the file that identifies one): not a file, not a folder of other files, and its parent
    creatable and writable. Creates the parent folders."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: is a file; expected a folder for the run (created if missing)")
    if out.is_dir() and any(out.iterdir()) and not (out / marker).is_file():
        raise OutputError(f"{out}: the folder holds files that are not a bilateral output (no {marker}); "
                          "refusing to replace it: choose an empty or new folder")
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        probe = parent / f".{out.name}.probe-{os.getpid()}-{secrets.token_hex(4)}"
        probe.mkdir()
        probe.rmdir()
    except OSError as exc:
        raise OutputError(f"{out}: cannot write there ({exc.strerror or exc})") from None
    return out


def _fsync_tree(folder: Path) -> None:
    for p in folder.iterdir():
        if p.is_file():
            with open(p, "rb") as fh:
                os.fsync(fh.fileno())
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _install(tmp: Path, out: Path) -> None:
    """Put the complete folder ``tmp`` at ``out``, replacing a previous run."""
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}-{secrets.token_hex(4)}"
        os.rename(out, old)
        os.rename(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, out)


@contextlib.contextmanager
def atomic_folder(out: Path, marker: str = RUN_MARKER) -> Iterator[Path]:
    """Yield a temporary sibling of ``out`` to fill; on success it replaces ``out`` whole (the
    previous content is removed), on any error or interruption it is removed and ``out`` is
    left as it was. ``marker`` is the file that identifies a folder this writer may replace."""
    out = check_output_dir(Path(out), marker)
    _remove_stale_siblings(out)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}-{secrets.token_hex(4)}"
    tmp.mkdir()
    try:
        yield tmp
        _fsync_tree(tmp)
        _install(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_run_files(result: RunResult, folder: Path, *, figures: bool = True, summary: dict | None = None) -> dict:
    """Write a run's files into ``folder`` (no atomicity: use :func:`save_run`); returns the
    summary, with the figure names when drawn."""
    from bilateral.analysis.summary import summarize
    from bilateral.io.records import write_trajectory
    from bilateral.io.writers import write_json, write_scenario

    if result.scenario is None:
        raise ValueError("the result carries no scenario: simulate(sc) sets it")
    folder.mkdir(parents=True, exist_ok=True)
    summary = dict(summarize(result) if summary is None else summary)
    write_trajectory(result.trajectory, folder / "trajectory.parquet")
    write_scenario(result.scenario, folder / "scenario.toml")
    if figures and len(result.trajectory) > 1:
        from bilateral.plots import write_figures

        t0 = time.perf_counter()
        paths = write_figures(result, folder)
        summary["figures"] = [p.name for p in paths]
        summary["figure_seconds"] = time.perf_counter() - t0
    write_json(summary, folder / RUN_MARKER)
    return summary


def save_run(result: RunResult, out: Path, *, figures: bool = True, summary: dict | None = None) -> dict:
    """Write a run into the folder ``out`` atomically (see the module docstring); returns the
    summary (:func:`bilateral.analysis.summary.summarize`, with the figure names when drawn)."""
    with atomic_folder(Path(out), RUN_MARKER) as tmp:
        return write_run_files(result, tmp, figures=figures, summary=summary)
