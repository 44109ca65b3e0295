"""The layouts of the kernel's flat arrays, each written once as a table of named slots.

A :class:`Layout` lays its slots end to end in one flat float buffer; a slot's shape is
written in the symbols :data:`N` (local joints), :data:`M` (remote joints) and :data:`Z`
(task dimension, 2 or 3), so one table serves every ``(n, m, z)``. The tables:

- :data:`STATE`, the integrated state ``y`` (eq. 1 for both robots, then the quadratures of
  the Lyapunov-Krasovskii functional: ``E_op``, ``E_env`` of V2, eq. 16, and the pairs
  ``[W_k, W1_k] = [int w_k, int t w_k]`` of V4, eq. 18);
- :data:`HISTORY`, the columns of the delay line (the transmitted signals, eq. 4, and the
  V4 quadratures), in ``hist_val`` and, as time derivatives, in ``hist_der``;
- :data:`AUX`, the outputs of one right-hand side: :data:`RECORDED_OUTPUTS`, then V1 and V3
  (eqs. 15, 17);
- :data:`ROW`, one recorded row; its slots name their columns, so
  :func:`bilateral.sim.trajectory.trajectory_columns` reads them from here;
- :data:`LOCAL_SCRATCH`, :data:`REMOTE_SCRATCH`, :data:`SHARED_SCRATCH`, the scratch of
  :func:`bilateral.sim.kernel.coupled_rhs`, in that order in one buffer of
  :func:`scratch_size` floats, viewed by :func:`scratch_views` as three named tuples.

Python code uses :meth:`Layout.offset`, :meth:`Layout.slice` and :meth:`Layout.size`.
Compiled code never evaluates the tables: :func:`kernel_index` evaluates them once per run, in
Python, for the run's ``(n, m, z)``, into a :class:`KernelIndex` of small integer arrays that
the kernel receives, and the kernel names a slot by its member of the layout's ``IntEnum``
(numba folds the member to its integer): ``at.state[StateSlot.remote_q]`` is the first index
of ``q_r`` in ``y``, ``at.aux[AuxSlot.penetration]`` the penetration's place in ``aux``.

Why not polynomials in ``n, m, z`` evaluated inside the compiled code (an earlier version of
this module): the kernel inlines its callees at numba's IR level (``inline="always"``, see
:mod:`bilateral.sim.kernel`), and numba's inliner copies a callee's IR once per block with
all of its variables, a cost that grows as blocks times variables. Each inlined offset
polynomial added some fifty variables to :func:`bilateral.sim.kernel.coupled_rhs`; together
they nearly doubled its variables and more than doubled the cold compile (74 s to 164 s). An
element of an integer array costs the compiler a few variables and the warm kernel nothing
measurable (the offsets are loaded once per right-hand side, outside its loops).
"""

from __future__ import annotations

import functools
from collections import namedtuple
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple, cast

import numpy as np

from bilateral.expression import MAX_STACK
from bilateral.jit import njit

__all__ = [
    "AUX",
    "HISTORY",
    "INDEX_LAYOUTS",
    "LOCAL_SCRATCH",
    "ONE",
    "RECORDED_OUTPUTS",
    "REMOTE_SCRATCH",
    "ROW",
    "SCRATCH_LAYOUTS",
    "SHARED_SCRATCH",
    "STATE",
    "AuxSlot",
    "Extent",
    "HistorySlot",
    "KernelIndex",
    "Layout",
    "LocalScratch",
    "M",
    "N",
    "RemoteScratch",
    "RemoteSlot",
    "RobotSlot",
    "RowSlot",
    "SharedScratch",
    "SharedSlot",
    "Slot",
    "StateSlot",
    "Z",
    "flat_kernel_index",
    "kernel_index",
    "kernel_index_view",
    "scratch_size",
    "scratch_views",
]

