"""Bounded shaping functions ``P(e)`` of the nP+D law, eq. (7).

Each ``p_j`` is strictly increasing, odd, bounded by ``N_j``, with ``|p_j(e)| <= |e|``
(the paper's requirements, Section 3). Registered by name:

* ``"atan"``: ``p(e) = b w atan(e / w)``, ``N = b w pi / 2``, ``0 < b <= 1``;
* ``"tanh"``: ``p(e) = b w tanh(e / w)``, ``N = b w``, ``0 < b <= 1``.

The width ``w`` [m] (``controller.width``, default 1 m: the paper's ``b atan(e)`` with ``e`` in
metres) is the error at which the coupling bends from the spring ``phi b e`` to its bound ``phi
N``. ``p_w(e) = w p_1(e / w)`` keeps every property above for each ``w > 0``, and the paper's lemmas
on ``p`` (A.1-A.3) hold for ``p_w`` by the change of variable ``e -> e / w``
(``docs/shaping-width.md``): a smaller width gives a stiffer coupling at the same force bound.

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


def shape_value(code: int, b: float, e: float, width: float = 1.0) -> float:
    """``p(e)`` [m] for shaping ``code`` (0 atan, 1 tanh, 2 linear), amplitude ``b`` and width
    ``width`` [m]; ``e`` in m."""
    if width != 1.0:
        return width * _unit_shape_value(code, b, e / width)
    return _unit_shape_value(code, b, e)


def _unit_shape_value(code: int, b: float, e: float) -> float:
    """:func:`shape_value` of width 1 m."""
    if code == 0:
        return b * math.atan(e)
    if code == 2:
        return b * e
    return b * math.tanh(e)


def shape_integral(code: int, b: float, x, width: float = 1.0):
    """``int_0^x p(gamma) d gamma`` (the integrand of V3, eq. (17)), non-negative [m^2]: for a
    width ``w`` [m], ``w^2`` times the integral of width 1 m at ``x / w``.

    Parameters
    ----------
    code : int
        0 atan, 1 tanh, 2 linear (:data:`ALL_SHAPING_CODES`).
    b : float
        Amplitude of the shaping function.
    x : float or array_like
        Upper limit(s) of the integral [m].
    width : float
        The shaping's width ``w`` [m] (module docstring).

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
    if width != 1.0:
        return width * width * shape_integral(code, b, np.asarray(x, dtype=float) / width if np.ndim(x) else
                                              float(x) / width)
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


def shaping_bound(kind: str, b: float, width: float = 1.0) -> float:
    """``N = sup_e p(e)`` [m] for the named shaping function of amplitude ``b`` and width
    ``width`` [m]."""
    if kind == "atan":
        return b * width * math.pi / 2.0
    if kind == "tanh":
        return b * width
    if kind == LINEAR:
        return math.inf
    raise ValueError(f"shaping {kind!r}: expected one of {sorted(SHAPING_CODES)}")


def shape(kind: str, b, e, width: float = 1.0) -> np.ndarray:
    """Vectorised ``P(e)`` [m]: ``b w atan(e / w)`` or ``b w tanh(e / w)`` (``w = width`` [m])."""
    e = np.asarray(e, dtype=float)
    if kind == "atan":
        return b * width * np.arctan(e / width)
    if kind == "tanh":
        return b * width * np.tanh(e / width)
    if kind == LINEAR:
        return b * e
    raise ValueError(f"shaping {kind!r}: expected one of {sorted(SHAPING_CODES)}")
