"""The rigid-body terms of a revolute/prismatic tree (bilateral.model.robots.tree_dynamics) against
Pinocchio, the planar closed forms and finite differences, and the compiled core's against
them bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bilateral.model.robots.kinematic_tree import KinematicTree
from bilateral.model.robots.planar import PlanarChain
from bilateral.model.robots.tree_dynamics import pack_tree, tree_terms_into, tree_work_size

ROBOTS = "src/bilateral/scenarios/robots"


def _terms(tree, q, qd):
    n = tree.dof
    tf, ti = pack_tree(tree)
    out = (np.full((n, n), np.nan), np.full((n, n), np.nan), np.full(n, np.nan), np.full(3, np.nan),
           np.full((6, n), np.nan), np.full((6, n), np.nan))
    tree_terms_into(tf, ti, np.asarray(q, float), np.asarray(qd, float), *out, np.full(tree_work_size(n), np.nan))
    return out


# ------------------------------------------------------------------ against the planar closed forms
@pytest.mark.parametrize("kind", ["planar", "planar-rods"])
def test_the_tree_of_a_planar_chain_has_its_closed_form_terms(kind):
    chain = PlanarChain((0.5, 0.4, 0.3), (1.0, 2.0, 3.0), 9.81, kind)
    tree = KinematicTree.from_planar(chain)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        M, C, G, X, J, Jd = chain.terms(q, qd)
        Mt, Ct, Gt, X3, J6, Jd6 = _terms(tree, q, qd)
        scale = np.abs(M).max()
        assert np.abs(Mt - M).max() < 1e-13 * scale
        assert np.abs(Ct - C).max() < 1e-12 * scale
        assert np.abs(Gt - G).max() < 1e-12 * np.abs(G).max()
        assert np.abs(X3[:2] - X).max() < 1e-14 and X3[2] == 0.0
        assert np.abs(J6[:2] - J).max() < 1e-14 and np.abs(Jd6[:2] - Jd).max() < 1e-13
        # the angular rows of a planar chain: every joint turns about z
        assert np.array_equal(J6[5], np.ones(3)) and not np.any(J6[3:5]) and not np.any(Jd6[3:])


# ------------------------------------------------------------------------------ against Pinocchio
pin = pytest.importorskip("pinocchio")
from bilateral.model.robots.urdf import UrdfChain  # noqa: E402
from urdf_chains import ODD_JOINTS, chain_urdf  # noqa: E402

# the odd chain with full inertia tensors (products of inertia, unequal moments)
TENSORS = [(0.02, 0.001, -0.002, 0.03, 0.0015, 0.025), (0.011, -0.001, 0.0, 0.009, 0.002, 0.014),
           (0.004, 0.0, 0.0005, 0.006, 0.0, 0.005), (0.003, 0.0002, 0.0001, 0.002, -0.0003, 0.0025)]


def _inertial(mass, xyz, rpy, i):
    return (f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{mass}"/><inertia ixx="{i[0]}" ixy="{i[1]}" '
            f'ixz="{i[2]}" iyy="{i[3]}" iyz="{i[4]}" izz="{i[5]}"/></inertial>')


def _joint(name, kind, parent, child, xyz, rpy, axis="0 0 1"):
    limit = '<limit lower="-2" upper="2" effort="10" velocity="2"/>' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>{limit}</joint>')


# a branching tree: a side branch (prismatic) off the first body, a massive link fixed in the
# middle of the arm (merged into its parent body), rotated inertial frames, the tip two joints on
BRANCHED = "".join([
    '<robot name="branched"><link name="base"/>',
    f'<link name="l0">{_inertial(1.5, "0.02 0 0.1", "0.1 0.2 0.3", TENSORS[0])}</link>',
    f'<link name="l1">{_inertial(0.8, "0.15 0.01 0", "0 0.4 0", TENSORS[1])}</link>',
    f'<link name="side">{_inertial(0.6, "0.05 0.02 0", "0.3 0 0", TENSORS[2])}</link>',
    f'<link name="mid">{_inertial(0.7, "0.0 0.03 0.02", "0 0 0.5", TENSORS[3])}</link>',
    f'<link name="l3">{_inertial(0.4, "0 0 0.08", "0 0 0", TENSORS[1])}</link>',
    '<link name="tip"/>',
    _joint("j0", "revolute", "base", "l0", "0 0 0.1", "0 0 0"),
    _joint("j1", "revolute", "l0", "l1", "0 0 0.2", "0.3 -0.2 0.1", "0 1 0"),
    _joint("j2", "prismatic", "l0", "side", "0.1 0 0.05", "0 0 0.4", "1 0 0"),
    _joint("fix", "fixed", "l1", "mid", "0.3 0 0", "0 0.2 0"),
    _joint("j3", "revolute", "mid", "l3", "0.05 0 0", "0 0 0", "0.6 0 0.8"),
    _joint("tip_joint", "fixed", "l3", "tip", "0 0.02 0.15", "0 0 0"),
    '</robot>'])


@pytest.fixture(scope="module")
def chains(tmp_path_factory):
    folder = tmp_path_factory.mktemp("urdf")
    path = folder / "odd_tensors.urdf"
    odd = chain_urdf(path, [(*j, t) for j, t in zip(ODD_JOINTS, TENSORS)])
    (folder / "branched.urdf").write_text(BRANCHED)
    return {"panda": UrdfChain(f"{ROBOTS}/panda.urdf", "panda_hand"),
            "haptic": UrdfChain(f"{ROBOTS}/haptic3.urdf", "stylus_tip"),
            "odd": UrdfChain(odd, "tip", ("x", "y", "z")),
            "odd-xz": UrdfChain(odd, "tip", ("x", "z")),
            "planar3r": UrdfChain(str(Path(__file__).parents[1] / "data" / "planar3r.urdf"), "end_effector", ("x", "y"),
                                  (0.0, -9.81, 0.0)),
            "branched": UrdfChain(str(folder / "branched.urdf"), "tip", ("x", "y", "z"))}


@pytest.mark.parametrize("which", ["panda", "haptic", "odd", "odd-xz", "planar3r", "branched"])
def test_tree_terms_equal_pinocchios_to_round_off(which, chains):
    # M (crba), C (computeCoriolisMatrix: the Christoffel-consistent factorisation, not merely one
    # with a skew Mdot - 2C), g, the frame's position, Jacobian and its time variation
    chain = chains[which]
    tree = chain.kinematic_tree()
    if which == "branched":  # the side branch is its own subtree, off the end effector's path
        assert tree.parents == (-1, 0, 1, 0) and tree.ancestors == (0, 1, 2)  # depth first: j0, j1, j3, j2
    data = chain.create_data()
    rng = np.random.default_rng(5)
    for _ in range(30):
        q = rng.uniform(tree.lower, tree.upper)
        qd = rng.uniform(-3.0, 3.0, tree.dof)
        Mu, Cp, Gp, X3p, J6p, Jd6p = (np.array(a) for a in chain.raw_terms(data, q, qd))
        Mp = np.triu(Mu) + np.triu(Mu, 1).T
        M, C, G, X3, J6, Jd6 = _terms(tree, q, qd)
        scale = np.abs(Mp).max()
        assert np.abs(M - Mp).max() < 1e-13 * scale
        assert np.abs(C - Cp).max() < 1e-12 * scale * max(1.0, np.abs(qd).max())
        assert np.abs(G - Gp).max() < 1e-12 * max(1.0, np.abs(Gp).max())
        assert np.abs(X3 - X3p).max() < 1e-14
        assert np.abs(J6 - J6p).max() < 1e-13 and np.abs(Jd6 - Jd6p).max() < 1e-12


@pytest.mark.parametrize("which", ["panda", "odd", "branched"])
def test_jacobian_and_its_time_variation_are_the_derivatives_of_the_point(which, chains):
    # finite differences along qd, independent of Pinocchio: Xdot = J qd, d(J)/dt = Jdot,
    # Mdot = C + C^T
    tree = chains[which].kinematic_tree()
    rng = np.random.default_rng(6)
    eps = 1e-6
    for _ in range(5):
        q = rng.uniform(tree.lower, tree.upper)
        qd = rng.uniform(-2.0, 2.0, tree.dof)
        M, C, _, _, J6, Jd6 = _terms(tree, q, qd)
        plus, minus = _terms(tree, q + eps * qd, qd), _terms(tree, q - eps * qd, qd)
        assert np.abs((plus[3] - minus[3]) / (2 * eps) - J6[:3] @ qd).max() < 1e-8
        assert np.abs((plus[4] - minus[4]) / (2 * eps) - Jd6).max() < 1e-7
        assert np.abs((plus[0] - minus[0]) / (2 * eps) - C - C.T).max() < 1e-7 * max(1.0, np.abs(M).max())


# ----------------------------------------------------------------- the Python terms and the core's
@pytest.mark.parametrize("which", ["panda", "odd", "branched"])
def test_tree_terms_evaluator_and_core_are_bit_identical_to_tree_terms_into(which, chains):
    # TreeTerms.evaluate (the core on one sample), the core's batch and the plain-Python
    # tree_terms_into give the same bits; evaluate returns its own buffers, overwritten
    from bilateral import _core
    from bilateral.model.robots.tree_dynamics import TreeTerms

    tree = chains[which].kinematic_tree()
    tf, ti = pack_tree(tree)
    evaluator = TreeTerms(tree)
    rng = np.random.default_rng(7)
    Q = rng.uniform(tree.lower, tree.upper, (10, tree.dof))
    Qd = rng.uniform(-3.0, 3.0, (10, tree.dof))
    batch = _core.tree_terms(tf, ti, Q, Qd)
    first = evaluator.evaluate(Q[0], Qd[0])
    assert first is evaluator.buffers
    for k in range(len(Q)):
        mine = _terms(tree, Q[k], Qd[k])
        one = evaluator.evaluate(list(Q[k]), list(Qd[k]))
        for name, a, b, c in zip(["M", "C", "g", "X3", "J6", "Jd6"], mine, batch, one, strict=True):
            assert np.isfinite(a).all(), name
            np.testing.assert_array_equal(a, b[k], err_msg=name)
            np.testing.assert_array_equal(c, b[k], err_msg=name)
    np.testing.assert_array_equal(first[0], batch[0][-1])  # the buffers hold the last state
