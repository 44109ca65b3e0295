"""Delay profiles ``d(t)`` of the communication channel and their bounds (Assumption 1).

The forward delay ``d_l(t)`` (local -> remote) and the backward delay ``d_r(t)``
(remote -> local) are chosen independently, by name:

========================  =============================================================
``"constant"``            ``d = value``
``"sinusoid"``            ``d = offset + amplitude sin(frequency t + phase)``
``"piecewise-linear"``    linear between ``points = [[t, d], ...]``, held outside
``"random"``              smooth bounded random: ``offset + sum_i a_i sin(w_i t + p_i)``
                          with ``sum |a_i| = amplitude``, ``w_i <= bandwidth``, from ``seed``
``"trace"``               a recorded trace ``t, d`` read from a CSV file, linear in between
``"expression"``          a safe math expression of ``t`` (:mod:`bilateral.model.expression`)
========================  =============================================================

Every profile is encoded for the compiled core as ``(code, params)``: code 0 is a sum of
sinusoids ``[offset, n, (a, w, p) * n]`` (constant, sinusoid, random), code 1 a linear table
``[K, t_0..t_{K-1}, d_0..d_{K-1}]`` (piecewise-linear, trace), code 2 an expression program.
Times in s, delays in s, frequencies in rad/s.

The delay ``d(t)`` of an encoding is the core's own (``src/core/channel/delay.hpp``), through
:func:`delay_value` (one time) and :func:`evaluate_delay` (many): what Python reports is
what the simulation uses. The core refuses a malformed encoding with a :class:`ValueError`
naming the problem. The sampled bounds of an expression use the vectorised NumPy evaluator
of :mod:`bilateral.model.expression`.
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bilateral import _core
from bilateral.model.expression_parser import Expression, parse_expression

__all__ = [
    "ConstantDelay",
    "DelayBounds",
    "ExpressionDelay",
    "PiecewiseLinearDelay",
    "RandomDelay",
    "SinusoidDelay",
    "TraceDelay",
    "delay_value",
    "delay_value_into",
    "evaluate_delay",
    "table_value",
]

CODE_SINUSOIDS = 0
CODE_TABLE = 1
CODE_EXPRESSION = 2


def table_value(params, t: float) -> float:
    """Linear interpolation in a table, held constant outside.

    The arithmetic of the core's ``table_value`` (``src/core/forces/forces.hpp``): a
    bisection for the interval, then ``v0 + (v1 - v0) (t - t0) / (t1 - t0)``.

    Parameters
    ----------
    params : (2 K + 1,) float array
        ``[K, t_0..t_{K-1}, v_0..v_{K-1}]`` with increasing times ``t_i`` [s] and ``K >= 1``.
    t : float
        Time [s].

    Returns
    -------
    float
        The interpolated value (the unit of ``v``: s for a delay table, N for a force).
    """
    K = int(params[0])
    if t <= params[1]:
        return float(params[1 + K])
    if t >= params[K]:
        return float(params[2 * K])
    lo = 0
    hi = K - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if params[1 + mid] <= t:
            lo = mid
        else:
            hi = mid
    t0 = float(params[1 + lo])
    t1 = float(params[1 + hi])
    v0 = float(params[1 + K + lo])
    v1 = float(params[1 + K + hi])
    return v0 + (v1 - v0) * (t - t0) / (t1 - t0)


def _params(params) -> np.ndarray:
    return np.ascontiguousarray(params, dtype=np.float64)


def delay_value(code: int, params, t: float) -> float:
    """Delay ``d(t)`` [s] of an encoded profile, clipped at 0, by the compiled core.

    Parameters
    ----------
    code : int
        0 (sum of sinusoids), 1 (table) or 2 (expression program), see the module docstring.
    params : (k,) float array
        The encoding's parameters (``profile.encode()[1]``).
    t : float
        Time [s].

    Returns
    -------
    float
        ``max(0, d(t))`` [s].

    Raises
    ------
    ValueError
        For an unknown code or a malformed encoding, naming the problem (e.g. ``"delay code
        5: expected 0 (sinusoids), 1 (table) or 2 (expression)"``).
    """
    return _core.delay_value(int(code), _params(params), float(t))


def delay_value_into(code: int, params, t: float, stack=None) -> float:
    """:func:`delay_value`, for callers written against the former allocation-free kernel
    entry point: ``stack`` (a scratch array the evaluator once used) is ignored."""
    return delay_value(code, params, t)


@dataclass(frozen=True)
class DelayBounds:
    """Bounds of a delay profile over ``[0, horizon]``.

    Attributes
    ----------
    minimum, maximum : float
        ``min d`` and ``max d`` [s].
    max_rate : float
        ``max |d'(t)|`` [s/s], Assumption 1.
    method : str
        ``"closed form"``, ``"exact (piecewise linear)"`` or ``"sampled"`` (with the grid).
    """

    minimum: float
    maximum: float
    max_rate: float
    method: str


def _refine_extremum(value, derivative, t: np.ndarray, i: int, sign: float) -> float:
    """Refine a sampled extremum at ``t[i]``: bisection on ``d'`` in the neighbouring
    intervals (where it changes sign), returning the best value found."""
    best = float(value(t[i]))
    for lo, hi in ((max(i - 1, 0), i), (i, min(i + 1, len(t) - 1))):
        a, b = float(t[lo]), float(t[hi])
        fa, fb = float(derivative(a)), float(derivative(b))
        if a == b or fa * fb > 0:
            continue
        for _ in range(60):
            mid = 0.5 * (a + b)
            fm = float(derivative(mid))
            if fm * fa > 0:
                a, fa = mid, fm
            else:
                b = mid
        best = max(best * sign, float(value(0.5 * (a + b))) * sign) * sign
    return best


def _sampled_bounds(value, derivative, horizon: float, samples: int = 200_001) -> DelayBounds:
    t = np.linspace(0.0, max(horizon, 1e-9), samples)
    v = value(t)
    dv = derivative(t)
    if not np.all(np.isfinite(v)) or not np.all(np.isfinite(dv)):
        bad = t[~(np.isfinite(v) & np.isfinite(dv))][0]
        raise ValueError(f"delay is not finite at t = {bad:g} s")
    vmax = max(float(v.max()), _refine_extremum(value, derivative, t, int(np.argmax(v)), 1.0))
    vmin = min(float(v.min()), _refine_extremum(value, derivative, t, int(np.argmin(v)), -1.0))
    return DelayBounds(vmin, vmax, float(np.max(np.abs(dv))),
                       f"sampled on {samples} points over [0, {horizon:g}] s, extrema refined where d' = 0")


@dataclass(frozen=True)
class ConstantDelay:
    """``d(t) = value`` [s]."""

    value: float

    def encode(self) -> tuple[int, np.ndarray]:
        return CODE_SINUSOIDS, np.array([self.value, 0.0])

    def bounds(self, horizon: float) -> DelayBounds:
        return DelayBounds(self.value, self.value, 0.0, "closed form")


@dataclass(frozen=True)
class SinusoidDelay:
    """``d(t) = offset + amplitude sin(frequency t + phase)`` [s]; frequency in rad/s."""

    offset: float
    amplitude: float
    frequency: float
    phase: float = 0.0

    def encode(self) -> tuple[int, np.ndarray]:
        return CODE_SINUSOIDS, np.array([self.offset, 1.0, self.amplitude, self.frequency, self.phase])

    def bounds(self, horizon: float) -> DelayBounds:
        a = abs(self.amplitude)
        return DelayBounds(self.offset - a, self.offset + a, a * abs(self.frequency), "closed form")


@dataclass(frozen=True)
class PiecewiseLinearDelay:
    """Linear interpolation between ``points = ((t_0, d_0), ...)``, held outside [s]."""

    points: tuple[tuple[float, float], ...]

    def encode(self) -> tuple[int, np.ndarray]:
        ts = [p[0] for p in self.points]
        ds = [p[1] for p in self.points]
        return CODE_TABLE, np.array([len(ts), *ts, *ds], dtype=float)

    def bounds(self, horizon: float) -> DelayBounds:
        ts = np.array([p[0] for p in self.points])
        ds = np.array([p[1] for p in self.points])
        rate = float(np.max(np.abs(np.diff(ds) / np.diff(ts)))) if len(ts) > 1 else 0.0
        return DelayBounds(float(ds.min()), float(ds.max()), rate, "exact (piecewise linear)")


@dataclass(frozen=True)
class TraceDelay(PiecewiseLinearDelay):
    """A recorded delay trace: ``points`` read from a CSV file with columns ``t, delay`` [s]."""

    source: str = ""

    @classmethod
    def from_csv(cls, path: Path) -> TraceDelay:
        """Read a two-column CSV (an optional header row is skipped)."""
        rows: list[tuple[float, float]] = []
        with open(path, newline="") as fh:
            for lineno, row in enumerate(csv.reader(fh), start=1):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    t, d = float(row[0]), float(row[1])
                except (ValueError, IndexError):
                    if lineno == 1:
                        continue  # header
                    raise ValueError(f"{path}:{lineno}: expected two numbers 't, delay', got {row!r}") from None
                if len(row) > 2:
                    raise ValueError(f"{path}:{lineno}: expected two columns 't, delay', got {len(row)}: {row!r}")
                if not (math.isfinite(t) and math.isfinite(d)):
                    raise ValueError(f"{path}:{lineno}: expected finite numbers 't, delay' (s), got {row!r}")
                if rows and t <= rows[-1][0]:
                    raise ValueError(f"{path}:{lineno}: time {t:g} s is not after the previous row's "
                                     f"{rows[-1][0]:g} s; a trace needs strictly increasing times")
                rows.append((t, d))
        if len(rows) < 2:
            raise ValueError(f"{path}: a delay trace needs at least 2 rows, got {len(rows)}")
        return cls(points=tuple(rows), source=str(path))


@dataclass(frozen=True)
class RandomDelay:
    """Smooth, bounded, seeded random delay [s].

    ``d(t) = offset + sum_{i<components} a_i sin(w_i t + p_i)``, with frequencies ``w_i``
    drawn uniformly in ``[0.05, 1] * bandwidth`` [rad/s], phases uniform, and weights
    ``a_i`` scaled so that ``sum |a_i| = amplitude``. Hence ``|d - offset| <= amplitude`` and
    ``|d'| <= sum |a_i| w_i <= amplitude * bandwidth`` for every ``t``.
    """

    offset: float
    amplitude: float
    bandwidth: float = 1.0
    seed: int = 0
    components: int = 8

    def _terms(self) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        w = rng.uniform(0.05, 1.0, self.components) * self.bandwidth
        p = rng.uniform(0.0, 2 * np.pi, self.components)
        a = rng.uniform(0.2, 1.0, self.components)
        a *= self.amplitude / a.sum()
        return np.stack([a, w, p], axis=1)

    def encode(self) -> tuple[int, np.ndarray]:
        terms = self._terms()
        return CODE_SINUSOIDS, np.concatenate([[self.offset, float(self.components)], terms.ravel()])

    def bounds(self, horizon: float) -> DelayBounds:
        terms = self._terms()
        rate = float(np.sum(np.abs(terms[:, 0]) * terms[:, 1]))
        return DelayBounds(self.offset - self.amplitude, self.offset + self.amplitude, rate,
                           "closed form (bounds of the sum of sinusoids)")


@dataclass(frozen=True)
class ExpressionDelay:
    """``d(t)`` given as a safe expression of ``t`` [s], e.g. ``"0.1 + 0.1*sin(t)"``."""

    expr: str

    @property
    def expression(self) -> Expression:
        return parse_expression(self.expr)

    def encode(self) -> tuple[int, np.ndarray]:
        return CODE_EXPRESSION, np.array(self.expression.program, dtype=float)

    def bounds(self, horizon: float) -> DelayBounds:
        """Sampled on 200 001 points (tens of ms), once per expression and horizon: the scenario's
        rule, its slip warnings and the certificate ask for the same bounds."""
        return _expression_bounds(self.expr, float(horizon))


@functools.lru_cache(maxsize=256)
def _expression_bounds(expr: str, horizon: float) -> DelayBounds:
    ex = parse_expression(expr)
    return _sampled_bounds(ex, ex.derivative, horizon)


def evaluate_delay(profile, t) -> np.ndarray:
    """Vectorised ``d(t)`` [s] of any profile, by the compiled core's own evaluator.

    Parameters
    ----------
    profile : delay profile
        Anything with ``encode() -> (code, params)``: the delay profile classes here and
        :class:`bilateral.model.network.NetworkDelay`.
    t : float or array_like
        Time(s) [s].

    Returns
    -------
    numpy.ndarray
        ``max(0, d(t))`` [s] at each time: a new ``float64`` array of ``t``'s shape, or of
        shape ``(1,)`` for a scalar ``t``.

    Raises
    ------
    ValueError
        For a malformed encoding, naming the problem (see :func:`delay_value`).
    """
    code, params = profile.encode()
    ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
    flat = np.ascontiguousarray(ts).reshape(-1)
    return np.asarray(_core.delay_values(int(code), _params(params), flat)).reshape(ts.shape)
