"""``bilateral show``: print a scenario resolved (every default filled in), or as written."""

from __future__ import annotations

from bilateral.cli.common import load, scenario_text
from bilateral.cli.exit_codes import EXIT_OK


def run(args) -> int:
    import tomli_w

    from bilateral.config.scenario import scenario_to_dict

    if args.as_written:
        print(scenario_text(args.scenario)[0], end="")
        return EXIT_OK
    sc = load(args.scenario)
    print(f"# {sc.name}, resolved (every default filled in; rerunnable as is)")
    print(tomli_w.dumps(scenario_to_dict(sc)), end="")
    return EXIT_OK
