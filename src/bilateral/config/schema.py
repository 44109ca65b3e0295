"""The schema engine: how a table of the scenario file is declared, parsed and written back.

A table of the scenario file is declared (in :mod:`bilateral.config.declarations`) as a
:class:`TableSchema`: its kinds (``kind = "random"``, ``model = "urdf"``), and for each kind its
:class:`Field` s, each with a typed value (:class:`Number`, :class:`Vector`, :class:`PerItem`,
:class:`Points`, ...) that knows its range, its unit and its length, a default, a one-line
meaning and the attribute of the resolved object it fills. This module holds the parts such a
declaration is made of and the one generic walk over them:

* **parsing** (:func:`parse`): unknown keys with a did-you-mean hint, missing keys, types,
  ranges, lengths, defaults and each field's own checks, every error naming the field path,
  the value and what was expected (``remote.link_masses[1] = -0.3: expected a number > 0
  (kg)``);
* **write-back** (:func:`dump`): the resolved object as a TOML-ready table that parses back to
  the same object.

The declared tables are in :data:`TABLES`, filled by :func:`declare` when
:mod:`bilateral.config.declarations` is imported (every user of the tables imports it). What
else reads the declarations: the rules relating two tables (:mod:`bilateral.config.rules`), the
listing of ``bilateral list`` (:mod:`bilateral.config.listing`) and the sweep's override rules
(:mod:`bilateral.config.sweep_rules`).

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

from bilateral.errors import ScenarioError
from bilateral.model.expression_parser import ExpressionError, parse_expression

__all__ = [
    "PER_JOINT",
    "PER_LOCAL_JOINT",
    "PER_REMOTE_JOINT",
    "PER_TASK_AXIS",
    "REQUIRED",
    "TABLES",
    "TASK_AXES",
    "Choice",
    "Context",
    "Expression",
    "Field",
    "File",
    "Integer",
    "Kind",
    "Length",
    "Matrix",
    "Number",
    "PerItem",
    "Points",
    "ScenarioError",
    "Scope",
    "Sub",
    "SubList",
    "TableSchema",
    "TaskAxes",
    "Text",
    "Type",
    "UrdfTorqueLimit",
    "Vector",
    "declare",
    "dump",
    "fail",
    "field_value",
    "join",
    "parse",
    "table",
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
    """How many entries a list has: ``text`` for the listing, ``of(scope)`` the number.

    ``of_robots``: the number is read from the robots (another table: ``scope.ctx.local``,
    ``scope.ctx.remote``), not from the list's own table; such a length is also a rule between
    two tables, checked on every resolved scenario (:mod:`bilateral.config.rules`), so that a
    robot or a list changed with ``dataclasses.replace`` cannot leave them disagreeing."""

    text: str
    of: Callable[[Scope], int]
    of_robots: bool = False


PER_JOINT = Length("one per joint", lambda s: s.facts["dof"])
PER_LOCAL_JOINT = Length("one per local joint", lambda s: s.ctx.local.dof, of_robots=True)
PER_REMOTE_JOINT = Length("one per remote joint", lambda s: s.ctx.remote.dof, of_robots=True)
PER_TASK_AXIS = Length("one per task axis", lambda s: len(s.ctx.axes), of_robots=True)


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

    def declared_length(self) -> int | Length | None:
        """How many entries a value of this type has (``None``: not a list, or any number)."""
        return None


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

    def declared_length(self):
        return self.length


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

    def declared_length(self):
        return self.size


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
        t = table(self.name)
        return f"table ({t.title})" if t.kind_key else "table"


@dataclass(frozen=True)
class SubList(Type):
    """A non-empty list of tables described by the schema table ``name``."""

    name: str

    def parse(self, raw, path, scope):
        if not isinstance(raw, list) or not raw:
            fail(path, raw, f"a non-empty list of {table(self.name).title}")
        return tuple(parse(self.name, item, f"{path}[{i}]", scope.ctx) for i, item in enumerate(raw))

    def dump(self, value, ctx):
        return [dump(self.name, v, ctx) for v in value]

    def text(self):
        return f"list of tables ({table(self.name).title})"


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


# ----------------------------------------------------------------------------- the declared tables
#: every declared table by name (filled by :func:`declare`, from :mod:`bilateral.config.declarations`)
TABLES: dict[str, TableSchema] = {}


def declare(*tables: TableSchema) -> None:
    """Add ``tables`` to :data:`TABLES` (a table of the same name is replaced)."""
    for t in tables:
        TABLES[t.name] = t


def table(name: str) -> TableSchema:
    """The declared table ``name``.

    Raises
    ------
    KeyError
        If no table of that name is declared (the tables are declared when
        :mod:`bilateral.config.declarations` is imported).
    """
    try:
        return TABLES[name]
    except KeyError:
        raise KeyError(f"no schema table {name!r} is declared (the tables are declared by importing "
                       "bilateral.config.declarations)") from None


# ----------------------------------------------------------------------------- the generic walk
def field_value(obj: Any, attr: str) -> Any:
    """The attribute ``attr`` of a resolved object (a table of one kind resolves to a dict)."""
    return obj[attr] if isinstance(obj, dict) else getattr(obj, attr)


def parse(name: str, raw: Any, path: str, ctx: Context) -> Any:
    """Validate ``raw`` as the schema table ``name`` found at ``path`` (``""``: the top level)
    of a file, and build the resolved object (:class:`ScenarioError` naming the field otherwise)."""
    t = table(name)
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


def dump(name: str, obj: Any, ctx: Context) -> dict:
    """The resolved object of schema table ``name`` as a TOML-ready table (every default
    written out; an absent optional value left out); :func:`parse` gives ``obj`` back."""
    t = table(name)
    kind = t.kind_of(obj)
    out: dict[str, Any] = {t.kind_key: kind.name} if t.kind_key else {}
    for f in kind.available(ctx):
        value = f.dump(obj, ctx) if f.dump is not None else field_value(obj, f.name)
        if value is None and f.default is None:
            continue  # an optional value left out (solver.step: chosen per scenario)
        out[f.key] = value if f.dump is not None else f.type.dump(value, ctx)
    return out


