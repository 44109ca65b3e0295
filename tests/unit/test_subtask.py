"""Tests of the null-space sub-task (:mod:`bilateral.model.subtask`): eqs. (5) and (45) and the
sub-task cost of the paper's Section 6 (``f = 0.005 (q1 - 2 q2 + q3)^2``).

Gradients, Hessians and time derivatives are checked against central finite differences of
independently computed quantities; projector identities against their definitions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bilateral.model.robots.planar import PlanarChain
from bilateral.model.subtask import (
    SUBTASK_CODES,
    cost_gradient_hessian,
    null_space_terms,
    quadratic_cost_matrices,
    small_inverse,
)

HYP = settings(max_examples=50, deadline=None, derandomize=True, database=None)
CODE_QUADRATIC = SUBTASK_CODES["quadratic"]
CODE_MANIP = SUBTASK_CODES["manipulability"]
PAPER_V = np.array([1.0, -2.0, 1.0])
PAPER_Q = 0.01 * np.outer(PAPER_V, PAPER_V)  # Section 6: f = 0.005 (q1 - 2 q2 + q3)^2
PAPER_Q_R0 = np.array([math.pi / 6, math.pi / 6, -math.pi / 6])  # Section 6 initial pose


def _vec(n, lo, hi):
    return st.lists(st.floats(lo, hi), min_size=n, max_size=n).map(np.array)


@st.composite
def chain_and_pose(draw, m, min_manip=0.1):
    """An ``m``-link chain and a pose whose manipulability ``sqrt(det J J^T)`` exceeds
    ``min_manip (sum L)^2`` (well away from singularities), with a rate and acceleration."""
    lengths = draw(st.lists(st.floats(0.2, 1.0), min_size=m, max_size=m))
    chain = PlanarChain(tuple(lengths), (0.3,) * m, 9.81, draw(st.sampled_from(["planar", "planar-rods"])))
    q = draw(_vec(m, -math.pi, math.pi))
    J = chain.terms(q, np.zeros(m))[4]
    assume(math.sqrt(max(np.linalg.det(J @ J.T), 0.0)) > min_manip * sum(lengths) ** 2)
    return chain, q, draw(_vec(m, -2.0, 2.0)), draw(_vec(m, -2.0, 2.0))


def _cost(code, chain, q, Q=None, c=None, gain=1.0):
    m = q.size
    Q = np.zeros((m, m)) if Q is None else np.asarray(Q, dtype=float)
    c = np.zeros(m) if c is None else np.asarray(c, dtype=float)
    J = chain.terms(q, np.zeros(m))[4]
    grad = np.empty(m)
    hess = np.empty((m, m))
    f = cost_gradient_hessian(code, Q, c, gain, chain.geometry, np.ascontiguousarray(q), J, grad, hess)
    return f, grad, hess


def _manipulability(chain, q, gain=1.0):
    """Independent ``f = -gain sqrt(det(J J^T))`` from the chain's Jacobian (numpy det)."""
    J = chain.terms(q, np.zeros(q.size))[4]
    return -gain * math.sqrt(np.linalg.det(J @ J.T))


def _fd_grad(fun, q, h):
    out = []
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = h
        out.append((np.asarray(fun(q + e)) - np.asarray(fun(q - e))) / (2 * h))
    return np.stack(out, axis=-1)


def _nst(J, Jdot, psi, psid, qd):
    z, m = J.shape
    out = {
        "N": np.full((m, m), np.nan), "Nd": np.full((m, m), np.nan), "zeta": np.full(m, np.nan),
        "zetad": np.full(m, np.nan), "ste": np.full(m, np.nan),
    }
    det = null_space_terms(J, Jdot, psi, psid, qd, np.empty((z, z)), np.empty((z, z)), np.empty((m, z)),
                           np.empty((m, z)), out["N"], out["Nd"], out["zeta"], out["zetad"], out["ste"])
    out["det"] = det
    return out


# ------------------------------------------------------------------- small_inverse
@HYP
@given(z=st.integers(1, 5), data=st.data())
def test_small_inverse_inverts_and_returns_determinant(z, data):
    A = data.draw(_vec(z * z, -2.0, 2.0)).reshape(z, z) + 3.0 * np.eye(z)  # diagonally dominant
    out = np.empty((z, z))
    det = small_inverse(A, out)
    np.testing.assert_allclose(A @ out, np.eye(z), rtol=0, atol=1e-12)
    assert det == pytest.approx(np.linalg.det(A), rel=1e-12)


