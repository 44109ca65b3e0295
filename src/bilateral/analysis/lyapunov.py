"""The Lyapunov-Krasovskii functional ``V = V1 + V2 + V3 + V4`` (eqs. 15-18) along a run.

The compiled core evaluates V at every output sample from its own quadratures
(``src/core/closed_loop.hpp``); this module checks it: an independent NumPy evaluation of
``V1`` and ``V3`` from the recorded states (``V3`` vectorised over the samples), and the
monotonicity measure used in tests and sweeps. ``V2`` starts at 0 (the constants
``vartheta_k`` of eq. (16) are dropped: they do not change ``Vdot``).

Along a sampled run (a live side's ticks, :func:`bilateral.live.pair.simulate_pair`), which has
no quadratures of its own, :func:`sampled_functional` evaluates all four terms from the joint
states recorded at the ticks, ``V4`` (eq. 18) by an exact integration of the piecewise-linear
interpolant of its integrand (:func:`delay_term`); docs/sampled-loop.md says which delay
bounds it takes and why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bilateral.config.scenario import Scenario
from bilateral.model.forces import KIND_CONSTANT, KIND_HANN, KIND_TABLE
from bilateral.model.shaping import ALL_SHAPING_CODES, shape, shape_integral
from bilateral.model.subtask import quadratic_cost_matrices
from bilateral.sim.trajectory import Trajectory

__all__ = ["FunctionalTerms", "delay_term", "largest_increase", "reference_v1_v3", "sampled_functional"]


def largest_increase(values: np.ndarray) -> float:
    """``max_t (V(t) - min_{s <= t} V(s))`` [J]: 0 for a non-increasing sequence."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return 0.0
    return float(np.max(v - np.minimum.accumulate(v)))


def reference_v1_v3(sc: Scenario, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """``V1`` (eq. 15) and ``V3`` (eq. 17) from the recorded states, in plain NumPy [J].

    Only quadratic-family sub-tasks are supported here (``zeta_r`` needs ``grad f``).
    """
    n, m = sc.local.dof, sc.remote.dof
    v1, _, _, _, _ = _kinetic_term(sc, traj.block("local_q", n), traj.block("local_qd", n),
                                   traj.block("remote_q", m), traj.block("remote_qd", m))
    return v1, _spring_term(sc, traj.positions("local") - traj.positions("remote"))


def _kinetic_term(sc: Scenario, ql, qdl, qr, qdr):
    """``V1`` (eq. 15) [J] at each row of the joint states (samples x n, samples x m) [rad,
    rad/s], with the end-effector positions ``X_l``, ``X_r`` [m] and velocities ``Xdot_l``,
    ``Xdot_r`` [m/s] (samples x z) there: ``(v1, X_l, Xdot_l, X_r, Xdot_r)``. ``phi_r = qd_r -
    zeta_r`` (eq. 5) with a quadratic-family sub-task."""
    from bilateral.model.robots import robot_terms

    local, remote = sc.local.chain(), sc.remote.chain()
    local_terms, remote_terms = robot_terms(local), robot_terms(remote)  # one Data per robot
    st = sc.subtask
    Q, c = quadratic_cost_matrices(st.kind, remote.dof, {"Q": st.Q, "c": st.c, "center": st.center,
                                                         "weight": st.weight})
    samples, n, m, z = len(ql), local.dof, remote.dof, sc.task_dim
    Ml, Jl, Mr, Jr = np.empty((samples, n, n)), np.empty((samples, z, n)), np.empty((samples, m, m)), \
        np.empty((samples, z, m))
    Xl, Xr = np.empty((samples, z)), np.empty((samples, z))
    for i in range(samples):
        Ml[i], _, _, Xl[i], Jl[i], _ = local_terms(ql[i], qdl[i])
        Mr[i], _, _, Xr[i], Jr[i], _ = remote_terms(qr[i], qdr[i])
    psi = -(qr @ Q.T + c)  # Psi_r = -grad f (eq. 5), samples x m
    zeta = psi - np.einsum("sij,sj->si", np.linalg.pinv(Jr), np.einsum("sij,sj->si", Jr, psi))
    phir = qdr - zeta
    v1 = 0.5 * np.einsum("si,sij,sj->s", qdl, Ml, qdl) + 0.5 * np.einsum("si,sij,sj->s", phir, Mr, phir)
    Xdl, Xdr = np.einsum("sij,sj->si", Jl, qdl), np.einsum("sij,sj->si", Jr, qdr)
    return v1, Xl, Xdl, Xr, Xdr


def _spring_term(sc: Scenario, dx: np.ndarray) -> np.ndarray:
    """``V3`` (eq. 17) [J] at each row of ``dx = X_l - X_r`` (samples x z) [m]."""
    code = ALL_SHAPING_CODES[sc.controller.shaping]
    v3 = np.zeros(len(dx))
    for j, phi in enumerate(sc.controller.phi):
        v3 += phi * shape_integral(code, sc.controller.b, dx[:, j], sc.controller.width)
    return v3


def delay_term(t: np.ndarray, w: np.ndarray, d_max: float) -> np.ndarray:
    """``2 int_{-d_max}^0 int_{t+gamma}^t w(eta) d eta d gamma = 2 int_{t-d_max}^t (eta - t + d_max)
    w(eta) d eta``, one robot's part of ``V4`` (eq. 18) [J], at each sample time.

    ``w = Xdot^T Phi P(Xdot)`` [W] is known at the increasing times ``t`` [s] (``t[0] = 0``) and
    taken piecewise linear between them, and 0 before ``t = 0`` (the run starts from the state
    at ``t = 0``, as the compiled core's delay line does); the integral of that interpolant is
    exact (closed form per interval), so the only error is the interpolation's, ``O(h^2)`` in
    the sample spacing ``h``.

    Parameters
    ----------
    t : (samples,) float array [s]
    w : (samples,) float array [W]
    d_max : float
        The delay bound of eq. (18) for this robot's signal [s] (``d_l,max`` for the local).

    Returns
    -------
    (samples,) float array [J]
    """
    t, w = np.asarray(t, dtype=float), np.asarray(w, dtype=float)
    if t.size < 2:
        return np.zeros(t.size)
    a, b, wa, wb = t[:-1], t[1:], w[:-1], w[1:]
    dt = b - a
    # int w and int eta w over each interval, exact for the linear interpolant
    W0 = np.concatenate([[0.0], np.cumsum(0.5 * dt * (wa + wb))])
    W1 = np.concatenate([[0.0], np.cumsum(dt / 6.0 * (wa * (2 * a + b) + wb * (a + 2 * b)))])
    s = t - d_max
    # W0 and W1 at s: the whole intervals before s, then the part of s's interval up to s
    i = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)
    u = np.clip(s - t[i], 0.0, None)
    slope = (w[i + 1] - w[i]) / (t[i + 1] - t[i])
    W0s = W0[i] + w[i] * u + 0.5 * slope * u * u
    W1s = W1[i] + t[i] * w[i] * u + 0.5 * (t[i] * slope + w[i]) * u * u + slope * u ** 3 / 3.0
    before = s <= t[0]
    W0s[before], W1s[before] = 0.0, 0.0
    return 2.0 * ((W1 - W1s) - (t - d_max) * (W0 - W0s))


