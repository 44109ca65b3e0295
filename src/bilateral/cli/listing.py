"""``bilateral list``: the registered scenarios, models, profiles, controllers and their parameters."""

from __future__ import annotations

import json

from bilateral.cli.common import scenario_names


def run(args) -> int:
    from bilateral.config.listing import describe, listing_text
    from bilateral.config.scenario import LIVE_SCENARIOS

    if getattr(args, "json", False):
        print(json.dumps({"scenarios": list(scenario_names()), "live_scenarios": list(LIVE_SCENARIOS),
                          "fields": describe()}, indent=2))
        return 0
    print(f"scenarios: {', '.join(scenario_names())}")
    print(f"live scenarios (a real arm: bilateral node ... --driver): {', '.join(LIVE_SCENARIOS)}\n")
    print(listing_text(), end="")
    return 0