def test_small_inverse_flags_singular_matrices_with_zero_determinant():
    out = np.empty((2, 2))
    assert small_inverse(np.array([[1.0, 2.0], [2.0, 4.0]]), out) == 0.0
    out3 = np.empty((3, 3))
    assert small_inverse(np.zeros((3, 3)), out3) == 0.0
    # a pivot swap flips the sign of the determinant
    assert small_inverse(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]), out3) == -2.0


# ------------------------------------------------------------------- quadratic cost
@HYP
@given(m=st.integers(2, 5), data=st.data())
def test_quadratic_cost_gradient_and_hessian_match_finite_differences(m, data):
    B = data.draw(_vec(m * m, -1.0, 1.0)).reshape(m, m)
    Q = B + B.T  # the scenario loader only admits symmetric Q
    c = data.draw(_vec(m, -1.0, 1.0))
    q = data.draw(_vec(m, -math.pi, math.pi))
    chain = PlanarChain((0.5,) * m, (0.3,) * m)
    f, grad, hess = _cost(CODE_QUADRATIC, chain, q, Q, c)
    assert f == pytest.approx(0.5 * q @ Q @ q + c @ q, rel=1e-12, abs=1e-14)
    # f is quadratic: central differences are exact up to round-off eps |f| / h ~ 1e-11
    fd = _fd_grad(lambda x: _cost(CODE_QUADRATIC, chain, x, Q, c)[0], q, 1e-5)
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(hess, Q)


def test_paper_cost_gives_paper_psi_at_initial_pose():
    """Section 6: ``Psi_r = -0.01 (q1 - 2 q2 + q3) [1, -2, 1]^T`` is ``-grad f`` of
    ``f = 0.005 (q3 - 2 q2 + q1)^2``. At ``q_r(0) = (pi/6, pi/6, -pi/6)``:
    ``q1 - 2 q2 + q3 = -pi/3``, so ``Psi = 0.01 pi/3 [1, -2, 1]`` and ``f = 0.005 pi^2 / 9``."""
    chain = PlanarChain((0.38,) * 3, (0.3,) * 3)
    f, grad, hess = _cost(CODE_QUADRATIC, chain, PAPER_Q_R0, PAPER_Q, np.zeros(3))
    np.testing.assert_allclose(-grad, 0.01 * math.pi / 3 * PAPER_V, rtol=1e-14)
    assert f == pytest.approx(0.005 * math.pi**2 / 9, rel=1e-14)
    np.testing.assert_array_equal(hess, PAPER_Q)


@HYP
@given(q=_vec(3, -math.pi, math.pi))
def test_paper_cost_psi_formula_holds_everywhere(q):
    chain = PlanarChain((0.38,) * 3, (0.3,) * 3)
    f, grad, _ = _cost(CODE_QUADRATIC, chain, q, PAPER_Q, np.zeros(3))
    s = q[0] - 2 * q[1] + q[2]
    np.testing.assert_allclose(-grad, -0.01 * s * PAPER_V, rtol=1e-13, atol=1e-16)
    assert f == pytest.approx(0.005 * s * s, rel=1e-13, abs=1e-18)


def test_quadratic_cost_matrices_for_each_quadratic_family_kind():
    Q = [[2.0, 1.0], [1.0, 3.0]]
    Qa, ca = quadratic_cost_matrices("quadratic", 2, {"Q": Q, "c": [0.5, -1.0]})
    np.testing.assert_array_equal(Qa, Q)
    np.testing.assert_array_equal(ca, [0.5, -1.0])
    Qd, cd = quadratic_cost_matrices("quadratic", 3, {})
    np.testing.assert_array_equal(Qd, np.zeros((3, 3)))
    np.testing.assert_array_equal(cd, np.zeros(3))
    Qn, cn = quadratic_cost_matrices("none", 3, {})
    assert not Qn.any() and not cn.any()
    # joint centering: f = 1/2 sum w (q - center)^2, so grad = w (q - center)
    w = np.array([1.0, 2.0, 0.5])
    center = np.array([0.1, -0.2, 0.3])
    Qj, cj = quadratic_cost_matrices("joint-centering", 3, {"weight": w, "center": center})
    q = np.array([0.7, 0.4, -1.0])
    np.testing.assert_allclose(Qj @ q + cj, w * (q - center), rtol=1e-15)
    Qs, cs = quadratic_cost_matrices("joint-centering", 3, {"weight": 2.0})  # scalars broadcast
    np.testing.assert_array_equal(Qs, 2.0 * np.eye(3))
    np.testing.assert_array_equal(cs, np.zeros(3))
    with pytest.raises(ValueError, match="manipulability"):
        quadratic_cost_matrices("manipulability", 3, {})


