"""Re-running a live pair offline from its record: each node's side is stepped again with the
peer position each of its ticks used (``local_peer_x``, ``local_peer_y``, ... in its
``trajectory.parquet``, the record schema of :mod:`bilateral.io.records`; none where the watchdog
had dropped the coupling). The same compiled side and the same inputs
give the live trajectory back to round-off: what the network did is in the record, so the
replay needs neither the network nor the clock."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bilateral.errors import RecordError
from bilateral.io.records import read_side_record
from bilateral.live.side import Side

__all__ = ["RecordError", "check_pair", "check_separate_output", "replay_node"]


def check_pair(local: tuple[Path, dict], remote: tuple[Path, dict]) -> None:
    """Raise :class:`RecordError` unless the two records are the local and the remote side of
    one run (the same run id)."""
    (lf, ls), (rf, rs) = local, remote
    for folder, summary, side in ((lf, ls, "local"), (rf, rs, "remote")):
        if summary["side"] != side:
            raise RecordError(f"{folder} holds the {summary['side']} side; expected the {side} one (give the local "
                              "record first, then the remote)")
    if ls["run_id"] is None or ls["run_id"] != rs["run_id"]:
        raise RecordError(f"{lf} and {rf} are not one run: run ids {ls['run_id']} and {rs['run_id']} (a pair's two "
                          "records carry the run id of their handshake, or of their console recording)")


def check_separate_output(out: Path, inputs: tuple[Path, ...], option: str = "--out") -> None:
    """Raise :class:`RecordError` when ``out`` is an input folder, holds one, or lies inside
    one: writing there would replace or alter a record."""
    target = Path(out).resolve()
    for folder in inputs:
        src = Path(folder).resolve()
        if target == src or src.is_relative_to(target) or target.is_relative_to(src):
            raise RecordError(f"{option} {out}: overlaps the record {folder} (a record is never replaced or written "
                              "into); choose a folder outside the records")


def replay_node(folder: Path) -> tuple[dict, dict[str, np.ndarray], np.ndarray]:
    """Replay the node recorded in ``folder``: returns its summary, its recorded columns and
    the replayed joint states ``[q, qd]`` per tick (the record's ``{side}_q*``, ``{side}_qd*``
    to compare). A console's local record replays with the operator force it recorded (the
    page's, held from each tick: ``operator_f*``); a node's with its scenario's profiles."""
    from bilateral.config.scenario import load_scenario

    folder = Path(folder)
    summary, cols = read_side_record(folder)
    sc = load_scenario(folder / "scenario.toml")
    which = summary["side"]
    side = Side(sc, which, summary["rate"])
    ticks = cols["t"].shape[0]
    states = np.empty((ticks, 2 * side.n))
    states[0] = side.y
    peers = np.stack([cols[f"{which}_peer_{a}"] for a in sc.task_axes], axis=1)
    console = which == "local" and summary.get("operator") == "console"
    operator = np.stack([cols[f"operator_f{a}"] for a in sc.task_axes], axis=1) if console else None
    energies = cols[f"{which}_peer_energy_in"]  # the peer's input energy each tick used (NaN: none)
    for k in range(ticks - 1):
        peer = peers[k]
        if operator is not None:
            side.set_operator_force(operator[k])
        energy = None if np.isnan(energies[k]) else float(energies[k])
        side.step(None if np.isnan(peer[0]) else peer, energy)
        states[k + 1] = side.y
    return summary, cols, states
