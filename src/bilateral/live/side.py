"""One side of the closed loop, steppable a tick at a time: a robot with its half of eq. (7),
fed with the newest position received from the other side (held until the next one).

A live node (and the console) advances its :class:`Side` by one fixed step per tick: its
dynamics (eq. 1), gravity compensation and the remote robot's null-space sub-task (eqs. 5,
45), the nP+D law (eq. 7) with the error ``e = X - X_peer`` against the received position
(eq. 4: the delay the controller sees is the network delay plus the packet's age), the
saturation (eq. 2), and the operator force (local side) or the wall (remote side). The law is
the offline closed loop's, on the compiled core: the same Side (``src/core/side.hpp``: the
robot's terms, the sub-task, the law, the saturation, the force) serves one robot here and
both in :class:`bilateral._core.ClosedLoop`. The robot sits behind a small driver interface
(:class:`RobotDriver`: read the joints, write the torques, once per tick); the shipped one is
the scenario's simulated robot, integrated by classical RK4 over each tick with the torque held
(a digital controller's zero-order hold) and the peer's position constant over the tick.
Planar chains and URDF robots (their kinematic trees) alike; on its simulated robot a tick is
one compiled call (:class:`bilateral._core.SideTick`: the law, the passivity observer, the
plant, the law again).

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

from bilateral._core import PassivityObserver, SideTick, SimulatedPlant
from bilateral.io.records import side_slices
from bilateral.sim.core_structures import side_law, side_model

__all__ = ["LIVE_CONTROLLERS", "SIDES", "RobotDriver", "Side", "SimulatedRobot", "check_live_controller"]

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
        from bilateral.errors import ScenarioError

        names = ", ".join(f'"{k}"' for k in allowed)
        raise ScenarioError(f"controller.kind = {sc.controller.kind!r}: expected one of {names} on a live side "
                            f"({reason})")


def operator_encodings(sc) -> tuple:
    """The operator force profile of each task axis, encoded for the compiled code, as the
    triple the kernel reads (a planar scenario's third is its second)."""
    from bilateral.model import forces as fo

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

    def info(self) -> dict: ...


def models_plan(sc):
    """The scenario's plan for its gains and models only (a live side has no offline grid):
    compiled for the adaptive method, or for RK4 at a 1 ms step with TDPA, which runs offline with
    RK4 only."""
    from bilateral.sim.plan import compile_plan

    solver = {"solver.method": "rk4", "solver.step": 1e-3} if sc.controller.kind == "tdpa" else {
        "solver.method": "auto", "solver.step": None}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a step warning of the offline integrator does not concern a tick
        return compile_plan(sc.with_changes(solver))


def _tree(spec):
    """A robot's kinematic tree for the core (None for a planar chain, run in closed form)."""
    return spec.chain().kinematic_tree() if spec.model == "urdf" else None


class SimulatedRobot:
    """The scenario's robot (planar chain or URDF tree) behind the :class:`RobotDriver`
    interface: each :meth:`write` integrates it (eq. 1, classical RK4 on the compiled core) over
    one ``period`` with the torque held, as a digital controller's zero-order hold applies it;
    the operator force (local) or the wall (remote) acts on it."""

    def __init__(self, sc, which: str, rate: float = 1000.0) -> None:
        plan = models_plan(sc)
        self.period, self.t = 1.0 / rate, 0.0
        self.is_remote = which == "remote"
        spec = sc.remote if self.is_remote else sc.local
        self.n = spec.dof
        z = sc.task_dim
        self.y = np.concatenate([np.asarray(spec.q0, float), np.asarray(spec.qd0, float)])
        ops = operator_encodings(sc)
        self._core = SimulatedPlant(model=side_model(plan, which, ops[:z], _tree(spec)))
        # what set_operator_force writes: the core's own encodings, views of its model
        self.operator_encodings = tuple(self._core.operator_encoding(j) for j in range(z))

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles [rad] and rates [rad/s] now."""
        return self.y[:self.n].copy(), self.y[self.n:].copy()

    def write(self, tau: np.ndarray) -> None:
        """Apply ``tau`` [N m] for one period (the simulated time advances by it)."""
        self._core.step(self.t, self.period, self.y, np.ascontiguousarray(tau, dtype=float))
        self.t += self.period

    def info(self) -> dict:
        """The driver's name, version and settings, for the record."""
        from bilateral import __version__

        return {"kind": "simulated", "version": __version__, "integrator": "rk4 over the tick, torque held",
                "period": self.period}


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
        ops = operator_encodings(sc)
        # the compiled core's law; its buffers seen as arrays, its gains set in place
        # a robot that adds gravity itself (a Franka arm): the law leaves G out
        self.gravity_compensation = not getattr(self.driver, "adds_gravity", False)
        self._law = side_law(plan, which, ops[:z], _tree(spec), self.gravity_compensation)
        self._robot = SimpleNamespace(**{f: getattr(self._law, f) for f in CORE_OUTPUTS})
        self.F = self._law.F
        self._phi, self._sigma = self._law.phi, self._law.sigma
        self._operator = tuple(self._law.operator_encoding(j) for j in range(z))
        self._peer = np.zeros(z)
        # the passivity observer of the time-domain passivity approach, kept for every law (its
        # energies are sent in every packet); the controller acts only for controller.kind = "tdpa",
        # with the scenario's energy margin. Each side starts with half the coupling's spring energy
        # as input, as offline.
        from bilateral.sim.plan import initial_coupling_energy

        self.passivity_control = sc.controller.kind == "tdpa"
        self.energy_margin = float(sc.controller.energy_margin) if self.passivity_control else 0.0
        start = 0.5 * initial_coupling_energy(sc)
        # on its simulated robot a side ticks in one compiled call (law, observer, plant, law)
        self._tick = None
        self._sim: SimulatedRobot | None = None
        if isinstance(self.driver, SimulatedRobot):
            self._sim = self.driver
            self._tick = SideTick(law=self._law, plant=self.driver._core, h=self.h, tdpa=self.passivity_control,
                                  energy_margin=self.energy_margin, start_energy=start)
            self._energy = self._tick.energy  # a view of the core's observer
        else:  # another driver: the core's observer, stepped between the law and the driver's write
            self._observer = PassivityObserver(tdpa=self.passivity_control, energy_margin=self.energy_margin,
                                               start_energy=start)
            self._energy = self._observer.energy  # a view of it
        at = self.record_slices = side_slices(n, z)  # where a row of its record holds what
        self.record_width = at["contact_force"].stop
        self._record_at = (at["t"].start, slice(at["q"].start, at["qd"].stop), at["position"], at["velocity"],
                           at["tau_cmd"], at["tau"], at["force"], at["peer_position"], at["peer_seq"].start,
                           at["peer_age"].start, at["link_up"].start, at["lateness"].start,
                           at["peer_energy_in"].start, slice(at["energy_in"].start, at["damper"].stop),
                           at["contact_force"].start)
        self.outputs()  # the outputs at t = 0, uncoupled

    def write_row(self, row: np.ndarray, *, peer=None, force=None, peer_seq: float = np.nan,
                  peer_age: float = np.nan, link_up: bool = True, lateness: float = 0.0,
                  peer_energy: float | None = None, contact_force: float = np.nan) -> None:
        """Write this tick into ``row``, one row of the side's record (the schema's
        :data:`bilateral.io.records.SIDE_ROW`; ``self.record_width`` floats): the time [s], the
        joints, the end effector, the torques, the force on the robot (``force`` [N], default the
        side's own ``F``), the peer position the tick's step uses (``peer`` [m]; None: uncoupled,
        NaN), that packet's sequence number and age [s], the link, the tick's lateness [s], the
        peer input energy the step uses (None: NaN) and this side's energies after the last tick."""
        (i_t, s_y, s_x, s_xd, s_cmd, s_tau, s_f, s_peer, i_seq, i_age, i_up, i_late, i_peer_energy, s_energy,
         i_contact) = self._record_at
        r, energy = self._robot, self._energy  # energy: E_in, E_out, E_in of the peer, W, damper
        row[i_t] = self.t
        row[s_y] = self.y
        row[s_x] = r.X
        row[s_xd] = r.Xdot
        row[s_cmd] = r.tau_cmd
        row[s_tau] = r.tau
        row[s_f] = self.F if force is None else force
        row[s_peer] = np.nan if peer is None else peer
        row[i_seq] = peer_seq
        row[i_age] = peer_age
        row[i_up] = 1.0 if link_up else 0.0
        row[i_late] = lateness
        row[i_peer_energy] = np.nan if peer_energy is None else peer_energy
        row[s_energy] = energy[0], energy[1], energy[3], energy[4]  # energy_in, energy_out, observed, damper
        row[i_contact] = contact_force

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
        self._law.outputs(self.t, self.y, self._peer if coupled else None)

    def passivity_step(self, peer_energy_in: float | None) -> None:
        """The sampled time-domain passivity approach for this tick (Ryu, Artigas & Preusche 2010,
        eqs. 10-12), after :meth:`outputs`, on the core (``src/core/law/passivity.hpp``): the port
        power ``p = Xdot . coordination`` [W] split into input and output energies, the observer
        ``W = E_in,peer - E_out`` [J] with the newest input energy the peer sent (None: none
        received yet, its initial one) and, with :attr:`passivity_control`, the offline law's
        damper at the gate of the energy margin, raised so that a tick never lets out more than
        ``max(W, 0)``. The observer runs for every law (nothing acts unless ``tdpa``)."""
        if self._tick is not None:
            raise RuntimeError("a side on its simulated robot runs the observer inside its tick (Side.step)")
        self._observer.step(self.h, self._law, math.nan if peer_energy_in is None else float(peer_energy_in))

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
