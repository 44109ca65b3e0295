"""Result writers: trajectory.parquet, summary.json, scenario.toml (the only file I/O).

pyarrow is imported by the functions that read or write parquet, not with this module (the
JSON and TOML writers do not need it).
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

import numpy as np

from bilateral.config.scenario import Scenario, scenario_to_dict
from bilateral.sim.trajectory import Trajectory

__all__ = ["read_trajectory", "retuned_toml", "write_json", "write_scenario", "write_text_atomic", "write_trajectory"]


def write_trajectory(traj: Trajectory, path: Path) -> Path:
    """One row per output sample, one float64 column per name (snappy-compressed, plain
    encoding: a dictionary of float samples that hardly ever repeat costs 3x the write time
    and a larger file)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({name: traj.data[:, i] for i, name in enumerate(traj.columns)})
    pq.write_table(table, path, use_dictionary=False)
    return path


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a unique temporary sibling and a rename: a reader
    sees the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_trajectory(path: Path) -> Trajectory:
    """Read a ``trajectory.parquet`` back (pyarrow only; columns as :func:`write_trajectory`
    wrote them: ``tr["remote_x"]``, ``tr.t``, ``tr.block("local_q", n)``). Without this package:
    ``pyarrow.parquet.read_table(path).to_pydict()`` or ``pandas.read_parquet(path)``."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return Trajectory(tuple(table.column_names), np.column_stack([table[c].to_numpy() for c in table.column_names]))


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(data: dict, path: Path) -> Path:
    path.write_text(json.dumps(_clean(data), indent=2) + "\n")
    return path


def write_scenario(sc: Scenario, path: Path) -> Path:
    """The resolved scenario, rerunnable as is."""
    import tomli_w

    path.write_text(f"# resolved scenario (from {sc.source or sc.name})\n" + tomli_w.dumps(scenario_to_dict(sc)))
    return path


def retuned_toml(text: str, controller, *, source_dir: Path | None = None, target_dir: Path | None = None) -> str:
    """The scenario file ``text`` with only the controller gains replaced by ``controller``'s
    (a :class:`bilateral.config.scenario.ControllerSpec`): comments, layout and every other value stay
    as the user wrote them (tomlkit). A gain written as one number stays one number when the new
    gains are uniform. When the file moves (``target_dir`` differs from ``source_dir``), relative
    ``urdf`` and trace ``file`` paths are rewritten as absolute paths, so they still resolve."""
    import tomlkit

    doc = tomlkit.parse(text)
    ctrl = doc["controller"]
    gain_key = "kp" if controller.kind == "pd" else "phi"
    for key, values in ((gain_key, controller.phi), ("sigma_local", controller.sigma_local),
                        ("sigma_remote", controller.sigma_remote)):
        values = [float(v) for v in values]
        uniform = all(v == values[0] for v in values)
        ctrl[key] = values[0] if uniform and not isinstance(ctrl.get(key), list) else values
    if source_dir is not None and target_dir is not None and Path(source_dir).resolve() != Path(target_dir).resolve():
        tables = [(doc.get("local"), "urdf"), (doc.get("remote"), "urdf")]
        channel = doc.get("channel", {})
        tables += [(channel.get("forward"), "file"), (channel.get("backward"), "file")]
        for table, key in tables:
            if table is not None and isinstance(table.get(key), str) and not Path(table[key]).is_absolute():
                table[key] = str((Path(source_dir) / table[key]).resolve())
    return tomlkit.dumps(doc)
