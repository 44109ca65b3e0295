"""Evaluation of delay-profile expressions: the opcode table and a vectorised NumPy stack
machine that runs a postfix program over a whole array of times at once.

The front end that turns text such as ``"0.05 + 0.05*abs(sin(0.7*t))"`` into a program
(whitelist, parser, :class:`~bilateral.model.expression_parser.Expression`,
:func:`~bilateral.model.expression_parser.parse_expression`, :class:`ExpressionError`) lives in
:mod:`bilateral.model.expression_parser`, which imports the opcodes and the evaluator from here.

The evaluator here is plain NumPy: each stack slot holds an array with one entry per time, so
a program is interpreted once per call (once per block of :data:`BLOCK` times), whatever the
number of times. It serves analysis (the sampled bounds of
:class:`~bilateral.model.channel.ExpressionDelay`, ``Expression.__call__`` and
``Expression.derivative``, constant folding in the parser). The
simulation's per-step evaluator is the compiled core's (``src/core/channel/expression.hpp``,
reached through :mod:`bilateral._core`); both read the same programs with the same
semantics. The elementary functions are NumPy's (``np.sin``, ``np.power``, ``np.arctan2``,
...), which on some CPUs are SIMD versions that may differ from the C library's in the last
unit in the last place; the core uses the C library.

Program encoding (shared with the core): a 1-D ``float64`` array of pairs
``[opcode0, operand0, opcode1, operand1, ...]``; the operand is the pushed value for
``OP_CONST`` and ``0.0`` otherwise. Binary operators pop ``b`` (top) then ``a`` and push
``a op b``; ``OP_ATAN2`` pushes ``atan2(a, b)``. ``min``/``max`` give ``nan`` when either
argument is ``nan`` and the first argument on ties. Evaluation follows IEEE/NumPy
conventions: domain errors give ``nan``, division by zero gives ``inf``/``nan``, and nothing
is raised or warned. A malformed program (an odd number of entries, an opcode that is not
an integer in ``0..23``, a stack under- or overflow, a stack deeper than :data:`MAX_STACK`,
not exactly one result) evaluates to ``nan`` at every time; the core refuses such a program
by name when a profile is built.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BLOCK",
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
    "evaluate_program",
    "evaluate_program_array",
    "evaluate_program_with_derivative",
    "evaluate_program_with_derivative_array",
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

BLOCK = 16384
"""Times evaluated together: longer arrays are run block by block, so the stack holds at
most ``MAX_STACK`` arrays of this many ``float64`` (8 MiB) whatever the input's size."""

_Array = NDArray[np.float64]
_Dual = tuple[_Array, _Array]


# ------------------------------------------------------------------------ operations
def _min(a: _Array, b: _Array) -> _Array:
    """``min(a, b)``: ``nan`` if either is ``nan``, else the first argument on ties."""
    return np.where(np.isnan(a) | np.isnan(b), np.nan, np.where(a <= b, a, b))


def _max(a: _Array, b: _Array) -> _Array:
    """``max(a, b)``: ``nan`` if either is ``nan``, else the first argument on ties."""
    return np.where(np.isnan(a) | np.isnan(b), np.nan, np.where(a >= b, a, b))


_UNARY: dict[int, Callable[[_Array], _Array]] = {
    OP_NEG: np.negative,
    OP_SIN: np.sin,
    OP_COS: np.cos,
    OP_TAN: np.tan,
    OP_ASIN: np.arcsin,
    OP_ACOS: np.arccos,
    OP_ATAN: np.arctan,
    OP_SINH: np.sinh,
    OP_COSH: np.cosh,
    OP_TANH: np.tanh,
    OP_EXP: np.exp,
    OP_LOG: np.log,
    OP_SQRT: np.sqrt,
    OP_ABS: np.abs,
}
_BINARY: dict[int, Callable[[_Array, _Array], _Array]] = {
    OP_ADD: np.add,
    OP_SUB: np.subtract,
    OP_MUL: np.multiply,
    OP_DIV: np.divide,
    OP_POW: np.power,
    OP_MIN: _min,
    OP_MAX: _max,
    OP_ATAN2: np.arctan2,
}


def _chain(local: _Array, dx: _Array) -> _Array:
    """``local * dx``, with an inactive input (``dx == 0``) contributing exactly 0 (no
    ``0 * inf``)."""
    return np.where(dx == 0.0, 0.0, local * dx)


