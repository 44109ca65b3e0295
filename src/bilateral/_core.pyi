"""bilateral's compiled core: everything that runs per time step (C++17)"""

from collections.abc import Sequence
from typing import Annotated, Final

import numpy
from numpy.typing import NDArray


class SideModel:
    """One side's immutable model (planar chain), built from a plan's arrays."""

    def __init__(self, *, geometry: object | None, gravity: float, is_remote: bool, torque_limit: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], subtask_code: int, Q: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], c: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], subtask_gain: float, environment: int, environment_params: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], operator_force: Sequence[Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)]], tree_constants: object | None = None, tree_indices: object | None = None, task_rows: object | None = None, gravity_compensation: bool = True) -> None: ...

    @property
    def dof(self) -> int: ...

class SideLaw:
    """The law of eq. (7) for one planar side, its gains and last outputs."""

    def __init__(self, *, model: SideModel, phi: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], sigma: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], shaping: int, b: float, width: float) -> None: ...

    def outputs(self, t: float, y: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], peer: object | None) -> float:
        """
        Eq. (7) at time t [s] and y = [q, qd] against the peer's position [m] (None: uncoupled); returns the dissipation term of Remark 5 [N m].
        """

    @property
    def q(self) -> NDArray[numpy.float64]: ...

    @property
    def qd(self) -> NDArray[numpy.float64]: ...

    @property
    def X(self) -> NDArray[numpy.float64]: ...

    @property
    def Xdot(self) -> NDArray[numpy.float64]: ...

    @property
    def M(self) -> NDArray[numpy.float64]: ...

    @property
    def C(self) -> NDArray[numpy.float64]: ...

    @property
    def G(self) -> NDArray[numpy.float64]: ...

    @property
    def J(self) -> NDArray[numpy.float64]: ...

    @property
    def Jdot(self) -> NDArray[numpy.float64]: ...

    @property
    def e(self) -> NDArray[numpy.float64]: ...

    @property
    def zeta(self) -> NDArray[numpy.float64]: ...

    @property
    def zetad(self) -> NDArray[numpy.float64]: ...

    @property
    def ste(self) -> NDArray[numpy.float64]: ...

    @property
    def tau_cmd(self) -> NDArray[numpy.float64]: ...

    @property
    def tau(self) -> NDArray[numpy.float64]: ...

    @property
    def coordination(self) -> NDArray[numpy.float64]: ...

    @property
    def F(self) -> NDArray[numpy.float64]: ...

    @property
    def phi(self) -> NDArray[numpy.float64]: ...

    @property
    def sigma(self) -> NDArray[numpy.float64]: ...

    @property
    def torque_limit(self) -> NDArray[numpy.float64]: ...

    def operator_encoding(self, axis: int) -> NDArray[numpy.float64]:
        """
        The encoding of an axis' operator force profile (a view: a constant's value may be set in place).
        """

class SimulatedPlant:
    """
    A planar robot integrated by RK4 over a tick with the torque held (eq. 1).
    """

    def __init__(self, model: SideModel) -> None: ...

    def step(self, t: float, h: float, y: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu')], tau: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)]) -> None:
        """Advance y = [q, qd] in place by h [s] from t [s] with tau [N m] held."""

    def operator_encoding(self, axis: int) -> NDArray[numpy.float64]: ...

class PassivityObserver:
    """
    A live side's passivity observer and, for TDPA, its controller (law/passivity.hpp).
    """

    def __init__(self, *, tdpa: bool, energy_margin: float, start_energy: float) -> None: ...

    def step(self, h: float, law: SideLaw, peer_energy: float) -> None:
        """
        One tick of h [s] after law.outputs (its coordination and torques changed in place when the damper acts); peer_energy [J] NaN when none was received.
        """

    @property
    def energy(self) -> NDArray[numpy.float64]:
        """
        [energy_in, energy_out, peer_energy_in, observed, damper] (a view) [J], [N s/m].
        """

class SideTick:
    """
    A live side's tick on its simulated robot: law, passivity observer, plant, law.
    """

    def __init__(self, *, law: SideLaw, plant: SimulatedPlant, h: float, tdpa: bool, energy_margin: float, start_energy: float) -> None: ...

    def step(self, t: float, y_side: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu')], y_plant: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu')], peer: object | None, peer_energy: float) -> None:
        """
        One tick from t [s]: y_side and y_plant ([q, qd]) advanced in place by h; peer [m] None uncoupled; peer_energy [J] NaN when none was received.
        """

    @property
    def energy(self) -> NDArray[numpy.float64]:
        """
        [energy_in, energy_out, peer_energy_in, observed, damper] (a view): the observer's [J] and its damper [N s/m].
        """

