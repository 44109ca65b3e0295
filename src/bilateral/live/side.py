"""One side of the closed loop, steppable a tick at a time: a robot with its half of eq. (7),
fed with the newest position received from the other side (held until the next one).

A live node (and the console) advances its :class:`Side` by one fixed step per tick: its
dynamics (eq. 1), gravity compensation and the remote robot's null-space sub-task (eqs. 5,
45), the nP+D law (eq. 7) with the error ``e = X - X_peer`` against the received position
(eq. 4: the delay the controller sees is the network delay plus the packet's age), the
saturation (eq. 2), and the operator force (local side) or the wall (remote side). The law is
the offline kernel's: the same compiled functions (:func:`bilateral.robots.planar.planar_terms`,
:func:`bilateral.subtask.null_space_velocity`, :func:`bilateral.controllers.npd.npd_torque`,
:func:`bilateral.actuators.saturate_into`, :func:`bilateral.forces.force_value` /
:func:`bilateral.forces.wall_force`, :func:`bilateral.sim.kernel.spd_solve`), composed for one
robot instead of two. Classical RK4 per tick (the peer's position constant over the tick);
planar robots only so far.

Without a valid packet for the link timeout the node calls :meth:`Side.step` with
``coupled=False``: the coordination force is dropped (``e = 0``) and the side keeps only its
damping and gravity compensation.
"""

from __future__ import annotations

import numpy as np

from bilateral.actuators import saturate_into
from bilateral.controllers.npd import npd_torque
from bilateral.forces import force_value, wall_force
from bilateral.jit import njit
from bilateral.robots.planar import planar_terms
from bilateral.sim.kernel import spd_solve
from bilateral.sim.layout import kernel_index, scratch_size, scratch_views
from bilateral.subtask import cost_gradient_hessian_into, null_space_velocity

__all__ = ["SIDES", "Side", "side_rhs", "side_step"]

SIDES = ("local", "remote")


@njit(cache=True, error_model="numpy")
def side_rhs(t, y, dy, is_remote, peer_X, coupled, geom, grav, B, sigma, phi, shaping_code, b, sub_code, Q, cvec,
             sub_gain, ops, env_code, env_params, robot, F, zero):
    """Right-hand side of one side at ``(t, y)``, ``y = [q, qd]`` [rad, rad/s]; ``peer_X`` the
    other side's received position [m] (unused when not ``coupled``). ``robot`` is a
    :class:`bilateral.sim.layout.RemoteScratch` of this robot's size (its outputs: ``X``,
    ``Xdot``, ``tau_cmd``, ``tau``, ``coordination``, ``zeta``, ``ste``), ``F`` the operator or
    wall force [N] written here, ``zero`` an n-vector of zeros."""
    n = robot.M.shape[0]
    z = robot.X.shape[0]
    q, qd = robot.q, robot.qd
    for i in range(n):
        q[i] = y[i]
        qd[i] = y[n + i]
    planar_terms(geom, grav, q, qd, robot.terms_work, robot.M, robot.C, robot.G, robot.X, robot.J, robot.Jdot)
    for j in range(z):
        a = 0.0
        for i in range(n):
            a += robot.J[j, i] * qd[i]
        robot.Xdot[j] = a
        robot.e[j] = robot.X[j] - peer_X[j] if coupled else 0.0  # eq. (4), with the received position
    zeta, zetad = zero, zero
    if is_remote:
        cost_gradient_hessian_into(sub_code, Q, cvec, sub_gain, geom, q, robot.J, robot.grad, robot.hess,
                                   robot.cost_work)
        for i in range(n):
            robot.psi[i] = -robot.grad[i]
            a = 0.0
            for k in range(n):
                a += robot.hess[i, k] * qd[k]
            robot.psid[i] = -a
        null_space_velocity(robot.J, robot.Jdot, robot.psi, robot.psid, qd, robot.gram, robot.gram_inverse,
                            robot.null_space_work, robot.zeta, robot.zetad, robot.ste)
        zeta, zetad = robot.zeta, robot.zetad
    npd_torque(robot.M, robot.C, robot.G, robot.J, zeta, zetad, qd, robot.e, phi, shaping_code, b, sigma,
               robot.tau_cmd, robot.coordination)  # eq. (7)
    saturate_into(robot.tau_cmd, B, robot.tau)  # eq. (2)
    if not is_remote:
        for j in range(z):
            F[j] = force_value(ops[j], t)
    elif env_code == 1:
        wall_force(env_params, robot.X, robot.Xdot, F)
    else:
        for j in range(z):
            F[j] = 0.0
    # eq. (1): M qdd = S(tau) + J^T F - C qd - G
    rhs = robot.dynamics_rhs
    for i in range(n):
        a = robot.tau[i] - robot.G[i]
        for j in range(z):
            a += robot.J[j, i] * F[j]
        for k in range(n):
            a -= robot.C[i, k] * qd[k]
        rhs[i] = a
    spd_solve(robot.M, rhs, robot.qdd, robot.cholesky)
    for i in range(n):
        dy[i] = qd[i]
        dy[n + i] = robot.qdd[i]


