"""Tests of the safe delay-profile expression language (front end
``bilateral.model.expression_parser``, vectorised NumPy evaluator ``bilateral.model.expression``)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import pickle
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bilateral.model import expression as ex
from bilateral.model import expression_parser
from bilateral.model.expression import (
    BLOCK,
    MAX_STACK,
    OP_CONST,
    OP_MUL,
    OP_T,
    evaluate_program,
    evaluate_program_array,
    evaluate_program_with_derivative,
    evaluate_program_with_derivative_array,
)
from bilateral.model.expression_parser import MAX_LENGTH, MAX_NESTING, Expression, ExpressionError, parse_expression

T_GRID = np.linspace(-4.0, 4.0, 161)
T_POSITIVE = np.linspace(0.01, 6.0, 120)
T_UNIT = np.linspace(-0.99, 0.99, 101)

HYPOTHESIS = settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


# ----------------------------------------------------------------- agreement with numpy
NUMPY_TABLE = [
    # (expression, numpy reference, time grid [s])
    ("0.05 + 0.05*abs(sin(0.7*t))", lambda t: 0.05 + 0.05 * np.abs(np.sin(0.7 * t)), T_GRID),
    ("t", lambda t: t, T_GRID),
    ("3", lambda t: np.full_like(t, 3.0), T_GRID),
    ("2*t + 1", lambda t: 2 * t + 1, T_GRID),
    ("t*t*t - t/3", lambda t: t * t * t - t / 3, T_GRID),
    ("t^2", lambda t: t**2, T_GRID),
    ("t**3", lambda t: t**3, T_GRID),
    ("-t**2", lambda t: -(t**2), T_GRID),
    ("(-t)**2", lambda t: (-t) ** 2, T_GRID),
    ("2^-t", lambda t: 2.0 ** (-t), T_GRID),
    ("t^2^0.5", lambda t: np.power(t, 2**0.5), T_POSITIVE),
    ("pow(t, 1.5)", lambda t: t**1.5, T_POSITIVE),
    ("sin(t)", np.sin, T_GRID),
    ("cos(t)", np.cos, T_GRID),
    ("tan(t/3)", lambda t: np.tan(t / 3), T_GRID),
    ("asin(t)", np.arcsin, T_UNIT),
    ("acos(t)", np.arccos, T_UNIT),
    ("atan(t)", np.arctan, T_GRID),
    ("sinh(t)", np.sinh, T_GRID),
    ("cosh(t)", np.cosh, T_GRID),
    ("tanh(t)", np.tanh, T_GRID),
    ("exp(t)", np.exp, T_GRID),
    ("log(t)", np.log, T_POSITIVE),
    ("sqrt(t)", np.sqrt, T_POSITIVE),
    ("abs(t)", np.abs, T_GRID),
    ("min(t, 0.5)", lambda t: np.minimum(t, 0.5), T_GRID),
    ("max(t, -t/2)", lambda t: np.maximum(t, -t / 2), T_GRID),
    ("atan2(t, 1 - t)", lambda t: np.arctan2(t, 1 - t), T_GRID),
    ("atan2(sin(t), cos(t) + 2)", lambda t: np.arctan2(np.sin(t), np.cos(t) + 2), T_GRID),
    ("exp(-t^2/2)*cos(2*pi*t)", lambda t: np.exp(-(t**2) / 2) * np.cos(2 * np.pi * t), T_GRID),
    (
        "sqrt(1 + sin(t)^2) / (2 + cos(3*t))",
        lambda t: np.sqrt(1 + np.sin(t) ** 2) / (2 + np.cos(3 * t)),
        T_GRID,
    ),
    (
        "log(1 + exp(-abs(t))) + max(t, 0)",
        lambda t: np.log(1 + np.exp(-np.abs(t))) + np.maximum(t, 0),
        T_GRID,
    ),
    (
        "tanh(sinh(t/2)) * atan(cosh(t/4))",
        lambda t: np.tanh(np.sinh(t / 2)) * np.arctan(np.cosh(t / 4)),
        T_GRID,
    ),
    ("min(max(t, -1), 1)", lambda t: np.clip(t, -1, 1), T_GRID),
    ("0.1 + 0.02*sin(2*pi*0.5*t)", lambda t: 0.1 + 0.02 * np.sin(2 * np.pi * 0.5 * t), T_GRID),
    ("e^t - exp(t) + pi", lambda t: np.e**t - np.exp(t) + np.pi, T_GRID),
    ("1e-3*t + .5 + 5. + 2.5E+1", lambda t: 1e-3 * t + 0.5 + 5.0 + 25.0, T_GRID),
    ("  t\t*\n2  ", lambda t: 2 * t, T_GRID),
    ("((((t))))", lambda t: t, T_GRID),
    ("-+-t", lambda t: t, T_GRID),
]


@pytest.mark.parametrize(
    ("source", "reference", "ts"), NUMPY_TABLE, ids=[row[0] for row in NUMPY_TABLE]
)
def test_expression_agrees_with_numpy_over_many_times(source, reference, ts):
    expr = parse_expression(source)
    np.testing.assert_allclose(expr(ts), reference(ts), rtol=1e-12, atol=1e-15)
    # The scalar call and the module's scalar entry point give the same values.
    for t in ts[::20]:
        value = expr(float(t))
        assert isinstance(value, float)
        assert value == evaluate_program(expr.program, float(t))
        np.testing.assert_allclose(value, reference(np.array([t]))[0], rtol=1e-12, atol=1e-15)


PRECEDENCE_TABLE = [
    ("2^3^2", 512.0),
    ("2**3**2", 512.0),
    ("(2^3)^2", 64.0),
    ("-2**2", -4.0),
    ("-2^2", -4.0),
    ("(-2)**2", 4.0),
    ("2**-1", 0.5),
    ("2^-2^2", 2.0 ** -(2.0**2)),
    ("1-2-3", -4.0),
    ("1-(2-3)", 2.0),
    ("8/4/2", 1.0),
    ("8/(4/2)", 4.0),
    ("2+3*4", 14.0),
    ("2*3+4", 10.0),
    ("(2+3)*4", 20.0),
    ("2*3^2", 18.0),
    ("-3*-2", 6.0),
    ("--2", 2.0),
    ("+-+2", -2.0),
    ("10-2*3^2/6", 7.0),
    ("pow(2, 10)", 1024.0),
    ("min(3, 2) + max(3, 2)", 5.0),
]


@pytest.mark.parametrize(
    ("source", "expected"), PRECEDENCE_TABLE, ids=[row[0] for row in PRECEDENCE_TABLE]
)
def test_precedence_and_associativity_follow_python(source, expected):
    assert parse_expression(source)(0.0) == expected


@pytest.mark.parametrize(
    ("source", "t", "expected"),
    [
        ("-t**2", 3.0, -9.0),
        ("-t^2", -3.0, -9.0),
        ("t^3^2", 2.0, 512.0),
        ("t-1-t", 5.0, -1.0),
        ("t/2/t", 4.0, 0.5),
    ],
)
def test_precedence_with_the_time_variable(source, t, expected):
    assert parse_expression(source)(t) == expected


def test_constants_pi_and_e_are_exact():
    assert parse_expression("pi")(0.0) == math.pi
    assert parse_expression("e")(0.0) == math.e


def test_array_call_preserves_shape_and_accepts_lists():
    expr = parse_expression("t^2 + 1")
    grid = np.arange(12.0).reshape(3, 4)
    out = expr(grid)
    assert out.shape == (3, 4) and out.dtype == np.float64
    np.testing.assert_array_equal(out, grid**2 + 1)
    np.testing.assert_array_equal(expr([0, 1, 2]), [1.0, 2.0, 5.0])
    assert isinstance(expr(np.float64(2.0)), float)
    assert expr(np.empty(0)).shape == (0,)
    assert expr(np.arange(10.0)[::3]).tolist() == [1.0, 10.0, 37.0, 82.0]  # non-contiguous input


def test_domain_errors_give_nan_and_inf_without_raising():
    with np.errstate(all="ignore"):
        assert math.isnan(parse_expression("log(t)")(-1.0))
        assert parse_expression("log(t)")(0.0) == -math.inf
        assert parse_expression("1/t")(0.0) == math.inf
        assert math.isnan(parse_expression("sqrt(t)")(-1.0))
        assert math.isnan(parse_expression("t^0.5")(-4.0))
        assert math.isnan(parse_expression("min(t, 1)")(math.nan))
        assert parse_expression("exp(t)")(1000.0) == math.inf
        # Folding follows the same rules instead of raising.
        assert parse_expression("1/0")(0.0) == math.inf
        assert math.isnan(parse_expression("log(-1)")(0.0))


# ------------------------------------------------------- hypothesis: random expression trees
# A tree is a tuple: ("t",), ("num", value, text), ("const", name), ("neg", child),
# ("pos", child), ("fn1", name, child), ("bin", op, left, right), ("fn2", name, left, right),
# ("paren", child) for a redundant pair of parentheses.
UNARY_NAMES = [
    "sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh",
    "exp", "log", "sqrt", "abs",
]  # fmt: skip
BINARY_NAMES = ["min", "max", "atan2", "pow"]
BINARY_OPS = ["+", "-", "*", "/", "^", "**"]


def _ieee(math_fn, numpy_fn, *args):
    """``math_fn`` (the C library, as the compiled core uses); IEEE result where it raises."""
    try:
        return float(math_fn(*args))
    except (ValueError, OverflowError, ZeroDivisionError):
        with np.errstate(all="ignore"):
            return float(numpy_fn(*(np.float64(a) for a in args)))


REFERENCE_UNARY = {
    "sin": (math.sin, np.sin),
    "cos": (math.cos, np.cos),
    "tan": (math.tan, np.tan),
    "asin": (math.asin, np.arcsin),
    "acos": (math.acos, np.arccos),
    "atan": (math.atan, np.arctan),
    "sinh": (math.sinh, np.sinh),
    "cosh": (math.cosh, np.cosh),
    "tanh": (math.tanh, np.tanh),
    "exp": (math.exp, np.exp),
    "log": (math.log, np.log),
    "sqrt": (math.sqrt, np.sqrt),
    "abs": (abs, np.abs),
}
def _pick(a: float, b: float, first: bool) -> float:
    """min/max semantics: nan if either argument is nan, else the first argument on ties."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if first:
        return a
    return b


