"""Parameter sweeps and Monte Carlo: the grid, the overrides, and one point's evaluation.

A sweep is a base scenario (its resolved TOML table) plus:

* ``--vary PATH=START:STOP:COUNT`` (``COUNT`` values, linear, ends included) or
  ``--vary PATH=v1,v2,...`` (a list), repeatable: the grid is their product;
* ``--set PATH=VALUE``: an override applied to every point;
* ``--seeds N``: each point is repeated with seeds ``0 .. N-1`` of every random part (the
  scenario ``seed``; a random forward delay gets ``seed``, a random backward delay
  ``seed + BACKWARD_SEED_OFFSET``).

``PATH`` is the dotted path of a scenario-file field (``controller.phi``,
``channel.forward.amplitude``, ``local.torque_limit``). Setting a delay profile's ``kind``
keeps the fields the new kind also has (a sinusoid's ``offset`` and ``amplitude`` carry over
to ``random``) and drops the others; switching ``controller.kind`` between ``npd`` and ``pd``
carries the gain over (``phi`` <-> ``kp``); setting ``subtask.kind`` drops the fields the
new cost does not take (``--set subtask.kind=none`` runs nP+D without the sub-task).

Validation, before anything runs (:func:`make_spec`): the base scenario with the ``--set``
overrides, and every distinct value of each ``--vary`` axis with the other axes at their first
value (and the first seed); when the grid has at most :data:`FULL_CHECK_POINTS` (10 000) points,
every point. An invalid value is an error naming the point, the path and the expectation. A
larger grid is not parsed point by point up front (10^6 points would take minutes): a
combination that is invalid only together (an ``offset`` and an ``amplitude`` that make a delay
negative) is found when its point runs, and that point gets status ``failed`` with the message.
The points themselves are generated lazily from their index (:meth:`SweepSpec.point`).

Each point is keyed by ``point_id``, a hash of the whole resolved point: the full scenario table
after the overrides and the seed (so two sweeps that vary the same values of different base
scenarios never share a key).

Status of a point (also in the README):

* ``converged``: the run finished and ``||X_l - X_r||`` stays below 1 mm from some time to the
  end of the run;
* ``bounded``: the run finished with a finite state but did not converge;
* ``diverged``: the run stopped with a non-finite state or a joint rate above
  ``solver.divergence_rate``;
* ``failed``: the point could not be run (its message says why).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from bilateral.analysis.metrics import run_metrics
from bilateral.config import sweep_rules
from bilateral.config.scenario import ScenarioError, parse_scenario, scenario_to_dict
from bilateral.errors import SweepError
from bilateral.sim.run import simulate

__all__ = [
    "BACKWARD_SEED_OFFSET",
    "FULL_CHECK_POINTS",
    "METRIC_COLUMNS",
    "Axis",
    "Point",
    "SweepSpec",
    "apply_overrides",
    "build_points",
    "evaluate_point",
    "parse_assignment",
    "parse_vary",
    "resolve_point",
    "run_batch",
]

BACKWARD_SEED_OFFSET = 100_000
FULL_CHECK_POINTS = 10_000  # up to this many points, make_spec validates every one
STATUSES = ("converged", "bounded", "diverged", "failed")
METRIC_COLUMNS = (
    "status", "message", "final_position_error", "time_to_converge_1mm", "peak_position_error",
    "saturated_fraction_local", "saturated_fraction_remote", "lyapunov_largest_increase",
    "theorem1_holds", "theorem1_verdict", "margin_31_local", "margin_31_remote", "margin_38", "margin_38_per_joint",
    "rms_tracking_error", "steady_state_error", "energy_generated", "observed_energy_min", "point_seconds",
)


def _parse_value(text: str) -> Any:
    """A TOML value (number, string, boolean, array); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


@dataclass(frozen=True)
class Axis:
    """One varied field and its values."""

    path: str
    values: tuple


