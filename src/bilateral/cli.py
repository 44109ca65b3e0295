"""The ``bilateral`` command: thin, every command is a library call plus printing."""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

from bilateral.scenario import SCENARIOS, ScenarioError, load_scenario
from bilateral.sim.trajectory import position_error

__all__ = ["main"]


def _load(arg: str, duration: float | None = None, step: float | None = None):
    """Load a scenario and apply ``--duration`` / ``--step`` through the file's own validation."""
    sc = load_scenario(arg)
    for option, path, value in (("--duration", "duration", duration), ("--step", "solver.step", step)):
        if value is not None:
            try:
                sc = sc.with_changes({path: value})
            except ScenarioError as exc:
                raise ScenarioError(f"{option} {value!r}: {exc}") from None
    return sc


def _unit(v) -> list[float]:
    """The wall normal as the simulation uses it: normalised (the wall is ``n . X = position``)."""
    norm = sum(x * x for x in v) ** 0.5
    return [x / norm for x in v]


def _figure_info(sc) -> dict:
    w = sc.environment
    info = {"name": sc.name, "task_axes": list(sc.task_axes),
            "wall": None if w is None else {"position": w.position, "normal": _unit(w.normal)},
            "torque_limit_local": list(sc.local.torque_limit), "torque_limit_remote": list(sc.remote.torque_limit)}
    if sc.uses_urdf:
        info["local_link_points"] = sc.local.chain().link_points
        info["remote_link_points"] = sc.remote.chain().link_points
    else:
        info["local_link_lengths"] = list(sc.local.link_lengths)
        info["remote_link_lengths"] = list(sc.remote.link_lengths)
    return info


def run_to_directory(sc, out: Path, *, figures: bool = True, progress: bool | None = None) -> tuple[dict, object]:
    """Simulate and write trajectory.parquet, summary.json, scenario.toml and the figures."""
    from bilateral.sim.run import simulate
    from bilateral.summary import summarize
    from bilateral.writers import write_json, write_scenario, write_trajectory

    out.mkdir(parents=True, exist_ok=True)
    result = simulate(sc, progress=progress)
    summary = summarize(result)
    write_trajectory(result.trajectory, out / "trajectory.parquet")
    write_scenario(sc, out / "scenario.toml")
    if figures and len(result.trajectory) > 1:
        from bilateral.plots import write_figures

        t0 = time.perf_counter()
        paths = write_figures(result.trajectory.columns, result.trajectory.data, _figure_info(sc), out)
        summary["figures"] = [p.name for p in paths]
        summary["figure_seconds"] = time.perf_counter() - t0
    write_json(summary, out / "summary.json")
    return summary, result


def _cmd_run(args) -> int:
    sc = _load(args.scenario, args.duration, args.step)
    out = Path(args.out)
    summary, _ = run_to_directory(sc, out, figures=not args.no_figures, progress=None if not args.quiet else False)
    print(f"{sc.name}: {summary['message']}  (step {summary['step']:.4g} s, {summary['steps']} steps, "
          f"kernel {summary['kernel_seconds']:.3f} s)")
    if "final_position_error" in summary:
        print(f"  final |X_l - X_r| = {summary['final_position_error'] * 1e3:.4f} mm, "
              f"final |STE| = {summary['final_ste_norm']:.3e} rad/s, "
              f"converged within 1 mm at t = {summary['time_to_converge_1mm']}")
        print(f"  Theorem 1: {summary['certificate']['verdict']}")
    print(f"  wrote {out}/")
    return 0 if summary["status"] == "finished" else 3


def _certificate_table(cert) -> str:
    rows = [f"{'Theorem 1' if cert.quantities.get('N_max') is not None else 'P+D delay'} certificate for "
            f"{cert.scenario}",
            f"  T = d_l,max + d_r,max = {cert.delay_forward_max:.4g} + {cert.delay_backward_max:.4g} = "
            f"{cert.round_trip_delay:.4g} s;  N_max = {cert.shaping_bound:.4g};  phi_max = {cert.phi_max:.4g}"]
    for r in cert.robots:
        rows.append(f"  {r.name:6s}: Omega = [{', '.join(f'{x:.4g}' for x in r.omega)}] N m "
                    f"(Omega_max = {r.omega_max:.4g}), J_max = {r.jacobian_max:.4g} m, J2_max = {r.jacobian2_max:.4g} m^2, "
                    f"B_min = {r.torque_limit_min:.4g} N m, omega = sigma_min/sigma_max = {r.sigma_ratio:.4g}")
        rows.append(f"          bounds: {r.method}")
    q = cert.quantities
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
    from bilateral.stability import certify

    cert = certify(_load(args.scenario, args.duration))
    if args.json:
        from bilateral.writers import _clean

        print(json.dumps(_clean(cert.to_dict()), indent=2))
    else:
        print(_certificate_table(cert))
    return 0 if cert.holds else 4


def _cmd_tune(args) -> int:
    from bilateral.scenario import scenario_to_dict
    from bilateral.stability import tune

    sc = _load(args.scenario)
    try:
        tuned, cert = tune(sc, args.margin)
    except ValueError as exc:
        print(f"bilateral tune: {exc}", file=sys.stderr)
        return 4
    c = tuned.controller
    print(f"gains meeting Theorem 1 with a {args.margin * 100:g} % margin for {sc.name}:")
    print(f"  phi = {c.phi[0]:.6g}  sigma_local = {c.sigma_local[0]:.6g}  sigma_remote = {c.sigma_remote[0]:.6g}")
    print(_certificate_table(cert))
    if args.write:
        import tomli_w

        Path(args.write).write_text(tomli_w.dumps(scenario_to_dict(tuned)))
        print(f"  wrote {args.write}")
    return 0


