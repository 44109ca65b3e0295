"""Scenario files with URDF robots: resolution relative to the file, and clear errors that name
the file and the element."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

pytest.importorskip("pinocchio")

from bilateral.config.scenario import ScenarioError, load_scenario, parse_scenario, scenario_to_dict

DATA = Path(__file__).parents[1] / "data"
BASE = tomllib.loads((DATA / "paper-s1-urdf.toml").read_text())


def _raw():
    import copy

    return copy.deepcopy(BASE)


def _err(raw, match, base_dir=DATA):
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(raw, base_dir=base_dir)


def test_urdf_path_is_relative_to_the_scenario_file():
    sc = load_scenario(DATA / "paper-s1-urdf.toml")
    assert Path(sc.local.urdf) == DATA / "planar2r.urdf"
    assert sc.local.torque_limit == (20.0, 20.0) and sc.local.torque_limit_from_urdf
    assert sc.task_axes == ("x", "y")


def test_round_trip_through_the_resolved_table():
    sc = load_scenario(DATA / "paper-s1-urdf.toml")
    again = parse_scenario(scenario_to_dict(sc))
    assert again == sc


def test_missing_urdf_file_names_the_field_and_where_it_looked():
    raw = _raw()
    raw["remote"]["urdf"] = "nope.urdf"
    _err(raw, r"remote.urdf = 'nope.urdf': expected an existing URDF file .*nope.urdf")


def test_unknown_frame_names_the_file_and_the_frame(tmp_path):
    raw = _raw()
    raw["remote"]["end_effector"] = "tool0"
    _err(raw, r"remote.end_effector: .*planar3r.urdf: no frame 'tool0' \(frames: .*end_effector")


def test_a_urdf_that_does_not_parse_names_the_file(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    raw = _raw()
    raw["local"]["urdf"] = str(bad)
    _err(raw, r"local.urdf: .*broken.urdf: the URDF does not parse")


def test_joint_without_limits_is_refused_naming_the_joint(tmp_path):
    text = (DATA / "planar2r.urdf").read_text()
    first = text.index("<limit")
    end = text.index("/>", first) + 2
    (tmp_path / "nolimit.urdf").write_text(text[:first] + '<limit effort="20" velocity="10"/>' + text[end:])
    raw = _raw()
    raw["local"]["urdf"] = "nolimit.urdf"
    _err(raw, r"local.urdf: .*nolimit.urdf: joint 'joint1' has no <limit lower upper>", tmp_path)


def test_task_dimensions_must_match():
    raw = _raw()
    raw["remote"]["task_axes"] = ["x", "y", "z"]
    _err(raw, r"remote.task_axes = \['x', 'y', 'z'\]: expected the local robot's task axes \['x', 'y'\]")


def test_task_axes_are_validated():
    raw = _raw()
    raw["local"]["task_axes"] = ["x", "w"]
    _err(raw, r"local.task_axes = \['x', 'w'\]: expected 2 or 3 distinct axes")
    raw["local"]["task_axes"] = ["y", "x"]
    _err(raw, r"local.task_axes = \['y', 'x'\]: expected the axes in x, y, z order")


def test_initial_angles_must_lie_inside_the_urdf_limits():
    raw = _raw()
    raw["remote"]["q0"] = [0.5, 4.0, 0.0]
    _err(raw, r"remote.q0\[1\] = 4.0: expected an angle inside the URDF limits of joint 'joint2'")


def test_torque_limit_is_urdf_or_numbers():
    raw = _raw()
    raw["remote"]["torque_limit"] = "max"
    _err(raw, r"remote.torque_limit = 'max': expected 'urdf', a number or a list of numbers")
    raw["remote"]["torque_limit"] = [5.0, 6.0, 7.0]
    assert parse_scenario(raw, base_dir=DATA).remote.torque_limit == (5.0, 6.0, 7.0)


def test_a_planar_chain_cannot_be_coupled_with_a_urdf_robot():
    raw = _raw()
    raw["local"] = {"model": "planar", "link_lengths": [0.38, 0.38], "link_masses": [0.3, 0.3],
                    "torque_limit": 20.0, "q0": [2.0, 1.5]}
    _err(raw, r"local.model = 'planar': expected 'urdf' like the other robot")


def test_operator_axes_must_be_task_axes():
    raw = _raw()
    raw["operator"]["z"] = {"kind": "constant", "value": 1.0}
    _err(raw, r"operator: unknown key 'z'; allowed keys: x, y")


def test_phi_and_wall_normal_take_the_task_dimension():
    sc = load_scenario("panda-wall")
    assert sc.task_axes == ("x", "y", "z") and len(sc.controller.phi) == 3
    assert len(sc.environment.normal) == 3
    table = scenario_to_dict(sc)
    table["controller"]["phi"] = [1.0, 2.0]
    with pytest.raises(ScenarioError, match=r"controller.phi = \[1.0, 2.0\]: expected a list of 3 numbers"):
        parse_scenario(table)
    table = scenario_to_dict(sc)
    table["environment"]["normal"] = [0.0, 1.0]
    with pytest.raises(ScenarioError, match=r"environment.normal = \[0.0, 1.0\]: expected a list of 3 numbers"):
        parse_scenario(table)


def test_joint_centering_defaults_to_the_middle_of_the_urdf_limits():
    sc = load_scenario("panda-wall")
    lower, upper = sc.remote.chain().position_limits
    assert sc.subtask.kind == "joint-centering"
    assert sc.subtask.center == pytest.approx(tuple(0.5 * (lower + upper)), abs=1e-15)
    assert sc.subtask.weight == pytest.approx(tuple(1.0 / (upper - lower) ** 2), rel=1e-15)
