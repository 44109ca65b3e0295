"""The ``bilateral`` command: thin, every command is a library call plus printing.

The library is imported inside the commands that use it, so ``bilateral --help`` and usage
errors load no numpy, pyarrow or compiled core.

Run as the ``bilateral`` process (``main()`` without ``argv``), the cyclic garbage collector
is held off while the library is imported and the scenario parsed (~10^5 objects, all of them
alive until the end: each collection would only traverse them), then those objects are
frozen out of later collections (:func:`gc.freeze`) and the collector runs as usual. At the
end the remaining objects are frozen too, so the interpreter's shutdown does not traverse
them again (0.2-0.3 s of a ~1 s run). ``main(argv)`` called from Python leaves the collector
alone.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from bilateral.errors import BilateralError, LinkError, NotCertifiedError, OutputError, ScenarioError, UsageError

if TYPE_CHECKING:
    from bilateral.sim.result import RunResult

__all__ = ["main"]

_gc_held = False  # the `bilateral` process holds the collector off until _settle_gc()


def _hold_gc() -> None:
    global _gc_held
    if gc.isenabled():
        gc.disable()
        _gc_held = True


def _settle_gc() -> None:
    """The library is loaded: freeze what exists (it lives to the end) and collect as usual."""
    global _gc_held
    if _gc_held:
        gc.freeze()
        gc.enable()
        _gc_held = False


def _scenario_names() -> tuple[str, ...]:
    from bilateral.config.scenario import SCENARIOS

    return tuple(SCENARIOS)


def _load(arg: str, duration: float | None = None, step: float | None = None):
    """Load a scenario and apply ``--duration`` / ``--step`` through the file's own validation."""
    from bilateral.config.scenario import ScenarioError, load_scenario

    sc = load_scenario(arg)
    for option, change, value in (("--duration", sc.with_duration, duration), ("--step", None, step)):
        if value is not None:
            try:
                sc = sc.with_duration(value) if change is not None else sc.with_step(value)
            except ScenarioError as exc:
                raise ScenarioError(f"{option} {value!r}: {exc}") from None
    _settle_gc()
    return sc


def run_to_directory(sc, out: Path, *, figures: bool = True, progress: bool | None = None,
                     max_memory: int | None = None) -> tuple[dict, RunResult]:
    """Check ``out``, simulate, and save the run there atomically (:func:`bilateral.io.results.save_run`)."""
    from bilateral.io.results import check_output_dir
    from bilateral.sim.run import simulate

    check_output_dir(out)
    result = simulate(sc, progress=progress, max_memory=max_memory)
    return result.save(out, figures=figures), result


def _gib_to_bytes(gib: float | None) -> int | None:
    from bilateral.config.scenario import ScenarioError

    if gib is None:
        return None
    if not (gib > 0 and gib < float("inf")):
        raise ScenarioError(f"--max-memory {gib!r}: expected a number of GiB > 0")
    return int(gib * 2**30)


def _converged_text(t: float | None) -> str:
    return "not converged within 1 mm" if t is None else f"converged within 1 mm at t = {t:.4g} s"


def _cmd_run(args) -> int:
    # what the run needs, loaded before the collector is settled (see the module docstring)
    import bilateral.analysis.summary
    import bilateral.io.results
    import bilateral.io.writers
    import bilateral.sim.run  # noqa: F401

    sc = _load(args.scenario, args.duration, args.step)
    out = Path(args.out)
    summary, result = run_to_directory(sc, out, figures=not args.no_figures,
                                       progress=None if not args.quiet else False,
                                       max_memory=_gib_to_bytes(args.max_memory))
    step_text = "mean step" if summary["method"] == "auto" else "step"
    print(f"{sc.name}: {summary['message']}  ({step_text} {summary['step']:.4g} s, {summary['steps']} steps, "
          f"kernel {summary['kernel_seconds']:.3f} s)")
    if result.plan is not None:
        print(f"  step set by {result.plan.step_reason}")
    if "final_position_error" in summary:
        print(f"  final |X_l - X_r| = {summary['final_position_error'] * 1e3:.4f} mm, "
              f"final |STE| = {summary['final_ste_norm']:.3e} rad/s, "
              f"{_converged_text(summary['time_to_converge_1mm'])}")
        print(f"  Theorem 1: {summary['certificate']['verdict']}")
    print(f"  wrote {out}/")
    return EXIT_OK if summary["status"] == "finished" else EXIT_DIVERGED


