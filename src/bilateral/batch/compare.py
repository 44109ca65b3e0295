"""One scenario under several controllers: the nP+D law, the classical P+D law, the nP+D law
without the remote sub-task and the field's baselines (wave variables, TDPA, joint-space P+d),
run side by side under the same delays, saturation and contact, overlaid in figures and tabled.

:func:`controller_variant` derives a variant of a scenario, :func:`compare` runs a list of
variants (a pure library call) and :func:`write_comparison` writes, into one directory, a
folder per controller (``trajectory.parquet``, ``summary.json``, ``scenario.toml``), the
overlaid figures and ``comparison.json``::

    out_dir/
        npd/trajectory.parquet, summary.json, scenario.toml
        pd/...
        compare_positions.png   X and Y of both end-effectors, one colour per controller
        compare_error.png       |X_l - X_r| against t (log scale)
        compare_torques.png     applied torque of every joint, with the +-B_i limits
        compare_lyapunov.png    V(t)
        compare_energy.png      the two-port's energy and the passivity observers
        comparison.md           the metrics table (bilateral.analysis.metrics.TrackingMetrics)
        comparison.json         one entry per controller

The figures are drawn by :mod:`bilateral.plots.compare` (imported only when figures are
written, so this module does not import matplotlib). A diverged run is written and plotted
as far as it got; its end is marked with a cross.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from bilateral.config.scenario import Scenario, SubtaskSpec
from bilateral.model.controllers import controller
from bilateral.model.network import NetworkDelay
from bilateral.model.shaping import LINEAR
from bilateral.sim.result import RunResult

__all__ = [
    "CONTROLLER_VARIANTS",
    "compare",
    "comparison_entry",
    "comparison_table",
    "controller_variant",
    "pd_joint_stiffness",
    "write_comparison",
]

#: Names accepted by :func:`controller_variant`.
CONTROLLER_VARIANTS = ("npd", "pd", "npd-nosubtask", "wave", "tdpa", "pd-joint")


# ----------------------------------------------------------------------------- variants
def controller_variant(sc: Scenario, name: str) -> Scenario:
    """The scenario ``sc`` run under another controller.

    Parameters
    ----------
    sc : Scenario
        Base scenario, with an ``"npd"`` or a ``"pd"`` controller.
    name : str
        One of :data:`CONTROLLER_VARIANTS`:

        ``"npd"``
            The nP+D law (eq. 7). An ``"npd"`` controller of ``sc`` is kept as is (its
            ``phi`` [N/m], shaping and ``b``); a ``"pd"`` one becomes ``phi = K_p`` [N/m],
            shaping ``"atan"``, ``b = 1``.
        ``"pd"``
            The classical P+D law with ``K_p`` equal to the ``phi`` of the ``"npd"``
            variant (same gain per task axis, N/m), shaping ``"linear"``, ``b = 1``.
        ``"npd-nosubtask"``
            The ``"npd"`` variant with the remote sub-task removed
            (``SubtaskSpec("none")``).
        ``"wave"``
            Wave variables (:mod:`bilateral.model.controllers.baselines`) with the scenario file's
            defaults (``b = 2`` N s/m, remote PD 20 N/m and 2 N s/m, no drift correction: passive) and
            the ``sqrt(1 - d')`` scaling, or none over a packet ``network`` channel.
        ``"tdpa"``
            The time-domain passivity approach around the P+D coupling ``K_p e`` with the
            ``"npd"`` variant's ``phi``, run with fixed-step RK4 (the method TDPA needs, chosen
            by its kind) at the step chosen per scenario.
        ``"pd-joint"``
            Joint-space P+d with :func:`pd_joint_stiffness` and no sub-task; refused
            (:class:`bilateral.config.scenario.ScenarioError`) for robots with different joint counts.

        The damping ``sigma_local``/``sigma_remote`` [N m s/rad], the robots, channel,
        operator, environment, solver and name are those of ``sc``.

    Returns
    -------
    Scenario
        A new scenario; ``sc`` is not changed.

    Raises
    ------
    ValueError
        If ``name`` is not one of :data:`CONTROLLER_VARIANTS` (the message names it and
        lists them), or needs the gain ``phi`` of an nP+D or P+D scenario that ``sc`` (a baseline
        scheme's) does not have; :class:`bilateral.model.controllers.UnknownControllerError` (a
        ``ValueError``) if ``sc``'s controller kind is not a known one.
    """
    if name not in CONTROLLER_VARIANTS:
        raise ValueError(f"unknown controller variant {name!r}; expected one of "
                         f"{', '.join(repr(v) for v in CONTROLLER_VARIANTS)}")
    c = sc.controller
    controller(c.kind)  # an unknown kind (dataclasses.replace) is refused by name
    if c.kind not in ("npd", "pd") and name in ("npd", "pd", "npd-nosubtask", "tdpa"):
        raise ValueError(f"controller.kind = {c.kind!r}: the {name!r} variant takes its gain phi from an \"npd\" or "
                         f"\"pd\" scenario, and a {c.kind!r} controller has none; compare from the scenario with "
                         "kind = \"npd\" (its wave, tdpa and pd-joint variants are derived from it), or choose only "
                         "the wave and pd-joint variants here")
    npd = c if c.kind == "npd" else c.as_kind("npd", shaping="atan", b=1.0)
    if name == "npd":
        return replace(sc, controller=npd)
    if name == "pd":
        return replace(sc, controller=npd.as_kind("pd", shaping=LINEAR, b=1.0))
    if name == "npd-nosubtask":
        return replace(sc, controller=npd, subtask=SubtaskSpec("none"))
    # the baseline schemes, through the scenario parser: their defaults and checks are the file's
    damping = {"sigma_local": list(c.sigma_local), "sigma_remote": list(c.sigma_remote)}
    if name == "wave":
        packets = any(isinstance(d, NetworkDelay) for d in (sc.forward, sc.backward))
        return sc.with_changes({"controller": {"kind": "wave", **damping, "scaling": "none" if packets else
                                               "time-varying"}})
    if name == "tdpa":
        # solver.method left to the kind (RK4: bilateral.model.controllers.CONTROLLERS), its step chosen per scenario
        return sc.with_changes({"controller": {"kind": "tdpa", "phi": list(npd.phi), "shaping": LINEAR, **damping},
                                "solver.step": None})
    return sc.with_changes({"controller": {"kind": "pd-joint", "kp": pd_joint_stiffness(sc), **damping},
                            "subtask": {"kind": "none"}})


def pd_joint_stiffness(sc: Scenario, fraction: float = 0.5) -> float:
    """The joint stiffness ``K`` [N m/rad] of the ``"pd-joint"`` variant: ``fraction`` of the
    largest ``K`` that Nuno et al.'s condition ``4 B_l B_r > (T_l^2 + T_r^2) K^2`` allows with the
    scenario's smallest damping and largest delays (10 N m/rad without delay)."""
    c = sc.controller
    t2 = sc.forward.bounds(sc.duration).maximum ** 2 + sc.backward.bounds(sc.duration).maximum ** 2
    if t2 == 0:
        return 10.0
    return float(fraction * math.sqrt(4.0 * min(c.sigma_local) * min(c.sigma_remote) / t2))


