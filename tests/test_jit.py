"""The compile cache: keyed by the compiled modules only, never a crash when nothing is
writable, no process-wide environment variable."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from bilateral import jit


def test_compiled_modules_list_every_module_that_defines_njit_functions():
    root = jit.PACKAGE_ROOT
    found = sorted(str(p.relative_to(root)) for p in root.rglob("*.py")
                   if p.name != "jit.py" and re.search(r"^@njit\(", p.read_text(), re.M))
    assert found == sorted(jit.COMPILED_MODULES)


def test_cache_folder_is_named_by_the_compiled_sources_hash():
    loc = jit.cache_location()
    assert loc.path is not None
    assert loc.path.name == f"numba-{jit.compiled_sources_hash()}"


def test_package_functions_are_cached_in_that_folder_and_user_functions_are_not(tmp_path):
    from bilateral.sim import kernel

    dispatcher = kernel.advance
    assert dispatcher._cache._cache_path.startswith(str(jit.cache_location().path))
    user_file = tmp_path / "userfunc.py"
    user_file.write_text("from numba import njit\n@njit(cache=True)\ndef f(x):\n    return x + 1\n")
    sys.path.insert(0, str(tmp_path))
    try:
        import userfunc

        assert not userfunc.f._cache._cache_path.startswith(str(jit.cache_location().path))
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("userfunc", None)


def test_import_sets_no_numba_environment_variable():
    code = "import os, bilateral.sim.kernel; print(os.environ.get('NUMBA_CACHE_DIR', 'unset'))"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "unset"


def test_an_unwritable_requested_folder_falls_back_with_a_warning(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.warns(jit.CacheWarning, match="not writable"):
        loc = jit.choose_location([(blocker / "cache", "$BILATERAL_CACHE_DIR"), (tmp_path / "ok", "home")])
    assert loc.path == tmp_path / "ok" / f"numba-{jit.compiled_sources_hash()}"
    assert loc.path.is_dir()


def test_nothing_writable_means_no_cache_and_a_warning_not_a_crash(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.warns(jit.CacheWarning, match="without caching"):
        loc = jit.choose_location([(blocker / "a", "$BILATERAL_CACHE_DIR"), (blocker / "b", "home")])
    assert loc.path is None
    monkeypatch.setattr(jit, "cache_location", lambda: loc)
    f = jit.njit(cache=True)(lambda x: 2 * x)
    assert f(3) == 6
    assert type(f._cache).__name__ == "NullCache"


def test_cli_help_works_when_the_requested_cache_folder_is_unwritable():
    env = dict(os.environ, BILATERAL_CACHE_DIR="/dev/null/cache", HOME="/dev/null")
    out = subprocess.run([sys.executable, "-m", "bilateral.cli", "--help"], capture_output=True, text=True,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    assert "usage: bilateral" in out.stdout


@pytest.mark.parametrize("name,method", [("paper-s1", "auto"), ("paper-s1", "rk4"), ("panda-wall", "auto"),
                                         ("panda-wall", "rk4")])
def test_nothing_compiles_at_run_time_the_first_run_is_as_fast_as_the_second(name, method):
    """The closed loop runs on the core built at install time: a fresh process reports no
    compile time and its first run takes about what its second does (before: tens of seconds of
    JIT on a cold cache)."""
    code = ("from bilateral.scenario import load_scenario; from bilateral.sim.run import simulate\n"
            f"sc = load_scenario('{name}').with_duration(0.5).with_changes({{'solver.method': '{method}'}})\n"
            "a = simulate(sc, progress=False); b = simulate(sc, progress=False)\n"
            "print(a.compile_seconds, a.wall_seconds, b.compile_seconds, b.wall_seconds)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    first_compile, first_kernel, second_compile, second_kernel = map(float, out.stdout.split())
    assert first_compile == 0.0 and second_compile == 0.0
    assert first_kernel < 0.5 and second_kernel < 0.5