def _certificate_table(cert) -> str:
    q = cert.quantities
    baseline = q.get("kind")  # a baseline scheme's own conditions (bilateral.analysis.stability._certify_baseline)
    title = ({"wave": "wave channel", "tdpa": "TDPA", "pd-joint": "joint-space P+d"}.get(baseline)
             or ("Theorem 1" if q.get("N_max") is not None else "P+D delay"))
    delays = (f"  T = d_l,max + d_r,max = {cert.delay_forward_max:.4g} + {cert.delay_backward_max:.4g} = "
              f"{cert.round_trip_delay:.4g} s")
    rows = [f"{title} certificate for {cert.scenario}",
            delays if baseline else f"{delays};  N_max = {cert.shaping_bound:.4g};  phi_max = {cert.phi_max:.4g}"]
    for r in cert.robots:
        rows.append(f"  {r.name:6s}: Omega = [{', '.join(f'{x:.4g}' for x in r.omega)}] N m "
                    f"(Omega_max = {r.omega_max:.4g}), J_max = {r.jacobian_max:.4g} m, "
                    f"J2_max = {r.jacobian2_max:.4g} m^2, "
                    f"B_min = {r.torque_limit_min:.4g} N m, omega = sigma_min/sigma_max = {r.sigma_ratio:.4g}")
        rows.append(f"          J_i,max = [{', '.join(f'{x:.4g}' for x in r.column_max)}] m, "
                    f"B = [{', '.join(f'{x:.4g}' for x in r.torque_limit)}] N m")
        rows.append(f"          bounds ({r.bounds_kind}): {r.method}")
        if r.bounds_kind == "proven":
            rows.append(f"          attained: Omega = [{', '.join(f'{x:.4g}' for x in r.omega_attained)}] N m, "
                        f"J_i,max = [{', '.join(f'{x:.4g}' for x in r.column_attained)}] m, "
                        f"J2_max = {r.jacobian2_attained:.4g} m^2 (largest gap {r.bounds_gap:.2%})")
    if "rate" in q:  # the sampled loop (docs/sampled-loop.md)
        rows.append(f"  sampled loop at {q['rate']:g} Hz: h = {q['h']:.4g} s, each one-way delay + 2 h, "
                    f"T = {q['T_continuous']:.4g} + 4 h = {q['T_sampled']:.4g} s; lambda = max eig(M^-1 Sigma) "
                    f"local {q['lambda']['local']:.4g}, remote {q['lambda']['remote']:.4g} 1/s (sampled, not proven)")
    if "sigma_over_phi_local" in q:
        rows.append(f"  (31) needs sigma_l >= {q['sigma_over_phi_local']:.4g} phi_max, "
                    f"sigma_r >= {q['sigma_over_phi_remote']:.4g} phi_max")
    if "phi_fixed" in q:
        rows.append(f"  Remark 5: phi_fixed local = {q['phi_fixed']['local']:.4g}, "
                    f"remote = {q['phi_fixed']['remote']:.4g}; min_k phi_k,fixed = {q['min_phi_fixed']:.4g}")
        rows.append(f"  Remark 2 (Phi = I): b_max = {q['remark2_b_max']:.4g}")
    rows.append("")
    rows.append(f"  {'condition':24s} {'value':>12s}    {'bound':>12s} {'margin':>12s}  verdict")
    for c in cert.conditions:
        rows.append(f"  {c.name:24s} {c.value:12.6g} {c.relation:2s} {c.bound:12.6g} {c.margin:12.4g}  "
                    f"{'pass' if c.holds else 'FAIL'}")
    rows.append("")
    rows.append(f"  verdict: {cert.verdict}")
    return "\n".join(rows)


