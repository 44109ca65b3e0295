"""The scenario file's fields, declared once.

Every table of a scenario file (the top level, ``[solver]``, ``[local]``/``[remote]``,
``[channel]`` and its two delay profiles, ``[controller]``, ``[subtask]``, ``[operator]`` and
its force profiles, ``[environment]``) is declared here as a :class:`TableSchema`: its kinds
(``kind = "random"``, ``model = "urdf"``), and for each kind its :class:`Field` s, each with a
typed value (:class:`Number`, :class:`Vector`, :class:`PerItem`, :class:`Points`, ...) that
knows its range, its unit and its length, a default, a one-line meaning and the attribute of
the resolved object it fills. That one declaration drives

* **parsing** (:func:`parse`): unknown keys with a did-you-mean hint, missing keys, types,
  ranges, lengths, defaults and the cross-field checks, every error naming the field path,
  the value and what was expected (``remote.link_masses[1] = -0.3: expected a number > 0
  (kg)``);
* **write-back** (:func:`dump`): the resolved object as a TOML-ready table that parses back to
  the same object;
* **the sweep's override rules** (:func:`kinds`, :func:`kind_keys`, :func:`switch_kind`):
  which keys a kind takes, and which of them carry over when ``kind`` changes;
* **the listing** of ``bilateral list`` (:func:`describe`, :func:`listing_text`).

Mechanism: typed field declarations walked by one generic validator, rather than msgspec
Structs or attrs classes converted by cattrs, because

* the resolved classes stay what every module and test uses: frozen dataclasses
  (:class:`bilateral.config.scenario.Scenario`, ``RobotSpec``, ..., and the delay and force profiles of
  :mod:`bilateral.model.channel` / :mod:`bilateral.model.forces`, which carry the physics and the kernel
  encoding), on which ``dataclasses.replace`` works; a ``msgspec.Struct`` or an attrs class
  would replace them or duplicate them;
* most rules depend on context a type annotation cannot state: a list has one entry per
  joint of *this* robot (read from its ``link_lengths`` or from its URDF), per task axis of
  the robots, a random delay's seed defaults to the scenario's, an expression delay must stay
  ``>= 0`` over ``duration``; with msgspec or cattrs these would be a second pass repeating
  the field knowledge;
* the messages keep the house style (path, value, expectation, unit) instead of remapping
  ``Expected `float` >= 0.0 - at `$.remote.link_masses[1]``` after the fact;
* it needs no dependency.

Nothing in a scenario file executes code: an expression delay is a string checked by the
whitelisted parser of :mod:`bilateral.model.expression`. Units are SI; each field's unit is part of
its type.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

from bilateral.config import specs
from bilateral.errors import ScenarioError
from bilateral.model import channel as ch
from bilateral.model import forces as fo
from bilateral.model import network as netem
from bilateral.model.expression_parser import ExpressionError, parse_expression
from bilateral.model.shaping import LINEAR

__all__ = [
    "SOLVER_METHODS",
    "TASK_AXES",
    "Context",
    "Field",
    "Kind",
    "ScenarioError",
    "TableSchema",
    "default_method",
    "describe",
    "dump",
    "kind_key",
    "kind_keys",
    "kinds",
    "listing_text",
    "parse",
    "switch_kind",
    "table_at",
]

TASK_AXES = ("x", "y", "z")


# ----------------------------------------------------------------------------- primitive checks
def fail(path: str, value: Any, expected: str) -> NoReturn:
    """Raise the house-style error ``path = value: expected ...``."""
    raise ScenarioError(f"{path} = {value!r}: expected {expected}")


def join(path: str, key: str) -> str:
    """The dotted path of ``key`` inside the table at ``path`` (``""``: the top level)."""
    return f"{path}.{key}" if path else key


def check_keys(raw: Any, path: str, allowed: set[str], required: set[str] | frozenset[str] = frozenset()) -> dict:
    """``raw`` as a table with only ``allowed`` keys (a did-you-mean hint for a misspelt one) and
    every ``required`` key."""
    where = path or "scenario"
    if not isinstance(raw, dict):
        fail(where, raw, "a table")
    unknown = sorted(set(raw) - allowed, key=str)
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), sorted(allowed), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ScenarioError(f"{where}: unknown key {unknown[0]!r}{hint}; allowed keys: {', '.join(sorted(allowed))}")
    missing = sorted(required - set(raw))
    if missing:
        raise ScenarioError(f"{where}: missing required key {missing[0]!r}")
    return raw


def number(raw: Any, path: str, *, lo: float | None = None, lo_open: bool = False,
           hi: float | None = None, unit: str = "") -> float:
    """A finite real number (a TOML integer or float, not a boolean) in the range given."""
    u = f" ({unit})" if unit else ""
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        fail(path, raw, f"a number{u}")
    try:
        v = float(raw)
    except OverflowError:
        fail(path, raw, f"a finite number{u}")
    if not math.isfinite(v):
        fail(path, raw, f"a finite number{u}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        fail(path, raw, f"a number {'>' if lo_open else '>='} {lo:g}{u}")
    if hi is not None and v > hi:
        fail(path, raw, f"a number <= {hi:g}{u}")
    return v


def integer(raw: Any, path: str, *, lo: int = 0, hi: int = 2**63 - 1) -> int:
    """A TOML integer in ``[lo, hi]``."""
    if isinstance(raw, bool) or not isinstance(raw, int) or not lo <= raw <= hi:
        # repr: a string's control characters shown escaped (a raw \x1e breaks the message's line)
        shown = (repr(raw) if not isinstance(raw, int) or isinstance(raw, bool) or abs(raw) < 10**30
                 else f"<an integer of {len(str(abs(raw)))} digits>")
        raise ScenarioError(f"{path} = {shown}: expected an integer in [{lo}, {hi}]")
    return int(raw)


def string(raw: Any, path: str, choices: tuple[str, ...] | None = None) -> str:
    """A string, one of ``choices`` if given (with a did-you-mean hint)."""
    if not isinstance(raw, str):
        fail(path, raw, "a string" + (f", one of {', '.join(choices)}" if choices else ""))
    if choices is not None and raw not in choices:
        close = difflib.get_close_matches(raw, choices, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        fail(path, raw, f"one of {', '.join(repr(c) for c in choices)}{hint}")
    return raw


def vector(raw: Any, path: str, length: int | None = None, **kw) -> tuple[float, ...]:
    """A non-empty list of numbers (of ``length`` entries if given), each checked by :func:`number`."""
    if not isinstance(raw, list):
        fail(path, raw, f"a list of {length if length is not None else ''} numbers".replace("  ", " "))
    if length is not None and len(raw) != length:
        fail(path, raw, f"a list of {length} numbers, got {len(raw)}")
    if len(raw) == 0:
        fail(path, raw, "a non-empty list of numbers")
    return tuple(number(v, f"{path}[{i}]", **kw) for i, v in enumerate(raw))


def scalar_or_vector(raw: Any, path: str, length: int, **kw) -> tuple[float, ...]:
    """One number for every entry, or a list of ``length`` numbers."""
    if isinstance(raw, list):
        return vector(raw, path, length, **kw)
    return (number(raw, path, **kw),) * length


def points(raw: Any, path: str, unit_t: str, unit_v: str, *, v_lo: float | None = None) -> tuple:
    """A table ``[[t, value], ...]`` with strictly increasing times."""
    if not isinstance(raw, list) or len(raw) < 1:
        fail(path, raw, "a list of [t, value] pairs")
    pts: list[tuple[float, float]] = []
    for i, p in enumerate(raw):
        if not isinstance(p, list) or len(p) != 2:
            fail(f"{path}[{i}]", p, "a pair [t, value]")
        t = number(p[0], f"{path}[{i}][0]", unit=unit_t)
        v = number(p[1], f"{path}[{i}][1]", lo=v_lo, unit=unit_v)
        if pts and t <= pts[-1][0]:
            fail(f"{path}[{i}][0]", p[0], f"a time > the previous one ({pts[-1][0]:g} s)")
        pts.append((t, v))
    return tuple(pts)


# ----------------------------------------------------------------------------- context
@dataclass
class Context:
    """What a field may depend on beyond its own table: the facts of the scenario read so far.

    ``base_dir`` resolves relative file names (``None``: the working directory); ``seed`` and
    ``duration`` [s] are the scenario's; ``local`` and ``remote`` the resolved robots (their
    joint counts and task axes size the controller, sub-task, operator and wall tables).
    ``method_given`` says whether the file sets ``solver.method`` (if not, the controller's kind
    may choose it: :func:`default_method`); ``controller``, when writing back, is the resolved
    controller (its kind decides whether the method is written)."""

    base_dir: Path | None = None
    seed: int = 0
    duration: float = math.inf
    local: Any = None
    remote: Any = None
    method_given: bool = False
    controller: Any = None

    @property
    def axes(self) -> tuple[str, ...]:
        """The task axes (a planar chain's x, y until the robots are read)."""
        return self.local.task_axes if self.local is not None else TASK_AXES[:2]


@dataclass
class Scope:
    """One table being parsed: its path, the context, the attribute values read so far and
    facts derived from them (``dof``, a URDF robot's chain)."""

    path: str
    ctx: Context
    values: dict[str, Any] = field(default_factory=dict)
    facts: dict[str, Any] = field(default_factory=dict)

    def at(self, key: str) -> str:
        return join(self.path, key)


@dataclass(frozen=True)
class Length:
    """How many entries a list has: ``text`` for the listing, ``of(scope)`` the number."""

    text: str
    of: Callable[[Scope], int]


PER_JOINT = Length("one per joint", lambda s: s.facts["dof"])
PER_LOCAL_JOINT = Length("one per local joint", lambda s: s.ctx.local.dof)
PER_REMOTE_JOINT = Length("one per remote joint", lambda s: s.ctx.remote.dof)
PER_TASK_AXIS = Length("one per task axis", lambda s: len(s.ctx.axes))


def _length(n: int | Length | None, scope: Scope) -> int | None:
    return n.of(scope) if isinstance(n, Length) else n


def _length_text(n: int | Length | None) -> str:
    if n is None:
        return ""
    return f", {n.text}" if isinstance(n, Length) else f", {n} of them"


# ----------------------------------------------------------------------------- value types
class Type:
    """A field's value type: parses a raw TOML value, writes it back, describes itself (its
    SI unit, if any, is its ``unit``)."""

    def parse(self, raw: Any, path: str, scope: Scope) -> Any:
        raise NotImplementedError

    def dump(self, value: Any, ctx: Context) -> Any:
        return value

    def text(self) -> str:
        raise NotImplementedError


def _range_text(lo: float | None, lo_open: bool, hi: float | None) -> str:
    if lo is not None and hi is not None:
        return f" in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
    if lo is not None:
        return f" {'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f" <= {hi:g}"
    return ""


@dataclass(frozen=True)
class Number(Type):
    """A finite real number in ``[lo, hi]`` (``lo`` excluded if ``lo_open``), in ``unit``."""

    lo: float | None = None
    lo_open: bool = False
    hi: float | None = None
    unit: str = ""

    def parse(self, raw, path, scope):
        return number(raw, path, lo=self.lo, lo_open=self.lo_open, hi=self.hi, unit=self.unit)

    def text(self):
        return "number" + _range_text(self.lo, self.lo_open, self.hi)


@dataclass(frozen=True)
class Integer(Type):
    """An integer in ``[lo, hi]``."""

    lo: int = 0
    hi: int = 2**63 - 1

    def parse(self, raw, path, scope):
        return integer(raw, path, lo=self.lo, hi=self.hi)

    def text(self):
        return f"integer >= {self.lo}" if self.hi == 2**63 - 1 else f"integer in [{self.lo}, {self.hi}]"


@dataclass(frozen=True)
class Text(Type):
    """Any string."""

    def parse(self, raw, path, scope):
        return string(raw, path)

    def text(self):
        return "string"


@dataclass(frozen=True)
class Choice(Type):
    """A string among ``options`` (name -> one-line meaning, listed by ``bilateral list``)."""

    options: Mapping[str, str]
    title: str = ""  # the listing's heading for the options, e.g. "shaping functions"

    def parse(self, raw, path, scope):
        return string(raw, path, tuple(self.options))

    def text(self):
        return "one of " + ", ".join(repr(o) for o in self.options)


@dataclass(frozen=True)
class Vector(Type):
    """A list of numbers, each a :class:`Number` with these bounds; ``length`` entries."""

    length: int | Length | None = None
    lo: float | None = None
    lo_open: bool = False
    unit: str = ""

    def parse(self, raw, path, scope):
        return vector(raw, path, _length(self.length, scope), lo=self.lo, lo_open=self.lo_open, unit=self.unit)

    def dump(self, value, ctx):
        return list(value)

    def text(self):
        return f"list of numbers{_range_text(self.lo, self.lo_open, None)}{_length_text(self.length)}"


@dataclass(frozen=True)
class PerItem(Vector):
    """One number for all entries, or a list of ``length`` numbers."""

    def parse(self, raw, path, scope):
        return scalar_or_vector(raw, path, _length(self.length, scope), lo=self.lo, lo_open=self.lo_open,
                                unit=self.unit)

    def text(self):
        return f"number{_range_text(self.lo, self.lo_open, None)}, or a list{_length_text(self.length)}"


@dataclass(frozen=True)
class Matrix(Type):
    """A square matrix (a list of rows) of ``size`` x ``size`` numbers."""

    size: Length

    def parse(self, raw, path, scope):
        m = self.size.of(scope)
        if not isinstance(raw, list) or len(raw) != m:
            fail(path, raw, f"a {m}x{m} matrix (list of {m} rows)")
        return tuple(vector(row, f"{path}[{i}]", m) for i, row in enumerate(raw))

    def dump(self, value, ctx):
        return [list(r) for r in value]

    def text(self):
        return f"square matrix (list of rows), {self.size.text}"


@dataclass(frozen=True)
class Points(Type):
    """A table ``[[t, value], ...]`` [``unit_t``, ``unit_v``], strictly increasing times."""

    unit_t: str
    unit_v: str
    v_lo: float | None = None

    @property
    def unit(self) -> str:
        return f"{self.unit_t}, {self.unit_v}"

    def parse(self, raw, path, scope):
        return points(raw, path, self.unit_t, self.unit_v, v_lo=self.v_lo)

    def dump(self, value, ctx):
        return [list(p) for p in value]

    def text(self):
        v = "value" + _range_text(self.v_lo, False, None)
        return f"list of [t, {v}] pairs, increasing t"


@dataclass(frozen=True)
class File(Type):
    """A file name, relative to the scenario file (or absolute); resolved and required to exist.
    ``expected`` is the error's expectation, with ``{resolved}`` the place looked at."""

    what: str
    expected: str

    def parse(self, raw, path, scope):
        name = string(raw, path)
        base = scope.ctx.base_dir
        resolved = Path(name) if Path(name).is_absolute() or base is None else base / name
        if not resolved.is_file():
            fail(path, name, self.expected.format(resolved=resolved))
        return str(resolved)

    def dump(self, value, ctx):
        return str(Path(value).resolve())

    def text(self):
        return f"file name ({self.what}), relative to the scenario file"


@dataclass(frozen=True)
class Expression(Type):
    """A math expression of ``t`` [s], checked by the whitelisted parser (never executed)."""

    def parse(self, raw, path, scope):
        expr = string(raw, path)
        try:
            parse_expression(expr)
        except ExpressionError as exc:
            raise ScenarioError(f"{path} = {expr!r}: {exc}") from None
        return expr

    def text(self):
        return "expression of t (numbers, pi, e, + - * / ^, sin cos exp log sqrt abs min max ...)"


@dataclass(frozen=True)
class TaskAxes(Type):
    """2 or 3 distinct world axes in x, y, z order."""

    def parse(self, raw, path, scope):
        if (not isinstance(raw, list) or not 2 <= len(raw) <= 3 or len(set(map(str, raw))) != len(raw)
                or any(a not in TASK_AXES for a in raw)):
            fail(path, raw, "2 or 3 distinct axes among 'x', 'y', 'z' in that order")
        axes = tuple(a for a in TASK_AXES if a in raw)
        if list(axes) != raw:
            fail(path, raw, f"the axes in x, y, z order ({list(axes)})")
        return axes

    def dump(self, value, ctx):
        return list(value)

    def text(self):
        return "list of 2 or 3 of 'x', 'y', 'z', in that order"


@dataclass(frozen=True)
class UrdfTorqueLimit(PerItem):
    """``"urdf"`` (the URDF's ``<limit effort>``), one number, or one per joint [N m]."""

    def parse(self, raw, path, scope):
        chain, n = scope.facts["chain"], scope.facts["dof"]
        scope.facts["from_urdf"] = raw == "urdf"
        if raw == "urdf":
            eff = chain.effort_limits
            bad = [chain.joint_names[i] for i in range(n) if not eff[i] > 0]
            if bad:
                raise ScenarioError(f"{path} = 'urdf': {scope.facts['file']}: joint {bad[0]!r} has no positive "
                                    "<limit effort>; give the limits as numbers")
            return tuple(float(x) for x in eff)
        if isinstance(raw, str):
            fail(path, raw, "'urdf', a number or a list of numbers (N m)")
        return super().parse(raw, path, scope)

    def text(self):
        return "'urdf' (the file's <limit effort>), a number > 0, or a list, one per joint"


@dataclass(frozen=True)
class Sub(Type):
    """A nested table described by the schema table ``name``."""

    name: str

    def parse(self, raw, path, scope):
        return parse(self.name, raw, path, scope.ctx)

    def dump(self, value, ctx):
        return dump(self.name, value, ctx)

    def text(self):
        t = TABLES[self.name]
        return f"table ({t.title})" if t.kind_key else "table"


@dataclass(frozen=True)
class SubList(Type):
    """A non-empty list of tables described by the schema table ``name``."""

    name: str

    def parse(self, raw, path, scope):
        if not isinstance(raw, list) or not raw:
            fail(path, raw, f"a non-empty list of {TABLES[self.name].title}")
        return tuple(parse(self.name, item, f"{path}[{i}]", scope.ctx) for i, item in enumerate(raw))

    def dump(self, value, ctx):
        return [dump(self.name, v, ctx) for v in value]

    def text(self):
        return f"list of tables ({TABLES[self.name].title})"


# ----------------------------------------------------------------------------- fields, kinds, tables
class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Field:
    """One key of a table.

    ``default``: :data:`REQUIRED`, ``None`` (absent means ``None``), a value as the file would
    write it (checked like one), or a function of the :class:`Scope` giving that value
    (``default_text`` then says what it is for the listing). ``attr`` is the attribute of the
    resolved object (default: the key). ``check(value, scope)`` runs after the value is read
    (cross-field rules); ``dump(obj, ctx)`` overrides the write-back; ``when(ctx)`` makes the key
    exist only in some scenarios (``operator.z`` with a z task axis), its default applying
    otherwise."""

    key: str
    type: Type
    doc: str
    default: Any = REQUIRED
    default_text: str | None = None
    attr: str | None = None
    check: Callable[[Any, Scope], None] | None = None
    dump: Callable[[Any, Context], Any] | None = None
    when: Callable[[Context], bool] | None = None
    when_text: str = ""

    @property
    def name(self) -> str:
        """The attribute this field fills."""
        return self.attr or self.key

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


@dataclass(frozen=True)
class Kind:
    """One kind of a table (``kind = "random"``): its fields and how they become an object.

    ``build``: a class called with the fields' attributes as keywords, a function
    ``(values, scope) -> object``, or ``None`` (the dict of values). ``fixed`` are attributes
    every object of this kind has whatever the file says (P+D's linear shaping); ``check``
    runs on the built object; ``matches(obj)`` tells a resolved object of this kind (default:
    its type is ``build``)."""

    name: str | None
    doc: str
    fields: tuple[Field, ...]
    build: Any = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    check: Callable[[Any, Scope], None] | None = None
    matches: Callable[[Any], bool] | None = None

    def available(self, ctx: Context | None) -> tuple[Field, ...]:
        """The fields the file may give (all of them without a context)."""
        return tuple(f for f in self.fields if ctx is None or f.when is None or f.when(ctx))

    def is_kind_of(self, obj: Any) -> bool:
        if self.matches is not None:
            return self.matches(obj)
        return isinstance(self.build, type) and type(obj) is self.build


@dataclass(frozen=True)
class TableSchema:
    """A table of the scenario file.

    ``kind_key`` names the key choosing the kind (``"kind"``, ``"model"``; ``None``: a table
    of one kind), ``kind_default`` the kind when the key is absent (``None``: required),
    ``kind_attr`` the attribute of the resolved object holding the kind (``None``: told by the
    object's class). ``title`` heads the listing; ``where`` says where it appears in a file."""

    name: str
    title: str
    where: str
    kinds: tuple[Kind, ...]
    kind_key: str | None = "kind"
    kind_default: str | None = None
    kind_attr: str | None = None

    def kind(self, name: str | None) -> Kind:
        """The kind called ``name``; :class:`ScenarioError` naming it and the known kinds if none
        is (an object built around the parser, e.g. with ``dataclasses.replace``)."""
        for k in self.kinds:
            if k.name == name:
                return k
        fail(f"{self.where.split(',')[0]}.{self.kind_key}", name, f"one of {', '.join(self.kind_names)} ({self.title})")

    @property
    def kind_names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.kinds if k.name is not None) if self.kind_key else ()

    def kind_of(self, obj: Any) -> Kind:
        if self.kind_key is None:
            return self.kinds[0]
        if self.kind_attr is not None:
            return self.kind(getattr(obj, self.kind_attr))
        for k in self.kinds:
            if k.is_kind_of(obj):
                return k
        raise TypeError(f"{self.title}: no kind for {obj!r}")