# The monomials an offset is a polynomial in (a slot's size is a product of two extents).
MONOMIALS = ("1", "n", "m", "z", "n*n", "m*m", "z*z", "m*n", "n*z", "m*z")
_SYMBOLS = ("n", "m", "z")


@dataclass(frozen=True)
class Extent:
    """A length ``n_coef n + m_coef m + z_coef z + const`` (floats, rows or columns)."""

    n_coef: int = 0
    m_coef: int = 0
    z_coef: int = 0
    const: int = 0

    def __add__(self, other: Extent | int) -> Extent:
        o = other if isinstance(other, Extent) else Extent(const=other)
        return Extent(self.n_coef + o.n_coef, self.m_coef + o.m_coef, self.z_coef + o.z_coef, self.const + o.const)

    __radd__ = __add__

    def __mul__(self, k: int) -> Extent:
        return Extent(k * self.n_coef, k * self.m_coef, k * self.z_coef, k * self.const)

    __rmul__ = __mul__

    def __call__(self, n: int, m: int, z: int) -> int:
        return self.n_coef * n + self.m_coef * m + self.z_coef * z + self.const

    def terms(self) -> dict[str, int]:
        """Coefficients by symbol (``""`` for the constant)."""
        return {"": self.const, "n": self.n_coef, "m": self.m_coef, "z": self.z_coef}


N = Extent(n_coef=1)
M = Extent(m_coef=1)
Z = Extent(z_coef=1)
ONE = Extent(const=1)


def _polynomial(*factors: Extent) -> np.ndarray:
    """Coefficients over :data:`MONOMIALS` of the product of one or two extents."""
    out = np.zeros(len(MONOMIALS), dtype=np.int64)
    if len(factors) == 1:
        factors = (factors[0], ONE)
    a, b = factors
    for sa, ca in a.terms().items():
        for sb, cb in b.terms().items():
            key = "*".join(sorted(s for s in (sa, sb) if s)) or "1"
            out[MONOMIALS.index(key)] += ca * cb
    return out


class Slot(NamedTuple):
    """One named block of a layout: ``shape`` is one extent (a vector) or two (a C-order
    matrix). In :data:`ROW`, ``columns`` names the block's columns: ``{joint}`` stands for
    the joint number (1-based), ``{axis}`` for the task axis; a scalar's column is its name."""

    name: str
    shape: tuple[Extent, ...]
    columns: str | None = None


class Layout:
    """Slots laid end to end in one flat buffer.

    Attributes
    ----------
    title : str
    slots : tuple of Slot
    offsets : (len(slots) + 1, len(MONOMIALS)) int array
        Row ``k``: the offset of slot ``k`` as polynomial coefficients; the last row is the size.
    shapes : (len(slots), 2, len(MONOMIALS)) int array
        Rows and columns of each slot (columns 1 for a vector), same coefficients.
    """

    def __init__(self, title: str, slots: tuple[Slot, ...]) -> None:
        names = [s.name for s in slots]
        if len(set(names)) != len(names):
            raise ValueError(f"{title}: slot names repeat: {names}")
        self.title = title
        self.slots = tuple(slots)
        self.names = tuple(names)
        self.offsets = np.zeros((len(slots) + 1, len(MONOMIALS)), dtype=np.int64)
        self.shapes = np.zeros((len(slots), 2, len(MONOMIALS)), dtype=np.int64)
        for k, s in enumerate(slots):
            self.offsets[k + 1] = self.offsets[k] + _polynomial(*s.shape)
            self.shapes[k, 0] = _polynomial(s.shape[0])
            self.shapes[k, 1] = _polynomial(s.shape[1] if len(s.shape) == 2 else ONE)
        self.offsets.setflags(write=False)
        self.shapes.setflags(write=False)

    def __repr__(self) -> str:
        return f"Layout({self.title!r}, {list(self.names)})"

    def index(self, slot: str | int) -> int:
        """Position of a slot (by name or index) in the table."""
        return self.names.index(slot) if isinstance(slot, str) else int(slot)

    def offset(self, slot: str | int, n: int, m: int, z: int) -> int:
        """First float of ``slot`` for ``n`` local joints, ``m`` remote joints, task dimension ``z``."""
        return _evaluate_python(self.offsets[self.index(slot)], n, m, z)

    def shape(self, slot: str | int, n: int, m: int, z: int) -> tuple[int, ...]:
        """The slot's array shape."""
        return tuple(e(n, m, z) for e in self.slots[self.index(slot)].shape)

    def slice(self, slot: str | int, n: int, m: int, z: int) -> slice:
        """The slot's floats in the flat buffer."""
        k = self.index(slot)
        return slice(self.offset(k, n, m, z), self.offset(k + 1, n, m, z))

    def size(self, n: int, m: int, z: int) -> int:
        """Floats of the whole buffer."""
        return _evaluate_python(self.offsets[-1], n, m, z)

    def slot_enum(self, name: str) -> type[IntEnum]:
        """An ``IntEnum`` of the slots (member value = table position), for compiled code."""
        return cast("type[IntEnum]", IntEnum(name, list(self.names), start=0, module=__name__, qualname=name))


