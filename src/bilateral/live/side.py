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
robot instead of two. The robot sits behind a small driver interface (:class:`RobotDriver`:
read the joints, write the torques, once per tick); the shipped one is the scenario's
simulated robot, integrated by classical RK4 over each tick with the torque held (a digital
controller's zero-order hold) and the peer's position constant over the tick. Planar robots use
the compiled closed-form terms; URDF robots the compiled rigid-body terms of their kinematic tree
(:class:`bilateral.robots.tree_dynamics.TreeTerms`, buffers per side; equal to Pinocchio's to
round-off) at every evaluation, then the same compiled law (:func:`spatial_side_rhs`). Either
way a tick is a few compiled calls, none per RK4 stage: the law at the state
(:func:`side_rhs`, :func:`spatial_side_outputs`) and the plant over the tick
(:func:`plant_step`, :func:`spatial_plant_step`).

Without a valid packet for the link timeout the node calls :meth:`Side.step` with
``coupled=False``: the coordination force is dropped (``e = 0``) and the side keeps only its
damping and gravity compensation.
"""

from __future__ import annotations

import math
import warnings
from types import SimpleNamespace
from typing import Protocol

import numpy as np

from bilateral._core import PlanarTick, SimulatedPlanar
from bilateral.actuators import saturate_into
from bilateral.controllers.npd import npd_torque
from bilateral.forces import force_value, wall_force
from bilateral.jit import njit
from bilateral.robots.planar import planar_terms
from bilateral.robots.tree_dynamics import TreeTerms, tree_terms_into
from bilateral.sim.core_structures import planar_law, side_model
from bilateral.sim.kernel import spd_solve
from bilateral.sim.layout import kernel_index, scratch_size, scratch_views
from bilateral.sim.spatial import load_terms
from bilateral.subtask import (
    cost_gradient_hessian_into,
    null_space_velocity,
    spatial_manipulability_into,
    spatial_manipulability_work_size,
)

__all__ = ["LIVE_CONTROLLERS", "SIDES", "RobotDriver", "Side", "SimulatedRobot", "check_live_controller", "plant_rhs",
           "plant_step", "side_rhs", "spatial_plant_step", "spatial_side_outputs"]

SIDES = ("local", "remote")
#: the outputs of the core's law a side shows as :attr:`Side.robot` (views of its buffers)
CORE_OUTPUTS = ("q", "qd", "X", "Xdot", "M", "C", "G", "J", "Jdot", "e", "zeta", "zetad", "ste", "tau_cmd", "tau",
                "coordination")
LIVE_CONTROLLERS = ("npd", "pd", "tdpa")


LIVE_REASON = ("the live packets carry X, Xdot and the input energy: the wave scheme's waves and joint-space P+d's "
               "joint angles run offline only")


def check_live_controller(sc, allowed: tuple[str, ...] = LIVE_CONTROLLERS, reason: str = LIVE_REASON) -> None:
    """Refuse a scenario whose controller a live side does not run (``allowed``: a node's, by
    default), with the ``reason``."""
    if sc.controller.kind not in allowed:
        from bilateral.schema import ScenarioError

        names = ", ".join(f'"{k}"' for k in allowed)
        raise ScenarioError(f"controller.kind = {sc.controller.kind!r}: expected one of {names} on a live side "
                            f"({reason})")


@njit(cache=True, error_model="numpy")
def side_rhs(t, y, dy, is_remote, peer_X, coupled, geom, grav, B, sigma, phi, shaping_code, b, sub_code, Q, cvec,
             sub_gain, ops, env_code, env_params, robot, F, zero):
    """Right-hand side of one side at ``(t, y)``, ``y = [q, qd]`` [rad, rad/s]; ``peer_X`` the
    other side's received position [m] (unused when not ``coupled``). ``robot`` is a
    :class:`bilateral.sim.layout.RemoteScratch` of this robot's size (its outputs: ``X``,
    ``Xdot``, ``tau_cmd``, ``tau``, ``coordination``, ``zeta``, ``ste``), ``F`` the operator or
    wall force [N] written here, ``zero`` an n-vector of zeros."""
    robot_terms_into(y, geom, grav, robot)
    if is_remote:
        cost_gradient_hessian_into(sub_code, Q, cvec, sub_gain, geom, robot.q, robot.J, robot.grad, robot.hess,
                                   robot.cost_work)
    law_and_plant(t, dy, is_remote, peer_X, coupled, B, sigma, phi, shaping_code, b, ops, env_code, env_params, robot,
                  F, zero)


@njit(cache=True, error_model="numpy")
def spatial_side_rhs(t, y, dy, is_remote, peer_X, coupled, Mu, Cp, Gp, X3, J6, Jd6, rows, B, sigma, phi,
                     shaping_code, b, sub_code, Q, cvec, sub_gain, ops, env_code, env_params, robot, F, zero, mwork):
    """:func:`side_rhs` for a URDF robot: its terms at ``y`` in the layout of Pinocchio's buffers
    (:class:`bilateral.robots.tree_dynamics.TreeTerms`; ``rows`` the task axes), the remote's
    sub-task the manipulability (``sub_code = 1``, scratch ``mwork``) or the quadratic family,
    as :func:`bilateral.sim.spatial.spatial_rhs` composes them."""
    n = robot.M.shape[0]
    load_terms(Mu, Cp, Gp, X3, J6, Jd6, rows, 0, n, n, y, robot)
    xdot_into(robot)
    if is_remote:
        if sub_code == 1:
            spatial_manipulability_into(sub_gain, J6, rows, robot.grad, robot.hess, mwork)
        else:
            cost_gradient_hessian_into(0, Q, cvec, sub_gain, robot.J, robot.q, robot.J, robot.grad, robot.hess,
                                       robot.cost_work)
    law_and_plant(t, dy, is_remote, peer_X, coupled, B, sigma, phi, shaping_code, b, ops, env_code, env_params, robot,
                  F, zero)


@njit(cache=True, error_model="numpy", inline="always")
def xdot_into(robot):
    """``Xdot = J qd`` into ``robot``."""
    for j in range(robot.X.shape[0]):
        a = 0.0
        for i in range(robot.M.shape[0]):
            a += robot.J[j, i] * robot.qd[i]
        robot.Xdot[j] = a


@njit(cache=True, error_model="numpy", inline="always")
def law_and_plant(t, dy, is_remote, peer_X, coupled, B, sigma, phi, shaping_code, b, ops, env_code, env_params, robot,
                  F, zero):
    """Eq. (7) from the robot terms in ``robot`` (and, for the remote, its sub-task's gradient and
    Hessian in ``robot.grad``, ``robot.hess``): the error against ``peer_X``, the null-space
    velocity (eqs. 5, 45), the nP+D torque, the saturation (eq. 2), the side's force and the
    acceleration (eq. 1) into ``dy``."""
    n = robot.M.shape[0]
    qd = robot.qd
    for j in range(robot.X.shape[0]):
        robot.e[j] = robot.X[j] - peer_X[j] if coupled else 0.0  # eq. (4), with the received position
    zeta, zetad = zero, zero
    if is_remote:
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
    side_force(t, is_remote, ops, env_code, env_params, robot, F)
    plant_acceleration(robot, robot.tau, F, dy)


@njit(cache=True, error_model="numpy", inline="always")
def robot_terms_into(y, geom, grav, robot):
    """The planar chain's terms (eqs. 1, 3) at ``y = [q, qd]`` into ``robot``, with ``Xdot = J qd``."""
    n = robot.M.shape[0]
    q, qd = robot.q, robot.qd
    for i in range(n):
        q[i] = y[i]
        qd[i] = y[n + i]
    planar_terms(geom, grav, q, qd, robot.terms_work, robot.M, robot.C, robot.G, robot.X, robot.J, robot.Jdot)
    xdot_into(robot)


