"""The exit codes of ``bilateral``: an error's is its class's (:mod:`bilateral.errors`), the others are outcomes."""

from __future__ import annotations

from bilateral.errors import LinkError, NotCertifiedError, ScenarioError, UsageError

EXIT_OK = 0
EXIT_INVALID = ScenarioError.exit_code  # an invalid scenario or sweep specification (the message names the field)
EXIT_DIVERGED = 3
EXIT_NOT_CERTIFIED = NotCertifiedError.exit_code
EXIT_CLAIM_DIFFERS = 5
EXIT_REPLAY_DIFFERS = 6
EXIT_LINK = LinkError.exit_code
EXIT_USAGE = UsageError.exit_code  # a wrong command line: unknown option, bad option value, unusable --out
EXIT_INTERNAL = 70  # a bug: the message says where the details were written
EXIT_INTERRUPTED = 130  # SIGINT or SIGTERM
EXIT_CODES = f"""exit codes:
  {EXIT_OK}   ok
  {EXIT_INVALID}   invalid scenario or sweep (the message names the field, the value and what was expected)
  {EXIT_DIVERGED}   the run diverged (run, reproduce, node)
  {EXIT_NOT_CERTIFIED}   Theorem 1 not certified (stability) or no gains exist (tune)
  {EXIT_CLAIM_DIFFERS}   a paper claim differs (reproduce)
  {EXIT_REPLAY_DIFFERS}   a replay differs from its record by more than --tolerance (replay)
  {EXIT_LINK}   the live link failed: no answer, another key, or a peer with another scenario or rate (node, console)
  {EXIT_USAGE}  usage error (unknown option, bad option value, unusable --out folder)
  {EXIT_INTERNAL}  internal error (please report it; the details are written to a file the message names)
  {EXIT_INTERRUPTED} interrupted (Ctrl-C, SIGTERM)"""