def _evaluate_python(c: np.ndarray, n: int, m: int, z: int) -> int:
    values = {"n": n, "m": m, "z": z}
    total = 0
    for coef, mono in zip(c.tolist(), MONOMIALS, strict=True):
        term = coef
        for s in mono.split("*"):
            term *= values.get(s, 1)
        total += term
    return total


# ---- the integrated state y (module docstring of bilateral.sim.kernel) ----------------------
STATE = Layout("state", (
    Slot("local_q", (N,)),      # joint angles [rad], eq. (1)
    Slot("local_qd", (N,)),     # joint rates [rad/s]
    Slot("remote_q", (M,)),
    Slot("remote_qd", (M,)),
    Slot("E_op", (ONE,)),       # int -Xd_l . F_op dt [J], V2 (eq. 16)
    Slot("E_env", (ONE,)),      # int -Xd_r . F_env dt [J], V2 (eq. 16)
    Slot("local_W", (2 * ONE,)),   # [W_l, W1_l] = [int w_l dt, int t w_l dt], w_l = Xd_l^T Phi P(Xd_l), V4 (eq. 18)
    Slot("remote_W", (2 * ONE,)),  # [W_r, W1_r], the same for the remote side
    # the baseline controllers (bilateral.controllers.baselines); constant for the nP+D law
    Slot("wave_target", (Z,)),     # X_rd = int Xd_rd dt [m], the wave scheme's remote position command
    Slot("wave_sent", (2 * Z,)),   # [U_l, V_r] = [int u_l dt, int v_r dt], the sent wave variables' integrals
    Slot("port_energy", (5 * ONE,)),  # [E_ch, E_in_l, E_out_l, E_in_r, E_out_r] [J]: the two-port's energy
))
StateSlot = STATE.slot_enum("StateSlot")

# ---- the delay line: hist_val holds the values, hist_der their time derivatives -----------
HISTORY = Layout("history", (
    Slot("local_position", (Z,)),   # X_l [m] (derivative Xd_l), sent to the remote side, eq. (4)
    Slot("remote_position", (Z,)),  # X_r [m] (derivative Xd_r), sent to the local side
    Slot("local_W", (2 * ONE,)),    # [W_l, W1_l] (derivatives [w_l, t w_l]), delayed in V4 (eq. 18)
    Slot("remote_W", (2 * ONE,)),   # [W_r, W1_r] (derivatives [w_r, t w_r])
    Slot("local_joint_q", (N,)),    # q_l [rad] (derivative qd_l), sent by joint-space P+d
    Slot("remote_joint_q", (M,)),   # q_r [rad] (derivative qd_r)
    Slot("wave_sent", (2 * Z,)),    # [U_l, V_r] (derivatives [u_l, v_r]): the wave channel
    Slot("energy_in", (2 * ONE,)),  # [E_in_l, E_in_r] (derivatives: the input powers), sent by TDPA
))
HistorySlot = HISTORY.slot_enum("HistorySlot")

