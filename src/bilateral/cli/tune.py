"""``bilateral tune``: gains meeting Theorem 1 with a margin, optionally written to a scenario file."""

from __future__ import annotations

import sys
from pathlib import Path

from bilateral.cli.certificate_text import certificate_table
from bilateral.cli.common import load, scenario_text, unwritable_file
from bilateral.cli.exit_codes import EXIT_NOT_CERTIFIED, EXIT_OK, EXIT_USAGE


def _change(old: float, new: float) -> str:
    return f"{old:.6g} -> {new:.6g} ({(new - old) / old * 100:+.1f} %)" if old else f"{old:.6g} -> {new:.6g}"


def run(args) -> int:
    from bilateral.analysis.stability import tune

    sc = load(args.scenario)
    try:
        tuned, cert = tune(sc, args.margin, bounds=args.bounds, rate=args.rate)
    except ValueError as exc:
        print(f"bilateral tune: {exc}", file=sys.stderr)
        return EXIT_NOT_CERTIFIED
    old, c = sc.controller, tuned.controller
    loop = "" if args.rate is None else f" (sampled loop at {args.rate:g} Hz)"
    print(f"gains meeting Theorem 1 with a {args.margin * 100:g} % margin for {sc.name}{loop}:")
    if args.rate is not None:
        print(f"  phi set by {cert.quantities['tune_limited_by']}")
    for name, before, after in (("phi", old.phi, c.phi), ("sigma_local", old.sigma_local, c.sigma_local),
                                ("sigma_remote", old.sigma_remote, c.sigma_remote)):
        print(f"  {name:13s} " + ", ".join(_change(b, a) for b, a in zip(before, after)))
    print(certificate_table(cert))
    if args.rate is not None and not cert.holds:  # never written: the sampled certificate refuses them
        print(f"bilateral tune: no gains found that the sampled certificate at {args.rate:g} Hz accepts: "
              f"{cert.verdict}", file=sys.stderr)
        return EXIT_NOT_CERTIFIED
    if args.write:
        from bilateral.io.writers import retuned_toml, write_text_atomic

        target = Path(args.write)
        if problem := unwritable_file(target, args.force, "--write"):
            print(f"bilateral tune: {problem}", file=sys.stderr)
            return EXIT_USAGE
        text, folder = scenario_text(args.scenario)
        new_text = retuned_toml(text, c, source_dir=folder, target_dir=target.resolve().parent)
        write_text_atomic(target, new_text)
        if load(str(target)).controller != c:  # the written file must give the tuned gains back
            raise RuntimeError(f"{target}: the written scenario does not give the tuned gains back")
        print(f"  wrote {target} (only the controller gains changed)")
    return EXIT_OK
