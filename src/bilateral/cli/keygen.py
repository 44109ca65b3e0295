"""``bilateral keygen``: write a random key for authenticating live packets (an owner-only file)."""

from __future__ import annotations

import sys

from bilateral.cli.exit_codes import EXIT_OK, EXIT_USAGE


def run(args) -> int:
    from bilateral.live.packets import keygen

    try:
        path = keygen(args.file)
    except FileExistsError:
        print(f"bilateral keygen: {args.file} exists; a key is never overwritten (remove it first)", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {path} (a random 256-bit key, readable by you only): give both nodes the same file")
    return EXIT_OK
