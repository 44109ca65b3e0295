"""The package's disk cache folder (bilateral.cache): the first writable candidate, a warning
when a requested folder is not writable or the one chosen is temporary, caching off (never a
crash) when none is writable, and no environment variable set for the process."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from bilateral import cache


def test_an_unwritable_requested_folder_falls_back_with_a_warning(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.warns(cache.CacheWarning, match="not writable"):
        loc = cache.choose_location([(blocker / "cache", "$BILATERAL_CACHE_DIR"), (tmp_path / "ok", "home")])
    assert loc.path == tmp_path / "ok" and loc.path.is_dir()


def test_a_temporary_folder_is_used_with_a_warning(tmp_path):
    with pytest.warns(cache.CacheWarning, match="may be cleaned"):
        loc = cache.choose_location([(tmp_path / "t", "a temporary folder")])
    assert loc.path == tmp_path / "t"


def test_no_writable_folder_turns_caching_off_without_failing(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.warns(cache.CacheWarning, match="caching nothing"):
        loc = cache.choose_location([(blocker / "a", "home"), (blocker / "b", "a temporary folder")])
    assert loc.path is None


def test_the_environment_variable_moves_the_cache_and_nothing_is_set_for_the_process(tmp_path):
    code = ("import os; from bilateral.cache import cache_location; print(cache_location().path); "
            "print(os.environ.get('NUMBA_CACHE_DIR', 'unset'))")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "BILATERAL_CACHE_DIR")}
    env["BILATERAL_CACHE_DIR"] = str(tmp_path / "c")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(tmp_path / "c"), "unset"]
