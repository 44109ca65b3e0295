"""URDF manipulators through Pinocchio against the closed-form planar model (Section 6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from bilateral.model.robots.planar import PlanarChain
from bilateral.model.robots.urdf import UrdfChain, UrdfError

DATA = Path(__file__).parents[1] / "data"


@pytest.mark.parametrize("name,n", [("planar2r", 2), ("planar3r", 3)])
def test_urdf_terms_equal_the_closed_form_planar_model(name, n):
    # the paper's arms as URDFs (point masses at the distal ends, joints about +Z, gravity -Y)
    urdf = UrdfChain(str(DATA / f"{name}.urdf"), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    planar = PlanarChain((0.38,) * n, (0.3,) * n, 9.81)
    assert (urdf.dof, urdf.task_dim) == (planar.dof, planar.task_dim)
    rng = np.random.default_rng(1)
    for _ in range(100):
        q, qd = rng.uniform(-np.pi, np.pi, n), rng.normal(size=n)
        for label, a, b in zip(["M", "C", "G", "X", "J", "Jdot"], urdf.terms(q, qd), planar.terms(q, qd)):
            assert np.allclose(a, b, rtol=0, atol=1e-10), label


def test_urdf_mdot_minus_2c_is_skew():
    urdf = UrdfChain(str(DATA / "planar3r.urdf"), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    rng = np.random.default_rng(2)
    q, qd = rng.uniform(-np.pi, np.pi, 3), rng.normal(size=3)
    h = 1e-6
    Mdot = (urdf.terms(q + h * qd, qd)[0] - urdf.terms(q - h * qd, qd)[0]) / (2 * h)
    S = Mdot - 2 * urdf.terms(q, qd)[1]
    assert np.allclose(S, -S.T, atol=1e-8)


def test_urdf_limits_are_read():
    urdf = UrdfChain(str(DATA / "planar2r.urdf"), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    assert np.allclose(urdf.effort_limits, [20.0, 20.0])
    lo, hi = urdf.position_limits
    assert np.allclose(lo, -3.14159265) and np.allclose(hi, 3.14159265)


def test_urdf_errors_name_the_file_and_the_element(tmp_path):
    with pytest.raises(UrdfError, match="no such URDF file"):
        UrdfChain(str(tmp_path / "missing.urdf"), "tip")
    with pytest.raises(UrdfError, match="no frame 'gripper'"):
        UrdfChain(str(DATA / "planar2r.urdf"), "gripper")
    with pytest.raises(UrdfError, match="task_axes"):
        UrdfChain(str(DATA / "planar2r.urdf"), "end_effector", ("x", "w"))
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(UrdfError, match=r"bad\.urdf: the URDF does not parse"):
        UrdfChain(str(bad), "a")


@pytest.mark.slow
def test_paper_s1_through_the_urdf_arms_matches_the_planar_kernel():
    # the closed loop driven by Pinocchio's terms of the URDF arms against the compiled kernel
    # with the closed-form planar model: the same trajectory to 1e-8 m

    from bilateral.config.scenario import load_scenario
    from bilateral.sim.reference import ReferenceLoop
    from bilateral.sim.run import simulate

    sc = load_scenario("paper-s1").with_changes({"duration": 3.0, "solver.method": "rk4"})
    res = simulate(sc, progress=False)
    gravity = (0.0, -9.81, 0.0)
    loop = ReferenceLoop(sc, res.plan,
                         local=UrdfChain(str(DATA / "planar2r.urdf"), "end_effector", ("x", "y"), gravity),
                         remote=UrdfChain(str(DATA / "planar3r.urdf"), "end_effector", ("x", "y"), gravity))
    _, Y = loop.run()
    rows = Y[res.plan.record_index]
    X = np.array([np.concatenate([loop.local.terms(r[:2], r[2:4])[3], loop.remote.terms(r[4:7], r[7:10])[3]])
                  for r in rows])
    tr = res.trajectory
    ours = np.stack([tr["local_x"], tr["local_y"], tr["remote_x"], tr["remote_y"]], axis=1)
    assert np.max(np.abs(X - ours)) < 1e-8


def test_two_datas_of_one_model_hold_independent_terms():
    # Pinocchio's rule (issue #8): one model, one Data per computation. Terms computed in one
    # Data stay valid while another robot on the same model computes in its own.
    chain = UrdfChain(str(DATA / "planar3r.urdf"), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    planar = PlanarChain((0.38,) * 3, (0.3,) * 3, 9.81)
    first, second = chain.create_data(), chain.create_data()
    q1, qd1 = np.array([0.3, -0.4, 1.1]), np.array([0.5, -0.2, 0.1])
    q2, qd2 = np.array([-1.2, 0.7, 0.2]), np.array([-0.3, 0.9, 0.4])
    views = chain.raw_terms(first, q1, qd1)  # Pinocchio's buffers, not copies
    chain.raw_terms(second, q2, qd2)
    chain.terms(q2, qd2)  # and a convenience call with its own fresh Data
    M_upper, C, G, X3, J6, _ = views
    M, C1, G1, X1, J1, _ = planar.terms(q1, qd1)
    assert np.allclose(np.triu(M_upper), np.triu(M), atol=1e-12)
    assert np.allclose(C, C1, atol=1e-12) and np.allclose(G, G1, atol=1e-12)
    assert np.allclose(X3[:2], X1, atol=1e-12) and np.allclose(J6[:2], J1, atol=1e-12)


def test_computations_leave_the_chain_unchanged_and_suprema_are_cached_by_description(tmp_path):
    chain = UrdfChain(str(DATA / "planar2r.urdf"), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    before = dict(vars(chain))
    chain.terms([0.1, 0.2], [0.3, 0.4])
    chain.link_points([0.1, 0.2])
    bounds = chain.gravity_bounds()
    assert vars(chain).keys() == before.keys() and all(vars(chain)[k] is v for k, v in before.items())
    # the same description (path, bytes, frame, axes, gravity) shares one estimate
    again = UrdfChain(str(DATA / "planar2r.urdf"), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    assert again == chain and again.suprema() is chain.suprema()
    # Property 4 for the paper's 2R arm: Omega = g (m1 + m2) l1 + g m2 l2 ... per joint, stretched
    g, m, l = 9.81, 0.3, 0.38
    assert np.allclose(bounds, [g * m * l * 3, g * m * l], rtol=1e-6)
    # a byte-identical copy is another file: equal bytes, but its own description
    copy = tmp_path / "planar2r.urdf"
    copy.write_bytes((DATA / "planar2r.urdf").read_bytes())
    other = UrdfChain(str(copy), "end_effector", ("x", "y"), (0.0, -9.81, 0.0))
    assert other.source_sha256 == chain.source_sha256 and other != chain
    assert np.array_equal(other.gravity_bounds(), bounds)
