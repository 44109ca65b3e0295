"""``bilateral init``: write a commented scenario template to start from."""

from __future__ import annotations

import sys
from pathlib import Path

from bilateral.cli.common import load, unwritable_file
from bilateral.cli.exit_codes import EXIT_OK, EXIT_USAGE


def run(args) -> int:
    from importlib import resources

    name = Path(args.name).name.removesuffix(".toml")
    target = Path(args.name if args.name.endswith(".toml") else f"{args.name}.toml")
    if problem := unwritable_file(target, args.force, "NAME"):
        print(f"bilateral init: {problem}", file=sys.stderr)
        return EXIT_USAGE
    text = resources.files("bilateral.templates").joinpath("scenario.toml").read_text().replace("__NAME__", name)
    from bilateral.io.writers import write_text_atomic

    write_text_atomic(target, text)
    load(str(target))  # the template is a valid scenario
    print(f"wrote {target}: a commented scenario; next: bilateral stability {target}; "
          f"bilateral run {target} --out runs/{name}")
    return EXIT_OK
