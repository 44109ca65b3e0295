"""What each entry point imports: a command loads only the libraries it uses (the whole-process
time of ``bilateral run`` is mostly imports, see benchmarks/RESULTS.md).

Each check runs in a fresh interpreter, so what this test process already imported does not
count."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

# never needed by a planar run, the parser or the help text
HEAVY = ("matplotlib", "dask", "distributed", "pinocchio", "tomlkit", "pandas", "scipy.optimize", "scipy.stats",
         "scipy.spatial")


def _imported_after(code: str) -> set[str]:
    """The modules loaded in a fresh interpreter after running ``code``."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=600)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def _loaded(modules: set[str], names) -> list[str]:
    return sorted(n for n in names if n in modules)


def test_help_imports_no_numerical_library():
    mods = _imported_after("from bilateral.cli import main\n"
                           "import contextlib, io\n"
                           "with contextlib.redirect_stdout(io.StringIO()):\n"
                           "    assert main(['--help']) == 0\n"
                           "    assert main(['run', '--help']) == 0")
    assert _loaded(mods, (*HEAVY, "numba", "numpy", "scipy", "pyarrow", "bilateral.config.scenario")) == []


def test_scenario_parser_imports_no_plotting_cluster_or_parquet():
    mods = _imported_after("from bilateral.config.scenario import load_scenario\nload_scenario('paper-s3')")
    assert _loaded(mods, (*HEAVY, "pyarrow", "numba", "bilateral.plots")) == []


@pytest.mark.slow
def test_stability_json_does_not_load_parquet():
    mods = _imported_after("from bilateral.cli import main\n"
                           "import contextlib, io\n"
                           "with contextlib.redirect_stdout(io.StringIO()):\n"
                           "    assert main(['stability', 'paper-s3', '--json']) == 0")
    assert _loaded(mods, (*HEAVY, "pyarrow", "numba")) == []


@pytest.mark.slow
@pytest.mark.parametrize("entry", ["main(argv)", "main()"])
def test_run_without_figures_loads_no_plotting_cluster_or_urdf(tmp_path, entry):
    """Also as the process itself (``main()``, which tunes the garbage collector): the same
    files come out."""
    argv = ["run", "paper-s1", "--duration", "1", "--no-figures", "--quiet", "--out", str(tmp_path / "r")]
    call = f"main({argv!r})" if entry == "main(argv)" else "main()"
    mods = _imported_after("import sys, contextlib, io\nfrom bilateral.cli import main\n"
                           f"sys.argv = ['bilateral'] + {argv!r}\n"
                           f"with contextlib.redirect_stdout(io.StringIO()):\n    assert {call} == 0")
    assert _loaded(mods, HEAVY) == []
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["scenario.toml", "summary.json", "trajectory.parquet"]


@pytest.mark.slow
def test_process_entry_restores_a_collecting_gc():
    """``main()`` as the process holds the collector off only while it imports and parses."""
    out = subprocess.run([sys.executable, "-c",
                          "import gc, sys, contextlib, io\nfrom bilateral import cli\n"
                          "sys.argv = ['bilateral', 'stability', 'paper-s1']\n"
                          "with contextlib.redirect_stdout(io.StringIO()):\n    cli.main()\n"
                          "print(gc.isenabled())"], capture_output=True, text=True, check=True, timeout=600)
    assert out.stdout.strip().splitlines()[-1] == "True"
