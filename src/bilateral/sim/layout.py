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

Compiled code names a slot by its member of the layout's ``IntEnum`` (``StateSlot.remote_q``)
and asks for its offset (:func:`state_offset`): the offsets are polynomials in ``n, m, z``
whose coefficients are constant arrays, so after inlining LLVM folds ``state_offset(
StateSlot.remote_qd, n, m, z)`` to ``2 n + m``, the same code as the literal it replaces.
Python code uses :meth:`Layout.offset`, :meth:`Layout.slice` and :meth:`Layout.size`.
"""

from __future__ import annotations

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
    "LOCAL_SCRATCH",
    "ONE",
    "RECORDED_OUTPUTS",
    "REMOTE_SCRATCH",
    "ROW",
    "SHARED_SCRATCH",
    "STATE",
    "AuxSlot",
    "Extent",
    "HistorySlot",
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
    "aux_offset",
    "aux_size",
    "history_offset",
    "history_size",
    "row_offset",
    "row_size",
    "scratch_size",
    "scratch_views",
    "state_offset",
    "state_size",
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
))
StateSlot = STATE.slot_enum("StateSlot")

# ---- the delay line: hist_val holds the values, hist_der their time derivatives -----------
HISTORY = Layout("history", (
    Slot("local_position", (Z,)),   # X_l [m] (derivative Xd_l), sent to the remote side, eq. (4)
    Slot("remote_position", (Z,)),  # X_r [m] (derivative Xd_r), sent to the local side
    Slot("local_W", (2 * ONE,)),    # [W_l, W1_l] (derivatives [w_l, t w_l]), delayed in V4 (eq. 18)
    Slot("remote_W", (2 * ONE,)),   # [W_r, W1_r] (derivatives [w_r, t w_r])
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

# constant arrays for compiled code (numba freezes module-level arrays into the machine code)
STATE_OFFSETS = STATE.offsets
HISTORY_OFFSETS = HISTORY.offsets
AUX_OFFSETS = AUX.offsets
ROW_OFFSETS = ROW.offsets
LOCAL_OFFSETS, LOCAL_SHAPES = LOCAL_SCRATCH.offsets, LOCAL_SCRATCH.shapes
REMOTE_OFFSETS, REMOTE_SHAPES = REMOTE_SCRATCH.offsets, REMOTE_SCRATCH.shapes
SHARED_OFFSETS = SHARED_SCRATCH.offsets


@njit(cache=True, inline="always")
def _evaluate(c, n, m, z):
    """The polynomial with coefficients ``c`` over :data:`MONOMIALS` at ``(n, m, z)``."""
    return (c[0] + c[1] * n + c[2] * m + c[3] * z + c[4] * n * n + c[5] * m * m + c[6] * z * z
            + c[7] * m * n + c[8] * n * z + c[9] * m * z)


@njit(cache=True, inline="always")
def state_offset(slot, n, m, z):
    """First index of ``slot`` (a :data:`StateSlot`) in ``y``."""
    return _evaluate(STATE_OFFSETS[slot], n, m, z)


@njit(cache=True, inline="always")
def state_size(n, m, z):
    """Length of ``y``."""
    return _evaluate(STATE_OFFSETS[STATE_OFFSETS.shape[0] - 1], n, m, z)


@njit(cache=True, inline="always")
def history_offset(slot, n, m, z):
    """First column of ``slot`` (a :data:`HistorySlot`) in ``hist_val`` and ``hist_der``."""
    return _evaluate(HISTORY_OFFSETS[slot], n, m, z)


@njit(cache=True, inline="always")
def history_size(n, m, z):
    """Columns of ``hist_val`` and ``hist_der``."""
    return _evaluate(HISTORY_OFFSETS[HISTORY_OFFSETS.shape[0] - 1], n, m, z)


@njit(cache=True, inline="always")
def aux_offset(slot, n, m, z):
    """First index of ``slot`` (an :data:`AuxSlot`) in ``aux``."""
    return _evaluate(AUX_OFFSETS[slot], n, m, z)


@njit(cache=True, inline="always")
def aux_size(n, m, z):
    """Length of ``aux``."""
    return _evaluate(AUX_OFFSETS[AUX_OFFSETS.shape[0] - 1], n, m, z)


@njit(cache=True, inline="always")
def row_offset(slot, n, m, z):
    """First column of ``slot`` (a :data:`RowSlot`) in a recorded row."""
    return _evaluate(ROW_OFFSETS[slot], n, m, z)


@njit(cache=True, inline="always")
def row_size(n, m, z):
    """Columns of a recorded row."""
    return _evaluate(ROW_OFFSETS[ROW_OFFSETS.shape[0] - 1], n, m, z)


@njit(cache=True, inline="always")
def scratch_size(n, m, z):
    """Floats of the flat scratch buffer of :func:`scratch_views`."""
    return (_evaluate(LOCAL_OFFSETS[LOCAL_OFFSETS.shape[0] - 1], n, m, z)
            + _evaluate(REMOTE_OFFSETS[REMOTE_OFFSETS.shape[0] - 1], n, m, z)
            + _evaluate(SHARED_OFFSETS[SHARED_OFFSETS.shape[0] - 1], n, m, z))


@njit(cache=True, inline="always")
def _vector(work, base, offsets, slot, n, m, z):
    return work[base + _evaluate(offsets[slot], n, m, z):base + _evaluate(offsets[slot + 1], n, m, z)]


@njit(cache=True, inline="always")
def _matrix(work, base, offsets, shapes, slot, n, m, z):
    start = base + _evaluate(offsets[slot], n, m, z)
    rows = _evaluate(shapes[slot, 0], n, m, z)
    cols = _evaluate(shapes[slot, 1], n, m, z)
    return work[start:start + rows * cols].reshape((rows, cols))


@njit(cache=True, inline="always")
def _robot_views(work, base, offsets, shapes, n, m, z):
    """The :data:`RobotSlot` views of one robot's scratch at ``work[base:]``, in table order."""
    return (_matrix(work, base, offsets, shapes, RobotSlot.M, n, m, z),
            _matrix(work, base, offsets, shapes, RobotSlot.C, n, m, z),
            _vector(work, base, offsets, RobotSlot.G, n, m, z),
            _vector(work, base, offsets, RobotSlot.X, n, m, z),
            _matrix(work, base, offsets, shapes, RobotSlot.J, n, m, z),
            _matrix(work, base, offsets, shapes, RobotSlot.Jdot, n, m, z),
            _vector(work, base, offsets, RobotSlot.terms_work, n, m, z),
            _vector(work, base, offsets, RobotSlot.Xdot, n, m, z),
            _vector(work, base, offsets, RobotSlot.tau_cmd, n, m, z),
            _vector(work, base, offsets, RobotSlot.tau, n, m, z),
            _vector(work, base, offsets, RobotSlot.dynamics_rhs, n, m, z),
            _matrix(work, base, offsets, shapes, RobotSlot.cholesky, n, m, z),
            _vector(work, base, offsets, RobotSlot.e, n, m, z),
            _vector(work, base, offsets, RobotSlot.coordination, n, m, z),
            _vector(work, base, offsets, RobotSlot.qdd, n, m, z),
            _vector(work, base, offsets, RobotSlot.q, n, m, z),
            _vector(work, base, offsets, RobotSlot.qd, n, m, z))