REFERENCE_BINARY = {
    "+": (lambda a, b: a + b, np.add),
    "-": (lambda a, b: a - b, np.subtract),
    "*": (lambda a, b: a * b, np.multiply),
    "/": (lambda a, b: a / b, np.divide),
    "^": (math.pow, np.power),
    "**": (math.pow, np.power),
    "pow": (math.pow, np.power),
    "min": (lambda a, b: _pick(a, b, a <= b), None),
    "max": (lambda a, b: _pick(a, b, a >= b), None),
    "atan2": (math.atan2, np.arctan2),
}


def reference_eval(node, t: float) -> float:
    """Independent tree-walking evaluator (no parsing, no ``eval``)."""
    kind = node[0]
    if kind == "t":
        return t
    if kind == "num":
        return node[1]
    if kind == "const":
        return {"pi": math.pi, "e": math.e}[node[1]]
    if kind == "neg":
        return -reference_eval(node[1], t)
    if kind in ("pos", "paren"):
        return reference_eval(node[1], t)
    if kind == "fn1":
        return _ieee(*REFERENCE_UNARY[node[1]], reference_eval(node[2], t))
    a, b = reference_eval(node[2], t), reference_eval(node[3], t)
    return _ieee(*REFERENCE_BINARY[node[1]], a, b)


_PREC = {"+": 1, "-": 1, "*": 2, "/": 2, "^": 4, "**": 4}
_UNARY_PREC, _ATOM_PREC = 3, 5


def render(node) -> tuple[str, int]:
    """Source text with the fewest parentheses Python precedence needs, and its precedence."""
    kind = node[0]
    if kind == "t":
        return "t", _ATOM_PREC
    if kind == "num":
        return node[2], _ATOM_PREC
    if kind == "const":
        return node[1], _ATOM_PREC
    if kind == "paren":
        return f"({render(node[1])[0]})", _ATOM_PREC
    if kind in ("neg", "pos"):
        text, prec = render(node[1])
        operand = text if prec >= _UNARY_PREC else f"({text})"
        return ("-" if kind == "neg" else "+") + operand, _UNARY_PREC
    if kind == "fn1":
        return f"{node[1]}({render(node[2])[0]})", _ATOM_PREC
    if kind == "fn2":
        return f"{node[1]}({render(node[2])[0]}, {render(node[3])[0]})", _ATOM_PREC
    op = node[1]
    (left, lp), (right, rp) = render(node[2]), render(node[3])
    if _PREC[op] == 4:  # power: base is a primary, exponent a unary expression
        left = left if lp == _ATOM_PREC else f"({left})"
        right = right if rp >= _UNARY_PREC else f"({right})"
        return f"{left}{op}{right}", 4
    left = left if lp >= _PREC[op] else f"({left})"
    right = right if rp > _PREC[op] else f"({right})"
    return f"{left} {op} {right}", _PREC[op]


def _number_leaf(value):
    if isinstance(value, int):
        return ("num", float(value), str(value))
    return ("num", value, repr(value))


LEAVES = st.one_of(
    st.just(("t",)),
    st.just(("t",)),
    st.integers(min_value=0, max_value=20).map(_number_leaf),
    st.floats(min_value=0.0, max_value=10.0).map(_number_leaf),
    st.floats(min_value=1e-6, max_value=1e6).map(_number_leaf),
    st.sampled_from([("const", "pi"), ("const", "e")]),
)


def _extend(children):
    return st.one_of(
        st.tuples(st.just("neg"), children),
        st.tuples(st.just("pos"), children),
        st.tuples(st.just("paren"), children),
        st.tuples(st.just("fn1"), st.sampled_from(UNARY_NAMES), children),
        st.tuples(st.just("bin"), st.sampled_from(BINARY_OPS), children, children),
        st.tuples(st.just("fn2"), st.sampled_from(BINARY_NAMES), children, children),
    )


TREES = st.recursive(LEAVES, _extend, max_leaves=12)
TIMES = st.lists(st.floats(min_value=-10.0, max_value=10.0), min_size=1, max_size=4)


def _assert_matches(got: float, want: float, context: str) -> None:
    if math.isfinite(want):
        assert math.isclose(got, want, rel_tol=1e-12, abs_tol=0.0) or got == want, context
    elif math.isnan(want):
        assert math.isnan(got), context
    else:
        assert got == want, context


@pytest.mark.slow
@HYPOTHESIS
@given(tree=TREES, ts=TIMES)
def test_random_expression_trees_match_independent_reference_evaluator(tree, ts):
    source, _ = render(tree)
    expr = parse_expression(source)
    values = expr(np.array(ts))
    for t, got in zip(ts, values, strict=True):
        want = reference_eval(tree, t)
        _assert_matches(float(got), want, f"{source!r} at t={t!r}: got {got!r}, want {want!r}")
        _assert_matches(expr(t), want, f"{source!r} (scalar) at t={t!r}")


@pytest.mark.slow
@HYPOTHESIS
@given(tree=TREES)
def test_constant_folding_leaves_one_constant_for_t_free_trees(tree):
    def has_t(node):
        return node[0] == "t" or any(isinstance(c, tuple) and has_t(c) for c in node[1:])

    expr = parse_expression(render(tree)[0])
    assert expr.is_constant == (not has_t(tree))
    if not has_t(tree):
        assert expr.program.shape == (2,)
        _assert_matches(float(expr.program[1]), reference_eval(tree, 0.0), render(tree)[0])


def _numpy_min(a, b):
    return np.where(np.isnan(a) | np.isnan(b), np.nan, np.where(a <= b, a, b))


def _numpy_max(a, b):
    return np.where(np.isnan(a) | np.isnan(b), np.nan, np.where(a >= b, a, b))


NUMPY_UNARY = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
    "atan": np.arctan, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp,
    "log": np.log, "sqrt": np.sqrt, "abs": np.abs,
}  # fmt: skip
NUMPY_BINARY = {
    "+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "^": np.power,
    "**": np.power, "pow": np.power, "min": _numpy_min, "max": _numpy_max, "atan2": np.arctan2,
}  # fmt: skip


