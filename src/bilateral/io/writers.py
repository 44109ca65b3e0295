"""Result writers: summary.json, scenario.toml and text files written atomically (the
trajectories' parquet files: :mod:`bilateral.io.records`, the one record schema)."""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

import numpy as np

from bilateral.config.scenario import Scenario, scenario_to_dict

__all__ = ["retuned_toml", "write_json", "write_scenario", "write_text_atomic"]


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
