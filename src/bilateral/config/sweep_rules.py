"""The sweep's override rules, read from the declarations (:mod:`bilateral.config.declarations`):
the table at a dotted file path (:func:`table_at`), its kinds (:func:`kinds`, :func:`kind_key`),
which keys a kind takes (:func:`kind_keys`) and which of them carry over when ``kind`` changes
(:func:`switch_kind`), for :mod:`bilateral.batch.sweep`."""

from __future__ import annotations

from typing import Any

from bilateral.config.declarations import TABLES
from bilateral.config.schema import Sub, TableSchema

__all__ = ["kind_key", "kind_keys", "kinds", "switch_kind", "table_at"]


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
