"""Overrides (CLI ``--duration``/``--step``, ``Scenario.with_step``/``with_duration``) get the
same validation as the scenario file."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from importlib import resources

import pytest
import tomli_w

from bilateral.cli import main
from bilateral.config.scenario import ScenarioError, load_scenario
from bilateral.sim.run import simulate


@pytest.fixture
def shrinking_delay_file(tmp_path):
    """paper-s1 for 4 s with a forward delay 0.5 - 0.1 t: >= 0.1 s on [0, 4], < 0 after t = 5 s."""
    raw = tomllib.loads(resources.files("bilateral.scenarios").joinpath("paper-s1.toml").read_text())
    raw["duration"] = 4.0
    raw["channel"]["forward"] = {"kind": "expression", "expr": "0.5 - 0.1*t"}
    path = tmp_path / "shrinking.toml"
    path.write_text(tomli_w.dumps(raw))
    return path


def test_a_longer_duration_that_makes_an_expression_delay_negative_is_refused(shrinking_delay_file, capsys):
    sc = load_scenario(shrinking_delay_file)
    with pytest.raises(ScenarioError, match=r"channel\.forward\.expr = '0\.5 - 0\.1\*t': the delay reaches -0\.5"):
        sc.with_duration(10.0)
    assert main(["stability", str(shrinking_delay_file)]) in (0, 4)  # the file itself is valid
    capsys.readouterr()
    for cmd in (["run", str(shrinking_delay_file), "--out", "unused", "--duration", "10"],
                ["stability", str(shrinking_delay_file), "--duration", "10"]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert "--duration 10.0: channel.forward.expr" in err and "< 0" in err


@pytest.mark.parametrize("step", ["inf", "nan", "-1e-3", "0", "1e6"])
def test_step_override_outside_zero_to_duration_is_refused(step, capsys):
    assert main(["run", "paper-s1", "--out", "unused", f"--step={step}", "--quiet"]) == 2
    assert "--step" in capsys.readouterr().err


def test_with_step_validates_like_the_file():
    sc = load_scenario("paper-s1")
    with pytest.raises(ScenarioError, match=r"solver\.step = -0\.001: expected a number > 0"):
        sc.with_step(-1e-3)
    assert sc.with_step(2e-3).solver.step == 2e-3
    assert sc.with_step(2e-3).with_step(None) == sc
    with pytest.raises(ScenarioError, match=r"duration = 0\.0: expected a number > 0"):
        sc.with_duration(0.0)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("duration", -1.0, r"duration = -1\.0: expected a finite number > 0"),
    ("duration", float("inf"), r"duration = inf"),
    ("step", -1e-3, r"solver\.step = -0\.001"),
    ("step", float("nan"), r"solver\.step = nan"),
])
def test_simulate_refuses_time_settings_made_with_dataclasses_replace(field, value, match):
    sc = load_scenario("paper-s1")
    bad = replace(sc, duration=value) if field == "duration" else replace(sc, solver=replace(sc.solver, step=value))
    with pytest.raises(ScenarioError, match=match):
        simulate(bad, progress=False)