# ----------------------------------------------------------------------------- the generic walk
def _get(obj: Any, attr: str) -> Any:
    return obj[attr] if isinstance(obj, dict) else getattr(obj, attr)


def parse(table: str, raw: Any, path: str, ctx: Context) -> Any:
    """Validate ``raw`` as the schema table ``table`` found at ``path`` (``""``: the top level)
    of a file, and build the resolved object (:class:`ScenarioError` naming the field otherwise)."""
    t = TABLES[table]
    where = path or "scenario"
    if t.kind_key is None:
        kind = t.kinds[0]
    else:
        choices = t.kind_names
        if not isinstance(raw, dict) or (t.kind_default is None and t.kind_key not in raw):
            if t.kind_default is not None:
                fail(where, raw, "a table")
            fail(where, raw, f"a table with a {t.kind_key!r} (one of {', '.join(choices)})")
        kind = t.kind(string(raw.get(t.kind_key, t.kind_default), join(path, t.kind_key), choices))
    fields = kind.available(ctx)
    allowed = {f.key for f in fields} | ({t.kind_key} if t.kind_key else set())
    check_keys(raw, path, allowed, {f.key for f in fields if f.required})
    scope = Scope(path, ctx)
    available = {f.key for f in fields}
    for f in kind.fields:
        fpath = join(path, f.key)
        if f.key in available and f.key in raw:
            value = f.type.parse(raw[f.key], fpath, scope)
        elif f.default is None:
            value = None
        else:
            value = f.type.parse(f.default(scope) if callable(f.default) else f.default, fpath, scope)
        if f.check is not None:
            f.check(value, scope)
        scope.values[f.name] = value
    values = {**scope.values, **kind.fixed}
    if t.kind_attr is not None:
        values[t.kind_attr] = kind.name
    if kind.build is None:
        obj = values
    elif isinstance(kind.build, type):
        obj = kind.build(**values)
    else:
        obj = kind.build(values, scope)
    if kind.check is not None:
        kind.check(obj, scope)
    return obj