def parse_vary(spec: str) -> Axis:
    """``PATH=START:STOP:COUNT`` or ``PATH=v1,v2,...``."""
    if "=" not in spec:
        raise SweepError(f"--vary {spec!r}: expected PATH=START:STOP:COUNT or PATH=v1,v2,...")
    path, rhs = spec.split("=", 1)
    path = path.strip()
    if not path:
        raise SweepError(f"--vary {spec!r}: empty PATH")
    parts = rhs.split(":")
    if len(parts) == 3:
        try:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise SweepError(f"--vary {spec!r}: START:STOP:COUNT must be two numbers and an integer") from None
        if count < 1:
            raise SweepError(f"--vary {spec!r}: COUNT = {count}: expected an integer >= 1")
        # 12 significant digits: 11.6, not 11.600000000000001
        return Axis(path, tuple(float(f"{v:.12g}") for v in np.linspace(start, stop, count)))
    values = tuple(_parse_value(v.strip()) for v in rhs.split(","))
    if not values or any(v == "" for v in values):
        raise SweepError(f"--vary {spec!r}: empty value in the list")
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        values = tuple(float(v) for v in values)  # one column type: 8 and 8.0 are the same point
    return Axis(path, values)


def parse_assignment(spec: str) -> tuple[str, Any]:
    """``PATH=VALUE`` of ``--set``."""
    if "=" not in spec:
        raise SweepError(f"--set {spec!r}: expected PATH=VALUE")
    path, rhs = spec.split("=", 1)
    return path.strip(), _parse_value(rhs.strip())


def _set_path(raw: dict, path: str, value: Any) -> None:
    keys = path.split(".")
    node = raw
    for i, key in enumerate(keys[:-1]):
        if not isinstance(node, dict) or key not in node:
            raise SweepError(f"unknown path {path!r}: no table {'.'.join(keys[: i + 1])!r} in the scenario")
        node = node[key]
    if not isinstance(node, dict):
        raise SweepError(f"unknown path {path!r}: {'.'.join(keys[:-1])!r} is not a table")
    last = keys[-1]
    table = ".".join(keys[:-1])
    if isinstance(value, str) and value in sweep_rules.kinds(table) and last == sweep_rules.kind_key(table):
        # the fields the new kind also has carry over (offset, amplitude; phi <-> kp); the rest go
        switched = sweep_rules.switch_kind(table, node, value)
        node.clear()
        node.update(switched)
    node[last] = value


def apply_overrides(base: dict, overrides: dict[str, Any], seed: int | None = None) -> dict:
    """A copy of the scenario table with ``overrides`` (path -> value) and the seed applied."""
    raw = copy.deepcopy(base)
    for path, value in overrides.items():
        _set_path(raw, path, value)
    if seed is not None:
        raw["seed"] = seed
        for direction, offset in (("forward", 0), ("backward", BACKWARD_SEED_OFFSET)):
            prof = raw.get("channel", {}).get(direction, {})
            if prof.get("kind") == "random":
                prof["seed"] = seed + offset
    return raw


@dataclass(frozen=True)
class Point:
    """One grid point: its index, the varied values (one per axis) and the seed."""

    index: int
    values: tuple  # one per axis
    seed: int | None


