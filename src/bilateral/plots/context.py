"""What the figures of a run need besides its trajectory: :class:`FigureContext`, built from
a :class:`~bilateral.config.scenario.Scenario` (or by hand, for a synthetic trajectory), and the
column reader the figure families share.

This module imports neither matplotlib nor the simulator.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from bilateral.config.scenario import Scenario
    from bilateral.sim.result import RunResult

__all__ = ["FigureContext", "WallPlane"]

AXIS_NAMES = ("x", "y", "z")

#: World positions of a robot's joint origins, base to end-effector: ``q (dof,) -> (k, 3)`` [m].
LinkPoints = Callable[[np.ndarray], np.ndarray]


def _floats(value: Any, what: str) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.size == 0:
        raise ValueError(f"{what} is empty")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class WallPlane:
    """The wall as the figures draw it: the line (plane, with three task axes) of the points
    ``p`` with ``dot(normal, p) == position``.

    Attributes
    ----------
    position : float
        Offset of the wall along ``normal`` [m].
    normal : tuple of float
        Outward normal in task-axes coordinates, one component per task axis; normalised on
        construction (the simulation's wall is ``n_hat . X = position`` with ``n_hat`` of
        unit length, :class:`bilateral.model.forces.Wall`).
    """

    position: float
    normal: tuple[float, ...]

    def __post_init__(self) -> None:
        normal = np.asarray(self.normal, dtype=np.float64).reshape(-1)
        norm = float(np.sqrt(np.sum(normal * normal))) if normal.size else 0.0
        if not (math.isfinite(norm) and norm > 0.0):
            raise ValueError(f"wall normal must be a finite non-zero vector, got {list(self.normal)!r}")
        object.__setattr__(self, "position", float(self.position))
        object.__setattr__(self, "normal", tuple(float(v) for v in normal / norm))

    @property
    def n_hat(self) -> np.ndarray:
        """The unit normal as an array (dim,)."""
        return np.asarray(self.normal)


@dataclass(frozen=True)
class FigureContext:
    """The scenario-side description every figure of a run reads.

    A robot's geometry is its ``<side>_link_points`` when given (a callable ``q -> (k, 3)``
    world points [m], base to end-effector; its task axes are kept) and otherwise the planar
    chain of ``<side>_link_lengths`` [m], whose two coordinates are the first two task axes.
    The number of joints of a robot is the number of its link lengths or, when it has none,
    the largest ``k`` of the ``<side>_q<k>`` columns of the trajectory.

    Attributes
    ----------
    name : str
        Scenario name, used in the titles.
    task_axes : tuple of str
        Ordered subset of ``("x", "y", "z")`` of length 2 or 3; the task-space columns are
        named after it (``local_x``, ``operator_fz``, ``env_fz``, ...).
    wall : WallPlane or None
        The remote robot's wall, if any.
    torque_limit_local, torque_limit_remote : tuple of float or None
        ``B_i`` [N m]: one value per joint, or one for every joint; None: no limit drawn.
    local_link_lengths, remote_link_lengths : tuple of float or None
        Planar chains [m], one per joint.
    local_link_points, remote_link_points : callable or None
        Any robot (URDF): ``q (dof,) -> (k, 3)`` joint origins and end-effector [m].

    Raises
    ------
    ValueError
        On construction: invalid ``task_axes``, a wall normal without one component per
        task axis, or a robot with neither link points nor link lengths.
    """

    name: str = "trajectory"
    task_axes: tuple[str, ...] = ("x", "y")
    wall: WallPlane | None = None
    torque_limit_local: tuple[float, ...] | None = None
    torque_limit_remote: tuple[float, ...] | None = None
    local_link_lengths: tuple[float, ...] | None = None
    remote_link_lengths: tuple[float, ...] | None = None
    local_link_points: LinkPoints | None = None
    remote_link_points: LinkPoints | None = None

    def __post_init__(self) -> None:
        axes = tuple(str(a).lower() for a in self.task_axes)
        ordered = tuple(a for a in AXIS_NAMES if a in axes)
        if len(axes) not in (2, 3) or axes != ordered:
            raise ValueError(f"task_axes must be 2 or 3 distinct axes among 'x', 'y', 'z' in that "
                             f"order, got {list(self.task_axes)!r}")
        object.__setattr__(self, "task_axes", axes)
        object.__setattr__(self, "name", str(self.name or "trajectory"))
        if self.wall is not None and len(self.wall.normal) != len(axes):
            raise ValueError(f"wall normal must have {len(axes)} components (one per task axis "
                             f"{', '.join(axes)}), got {list(self.wall.normal)!r}")
        for field in ("torque_limit_local", "torque_limit_remote", "local_link_lengths",
                      "remote_link_lengths"):
            value = getattr(self, field)
            if value is not None:
                object.__setattr__(self, field, _floats(value, field))
        for side in ("local", "remote"):
            if self.link_points(side) is None and self.link_lengths(side) is None:
                raise ValueError(f"FigureContext needs {side}_link_points or {side}_link_lengths")

    @classmethod
    def from_scenario(cls, sc: Scenario) -> FigureContext:
        """The context of a scenario: its name, task axes, wall, torque limits and geometry
        (link lengths of planar chains, ``chain().link_points`` of URDF robots)."""
        from bilateral.config.scenario import UrdfRobotSpec

        w = sc.environment
        wall = None if w is None else WallPlane(w.position, tuple(w.normal))
        geometry: dict[str, Any] = {}
        for side, robot in (("local", sc.local), ("remote", sc.remote)):
            if isinstance(robot, UrdfRobotSpec):
                geometry[f"{side}_link_points"] = robot.chain().link_points
            else:
                geometry[f"{side}_link_lengths"] = tuple(robot.link_lengths)
        return cls(name=sc.name, task_axes=tuple(sc.task_axes), wall=wall,
                   torque_limit_local=tuple(sc.local.torque_limit),
                   torque_limit_remote=tuple(sc.remote.torque_limit), **geometry)

    @classmethod
    def of(cls, result: RunResult, context: FigureContext | None = None) -> FigureContext:
        """``context`` if given, else the context of ``result.scenario``."""
        if context is not None:
            return context
        if result.scenario is None:
            raise ValueError("the result has no scenario: pass context=FigureContext(...) to draw it")
        return cls.from_scenario(result.scenario)

    @property
    def dim(self) -> int:
        return len(self.task_axes)

    def link_points(self, side: str) -> LinkPoints | None:
        return self.local_link_points if side == "local" else self.remote_link_points

    def link_lengths(self, side: str) -> tuple[float, ...] | None:
        return self.local_link_lengths if side == "local" else self.remote_link_lengths

    def torque_limits(self, side: str, count: int) -> np.ndarray:
        """Per-joint torque limits of ``side`` [N m], shape (count,); NaN where none is given."""
        value = self.torque_limit_local if side == "local" else self.torque_limit_remote
        if value is None:
            return np.full(count, np.nan)
        arr = np.asarray(value, dtype=np.float64)
        if arr.size == 1:
            return np.full(count, float(arr[0]))
        if arr.size != count:
            raise ValueError(f"torque_limit_{side} has {arr.size} entries, expected {count}")
        return arr


class Columns:
    """The columns of a trajectory looked up by name (the name-to-index map built once).

    A missing name raises ``KeyError`` naming it.
    """

    def __init__(self, columns: Sequence[str], data: Any) -> None:
        names = tuple(columns)
        array = np.asarray(data, dtype=np.float64)
        if array.ndim != 2:
            raise ValueError(f"data must be 2-D (rows x columns), got shape {array.shape}")
        if array.shape[1] != len(names):
            raise ValueError(f"data has {array.shape[1]} columns but {len(names)} column names were given")
        if array.shape[0] < 2:
            raise ValueError(f"need at least 2 rows to plot, got {array.shape[0]}")
        index: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in index:
                raise ValueError(f"duplicate column name {name!r}")
            index[name] = i
        self._index = index
        self.data = array

    @classmethod
    def of(cls, result: RunResult) -> Columns:
        return cls(result.trajectory.columns, result.trajectory.data)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            i = self._index[name]
        except KeyError:
            raise KeyError(f"trajectory has no column {name!r}") from None
        return self.data[:, i]

    def block(self, names: Sequence[str]) -> np.ndarray:
        """The named columns as a (rows, len(names)) array."""
        return np.column_stack([self[name] for name in names])

    def joints(self, prefix: str, count: int) -> np.ndarray:
        """Columns ``prefix1 .. prefix<count>`` as a (rows, count) array."""
        return self.block([f"{prefix}{k}" for k in range(1, count + 1)])

    def count(self, *prefixes: str) -> int:
        """Largest ``k`` of the columns ``<prefix><k>`` (see :func:`count_columns`)."""
        return count_columns(self._index, *prefixes)

    @property
    def rows(self) -> int:
        return self.data.shape[0]

    @property
    def t(self) -> np.ndarray:
        return self["t"]


def count_columns(names: Iterable[str], *prefixes: str) -> int:
    """Largest ``k`` of the columns ``<prefix><k>`` among ``names`` over ``prefixes``;
    ``KeyError`` (naming ``<first prefix>1``) if there is none."""
    patterns = [re.compile(re.escape(prefix) + r"([1-9][0-9]*)") for prefix in prefixes]
    ks = [int(m.group(1)) for name in names for p in patterns if (m := p.fullmatch(name))]
    if not ks:
        raise KeyError(f"trajectory has no column {prefixes[0]}1")
    return max(ks)


def joint_counts(ctx: FigureContext, tr: Columns) -> tuple[int, int]:
    """Numbers of local and remote joints.

    From the link lengths when given, else from the columns: the largest ``k`` of
    ``<side>_q<k>``, ``<side>_qd<k>``, ``<side>_tau<k>``, ``<side>_tau_cmd<k>`` (and
    ``ste<k>`` for the remote robot), so that a missing last joint column is still reported.
    """
    counts = []
    for side in ("local", "remote"):
        lengths = ctx.link_lengths(side)
        if lengths is not None:
            counts.append(len(lengths))
        else:
            prefixes = [f"{side}_{p}" for p in ("q", "qd", "tau", "tau_cmd")]
            counts.append(tr.count(*prefixes, *(["ste"] if side == "remote" else [])))
    return counts[0], counts[1]
