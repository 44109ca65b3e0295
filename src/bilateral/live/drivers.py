"""Robot drivers of a live side, chosen by name: what a node reads from its robot and writes to
it once per tick (:class:`bilateral.live.side.RobotDriver`).

========== ================================================================================
``simulated`` the scenario's robot integrated by the core (RK4 over the tick, torque held):
              :class:`bilateral.live.side.SimulatedRobot`
``mujoco``    MuJoCo (PyPI ``mujoco``, the ``mujoco`` extra) simulates the robot from the same
              URDF: MuJoCo's own rigid-body dynamics, joint limits, integrator and contact (the
              scenario's wall as a MuJoCo plane touched by a small sphere at the end effector),
              the torque applied as generalised forces over ``substeps`` MuJoCo steps per tick
========== ================================================================================

Every driver reports :meth:`info` (its name, version and settings) for the node's record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DRIVER_KINDS", "DriverError", "MujocoRobot", "make_driver"]

#: the driver kinds a node runs, with one line each (``bilateral list``)
DRIVER_KINDS = {
    "simulated": "the scenario's robot integrated by the compiled core (RK4 over each tick, torque held)",
    "mujoco": "MuJoCo simulates the URDF robot (its dynamics, joint limits, contact with the scenario's wall)",
}

#: radius of the sphere MuJoCo's contact uses at the end effector [m] (the wall plane is shifted
#: by it, so contact starts when the end-effector point reaches the plane, as in the scenario)
TIP_RADIUS = 0.005


class DriverError(ValueError):
    """A driver that cannot run this scenario or these settings; the message says why."""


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
    raise DriverError(f"driver = {kind!r}: expected one of {', '.join(DRIVER_KINDS)}")
