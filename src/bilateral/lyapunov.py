"""The Lyapunov-Krasovskii functional ``V = V1 + V2 + V3 + V4`` (eqs. 15-18) along a run.

The compiled core evaluates V at every output sample from its own quadratures
(``src/core/closed_loop.hpp``); this module checks it: an independent NumPy evaluation of
``V1`` and ``V3`` from the recorded states (``V3`` vectorised over the samples), and the
monotonicity measure used in tests and sweeps. ``V2`` starts at 0 (the constants
``vartheta_k`` of eq. (16) are dropped: they do not change ``Vdot``).
"""

from __future__ import annotations

import numpy as np

from bilateral.scenario import Scenario
from bilateral.shaping import ALL_SHAPING_CODES, shape_integral
from bilateral.sim.trajectory import Trajectory
from bilateral.subtask import quadratic_cost_matrices

__all__ = ["largest_increase", "reference_v1_v3"]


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
    from bilateral.robots.urdf import robot_terms

    local, remote = sc.local.chain(), sc.remote.chain()
    n, m = local.dof, remote.dof
    local_terms, remote_terms = robot_terms(local), robot_terms(remote)  # one Data per robot
    ql, qdl = traj.block("local_q", n), traj.block("local_qd", n)
    qr, qdr = traj.block("remote_q", m), traj.block("remote_qd", m)
    st = sc.subtask
    Q, c = quadratic_cost_matrices(st.kind, m, {"Q": st.Q, "c": st.c, "center": st.center, "weight": st.weight})
    v1 = np.empty(len(traj))
    for i in range(len(traj)):
        Ml = local_terms(ql[i], qdl[i])[0]
        Mr, _, _, _, J, _ = remote_terms(qr[i], qdr[i])
        psi = -(Q @ qr[i] + c)
        zeta = psi - np.linalg.pinv(J) @ (J @ psi)
        phir = qdr[i] - zeta
        v1[i] = 0.5 * qdl[i] @ Ml @ qdl[i] + 0.5 * phir @ Mr @ phir
    code = ALL_SHAPING_CODES[sc.controller.shaping]
    dx = traj.positions("local") - traj.positions("remote")
    v3 = np.zeros(len(traj))
    for j, phi in enumerate(sc.controller.phi):
        v3 += phi * shape_integral(code, sc.controller.b, dx[:, j], sc.controller.width)
    return v1, v3
