"""``bilateral console``: serve the web page from which a person drives the local robot, live."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from bilateral.cli.common import load
from bilateral.cli.exit_codes import EXIT_LINK, EXIT_OK, EXIT_USAGE


def run(args) -> int:
    try:
        from bilateral.console.server import build_console, is_loopback, serve
    except ImportError as exc:  # pragma: no cover - the console extra
        print(f"bilateral console: {exc}: pip install 'bilateral[console]'", file=sys.stderr)
        return EXIT_USAGE
    from bilateral.config.scenario import ScenarioError
    from bilateral.live.link import BindError, LinkError
    from bilateral.live.netem import parse_address
    from bilateral.live.preflight import TickRateError, check_tick_rate

    try:
        host, port = parse_address(args.bind)
    except ValueError as exc:
        print(f"bilateral console: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if not is_loopback(host):
        if not args.allow_remote:
            print(f"bilateral console: --bind {args.bind} is not a loopback address: anyone who can reach it and "
                  "has the URL's token drives the robot; pass --allow-remote to mean it", file=sys.stderr)
            return EXIT_USAGE
        print(f"bilateral console: WARNING: serving on {host}:{port}, reachable from other machines "
              "(the token in the URL is the only guard; prefer an SSH tunnel to loopback)", file=sys.stderr)
    if not (math.isfinite(args.rate) and 50 <= args.rate <= 10_000):
        print(f"bilateral console: --rate {args.rate!r}: expected ticks per second in [50, 10000]", file=sys.stderr)
        return EXIT_USAGE
    sc = load(args.scenario)
    try:
        check_tick_rate(sc, args.rate)  # refused where the held damping diverges; the page shows the ringing warning
    except TickRateError as exc:
        print(f"bilateral console: {exc}", file=sys.stderr)
        return EXIT_USAGE
    network = None
    given = [args.peer, args.key, args.udp_bind]
    if any(given):
        if not all(given):
            print("bilateral console: --peer, --key and --udp-bind go together (the console as the local node of a "
                  "live pair)", file=sys.stderr)
            return EXIT_USAGE
        from bilateral.live.node import NodeConfig
        from bilateral.live.packets import read_key

        try:
            network = NodeConfig("local", parse_address(args.udp_bind), parse_address(args.peer), read_key(args.key),
                                 Path(args.record_dir), args.rate, link_timeout=args.link_timeout)
        except (ValueError, OSError) as exc:
            print(f"bilateral console: {exc}", file=sys.stderr)
            return EXIT_USAGE
        print(f"bilateral console: waiting for the remote node at {args.peer} ...", flush=True)
    try:
        app = build_console(sc, args.rate, Path(args.record_dir), network)
    except ScenarioError as exc:
        print(f"bilateral console: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (TickRateError, BindError) as exc:
        print(f"bilateral console: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except LinkError as exc:
        print(f"bilateral console: {exc}", file=sys.stderr)
        return EXIT_LINK

    def ready(server):
        print(f"bilateral console: {sc.name} at {args.rate:g} Hz; open\n  http://{host}:{port}/?token={app.token}\n"
              f"  (recordings go to {args.record_dir}/; Ctrl-C stops)", flush=True)
        for warning in getattr(app.console.loop, "warnings", []):
            print(f"bilateral console: warning: {warning}", file=sys.stderr)

    serve(app, host, port, ready)
    return EXIT_OK