# ---- the outputs of a right-hand side, recorded in this order (units: trajectory_columns) ---
RECORDED_OUTPUTS = (
    Slot("local_tau", (N,), "local_tau{joint}"),        # S(tau_l), applied, eq. (2)
    Slot("remote_tau", (M,), "remote_tau{joint}"),
    Slot("local_tau_cmd", (N,), "local_tau_cmd{joint}"),  # tau_l of eq. (7), commanded
    Slot("remote_tau_cmd", (M,), "remote_tau_cmd{joint}"),
    Slot("ste", (M,), "ste{joint}"),                     # sub-task tracking error, eq. (45)
    Slot("operator_force", (Z,), "operator_f{axis}"),
    Slot("env_force", (Z,), "env_f{axis}"),
    Slot("d_forward", (ONE,)),                           # d_l(t), eq. (4)
    Slot("d_backward", (ONE,)),                          # d_r(t)
    Slot("coordination_force", (Z,), "coordination_f{axis}"),  # Phi P(e_r) on the remote side, eq. (7)
    Slot("penetration", (ONE,)),
    Slot("dissipation_remote", (ONE,)),                  # max_i |(M zetadot + C zeta)_i|, Remark 5
    Slot("local_manip_det", (ONE,)),                     # det(J_l J_l^T)
    Slot("remote_manip_det", (ONE,)),
    Slot("channel_energy", (ONE,)),          # E_ch = int (p_l + p_r) dt [J]: energy into the two-port
    Slot("observed_energy_local", (ONE,)),   # E_in_r(t - d_r) - E_out_l(t) [J]: the local passivity observer
    Slot("observed_energy_remote", (ONE,)),  # E_in_l(t - d_l) - E_out_r(t) [J]
)
AUX = Layout("aux", (*RECORDED_OUTPUTS,
                     Slot("lyapunov_v1", (ONE,)),   # V1, eq. (15), written at grid times only
                     Slot("lyapunov_v3", (ONE,))))  # V3, eq. (17), written at grid times only
AuxSlot = AUX.slot_enum("AuxSlot")

# ---- one recorded row ------------------------------------------------------------------------
ROW = Layout("row", (
    Slot("t", (ONE,)),
    Slot("local_q", (N,), "local_q{joint}"),
    Slot("local_qd", (N,), "local_qd{joint}"),
    Slot("local_position", (Z,), "local_{axis}"),
    Slot("remote_q", (M,), "remote_q{joint}"),
    Slot("remote_qd", (M,), "remote_qd{joint}"),
    Slot("remote_position", (Z,), "remote_{axis}"),
    *RECORDED_OUTPUTS,
    Slot("lyapunov", (ONE,)),      # V = V1 + V2 + V3 + V4, eqs. (15)-(18)
    Slot("lyapunov_v1", (ONE,)),
    Slot("lyapunov_v2", (ONE,)),
    Slot("lyapunov_v3", (ONE,)),
    Slot("lyapunov_v4", (ONE,)),
))
RowSlot = ROW.slot_enum("RowSlot")


