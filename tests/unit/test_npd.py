"""Tests of the task-space nP+D law, eq. (7) and its local form (46)
(:mod:`bilateral.model.controllers.npd`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.model.controllers.npd import npd_torque, npd_torque_numpy
from bilateral.model.robots.planar import PlanarChain
from bilateral.model.shaping import SHAPING_CODES

HYP = settings(max_examples=100, deadline=None, derandomize=True, database=None)


def _npd(M, C, G, J, zeta, zetad, qd, e, phi, kind, b, sigma):
    n, z = qd.size, e.size
    tau = np.full(n, np.nan)
    coord = np.full(z, np.nan)
    diss = npd_torque(M, C, G, J, zeta, zetad, qd, e, phi, SHAPING_CODES[kind], b, sigma, tau, coord)
    return tau, coord, diss


def test_local_two_link_torque_hand_computed():
    """Eq. (46), ``zeta_l = 0``: ``tau = G - J^T Phi atan(e) - Sigma qd``.

    Numbers: ``G = (3, 1)``, ``J = [[-0.5, -0.2], [0.4, 0.1]]``, ``Phi = diag(2, 2)``,
    ``e = (1, -1)`` so ``atan(e) = (pi/4, -pi/4)`` and ``Phi atan(e) = (pi/2, -pi/2)``;
    ``J^T Phi atan(e) = (-0.5 pi/2 - 0.4 pi/2, -0.2 pi/2 - 0.1 pi/2) = (-0.45 pi, -0.15 pi)``;
    ``Sigma = diag(1.86, 1.86)`` (0.93 phi_max, as in (46)), ``qd = (0.5, -1)`` so
    ``Sigma qd = (0.93, -1.86)``. Hence ``tau = (3 + 0.45 pi - 0.93, 1 + 0.15 pi + 1.86)
    = (2.07 + 0.45 pi, 2.86 + 0.15 pi)``. ``M`` and ``C`` do not enter since ``zeta = 0``.
    """
    M = np.array([[0.2, 0.05], [0.05, 0.04]])
    C = np.array([[0.01, -0.3], [0.2, 0.0]])
    G = np.array([3.0, 1.0])
    J = np.array([[-0.5, -0.2], [0.4, 0.1]])
    zero = np.zeros(2)
    qd = np.array([0.5, -1.0])
    e = np.array([1.0, -1.0])
    phi = np.array([2.0, 2.0])
    sigma = np.array([1.86, 1.86])
    tau, coord, diss = _npd(M, C, G, J, zero, zero, qd, e, phi, "atan", 1.0, sigma)
    np.testing.assert_allclose(tau, [2.07 + 0.45 * math.pi, 2.86 + 0.15 * math.pi], rtol=1e-14)
    np.testing.assert_allclose(coord, [math.pi / 2, -math.pi / 2], rtol=1e-15)
    assert diss == 0.0


def test_remote_torque_hand_computed_with_null_space_terms():
    """Eq. (7) with ``zeta != 0`` on a 2-joint, 1-D task (numbers chosen to be exact):
    ``zeta = (2, -1)``, ``zetad = (3, 1)``: ``M zetad = [[1, 0], [0, 2]] (3, 1) = (3, 2)``,
    ``C zeta = [[0, 1], [-1, 0]] (2, -1) = (-1, -2)``, so ``M zetad + C zeta = (2, 0)`` and the
    dissipation term ``max_i |.|`` is 2.
    ``G = (1, 1)``, ``J = [[1, -1]]``, ``Phi = 4``, tanh with ``b = 0.5`` and ``e = atanh(0.5)``:
    ``P = 0.25``, coord ``= 1``, ``J^T coord = (1, -1)``. ``Sigma = (1, 2)``, ``qd = (3, 0)``,
    ``phi = qd - zeta = (1, 1)``, ``Sigma phi = (1, 2)``.
    ``tau = (2 + 1 - 1 - 1, 0 + 1 + 1 - 2) = (1, 0)``.
    """
    M = np.array([[1.0, 0.0], [0.0, 2.0]])
    C = np.array([[0.0, 1.0], [-1.0, 0.0]])
    G = np.array([1.0, 1.0])
    J = np.array([[1.0, -1.0]])
    zeta = np.array([2.0, -1.0])
    zetad = np.array([3.0, 1.0])
    qd = np.array([3.0, 0.0])
    e = np.array([math.atanh(0.5)])
    tau, coord, diss = _npd(M, C, G, J, zeta, zetad, qd, e, np.array([4.0]), "tanh", 0.5, np.array([1.0, 2.0]))
    np.testing.assert_allclose(coord, [1.0], rtol=1e-15)
    np.testing.assert_allclose(tau, [1.0, 0.0], rtol=0, atol=1e-15)
    assert diss == 2.0


@st.composite
def npd_inputs(draw):
    n = draw(st.integers(1, 5))
    z = draw(st.integers(1, 3))
    f = st.floats(-5.0, 5.0)

    def arr(*shape):
        return np.array(draw(st.lists(f, min_size=math.prod(shape), max_size=math.prod(shape)))).reshape(shape)

    B = arr(n, n)
    M = B @ B.T + np.eye(n)
    return dict(M=M, C=arr(n, n), G=arr(n), J=arr(z, n), zeta=arr(n), zetad=arr(n), qd=arr(n), e=arr(z),
                phi=np.abs(arr(z)) + 0.1, kind=draw(st.sampled_from(sorted(SHAPING_CODES))),
                b=draw(st.floats(0.05, 1.0)), sigma=np.abs(arr(n)) + 0.1)


@pytest.mark.slow
@HYP
@given(args=npd_inputs())
def test_loop_and_numpy_versions_agree(args):
    tau, _, _ = _npd(**args)
    ref = npd_torque_numpy(**{("shaping" if k == "kind" else k): v for k, v in args.items()})
    scale = 1.0 + sum(float(np.abs(v).max()) ** 2 for k, v in args.items() if isinstance(v, np.ndarray))
    np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-14 * scale)  # only summation order differs


@pytest.mark.slow
@HYP
@given(args=npd_inputs())
def test_dissipation_is_max_abs_of_m_zetadot_plus_c_zeta(args):
    _, coord, diss = _npd(**args)
    ref = np.abs(args["M"] @ args["zetad"] + args["C"] @ args["zeta"]).max()
    assert diss == pytest.approx(ref, rel=1e-13, abs=1e-13)
    # coordination force Phi P(e), P = b atan or b tanh
    fn = {"atan": np.arctan, "tanh": np.tanh}[args["kind"]]
    np.testing.assert_allclose(coord, args["phi"] * args["b"] * fn(args["e"]), rtol=1e-15, atol=1e-300)


@HYP
@given(args=npd_inputs())
def test_torque_is_minus_theta_minus_coordination_minus_damping(args):
    """``tau = M zetad + C zeta + G - J^T Phi P(e) - Sigma (qd - zeta)``, term by term."""
    tau, coord, _ = _npd(**args)
    a = args
    ref = a["M"] @ a["zetad"] + a["C"] @ a["zeta"] + a["G"] - a["J"].T @ coord - a["sigma"] * (a["qd"] - a["zeta"])
    scale = 1.0 + sum(float(np.abs(v).max()) ** 2 for v in a.values() if isinstance(v, np.ndarray))
    np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-14 * scale)


def test_paper_local_controller_at_rest_compensates_gravity_and_coordinates():
    """At the paper's local initial pose ``q_l(0) = (2 pi/3, pi/2)`` at rest, with
    ``phi_max = 2.06`` (Section 6): ``tau_l = G_l - J_l^T phi atan(e_l)``; with ``e = 0``
    the controller is pure gravity compensation."""
    chain = PlanarChain((0.38, 0.38), (0.3, 0.3))
    q = np.array([2 * math.pi / 3, math.pi / 2])
    M, C, G, _X, J, _ = chain.terms(q, np.zeros(2))
    zero = np.zeros(2)
    phi = np.full(2, 2.06)
    sigma = 0.93 * phi
    tau, _, diss = _npd(M, C, G, J, zero, zero, zero, zero, phi, "atan", 1.0, sigma)
    np.testing.assert_array_equal(tau, G)
    assert diss == 0.0
    e = np.array([0.1, -0.05])
    tau, _coord, _ = _npd(M, C, G, J, zero, zero, zero, e, phi, "atan", 1.0, sigma)
    np.testing.assert_allclose(tau, G - J.T @ (phi * np.arctan(e)), rtol=1e-14)
    with pytest.raises(ValueError, match="shaping"):
        npd_torque_numpy(M, C, G, J, zero, zero, zero, e, phi, "sigmoid", 1.0, sigma)


def test_pd_law_is_eq_7_with_a_linear_proportional_term():
    # tau = G - J^T K_p e - Sigma qd for the local robot (zeta = 0), K_p = diag(3, 5)
    import numpy as np

    from bilateral.model.controllers.npd import npd_torque, npd_torque_numpy
    from bilateral.model.shaping import ALL_SHAPING_CODES

    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    C = np.zeros((2, 2))
    G = np.array([1.0, 0.5])
    J = np.array([[0.1, 0.2], [0.3, 0.4]])
    qd = np.array([0.2, -0.1])
    e = np.array([0.5, -2.0])
    kp = np.array([3.0, 5.0])
    sigma = np.array([1.5, 2.0])
    # J^T K_p e = [0.1*1.5 + 0.3*(-10), 0.2*1.5 + 0.4*(-10)] = [-2.85, -3.7]
    expected = G - np.array([-2.85, -3.7]) - sigma * qd  # = [1 + 2.85 - 0.3, 0.5 + 3.7 + 0.2] = [3.55, 4.4]
    tau = np.zeros(2)
    coord = np.zeros(2)
    npd_torque(M, C, G, J, np.zeros(2), np.zeros(2), qd, e, kp, ALL_SHAPING_CODES["linear"], 1.0, sigma, tau, coord)
    assert np.allclose(tau, [3.55, 4.4], atol=1e-14) and np.allclose(tau, expected)
    assert np.allclose(coord, kp * e)
    ref = npd_torque_numpy(M, C, G, J, np.zeros(2), np.zeros(2), qd, e, kp, "linear", 1.0, sigma)
    assert np.allclose(ref, tau, atol=1e-14)
