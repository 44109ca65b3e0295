"""Compiled evaluation of delay-profile expressions: the opcode table and the numba stack
machine that runs a postfix program without any Python per evaluation.

The front end that turns text such as ``"0.05 + 0.05*abs(sin(0.7*t))"`` into a program
(whitelist, parser, :class:`~bilateral.expression_parser.Expression`,
:func:`~bilateral.expression_parser.parse_expression`, :class:`ExpressionError`) lives in
the pure-Python module :mod:`bilateral.expression_parser`; its names stay importable from
here. This module holds only what the simulation kernel compiles, so editing the front end
recompiles nothing (see :mod:`bilateral.jit`).

Program encoding (relied upon by the simulation kernel): a read-only 1-D
``float64`` array of pairs ``[opcode0, operand0, opcode1, operand1, ...]``; the
operand is the pushed value for ``OP_CONST`` and ``0.0`` otherwise. Binary
operators pop ``b`` (top) then ``a`` and push ``a op b``; ``OP_ATAN2`` pushes
``atan2(a, b)``. Evaluation follows IEEE/numpy conventions: domain errors give
``nan``, division by zero gives ``inf``/``nan``, and no exception is ever raised
inside the compiled code.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from bilateral.jit import njit

if TYPE_CHECKING:
    from bilateral.expression_parser import (
        MAX_LENGTH,
        MAX_NESTING,
        Expression,
        ExpressionError,
        parse_expression,
    )

__all__ = [
    "MAX_LENGTH",
    "MAX_NESTING",
    "MAX_STACK",
    "OP_ABS",
    "OP_ACOS",
    "OP_ADD",
    "OP_ASIN",
    "OP_ATAN",
    "OP_ATAN2",
    "OP_CONST",
    "OP_COS",
    "OP_COSH",
    "OP_DIV",
    "OP_EXP",
    "OP_LOG",
    "OP_MAX",
    "OP_MIN",
    "OP_MUL",
    "OP_NEG",
    "OP_POW",
    "OP_SIN",
    "OP_SINH",
    "OP_SQRT",
    "OP_SUB",
    "OP_T",
    "OP_TAN",
    "OP_TANH",
    "Expression",
    "ExpressionError",
    "evaluate_program",
    "evaluate_program_into",
    "evaluate_program_with_derivative",
    "parse_expression",
]

# --------------------------------------------------------------------------- opcodes
OP_CONST = 0
OP_T = 1
OP_ADD = 2
OP_SUB = 3
OP_MUL = 4
OP_DIV = 5
OP_POW = 6
OP_NEG = 7
OP_SIN = 8
OP_COS = 9
OP_TAN = 10
OP_ASIN = 11
OP_ACOS = 12
OP_ATAN = 13
OP_SINH = 14
OP_COSH = 15
OP_TANH = 16
OP_EXP = 17
OP_LOG = 18
OP_SQRT = 19
OP_ABS = 20
OP_MIN = 21
OP_MAX = 22
OP_ATAN2 = 23

MAX_STACK = 64
"""Evaluation stack size; programs needing a deeper stack are rejected."""


# ------------------------------------------------------------------ compiled evaluator
@njit(cache=True, error_model="numpy")
def _apply_unary(op, a):
    """Value of unary opcode ``op`` at ``a`` (``nan`` for an unknown opcode)."""
    if op == OP_NEG:
        return -a
    if op == OP_SIN:
        return np.sin(a)
    if op == OP_COS:
        return np.cos(a)
    if op == OP_TAN:
        return np.tan(a)
    if op == OP_ASIN:
        return np.arcsin(a)
    if op == OP_ACOS:
        return np.arccos(a)
    if op == OP_ATAN:
        return np.arctan(a)
    if op == OP_SINH:
        return np.sinh(a)
    if op == OP_COSH:
        return np.cosh(a)
    if op == OP_TANH:
        return np.tanh(a)
    if op == OP_EXP:
        return np.exp(a)
    if op == OP_LOG:
        return np.log(a)
    if op == OP_SQRT:
        return np.sqrt(a)
    if op == OP_ABS:
        return abs(a)
    return np.nan


@njit(cache=True, error_model="numpy")
def _apply_binary(op, a, b):
    """Value of binary opcode ``op`` at ``(a, b)`` (``nan`` for an unknown opcode)."""
    if op == OP_ADD:
        return a + b
    if op == OP_SUB:
        return a - b
    if op == OP_MUL:
        return a * b
    if op == OP_DIV:
        return a / b
    if op == OP_POW:
        return a**b
    if op == OP_MIN:
        if np.isnan(a) or np.isnan(b):
            return np.nan
        if a <= b:  # the first argument on ties
            return a
        return b
    if op == OP_MAX:
        if np.isnan(a) or np.isnan(b):
            return np.nan
        if a >= b:  # the first argument on ties
            return a
        return b
    if op == OP_ATAN2:
        return np.arctan2(a, b)
    return np.nan


@njit(cache=True, error_model="numpy")
def _is_binary(op):
    return (OP_ADD <= op <= OP_POW) or (OP_MIN <= op <= OP_ATAN2)


@njit(cache=True, error_model="numpy")
def _is_unary(op):
    return OP_NEG <= op <= OP_ABS


@njit(cache=True, error_model="numpy")
def _run(program, t, stack):
    """Run ``program`` at time ``t`` using the caller's ``stack`` (>= MAX_STACK)."""
    sp = 0
    for k in range(program.shape[0] // 2):
        code = program[2 * k]
        if not (0.0 <= code <= OP_ATAN2):
            return np.nan
        op = int(code)
        if op in (OP_CONST, OP_T):
            if sp >= MAX_STACK:
                return np.nan
            stack[sp] = program[2 * k + 1] if op == OP_CONST else t
            sp += 1
        elif _is_binary(op):
            if sp < 2:
                return np.nan
            sp -= 1
            stack[sp - 1] = _apply_binary(op, stack[sp - 1], stack[sp])
        elif _is_unary(op):
            if sp < 1:
                return np.nan
            stack[sp - 1] = _apply_unary(op, stack[sp - 1])
        else:
            return np.nan
    if sp != 1:
        return np.nan
    return stack[0]


@njit(cache=True, error_model="numpy")
def evaluate_program(program, t):
    """Evaluate a compiled expression program at one time.

    Callable from other ``@njit`` functions; the only allocation is one
    ``MAX_STACK``-element stack per call.

    Parameters
    ----------
    program : numpy.ndarray
        1-D ``float64`` postfix program as produced by :func:`parse_expression`
        (``Expression.program``).
    t : float
        Time [s].

    Returns
    -------
    float
        The expression's value at ``t`` (seconds for a delay profile). A
        malformed program (unknown opcode, stack under- or overflow, not exactly
        one result) yields ``nan`` instead of reading out of bounds.
    """
    stack = np.empty(MAX_STACK, dtype=np.float64)
    return _run(program, t, stack)


@njit(cache=True, error_model="numpy")
def evaluate_program_into(program, t, stack):
    """:func:`evaluate_program` with a caller-provided stack (>= ``MAX_STACK`` floats), so
    an allocation-free kernel can call it."""
    return _run(program, t, stack)


@njit(cache=True, error_model="numpy")
def _chain(local, dx):
    """``local * dx`` with an inactive input (``dx == 0``) contributing exactly 0."""
    if dx == 0.0:
        return 0.0
    return local * dx


@njit(cache=True, error_model="numpy")
def _dual_unary(op, a, da):
    """(value, derivative) of unary opcode ``op`` applied to the dual ``(a, da)``."""
    if op == OP_NEG:
        return -a, -da
    if op == OP_SIN:
        return np.sin(a), _chain(np.cos(a), da)
    if op == OP_COS:
        return np.cos(a), _chain(-np.sin(a), da)
    if op == OP_TAN:
        c = np.cos(a)
        return np.tan(a), _chain(1.0 / (c * c), da)
    if op == OP_ASIN:
        return np.arcsin(a), _chain(1.0 / np.sqrt(1.0 - a * a), da)
    if op == OP_ACOS:
        return np.arccos(a), _chain(-1.0 / np.sqrt(1.0 - a * a), da)
    if op == OP_ATAN:
        return np.arctan(a), _chain(1.0 / (1.0 + a * a), da)
    if op == OP_SINH:
        return np.sinh(a), _chain(np.cosh(a), da)
    if op == OP_COSH:
        return np.cosh(a), _chain(np.sinh(a), da)
    if op == OP_TANH:
        v = np.tanh(a)
        return v, _chain(1.0 - v * v, da)
    if op == OP_EXP:
        v = np.exp(a)
        return v, _chain(v, da)
    if op == OP_LOG:
        return np.log(a), _chain(1.0 / a, da)
    if op == OP_SQRT:
        v = np.sqrt(a)
        return v, _chain(0.5 / v, da)
    if op == OP_ABS:
        return abs(a), _chain(np.sign(a), da)
    return np.nan, np.nan


@njit(cache=True, error_model="numpy")
def _dual_binary(op, a, da, b, db):
    """(value, derivative) of binary opcode ``op`` on duals ``(a, da)``, ``(b, db)``."""
    if op == OP_ADD:
        return a + b, da + db
    if op == OP_SUB:
        return a - b, da - db
    if op == OP_MUL:
        return a * b, _chain(b, da) + _chain(a, db)
    if op == OP_DIV:
        v = a / b
        return v, (da - _chain(v, db)) / b
    if op == OP_POW:
        v = a**b
        d = 0.0
        if da != 0.0 and b != 0.0:  # d/da a^b = b a^(b-1); exactly 0 for b == 0
            d += b * a ** (b - 1.0) * da
        if db != 0.0:  # d/db a^b = a^b ln a; skipped for constant exponents
            d += v * np.log(a) * db
        return v, d
    if op == OP_MIN:
        if np.isnan(a) or np.isnan(b):
            return np.nan, np.nan
        if a <= b:
            return a, da
        return b, db
    if op == OP_MAX:
        if np.isnan(a) or np.isnan(b):
            return np.nan, np.nan
        if a >= b:
            return a, da
        return b, db
    if op == OP_ATAN2:
        r2 = a * a + b * b
        return np.arctan2(a, b), (_chain(b, da) - _chain(a, db)) / r2
    return np.nan, np.nan


@njit(cache=True, error_model="numpy")
def _run_dual(program, t, stack):
    """Forward-mode run; ``stack[:MAX_STACK]`` values, ``stack[MAX_STACK:]`` d/dt."""
    sp = 0
    for k in range(program.shape[0] // 2):
        code = program[2 * k]
        if not (0.0 <= code <= OP_ATAN2):
            return np.nan, np.nan
        op = int(code)
        if op in (OP_CONST, OP_T):
            if sp >= MAX_STACK:
                return np.nan, np.nan
            if op == OP_CONST:
                stack[sp] = program[2 * k + 1]
                stack[MAX_STACK + sp] = 0.0
            else:
                stack[sp] = t
                stack[MAX_STACK + sp] = 1.0
            sp += 1
        elif _is_binary(op):
            if sp < 2:
                return np.nan, np.nan
            sp -= 1
            v, d = _dual_binary(
                op, stack[sp - 1], stack[MAX_STACK + sp - 1], stack[sp], stack[MAX_STACK + sp]
            )
            stack[sp - 1] = v
            stack[MAX_STACK + sp - 1] = d
        elif _is_unary(op):
            if sp < 1:
                return np.nan, np.nan
            v, d = _dual_unary(op, stack[sp - 1], stack[MAX_STACK + sp - 1])
            stack[sp - 1] = v
            stack[MAX_STACK + sp - 1] = d
        else:
            return np.nan, np.nan
    if sp != 1:
        return np.nan, np.nan
    return stack[0], stack[MAX_STACK]


@njit(cache=True, error_model="numpy")
def evaluate_program_with_derivative(program, t):
    """Evaluate a compiled expression and its exact time derivative.

    Forward-mode automatic differentiation: every stack slot carries a dual
    number ``(value, d/dt)``. Conventions: ``d|x|/dx = sign(x)`` (0 at 0);
    ``min``/``max`` take the derivative of the selected argument (the first one
    on ties); ``a**b`` uses ``b a**(b-1) a' + a**b ln(a) b'`` with each term
    omitted when its input is constant, so ``(t-1)**2`` at ``t = 1`` gives 0.
    An input whose derivative is exactly 0 contributes exactly 0 (no ``0*inf``).

    Parameters
    ----------
    program : numpy.ndarray
        1-D ``float64`` postfix program (``Expression.program``).
    t : float
        Time [s].

    Returns
    -------
    value : float
        The expression at ``t`` (seconds for a delay profile).
    derivative : float
        Its derivative with respect to ``t`` (dimensionless for a delay
        profile, s/s). Both are ``nan`` for a malformed program.
    """
    stack = np.empty(2 * MAX_STACK, dtype=np.float64)
    return _run_dual(program, t, stack)


@njit(cache=True, error_model="numpy")
def _evaluate_many(program, ts, out):
    """``out[i] = value at ts[i]`` [s] for a 1-D ``ts``, reusing one stack."""
    stack = np.empty(MAX_STACK, dtype=np.float64)
    for i in range(ts.shape[0]):
        out[i] = _run(program, ts[i], stack)


@njit(cache=True, error_model="numpy")
def _derivative_many(program, ts, out):
    """``out[i] = d/dt at ts[i]`` for a 1-D ``ts``, reusing one stack."""
    stack = np.empty(2 * MAX_STACK, dtype=np.float64)
    for i in range(ts.shape[0]):
        out[i] = _run_dual(program, ts[i], stack)[1]


# ------------------------------------------------------- front-end names, kept importable
_FRONT_END = frozenset({"MAX_LENGTH", "MAX_NESTING", "Expression", "ExpressionError", "parse_expression"})


def __getattr__(name: str):
    """The front end's names, from :mod:`bilateral.expression_parser` (imported on first use:
    that module imports the opcodes and the evaluator from this one)."""
    if name in _FRONT_END:
        from bilateral import expression_parser

        return getattr(expression_parser, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
