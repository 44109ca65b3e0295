"""The front end of delay-profile expressions: text of time ``t`` to a postfix program.

Scenario files describe time-varying delays with short formulas such as
``expr = "0.05 + 0.05*abs(sin(0.7*t))"`` (``t`` and the result in seconds). The text is
read by Python's own parser (:func:`ast.parse`, which builds a syntax tree and never runs
anything) and the tree is walked against a whitelist; nothing is handed to
``eval``/``exec`` or compiled to code. The accepted language (Python precedence)::

    expr := NUMBER | 't' | 'pi' | 'e' | '(' expr ')' | ('+' | '-') expr
          | expr ('+' | '-' | '*' | '/' | '^' | '**') expr | FUNC '(' expr (',' expr)* ')'

``^`` is power, written ``**`` before parsing, so it has exactly the precedence and
right-associativity of ``**``: ``-t**2 == -(t**2)``, ``2^3^2 == 512``, ``2^-1 == 0.5``.
Numbers look like ``2``, ``0.5``, ``.5``, ``1e-3``. Functions: ``sin cos tan asin acos atan
sinh cosh tanh exp log sqrt abs`` (one argument), ``min max atan2 pow`` (two), positional.
Everything else (other names, attributes, subscripts, strings, comparisons, keywords,
comprehensions, lambdas, comments, ...) raises :class:`ExpressionError` naming the
offending construct and its 0-based character position, as do text longer than
``MAX_LENGTH``, nesting deeper than ``MAX_NESTING`` and programs needing a stack deeper
than ``MAX_STACK``.

The program (format in :mod:`bilateral.model.expression`) is evaluated by the vectorised NumPy
stack machine there (the simulation's per-step evaluator is the compiled core's).
Subexpressions that do not involve ``t`` are folded to a single ``OP_CONST`` using that
NumPy evaluator itself, so folded and unfolded programs agree under it.
"""

from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass

import numpy as np

from bilateral.model.expression import (
    MAX_STACK,
    OP_ABS,
    OP_ACOS,
    OP_ADD,
    OP_ASIN,
    OP_ATAN,
    OP_ATAN2,
    OP_CONST,
    OP_COS,
    OP_COSH,
    OP_DIV,
    OP_EXP,
    OP_LOG,
    OP_MAX,
    OP_MIN,
    OP_MUL,
    OP_NEG,
    OP_POW,
    OP_SIN,
    OP_SINH,
    OP_SQRT,
    OP_SUB,
    OP_T,
    OP_TAN,
    OP_TANH,
    evaluate_program,
    evaluate_program_array,
    evaluate_program_with_derivative_array,
)

__all__ = ["MAX_LENGTH", "MAX_NESTING", "MAX_STACK", "Expression", "ExpressionError", "parse_expression"]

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
_EXPECTED = "expected numbers, t, pi, e, + - * / ^ ** ( ) and calls of " + ", ".join(_FUNCTIONS)
_BINARY_OPS = {ast.Add: OP_ADD, ast.Sub: OP_SUB, ast.Mult: OP_MUL, ast.Div: OP_DIV, ast.Pow: OP_POW}
_SYMBOLS = {ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.LShift: "<<", ast.RShift: ">>",
            ast.BitOr: "|", ast.BitAnd: "&", ast.BitXor: "^", ast.Not: "not", ast.Invert: "~"}
_CONSTRUCTS = {"Attribute": "attribute access", "Subscript": "subscript", "Compare": "comparison",
               "BoolOp": "boolean operator", "IfExp": "conditional expression", "Lambda": "lambda",
               "Tuple": "tuple", "List": "list", "Set": "set", "Dict": "dict", "Starred": "unpacking",
               "ListComp": "comprehension", "SetComp": "comprehension", "DictComp": "comprehension",
               "GeneratorExp": "comprehension", "NamedExpr": "assignment", "JoinedStr": "f-string",
               "Await": "await", "Yield": "yield", "YieldFrom": "yield", "Slice": "slice"}