@njit(cache=True)
def scratch_views(work, n, m, z):
    """The scratch of :func:`bilateral.sim.kernel.coupled_rhs` as views of one flat buffer of
    at least :func:`scratch_size` floats: ``(local, remote, shared)``, a :class:`LocalScratch`,
    :class:`RemoteScratch` and :class:`SharedScratch` whose fields are the slots of
    :data:`LOCAL_SCRATCH`, :data:`REMOTE_SCRATCH` and :data:`SHARED_SCRATCH`."""
    remote_base = _evaluate(LOCAL_OFFSETS[LOCAL_OFFSETS.shape[0] - 1], n, m, z)
    shared_base = remote_base + _evaluate(REMOTE_OFFSETS[REMOTE_OFFSETS.shape[0] - 1], n, m, z)
    local = LocalScratch(*_robot_views(work, 0, LOCAL_OFFSETS, LOCAL_SHAPES, n, m, z))
    ro, rs = REMOTE_OFFSETS, REMOTE_SHAPES
    remote = RemoteScratch(*_robot_views(work, remote_base, ro, rs, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.grad, n, m, z),
                           _matrix(work, remote_base, ro, rs, RemoteSlot.hess, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.psi, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.psid, n, m, z),
                           _matrix(work, remote_base, ro, rs, RemoteSlot.gram, n, m, z),
                           _matrix(work, remote_base, ro, rs, RemoteSlot.gram_inverse, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.zeta, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.zetad, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.ste, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.cost_work, n, m, z),
                           _vector(work, remote_base, ro, RemoteSlot.null_space_work, n, m, z))
    so = SHARED_OFFSETS
    shared = SharedScratch(_vector(work, shared_base, so, SharedSlot.delayed_position, n, m, z),
                           _vector(work, shared_base, so, SharedSlot.F_op, n, m, z),
                           _vector(work, shared_base, so, SharedSlot.F_env, n, m, z),
                           _vector(work, shared_base, so, SharedSlot.zero_zeta, n, m, z),
                           _vector(work, shared_base, so, SharedSlot.stack, n, m, z))
    return local, remote, shared
