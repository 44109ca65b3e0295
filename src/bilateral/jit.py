"""Where the compiled (numba) code of bilateral is cached on disk, and the ``njit`` the
package compiles with.

Numba caches a compiled function beside its source and invalidates it when that source file
changes, but not when a function it calls or inlines from *another* module does. Our kernel
inlines callees from several modules, so the cache lives in a folder named after a hash of
the compiled modules only (:data:`COMPILED_MODULES`): editing any of them starts a fresh
cache, editing anything else (the CLI, the scenario parser, the plots) recompiles nothing.

The folder's parent is the first writable one of

1. ``$BILATERAL_CACHE_DIR`` (or numba's own ``$NUMBA_CACHE_DIR``), if set;
2. the package's ``__pycache__`` folder;
3. ``~/.cache/bilateral``;
4. a ``bilateral-cache-<uid>`` folder in the system's temporary directory (with a warning:
   it may be cleaned, and the next run compiles again, ~50 s).

If none is writable the package compiles without caching (a warning says so) instead of
failing. Only functions defined in this package's files go through this locator: a user's
own ``@njit(cache=True)`` functions keep numba's rules, and no environment variable is set
for the process.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
import warnings
from pathlib import Path

import numba
from numba.core import caching

__all__ = ["COMPILED_MODULES", "CacheLocation", "cache_location", "compiled_sources_hash", "njit"]

PACKAGE_ROOT = Path(__file__).resolve().parent

# Every module of the package that defines @njit functions (checked by tests/test_jit.py).
COMPILED_MODULES = (
    "actuators.py",
    "channel.py",
    "controllers/baselines.py",
    "controllers/npd.py",
    "expression.py",
    "forces.py",
    "live/side.py",
    "robots/planar.py",
    "robots/tree_dynamics.py",
    "shaping.py",
    "sim/kernel.py",
    "sim/layout.py",
    "sim/plan.py",
    "sim/rosenbrock.py",
    "sim/spatial.py",
    "subtask.py",
)


class CacheWarning(UserWarning):
    """The compile cache is somewhere temporary, or disabled."""


@functools.cache
def compiled_sources_hash() -> str:
    """SHA-256 (first 16 hex digits) of the compiled modules' sources, with numba's version."""
    h = hashlib.sha256(numba.__version__.encode())
    for rel in COMPILED_MODULES:
        h.update(rel.encode())
        h.update((PACKAGE_ROOT / rel).read_bytes())
    return h.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


class CacheLocation:
    """The chosen cache folder (``path``, None when caching is off) and how it was chosen."""

    def __init__(self, path: Path | None, reason: str) -> None:
        self.path = path
        self.reason = reason

    def __repr__(self) -> str:
        return f"CacheLocation({str(self.path)!r}, {self.reason!r})"


def candidate_parents() -> list[tuple[Path, str]]:
    """The parents tried in order, each with the reason it is a candidate."""
    out: list[tuple[Path, str]] = []
    for var in ("BILATERAL_CACHE_DIR", "NUMBA_CACHE_DIR"):
        if os.environ.get(var):
            out.append((Path(os.environ[var]), f"${var}"))
    out.append((PACKAGE_ROOT / "__pycache__", "the package's __pycache__"))
    out.append((Path.home() / ".cache" / "bilateral", "~/.cache/bilateral"))
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    out.append((Path(tempfile.gettempdir()) / f"bilateral-cache-{uid}", "a temporary folder"))
    return out


def choose_location(candidates: list[tuple[Path, str]]) -> CacheLocation:
    """The first writable candidate parent, with the ``numba-<hash>`` folder appended; a
    warning when it is temporary, when an explicitly requested folder is not writable, or
    when none is (caching off)."""
    name = f"numba-{compiled_sources_hash()}"
    skipped: list[tuple[Path, str]] = []
    for parent, reason in candidates:
        folder = parent / name
        if _writable(folder):
            if skipped and skipped[0][1].startswith("$"):
                warnings.warn(f"bilateral: compile cache {skipped[0][0]} ({skipped[0][1]}) is not writable; "
                              f"using {folder}", CacheWarning, stacklevel=2)
            elif reason == "a temporary folder":
                warnings.warn(f"bilateral: no writable cache folder (package or home); compiled code is cached "
                              f"in {folder}, which may be cleaned. Set BILATERAL_CACHE_DIR to keep it.",
                              CacheWarning, stacklevel=2)
            return CacheLocation(folder, reason)
        skipped.append((parent, reason))
    warnings.warn("bilateral: no writable folder for the compile cache (tried "
                  + ", ".join(str(p) for p, _ in candidates) + "); compiling without caching "
                  "(every process compiles again, ~50 s). Set BILATERAL_CACHE_DIR to a writable folder.",
                  CacheWarning, stacklevel=2)
    return CacheLocation(None, "no writable folder")


@functools.cache
def cache_location() -> CacheLocation:
    """The cache folder of this process (chosen once, on the first compiled definition)."""
    return choose_location(candidate_parents())


class _PackageCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """Numba cache locator for this package's files: ``<cache folder>/<module path>``."""

    def __init__(self, py_func, py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        rel = Path(py_file).resolve().relative_to(PACKAGE_ROOT)
        location = cache_location().path
        assert location is not None
        self._cache_path = str(location / rel.parent / rel.stem)

    def get_cache_path(self) -> str:
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            Path(py_file).resolve().relative_to(PACKAGE_ROOT)
        except (ValueError, OSError):
            return None
        if cache_location().path is None:
            return None
        return super().from_function(py_func, py_file)


if _PackageCacheLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(0, _PackageCacheLocator)


def njit(*args, **kwargs):
    """``numba.njit`` with ``cache=True`` honoured only when a cache folder is available
    (:func:`cache_location`); same arguments otherwise."""
    if kwargs.get("cache") and cache_location().path is None:
        kwargs["cache"] = False
    return numba.njit(*args, **kwargs)