def dump(table: str, obj: Any, ctx: Context) -> dict:
    """The resolved object of schema table ``table`` as a TOML-ready table (every default
    written out; an absent optional value left out); :func:`parse` gives ``obj`` back."""
    t = TABLES[table]
    kind = t.kind_of(obj)
    out: dict[str, Any] = {t.kind_key: kind.name} if t.kind_key else {}
    for f in kind.available(ctx):
        value = f.dump(obj, ctx) if f.dump is not None else _get(obj, f.name)
        if value is None and f.default is None:
            continue  # an optional value left out (solver.step: chosen per scenario)
        out[f.key] = value if f.dump is not None else f.type.dump(value, ctx)
    return out


# ----------------------------------------------------------------------------- the sweep's rules
def table_at(path: str) -> TableSchema:
    """The schema table at a dotted file path (``"channel.forward"`` -> delay profiles,
    ``"local"`` -> robot models, ``"operator.x"`` -> force profiles, ``""`` -> the top level).

    Raises
    ------
    KeyError
        If no table of the scenario file is at ``path``.
    """
    t = TABLES["scenario"]
    for key in filter(None, path.split(".")):
        subs = {f.type.name for k in t.kinds for f in k.fields if f.key == key and isinstance(f.type, Sub)}
        if len(subs) != 1:
            raise KeyError(f"{path!r}: no table {key!r} in the scenario file")
        t = TABLES[subs.pop()]
    return t


