"""Tests of the n-link planar chains (:mod:`bilateral.model.robots.planar`).

References: the paper's Properties 1, 2 and 4 (Section 3), the closed-form Jacobians of
the Appendix (A.19)-(A.26), and the parameters of Section 6 (0.3 kg, 0.38 m, g = 9.81).
Everything the dynamics must satisfy is checked against an independent derivation
(Lagrangian by finite differences, point-by-point mass integration) rather than snapshots,
through :meth:`PlanarChain.terms` (the compiled core); the plain-Python
:func:`planar_terms` is checked to be bit-identical to it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral import _core
from bilateral.model.robots.planar import PlanarChain, planar_forward_kinematics, planar_terms

KINDS = ("planar", "planar-rods")
G0 = 9.81
PAPER_MASS = 0.3  # kg, Section 6
PAPER_LENGTH = 0.38  # m, Section 6

HYP = settings(max_examples=50, deadline=None, derandomize=True, database=None)

# central-difference step [rad]: truncation ~ h^2 |f'''| ~ 1e-12, round-off ~ eps |f| / h ~ 1e-10 |f|
H = 1e-6
# relative tolerance of a central difference with the step above (round-off dominated)
FD_RTOL = 1e-6


def _angles(n):
    return st.lists(st.floats(-math.pi, math.pi), min_size=n, max_size=n).map(np.array)


def _rates(n):
    return st.lists(st.floats(-3.0, 3.0), min_size=n, max_size=n).map(np.array)


@st.composite
def chain_state(draw, n, kind):
    """A chain of ``n`` links of ``kind`` with random geometry, and a state ``(q, qd)``."""
    lengths = draw(st.lists(st.floats(0.1, 1.0), min_size=n, max_size=n))
    masses = draw(st.lists(st.floats(0.1, 2.0), min_size=n, max_size=n))
    chain = PlanarChain(tuple(lengths), tuple(masses), G0, kind)
    return chain, draw(_angles(n)), draw(_rates(n))


def _close(a, b, rtol=FD_RTOL, scale=None):
    """``|a - b| <= rtol * scale`` elementwise, ``scale`` defaulting to ``max(1, |b|_max)``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if scale is None:
        scale = max(1.0, float(np.max(np.abs(b))) if b.size else 1.0)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def _fd_along(fun, q, v, h=H):
    """Central difference of ``fun`` along direction ``v``: ``d/dt fun(q + v t)`` at 0."""
    return (fun(q + h * v) - fun(q - h * v)) / (2 * h)