def _cmd_stability(args) -> int:
    from bilateral.analysis.stability import certify

    cert = certify(_load(args.scenario, args.duration), bounds=args.bounds, rate=args.rate)
    if args.json:
        from bilateral.io.writers import _clean

        print(json.dumps(_clean(cert.to_dict()), indent=2))
    else:
        print(_certificate_table(cert))
    return 0 if cert.holds else 4


def _scenario_text(arg: str) -> tuple[str, Path]:
    """The text of a scenario as written (a shipped one's or a file's) and its folder."""
    from importlib import resources

    if arg in _scenario_names():
        folder = resources.files("bilateral.scenarios")
        return folder.joinpath(f"{arg}.toml").read_text(), Path(str(folder))
    return Path(arg).read_text(encoding="utf-8"), Path(arg).resolve().parent


def _change(old: float, new: float) -> str:
    return f"{old:.6g} -> {new:.6g} ({(new - old) / old * 100:+.1f} %)" if old else f"{old:.6g} -> {new:.6g}"


def _cmd_tune(args) -> int:
    from bilateral.analysis.stability import tune

    sc = _load(args.scenario)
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
    print(_certificate_table(cert))
    if args.rate is not None and not cert.holds:  # never written: the sampled certificate refuses them
        print(f"bilateral tune: no gains found that the sampled certificate at {args.rate:g} Hz accepts: "
              f"{cert.verdict}", file=sys.stderr)
        return EXIT_NOT_CERTIFIED
    if args.write:
        from bilateral.io.writers import retuned_toml, write_text_atomic

        target = Path(args.write)
        if problem := _unwritable_file(target, args.force, "--write"):
            print(f"bilateral tune: {problem}", file=sys.stderr)
            return EXIT_USAGE
        text, folder = _scenario_text(args.scenario)
        new_text = retuned_toml(text, c, source_dir=folder, target_dir=target.resolve().parent)
        write_text_atomic(target, new_text)
        if _load(str(target)).controller != c:  # the written file must give the tuned gains back
            raise RuntimeError(f"{target}: the written scenario does not give the tuned gains back")
        print(f"  wrote {target} (only the controller gains changed)")
    return EXIT_OK


def _unwritable_file(target: Path, force: bool, option: str) -> str:
    """Why the file ``target`` cannot be written ("" if it can): its folder missing, or the file
    there already without ``--force``."""
    if not target.parent.is_dir():
        return (f"{option} {target}: the folder {target.parent} does not exist; create it first or choose a file in "
                "an existing folder")
    if target.is_dir():
        return f"{option} {target}: is a folder; expected a file name"
    if target.exists() and not force:
        return f"{option} {target}: exists; choose another name or pass --force to overwrite it"
    return ""