def kinds(table_path: str) -> tuple[str, ...]:
    """The kinds of the table at a dotted file path (``kinds("channel.forward")`` -> the delay
    profiles); ``()`` for a table of one kind or a path that is not a table of the file."""
    try:
        return table_at(table_path).kind_names
    except KeyError:
        return ()


def kind_key(table_path: str) -> str | None:
    """The key choosing the kind of the table at ``table_path`` (``"kind"``; ``"model"`` for a
    robot), ``None`` for a table of one kind."""
    return table_at(table_path).kind_key


def kind_keys(table_path: str, kind: str) -> set[str]:
    """Every key the table at ``table_path`` takes with ``kind`` (its kind key included):
    ``kind_keys("channel.forward", "random") == {"kind", "offset", "amplitude", "bandwidth",
    "seed", "components"}``.

    Raises
    ------
    KeyError
        If ``table_path`` is not a table of the file with kinds, or ``kind`` is not one of them.
    """
    t = table_at(table_path)
    if t.kind_key is None or kind not in t.kind_names:
        raise KeyError(f"{table_path}: no kind {kind!r}; expected one of {', '.join(t.kind_names) or '(none)'}")
    return {t.kind_key} | {f.key for f in t.kind(kind).fields}


def switch_kind(table_path: str, table: dict, kind: str) -> dict:
    """The table at ``table_path`` with its kind set to ``kind``, keeping each value the new
    kind also takes: a key is kept when the new kind has a field filling the same attribute,
    under that field's key (a sinusoid's ``offset``, ``amplitude`` carry over to ``random``;
    ``phi`` of nP+D becomes ``kp`` of P+D and back). Other keys are dropped. ``table`` is not
    modified; a table already of ``kind`` comes back unchanged.

    Raises
    ------
    KeyError
        As :func:`kind_keys`.
    """
    t = table_at(table_path)
    kind_keys(table_path, kind)  # validates the path and the kind
    assert t.kind_key is not None
    old = table.get(t.kind_key, t.kind_default)
    if old == kind:
        return dict(table)
    new = t.kind(kind)
    by_attr = {f.name: f.key for f in new.fields}
    old_fields = {f.key: f.name for f in t.kind(old).fields} if old in t.kind_names else {}
    out: dict[str, Any] = {t.kind_key: kind}
    for key, value in table.items():
        attr = old_fields.get(key, key)
        if key != t.kind_key and attr in by_attr:
            out[by_attr[attr]] = value
    return out


# ----------------------------------------------------------------------------- the listing
_LISTING_ORDER = ("scenario", "solver", "robot", "driver", "channel", "delay", "controller", "subtask", "operator",
                  "force", "environment", "network", "loss")


def _default_text(f: Field) -> str:
    if f.required:
        return "required"
    if f.default_text is not None:
        return f.default_text
    if f.default is None:
        return "none"
    if isinstance(f.default, dict):
        return ", ".join(f"{k} = {v!r}" for k, v in f.default.items()) or "its defaults"
    if isinstance(f.default, float):
        return f"{f.default:g}"
    return repr(f.default)


def describe() -> list[dict[str, Any]]:
    """Every table, kind and key of the scenario file, from the schema: one row per key.

    Each row has ``section`` (the listing's heading: ``"delay profiles"``), ``table`` (where it
    appears: ``"channel.forward, channel.backward"``), ``kind`` (``None`` for a table of one
    kind), ``kind_doc``, ``key`` (the kind key itself has a row, whose ``type`` names the kind;
    ``None`` in the rows of a value's options such as the shaping functions), ``type``,
    ``unit`` (SI, ``""`` if none), ``default`` (``"required"``, or the value used when the key
    is absent), ``doc`` (one-line meaning) and ``only_when`` (a condition on the scenario for
    the key to exist, ``""`` if always)."""
    rows: list[dict[str, Any]] = []
    for name in _LISTING_ORDER:
        t = TABLES[name]
        for k in t.kinds:
            base = {"section": t.title, "table": t.where, "kind": k.name, "kind_doc": k.doc}
            if t.kind_key is not None:
                rows.append({**base, "key": t.kind_key, "type": repr(k.name), "unit": "",
                             "default": "required" if t.kind_default is None else repr(t.kind_default),
                             "doc": k.doc, "only_when": ""})
            for f in k.fields:
                rows.append({**base, "key": f.key, "type": f.type.text(), "unit": str(getattr(f.type, "unit", "")),
                             "default": _default_text(f), "doc": f.doc, "only_when": f.when_text})
                if isinstance(f.type, Choice) and f.type.title:
                    rows += [{"section": f.type.title, "table": join(t.where, f.key), "kind": option,
                              "kind_doc": meaning, "key": None, "type": "", "unit": "", "default": "",
                              "doc": meaning, "only_when": ""} for option, meaning in f.type.options.items()]
    return rows


def listing_text(rows: list[dict[str, Any]] | None = None, width: int = 100) -> str:
    """:func:`describe` as text: per section, its kinds, and per kind a line per key (key,
    type, unit, default, meaning)."""
    rows = describe() if rows is None else rows
    out: list[str] = []
    sections: dict[str, list[dict]] = {}
    for r in rows:
        sections.setdefault(r["section"], []).append(r)
    for title, srows in sections.items():
        kinds_ = list(dict.fromkeys(r["kind"] for r in srows))
        head = f"{title} [{srows[0]['table']}]" if srows[0]["table"] else title
        chooser = next((r for r in srows if r["kind"] is not None and r["type"] == repr(r["kind"])), None)
        if chooser is not None:  # a table with kinds: the key choosing it, and its default
            names = [f"{k} (default)" if repr(k) == chooser["default"] else k for k in kinds_]
            head += f": {chooser['key']} = {', '.join(names)}"
        elif kinds_ != [None]:  # the options of a value
            head += f": {', '.join(kinds_)}"
        out.append("")
        out.append(head)
        for kind in kinds_:
            krows = [r for r in srows if r["kind"] == kind]
            indent = "  "
            if kind is not None:
                out.append(f"  {kind}: {krows[0]['kind_doc']}")
                indent = "    "
            keyed = [r for r in krows if r["key"] is not None and not (kind is not None and r["type"] == repr(kind))]
            pad = max((len(r["key"]) for r in keyed), default=0)
            for r in keyed:  # an option's meaning is on its kind line; so is the kind key's
                unit = f" [{r['unit']}]" if r["unit"] else ""
                default = "required" if r["default"] == "required" else f"default {r['default']}"
                when = f", only {r['only_when']}" if r["only_when"] else ""
                out.append(f"{indent}{r['key']:<{pad}}  {r['type']}{unit}; {default}{when}. {r['doc']}")
    return "\n".join(out).lstrip("\n") + "\n"


# ----------------------------------------------------------------------------- the declarations
def _scenario_class(name: str):
    """A builder calling the resolved class ``name`` of :mod:`bilateral.config.specs`."""
    cls = getattr(specs, name)

    def build(values: dict, scope: Scope):
        return cls(**values)

    return build