def _cmd_list(args) -> int:
    from bilateral.channel import DELAY_PROFILES
    from bilateral.controllers import CONTROLLERS
    from bilateral.forces import FORCE_PROFILES
    from bilateral.scenario import ROBOT_MODELS
    from bilateral.shaping import SHAPING_CODES
    from bilateral.subtask import SUBTASK_CODES

    for title, names in (("scenarios", SCENARIOS), ("robot models", ROBOT_MODELS),
                         ("delay profiles", DELAY_PROFILES), ("force profiles", FORCE_PROFILES),
                         ("environments", ("none", "wall")), ("controllers", CONTROLLERS),
                         ("shaping functions", SHAPING_CODES), ("sub-task costs", SUBTASK_CODES)):
        print(f"{title}: {', '.join(names)}")
    return 0


def _cmd_reproduce(args) -> int:
    from bilateral.paper import check_claims

    out = Path(args.out)
    all_claims = []
    for name in SCENARIOS:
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
    lines += [f"| {c.scenario} | {c.claim} | {c.measured} | {'agrees' if c.holds else 'differs'} |" for c in all_claims]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out}/REPORT.md and one folder per scenario")
    return 0 if all(c.holds for c in all_claims) else 5


def _cmd_sweep(args) -> int:
    from bilateral.sweep import SweepError, base_table, make_spec
    from bilateral.sweep_runner import results_table, run_sweep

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
        from bilateral.sweep_plots import write_sweep_figures

        paths = write_sweep_figures(results_table(Path(args.out)), [a.path for a in spec.axes], Path(args.out))
        print("  figures: " + ", ".join(p.name for p in paths))
    print(f"  wrote {args.out}/results.parquet")
    return 0


def _cmd_compare(args) -> int:
    from bilateral.compare import compare, write_comparison
    from bilateral.sweep import SweepError, apply_overrides, base_table, parse_assignment
    from bilateral.scenario import parse_scenario

    sc = _load(args.scenario, args.duration)
    try:
        overrides = dict(parse_assignment(s) for s in (args.set or []))
        sc = parse_scenario(apply_overrides(base_table(sc), overrides))
    except SweepError as exc:
        print(f"bilateral compare: {exc}", file=sys.stderr)
        return 2
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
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
    print(f"  wrote {len(paths)} files to {args.out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bilateral", description="Bilateral teleoperation under delay and saturation.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="simulate a scenario; write data, summary and figures")
    r.add_argument("scenario", help="a shipped scenario name (bilateral list) or a TOML file")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--duration", type=float, help="override the duration [s]")
    r.add_argument("--step", type=float, help="override the RK4 step [s] (default: chosen per scenario)")
    r.add_argument("--no-figures", action="store_true", help="skip PNG figures and the GIF")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)
    s = sub.add_parser("stability", help="Theorem 1 certificate of a scenario")
    s.add_argument("scenario")
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.add_argument("--duration", type=float, help="override the duration [s] (delay bounds are taken over the run)")
    s.set_defaults(func=_cmd_stability)
    t = sub.add_parser("tune", help="gains meeting Theorem 1 with a margin")
    t.add_argument("scenario")
    t.add_argument("--margin", type=float, default=0.05, help="relative margin on both conditions (default 0.05)")
    t.add_argument("--write", help="write the tuned scenario to this TOML file")
    t.set_defaults(func=_cmd_tune)
    sw = sub.add_parser("sweep", help="parameter sweep / Monte Carlo on Dask, resumable")
    sw.add_argument("scenario")
    sw.add_argument("--vary", action="append", metavar="PATH=START:STOP:COUNT|PATH=v1,v2,...",
                    help="a varied field (repeatable: the grid is the product)")
    sw.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field at every point")
    sw.add_argument("--seeds", type=int, help="repeat each point with seeds 0..N-1 of every random part")
    sw.add_argument("--out", required=True, help="output directory (rerun the same command to resume)")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler (default: a local cluster)")
    sw.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    sw.add_argument("--batch-size", type=int, help="points per task (default: ~4 tasks per worker, at most 64)")
    sw.add_argument("--duration", type=float, help="override the duration [s]")
    sw.add_argument("--no-figures", action="store_true")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)
    cp = sub.add_parser("compare", help="one scenario under several controllers, figures overlaid")
    cp.add_argument("scenario")
    cp.add_argument("--controllers", default="npd,pd", help="comma-separated: npd, pd, npd-nosubtask")
    cp.add_argument("--set", action="append", metavar="PATH=VALUE", help="override a field")
    cp.add_argument("--out", required=True)
    cp.add_argument("--duration", type=float)
    cp.add_argument("--quiet", action="store_true")
    cp.set_defaults(func=_cmd_compare)
    ls = sub.add_parser("list", help="registered scenarios, models, profiles, controllers")
    ls.set_defaults(func=_cmd_list)
    rp = sub.add_parser("reproduce", help="run the paper's three scenarios and check its claims")
    rp.add_argument("--out", default="runs")
    rp.add_argument("--duration", type=float, help="override the duration [s] (claims assume 150 s)")
    rp.add_argument("--no-figures", action="store_true")
    rp.set_defaults(func=_cmd_reproduce)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            return args.func(args)
    except ScenarioError as exc:
        print(f"bilateral: invalid scenario: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
