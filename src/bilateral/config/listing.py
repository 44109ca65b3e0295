"""The listing of ``bilateral list``: every table, kind and key of the scenario file, read from
the declarations (:mod:`bilateral.config.declarations`), as rows (:func:`describe`, the
``--json`` output) or as text (:func:`listing_text`)."""

from __future__ import annotations

from typing import Any

from bilateral.config.declarations import TABLES
from bilateral.config.schema import Choice, Field, join

__all__ = ["describe", "listing_text"]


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