# ------------------------------------------------------------ manipulability cost
@pytest.mark.slow
@pytest.mark.parametrize("m", [3, 4])
@HYP
@given(data=st.data())
def test_manipulability_gradient_matches_finite_differences_of_f(m, data):
    chain, q, _, _ = data.draw(chain_and_pose(m))
    gain = 0.7
    f, grad, _ = _cost(CODE_MANIP, chain, q, gain=gain)
    assert f == pytest.approx(_manipulability(chain, q, gain), rel=1e-12)
    fd = _fd_grad(lambda x: _manipulability(chain, x, gain), q, 1e-6)
    # |f| <= (sum L)^2 <= 16; round-off eps |f| / h ~ 1e-9
    np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))


@pytest.mark.slow
@pytest.mark.parametrize("m", [3, 4])
@HYP
@given(data=st.data())
def test_manipulability_hessian_matches_finite_differences_of_gradient(m, data):
    chain, q, _, _ = data.draw(chain_and_pose(m))
    gain = 0.7
    _, _, hess = _cost(CODE_MANIP, chain, q, gain=gain)
    np.testing.assert_array_equal(hess, hess.T)
    fd = _fd_grad(lambda x: _cost(CODE_MANIP, chain, x, gain=gain)[1], q, 1e-6)
    np.testing.assert_allclose(hess, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))


def test_manipulability_cost_is_flat_zero_at_a_singularity():
    chain = PlanarChain((0.38,) * 3, (0.3,) * 3)
    f, grad, hess = _cost(CODE_MANIP, chain, np.zeros(3))  # stretched: det(J J^T) = 0 exactly
    assert f == 0.0
    assert not grad.any() and not hess.any()


# -------------------------------------------------------------- null-space terms
def _terms_along(chain, code, Q, q0, qd0, acc, t):
    """``zeta`` etc. at time ``t`` of ``q(t) = q0 + qd0 t + acc t^2 / 2``."""
    q = q0 + qd0 * t + 0.5 * acc * t * t
    qd = qd0 + acc * t
    _, _, _, _, J, Jdot = chain.terms(q, qd)
    _, grad, hess = _cost(code, chain, q, Q=Q)
    psi = -grad
    psid = -hess @ qd
    return _nst(J, Jdot, psi, psid, qd), J, psi, qd


