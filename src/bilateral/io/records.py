"""The one record schema: the columns of every ``trajectory.parquet``, read and written here.

Three producers write the same schema:

* an offline run (``bilateral run``) records **both** robots, one row per output sample, under
  the names of :data:`bilateral.sim.layout.ROW` (``t``, ``local_q1``, ``local_x``,
  ``remote_tau_cmd2``, ``operator_fx``, ``env_fx``, ``observed_energy_local``, ...);
* a live node (``bilateral node``) records **one** side, one row per tick, under the same
  names for what the offline run has too (the local node: ``local_q1``, ``local_x``,
  ``local_tau1``, ``operator_fx``; the remote node: ``remote_q1``, ``remote_x``, ``env_fx``,
  ``observed_energy_remote``), plus what only a side has: its end-effector velocity, the peer
  position each tick used, its link and its tick lateness (:data:`SIDE_ROW`);
* a console recording writes one such side record per robot it runs.

Units: t [s]; q [rad]; qd [rad/s]; x, y, z [m]; xd, yd, zd [m/s]; tau, tau_cmd [N m]; forces
[N]; ages and lateness [s]; energies [J]; link_up 1 or 0; peer_seq the packet's sequence number.

Each file says what it holds in its parquet metadata: ``bilateral.record`` is ``"run"`` (both
robots) or ``"side"`` (one), ``bilateral.side`` names the side of a side record, and
``bilateral.schema`` is :data:`SCHEMA_VERSION`. Records written before the schema was one
(side records with bare names: ``x``, ``q1``, ``peer_x``, a console's ``op_fx``) are read and
renamed to today's names by :func:`read_side_record`.

Because a side record uses the offline names, the two records of a live pair joined tick by
tick (:func:`pair_trajectory`) form a :class:`bilateral.sim.trajectory.Trajectory` that the
offline analyses read unchanged (``positions("local")``, :func:`bilateral.sim.trajectory.position_error`).

pyarrow is imported by the functions that read or write parquet, not with this module.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from bilateral.errors import RecordError
from bilateral.sim.layout import ONE, Layout, N, Slot, Z
from bilateral.sim.trajectory import Trajectory

__all__ = [
    "SCHEMA_VERSION",
    "SIDES",
    "SIDE_ROW",
    "SUMMARY_KEYS",
    "RecordError",
    "joint_names",
    "joint_states",
    "lateness_summary",
    "pair_trajectory",
    "read_side_record",
    "read_trajectory",
    "side_columns",
    "side_slices",
    "write_side_record",
    "write_trajectory",
]

SCHEMA_VERSION = 2  # 1: side records with bare names (x, q1, peer_x), before the schema was one
SIDES = ("local", "remote")
#: what the force on each side's robot is called (the offline run's names, ROW)
FORCE_NAME = {"local": "operator", "remote": "env"}

#: One row of a side record: its slots name their columns (``{side}``: ``local`` or
#: ``remote``; ``{force}``: ``operator`` on the local side, ``env`` on the remote; ``{joint}``
#: 1-based; ``{axis}`` the task axis). The extents are the side's: :data:`N` its joints, :data:`Z`
#: the task dimension. The last element of each tuple is the version-1 name of the column.
SIDE_ROW = Layout("side record", (
    Slot("t", (ONE,), "t"),
    Slot("q", (N,), "{side}_q{joint}"),                  # joint angles [rad]
    Slot("qd", (N,), "{side}_qd{joint}"),                # joint rates [rad/s]
    Slot("position", (Z,), "{side}_{axis}"),             # end effector X [m]
    Slot("velocity", (Z,), "{side}_{axis}d"),            # its rate Xdot [m/s]
    Slot("tau_cmd", (N,), "{side}_tau_cmd{joint}"),      # tau of eq. (7), commanded [N m]
    Slot("tau", (N,), "{side}_tau{joint}"),              # S(tau), applied, eq. (2) [N m]
    Slot("force", (Z,), "{force}_f{axis}"),              # the operator's (local) or the environment's (remote) [N]
    Slot("peer_position", (Z,), "{side}_peer_{axis}"),   # the peer X the tick's step used [m] (NaN: uncoupled)
    Slot("peer_seq", (ONE,), "{side}_peer_seq"),         # that packet's sequence number
    Slot("peer_age", (ONE,), "{side}_peer_age"),         # its age when used [s]: network delay + holding
    Slot("link_up", (ONE,), "{side}_link_up"),           # 1 while the watchdog sees the link, else 0
    Slot("lateness", (ONE,), "{side}_lateness"),         # the tick's lateness [s] (summary: lateness_kind)
    Slot("peer_energy_in", (ONE,), "{side}_peer_energy_in"),  # TDPA: the peer's input energy used [J]
    Slot("energy_in", (ONE,), "{side}_energy_in"),       # this side's input energy [J]
    Slot("energy_out", (ONE,), "{side}_energy_out"),     # its output energy [J]
    Slot("observed_energy", (ONE,), "observed_energy_{side}"),  # the passivity observer [J]
    Slot("damper", (ONE,), "{side}_damper"),             # the TDPA damper [N s/m]
    Slot("contact_force", (ONE,), "{side}_contact_force"),  # the contact force the driver measured [N] (NaN: none)
))

#: the version-1 name of each slot's columns (same placeholders, no side prefix)
_V1_NAMES = {"t": "t", "q": "q{joint}", "qd": "qd{joint}", "position": "{axis}", "velocity": "{axis}d",
             "tau_cmd": "tau_cmd{joint}", "tau": "tau{joint}", "force": "f{axis}", "peer_position": "peer_{axis}",
             "peer_seq": "peer_seq", "peer_age": "peer_age", "link_up": "link_up", "lateness": "lateness",
             "peer_energy_in": "peer_energy_in", "energy_in": "energy_in", "energy_out": "energy_out",
             "observed_energy": "observed_energy", "damper": "damper", "contact_force": "contact_force"}

#: what every side record's ``summary.json`` says (a console recording's too)
SUMMARY_KEYS = ("side", "rate", "ticks", "run_id")


def _check_side(side: str) -> None:
    if side not in SIDES:
        raise ValueError(f"side {side!r}: expected 'local' or 'remote'")


def _columns(patterns: dict[str, str], side: str, n: int, axes: tuple[str, ...]) -> tuple[str, ...]:
    cols: list[str] = []
    for slot in SIDE_ROW.slots:
        pattern = patterns[slot.name]
        count = slot.shape[0](n, 0, len(axes))
        fill = {"side": side, "force": FORCE_NAME[side]}
        if "{axis}" in pattern:
            cols += [pattern.format(axis=axes[j], **fill) for j in range(count)]
        elif "{joint}" in pattern:
            cols += [pattern.format(joint=i + 1, **fill) for i in range(count)]
        else:
            cols.append(pattern.format(**fill))
    return tuple(cols)


@functools.lru_cache(maxsize=64)
def side_columns(side: str, n: int, axes: tuple[str, ...] = ("x", "y")) -> tuple[str, ...]:
    """The columns of a side record of ``side`` (``"local"``, ``"remote"``) for a robot of ``n``
    joints in the task space of the world ``axes`` (``("x", "y")`` planar, ``("x", "y", "z")``
    a 3-D URDF scene), in the order of :data:`SIDE_ROW`."""
    _check_side(side)
    return _columns({s.name: s.columns or s.name for s in SIDE_ROW.slots}, side, int(n), tuple(axes))


@functools.lru_cache(maxsize=64)
def side_slices(n: int, z: int) -> dict[str, slice]:
    """Where each slot of :data:`SIDE_ROW` lies in a row, for ``n`` joints and task dimension
    ``z`` (the node's loop writes its rows through these)."""
    return {s.name: SIDE_ROW.slice(s.name, int(n), 0, int(z)) for s in SIDE_ROW.slots}


def _metadata(record: str, side: str | None = None) -> dict[bytes, bytes]:
    meta = {b"bilateral.record": record.encode(), b"bilateral.schema": str(SCHEMA_VERSION).encode()}
    if side is not None:
        meta[b"bilateral.side"] = side.encode()
    return meta


def _write_table(columns: dict[str, np.ndarray], path: Path, metadata: dict[bytes, bytes]) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({name: np.asarray(values, dtype=float) for name, values in columns.items()})
    pq.write_table(table.replace_schema_metadata(metadata), path, use_dictionary=False)
    return path


def write_trajectory(traj: Trajectory, path: Path) -> Path:
    """An offline run's ``trajectory.parquet``: one row per output sample, one float64 column
    per name (snappy-compressed, plain encoding: a dictionary of float samples that hardly ever
    repeat costs 3x the write time and a larger file); metadata ``bilateral.record = "run"``."""
    return _write_table({name: traj.data[:, i] for i, name in enumerate(traj.columns)}, Path(path),
                        _metadata("run"))


def read_trajectory(path: Path) -> Trajectory:
    """Read a ``trajectory.parquet`` back as a :class:`Trajectory` (pyarrow only; ``tr["remote_x"]``,
    ``tr.t``, ``tr.block("local_q", n)``). Without this package:
    ``pyarrow.parquet.read_table(path).to_pydict()`` or ``pandas.read_parquet(path)``."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return Trajectory(tuple(table.column_names), np.column_stack([table[c].to_numpy() for c in table.column_names]))


def write_side_record(folder: Path, side: str, columns: dict[str, np.ndarray], summary: dict) -> None:
    """Write a side record's ``trajectory.parquet`` and ``summary.json`` into ``folder`` (the
    caller's atomic folder; the caller writes its ``scenario.toml``). ``columns`` must hold every
    column of :func:`side_columns` for the side (any other column is refused: a record holds the
    schema, nothing else); ``summary`` must say ``side`` and carry :data:`SUMMARY_KEYS`.

    Raises
    ------
    ValueError
        A column missing or unknown, or a summary that does not match ``side``.
    """
    _check_side(side)
    if summary.get("side") != side or any(k not in summary for k in SUMMARY_KEYS):
        raise ValueError(f"summary: expected side {side!r} and the keys {', '.join(SUMMARY_KEYS)}")
    names = [c for c in columns if c != "t"]
    n = sum(1 for c in names if c.startswith(f"{side}_tau_cmd"))
    axes = tuple(a for a in ("x", "y", "z") if f"{side}_{a}" in columns)
    expected = side_columns(side, n, axes)
    if set(columns) != set(expected):
        missing = [c for c in expected if c not in columns]
        extra = [c for c in columns if c not in expected]
        raise ValueError(f"a {side} record's columns: missing {missing}, not in the schema {extra}")
    _write_table({c: columns[c] for c in expected}, Path(folder) / "trajectory.parquet", _metadata("side", side))
    (Path(folder) / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")


def lateness_summary(lateness: np.ndarray, period: float) -> dict:
    """What a side record's summary says of its ticks' lateness [s]: ``lateness`` (p50, p99,
    max) and ``missed_deadlines`` (ticks later than one ``period`` [s])."""
    late = np.asarray(lateness, dtype=float)
    return {"lateness": {"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
                         "max": float(late.max())},
            "missed_deadlines": int(np.sum(late > period))}


def _renamed_from_v1(cols: dict[str, np.ndarray], side: str) -> dict[str, np.ndarray]:
    """A version-1 side record's columns under today's names (a console's ``op_f*``, the page's
    force held from each tick, is its ``operator_f*``)."""
    n = sum(1 for c in cols if c.startswith("tau_cmd"))
    axes = tuple(a for a in ("x", "y", "z") if a in cols)
    old = _columns(_V1_NAMES, side, n, axes)
    new = side_columns(side, n, axes)
    out = {b: cols[a] for a, b in zip(old, new, strict=True) if a in cols}
    if side == "local" and "op_fx" in cols:
        out.update({f"operator_f{a}": cols[f"op_f{a}"] for a in axes})
    for name in new:  # columns a version-1 writer did not have (a console's energies): not recorded
        out.setdefault(name, np.full(len(cols["t"]), np.nan))
    return out


def read_side_record(folder: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """A side record's ``summary.json`` and ``trajectory.parquet`` columns (today's names; a
    version-1 record renamed); :class:`RecordError` when ``folder`` is not a side record (missing,
    unreadable or truncated files, another layout)."""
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
            or summary["side"] not in SIDES:
        raise RecordError(f"{folder}/summary.json: not a node summary (expected the keys {', '.join(SUMMARY_KEYS)} "
                          "and side 'local' or 'remote')")
    side = summary["side"]
    try:
        table = pq.read_table(folder / "trajectory.parquet")
    except (pa.ArrowException, OSError) as exc:
        raise RecordError(f"{folder}/trajectory.parquet: not a readable parquet file ({exc})") from None
    meta = table.schema.metadata or {}
    cols = {c: table.column(c).to_numpy() for c in table.column_names}
    if meta.get(b"bilateral.record") == b"run":
        raise RecordError(f"{folder}/trajectory.parquet: an offline run's record (both robots), not a node's")
    if b"bilateral.record" not in meta and "q1" in cols:
        cols = _renamed_from_v1(cols, side)
    elif meta.get(b"bilateral.side", side.encode()) != side.encode():
        raise RecordError(f"{folder}: summary.json says side {side!r}, trajectory.parquet holds the "
                          f"{meta[b'bilateral.side'].decode(errors='replace')!r} side")
    required = ["t", f"{side}_q1", f"{side}_qd1", f"{side}_x", f"{side}_y", f"{side}_peer_x", f"{side}_peer_y"]
    missing = [c for c in required if c not in cols]
    if missing or table.num_rows < 1:
        raise RecordError(f"{folder}/trajectory.parquet: not a node trajectory (missing {', '.join(missing)})"
                          if missing else f"{folder}/trajectory.parquet: no rows")
    return summary, cols


def joint_names(side: str, n: int) -> list[str]:
    """The joint-state columns ``[{side}_q1..n, {side}_qd1..n]`` of a side record."""
    return [f"{side}_q{i + 1}" for i in range(n)] + [f"{side}_qd{i + 1}" for i in range(n)]


def joint_states(columns: dict[str, np.ndarray], side: str) -> np.ndarray:
    """The joint states ``[q, qd]`` [rad, rad/s] per tick, ``(ticks, 2 n)``, of a side record's
    ``columns`` (:func:`read_side_record`)."""
    n = sum(1 for c in columns if c.startswith(f"{side}_tau_cmd"))
    return np.stack([columns[c] for c in joint_names(side, n)], axis=1)


def pair_trajectory(local: dict[str, np.ndarray], remote: dict[str, np.ndarray]) -> Trajectory:
    """The two side records of one live run joined tick by tick (their common ticks: the
    shorter record's; time from the local record) as one :class:`Trajectory`: its columns are the
    two records' (``local_x``, ``remote_x``, ``local_peer_age``, ...), so the offline analyses
    (``positions``, :func:`bilateral.sim.trajectory.position_error`) read it as they read a run."""
    ticks = min(len(local["t"]), len(remote["t"]))
    names = ["t"] + [c for c in local if c != "t"] + [c for c in remote if c != "t" and c not in local]
    data = np.column_stack([(local[c] if c in local else remote[c])[:ticks] for c in names])
    return Trajectory(tuple(names), data.astype(float, copy=False))
