"""The Trajectory type: time series with columns named once."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

__all__ = ["Trajectory", "position_error", "trajectory_columns"]


def trajectory_columns(n: int, m: int, axes: tuple[str, ...] = ("x", "y")) -> tuple[str, ...]:
    """Column names of a run with an ``n``-joint local and ``m``-joint remote robot whose
    task space has the world ``axes`` (the planar arms: ``("x", "y")``).

    Units: t [s]; q [rad]; qd [rad/s]; x, y, z [m]; tau [N m] (``tau`` applied after saturation,
    ``tau_cmd`` commanded); ste [rad/s] (eq. 45); forces [N]; d [s]; penetration [m] (wall,
    > 0 inside); dissipation_remote [N m] (``max_i |(M zetadot + C zeta)_i|``, Remark 5);
    ``*_manip_det`` ``det(J J^T)`` [m^4]; lyapunov and its parts V1..V4 [J] (eqs. 15-18).
    The names and their order are those of the slots of :data:`bilateral.sim.layout.ROW`.
    """
    return _trajectory_columns(int(n), int(m), tuple(axes))  # evaluated once per shape (~70 us)


@functools.lru_cache(maxsize=256)
def _trajectory_columns(n: int, m: int, axes: tuple[str, ...]) -> tuple[str, ...]:
    from bilateral.sim.layout import ROW

    z = len(axes)
    cols: list[str] = []
    for slot in ROW.slots:  # the layout record_row writes
        count = slot.shape[0](n, m, z)
        if slot.columns is None:
            cols.append(slot.name)
        elif "{axis}" in slot.columns:
            cols += [slot.columns.format(axis=axes[j]) for j in range(count)]
        else:
            cols += [slot.columns.format(joint=i + 1) for i in range(count)]
    return tuple(cols)


@dataclass(frozen=True)
class Trajectory:
    """Recorded samples of a run.

    Attributes
    ----------
    columns : tuple of str
        Column names (see :func:`trajectory_columns`).
    data : (rows, len(columns)) float array
        One row per output sample.
    """

    columns: tuple[str, ...]
    data: np.ndarray

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.shape[1] != len(self.columns):
            raise ValueError(f"data shape {self.data.shape} does not match {len(self.columns)} columns")

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no column {name!r} in trajectory") from None

    def block(self, prefix: str, count: int) -> np.ndarray:
        """Columns ``prefix1 .. prefix{count}`` as a ``(rows, count)`` array."""
        return np.stack([self[f"{prefix}{i + 1}"] for i in range(count)], axis=1)

    @property
    def task_axes(self) -> tuple[str, ...]:
        """World axes of the task space recorded (``local_x``, ``local_y``, ``local_z``)."""
        return tuple(a for a in ("x", "y", "z") if f"local_{a}" in self.columns)

    def positions(self, robot: str) -> np.ndarray:
        """End-effector positions ``(rows, task_dim)`` [m] of ``"local"`` or ``"remote"``."""
        return np.stack([self[f"{robot}_{a}"] for a in self.task_axes], axis=1)

    @property
    def t(self) -> np.ndarray:
        return self["t"]

    def __len__(self) -> int:
        return self.data.shape[0]


def position_error(traj: Trajectory) -> np.ndarray:
    """``|X_l(t) - X_r(t)|`` [m] per row (undelayed coordination error)."""
    return np.linalg.norm(traj.positions("local") - traj.positions("remote"), axis=1)