#: ``solver.method``: the integration methods (:mod:`bilateral.sim.rosenbrock`, the RK4 kernel).
SOLVER_METHODS = {"auto": "adaptive Rosenbrock-W ROS34PW2 (order 3), steps set by rtol/atol",
                  "rk4": "classical 4th-order Runge-Kutta, fixed step solver.step"}


def default_method(step: float | None, controller_kind: str | None) -> str:
    """The ``solver.method`` of a file that does not set it: "rk4" when it sets ``solver.step``
    (the fixed step is RK4's) or when the controller's kind needs RK4
    (:data:`bilateral.model.controllers.CONTROLLERS`: ``"tdpa"``, its step then chosen per scenario
    as any RK4 step), "auto" otherwise. ``controller_kind`` None: not known yet."""
    if step is not None:
        return "rk4"
    if controller_kind is not None:
        from bilateral.model.controllers import controller

        return controller(controller_kind).method or "auto"
    return "auto"


def _dump_method(solver: Any, ctx: Context) -> str | None:
    """``solver.method`` written back only where it is not what the file's step and controller
    imply (:func:`default_method`), so that an override of ``solver.step`` or of
    ``controller.kind`` on a written-back scenario selects the method as in a file."""
    kind = ctx.controller.kind if ctx.controller is not None else None
    return None if solver.method == default_method(solver.step, kind) else solver.method


def _build_solver(values: dict, scope: Scope):
    """``solver.method`` defaults to "auto", or to "rk4" when the file sets ``solver.step`` (the
    fixed step is RK4's); "auto" with a step is refused rather than ignoring the step. Whether
    the file sets the method goes to ``scope.ctx.method_given``: the controller, read later, may
    need RK4 (:func:`bilateral.config.scenario.parse_scenario` then chooses it)."""
    scope.ctx.method_given = values.get("method") is not None
    if values.get("method") is None:
        values = {**values, "method": default_method(values.get("step"), None)}
    elif values["method"] != "rk4" and values.get("step") is not None:
        fail(scope.at("step"), values["step"], f'no fixed step with method = "{values["method"]}" (only "rk4" has '
             'one; bound the adaptive step with solver.max_step, or set method = "rk4")')
    return specs.SolverSpec(**values)


def _not_a_network_delay(value: Any, scope: Scope) -> None:
    if isinstance(value, netem.NetworkDelay):
        fail(scope.at("delay"), "network", "a delay profile of the network (constant, sinusoid, ...), not another "
             "network")


def _not_after_duration(key: str):
    def check(value: float | None, scope: Scope) -> None:
        if value is not None and value > scope.ctx.duration:
            fail(scope.at(key), value, f"a value <= duration ({scope.ctx.duration:g} s)")

    return check


def _set_ctx(attr: str):
    def check(value: Any, scope: Scope) -> None:
        setattr(scope.ctx, attr, value)

    return check


def _robots_coupled(remote: Any, scope: Scope) -> None:
    """Both robots URDF or both planar chains, with the same task axes."""
    local = scope.ctx.local
    if (local.model == "urdf") != (remote.model == "urdf"):
        which = local if local.model != "urdf" else remote
        fail("local.model" if which is local else "remote.model", which.model,
             "'urdf' like the other robot: a scenario couples two URDF robots or two planar chains "
             "(the planar arms exist as URDFs: tests/data/planar2r.urdf, planar3r.urdf)")
    if local.task_axes != remote.task_axes:
        fail("remote.task_axes", list(remote.task_axes),
             f"the local robot's task axes {list(local.task_axes)}: e_l = X_l - X_r needs a shared task space")
    scope.ctx.remote = remote


def _count_links(lengths: tuple[float, ...], scope: Scope) -> None:
    scope.facts["dof"] = len(lengths)


def _planar_mass_matrix(spec: Any, scope: Scope) -> None:
    """``M(q0)`` must be numerically positive definite: lengths and masses so small (or so
    disparate) that ``M`` underflows or loses rank would make the dynamics (eq. 1) singular."""
    import numpy as np

    M = spec.chain().terms(spec.q0, [0.0] * spec.dof)[0]
    eig = np.linalg.eigvalsh(M) if np.all(np.isfinite(M)) else np.array([math.nan])
    if not (np.all(np.isfinite(eig)) and eig[0] > 1e-12 * eig[-1] > 0):
        raise ScenarioError(
            f"{scope.at('link_lengths')} = {list(spec.link_lengths)}, {scope.at('link_masses')} = "
            f"{list(spec.link_masses)}: the joint-space mass matrix M(q0) is singular or ill-conditioned "
            f"(eigenvalues {eig[0]:.3g} .. {eig[-1]:.3g} kg m^2); expected lengths [m] and masses [kg] of a "
            "physical arm")


def _load_urdf(gravity: tuple[float, ...], scope: Scope) -> None:
    """Load the URDF once its file, frame, task axes and gravity are read; its joints give the
    robot's joint count and limits (which must be finite: they bound the workspace)."""
    from bilateral.model.robots.urdf import UrdfError

    v, path = scope.values, scope.path
    try:
        chain = specs._urdf_chain(v["urdf"], v["end_effector"], v["task_axes"], (gravity[0], gravity[1], gravity[2]))
    except UrdfError as exc:
        raise ScenarioError(f"{join(path, exc.argument)}: {exc}") from None
    n = chain.dof
    lower, upper = chain.position_limits
    missing = [i for i in range(n) if not (math.isfinite(lower[i]) and math.isfinite(upper[i])
                                           and abs(lower[i]) < 1e10 and abs(upper[i]) < 1e10 and lower[i] < upper[i])]
    if missing:
        i = missing[0]
        raise ScenarioError(f"{path}.urdf: {v['urdf']}: joint {chain.joint_names[i]!r} has no <limit lower upper> "
                            f"(lower = {lower[i]:g}, upper = {upper[i]:g}): the joint limits bound the workspace for "
                            "the stability certificate and the sub-task")
    scope.facts.update(chain=chain, dof=n, file=v["urdf"])


def _inside_urdf_limits(q0: tuple[float, ...], scope: Scope) -> None:
    from bilateral.model.robots.urdf import UrdfError

    chain = scope.facts["chain"]
    lower, upper = chain.position_limits
    for i, v in enumerate(q0):
        if not lower[i] <= v <= upper[i]:
            fail(f"{scope.path}.q0[{i}]", v, f"an angle inside the URDF limits of joint {chain.joint_names[i]!r} "
                                             f"[{lower[i]:g}, {upper[i]:g}] rad")
    try:
        chain.check_mass_matrix(q0)  # positive definite at the start, not only at sampled poses
    except UrdfError as exc:
        raise ScenarioError(f"{scope.at('q0')} = {list(q0)}: {exc}") from None


_SHAPING_WIDTH = Field("width", Number(lo=0.0, lo_open=True, unit="m"),
                       "width w of P: the error at which the coupling bends from the spring phi b e to its bound "
                       "phi N (1: the paper's b atan(e), e in m; docs/shaping-width.md)", default=1.0)
