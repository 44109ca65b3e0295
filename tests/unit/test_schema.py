"""The one scenario schema: the parser, the write-back, the sweep's key rules and ``bilateral
list`` all come from it, so they cannot disagree."""

from __future__ import annotations

import json
import re
import tomllib
from importlib import resources

import pytest

from bilateral.cli import main
from bilateral.config import sweep_rules
from bilateral.config.listing import describe
from bilateral.config.scenario import ScenarioError, parse_scenario, scenario_to_dict
from bilateral.model.controllers import CONTROLLERS
from bilateral.model.shaping import SHAPING_CODES
from bilateral.model.subtask import SUBTASK_CODES

PROBE = "zz_probe"
ROWS = describe()


def _raw():
    """paper-s3: two planar chains (2 and 3 joints), task axes x, y, every table present."""
    return tomllib.loads(resources.files("bilateral.scenarios").joinpath("paper-s3.toml").read_text())


def _set(raw: dict, path: str, value) -> None:
    *tables, key = path.split(".")
    node = raw
    for name in tables:
        node = node.setdefault(name, {})  # a table the file leaves to its defaults ([network])
    node[key] = value


def _accepted_keys(path: str, kind_key: str | None, kind: str | None) -> set[str]:
    """The keys the parser accepts at ``path`` for ``kind``, read from its unknown-key error."""
    raw = _raw()
    if path == "":
        raw[PROBE] = 1
    elif kind_key is None:
        node = raw
        for name in path.split("."):
            node = node.setdefault(name, {})
        node[PROBE] = 1
    else:
        _set(raw, path, {kind_key: kind, PROBE: 1})
    with pytest.raises(ScenarioError) as info:
        parse_scenario(raw)
    where = path or "scenario"
    m = re.fullmatch(rf"{re.escape(where)}: unknown key '{PROBE}'; allowed keys: (.*)", str(info.value))
    assert m, str(info.value)
    return set(m.group(1).split(", "))


def _listed_tables():
    """(file path to probe, kind key, kind, listed keys) for every table and kind of the listing."""
    out = {}
    for r in ROWS:
        if r["key"] is None:
            continue  # an option of a value (shaping functions), not a table
        path = r["table"].split(", ")[0]
        out.setdefault((path, r["kind"]), set()).add(r["key"])
    for (path, kind), keys in out.items():
        yield path, sweep_rules.kind_key(path), kind, keys


@pytest.mark.parametrize(("path", "kind_key", "kind", "listed"), list(_listed_tables()),
                         ids=lambda v: v if isinstance(v, str) else None)
def test_every_key_the_parser_accepts_is_listed_and_every_listed_key_is_accepted(path, kind_key, kind, listed):
    accepted = _accepted_keys(path, kind_key, kind)
    if path == "operator":
        # paper-s3's task axes are x, y: z is listed as existing only with a z task axis
        z = next(r for r in ROWS if r["table"] == "operator" and r["key"] == "z")
        assert z["only_when"] == "when z is a task axis"
        assert accepted == listed - {"z"}
    else:
        assert accepted == listed


def test_the_listing_has_every_kind_of_every_registry_in_its_order():
    def kinds_of(section):
        return list(dict.fromkeys(r["kind"] for r in ROWS if r["section"] == section))

    assert kinds_of("delay profiles") == list(sweep_rules.kinds("channel.forward"))
    assert kinds_of("force profiles") == list(sweep_rules.kinds("operator.x"))
    assert kinds_of("sub-task costs") == list(SUBTASK_CODES)
    assert kinds_of("controllers") == list(CONTROLLERS)
    assert kinds_of("shaping functions") == list(SHAPING_CODES)
    assert kinds_of("robot models") == ["planar", "planar-rods", "urdf"]
    assert kinds_of("environments") == ["none", "wall"]


def test_every_listed_key_has_a_type_and_a_meaning():
    keyed = [r for r in ROWS if r["key"] is not None]
    assert keyed
    missing = [(r["table"], r["kind"], r["key"]) for r in keyed if not (r["type"] and r["doc"] and r["default"])]
    assert not missing


