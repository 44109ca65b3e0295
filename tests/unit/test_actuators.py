"""Tests of the actuator saturation ``S(tau)`` of eq. (2) (:mod:`bilateral.model.actuators`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.model.actuators import saturate, saturate_into

HYP = settings(max_examples=100, deadline=None, derandomize=True, database=None)


@st.composite
def torques_and_limits(draw):
    n = draw(st.integers(1, 6))
    tau = np.array(draw(st.lists(st.floats(-100.0, 100.0), min_size=n, max_size=n)))
    limit = np.array(draw(st.lists(st.floats(0.01, 50.0), min_size=n, max_size=n)))
    return tau, limit


@pytest.mark.slow
@HYP
@given(args=torques_and_limits())
def test_saturate_is_eq2_clip_per_joint(args):
    tau, limit = args
    out = saturate(tau, limit)
    # eq. (2): B if tau > B, tau if |tau| <= B, -B if tau < -B
    expected = np.where(tau > limit, limit, np.where(tau < -limit, -limit, tau))
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(out, np.clip(tau, -limit, limit))
    assert np.all(np.abs(out) <= limit)
    np.testing.assert_array_equal(saturate(out, limit), out)  # idempotent
    np.testing.assert_array_equal(saturate(-tau, limit), -out)  # odd


@HYP
@given(args=torques_and_limits(), scalar=st.floats(0.01, 50.0))
def test_saturate_broadcasts_a_scalar_limit_to_every_joint(args, scalar):
    tau, _ = args
    np.testing.assert_array_equal(saturate(tau, scalar), saturate(tau, np.full(tau.size, scalar)))


@pytest.mark.parametrize("u", [-3.0, -1.005, -1.0, -0.995, -0.5, 0.0, 0.5, 0.995, 1.0, 1.005, 3.0])
def test_saturate_is_identity_inside_and_the_level_outside_near_the_limit(u):
    limit = np.array([0.5, 7.0, 20.0])
    tau = u * limit
    expected = tau if abs(u) <= 1.0 else np.sign(u) * limit
    np.testing.assert_array_equal(saturate(tau, limit), expected)
    out = np.empty(3)
    saturate_into(tau, limit, out)
    np.testing.assert_array_equal(out, expected)


def test_saturate_paper_level_20_nm():
    """Section 6: every actuator saturates at +-20 N m."""
    out = saturate([25.0, -30.0, 19.5, -20.0, 0.0], 20.0)
    np.testing.assert_array_equal(out, [20.0, -20.0, 19.5, -20.0, 0.0])


def test_saturate_does_not_modify_its_input():
    tau = np.array([5.0, -5.0])
    saturate(tau, 1.0)
    np.testing.assert_array_equal(tau, [5.0, -5.0])


@pytest.mark.parametrize("limit", [0.0, -1.0, [1.0, 0.0], [2.0, -3.0]])
def test_saturate_rejects_non_positive_limits(limit):
    with pytest.raises(ValueError, match="torque_limit must be > 0"):
        saturate([1.0, 2.0], limit)


@HYP
@given(args=torques_and_limits())
def test_saturate_into_writes_the_clip_and_may_alias_its_input(args):
    tau, limit = args
    out = np.full_like(tau, np.nan)
    saturate_into(tau, limit, out)
    np.testing.assert_array_equal(out, np.clip(tau, -limit, limit))
    inplace = tau.copy()
    saturate_into(inplace, limit, inplace)
    np.testing.assert_array_equal(inplace, out)
