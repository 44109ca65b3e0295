"""Robot drivers of a live side, chosen by name: what a node reads from its robot and writes to
it once per tick (:class:`bilateral.live.side.RobotDriver`).

========== ================================================================================
``simulated`` the scenario's robot integrated by the core (RK4 over the tick, torque held):
              :class:`bilateral.live.side.SimulatedRobot`
``mujoco``    MuJoCo (PyPI ``mujoco``, the ``mujoco`` extra) simulates the robot from the same
              URDF: MuJoCo's own rigid-body dynamics, joint limits, integrator and contact (the
              scenario's wall as a MuJoCo plane touched by a small sphere at the end effector),
              the torque applied as generalised forces over ``substeps`` MuJoCo steps per tick
``franka``    a Franka arm (FR3 on recent firmware) over the libfranka protocol through
              pylibfranka (the ``franka`` extra; tested against ``franky-sim``): 1 kHz torque
              control paced by the robot, the robot adding gravity itself (the law leaves ``G``
              out), each torque checked finite and its rate limited before it is sent, a reflex
              recovered and held (the node's link-down path: damping only) and counted, other
              robot errors ending the run as ``robot_error``, a stop that ramps the torque to zero
========== ================================================================================

Every driver reports :meth:`info` (its name, version and settings) for the node's record.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from bilateral.errors import DriverError

__all__ = ["DRIVER_KINDS", "FRANKA_TORQUE_RATE", "MAX_REFLEXES", "REFLEX_HOLD", "DriverError", "FrankaRobot",
           "MujocoRobot", "make_driver"]

#: the driver kinds a node runs, with one line each (``bilateral list``)
DRIVER_KINDS = {
    "simulated": "the scenario's robot integrated by the compiled core (RK4 over each tick, torque held)",
    "mujoco": "MuJoCo simulates the URDF robot (its dynamics, joint limits, contact with the scenario's wall)",
    "franka": "a Franka arm over the libfranka protocol (pylibfranka; FR3, or franky-sim): 1 kHz torque control",
}

#: the libfranka torque-rate limit [N m/s] (Franka's documentation: 1 000 N m/s per joint)
FRANKA_TORQUE_RATE = 1000.0
#: robot time [s] a node holds (coordination force dropped, damping only) after a recovered
#: reflex: the error the reflex left is not driven back at once
REFLEX_HOLD = 0.5
#: reflexes a run recovers from; one more ends it as ``robot_error``
MAX_REFLEXES = 3

#: radius of the sphere MuJoCo's contact uses at the end effector [m] (the wall plane is shifted
#: by it, so contact starts when the end-effector point reaches the plane, as in the scenario)
TIP_RADIUS = 0.005


@dataclass
class MujocoRobot:
    """The robot of one side of ``sc`` simulated by MuJoCo from its URDF.

    Parameters
    ----------
    sc : Scenario
        A URDF robot on side ``which``.
    which : "local" or "remote"
    rate : float
        Ticks per second [Hz]; a tick is ``substeps`` MuJoCo steps of ``1 / (rate substeps)`` s.
    substeps : int
        MuJoCo steps per tick (>= 1).
    """

    period: float
    substeps: int

    def __init__(self, sc, which: str, rate: float = 1000.0, substeps: int = 4) -> None:
        try:
            import mujoco
        except ImportError as exc:  # the optional extra
            raise DriverError("driver = 'mujoco' needs the mujoco package: pip install 'bilateral[mujoco]' "
                              f"({exc})") from None
        spec_side = sc.remote if which == "remote" else sc.local
        if spec_side.model != "urdf":
            raise DriverError(f"{which}.driver = 'mujoco': expected a URDF robot ({which}.model = 'urdf'), got "
                              f"{spec_side.model!r}")
        if not (isinstance(substeps, int) and not isinstance(substeps, bool) and 1 <= substeps <= 1000):
            raise DriverError(f"substeps = {substeps!r}: expected an integer in [1, 1000]")
        self._mj = mujoco
        self.which, self.period, self.substeps, self.t = which, 1.0 / rate, substeps, 0.0
        chain = spec_side.chain()
        spec = mujoco.MjSpec.from_file(str(spec_side.urdf))
        spec.option.gravity = np.asarray(spec_side.gravity, dtype=float)
        spec.option.timestep = self.period / substeps
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        body = spec.body(spec_side.end_effector)
        if body is None:
            raise DriverError(f"{which}.end_effector = {spec_side.end_effector!r}: no such link in {spec_side.urdf}")
        site = body.add_site(name="bilateral_end_effector")
        self.has_wall = which == "remote" and sc.environment is not None
        if self.has_wall:
            self._add_wall(spec, body, sc.environment)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._site = site.name
        names = chain.joint_names
        self._qadr = np.array([self.model.jnt_qposadr[self.model.joint(nm).id] for nm in names])
        self._vadr = np.array([self.model.jnt_dofadr[self.model.joint(nm).id] for nm in names])
        if len(names) != self.model.nv:
            raise DriverError(f"{spec_side.urdf}: MuJoCo sees {self.model.nv} moving joints, the scenario {len(names)}")
        self.n = len(names)
        self.data.qpos[self._qadr] = spec_side.q0
        self.data.qvel[self._vadr] = spec_side.qd0
        self.lower, self.upper = (np.asarray(a, dtype=float) for a in chain.position_limits)
        mujoco.mj_forward(self.model, self.data)
        self.contact_force = 0.0  # the wall's normal force on the robot at the last tick [N]

    def _add_wall(self, spec, body, wall) -> None:
        """The scenario's wall as a MuJoCo plane (shifted by the tip sphere's radius), MuJoCo's
        contact stiffness and damping set to the wall's."""
        mj = self._mj
        normal = np.asarray(wall.normal, dtype=float)
        normal = normal / np.linalg.norm(normal)
        z = np.array([0.0, 0.0, 1.0])
        axis = np.cross(z, normal)
        s, c = np.linalg.norm(axis), float(z @ normal)
        quat = np.array([1.0, 0.0, 0.0, 0.0]) if s < 1e-12 else np.concatenate(
            [[math.cos(math.atan2(s, c) / 2)], math.sin(math.atan2(s, c) / 2) * axis / s])
        contact = [-float(wall.stiffness), -float(wall.damping)]  # solref < 0: stiffness, damping directly
        spec.worldbody.add_geom(name="bilateral_wall", type=mj.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                                pos=(float(wall.position) - TIP_RADIUS) * normal, quat=quat, solref=contact)
        body.add_geom(name="bilateral_tip", type=mj.mjtGeom.mjGEOM_SPHERE, size=[TIP_RADIUS, 0, 0], mass=0.0,
                      solref=contact, contype=1, conaffinity=1)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles [rad] and rates [rad/s] now, in the scenario's joint order."""
        return self.data.qpos[self._qadr].copy(), self.data.qvel[self._vadr].copy()

    def write(self, tau: np.ndarray) -> None:
        """Apply ``tau`` [N m] as generalised forces for one period (``substeps`` MuJoCo steps)."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.n,) or not np.all(np.isfinite(tau)):
            raise DriverError(f"torque {tau!r}: expected {self.n} finite values [N m]")
        self.data.qfrc_applied[:] = 0.0
        self.data.qfrc_applied[self._vadr] = tau
        for _ in range(self.substeps):
            self._mj.mj_step(self.model, self.data)
        self.t += self.period
        self.contact_force = self._wall_force()

    def end_effector(self) -> np.ndarray:
        """The end effector's position in the world [m], from MuJoCo."""
        return self.data.site(self._site).xpos.copy()

    def _wall_force(self) -> float:
        """The normal force of the tip's contacts with the wall [N] (0 without one)."""
        if not self.has_wall:
            return 0.0
        total = 0.0
        force = np.zeros(6)
        for i in range(self.data.ncon):
            self._mj.mj_contactForce(self.model, self.data, i, force)
            total += float(force[0])
        return total

    def info(self) -> dict:
        """The driver's name, version and settings, for the record."""
        return {"kind": "mujoco", "version": self._mj.__version__, "timestep": float(self.model.opt.timestep),
                "substeps": self.substeps, "integrator": "implicitfast",
                "gravity": [float(g) for g in self.model.opt.gravity],
                "position_limits": [[float(a), float(b)] for a, b in zip(self.lower, self.upper, strict=True)],
                "wall": bool(self.has_wall)}