# One lexical pass before ast.parse: numbers (as the scenario language writes them),
# characters the language never uses (Python would read '#' as a comment, '\' as a line
# continuation; non-ASCII would be NFKC-normalised into names), and parentheses.
_LEXICAL = re.compile(r"(?P<num>(?<![\w.])(?:[0-9]|\.[0-9])(?:[eE][+-]|[\w.])*)"
                      r"|(?P<bad>[^\x20-\x7e\t\r\n]|[#\\])|(?P<open>\()|(?P<close>\))")
_NUMBER = re.compile(r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


class ExpressionError(ValueError):
    """A delay-profile expression that is not in the whitelisted language.

    Parameters
    ----------
    message : str
        Human-readable description naming the offending construct and position.
    position : int or None
        0-based character offset of the offending construct in the source text.
    token : str or None
        The offending construct's text (``"end of input"`` at the end).
    """

    def __init__(self, message: str, position: int | None = None, token: str | None = None):
        super().__init__(message)
        self.position = position
        self.token = token


def _excerpt(text: str) -> str:
    return text if len(text) <= 40 else text[:37] + "..."


def _lexical_pass(source: str) -> list[tuple[int, int]]:
    """Check numbers, characters and parentheses; return the (open, close) positions of
    every pair of parentheses."""
    opened: list[int] = []
    pairs: list[tuple[int, int]] = []
    for m in _LEXICAL.finditer(source):
        i, text = m.start(), m.group()
        if m.lastgroup == "num":
            if not _NUMBER.fullmatch(text):
                raise ExpressionError(f"malformed number {text!r} at position {i}; numbers look like 2, 0.5, "
                                      ".5 or 1e-3, and products need '*' (2*t, not 2t)", i, text)
            if not math.isfinite(float(text)):
                raise ExpressionError(f"number {text!r} at position {i} overflows double precision", i, text)
        elif m.lastgroup == "bad":
            raise ExpressionError(f"unexpected character {text!r} at position {i}; {_EXPECTED}", i, text)
        elif m.lastgroup == "open":
            opened.append(i)
            if len(opened) > MAX_NESTING:
                raise ExpressionError(f"expression nested too deeply at '(' at position {i}; maximum nesting "
                                      f"depth is {MAX_NESTING}", i, "(")
        elif not opened:
            raise ExpressionError(f"unexpected ')' at position {i}: no '(' to close", i, ")")
        else:
            pairs.append((opened.pop(), i))
    if opened:
        raise ExpressionError(f"expected ')' to close '(' at position {opened[-1]}, found end of input at "
                              f"position {len(source)}", len(source), "end of input")
    return pairs


class _Text:
    """The source, the text given to ast.parse (``^`` written ``**``, blanks as spaces,
    leading blanks removed) and each of its characters' position in the source."""

    def __init__(self, source: str):
        self.source, code, origin = source, [], []
        for i, ch in enumerate(source):
            code.append("**" if ch == "^" else " " if ch in "\t\r\n" else ch)
            origin.extend([i] * len(code[-1]))
        self.code = "".join(code).lstrip(" ")
        self.origin = [*origin[len(origin) - len(self.code):], len(source)]

    def span(self, node: ast.expr | ast.keyword) -> tuple[int, int]:
        """Source positions of a node's first character and just past its last."""
        return self.origin[node.col_offset], self.origin[(node.end_col_offset or 1) - 1] + 1

    def operator(self, node: ast.BinOp) -> int:
        """Source position of a binary operator: first character after the left operand
        that is neither a blank nor a closing parenthesis."""
        i = node.left.end_col_offset or 0
        while self.code[i] in " )":
            i += 1
        return self.origin[i]

    def error(self, what: str, node: ast.expr | ast.keyword, rest: str = f" is not allowed; {_EXPECTED}",
              pos: int | None = None, token: str | None = None) -> ExpressionError:
        """``"<what> '<the node's text>' at position <its column><rest>"``."""
        start, end = self.span(node)
        pos = start if pos is None else pos
        token = _excerpt(self.source[start:end]) if token is None else token
        return ExpressionError(f"{what} {token!r} at position {pos}{rest}", pos, token)


# A fragment is a postfix code list of (opcode, operand, source position).
_Fragment = list[tuple[int, float, int]]


def _combine(op: int, pos: int, *operands: _Fragment) -> _Fragment:
    code = [entry for frag in operands for entry in frag] + [(op, 0.0, pos)]
    if all(len(frag) == 1 and frag[0][0] == OP_CONST for frag in operands):
        program = np.array([x for op, arg, _ in code for x in (op, arg)], dtype=np.float64)
        return [(OP_CONST, float(evaluate_program(program, 0.0)), pos)]
    return code


def _check_nesting(tree: ast.Expression, text: _Text, pairs: list[tuple[int, int]]) -> None:
    """Parentheses (also a call's), unary signs and exponents each open a level over their
    source span; refuse the first one that opens level ``MAX_NESTING + 1``."""
    levels = list(pairs)
    for node in ast.walk(tree):
        if isinstance(node, ast.UnaryOp):
            levels.append(text.span(node))
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            levels.append((text.operator(node), text.span(node)[1]))
    depth = 0
    for pos, step in sorted([(a, 1) for a, _ in levels] + [(b, -1) for _, b in levels]):
        depth += step
        if depth > MAX_NESTING:
            token = "**" if text.source.startswith("**", pos) else text.source[pos]
            raise ExpressionError(f"expression nested too deeply at {token!r} at position {pos}; maximum "
                                  f"nesting depth is {MAX_NESTING}", pos, token)


_Operation = int | None | ExpressionError


def _step(node: ast.expr, text: _Text) -> tuple[_Fragment | None, _Operation, int, list[ast.expr]]:
    """Check one node against the whitelist: (its code if a leaf, else None; its opcode,
    None for a unary plus, or the error to raise once its leftmost part is checked, so the
    first offence in reading order is the one reported; its position; its operands)."""
    pos = text.span(node)[0]
    if isinstance(node, ast.Constant) and (node.value is None or isinstance(node.value, bool)):
        raise text.error("unknown name", node, f"; allowed: {_ALLOWED}")  # True, False, None
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
        return [(OP_CONST, float(node.value), pos)], None, pos, []
    if isinstance(node, ast.Name) and (node.id == "t" or node.id in _CONSTANTS):
        return [(OP_T, 0.0, pos) if node.id == "t" else (OP_CONST, _CONSTANTS[node.id], pos)], None, pos, []
    if isinstance(node, ast.Name) and node.id in _FUNCTIONS:
        raise text.error("function", node, f" must be called, as {node.id}(...)")
    if isinstance(node, ast.Name):
        raise text.error("unknown name", node, f"; allowed: {_ALLOWED}")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.UAdd | ast.USub):
        return None, OP_NEG if isinstance(node.op, ast.USub) else None, pos, [node.operand]
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY_OPS:
        return None, _BINARY_OPS[type(node.op)], text.operator(node), [node.left, node.right]
    name = node.func.id if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) else None
    if isinstance(node, ast.Call) and name in _FUNCTIONS:
        if node.keywords:
            raise text.error("keyword argument", node.keywords[0], " is not allowed; arguments are positional")
        arity = 1 if name in _UNARY_FUNCTIONS else 2
        if len(node.args) != arity:
            raise text.error("function", node.func, f" takes {arity} argument{'s' * (arity > 1)}, got "
                             f"{len(node.args)}")
        if "," in text.code[node.args[-1].end_col_offset:node.end_col_offset]:
            raise text.error("trailing comma in", node, " is not allowed")
        return None, _FUNCTIONS[name], pos, node.args
    if isinstance(node, ast.BinOp | ast.UnaryOp):
        where = text.operator(node) if isinstance(node, ast.BinOp) else pos
        error = text.error("operator", node, " is not allowed; expected + - * / ^ or **", where,
                           _SYMBOLS[type(node.op)])
    elif isinstance(node, ast.Call) and name is not None and name != "t" and name not in _CONSTANTS:
        raise text.error("unknown name", node.func, f"; allowed: {_ALLOWED}")
    elif isinstance(node, ast.Call):
        error = text.error("call of", node.func, f" is not allowed; {_EXPECTED}")
    elif isinstance(node, ast.Constant):
        error = text.error("string" if isinstance(node.value, str | bytes) else "constant", node)
    else:
        error = text.error(_CONSTRUCTS.get(type(node).__name__, "construct"), node)
    first = [c for c in ast.iter_child_nodes(node) if isinstance(c, ast.expr) and c.col_offset == node.col_offset]
    if not first:
        raise error
    return None, error, pos, first[:1]