def _dual_unary(op: int, a: _Array, da: _Array) -> _Dual:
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
    if op == OP_ABS:  # d|a|/da = sign(a): +-1, the zero itself at +-0, nan at nan
        return np.abs(a), _chain(np.where(a == 0.0, a, np.sign(a)), da)
    raise AssertionError(f"opcode {op} is not unary")  # _decode admits no other


def _dual_binary(op: int, a: _Array, da: _Array, b: _Array, db: _Array) -> _Dual:
    """(value, derivative) of binary opcode ``op`` on the duals ``(a, da)``, ``(b, db)``."""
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
        v = np.power(a, b)
        # d/da a^b = b a^(b-1): omitted (exactly 0) for a constant base or b == 0; the 0.0 +
        # turns a -0.0 term into +0.0, as accumulating into d = 0.0 does
        d = np.where((da != 0.0) & (b != 0.0), 0.0 + b * np.power(a, b - 1.0) * da, 0.0)
        # d/db a^b = a^b ln a: omitted for a constant exponent
        return v, np.where(db != 0.0, d + v * np.log(a) * db, d)
    if op in (OP_MIN, OP_MAX):
        nan = np.isnan(a) | np.isnan(b)
        first = (a <= b) if op == OP_MIN else (a >= b)
        return (np.where(nan, np.nan, np.where(first, a, b)),
                np.where(nan, np.nan, np.where(first, da, db)))
    if op == OP_ATAN2:
        r2 = a * a + b * b
        return np.arctan2(a, b), (_chain(b, da) - _chain(a, db)) / r2
    raise AssertionError(f"opcode {op} is not binary")  # _decode admits no other


# ---------------------------------------------------------------------- interpreter
_Code = tuple[tuple[int, float], ...]


@functools.lru_cache(maxsize=1024)
def _decode_bytes(raw: bytes) -> _Code | None:
    """The (opcode, operand) pairs of a well-formed program's bytes, or None if malformed."""
    values = np.frombuffer(raw, dtype=np.float64).tolist()
    if len(values) % 2:
        return None
    code: list[tuple[int, float]] = []
    sp = 0
    for k in range(0, len(values), 2):
        opcode = values[k]
        if not (OP_CONST <= opcode <= OP_ATAN2 and opcode == int(opcode)):  # nan fails too
            return None
        op = int(opcode)
        if op in (OP_CONST, OP_T):
            if sp >= MAX_STACK:
                return None
            sp += 1
        elif op in _BINARY:
            if sp < 2:
                return None
            sp -= 1
        elif sp < 1:  # unary
            return None
        code.append((op, values[k + 1]))
    return tuple(code) if sp == 1 else None


def _decode(program: ArrayLike) -> _Code | None:
    """Check a program once: its (opcode, operand) pairs, or None if it is malformed."""
    array = np.ascontiguousarray(program, dtype=np.float64)
    if array.ndim != 1:
        raise ValueError(f"program must be a 1-D array of (opcode, operand) pairs, got shape {array.shape}")
    return _decode_bytes(array.tobytes())


def _run(code: _Code, t: _Array) -> _Array:
    """Values of a checked program at the 1-D contiguous times ``t`` (``t`` itself for the
    program ``t``: the caller copies the result out)."""
    stack: list[_Array] = []
    for op, operand in code:
        if op == OP_CONST:
            stack.append(np.full(t.shape, operand))
        elif op == OP_T:
            stack.append(t)
        elif op in _BINARY:
            b = stack.pop()
            stack.append(_BINARY[op](stack.pop(), b))
        else:
            stack.append(_UNARY[op](stack.pop()))
    return stack[0]


def _run_dual(code: _Code, t: _Array) -> _Dual:
    """(values, d/dt) of a checked program at the 1-D contiguous times ``t`` (the caller
    copies them out, as for :func:`_run`)."""
    stack: list[_Dual] = []
    for op, operand in code:
        if op == OP_CONST:
            stack.append((np.full(t.shape, operand), np.zeros(t.shape)))
        elif op == OP_T:
            stack.append((t, np.ones(t.shape)))
        elif op in _BINARY:
            b, db = stack.pop()
            a, da = stack.pop()
            stack.append(_dual_binary(op, a, da, b, db))
        else:
            a, da = stack.pop()
            stack.append(_dual_unary(op, a, da))
    return stack[0]


def _times(t: ArrayLike) -> _Array:
    """``t`` [s] as a flat contiguous ``float64`` array."""
    return np.ascontiguousarray(t, dtype=np.float64).reshape(-1)


