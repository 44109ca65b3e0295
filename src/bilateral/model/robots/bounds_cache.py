"""A disk cache of proven model bounds.

A proof over a joint-limit box costs seconds for a 7-joint arm (:mod:`bilateral.model.robots.proven_bounds`)
and is a deterministic function of the robot's constants, the box, the tolerance and the code that
proves it. So its result is stored as JSON numbers under ``<cache>/proven-bounds/<key>.json``, where
``<cache>`` is the package's cache folder (:func:`bilateral.cache.cache_location`) and
``key`` a SHA-256 of the kinematic tree's constants, the tolerance and the sources of the three
modules that compute it: any change to any of them is a different key. A file that does not parse
or does not have the expected shape is ignored (and recomputed); nothing in it is executed. With
no writable cache folder nothing is stored.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from bilateral.cache import cache_location
from bilateral.model.robots.kinematic_tree import KinematicTree
from bilateral.model.robots.proven_bounds import BoundPair, ProvenBounds

__all__ = ["cache_key", "load", "store"]

_SOURCES = ("interval.py", "kinematic_tree.py", "proven_bounds.py", "bounds_cache.py")
#: the arguments of :func:`proven_bounds` that a cached result depends on, besides the tree
_FIELDS = ("rtol", "max_boxes", "samples", "seed")


def cache_key(tree: KinematicTree, **arguments) -> str:
    """SHA-256 of the tree's constants, the arguments and the proving code's sources."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in _SOURCES:
        h.update((here / name).read_bytes())
    for value in (tree.parents, tree.kinds, tree.end_parent, tree.task_rows):
        h.update(repr(value).encode())
    for arr in (tree.rotations, tree.translations, tree.masses, tree.coms, tree.end_offset, tree.gravity,
                tree.lower, tree.upper):
        h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    h.update(json.dumps({k: arguments[k] for k in _FIELDS}, sort_keys=True).encode())
    return h.hexdigest()


def _folder() -> Path | None:
    path = cache_location().path
    return None if path is None else path / "proven-bounds"


def _pair(d) -> BoundPair:
    return BoundPair(str(d["name"]), float(d["attained"]), float(d["proven"]), tuple(float(x) for x in d["argmax"]))


def load(key: str) -> ProvenBounds | None:
    """The cached result for ``key``, or None (absent, unreadable or malformed)."""
    folder = _folder()
    if folder is None:
        return None
    try:
        d = json.loads((folder / f"{key}.json").read_text(encoding="utf-8"))
        return ProvenBounds(omega=tuple(_pair(x) for x in d["omega"]), column=tuple(_pair(x) for x in d["column"]),
                            jacobian2=_pair(d["jacobian2"]), rtol=float(d["rtol"]), boxes=int(d["boxes"]),
                            seconds=float(d["seconds"]), complete=bool(d["complete"]),
                            lower=tuple(float(x) for x in d["lower"]), upper=tuple(float(x) for x in d["upper"]),
                            cached=True)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def store(key: str, bounds: ProvenBounds) -> None:
    """Write ``bounds`` under ``key`` atomically; a failure to write is not an error."""
    folder = _folder()
    if folder is None:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(asdict(bounds) | {"cached": False}, f)
        os.replace(tmp, folder / f"{key}.json")
    except OSError:
        pass