@njit(cache=True, error_model="numpy", inline="always")
def side_force(t, is_remote, ops, env_code, env_params, robot, F):
    """The side's external force [N] into ``F``: the operator's (local) or the wall's (remote)."""
    z = robot.X.shape[0]
    if not is_remote:
        for j in range(z):
            F[j] = force_value(ops[j], t)
    elif env_code == 1:
        wall_force(env_params, robot.X, robot.Xdot, F)
    else:
        for j in range(z):
            F[j] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def plant_acceleration(robot, tau, F, dy):
    """Eq. (1) from the terms in ``robot``: ``M qdd = tau + J^T F - C qd - G``; ``dy = [qd, qdd]``."""
    n = robot.M.shape[0]
    z = robot.X.shape[0]
    qd = robot.qd
    rhs = robot.dynamics_rhs
    for i in range(n):
        a = tau[i] - robot.G[i]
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
def plant_rhs(t, y, dy, tau, is_remote, geom, grav, ops, env_code, env_params, robot, F):
    """The simulated robot alone (eq. 1) under the applied torque ``tau`` [N m] held, with its
    operator force or wall: what :class:`SimulatedRobot` integrates between two commands."""
    robot_terms_into(y, geom, grav, robot)
    side_force(t, is_remote, ops, env_code, env_params, robot, F)
    plant_acceleration(robot, tau, F, dy)