class FrankaRobot:
    """A Franka arm over the libfranka protocol (pylibfranka), in torque control at 1 kHz.

    The robot paces the loop: :meth:`write` sends a torque and waits for the robot's next cycle,
    whose state :meth:`read` returns. The robot adds gravity itself (:attr:`adds_gravity`: the
    law leaves ``G`` out). Every torque is checked finite (a non-finite one is replaced by the
    previous torque and counted) and its change limited to ``torque_rate * period`` per tick
    before it is sent (counted).

    **A reflex** (libfranka's ``ControlException``: the robot stopped the motion itself, e.g. a
    collision or a torque discontinuity) is counted and recovered (``automatic_error_recovery``,
    then a new torque control from zero torque, ramped in at the rate limit); for
    :data:`REFLEX_HOLD` seconds of robot time after it :attr:`holding` is true and the node runs
    its link-down path: the coordination force dropped, damping only. More than
    :data:`MAX_REFLEXES` reflexes, or a recovery that fails, end the control. **Any other error**
    (a lost connection, a rejected command) ends it at once: :attr:`error` says it, and the node
    stops with status ``robot_error``. :meth:`stop` ramps the torque to zero within the rate
    limit, then ends the motion.

    Parameters
    ----------
    sc : Scenario
        A URDF robot with 7 joints on side ``which`` (the scenario's URDF is the law's model).
    which : "local" or "remote"
    rate : float
        Must be 1000 Hz: libfranka's control rate.
    host : str
        The robot's (or franky-sim's) address.
    torque_rate : float
        The largest change of a joint torque per second [N m/s].
    """

    adds_gravity = True
    paced_by_robot = True

    def __init__(self, sc, which: str, rate: float = 1000.0, host: str = "127.0.0.1",
                 torque_rate: float = FRANKA_TORQUE_RATE) -> None:
        try:
            import pylibfranka
        except ImportError as exc:  # the optional extra
            raise DriverError("driver = 'franka' needs pylibfranka: pip install 'bilateral[franka]' "
                              f"({exc})") from None
        spec = sc.remote if which == "remote" else sc.local
        if spec.model != "urdf" or spec.dof != 7:
            raise DriverError(f"{which}.driver = 'franka': expected a 7-joint URDF robot (a Franka arm), got "
                              f"{spec.model!r} with {spec.dof} joints")
        if rate != 1000.0:
            raise DriverError(f"--rate {rate:g}: the franka driver runs at libfranka's 1000 Hz")
        if not (math.isfinite(torque_rate) and 0.0 < torque_rate <= FRANKA_TORQUE_RATE):
            raise DriverError(f"torque_rate = {torque_rate!r}: expected a number in (0, {FRANKA_TORQUE_RATE:g}] N m/s")
        self._pf = pylibfranka
        self.period, self.host, self.torque_rate, self.t = 1.0 / rate, host, float(torque_rate), 0.0
        try:
            self.robot = pylibfranka.Robot(host, pylibfranka.RealtimeConfig.kIgnore)
            state = self.robot.read_once()
        except Exception as exc:  # noqa: BLE001 - pylibfranka raises its own and RuntimeError
            raise DriverError(f"franka: no robot at {host} ({type(exc).__name__}: {exc})") from None
        self.q, self.dq = np.array(state.q, dtype=float), np.array(state.dq, dtype=float)
        self.n = 7
        self._control: Any = None  # pylibfranka's ActiveControlBase, from the first torque on
        self.tau = np.zeros(7)  # the torque sent last [N m]
        self.limited_ticks = 0  # ticks whose torque change was limited to torque_rate * period
        self.nonfinite_ticks = 0  # ticks whose torque was not finite (the previous one sent instead)
        self.robot_time = 0.0  # the robot's own clock over the control [s]
        self.last_wait = 0.0  # wall time [s] the last write waited for the robot's next cycle
        self.max_torque_rate = 0.0  # the largest change of a sent joint torque per second [N m/s]
        self.error: str | None = None
        self.errors = 0  # every error of the robot, reflexes included
        self.reflexes = 0
        self.recoveries = 0
        self.last_reflex: dict | None = None  # {"t": robot time [s], "message": ...}
        self._hold_until = -math.inf  # robot time [s] until which the node holds after a reflex

    @property
    def holding(self) -> bool:
        """Whether the node holds (coordination force dropped, damping only) after a reflex."""
        return self.t < self._hold_until

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles [rad] and rates [rad/s] of the robot's last cycle."""
        return self.q.copy(), self.dq.copy()

    def write(self, tau: np.ndarray) -> None:
        """Send ``tau`` [N m] (checked finite, rate limited) and wait for the robot's next cycle."""
        if self.error is not None:
            return
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (7,) or not np.all(np.isfinite(tau)):
            self.nonfinite_ticks += 1
            tau = self.tau
        step = self.torque_rate * self.period
        limited = np.clip(tau, self.tau - step, self.tau + step)
        if np.any(limited != tau):
            self.limited_ticks += 1
        self._cycle(limited, finished=False)

    def _cycle(self, tau: np.ndarray, finished: bool) -> None:
        pf = self._pf
        try:
            if self._control is None:  # started at the first torque: the handshake may take seconds
                self._control = self.robot.start_torque_control()
                self._control.readOnce()
            command = pf.Torques([float(v) for v in tau])
            if finished:
                command.motion_finished = True
            self._control.writeOnce(command)
            self.max_torque_rate = max(self.max_torque_rate, float(np.max(np.abs(tau - self.tau))) / self.period)
            self.tau = np.array(tau, dtype=float)
            if not finished:
                waited = time.monotonic()
                state, duration = self._control.readOnce()
                self.last_wait = time.monotonic() - waited
                self.q, self.dq = np.array(state.q, dtype=float), np.array(state.dq, dtype=float)
                self.robot_time += duration.to_sec()
        except pf.ControlException as exc:  # a reflex: the robot stopped the motion itself
            self._reflex(f"{type(exc).__name__}: {exc}")
        except Exception as exc:  # noqa: BLE001 - a lost connection, a rejected command: the run ends, named
            self.errors += 1
            self.error = f"{type(exc).__name__}: {exc}"
        self.t += self.period

    def _reflex(self, message: str) -> None:
        """Count a reflex, recover from it and hold for :data:`REFLEX_HOLD` (class docstring)."""
        self.errors += 1
        self.reflexes += 1
        self.last_reflex = {"t": self.t, "message": message}
        self._control = None  # the motion is over: the next torque starts a new one ...
        self.tau = np.zeros(7)  # ... from zero torque, ramped in at the rate limit
        if self.reflexes > MAX_REFLEXES:
            self.error = f"{self.reflexes} reflexes (more than {MAX_REFLEXES}), the last: {message}"
            return
        try:
            self.robot.automatic_error_recovery()
            state = self.robot.read_once()
        except Exception as exc:  # noqa: BLE001 - whatever the robot says, the run ends with it
            self.error = f"{message}; the recovery failed: {type(exc).__name__}: {exc}"
            return
        self.recoveries += 1
        self.q, self.dq = np.array(state.q, dtype=float), np.array(state.dq, dtype=float)
        self._hold_until = self.t + REFLEX_HOLD

    def stop(self) -> None:
        """Ramp the torque to zero within the rate limit, then end the motion."""
        step = self.torque_rate * self.period
        while self.error is None and self._control is not None and np.any(self.tau != 0.0):
            self._cycle(np.clip(0.0, self.tau - step, self.tau + step), finished=False)
        if self.error is None and self._control is not None:
            self._cycle(np.zeros(7), finished=True)

    def info(self) -> dict:
        """The driver's name, version and settings, and what it counted, for the record."""
        from importlib.metadata import PackageNotFoundError, version

        try:
            client = version("pylibfranka")
        except PackageNotFoundError:
            client = "unknown"
        return {"kind": "franka", "client": "pylibfranka", "version": client, "host": self.host,
                "rate": 1.0 / self.period, "torque_rate_limit": self.torque_rate, "gravity": "added by the robot",
                "limited_ticks": self.limited_ticks, "nonfinite_ticks": self.nonfinite_ticks,
                "max_torque_rate": self.max_torque_rate,
                "robot_time": self.robot_time, "errors": self.errors, "error": self.error,
                "reflexes": self.reflexes, "recoveries": self.recoveries, "last_reflex": self.last_reflex,
                "reflex_hold": REFLEX_HOLD, "max_reflexes": MAX_REFLEXES}


def make_driver(sc, which: str, rate: float, kind: str = "simulated", **options):
    """The driver ``kind`` (:data:`DRIVER_KINDS`) of side ``which`` of ``sc`` at ``rate`` [Hz];
    :class:`DriverError` for an unknown kind or options it does not take."""
    if kind == "simulated":
        if options:
            raise DriverError(f"driver 'simulated': no options, got {sorted(options)}")
        from bilateral.live.side import SimulatedRobot

        return SimulatedRobot(sc, which, rate)
    if kind == "mujoco":
        unknown = set(options) - {"substeps"}
        if unknown:
            raise DriverError(f"driver 'mujoco': unknown option(s) {sorted(unknown)}; allowed: substeps")
        return MujocoRobot(sc, which, rate, **options)
    if kind == "franka":
        unknown = set(options) - {"host", "torque_rate"}
        if unknown:
            raise DriverError(f"driver 'franka': unknown option(s) {sorted(unknown)}; allowed: host, torque_rate")
        return FrankaRobot(sc, which, rate, **options)
    raise DriverError(f"driver = {kind!r}: expected one of {', '.join(DRIVER_KINDS)}")
