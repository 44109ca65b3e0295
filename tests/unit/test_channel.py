"""Tests of the channel delay profiles (:mod:`bilateral.model.channel`) and their bounds
(Assumption 1: bounded delay, bounded delay rate).

Reference: the paper's Section 6 delay ``d(t) = 0.1 + 0.1 sin(t)`` s, i.e. ``d_max = 0.2`` s
(``T = 0.4`` s round trip) and ``|d'| <= 0.1``.
"""

from __future__ import annotations

import ast
import inspect
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.model import channel
from bilateral.model.channel import (
    ConstantDelay,
    ExpressionDelay,
    PiecewiseLinearDelay,
    RandomDelay,
    SinusoidDelay,
    TraceDelay,
    delay_value,
    delay_value_into,
    evaluate_delay,
    table_value,
)
from bilateral.model.expression import OP_CONST, OP_MUL, OP_T

HYP = settings(max_examples=50, deadline=None, derandomize=True, database=None)
T_GRID = np.linspace(0.0, 30.0, 3001)


def _kernel(profile, t):
    """``d(t)`` through the compiled core's per-time entry point on the profile's own
    encoding."""
    code, params = profile.encode()
    return np.array([delay_value(code, params, float(x)) for x in np.atleast_1d(t)])


# ---------------------------------------------------------------- closed forms
@HYP
@given(value=st.floats(0.0, 2.0))
def test_constant_delay_is_its_value_with_zero_rate(value):
    d = ConstantDelay(value)
    np.testing.assert_array_equal(_kernel(d, T_GRID[::100]), value)
    b = d.bounds(10.0)
    assert (b.minimum, b.maximum, b.max_rate) == (value, value, 0.0)


@HYP
@given(offset=st.floats(0.0, 1.0), amplitude=st.floats(-0.5, 0.5), frequency=st.floats(-5.0, 5.0),
       phase=st.floats(-math.pi, math.pi))
