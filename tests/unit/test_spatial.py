"""The URDF path (the core's kinematic trees per right-hand side) against planar chains in closed form."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from bilateral.config.scenario import load_scenario
from bilateral.sim.run import simulate

DATA = Path(__file__).parents[1] / "data"


@pytest.mark.slow
def test_paper_s1_through_urdf_arms_matches_the_planar_kernel_to_1e8_m():
    # the cross-check: the same trajectory to 1e-8 m, over the whole 150 s run
    # the RK4 paths (the adaptive ones: tests/unit/test_rosenbrock.py)
    urdf = load_scenario(DATA / "paper-s1-urdf.toml").with_changes({"solver.method": "rk4"})
    planar = load_scenario("paper-s1").with_changes({"solver.method": "rk4"})
    a, b = simulate(urdf, progress=False), simulate(planar, progress=False)
    assert a.status == b.status == "finished"
    assert a.step == b.step
    assert a.trajectory.columns == b.trajectory.columns
    assert np.abs(a.trajectory.positions("local") - b.trajectory.positions("local")).max() < 1e-8
    assert np.abs(a.trajectory.positions("remote") - b.trajectory.positions("remote")).max() < 1e-8
    # every recorded quantity (torques, STE, V) agrees, not only the positions
    assert np.nanmax(np.abs(a.trajectory.data - b.trajectory.data)) < 1e-8


def test_urdf_path_stops_with_a_status_when_a_joint_rate_exceeds_the_bound():
    sc = load_scenario("panda-wall")
    sc = replace(sc, duration=5.0, solver=replace(sc.solver, divergence_rate=0.05))
    res = simulate(sc, progress=False)
    assert res.status == "diverged"
    assert "a joint rate exceeded 0.05 rad/s" in res.message
    assert 0 < len(res.trajectory) < 500 and np.isfinite(res.trajectory.data).all()


def test_urdf_path_stops_on_a_non_finite_state():
    sc = replace(load_scenario("panda-wall"), duration=1.0)
    bad = replace(sc, local=replace(sc.local, qd0=(float("nan"), 0.0, 0.0)))
    res = simulate(bad, progress=False)
    assert res.status == "diverged" and "non-finite state" in res.message


@pytest.mark.slow
def test_urdf_path_matches_the_independent_numpy_loop_in_3d_with_contact():
    # the NumPy reference loop (its own delay line, pinv null space, NumPy control law,
    # UrdfChain.terms) against the compiled core, 3-D task space, the table touched
    from bilateral.model import forces as fo
    from bilateral.sim.reference import ReferenceLoop

    sc = load_scenario("panda-wall").with_changes({"solver.method": "rk4"})  # the reference loop is RK4's
    table = replace(sc.environment, position=0.585)  # 5 mm below the Panda hand's start
    sc = replace(sc, duration=1.5, environment=table, operator_z=fo.ConstantForce(-2.0),
                 operator_x=fo.ConstantForce(0.0), operator_y=fo.ConstantForce(0.0))
    res = simulate(sc, progress=False)
    assert res.contact_events >= 1 and res.trajectory["penetration"].max() > 0
    _t, states = ReferenceLoop(sc, res.plan).run()
    n, m = sc.local.dof, sc.remote.dof
    rec = res.plan.record_index
    q_ref = states[rec][:, :2 * n + 2 * m]
    tr = res.trajectory
    q_run = np.concatenate([tr.block("local_q", n), tr.block("local_qd", n), tr.block("remote_q", m),
                            tr.block("remote_qd", m)], axis=1)
    assert np.abs(q_run - q_ref).max() < 1e-9


def test_lyapunov_v1_v3_of_a_3d_urdf_run_match_an_independent_numpy_evaluation():
    from bilateral.analysis.lyapunov import reference_v1_v3

    sc = replace(load_scenario("panda-wall"), duration=2.0)
    res = simulate(sc, progress=False)
    v1, v3 = reference_v1_v3(sc, res.trajectory)
    assert np.allclose(res.trajectory["lyapunov_v1"], v1, rtol=1e-9, atol=1e-12)
    assert np.allclose(res.trajectory["lyapunov_v3"], v3, rtol=1e-9, atol=1e-12)
    assert v1.max() > 1e-4 and v3.max() > 1e-4  # both parts are exercised by the push


def _joint_states(res, n, m):
    tr = res.trajectory
    return np.concatenate([tr.block("local_q", n), tr.block("local_qd", n), tr.block("remote_q", m),
                           tr.block("remote_qd", m)], axis=1)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["haptic-haptic", "panda-panda"])
def test_two_robots_from_one_urdf_file_match_the_independent_numpy_loop(name):
    # issue #8: both sides load the same file, hence share one model; each must still run on
    # its own buffers (the compiled tree terms here). The reference loop computes each robot's
    # terms with Pinocchio, on a Data of its own.
    from bilateral.sim.reference import ReferenceLoop

    sc = load_scenario(DATA / f"{name}.toml").with_changes({"solver.method": "rk4"})  # as the reference loop
    assert sc.local.urdf == sc.remote.urdf
    res = simulate(sc, progress=False)
    assert res.status == "finished"
    # the robots start apart (0.1 rad in several joints) and the operator moves the local one
    err = np.linalg.norm(res.trajectory.positions("local") - res.trajectory.positions("remote"), axis=1)
    assert err[0] > 0.02 and err.min() > 1e-3
    _, states = ReferenceLoop(sc, res.plan).run()
    n, m = sc.local.dof, sc.remote.dof
    q_ref = states[res.plan.record_index][:, :2 * n + 2 * m]
    # the same model in another implementation (NumPy loop, pinv null space): round-off only,
    # measured 3e-15 rad (haptic, 450 steps) and 8e-17 rad (Panda, 700 steps); with the two
    # robots on one shared Data the difference was 0.87 rad
    assert np.abs(_joint_states(res, n, m) - q_ref).max() < 1e-11


def test_a_same_file_pair_runs_exactly_as_a_pair_of_byte_identical_copies(tmp_path):
    sc = load_scenario(DATA / "haptic-haptic.toml")
    copy = tmp_path / "haptic3-copy.urdf"
    copy.write_bytes(Path(sc.remote.urdf).read_bytes())
    two_files = replace(sc, remote=replace(sc.remote, urdf=str(copy)))
    a, b = simulate(sc, progress=False), simulate(two_files, progress=False)
    assert a.status == b.status == "finished"
    # same model values, same operations: bit for bit (NaN-free columns compared exactly)
    np.testing.assert_array_equal(a.trajectory.data, b.trajectory.data)


def test_the_compiled_rk4_loop_runs_alike_in_one_call_and_in_many_chunks():
    # the progress bar's chunks (calls of the core's RK4 that carry y, the delay line and the
    # counters) change nothing, through a located table contact
    from bilateral.model import forces as fo
    from bilateral.sim.plan import compile_plan
    from bilateral.sim.run import run_plan

    sc = load_scenario("panda-wall").with_changes({"solver.method": "rk4"})
    sc = replace(sc, duration=1.0, environment=replace(sc.environment, position=0.585),
                 operator_z=fo.ConstantForce(-2.0), operator_x=fo.ConstantForce(0.0), operator_y=fo.ConstantForce(0.0))
    plan = compile_plan(sc)
    trees = (sc.local.chain().kinematic_tree(), sc.remote.chain().kinematic_tree())
    one = run_plan(plan, chunks=1, trees=trees)
    many = run_plan(plan, chunks=37, trees=trees)
    status, _, a, steps, _, events, _ = one
    assert events >= 1  # a contact event located
    assert (status, steps, events) == (many[0], many[3], many[5]) and status == "finished"
    assert a.shape[0] == plan.record_index.shape[0] and np.array_equal(a, many[2])
