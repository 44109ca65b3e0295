"""Safe math expressions of time ``t`` for user-written delay profiles.

Scenario files describe time-varying delays with short formulas such as
``expr = "0.05 + 0.05*abs(sin(0.7*t))"`` (``t`` and the result in seconds). Such
text is never handed to ``eval``/``exec``/``compile`` or to Python's ``ast``: a
small hand-written tokenizer and recursive-descent parser accept a whitelisted
grammar and compile it to a flat postfix program, which a numba-compiled stack
machine evaluates without any Python per evaluation.

Grammar (Python precedence; ``^`` and ``**`` are both power)::

    expr    := term (('+' | '-') term)*
    term    := unary (('*' | '/') unary)*
    unary   := ('+' | '-') unary | power
    power   := primary (('^' | '**') unary)?        # right-associative
    primary := NUMBER | 't' | 'pi' | 'e' | '(' expr ')'
             | FUNC '(' expr (',' expr)* ')'

so ``-t**2 == -(t**2)``, ``2^3^2 == 512`` and ``2**-t`` is allowed. Functions:
``sin cos tan asin acos atan sinh cosh tanh exp log sqrt abs`` (one argument),
``min max atan2 pow`` (two arguments). Everything else raises
:class:`ExpressionError` naming the offending token and its 0-based character
position.

Program encoding (relied upon by the simulation kernel): a read-only 1-D
``float64`` array of pairs ``[opcode0, operand0, opcode1, operand1, ...]``; the
operand is the pushed value for ``OP_CONST`` and ``0.0`` otherwise. Binary
operators pop ``b`` (top) then ``a`` and push ``a op b``; ``OP_ATAN2`` pushes
``atan2(a, b)``. Subexpressions that do not involve ``t`` are folded to a single
``OP_CONST`` using the compiled evaluator itself, so folded and unfolded
programs have identical semantics. Evaluation follows IEEE/numpy conventions:
domain errors give ``nan``, division by zero gives ``inf``/``nan``, and no
exception is ever raised inside the compiled code.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from bilateral.jit import njit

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
MAX_LENGTH = 1000
"""Maximum length of an expression's source text, in characters."""
MAX_NESTING = 64
"""Maximum nesting of parentheses, function calls, unary signs and exponents."""

_UNARY_FUNCTIONS = {
    "sin": OP_SIN,
    "cos": OP_COS,
    "tan": OP_TAN,
    "asin": OP_ASIN,
    "acos": OP_ACOS,
    "atan": OP_ATAN,
    "sinh": OP_SINH,
    "cosh": OP_COSH,
    "tanh": OP_TANH,
    "exp": OP_EXP,
    "log": OP_LOG,
    "sqrt": OP_SQRT,
    "abs": OP_ABS,
}
_BINARY_FUNCTIONS = {"min": OP_MIN, "max": OP_MAX, "atan2": OP_ATAN2, "pow": OP_POW}
_FUNCTIONS = {**_UNARY_FUNCTIONS, **_BINARY_FUNCTIONS}
_CONSTANTS = {"pi": np.pi, "e": np.e}
_ALLOWED = "t, pi, e and functions " + ", ".join(_FUNCTIONS)


class ExpressionError(ValueError):
    """A delay-profile expression that is not in the whitelisted grammar.

    Parameters
    ----------
    message : str
        Human-readable description naming the offending token and position.
    position : int or None
        0-based character offset of the offending token in the source text.
    token : str or None
        The offending token's text (``"end of input"`` at the end).
    """

    def __init__(self, message: str, position: int | None = None, token: str | None = None):
        super().__init__(message)
        self.position = position
        self.token = token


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
        if op == OP_CONST or op == OP_T:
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
        if op == OP_CONST or op == OP_T:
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