@njit(cache=True, error_model="numpy")
def side_step(t, h, y, is_remote, peer_X, coupled, geom, grav, B, sigma, phi, shaping_code, b, sub_code, Q, cvec,
              sub_gain, ops, env_code, env_params, robot, F, zero, k1, k2, k3, k4, ys):
    """One classical RK4 step of ``h`` [s] from ``(t, y)`` with ``peer_X`` held; ``y`` is updated
    (the scratch then holds the last stage's values: :func:`side_rhs` at the new state gives
    its outputs)."""
    m = y.shape[0]
    side_rhs(t, y, k1, is_remote, peer_X, coupled, geom, grav, B, sigma, phi, shaping_code, b, sub_code, Q, cvec,
             sub_gain, ops, env_code, env_params, robot, F, zero)
    for a in range(m):
        ys[a] = y[a] + 0.5 * h * k1[a]
    side_rhs(t + 0.5 * h, ys, k2, is_remote, peer_X, coupled, geom, grav, B, sigma, phi, shaping_code, b, sub_code,
             Q, cvec, sub_gain, ops, env_code, env_params, robot, F, zero)
    for a in range(m):
        ys[a] = y[a] + 0.5 * h * k2[a]
    side_rhs(t + 0.5 * h, ys, k3, is_remote, peer_X, coupled, geom, grav, B, sigma, phi, shaping_code, b, sub_code,
             Q, cvec, sub_gain, ops, env_code, env_params, robot, F, zero)
    for a in range(m):
        ys[a] = y[a] + h * k3[a]
    side_rhs(t + h, ys, k4, is_remote, peer_X, coupled, geom, grav, B, sigma, phi, shaping_code, b, sub_code, Q,
             cvec, sub_gain, ops, env_code, env_params, robot, F, zero)
    for a in range(m):
        y[a] = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


class Side:
    """One robot and its half of the closed loop, for a live node: :meth:`step` advances it by
    one tick of ``1 / rate`` [s] against the peer position it is given.

    Parameters
    ----------
    sc : Scenario
        Planar robots (the URDF path is not steppable yet).
    which : "local" or "remote"
    rate : float
        Ticks per second [Hz]; the step is ``1 / rate``.
    """

    def __init__(self, sc, which: str, rate: float = 1000.0) -> None:
        from bilateral import forces as fo
        from bilateral.scenario import ScenarioError
        from bilateral.sim.plan import compile_plan

        if which not in SIDES:
            raise ValueError(f"side {which!r}: expected one of {SIDES}")
        if sc.uses_urdf:
            raise ScenarioError(f"{which}.model = 'urdf': a live side steps planar robots only so far")
        if sc.task_dim != 2:
            raise ScenarioError("a live side needs the planar task space (x, y)")
        plan = compile_plan(sc.with_changes({"solver.method": "auto"}))  # gains and models only
        self.which, self.h, self.t = which, 1.0 / rate, 0.0
        self.is_remote = which == "remote"
        spec = sc.remote if self.is_remote else sc.local
        n = spec.dof
        self.n = n
        self.y = np.concatenate([np.asarray(spec.q0, float), np.asarray(spec.qd0, float)])
        # the RemoteScratch of a kernel index sized for this robot (it has every field either side needs)
        self._work = np.zeros(scratch_size(1, n, 2))
        self._robot = scratch_views(self._work, kernel_index(1, n, 2))[1]
        ops = [fo.encode_axis(sc.operator_force(a)) for a in sc.task_axes]
        if self.is_remote:
            args = (plan.rgeom, plan.rgrav, plan.rB, plan.rsigma)
        else:
            args = (plan.lgeom, plan.lgrav, plan.lB, plan.lsigma)
        self._args = (*args, plan.phi, plan.shaping_code, plan.b, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain,
                      (ops[0], ops[1], ops[1]), plan.env_code, plan.env_params)
        self.F = np.zeros(2)
        self._zero = np.zeros(n)
        self._bufs = tuple(np.zeros(2 * n) for _ in range(5))
        self._dy = np.zeros(2 * n)
        self._peer = np.zeros(2)
        # load both compiled functions now, not in the first tick of a real-time loop
        y0 = self.y.copy()
        self.step(None)
        self.y[:], self.t = y0, 0.0
        self.outputs()  # the outputs at t = 0, uncoupled

    @property
    def robot(self):
        """The side's scratch: ``X``, ``Xdot``, ``tau_cmd``, ``tau``, ``coordination``, ``zeta``,
        ``ste`` at the last :meth:`outputs` or :meth:`step`."""
        return self._robot

    def outputs(self, peer_X=None) -> None:
        """Evaluate the right-hand side at the current state (fills :attr:`robot` and :attr:`F`)."""
        coupled = peer_X is not None
        if coupled:
            self._peer[:] = peer_X
        side_rhs(self.t, self.y, self._dy, self.is_remote, self._peer, coupled, *self._args, self._robot, self.F,
                 self._zero)

    def step(self, peer_X=None) -> None:
        """Advance one tick with the peer position ``peer_X`` [m] held (None: uncoupled, the
        watchdog's safe mode), then evaluate the outputs at the new state."""
        coupled = peer_X is not None
        if coupled:
            self._peer[:] = peer_X
        side_step(self.t, self.h, self.y, self.is_remote, self._peer, coupled, *self._args, self._robot, self.F,
                  self._zero, *self._bufs)
        self.t += self.h
        side_rhs(self.t, self.y, self._dy, self.is_remote, self._peer, coupled, *self._args, self._robot, self.F,
                 self._zero)