@njit(cache=True, error_model="numpy")
def spatial_plant_rhs(y, dy, tau, t, is_remote, Mu, Cp, Gp, X3, J6, Jd6, rows, ops, env_code, env_params, robot, F):
    """:func:`plant_rhs` for a URDF robot, its terms from Pinocchio's buffers at ``y``."""
    n = robot.M.shape[0]
    load_terms(Mu, Cp, Gp, X3, J6, Jd6, rows, 0, n, n, y, robot)
    xdot_into(robot)
    side_force(t, is_remote, ops, env_code, env_params, robot, F)
    plant_acceleration(robot, tau, F, dy)


@njit(cache=True, error_model="numpy")
def spatial_plant_stage(t, y, dy, tau, is_remote, tf, ti, Mu, Cp, Gp, X3, J6, Jd6, twork, rows, ops, env_code,
                        env_params, robot, F):
    """:func:`spatial_plant_rhs` at ``y`` with the robot's terms computed there by the compiled
    tree (:func:`bilateral.robots.tree_dynamics.tree_terms_into`, buffers ``Mu .. Jd6`` and
    ``twork`` of the side's own)."""
    n = robot.M.shape[0]
    tree_terms_into(tf, ti, y[:n], y[n:], Mu, Cp, Gp, X3, J6, Jd6, twork)
    spatial_plant_rhs(y, dy, tau, t, is_remote, Mu, Cp, Gp, X3, J6, Jd6, rows, ops, env_code, env_params, robot, F)


@njit(cache=True, error_model="numpy")
def spatial_plant_step(t, h, y, tau, is_remote, tf, ti, Mu, Cp, Gp, X3, J6, Jd6, twork, rows, ops, env_code,
                       env_params, robot, F, k1, k2, k3, k4, ys):
    """One classical RK4 step of ``h`` [s] of a URDF robot (:func:`spatial_plant_stage`) with
    ``tau`` [N m] held, in one compiled call; ``y`` is updated."""
    m = y.shape[0]
    spatial_plant_stage(t, y, k1, tau, is_remote, tf, ti, Mu, Cp, Gp, X3, J6, Jd6, twork, rows, ops, env_code,
                        env_params, robot, F)
    for a in range(m):
        ys[a] = y[a] + 0.5 * h * k1[a]
    spatial_plant_stage(t + 0.5 * h, ys, k2, tau, is_remote, tf, ti, Mu, Cp, Gp, X3, J6, Jd6, twork, rows, ops,
                        env_code, env_params, robot, F)
    for a in range(m):
        ys[a] = y[a] + 0.5 * h * k2[a]
    spatial_plant_stage(t + 0.5 * h, ys, k3, tau, is_remote, tf, ti, Mu, Cp, Gp, X3, J6, Jd6, twork, rows, ops,
                        env_code, env_params, robot, F)
    for a in range(m):
        ys[a] = y[a] + h * k3[a]
    spatial_plant_stage(t + h, ys, k4, tau, is_remote, tf, ti, Mu, Cp, Gp, X3, J6, Jd6, twork, rows, ops, env_code,
                        env_params, robot, F)
    for a in range(m):
        y[a] = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


