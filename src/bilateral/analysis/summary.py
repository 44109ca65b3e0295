"""Scalar results of a run (what ``summary.json`` holds), computed from the trajectory.

The metrics a sweep also reports (errors, convergence, saturation, Lyapunov increase,
dissipation, the Theorem 1 certificate) come from :func:`bilateral.analysis.metrics.run_metrics`, the
one place they are computed; ``time_to_converge`` and ``CONVERGENCE_RADIUS`` are re-exported
from there.
"""

from __future__ import annotations

import numpy as np

from bilateral.analysis.metrics import CONVERGENCE_RADIUS, run_metrics, time_to_converge
from bilateral.sim.result import RunResult

__all__ = ["CONVERGENCE_RADIUS", "summarize", "time_to_converge"]


def summarize(result: RunResult) -> dict:
    """The summary of a run: errors, convergence, torques, saturation, manipulability,
    Lyapunov monotonicity and the Theorem 1 certificate (with ``phi_diss`` from the run).

    ``time_to_converge_1mm`` is None when the error never stays within 1 mm to the end or the
    run did not finish; ``saturated_fraction`` is per joint, ``saturated_fraction_any`` per
    robot (any of its joints), both fractions of the output samples.
    """
    sc = result.scenario
    if sc is None:
        raise ValueError("summarize: the RunResult carries no scenario (expected one from simulate)")
    tr = result.trajectory
    n, m = sc.local.dof, sc.remote.dof
    out: dict = {"scenario": sc.name, "local_dof": n, "remote_dof": m, "status": result.status,
                 "message": result.message,
                 "method": result.method, "step": result.step, "steps": result.steps,
                 "rejected_steps": result.rejected_steps, "nfev": result.nfev,
                 "kernel_seconds": result.wall_seconds, "compile_seconds": result.compile_seconds,
                 "step_reason": result.plan.step_reason if result.plan is not None else "",
                 "contact_events": result.contact_events, "seed": sc.seed}
    if len(tr) == 0:
        return out
    metrics = run_metrics(result)
    t = tr.t
    ste = np.linalg.norm(tr.block("ste", m), axis=1)
    tc_l, tc_r = tr.block("local_tau_cmd", n), tr.block("remote_tau_cmd", m)
    out |= {
        "t_final": float(t[-1]),
        "final_position_error": metrics.final_position_error,
        "max_position_error": metrics.peak_position_error,
        "peak_position_error": metrics.peak_position_error,
        "final_ste_norm": float(ste[-1]),
        "time_to_converge_1mm": metrics.time_to_converge_1mm,
        "peak_commanded_torque": {"local": np.abs(tc_l).max(axis=0).tolist(),
                                  "remote": np.abs(tc_r).max(axis=0).tolist()},
        "saturated_fraction": {"local": list(metrics.saturated_fraction_local or ()),
                               "remote": list(metrics.saturated_fraction_remote or ())},
        "saturated_fraction_any": {"local": metrics.saturated_any_local, "remote": metrics.saturated_any_remote},
        "min_local_manip_det": float(np.min(tr["local_manip_det"])),
        "initial_local_manip_det": float(tr["local_manip_det"][0]),
        "min_remote_manip_det": float(np.min(tr["remote_manip_det"])),
        "max_wall_penetration": float(max(0.0, np.max(tr["penetration"]))),
        "lyapunov_initial": float(tr["lyapunov"][0]),
        "lyapunov_final": float(tr["lyapunov"][-1]),
        "lyapunov_largest_increase": metrics.lyapunov_largest_increase,
        "max_dissipation_remote": metrics.max_dissipation_remote,
        "controller": sc.controller.kind,
        "tracking": metrics.tracking.to_dict() if metrics.tracking is not None else None,
        "certificate": metrics.certificate.to_dict(),
    }
    return out
