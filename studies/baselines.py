"""The field's baselines beside nP+D under identical delays, saturation and contact.

Part 1 runs ``npd, pd, wave, tdpa`` on paper-s1, paper-s2 and paper-s3 as the paper gives them
(2-link local arm, 3-link redundant remote), and all five schemes, ``pd-joint`` included, on the
same scenarios with a homogeneous pair (the local 2-link arm on both sides, no sub-task: joint-space
P+d needs the same joints). Part 2 sweeps the delay amplitude: paper-s1 with
``d(t) = A + A sin t`` on both channels for ``A`` in 0..0.5 s, through the packet network of the
live work (1 kHz packets, 5 % Bernoulli loss per direction, the newest packet held), for every
task-space scheme. Beside the wave scheme's passive default (no drift correction) each table has
``wave+drift``: the same scheme with the opt-in drift correction of Chopra, Spong & Lozano (2006)
at ``drift_gain = 1`` 1/s, which removes the drift and generates energy (not passive).

    python studies/baselines.py --out studies/out/baselines            # the README's tables
    python studies/baselines.py --duration 30 --amplitudes 0,0.25,0.5  # shorter

Prints Markdown tables (also written to OUT/baselines.md) and writes every run's metrics to
OUT/rows.json. Each run goes through :func:`bilateral.batch.compare.compare` (the schemes' defaults and
checks are those of ``bilateral compare``) and :func:`bilateral.analysis.metrics.run_metrics`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from bilateral.analysis.metrics import run_metrics
from bilateral.batch.compare import compare, controller_variant
from bilateral.config.scenario import load_scenario
from bilateral.sim.run import simulate

SCENARIOS = ("paper-s1", "paper-s2", "paper-s3")
PAPER_PAIR = ("npd", "pd", "wave", "tdpa")
HOMOGENEOUS = ("npd", "pd", "wave", "tdpa", "pd-joint")
LOSS = 0.05
DRIFT_GAIN = 1.0  # 1/s: the wave+drift rows' opt-in drift correction (not passive)


def homogeneous(sc):
    """``sc`` with the local arm as the remote robot too (its own initial angles: the remote's
    first two), no sub-task: a pair joint-space P+d applies to."""
    loc = sc.local
    remote = {"model": "planar", "link_lengths": list(loc.link_lengths), "link_masses": list(loc.link_masses),
              "gravity": loc.gravity, "torque_limit": list(loc.torque_limit),
              "q0": [0.5235987755982988, 1.0471975511965976], "qd0": [0.0, 0.0]}
    return sc.with_changes({"remote": remote, "subtask": {"kind": "none"},
                            "controller.sigma_remote": [max(sc.controller.sigma_remote)] * 2})


def with_network_delay(sc, amplitude: float):
    """paper-s1's sinusoidal delay with offset = amplitude = ``amplitude`` [s], through a 1 kHz
    packet network with :data:`LOSS` loss per direction."""
    delay = ({"kind": "constant", "value": 0.0} if amplitude == 0 else
             {"kind": "sinusoid", "offset": amplitude, "amplitude": amplitude, "frequency": 1.0})
    channel = {"forward": {"kind": "network", "delay": delay}, "backward": {"kind": "network", "delay": delay}}
    return sc.with_changes({"channel": channel, "network": {"rate": 1000.0, "loss": {"kind": "bernoulli",
                                                                                      "p": LOSS}}})


def with_wave_drift(sc, results: dict) -> dict:
    """``results`` with ``"wave+drift"`` after ``"wave"``: the wave variant of ``sc`` with the
    drift correction at :data:`DRIFT_GAIN` (outside the passivity argument, as its certificate
    says)."""
    out = {}
    for name, res in results.items():
        out[name] = res
        if name == "wave":
            out["wave+drift"] = simulate(controller_variant(sc, "wave").with_changes(
                {"controller.drift_gain": DRIFT_GAIN}))
    return out


def row(group: str, scenario: str, name: str, result, **extra) -> dict:
    m = run_metrics(result)
    t = m.tracking
    return {"group": group, "scenario": scenario, "controller": name, "status": result.status,
            "message": result.message, "final_position_error": m.final_position_error,
            "time_to_converge_1mm": m.time_to_converge_1mm, "saturated_any_local": m.saturated_any_local,
            "saturated_any_remote": m.saturated_any_remote, "certificate_holds": m.certificate.holds,
            "certificate_verdict": m.certificate.verdict, **(t.to_dict() if t is not None else {}), **extra}


def _fmt(v, scale=1.0, f="{:.3g}") -> str:
    return "—" if v is None else f.format(scale * v)


def table(rows: list[dict], key: str) -> str:
    head = (f"| {key} | controller | status | RMS ‖X_l(t−d)−X_r‖ [mm] | RMS ‖X_l−X_r‖ [mm] | steady-state [mm] "
            "| force tracking RMS [N] | energy generated [J] | min observed energy [J] | peak τ l/r [N m] "
            "| saturated l/r [%] | t to 1 mm [s] |")
    out = [head, "|" + "---|" * 12]
    for r in rows:
        obs = (None if "observed_energy_min_local" not in r else
               min(r["observed_energy_min_local"], r["observed_energy_min_remote"]))
        out.append(
            f"| {r[key]} | {r['controller']} | {r['status']} | {_fmt(r.get('rms_tracking_error'), 1e3)} "
            f"| {_fmt(r.get('rms_position_error'), 1e3)} | {_fmt(r.get('steady_state_error'), 1e3)} "
            f"| {_fmt(r.get('force_tracking_rms'))} | {_fmt(r.get('energy_generated'))} | {_fmt(obs)} "
            f"| {_fmt(r.get('torque_peak_local'))}/{_fmt(r.get('torque_peak_remote'))} "
            f"| {_fmt(r.get('saturated_any_local'), 100, '{:.1f}')}/"
            f"{_fmt(r.get('saturated_any_remote'), 100, '{:.1f}')} "
            f"| {_fmt(r.get('time_to_converge_1mm'), 1, '{:.1f}')} |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("studies/out/baselines"))
    ap.add_argument("--duration", type=float, default=None, help="override every scenario's duration [s]")
    ap.add_argument("--amplitudes", default="0,0.1,0.2,0.3,0.4,0.5", help="delay amplitudes A [s] of part 2")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows: list[dict] = []

    def load(name):
        sc = load_scenario(name)
        return sc.with_duration(args.duration) if args.duration else sc

    for name in SCENARIOS:
        sc = load(name)
        for ctrl, res in with_wave_drift(sc, compare(sc, PAPER_PAIR)).items():
            rows.append(row("paper pair", name, ctrl, res))
        hom = homogeneous(sc)
        for ctrl, res in with_wave_drift(hom, compare(hom, HOMOGENEOUS)).items():
            rows.append(row("homogeneous pair", name, ctrl, res))
    base = load("paper-s1")
    for amp in (float(a) for a in args.amplitudes.split(",")):
        sc = with_network_delay(base, amp)
        for ctrl, res in with_wave_drift(sc, compare(sc, PAPER_PAIR)).items():
            rows.append(row("delay sweep", "paper-s1", ctrl, res, amplitude=amp, loss=LOSS))
    seconds = time.perf_counter() - t0
    parts = []
    for group, key in (("paper pair", "scenario"), ("homogeneous pair", "scenario"), ("delay sweep", "amplitude")):
        sel = [r for r in rows if r["group"] == group]
        title = {"paper pair": "The paper's pair (2-link local, 3-link redundant remote)",
                 "homogeneous pair": "A homogeneous pair (the 2-link arm on both sides, no sub-task)",
                 "delay sweep": f"paper-s1, d = A + A sin t through a 1 kHz network with {LOSS:.0%} loss"}[group]
        parts.append(f"### {title}\n\n" + table(sel, key))
    text = "\n".join(parts) + f"\n{len(rows)} runs in {seconds:.0f} s.\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "baselines.md").write_text(text, encoding="utf-8")
    (args.out / "rows.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
