"""A plain NumPy implementation of the same closed loop, for differential tests and as the
benchmarks' baseline (slow: Python runs every step).

It shares only the robot terms, the profile evaluators and the saturation with the compiled
core;
the delay line, the null-space terms (``numpy.linalg.pinv`` and an independent derivation of
``zetadot``), the control law (:func:`npd_torque_numpy`) and the integrator are written
again here.
"""

from __future__ import annotations

import numpy as np

from bilateral.config.scenario import Scenario
from bilateral.model import forces as fo
from bilateral.model.channel import delay_value
from bilateral.model.controllers.npd import npd_torque_numpy
from bilateral.model.forces import force_value, wall_force
from bilateral.model.robots import robot_terms
from bilateral.sim.plan import Plan, compile_plan

__all__ = ["ReferenceLoop", "hermite_root"]


def hermite_root(p0: float, m0: float, p1: float, m1: float) -> float:
    """Root in (0, 1) of the cubic Hermite ``p(theta)`` with values ``p0, p1`` (of opposite
    signs) and scaled slopes ``m0, m1``, by bisection to 1e-14 (the contact event of a step)."""
    lo, hi, flo = 0.0, 1.0, p0
    for _ in range(60):
        th = 0.5 * (lo + hi)
        om = 1.0 - th
        f = ((1.0 + 2.0 * th) * om * om * p0 + th * om * om * m0 + th * th * (3.0 - 2.0 * th) * p1
             + th * th * (th - 1.0) * m1)
        if (f > 0.0) == (flo > 0.0):
            lo, flo = th, f
        else:
            hi = th
        if hi - lo < 1e-14:
            break
    return 0.5 * (lo + hi)


