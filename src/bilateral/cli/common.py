"""What the commands share: the scenario argument, the collector hold, a run to a folder, output files, live records."""

from __future__ import annotations

import gc
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bilateral.sim.result import RunResult

_gc_held = False  # the `bilateral` process holds the collector off until settle_gc()


def hold_gc() -> None:
    global _gc_held
    if gc.isenabled():
        gc.disable()
        _gc_held = True


def settle_gc() -> None:
    """The library is loaded: freeze what exists (it lives to the end) and collect as usual."""
    global _gc_held
    if _gc_held:
        gc.freeze()
        gc.enable()
        _gc_held = False


def scenario_names() -> tuple[str, ...]:
    from bilateral.config.scenario import SCENARIOS

    return tuple(SCENARIOS)


def load(arg: str, duration: float | None = None, step: float | None = None):
    """Load a scenario and apply ``--duration`` / ``--step`` through the file's own validation."""
    from bilateral.config.scenario import ScenarioError, load_scenario

    sc = load_scenario(arg)
    for option, change, value in (("--duration", sc.with_duration, duration), ("--step", None, step)):
        if value is not None:
            try:
                sc = sc.with_duration(value) if change is not None else sc.with_step(value)
            except ScenarioError as exc:
                raise ScenarioError(f"{option} {value!r}: {exc}") from None
    settle_gc()
    return sc


def run_to_directory(sc, out: Path, *, figures: bool = True, progress: bool | None = None,
                     max_memory: int | None = None) -> tuple[dict, RunResult]:
    """Check ``out``, simulate, and save the run there atomically (:func:`bilateral.io.results.save_run`)."""
    from bilateral.io.results import check_output_dir
    from bilateral.sim.run import simulate

    check_output_dir(out)
    result = simulate(sc, progress=progress, max_memory=max_memory)
    return result.save(out, figures=figures), result


def scenario_text(arg: str) -> tuple[str, Path]:
    """The text of a scenario as written (a shipped one's or a file's) and its folder."""
    from importlib import resources

    if arg in scenario_names():
        folder = resources.files("bilateral.scenarios")
        return folder.joinpath(f"{arg}.toml").read_text(), Path(str(folder))
    return Path(arg).read_text(encoding="utf-8"), Path(arg).resolve().parent


def unwritable_file(target: Path, force: bool, option: str) -> str:
    """Why the file ``target`` cannot be written ("" if it can): its folder missing, or the file
    there already without ``--force``."""
    if not target.parent.is_dir():
        return (f"{option} {target}: the folder {target.parent} does not exist; create it first or choose a file in "
                "an existing folder")
    if target.is_dir():
        return f"{option} {target}: is a folder; expected a file name"
    if target.exists() and not force:
        return f"{option} {target}: exists; choose another name or pass --force to overwrite it"
    return ""


def read_pair(command: str, args):
    """The two records of ``args.local`` and ``args.remote``, checked to be one run and apart
    from ``args.out``; None (the message printed) otherwise."""
    from bilateral.io.records import read_side_record
    from bilateral.live.replay import RecordError, check_pair, check_separate_output

    folders = (Path(args.local), Path(args.remote))
    try:
        check_separate_output(Path(args.out), folders)
        records = [read_side_record(f) for f in folders]
        check_pair((folders[0], records[0][0]), (folders[1], records[1][0]))
    except RecordError as exc:
        print(f"bilateral {command}: {exc}", file=sys.stderr)
        return None
    return records
