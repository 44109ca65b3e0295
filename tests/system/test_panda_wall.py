"""The shipped spatial scenario: a Franka Panda teleoperated from a 3-DOF haptic arm in a 3-D
task space (shortened runs; the full 60 s run belongs to ``make reproduce``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from bilateral.analysis.paper import check_claims
from bilateral.analysis.stability import certify, tune
from bilateral.analysis.summary import summarize
from bilateral.config.scenario import load_scenario
from bilateral.model import forces as fo
from bilateral.sim.run import simulate
from bilateral.sim.trajectory import position_error


@pytest.fixture(scope="module")
def free_run():
    return simulate(replace(load_scenario("panda-wall"), duration=8.0), progress=False)


def test_panda_wall_records_the_3d_task_space(free_run):
    tr = free_run.trajectory
    assert free_run.status == "finished"
    assert tr.task_axes == ("x", "y", "z")
    assert {"local_z", "remote_z", "operator_fz", "env_fz", "coordination_fz"} <= set(tr.columns)
    # recorded positions are Pinocchio's frame positions at the recorded joint angles
    sc = free_run.scenario
    i = len(tr) // 2
    q_r = tr.block("remote_q", 7)[i]
    assert np.allclose(sc.remote.chain().link_points(q_r)[-1], tr.positions("remote")[i], atol=1e-12)


def test_free_motion_converges_after_the_operators_push(free_run):
    tr = free_run.trajectory
    err = position_error(tr)
    assert err[0] == pytest.approx(0.0297, abs=5e-4)  # the haptic starts 3 cm above the Panda hand
    assert err.max() > 0.03  # the push moves them apart ...
    assert err[-1] < 2e-4  # ... and they come back together within 4 s of its end (0.01 mm at 10 s in full runs)
    ste = np.linalg.norm(tr.block("ste", 7), axis=1)
    assert ste[-1] < 1e-4 < ste[0]


def test_contact_error_is_bounded_and_the_table_force_balances_the_operator():
    sc = load_scenario("panda-wall")
    press = fo.PiecewiseLinearForce(((0.0, 0.0), (1.0, -1.0), (6.0, -1.0), (7.0, 0.0)))
    sc = replace(sc, duration=12.0, operator_x=fo.ConstantForce(0.0), operator_y=fo.ConstantForce(0.0),
                 operator_z=press)
    res = simulate(sc, progress=False)
    tr = res.trajectory
    assert res.status == "finished" and res.contact_events >= 1
    contact = tr["penetration"] > 0
    assert contact.any()
    err = position_error(tr)
    assert err[contact].max() < 0.2
    # in steady contact the table carries the operator's push: F_env,z -> -F_op,z = 1 N
    steady = (tr.t > 5.0) & (tr.t < 6.0)
    assert np.all(np.abs(tr["env_fz"][steady] - 1.0) < 0.1)
    # the Panda stays on the table top (penetration of order F / k = 0.1 mm)
    assert tr["penetration"].max() < 5e-4
    # after the release the error shrinks again
    assert err[-1] < 0.2 * err[contact].max()


def test_panda_wall_certificate_uses_proven_bounds_and_the_per_joint_form_of_38():
    cert = certify(load_scenario("panda-wall"))
    # every joint's limit exceeds its own (proven) gravity load (Property 4 per joint)
    assert all(c.holds for c in cert.conditions if c.name.startswith("gravity"))
    _local, remote = cert.robots
    assert remote.dof == 7 and remote.task_dim == 3
    assert remote.bounds_kind == "proven" and "proven by interval branch-and-bound" in remote.method
    # Panda joint 2 carries the largest gravity load, proven below its 87 N m limit, and the
    # attained value is within the 1 % gap of the proven one
    assert int(np.argmax(remote.omega)) == 1 and 50.0 < remote.omega_max < 87.0
    assert remote.omega_attained[1] <= remote.omega[1] <= 1.01 * remote.omega_attained[1] + 1e-12
    # the paper's (38) needs B_min > Omega_max across joints: the wrist's 12 N m against joint 2's
    # ~57 N m leaves no gain; the per-joint form keeps each joint's own limit and leaves a positive bound
    c38 = next(c for c in cert.conditions if c.name == "(38)")
    c38j = next(c for c in cert.conditions if c.name == "(38) per joint")
    assert c38.bound < 0 and not c38.required
    assert c38j.required and 0 < c38j.bound < 1.0
    # the scenario's gains (phi = 20) are far above it: not certified, and the verdict says why
    assert not cert.holds and cert.verdict.startswith("Theorem 1 is not certified")
    assert "(38) per joint" in cert.verdict


def test_tune_finds_gains_for_panda_wall_with_the_per_joint_form():
    tuned, cert = tune(load_scenario("panda-wall"))
    assert cert.holds and cert.proof
    assert cert.verdict.startswith("Theorem 1 holds with (38) per joint")
    phi = tuned.controller.phi[0]
    assert phi == pytest.approx(cert.quantities["bound38_per_joint"] / 1.05, rel=1e-12)
    assert cert.quantities["bound38"] < 0  # the paper's form certifies no phi at all


def test_panda_wall_claims_report_a_run_too_short_to_judge(free_run):
    claims = check_claims("panda-wall", free_run.trajectory, summarize(free_run))
    free, contact, ste, _after = claims
    assert not free.holds and "the run ends at 8 s" in free.measured
    assert not contact.holds and contact.measured == "no contact"
    assert not ste.holds and float(ste.measured.split()[0]) < 1e-4  # |STE| 3.5e-5 at 8 s, 1e-6 by 15 s


def test_manipulability_subtask_on_seven_joints_raises_the_pandas_manipulability():
    from bilateral.config.scenario import SubtaskSpec

    sc = replace(load_scenario("panda-wall"), duration=10.0)
    det = {}
    for kind, st in (("manipulability", SubtaskSpec("manipulability", gain=30.0)), ("none", SubtaskSpec("none"))):
        res = simulate(replace(sc, subtask=st), progress=False)
        assert res.status == "finished"
        det[kind] = res.trajectory["remote_manip_det"]
        ste = np.linalg.norm(res.trajectory.block("ste", 7), axis=1)
        assert ste[-1] < 1e-4
    # same start, same task-space motion; the null-space motion climbs the manipulability gradient
    assert det["manipulability"][0] == det["none"][0]
    assert det["manipulability"][-1] > 1.01 * det["none"][-1]


def test_sweep_points_of_panda_wall_vary_a_per_axis_gain_and_the_panda_torque_limits():
    from bilateral.batch.sweep import base_table, make_spec, run_batch

    sc = replace(load_scenario("panda-wall"), duration=2.0)
    spec = make_spec(base_table(sc), ["controller.phi=10,20"], ["remote.torque_limit=100"], None)
    rows = run_batch(spec.base, spec.axes, spec.points())
    assert [r["controller.phi"] for r in rows] == [10, 20]
    assert all(r["status"] == "bounded" for r in rows)  # 2 s: still converging, not diverged
    # a stiffer coordination closes the gap faster after the push
    assert rows[1]["final_position_error"] < rows[0]["final_position_error"]
    # the override reached the certificate: with B_min = 100 N m > Omega_max = 57 N m on the
    # Panda, (38) has a positive bound again and only (31) and (38) themselves fail
    for r in rows:
        assert r["theorem1_verdict"].startswith("Theorem 1 is not certified: (31) local, (31) remote, (38)")


@pytest.mark.slow
def test_compare_runs_the_baselines_on_the_urdf_robots_and_plots_every_task_axis(tmp_path):
    from PIL import Image

    from bilateral.batch.compare import CONTROLLER_VARIANTS, compare, write_comparison

    sc = replace(load_scenario("panda-wall"), duration=1.0)
    variants = [v for v in CONTROLLER_VARIANTS if v != "pd-joint"]  # the haptic arm and the Panda differ
    results = compare(sc, variants)
    assert all(r.status == "finished" for r in results.values())
    # P+D uses phi as K_p: with the error still small after 1 s both laws are nearly linear
    e = {k: position_error(r.trajectory)[-1] for k, r in results.items()}
    assert e["pd"] == pytest.approx(e["npd"], rel=0.05)
    paths = write_comparison(sc, results, tmp_path)
    positions = next(p for p in paths if p.name == "compare_positions.png")
    with Image.open(positions) as im:
        assert im.size[1] > im.size[0] * 0.6  # three stacked panels (x, y, z)


@pytest.mark.slow
def test_no_gains_certify_panda_wall_at_1_khz_with_a_spring_above_1_n_per_m():
    # (31) sigma_k >= 2 T beta_k J2_k phi and (ZOH) h sigma_k mu_k <= 1 cap phi <= 1 / (h mu_k 2 T
    # beta_k J2_k) whatever the width of P: at the paper's T = 0.4 s the fastest certified
    # gains give a spring of about 1 N/m (docs/panda-wall.md, "Certified gains")
    for width in (1.0, 0.2, 0.05):
        tuned, cert = tune(load_scenario("panda-wall").with_changes({"controller.width": width}), rate=1000)
        assert cert.holds and tuned.controller.phi[0] < 1.0
    assert cert.quantities["tune_limited_by"].startswith("(ZOH)")


@pytest.fixture(scope="module")
def lan_run():
    return simulate(load_scenario("panda-wall-lan"), progress=False)


def test_panda_wall_lan_is_certified_continuous_and_at_1_khz():
    sc = load_scenario("panda-wall-lan")
    continuous, sampled = certify(sc), certify(sc, rate=1000)
    assert continuous.holds and continuous.proof
    assert sampled.holds and not sampled.proof  # lambda of (ZOH) is sampled
    assert {c.name for c in sampled.conditions if c.name.startswith("(ZOH)")} == {"(ZOH) local", "(ZOH) remote"}
    # the coupling bends at 5 cm: a 10 N/m spring whose force stays below phi w pi/2 = 0.79 N
    assert sc.controller.width == 0.05 and continuous.shaping_bound == pytest.approx(0.05 * np.pi / 2, rel=1e-15)


def test_panda_wall_lan_keeps_every_claim_of_panda_wall(lan_run):
    claims = check_claims("panda-wall-lan", lan_run.trajectory, summarize(lan_run))
    assert len(claims) == 4 and all(c.holds for c in claims), [c.measured for c in claims if not c.holds]
    err = position_error(lan_run.trajectory)
    assert err[lan_run.trajectory["penetration"] > 0].max() < 0.15  # 110 mm: the 0.6 N press on the soft spring
