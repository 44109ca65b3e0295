"""Where the package keeps what it computes once and reuses: the disk cache folder (today the
proven model bounds of :mod:`bilateral.model.robots.bounds_cache`; the per-step code is the core
built at install time and caches nothing).

The folder is the first writable one of

1. ``$BILATERAL_CACHE_DIR``, if set;
2. the package's ``__pycache__`` folder;
3. ``~/.cache/bilateral``;
4. a ``bilateral-cache-<uid>`` folder in the system's temporary directory (with a warning: it
   may be cleaned, and the next panda certificate proves its bounds again, a few seconds).

If none is writable nothing is cached (a warning says so); nothing fails for it, and no
environment variable is set for the process.
"""

from __future__ import annotations

import functools
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CacheLocation", "CacheWarning", "cache_location", "candidate_folders", "choose_location"]

PACKAGE_ROOT = Path(__file__).resolve().parent


class CacheWarning(UserWarning):
    """The cache folder is somewhere temporary, or caching is off."""


@dataclass(frozen=True)
class CacheLocation:
    """The chosen cache folder (``path``, None when caching is off) and why it was chosen."""

    path: Path | None
    reason: str


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


def candidate_folders() -> list[tuple[Path, str]]:
    """The folders tried in order, each with the reason it is a candidate."""
    out: list[tuple[Path, str]] = []
    if os.environ.get("BILATERAL_CACHE_DIR"):
        out.append((Path(os.environ["BILATERAL_CACHE_DIR"]), "$BILATERAL_CACHE_DIR"))
    out.append((PACKAGE_ROOT / "__pycache__" / "bilateral-cache", "the package's __pycache__"))
    out.append((Path.home() / ".cache" / "bilateral", "~/.cache/bilateral"))
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    out.append((Path(tempfile.gettempdir()) / f"bilateral-cache-{uid}", "a temporary folder"))
    return out


def choose_location(candidates: list[tuple[Path, str]]) -> CacheLocation:
    """The first writable candidate; a warning when it is temporary, when an explicitly requested
    folder is not writable, or when none is (caching off)."""
    skipped: list[tuple[Path, str]] = []
    for folder, reason in candidates:
        if _writable(folder):
            if skipped and skipped[0][1].startswith("$"):
                warnings.warn(f"bilateral: cache folder {skipped[0][0]} ({skipped[0][1]}) is not writable; "
                              f"using {folder}", CacheWarning, stacklevel=2)
            elif reason == "a temporary folder":
                warnings.warn(f"bilateral: no writable cache folder (package or home); caching in {folder}, which "
                              "may be cleaned. Set BILATERAL_CACHE_DIR to keep it.", CacheWarning, stacklevel=2)
            return CacheLocation(folder, reason)
        skipped.append((folder, reason))
    warnings.warn("bilateral: no writable cache folder (tried " + ", ".join(str(p) for p, _ in candidates)
                  + "); caching nothing. Set BILATERAL_CACHE_DIR to a writable folder.", CacheWarning, stacklevel=2)
    return CacheLocation(None, "no writable folder")


@functools.cache
def cache_location() -> CacheLocation:
    """The cache folder of this process (chosen once, on first use)."""
    return choose_location(candidate_folders())
