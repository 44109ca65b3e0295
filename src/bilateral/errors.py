"""One error hierarchy: every error bilateral raises on purpose is a :class:`BilateralError`, and
its class carries the command line's exit code (``exit_code``; :func:`bilateral.cli.main` maps
them in one place, the codes are listed by ``bilateral --help``). A leaf module: every layer may
raise these, none of them imports anything.

=========================== ==== ===========================================================
class                       exit what
=========================== ==== ===========================================================
:class:`ScenarioError`      2    an invalid scenario (the message names the field, the value
                                 and what was expected)
:class:`ResourceError`      2    a run that would need more memory or time than allowed
:class:`SweepError`         2    an invalid sweep specification
:class:`NotCertifiedError`  4    a live side that refuses to move: its sampled loop is not
                                 certified at its rate
:class:`LinkError`          7    a live link that cannot be set up or used
:class:`UsageError`         64   a value on the command line or a folder that cannot be used
:class:`OutputError`        64   an output folder that cannot be used
:class:`BindError`          64   this side's own address cannot be bound
:class:`RecordError`        64   a folder that is not a usable record
:class:`DriverError`        64   a robot driver that cannot run these settings
:class:`TickRateError`      64   a tick rate or duration a live side refuses
=========================== ==== ===========================================================
"""

from __future__ import annotations

__all__ = ["BilateralError", "BindError", "DriverError", "LinkError", "NotCertifiedError", "OutputError",
           "RecordError", "ResourceError", "ScenarioError", "SweepError", "TickRateError", "UsageError"]


class BilateralError(Exception):
    """Every error bilateral raises on purpose; ``exit_code`` is the command line's."""

    exit_code = 70


class ScenarioError(BilateralError, ValueError):
    """An invalid scenario file; the message names the field, the value and what was expected."""

    exit_code = 2


class ResourceError(ScenarioError):
    """The run would need more memory than allowed; the message says how much and why."""


class SweepError(BilateralError, ValueError):
    """An invalid sweep specification (names the option, the value and the expectation)."""

    exit_code = 2


class NotCertifiedError(BilateralError, ValueError):
    """A live side refuses to move: Theorem 1 does not certify the scenario's sampled loop at the
    side's tick rate (the message names the failing conditions and the ways out)."""

    exit_code = 4


class LinkError(BilateralError):
    """A live link that cannot be set up or used: an address that cannot be bound or resolved, a
    peer that does not answer, answers under another key, runs another scenario or rate. The
    message says which and what to do."""

    exit_code = 7


class UsageError(BilateralError, ValueError):
    """A value given on the command line, or a file or folder named there, that cannot be used."""

    exit_code = 64


class OutputError(UsageError):
    """An output folder that cannot be used (the message names the path and why)."""


class BindError(LinkError):
    """This side's own address cannot be bound: in use, not of this machine, not resolvable."""

    exit_code = 64


class RecordError(UsageError):
    """A folder that is not a usable node record, or two records that are not one pair; the
    message names the folder and what is wrong."""


class DriverError(UsageError):
    """A driver that cannot run this scenario or these settings; the message says why."""


class TickRateError(UsageError):
    """A tick rate or duration a live side refuses; the message names the option, the value and
    what was expected."""