def _fd_grad(fun, q, h=H):
    """Central-difference gradient of a scalar ``fun``; for vector ``fun``: columns = d/dq_i."""
    cols = []
    for i in range(q.size):
        e = np.zeros_like(q)
        e[i] = h
        cols.append((np.asarray(fun(q + e)) - np.asarray(fun(q - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def _paper_chain(n, kind="planar"):
    return PlanarChain((PAPER_LENGTH,) * n, (PAPER_MASS,) * n, G0, kind)


PARAMS = [pytest.param(n, kind, id=f"{n}link-{kind}") for n in range(1, 6) for kind in KINDS]


# ------------------------------------------------------------------- Property 1 and 2
@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_inertia_matrix_is_symmetric_positive_definite(n, kind, data):
    chain, q, qd = data.draw(chain_state(n, kind))
    M = chain.terms(q, qd)[0]
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-15 * np.abs(M).max())  # round-off only
    np.linalg.cholesky(M)  # raises LinAlgError unless positive definite
    assert np.linalg.eigvalsh(M).min() > 0.0


@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_mdot_minus_2c_is_skew(n, kind, data):
    chain, q, qd = data.draw(chain_state(n, kind))
    C = chain.terms(q, qd)[1]
    Mdot = _fd_along(lambda x: chain.terms(x, qd)[0], q, qd)
    S = Mdot - 2 * C
    _close(S + S.T, np.zeros_like(S), scale=max(1.0, np.abs(Mdot).max(), np.abs(C).max()))


@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_coriolis_vector_equals_lagrangian_derivative(n, kind, data):
    """``C qd = d/dt(dT/dqd) - dT/dq - M qdd = Mdot qd - dT/dq`` (Euler-Lagrange)."""
    chain, q, qd = data.draw(chain_state(n, kind))
    C = chain.terms(q, qd)[1]
    Mdot = _fd_along(lambda x: chain.terms(x, qd)[0], q, qd)
    dT_dq = _fd_grad(lambda x: chain.kinetic_energy(x, qd), q)
    ref = Mdot @ qd - dT_dq
    _close(C @ qd, ref, scale=max(1.0, np.abs(ref).max(), np.abs(Mdot).max() * np.abs(qd).max()))


@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_gravity_vector_is_gradient_of_potential_energy(n, kind, data):
    chain, q, qd = data.draw(chain_state(n, kind))
    G = chain.terms(q, qd)[2]
    # V ~ g m L n ~ 100 J at most: round-off eps V / h ~ 1e-8, well inside 1e-6 * max|G|
    _close(G, _fd_grad(chain.potential_energy, q), scale=max(1.0, np.abs(G).max()))


@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_jacobian_is_derivative_of_end_effector_position(n, kind, data):
    chain, q, qd = data.draw(chain_state(n, kind))
    J = chain.terms(q, qd)[4]
    _close(J, _fd_grad(lambda x: chain.terms(x, qd)[3], q), scale=sum(chain.link_lengths))


@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_jacobian_rate_is_time_derivative_of_jacobian(n, kind, data):
    chain, q, qd = data.draw(chain_state(n, kind))
    Jdot = chain.terms(q, qd)[5]
    ref = _fd_along(lambda x: chain.terms(x, qd)[4], q, qd)
    _close(Jdot, ref, scale=sum(chain.link_lengths) * max(1.0, np.abs(qd).sum()))


@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_end_effector_is_last_joint_point(n, kind, data):
    chain, q, qd = data.draw(chain_state(n, kind))
    X = chain.terms(q, qd)[3]
    pts = chain.joint_points(q)
    assert pts.shape == (n + 1, 2)
    np.testing.assert_array_equal(pts[0], [0.0, 0.0])
    np.testing.assert_allclose(X, pts[-1], rtol=0, atol=1e-14 * sum(chain.link_lengths))
    # consecutive joint points are exactly one link length apart
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), chain.link_lengths, rtol=1e-14)


# ------------------------------------------------------ independent derivation of M and V
def _mass_integration_reference(chain, q):
    """``M`` and ``V`` by integrating over the bodies (independent of the lever/inertia form).

    A point of link ``a`` at distance ``s`` from its joint has Jacobian column ``i <= a``
    ``sum_{b=i}^{a-1} L_b u_b + s u_a`` with ``u = (-sin theta, cos theta)``. Point masses sit
    at ``s = L_a``; for a uniform rod ``|J_p qd|^2`` is quadratic in ``s``, so 2-point
    Gauss-Legendre integration over ``s`` is exact.
    """
    n = chain.dof
    L = np.asarray(chain.link_lengths)
    m = np.asarray(chain.link_masses)
    th = np.cumsum(q)
    u = np.stack([-np.sin(th), np.cos(th)])  # (2, n)
    y_joint = np.concatenate([[0.0], np.cumsum(L * np.sin(th))])
    if chain.kind == "planar":
        stations = [(1.0, 1.0)]  # (fraction of L, weight)
    else:
        g = 0.5 / math.sqrt(3.0)
        stations = [(0.5 - g, 0.5), (0.5 + g, 0.5)]
    M = np.zeros((n, n))
    V = 0.0
    for a in range(n):
        for frac, w in stations:
            s = frac * L[a]
            Jp = np.zeros((2, n))
            for i in range(a + 1):
                Jp[:, i] = (u[:, i:a] * L[i:a]).sum(axis=1) + s * u[:, a]
            M += w * m[a] * Jp.T @ Jp
            V += w * m[a] * G0 * (y_joint[a] + s * math.sin(th[a]))
    return M, V


@pytest.mark.slow
@pytest.mark.parametrize(("n", "kind"), PARAMS)
@HYP
@given(data=st.data())
def test_inertia_and_potential_match_mass_integration(n, kind, data):
    chain, q, qd = data.draw(chain_state(n, kind))
    M_ref, V_ref = _mass_integration_reference(chain, q)
    M = chain.terms(q, qd)[0]
    np.testing.assert_allclose(M, M_ref, rtol=0, atol=1e-12 * np.abs(M_ref).max())
    assert chain.potential_energy(q) == pytest.approx(V_ref, rel=1e-12, abs=1e-12)
    assert chain.kinetic_energy(q, qd) == pytest.approx(0.5 * qd @ M_ref @ qd, rel=1e-12, abs=1e-14)


@given(q=st.floats(-math.pi, math.pi), qd=st.floats(-3, 3),
       L=st.floats(0.1, 1.0), m=st.floats(0.1, 2.0))
@settings(max_examples=100, deadline=None, derandomize=True, database=None)
def test_one_link_rod_has_rod_inertia_and_half_length_gravity_lever(q, qd, L, m):
    """Uniform rod about its end: ``I = m L^2 / 3``; centre of mass at ``L/2``.

    A point mass at the tip would instead give ``m L^2`` and ``m g L cos q``.
    """
    rod = PlanarChain((L,), (m,), G0, "planar-rods")
    M, C, G, *_ = rod.terms(np.array([q]), np.array([qd]))
    assert M[0, 0] == pytest.approx(m * L**2 / 3.0, rel=1e-14)
    assert G[0] == pytest.approx(m * G0 * (L / 2.0) * math.cos(q), rel=1e-12, abs=1e-14)
    # a single joint has no Coriolis term (m r^2 qd (sin cos - cos sin): zero up to round-off)
    assert abs(C[0, 0]) <= 1e-15 * m * L**2 * abs(qd)
    point = PlanarChain((L,), (m,), G0, "planar")
    Mp, _, Gp, *_ = point.terms(np.array([q]), np.array([qd]))
    assert Mp[0, 0] == pytest.approx(m * L**2, rel=1e-14)
    assert Gp[0] == pytest.approx(m * G0 * L * math.cos(q), rel=1e-12, abs=1e-14)


def test_unknown_model_kind_is_rejected():
    with pytest.raises(ValueError, match="planar-rods"):
        PlanarChain((1.0,), (1.0,), G0, "spherical")


# ------------------------------------------------------ closed forms of the Appendix
def _paper_jacobian_2(L1, L2, q):
    """(A.19)."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    return np.array([[-L1 * s1 - L2 * s12, -L2 * s12],
                     [L1 * c1 + L2 * c12, L2 * c12]])


def _paper_jtj_2(L1, L2, q):
    """(A.20), with ``L_ij = L_i L_j``."""
    c2 = math.cos(q[1])
    L11, L22, L12 = L1 * L1, L2 * L2, L1 * L2
    return np.array([[L11 + L22 + 2 * L12 * c2, L22 + L12 * c2],
                     [L22 + L12 * c2, L22]])


def _paper_jacobian_3(L1, L2, L3, q):
    """(A.22)-(A.23)."""
    s1, s12, s123 = math.sin(q[0]), math.sin(q[0] + q[1]), math.sin(q[0] + q[1] + q[2])
    c1, c12, c123 = math.cos(q[0]), math.cos(q[0] + q[1]), math.cos(q[0] + q[1] + q[2])
    return np.array([
        [-L1 * s1 - L2 * s12 - L3 * s123, -L2 * s12 - L3 * s123, -L3 * s123],
        [L1 * c1 + L2 * c12 + L3 * c123, L2 * c12 + L3 * c123, L3 * c123],
    ])


def _paper_jtj_3(L1, L2, L3, q):
    """(A.24)-(A.25); ``c_23 = cos(q2 + q3)``."""
    c2, c3, c23 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
    L11, L22, L33 = L1 * L1, L2 * L2, L3 * L3
    L12, L13, L23 = L1 * L2, L1 * L3, L2 * L3
    j11 = L11 + L22 + L33 + 2 * L12 * c2 + 2 * L13 * c23 + 2 * L23 * c3
    j12 = L22 + L33 + L12 * c2 + L13 * c23 + 2 * L23 * c3
    j13 = L33 + L13 * c23 + L23 * c3
    j22 = L22 + L33 + 2 * L23 * c3
    j23 = L33 + L23 * c3
    j33 = L33
    return np.array([[j11, j12, j13], [j12, j22, j23], [j13, j23, j33]])


@HYP
@given(q=_angles(2), lengths=st.tuples(st.floats(0.1, 1.0), st.floats(0.1, 1.0)), kind=st.sampled_from(KINDS))
def test_two_link_jacobian_matches_appendix_a19_a20(q, lengths, kind):
    chain = PlanarChain(lengths, (0.3, 0.3), G0, kind)
    J = chain.terms(q, np.zeros(2))[4]
    np.testing.assert_allclose(J, _paper_jacobian_2(*lengths, q), rtol=0, atol=1e-14)
    np.testing.assert_allclose(J.T @ J, _paper_jtj_2(*lengths, q), rtol=0, atol=1e-13)


@HYP
@given(q=_angles(3), lengths=st.tuples(*[st.floats(0.1, 1.0)] * 3), kind=st.sampled_from(KINDS))
def test_three_link_jacobian_matches_appendix_a22_to_a25(q, lengths, kind):
    chain = PlanarChain(lengths, (0.3, 0.3, 0.3), G0, kind)
    J = chain.terms(q, np.zeros(3))[4]
    np.testing.assert_allclose(J, _paper_jacobian_3(*lengths, q), rtol=0, atol=1e-14)
    np.testing.assert_allclose(J.T @ J, _paper_jtj_3(*lengths, q), rtol=0, atol=1e-13)


# --------------------------------------------------------------- energy conservation
def _rk4_energy_drift(chain, q0, qd0, step=1e-4, duration=1.0):
    """Integrate ``M qdd = -C qd - G`` (no torque, no damping) with classical RK4."""

    def accel(q, qd):
        M, C, G, *_ = chain.terms(q, qd)
        return np.linalg.solve(M, -C @ qd - G)

    def energy(q, qd):
        return chain.kinetic_energy(q, qd) + chain.potential_energy(q)

    q = np.array(q0, dtype=float)
    qd = np.array(qd0, dtype=float)
    e0 = energy(q, qd)
    emax = 0.0
    steps = round(duration / step)
    for k in range(steps):
        a1 = accel(q, qd)
        v2 = qd + 0.5 * step * a1
        a2 = accel(q + 0.5 * step * qd, v2)
        v3 = qd + 0.5 * step * a2
        a3 = accel(q + 0.5 * step * v2, v3)
        v4 = qd + step * a3
        a4 = accel(q + step * v3, v4)
        q = q + step / 6 * (qd + 2 * v2 + 2 * v3 + v4)
        qd = qd + step / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        if k % 100 == 99:
            emax = max(emax, abs(energy(q, qd) - e0))
    # energy scale: initial kinetic energy plus the full swing of the potential energy
    scale = chain.kinetic_energy(q0, qd0) + G0 * float(np.sum(chain.masses)) * float(np.sum(chain.lengths))
    return emax / scale, np.max(np.abs(qd))


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_unforced_undamped_three_link_conserves_energy(kind):
    # RK4 with h = 1e-4 s: the observed drift is ~1e-13 (truncation ~ h^4, plus round-off over
    # 10^4 steps), so 1e-8 has margin yet is sensitive: scaling C (or G) by 1 + 1e-6 makes
    # the drift 8e-8 (7.6e-7), both caught.
    chain = _paper_chain(3, kind)
    drift, peak_rate = _rk4_energy_drift(chain, [0.3, -0.5, 0.8], [1.0, -1.0, 0.5])
    assert peak_rate > 1.0  # the arm actually swings, so the check is not vacuous
    assert drift < 1e-8


# ------------------------------------------------------------------- bounds
def test_gravity_bounds_match_paper_section_6():
    """Section 6: ``Omega_l,max = 3.35`` (2 links) and ``Omega_r,max = 6.71`` (3 links).

    Point masses at the tips, stretched chain: ``Omega_1 = g m L (1 + 2 + ... + n)``.
    """
    gmL = G0 * PAPER_MASS * PAPER_LENGTH
    local = _paper_chain(2).gravity_bounds()
    remote = _paper_chain(3).gravity_bounds()
    np.testing.assert_allclose(local, [3 * gmL, gmL], rtol=1e-14)
    np.testing.assert_allclose(remote, [6 * gmL, 3 * gmL, gmL], rtol=1e-14)
    assert local.max() == pytest.approx(3.355, abs=1e-4)  # the paper prints 3.35 (truncated)
    assert math.floor(local.max() * 100) / 100 == 3.35
    assert remote.max() == pytest.approx(6.71, abs=1e-4)


def _sample_terms(chain, n_samples, seed):
    """``G`` and ``J`` at random poses, in one batched call of the core."""
    rng = np.random.default_rng(seed)
    Q = rng.uniform(-math.pi, math.pi, (n_samples, chain.dof))
    _, _, Gs, _, Js, _ = _core.planar_terms(chain.geometry, chain.gravity, Q, np.zeros_like(Q))
    return Gs, Js


BOUND_CHAINS = [
    pytest.param(_paper_chain(2), id="paper-local"),
    pytest.param(_paper_chain(3), id="paper-remote"),
    pytest.param(PlanarChain((0.5, 0.3, 0.2, 0.4), (1.0, 0.5, 0.7, 0.2), G0, "planar-rods"), id="rods-4"),
    pytest.param(PlanarChain((0.25, 0.7, 0.4, 0.1, 0.3), (0.4, 1.5, 0.3, 0.9, 0.2), 3.7, "planar"), id="mixed-5"),
]


@pytest.mark.parametrize("chain", BOUND_CHAINS)
def test_gravity_bounds_are_never_exceeded_and_attained_stretched(chain):
    Omega = chain.gravity_bounds()
    Gs, _ = _sample_terms(chain, 20_000, seed=1)
    assert np.all(np.abs(Gs) <= Omega * (1 + 1e-12))
    # random samples come close to the supremum ...
    assert np.all(np.abs(Gs).max(axis=0) > 0.95 * Omega)
    # ... which is attained with the chain stretched horizontally (q = 0)
    G0_pose = chain.terms(np.zeros(chain.dof), np.zeros(chain.dof))[2]
    np.testing.assert_allclose(np.abs(G0_pose), Omega, rtol=1e-13)


@pytest.mark.parametrize("chain", BOUND_CHAINS)
def test_jacobian_bounds_are_a21_a26_never_exceeded_and_attained(chain):
    J_max, J2_max = chain.jacobian_bounds()
    total = float(np.sum(chain.link_lengths))
    assert J_max == pytest.approx(total, rel=1e-15)
    assert J2_max == pytest.approx(total**2, rel=1e-15)
    _, Js = _sample_terms(chain, 20_000, seed=2)
    assert np.abs(Js).max() <= J_max * (1 + 1e-12)
    JtJ = np.einsum("kji,kja->kia", Js, Js)
    assert np.abs(JtJ).max() <= J2_max * (1 + 1e-12)
    J0 = chain.terms(np.zeros(chain.dof), np.zeros(chain.dof))[4]
    assert abs(J0[1, 0]) == pytest.approx(J_max, rel=1e-14)
    assert (J0.T @ J0)[0, 0] == pytest.approx(J2_max, rel=1e-14)


# ------------------------------------------------------------ the Python terms and the core's
@pytest.mark.parametrize(("n", "kind"), PARAMS)
def test_planar_terms_is_bit_identical_to_the_core_and_writes_every_output(n, kind):
    """:func:`planar_terms` (plain Python, the documented algorithm) gives the very bits of the
    core's batched ``planar_terms`` and of :meth:`PlanarChain.terms` at random states; every
    output is written (NaN-filled buffers and scratch come back finite)."""
    rng = np.random.default_rng(100 + n)
    chain = PlanarChain(tuple(rng.uniform(0.1, 1.0, n)), tuple(rng.uniform(0.1, 2.0, n)), 3.7, kind)
    Q = rng.uniform(-math.pi, math.pi, (25, n))
    Qd = rng.uniform(-3.0, 3.0, (25, n))
    batch = _core.planar_terms(chain.geometry, chain.gravity, Q, Qd)
    for k in range(len(Q)):
        out = (np.full((n, n), np.nan), np.full((n, n), np.nan), np.full(n, np.nan), np.full(2, np.nan),
               np.full((2, n), np.nan), np.full((2, n), np.nan))
        planar_terms(chain.geometry, chain.gravity, Q[k], Qd[k], np.full(7 * n, np.nan), *out)
        one_call = chain.terms(Q[k], Qd[k])
        for name, mine, core, one in zip(["M", "C", "G", "X", "J", "Jdot"], out, batch, one_call, strict=True):
            assert np.isfinite(mine).all(), name
            np.testing.assert_array_equal(mine, core[k], err_msg=name)
            np.testing.assert_array_equal(one, core[k], err_msg=name)


def test_chain_terms_takes_lists_and_rejects_a_wrong_joint_count():
    chain = _paper_chain(3)
    M, *_ = chain.terms([0.1, 0.2, 0.3], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(M, chain.terms(np.array([0.1, 0.2, 0.3]), np.zeros(3))[0])
    with pytest.raises(ValueError):
        chain.terms([0.1, 0.2], [0.0, 0.0])


@pytest.mark.parametrize("n", [1, 3, 5])
def test_forward_kinematics_writes_the_cumulative_link_ends(n):
    rng = np.random.default_rng(n)
    lengths = rng.uniform(0.1, 1.0, n)
    q = rng.uniform(-math.pi, math.pi, n)
    pts = np.full((n + 1, 2), np.nan)
    planar_forward_kinematics(lengths, q, pts)
    th = np.cumsum(q)
    ref = np.concatenate([[[0.0, 0.0]], np.cumsum(lengths[:, None] * np.stack([np.cos(th), np.sin(th)], 1), 0)])
    np.testing.assert_allclose(pts, ref, rtol=0, atol=1e-15)