def numpy_eval(node, t: np.ndarray, largest: np.ndarray) -> np.ndarray:
    """The tree evaluated with NumPy over all times at once; ``largest`` collects the
    largest finite |intermediate value| at each time (the scale of rounding errors)."""
    kind = node[0]
    if kind == "t":
        value = t
    elif kind in ("num", "const"):
        value = np.full_like(t, node[1] if kind == "num" else {"pi": np.pi, "e": np.e}[node[1]])
    elif kind == "neg":
        value = -numpy_eval(node[1], t, largest)
    elif kind in ("pos", "paren"):
        value = numpy_eval(node[1], t, largest)
    elif kind == "fn1":
        value = NUMPY_UNARY[node[1]](numpy_eval(node[2], t, largest))
    else:
        a, b = numpy_eval(node[2], t, largest), numpy_eval(node[3], t, largest)
        value = NUMPY_BINARY[node[1]](a, b)
    np.fmax(largest, np.where(np.isfinite(value), np.abs(value), 0.0), out=largest)
    return value


@pytest.mark.slow
@HYPOTHESIS
@given(tree=TREES, ts=TIMES)
def test_random_expression_trees_match_a_direct_numpy_evaluation(tree, ts):
    source, _ = render(tree)
    t = np.array(ts)
    largest = np.zeros_like(t)
    with np.errstate(all="ignore"):
        want = numpy_eval(tree, t, largest)
    got = parse_expression(source)(t)
    # Same non-finite values exactly; finite ones to 1e-12 of the value or of the largest
    # intermediate (a cancellation's rounding), NumPy's and libm's last bits may differ.
    assert np.array_equal(np.isnan(got), np.isnan(want)), source
    assert np.array_equal(got[np.isinf(want)], want[np.isinf(want)]), source
    finite = np.isfinite(want)
    got, want, largest, t = got[finite], want[finite], largest[finite], t[finite]
    bad = ~(np.abs(got - want) <= 1e-12 * largest)  # largest >= |want| (an intermediate too)
    assert not bad.any(), f"{source!r} at t={t[bad]}: got {got[bad]}, NumPy {want[bad]}"


@pytest.mark.slow
@HYPOTHESIS
@given(tree=TREES)
def test_caret_and_double_star_are_the_same_operator(tree):
    source, _ = render(tree)
    program = parse_expression(source).program
    for variant in (source.replace("^", "**"), source.replace("**", "^")):
        assert np.array_equal(parse_expression(variant).program, program, equal_nan=True), variant


# -------------------------------------------------------------- hypothesis: hostile strings
HOSTILE_PIECES = [
    "t", "pi", "e", "1", "2.5", ".5", "1e-3", "1e999", "0x1f", "1_0", "1j", "2t", "True", "None",
    "sin", "atan2", "pow", "x", "__import__", "os", "lambda", "if", "else", "for", "in", "not",
    "and", "or", "is", "await", "yield", "exec", "eval", "__class__", "(", ")", "((", "))", "[",
    "]", "{", "}", ",", ":", ";", ".", "...", "+", "-", "*", "/", "**", "^", "//", "%", "@", "~",
    "|", "&", "<<", "=", "==", ":=", "<", "!", "'", '"', "'a'", 'f"{t}"', "#", "\\", "\\\n",
    " ", "\t", "\n", "\r", "\x00", "\x0c", "é", "²", "\U0001d461", "\u00a0", "-" * 70,
    "(" * 70, "sin(" * 70, "^-" * 70,
]  # fmt: skip


@st.composite
def _spliced(draw):
    """A whitelisted expression with a few characters replaced by a hostile piece."""
    source = render(draw(TREES))[0]
    start = draw(st.integers(min_value=0, max_value=len(source)))
    end = draw(st.integers(min_value=start, max_value=min(len(source), start + 3)))
    return source[:start] + draw(st.sampled_from(HOSTILE_PIECES)) + source[end:]


HOSTILE = st.one_of(
    _spliced(),
    st.lists(st.sampled_from(HOSTILE_PIECES), max_size=30).map("".join),
    st.text(max_size=60),
    st.text(alphabet="t12e.()+-*/^,sinpow ", max_size=80),
)
_IDENTIFIER = re.compile(r"(?<![\w.])[A-Za-z_]\w*")


@HYPOTHESIS
@given(source=HOSTILE)
def test_hostile_strings_raise_nothing_but_expression_error(source):
    try:
        expr = parse_expression(source)
    except ExpressionError as error:
        assert str(error)
        assert error.position is None or 0 <= error.position <= len(source)
        return
    # Accepted text uses only whitelisted names and evaluates without raising.
    assert set(_IDENTIFIER.findall(source)) <= {"t", "pi", "e", *UNARY_NAMES, *BINARY_NAMES}
    with np.errstate(all="ignore"):
        assert isinstance(expr(0.5), float) and isinstance(expr.derivative(0.5), float)


# ------------------------------------------------------------------------- derivatives
SMOOTH_TABLE = [
    ("0.05 + 0.05*sin(0.7*t)^2", np.linspace(-3, 3, 13)),
    ("t^3 - 2*t", np.linspace(-3, 3, 13)),
    ("exp(-t^2/2)*cos(2*pi*t)", np.linspace(-2, 2, 17)),
    ("tan(t/3) + atan(t)", np.linspace(-3, 3, 13)),
    ("asin(t/2) + acos(t/3)", np.linspace(-1.5, 1.5, 13)),
    ("sinh(t/2) + cosh(t/3) + tanh(t)", np.linspace(-3, 3, 13)),
    ("log(2 + sin(t)) + sqrt(1 + t^2)", np.linspace(-3, 3, 13)),
    ("t/(1 + t^2)", np.linspace(-3, 3, 13)),
    ("t**t", np.linspace(0.2, 3, 12)),
    ("2^t + pow(t, 2.5)", np.linspace(0.2, 3, 12)),
    ("pow(1.5, sin(t))", np.linspace(-3, 3, 13)),
    ("atan2(sin(t), cos(t) + 2)", np.linspace(-3, 3, 13)),
    ("atan2(1 + t^2, t - 3)", np.linspace(-2, 2, 13)),
    ("abs(t) + min(t, -5) + max(t, 5)", np.linspace(-3, 3, 13) + 0.01),
    ("-t**2 + (t - 1)**2", np.linspace(-3, 3, 13)),
]


def _central_difference(expr: Expression, t: np.ndarray) -> np.ndarray:
    h = 1e-5 * np.maximum(1.0, np.abs(t))
    return (expr(t + h) - expr(t - h)) / (2 * h)


@pytest.mark.parametrize(("source", "ts"), SMOOTH_TABLE, ids=[row[0] for row in SMOOTH_TABLE])
def test_derivative_matches_central_finite_differences(source, ts):
    expr = parse_expression(source)
    exact = expr.derivative(ts)
    np.testing.assert_allclose(exact, _central_difference(expr, ts), rtol=1e-6, atol=1e-8)
    for t in ts[::4]:
        value, slope = evaluate_program_with_derivative(expr.program, float(t))
        assert value == expr(float(t))
        assert slope == expr.derivative(float(t))


@pytest.mark.parametrize(
    ("source", "t", "expected"),
    [
        ("(t-1)**2", 1.0, 0.0),
        ("(t-1)^3", 1.0, 0.0),
        ("t^0", 0.0, 0.0),
        ("t^1", 0.0, 1.0),
        ("abs(t)", -2.0, -1.0),
        ("abs(t)", 3.0, 1.0),
        ("abs(t)", 0.0, 0.0),
        ("min(t, 1)", 0.5, 1.0),
        ("min(t, 1)", 2.0, 0.0),
        ("max(2*t, 1)", 3.0, 2.0),
        ("max(2*t, 1)", 0.0, 0.0),
        ("t - t", 1.0, 0.0),
        ("0*t", 5.0, 0.0),
        ("7", 1.0, 0.0),
        ("2^t", 0.0, math.log(2.0)),
    ],
)
def test_derivative_special_cases_are_exact(source, t, expected):
    assert parse_expression(source).derivative(t) == expected


