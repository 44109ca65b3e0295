"""Bounded shaping functions ``P(e)`` of the nP+D law, eq. (7).

Each ``p_j`` is strictly increasing, odd, bounded by ``N_j``, with ``|p_j(e)| <= |e|``
(the paper's requirements, Section 3). Registered by name:

* ``"atan"``: ``p(e) = b atan(e)``, ``N = b pi / 2``, ``0 < b <= 1``;
* ``"tanh"``: ``p(e) = b tanh(e)``, ``N = b``, ``0 < b <= 1``.

Plain Python and NumPy, for the tests, the reference loop and analysis (:func:`shape` and
:func:`shape_integral` take arrays); the simulation's per-step versions are the compiled
core's (``src/core/law/shaping.hpp``).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ALL_SHAPING_CODES", "LINEAR", "SHAPING_CODES", "shape", "shape_integral", "shape_value", "shaping_bound"]

SHAPING_CODES = {"atan": 0, "tanh": 1}
# the classical P+D law is eq. (7) with a linear P(e) = b e (unbounded: N = inf)
LINEAR = "linear"
ALL_SHAPING_CODES = {**SHAPING_CODES, LINEAR: 2}


def shape_value(code: int, b: float, e: float) -> float:
    """``p(e)`` for shaping ``code`` (0 atan, 1 tanh, 2 linear) and amplitude ``b``; ``e`` in m."""
    if code == 0:
        return b * math.atan(e)
    if code == 2:
        return b * e
    return b * math.tanh(e)


def shape_integral(code: int, b: float, x):
    """``int_0^x p(gamma) d gamma`` (the integrand of V3, eq. (17)), non-negative [m^2].

    Parameters
    ----------
    code : int
        0 atan, 1 tanh, 2 linear (:data:`ALL_SHAPING_CODES`).
    b : float
        Amplitude of the shaping function.
    x : float or array_like
        Upper limit(s) of the integral [m].

    Returns
    -------
    float or numpy.ndarray
        A float for a scalar ``x``, else an array of ``x``'s shape, elementwise. The formulas
        are overflow-safe for any finite ``x`` (``1/2 log(1 + x^2)`` as
        ``log|x| + 1/2 log1p(1/x^2)`` for ``|x| > 1``, ``log cosh`` through ``exp(-2|x|)``);
        an array gets the same formulas through NumPy's elementwise functions, which may round
        the last bit differently from the C library's: the two agree to ``1e-15`` relative
        (atan) and to a few ``1e-16 b`` absolute (tanh, whose formula cancels near 0).
    """
    if np.ndim(x) == 0:
        return _shape_integral_scalar(code, b, float(x))
    x = np.asarray(x, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):  # inf and nan where the scalar form gives them
        if code == 2:
            return 0.5 * b * x * x
        ax = np.abs(x)
        if code == 0:
            out = np.empty_like(ax)
            big = ax > 1.0
            a, xs = ax[big], x[~big]
            out[big] = b * (a * np.arctan(a) - np.log(a) - 0.5 * np.log1p(1.0 / (a * a)))
            out[~big] = b * (xs * np.arctan(xs) - 0.5 * np.log1p(xs * xs))
            return out
        return b * (ax + np.log1p(np.exp(-2.0 * ax)) - math.log(2.0))


def _shape_integral_scalar(code: int, b: float, x: float) -> float:
    """:func:`shape_integral` of one ``x`` [m]."""
    if code == 0:
        ax = abs(x)
        if ax > 1.0:
            # 1/2 log(1 + x^2) = log|x| + 1/2 log1p(1/x^2): no overflow for huge x
            return b * (ax * math.atan(ax) - math.log(ax) - 0.5 * math.log1p(1.0 / (ax * ax)))
        return b * (x * math.atan(x) - 0.5 * math.log1p(x * x))
    if code == 2:
        return 0.5 * b * x * x
    ax = abs(x)
    # log cosh, overflow-safe
    return b * (ax + math.log1p(math.exp(-2.0 * ax)) - math.log(2.0))


def shaping_bound(kind: str, b: float) -> float:
    """``N = sup_e p(e)`` [m] for the named shaping function."""
    if kind == "atan":
        return b * math.pi / 2.0
    if kind == "tanh":
        return b
    if kind == LINEAR:
        return math.inf
    raise ValueError(f"shaping {kind!r}: expected one of {sorted(SHAPING_CODES)}")


def shape(kind: str, b, e) -> np.ndarray:
    """Vectorised ``P(e)``: ``b * atan(e)`` or ``b * tanh(e)``."""
    e = np.asarray(e, dtype=float)
    if kind == "atan":
        return b * np.arctan(e)
    if kind == "tanh":
        return b * np.tanh(e)
    if kind == LINEAR:
        return b * e
    raise ValueError(f"shaping {kind!r}: expected one of {sorted(SHAPING_CODES)}")
