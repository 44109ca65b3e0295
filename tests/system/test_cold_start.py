"""Nothing compiles at run time: the per-step code is the core built when the package is
installed (``src/core``, C++17), so a fresh process runs its first simulation as fast as its
second, and numba is neither a dependency nor imported."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest


@pytest.mark.parametrize("name,method", [("paper-s1", "auto"), ("paper-s1", "rk4"), ("panda-wall", "auto"),
                                         ("panda-wall", "rk4")])
@pytest.mark.slow
def test_nothing_compiles_at_run_time_the_first_run_is_as_fast_as_the_second(name, method):
    """The closed loop runs on the core built at install time: a fresh process reports no
    compile time and its first run takes about what its second does (before: tens of seconds of
    JIT on a cold cache)."""
    code = ("from bilateral.config.scenario import load_scenario; from bilateral.sim.run import simulate\n"
            f"sc = load_scenario('{name}').with_duration(0.5).with_changes({{'solver.method': '{method}'}})\n"
            "a = simulate(sc, progress=False); b = simulate(sc, progress=False)\n"
            "print(a.compile_seconds, a.wall_seconds, b.compile_seconds, b.wall_seconds)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    first_compile, first_kernel, second_compile, second_kernel = map(float, out.stdout.split())
    assert first_compile == 0.0 and second_compile == 0.0
    assert first_kernel < 0.5 and second_kernel < 0.5


@pytest.mark.slow
def test_numba_is_not_a_dependency_and_no_module_imports_it():
    project = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"] + [d for extra in project.get("optional-dependencies", {}).values() for d in extra]
    assert not [d for d in deps if d.lower().startswith(("numba", "llvmlite"))]
    src = Path(__file__).parents[2] / "src" / "bilateral"
    importers = [str(p.relative_to(src)) for p in src.rglob("*.py")
                 if "import numba" in p.read_text() or "from numba" in p.read_text()]
    assert importers == []
    code = ("import sys, bilateral.cli, bilateral.sim.run, bilateral.live.node, bilateral.console.server\n"
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
