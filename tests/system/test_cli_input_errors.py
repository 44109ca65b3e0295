"""Ordinary bad input on the authoring and network commands gets its message and exit code,
never "internal error": a missing folder, an existing file without --force, a negative seed, a
duration that is not a finite positive number, and compare's variants from a baseline scenario."""

from __future__ import annotations

import pytest
import tomli_w

from bilateral.cli import EXIT_INVALID, EXIT_OK, EXIT_USAGE, main
from bilateral.config.scenario import load_scenario, scenario_to_dict


def test_init_into_a_missing_folder_names_it(tmp_path, capsys):
    assert main(["init", str(tmp_path / "sub" / "dir" / "x")]) == EXIT_USAGE
    assert f"the folder {tmp_path / 'sub' / 'dir'} does not exist" in capsys.readouterr().err


def test_tune_write_needs_an_existing_folder_and_force_to_overwrite(tmp_path, capsys):
    assert main(["tune", "paper-s1", "--write", str(tmp_path / "missing" / "t.toml")]) == EXIT_USAGE
    assert "does not exist" in capsys.readouterr().err
    mine = tmp_path / "mine.toml"
    mine.write_text("# my notes\n")
    assert main(["tune", "paper-s1", "--write", str(mine)]) == EXIT_USAGE
    assert "exists; choose another name or pass --force" in capsys.readouterr().err
    assert mine.read_text() == "# my notes\n"
    assert main(["tune", "paper-s1", "--write", str(mine), "--force"]) == EXIT_OK
    assert load_scenario(str(mine)).name == "paper-s1"


@pytest.mark.parametrize("argv, match", [
    (["--seed", "-3"], "'-3': expected an integer >= 0"),
    (["--duration", "nan"], "--duration nan: expected a finite number of seconds > 0"),
    (["--duration", "-5"], "--duration -5.0: expected a finite number of seconds > 0"),
])
def test_netem_refuses_a_bad_seed_or_duration(capsys, argv, match):
    assert main(["netem", "paper-s1", "--local", "127.0.0.1:9", "--remote", "127.0.0.1:9",
                 "--bind-local", "127.0.0.1:0", "--bind-remote", "127.0.0.1:0", *argv]) == EXIT_USAGE
    assert match in capsys.readouterr().err


@pytest.mark.parametrize("kind, extra", [("wave", {}), ("pd-joint", {"kp": 5.0})])
def test_compare_from_a_baseline_scenario_says_what_its_variants_need(tmp_path, capsys, kind, extra):
    base = load_scenario("paper-s1")
    changes = {"duration": 1.0, "controller": {"kind": kind, "sigma_local": 1.86, "sigma_remote": 1.86, **extra}}
    if kind == "pd-joint":  # joint-space P+d needs the same joints on both sides
        changes |= {"remote": scenario_to_dict(base)["local"], "subtask": {"kind": "none"}}
    sc = base.with_changes(changes)
    path = tmp_path / "baseline.toml"
    path.write_bytes(tomli_w.dumps(scenario_to_dict(sc)).encode())
    assert main(["compare", str(path), "--controllers", "npd,pd", "--out", str(tmp_path / "cmp"), "--quiet"]) \
        == EXIT_INVALID
    err = capsys.readouterr().err
    assert f"controller.kind = {kind!r}: the 'npd' variant takes its gain phi" in err
    assert not (tmp_path / "cmp" / "comparison.json").exists()
