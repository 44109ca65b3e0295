"""Re-running a live pair offline from its record: each node's side is stepped again with the
peer position each of its ticks used (``peer_x``, ``peer_y`` in its ``trajectory.parquet``;
none where the watchdog had dropped the coupling). The same compiled side and the same inputs
give the live trajectory back to round-off: what the network did is in the record, so the
replay needs neither the network nor the clock."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bilateral.live.side import Side

__all__ = ["read_node", "replay_node"]


def read_node(folder: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A node's ``summary.json`` and ``trajectory.parquet`` columns."""
    import pyarrow.parquet as pq

    folder = Path(folder)
    summary = json.loads((folder / "summary.json").read_text())
    table = pq.read_table(folder / "trajectory.parquet")
    return summary, {c: table.column(c).to_numpy() for c in table.column_names}


def replay_node(folder: Path) -> tuple[dict, dict[str, np.ndarray], np.ndarray]:
    """Replay the node recorded in ``folder``: returns its summary, its recorded columns and
    the replayed joint states ``[q, qd]`` per tick (the record's ``q*``, ``qd*`` to compare)."""
    from bilateral.scenario import load_scenario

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
