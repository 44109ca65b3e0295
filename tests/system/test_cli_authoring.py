"""Writing scenarios: ``init`` (a commented template), ``show`` (resolved or as written) and
``tune --write`` (the user's file kept as written, only the gains changed)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from bilateral.cli import EXIT_USAGE, main
from bilateral.config.scenario import load_scenario, scenario_to_dict


def test_init_writes_a_commented_valid_scenario_that_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["init", "my-setup"]) == 0
    text = (tmp_path / "my-setup.toml").read_text()
    assert text.count("#") > 40  # commented: every field explained
    sc = load_scenario(tmp_path / "my-setup.toml")
    assert sc.name == "my-setup" and sc.remote.dof == 3
    assert main(["run", "my-setup.toml", "--out", "runs/mine", "--duration", "0.5", "--no-figures", "--quiet"]) == 0
    assert main(["init", "my-setup"]) == EXIT_USAGE  # never overwrites without --force
    assert "exists" in capsys.readouterr().err


def test_show_prints_the_resolved_scenario_which_parses_back(capsys):
    assert main(["show", "paper-s3"]) == 0
    out = capsys.readouterr().out
    raw = tomllib.loads(out)
    assert raw == scenario_to_dict(load_scenario("paper-s3"))
    assert main(["show", "paper-s3", "--as-written"]) == 0
    assert "# Scenario 3 of the paper" in capsys.readouterr().out


def test_tune_write_keeps_the_users_file_and_changes_only_the_gains(tmp_path, capsys):
    src = tmp_path / "mine.toml"
    from importlib import resources

    original = resources.files("bilateral.scenarios").joinpath("paper-s3.toml").read_text()
    original = original.replace('name = "paper-s3"', 'name = "mine"  # my comment stays')
    src.write_text(original)
    out = tmp_path / "tuned" / "tuned.toml"
    out.parent.mkdir()
    assert main(["tune", str(src), "--margin", "0.05", "--write", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "phi" in printed and "%)" in printed
    written = out.read_text()
    assert "# my comment stays" in written and "# Scenario 3 of the paper" in written
    changed = [(a, b) for a, b in zip(original.splitlines(), written.splitlines()) if a != b]
    assert len(original.splitlines()) == len(written.splitlines())
    assert {a.split("=")[0].strip() for a, _ in changed} <= {"phi", "sigma_local", "sigma_remote"}
    tuned = load_scenario(out)
    assert tuned.controller != load_scenario(src).controller
    assert tuned.environment == load_scenario(src).environment


def test_a_retuned_shipped_urdf_scenario_written_elsewhere_keeps_its_paths_resolvable(tmp_path):
    pytest.importorskip("pinocchio")
    from dataclasses import replace
    from importlib import resources

    from bilateral.io.writers import retuned_toml

    folder = resources.files("bilateral.scenarios")
    sc = load_scenario("panda-wall")
    ctrl = replace(sc.controller, phi=tuple(0.5 * p for p in sc.controller.phi))
    text = retuned_toml(folder.joinpath("panda-wall.toml").read_text(), ctrl,
                        source_dir=Path(str(folder)), target_dir=tmp_path)
    (tmp_path / "panda.toml").write_text(text)
    again = load_scenario(tmp_path / "panda.toml")
    assert again.controller == ctrl
    assert again.remote.urdf == sc.remote.urdf and again.local.urdf == sc.local.urdf