def test_sinusoid_delay_is_offset_plus_amplitude_sine_clipped_at_zero(offset, amplitude, frequency, phase):
    d = SinusoidDelay(offset, amplitude, frequency, phase)
    t = T_GRID[::10]
    ref = np.maximum(offset + amplitude * np.sin(frequency * t + phase), 0.0)
    np.testing.assert_allclose(_kernel(d, t), ref, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(evaluate_delay(d, t), _kernel(d, t))


def test_paper_delay_bounds_section_6():
    """``d = 0.1 + 0.1 sin(t)``: ``d_max = 0.2`` s (so ``T = d_l,max + d_r,max = 0.4`` s),
    ``|d'|_max = 0.1``."""
    b = SinusoidDelay(0.1, 0.1, 1.0).bounds(40.0)
    assert b.minimum == pytest.approx(0.0, abs=1e-17)
    assert b.maximum == pytest.approx(0.2, rel=1e-15)
    assert 2 * b.maximum == pytest.approx(0.4, rel=1e-15)
    assert b.max_rate == pytest.approx(0.1, rel=1e-15)
    assert b.method == "closed form"


@pytest.mark.parametrize(("t", "expected"), [
    (-1.0, 0.1),  # held before the first point
    (0.0, 0.1),
    (0.5, 0.2),
    (1.0, 0.3),
    (1.5, 0.3),
    (2.0, 0.3),
    (3.0, 0.15),
    (3.5, 0.075),
    (4.0, 0.0),
    (9.0, 0.0),  # held after the last point
])
def test_piecewise_linear_delay_interpolates_and_holds_outside(t, expected):
    d = PiecewiseLinearDelay(((0.0, 0.1), (1.0, 0.3), (2.0, 0.3), (4.0, 0.0)))
    assert _kernel(d, t)[0] == pytest.approx(expected, abs=1e-15)


def test_piecewise_linear_bounds_are_exact():
    b = PiecewiseLinearDelay(((0.0, 0.1), (1.0, 0.3), (2.0, 0.3), (4.0, 0.0))).bounds(5.0)
    assert b.minimum == 0.0
    assert b.maximum == 0.3
    assert b.max_rate == pytest.approx(0.2, rel=1e-14)  # the first segment: 0.2 s over 1 s
    single = PiecewiseLinearDelay(((1.0, 0.25),))
    assert single.bounds(3.0).max_rate == 0.0
    np.testing.assert_array_equal(_kernel(single, [0.0, 1.0, 2.0]), 0.25)


def test_expression_delay_matches_the_paper_sinusoid():
    expr = ExpressionDelay("0.1 + 0.1*sin(t)")
    sine = SinusoidDelay(0.1, 0.1, 1.0)
    np.testing.assert_allclose(_kernel(expr, T_GRID), _kernel(sine, T_GRID), rtol=0, atol=1e-16)
    b = expr.bounds(20.0)
    assert b.method.startswith("sampled")
    # a sampled bound, so allow a grid-sized miss: max|d'| dt = 0.1 * 1e-4 s = 1e-5 s (at most;
    # refinement or slack may do better), but it must not fall below the true maximum 0.2 s
    # (beyond round-off)
    assert 0.2 - 1e-15 <= b.maximum <= 0.2 + 1e-5
    assert b.max_rate == pytest.approx(0.1, rel=1e-9)  # attained at t = 0, on the grid
    assert b.minimum == pytest.approx(0.0, abs=1e-5)
    assert b.minimum <= 1e-15  # ... and the true minimum 0 (t = 3 pi / 2) is not above it


def test_delay_value_clips_negative_delays_to_zero():
    np.testing.assert_array_equal(_kernel(ConstantDelay(-0.3), [0.0, 1.0]), 0.0)
    assert _kernel(SinusoidDelay(0.0, 0.1, 1.0), 1.5 * math.pi)[0] == 0.0  # raw value -0.1
    assert _kernel(PiecewiseLinearDelay(((0.0, -1.0), (1.0, 1.0))), 0.25)[0] == 0.0  # raw -0.5
    assert _kernel(ExpressionDelay("t - 1"), 0.5)[0] == 0.0
    assert _kernel(ExpressionDelay("t - 1"), 1.5)[0] == pytest.approx(0.5, rel=1e-15)


def test_each_delay_kind_of_the_schema_builds_its_profile_class():
    """The scenario's ``kind`` names (the schema's tables, what ``bilateral list`` shows) each
    build the profile class of that name."""
    import tomllib
    from importlib import resources

    from bilateral.config import sweep_rules
    from bilateral.config.scenario import parse_scenario
    from bilateral.model.network import NetworkDelay

    tables = {"constant": {"value": 0.1}, "sinusoid": {"offset": 0.1, "amplitude": 0.05, "frequency": 1.0},
              "piecewise-linear": {"points": [[0.0, 0.1], [1.0, 0.2]]},
              "random": {"offset": 0.1, "amplitude": 0.05, "bandwidth": 1.0, "seed": 1},
              "expression": {"expr": "0.1 + 0.05*sin(t)"},
              "network": {"delay": {"kind": "constant", "value": 0.1}}}
    classes = {"constant": ConstantDelay, "sinusoid": SinusoidDelay, "piecewise-linear": PiecewiseLinearDelay,
               "random": RandomDelay, "expression": ExpressionDelay, "network": NetworkDelay}
    assert set(sweep_rules.kinds("channel.forward")) == set(classes) | {"trace"}  # trace: a file (tests below)
    for kind, values in tables.items():
        base = tomllib.loads(resources.files("bilateral.scenarios").joinpath("paper-s1.toml").read_text())
        raw = {**base, "channel": {"forward": {"kind": kind, **values},
                                               "backward": {"kind": "constant", "value": 0.1}}}
        assert type(parse_scenario(raw).forward) is classes[kind], kind


# ---------------------------------------------------------------- random delay
def test_random_delay_is_reproducible_for_a_seed_and_differs_between_seeds():
    a = RandomDelay(0.2, 0.1, bandwidth=2.0, seed=7)
    b = RandomDelay(0.2, 0.1, bandwidth=2.0, seed=7)
    c = RandomDelay(0.2, 0.1, bandwidth=2.0, seed=8)
    np.testing.assert_array_equal(a.encode()[1], b.encode()[1])
    np.testing.assert_array_equal(_kernel(a, T_GRID), _kernel(b, T_GRID))
    assert np.abs(_kernel(a, T_GRID) - _kernel(c, T_GRID)).max() > 1e-3


@HYP
@given(offset=st.floats(0.1, 1.0), amp_frac=st.floats(0.01, 1.0), bandwidth=st.floats(0.1, 10.0),
       seed=st.integers(0, 2**31), components=st.integers(1, 12))
@pytest.mark.slow
def test_random_delay_stays_within_offset_plus_minus_amplitude(offset, amp_frac, bandwidth, seed, components):
    amplitude = amp_frac * offset  # keeps d >= 0, so the kernel's clipping is inactive
    d = RandomDelay(offset, amplitude, bandwidth, seed, components)
    code, params = d.encode()
    assert code == 0 and int(params[1]) == components
    terms = params[2:].reshape(components, 3)
    assert np.abs(terms[:, 0]).sum() == pytest.approx(amplitude, rel=1e-12)
    assert np.all((terms[:, 1] >= 0.05 * bandwidth) & (terms[:, 1] <= bandwidth))
    v = _kernel(d, np.linspace(0.0, 200.0, 4001))
    assert np.all(np.abs(v - offset) <= amplitude * (1 + 1e-12))
    assert np.ptp(v) > 0.0


# ---------------------------------------------------------------- bounds are bounds
profiles = st.one_of(
    st.builds(ConstantDelay, st.floats(0.0, 1.0)),
    st.builds(SinusoidDelay, st.floats(0.0, 1.0), st.floats(-0.5, 0.5), st.floats(-8.0, 8.0),
              st.floats(-math.pi, math.pi)),
    st.builds(RandomDelay, st.floats(0.0, 1.0), st.floats(0.0, 0.5), st.floats(0.1, 8.0),
              st.integers(0, 10**6), st.integers(1, 10)),
    st.lists(st.tuples(st.floats(0.01, 3.0), st.floats(0.0, 1.0)), min_size=1, max_size=6).map(
        lambda rows: PiecewiseLinearDelay(tuple(zip(np.cumsum([r[0] for r in rows]) - 1.0,
                                                    [r[1] for r in rows], strict=True)))),
    st.sampled_from(["0.1 + 0.1*sin(t)", "0.05 + 0.05*abs(sin(0.7*t))", "0.2*exp(-t) + 0.01*t",
                     "0.1 + 0.05*tanh(3*(t - 2))"]).map(ExpressionDelay),
)


@pytest.mark.slow
@HYP
@given(profile=profiles)
def test_delay_bounds_contain_sampled_values_and_rates(profile):
    horizon = 12.0
    b = profile.bounds(horizon)
    assert b.minimum <= b.maximum and b.max_rate >= 0.0
    t = np.linspace(0.0, horizon, 12_001)
    v = _kernel(profile, t)
    assert v.max() <= b.maximum + 1e-12
    # the kernel clips at 0 while the bound refers to the unclipped profile, so compare
    # clipped lower bounds. For a sampled bound (expressions, 200001 points over 12 s) allow
    # the grid's quadratic miss at a smooth minimum, max|d''| (dt/2)^2 / 2 < 1e-9 s.
    assert v.min() >= max(b.minimum, 0.0) - 1e-9
    # secant slopes never exceed sup |d'| (mean value theorem); round-off eps |d| / dt ~ 1e-12
    rate = np.abs(np.diff(v)) / np.diff(t)
    assert rate.max() <= b.max_rate * (1 + 1e-9) + 1e-10


@HYP
@given(offset=st.floats(0.3, 1.0), amplitude=st.floats(-0.3, 0.3).filter(lambda a: abs(a) > 1e-3),
       frequency=st.floats(0.2, 5.0), phase=st.floats(-math.pi, math.pi))
@pytest.mark.slow
def test_sinusoid_bounds_are_attained_over_a_period(offset, amplitude, frequency, phase):
    d = SinusoidDelay(offset, amplitude, frequency, phase)
    horizon = 2 * 2 * math.pi / frequency  # two periods
    b = d.bounds(horizon)
    t = np.linspace(0.0, horizon, 20_001)
    v = _kernel(d, t)
    dt = t[1] - t[0]
    # the sampled extremum misses the true one by at most |a| (w dt)^2 / 8
    miss = abs(amplitude) * (frequency * dt) ** 2 / 8 + 1e-15
    assert v.max() >= b.maximum - miss
    assert v.min() <= b.minimum + miss
    rate = np.abs(np.diff(v)) / dt
    assert rate.max() >= b.max_rate * (1 - (frequency * dt) ** 2)  # secant of a sine at its steepest


# ---------------------------------------------------------------- trace CSV
def test_trace_csv_with_header_comments_and_blank_lines_parses(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("t,delay\n# recorded 2024\n0.0,0.10\n\n1.0,0.30\n2.5, 0.20\n")
    d = TraceDelay.from_csv(path)
    assert d.points == ((0.0, 0.10), (1.0, 0.30), (2.5, 0.20))
    assert d.source == str(path)
    ref = PiecewiseLinearDelay(d.points)
    np.testing.assert_array_equal(_kernel(d, T_GRID[::50]), _kernel(ref, T_GRID[::50]))
    assert _kernel(d, 0.5)[0] == pytest.approx(0.2, rel=1e-15)
    b = d.bounds(3.0)
    assert (b.minimum, b.maximum) == (0.1, 0.3)
    assert b.max_rate == pytest.approx(0.2, rel=1e-14)


def test_trace_csv_without_header_parses(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("0,0.05\n1,0.07\n")
    assert TraceDelay.from_csv(path).points == ((0.0, 0.05), (1.0, 0.07))


@pytest.mark.parametrize("bad_row", ["1.0,abc", "1.0", "x,y"])
def test_trace_csv_malformed_row_raises_value_error_naming_the_line(tmp_path, bad_row):
    path = tmp_path / "trace.csv"
    path.write_text(f"t,delay\n0.0,0.1\n{bad_row}\n2.0,0.2\n")
    with pytest.raises(ValueError, match=r"trace\.csv:3: expected two numbers"):
        TraceDelay.from_csv(path)


@pytest.mark.parametrize(("rows", "line"), [
    pytest.param("0,0.1\n1,0.2\n1,0.2\n2,0.3\n", 4, id="repeated-time"),
    pytest.param("0,0.1\n2,0.3\n1,0.2\n", 4, id="decreasing-time"),
])
def test_trace_csv_with_non_increasing_time_raises_value_error_naming_the_line(tmp_path, rows, line):
    path = tmp_path / "trace.csv"
    path.write_text("t,delay\n" + rows)
    with pytest.raises(ValueError, match=rf"trace\.csv:{line}:"):
        TraceDelay.from_csv(path)


def test_trace_csv_needs_two_rows(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("t,delay\n0.0,0.1\n")
    with pytest.raises(ValueError, match="at least 2 rows"):
        TraceDelay.from_csv(path)


@pytest.mark.parametrize("bad_row", ["nan,0.1", "1.0,nan", "1.0,inf", "inf,0.1", "1.0,-inf", "1.0, NaN"])
def test_trace_csv_with_a_non_finite_cell_is_refused_naming_the_line(tmp_path, bad_row):
    # float("nan") parses, and a NaN time also passes the "increasing" check (every comparison
    # with NaN is false): without the finiteness check the delay silently became 0
    path = tmp_path / "trace.csv"
    path.write_text(f"t,delay\n0.0,0.1\n{bad_row}\n2.0,0.2\n")
    with pytest.raises(ValueError, match=r"trace\.csv:3: expected finite numbers"):
        TraceDelay.from_csv(path)


def test_trace_csv_with_a_third_column_is_refused(tmp_path):
    path = tmp_path / "trace.csv"
    path.write_text("0.0,0.1\n1.0,0.2,7\n")
    with pytest.raises(ValueError, match=r"trace\.csv:2: expected two columns"):
        TraceDelay.from_csv(path)


# ------------------------------------------------------------- the core's evaluators
EVERY_KIND = [
    ConstantDelay(0.12),
    SinusoidDelay(0.1, 0.1, 1.0, 0.3),
    RandomDelay(0.2, 0.1, bandwidth=2.0, seed=3),
    PiecewiseLinearDelay(((0.0, 0.1), (1.0, 0.3), (2.0, 0.3), (4.0, 0.0))),
    PiecewiseLinearDelay(((1.0, 0.25),)),
    ExpressionDelay("0.05 + 0.05*abs(sin(0.7*t)) + 0.01*exp(-t)"),
    ExpressionDelay("t - 1"),  # clipped at 0 before t = 1
]


@pytest.mark.parametrize("profile", EVERY_KIND, ids=lambda p: type(p).__name__)
def test_evaluate_delay_equals_the_per_time_value_to_the_last_bit(profile):
    t = np.concatenate([T_GRID[::7], [-1.0, 0.0, 1.0, 2.0, 4.0, 1e6]])
    got = evaluate_delay(profile, t)
    assert got.dtype == np.float64 and got.shape == t.shape and got.flags.writeable
    assert np.array_equal(got, _kernel(profile, t))
    assert np.all(got >= 0.0)


def test_evaluate_delay_keeps_the_shape_of_the_times_and_makes_a_scalar_one_element():
    d = SinusoidDelay(0.1, 0.1, 1.0)
    grid = np.linspace(0.0, 5.0, 12).reshape(3, 4)
    out = evaluate_delay(d, grid)
    assert out.shape == (3, 4)
    np.testing.assert_array_equal(out.ravel(), evaluate_delay(d, grid.ravel()))
    scalar = evaluate_delay(d, 0.5)
    assert scalar.shape == (1,) and scalar[0] == delay_value(*d.encode(), 0.5)
    assert evaluate_delay(d, [0.5, 1.5]).tolist() == [delay_value(*d.encode(), 0.5), delay_value(*d.encode(), 1.5)]
    assert evaluate_delay(d, np.arange(10.0)[::3]).shape == (4,)  # a non-contiguous view
    assert evaluate_delay(d, np.empty(0)).shape == (0,)


MALFORMED = [
    # (code, params, the start of the core's message); the numba kernel returned nan (or read
    # the parameters as another kind's) for these, the core refuses them by name
    (5, [0.1, 0.0], "delay code 5: expected 0 (sinusoids), 1 (table) or 2 (expression)"),
    (-1, [0.1, 0.0], "delay code -1: expected 0 (sinusoids), 1 (table) or 2 (expression)"),
    (0, [0.1, 2.0, 0.1, 1.0, 0.0], "delay sinusoids: expected [offset, n, (a, w, p) * n]"),
    (0, [0.1], "delay sinusoids: expected"),
    (1, [0.0], "delay table: expected [K, t_1..t_K, d_1..d_K] with K >= 1"),
    (1, [2.0, 0.0, 1.0, 0.1], "delay table: expected"),
    (2, [OP_MUL, 0.0], "expression program: a binary operation without two operands"),
    (2, [OP_T, 0.0, OP_T, 0.0], "expression program: leaves 2 results, not 1"),
    (2, [99.0, 0.0], "expression program: opcode 99"),
    (2, [OP_T, 0.0, OP_CONST], "expression program: expected (opcode, argument) pairs, got 3 numbers"),
]


@pytest.mark.parametrize(("code", "params", "message"), MALFORMED, ids=[m[2][:40] for m in MALFORMED])
def test_a_malformed_encoding_is_refused_naming_the_problem(code, params, message):
    params = np.array(params, dtype=np.float64)

    class Encoded:
        def encode(self):
            return code, params

    pattern = "^" + re.escape(message)
    with pytest.raises(ValueError, match=pattern):
        delay_value(code, params, 0.5)
    with pytest.raises(ValueError, match=pattern):
        delay_value_into(code, params, 0.5, np.empty(64))
    with pytest.raises(ValueError, match=pattern):
        evaluate_delay(Encoded(), [0.0, 0.5])


def test_delay_value_accepts_any_float_sequence_and_numpy_scalars():
    code, params = SinusoidDelay(0.1, 0.1, 1.0).encode()
    want = delay_value(code, params, 0.5)
    assert isinstance(want, float)
    assert delay_value(np.int64(code), params.tolist(), np.float64(0.5)) == want
    assert delay_value(code, np.repeat(params, 2)[::2], 0.5) == want  # a non-contiguous view
    assert delay_value_into(code, params, 0.5) == want  # the scratch stack is optional and unused


def test_table_value_is_the_cores_interpolation_to_the_last_bit():
    tables = [PiecewiseLinearDelay(((0.0, 0.1), (0.3, 0.7), (1.0, 0.3), (2.0, 0.3), (4.0, 0.05), (4.5, 1.0))),
              PiecewiseLinearDelay(((1.0, 0.25),)), PiecewiseLinearDelay(((-1.0, 0.2), (3.0, 0.9)))]
    t = np.concatenate([np.linspace(-2.0, 6.0, 801), [0.3, 1.0, 2.0, 4.0, 4.5, -1.0, 3.0]])
    for profile in tables:
        params = profile.encode()[1]
        values = [table_value(params, float(x)) for x in t]
        assert all(isinstance(v, float) for v in values)
        np.testing.assert_array_equal(values, _kernel(profile, t))  # every value here is >= 0
    # a force profile's table is a slice of a longer encoding (bilateral.model.forces)
    enc = np.array([9.0, 2.0, 0.0, 1.0, 5.0, -5.0, 9.0])
    assert table_value(enc[1:6], 0.25) == -5.0 * 0.25 + 5.0 * 0.75
    assert table_value(enc[1:6], -1.0) == 5.0 and table_value(enc[1:6], 2.0) == -5.0


def test_channel_module_is_plain_python_without_numba():
    tree = ast.parse(inspect.getsource(channel))
    modules = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    modules |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    assert not {"numba", "bilateral.jit"} & modules
    for fn in (table_value, delay_value, delay_value_into, channel.evaluate_delay):
        assert inspect.isfunction(fn), fn  # not a compiled dispatcher
