"""Hostile scenario files, generated: every mutation of a valid file ends in a finished (or
diverged) run or in exit code 2 with a message naming a field; never a traceback, a crash or
a hang."""

from __future__ import annotations

import contextlib
import copy
import math
import re
import tomllib
from importlib import resources

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bilateral.cli import EXIT_DIVERGED, EXIT_INVALID, EXIT_OK, main

BASE = tomllib.loads(resources.files("bilateral.scenarios").joinpath("paper-s1.toml").read_text())
BASE["duration"] = 0.3
BASE["channel"]["backward"] = {"kind": "expression", "expr": "0.1 + 0.05*sin(t)"}


def _leaves(node, path=()):
    """Every (path, value) of the table, lists included element by element."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(node, list):
        yield path, node
        for i, v in enumerate(node):
            yield from _leaves(v, (*path, i))
    else:
        yield path, node


LEAVES = [p for p, _ in _leaves(BASE)]
# a field path as messages name it: "local.link_masses[1]", "channel.forward/backward.components", the file
NAME = r"([A-Za-z_][\w/-]*(\.[A-Za-z_][\w/-]*|\[\d+\])*|scenario|\S*s\.toml)"
NAMES_A_FIELD = re.compile(r"(^|: )" + NAME + r"(, " + NAME + r")*( = |: )")

hostile = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, -0.0, 1e-300, 1e300, 1e9, 10**400, 2**70, -(2**70),
                     True, False, "", "x" * 5000, "0.1", "__import__('os')", "nan", "inf", "1e999",
                     "t" + "*t" * 300, "(" * 300 + "t" + ")" * 300, "sin(" * 100 + "t" + ")" * 100,
                     "../../../etc/passwd", "/dev/zero", "\x00", "ünïcödé", [], [[]], [1.0] * 1000,
                     {"kind": "constant"}, {}, {"a": {"b": {"c": 1}}}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=40),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=6),
)


def _set(raw, path, value):
    node = raw
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        if isinstance(node, list):
            node.pop(path[-1])
        else:
            del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()


def _path_text(path) -> str:
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out


@pytest.mark.parametrize(("message", "names"), [
    ("local.q0 = nan: expected a list of 2 numbers", True),
    ("duration, solver.record_every: the run needs about 3 GiB", True),
    ("remote.link_masses[1] = -0.3: expected a number > 0 (kg)", True),
    ("/tmp/x/s.toml: not valid TOML: Expected '=' (at line 3)", True),
    ("something went wrong", False),
    ("could not convert string to float: 'abc'", False),
])
def test_the_named_field_pattern_tells_messages_apart(message, names):
    assert bool(NAMES_A_FIELD.search(message)) == names


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations=st.lists(st.tuples(st.sampled_from(LEAVES), st.one_of(hostile, st.just(_DELETE))),
                          min_size=1, max_size=3),
       extra_key=st.one_of(st.none(), st.sampled_from(["", "local", "controller", "channel.forward"])))
@pytest.mark.slow
def test_mutated_scenario_files_end_in_a_run_or_a_named_error(tmp_path_factory, capsys, mutations, extra_key):
    raw = copy.deepcopy(BASE)
    for path, value in mutations:
        with contextlib.suppress(KeyError, IndexError, TypeError):  # an earlier mutation removed the parent
            _set(raw, path, value)
    if extra_key is not None:
        node = raw
        for key in filter(None, extra_key.split(".")):
            node = node.get(key, {}) if isinstance(node, dict) else {}
        if isinstance(node, dict):
            node["unexpected_key"] = 1
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / "s.toml"
    try:
        path.write_text(tomli_w.dumps(raw))
    except (TypeError, ValueError):
        return  # not representable as TOML (e.g. a list of mixed tables): no file to test
    # 20 MiB caps a run at ~10^5 steps (a second): mutated gains can make the default step tiny
    code = main(["run", str(path), "--out", str(folder / "out"), "--no-figures", "--quiet", "--max-memory", "0.02"])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err + cap.out
    assert code in (EXIT_OK, EXIT_DIVERGED, EXIT_INVALID), (code, cap.err)
    if code == EXIT_INVALID:
        msg = cap.err.strip().splitlines()[-1]  # after any warnings
        assert msg.startswith("bilateral: invalid scenario: "), msg
        # names a field: "a.b[1] = value: expected ..." or "a.b: ..." or the file itself
        assert NAMES_A_FIELD.search(msg.removeprefix("bilateral: invalid scenario: ")), msg
    else:
        assert (folder / "out" / "summary.json").is_file()


@pytest.mark.parametrize("path", [p for p in LEAVES if p and not isinstance(p[-1], int)][:40],
                         ids=lambda p: _path_text(p))
@pytest.mark.slow
def test_every_field_set_to_nan_is_refused_or_harmless(path, tmp_path, capsys):
    raw = copy.deepcopy(BASE)
    _set(raw, path, math.nan)
    (tmp_path / "s.toml").write_text(tomli_w.dumps(raw))
    code = main(["stability", str(tmp_path / "s.toml")])
    err = capsys.readouterr().err
    assert code == EXIT_INVALID, f"{_path_text(path)} = nan was accepted"
    assert "Traceback" not in err
