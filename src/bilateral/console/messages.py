"""The messages a console page may send, validated before anything acts on them.

Every message is a JSON object of at most :data:`MAX_MESSAGE_BYTES` bytes with a ``type`` and the
fields of that type, each checked for its type and range; ``NaN``, ``Infinity``, unknown types,
unknown or missing fields, booleans where numbers are expected, and out-of-range values are
refused with a :class:`MessageError` naming the field, the value and what was expected. Nothing
in a message is executed or used as a path: a scenario is chosen by a name from a fixed list.

Types (SI units):

* ``{"type": "drag", "id": int, "target": [x, y] | [x, y, z] | null, "sent": number?}`` -- the point the
  person drags the local end effector towards [m] (``null``: released), one coordinate per task
  axis of the scene running (a :class:`TargetDimensionError` otherwise, when the caller gives the
  scene's ``task_dim``); ``id`` increases, ``sent`` is the page's clock [ms], echoed for latency
  measurements;
* ``{"type": "pause"}``, ``{"type": "resume"}``, ``{"type": "reset"}``;
* ``{"type": "settings", "delay_offset", "delay_amplitude", "phi", "sigma_local",
  "sigma_remote"}`` -- [s], [s], [N/m], [N m s/rad], [N m s/rad]; each gain is the largest entry
  of its vector, the scenario's per-axis and per-joint ratios kept
  (:class:`bilateral.console.loop.ConsoleSettings`);
* ``{"type": "scenario", "name": str}`` -- one of the console's scenarios;
* ``{"type": "record", "action": "start" | "stop"}``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

__all__ = ["MAX_MESSAGE_BYTES", "RANGES", "Message", "MessageError", "TargetDimensionError", "parse_message"]

#: the largest message accepted [bytes]
MAX_MESSAGE_BYTES = 4096
#: the largest coordinate of a drag target [m]
MAX_TARGET = 10.0
#: (low, high) of each settings field; ``delay_amplitude`` must also be <= ``delay_offset``
RANGES = {
    "delay_offset": (0.0, 1.0),
    "delay_amplitude": (0.0, 1.0),
    "phi": (0.01, 200.0),
    "sigma_local": (0.01, 1000.0),
    "sigma_remote": (0.01, 1000.0),
}
_FIELDS = {
    "drag": ({"type", "id", "target"}, {"sent"}),
    "pause": ({"type"}, set()),
    "resume": ({"type"}, set()),
    "reset": ({"type"}, set()),
    "settings": ({"type", *RANGES}, set()),
    "scenario": ({"type", "name"}, set()),
    "record": ({"type", "action"}, set()),
}


class MessageError(ValueError):
    """A message refused; the text says which field and why."""


class TargetDimensionError(MessageError):
    """A well-formed drag whose target has the wrong number of coordinates for the scene running
    (e.g. a page still sending 2-D targets just after a switch to a 3-D scene): refused, but not
    hostile."""


@dataclass(frozen=True)
class Message:
    """A validated message: ``type`` and its checked ``fields``."""

    type: str
    fields: dict[str, Any]


def _refuse_constant(name: str):
    raise MessageError(f"the number {name} is not accepted: expected finite numbers")


def _number(name: str, value, low: float | None = None, high: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError(f"{name} = {value!r}: expected a number")
    x = float(value)
    if not math.isfinite(x):
        raise MessageError(f"{name} = {value!r}: expected a finite number")
    if (low is not None and x < low) or (high is not None and x > high):
        raise MessageError(f"{name} = {x!r}: expected a number in [{low}, {high}]")
    return x


def parse_message(text, scenarios: tuple[str, ...] = (), task_dim: int | None = None) -> Message:
    """Validate one message from a page.

    Parameters
    ----------
    text : str or bytes
        The message as received.
    scenarios : tuple of str
        The names a ``scenario`` message may choose.
    task_dim : int, optional
        The task-space dimension of the scene running (2 or 3): a drag target must have that many
        coordinates. None: 2 or 3 accepted.

    Raises
    ------
    TargetDimensionError
        On a drag target of another dimension than ``task_dim``.
    MessageError
        On anything else but a well-formed message of a known type.
    """
    if isinstance(text, bytes):
        if len(text) > MAX_MESSAGE_BYTES:
            raise MessageError(f"message of {len(text)} bytes: expected at most {MAX_MESSAGE_BYTES}")
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise MessageError("message is not UTF-8 text") from None
    if not isinstance(text, str):
        raise MessageError(f"message of type {type(text).__name__}: expected JSON text")
    if len(text.encode("utf-8", "surrogatepass")) > MAX_MESSAGE_BYTES:
        raise MessageError(f"message longer than {MAX_MESSAGE_BYTES} bytes")
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except MessageError:
        raise
    except (ValueError, RecursionError) as exc:
        raise MessageError(f"message is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise MessageError(f"message is a {type(data).__name__}: expected a JSON object")
    kind = data.get("type")
    if not isinstance(kind, str) or kind not in _FIELDS:
        raise MessageError(f"type = {kind!r}: expected one of {', '.join(sorted(_FIELDS))}")
    required, optional = _FIELDS[kind]
    keys = set(data)
    if missing := required - keys:
        raise MessageError(f"{kind} message: missing field(s) {', '.join(sorted(missing))}")
    if extra := keys - required - optional:
        raise MessageError(f"{kind} message: unknown field(s) {', '.join(sorted(map(str, extra)))}")
    fields: dict[str, Any] = {}
    if kind == "drag":
        i = data["id"]
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < 2**53:
            raise MessageError(f"id = {i!r}: expected an integer in [0, 2^53)")
        fields["id"] = i
        target = data["target"]
        if target is not None:
            if not isinstance(target, list) or len(target) not in (2, 3):
                raise MessageError(f"target = {target!r}: expected [x, y] or [x, y, z] in metres, or null")
            target = tuple(_number(f"target[{i}]", v, -MAX_TARGET, MAX_TARGET) for i, v in enumerate(target))
            if task_dim is not None and len(target) != task_dim:
                axes = ", ".join(("x", "y", "z")[:task_dim])
                raise TargetDimensionError(f"target = {list(target)!r}: expected {task_dim} coordinates [{axes}] in "
                                           f"metres (the scene running has a {task_dim}-D task space), or null")
        fields["target"] = target
        if "sent" in data:
            fields["sent"] = _number("sent", data["sent"], -1e15, 1e15)
    elif kind == "settings":
        for name, (low, high) in RANGES.items():
            fields[name] = _number(name, data[name], low, high)
        if fields["delay_amplitude"] > fields["delay_offset"]:
            raise MessageError(f"delay_amplitude = {fields['delay_amplitude']} s: expected at most delay_offset = "
                               f"{fields['delay_offset']} s (the delay never below 0)")
    elif kind == "scenario":
        name = data["name"]
        if not isinstance(name, str) or name not in scenarios:
            raise MessageError(f"name = {name!r}: expected one of {', '.join(scenarios)}")
        fields["name"] = name
    elif kind == "record":
        action = data["action"]
        if action not in ("start", "stop"):
            raise MessageError(f"action = {action!r}: expected 'start' or 'stop'")
        fields["action"] = action
    return Message(kind, fields)