_SIGMA_LOCAL = Field("sigma_local", PerItem(PER_LOCAL_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                     "joint damping Sigma_l (B_l) of the local robot")
_SIGMA_REMOTE = Field("sigma_remote", PerItem(PER_REMOTE_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                      "joint damping Sigma_r (B_r) of the remote robot")


def _build_wave_controller(values: dict, scope: Scope):
    """The wave scheme (no task-space proportional gain: ``phi`` = 0)."""
    return specs.ControllerSpec(**values, phi=(0.0,) * len(scope.ctx.axes), shaping=LINEAR, b=1.0)


def _build_pd_joint_controller(values: dict, scope: Scope):
    return specs.ControllerSpec(**values, phi=(0.0,) * len(scope.ctx.axes), shaping=LINEAR, b=1.0)


def _same_joints(c: Any, scope: Scope) -> None:
    """Joint-space P+d couples joint i of one robot to joint i of the other."""
    n, m = scope.ctx.local.dof, scope.ctx.remote.dof
    if n != m:
        fail(scope.at("kind"), "pd-joint", f"two robots with the same number of joints (local {n}, remote {m}): "
             "joint-space P+d couples q_l,i to q_r,i, which a heterogeneous pair does not have; use a task-space "
             'scheme ("npd", "pd", "wave", "tdpa")')


def _driver_fits_robot(driver, scope: Scope) -> None:
    """The MuJoCo and Franka drivers need a URDF robot (MuJoCo reads the file; a Franka arm is one)."""
    if driver.kind in ("mujoco", "franka"):
        fail(f"{scope.path}.driver.kind", driver.kind, "a URDF robot (model = \"urdf\") for this driver: MuJoCo "
             "simulates the robot from its URDF file, a Franka arm's model is its URDF")


def _build_urdf_robot(values: dict, scope: Scope):

    return specs.UrdfRobotSpec(**values, torque_limit_from_urdf=scope.facts["from_urdf"])


def _zeros(scope: Scope) -> list[float]:
    return [0.0] * scope.facts["dof"]


def _sinusoid_nonnegative(p: ch.SinusoidDelay, scope: Scope) -> None:
    if p.offset - p.amplitude < -1e-15:
        raise ScenarioError(f"{scope.path}: offset {p.offset:g} - amplitude {p.amplitude:g} < 0: "
                            "a delay cannot be negative (expected offset >= amplitude)")


def _random_nonnegative(p: ch.RandomDelay, scope: Scope) -> None:
    if p.offset < p.amplitude:
        raise ScenarioError(f"{scope.path}: offset {p.offset:g} < amplitude {p.amplitude:g}: "
                            "a delay cannot be negative (expected offset >= amplitude)")


def _read_trace(values: dict, scope: Scope) -> ch.TraceDelay:
    path = scope.at("file")
    try:
        prof = ch.TraceDelay.from_csv(Path(values["source"]))
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    if min(d for _, d in prof.points) < 0:
        raise ScenarioError(f"{path}: the trace has a negative delay; delays must be >= 0 s")
    return prof


def _expression_nonnegative(p: ch.ExpressionDelay, scope: Scope) -> None:
    horizon, path = scope.ctx.duration, scope.at("expr")
    try:
        bounds = p.bounds(horizon)
    except ValueError as exc:
        raise ScenarioError(f"{path} = {p.expr!r}: {exc}") from None
    if bounds.minimum < 0:
        raise ScenarioError(f"{path} = {p.expr!r}: the delay reaches {bounds.minimum:.4g} s < 0 on "
                            f"[0, {horizon:g}] s; delays must be >= 0")


def _symmetric(Q: tuple[tuple[float, ...], ...], scope: Scope) -> None:
    for i in range(len(Q)):
        for j in range(i):
            if abs(Q[i][j] - Q[j][i]) > 1e-12 * max(1.0, abs(Q[i][j])):
                fail(f"{scope.at('Q')}[{i}][{j}]", Q[i][j], f"a symmetric matrix (Q[{j}][{i}] = {Q[j][i]!r})")


def _remote_zeros(scope: Scope) -> list[float]:
    return [0.0] * scope.ctx.remote.dof


def _urdf_limits(scope: Scope):
    remote = scope.ctx.remote
    return remote.chain().position_limits if remote.model == "urdf" else None


def _center_default(scope: Scope):
    limits = _urdf_limits(scope)
    return 0.0 if limits is None else [float(v) for v in 0.5 * (limits[0] + limits[1])]


def _weight_default(scope: Scope):
    limits = _urdf_limits(scope)
    return 0.01 if limits is None else [float(v) for v in 1.0 / (limits[1] - limits[0]) ** 2]


def _nonzero_normal(normal: tuple[float, ...], scope: Scope) -> None:
    if math.hypot(*normal) == 0.0:
        fail(scope.at("normal"), list(normal), "a non-zero vector")


def _on_axis(axis: str) -> Callable[[Context], bool]:
    return lambda ctx: axis in ctx.axes


_SECONDS_NONNEG = Number(lo=0.0, unit="s")  # a time or a delay, >= 0
_PROBABILITY = Number(lo=0.0, hi=1.0)
_ZERO_FORCE = {"kind": "constant", "value": 0.0}

_PLANAR_FIELDS = (
    Field("link_lengths", Vector(lo=0.0, lo_open=True, unit="m"), "link lengths, base to tip; their number is the "
          "joint count", check=_count_links),
    Field("link_masses", Vector(PER_JOINT, lo=0.0, lo_open=True, unit="kg"), "link masses"),
    Field("gravity", Number(lo=0.0, unit="m/s^2"), "gravitational acceleration, along -Y", default=9.81),
    Field("torque_limit", PerItem(PER_JOINT, lo=0.0, lo_open=True, unit="N m"),
          "actuator limits B_i of the saturation S(tau) (eq. 2)"),
    Field("q0", Vector(PER_JOINT, unit="rad"), "initial joint angles (q1 from +X, q_i from link i-1)"),
    Field("qd0", Vector(PER_JOINT, unit="rad/s"), "initial joint rates", default=_zeros, default_text="zeros"),
    Field("driver", Sub("driver"), "the robot a live node drives (bilateral node)", default={"kind": "simulated"},
          check=_driver_fits_robot),
)

TABLES: dict[str, TableSchema] = {}


def _declare(*tables: TableSchema) -> None:
    for t in tables:
        TABLES[t.name] = t


_declare(
    TableSchema("scenario", "scenario file, top level", "", kind_key=None, kinds=(Kind(None, "", (
        Field("name", Text(), "the scenario's name (results, figures)", default="scenario"),
        Field("duration", Number(lo=0.0, lo_open=True, unit="s"), "simulated time", check=_set_ctx("duration")),
        Field("seed", Integer(), "default seed of every random part", default=0, check=_set_ctx("seed")),
        Field("solver", Sub("solver"), "integration settings", default={}),
        Field("local", Sub("robot"), "the local (operator) manipulator", check=_set_ctx("local")),
        Field("remote", Sub("robot"), "the remote (redundant) manipulator", check=_robots_coupled),
        Field("channel", Sub("channel"), "the delays of the communication channel"),
        Field("controller", Sub("controller"), "the control law of both sides"),
        Field("subtask", Sub("subtask"), "the remote robot's null-space sub-task cost", default={"kind": "none"}),
        Field("operator", Sub("operator"), "the operator force on the local end-effector", default={}),
        Field("environment", Sub("environment"), "what the remote end-effector touches", default={"kind": "none"}),
        Field("network", Sub("network"), "the packet network of live runs (bilateral netem)", default={}),
    )),)),
    TableSchema("solver", "solver", "solver", kind_key=None, kinds=(Kind(None, "", (
        Field("step", Number(lo=0.0, lo_open=True, unit="s"), 'fixed RK4 step (selects method = "rk4"), <= duration',
              default=None,
              default_text="chosen per scenario", check=_not_after_duration("step")),
        Field("record_every", Number(lo=0.0, lo_open=True, unit="s"), "output sample interval, <= duration",
              default=0.01, check=_not_after_duration("record_every")),
        Field("method", Choice(SOLVER_METHODS),
              "integration method", default=None,
              default_text='"auto" ("rk4" when solver.step is set or controller.kind = "tdpa")',
              dump=_dump_method),
        Field("rtol", Number(lo=0.0, lo_open=True, hi=0.1), "relative tolerance of the adaptive method",
              default=1.0e-6),
        Field("atol", Number(lo=0.0, lo_open=True, unit="rad, rad/s"),
              "absolute tolerance of the adaptive method (joint angles and rates)", default=1.0e-8),
        Field("max_step", Number(lo=0.0, lo_open=True, unit="s"), "longest adaptive step, <= duration",
              default=None, default_text="unbounded", check=_not_after_duration("max_step")),
        Field("divergence_rate", Number(lo=0.0, lo_open=True, unit="rad/s"),
              "a joint faster than this stops the run (diverged)", default=1.0e3),
    ), build=_build_solver),)),
    TableSchema("robot", "robot models", "local, remote", kind_key="model", kind_default="planar", kind_attr="model",
                kinds=(
        Kind("planar", "n-link planar revolute chain in the vertical X-Y plane, point masses at the link ends "
             "(the paper's model)", _PLANAR_FIELDS, build=_scenario_class("RobotSpec"), check=_planar_mass_matrix),
        Kind("planar-rods", "n-link planar revolute chain in the vertical X-Y plane, uniform rods", _PLANAR_FIELDS,
             build=_scenario_class("RobotSpec"), check=_planar_mass_matrix),
        Kind("urdf", "a serial revolute manipulator from a URDF file (Pinocchio); joint limits from the file", (
            Field("urdf", File("URDF", "an existing URDF file (relative to the scenario file; looked at {resolved})"),
                  "the URDF file"),
            Field("end_effector", Text(), "frame whose origin is the end-effector position X"),
            Field("task_axes", TaskAxes(), "world axes of the task space", default=["x", "y", "z"]),
            Field("gravity", Vector(3, unit="m/s^2"), "gravity vector in the world frame", default=[0.0, 0.0, -9.81],
                  check=_load_urdf),
            Field("torque_limit", UrdfTorqueLimit(PER_JOINT, lo=0.0, lo_open=True, unit="N m"),
                  "actuator limits B_i of the saturation S(tau) (eq. 2)",
                  dump=lambda r, ctx: "urdf" if r.torque_limit_from_urdf else list(r.torque_limit)),
            Field("q0", Vector(PER_JOINT, unit="rad"), "initial joint angles, inside the URDF's joint limits",
                  check=_inside_urdf_limits),
            Field("qd0", Vector(PER_JOINT, unit="rad/s"), "initial joint rates", default=_zeros, default_text="zeros"),
            Field("driver", Sub("driver"), "the robot a live node drives (bilateral node)",
                  default={"kind": "simulated"}),
        ), build=_build_urdf_robot),
    )),
    TableSchema("channel", "channel", "channel", kind_key=None, kinds=(Kind(None, "", (
        Field("forward", Sub("delay"), "d_l(t), local -> remote"),
        Field("backward", Sub("delay"), "d_r(t), remote -> local"),
    )),)),
    TableSchema("delay", "delay profiles", "channel.forward, channel.backward", kinds=(
        Kind("constant", "d = value", (
            Field("value", _SECONDS_NONNEG, "the delay"),
        ), build=ch.ConstantDelay),
        Kind("sinusoid", "d = offset + amplitude sin(frequency t + phase), offset >= amplitude", (
            Field("offset", Number(unit="s"), "mean delay"),
            Field("amplitude", _SECONDS_NONNEG, "amplitude of the variation"),
            Field("frequency", Number(lo=0.0, unit="rad/s"), "angular frequency"),
            Field("phase", Number(unit="rad"), "phase at t = 0", default=0.0),
        ), build=ch.SinusoidDelay, check=_sinusoid_nonnegative),
        Kind("piecewise-linear", "linear between the points, held outside", (
            Field("points", Points("s", "s", v_lo=0.0), "breakpoints [t, d]"),
        ), build=ch.PiecewiseLinearDelay),
        Kind("random", "smooth seeded random: offset + a sum of sinusoids with sum |a_i| = amplitude, "
             "bounded by offset +- amplitude", (
            Field("offset", _SECONDS_NONNEG, "mean delay, >= amplitude"),
            Field("amplitude", _SECONDS_NONNEG, "largest deviation from the offset"),
            Field("bandwidth", Number(lo=0.0, lo_open=True, unit="rad/s"), "highest frequency of the components",
                  default=1.0),
            Field("seed", Integer(), "seed of the components", default=lambda s: s.ctx.seed,
                  default_text="the scenario's seed"),
            Field("components", Integer(lo=1), "number of sinusoids", default=8),
        ), build=ch.RandomDelay, check=_random_nonnegative),
        Kind("trace", "a recorded trace: CSV rows 't, delay', linear in between", (
            Field("file", File("CSV", "an existing CSV file (looked for {resolved})"), "the CSV file [s, s]",
                  attr="source"),
        ), build=_read_trace, matches=lambda p: type(p) is ch.TraceDelay),
        Kind("expression", "a math expression of t, >= 0 over the run (never executed: a whitelisted parser)", (
            Field("expr", Expression(), "d(t) [s] as an expression of t [s]"),
        ), build=ch.ExpressionDelay, check=_expression_nonnegative),
        Kind("network", "a packet network: [network]'s rate, jitter, loss, duplication and reordering on top of "
             "a delay profile, the newest packet held (delay + the packet's age)", (
            Field("delay", Sub("delay"), "the network's one-way delay at a packet's send time",
                  check=_not_a_network_delay),
        ), build=netem.NetworkDelay),
    )),
    TableSchema("controller", "controllers", "controller", kind_default="npd", kind_attr="kind", kinds=(
        Kind("npd", "the paper's nP+D law, eq. (7): bounded proportional term phi P(e) plus damping", (
            Field("phi", PerItem(PER_TASK_AXIS, lo=0.0, lo_open=True, unit="N/m"), "proportional gain Phi"),
            Field("shaping", Choice({"atan": "P(e) = b w atan(e / w), bound N = b w pi/2",
                                     "tanh": "P(e) = b w tanh(e / w), bound N = b w"}, title="shaping functions"),
                  "the bounded function P", default="atan"),
            Field("b", Number(lo=0.0, lo_open=True, hi=1.0), "amplitude of P", default=1.0),
            _SHAPING_WIDTH,
            Field("sigma_local", PerItem(PER_LOCAL_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_l of the local robot"),
            Field("sigma_remote", PerItem(PER_REMOTE_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_r of the remote robot"),
        ), build=_scenario_class("ControllerSpec")),
        Kind("pd", "classical task-space P+D with gravity compensation, eq. (7) with a linear P: "
             "tau = -Theta - J^T K_p e - Sigma phi", (
            Field("kp", PerItem(PER_TASK_AXIS, lo=0.0, lo_open=True, unit="N/m"), "proportional gain K_p",
                  attr="phi"),
            Field("sigma_local", PerItem(PER_LOCAL_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_l of the local robot"),
            Field("sigma_remote", PerItem(PER_REMOTE_JOINT, lo=0.0, lo_open=True, unit="N m s/rad"),
                  "joint damping Sigma_r of the remote robot"),
        ), build=_scenario_class("ControllerSpec"), fixed={"shaping": LINEAR, "b": 1.0}),
        Kind("wave", "wave variables in the task space (Niemeyer & Slotine 1991) with the time-varying-delay "
             "scaling (Lozano, Chopra & Spong 2002) and a remote PD on the velocity command: a passive channel; "
             "the drift correction of Chopra, Spong & Lozano (2006) is an opt-in outside that", (
            Field("impedance", Number(lo=0.0, lo_open=True, unit="N s/m"), "wave impedance b",
                  attr="wave_impedance", default=2.0),
            Field("drift_gain", Number(lo=0.0, unit="1/s"),
                  "rate lambda of the drift correction d/dt X_rd = Xd_rd + lambda (X_l(t - d_l) - X_rd). 0 (the "
                  "default): none, the channel is passive and the remote keeps an initial offset and drifts. > 0: "
                  "removes the drift but injects energy without bound: NOT passive (the certificate says so)",
                  default=0.0),
            Field("remote_kp", Number(lo=0.0, lo_open=True, unit="N/m"), "remote PD: stiffness tracking X_rd",
                  default=20.0),
            Field("remote_kd", Number(lo=0.0, unit="N s/m"), "remote PD: damping tracking Xd_rd", default=2.0),
            Field("scaling", Choice({"time-varying": "u_r(t) = sqrt(1 - d_l'(t)) u_l(t - d_l): passive for d' < 1",
                                     "none": "u_r(t) = u_l(t - d_l): the constant-delay channel"},
                                    title="wave scalings"), "the received waves' scaling", attr="wave_scaling",
                  default="time-varying"),
            _SIGMA_LOCAL, _SIGMA_REMOTE,
        ), build=_build_wave_controller),
        Kind("tdpa", "the time-domain passivity approach (Ryu, Artigas & Preusche 2010) around eq. (7)'s coupling "
             "phi P(e): passivity observers on each side, a variable damper when the observed energy runs out", (
            Field("phi", PerItem(PER_TASK_AXIS, lo=0.0, lo_open=True, unit="N/m"), "proportional gain Phi"),
            Field("shaping", Choice({"atan": "P(e) = b w atan(e / w)", "tanh": "P(e) = b w tanh(e / w)",
                                     LINEAR: "P(e) = e (classical P+D)"}, title="TDPA couplings"),
                  "the function P", default=LINEAR),
            Field("b", Number(lo=0.0, lo_open=True, hi=1.0), "amplitude of P (atan, tanh)", default=1.0),
            _SHAPING_WIDTH,
            Field("energy_margin", Number(lo=0.0, lo_open=True, unit="J"),
                  "the observed energy below which the damper acts", default=0.01),
            _SIGMA_LOCAL, _SIGMA_REMOTE,
        ), build=_scenario_class("ControllerSpec")),
        Kind("pd-joint", "joint-space P+d (Nuno, Ortega, Barabanov & Basanez 2008): tau = G - K (q - q_peer(t - d)) "
             "- B qd, for two robots with the same joints and no sub-task", (
            Field("kp", Number(lo=0.0, lo_open=True, unit="N m/rad"), "joint stiffness K", attr="joint_kp"),
            _SIGMA_LOCAL, _SIGMA_REMOTE,
        ), build=_build_pd_joint_controller, check=_same_joints),
    )),
    TableSchema("subtask", "sub-task costs", "subtask", kind_attr="kind", kinds=(
        Kind("quadratic", "f = 1/2 q^T Q q + c^T q", (
            Field("Q", Matrix(PER_REMOTE_JOINT), "symmetric weight matrix", check=_symmetric),
            Field("c", Vector(PER_REMOTE_JOINT), "linear term", default=_remote_zeros, default_text="zeros"),
        ), build=_scenario_class("SubtaskSpec")),
        Kind("joint-centering", "f = 1/2 sum_i w_i (q_i - c_i)^2", (
            Field("center", PerItem(PER_REMOTE_JOINT, unit="rad"), "joint angles c_i to stay near",
                  default=_center_default, default_text="0, or the middle of the URDF limits"),
            Field("weight", PerItem(PER_REMOTE_JOINT, lo=0.0), "weights w_i [1/rad^2]", default=_weight_default,
                  default_text="0.01, or 1/(upper - lower)^2 for a URDF robot"),
        ), build=_scenario_class("SubtaskSpec")),
        Kind("none", "f = 0: no sub-task", (), build=_scenario_class("SubtaskSpec")),
        Kind("manipulability", "f = -gain sqrt(det(J J^T)) (Yoshikawa's measure, maximised)", (
            Field("gain", Number(lo=0.0), "weight of the measure", default=1.0),
        ), build=_scenario_class("SubtaskSpec")),
    )),
    TableSchema("operator", "operator", "operator", kind_key=None, kinds=(Kind(None, "", tuple(
        Field(a, Sub("force"), f"force along {a} on the local end-effector", default=_ZERO_FORCE,
              when=_on_axis(a), when_text=f"when {a} is a task axis") for a in TASK_AXES),
    ),)),
    TableSchema("force", "force profiles", "operator.x, operator.y, operator.z", kinds=(
        Kind("constant", "F = value", (
            Field("value", Number(unit="N"), "the force"),
        ), build=fo.ConstantForce),
        Kind("piecewise-linear", "linear between the points, held outside", (
            Field("points", Points("s", "N"), "breakpoints [t, F]"),
        ), build=fo.PiecewiseLinearForce),
        Kind("hann", "amplitude sin^2(pi (t - start) / width) for start <= t <= start + width, 0 outside", (
            Field("amplitude", Number(unit="N"), "peak force"),
            Field("start", _SECONDS_NONNEG, "start of the pulse", default=0.0),
            Field("width", Number(lo=0.0, lo_open=True, unit="s"), "duration of the pulse"),
        ), build=fo.HannPulse),
        Kind("sum", "the sum of the terms", (
            Field("terms", SubList("force"), "force profiles to add", attr="terms_"),
        ), build=fo.SumForce),
    )),
    TableSchema("network", "packet network (live runs: bilateral netem)", "network", kind_key=None,
                kinds=(Kind(None, "", (
        Field("rate", Number(lo=0.0, lo_open=True, hi=1.0e5, unit="Hz"), "packets each side sends per second",
              default=1000.0),
        Field("jitter_shift", _SECONDS_NONNEG, "jitter = shift + Gamma(shape, scale), added to the delay",
              default=0.0),
        Field("jitter_shape", Number(lo=0.0), "gamma shape k of the jitter (0: no gamma part)", default=0.0),
        Field("jitter_scale", _SECONDS_NONNEG, "gamma scale theta of the jitter", default=0.0),
        Field("loss", Sub("loss"), "packet loss, each direction", default={"kind": "bernoulli"}),
        Field("duplicate", _PROBABILITY, "probability that a packet arrives twice", default=0.0),
        Field("reorder", _PROBABILITY, "probability that a packet is held reorder_delay more", default=0.0),
        Field("reorder_delay", _SECONDS_NONNEG, "extra delay of a reordered packet", default=0.0),
    ), build=_scenario_class("NetworkSpec")),)),
    TableSchema("loss", "loss models", "network.loss", kinds=(
        Kind("bernoulli", "each packet lost independently with probability p", (
            Field("p", _PROBABILITY, "loss probability per packet", default=0.0),
        ), build=netem.Bernoulli),
        Kind("gilbert-elliott", "two-state Markov bursts: good -> bad p_gb, bad -> good p_bg per packet", (
            Field("p_gb", _PROBABILITY, "probability of going from the good to the bad state"),
            Field("p_bg", Number(lo=0.0, lo_open=True, hi=1.0), "probability of going back to the good state"),
            Field("loss_good", _PROBABILITY, "loss probability in the good state", default=0.0),
            Field("loss_bad", _PROBABILITY, "loss probability in the bad state", default=1.0),
        ), build=netem.GilbertElliott),
    )),
    TableSchema("driver", "robot drivers", "local.driver, remote.driver", kind_default="simulated", kind_attr="kind",
                kinds=(
        Kind("simulated", "the scenario's robot integrated by the compiled core (RK4 over each tick, torque held)",
             (), build=_scenario_class("DriverSpec")),
        Kind("mujoco", "MuJoCo simulates the URDF robot: its dynamics, joint limits, integrator and contact with the "
             "scenario's wall (the mujoco extra)", (
            Field("substeps", Integer(lo=1, hi=1000), "MuJoCo steps per tick", default=4),
        ), build=_scenario_class("DriverSpec")),
        Kind("franka", "a Franka arm over the libfranka protocol (pylibfranka: an FR3, or franky-sim), 1 kHz "
             "torque control, gravity added by the robot (the franka extra)", (
            Field("host", Text(), "the robot's address (franky-sim: 127.0.0.x)", default="127.0.0.1"),
            Field("torque_rate", Number(lo=0.0, lo_open=True, hi=1000.0, unit="N m/s"),
                  "largest change of a joint torque per second (libfranka's limit: 1000)", default=1000.0),
        ), build=_scenario_class("DriverSpec")),
    )),
    TableSchema("environment", "environments", "environment", kinds=(
        Kind("none", "free motion", (), build=lambda values, scope: None, matches=lambda w: w is None),
        Kind("wall", "a stiff spring-damper half-space n . X <= position, acting while penetrated", (
            Field("position", Number(unit="m"), "the wall's offset along the normal"),
            Field("normal", Vector(PER_TASK_AXIS), "outward normal (normalised by the simulator), non-zero",
                  check=_nonzero_normal),
            Field("stiffness", Number(lo=0.0, lo_open=True, unit="N/m"), "spring constant"),
            Field("damping", Number(lo=0.0, unit="N s/m"), "damping, only while penetrated", default=0.0),
        ), build=fo.Wall),
    )),
)
