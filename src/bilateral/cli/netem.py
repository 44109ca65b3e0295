"""``bilateral netem``: emulate the scenario's network between two live nodes (a UDP relay)."""

from __future__ import annotations

import math
import sys

from bilateral.cli.common import load
from bilateral.cli.exit_codes import EXIT_OK, EXIT_USAGE


def run(args) -> int:
    from bilateral.live.netem import UdpRelay, parse_address

    sc = load(args.scenario)
    try:
        local, remote, bind_local, bind_remote = (parse_address(a) for a in (args.local, args.remote, args.bind_local,
                                                                             args.bind_remote))
    except ValueError as exc:
        print(f"bilateral netem: {exc}", file=sys.stderr)
        return EXIT_USAGE
    seed = sc.seed if args.seed is None else args.seed
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print(f"bilateral netem: --duration {args.duration!r}: expected a finite number of seconds > 0 (or none: "
              "until Ctrl-C)", file=sys.stderr)
        return EXIT_USAGE
    try:
        relay = UdpRelay(local, remote, bind_local, bind_remote, sc.network.link_model(sc.forward),
                         sc.network.link_model(sc.backward), seed)
    except OSError as exc:
        print(f"bilateral netem: cannot bind {args.bind_local} / {args.bind_remote}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    bl, br = relay.addresses
    print(f"netem {sc.name}: local node -> {bl[0]}:{bl[1]} -> remote node {args.remote}; remote node -> "
          f"{br[0]}:{br[1]} -> local node {args.local} (seed {seed}; Ctrl-C stops)", flush=True)
    try:
        relay.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        relay.stop()
    for name, link in (("forward", relay.forward), ("backward", relay.backward)):
        print(f"  {name}: " + ", ".join(f"{k} {v}" for k, v in sorted(link.counts.items())))
    return EXIT_OK