@njit(cache=True, error_model="numpy")
def spatial_side_outputs(t, y, dy, is_remote, peer_X, coupled, tf, ti, Mu, Cp, Gp, X3, J6, Jd6, twork, rows, B,
                         sigma, phi, shaping_code, b, sub_code, Q, cvec, sub_gain, ops, env_code, env_params, robot, F,
                         zero, mwork):
    """:func:`spatial_side_rhs` at ``y`` with the robot's terms computed there by the compiled
    tree, in one compiled call (a live URDF side's law per tick)."""
    n = robot.M.shape[0]
    tree_terms_into(tf, ti, y[:n], y[n:], Mu, Cp, Gp, X3, J6, Jd6, twork)
    spatial_side_rhs(t, y, dy, is_remote, peer_X, coupled, Mu, Cp, Gp, X3, J6, Jd6, rows, B, sigma, phi,
                     shaping_code, b, sub_code, Q, cvec, sub_gain, ops, env_code, env_params, robot, F, zero, mwork)


@njit(cache=True, error_model="numpy")
def plant_step(t, h, y, tau, is_remote, geom, grav, ops, env_code, env_params, robot, F, k1, k2, k3, k4, ys):
    """One classical RK4 step of ``h`` [s] of :func:`plant_rhs` with ``tau`` held; ``y`` is updated."""
    m = y.shape[0]
    plant_rhs(t, y, k1, tau, is_remote, geom, grav, ops, env_code, env_params, robot, F)
    for a in range(m):
        ys[a] = y[a] + 0.5 * h * k1[a]
    plant_rhs(t + 0.5 * h, ys, k2, tau, is_remote, geom, grav, ops, env_code, env_params, robot, F)
    for a in range(m):
        ys[a] = y[a] + 0.5 * h * k2[a]
    plant_rhs(t + 0.5 * h, ys, k3, tau, is_remote, geom, grav, ops, env_code, env_params, robot, F)
    for a in range(m):
        ys[a] = y[a] + h * k3[a]
    plant_rhs(t + h, ys, k4, tau, is_remote, geom, grav, ops, env_code, env_params, robot, F)
    for a in range(m):
        y[a] = y[a] + h / 6.0 * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])


def operator_encodings(sc) -> tuple:
    """The operator force profile of each task axis, encoded for the compiled code, as the
    triple the kernel reads (a planar scenario's third is its second)."""
    from bilateral import forces as fo

    ops = [fo.encode_axis(sc.operator_force(a)) for a in sc.task_axes]
    return (ops[0], ops[1], ops[2] if len(ops) > 2 else ops[1])


class RobotDriver(Protocol):
    """The hardware boundary of a node: what it needs from its robot once per ``period`` [s].

    A driver for a real arm or haptic device reads the joint encoders (angles [rad] and rates
    [rad/s], in the scenario's joint order and sign convention) and writes the joint torques
    [N m] the amplifiers hold until the next write; the node's loop owns the period (it calls
    ``read``, computes eq. (7), calls ``write``, sleeps). Gravity compensation is in the law,
    so a device with its own compensation needs it switched off. :class:`SimulatedRobot` is the
    one shipped."""

    period: float

    def read(self) -> tuple[np.ndarray, np.ndarray]: ...

    def write(self, tau: np.ndarray) -> None: ...