def test_listed_units_are_the_units_the_errors_name():
    raw = _raw()
    raw["channel"]["forward"] = {"kind": "random", "offset": 0.1, "amplitude": 0.05, "bandwidth": -1.0}
    row = next(r for r in ROWS if r["kind"] == "random" and r["key"] == "bandwidth")
    assert row["unit"] == "rad/s"
    with pytest.raises(ScenarioError, match=r"channel\.forward\.bandwidth = -1\.0: expected a number > 0 \(rad/s\)"):
        parse_scenario(raw)


# ----------------------------------------------------------------------------- one sample per kind
def _samples(tmp_path):
    (tmp_path / "d.csv").write_text("t,delay\n0,0.1\n10,0.2\n")
    trace = str(tmp_path / "d.csv")
    return {
        "channel.forward": {
            "constant": {"value": 0.1},
            "sinusoid": {"offset": 0.1, "amplitude": 0.05, "frequency": 1.0},
            "piecewise-linear": {"points": [[0.0, 0.1], [5.0, 0.2]]},
            "random": {"offset": 0.1, "amplitude": 0.05},
            "trace": {"file": trace},
            "expression": {"expr": "0.1 + 0.05*sin(t)"},
            "network": {"delay": {"kind": "constant", "value": 0.1}},
        },
        "operator.x": {
            "constant": {"value": 1.0},
            "piecewise-linear": {"points": [[0, 0], [1, 2]]},
            "hann": {"amplitude": 2.0, "width": 3.0},
            "sum": {"terms": [{"kind": "constant", "value": -1.0}, {"kind": "hann", "amplitude": 2.0, "width": 3.0}]},
        },
        "subtask": {
            "quadratic": {"Q": [[0.01, -0.02, 0.01], [-0.02, 0.04, -0.02], [0.01, -0.02, 0.01]]},
            "joint-centering": {},
            "none": {},
            "manipulability": {},
        },
        "controller": {
            "npd": {"phi": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24},
            "pd": {"kp": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24},
            "wave": {"sigma_local": 1.86, "sigma_remote": 6.24},
            "tdpa": {"phi": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24},  # on RK4 by its kind
            "pd-joint": {"kp": 10.0, "sigma_local": 1.86, "sigma_remote": [6.24, 6.24], ALSO: _SAME_JOINTS},
        },
        "environment": {
            "none": {},
            "wall": {"position": -0.02, "normal": [1.0, 0.0], "stiffness": 1e4},
        },
        "local": {
            "planar": {"link_lengths": [0.38, 0.38], "link_masses": [0.3, 0.3], "torque_limit": 20.0,
                       "q0": [2.0, 1.5]},
            "planar-rods": {"link_lengths": [0.38, 0.38], "link_masses": [0.3, 0.3], "torque_limit": 20.0,
                            "q0": [2.0, 1.5]},
        },
    }


def _with(path: str, table: dict) -> dict:
    """The base scenario with ``table`` at ``path``; a sample's ``ALSO`` entry holds the other
    fields its kind needs (dotted paths: joint-space P+d needs a pair with the same joints and no
    sub-task)."""
    raw = _raw()
    table = dict(table)
    for other, value in table.pop(ALSO, {}).items():
        _set(raw, other, value)
    _set(raw, path, table)
    return raw


ALSO = "__also__"
_SAME_JOINTS = {"remote.link_lengths": [0.38, 0.38], "remote.link_masses": [0.3, 0.3], "remote.q0": [0.5, 1.0],
                "remote.qd0": [0.0, 0.0], "subtask": {"kind": "none"}}


def _each_sample(tmp_path):
    for path, by_kind in _samples(tmp_path).items():
        key = sweep_rules.kind_key(path)
        for kind, table in by_kind.items():
            yield path, kind, {key: kind, **table}


def test_every_kind_has_a_sample_here(tmp_path):
    samples = _samples(tmp_path)
    for path, by_kind in samples.items():
        expected = set(sweep_rules.kinds(path)) - ({"urdf"} if path == "local" else set())  # test_scenario_urdf.py
        assert set(by_kind) == expected, path