def test_derivative_at_a_singularity_is_infinite_not_an_error():
    with np.errstate(all="ignore"):
        assert parse_expression("sqrt(t)").derivative(0.0) == math.inf
        assert parse_expression("log(t)").derivative(0.0) == math.inf


def test_derivative_of_array_preserves_shape():
    expr = parse_expression("sin(t)")
    ts = np.linspace(0, 1, 6).reshape(2, 3)
    np.testing.assert_array_equal(expr.derivative(ts), np.vectorize(lambda t: math.cos(t))(ts))
    assert isinstance(expr.derivative(0.3), float)


# ---------------------------------------------------------------------------- rejection
REJECTED = [
    # (source, offending construct as reported, its position, a word the message names it by)
    ("__import__('os')", "__import__", 0, "unknown name"),
    ("os.system", "os", 0, "unknown name"),
    ("__import__('os').system('true')", "__import__", 0, "unknown name"),
    ("t.real", "t.real", 0, "attribute access"),
    ("[1]", "[1]", 0, "list"),
    ("t[0]", "t[0]", 0, "subscript"),
    ('"a"', '"a"', 0, "string"),
    ("'a'", "'a'", 0, "string"),
    ("lambda: 1", "lambda: 1", 0, "lambda"),
    ("x", "x", 0, "unknown name"),
    ("T", "T", 0, "unknown name"),
    ("True", "True", 0, "unknown name"),
    ("sin()", "sin", 0, "takes 1 argument, got 0"),
    ("sin(1,2)", "sin", 0, "takes 1 argument, got 2"),
    ("atan2(t)", "atan2", 0, "takes 2 arguments, got 1"),
    ("sin(t, )", "sin(t, )", 0, "trailing comma"),
    ("sin(x=1)", "x=1", 4, "keyword argument"),
    ("sin(*t)", "*t", 4, "unpacking"),
    ("sin(t for t in t)", "(t for t in t)", 3, "comprehension"),
    ("1 +", "end of input", 3, "unexpected"),
    ("(t", "end of input", 2, "expected ')' to close '('"),
    ("t)", ")", 1, "no '(' to close"),
    ("", "end of input", 0, "empty expression"),
    ("   ", "end of input", 3, "empty expression"),
    ("1, 2", "1, 2", 0, "tuple"),
    ("()", "()", 0, "tuple"),
    ("sin t", "t", 4, "unexpected"),
    ("sin", "sin", 0, "must be called"),
    ("t(1)", "t", 0, "call of"),
    ("(1)(2)", "1", 1, "call of"),
    ("2pi", "2pi", 0, "malformed number"),
    ("2t", "2t", 0, "malformed number"),
    ("1.2.3", "1.2.3", 0, "malformed number"),
    ("1e", "1e", 0, "malformed number"),
    ("1_000", "1_000", 0, "malformed number"),
    ("0x1f", "0x1f", 0, "malformed number"),
    ("1j", "1j", 0, "malformed number"),
    ("1e999", "1e999", 0, "overflows double precision"),
    ("t == 1", "t == 1", 0, "comparison"),
    ("t or 1", "t or 1", 0, "boolean operator"),
    ("not t", "not", 0, "operator"),
    ("~t", "~", 0, "operator"),
    ("t // 2", "//", 2, "operator"),
    ("t % 2", "%", 2, "operator"),
    ("t @ t", "@", 2, "operator"),
    ("(t) | 1", "|", 4, "operator"),
    ("t; 1", ";", 1, "unexpected"),
    ("t if t else 1", "t if t else 1", 0, "conditional expression"),
    ("exec('1')", "exec", 0, "unknown name"),
    ("{}", "{}", 0, "dict"),
    ("t # comment", "#", 2, "unexpected character"),
    ("t \\\n+ 1", "\\", 2, "unexpected character"),
    ("t\x00", "\x00", 1, "unexpected character"),
    ("t²", "²", 1, "unexpected character"),
    ("\U0001d461", "\U0001d461", 0, "unexpected character"),  # MATHEMATICAL ITALIC SMALL T
    ("3 * * t", "*", 4, "unexpected"),
    ("sin(1 2)", "1", 4, "unexpected"),
]


@pytest.mark.parametrize(
    ("source", "token", "position", "names"), REJECTED, ids=[row[0] or "<empty>" for row in REJECTED]
)
def test_rejected_input_names_offending_construct_and_position(source, token, position, names):
    with pytest.raises(ExpressionError) as info:
        parse_expression(source)
    error = info.value
    assert isinstance(error, ValueError)
    message = str(error)
    assert f"position {position}" in message
    assert (token if token == "end of input" else repr(token)) in message
    assert names in message
    assert error.position == position
    assert error.token == token


def test_unknown_name_message_lists_what_is_allowed():
    pattern = r"unknown name '__import__' at position 0; allowed: t, pi, e and functions sin, cos"
    with pytest.raises(ExpressionError, match=pattern):
        parse_expression("__import__('os')")