def models_plan(sc):
    """The scenario's plan for its gains and models only (a live side has no offline grid):
    compiled for the adaptive method, or for RK4 at a 1 ms step with TDPA, which runs offline with
    RK4 only."""
    from bilateral.sim.plan import compile_plan

    solver = {"solver.method": "rk4", "solver.step": 1e-3} if sc.controller.kind == "tdpa" else {
        "solver.method": "auto"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a step warning of the offline integrator does not concern a tick
        return compile_plan(sc.with_changes(solver))


class SimulatedRobot:
    """The scenario's planar robot behind the :class:`RobotDriver` interface: each
    :meth:`write` integrates it (eq. 1, classical RK4) over one ``period`` with the torque held,
    as a digital controller's zero-order hold applies it; the operator force (local) or the
    wall (remote) acts on it."""

    def __init__(self, sc, which: str, rate: float = 1000.0) -> None:
        plan = models_plan(sc)
        self.period, self.t = 1.0 / rate, 0.0
        self.is_remote = which == "remote"
        spec = sc.remote if self.is_remote else sc.local
        self.n = n = spec.dof
        z = sc.task_dim
        self.y = np.concatenate([np.asarray(spec.q0, float), np.asarray(spec.qd0, float)])
        self._work = np.zeros(scratch_size(1, n, z))
        self._robot = scratch_views(self._work, kernel_index(1, n, z))[1]
        ops = operator_encodings(sc)
        geom, grav = (plan.rgeom, plan.rgrav) if self.is_remote else (plan.lgeom, plan.lgrav)
        self._args = (geom, grav, ops, plan.env_code, plan.env_params)
        self.operator_encodings = ops[:z]  # what set_operator_force writes
        self._F = np.zeros(z)
        self._bufs = tuple(np.zeros(2 * n) for _ in range(5))
        # a URDF robot: its compiled tree terms at every stage (buffers of this robot's own);
        # a planar one: the compiled core's simulated robot
        self._urdf: tuple | None = None
        self._core = None
        if spec.model == "urdf":
            self._urdf = (TreeTerms(spec.chain().kinematic_tree()), np.asarray(plan.task_rows, dtype=np.int64))
        else:
            self._core = SimulatedPlanar(model=side_model(plan, which, ops[:z]))
            # what set_operator_force writes: the core's own encodings, views of its model
            self.operator_encodings = tuple(self._core.operator_encoding(j) for j in range(z))

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles [rad] and rates [rad/s] now."""
        return self.y[:self.n].copy(), self.y[self.n:].copy()

    def write(self, tau: np.ndarray) -> None:
        """Apply ``tau`` [N m] for one period (the simulated time advances by it)."""
        tau = np.ascontiguousarray(tau, dtype=float)
        if self._core is not None:
            self._core.step(self.t, self.period, self.y, tau)
        else:
            self._spatial_step(tau)
        self.t += self.period

    def _spatial_step(self, tau: np.ndarray) -> None:
        """Classical RK4 over the period for a URDF robot, its tree terms at each stage: one
        compiled call (:func:`spatial_plant_step`)."""
        assert self._urdf is not None  # a URDF robot (a planar one steps on the core)
        terms_of, rows = self._urdf
        _, _, ops, env_code, env_params = self._args
        spatial_plant_step(self.t, self.period, self.y, tau, self.is_remote, terms_of.tf, terms_of.ti,
                           *terms_of.buffers, terms_of.work, rows, ops, env_code, env_params, self._robot, self._F,
                           *self._bufs)


def _energy_slot(index: int, doc: str) -> property:
    """A float attribute of :class:`Side` kept in slot ``index`` of its ``_energy`` array (the
    core's observer, or an array of its own)."""

    def get(self) -> float:
        return float(self._energy[index])

    def set_(self, value: float) -> None:
        self._energy[index] = value

    return property(get, set_, doc=doc)


class Side:
    """One robot's half of the closed loop for a live node: each :meth:`step` reads the robot
    (through its :class:`RobotDriver`, by default the :class:`SimulatedRobot`), evaluates
    eq. (7) against the peer position it is given, writes the saturated torque for one tick
    of ``1 / rate`` [s], and evaluates the outgoing signal at the new state.

    Parameters
    ----------
    sc : Scenario
        Planar robots (the URDF path is not steppable yet).
    which : "local" or "remote"
    rate : float
        Ticks per second [Hz]; the step is ``1 / rate``.
    driver : RobotDriver, optional
        The robot; default the scenario's, simulated.
    """

    def __init__(self, sc, which: str, rate: float = 1000.0, driver: RobotDriver | None = None) -> None:
        if which not in SIDES:
            raise ValueError(f"side {which!r}: expected one of {SIDES}")
        check_live_controller(sc)
        plan = models_plan(sc)
        self.which, self.h, self.t = which, 1.0 / rate, 0.0
        self.is_remote = which == "remote"
        spec = sc.remote if self.is_remote else sc.local
        n = spec.dof
        self.n = n
        self.driver: RobotDriver = driver if driver is not None else SimulatedRobot(sc, which, rate)
        q, qd = self.driver.read()
        self.y = np.concatenate([q, qd])
        z = self.task_dim = sc.task_dim
        # the RemoteScratch of a kernel index sized for this robot (it has every field either side needs)
        self._work = np.zeros(scratch_size(1, n, z))
        self._robot = scratch_views(self._work, kernel_index(1, n, z))[1]
        ops = operator_encodings(sc)
        if self.is_remote:
            args = (plan.rgeom, plan.rgrav, plan.rB, plan.rsigma)
        else:
            args = (plan.lgeom, plan.lgrav, plan.lB, plan.lsigma)
        self._args = (*args, plan.phi, plan.shaping_code, plan.b, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain,
                      ops, plan.env_code, plan.env_params)
        self._operator = ops[:z]
        self._phi, self._sigma = plan.phi, args[3]
        self.F = np.zeros(z)
        self._zero = np.zeros(n)
        self._dy = np.zeros(2 * n)
        self._peer = np.zeros(z)
        self._urdf: tuple | None = None
        self._law = None
        if spec.model == "urdf":  # the tree terms, buffers of this side's own; the manipulability scratch
            self._urdf = (TreeTerms(spec.chain().kinematic_tree()), np.asarray(plan.task_rows, dtype=np.int64),
                          np.zeros(spatial_manipulability_work_size(n, z)))
        else:  # a planar robot: the compiled core's law; its buffers seen as arrays, its gains set in place
            self._law = planar_law(plan, which, ops[:z])
            self._robot = SimpleNamespace(**{f: getattr(self._law, f) for f in CORE_OUTPUTS})
            self.F = self._law.F
            self._phi, self._sigma = self._law.phi, self._law.sigma
            self._operator = tuple(self._law.operator_encoding(j) for j in range(z))
        if isinstance(self.driver, SimulatedRobot):
            # load the compiled plant now, not in the first tick of a real-time loop
            y0, t0 = self.driver.y.copy(), self.driver.t
            self.driver.write(np.zeros(n))
            self.driver.y[:], self.driver.t = y0, t0
        # the passivity observer of the time-domain passivity approach, kept for every law (its
        # energies are sent in every packet); the controller acts only for controller.kind = "tdpa".
        # Each side starts with half the coupling's spring energy as input, as offline.
        from bilateral.sim.plan import initial_coupling_energy

        self.passivity_control = sc.controller.kind == "tdpa"
        start = 0.5 * initial_coupling_energy(sc)
        # a planar side on its simulated robot ticks in one compiled call (law, observer, plant, law)
        self._tick = None
        self._sim: SimulatedRobot | None = None
        if self._law is not None and isinstance(self.driver, SimulatedRobot) and self.driver._core is not None:
            self._sim = self.driver
            self._tick = PlanarTick(law=self._law, plant=self.driver._core, h=self.h, tdpa=self.passivity_control,
                                    start_energy=start)
            self._energy = self._tick.energy  # a view of the core's observer
        else:
            # energy_in, energy_out, peer_energy_in, observed_energy [J], the damper of the last tick [N s/m]
            self._energy = np.array([start, 0.0, start, start, 0.0])
        self._B = args[2]
        self.outputs()  # the outputs at t = 0, uncoupled

    energy_in = _energy_slot(0, "This side's input energy into the coupling [J] (sent in every packet).")
    energy_out = _energy_slot(1, "This side's output energy from the coupling [J].")
    peer_energy_in = _energy_slot(2, "The peer's newest input energy the observer uses [J].")
    observed_energy = _energy_slot(3, "The passivity observer ``W = E_in,peer - E_out`` [J].")
    damper = _energy_slot(4, "The passivity controller's damper of the last tick [N s/m].")

    @property
    def robot(self):
        """The side's scratch: ``X``, ``Xdot``, ``tau_cmd``, ``tau``, ``coordination``, ``zeta``,
        ``ste`` at the last :meth:`outputs` or :meth:`step`."""
        return self._robot

    def set_operator_force(self, F) -> None:
        """Set the operator force [N] (x, y) acting on the local robot from now on, held until the
        next call (the console's input). The scenario's operator profiles must be constants (a
        console builds its scenario so); the simulated robot's are set alike."""
        encodings = [self._operator]
        if isinstance(self.driver, SimulatedRobot):
            encodings.append(self.driver.operator_encodings)
        for pair in encodings:
            for axis, enc in zip("xyz", pair):
                if enc.shape != (4,) or enc[0] != 1.0 or enc[1] != 0.0:
                    raise ValueError(f"operator.{axis}: the operator force must be a constant profile to be set "
                                     "from outside (a console replaces the scenario's profiles by constants)")
        for pair in encodings:
            for j, enc in enumerate(pair):
                enc[3] = float(F[j])

    def set_gains(self, phi=None, sigma=None) -> None:
        """Change the law's gains from the next evaluation on: ``phi`` (one per task axis, [N/m]) and
        this robot's damping ``sigma`` (one per joint, [N m s/rad]); arrays or scalars."""
        if phi is not None:
            self._phi[:] = phi
        if sigma is not None:
            self._sigma[:] = sigma

    def outputs(self, peer_X=None) -> None:
        """Evaluate eq. (7) at the current state against ``peer_X`` [m] (None: uncoupled),
        filling :attr:`robot` (the torques, ``X``, ``Xdot``) and :attr:`F`."""
        coupled = peer_X is not None
        if coupled:
            self._peer[:] = peer_X
        if self._law is not None:
            self._law.outputs(self.t, self.y, self._peer if coupled else None)
            return
        assert self._urdf is not None  # a URDF robot (a planar one's law is the core's)
        terms_of, rows, mwork = self._urdf
        _, _, B, sigma, phi, shaping_code, b, sub_code, Q, cvec, sub_gain, ops, env_code, env_params = self._args
        spatial_side_outputs(self.t, self.y, self._dy, self.is_remote, self._peer, coupled, terms_of.tf, terms_of.ti,
                             *terms_of.buffers, terms_of.work, rows, B, sigma, phi, shaping_code, b, sub_code, Q, cvec,
                             sub_gain, ops, env_code, env_params, self._robot, self.F, self._zero, mwork)

    def passivity_step(self, peer_energy_in: float | None) -> None:
        """The sampled time-domain passivity approach for this tick (Ryu, Artigas & Preusche 2010,
        eqs. 10-12), after :meth:`outputs`: the port power ``p = Xdot . coordination`` [W] is split
        into input and output energies; the observer ``W = E_in,peer - E_out - max(-p, 0) h`` [J]
        uses the newest input energy the peer sent (None: none received yet, its initial one);
        with :attr:`passivity_control` and ``W < 0`` the damper ``alpha = -W / (h |Xdot|^2)``
        [N s/m] is added to the coupling (``tau -= alpha J^T Xdot``, saturated again), which makes
        ``W = 0``. The observer runs for every law (nothing acts unless ``tdpa``)."""
        r = self._robot
        h = self.h
        if peer_energy_in is not None:
            self.peer_energy_in = float(peer_energy_in)
        p = float(r.Xdot @ r.coordination)
        out = max(-p, 0.0) * h
        W = self.peer_energy_in - self.energy_out - out
        v2 = float(r.Xdot @ r.Xdot)
        self.damper = 0.0
        if self.passivity_control and W < 0.0 and v2 > 0.0:
            self.damper = -W / (h * v2)
            r.coordination[:] += self.damper * r.Xdot  # the scratch is a named tuple of views: write into them
            r.tau_cmd[:] -= self.damper * (r.J.T @ r.Xdot)
            np.clip(r.tau_cmd, -self._B, self._B, out=r.tau)  # eq. (2)
            out += W
        self.energy_out += out
        self.energy_in += max(p, 0.0) * h
        self.observed_energy = self.peer_energy_in - self.energy_out

    def step(self, peer_X=None, peer_energy_in: float | None = None) -> None:
        """One tick: the law at the current state against ``peer_X`` [m] (None: uncoupled, the
        watchdog's safe mode) and, coupled, the passivity observer and controller
        (:meth:`passivity_step`, with the peer's newest input energy [J]), its saturated torque
        written to the robot for the tick, then the new state read and the outputs evaluated
        there."""
        if self._tick is not None and self._sim is not None:
            coupled = peer_X is not None
            if coupled:
                self._peer[:] = peer_X
            self._tick.step(self.t, self.y, self._sim.y, self._peer if coupled else None,
                            math.nan if peer_energy_in is None else float(peer_energy_in))
            self.t += self.h
            self._sim.t += self.h
            return
        self.outputs(peer_X)
        if peer_X is not None:
            self.passivity_step(peer_energy_in)
        self.driver.write(self._robot.tau.copy())
        q, qd = self.driver.read()
        self.y[:self.n], self.y[self.n:] = q, qd
        self.t += self.h
        self.outputs(peer_X)
