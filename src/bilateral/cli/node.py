"""``bilateral node``: run one side of the closed loop live, over UDP, in real time."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from bilateral.cli.common import load
from bilateral.cli.exit_codes import EXIT_DIVERGED, EXIT_INTERRUPTED, EXIT_LINK, EXIT_OK, EXIT_USAGE


def run(args) -> int:
    from bilateral.live.netem import parse_address
    from bilateral.live.node import NodeConfig, run_node
    from bilateral.live.packets import read_key

    sc = load(args.scenario)
    try:
        bind, peer = parse_address(args.bind), parse_address(args.peer)
        key = read_key(args.key)
    except (ValueError, OSError) as exc:
        print(f"bilateral node: {exc}", file=sys.stderr)
        return EXIT_USAGE
    for name, value in (("--duration", args.duration), ("--link-timeout", args.link_timeout),
                        ("--handshake-timeout", args.handshake_timeout),
                        ("--max-age", 1.0 if args.max_age is None else args.max_age)):
        if not (math.isfinite(value) and value > 0):
            print(f"bilateral node: {name} {value!r}: expected a finite number > 0", file=sys.stderr)
            return EXIT_USAGE
    cfg = NodeConfig(args.side, bind, peer, key, Path(args.out), args.rate, args.duration, args.link_timeout,
                     args.handshake_timeout, realtime=not args.no_realtime, max_age=args.max_age, driver=args.driver,
                     uncertified=args.uncertified)
    summary = run_node(sc, cfg)  # its errors (not certified, rate, address, driver, link): their exit codes
    late = summary["lateness"]
    print(f"{args.side} node: {summary['message']}: {summary['ticks']} ticks to t = {summary['t_final']:.3f} s, "
          f"lateness p50 {late['p50'] * 1e6:.0f} us, p99 {late['p99'] * 1e6:.0f} us, max {late['max'] * 1e6:.0f} us, "
          f"{summary['missed_deadlines']} missed deadlines, watchdog trips {summary['watchdog_trips']}, "
          f"{summary['too_old_ticks']} ticks with a packet older than {summary['max_age']:.4g} s (dropped), "
          f"{summary['beyond_certified_ticks']} beyond the certified {summary['certified_delay']:.4g} s (used); "
          f"packets {summary['packets']}; wrote {args.out}/")
    return {"diverged": EXIT_DIVERGED, "interrupted": EXIT_INTERRUPTED,
            "robot_error": EXIT_LINK}.get(summary["status"], EXIT_OK)
