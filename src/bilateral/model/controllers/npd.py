"""The paper's task-space nonlinear-proportional plus damping (nP+D) law, eq. (7).

``tau_k = -Theta_k - J_k^T Phi P(e_k) - Sigma_k phi_k`` with
``Theta_k = -M_k zetadot_k - C_k zeta_k - G_k`` (eq. 6) and ``phi_k = qd_k - zeta_k`` (eq. 5).
For the local robot ``zeta_l = 0``, so ``tau_l = G_l - J_l^T Phi P(e_l) - Sigma_l qd_l``
(eq. 46).

:func:`npd_torque` and :func:`task_space_torque` are plain Python on NumPy arrays, writing
into the caller's arrays, with the arithmetic (and its order) of the compiled core's per-step
law (``task_space_torque`` of ``src/core/side.hpp``, the shaping of
``src/core/law/shaping.hpp``); :func:`npd_torque_numpy` is an independent vectorised
evaluation for tests and analysis.
"""

from __future__ import annotations

import numpy as np

from bilateral.model.shaping import ALL_SHAPING_CODES, shape_value

__all__ = ["npd_torque", "npd_torque_numpy", "task_space_torque"]


def npd_torque(M, C, G, J, zeta, zetad, qd, e, phi, shaping_code, b, sigma, tau_cmd, coord, width=1.0):
    """Commanded torque of the nP+D law, eq. (7).

    Parameters
    ----------
    M, C : (n, n) float arrays
        Inertia [kg m^2] and Coriolis [kg m^2/s] matrices.
    G : (n,) float array
        Gravity torques [N m].
    J : (z, n) float array
        Task Jacobian [m/rad].
    zeta, zetad : (n,) float arrays
        Null-space velocity ``zeta`` [rad/s] and its derivative [rad/s^2] (zero for the
        local robot).
    qd : (n,) float array
        Joint rates [rad/s].
    e : (z,) float array
        Delayed task-space error ``e_k`` of eq. (4) [m].
    phi : (z,) float array
        Diagonal of ``Phi`` [N/m].
    shaping_code : int
        0 for ``b atan``, 1 for ``b tanh``, 2 for the linear ``b e`` of P+D
        (:data:`bilateral.model.shaping.ALL_SHAPING_CODES`).
    b : float
        Amplitude of the shaping function.
    sigma : (n,) float array
        Diagonal of ``Sigma`` [N m s/rad].
    tau_cmd : (n,) float array, written
        Commanded torque [N m] (before saturation).
    coord : (z,) float array, written
        Coordination force ``Phi P(e)`` [N].
    width : float
        The shaping's width [m] (:mod:`bilateral.model.shaping`).

    Returns
    -------
    float
        ``max_i |(M zetadot + C zeta)_i|`` [N m], the dissipation term of Remark 5.
    """
    for j in range(e.shape[0]):
        coord[j] = phi[j] * shape_value(shaping_code, b, float(e[j]), width)
    return task_space_torque(M, C, G, J, zeta, zetad, qd, coord, sigma, tau_cmd)


def task_space_torque(M, C, G, J, zeta, zetad, qd, coord, sigma, tau_cmd):
    """``tau = -Theta - J^T coord - Sigma (qd - zeta)`` (eq. 7 with any task-space coupling force
    ``coord`` [N]: ``Phi P(e)`` for nP+D, the baseline schemes' own in
    :mod:`bilateral.model.controllers.baselines`), ``-Theta = M zetadot + C zeta + G`` (eq. 6).
    Arguments as :func:`npd_torque`; returns the dissipation term of Remark 5 [N m]."""
    n = qd.shape[0]
    z = coord.shape[0]
    diss = 0.0
    for i in range(n):
        mz = 0.0
        for a in range(n):
            mz += M[i, a] * zetad[a] + C[i, a] * zeta[a]
        diss = max(diss, abs(mz))
        jf = 0.0
        for j in range(z):
            jf += J[j, i] * coord[j]
        # -Theta = M zetad + C zeta + G
        tau_cmd[i] = mz + G[i] - jf - sigma[i] * (qd[i] - zeta[i])
    return diss


def npd_torque_numpy(M, C, G, J, zeta, zetad, qd, e, phi, shaping: str, b: float, sigma,
                     width: float = 1.0) -> np.ndarray:
    """Reference NumPy evaluation of eq. (7), for tests and analysis [N m] (``width``: the shaping's
    width [m])."""
    from bilateral.model.shaping import shape

    if shaping not in ALL_SHAPING_CODES:
        raise ValueError(f"shaping {shaping!r}: expected one of {sorted(ALL_SHAPING_CODES)}")
    theta = -M @ zetad - C @ zeta - G
    return -theta - J.T @ (np.asarray(phi) * shape(shaping, b, e, width)) - np.asarray(sigma) * (qd - zeta)