@pytest.mark.slow
def test_every_kind_round_trips_through_the_written_table(tmp_path):
    for path, kind, table in _each_sample(tmp_path):
        sc = parse_scenario(_with(path, table))
        written = scenario_to_dict(sc)
        assert parse_scenario(written) == sc, (path, kind)
        # every default is written out: the written table parses the same with no defaults to fill
        node = written
        for name in path.split("."):
            node = node[name]
        assert set(node) == sweep_rules.kind_keys(path, kind), (path, kind)


def test_a_key_left_out_takes_the_listed_default(tmp_path):
    checked = 0
    for path, kind, table in _each_sample(tmp_path):
        t = sweep_rules.table_at(path)
        for f in t.kind(kind).fields:
            row = next(r for r in ROWS if r["kind"] == kind and r["key"] == f.key and r["table"] == t.where)
            try:
                listed = float(row["default"])
            except ValueError:
                continue  # required, or a default told in words ("zeros", "the scenario's seed")
            sc = parse_scenario(_with(path, {k: v for k, v in table.items() if k != f.key}))
            obj = sc.operator_x if path == "operator.x" else (sc.forward if path == "channel.forward"
                                                                else getattr(sc, path))
            assert getattr(obj, f.name) == listed, (path, kind, f.key)
            checked += 1
    assert checked >= 8  # phase, bandwidth, components, start, b, damping, gain, gravity, ...


def test_a_random_delay_seed_defaults_to_the_scenario_seed_and_is_written_out():
    raw = _with("channel.forward", {"kind": "random", "offset": 0.1, "amplitude": 0.05})
    raw["seed"] = 7
    sc = parse_scenario(raw)
    assert sc.forward.seed == 7
    assert scenario_to_dict(sc)["channel"]["forward"]["seed"] == 7


def test_nested_force_terms_are_named_by_their_path():
    raw = _with("operator.x", {"kind": "sum", "terms": [{"kind": "constant", "value": 1.0},
                                                        {"kind": "hann", "amplitude": 1.0, "width": 0}]})
    with pytest.raises(ScenarioError, match=r"operator\.x\.terms\[1\]\.width = 0: expected a number > 0 \(s\)"):
        parse_scenario(raw)
    raw = _with("operator.x", {"kind": "hann", "amplitud": 1.0, "width": 1.0})
    with pytest.raises(ScenarioError, match=r"operator\.x: unknown key 'amplitud' \(did you mean 'amplitude'\?\)"):
        parse_scenario(raw)


def test_pd_is_stored_with_a_linear_shaping_whatever_the_file():
    sc = parse_scenario(_with("controller", {"kind": "pd", "kp": 3.0, "sigma_local": 1.0, "sigma_remote": 2.0}))
    assert (sc.controller.kind, sc.controller.phi, sc.controller.shaping) == ("pd", (3.0, 3.0), "linear")
    with pytest.raises(ScenarioError, match=r"controller: unknown key 'shaping'"):
        parse_scenario(_with("controller", {"kind": "pd", "kp": 3.0, "shaping": "atan", "sigma_local": 1.0,
                                            "sigma_remote": 2.0}))


# ----------------------------------------------------------------------------- the sweep's rules
def test_kind_keys_are_the_keys_each_kind_takes():
    # the sweep's former literals (README, "The scenario file")
    assert sweep_rules.kind_keys("channel.forward", "sinusoid") == {"kind", "offset", "amplitude", "frequency", "phase"}
    assert sweep_rules.kind_keys("channel.backward", "random") == {"kind", "offset", "amplitude", "bandwidth", "seed",
                                                                    "components"}
    assert sweep_rules.kind_keys("channel.forward", "trace") == {"kind", "file"}
    assert sweep_rules.kind_keys("subtask", "none") == {"kind"}
    assert sweep_rules.kind_keys("subtask", "joint-centering") == {"kind", "center", "weight"}
    assert sweep_rules.kind_keys("controller", "pd") == {"kind", "kp", "sigma_local", "sigma_remote"}
    assert sweep_rules.kind_keys("controller", "npd") == {"kind", "phi", "shaping", "b", "width", "sigma_local",
                                                           "sigma_remote"}
    assert sweep_rules.kind_keys("operator.y", "hann") == {"kind", "amplitude", "start", "width"}
    assert {"end_effector", "model"} <= sweep_rules.kind_keys("remote", "urdf")
    with pytest.raises(KeyError, match="no kind 'gamma'"):
        sweep_rules.kind_keys("channel.forward", "gamma")
    with pytest.raises(KeyError, match="no table 'sideways'"):
        sweep_rules.kind_keys("channel.sideways", "constant")
    assert sweep_rules.kinds("channel") == () and sweep_rules.kinds("channel.sideways") == ()