def _cmd_keygen(args) -> int:
    from bilateral.live.packets import keygen

    try:
        path = keygen(args.file)
    except FileExistsError:
        print(f"bilateral keygen: {args.file} exists; a key is never overwritten (remove it first)", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {path} (a random 256-bit key, readable by you only): give both nodes the same file")
    return EXIT_OK


def _cmd_netem(args) -> int:
    from bilateral.live.netem import UdpRelay, parse_address

    sc = _load(args.scenario)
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


#: the robot drivers of ``bilateral node --driver`` (bilateral.live.drivers.DRIVER_KINDS; a test keeps them
#: equal, written out so that ``--help`` imports no numerical library)
DRIVER_CHOICES = ("simulated", "mujoco", "franka")


def _cmd_node(args) -> int:
    from bilateral.live.netem import parse_address
    from bilateral.live.node import NodeConfig, run_node
    from bilateral.live.packets import read_key

    sc = _load(args.scenario)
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


def _cmd_console(args) -> int:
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
    sc = _load(args.scenario)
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


def _read_pair(command: str, args):
    """The two records of ``args.local`` and ``args.remote``, checked to be one run and apart
    from ``args.out``; None (the message printed) otherwise."""
    from bilateral.live.replay import RecordError, check_pair, check_separate_output, read_node

    folders = (Path(args.local), Path(args.remote))
    try:
        check_separate_output(Path(args.out), folders)
        records = [read_node(f) for f in folders]
        check_pair((folders[0], records[0][0]), (folders[1], records[1][0]))
    except RecordError as exc:
        print(f"bilateral {command}: {exc}", file=sys.stderr)
        return None
    return records


def _cmd_live_report(args) -> int:
    from bilateral.io.results import atomic_folder
    from bilateral.plots.live import draw_live_report

    records = _read_pair("report", args)
    if records is None:
        return EXIT_USAGE
    (ls, lc), (rs, rc) = records
    out = Path(args.out)
    with atomic_folder(out) as tmp:
        paths = draw_live_report(lc, rc, {"scenario": ls.get("scenario", "")}, tmp)
        (tmp / "summary.json").write_text(json.dumps({"local": ls, "remote": rs}, indent=2) + "\n")
    print(f"wrote {out}/: " + ", ".join(p.name for p in paths) + ", summary.json")
    return EXIT_OK


def _cmd_replay(args) -> int:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from bilateral.io.results import atomic_folder
    from bilateral.live.replay import replay_node

    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        print(f"bilateral replay: --tolerance {args.tolerance!r}: expected a finite number >= 0 (rad, rad/s)",
              file=sys.stderr)
        return EXIT_USAGE
    if _read_pair("replay", args) is None:
        return EXIT_USAGE
    worst = 0.0
    out = Path(args.out)
    for folder, name in ((args.local, "local"), (args.remote, "remote")):
        _, cols, states = replay_node(Path(folder))
        n = states.shape[1] // 2
        names = [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)]
        recorded = np.stack([cols[c] for c in names], axis=1)
        gap = np.abs(states - recorded)
        finite = bool(np.all(np.isfinite(gap)))
        diff = float(gap.max()) if finite else math.inf
        where = np.unravel_index(np.argmax(np.where(np.isfinite(gap), gap, np.inf)), gap.shape)
        worst = max(worst, diff)
        with atomic_folder(out / name) as tmp:
            table = {"t": cols["t"]} | {c: states[:, i] for i, c in enumerate(names)}
            pq.write_table(pa.table(table), tmp / "trajectory.parquet")
            (tmp / "summary.json").write_text(json.dumps({"side": name, "replayed_from": str(folder),
                                                          "max_joint_difference": diff if finite else None,
                                                          "tolerance": args.tolerance}, indent=2) + "\n")
        at = f" ({names[where[1]]} at t = {cols['t'][where[0]]:.6g} s)" if diff > 0 else ""
        print(f"{name}: replayed {states.shape[0]} ticks; largest joint difference from the live record "
              f"{'non-finite' if not finite else f'{diff:.3g}'}{at}")
    print(f"wrote {out}/local and {out}/remote")
    if not worst <= args.tolerance:
        print(f"bilateral replay: the replay differs from the record by {worst:.3g} (rad, rad/s), above --tolerance "
              f"{args.tolerance:g}: the record does not reproduce", file=sys.stderr)
        return EXIT_REPLAY_DIFFERS
    return EXIT_OK


def _cmd_init(args) -> int:
    from importlib import resources

    name = Path(args.name).name.removesuffix(".toml")
    target = Path(args.name if args.name.endswith(".toml") else f"{args.name}.toml")
    if problem := _unwritable_file(target, args.force, "NAME"):
        print(f"bilateral init: {problem}", file=sys.stderr)
        return EXIT_USAGE
    text = resources.files("bilateral.templates").joinpath("scenario.toml").read_text().replace("__NAME__", name)
    from bilateral.io.writers import write_text_atomic

    write_text_atomic(target, text)
    _load(str(target))  # the template is a valid scenario
    print(f"wrote {target}: a commented scenario; next: bilateral stability {target}; "
          f"bilateral run {target} --out runs/{name}")
    return EXIT_OK


