"""Tests of operator force profiles and the wall environment (:mod:`bilateral.model.forces`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.model.forces import (
    ConstantForce,
    HannPulse,
    PiecewiseLinearForce,
    SumForce,
    Wall,
    encode_axis,
    force_value,
    wall_force,
)

HYP = settings(max_examples=100, deadline=None, derandomize=True, database=None)
T_GRID = np.linspace(-2.0, 12.0, 1401)


def _values(profile, t):
    enc = encode_axis(profile)
    return np.array([force_value(enc, float(x)) for x in np.atleast_1d(t)])


def _hann(amplitude, start, width, t):
    t = np.asarray(t, dtype=float)
    inside = (t >= start) & (t <= start + width)
    return np.where(inside, amplitude * np.sin(np.pi * (t - start) / width) ** 2, 0.0)


# ------------------------------------------------------------------ profiles
@HYP
@given(value=st.floats(-50.0, 50.0))
def test_constant_force_is_its_value_everywhere(value):
    np.testing.assert_array_equal(_values(ConstantForce(value), T_GRID[::20]), value)
    assert ConstantForce(value).breakpoints() == []


@pytest.mark.slow
@HYP
@given(amplitude=st.floats(-20.0, 20.0), start=st.floats(-1.0, 5.0), width=st.floats(0.1, 5.0))
def test_hann_pulse_is_sine_squared_inside_and_zero_outside(amplitude, start, width):
    p = HannPulse(amplitude, start, width)
    np.testing.assert_allclose(_values(p, T_GRID), _hann(amplitude, start, width, T_GRID), rtol=0,
                               atol=1e-14 * max(1.0, abs(amplitude)))
    assert _values(p, start + width / 2)[0] == pytest.approx(amplitude, rel=1e-14)  # peak at mid-pulse
    assert p.breakpoints() == [start, start + width]


@HYP
@given(amplitude=st.floats(-20.0, 20.0), start=st.floats(-1.0, 5.0), width=st.floats(0.1, 5.0))
def test_hann_pulse_is_continuous_at_both_ends(amplitude, start, width):
    p = HannPulse(amplitude, start, width)
    eps = 1e-9 * width
    # sin^2 vanishes quadratically at the ends: |F(end +- eps)| <= |A| (pi eps / width)^2
    lim = abs(amplitude) * (math.pi * eps / width) ** 2 + 1e-15 * abs(amplitude)
    for edge in (start, start + width):
        vals = _values(p, [edge - eps, edge, edge + eps])
        assert np.all(np.abs(vals) <= lim)


@pytest.mark.parametrize(("t", "expected"), [
    (-5.0, 2.0), (0.0, 2.0), (0.5, 1.0), (1.0, 0.0), (2.0, -3.0), (2.5, -3.0), (3.0, -3.0), (100.0, -3.0),
])
def test_piecewise_linear_force_interpolates_and_holds_outside(t, expected):
    p = PiecewiseLinearForce(((0.0, 2.0), (1.0, 0.0), (2.0, -3.0), (3.0, -3.0)))
    assert _values(p, t)[0] == pytest.approx(expected, abs=1e-15)
    assert p.breakpoints() == [0.0, 1.0, 2.0, 3.0]


@HYP
@given(c=st.floats(-10, 10), amplitude=st.floats(-10, 10), start=st.floats(0, 5), width=st.floats(0.1, 3),
       f0=st.floats(-5, 5), f1=st.floats(-5, 5))
@pytest.mark.slow
def test_sum_force_is_the_sum_of_its_terms(c, amplitude, start, width, f0, f1):
    terms = (ConstantForce(c), HannPulse(amplitude, start, width), PiecewiseLinearForce(((1.0, f0), (4.0, f1))))
    total = SumForce(terms_=terms)
    ref = sum(_values(term, T_GRID) for term in terms)
    np.testing.assert_allclose(_values(total, T_GRID), ref, rtol=0, atol=1e-13)
    assert total.breakpoints() == sorted({start, start + width, 1.0, 4.0})
    # encoding: count, then (kind, n_params, params...) per term
    enc = encode_axis(total)
    assert enc[0] == 3 and enc.size == 1 + (2 + 1) + (2 + 3) + (2 + 5)


def test_nested_sum_flattens():
    inner = SumForce(terms_=(ConstantForce(1.0), ConstantForce(2.0)))
    outer = SumForce(terms_=(inner, HannPulse(4.0, 0.0, 2.0)))
    assert encode_axis(outer)[0] == 3
    assert _values(outer, 1.0)[0] == pytest.approx(7.0, rel=1e-15)
    assert _values(outer, 3.0)[0] == 3.0


# ------------------------------------------------------------------ wall
def _wall(params, X, Xd):
    F = np.full(len(X), np.nan)
    delta = wall_force(params, np.asarray(X, dtype=float), np.asarray(Xd, dtype=float), F)
    return delta, F


walls = st.builds(
    Wall,
    position=st.floats(-1.0, 1.0),
    normal=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)).filter(lambda n: math.hypot(*n) > 0.1),
    stiffness=st.floats(10.0, 1e4),
    damping=st.floats(0.0, 100.0),
)
points = st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)).map(np.array)


@HYP
@given(wall=walls)
def test_wall_encoding_normalises_the_normal(wall):
    params = wall.encode()
    assert params.shape == (5,)
    assert math.hypot(params[1], params[2]) == pytest.approx(1.0, rel=1e-15)
    np.testing.assert_allclose(params[1:3] * math.hypot(*wall.normal), wall.normal, rtol=1e-14)
    assert (params[0], params[3], params[4]) == (wall.position, wall.stiffness, wall.damping)


@HYP
@given(wall=walls, X=points, Xd=points)
def test_wall_force_is_unilateral_spring_damper_along_the_normal(wall, X, Xd):
    params = wall.encode()
    n = params[1:3]
    delta, F = _wall(params, X, Xd)
    assert delta == pytest.approx(wall.position - n @ X, rel=1e-14, abs=1e-15)
    # always along the normal (never tangential), never pulling
    assert abs(F[0] * n[1] - F[1] * n[0]) <= 1e-12 * max(1.0, np.abs(F).max())
    assert F @ n >= 0.0
    if delta <= 0.0:
        np.testing.assert_array_equal(F, 0.0)  # outside: no force, whatever the velocity
    else:
        expected = max(0.0, wall.stiffness * delta - wall.damping * (n @ Xd))
        assert F @ n == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_wall_force_hand_computed_values():
    # horizontal floor y = 0 seen from above: normal +Y, inside below (y < 0)
    params = Wall(position=0.0, normal=(0.0, 2.0), stiffness=1000.0, damping=10.0).encode()
    # 1 cm inside, at rest: 1000 * 0.01 = 10 N upward
    delta, F = _wall(params, [0.3, -0.01], [0.0, 0.0])
    assert delta == pytest.approx(0.01, rel=1e-15)
    np.testing.assert_allclose(F, [0.0, 10.0], rtol=1e-14)
    # moving further in at 0.2 m/s: 10 - 10 * (-0.2) = 12 N
    np.testing.assert_allclose(_wall(params, [0.3, -0.01], [5.0, -0.2])[1], [0.0, 12.0], rtol=1e-14)
    # leaving fast at 2 m/s: 10 - 10 * 2 < 0 -> clipped to 0 (the wall does not pull)
    np.testing.assert_array_equal(_wall(params, [0.3, -0.01], [0.0, 2.0])[1], [0.0, 0.0])
    # outside, approaching fast: no damping force outside the wall
    delta, F = _wall(params, [0.3, 0.05], [0.0, -3.0])
    assert delta == pytest.approx(-0.05, rel=1e-15)
    np.testing.assert_array_equal(F, [0.0, 0.0])
    # slanted wall, normal (1, 1)/sqrt(2), plane at 0.5: X = (0.2, 0.2) is 0.5 - 0.4/sqrt(2) inside
    params = Wall(position=0.5, normal=(1.0, 1.0), stiffness=200.0).encode()
    delta, F = _wall(params, [0.2, 0.2], [0.0, 0.0])
    assert delta == pytest.approx(0.5 - 0.4 / math.sqrt(2), rel=1e-14)
    np.testing.assert_allclose(F, 200.0 * delta / math.sqrt(2) * np.ones(2), rtol=1e-14)