def _compile(source: str) -> _Fragment:
    """Checks, parse, whitelist walk (an explicit stack, so long sums need no recursion)."""
    if not source.strip():
        raise ExpressionError(f"empty expression: found end of input at position {len(source)}; {_EXPECTED}",
                              len(source), "end of input")
    pairs = _lexical_pass(source)
    text = _Text(source)
    try:
        tree = ast.parse(text.code, mode="eval")
    except SyntaxError as exc:
        col = (exc.offset or 0) - 1 if exc.lineno == 1 else -1
        if not 0 <= col < len(text.code):
            raise ExpressionError(f"unexpected end of input at position {len(source)} ({exc.msg}); "
                                  f"{_EXPECTED}", len(source), "end of input") from None
        pos = text.origin[col]  # report the whole word (name, number) the parser stopped in
        word = next((m for m in re.finditer(r"\w+", source) if m.start() <= pos < m.end()), None)
        start, token = (word.start(), word.group()) if word else (pos, source[pos])
        raise ExpressionError(f"unexpected {token!r} at position {start} ({exc.msg}); {_EXPECTED}",
                              start, token) from None
    except (RecursionError, MemoryError):
        raise ExpressionError("expression too deeply nested to parse here (the parser ran out of stack); "
                              f"maximum nesting depth is {MAX_NESTING}") from None
    _check_nesting(tree, text, pairs)
    frags: list[_Fragment] = []
    todo: list[ast.expr | tuple[_Operation, int, int]] = [tree.body]
    while todo:
        item = todo.pop()
        if isinstance(item, tuple):  # every operand is compiled: apply the operation
            op, pos, n = item
            if isinstance(op, ExpressionError):
                raise op
            compiled = frags[len(frags) - n:]
            del frags[len(frags) - n:]
            frags.append(compiled[0] if op is None else _combine(op, pos, *compiled))
            continue
        leaf, op, pos, operands = _step(item, text)
        if leaf is not None:
            frags.append(leaf)
        else:
            todo.append((op, pos, len(operands)))
            todo.extend(reversed(operands))
    return frags[0]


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
        values = evaluate_program_array(self.program, ts)  # one program pass over all of ts
        return float(values) if ts.ndim == 0 else values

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
            :func:`~bilateral.model.expression.evaluate_program_with_derivative` for the
            conventions at kinks (``abs``, ``min``, ``max``).
        """
        ts = np.asarray(t, dtype=np.float64)
        slopes = evaluate_program_with_derivative_array(self.program, ts)[1]
        return float(slopes) if ts.ndim == 0 else slopes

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
        language of the module docstring, e.g. ``"0.05 + 0.05*abs(sin(0.7*t))"``
        with ``t`` in seconds.

    Returns
    -------
    Expression
        The compiled expression; ``t``-free subexpressions are constant-folded.

    Raises
    ------
    ExpressionError
        For anything outside the language (unknown names, attributes, subscripts,
        strings, wrong arity, unbalanced parentheses, empty input, text longer than
        ``MAX_LENGTH``, nesting deeper than ``MAX_NESTING``, a stack deeper than
        ``MAX_STACK``). The message names the offending construct and its 0-based
        character position; ``.position`` and ``.token`` hold them.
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
    code = _compile(source)
    program = np.array([x for op, arg, _ in code for x in (op, arg)], dtype=np.float64)
    _check_program(program, [pos for _, _, pos in code])
    return Expression(source, program)