# ------------------------------------------------------------------------ public API
def evaluate_program_array(program: ArrayLike, t: ArrayLike) -> _Array:
    """Evaluate a program at many times at once.

    The program is checked once and run once per block of :data:`BLOCK` times, each
    operation one NumPy call over the block.

    Parameters
    ----------
    program : array_like
        1-D ``float64`` postfix program as produced by :func:`parse_expression`
        (``Expression.program``).
    t : array_like
        Times [s], any shape.

    Returns
    -------
    numpy.ndarray
        A new ``float64`` array of ``t``'s shape: the expression at each time (seconds for
        a delay profile); ``nan`` everywhere for a malformed program.

    Raises
    ------
    ValueError
        If ``program`` is not 1-D.
    """
    code = _decode(program)
    ts = np.asarray(t, dtype=np.float64)
    flat = _times(ts)
    out = np.empty(flat.shape[0], dtype=np.float64)
    if code is None:
        out.fill(np.nan)
    else:
        with np.errstate(all="ignore"):
            for start in range(0, flat.shape[0], BLOCK):
                out[start:start + BLOCK] = _run(code, flat[start:start + BLOCK])
    return out.reshape(ts.shape)


def evaluate_program_with_derivative_array(program: ArrayLike, t: ArrayLike) -> tuple[_Array, _Array]:
    """Evaluate a program and its exact time derivative at many times at once.

    Forward-mode automatic differentiation over arrays; conventions as in
    :func:`evaluate_program_with_derivative`.

    Parameters
    ----------
    program : array_like
        1-D ``float64`` postfix program (``Expression.program``).
    t : array_like
        Times [s], any shape.

    Returns
    -------
    value : numpy.ndarray
        The expression at each time (seconds for a delay profile), of ``t``'s shape.
    derivative : numpy.ndarray
        Its derivative with respect to ``t`` at each time (s/s for a delay profile).
        Both are ``nan`` everywhere for a malformed program.

    Raises
    ------
    ValueError
        If ``program`` is not 1-D.
    """
    code = _decode(program)
    ts = np.asarray(t, dtype=np.float64)
    flat = _times(ts)
    value = np.empty(flat.shape[0], dtype=np.float64)
    slope = np.empty(flat.shape[0], dtype=np.float64)
    if code is None:
        value.fill(np.nan)
        slope.fill(np.nan)
    else:
        with np.errstate(all="ignore"):
            for start in range(0, flat.shape[0], BLOCK):
                block = slice(start, start + BLOCK)
                value[block], slope[block] = _run_dual(code, flat[block])
    return value.reshape(ts.shape), slope.reshape(ts.shape)


def evaluate_program(program: ArrayLike, t: float) -> float:
    """Evaluate a program at one time.

    The same computation as :func:`evaluate_program_array` on a one-element array, so the
    scalar and the array results agree to the last bit.

    Parameters
    ----------
    program : array_like
        1-D ``float64`` postfix program as produced by :func:`parse_expression`
        (``Expression.program``).
    t : float
        Time [s].

    Returns
    -------
    float
        The expression's value at ``t`` (seconds for a delay profile). A malformed program
        (see the module docstring) yields ``nan``; nothing is read out of bounds.
    """
    return float(evaluate_program_array(program, np.array([float(t)]))[0])


def evaluate_program_with_derivative(program: ArrayLike, t: float) -> tuple[float, float]:
    """Evaluate a program and its exact time derivative at one time.

    Forward-mode automatic differentiation: every stack slot carries a dual number
    ``(value, d/dt)``. Conventions: ``d|x|/dx = sign(x)`` (0 at 0); ``min``/``max`` take
    the derivative of the selected argument (the first one on ties; ``nan`` with a ``nan``
    argument); ``a**b`` uses ``b a**(b-1) a' + a**b ln(a) b'`` with each term omitted when
    its input is constant, so ``(t-1)**2`` at ``t = 1`` gives 0. An input whose derivative is
    exactly 0 contributes exactly 0 (no ``0*inf``). The same computation as
    :func:`evaluate_program_with_derivative_array` on a one-element array.

    Parameters
    ----------
    program : array_like
        1-D ``float64`` postfix program (``Expression.program``).
    t : float
        Time [s].

    Returns
    -------
    value : float
        The expression at ``t`` (seconds for a delay profile).
    derivative : float
        Its derivative with respect to ``t`` (dimensionless for a delay profile, s/s).
        Both are ``nan`` for a malformed program.
    """
    value, slope = evaluate_program_with_derivative_array(program, np.array([float(t)]))
    return float(value[0]), float(slope[0])