@pytest.mark.slow
@pytest.mark.parametrize("m", [3, 4])
@HYP
@given(data=st.data())
def test_projector_is_symmetric_idempotent_and_annihilated_by_j(m, data):
    chain, q, qd, _ = data.draw(chain_and_pose(m))
    Q = np.eye(m) * 0.3
    out, J, _psi, _ = _terms_along(chain, CODE_QUADRATIC, Q, q, qd, np.zeros(m), 0.0)
    N = out["N"]
    assert out["det"] == pytest.approx(np.linalg.det(J @ J.T), rel=1e-12)
    np.testing.assert_allclose(N, N.T, rtol=0, atol=1e-13)
    np.testing.assert_allclose(N @ N, N, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J @ N, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(N, np.eye(m) - np.linalg.pinv(J) @ J, rtol=0, atol=1e-12)
    assert np.trace(N) == pytest.approx(m - 2, abs=1e-12)  # rank m - z: the null space of J


@pytest.mark.slow
@pytest.mark.parametrize("code", [CODE_QUADRATIC, CODE_MANIP], ids=["quadratic", "manipulability"])
@pytest.mark.parametrize("m", [3, 4])
@HYP
@given(data=st.data())
def test_zeta_is_projected_psi_in_null_space_and_ste_is_eq45(m, code, data):
    chain, q, qd, _ = data.draw(chain_and_pose(m))
    Q = PAPER_Q if m == 3 else 0.01 * np.outer([1.0, -2.0, 2.0, -1.0], [1.0, -2.0, 2.0, -1.0])
    out, J, psi, _ = _terms_along(chain, code, Q, q, qd, np.zeros(m), 0.0)
    scale = max(1e-3, np.abs(psi).max())
    np.testing.assert_allclose(out["zeta"], out["N"] @ psi, rtol=0, atol=1e-14 * scale)
    np.testing.assert_allclose(J @ out["zeta"], 0.0, rtol=0, atol=1e-13 * scale)
    # eq. (45): N phi = N (qd - zeta) = N (qd - Psi), N idempotent
    np.testing.assert_allclose(out["ste"], out["N"] @ (qd - psi), rtol=0, atol=1e-13 * max(1.0, np.abs(qd).max()))
    np.testing.assert_allclose(out["ste"], out["N"] @ (qd - out["zeta"]), rtol=0,
                               atol=1e-12 * max(1.0, np.abs(qd).max()))


@pytest.mark.slow
@pytest.mark.parametrize("code", [CODE_QUADRATIC, CODE_MANIP], ids=["quadratic", "manipulability"])
@pytest.mark.parametrize("m", [3, 4])
@HYP
@given(data=st.data())
def test_zetadot_matches_time_derivative_of_zeta_along_trajectory(m, code, data):
    """``zetadot`` (from ``Jdot`` and ``Psidot = -hess f qd``) equals ``d zeta / dt`` along
    ``q(t) = q0 + qd0 t + a t^2 / 2`` -- which exercises the ``qd``-dependence of ``Jdot``
    and ``Psidot``; ``Ndot`` is checked the same way."""
    chain, q0, qd0, acc = data.draw(chain_and_pose(m))
    Q = PAPER_Q if m == 3 else 0.01 * np.outer([1.0, -2.0, 2.0, -1.0], [1.0, -2.0, 2.0, -1.0])
    h = 1e-5
    out0, *_ = _terms_along(chain, code, Q, q0, qd0, acc, 0.0)
    plus, *_ = _terms_along(chain, code, Q, q0, qd0, acc, h)
    minus, *_ = _terms_along(chain, code, Q, q0, qd0, acc, -h)
    for key, dkey in (("zeta", "zetad"), ("N", "Nd")):
        fd = (plus[key] - minus[key]) / (2 * h)
        # truncation h^2 |x'''| ~ 1e-10, round-off eps |x| / h ~ 1e-11: rtol 1e-5 of the
        # derivative's magnitude (an absolute floor as entries may cross zero)
        scale = max(np.abs(fd).max(), 1e-3 * max(1.0, np.abs(out0[key]).max()))
        np.testing.assert_allclose(out0[dkey], fd, rtol=0, atol=1e-5 * scale, err_msg=dkey)


@pytest.mark.parametrize(
    "q",
    [
        pytest.param([0.0, 0.0, 0.0], id="stretched"),
        pytest.param([0.7, 0.0, 0.0], id="stretched-rotated"),
        pytest.param([0.3, math.pi, 0.0], id="folded"),
        # det(J J^T) ~ 4e-17 here, below its own round-off (~eps |A|^2 ~ 4e-16): numerically singular
        pytest.param([0.7, 1e-8, 1e-8], id="nearly-stretched"),
    ],
)
def test_singular_jacobian_gives_zero_determinant_and_zero_zeta_without_nan(q):
    chain = PlanarChain((0.38,) * 3, (0.3,) * 3)
    q = np.array(q)
    qd = np.array([0.4, -0.3, 0.2])
    _, _, _, _, J, Jdot = chain.terms(q, qd)
    psi = np.array([0.1, -0.2, 0.1])
    out = _nst(J, Jdot, psi, np.array([0.01, 0.02, -0.03]), qd)
    assert abs(out["det"]) <= 1e-14  # the singularity threshold SINGULAR_DET [m^4]
    for key in ("N", "Nd", "zeta", "zetad", "ste"):
        assert np.all(np.isfinite(out[key])), key
    np.testing.assert_array_equal(out["zeta"], 0.0)
    np.testing.assert_array_equal(out["zetad"], 0.0)


def test_null_space_terms_at_paper_initial_pose():
    """Section 6 remote robot at ``q_r(0)`` with the paper's Psi: zeta is a nonzero
    self-motion (the pose is not singular and Psi is not in the row space of J)."""
    chain = PlanarChain((0.38,) * 3, (0.3,) * 3)
    q = PAPER_Q_R0
    _, _, _, _, J, Jdot = chain.terms(q, np.zeros(3))
    psi = 0.01 * math.pi / 3 * PAPER_V
    out = _nst(J, Jdot, psi, np.zeros(3), np.zeros(3))
    assert out["det"] > 1e-3
    assert np.linalg.norm(out["zeta"]) > 1e-3 * np.linalg.norm(psi)
    np.testing.assert_allclose(J @ out["zeta"], 0.0, atol=1e-16)
    # zeta spans the 1-D null space of J: parallel to the cross product of J's rows
    n = np.cross(J[0], J[1])
    assert abs(abs(n @ out["zeta"]) - np.linalg.norm(n) * np.linalg.norm(out["zeta"])) < 1e-14