# ---- the scratch of one right-hand side ------------------------------------------------------
def _robot_scratch(dof: Extent) -> tuple[Slot, ...]:
    """What each robot needs, for a robot of ``dof`` joints."""
    return (
        Slot("M", (dof, dof)),         # inertia, eq. (1)
        Slot("C", (dof, dof)),         # Coriolis
        Slot("G", (dof,)),             # gravity torques
        Slot("X", (Z,)),               # end-effector position, eq. (3)
        Slot("J", (Z, dof)),           # task Jacobian
        Slot("Jdot", (Z, dof)),
        Slot("terms_work", (7 * dof,)),  # scratch of bilateral.robots.planar.planar_terms
        Slot("Xdot", (Z,)),            # J qd
        Slot("tau_cmd", (dof,)),       # commanded torque, eq. (7)
        Slot("tau", (dof,)),           # applied torque S(tau_cmd), eq. (2)
        Slot("dynamics_rhs", (dof,)),  # S(tau) + J^T F - C qd - G, eq. (1)
        Slot("cholesky", (dof, dof)),  # Cholesky factor of M
        Slot("e", (Z,)),               # position error, eq. (4)
        Slot("coordination", (Z,)),    # Phi P(e), eq. (7)
        Slot("qdd", (dof,)),           # joint accelerations
        Slot("q", (dof,)),             # joint angles, from y
        Slot("qd", (dof,)),            # joint rates, from y
    )


ROBOT_SLOTS = _robot_scratch(N)
SUBTASK_SLOTS = (  # the remote side's sub-task and null-space terms, eqs. (5), (45)
    Slot("grad", (M,)),                # gradient of the sub-task cost f(q)
    Slot("hess", (M, M)),              # its Hessian
    Slot("psi", (M,)),                 # Psi = -grad f
    Slot("psid", (M,)),                # its time derivative
    Slot("gram", (Z, Z)),              # J J^T
    Slot("gram_inverse", (Z, Z)),
    Slot("zeta", (M,)),                # null-space velocity
    Slot("zetad", (M,)),
    Slot("ste", (M,)),                 # sub-task tracking error
    Slot("cost_work", (4 * M + 4,)),   # scratch of bilateral.subtask.cost_gradient_hessian_into
    Slot("null_space_work", (5 * Z + 2 * M,)),  # scratch of bilateral.subtask.null_space_velocity
)
LOCAL_SCRATCH = Layout("local scratch", ROBOT_SLOTS)
REMOTE_SCRATCH = Layout("remote scratch", _robot_scratch(M) + SUBTASK_SLOTS)
SHARED_SCRATCH = Layout("shared scratch", (
    Slot("delayed_position", (Z,)),  # X_r(t - d_r), then X_l(t - d_l), eq. (4)
    Slot("F_op", (Z,)),              # operator force [N]
    Slot("F_env", (Z,)),             # environment force [N]
    Slot("zero_zeta", (N,)),         # the local side's zeta and zetadot: no sub-task, stays 0
    Slot("controller_rates", (3 * Z + 5 * ONE,)),  # d/dt of [wave_target, wave_sent, port_energy]
    Slot("delayed_joints", (N + M,)),  # q_r(t - d_r) (M), then q_l(t - d_l) (N), joint-space P+d
    Slot("stack", (MAX_STACK * ONE,)),  # evaluation stack of the delay expressions
))
SCRATCH_LAYOUTS = (LOCAL_SCRATCH, REMOTE_SCRATCH, SHARED_SCRATCH)  # in buffer order
RobotSlot = Layout("robot scratch", ROBOT_SLOTS).slot_enum("RobotSlot")  # the first slots of both robots
RemoteSlot = REMOTE_SCRATCH.slot_enum("RemoteSlot")
SharedSlot = SHARED_SCRATCH.slot_enum("SharedSlot")
# named tuples, which numba compiles (its fields are the table's names, hence not literals for mypy)
LocalScratch = namedtuple("LocalScratch", LOCAL_SCRATCH.names)  # type: ignore[misc]
RemoteScratch = namedtuple("RemoteScratch", REMOTE_SCRATCH.names)  # type: ignore[misc]
SharedScratch = namedtuple("SharedScratch", SHARED_SCRATCH.names)  # type: ignore[misc]



