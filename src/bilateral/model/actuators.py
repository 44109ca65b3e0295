"""Actuator saturation ``S(tau)``, eq. (2).

Plain NumPy, for the tests, the reference loop and analysis; the simulation saturates in the
compiled core (``src/core/side.hpp``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["saturate", "saturate_into"]


def saturate_into(tau, torque_limit, out) -> None:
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
    # B where tau > B, -B where tau < -B, tau otherwise (a NaN torque stays NaN)
    np.copyto(out, np.where(tau > torque_limit, torque_limit, np.where(tau < -torque_limit, -torque_limit, tau)))


def saturate(tau, torque_limit) -> np.ndarray:
    """Saturated copy of ``tau`` [N m]; ``torque_limit`` is one number or one per joint."""
    tau = np.asarray(tau, dtype=float)
    limit = np.broadcast_to(np.asarray(torque_limit, dtype=float), tau.shape).copy()
    if np.any(limit <= 0):
        raise ValueError(f"torque_limit must be > 0, got {limit.tolist()}")
    out = np.empty_like(tau)
    saturate_into(tau, limit, out)
    return out