def test_overlong_input_is_rejected_before_parsing():
    source = "t+" * (MAX_LENGTH // 2) + "t"
    assert len(source) == MAX_LENGTH + 1
    pattern = rf"too long: {MAX_LENGTH + 1} characters.*position {MAX_LENGTH}"
    with pytest.raises(ExpressionError, match=pattern):
        parse_expression(source)
    parse_expression(source[:-2])  # exactly MAX_LENGTH - 1 characters is fine


NESTINGS = {
    # name: (source nested n levels deep, position of the token opening level n)
    "parens": (lambda n: "(" * n + "t" + ")" * n, lambda n: n - 1),
    "calls": (lambda n: "sin(" * n + "t" + ")" * n, lambda n: 4 * n - 1),
    "signs": (lambda n: "-" * n + "t", lambda n: n - 1),
    "powers": (lambda n: "t" + "^2" * n, lambda n: 2 * n - 1),
    "mixed": (lambda n: ("(-" * n)[:n] + "t" + ")" * ((n + 1) // 2), lambda n: n - 1),
}


@pytest.mark.parametrize("kind", list(NESTINGS))
def test_deep_nesting_is_rejected_with_the_position_of_the_first_too_deep_token(kind):
    make, position = NESTINGS[kind]
    parse_expression(make(MAX_NESTING))
    with pytest.raises(ExpressionError, match="nested too deeply") as info:
        parse_expression(make(MAX_NESTING + 1))
    assert info.value.position == position(MAX_NESTING + 1)
    assert f"position {position(MAX_NESTING + 1)}" in str(info.value)


def test_pathological_nesting_cannot_exhaust_python_recursion():
    for source in ["(" * 400 + "t" + ")" * 400, "-" * 900 + "t", "2^" * 450 + "t",
                   "-" * (MAX_LENGTH - 1) + "t", "sin(" * 199 + "t" + ")" * 199]:
        with pytest.raises(ExpressionError, match="nested too deeply"):
            parse_expression(source)


def test_programs_needing_more_than_max_stack_are_rejected():
    ok = "t+(" * (MAX_STACK - 2) + "t" + ")" * (MAX_STACK - 2)
    assert parse_expression(ok).stack_depth == MAX_STACK - 1
    deep = "t+(" * MAX_STACK + "t" + ")" * MAX_STACK
    pattern = rf"stack deeper than MAX_STACK = {MAX_STACK}.*position \d+"
    with pytest.raises(ExpressionError, match=pattern):
        parse_expression(deep)


def test_non_string_source_is_a_type_error():
    with pytest.raises(TypeError):
        parse_expression(0.05)  # type: ignore[arg-type]


def test_parsing_never_executes_the_text(tmp_path):
    """Payloads that would leave a folder behind if any part of them ran are refused, and
    nothing is left behind."""
    target = tmp_path / "created"
    payloads = [
        f"__import__('os').mkdir('{target}')",
        f"sin(__import__('os').mkdir('{target}'))",
        f"(lambda: __import__('os').mkdir('{target}'))()",
        f"[__import__('os').mkdir('{target}') for t in [1]]",
        f"t if __import__('os').mkdir('{target}') else t",
        f"exec(\"__import__('os').mkdir('{target}')\")",
        "t.__class__.__base__.__subclasses__()",
    ]
    for payload in payloads:
        with pytest.raises(ExpressionError):
            parse_expression(payload)
    assert not target.exists()


def test_no_module_of_the_language_calls_eval_exec_compile_or_import():
    """Static guard over both modules; the front end also never looks an attribute up by a
    name (no getattr), so no text can reach one."""
    for module, forbidden in [(ex, set()), (expression_parser, {"getattr"})]:
        nodes = list(ast.walk(ast.parse(inspect.getsource(module))))
        called = {n.func.id for n in nodes if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        assert not called & ({"eval", "exec", "compile", "__import__"} | forbidden), module.__name__


# ------------------------------------------------------------ program encoding and folding
def test_opcode_values_are_the_documented_encoding():
    names = [
        "CONST", "T", "ADD", "SUB", "MUL", "DIV", "POW", "NEG", "SIN", "COS", "TAN", "ASIN",
        "ACOS", "ATAN", "SINH", "COSH", "TANH", "EXP", "LOG", "SQRT", "ABS", "MIN", "MAX", "ATAN2",
    ]  # fmt: skip
    assert [getattr(ex, f"OP_{name}") for name in names] == list(range(24))
    assert MAX_STACK == 64


def test_program_is_flat_float64_pairs_in_postfix_order():
    expr = parse_expression("0.05 + 0.05*abs(sin(0.7*t))")
    assert expr.program.dtype == np.float64 and expr.program.ndim == 1
    ops = expr.program[0::2].astype(int).tolist()
    operands = expr.program[1::2].tolist()
    assert ops == [
        OP_CONST, OP_CONST, OP_CONST, OP_T, OP_MUL, ex.OP_SIN, ex.OP_ABS, OP_MUL, ex.OP_ADD
    ]  # fmt: skip
    assert operands == [0.05, 0.05, 0.7, 0, 0, 0, 0, 0, 0]
    atan2 = parse_expression("atan2(t, 2)").program
    assert atan2.tolist() == [OP_T, 0, OP_CONST, 2, ex.OP_ATAN2, 0]


def test_constant_folding_shrinks_2_pi_3_to_one_constant():
    program = parse_expression("2*pi*3").program
    assert program.tolist() == [OP_CONST, 2 * math.pi * 3]


def test_constant_folding_inside_time_dependent_expressions():
    assert parse_expression("t*(2+3)").program.tolist() == [OP_T, 0, OP_CONST, 5, OP_MUL, 0]
    assert parse_expression("sin(pi/2)*t").program.tolist() == [OP_CONST, 1, OP_T, 0, OP_MUL, 0]
    assert parse_expression("-(3)").program.tolist() == [OP_CONST, -3]
    folded = parse_expression("max(exp(0), 2) + t").program
    assert folded.tolist() == [OP_CONST, 2, OP_T, 0, ex.OP_ADD, 0]
    assert not parse_expression("0*t").is_constant


def test_program_is_read_only_and_expression_is_frozen():
    expr = parse_expression("t + 1")
    assert not expr.program.flags.writeable
    with pytest.raises(ValueError):
        expr.program[1] = 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        expr.source = "t"  # type: ignore[misc]


def test_direct_construction_copies_and_validates_the_program():
    raw = np.array([OP_T, 0.0, OP_CONST, 2.0, OP_MUL, 0.0])
    expr = Expression("2*t", raw)
    raw[3] = 100.0
    assert expr(1.5) == 3.0 and not expr.program.flags.writeable
    for bad in ([OP_MUL, 0.0], [OP_T, 0.0, OP_T, 0.0], [99.0, 0.0], [OP_T], [], [0.5, 1.0]):
        with pytest.raises(ExpressionError):
            Expression("bad", np.array(bad, dtype=np.float64))


def test_equality_hash_and_pickle_round_trip():
    a, b = parse_expression("sin(t) + 1"), parse_expression("sin(t) + 1")
    assert a == b and hash(a) == hash(b) and a != parse_expression("sin(t)+1")
    c = pickle.loads(pickle.dumps(a))
    assert c == a and not c.program.flags.writeable and c(0.25) == a(0.25)


def test_malformed_programs_evaluate_to_nan_instead_of_reading_out_of_bounds():
    overflow = [OP_CONST, 1.0] * (MAX_STACK + 1)
    for bad in ([OP_MUL, 0.0], [OP_T, 0.0, OP_T, 0.0], [99.0, 0.0], [-1.0, 0.0], overflow, []):
        program = np.array(bad, dtype=np.float64)
        assert math.isnan(evaluate_program(program, 1.0))
        assert all(math.isnan(x) for x in evaluate_program_with_derivative(program, 1.0))


def _deep_sum(n: int) -> list[float]:
    """``1 + 1 + ... + 1`` (``n`` ones) written with all ``n`` constants pushed first: a
    stack of depth ``n``."""
    return [OP_CONST, 1.0] * n + [ex.OP_ADD, 0.0] * (n - 1)


@pytest.mark.parametrize(
    "bad",
    [
        pytest.param([OP_T, 0.0, ex.OP_SIN], id="odd-length"),
        pytest.param([0.5, 1.0], id="fractional-opcode"),
        pytest.param([OP_T, 0.0, 8.5, 0.0], id="fractional-unary-opcode"),
        pytest.param([math.nan, 0.0], id="nan-opcode"),
        pytest.param([math.inf, 0.0], id="inf-opcode"),
        pytest.param([24.0, 0.0], id="opcode-24"),
        pytest.param([OP_T, 0.0, ex.OP_ADD, 0.0], id="binary-underflow"),
        pytest.param([ex.OP_SIN, 0.0], id="unary-underflow"),
        pytest.param([OP_T, 0.0, ex.OP_ADD, 0.0, OP_T, 0.0], id="binary-underflow-then-one-result"),
        pytest.param([ex.OP_SIN, 0.0, OP_T, 0.0], id="unary-underflow-then-one-result"),
        pytest.param(_deep_sum(MAX_STACK + 1), id="deeper-than-max-stack"),
    ],
)
def test_every_malformed_program_is_nan_at_every_time_on_both_paths(bad):
    program = np.array(bad, dtype=np.float64)
    ts = np.array([[0.0, 1.0, -2.5], [math.nan, math.inf, 3.0]])
    assert math.isnan(evaluate_program(program, 1.0))
    assert all(math.isnan(x) for x in evaluate_program_with_derivative(program, 1.0))
    values = evaluate_program_array(program, ts)
    value, slope = evaluate_program_with_derivative_array(program, ts)
    for out in (values, value, slope):
        assert out.shape == ts.shape and np.isnan(out).all()


def test_the_stack_may_be_exactly_max_stack_deep():
    assert evaluate_program(np.array(_deep_sum(MAX_STACK)), 0.0) == float(MAX_STACK)
    assert evaluate_program_with_derivative(np.array(_deep_sum(MAX_STACK)), 0.0) == (float(MAX_STACK), 0.0)


def test_a_program_that_is_not_one_dimensional_is_a_value_error():
    with pytest.raises(ValueError, match=r"1-D array of \(opcode, operand\) pairs, got shape \(1, 2\)"):
        evaluate_program(np.array([[OP_T, 0.0]]), 1.0)
    with pytest.raises(ValueError, match="1-D array"):
        evaluate_program_array(np.array([[OP_T, 0.0]]), [1.0])


# ------------------------------------------- the NumPy evaluator against a point-by-point one
def _ieee_div(a: float, b: float) -> float:
    """``a / b`` with IEEE results where Python raises ZeroDivisionError."""
    try:
        return a / b
    except ZeroDivisionError:
        if math.isnan(a) or a == 0.0:
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _math_ieee(fn):
    """``fn`` of the math module with IEEE results (nan, +-inf) where it raises."""
    special = {math.sqrt: np.sqrt, math.log: np.log, math.asin: np.arcsin, math.acos: np.arccos,
               math.exp: np.exp, math.sinh: np.sinh, math.cosh: np.cosh, math.pow: np.power,
               math.tan: np.tan, math.sin: np.sin, math.cos: np.cos}

    def call(*args: float) -> float:
        try:
            return float(fn(*args))
        except (ValueError, OverflowError):
            with np.errstate(all="ignore"):  # the IEEE special value only, no rounding question
                return float(special[fn](*(np.float64(a) for a in args)))

    return call


MATH_UNARY = {
    ex.OP_NEG: lambda a: -a, ex.OP_SIN: _math_ieee(math.sin), ex.OP_COS: _math_ieee(math.cos),
    ex.OP_TAN: _math_ieee(math.tan), ex.OP_ASIN: _math_ieee(math.asin), ex.OP_ACOS: _math_ieee(math.acos),
    ex.OP_ATAN: math.atan, ex.OP_SINH: _math_ieee(math.sinh), ex.OP_COSH: _math_ieee(math.cosh),
    ex.OP_TANH: math.tanh, ex.OP_EXP: _math_ieee(math.exp), ex.OP_LOG: _math_ieee(math.log),
    ex.OP_SQRT: _math_ieee(math.sqrt), ex.OP_ABS: abs,
}  # fmt: skip
MATH_BINARY = {
    ex.OP_ADD: lambda a, b: a + b, ex.OP_SUB: lambda a, b: a - b, ex.OP_MUL: lambda a, b: a * b,
    ex.OP_DIV: _ieee_div, ex.OP_POW: _math_ieee(math.pow), ex.OP_ATAN2: math.atan2,
    ex.OP_MIN: lambda a, b: _pick(a, b, a <= b), ex.OP_MAX: lambda a, b: _pick(a, b, a >= b),
}  # fmt: skip


def math_value(program: np.ndarray, t: float) -> float:
    """The program run point by point with Python floats and the math module."""
    stack: list[float] = []
    for op, operand in zip(program[0::2].astype(int).tolist(), program[1::2].tolist(), strict=True):
        if op in (OP_CONST, OP_T):
            stack.append(operand if op == OP_CONST else t)
        elif op in MATH_BINARY:
            b = stack.pop()
            stack.append(MATH_BINARY[op](stack.pop(), b))
        else:
            stack.append(MATH_UNARY[op](stack.pop()))
    (value,) = stack
    return value


def _chain(local: float, dx: float) -> float:
    return 0.0 if dx == 0.0 else local * dx


def _sign(a: float) -> float:
    return 1.0 if a > 0.0 else -1.0 if a < 0.0 else a  # +-0 and nan are their own sign


def _np1(fn):
    """NumPy's ``fn`` on one-element arrays (its array loops; NumPy's scalar math differs,
    e.g. ``np.power(np.float64(-inf), 0.5)`` is nan where the loops and C give inf)."""

    def call(*args: float) -> float:
        with np.errstate(all="ignore"):
            return float(fn(*(np.array([x], dtype=np.float64) for x in args))[0])

    return call


# The elementary functions of a reference evaluation: the math module's (C library), or NumPy's.
MATH_FUNCTIONS = {
    "sin": MATH_UNARY[ex.OP_SIN], "cos": MATH_UNARY[ex.OP_COS], "tan": MATH_UNARY[ex.OP_TAN],
    "asin": MATH_UNARY[ex.OP_ASIN], "acos": MATH_UNARY[ex.OP_ACOS], "atan": math.atan,
    "sinh": MATH_UNARY[ex.OP_SINH], "cosh": MATH_UNARY[ex.OP_COSH], "tanh": math.tanh,
    "exp": MATH_UNARY[ex.OP_EXP], "log": MATH_UNARY[ex.OP_LOG], "sqrt": MATH_UNARY[ex.OP_SQRT],
    "pow": MATH_BINARY[ex.OP_POW], "atan2": math.atan2,
}  # fmt: skip
NUMPY_FUNCTIONS = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos,
    "atan": np.arctan, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp,
    "log": np.log, "sqrt": np.sqrt, "pow": np.power, "atan2": np.arctan2,
}  # fmt: skip
NUMPY_FUNCTIONS = {name: _np1(fn) for name, fn in NUMPY_FUNCTIONS.items()}


def _dual_unary(op: int, a: float, da: float, f) -> tuple[float, float]:
    if op == ex.OP_NEG:
        return -a, -da
    if op == ex.OP_ABS:
        return abs(a), _chain(_sign(a), da)
    name = _OP_NAMES[op]
    v = f[name](a)
    local = {
        "sin": lambda: f["cos"](a),
        "cos": lambda: -f["sin"](a),
        "tan": lambda: _ieee_div(1.0, f["cos"](a) * f["cos"](a)),
        "asin": lambda: _ieee_div(1.0, f["sqrt"](1.0 - a * a)),
        "acos": lambda: _ieee_div(-1.0, f["sqrt"](1.0 - a * a)),
        "atan": lambda: _ieee_div(1.0, 1.0 + a * a),
        "sinh": lambda: f["cosh"](a),
        "cosh": lambda: f["sinh"](a),
        "tanh": lambda: 1.0 - v * v,
        "exp": lambda: v,
        "log": lambda: _ieee_div(1.0, a),
        "sqrt": lambda: _ieee_div(0.5, v),
    }[name]()
    return v, _chain(local, da)


def _dual_binary(op: int, a: float, da: float, b: float, db: float, f) -> tuple[float, float]:
    if op == ex.OP_ADD:
        return a + b, da + db
    if op == ex.OP_SUB:
        return a - b, da - db
    if op == ex.OP_MUL:
        return a * b, _chain(b, da) + _chain(a, db)
    if op == ex.OP_DIV:
        v = _ieee_div(a, b)
        return v, _ieee_div(da - _chain(v, db), b)
    if op == ex.OP_POW:
        v, d = f["pow"](a, b), 0.0
        if da != 0.0 and b != 0.0:
            d += b * f["pow"](a, b - 1.0) * da
        if db != 0.0:
            d += v * f["log"](a) * db
        return v, d
    if op == ex.OP_ATAN2:
        return f["atan2"](a, b), _ieee_div(_chain(b, da) - _chain(a, db), a * a + b * b)
    if math.isnan(a) or math.isnan(b):
        return math.nan, math.nan
    first = a <= b if op == ex.OP_MIN else a >= b
    return (a, da) if first else (b, db)


def reference_dual(program: np.ndarray, t: float, functions=MATH_FUNCTIONS) -> tuple[float, float]:
    """(value, d/dt) point by point with Python floats and the given elementary functions,
    by the documented conventions (an input with derivative 0 contributes exactly 0, the
    selected argument's derivative for min/max, sign(x) for abs, the power rule's terms
    omitted for a constant base or exponent)."""
    stack: list[tuple[float, float]] = []
    for op, operand in zip(program[0::2].astype(int).tolist(), program[1::2].tolist(), strict=True):
        if op in (OP_CONST, OP_T):
            stack.append((operand, 0.0) if op == OP_CONST else (t, 1.0))
        elif op in MATH_BINARY:
            (b, db), (a, da) = stack.pop(), stack.pop()
            stack.append(_dual_binary(op, a, da, b, db, functions))
        else:
            a, da = stack.pop()
            stack.append(_dual_unary(op, a, da, functions))
    (dual,) = stack
    return dual


def _same_bits(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Elementwise: both nan, or equal with the same sign (so +0 and -0 differ)."""
    got, want = np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64)
    return (np.isnan(got) & np.isnan(want)) | ((got == want) & (np.signbit(got) == np.signbit(want)))


SPECIAL_TIMES = np.array([
    -4.0, -2.0, -1.0, -0.5, -0.0, 0.0, 0.5, 1.0, 2.0, 4.0, 1e-300, -1e-300, 5e-324, 1e300, -1e300,
    math.inf, -math.inf, math.nan, *np.linspace(-3.0, 3.0, 25),
])  # fmt: skip

# Programs of the correctly rounded operations only (+ - * / sqrt, and neg, abs, min, max,
# which involve no rounding): NumPy and the math module must agree to the last bit. Ties
# between +0 and -0 (min(t, -t) at t = 0) show which argument was taken; overflow, inf - inf,
# 0/0 and sqrt of negatives give the nan and inf cases.
EXACT_SOURCES = [
    "t", "-t", "abs(t)", "-abs(t)", "sqrt(t)", "sqrt(-abs(t))", "t*t - 2*t + 1", "(t + 1)/(t - 1)",
    "1/t", "-1/t", "t/t", "t - t", "0*t", "sqrt(t*t - 4)", "min(t, 0.5)", "max(t, -t/2)",
    "min(t, t)", "max(t, t)", "min(t, -t)", "max(t, -t)", "min(-t, t)", "max(-t, t)",
    "min(0*t, -0*t)", "max(-0*t, 0*t)", "min(t, sqrt(t))", "max(sqrt(t), t)", "min(1/t, -1/t)",
    "max(1/t, -1/t)", "t*1e308*10 - t*1e308*10", "min(t*1e308*10, 1)", "abs(t - 1) + min(t, 1)/max(t, 1)",
    "sqrt(1 + t*t)/(2 + abs(t))", "min(max(t, -1), 1)", "(t - 1)*(t - 1)*(t - 1)", "1/(t*t - 1)",
]  # fmt: skip
EXACT_OPS = {OP_CONST, OP_T, ex.OP_ADD, ex.OP_SUB, ex.OP_MUL, ex.OP_DIV, ex.OP_NEG, ex.OP_SQRT,
             ex.OP_ABS, ex.OP_MIN, ex.OP_MAX}


@pytest.mark.parametrize("source", EXACT_SOURCES)
def test_numpy_evaluator_equals_a_point_by_point_math_evaluation_to_the_last_bit(source):
    program = parse_expression(source).program
    assert set(program[0::2].astype(int).tolist()) <= EXACT_OPS
    want = np.array([math_value(program, float(t)) for t in SPECIAL_TIMES])
    got = evaluate_program_array(program, SPECIAL_TIMES)
    bad = ~_same_bits(got, want)
    assert not bad.any(), f"{source!r} at t={SPECIAL_TIMES[bad]}: got {got[bad]}, math {want[bad]}"


@pytest.mark.parametrize("source", EXACT_SOURCES)
def test_numpy_derivative_equals_a_point_by_point_dual_evaluation_to_the_last_bit(source):
    program = parse_expression(source).program
    want = np.array([reference_dual(program, float(t)) for t in SPECIAL_TIMES])
    value, slope = evaluate_program_with_derivative_array(program, SPECIAL_TIMES)
    for got, ref, what in ((value, want[:, 0], "value"), (slope, want[:, 1], "derivative")):
        bad = ~_same_bits(got, ref)
        assert not bad.any(), f"{source!r} {what} at t={SPECIAL_TIMES[bad]}: got {got[bad]}, math {ref[bad]}"


RAW_TIES = [
    # (program, t, value): min/max select the first argument on ties, nan wins
    ([OP_CONST, 0.0, OP_CONST, -0.0, ex.OP_MIN, 0.0], 0.0, 0.0),
    ([OP_CONST, -0.0, OP_CONST, 0.0, ex.OP_MIN, 0.0], 0.0, -0.0),
    ([OP_CONST, 0.0, OP_CONST, -0.0, ex.OP_MAX, 0.0], 0.0, 0.0),
    ([OP_CONST, -0.0, OP_CONST, 0.0, ex.OP_MAX, 0.0], 0.0, -0.0),
    ([OP_T, 0.0, OP_CONST, -0.0, ex.OP_MIN, 0.0], 0.0, 0.0),
    ([OP_T, 0.0, OP_CONST, -0.0, ex.OP_MAX, 0.0], 0.0, 0.0),
    ([OP_CONST, -0.0, OP_T, 0.0, ex.OP_MAX, 0.0], 0.0, -0.0),
    ([OP_T, 0.0, OP_CONST, math.nan, ex.OP_MIN, 0.0], 1.0, math.nan),
    ([OP_CONST, math.nan, OP_T, 0.0, ex.OP_MIN, 0.0], 1.0, math.nan),
    ([OP_T, 0.0, OP_CONST, math.nan, ex.OP_MAX, 0.0], 1.0, math.nan),
    ([OP_CONST, math.nan, OP_T, 0.0, ex.OP_MAX, 0.0], 1.0, math.nan),
    ([OP_T, 0.0, OP_CONST, 1.0, ex.OP_MIN, 0.0], math.nan, math.nan),
    ([OP_CONST, 1.0, OP_T, 0.0, ex.OP_MAX, 0.0], math.nan, math.nan),
    ([OP_T, 0.0, OP_CONST, math.inf, ex.OP_MIN, 0.0], math.inf, math.inf),
    ([OP_CONST, -math.inf, OP_T, 0.0, ex.OP_MAX, 0.0], -math.inf, -math.inf),
]


@pytest.mark.parametrize(("program", "t", "value"), RAW_TIES)
def test_min_and_max_take_the_first_argument_on_ties_and_propagate_nan(program, t, value):
    program = np.array(program)
    assert _same_bits(math_value(program, t), value)  # the reference itself
    assert _same_bits(evaluate_program(program, t), value)
    assert _same_bits(evaluate_program_array(program, [t, t])[1], value)
    got, slope = evaluate_program_with_derivative(program, t)
    assert _same_bits(got, value)
    assert _same_bits(slope, reference_dual(program, t)[1])
    if math.isnan(value):
        assert math.isnan(slope)  # a nan argument makes the derivative nan too


@pytest.mark.parametrize("source", [row[0] for row in SMOOTH_TABLE] + [row[0] for row in NUMPY_TABLE])
def test_derivative_of_every_operation_equals_a_point_by_point_dual_with_numpys_functions(source):
    """Every operation's chain rule, to the last bit: the same elementary functions (NumPy's),
    combined point by point in Python floats."""
    program = parse_expression(source).program
    ts = np.concatenate([SPECIAL_TIMES, np.linspace(-3.7, 3.7, 23)])
    want = np.array([reference_dual(program, float(t), NUMPY_FUNCTIONS) for t in ts])
    value, slope = evaluate_program_with_derivative_array(program, ts)
    for got, ref, what in ((value, want[:, 0], "value"), (slope, want[:, 1], "derivative")):
        bad = ~_same_bits(got, ref)
        assert not bad.any(), f"{source!r} {what} at t={ts[bad]}: got {got[bad]}, reference {ref[bad]}"


@pytest.mark.parametrize(
    ("source", "t", "slope"),
    [
        ("t^2", -0.0, 0.0),  # 2 (-0)^1 = -0, accumulated into +0
        ("t^3", -0.0, 0.0),
        ("abs(t)", -0.0, -0.0),  # sign(-0) = -0
        ("abs(t)", 0.0, 0.0),
        ("abs(-t)", 0.0, 0.0),  # sign(-0) * -1
        ("min(t, -t)", 0.0, 1.0),  # the first argument on the tie 0 == -0
        ("max(-t, t)", 0.0, -1.0),
        ("0*t", 1.0, 0.0),
        ("-(0*t)", 1.0, -0.0),
    ],
)
def test_derivative_zeros_carry_the_documented_sign(source, t, slope):
    got = parse_expression(source).derivative(t)
    assert _same_bits(got, slope), f"{source!r} at t={t!r}: got {got!r}, want {slope!r}"


# The elementary functions: NumPy's may be SIMD versions (SVML on AVX-512) that differ from
# the C library in the last place, so these compare to a few units in the last place, with
# the same nan and inf cases.
TRANSCENDENTAL_TABLE = [
    # (program, times [s])
    ([OP_T, 0.0, ex.OP_SIN, 0.0], np.linspace(-30.0, 30.0, 601)),
    ([OP_T, 0.0, ex.OP_COS, 0.0], np.linspace(-30.0, 30.0, 601)),
    ([OP_T, 0.0, ex.OP_TAN, 0.0], np.linspace(-1.5, 1.5, 301)),
    ([OP_T, 0.0, ex.OP_ASIN, 0.0], np.linspace(-1.2, 1.2, 241)),
    ([OP_T, 0.0, ex.OP_ACOS, 0.0], np.linspace(-1.2, 1.2, 241)),
    ([OP_T, 0.0, ex.OP_ATAN, 0.0], np.linspace(-30.0, 30.0, 601)),
    ([OP_T, 0.0, ex.OP_SINH, 0.0], np.linspace(-20.0, 20.0, 401)),
    ([OP_T, 0.0, ex.OP_COSH, 0.0], np.linspace(-20.0, 20.0, 401)),
    ([OP_T, 0.0, ex.OP_TANH, 0.0], np.linspace(-5.0, 5.0, 401)),
    ([OP_T, 0.0, ex.OP_EXP, 0.0], np.linspace(-30.0, 30.0, 601)),
    ([OP_T, 0.0, ex.OP_LOG, 0.0], np.linspace(-1.0, 30.0, 311)),
    ([OP_T, 0.0, OP_CONST, 1.5, ex.OP_POW, 0.0], np.linspace(-2.0, 6.0, 321)),
    ([OP_CONST, 1.5, OP_T, 0.0, ex.OP_POW, 0.0], np.linspace(-30.0, 30.0, 601)),
    ([OP_T, 0.0, OP_T, 0.0, ex.OP_POW, 0.0], np.linspace(-2.0, 6.0, 321)),
    ([OP_T, 0.0, OP_CONST, -0.5, ex.OP_ATAN2, 0.0], np.linspace(-6.0, 6.0, 241)),
    ([OP_CONST, 0.5, OP_T, 0.0, ex.OP_ATAN2, 0.0], np.linspace(-6.0, 6.0, 241)),
]


_OP_NAMES = {getattr(ex, name): name[3:].lower() for name in dir(ex) if name.startswith("OP_")}
TRANSCENDENTAL_IDS = [f"{_OP_NAMES[int(row[0][-2])]}-{i}" for i, row in enumerate(TRANSCENDENTAL_TABLE)]


@pytest.mark.parametrize(("program", "ts"), TRANSCENDENTAL_TABLE, ids=TRANSCENDENTAL_IDS)
def test_elementary_functions_equal_the_math_module_to_a_few_units_in_the_last_place(program, ts):
    program = np.array(program)
    ts = np.concatenate([ts, [0.0, -0.0, 1.0, math.inf, -math.inf, math.nan]])
    want = np.array([math_value(program, float(t)) for t in ts])
    got = evaluate_program_array(program, ts)
    assert np.array_equal(np.isnan(got), np.isnan(want))
    assert np.array_equal(got[np.isinf(want)], want[np.isinf(want)])
    finite = np.isfinite(want)
    ulps = np.abs(got[finite] - want[finite]) / np.spacing(np.abs(want[finite]))
    assert ulps.max() <= 4.0, f"{ulps.max()} ulp at t={ts[finite][np.argmax(ulps)]}"


def _array_and_scalar_agree(program: np.ndarray, ts: np.ndarray) -> None:
    values = evaluate_program_array(program, ts)
    value, slope = evaluate_program_with_derivative_array(program, ts)
    assert values.shape == value.shape == slope.shape == ts.shape
    scalar = np.array([evaluate_program(program, float(t)) for t in ts])
    dual = np.array([evaluate_program_with_derivative(program, float(t)) for t in ts]).reshape(-1, 2)
    assert _same_bits(values, scalar).all()
    assert _same_bits(value, values).all()  # the dual's value is the plain value
    assert _same_bits(dual[:, 0], scalar).all()
    assert _same_bits(slope, dual[:, 1]).all()


ALL_SOURCES = [row[0] for row in NUMPY_TABLE] + [row[0] for row in SMOOTH_TABLE] + EXACT_SOURCES


@pytest.mark.slow
@pytest.mark.parametrize("source", ALL_SOURCES)
def test_array_path_equals_scalar_path_elementwise(source):
    program = parse_expression(source).program
    _array_and_scalar_agree(program, np.concatenate([SPECIAL_TIMES, np.linspace(-7.0, 7.0, 57)]))


@pytest.mark.parametrize(("program", "ts"), TRANSCENDENTAL_TABLE, ids=TRANSCENDENTAL_IDS)
def test_array_path_equals_scalar_path_for_raw_programs(program, ts):
    _array_and_scalar_agree(np.array(program), ts[::3])


@pytest.mark.slow
@HYPOTHESIS
@given(tree=TREES, ts=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=6))
def test_array_path_equals_scalar_path_for_random_trees_at_any_times(tree, ts):
    _array_and_scalar_agree(parse_expression(render(tree)[0]).program, np.array(ts, dtype=np.float64))


def test_arrays_longer_than_a_block_equal_the_scalar_path_across_block_boundaries():
    program = parse_expression("0.05 + 0.05*abs(sin(0.7*t)) + exp(-t^2/2)*tanh(t)").program
    ts = np.linspace(-9.0, 9.0, 2 * BLOCK + 7).reshape(-1, 1)  # not 1-D either
    values = evaluate_program_array(program, ts)
    value, slope = evaluate_program_with_derivative_array(program, ts)
    assert values.shape == ts.shape
    picks = [0, 1, BLOCK - 1, BLOCK, BLOCK + 1, 2 * BLOCK - 1, 2 * BLOCK, 2 * BLOCK + 6, 12345, 23456]
    for i in picks:
        t = float(ts[i, 0])
        assert _same_bits(values[i, 0], evaluate_program(program, t))
        assert _same_bits(np.array([value[i, 0], slope[i, 0]]), evaluate_program_with_derivative(program, t)).all()
    assert _same_bits(value, values).all()


def test_evaluation_never_warns_or_raises_even_when_numpy_errors_are_raised():
    programs = [parse_expression(s).program for s in ("log(t)", "1/t", "sqrt(t)", "exp(1000*t)", "t^-0.5",
                                                      "asin(t) + acos(t)", "0*log(t)", "atan2(t, t)")]
    ts = np.array([-1.0, 0.0, 1.0, math.nan, math.inf])
    with np.errstate(all="raise"):
        for program in programs:
            evaluate_program_array(program, ts)
            evaluate_program_with_derivative_array(program, ts)
            evaluate_program(program, 0.0)
            evaluate_program_with_derivative(program, -1.0)
        assert np.geterr()["divide"] == "raise"  # the caller's setting is left as it was
        with pytest.raises(FloatingPointError):
            np.log(np.zeros(1))


def test_results_are_new_arrays_never_views_of_the_input():
    ts = np.array([1.0, 2.0, 3.0])
    expr = parse_expression("t")
    out = expr(ts)
    assert out is not ts and not np.shares_memory(out, ts)
    out[0] = 99.0
    assert ts[0] == 1.0
    value, slope = evaluate_program_with_derivative_array(expr.program, ts)
    assert not np.shares_memory(value, ts) and slope.tolist() == [1.0, 1.0, 1.0]


def test_a_long_expression_is_evaluated_in_one_program_pass_not_once_per_time(monkeypatch):
    """Each operation is one NumPy call over all the times of a block: counting np.sin calls
    over 3 blocks of times gives 3, not one per time."""
    calls = []
    original = ex._UNARY[ex.OP_SIN]
    monkeypatch.setitem(ex._UNARY, ex.OP_SIN, lambda a: calls.append(a.shape) or original(a))
    expr = parse_expression("0.1 + 0.1*sin(t)")
    ts = np.linspace(0.0, 20.0, 3 * BLOCK)
    np.testing.assert_array_equal(expr(ts), 0.1 + 0.1 * np.sin(ts))
    assert calls == [(BLOCK,)] * 3


def test_the_language_modules_and_the_channel_import_without_numba():
    code = ("import sys; import bilateral.model.expression, bilateral.model.expression_parser, "
            "bilateral.model.channel; "
            "assert 'numba' not in sys.modules, 'numba was imported'")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr
    for module in (ex, expression_parser):
        imported = {alias.name for node in ast.walk(ast.parse(inspect.getsource(module)))
                    if isinstance(node, ast.Import | ast.ImportFrom) for alias in node.names}
        modules = {node.module for node in ast.walk(ast.parse(inspect.getsource(module)))
                   if isinstance(node, ast.ImportFrom)}
        assert not ({"numba", "njit"} & imported) and not ({"numba", "bilateral.jit"} & modules)