# ---- the tables evaluated once per run, for compiled code -------------------------------------
class KernelIndex(NamedTuple):
    """Where every slot of the tables lies for one run's ``(n, m, z)``: small integer arrays
    made once per run by :func:`kernel_index` (in Python, from the tables) and passed into the
    compiled code, which reads them by slot, e.g. ``at.state[StateSlot.remote_q]``.

    Attributes
    ----------
    state, history, aux, row : (slots + 1,) int64 arrays
        The first index of each slot of :data:`STATE`, :data:`HISTORY`, :data:`AUX` and
        :data:`ROW` in table order, then the length of the buffer.
    local, remote, shared : (slots + 1, 3) int64 arrays
        For each slot of :data:`LOCAL_SCRATCH`, :data:`REMOTE_SCRATCH` and
        :data:`SHARED_SCRATCH`: its first float in the one scratch buffer of
        :func:`scratch_views` (the three layouts end to end), its rows and its columns (1 for
        a vector); the last row is ``[end of the layout, 0, 0]``.
    """

    state: np.ndarray
    history: np.ndarray
    aux: np.ndarray
    row: np.ndarray
    local: np.ndarray
    remote: np.ndarray
    shared: np.ndarray


INDEX_LAYOUTS = (STATE, HISTORY, AUX, ROW)  # the offset fields of KernelIndex, in its order
# lengths of the fields of KernelIndex, for kernel_index_view (numba folds module-level ints)
_N_STATE, _N_HISTORY, _N_AUX, _N_ROW = (len(lay.slots) + 1 for lay in INDEX_LAYOUTS)
_N_LOCAL, _N_REMOTE, _N_SHARED = (len(lay.slots) + 1 for lay in SCRATCH_LAYOUTS)


def scratch_size(n: int, m: int, z: int) -> int:
    """Floats of the flat scratch buffer of :func:`scratch_views`."""
    return sum(lay.size(n, m, z) for lay in SCRATCH_LAYOUTS)


def kernel_index(n: int, m: int, z: int) -> KernelIndex:
    """The tables evaluated for ``n`` local joints, ``m`` remote joints and task dimension ``z``
    (a copy of each table: the caller may keep or change them; evaluating the layouts once per
    shape saves ~0.5 ms per run, a twentieth of a sweep point)."""
    return KernelIndex(*(a.copy() for a in _evaluated_kernel_index(n, m, z)))


@functools.lru_cache(maxsize=64)
def _evaluated_kernel_index(n: int, m: int, z: int) -> KernelIndex:
    offsets = [np.array([lay.offset(k, n, m, z) for k in range(len(lay.slots))] + [lay.size(n, m, z)],
                        dtype=np.int64) for lay in INDEX_LAYOUTS]
    placements = []
    base = 0
    for lay in SCRATCH_LAYOUTS:
        rows = []
        for k, slot in enumerate(lay.slots):
            shape = lay.shape(k, n, m, z)
            rows.append((base + lay.offset(k, n, m, z), shape[0], shape[1] if len(slot.shape) == 2 else 1))
        base += lay.size(n, m, z)
        rows.append((base, 0, 0))
        placements.append(np.array(rows, dtype=np.int64))
    return KernelIndex(*offsets, *placements)


def flat_kernel_index(n: int, m: int, z: int) -> np.ndarray:
    """The fields of :func:`kernel_index` raveled end to end into one int64 array, for code that
    passes one array per call (:func:`kernel_index_view` reads it back)."""
    return np.concatenate([np.ravel(a) for a in kernel_index(n, m, z)]).astype(np.int64)


