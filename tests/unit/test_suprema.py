"""Numeric suprema of the model bounds (Property 4, J_max and J2_max of (30), (31), (38)) against
closed forms, brute-force grids and Pinocchio."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bilateral.model.robots.planar import PlanarChain
from bilateral.model.robots.suprema import Suprema, numeric_suprema, robot_suprema

DATA = Path(__file__).parents[1] / "data"
PI = np.pi


def planar_callables(chain: PlanarChain):
    zero = np.zeros(chain.dof)
    return (lambda q: chain.terms(q, zero)[2]), (lambda q: chain.terms(q, zero)[4])


def as_vector(s: Suprema) -> np.ndarray:
    return np.r_[s.omega, s.jacobian_max, s.jacobian2_max]


def closed_form(chain: PlanarChain) -> np.ndarray:
    return np.r_[chain.gravity_bounds(), chain.jacobian_bounds()]


PAPER_3R = PlanarChain((0.38,) * 3, (0.3,) * 3, 9.81)


@pytest.mark.parametrize("lower,upper", [
    ((-PI,) * 3, (PI,) * 3),                    # the full box: the stretched pose is its centre
    ((-2.0, -1.1, -0.7), (2.6, 1.9, 2.3)),      # stretched pose (q = 0) inside, off the sample
])
@pytest.mark.slow
def test_numeric_suprema_equal_the_closed_form_of_the_planar_chain(lower, upper):
    est = numeric_suprema(*planar_callables(PAPER_3R), lower, upper)
    exact = closed_form(PAPER_3R)
    assert np.allclose(as_vector(est), exact, rtol=1e-6, atol=0)
    assert np.all(as_vector(est) <= exact * (1 + 1e-9))


@pytest.mark.slow
def test_every_reported_value_is_attained_at_its_argmax_inside_the_box():
    lower, upper = np.array([-2.0, -1.1, -0.7]), np.array([2.6, 1.9, 2.3])
    gravity, jacobian = planar_callables(PAPER_3R)
    est = numeric_suprema(gravity, jacobian, lower, upper)
    assert set(est.argmax) == {"omega1", "omega2", "omega3", "jacobian_max", "jacobian2_max"}
    for q in est.argmax.values():
        assert np.all((lower <= q) & (q <= upper))
    for i in range(3):
        assert abs(gravity(est.argmax[f"omega{i + 1}"])[i]) == pytest.approx(est.omega[i], rel=1e-14)
    J = jacobian(est.argmax["jacobian_max"])
    assert np.max(np.abs(J)) == pytest.approx(est.jacobian_max, rel=1e-14)
    J = jacobian(est.argmax["jacobian2_max"])
    assert np.max(np.abs(J.T @ J)) == pytest.approx(est.jacobian2_max, rel=1e-14)
    assert "lower bound" in est.method and "seed 0" in est.method and "Sobol" in est.method


@pytest.mark.slow
def test_a_box_excluding_the_stretched_pose_gives_less_than_the_closed_form():
    # q2 in [0.5, 1.5]: links 1 and 2 cannot align, so Omega_1, J_max and J2_max (all attained
    # only with the whole chain stretched) drop; Omega_2 and Omega_3 only need links 2-3 aligned
    # horizontally, still reachable through the free q1 and q3
    lower, upper = (-PI, 0.5, -PI), (PI, 1.5, PI)
    est = as_vector(numeric_suprema(*planar_callables(PAPER_3R), lower, upper))
    exact = closed_form(PAPER_3R)
    below = [0, 3, 4]
    assert np.all(est[below] < exact[below] * (1 - 1e-3))
    assert np.allclose(est[[1, 2]], exact[[1, 2]], rtol=1e-6, atol=0)


def two_link_grid_maxima(L1, L2, m1, m2, g, q1, q2):
    """Brute-force maxima of |g_i|, |J_ji|, |(J^T J)_ia| of a 2R point-mass arm, eq. (A.19)-(A.20)."""
    Q1, Q2 = np.meshgrid(q1, q2, indexing="ij")
    c1, s1, c12, s12 = np.cos(Q1), np.sin(Q1), np.cos(Q1 + Q2), np.sin(Q1 + Q2)
    g1 = g * ((m1 + m2) * L1 * c1 + m2 * L2 * c12)
    g2 = g * m2 * L2 * c12
    J = np.stack([-L1 * s1 - L2 * s12, -L2 * s12, L1 * c1 + L2 * c12, L2 * c12])
    c2 = np.cos(q2)
    J2 = np.stack([L1**2 + L2**2 + 2 * L1 * L2 * c2, L2**2 + L1 * L2 * c2, np.full_like(c2, L2**2)])
    return np.array([np.abs(g1).max(), np.abs(g2).max(), np.abs(J).max(), np.abs(J2).max()])


@pytest.mark.slow
def test_restricted_box_estimate_equals_a_fine_grid_maximum_of_a_2r_arm():
    L1, L2, m1, m2, g = 0.38, 0.30, 0.3, 0.5, 9.81
    chain = PlanarChain((L1, L2), (m1, m2), g)
    lower, upper = (-PI, 0.5), (PI, 1.5)
    est = as_vector(numeric_suprema(*planar_callables(chain), lower, upper))
    # grid spacing 3.1e-4 rad in q1 (max error ~ h^2/2 ~ 5e-8 relative); the q2 grid contains 0.5
    grid = two_link_grid_maxima(L1, L2, m1, m2, g, np.linspace(-PI, PI, 20001), np.linspace(0.5, 1.5, 51))
    # and the exact suprema: all of them at the boundary q2 = 0.5 except Omega_2 (c12 = 1 reachable)
    c = np.cos(0.5)
    exact = np.array([g * abs((m1 + m2) * L1 + m2 * L2 * np.exp(0.5j)), g * m2 * L2,
                      np.sqrt(L1**2 + L2**2 + 2 * L1 * L2 * c), L1**2 + L2**2 + 2 * L1 * L2 * c])
    assert np.all(grid <= exact * (1 + 1e-12))
    assert np.allclose(est, grid, rtol=1e-6, atol=0)
    assert np.all(est >= grid * (1 - 1e-9))
    assert np.allclose(est, exact, rtol=1e-9, atol=0)
    assert np.all(est[[0, 2, 3]] < closed_form(chain)[[0, 2, 3]] * (1 - 1e-3))
    assert est[1] == pytest.approx(closed_form(chain)[1], rel=1e-9)


def test_one_joint_maximum_on_the_box_boundary():
    # a pendulum 0.5 m, 2 kg: g(q) = m g L cos q, J = L (-sin q, cos q); on [0.4, 1.0] every
    # supremum sits at the lower bound
    m, L, g = 2.0, 0.5, 9.81
    est = numeric_suprema(lambda q: np.array([m * g * L * np.cos(q[0])]),
                          lambda q: L * np.array([[-np.sin(q[0])], [np.cos(q[0])]]), [0.4], [1.0])
    assert est.omega[0] == pytest.approx(m * g * L * np.cos(0.4), rel=1e-12)
    assert est.jacobian_max == pytest.approx(L * np.cos(0.4), rel=1e-12)
    assert est.jacobian2_max == pytest.approx(L**2, rel=1e-12)  # |J|^2 = L^2 everywhere


def test_refinement_never_lowers_the_best_sample_and_closes_the_gap():
    lower, upper = (-2.0, -1.1, -0.7), (2.6, 1.9, 2.3)
    calls = planar_callables(PAPER_3R)
    exact = closed_form(PAPER_3R)
    sampled = as_vector(numeric_suprema(*calls, lower, upper, samples=50, refine=0))
    refined = as_vector(numeric_suprema(*calls, lower, upper, samples=50, refine=3))
    assert np.all(refined >= sampled)
    assert np.all(sampled < exact * (1 - 1e-6))  # a coarse sample misses the stretched pose...
    assert np.allclose(refined, exact, rtol=1e-6, atol=0)  # ...the local searches find it


@pytest.mark.slow
def test_same_seed_gives_an_identical_result_and_other_seeds_agree():
    lower, upper = (-2.0, -1.1, -0.7), (2.6, 1.9, 2.3)
    calls = planar_callables(PAPER_3R)
    a = numeric_suprema(*calls, lower, upper, samples=2000, seed=7)
    b = numeric_suprema(*calls, lower, upper, samples=2000, seed=7)
    assert np.array_equal(as_vector(a), as_vector(b)) and a.method == b.method
    assert all(np.array_equal(a.argmax[k], b.argmax[k]) for k in a.argmax)
    c = numeric_suprema(*calls, lower, upper, samples=2000, seed=8)
    assert c.method != a.method
    assert np.allclose(as_vector(c), as_vector(a), rtol=1e-6, atol=0)


def test_results_are_read_only():
    est = numeric_suprema(*planar_callables(PAPER_3R), (-1.0,) * 3, (1.0,) * 3, samples=64, refine=1)
    with pytest.raises(ValueError):
        est.omega[0] = 0.0
    with pytest.raises(ValueError):
        est.argmax["omega1"][0] = 0.0


@pytest.mark.parametrize("kwargs,match", [
    (dict(lower=(0.0, np.nan), upper=(1.0, 1.0)), r"^lower = .*finite"),
    (dict(lower=(0.0, 0.0), upper=(1.0, np.inf)), r"^upper = .*finite"),
    (dict(lower=(0.0, 0.0), upper=(1.0, 1.0, 1.0)), r"^lower has 2 joints but upper has 3"),
    (dict(lower=(), upper=()), r"^lower = \(\): expected a non-empty"),
    (dict(lower=[[0.0]], upper=[[1.0]]), r"^lower = \[\[0.0\]\]"),
    (dict(lower="ab", upper=(1.0,)), r"^lower = 'ab'"),
    (dict(lower=(0.0, 1.0), upper=(1.0, 1.0)), r"^lower\[1\] = 1.0 must be < upper\[1\] = 1.0"),
    (dict(lower=(0.0, 2.0), upper=(1.0, 1.0)), r"^lower\[1\] = 2.0 must be < upper\[1\] = 1.0"),
    (dict(samples=0), r"^samples = 0: expected an integer >= 1"),
    (dict(samples=2.5), r"^samples = 2.5"),
    (dict(samples=True), r"^samples = True"),
    (dict(refine=-1), r"^refine = -1: expected an integer >= 0"),
    (dict(seed=-3), r"^seed = -3: expected an integer >= 0"),
])
def test_invalid_inputs_raise_errors_naming_the_argument(kwargs, match):
    args = dict(lower=(0.0, 0.0), upper=(1.0, 1.0)) | kwargs
    lower, upper = args.pop("lower"), args.pop("upper")
    with pytest.raises(ValueError, match=match):
        numeric_suprema(lambda q: np.zeros(2), lambda q: np.zeros((2, 2)), lower, upper, **args)


@pytest.mark.parametrize("gravity,jacobian,match", [
    (lambda q: np.zeros(3), lambda q: np.zeros((2, 2)), r"gravity\(q\) returned shape \(3,\): expected \(2,\)"),
    (lambda q: np.zeros(2), lambda q: np.zeros(2), r"jacobian\(q\) returned shape \(2,\): expected \(z, 2\)"),
    (lambda q: np.zeros(2), lambda q: np.zeros((1 + (q[0] > 0.5), 2)),
     r"jacobian\(q\) returned shape \([12], 2\): expected \([12], 2\)"),
    (lambda q: np.full(2, np.nan), lambda q: np.zeros((2, 2)), r"gravity\(q\) is not finite at q = "),
])
def test_callables_with_bad_outputs_are_reported(gravity, jacobian, match):
    with pytest.raises(ValueError, match=match):
        numeric_suprema(gravity, jacobian, (0.0, 0.0), (1.0, 1.0), samples=64)


@pytest.mark.slow
def test_urdf_arm_through_pinocchio_gives_the_planar_closed_form():
    pytest.importorskip("pinocchio")
    from bilateral.model.robots.urdf import UrdfChain

    urdf = UrdfChain(str(DATA / "planar3r.urdf"), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    lower, upper = urdf.position_limits  # +-3.14159265 rad
    zero = np.zeros(3)
    data = urdf.create_data()  # this computation's Pinocchio buffers
    est = numeric_suprema(lambda q: urdf.terms(q, zero, data=data)[2], lambda q: urdf.terms(q, zero, data=data)[4],
                          lower, upper)
    exact = closed_form(PAPER_3R)
    assert np.allclose(as_vector(est), exact, rtol=1e-6, atol=0)
    assert np.all(as_vector(est) <= exact * (1 + 1e-9))
    # the convenience wrapper reads the URDF's joint limits itself
    assert np.array_equal(as_vector(robot_suprema(urdf)), as_vector(est))


def test_robot_suprema_needs_limits_for_robots_without_them():
    with pytest.raises(ValueError, match=r"^lower = None, upper = None: PlanarChain has no position_limits"):
        robot_suprema(PAPER_3R)
    est = robot_suprema(PAPER_3R, (-PI,) * 3, (PI,) * 3, samples=512)
    assert np.allclose(as_vector(est), closed_form(PAPER_3R), rtol=1e-6, atol=0)
