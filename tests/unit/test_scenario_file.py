"""The scenario file: validated on load; errors name the field, the value and the expectation."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import pytest

from bilateral.config.scenario import ScenarioError, load_scenario, parse_scenario, scenario_to_dict


@pytest.fixture
def raw():
    return tomllib.loads(resources.files("bilateral.scenarios").joinpath("paper-s3.toml").read_text())


def _err(raw, match):
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(raw)


def test_issue_example_names_parse(raw):
    # the issue's example uses an expression for the backward delay and an explicit step
    raw["channel"]["backward"] = {"kind": "expression", "expr": "0.1 + 0.1*sin(t)"}
    raw["solver"]["step"] = 1e-3
    sc = parse_scenario(raw)
    assert sc.solver.step == 1e-3
    assert sc.backward.bounds(150.0).maximum == pytest.approx(0.2, abs=1e-6)


def test_unknown_key_is_an_error_naming_it(raw):
    raw["controller"]["gain"] = 1.0
    _err(raw, r"controller: unknown key 'gain'")
    raw2 = {**raw, "durration": 3}
    _err(raw2, r"unknown key 'durration'")


def test_wrong_type_names_field_value_and_expectation(raw):
    raw["duration"] = "long"
    _err(raw, r"duration = 'long': expected a number")


def test_wrong_length_names_field(raw):
    raw["remote"]["q0"] = [0.1, 0.2]
    _err(raw, r"remote.q0 = \[0.1, 0.2\]: expected a list of 3 numbers, got 2")


def test_non_positive_mass_names_the_element(raw):
    raw["remote"]["link_masses"][1] = -0.3
    _err(raw, r"remote.link_masses\[1\] = -0.3: expected a number > 0 \(kg\)")


def test_negative_delays_are_errors(raw):
    bad = copy.deepcopy(raw)
    bad["channel"]["forward"] = {"kind": "sinusoid", "offset": 0.05, "amplitude": 0.1, "frequency": 1.0}
    _err(bad, r"channel.forward: .*cannot be negative")
    bad = copy.deepcopy(raw)
    bad["channel"]["backward"] = {"kind": "expression", "expr": "0.05*sin(t)"}
    _err(bad, r"channel.backward.expr .* < 0")
    bad = copy.deepcopy(raw)
    bad["channel"]["backward"] = {"kind": "constant", "value": -0.1}
    _err(bad, r"channel.backward.value = -0.1: expected a number >= 0")


def test_expression_cannot_execute_code(raw):
    raw["channel"]["forward"] = {"kind": "expression", "expr": "__import__('os').system('true')"}
    _err(raw, r"channel\.forward\.expr = .*__import__.*: (unknown name|attribute access)")


def test_unknown_kind_lists_the_choices(raw):
    raw["channel"]["forward"] = {"kind": "gamma"}
    _err(raw, r"channel.forward.kind = 'gamma': expected one of 'constant', 'sinusoid'")
    raw["channel"]["forward"] = {"kind": "constant", "value": 0.1}
    raw["local"]["model"] = "mujoco"
    _err(raw, r"local.model = 'mujoco': expected one of 'planar', 'planar-rods', 'urdf'")


def test_non_increasing_points_are_rejected(raw):
    raw["operator"]["x"] = {"kind": "piecewise-linear", "points": [[0, 0], [5, -3], [4, -3]]}
    _err(raw, r"operator.x.points\[2\]\[0\] = 4: expected a time > the previous one")


def test_missing_required_key(raw):
    del raw["local"]["q0"]
    _err(raw, r"local: missing required key 'q0'")


def test_asymmetric_quadratic_subtask_is_rejected(raw):
    raw["subtask"]["Q"][0][1] = 0.5
    _err(raw, r"subtask.Q\[1\]\[0\] .*symmetric")


def test_trace_file_is_resolved_relative_to_the_scenario(tmp_path, raw):
    (tmp_path / "d.csv").write_text("t,delay\n0,0.1\n10,0.2\n20,0.05\n")
    raw["channel"]["forward"] = {"kind": "trace", "file": "d.csv"}
    import tomli_w

    (tmp_path / "s.toml").write_text(tomli_w.dumps(raw))
    sc = load_scenario(tmp_path / "s.toml")
    b = sc.forward.bounds(20.0)
    assert (b.minimum, b.maximum) == (0.05, 0.2)
    assert b.max_rate == pytest.approx(0.015)


@pytest.mark.parametrize("name", ["paper-s1", "paper-s2", "paper-s3"])
def test_resolved_scenario_round_trips(name):
    sc = load_scenario(name)
    assert parse_scenario(scenario_to_dict(sc)) == sc


def test_not_a_file_nor_a_shipped_name():
    with pytest.raises(ScenarioError, match="neither a shipped scenario"):
        load_scenario("paper-s9")


def test_invalid_toml_is_reported(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("duration = = 3")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(p)


def test_a_trace_with_nan_is_an_invalid_scenario_for_run_stability_and_tune(tmp_path, raw):
    from bilateral.cli import main

    (tmp_path / "d.csv").write_text("t,delay\n0,0.1\n5,nan\n10,0.2\n")
    raw["channel"]["forward"] = {"kind": "trace", "file": "d.csv"}
    import tomli_w

    (tmp_path / "s.toml").write_text(tomli_w.dumps(raw))
    with pytest.raises(ScenarioError, match=r"channel\.forward\.file: .*d\.csv:3: expected finite numbers"):
        load_scenario(tmp_path / "s.toml")
    for argv in (["stability", str(tmp_path / "s.toml")], ["tune", str(tmp_path / "s.toml")]):
        assert main(argv) == 2


def test_unknown_key_suggests_the_close_one(raw):
    raw["controller"]["sigma_remot"] = raw["controller"].pop("sigma_remote")
    _err(raw, r"controller: unknown key 'sigma_remot' \(did you mean 'sigma_remote'\?\)")


def test_unknown_kind_suggests_the_close_one(raw):
    raw["channel"]["forward"] = {"kind": "sinusiod", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}
    _err(raw, r"channel\.forward\.kind = 'sinusiod': expected one of .* \(did you mean 'sinusoid'\?\)")


def test_a_delay_longer_than_the_run_warns_milliseconds(raw):
    from bilateral.config.scenario import ScenarioWarning

    raw["channel"]["forward"] = {"kind": "constant", "value": 200.0}
    with pytest.warns(ScenarioWarning, match=r"channel\.forward: the delay reaches 200 s.*milliseconds\?"):
        parse_scenario(raw)


def test_an_initial_angle_beyond_two_pi_warns_degrees(raw):
    from bilateral.config.scenario import ScenarioWarning

    raw["local"]["q0"] = [120.0, 1.0]
    with pytest.warns(ScenarioWarning, match=r"local\.q0\[0\] = 120 rad .*degrees\?"):
        parse_scenario(raw)


def test_a_plain_scenario_warns_nothing(raw):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parse_scenario(raw)
