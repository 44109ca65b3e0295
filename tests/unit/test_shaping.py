"""Tests of the shaping functions ``P(e)`` of eq. (7) (:mod:`bilateral.model.shaping`).

Section 3 of the paper requires each ``p_j`` to be strictly increasing, bounded (by
``N_j = sup p_j``), odd, through the origin, with ``|p_j(e)| <= |e|``; for ``b atan`` it
states ``N_j = b pi / 2`` with ``0 < b <= 1``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from bilateral.model.shaping import SHAPING_CODES, shape, shape_integral, shape_value, shaping_bound

HYP = settings(max_examples=100, deadline=None, derandomize=True, database=None)
KINDS = sorted(SHAPING_CODES)  # ["atan", "tanh"]
amplitudes = st.floats(0.01, 1.0)
errors = st.floats(-1e3, 1e3)


@pytest.mark.parametrize("kind", KINDS)
@HYP
@given(b=st.floats(0.01, 2.0), e=errors)
def test_shape_value_is_b_atan_or_b_tanh(kind, b, e):
    ref = {"atan": math.atan, "tanh": math.tanh}[kind](e) * b
    assert shape_value(SHAPING_CODES[kind], b, e) == pytest.approx(ref, rel=1e-15, abs=1e-300)
    assert shape(kind, b, e) == pytest.approx(ref, rel=1e-15, abs=1e-300)


@pytest.mark.parametrize("kind", KINDS)
@HYP
@given(b=amplitudes, x=st.floats(-30.0, 30.0))
def test_shape_integral_matches_quadrature(kind, b, x):
    code = SHAPING_CODES[kind]
    ref, err = quad(lambda g: shape_value(code, b, g), 0.0, x, epsabs=1e-13, epsrel=1e-12)
    val = shape_integral(code, b, x)
    assert val == pytest.approx(ref, rel=1e-9, abs=1e-12 + 10 * err)
    assert val >= 0.0  # V3 of eq. (17) is non-negative
    assert shape_integral(code, b, -x) == pytest.approx(val, rel=1e-15, abs=1e-300)  # p odd => even


@pytest.mark.parametrize("kind", KINDS)
def test_shape_integral_closed_forms_and_large_arguments(kind):
    code = SHAPING_CODES[kind]
    b = 0.8
    assert shape_integral(code, b, 0.0) == 0.0
    if kind == "atan":
        # int_0^1 atan = pi/4 - ln(2)/2
        assert shape_integral(code, b, 1.0) == pytest.approx(b * (math.pi / 4 - math.log(2) / 2), rel=1e-15)
    else:
        # int_0^1 tanh = ln cosh 1
        assert shape_integral(code, b, 1.0) == pytest.approx(b * math.log(math.cosh(1.0)), rel=1e-15)
        # overflow-safe: ln cosh x ~ |x| - ln 2 for large |x| (cosh(1000) overflows)
        assert shape_integral(code, b, 1000.0) == pytest.approx(b * (1000.0 - math.log(2)), rel=1e-15)
    # large but representable arguments, well before x^2 overflows (|x| < 1.3e154)
    big = 1e150
    ref = {"atan": b * (big * math.pi / 2 - 1 - math.log(big)), "tanh": b * (big - math.log(2))}[kind]
    assert shape_integral(code, b, big) == pytest.approx(ref, rel=1e-15)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("x", [1e155, 1e200, 1e300])
def test_shape_integral_is_finite_and_non_negative_for_huge_arguments(kind, x):
    """Regression: x^2 overflows beyond |x| ~ 1.34e154; the atan branch once returned -inf
    there (inf only in the subtracted ``log1p(x^2) / 2``)."""
    b = 0.8
    code = SHAPING_CODES[kind]
    val = shape_integral(code, b, x)
    assert math.isfinite(val) and val > 0.0
    # asymptotics: x atan x - log x - ... ~ x pi/2, and log cosh x ~ x - log 2 (the log terms
    # are below one ulp of x pi / 2 here)
    assert val == pytest.approx(b * x * (math.pi / 2 if kind == "atan" else 1.0), rel=1e-15)
    assert shape_integral(code, b, -x) == val


@pytest.mark.parametrize("kind", KINDS)
@HYP
@given(b=amplitudes, e=errors)
def test_shape_is_odd_bounded_by_n_and_below_identity(kind, b, e):
    code = SHAPING_CODES[kind]
    p = shape_value(code, b, e)
    assert shape_value(code, b, -e) == -p
    assert abs(p) <= shaping_bound(kind, b)
    assert abs(p) <= abs(e)  # needs b <= 1: |atan e|, |tanh e| <= |e|
    assert p * e >= 0.0  # sector (first and third quadrants)


@pytest.mark.parametrize("kind", KINDS)
@HYP
@given(b=amplitudes, e1=st.floats(-5.0, 5.0), e2=st.floats(-5.0, 5.0))
def test_shape_is_strictly_increasing(kind, b, e1, e2):
    # strictness is only representable where the increment p' de exceeds an ulp: for tanh,
    # b sech^2(5) 1e-6 >= 1e-12 >> 1e-16 (tanh(19) already rounds to exactly 1.0)
    code = SHAPING_CODES[kind]
    lo, hi = sorted((e1, e2))
    if hi - lo > 1e-6:
        assert shape_value(code, b, lo) < shape_value(code, b, hi)


def test_shaping_bound_is_the_supremum():
    b = 0.7
    assert shaping_bound("atan", 1.0) == math.pi / 2  # Section 6: N_max = pi/2
    assert shaping_bound("atan", b) == pytest.approx(b * math.pi / 2, rel=1e-15)
    assert shaping_bound("tanh", b) == b
    # approached for large errors
    for kind in KINDS:
        big = shape(kind, b, np.array([1e8, -1e8]))
        np.testing.assert_allclose(np.abs(big), shaping_bound(kind, b), rtol=1e-8)
    with pytest.raises(ValueError, match="atan"):
        shaping_bound("sigmoid", 1.0)
    with pytest.raises(ValueError, match="tanh"):
        shape("sigmoid", 1.0, 0.5)


@pytest.mark.parametrize("code", [0, 1, 2], ids=["atan", "tanh", "linear"])
def test_shape_integral_of_an_array_is_the_scalar_one_elementwise(code):
    """The array form keeps the scalar formulas (overflow-safe branches included) and the
    shape of its argument; NumPy's elementwise functions may round a last bit differently
    (the tanh formula cancels near 0: there the agreement is absolute, a few 1e-16 b)."""
    b = 0.8
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.normal(0.0, 2.0, 5000), 10.0 ** rng.uniform(-8, 3, 2000),
                        [0.0, -0.0, 1.0, -1.0, 1.0 + 1e-15, 1e150, -1e155, 1e300, -1e300]])
    if code == 2:  # b x^2 / 2: overflows beyond 1.3e154, as the scalar form does
        x = x[np.abs(x) < 1e150]
    grid = x.reshape(-1, 1)
    vec = shape_integral(code, b, grid)
    assert isinstance(vec, np.ndarray) and vec.shape == grid.shape
    ref = np.array([shape_integral(code, b, float(v)) for v in x]).reshape(grid.shape)
    assert np.isfinite(vec).all() and (vec >= 0.0).all()
    np.testing.assert_allclose(vec, ref, rtol=1e-15, atol=4e-16 * b)
    assert isinstance(shape_integral(code, b, np.float64(0.5)), float)  # a scalar stays a float
    pair = shape_integral(code, b, [0.5, -0.5])  # a list is an array, and the integral even
    assert pair.shape == (2,) and pair[0] == pair[1]


WIDTHS = [0.01, 0.05, 0.3, 1.0, 4.0]  # m


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("width", WIDTHS)
def test_a_width_keeps_the_papers_properties_and_scales_the_bound(kind, width):
    # p_w(e) = w p_1(e / w): odd, strictly increasing, |p(e)| <= |e|, slope b at 0, sup = b w N_1
    b, code = 0.7, SHAPING_CODES[kind]
    e = np.concatenate([-np.geomspace(1e-6, 1e3, 400)[::-1], [0.0], np.geomspace(1e-6, 1e3, 400)])
    p = shape(kind, b, e, width)
    assert np.array_equal(p, -shape(kind, b, -e, width))
    assert np.all(np.diff(p) >= 0) and np.all(np.diff(p[np.abs(e) < 5 * width]) > 0)  # (tanh rounds to N beyond)
    assert np.all(np.abs(p) <= np.abs(e) * (1 + 1e-15))
    assert shape_value(code, b, 1e-9 * width, width) == pytest.approx(b * 1e-9 * width, rel=1e-12)
    n = shaping_bound(kind, b, width)
    assert n == pytest.approx(width * shaping_bound(kind, b), rel=1e-15)
    assert np.all(np.abs(p) <= n) and shape_value(code, b, 1e6 * width, width) == pytest.approx(n, rel=1e-5)
    # concave for e > 0: the slope falls
    pos = p[e > 0]
    assert np.all(np.diff(pos) / np.diff(e[e > 0]) <= b * (1 + 1e-9))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("width", WIDTHS)
def test_the_integral_of_a_width_is_its_quadrature(kind, width):
    code = SHAPING_CODES[kind]
    for x in (-3.0 * width, 0.2 * width, 7.0 * width, 0.9):
        ref, _ = quad(lambda g: shape_value(code, 0.8, g, width), 0.0, x, epsabs=1e-15, epsrel=1e-12)
        assert shape_integral(code, 0.8, x, width) == pytest.approx(ref, rel=1e-9, abs=1e-15)
    xs = np.array([-2.0, 0.01, 0.5, 30.0]) * width
    assert np.allclose(shape_integral(code, 0.8, xs, width), [shape_integral(code, 0.8, float(x), width) for x in xs],
                       rtol=1e-14, atol=0)


def test_the_linear_shaping_does_not_depend_on_the_width():
    for w in WIDTHS:
        assert shape_value(2, 0.6, 0.37, w) == pytest.approx(0.6 * 0.37, rel=1e-15)
        assert shape_integral(2, 0.6, 0.37, w) == pytest.approx(0.5 * 0.6 * 0.37**2, rel=1e-15)
