"""Re-running a live pair offline from its record: each node's side is stepped again with the
peer position each of its ticks used (``peer_x``, ``peer_y`` in its ``trajectory.parquet``;
none where the watchdog had dropped the coupling). The same compiled side and the same inputs
give the live trajectory back to round-off: what the network did is in the record, so the
replay needs neither the network nor the clock."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bilateral.errors import RecordError
from bilateral.live.side import Side

__all__ = ["RecordError", "check_pair", "check_separate_output", "read_node", "replay_node"]

#: what every node record's summary says (a console recording's too)
SUMMARY_KEYS = ("side", "rate", "ticks", "run_id")


def read_node(folder: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A node's ``summary.json`` and ``trajectory.parquet`` columns; :class:`RecordError` when
    ``folder`` is not a node record (missing, unreadable or truncated files, another layout)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(folder)
    if not folder.is_dir():
        raise RecordError(f"{folder}: not a folder (expected a node's --out folder, or local/ or remote/ of a "
                          "console recording)")
    for name in ("summary.json", "trajectory.parquet", "scenario.toml"):
        if not (folder / name).is_file():
            raise RecordError(f"{folder}: not a node record: no {name}")
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise RecordError(f"{folder}/summary.json: not valid JSON ({exc})") from None
    if not isinstance(summary, dict) or any(k not in summary for k in SUMMARY_KEYS) \
            or summary["side"] not in ("local", "remote"):
        raise RecordError(f"{folder}/summary.json: not a node summary (expected the keys {', '.join(SUMMARY_KEYS)} "
                          "and side 'local' or 'remote')")
    try:
        table = pq.read_table(folder / "trajectory.parquet")
    except (pa.ArrowException, OSError) as exc:
        raise RecordError(f"{folder}/trajectory.parquet: not a readable parquet file ({exc})") from None
    cols = {c: table.column(c).to_numpy() for c in table.column_names}
    missing = [c for c in ("t", "x", "y", "peer_x", "peer_y", "q1", "qd1") if c not in cols]
    if missing or table.num_rows < 1:
        raise RecordError(f"{folder}/trajectory.parquet: not a node trajectory (missing {', '.join(missing)})"
                          if missing else f"{folder}/trajectory.parquet: no rows")
    return summary, cols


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
    the replayed joint states ``[q, qd]`` per tick (the record's ``q*``, ``qd*`` to compare)."""
    from bilateral.config.scenario import load_scenario

    folder = Path(folder)
    summary, cols = read_node(folder)
    sc = load_scenario(folder / "scenario.toml")
    side = Side(sc, summary["side"], summary["rate"])
    ticks = cols["t"].shape[0]
    states = np.empty((ticks, 2 * side.n))
    states[0] = side.y
    axes = [a for a in ("x", "y", "z") if f"peer_{a}" in cols]  # a 3-D task space has peer_z
    peers = np.stack([cols[f"peer_{a}"] for a in axes], axis=1)
    operator = np.stack([cols[f"op_f{a}"] for a in axes], axis=1) if "op_fx" in cols else None  # a console's
    energies = cols.get("peer_energy_in")  # the peer's input energy each tick used (a node's)
    for k in range(ticks - 1):
        peer = peers[k]
        if operator is not None:
            side.set_operator_force(operator[k])
        energy = None if energies is None or np.isnan(energies[k]) else float(energies[k])
        side.step(None if np.isnan(peer[0]) else peer, energy)
        states[k + 1] = side.y
    return summary, cols, states
