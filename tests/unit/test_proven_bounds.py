"""Proven model bounds: interval enclosures, the kinematic tree against Pinocchio, the
branch-and-bound against closed forms and brute-force grids, and their use in the certificate."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.model.robots.interval import Interval, mean_value_bounds, sin_cos
from bilateral.model.robots.kinematic_tree import KinematicTree, enclose_terms
from bilateral.model.robots.planar import PlanarChain
from bilateral.model.robots.proven_bounds import proven_bounds

finite = st.floats(-5.0, 5.0, allow_nan=False)


def _interval(lo, hi, n=1, index=None):
    lo, hi = np.atleast_1d(float(lo)), np.atleast_1d(float(hi))
    if index is None:
        return Interval(lo, hi)
    d = np.zeros((1, n))
    d[0, index] = 1.0
    return Interval(lo, hi, d, d.copy())


# ----------------------------------------------------------------------------- interval arithmetic
@settings(max_examples=200, deadline=None)
@given(a=finite, wa=st.floats(0, 3), b=finite, wb=st.floats(0, 3), ta=st.floats(0, 1), tb=st.floats(0, 1))
def test_interval_operations_enclose_every_point_result(a, wa, b, wb, ta, tb):
    x, y = _interval(a, a + wa), _interval(b, b + wb)
    px, py = a + ta * wa, b + tb * wb  # points inside
    for box, value in ((x + y, px + py), (x - y, px - py), (x * y, px * py), (x.square(), px * px),
                       (2.5 * x - y, 2.5 * px - py), (-x, -px), (x * -0.3, -0.3 * px)):
        assert box.lo[0] <= value <= box.hi[0]
    assert x.mignitude()[0] <= abs(px) <= x.magnitude()[0]


@settings(max_examples=200, deadline=None)
@given(lo=st.floats(-10, 10), width=st.floats(0, 7))
def test_sin_cos_enclosures_are_exact_ranges(lo, width):
    """The enclosure contains sin/cos on the whole interval and its ends are attained (to the
    slack): the extrema at pi/2 + k pi are found."""
    hi = lo + width
    s, c = sin_cos(np.array([lo]), np.array([hi]), None, 1)
    x = np.linspace(lo, hi, 20001)
    for box, f in ((s, np.sin(x)), (c, np.cos(x))):
        assert box.lo[0] <= f.min() and f.max() <= box.hi[0]
        assert f.min() - box.lo[0] < 1e-7 and box.hi[0] - f.max() < 1e-7


def test_gradient_enclosures_contain_the_derivatives_and_the_mean_value_form_tightens():
    """f(q) = sin(q0) cos(q1) q0: its gradient enclosure holds the exact gradient at points of the
    box, and the mean-value form encloses f and tightens the natural enclosure."""
    def f_box(lo, hi):
        s0, _ = sin_cos(lo[:, 0], hi[:, 0], 0, 2)
        _, c1 = sin_cos(lo[:, 1], hi[:, 1], 1, 2)
        d = np.zeros((lo.shape[0], 2))
        d[:, 0] = 1.0
        q0 = Interval(lo[:, 0].copy(), hi[:, 0].copy(), d, d.copy())
        return s0 * c1 * q0

    rng = np.random.default_rng(0)
    lo = np.array([[0.3, -0.4]])
    hi = np.array([[0.9, 0.2]])
    box = f_box(lo, hi)
    for q in rng.uniform(lo[0], hi[0], (50, 2)):
        grad = np.array([math.cos(q[0]) * math.cos(q[1]) * q[0] + math.sin(q[0]) * math.cos(q[1]),
                         -math.sin(q[0]) * math.sin(q[1]) * q[0]])
        assert np.all(box.dlo[0] <= grad) and np.all(grad <= box.dhi[0])
    # the mean-value form intersected with the natural enclosure: never looser, always enclosing
    for w in (0.2, 0.05):
        lo, hi = np.array([[0.6 - w, -0.1 - w]]), np.array([[0.6 + w, -0.1 + w]])
        c = 0.5 * (lo + hi)
        natural = f_box(lo, hi)
        mlo, mhi = mean_value_bounds(natural, f_box(c, c), np.nextafter(0.5 * (hi - lo), np.inf))
        grid = np.array([math.sin(a) * math.cos(b) * a for a in np.linspace(lo[0, 0], hi[0, 0], 41)
                         for b in np.linspace(lo[0, 1], hi[0, 1], 41)])
        assert mlo[0] <= grid.min() and grid.max() <= mhi[0]
        assert natural.lo[0] <= mlo[0] and mhi[0] <= natural.hi[0]


# ----------------------------------------------------------------------------- the kinematic tree
pin = pytest.importorskip("pinocchio")
from bilateral.model.robots.urdf import UrdfChain  # noqa: E402
from urdf_chains import ODD_JOINTS, chain_urdf  # noqa: E402

ROBOTS = "src/bilateral/scenarios/robots"


@pytest.fixture(scope="module")
def odd_chain(tmp_path_factory):
    """Four joints: unaligned revolute axes, a negative axis, a prismatic joint, tilted placements."""
    path = tmp_path_factory.mktemp("urdf") / "odd.urdf"
    return UrdfChain(chain_urdf(path, ODD_JOINTS), "tip", ("x", "y", "z"))


@pytest.mark.slow
@pytest.mark.parametrize("which", ["panda", "haptic", "odd", "odd-xz"])
def test_tree_gravity_and_jacobian_equal_pinocchios(which, odd_chain):
    if which == "panda":
        chain = UrdfChain(f"{ROBOTS}/panda.urdf", "panda_hand")
    elif which == "haptic":
        chain = UrdfChain(f"{ROBOTS}/haptic3.urdf", "stylus_tip")
    elif which == "odd":
        chain = odd_chain
    else:
        chain = UrdfChain(odd_chain.urdf, "tip", ("x", "z"))
    tree = chain.kinematic_tree()
    rng = np.random.default_rng(3)
    for q in rng.uniform(tree.lower, tree.upper, (25, tree.dof)):
        G, J = tree.point_terms(q)
        assert np.allclose(G, chain.gravity_torque(q), rtol=0, atol=1e-12)
        assert np.allclose(J, chain.jacobian(q), rtol=0, atol=1e-12)


def test_tree_of_a_planar_chain_equals_its_terms():
    chain = PlanarChain((0.5, 0.4, 0.3), (1.0, 2.0, 3.0), 9.81, "planar-rods")
    tree = KinematicTree.from_planar(chain)
    for q in np.random.default_rng(1).uniform(-3, 3, (20, 3)):
        _, _, G, _, J, _ = chain.terms(q, np.zeros(3))
        Gt, Jt = tree.point_terms(q)
        assert np.allclose(Gt, G, atol=1e-12) and np.allclose(Jt, J, atol=1e-12)


def test_enclosures_hold_every_sampled_value_of_random_boxes(odd_chain):
    tree = odd_chain.kinematic_tree()
    rng = np.random.default_rng(7)
    lo = rng.uniform(tree.lower, tree.upper, (64, tree.dof))
    hi = np.minimum(lo + rng.uniform(0, 0.8, lo.shape), tree.upper)
    terms = enclose_terms(tree, lo, hi)
    for b in range(0, 64, 8):
        for q in rng.uniform(lo[b], hi[b], (30, tree.dof)):
            G, J = odd_chain.gravity_torque(q), odd_chain.jacobian(q)
            for i in range(tree.dof):
                # (1e-12: Pinocchio's own rounding of the values, e.g. -6e-17 for an exact 0)
                assert terms.gravity[i].lo[b] - 1e-12 <= G[i] <= terms.gravity[i].hi[b] + 1e-12
                assert terms.column_norm2[i].lo[b] - 1e-12 <= J[:, i] @ J[:, i] <= terms.column_norm2[i].hi[b] + 1e-12
                for j in range(3):
                    assert terms.jacobian[j][i].lo[b] - 1e-12 <= J[j, i] <= terms.jacobian[j][i].hi[b] + 1e-12


# ----------------------------------------------------------------------------- branch and bound
@pytest.mark.parametrize("lengths, masses, kind", [((0.38, 0.38), (1.0, 0.9), "planar"),
                                                    ((0.38, 0.38, 0.38), (0.9, 0.9, 0.9), "planar"),
                                                    ((0.5, 0.2, 0.7), (2.0, 0.3, 1.1), "planar-rods")])
@pytest.mark.slow
def test_proven_bounds_bracket_the_planar_closed_forms(lengths, masses, kind):
    chain = PlanarChain(lengths, masses, 9.81, kind)
    pb = proven_bounds(KinematicTree.from_planar(chain), rtol=0.01)
    assert pb.complete
    closed = [*chain.gravity_bounds(), *[sum(lengths[i:]) for i in range(len(lengths))], chain.jacobian_bounds()[1]]
    for b, exact in zip((*pb.omega, *pb.column, pb.jacobian2), closed):
        assert b.attained <= exact * (1 + 1e-12)
        assert exact <= b.proven <= 1.01 * b.attained + 1e-9
        assert b.attained >= exact * (1 - 1e-6)  # the ascents find the stretched pose


def _grid_maxima(chain, points_per_joint):
    """Brute force with Pinocchio: max |g_i|, max_j |J_ji| and max |J_i|^2 over a grid of the box."""
    lo, hi = chain.position_limits
    axes = [np.linspace(a, b, points_per_joint) for a, b in zip(lo, hi)]
    n = chain.dof
    om, col, j2 = np.zeros(n), np.zeros(n), 0.0
    data = chain.create_data()
    for q in itertools.product(*axes):
        q = np.array(q)
        om = np.maximum(om, np.abs(chain.gravity_torque(q, data=data)))
        J = chain.jacobian(q, data=data)
        col = np.maximum(col, np.abs(J).max(axis=0))
        j2 = max(j2, float(np.max(np.sum(J * J, axis=0))))
    return om, col, j2


@pytest.fixture(scope="module")
def peaked_chain(tmp_path_factory):
    """Three joints about parallel horizontal axes, a heavy distal mass on long links, limits
    around the stretched pose: |g_1| peaks sharply inside the box at the horizontal pose."""
    path = tmp_path_factory.mktemp("urdf") / "peaked.urdf"
    joints = [("revolute", (0, 0, 0), (0, 0, 0), (0, 1, 0), -2.6, 0.4, 0.2, (0, 0, 0.2)),
              ("revolute", (0, 0, 0.4), (0, 0, 0), (0, 1, 0), -1.2, 1.9, 0.2, (0, 0, 0.2)),
              ("revolute", (0, 0, 0.4), (0, 0, 0), (0, 1, 0), -1.7, 1.3, 3.0, (0, 0, 0.5))]
    return UrdfChain(chain_urdf(path, joints, tip=(0, 0, 0.5)), "tip", ("x", "z"))


@pytest.mark.slow
@pytest.mark.parametrize("which", ["peaked", "odd"])
def test_proven_bounds_bracket_a_dense_grid_and_beat_a_coarse_sample(which, peaked_chain, odd_chain):
    from bilateral.model.robots.suprema import robot_suprema

    chain = peaked_chain if which == "peaked" else odd_chain
    pb = proven_bounds(chain.kinematic_tree(), rtol=0.01)
    assert pb.complete
    om, col, j2 = _grid_maxima(chain, 25 if which == "peaked" else 13)
    for b, grid in zip((*pb.omega, *pb.column, pb.jacobian2), (*om, *col, j2)):
        assert grid <= b.proven * (1 + 1e-12) + 1e-12  # (Pinocchio rounds an exact 0 to ~1e-15)
        assert b.attained <= b.proven <= 1.01 * b.attained + 1e-9
    if which == "peaked":
        # the coarse sample misses the gravity peak by more than the proven gap
        coarse = robot_suprema(chain, samples=8, refine=0)
        assert coarse.omega[0] < 0.95 * pb.omega[0].attained
        assert pb.omega[0].proven >= om[0] >= coarse.omega[0]


@pytest.mark.slow
def test_the_gap_shrinks_with_the_tolerance(peaked_chain):
    tree = peaked_chain.kinematic_tree()
    loose, tight = proven_bounds(tree, rtol=0.2), proven_bounds(tree, rtol=0.002)
    assert loose.complete and tight.complete
    assert tight.worst_gap <= 0.002 < 0.2
    assert loose.worst_gap <= 0.2 and tight.boxes > loose.boxes
    for a, b in zip((*loose.omega, *loose.column), (*tight.omega, *tight.column)):
        assert b.proven <= a.proven + 1e-12 or b.proven <= 1.002 * b.attained + 1e-9


@pytest.mark.slow
def test_an_exhausted_budget_still_gives_proven_but_looser_bounds(peaked_chain):
    tree = peaked_chain.kinematic_tree()
    full = proven_bounds(tree, rtol=0.001)
    cut = proven_bounds(tree, rtol=0.001, max_boxes=20)
    assert not cut.complete and "budget exhausted" in cut.describe()
    for a, b in zip((*cut.omega, *cut.column, cut.jacobian2), (*full.omega, *full.column, full.jacobian2)):
        assert a.proven >= b.attained  # still an upper bound of what is attained


def test_invalid_tolerance_is_refused():
    tree = KinematicTree.from_planar(PlanarChain((0.4, 0.3), (1.0, 1.0)))
    for bad in (0, -0.1, float("nan"), "1%"):
        with pytest.raises(ValueError, match="rtol"):
            proven_bounds(tree, rtol=bad)


@pytest.mark.slow
def test_the_disk_cache_returns_the_same_bounds_and_ignores_a_malformed_file(tmp_path, monkeypatch, peaked_chain):
    from bilateral.model.robots import bounds_cache

    monkeypatch.setattr(bounds_cache, "_folder", lambda: tmp_path)
    tree = peaked_chain.kinematic_tree()
    args = {"rtol": 0.01, "max_boxes": 10_000, "samples": 256, "seed": 0}
    key = bounds_cache.cache_key(tree, **args)
    assert bounds_cache.load(key) is None
    computed = proven_bounds(tree, **args)
    bounds_cache.store(key, computed)
    back = bounds_cache.load(key)
    assert back is not None and back.cached and "cached" in back.describe()
    for a, b in zip((*back.omega, *back.column, back.jacobian2), (*computed.omega, *computed.column,
                                                                computed.jacobian2)):
        assert a == b
    # another tolerance, or other constants, are other keys
    assert bounds_cache.cache_key(tree, **(args | {"rtol": 0.02})) != key
    heavier = KinematicTree(**{**tree.__dict__, "masses": tree.masses * 1.001})
    assert bounds_cache.cache_key(heavier, **args) != key
    # a damaged file is ignored, never trusted
    (tmp_path / f"{key}.json").write_text('{"omega": [1, 2], "__import__": "os"}')
    assert bounds_cache.load(key) is None
