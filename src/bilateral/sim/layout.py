"""The layouts of the compiled core's flat arrays, each written once as a table of named slots.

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
  :func:`bilateral.sim.trajectory.trajectory_columns` reads them from here.

Python code uses :meth:`Layout.offset`, :meth:`Layout.slice` and :meth:`Layout.size`. The
compiled core (``src/core/closed_loop.hpp``) never evaluates the tables: :func:`kernel_index`
evaluates them once per run, in Python, for the run's ``(n, m, z)``, into a
:class:`KernelIndex` of small integer arrays that the core receives and reads by slot name (its
enums follow the tables' order, which a test checks): one definition of every layout.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple, cast

import numpy as np

__all__ = [
    "AUX",
    "HISTORY",
    "INDEX_LAYOUTS",
    "ONE",
    "RECORDED_OUTPUTS",
    "ROW",
    "STATE",
    "AuxSlot",
    "Extent",
    "HistorySlot",
    "KernelIndex",
    "Layout",
    "M",
    "N",
    "RowSlot",
    "Slot",
    "StateSlot",
    "Z",
    "kernel_index",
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


# ---- the integrated state y (src/core/closed_loop.hpp) ----------------------------------------
STATE = Layout("state", (
    Slot("local_q", (N,)),      # joint angles [rad], eq. (1)
    Slot("local_qd", (N,)),     # joint rates [rad/s]
    Slot("remote_q", (M,)),
    Slot("remote_qd", (M,)),
    Slot("E_op", (ONE,)),       # int -Xd_l . F_op dt [J], V2 (eq. 16)
    Slot("E_env", (ONE,)),      # int -Xd_r . F_env dt [J], V2 (eq. 16)
    Slot("local_W", (2 * ONE,)),   # [W_l, W1_l] = [int w_l dt, int t w_l dt], w_l = Xd_l^T Phi P(Xd_l), V4 (eq. 18)
    Slot("remote_W", (2 * ONE,)),  # [W_r, W1_r], the same for the remote side
    # the baseline controllers (bilateral.model.controllers.baselines); constant for the nP+D law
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


# ---- the tables evaluated once per run, for compiled code -------------------------------------
class KernelIndex(NamedTuple):
    """Where every slot of the tables lies for one run's ``(n, m, z)``: small integer arrays
    made once per run by :func:`kernel_index` (in Python, from the tables) and passed to the
    compiled core, which reads them by slot.

    Attributes
    ----------
    state, history, aux, row : (slots + 1,) int64 arrays
        The first index of each slot of :data:`STATE`, :data:`HISTORY`, :data:`AUX` and
        :data:`ROW` in table order, then the length of the buffer.
    """

    state: np.ndarray
    history: np.ndarray
    aux: np.ndarray
    row: np.ndarray


INDEX_LAYOUTS = (STATE, HISTORY, AUX, ROW)  # the fields of KernelIndex, in its order


def kernel_index(n: int, m: int, z: int) -> KernelIndex:
    """The tables evaluated for ``n`` local joints, ``m`` remote joints and task dimension ``z``
    (a copy of each table: the caller may keep or change them)."""
    return KernelIndex(*(a.copy() for a in _evaluated_kernel_index(n, m, z)))


@functools.lru_cache(maxsize=64)
def _evaluated_kernel_index(n: int, m: int, z: int) -> KernelIndex:
    return KernelIndex(*(np.array([lay.offset(k, n, m, z) for k in range(len(lay.slots))] + [lay.size(n, m, z)],
                                  dtype=np.int64) for lay in INDEX_LAYOUTS))
