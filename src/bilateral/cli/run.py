"""``bilateral run``: simulate a scenario; write its data, summary and figures to a folder."""

from __future__ import annotations

from pathlib import Path

from bilateral.cli.common import load, run_to_directory
from bilateral.cli.exit_codes import EXIT_DIVERGED, EXIT_OK


def _gib_to_bytes(gib: float | None) -> int | None:
    from bilateral.config.scenario import ScenarioError

    if gib is None:
        return None
    if not (gib > 0 and gib < float("inf")):
        raise ScenarioError(f"--max-memory {gib!r}: expected a number of GiB > 0")
    return int(gib * 2**30)


def _converged_text(t: float | None) -> str:
    return "not converged within 1 mm" if t is None else f"converged within 1 mm at t = {t:.4g} s"


def run(args) -> int:
    # what the run needs, loaded before the collector is settled (see bilateral.cli's docstring)
    import bilateral.analysis.summary
    import bilateral.io.results
    import bilateral.io.writers
    import bilateral.sim.run  # noqa: F401

    sc = load(args.scenario, args.duration, args.step)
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