def _cmd_show(args) -> int:
    import tomli_w

    from bilateral.config.scenario import scenario_to_dict

    if args.as_written:
        print(_scenario_text(args.scenario)[0], end="")
        return EXIT_OK
    sc = _load(args.scenario)
    print(f"# {sc.name}, resolved (every default filled in; rerunnable as is)")
    print(tomli_w.dumps(scenario_to_dict(sc)), end="")
    return EXIT_OK


def _cmd_list(args) -> int:
    from bilateral.config.scenario import LIVE_SCENARIOS
    from bilateral.config.schema import describe, listing_text

    if getattr(args, "json", False):
        print(json.dumps({"scenarios": list(_scenario_names()), "live_scenarios": list(LIVE_SCENARIOS),
                          "fields": describe()}, indent=2))
        return 0
    print(f"scenarios: {', '.join(_scenario_names())}")
    print(f"live scenarios (a real arm: bilateral node ... --driver): {', '.join(LIVE_SCENARIOS)}\n")
    print(listing_text(), end="")
    return 0


def _cell(text: str) -> str:
    """A Markdown table cell: ``|`` escaped, one line."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _cmd_reproduce(args) -> int:
    from bilateral.analysis.paper import check_claims

    out = Path(args.out)
    all_claims = []
    for name in _scenario_names():
        sc = _load(name, args.duration)
        summary, result = run_to_directory(sc, out / name, figures=not args.no_figures)
        claims = check_claims(name, result.trajectory, summary)
        all_claims += claims
        print(f"{name}: {summary['message']} (kernel {summary['kernel_seconds']:.2f} s, step {summary['step']:.4g} s)")
        for c in claims:
            print(f"  [{'agrees' if c.holds else 'DIFFERS'}] {c.claim}: {c.measured}")
        print(f"  Theorem 1: {summary['certificate']['verdict']}")
    lines = ["# Reproduction of the paper's Section 6 and the spatial panda-wall scenario", "",
             "| scenario | claim | measured | our run |", "|---|---|---|---|"]
    lines += [f"| {_cell(c.scenario)} | {_cell(c.claim)} | {_cell(c.measured)} | {'agrees' if c.holds else 'differs'} |"
              for c in all_claims]
    from bilateral.io.writers import write_text_atomic

    write_text_atomic(out / "REPORT.md", "\n".join(lines) + "\n")
    print(f"wrote {out}/REPORT.md and one folder per scenario")
    return 0 if all(c.holds for c in all_claims) else 5


def _cmd_sweep(args) -> int:
    from bilateral.batch.sweep import SweepError, base_table, make_spec
    from bilateral.batch.sweep_runner import results_table, run_sweep

    sc = _load(args.scenario, args.duration)
    try:
        spec = make_spec(base_table(sc), args.vary or [], args.set or [], args.seeds)
        summary = run_sweep(spec, Path(args.out), scheduler=args.scheduler, workers=args.workers,
                            batch_size=args.batch_size, progress=None if not args.quiet else False)
    except SweepError as exc:
        print(f"bilateral sweep: {exc}", file=sys.stderr)
        return 2
    print(f"{summary['points']} points ({summary['resumed']} already done, {summary['computed']} computed) "
          f"in {summary['seconds']:.1f} s: " + ", ".join(f"{k} {v}" for k, v in sorted(summary["statuses"].items())))
    if not args.no_figures:
        from bilateral.plots import write_sweep_figures

        paths = write_sweep_figures(results_table(Path(args.out)), [a.path for a in spec.axes], Path(args.out),
                                    color=args.color, scenario_name=sc.name)
        print("  figures: " + ", ".join(p.name for p in paths))
    print(f"  wrote {args.out}/results.parquet")
    return 0


def _cmd_compare(args) -> int:
    from bilateral.batch.compare import compare, write_comparison
    from bilateral.batch.sweep import SweepError, apply_overrides, base_table, parse_assignment
    from bilateral.config.scenario import parse_scenario
    from bilateral.sim.trajectory import position_error

    sc = _load(args.scenario, args.duration)
    try:
        overrides = dict(parse_assignment(s) for s in (args.set or []))
        sc = parse_scenario(apply_overrides(base_table(sc), overrides))
    except SweepError as exc:
        print(f"bilateral compare: {exc}", file=sys.stderr)
        return 2
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    from bilateral.io.results import check_output_dir

    check_output_dir(Path(args.out), "comparison.json")
    try:
        results = compare(sc, names, progress=None if not args.quiet else False)
    except ValueError as exc:
        print(f"bilateral compare: {exc}", file=sys.stderr)
        return 2
    paths = write_comparison(sc, results, Path(args.out))
    for name, res in results.items():
        tr = res.trajectory
        err = float("nan") if not len(tr) else float(position_error(tr)[-1])
        print(f"  {name:14s} {res.message}; final |X_l - X_r| = {err * 1e3:.3f} mm")
    print((Path(args.out) / "comparison.md").read_text(encoding="utf-8"), end="")
    print(f"  wrote {len(paths)} files to {args.out}/")
    return 0


# the exit codes: those of an error are its class's (bilateral.errors), the others are outcomes
EXIT_OK = 0
EXIT_INVALID = ScenarioError.exit_code  # an invalid scenario or sweep specification (the message names the field)
EXIT_DIVERGED = 3
EXIT_NOT_CERTIFIED = NotCertifiedError.exit_code
EXIT_CLAIM_DIFFERS = 5
EXIT_REPLAY_DIFFERS = 6
EXIT_LINK = LinkError.exit_code
EXIT_USAGE = UsageError.exit_code  # a wrong command line: unknown option, bad option value, unusable --out
EXIT_INTERNAL = 70  # a bug: the message says where the details were written
EXIT_INTERRUPTED = 130  # SIGINT or SIGTERM
EXIT_CODES = f"""exit codes:
  {EXIT_OK}   ok
  {EXIT_INVALID}   invalid scenario or sweep (the message names the field, the value and what was expected)
  {EXIT_DIVERGED}   the run diverged (run, reproduce, node)
  {EXIT_NOT_CERTIFIED}   Theorem 1 not certified (stability) or no gains exist (tune)
  {EXIT_CLAIM_DIFFERS}   a paper claim differs (reproduce)
  {EXIT_REPLAY_DIFFERS}   a replay differs from its record by more than --tolerance (replay)
  {EXIT_LINK}   the live link failed: no answer, another key, or a peer with another scenario or rate (node, console)
  {EXIT_USAGE}  usage error (unknown option, bad option value, unusable --out folder)
  {EXIT_INTERNAL}  internal error (please report it; the details are written to a file the message names)
  {EXIT_INTERRUPTED} interrupted (Ctrl-C, SIGTERM)"""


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
    r.set_defaults(func=_cmd_run)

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
    s.set_defaults(func=_cmd_stability)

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
    t.set_defaults(func=_cmd_tune)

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
    sw.set_defaults(func=_cmd_sweep)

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
    cp.set_defaults(func=_cmd_compare)

    kg = sub.add_parser("keygen", help="write a random key for authenticating live packets (owner-only file)",
                        epilog=_examples("bilateral keygen link.key"))
    kg.add_argument("file", help="the key file to create (refused if it exists)")
    kg.set_defaults(func=_cmd_keygen)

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
    nd.set_defaults(func=_cmd_node)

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
    co.set_defaults(func=_cmd_console)

    lr = sub.add_parser("report", help="figures of a live pair: positions, error, packet ages, tick lateness",
                        epilog=_examples("bilateral report runs/live-l runs/live-r --out runs/live-report"))
    lr.add_argument("local", help="the local node's --out folder")
    lr.add_argument("remote", help="the remote node's --out folder")
    lr.add_argument("--out", required=True, help="folder for the figures and the merged summary (apart from the "
                    "records)")
    lr.set_defaults(func=_cmd_live_report)

    rp2 = sub.add_parser("replay", help="re-run a live pair offline from its records (to round-off)",
                         epilog=_examples("bilateral replay runs/live-l runs/live-r --out runs/replayed"))
    rp2.add_argument("local", help="the local node's --out folder")
    rp2.add_argument("remote", help="the remote node's --out folder")
    rp2.add_argument("--out", required=True,
                     help="folder for local/ and remote/ of the replay (apart from the records)")
    rp2.add_argument("--tolerance", type=float, default=1e-9, metavar="TOL",
                     help="the largest joint difference from the record accepted [rad, rad/s] (default 1e-9; "
                          "above it the exit code is 6)")
    rp2.set_defaults(func=_cmd_replay)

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
    ne.set_defaults(func=_cmd_netem)

    it = sub.add_parser("init", help="write a commented scenario template to start from",
                        epilog=_examples("bilateral init my-setup", "bilateral run my-setup.toml --out runs/mine"))
    it.add_argument("name", help="name of the scenario; the file NAME.toml is written in the current folder")
    it.add_argument("--force", action="store_true", help="overwrite an existing file")
    it.set_defaults(func=_cmd_init)

    sh = sub.add_parser("show", help="print a scenario resolved (defaults filled in), or as written",
                        epilog=_examples("bilateral show paper-s3", "bilateral show paper-s3 --as-written"))
    sh.add_argument("scenario", help=scenario_help)
    sh.add_argument("--as-written", action="store_true", help="the file as written, with its comments")
    sh.set_defaults(func=_cmd_show)

    ls = sub.add_parser("list", help="registered scenarios, models, profiles, controllers and their parameters",
                        epilog=_examples("bilateral list", "bilateral list --json"))
    ls.add_argument("--json", action="store_true", help="machine-readable: one row per table, kind and key")
    ls.set_defaults(func=_cmd_list)

    rp = sub.add_parser("reproduce", help="run the paper's three scenarios and panda-wall; check the claims",
                        epilog=_examples("bilateral reproduce --out runs"))
    rp.add_argument("--out", default="runs", help="output folder (one sub-folder per scenario and REPORT.md)")
    rp.add_argument("--duration", type=float, help="override the duration [s] (claims assume 150 s)")
    rp.add_argument("--no-figures", action="store_true", help="skip PNG figures and the GIF")
    rp.set_defaults(func=_cmd_reproduce)
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one line each, without Python source lines."""
    print(f"bilateral: warning: {message}", file=sys.stderr)


