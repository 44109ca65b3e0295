"""Batched interval arithmetic with interval gradients, for proven bounds over boxes.

An :class:`Interval` holds ``B`` intervals ``[lo_b, hi_b]`` at once (one per box of a
branch-and-bound batch) and, optionally, an enclosure of the gradient of the enclosed function
with respect to the ``n`` box variables: ``dlo, dhi`` of shape ``(B, n)`` (forward-mode
automatic differentiation on intervals). Every operation returns an enclosure of the exact
result over the whole box:

* ``+``, ``-``, ``*`` between intervals and with real constants, :meth:`Interval.square`;
* :func:`sin_cos` of a box variable: the exact range of ``sin`` and ``cos`` over an interval
  (the extrema at ``pi/2 + k pi`` detected), with its gradient ``(cos, -sin)`` in that variable.

Rounding is outward: each computed end point is moved one unit in the last place away from the
interval (``numpy.nextafter``), so the float result encloses the real one. ``numpy``'s ``sin`` and
``cos`` are taken as accurate to within :data:`TRIG_SLACK` (they are correctly rounded to within
an ulp on the platforms we run on; the slack is ~8 ulp at 1).

The gradient enclosure serves the *mean-value form* (:func:`mean_value_bounds`):
``f(X) subset f(c) + sum_k f_k'(X) (X_k - c_k)``, whose overestimation shrinks quadratically with
the box width near a smooth maximum, where the natural enclosure's shrinks only linearly. That
is what lets a branch-and-bound close a 1 % gap in a 7-joint box in seconds.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TRIG_SLACK", "Interval", "mean_value_bounds", "sin_cos"]

#: absolute enclosure slack added to every ``sin``/``cos`` end point (libm accuracy allowance)
TRIG_SLACK = 2.0**-50
_INF = np.inf
_TWO_PI = 2.0 * math.pi


def _down(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, -_INF)


def _up(x: np.ndarray) -> np.ndarray:
    return np.nextafter(x, _INF)


def _mul(alo, ahi, blo, bhi) -> tuple[np.ndarray, np.ndarray]:
    """Outward-rounded ``[alo, ahi] * [blo, bhi]`` (broadcasting)."""
    p1, p2, p3, p4 = alo * blo, alo * bhi, ahi * blo, ahi * bhi
    lo = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
    hi = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
    return _down(lo), _up(hi)


def _scale(c: float, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Outward-rounded ``c * [lo, hi]`` for a real constant ``c``."""
    if c >= 0.0:
        return _down(c * lo), _up(c * hi)
    return _down(c * hi), _up(c * lo)


