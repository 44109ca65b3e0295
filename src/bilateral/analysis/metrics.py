"""The metrics of one run, computed once: ``summary.json`` (:func:`bilateral.analysis.summary.summarize`)
and a sweep's row (:func:`bilateral.batch.sweep.evaluate_point`) both read them from
:func:`run_metrics`, so the two cannot disagree on a number or on Theorem 1.

* position error ``||X_l - X_r||`` [m]: its final and its peak value over the run;
* time to converge within :data:`CONVERGENCE_RADIUS` (1 mm) [s]: the first time after which
  the error stays below the radius to the end of the run (None if it never does, or if the
  run did not finish: a diverged run has no end to converge to);
* saturation: per joint, the fraction of output samples in which that joint's commanded
  torque exceeds its limit ``|tau_cmd,i| > B_i`` (eq. 2), and per robot the fraction in which
  *any* of its actuators does;
* the largest increase of the Lyapunov function ``V`` along the run [J];
* the largest dissipation term ``max_t max_i |(M zetadot + C zeta)_i|`` of the remote robot
  [N m] over the finite samples (Remark 5);
* the Theorem 1 certificate with that dissipation (``phi_diss`` of condition (38)); a run
  without samples is certified without it (``phi_diss = 0``); the baseline schemes get their
  own conditions (:func:`bilateral.analysis.stability.certify`);
* the comparison metrics of every scheme (:class:`TrackingMetrics`): RMS and peak of the tracking
  error ``||X_l(t - d_l(t)) - X_r(t)||`` (the remote following what it was sent) and of
  ``||X_l - X_r||``, the steady-state error (mean over the last :data:`STEADY_FRACTION` of the
  run), the force tracking in contact (RMS of ``||F_op + F_env||`` over the samples in contact:
  0 when the remote pushes on the wall exactly as the operator pushes), the energy the channel
  generated (``max(0, -min_t E_ch)``, 0 for a passive two-port), the smallest observed energies
  of the passivity observers, and peak and RMS applied torques per robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bilateral.analysis.lyapunov import largest_increase
from bilateral.analysis.stability import Certificate, certify
from bilateral.sim.result import RunResult
from bilateral.sim.trajectory import position_error

__all__ = ["CONVERGENCE_RADIUS", "STEADY_FRACTION", "RunMetrics", "TrackingMetrics", "delayed_tracking_error",
           "run_metrics", "time_to_converge", "tracking_metrics"]

CONVERGENCE_RADIUS = 1e-3  # m
STEADY_FRACTION = 0.1  # the last tenth of the run is its steady state


@dataclass(frozen=True)
class TrackingMetrics:
    """How well a scheme teleoperates (module docstring); units m, N, J, N m.

    ``force_tracking_rms`` is None without contact samples; ``torque_peak_*`` and
    ``torque_rms_*`` are over all joints of that robot and all samples of the applied torque."""

    rms_tracking_error: float
    peak_tracking_error: float
    rms_position_error: float
    steady_state_error: float
    force_tracking_rms: float | None
    contact_fraction: float
    channel_energy_min: float
    energy_generated: float
    observed_energy_min_local: float
    observed_energy_min_remote: float
    torque_peak_local: float
    torque_peak_remote: float
    torque_rms_local: float
    torque_rms_remote: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def delayed_tracking_error(tr) -> np.ndarray:
    """``||X_l(t - d_l(t)) - X_r(t)||`` [m] at every sample: the local position the remote was
    sent, linearly interpolated in the recorded ``X_l`` (held at its first value before 0)."""
    t = tr.t
    axes = [c[len("local_"):] for c in tr.columns if c in ("local_x", "local_y", "local_z")]
    s = t - np.asarray(tr["d_forward"], dtype=float)
    sq = np.zeros(len(t))
    for a in axes:
        xl = np.interp(s, t, np.asarray(tr[f"local_{a}"], dtype=float))
        sq += (xl - np.asarray(tr[f"remote_{a}"], dtype=float)) ** 2
    return np.sqrt(sq)


def tracking_metrics(result: RunResult) -> TrackingMetrics:
    """The comparison metrics of a run with at least one sample (module docstring)."""
    sc = result.scenario
    if sc is None:
        raise ValueError("tracking_metrics: the RunResult carries no scenario (expected one from simulate)")
    tr = result.trajectory
    err = position_error(tr)
    z = sc.task_dim
    fop = np.column_stack([tr[f"operator_f{a}"] for a in sc.task_axes]).reshape(len(tr), z)
    fenv = np.column_stack([tr[f"env_f{a}"] for a in sc.task_axes]).reshape(len(tr), z)
    contact = np.asarray(tr["penetration"], dtype=float) > 0.0
    force = np.linalg.norm(fop + fenv, axis=1)
    steady = err[int(len(err) * (1.0 - STEADY_FRACTION)):]
    tau_l = np.abs(tr.block("local_tau", sc.local.dof))
    tau_r = np.abs(tr.block("remote_tau", sc.remote.dof))
    ech = np.asarray(tr["channel_energy"], dtype=float)
    tracking = delayed_tracking_error(tr)
    return TrackingMetrics(
        rms_tracking_error=float(np.sqrt(np.mean(tracking ** 2))),
        peak_tracking_error=float(np.max(tracking)),
        rms_position_error=float(np.sqrt(np.mean(err ** 2))),
        steady_state_error=float(np.mean(steady)) if steady.size else float(err[-1]),
        force_tracking_rms=float(np.sqrt(np.mean(force[contact] ** 2))) if contact.any() else None,
        contact_fraction=float(contact.mean()),
        channel_energy_min=float(np.min(ech)),
        energy_generated=float(max(0.0, -np.min(ech))),
        observed_energy_min_local=float(np.min(tr["observed_energy_local"])),
        observed_energy_min_remote=float(np.min(tr["observed_energy_remote"])),
        torque_peak_local=float(tau_l.max()), torque_peak_remote=float(tau_r.max()),
        torque_rms_local=float(np.sqrt(np.mean(tau_l ** 2))), torque_rms_remote=float(np.sqrt(np.mean(tau_r ** 2))),
    )


def time_to_converge(t: np.ndarray, err: np.ndarray, radius: float = CONVERGENCE_RADIUS) -> float | None:
    """First time after which ``err`` stays below ``radius`` to the end.

    Parameters
    ----------
    t : (k,) array
        Sample times [s].
    err : (k,) array
        Error at those times [m].
    radius : float
        Convergence radius [m].

    Returns
    -------
    float or None
        The time [s]; ``t[0]`` if the error is inside from the start; None if the last sample
        is outside (never converged).
    """
    outside = np.nonzero(~(np.asarray(err) < radius))[0]  # NaN counts as outside
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    return None if last == len(t) - 1 else float(t[last + 1])


@dataclass(frozen=True)
class RunMetrics:
    """The metrics of one run (see the module docstring). Quantities that need samples are
    None for a run without any.

    Attributes
    ----------
    samples : int
        Recorded output samples.
    final_position_error, peak_position_error : float or None
        ``||X_l - X_r||`` at the last sample and its maximum over the run [m].
    time_to_converge_1mm : float or None
        [s]; None: never within 1 mm to the end, or the run did not finish.
    saturated_fraction_local, saturated_fraction_remote : tuple of float or None
        Per joint, fraction of samples (0..1) in which that joint saturates.
    saturated_any_local, saturated_any_remote : float or None
        Fraction of samples (0..1) in which any joint of that robot saturates.
    lyapunov_largest_increase : float or None
        ``max_t (V(t) - min_{s <= t} V(s))`` [J].
    max_dissipation_remote : float or None
        Largest finite sample of ``dissipation_remote`` [N m].
    tracking : TrackingMetrics or None
        The comparison metrics (None without samples).
    certificate : Certificate
        Theorem 1 with ``dissipation = {"local": 0, "remote": max_dissipation_remote}``.
    """

    samples: int
    final_position_error: float | None
    peak_position_error: float | None
    time_to_converge_1mm: float | None
    saturated_fraction_local: tuple[float, ...] | None
    saturated_fraction_remote: tuple[float, ...] | None
    saturated_any_local: float | None
    saturated_any_remote: float | None
    lyapunov_largest_increase: float | None
    max_dissipation_remote: float | None
    tracking: TrackingMetrics | None
    certificate: Certificate


def run_metrics(result: RunResult) -> RunMetrics:
    """The metrics of a run.

    Parameters
    ----------
    result : RunResult
        A result of :func:`bilateral.sim.run.simulate` (it carries its scenario).

    Returns
    -------
    RunMetrics
    """
    sc = result.scenario
    if sc is None:
        raise ValueError("run_metrics: the RunResult carries no scenario (expected one from simulate)")
    tr = result.trajectory
    if len(tr) == 0:
        return RunMetrics(0, None, None, None, None, None, None, None, None, None, None, certify(sc))
    err = position_error(tr)
    sat_l = np.abs(tr.block("local_tau_cmd", sc.local.dof)) > np.asarray(sc.local.torque_limit)
    sat_r = np.abs(tr.block("remote_tau_cmd", sc.remote.dof)) > np.asarray(sc.remote.torque_limit)
    diss_samples = np.asarray(tr["dissipation_remote"], dtype=float)
    diss_samples = diss_samples[np.isfinite(diss_samples)]
    diss = float(diss_samples.max()) if diss_samples.size else 0.0
    return RunMetrics(
        samples=len(tr),
        final_position_error=float(err[-1]),
        peak_position_error=float(np.max(err)),
        time_to_converge_1mm=time_to_converge(tr.t, err) if result.status == "finished" else None,
        saturated_fraction_local=tuple(float(x) for x in sat_l.mean(axis=0)),
        saturated_fraction_remote=tuple(float(x) for x in sat_r.mean(axis=0)),
        saturated_any_local=float(np.any(sat_l, axis=1).mean()),
        saturated_any_remote=float(np.any(sat_r, axis=1).mean()),
        lyapunov_largest_increase=largest_increase(tr["lyapunov"]),
        max_dissipation_remote=diss,
        tracking=tracking_metrics(result),
        certificate=certify(sc, dissipation={"local": 0.0, "remote": diss}),
    )
