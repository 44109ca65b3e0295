"""Are there gains that certify panda-wall, continuous and sampled at 1 kHz, and keep its claims?

For each shaping width, ``bilateral.analysis.stability.tune(sc, rate=1000)`` gives the stiffest gains both
certificates accept (at the paper's T = 0.4 s, (31) with (ZOH) caps phi near 1 N/m whatever the
width); the full 60 s scenario then runs with the operator's three force profiles scaled down
(a soft coupling cannot carry the 2 N push) and the four panda-wall claims are checked. Prints a
Markdown table (docs/panda-wall.md, "Certified gains"); about 30 s.

    .venv/bin/python studies/panda_wall_certified_search.py
"""

from __future__ import annotations

from bilateral.analysis.paper import check_claims
from bilateral.analysis.stability import certify, tune
from bilateral.analysis.summary import summarize
from bilateral.config.scenario import load_scenario
from bilateral.sim.run import simulate

WIDTHS = (1.0, 0.2, 0.05)  # m
OPERATOR_SCALES = (1.0, 0.3, 0.1)


def scaled_operator(scale: float) -> dict:
    """panda-wall's push (0-4 s) and press (20-37 s) at ``scale`` times the force [N]."""
    return {"operator": {
        "x": {"kind": "hann", "amplitude": 2.0 * scale, "start": 0.0, "width": 4.0},
        "y": {"kind": "hann", "amplitude": -1.0 * scale, "start": 0.0, "width": 4.0},
        "z": {"kind": "piecewise-linear",
              "points": [[20.0, 0.0], [22.0, -2.0 * scale], [35.0, -2.0 * scale], [37.0, 0.0]]}}}


def main() -> None:
    print("| width [m] | operator x | phi [N/m] | sigma_l / sigma_r | " + " | ".join(
        ("after the push", "in contact", "STE at the end", "at the end")) + " |")
    print("|---|---|---|---|---|---|---|---|")
    for width in WIDTHS:
        for scale in OPERATOR_SCALES:
            tuned, sampled = tune(load_scenario("panda-wall").with_changes({"controller.width": width}), rate=1000)
            sc = tuned.with_changes(scaled_operator(scale))
            assert sampled.holds and certify(sc).holds  # both certificates
            res = simulate(sc, progress=False)
            claims = check_claims("panda-wall", res.trajectory, summarize(res))
            c = sc.controller
            cells = [("ok " if k.holds else "FAIL ") + k.measured.replace("|", "\\|") for k in claims]
            print(f"| {width:g} | {scale:g} | {c.phi[0]:.3g} | {c.sigma_local[0]:.3g} / {c.sigma_remote[0]:.3g} | "
                  + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