class Interval:
    """``B`` intervals ``[lo, hi]`` (shape ``(B,)``) and an optional gradient enclosure
    ``[dlo, dhi]`` (shape ``(B, n)``; ``None``: the gradient is exactly zero).

    Build variables with :meth:`variable`, constants with :meth:`constant`; combine with ``+``,
    ``-``, ``*`` (intervals or real numbers) and :meth:`square`. Instances are never modified.
    """

    __slots__ = ("dhi", "dlo", "hi", "lo")

    def __init__(self, lo: np.ndarray, hi: np.ndarray, dlo: np.ndarray | None = None,
                 dhi: np.ndarray | None = None) -> None:
        self.lo, self.hi, self.dlo, self.dhi = lo, hi, dlo, dhi

    # -- construction ------------------------------------------------------------------
    @classmethod
    def constant(cls, value: float, size: int) -> Interval:
        """The degenerate interval ``[value, value]`` in every one of ``size`` boxes."""
        v = np.full(size, float(value))
        return cls(v, v.copy())

    # -- arithmetic ---------------------------------------------------------------------
    def __neg__(self) -> Interval:
        if self.dlo is None or self.dhi is None:
            return Interval(-self.hi, -self.lo)
        return Interval(-self.hi, -self.lo, -self.dhi, -self.dlo)

    def __add__(self, other) -> Interval:
        if isinstance(other, Interval):
            lo, hi = _down(self.lo + other.lo), _up(self.hi + other.hi)
            if self.dlo is None or self.dhi is None:
                return Interval(lo, hi, other.dlo, other.dhi)
            if other.dlo is None or other.dhi is None:
                return Interval(lo, hi, self.dlo, self.dhi)
            return Interval(lo, hi, _down(self.dlo + other.dlo), _up(self.dhi + other.dhi))
        c = float(other)
        if c == 0.0:
            return self
        return Interval(_down(self.lo + c), _up(self.hi + c), self.dlo, self.dhi)

    __radd__ = __add__

    def __sub__(self, other) -> Interval:
        return self + (-other)

    def __rsub__(self, other) -> Interval:
        return (-self) + other

    def __mul__(self, other) -> Interval:
        if isinstance(other, Interval):
            lo, hi = _mul(self.lo, self.hi, other.lo, other.hi)
            parts = []
            if other.dlo is not None:  # self * d(other)
                parts.append(_mul(self.lo[:, None], self.hi[:, None], other.dlo, other.dhi))
            if self.dlo is not None:  # other * d(self)
                parts.append(_mul(other.lo[:, None], other.hi[:, None], self.dlo, self.dhi))
            if not parts:
                return Interval(lo, hi)
            if len(parts) == 1:
                return Interval(lo, hi, *parts[0])
            return Interval(lo, hi, _down(parts[0][0] + parts[1][0]), _up(parts[0][1] + parts[1][1]))
        c = float(other)
        if c == 0.0:
            z = np.zeros_like(self.lo)
            return Interval(z, z.copy())
        lo, hi = _scale(c, self.lo, self.hi)
        if self.dlo is None:
            return Interval(lo, hi)
        return Interval(lo, hi, *_scale(c, self.dlo, self.dhi))

    __rmul__ = __mul__

    def square(self) -> Interval:
        """``x**2``: ``[0, max(lo^2, hi^2)]`` when the interval holds 0 (tighter than ``x * x``)."""
        a, b = self.lo * self.lo, self.hi * self.hi
        straddles = (self.lo < 0.0) & (self.hi > 0.0)
        lo = np.where(straddles, 0.0, _down(np.minimum(a, b)))
        hi = _up(np.maximum(a, b))
        if self.dlo is None:
            return Interval(lo, hi)
        dlo, dhi = _mul(self.lo[:, None], self.hi[:, None], self.dlo, self.dhi)  # x dx
        return Interval(lo, hi, *_scale(2.0, dlo, dhi))

    # -- reading --------------------------------------------------------------------
    def magnitude(self) -> np.ndarray:
        """``max |x|`` over each interval: an upper bound of ``|f|`` on the box."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def mignitude(self) -> np.ndarray:
        """``min |x|`` over each interval: a lower bound of ``|f|`` on the box."""
        return np.where((self.lo <= 0.0) & (self.hi >= 0.0), 0.0, np.minimum(np.abs(self.lo), np.abs(self.hi)))


def _contains(lo: np.ndarray, hi: np.ndarray, point: float) -> np.ndarray:
    """Whether ``[lo, hi]`` contains ``point + 2 k pi`` for some integer ``k`` (conservatively:
    a point within 1e-12 rad of an end counts as inside)."""
    k = np.ceil((lo - 1e-12 - point) / _TWO_PI)
    return point + _TWO_PI * k <= hi + 1e-12


def sin_cos(lo: np.ndarray, hi: np.ndarray, index: int | None, n: int) -> tuple[Interval, Interval]:
    """Enclosures of ``sin x`` and ``cos x`` for ``x`` in ``[lo, hi]`` (shape ``(B,)``) [rad].

    Parameters
    ----------
    lo, hi : (B,) float arrays
        The variable's range in each box [rad].
    index : int or None
        The variable's position among the ``n`` box variables (the gradients of ``sin`` and
        ``cos`` are ``cos`` and ``-sin`` there, zero elsewhere); ``None``: no gradient.
    n : int
        Number of box variables.
    """
    wide = (hi - lo) >= _TWO_PI
    slo, shi = np.sin(lo), np.sin(hi)
    clo, chi = np.cos(lo), np.cos(hi)
    s_min = np.minimum(slo, shi) - TRIG_SLACK
    s_max = np.maximum(slo, shi) + TRIG_SLACK
    c_min = np.minimum(clo, chi) - TRIG_SLACK
    c_max = np.maximum(clo, chi) + TRIG_SLACK
    s_max = np.where(wide | _contains(lo, hi, 0.5 * math.pi), 1.0, s_max)
    s_min = np.where(wide | _contains(lo, hi, -0.5 * math.pi), -1.0, s_min)
    c_max = np.where(wide | _contains(lo, hi, 0.0), 1.0, c_max)
    c_min = np.where(wide | _contains(lo, hi, math.pi), -1.0, c_min)
    s_min, s_max = np.maximum(s_min, -1.0), np.minimum(s_max, 1.0)
    c_min, c_max = np.maximum(c_min, -1.0), np.minimum(c_max, 1.0)
    if index is None:
        return Interval(s_min, s_max), Interval(c_min, c_max)
    B = lo.shape[0]
    ds_lo, ds_hi = np.zeros((B, n)), np.zeros((B, n))
    dc_lo, dc_hi = np.zeros((B, n)), np.zeros((B, n))
    ds_lo[:, index], ds_hi[:, index] = c_min, c_max  # d sin = cos
    dc_lo[:, index], dc_hi[:, index] = -s_max, -s_min  # d cos = -sin
    return Interval(s_min, s_max, ds_lo, ds_hi), Interval(c_min, c_max, dc_lo, dc_hi)


def mean_value_bounds(box: Interval, centre: Interval, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The natural enclosure of ``f`` on each box intersected with its mean-value form.

    Parameters
    ----------
    box : Interval
        ``f`` evaluated on the boxes, with its gradient enclosure (``dlo``, ``dhi``: ``(B, n)``).
    centre : Interval
        ``f`` evaluated at the boxes' centres ``c`` (degenerate input intervals).
    radius : (B, n) float array
        Half-widths of the boxes, rounded up, so that ``X_k - c_k`` lies in ``[-r_k, r_k]``.

    Returns
    -------
    lo, hi : (B,) float arrays
        ``f(X)`` lies in ``[lo, hi]`` on every box (outward-rounded; the mean-value sum gets a
        relative slack of 1e-14 for the rounding of its own terms).
    """
    if box.dlo is None or box.dhi is None:
        return box.lo, box.hi
    spread = np.sum(np.maximum(np.abs(box.dlo), np.abs(box.dhi)) * radius, axis=1)
    slack = 1e-14 * (spread + np.abs(centre.lo) + np.abs(centre.hi)) + 1e-300
    lo = np.maximum(box.lo, centre.lo - spread - slack)
    hi = np.minimum(box.hi, centre.hi + spread + slack)
    return lo, hi