def _digest(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def resolve_point(base: dict, axes: tuple[Axis, ...], point: Point) -> tuple[dict | None, str, str | None]:
    """The scenario table of a point and its key.

    Returns
    -------
    (table, point_id, error)
        ``table``: the base with the point's overrides and seed applied (None if they cannot
        be applied; ``error`` then says why). ``point_id``: a hash of ``table`` (of the base,
        the overrides and the seed when there is no table).
    """
    overrides = {a.path: v for a, v in zip(axes, point.values)}
    try:
        raw = apply_overrides(base, overrides, point.seed)
    except SweepError as exc:
        return None, _digest({"unresolved": {"base": base, "overrides": overrides, "seed": point.seed}}), \
            f"SweepError: {exc}"
    return raw, _digest({"scenario": raw}), None


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base table (with ``--set`` applied), axes and seeds.

    The points are not stored: point ``i`` is computed from its index (first axis slowest, the
    seeds innermost), so a grid of any size costs nothing until it runs.
    """

    base: dict
    axes: tuple[Axis, ...]
    seeds: int | None

    @property
    def n_points(self) -> int:
        """Number of points: the product of the axis lengths times the number of seeds."""
        return math.prod(len(a.values) for a in self.axes) * (self.seeds or 1)

    def point(self, index: int) -> Point:
        """Point ``index`` (0 <= index < n_points)."""
        if not 0 <= index < self.n_points:
            raise IndexError(f"point {index}: expected 0 <= index < {self.n_points}")
        grid, s = divmod(index, self.seeds or 1)
        values = []
        for axis in reversed(self.axes):
            grid, j = divmod(grid, len(axis.values))
            values.append(axis.values[j])
        return Point(index, tuple(reversed(values)), s if self.seeds else None)

    def iter_points(self, start: int = 0) -> Iterator[Point]:
        """The points from ``start`` on, generated one at a time."""
        return (self.point(i) for i in range(start, self.n_points))

    def points(self) -> list[Point]:
        """Every point, as a list (prefer :meth:`iter_points` for a large grid)."""
        return list(self.iter_points())

    def overrides(self, point: Point) -> dict[str, Any]:
        return {a.path: v for a, v in zip(self.axes, point.values)}

    def resolve(self, point: Point) -> dict:
        """The point's scenario table (raises SweepError if its overrides do not apply)."""
        raw, _, error = resolve_point(self.base, self.axes, point)
        if raw is None:
            raise SweepError((error or "").removeprefix("SweepError: "))
        return raw

    def point_id(self, point: Point) -> str:
        """The point's key: a hash of its whole resolved scenario table (see :func:`resolve_point`)."""
        return resolve_point(self.base, self.axes, point)[1]

    def fingerprint(self) -> str:
        """Identifies the sweep (base scenario, axes, seeds): a resumed sweep must match it."""
        key = json.dumps({"base": self.base, "axes": [[a.path, list(a.values)] for a in self.axes],
                          "seeds": self.seeds}, sort_keys=True, default=str)
        return hashlib.sha1(key.encode()).hexdigest()[:16]


def build_points(axes: tuple[Axis, ...], seeds: int | None) -> list[Point]:
    """The product of the axes (first axis slowest), each repeated over the seeds."""
    return SweepSpec({}, tuple(axes), seeds).points()


def _reference_indices(spec: SweepSpec) -> list[int]:
    """The points that hold every distinct value of each axis with the other axes at their
    first value and the first seed."""
    n_seeds = spec.seeds or 1
    out = {0}
    stride = n_seeds
    for axis in reversed(spec.axes):
        out.update(j * stride for j in range(len(axis.values)))
        stride *= len(axis.values)
    return sorted(out)


def make_spec(base: dict, vary: list[str], sets: list[str], seeds: int | None) -> SweepSpec:
    """Parse and validate a sweep before anything runs (what is checked: the module docstring)."""
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1):
        raise SweepError(f"--seeds {seeds}: expected an integer >= 1")
    base = copy.deepcopy(base)
    for s in sets:
        path, value = parse_assignment(s)
        _set_path(base, path, value)
    axes = tuple(parse_vary(v) for v in vary)
    for a in axes:
        if len(set(map(repr, a.values))) != len(a.values):
            raise SweepError(f"--vary {a.path}: the values {list(a.values)} repeat one; each point must differ")
    paths = [a.path for a in axes]
    if len(set(paths)) != len(paths):
        raise SweepError(f"--vary: a path is varied twice: {paths}")
    spec = SweepSpec(base, axes, seeds)
    try:
        parse_scenario(base)
    except ScenarioError as exc:
        raise SweepError(f"--set: {exc}") from None
    checked = spec.iter_points() if spec.n_points <= FULL_CHECK_POINTS else map(spec.point, _reference_indices(spec))
    for point in checked:
        try:
            parse_scenario(spec.resolve(point))
        except (ScenarioError, SweepError) as exc:
            shown = ", ".join(f"{k}={v!r}" for k, v in spec.overrides(point).items())
            raise SweepError(f"point {point.index} ({shown}): {exc}") from None
    return spec


