"""The `bilateral` command end to end: a scenario file in, data, summary and figures out."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest
import tomli_w

from bilateral.cli import main
from bilateral.config.scenario import load_scenario
from bilateral.io.records import read_trajectory
from bilateral.sim.trajectory import trajectory_columns


@pytest.fixture
def scenario_file(tmp_path):
    raw = tomllib.loads(resources.files("bilateral.scenarios").joinpath("paper-s3.toml").read_text())
    raw["name"] = "my-setup"
    raw["duration"] = 6.0
    raw["channel"]["backward"] = {"kind": "expression", "expr": "0.05 + 0.05*abs(sin(0.7*t))"}
    (tmp_path / "trace.csv").write_text("t,delay\n0,0.12\n3,0.08\n6,0.1\n")
    raw["channel"]["forward"] = {"kind": "trace", "file": "trace.csv"}
    raw["operator"]["y"] = {"kind": "sum", "terms": [{"kind": "hann", "amplitude": 0.5, "start": 1.0, "width": 2.0},
                                                     {"kind": "constant", "value": 0.1}]}
    path = tmp_path / "my-setup.toml"
    path.write_text(tomli_w.dumps(raw))
    return path


@pytest.mark.slow
def test_run_writes_every_output_and_a_rerunnable_scenario(scenario_file, tmp_path, capsys):
    out = tmp_path / "runs" / "mine"
    assert main(["run", str(scenario_file), "--out", str(out), "--quiet"]) == 0
    assert "my-setup: finished at t = 6 s" in capsys.readouterr().out
    tr = read_trajectory(out / "trajectory.parquet")
    assert tr.columns == trajectory_columns(2, 3)
    for name in ("t", "local_q1", "local_qd2", "local_x", "remote_q3", "remote_y", "local_tau1", "remote_tau_cmd3",
                 "ste3", "operator_fx", "env_fx", "d_forward", "d_backward", "lyapunov"):
        assert name in tr.columns
    assert len(tr) == 601 and tr.t[-1] == pytest.approx(6.0)
    # the recorded delays are the profiles
    assert tr["d_backward"] == pytest.approx(0.05 + 0.05 * np.abs(np.sin(0.7 * tr.t)), abs=1e-12)
    assert tr["d_forward"][0] == pytest.approx(0.12)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("final_position_error", "final_ste_norm", "time_to_converge_1mm", "peak_commanded_torque",
                "saturated_fraction", "min_local_manip_det", "certificate", "status"):
        assert key in summary
    assert summary["status"] == "finished"
    assert summary["certificate"]["conditions"]
    for fig in ("operator_force.png", "positions.png", "paths.png", "ste.png", "contact_force.png",
                "snapshots.png", "lyapunov.png", "animation.gif"):
        assert (out / fig).stat().st_size > 1000
    again = load_scenario(out / "scenario.toml")
    assert again == load_scenario(scenario_file)


def test_stability_table_and_json(capsys):
    assert main(["stability", "paper-s3"]) == 0
    text = capsys.readouterr().out
    assert "Omega_max = 3.355" in text and "Omega_max = 6.71" in text
    assert "min_k phi_k,fixed = 2.062" in text and "verdict: Theorem 1 holds" in text
    assert main(["stability", "paper-s3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["holds"] is True
    assert data["quantities"]["min_phi_fixed"] == pytest.approx(2.0615622, rel=1e-6)


def test_tune_writes_a_scenario_that_passes(scenario_file, tmp_path, capsys):
    tuned = tmp_path / "tuned.toml"
    assert main(["tune", str(scenario_file), "--margin", "0.1", "--write", str(tuned)]) == 0
    assert "verdict: Theorem 1 holds" in capsys.readouterr().out
    assert main(["stability", str(tuned)]) == 0


def test_invalid_file_exits_2_naming_the_field(scenario_file, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    raw = tomllib.loads(scenario_file.read_text())
    raw["local"]["link_lengths"] = [0.3, -1]
    bad.write_text(tomli_w.dumps(raw))
    assert main(["stability", str(bad)]) == 2
    assert "local.link_lengths[1] = -1: expected a number > 0 (m)" in capsys.readouterr().err
    partial = tmp_path / "partial.toml"
    partial.write_text("duration = 1.0\n")
    assert main(["run", str(partial), "--out", str(tmp_path / "x")]) == 2
    assert "scenario: missing required key 'channel'" in capsys.readouterr().err


def test_list_shows_the_registries(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "paper-s3" in out and "expression" in out and "hann" in out and "npd" in out


def test_console_script_runs():
    proc = subprocess.run([sys.executable, "-m", "bilateral.cli", "list"], capture_output=True, text=True, check=True)
    assert "scenarios: paper-s1" in proc.stdout
