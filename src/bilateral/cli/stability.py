"""``bilateral stability``: print the Theorem 1 certificate of a scenario (no simulation)."""

from __future__ import annotations

import json

from bilateral.cli.certificate_text import certificate_table
from bilateral.cli.common import load


def run(args) -> int:
    from bilateral.analysis.stability import certify

    cert = certify(load(args.scenario, args.duration), bounds=args.bounds, rate=args.rate)
    if args.json:
        from bilateral.io.writers import _clean

        print(json.dumps(_clean(cert.to_dict()), indent=2))
    else:
        print(certificate_table(cert))
    return 0 if cert.holds else 4
