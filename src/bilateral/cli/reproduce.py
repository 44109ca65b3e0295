"""``bilateral reproduce``: run the paper's three scenarios and panda-wall; check the claims in REPORT.md."""

from __future__ import annotations

from pathlib import Path

from bilateral.cli.common import load, run_to_directory, scenario_names


def _cell(text: str) -> str:
    """A Markdown table cell: ``|`` escaped, one line."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def run(args) -> int:
    from bilateral.analysis.paper import check_claims

    out = Path(args.out)
    all_claims = []
    for name in scenario_names():
        sc = load(name, args.duration)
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