def _internal_error(exc: BaseException) -> int:
    import tempfile
    import traceback

    fd, path = tempfile.mkstemp(prefix="bilateral-error-", suffix=".txt")
    with open(fd, "w") as fh:
        fh.write("".join(traceback.format_exception(exc)))
    print(f"bilateral: internal error: {type(exc).__name__}: {exc}\n  (details written to {path}; please report "
          "them with the command you ran)", file=sys.stderr)
    return EXIT_INTERNAL


def main(argv: list[str] | None = None) -> int:
    """The ``bilateral`` command; ``argv`` defaults to ``sys.argv[1:]`` (then, as the process
    itself, the garbage collector is tuned: see the module docstring). Returns the exit code."""
    if argv is not None:
        return _main(argv)
    _hold_gc()
    try:
        return _main(None)
    finally:
        _settle_gc()
        gc.freeze()  # the process ends here: its shutdown need not traverse what it leaves


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = _show_warning
            return args.func(args)
    except BrokenPipeError:
        # the reader went away (`bilateral list | head -1`): stop quietly
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
    except KeyboardInterrupt:
        print("bilateral: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print("bilateral: out of memory; shorten the run or raise solver.record_every", file=sys.stderr)
        return EXIT_INVALID
    except BilateralError as exc:  # every error raised on purpose: its message and its class's exit code
        if isinstance(exc, ScenarioError):
            print(f"bilateral: invalid scenario: {exc}", file=sys.stderr)
        elif isinstance(exc, OutputError):
            print(f"bilateral {args.command}: --out {exc}", file=sys.stderr)
        else:
            print(f"bilateral {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # noqa: BLE001 - the last line of defence: no traceback reaches the user
        return _internal_error(exc)


if __name__ == "__main__":
    raise SystemExit(main())
