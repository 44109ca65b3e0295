"""The ``bilateral`` command: thin, every command is a library call plus printing.

:mod:`bilateral.cli.parser` builds the command line; each command is a module of its own name
(``bilateral run`` is :mod:`bilateral.cli.run`, ``bilateral list`` is :mod:`bilateral.cli.listing`)
with a ``run(args) -> int``; :mod:`bilateral.cli.common`, :mod:`bilateral.cli.certificate_text`
and :mod:`bilateral.cli.exit_codes` hold what several commands share. :func:`main` here is the
one place where errors become exit codes.

The library is imported inside the commands that use it, so ``bilateral --help`` and usage
errors load no numpy, pyarrow or compiled core.

Run as the ``bilateral`` process (``main()`` without ``argv``), the cyclic garbage collector
is held off while the library is imported and the scenario parsed (~10^5 objects, all of them
alive until the end: each collection would only traverse them), then those objects are
frozen out of later collections (:func:`gc.freeze`) and the collector runs as usual. At the
end the remaining objects are frozen too, so the interpreter's shutdown does not traverse
them again (0.2-0.3 s of a ~1 s run). ``main(argv)`` called from Python leaves the collector
alone.
"""

from __future__ import annotations

import gc
import sys
import warnings

from bilateral.cli.common import hold_gc, settle_gc
from bilateral.cli.exit_codes import (
    EXIT_CLAIM_DIFFERS,
    EXIT_CODES,
    EXIT_DIVERGED,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_INVALID,
    EXIT_LINK,
    EXIT_NOT_CERTIFIED,
    EXIT_OK,
    EXIT_REPLAY_DIFFERS,
    EXIT_USAGE,
)
from bilateral.cli.parser import DRIVER_CHOICES, build_parser
from bilateral.errors import BilateralError, OutputError, ScenarioError

__all__ = [
    "DRIVER_CHOICES",
    "EXIT_CLAIM_DIFFERS",
    "EXIT_CODES",
    "EXIT_DIVERGED",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "EXIT_INVALID",
    "EXIT_LINK",
    "EXIT_NOT_CERTIFIED",
    "EXIT_OK",
    "EXIT_REPLAY_DIFFERS",
    "EXIT_USAGE",
    "build_parser",
    "main",
]


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one line each, without Python source lines."""
    print(f"bilateral: warning: {message}", file=sys.stderr)


def _internal_error(exc: BaseException) -> int:
    import tempfile
    import traceback

    fd, path = tempfile.mkstemp(prefix="bilateral-error-", suffix=".txt")
    with open(fd, "w") as fh:
        fh.write("".join(traceback.format_exception(exc)))
    print(f"bilateral: internal error: {type(exc).__name__}: {exc}\n  (details written to {path}; please report "
          "them with the command you ran)", file=sys.stderr)
    return EXIT_INTERNAL


def main(argv: list[str] | None = None) -> int:
    """The ``bilateral`` command; ``argv`` defaults to ``sys.argv[1:]`` (then, as the process
    itself, the garbage collector is tuned: see the module docstring). Returns the exit code."""
    if argv is not None:
        return _main(argv)
    hold_gc()
    try:
        return _main(None)
    finally:
        settle_gc()
        gc.freeze()  # the process ends here: its shutdown need not traverse what it leaves


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = _show_warning
            return args.func(args)
    except BrokenPipeError:
        # the reader went away (`bilateral list | head -1`): stop quietly
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt:
        print("bilateral: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print("bilateral: out of memory; shorten the run or raise solver.record_every", file=sys.stderr)
        return EXIT_INVALID
    except BilateralError as exc:  # every error raised on purpose: its message and its class's exit code
        if isinstance(exc, ScenarioError):
            print(f"bilateral: invalid scenario: {exc}", file=sys.stderr)
        elif isinstance(exc, OutputError):
            print(f"bilateral {args.command}: --out {exc}", file=sys.stderr)
        else:
            print(f"bilateral {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # noqa: BLE001 - the last line of defence: no traceback reaches the user
        return _internal_error(exc)


if __name__ == "__main__":
    raise SystemExit(main())