class ReferenceLoop:
    """NumPy RK4 integration of a scenario on the kernel's time grid.

    The state is ``[q_l, qd_l, q_r, qd_r]`` (no Lyapunov quadratures). Delayed end-effector
    positions use the same cubic Hermite rule as the kernel (history at grid times,
    extrapolation of the last interval inside the current step).
    """

    def __init__(self, sc: Scenario, plan: Plan | None = None, *, local=None, remote=None):
        """``local``/``remote`` replace the scenario's robot models by any object with the
        robot interface (``dof``, ``terms``), e.g. a :class:`bilateral.model.robots.urdf.UrdfChain`
        of the same arm. Each run gives each robot its own Pinocchio Data
        (:func:`bilateral.model.robots.urdf.robot_terms`), also when both are one model."""
        self.sc = sc
        self.plan = plan or compile_plan(sc)
        self.local = local if local is not None else sc.local.chain()
        self.remote = remote if remote is not None else sc.remote.chain()
        self.n, self.m = self.local.dof, self.remote.dof
        st = sc.subtask
        self.Q, self.c = self.plan.Q, self.plan.cvec
        if st.kind == "manipulability":
            raise NotImplementedError("the reference loop covers quadratic-family sub-tasks")
        self.phi = np.asarray(sc.controller.phi)
        self.z = sc.task_dim
        self.ops = [fo.encode_axis(sc.operator_force(a)) for a in sc.task_axes]

    # -- delay line -------------------------------------------------------------------
    def _delayed(self, s: float, which: int, i: int) -> np.ndarray:
        tg = self.plan.t_grid
        X, Xd = self.hist_x[which], self.hist_xd[which]
        if s <= tg[0] or i == 0:
            return X[0] + (Xd[0] * max(s - tg[0], 0.0) if i == 0 else 0.0)
        k = i - 1 if s >= tg[i] else int(np.searchsorted(tg[: i + 1], s, side="right") - 1)
        h = tg[k + 1] - tg[k]
        th = (s - tg[k]) / h
        h00, h10 = (1 + 2 * th) * (1 - th) ** 2, th * (1 - th) ** 2
        h01, h11 = th**2 * (3 - 2 * th), th**2 * (th - 1)
        return h00 * X[k] + h10 * h * Xd[k] + h01 * X[k + 1] + h11 * h * Xd[k + 1]

    # -- right-hand side --------------------------------------------------------------
    def zeta_terms(self, q, qd, J, Jdot):
        """``zeta = (I - J^+ J) Psi`` and ``zetadot`` by the product rule on ``J^+``."""
        psi = -(self.Q @ q + self.c)
        psid = -(self.Q @ qd)
        Jp = np.linalg.pinv(J)
        A = J @ J.T
        Ainv = np.linalg.inv(A)
        Jpd = Jdot.T @ Ainv - J.T @ Ainv @ (Jdot @ J.T + J @ Jdot.T) @ Ainv
        N = np.eye(len(q)) - Jp @ J
        Nd = -(Jpd @ J + Jp @ Jdot)
        return N @ psi, Nd @ psi + N @ psid

    def rhs(self, t: float, y: np.ndarray, i: int, store: bool) -> np.ndarray:
        n, m, p, sc = self.n, self.m, self.plan, self.sc
        ql, qdl, qr, qdr = y[:n], y[n:2 * n], y[2 * n:2 * n + m], y[2 * n + m:]
        Ml, Cl, Gl, Xl, Jl, _ = self.local_terms(ql, qdl)
        Mr, Cr, Gr, Xr, Jr, Jdr = self.remote_terms(qr, qdr)
        if store:
            self.hist_x[0][i], self.hist_xd[0][i] = Xl, Jl @ qdl
            self.hist_x[1][i], self.hist_xd[1][i] = Xr, Jr @ qdr
        d_f = delay_value(p.fwd_code, p.fwd_params, t)
        d_b = delay_value(p.bwd_code, p.bwd_params, t)
        e_l = Xl - self._delayed(t - d_b, 1, i)
        e_r = Xr - self._delayed(t - d_f, 0, i)
        zeta, zetad = self.zeta_terms(qr, qdr, Jr, Jdr)
        ctrl = sc.controller
        tau_l = npd_torque_numpy(Ml, Cl, Gl, Jl, np.zeros(n), np.zeros(n), qdl, e_l, self.phi, ctrl.shaping, ctrl.b,
                                 np.asarray(ctrl.sigma_local), ctrl.width)
        tau_r = npd_torque_numpy(Mr, Cr, Gr, Jr, zeta, zetad, qdr, e_r, self.phi, ctrl.shaping, ctrl.b,
                                 np.asarray(ctrl.sigma_remote), ctrl.width)
        tau_l = np.clip(tau_l, -p.lB, p.lB)
        tau_r = np.clip(tau_r, -p.rB, p.rB)
        F_op = np.array([force_value(self.ops[j], t) for j in range(self.z)])
        F_env = np.zeros(self.z)
        if p.env_code == 1:
            wall_force(p.env_params, Xr, Jr @ qdr, F_env)
        qdd_l = np.linalg.solve(Ml, tau_l + Jl.T @ F_op - Cl @ qdl - Gl)
        qdd_r = np.linalg.solve(Mr, tau_r + Jr.T @ F_env - Cr @ qdr - Gr)
        return np.concatenate([qdl, qdd_l, qdr, qdd_r])

    def run(self, steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Integrate ``steps`` grid steps (all by default). Returns ``(t, states)``."""
        tg = self.plan.t_grid
        N = len(tg) - 1 if steps is None else min(steps, len(tg) - 1)
        z = self.z
        self.local_terms, self.remote_terms = robot_terms(self.local), robot_terms(self.remote)
        self.hist_x = [np.zeros((N + 1, z)), np.zeros((N + 1, z))]
        self.hist_xd = [np.zeros((N + 1, z)), np.zeros((N + 1, z))]
        y = self.plan.y0[: 2 * self.n + 2 * self.m].copy()
        out = np.empty((N + 1, y.size))
        for i in range(N + 1):
            t = tg[i]
            k1 = self.rhs(t, y, i, True)
            out[i] = y
            if i == N:
                break
            h = tg[i + 1] - t
            y_new = self._rk4(t, h, y, k1, i)
            if self.plan.env_code == 1:
                # contact onset/release inside the step: split it there, as the kernel does
                p0, pd0 = self._penetration(y)
                p1, pd1 = self._penetration(y_new)
                if (p0 > 0) != (p1 > 0):
                    theta = hermite_root(p0, pd0 * h, p1, pd1 * h)
                    if 1e-9 < theta < 1 - 1e-9:
                        y_mid = self._rk4(t, theta * h, y, k1, i)
                        k1m = self.rhs(t + theta * h, y_mid, i, False)
                        y_new = self._rk4(t + theta * h, (1 - theta) * h, y_mid, k1m, i)
            y = y_new
        return tg[: N + 1], out

    def _rk4(self, t, h, y, k1, i):
        k2 = self.rhs(t + h / 2, y + h / 2 * k1, i, False)
        k3 = self.rhs(t + h / 2, y + h / 2 * k2, i, False)
        k4 = self.rhs(t + h, y + h * k3, i, False)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _penetration(self, y) -> tuple[float, float]:
        """Wall penetration [m] and its rate [m/s] of the remote tip."""
        n, m = self.n, self.m
        _, _, _, X, J, _ = self.remote_terms(y[2 * n:2 * n + m], y[2 * n + m:])
        w = self.plan.env_params
        normal = w[1:1 + self.z]
        return float(w[0] - normal @ X), float(-normal @ (J @ y[2 * n + m:]))