# ------------------------------------------------------------------------ tokenizer
_NUMBER = re.compile(r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NUMBER_TAIL = re.compile(r"[A-Za-z0-9_.]+")
_WHITESPACE = " \t\r\n"
_OPERATORS = ("**", "+", "-", "*", "/", "^", "(", ")", ",")


@dataclass(frozen=True)
class _Token:
    kind: str  # "num", "t", "const", "func", "op", "end"
    text: str
    pos: int
    value: float = 0.0


def _describe(tok: _Token) -> str:
    return "end of input" if tok.kind == "end" else repr(tok.text)


def _tokenize(source: str) -> list[_Token]:
    tokens: list[_Token] = []
    i, n = 0, len(source)
    while i < n:
        ch = source[i]
        if ch in _WHITESPACE:
            i += 1
            continue
        m = _NUMBER.match(source, i)
        if m:
            end = m.end()
            tail = _NUMBER_TAIL.match(source, end)
            if tail:
                bad = source[i : tail.end()]
                raise ExpressionError(
                    f"malformed number {bad!r} at position {i}; numbers look like "
                    "2, 0.5, .5 or 1e-3, and products need '*' (2*t, not 2t)",
                    i,
                    bad,
                )
            text = source[i:end]
            value = float(text)
            if not np.isfinite(value):
                raise ExpressionError(
                    f"number {text!r} at position {i} overflows double precision", i, text
                )
            tokens.append(_Token("num", text, i, value))
            i = end
            continue
        m = _NAME.match(source, i)
        if m:
            name = m.group()
            if name == "t":
                tokens.append(_Token("t", name, i))
            elif name in _CONSTANTS:
                tokens.append(_Token("const", name, i, _CONSTANTS[name]))
            elif name in _FUNCTIONS:
                tokens.append(_Token("func", name, i))
            else:
                raise ExpressionError(
                    f"unknown name {name!r} at position {i}; allowed: {_ALLOWED}", i, name
                )
            i = m.end()
            continue
        for op in _OPERATORS:
            if source.startswith(op, i):
                tokens.append(_Token("op", op, i))
                i += len(op)
                break
        else:
            raise ExpressionError(
                f"unexpected character {ch!r} at position {i}; allowed are numbers, "
                f"+ - * / ^ ** ( ) , and the names {_ALLOWED}",
                i,
                ch,
            )
    tokens.append(_Token("end", "", n))
    return tokens


# --------------------------------------------------------------------------- parser
# A fragment is a postfix code list of (opcode, operand, source position).
_Fragment = list[tuple[int, float, int]]


def _fold(code: _Fragment) -> float:
    program = np.array([x for op, arg, _ in code for x in (op, arg)], dtype=np.float64)
    return float(evaluate_program(program, 0.0))


def _is_const(frag: _Fragment) -> bool:
    return len(frag) == 1 and frag[0][0] == OP_CONST


def _combine(op: int, pos: int, *operands: _Fragment) -> _Fragment:
    code = [entry for frag in operands for entry in frag] + [(op, 0.0, pos)]
    if all(_is_const(frag) for frag in operands):
        return [(OP_CONST, _fold(code), pos)]
    return code


class _Parser:
    def __init__(self, source: str):
        self.source = source
        self.tokens = _tokenize(source)
        self.index = 0
        self.depth = 0

    # token helpers
    @property
    def tok(self) -> _Token:
        return self.tokens[self.index]

    def _at(self, *ops: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in ops

    def _advance(self) -> _Token:
        tok = self.tok
        self.index += 1
        return tok

    def _error(self, message: str, tok: _Token) -> ExpressionError:
        token = "end of input" if tok.kind == "end" else tok.text
        return ExpressionError(message, tok.pos, token)

    def _enter(self, tok: _Token) -> None:
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise self._error(
                f"expression nested too deeply at {_describe(tok)} at position {tok.pos}; "
                f"maximum nesting depth is {MAX_NESTING}",
                tok,
            )

    def _leave(self) -> None:
        self.depth -= 1

    # grammar
    def parse(self) -> _Fragment:
        if self.tok.kind == "end":
            raise self._error(
                f"empty expression: found end of input at position {self.tok.pos}; "
                "expected a number, t, pi, e, a function call or '('",
                self.tok,
            )
        frag = self._expr()
        if self.tok.kind != "end":
            raise self._error(
                f"unexpected {_describe(self.tok)} at position {self.tok.pos}; "
                "expected an operator or end of input",
                self.tok,
            )
        return frag

    def _expr(self) -> _Fragment:
        frag = self._term()
        while self._at("+", "-"):
            tok = self._advance()
            rhs = self._term()
            frag = _combine(OP_ADD if tok.text == "+" else OP_SUB, tok.pos, frag, rhs)
        return frag

    def _term(self) -> _Fragment:
        frag = self._unary()
        while self._at("*", "/"):
            tok = self._advance()
            rhs = self._unary()
            frag = _combine(OP_MUL if tok.text == "*" else OP_DIV, tok.pos, frag, rhs)
        return frag

    def _unary(self) -> _Fragment:
        if self._at("+", "-"):
            tok = self._advance()
            self._enter(tok)
            operand = self._unary()
            self._leave()
            return operand if tok.text == "+" else _combine(OP_NEG, tok.pos, operand)
        return self._power()

    def _power(self) -> _Fragment:
        base = self._primary()
        if self._at("^", "**"):
            tok = self._advance()
            self._enter(tok)
            exponent = self._unary()
            self._leave()
            return _combine(OP_POW, tok.pos, base, exponent)
        return base

    def _primary(self) -> _Fragment:
        tok = self.tok
        if tok.kind == "num" or tok.kind == "const":
            self._advance()
            return [(OP_CONST, tok.value, tok.pos)]
        if tok.kind == "t":
            self._advance()
            return [(OP_T, 0.0, tok.pos)]
        if tok.kind == "func":
            return self._call()
        if self._at("("):
            self._advance()
            self._enter(tok)
            frag = self._expr()
            self._close(tok)
            self._leave()
            return frag
        raise self._error(
            f"unexpected {_describe(tok)} at position {tok.pos}; "
            "expected a number, t, pi, e, a function call or '('",
            tok,
        )

    def _close(self, opener: _Token) -> None:
        if not self._at(")"):
            raise self._error(
                f"expected ')' to close {opener.text!r} at position {opener.pos}, "
                f"found {_describe(self.tok)} at position {self.tok.pos}",
                self.tok,
            )
        self._advance()

    def _call(self) -> _Fragment:
        name = self._advance()
        if not self._at("("):
            raise self._error(
                f"function {name.text!r} at position {name.pos} must be followed by '(', "
                f"found {_describe(self.tok)} at position {self.tok.pos}",
                self.tok,
            )
        paren = self._advance()
        self._enter(paren)
        args: list[_Fragment] = []
        if not self._at(")"):
            args.append(self._expr())
            while self._at(","):
                self._advance()
                args.append(self._expr())
        self._close(paren)
        self._leave()
        arity = 1 if name.text in _UNARY_FUNCTIONS else 2
        if len(args) != arity:
            plural = "argument" if arity == 1 else "arguments"
            raise self._error(
                f"function {name.text!r} at position {name.pos} takes {arity} {plural}, "
                f"got {len(args)}",
                name,
            )
        return _combine(_FUNCTIONS[name.text], name.pos, *args)


def _check_program(program: np.ndarray, positions: list[int] | None = None) -> int:
    """Validate a program's structure and return its maximum stack depth."""
    if program.ndim != 1 or program.shape[0] % 2 or program.shape[0] == 0:
        raise ExpressionError("program must be a non-empty 1-D array of (opcode, operand) pairs")
    sp = depth = 0
    for k in range(program.shape[0] // 2):
        code = program[2 * k]
        if not (np.isfinite(code) and code == int(code) and OP_CONST <= code <= OP_ATAN2):
            raise ExpressionError(f"unknown opcode {float(code)!r} at program entry {k}")
        op = int(code)
        needed = 0 if op in (OP_CONST, OP_T) else (1 if OP_NEG <= op <= OP_ABS else 2)
        if sp < needed:
            raise ExpressionError(f"stack underflow at program entry {k}")
        sp += 1 - needed
        if sp > MAX_STACK:
            where = f"position {positions[k]}" if positions else f"program entry {k}"
            raise ExpressionError(
                f"expression needs an evaluation stack deeper than MAX_STACK = {MAX_STACK} "
                f"(exceeded at {where}); simplify it or reduce nesting",
                positions[k] if positions else None,
            )
        depth = max(depth, sp)
    if sp != 1:
        raise ExpressionError(f"program leaves {sp} values on the stack instead of 1")
    return depth


# ------------------------------------------------------------------------ public API
@dataclass(frozen=True, eq=False)
class Expression:
    """A compiled expression of time ``t`` [s].

    Parameters
    ----------
    source : str
        The expression text.
    program : numpy.ndarray
        Postfix program (see module docstring); stored as a read-only
        ``float64`` copy after validation.

    Notes
    -----
    Construct with :func:`parse_expression`. Instances compare equal when
    source and program are equal, are hashable and picklable.
    """

    source: str
    program: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.source, str):
            raise TypeError(f"source must be str, got {type(self.source).__name__}")
        program = np.array(self.program, dtype=np.float64, copy=True)
        _check_program(program)
        program.flags.writeable = False
        object.__setattr__(self, "program", program)

    @property
    def stack_depth(self) -> int:
        """Maximum evaluation stack depth of the program (<= ``MAX_STACK``)."""
        return _check_program(self.program)

    @property
    def is_constant(self) -> bool:
        """True when the expression does not depend on ``t`` (folded to one constant)."""
        return bool(self.program.shape[0] == 2 and self.program[0] == OP_CONST)

    def __call__(self, t: float | np.ndarray) -> float | np.ndarray:
        """Evaluate at time(s) ``t``.

        Parameters
        ----------
        t : float or array_like
            Time(s) [s].

        Returns
        -------
        float or numpy.ndarray
            Value(s) (seconds for a delay profile): a float for scalar ``t``,
            otherwise a ``float64`` array of ``t``'s shape.
        """
        ts = np.asarray(t, dtype=np.float64)
        if ts.ndim == 0:
            return float(evaluate_program(self.program, float(ts)))
        flat = np.ascontiguousarray(ts).reshape(-1)
        out = np.empty(flat.shape[0], dtype=np.float64)
        _evaluate_many(self.program, flat, out)
        return out.reshape(ts.shape)

    def derivative(self, t: float | np.ndarray) -> float | np.ndarray:
        """Exact time derivative at time(s) ``t`` (forward-mode dual numbers).

        Parameters
        ----------
        t : float or array_like
            Time(s) [s].

        Returns
        -------
        float or numpy.ndarray
            ``d expr / dt`` (s/s for a delay profile): a float for scalar ``t``,
            otherwise a ``float64`` array of ``t``'s shape. See
            :func:`evaluate_program_with_derivative` for the conventions at
            kinks (``abs``, ``min``, ``max``).
        """
        ts = np.asarray(t, dtype=np.float64)
        if ts.ndim == 0:
            return float(evaluate_program_with_derivative(self.program, float(ts))[1])
        flat = np.ascontiguousarray(ts).reshape(-1)
        out = np.empty(flat.shape[0], dtype=np.float64)
        _derivative_many(self.program, flat, out)
        return out.reshape(ts.shape)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Expression):
            return NotImplemented
        return self.source == other.source and np.array_equal(
            self.program, other.program, equal_nan=True
        )

    def __hash__(self) -> int:
        return hash((self.source, self.program.tobytes()))

    def __reduce__(self):
        return (Expression, (self.source, np.array(self.program)))


def parse_expression(source: str) -> Expression:
    """Parse and compile a delay-profile expression of time ``t``.

    Parameters
    ----------
    source : str
        Expression text, at most ``MAX_LENGTH`` (1000) characters, in the
        grammar of the module docstring, e.g. ``"0.05 + 0.05*abs(sin(0.7*t))"``
        with ``t`` in seconds.

    Returns
    -------
    Expression
        The compiled expression; ``t``-free subexpressions are constant-folded.

    Raises
    ------
    ExpressionError
        For anything outside the grammar (unknown names, ``.``, ``[``, quotes,
        wrong arity, unbalanced parentheses, trailing tokens, empty input, text
        longer than ``MAX_LENGTH``, nesting deeper than ``MAX_NESTING``, a stack
        deeper than ``MAX_STACK``). The message names the offending token and
        its 0-based character position; ``.position`` and ``.token`` hold them.
    TypeError
        If ``source`` is not a ``str``.
    """
    if not isinstance(source, str):
        raise TypeError(f"expression must be a str, got {type(source).__name__}")
    if len(source) > MAX_LENGTH:
        raise ExpressionError(
            f"expression too long: {len(source)} characters, maximum is {MAX_LENGTH} "
            f"(text from position {MAX_LENGTH} on, starting {source[MAX_LENGTH:][:10]!r}, "
            "is over the limit)",
            MAX_LENGTH,
            source[MAX_LENGTH:][:10],
        )
    code = _Parser(source).parse()
    program = np.array([x for op, arg, _ in code for x in (op, arg)], dtype=np.float64)
    _check_program(program, [pos for _, _, pos in code])
    return Expression(source, program)
