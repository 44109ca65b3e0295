"""The ``bilateral`` command line: the argparse parser of every command, its help texts and argument types."""

from __future__ import annotations

import argparse
import math
import sys

from bilateral.cli import (
    compare,
    console,
    init,
    keygen,
    listing,
    netem,
    node,
    replay,
    report,
    reproduce,
    run,
    show,
    stability,
    sweep,
    tune,
)
from bilateral.cli.exit_codes import EXIT_CODES, EXIT_NOT_CERTIFIED, EXIT_USAGE

#: the robot drivers of ``bilateral node --driver`` (bilateral.live.drivers.DRIVER_KINDS; a test keeps them
#: equal, written out so that ``--help`` imports no numerical library)
DRIVER_CHOICES = ("simulated", "mujoco", "franka")


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors on their own exit code and examples kept as written."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: usage error: {message}\n")


def _integer_at_least(low: int):
    """An argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {low}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {low}")
        return value
    return parse


_positive_int = _integer_at_least(1)
_seed = _integer_at_least(0)


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number in [0, 1)") from None
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number in [0, 1)")
    return value


def _tick_rate(text: str) -> float:
    """An argparse type: a tick rate [Hz], a finite number in [1, 10000]."""
    from bilateral.analysis.stability import MAX_RATE, MIN_RATE

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and MIN_RATE <= value <= MAX_RATE):
        raise argparse.ArgumentTypeError(f"{text!r}: expected ticks per second, a finite number in "
                                         f"[{MIN_RATE:g}, {MAX_RATE:g}] Hz")
    return value


def _examples(*lines: str) -> str:
    return "examples:\n" + "\n".join(f"  {line}" for line in lines)


def build_parser() -> argparse.ArgumentParser:
    from bilateral import __version__

    p = _Parser(prog="bilateral", description="Bilateral teleoperation under time-varying delay and actuator "
                "saturation: simulate, certify (Theorem 1), tune, sweep, compare, reproduce the paper.",
                epilog=_examples("bilateral list", "bilateral run paper-s3 --out runs/s3",
                                 "bilateral stability paper-s3") + "\n\n" + EXIT_CODES)
    p.add_argument("--version", action="version", version=f"bilateral {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    scenario_help = "a shipped scenario name (see `bilateral list`) or a scenario TOML file"
    memory_help = "refuse a run needing more memory than this [GiB] (default: half the machine's memory)"

    r = sub.add_parser("run", help="simulate a scenario; write data, summary and figures",
                       epilog=_examples("bilateral run paper-s3 --out runs/s3",
                                        "bilateral run my-setup.toml --out runs/mine --duration 20 --no-figures"))
    r.add_argument("scenario", help=scenario_help)
    r.add_argument("--out", required=True, help="output folder (replaced atomically; created if missing)")
    r.add_argument("--duration", type=float, help="override the duration [s]")
    r.add_argument("--step", type=float, help="run with RK4 at this fixed step [s] (default: the adaptive method)")
    r.add_argument("--no-figures", action="store_true", help="skip PNG figures and the GIF")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--max-memory", type=float, metavar="GIB", help=memory_help)
    r.set_defaults(func=run.run)

    s = sub.add_parser("stability", help="Theorem 1 certificate of a scenario (no simulation)",
                       epilog=_examples("bilateral stability paper-s3", "bilateral stability my-setup.toml --json"))
    s.add_argument("scenario", help=scenario_help)
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("--duration", type=float, help="override the duration [s] (delay bounds are taken over the run)")
    s.add_argument("--bounds", choices=("proven", "sampled"), default="proven",
                   help="a URDF robot's model bounds: proven over its joint limits (default; seconds) or "
                        "sampled (faster, and the verdict says it is not a proof)")
    s.add_argument("--rate", type=_tick_rate, metavar="HZ",
                   help="certify the sampled loop of a live side ticking at this rate [Hz], in [1, 10000]: each "
                        "one-way delay + 2/rate and the zero-order-hold conditions (docs/sampled-loop.md)")
    s.set_defaults(func=stability.run)

    t = sub.add_parser("tune", help="gains meeting Theorem 1 with a margin",
                       epilog=_examples("bilateral tune paper-s1 --margin 0.05",
                                        "bilateral tune my-setup.toml --write tuned.toml"))
    t.add_argument("scenario", help=scenario_help)
    t.add_argument("--margin", type=_fraction, default=0.05,
                   help="relative margin on both conditions, in [0, 1) (default 0.05)")
    t.add_argument("--write", metavar="FILE", help="write the scenario with the tuned gains to this TOML file "
                   "(the file as written, only the gains changed)")
    t.add_argument("--bounds", choices=("proven", "sampled"), default="proven",
                   help="a URDF robot's model bounds: proven (default) or sampled (not a proof)")
    t.add_argument("--force", action="store_true", help="with --write: overwrite an existing file")
    t.add_argument("--rate", type=_tick_rate, metavar="HZ",
                   help="gains for the sampled loop at this tick rate [Hz], in [1, 10000] (the certificate of "
                        "`bilateral stability --rate`)")
    t.set_defaults(func=tune.run)

    sw = sub.add_parser("sweep", help="parameter sweep / Monte Carlo on Dask, resumable",
                        epilog=_examples(
                            "bilateral sweep paper-s1 --vary controller.phi=0.25:6:24 --out sweeps/phi",
                            "bilateral sweep paper-s1 --vary channel.forward.kind=random --seeds 200 --out sweeps/mc"))
    sw.add_argument("scenario", help=scenario_help)
    sw.add_argument("--vary", action="append", metavar="PATH=START:STOP:COUNT|PATH=v1,v2,...",
                    help="a varied field (repeatable: the grid is the product)")
    sw.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field at every point")
    sw.add_argument("--seeds", type=_positive_int, help="repeat each point with seeds 0..N-1 of every random part")
    sw.add_argument("--out", required=True, help="output directory (rerun the same command to resume)")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a local cluster)")
    sw.add_argument("--workers", type=_positive_int, help="local worker processes (default: all cores)")
    sw.add_argument("--batch-size", type=_positive_int,
                    help="points per task (default: ~4 tasks per worker, at most 64)")
    sw.add_argument("--duration", type=float, help="override the duration [s]")
    sw.add_argument("--no-figures", action="store_true", help="skip the sweep figures")
    sw.add_argument("--color", default="status", metavar="COLUMN",
                    choices=("status", "final_position_error", "time_to_converge_1mm", "peak_position_error",
                             "saturated_fraction_local", "saturated_fraction_remote", "lyapunov_largest_increase",
                             "margin_31_local", "margin_31_remote", "margin_38", "margin_38_per_joint",
                             "point_seconds"),
                    help="what the heatmap's cells show: status (default: the outcome, or the fraction converged), "
                         "or a results column on a colour bar: final_position_error, time_to_converge_1mm, "
                         "peak_position_error, saturated_fraction_local, saturated_fraction_remote, "
                         "lyapunov_largest_increase, margin_31_local, margin_31_remote, margin_38, "
                         "margin_38_per_joint, point_seconds")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=sweep.run)

    cp = sub.add_parser("compare", help="one scenario under several controllers, figures overlaid",
                        epilog=_examples(
                            "bilateral compare paper-s1 --controllers npd,pd,wave,tdpa --out runs/cmp",
                            "bilateral compare paper-s3 --controllers npd,wave,tdpa --out runs/cmp-wall"))
    cp.add_argument("scenario", help=scenario_help)
    cp.add_argument("--controllers", default="npd,pd",
                    help="comma-separated: npd, pd, npd-nosubtask, wave, tdpa, pd-joint (same joints on both sides)")
    cp.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field")
    cp.add_argument("--out", required=True, help="output folder")
    cp.add_argument("--duration", type=float, help="override the duration [s]")
    cp.add_argument("--quiet", action="store_true", help="no progress bar")
    cp.set_defaults(func=compare.run)

    kg = sub.add_parser("keygen", help="write a random key for authenticating live packets (owner-only file)",
                        epilog=_examples("bilateral keygen link.key"))
    kg.add_argument("file", help="the key file to create (refused if it exists)")
    kg.set_defaults(func=keygen.run)

    nd = sub.add_parser("node", help="run one side of the closed loop live, over UDP, in real time",
                        epilog=_examples("bilateral keygen link.key",
                                         "bilateral node local paper-s1 --bind 127.0.0.1:9001 --peer 127.0.0.1:9101 "
                                         "--key link.key --out runs/live-local",
                                         "bilateral node remote paper-s1 --bind 127.0.0.1:9002 --peer 127.0.0.1:9102 "
                                         "--key link.key --out runs/live-remote"))
    nd.add_argument("side", choices=("local", "remote"), help="which robot this node runs")
    nd.add_argument("scenario", help="the scenario (planar or URDF robots)")
    nd.add_argument("--driver", choices=DRIVER_CHOICES, default=None,
                    help="the robot this node drives (default: the scenario's [local|remote.driver], else simulated)")
    nd.add_argument("--bind", required=True, metavar="ADDR:PORT", help="this node's address")
    nd.add_argument("--peer", required=True, metavar="ADDR:PORT",
                    help="where to send (the other node, or the emulator's --bind-local/--bind-remote)")
    nd.add_argument("--key", required=True, help="the shared key file (bilateral keygen)")
    nd.add_argument("--out", required=True, help="folder for trajectory.parquet and summary.json")
    nd.add_argument("--rate", type=float, default=1000.0, help="ticks per second [Hz] (default 1000)")
    nd.add_argument("--duration", type=float, default=10.0, help="seconds to run (default 10)")
    nd.add_argument("--link-timeout", type=float, default=0.1,
                    help="seconds without a valid packet before the watchdog drops the coordination force")
    nd.add_argument("--no-realtime", action="store_true",
                    help="do not ask for SCHED_FIFO scheduling of the loop (asked by default; granted to root)")
    nd.add_argument("--handshake-timeout", type=float, default=30.0, metavar="S",
                    help="seconds to wait for the other node at the start (default 30)")
    nd.add_argument("--max-age", type=float, default=None, metavar="S",
                    help="the oldest peer packet acted on [s] (default: the certified one-way delay plus a tick "
                         "and --link-timeout; older, the coordination force is dropped)")
    nd.add_argument("--uncertified", action="store_true",
                    help="run even when Theorem 1 does not certify the sampled loop at --rate (refused otherwise, "
                         f"exit {EXIT_NOT_CERTIFIED}; summary.json keeps the certificate and this flag)")
    nd.set_defaults(func=node.run)

    co = sub.add_parser("console", help="a person drives the local robot from a web page, live (server + page)",
                        epilog=_examples("bilateral console paper-s1",
                                         "bilateral console my-setup.toml --bind 127.0.0.1:8800 "
                                         "--record-dir runs/console"))
    co.add_argument("scenario", help="the scenario (planar or URDF robots)")
    co.add_argument("--bind", default="127.0.0.1:8765", metavar="ADDR:PORT",
                    help="where to serve the page (default 127.0.0.1:8765, loopback)")
    co.add_argument("--allow-remote", action="store_true",
                    help="allow a non-loopback --bind (prints a warning: the URL's token is then the only guard)")
    co.add_argument("--rate", type=float, default=1000.0, help="ticks per second of the loop [Hz] (default 1000)")
    co.add_argument("--record-dir", default="console-runs",
                    help="where recorded runs are written (default console-runs/)")
    co.add_argument("--peer", metavar="ADDR:PORT",
                    help="drive a remote robot in another process: the remote node's (or bilateral netem's) address")
    co.add_argument("--key", help="with --peer: the pair's key file (bilateral keygen)")
    co.add_argument("--udp-bind", metavar="ADDR:PORT", help="with --peer: this end's UDP address")
    co.add_argument("--link-timeout", type=float, default=0.1,
                    help="with --peer: seconds without a valid packet before the watchdog drops the coordination force")
    co.set_defaults(func=console.run)

    lr = sub.add_parser("report", help="figures of a live pair: positions, error, packet ages, tick lateness",
                        epilog=_examples("bilateral report runs/live-l runs/live-r --out runs/live-report"))
    lr.add_argument("local", help="the local node's --out folder")
    lr.add_argument("remote", help="the remote node's --out folder")
    lr.add_argument("--out", required=True, help="folder for the figures and the merged summary (apart from the "
                    "records)")
    lr.set_defaults(func=report.run)

    rp2 = sub.add_parser("replay", help="re-run a live pair offline from its records (to round-off)",
                         epilog=_examples("bilateral replay runs/live-l runs/live-r --out runs/replayed"))
    rp2.add_argument("local", help="the local node's --out folder")
    rp2.add_argument("remote", help="the remote node's --out folder")
    rp2.add_argument("--out", required=True,
                     help="folder for local/ and remote/ of the replay (apart from the records)")
    rp2.add_argument("--tolerance", type=float, default=1e-9, metavar="TOL",
                     help="the largest joint difference from the record accepted [rad, rad/s] (default 1e-9; "
                          "above it the exit code is 6)")
    rp2.set_defaults(func=replay.run)

    ne = sub.add_parser("netem", help="emulate the scenario's network between two live nodes (a UDP relay)",
                        epilog=_examples("bilateral netem paper-s1 --local 127.0.0.1:9001 --remote 127.0.0.1:9002",
                                         "bilateral netem my-setup.toml --local 127.0.0.1:9001 --remote "
                                         "127.0.0.1:9002 --bind-local 127.0.0.1:9101 --duration 60"))
    ne.add_argument("scenario", help="its channel delays and [network] (jitter, loss, duplication, reordering)")
    ne.add_argument("--local", required=True, metavar="ADDR:PORT", help="the local node's address")
    ne.add_argument("--remote", required=True, metavar="ADDR:PORT", help="the remote node's address")
    ne.add_argument("--bind-local", default="127.0.0.1:9101", metavar="ADDR:PORT",
                    help="where the local node sends (default 127.0.0.1:9101)")
    ne.add_argument("--bind-remote", default="127.0.0.1:9102", metavar="ADDR:PORT",
                    help="where the remote node sends (default 127.0.0.1:9102)")
    ne.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    ne.add_argument("--seed", type=_seed, default=None,
                    help="seed of the link's randomness, an integer >= 0 (default: the scenario's)")
    ne.set_defaults(func=netem.run)

    it = sub.add_parser("init", help="write a commented scenario template to start from",
                        epilog=_examples("bilateral init my-setup", "bilateral run my-setup.toml --out runs/mine"))
    it.add_argument("name", help="name of the scenario; the file NAME.toml is written in the current folder")
    it.add_argument("--force", action="store_true", help="overwrite an existing file")
    it.set_defaults(func=init.run)

    sh = sub.add_parser("show", help="print a scenario resolved (defaults filled in), or as written",
                        epilog=_examples("bilateral show paper-s3", "bilateral show paper-s3 --as-written"))
    sh.add_argument("scenario", help=scenario_help)
    sh.add_argument("--as-written", action="store_true", help="the file as written, with its comments")
    sh.set_defaults(func=show.run)

    ls = sub.add_parser("list", help="registered scenarios, models, profiles, controllers and their parameters",
                        epilog=_examples("bilateral list", "bilateral list --json"))
    ls.add_argument("--json", action="store_true", help="machine-readable: one row per table, kind and key")
    ls.set_defaults(func=listing.run)

    rp = sub.add_parser("reproduce", help="run the paper's three scenarios and panda-wall; check the claims",
                        epilog=_examples("bilateral reproduce --out runs"))
    rp.add_argument("--out", default="runs", help="output folder (one sub-folder per scenario and REPORT.md)")
    rp.add_argument("--duration", type=float, help="override the duration [s] (claims assume 150 s)")
    rp.add_argument("--no-figures", action="store_true", help="skip PNG figures and the GIF")
    rp.set_defaults(func=reproduce.run)
    return p
