"""No traceback reaches a CLI user: every bad input, option or environment gets a message and
its own exit code; usage errors and invalid scenarios are told apart."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from bilateral import cli
from bilateral.cli import EXIT_INTERNAL, EXIT_INVALID, EXIT_USAGE, main

QUICK = ["--duration", "0.2", "--no-figures", "--quiet"]


def _run(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err + cap.out
    return code, cap.out, cap.err


def test_out_that_is_a_file_is_a_usage_error_before_simulating(tmp_path, capsys, monkeypatch):
    f = tmp_path / "results.txt"
    f.write_text("keep me")
    monkeypatch.setattr("bilateral.sim.run.simulate", lambda *a, **k: pytest.fail("simulated anyway"))
    code, _, err = _run(["run", "paper-s1", "--out", str(f), *QUICK], capsys)
    assert code == EXIT_USAGE and "is a file" in err
    assert f.read_text() == "keep me"


def test_out_that_cannot_be_created_is_a_usage_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = _run(["run", "paper-s1", "--out", str(blocker / "sub" / "run"), *QUICK], capsys)
    assert code == EXIT_USAGE and "cannot write there" in err


def test_out_folder_of_other_files_is_never_replaced(tmp_path, capsys):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "thesis.tex").write_text("precious")
    code, _, err = _run(["run", "paper-s1", "--out", str(docs), *QUICK], capsys)
    assert code == EXIT_USAGE and "not a bilateral output" in err
    assert (docs / "thesis.tex").read_text() == "precious"
    code, _, err = _run(["compare", "paper-s1", "--controllers", "npd", "--out", str(docs), "--duration", "0.2",
                         "--quiet"], capsys)
    assert code == EXIT_USAGE and "no comparison.json" in err
    assert (docs / "thesis.tex").read_text() == "precious"


def test_a_rerun_leaves_no_file_of_the_earlier_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(["run", "paper-s1", "--out", str(out), *QUICK], capsys)[0] == 0
    (out / "animation.gif").write_bytes(b"GIF89a stale")
    (out / "old_figure.png").write_bytes(b"stale")
    assert _run(["run", "paper-s1", "--out", str(out), *QUICK], capsys)[0] == 0
    assert sorted(p.name for p in out.iterdir()) == ["scenario.toml", "summary.json", "trajectory.parquet"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_save_killed_midway_keeps_the_earlier_run_whole(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert _run(["run", "paper-s1", "--out", str(out), *QUICK], capsys)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # stands for the process dying while writing

    monkeypatch.setattr("bilateral.io.writers.write_json", killed)
    code, _, _ = _run(["run", "paper-s1", "--out", str(out), "--duration", "0.3", "--no-figures", "--quiet"], capsys)
    assert code == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert json.loads((out / "summary.json").read_text())["t_final"] == pytest.approx(0.2)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize(("old", "new", "match"), [
    (b"seed = 0\n", b"seed = 0\n# \xff\xfe not utf-8\n", "not UTF-8"),
    (b"seed = 0\n", b"seed = 0\na = " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested too deeply"),
    (b"duration = 150.0", b"duration = " + b"9" * 400, r"duration = 9{10}.*expected a finite number"),
    (b"seed = 0\n", b"seed = " + b"9" * 400 + b"\n", "an integer of 400 digits"),
    (b"seed = 0\n", b"seed = " + b"9" * 5000 + b"\n", "not valid TOML here"),
])
def test_hostile_toml_files_are_invalid_scenarios(tmp_path, capsys, old, new, match):
    from importlib import resources

    base = resources.files("bilateral.scenarios").joinpath("paper-s1.toml").read_bytes()
    assert old in base
    path = tmp_path / "s.toml"
    path.write_bytes(base.replace(old, new, 1))
    code, _, err = _run(["stability", str(path)], capsys)
    assert code == EXIT_INVALID
    assert re.search(match, err), err


@pytest.mark.parametrize("argv", [
    ["sweep", "paper-s1", "--vary", "controller.phi=1,2", "--workers", "-1", "--out", "x"],
    ["sweep", "paper-s1", "--vary", "controller.phi=1,2", "--batch-size", "-1", "--out", "x"],
    ["sweep", "paper-s1", "--vary", "controller.phi=1,2", "--seeds", "0", "--out", "x"],
    ["run", "paper-s1"],
    ["run", "paper-s1", "--out", "x", "--duration", "soon"],
    ["tune", "paper-s1", "--margin", "-0.5"],
    ["frobnicate"],
])
def test_usage_errors_have_their_own_exit_code(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(argv, capsys)
    assert code == EXIT_USAGE
    assert "usage" in err
    assert not (tmp_path / "x").exists()


def test_version_and_exit_codes_in_help(capsys):
    from bilateral import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"bilateral {__version__}"
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "exit codes:" in out and "64  usage error" in out and "examples:" in out


def test_every_option_of_every_command_has_help():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        assert p.epilog and "examples:" in p.epilog, name
        for action in p._actions:
            assert action.help, f"{name} {action.option_strings or action.dest}"


def test_an_unexpected_error_is_one_line_and_a_report_file(capsys, monkeypatch):
    def bug(args):
        raise RuntimeError("something the code did not expect")

    monkeypatch.setattr(cli.listing, "run", bug)
    code, _, err = _run(["list"], capsys)
    assert code == EXIT_INTERNAL
    assert "internal error: RuntimeError: something the code did not expect" in err
    path = err.split("details written to ")[1].split(";")[0]
    with open(path) as fh:
        assert "Traceback" in fh.read()
    os.unlink(path)


def test_warnings_are_shown_as_messages_without_source_lines(capsys, monkeypatch):
    import warnings

    def warns(args):
        warnings.warn("a likely slip", UserWarning, stacklevel=1)
        return 0

    monkeypatch.setattr(cli.listing, "run", warns)
    code, _, err = _run(["list"], capsys)
    assert code == 0
    assert err.strip() == "bilateral: warning: a likely slip"


def test_a_closed_pipe_stops_quietly():
    r, w = os.pipe()
    os.close(r)
    proc = subprocess.run([sys.executable, "-m", "bilateral.cli", "list"], stdout=w, stderr=subprocess.PIPE,
                          text=True, timeout=120)
    os.close(w)
    assert proc.returncode == 0
    assert proc.stderr == ""
