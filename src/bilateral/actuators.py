"""Actuator saturation ``S(tau)``, eq. (2)."""

from __future__ import annotations

import numpy as np

from bilateral.jit import njit

__all__ = ["saturate", "saturate_into"]


@njit(cache=True, error_model="numpy", inline="always")
def saturate_into(tau, torque_limit, out):
    """Per-joint saturation ``s_i(tau_i) = clip(tau_i, -B_i, B_i)``, eq. (2).

    Parameters
    ----------
    tau : (n,) float array
        Commanded torques [N m].
    torque_limit : (n,) float array
        Saturation levels ``B_i > 0`` [N m].
    out : (n,) float array, written
        Applied torques [N m]. May alias ``tau``.
    """
    for i in range(tau.shape[0]):
        b = torque_limit[i]
        v = tau[i]
        if v > b:
            v = b
        elif v < -b:
            v = -b
        out[i] = v


def saturate(tau, torque_limit) -> np.ndarray:
    """Saturated copy of ``tau`` [N m]; ``torque_limit`` is one number or one per joint."""
    tau = np.asarray(tau, dtype=float)
    limit = np.broadcast_to(np.asarray(torque_limit, dtype=float), tau.shape).copy()
    if np.any(limit <= 0):
        raise ValueError(f"torque_limit must be > 0, got {limit.tolist()}")
    out = np.empty_like(tau)
    saturate_into(np.ascontiguousarray(tau), limit, out)
    return out
