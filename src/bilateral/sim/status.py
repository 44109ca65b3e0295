"""The statuses a run of the compiled core's integrators ends with (``src/core/closed_loop.hpp``,
``Status``), by name: read from the core, so the two cannot disagree."""

from __future__ import annotations

from bilateral import _core

__all__ = ["STATUS_EXPLODED", "STATUS_FINISHED", "STATUS_NEEDS_ROOM", "STATUS_NONFINITE", "STATUS_RUNNING",
           "STATUS_STEP_TOO_SMALL"]

_CODES = dict(_core.status_codes())
STATUS_RUNNING: int = _CODES["running"]
STATUS_FINISHED: int = _CODES["finished"]
STATUS_NONFINITE: int = _CODES["nonfinite"]  # the state left the finite numbers
STATUS_EXPLODED: int = _CODES["exploded"]  # a joint rate exceeded solver.divergence_rate
STATUS_STEP_TOO_SMALL: int = _CODES["step_too_small"]  # the adaptive step collapsed
STATUS_NEEDS_ROOM: int = _CODES["needs_room"]  # the adaptive step history is full: enlarge it and continue