def compare(sc: Scenario, names: Sequence[str], *, progress: bool | None = False) -> dict[str, RunResult]:
    """Simulate ``sc`` under each controller variant in ``names``.

    Parameters
    ----------
    sc : Scenario
        Base scenario.
    names : sequence of str
        Variant names (see :func:`controller_variant`), each at most once. All are
        checked before any run starts.
    progress : bool or None, optional
        Progress bar of each run (None: when stderr is a terminal). Default False.

    Returns
    -------
    dict of str to RunResult
        One result per name, in the order of ``names``. A diverged run is a result with
        ``status == "diverged"`` and a truncated trajectory, not an exception.

    Raises
    ------
    ValueError
        If ``names`` is empty, repeats a name or holds an unknown one.
    """
    from bilateral.sim.run import simulate

    names = list(names)
    if not names:
        raise ValueError(f"no controller variant given; expected some of {', '.join(CONTROLLER_VARIANTS)}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"controller variant {repeated[0]!r} given more than once")
    variants = {name: controller_variant(sc, name) for name in names}
    return {name: simulate(variant, progress=progress) for name, variant in variants.items()}


# ----------------------------------------------------------------------------- writing
def _scenario_of(sc: Scenario, name: str, result: RunResult) -> Scenario:
    if result.scenario is not None:
        return result.scenario
    return controller_variant(sc, name)


def comparison_entry(summary: Mapping, scenario: Scenario) -> dict:
    """The ``comparison.json`` entry of one controller, from its run summary.

    Parameters
    ----------
    summary : mapping
        :func:`bilateral.analysis.summary.summarize` of the run.
    scenario : Scenario
        The scenario that was run (the variant).

    Returns
    -------
    dict
        ``status``, ``message``, ``final_position_error`` [m], ``time_to_converge_1mm``
        [s] (None: never within 1 mm to the end), ``saturated_fraction`` (per joint,
        ``{"local": [..], "remote": [..]}``, 0..1, fraction of samples whose commanded
        torque exceeds the limit), ``max_saturated_fraction`` (0..1, over all joints),
        ``lyapunov_largest_increase`` [J], ``certificate_verdict`` and
        ``certificate_holds`` (Theorem 1 for ``"npd"``, the P+D delay condition for
        ``"pd"``), and the controller (``kind``, ``phi`` [N/m], ``shaping``, ``b``) and
        sub-task kind. Quantities a run without samples lacks are None.
    """
    cert = summary.get("certificate")
    if cert is None:  # no samples: certificate without the run's dissipation
        from bilateral.analysis.stability import certify

        base = certify(scenario)
        verdict, holds = base.verdict, base.holds
    else:
        verdict, holds = cert["verdict"], cert["holds"]
    sat = summary.get("saturated_fraction")
    sat_max = None if sat is None else max([*sat["local"], *sat["remote"]], default=0.0)
    c = scenario.controller
    return {
        "status": summary["status"],
        "message": summary["message"],
        "final_position_error": summary.get("final_position_error"),
        "time_to_converge_1mm": summary.get("time_to_converge_1mm"),
        "saturated_fraction": sat,
        "max_saturated_fraction": sat_max,
        "lyapunov_largest_increase": summary.get("lyapunov_largest_increase"),
        "certificate_verdict": verdict,
        "certificate_holds": holds,
        "controller": {"kind": c.kind, "phi": list(c.phi), "shaping": c.shaping, "b": c.b},
        "subtask": scenario.subtask.kind,
        "tracking": summary.get("tracking"),
    }


#: The columns of ``comparison.md``: (title, key of ``tracking`` or of the entry, scale, format).
TABLE_COLUMNS = (
    ("RMS ‖X_l(t−d)−X_r‖ [mm]", "rms_tracking_error", 1e3, "{:.2f}"),
    ("RMS ‖X_l−X_r‖ [mm]", "rms_position_error", 1e3, "{:.2f}"),
    ("steady-state [mm]", "steady_state_error", 1e3, "{:.3g}"),
    ("force tracking RMS [N]", "force_tracking_rms", 1.0, "{:.3g}"),
    ("energy generated [J]", "energy_generated", 1.0, "{:.3g}"),
    ("min observed energy [J]", "observed_energy_min", 1.0, "{:.3g}"),
    ("peak τ local/remote [N m]", "torque_peak", 1.0, "{:.3g}"),
    ("saturated [%]", "max_saturated_fraction", 100.0, "{:.1f}"),
    ("t to 1 mm [s]", "time_to_converge_1mm", 1.0, "{:.2f}"),
)


def comparison_table(entries: Mapping[str, Mapping]) -> str:
    """A Markdown table of :func:`comparison_entry` values, one row per controller (``—``: not
    defined, e.g. force tracking without contact, or a run without samples)."""
    def cell(entry: Mapping, key: str, scale: float, fmt: str) -> str:
        tr = entry.get("tracking") or {}
        if key == "observed_energy_min":
            lo, hi = tr.get("observed_energy_min_local"), tr.get("observed_energy_min_remote")
            return "—" if lo is None or hi is None else fmt.format(min(lo, hi))
        if key == "torque_peak":
            vals = [tr.get("torque_peak_local"), tr.get("torque_peak_remote")]
            return "—" if None in vals else "/".join(fmt.format(v) for v in vals)
        v = tr.get(key, entry.get(key))
        return "—" if v is None else fmt.format(scale * v)

    head = "| controller | status | " + " | ".join(c[0] for c in TABLE_COLUMNS) + " | certificate |"
    rule = "|" + "---|" * (len(TABLE_COLUMNS) + 3)
    rows = [f"| {name} | {e['status']} | " + " | ".join(cell(e, *c[1:]) for c in TABLE_COLUMNS)
            + f" | {'holds' if e['certificate_holds'] else 'no'} |" for name, e in entries.items()]
    return "\n".join([head, rule, *rows]) + "\n"


def write_comparison(sc: Scenario, results: Mapping[str, RunResult], out_dir: str | Path, *,
                     figures: bool = True) -> list[Path]:
    """Write the runs of :func:`compare`, their overlaid figures and ``comparison.json``.

    Parameters
    ----------
    sc : Scenario
        The base scenario (titles, torque limits; the variant of a result whose
        ``scenario`` is unset).
    results : mapping of str to RunResult
        Controller name to run, as returned by :func:`compare`. A name becomes a folder
        name, so it must not contain a path separator.
    out_dir : str or path-like
        Directory to write into (created if missing), replaced atomically as a whole
        (:func:`bilateral.io.results.atomic_folder`); a folder of other files is refused.
    figures : bool, optional
        Write the five ``compare_*.png`` figures (default True).

    Returns
    -------
    list of pathlib.Path
        Every file written: per controller ``<name>/trajectory.parquet``,
        ``<name>/summary.json`` and ``<name>/scenario.toml``; then ``compare_positions.png``,
        ``compare_error.png``, ``compare_torques.png``, ``compare_lyapunov.png``,
        ``compare_energy.png``; then ``comparison.md``; last ``comparison.json``.

    Raises
    ------
    ValueError
        If ``results`` is empty or a name is not a plain folder name.
    """
    from bilateral.analysis.summary import summarize
    from bilateral.io.results import atomic_folder, write_run_files
    from bilateral.io.writers import write_json

    if not results:
        raise ValueError("results is empty: nothing to write")
    for name in results:
        if not name or name in (".", "..") or "/" in name or "\\" in name:
            raise ValueError(f"controller name {name!r} cannot be a folder name")
    out = Path(out_dir)
    written: list[Path] = []
    entries: dict[str, dict] = {}
    resolved: dict[str, RunResult] = {}
    with atomic_folder(out, "comparison.json") as tmp:
        for name, result in results.items():
            variant = _scenario_of(sc, name, result)
            if result.scenario is None:
                result = replace(result, scenario=variant)
            resolved[name] = result
            summary = summarize(result)
            summary["controller_variant"] = name
            write_run_files(result, tmp / name, figures=False, summary=summary)
            written += [out / name / f for f in ("trajectory.parquet", "summary.json", "scenario.toml")]
            entries[name] = comparison_entry(summary, variant)
        report: dict = {"scenario": sc.name, "duration": sc.duration, "controllers": entries}
        if figures:
            from bilateral.plots import FigureContext, write_comparison_figures

            t0 = time.perf_counter()
            figs = write_comparison_figures(resolved, tmp, context=FigureContext.from_scenario(sc))
            written += [out / p.name for p in figs]
            report["figures"] = [p.name for p in figs]
            report["figure_seconds"] = time.perf_counter() - t0
        (tmp / "comparison.md").write_text(comparison_table(entries), encoding="utf-8")
        written.append(out / "comparison.md")
        write_json(report, tmp / "comparison.json")
        written.append(out / "comparison.json")
    return written