@njit(cache=True, inline="always")
def kernel_index_view(flat):
    """The :class:`KernelIndex` of :func:`flat_kernel_index` (views of ``flat``, no copy)."""
    a = 0
    state = flat[a:a + _N_STATE]
    a += _N_STATE
    history = flat[a:a + _N_HISTORY]
    a += _N_HISTORY
    aux = flat[a:a + _N_AUX]
    a += _N_AUX
    row = flat[a:a + _N_ROW]
    a += _N_ROW
    local = flat[a:a + 3 * _N_LOCAL].reshape((_N_LOCAL, 3))
    a += 3 * _N_LOCAL
    remote = flat[a:a + 3 * _N_REMOTE].reshape((_N_REMOTE, 3))
    a += 3 * _N_REMOTE
    shared = flat[a:a + 3 * _N_SHARED].reshape((_N_SHARED, 3))
    return KernelIndex(state, history, aux, row, local, remote, shared)


@njit(cache=True, inline="always")
def _vector(work, place, slot):
    first = place[slot, 0]
    return work[first:first + place[slot, 1]]


@njit(cache=True, inline="always")
def _matrix(work, place, slot):
    first = place[slot, 0]
    rows = place[slot, 1]
    cols = place[slot, 2]
    return work[first:first + rows * cols].reshape((rows, cols))


@njit(cache=True, inline="always")
def _robot_views(work, place):
    """The :data:`RobotSlot` views of one robot's scratch (``place``: its rows of
    :class:`KernelIndex`), in table order."""
    return (_matrix(work, place, RobotSlot.M),
            _matrix(work, place, RobotSlot.C),
            _vector(work, place, RobotSlot.G),
            _vector(work, place, RobotSlot.X),
            _matrix(work, place, RobotSlot.J),
            _matrix(work, place, RobotSlot.Jdot),
            _vector(work, place, RobotSlot.terms_work),
            _vector(work, place, RobotSlot.Xdot),
            _vector(work, place, RobotSlot.tau_cmd),
            _vector(work, place, RobotSlot.tau),
            _vector(work, place, RobotSlot.dynamics_rhs),
            _matrix(work, place, RobotSlot.cholesky),
            _vector(work, place, RobotSlot.e),
            _vector(work, place, RobotSlot.coordination),
            _vector(work, place, RobotSlot.qdd),
            _vector(work, place, RobotSlot.q),
            _vector(work, place, RobotSlot.qd))


@njit(cache=True, inline="always")
def scratch_views(work, at):
    """The scratch of :func:`bilateral.sim.kernel.coupled_rhs` as views of one flat buffer of
    at least :func:`scratch_size` floats, placed by the :class:`KernelIndex` ``at``:
    ``(local, remote, shared)``, a :class:`LocalScratch`, :class:`RemoteScratch` and
    :class:`SharedScratch` whose fields are the slots of :data:`LOCAL_SCRATCH`,
    :data:`REMOTE_SCRATCH` and :data:`SHARED_SCRATCH`."""
    local = LocalScratch(*_robot_views(work, at.local))
    ro = at.remote
    remote = RemoteScratch(*_robot_views(work, ro),
                           _vector(work, ro, RemoteSlot.grad),
                           _matrix(work, ro, RemoteSlot.hess),
                           _vector(work, ro, RemoteSlot.psi),
                           _vector(work, ro, RemoteSlot.psid),
                           _matrix(work, ro, RemoteSlot.gram),
                           _matrix(work, ro, RemoteSlot.gram_inverse),
                           _vector(work, ro, RemoteSlot.zeta),
                           _vector(work, ro, RemoteSlot.zetad),
                           _vector(work, ro, RemoteSlot.ste),
                           _vector(work, ro, RemoteSlot.cost_work),
                           _vector(work, ro, RemoteSlot.null_space_work))
    so = at.shared
    shared = SharedScratch(_vector(work, so, SharedSlot.delayed_position),
                           _vector(work, so, SharedSlot.F_op),
                           _vector(work, so, SharedSlot.F_env),
                           _vector(work, so, SharedSlot.zero_zeta),
                           _vector(work, so, SharedSlot.controller_rates),
                           _vector(work, so, SharedSlot.delayed_joints),
                           _vector(work, so, SharedSlot.stack))
    return local, remote, shared