def _nan(x) -> float:
    return float("nan") if x is None else float(x)


def _failed_row(message: str) -> dict:
    row: dict[str, Any] = dict.fromkeys(METRIC_COLUMNS, float("nan"))
    row.update(status="failed", message=message, theorem1_holds=False, theorem1_verdict="")
    return row


def evaluate_point(raw: dict) -> dict:
    """Run one scenario table and return its metrics (see ``METRIC_COLUMNS``).

    The numbers and the Theorem 1 certificate are those of :func:`bilateral.analysis.metrics.run_metrics`
    (as in ``summary.json``); ``saturated_fraction_local/remote`` is the fraction of samples in
    which any actuator of that robot saturates.
    """
    t0 = time.perf_counter()
    try:
        sc = parse_scenario(raw)
        res = simulate(sc, progress=False)
        m = run_metrics(res)
        by = {c.name: c.margin for c in m.certificate.conditions}  # a baseline scheme has its own conditions
        row = _failed_row(res.message)
        tr = m.tracking
        row.update(theorem1_holds=bool(m.certificate.holds), theorem1_verdict=m.certificate.verdict,
                   margin_31_local=by.get("(31) local", math.nan), margin_31_remote=by.get("(31) remote", math.nan),
                   margin_38=by.get("(38)", math.nan), margin_38_per_joint=by.get("(38) per joint", math.nan),
                   rms_tracking_error=math.nan if tr is None else tr.rms_tracking_error,
                   steady_state_error=math.nan if tr is None else tr.steady_state_error,
                   energy_generated=math.nan if tr is None else tr.energy_generated,
                   observed_energy_min=math.nan if tr is None else min(tr.observed_energy_min_local,
                                                                       tr.observed_energy_min_remote),
                   final_position_error=_nan(m.final_position_error), peak_position_error=_nan(m.peak_position_error),
                   time_to_converge_1mm=_nan(m.time_to_converge_1mm),
                   saturated_fraction_local=_nan(m.saturated_any_local),
                   saturated_fraction_remote=_nan(m.saturated_any_remote),
                   lyapunov_largest_increase=_nan(m.lyapunov_largest_increase))
        if res.status != "finished":
            row["status"] = "diverged"
        elif m.time_to_converge_1mm is not None:
            row["status"] = "converged"
        else:
            row["status"] = "bounded"
    except Exception as exc:  # noqa: BLE001 - a failed point records its cause and the sweep goes on
        row = _failed_row(f"{type(exc).__name__}: {exc}")
    row["point_seconds"] = time.perf_counter() - t0
    return row


def run_batch(base: dict, axes: tuple[Axis, ...], points: list[Point]) -> list[dict]:
    """Evaluate a batch of points (the unit of work sent to a Dask worker).

    A point whose overrides cannot be applied gets status ``failed`` with the reason; the
    batch goes on.
    """
    rows = []
    for point in points:
        raw, point_id, error = resolve_point(base, axes, point)
        row = {"point": point.index, "point_id": point_id, "seed": -1 if point.seed is None else point.seed}
        for a, v in zip(axes, point.values):
            row[a.path] = v
        if raw is None:
            row.update(_failed_row(error or "overrides could not be applied"), point_seconds=0.0)
        else:
            row.update(evaluate_point(raw))
        rows.append(row)
    return rows


def base_table(sc) -> dict:
    """The resolved table of a loaded scenario (the sweep's base)."""
    return scenario_to_dict(sc)