def planar_terms(geometry: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], gravity: float, q: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], qd: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)]) -> tuple[NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64]]:
    """
    A planar chain's terms at each row of q, qd (samples x n) [rad, rad/s]: (M, C, G, X, J, Jdot) with a leading samples axis (eqs. 1, 3).
    """

def tree_terms(tree_constants: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], tree_indices: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], q: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)], qd: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu', writable=False)]) -> tuple[NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64], NDArray[numpy.float64]]:
    """
    A kinematic tree's terms (bilateral.robots.tree_dynamics.pack_tree) at each row of q, qd: (M, C, g, X3, J6, Jd6) with a leading samples axis, Pinocchio's layout (J6 linear rows 0-2, angular 3-5, world aligned).
    """

def delay_values(code: int, params: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], t: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)]) -> NDArray[numpy.float64]:
    """d(t) [s] of an encoded delay profile at each time, clipped at 0."""

def status_codes() -> list[tuple[str, int]]:
    """The integrators' statuses (name, code)."""

def state_slot_names() -> list[str]:
    """The core's state slots, in order (bilateral.sim.layout.STATE)."""

def history_slot_names() -> list[str]:
    """The delay line's slots (bilateral.sim.layout.HISTORY)."""

def aux_slot_names() -> list[str]:
    """The outputs' slots (bilateral.sim.layout.AUX)."""

def row_slot_names() -> list[str]:
    """A recorded row's slots (bilateral.sim.layout.ROW)."""

def delay_value(code: int, params: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], t: float) -> float:
    """d(t) [s] of an encoded delay profile, clipped at 0."""

class ClosedLoop:
    """
    The offline closed loop of two robots (planar chains or kinematic trees) over the delayed channel.
    """

    def __init__(self, *, local: SideModel, remote: SideModel, phi: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], local_sigma: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], remote_sigma: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], shaping: int, b: float, width: float, controller: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], forward_code: int, forward_params: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], backward_code: int, backward_params: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], dmax_forward: float, dmax_backward: float, rate_limit: float, state_offsets: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], history_offsets: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], aux_offsets: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], row_offsets: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)]) -> None: ...

    @property
    def state_size(self) -> int: ...

    @property
    def history_columns(self) -> int: ...

    @property
    def aux(self) -> NDArray[numpy.float64]:
        """
        The outputs of the last right-hand side (a view; bilateral.sim.layout.AUX).
        """

    def rhs(self, t: float, y: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], nstep: int, store: bool, t_grid: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], hist_val: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')], hist_der: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')]) -> NDArray[numpy.float64]:
        """
        dy/dt at (t [s], y); with store the signals of y are written to the delay line at nstep first.
        """

    def record_row(self, t: float, i: int, y: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], aux: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], x_local: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], x_remote: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], t_grid: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], hist_val: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')], hist_der: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')]) -> NDArray[numpy.float64]:
        """
        The row recorded at time t [s] (grid index i) from the state y, the outputs aux and both end effectors' positions [m], with V = V1 + V2 + V3 + V4 (eqs. 15-18).
        """

    def advance_rk4(self, start: int, stop: int, final: bool, y: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu')], t_grid: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], hist_val: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')], hist_der: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')], record_index: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu', writable=False)], rec_ptr: int, out: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')]) -> tuple[int, int, int, int]:
        """
        Classical RK4 over grid steps start .. stop - 1 (with final the state at t_grid[stop] too), y and the delay line in place, a row of out at each grid index of record_index; returns (status, step, rec_ptr, events).
        """

    def advance_adaptive(self, y: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu')], fctl: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu')], ictl: Annotated[NDArray[numpy.int64], dict(shape=(None,), order='C', device='cpu')], t_grid: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu')], hist_val: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')], hist_der: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')], record_times: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], out: Annotated[NDArray[numpy.float64], dict(shape=(None, None), order='C', device='cpu')], knots: Annotated[NDArray[numpy.float64], dict(shape=(None,), order='C', device='cpu', writable=False)], t_pause: float, rtol: float, atol: float, max_step: float) -> int:
        """
        Adaptive ROS34PW2 steps from t = fctl[0] (proposed step fctl[1]) until t >= t_pause, the end, a divergence or a full history (status 5: enlarge it and call again); ictl = [step index, rows, knot index, contact events, right-hand sides, accepted, rejected, contact regime] carries the counters.
        """

    ros34pw2_tableau: Final[tuple[list[list[float]], list[list[float]], list[float], list[float], list[float], float]] = ...
    """
    (a, cc, c, m, e, gamma): the transformed ROS34PW2 coefficients the core uses.
    """