def test_switching_kind_keeps_the_fields_the_new_kind_also_has():
    sinusoid = {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0, "phase": 0.0}
    assert sweep_rules.switch_kind("channel.forward", sinusoid, "random") == {"kind": "random", "offset": 0.1,
                                                                              "amplitude": 0.1}
    assert sinusoid["kind"] == "sinusoid"  # not modified
    npd = {"kind": "npd", "phi": [2.0, 2.0], "shaping": "atan", "b": 1.0, "sigma_local": 1.0, "sigma_remote": 2.0}
    pd = sweep_rules.switch_kind("controller", npd, "pd")
    assert pd == {"kind": "pd", "kp": [2.0, 2.0], "sigma_local": 1.0, "sigma_remote": 2.0}
    assert sweep_rules.switch_kind("controller", pd, "npd") == {"kind": "npd", "phi": [2.0, 2.0], "sigma_local": 1.0,
                                                                "sigma_remote": 2.0}
    quadratic = {"kind": "quadratic", "Q": [[1.0]], "c": [0.0]}
    assert sweep_rules.switch_kind("subtask", quadratic, "none") == {"kind": "none"}
    assert sweep_rules.switch_kind("subtask", quadratic, "quadratic") == quadratic


def test_a_switched_table_parses(tmp_path):
    raw = _raw()
    raw["controller"] = sweep_rules.switch_kind("controller", raw["controller"], "pd")
    raw["channel"]["forward"] = sweep_rules.switch_kind("channel.forward", raw["channel"]["forward"], "random")
    sc = parse_scenario(raw)
    base = parse_scenario(_raw())
    assert sc.controller.phi == base.controller.phi and sc.controller.kind == "pd"
    assert (sc.forward.offset, sc.forward.amplitude) == (base.forward.offset, base.forward.amplitude)


# ----------------------------------------------------------------------------- bilateral list
def test_list_prints_every_kind_with_its_parameters(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("scenarios: paper-s1, paper-s2, paper-s3, panda-wall, panda-wall-lan\n")
    assert "delay profiles [channel.forward, channel.backward]: kind = constant, sinusoid, piecewise-linear" in out
    assert "robot models [local, remote]: model = planar (default), planar-rods, urdf" in out
    assert "shaping functions [controller.shaping]: atan, tanh" in out
    random = out[out.index("  random: "):out.index("  trace: ")]
    assert re.search(r"bandwidth\s+number > 0 \[rad/s\]; default 1\.", random)
    assert re.search(r"seed\s+integer >= 0; default the scenario's seed\.", random)
    for r in ROWS:
        if r["key"] is not None and r["kind"] is not None and r["type"] != repr(r["kind"]):  # not the kind key
            section = out[out.index(f"{r['section']} ["):]
            assert re.search(rf"\n    {re.escape(r['key'])}\s", section[section.index(f"\n  {r['kind']}: "):]), r


def test_list_json_is_the_schema_description(capsys):
    assert main(["list", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["scenarios"][0] == "paper-s1"
    assert data["fields"] == json.loads(json.dumps(ROWS))
    width = next(r for r in data["fields"] if r["kind"] == "hann" and r["key"] == "width")
    assert (width["type"], width["unit"], width["default"]) == ("number > 0", "s", "required")



def test_an_integer_field_shows_a_string_with_its_control_characters_escaped():
    # found by tests/system/test_fuzz_scenarios.py: seed = "\x1e" (a record separator, a line break for
    # str.splitlines) split the message, whose last line no longer named the field
    from bilateral.config.schema import integer

    with pytest.raises(ScenarioError) as err:
        integer("\x1e", "seed")
    assert str(err.value) == "seed = '\\x1e': expected an integer in [0, 9223372036854775807]"
    assert len(str(err.value).splitlines()) == 1