@dataclass(frozen=True)
class FunctionalTerms:
    """``V1 .. V4`` (eqs. 15-18) [J] at each sample time ``t`` [s], :attr:`V` their sum, and the
    integrands ``w_k = Xdot_k^T Phi P(Xdot_k)`` [W] of eq. (18) per robot (for ``V4`` with
    other delay bounds, :func:`delay_term`)."""

    t: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    v3: np.ndarray
    v4: np.ndarray
    w_local: np.ndarray
    w_remote: np.ndarray

    @property
    def V(self) -> np.ndarray:
        return self.v1 + self.v2 + self.v3 + self.v4


def _is_zero_force(profile) -> bool:
    """Whether an operator force profile (:mod:`bilateral.model.forces`) is 0 at all times."""
    for kind, params in profile.terms():
        if kind == KIND_CONSTANT and params[0] != 0.0:
            return False
        if kind == KIND_HANN and params[0] != 0.0:
            return False
        if kind == KIND_TABLE and any(f != 0.0 for f in params[1 + int(params[0]):]):
            return False
    return True


def sampled_functional(sc: Scenario, t, q_local, qd_local, q_remote, qd_remote,
                       delays: tuple[float, float]) -> FunctionalTerms:
    """``V = V1 + V2 + V3 + V4`` (eqs. 15-18) [J] from joint states sampled at the times ``t``
    [s] (a live pair's ticks, :class:`bilateral.live.pair.PairRun`), in free motion.

    ``V1`` (eq. 15) and ``V3`` (eq. 17) at each sample from the states (the continuous formulas:
    the positions are the robots', not the packets'); ``V4`` (eq. 18) from ``Xdot_k`` at the
    samples by :func:`delay_term` with the delay bounds ``delays``; ``V2`` (eq. 16) is 0: the
    scenario must have no operator force and no environment (free motion, the case where
    Theorem 1's V is non-increasing), else ValueError (the external power is not recorded).

    Parameters
    ----------
    sc : Scenario
        Quadratic-family sub-task (as :func:`reference_v1_v3`).
    t : (samples,) float array [s], starting at 0
    q_local, qd_local : (samples, n) float arrays [rad, rad/s]
    q_remote, qd_remote : (samples, m) float arrays [rad, rad/s]
    delays : (float, float)
        ``(d_l,max, d_r,max)`` [s]: the bound on the local's signal (forward) and on the
        remote's (backward) that eq. (18) integrates over; for a sampled loop the certificate's
        ``d + 2 h`` (``certify(sc, rate=...).delay_forward_max``, ``.delay_backward_max``).

    Returns
    -------
    FunctionalTerms
    """
    forces = [sc.operator_force(a) for a in sc.task_axes]
    if sc.environment is not None or not all(_is_zero_force(f) for f in forces):
        raise ValueError(f"scenario {sc.name!r}: V2 (eq. 16) along a sampled run needs free motion (no operator "
                         "force, environment.kind = \"none\"): the external power is not recorded")
    t = np.asarray(t, dtype=float)
    v1, Xl, Xdl, Xr, Xdr = _kinetic_term(sc, *(np.asarray(a, dtype=float)
                                               for a in (q_local, qd_local, q_remote, qd_remote)))
    c = sc.controller
    phi = np.asarray(c.phi, dtype=float)
    w = [np.sum(phi * Xd * shape(c.shaping, c.b, Xd, c.width), axis=1) for Xd in (Xdl, Xdr)]
    v4 = delay_term(t, w[0], float(delays[0])) + delay_term(t, w[1], float(delays[1]))
    return FunctionalTerms(t, v1, np.zeros(len(t)), _spring_term(sc, Xl - Xr), v4, w[0], w[1])
