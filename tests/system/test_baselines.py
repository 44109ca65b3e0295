"""The baseline schemes (wave variables, TDPA, joint-space P+d): their laws against hand-computed
values and identities, and their claims along runs of the kernel (passivity, observed energies,
drift), each against a control that shows the check can fail."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bilateral.analysis.metrics import delayed_tracking_error, run_metrics
from bilateral.analysis.stability import certify
from bilateral.batch.compare import comparison_table, controller_variant, pd_joint_stiffness
from bilateral.config.scenario import ScenarioError, load_scenario
from bilateral.model.controllers.baselines import (
    passivity_gate,
    pd_joint_torques_numpy,
    wave_local,
    wave_remote,
    wave_transform,
)
from bilateral.sim.plan import initial_coupling_energy
from bilateral.sim.run import simulate
from bilateral.sim.trajectory import Trajectory, position_error

DAMPING = {"sigma_local": 1.86, "sigma_remote": 6.24}  # paper-s1's


def _s1(duration: float = 20.0, **changes):
    return load_scenario("paper-s1").with_duration(duration).with_changes(changes) if changes else \
        load_scenario("paper-s1").with_duration(duration)


def _constant_delay(d: float) -> dict:
    return {"channel": {"forward": {"kind": "constant", "value": d}, "backward": {"kind": "constant", "value": d}}}


# ----------------------------------------------------------------------------- the laws by hand
@settings(max_examples=200, deadline=None)
@given(st.floats(0.01, 100.0), st.floats(-10.0, 10.0), st.floats(-100.0, 100.0))
def test_wave_transform_carries_the_power(b, xd, f):
    """Xd F = (u^2 - v^2) / 2 (Niemeyer & Slotine 1991) to round-off."""
    u, v = wave_transform(b, xd, f)
    assert 0.5 * (u * u - v * v) == pytest.approx(xd * f, rel=1e-12, abs=1e-12 * (u * u + v * v) + 1e-300)


def test_wave_ends_by_hand():
    # b = 2: sqrt(2 b) = 2, sqrt(2 / b) = 1
    F, u = wave_local(2.0, 0.3, 0.1)
    assert (F, u) == pytest.approx((2 * 0.3 - 2 * 0.1, 2 * 0.3 - 0.1))
    # remote: F = (kp e + kd (u - Xd)) / (1 + kd / b) = (0.2 + 2 * 0.4) / 2 = 0.5
    F, xd_cmd, v = wave_remote(2.0, 20.0, 2.0, 0.5, 0.1, 0.01)
    assert pytest.approx(0.5) == F
    assert xd_cmd == pytest.approx((2 * 0.5 - 0.5) / 2)  # (sqrt(2b) u - F) / b
    assert v == pytest.approx(0.5 - 0.5)  # u - sqrt(2/b) F
    assert pytest.approx(20.0 * 0.01 + 2.0 * (xd_cmd - 0.1)) == F  # the PD law the solve satisfies


def test_local_and_remote_ends_in_series_without_delay_are_a_rigid_link():
    """With no delay the channel passes the velocity through and the force back (F_l = F_r)."""
    b, kp, kd = 3.0, 20.0, 2.0
    xd_l, pe, xd_r = 0.4, 0.02, -0.1
    # fixed point of v = v_r(u(v)): solve by iteration (a contraction here)
    v = 0.0
    for _ in range(200):
        F_l, u = wave_local(b, xd_l, v)
        F_r, xd_cmd, v = wave_remote(b, kp, kd, u, xd_r, pe)
    F_l, u = wave_local(b, xd_l, v)
    assert F_l == pytest.approx(F_r, abs=1e-12)
    assert xd_cmd == pytest.approx(xd_l, abs=1e-12)


def test_passivity_gate():
    assert [passivity_gate(w, 0.01) for w in (0.02, 0.01, 0.005, 0.0, -1.0)] == pytest.approx([1, 1, 0.5, 0, 0])


def test_pd_joint_law_by_hand():
    tau = pd_joint_torques_numpy([1.0, 2.0], [0.5, 0.2], [0.1, -0.3], [0.4, 0.0], 10.0, [2.0, 3.0])
    assert tau == pytest.approx([1.0 - 10 * 0.1 - 2 * 0.1, 2.0 - 10 * 0.2 + 3 * 0.3])


def test_pd_joint_condition_by_hand():
    """4 B_l B_r > (T_l^2 + T_r^2) K^2 (Nuno et al. 2009) on paper-s1's damping and delays."""
    sc = _s1(5.0, controller={"kind": "pd-joint", "kp": 12.0, **DAMPING}, subtask={"kind": "none"},
             remote=_local_table())
    cert = certify(sc)
    cond = next(c for c in cert.conditions if c.name == "(P+d) damping")
    assert cond.value == pytest.approx(4 * 1.86 * 6.24)
    assert cond.bound == pytest.approx((0.2 ** 2 + 0.2 ** 2) * 12.0 ** 2)
    assert cert.holds
    big = certify(sc.with_changes({"controller.kp": 30.0}))  # 0.08 * 900 = 72 > 46.4
    assert not big.holds and "(P+d) damping" in big.verdict
    # the compare variant takes half the largest stiffness the condition allows
    assert pd_joint_stiffness(sc) == pytest.approx(0.5 * math.sqrt(4 * 1.86 * 6.24 / 0.08))


def _local_table() -> dict:
    """paper-s1's local arm (2 links) as the remote robot too: a pair with the same joints."""
    return {"model": "planar", "link_lengths": [0.38, 0.38], "link_masses": [0.3, 0.3], "gravity": 9.81,
            "torque_limit": 20.0, "q0": [0.5235987755982988, 1.0471975511965976], "qd0": [0.0, 0.0]}


# ----------------------------------------------------------------------------- refusals
def test_pd_joint_refuses_a_heterogeneous_pair():
    with pytest.raises(ScenarioError,
                       match=r"controller.kind = 'pd-joint'.*same number of joints \(local 2, remote 3\)"):
        _s1(5.0, controller={"kind": "pd-joint", "kp": 5.0, **DAMPING}, subtask={"kind": "none"})


def test_pd_joint_refuses_a_subtask():
    with pytest.raises(ScenarioError, match=r"subtask.kind = 'quadratic'.*pd-joint"):
        _s1(5.0, controller={"kind": "pd-joint", "kp": 5.0, **DAMPING}, remote=_local_table(),
            subtask={"kind": "quadratic", "Q": [[1.0, 0.0], [0.0, 1.0]]})


def test_tdpa_runs_on_rk4_unless_another_method_is_set():
    """TDPA's kind chooses RK4 when solver.method is left out; an explicit "auto" is refused."""
    assert _s1(5.0, controller={"kind": "tdpa", "phi": 2.0, **DAMPING}).solver.method == "rk4"
    with pytest.raises(ScenarioError, match=r'solver.method = .auto.: expected "rk4" with controller.kind = "tdpa"'):
        _s1(5.0, controller={"kind": "tdpa", "phi": 2.0, **DAMPING}, **{"solver.method": "auto"})


def test_live_side_refuses_a_baseline_scheme():
    from bilateral.live.side import Side

    with pytest.raises(ValueError,
                       match=r"controller.kind = 'wave': expected one of \"npd\", \"pd\", \"tdpa\" on a live side"):
        Side(_s1(5.0, controller={"kind": "wave", **DAMPING}), "local")


# ----------------------------------------------------------------------------- runs
def test_pd_joint_torque_at_start_equals_the_hand_law():
    """At t = 0 every delayed signal holds its initial value: tau = G - K (q_l - q_r) - B qd."""
    sc = _s1(0.5, controller={"kind": "pd-joint", "kp": 8.0, **DAMPING}, subtask={"kind": "none"},
             remote=_local_table(), operator={"x": {"kind": "constant", "value": 0.0},
                                              "y": {"kind": "constant", "value": 0.0}})
    tr = simulate(sc).trajectory
    ql, qr = np.array(sc.local.q0), np.array(sc.remote.q0)
    G_l = sc.local.chain().terms(ql, np.zeros(2))[2]
    G_r = sc.remote.chain().terms(qr, np.zeros(2))[2]
    want_l = pd_joint_torques_numpy(G_l, ql, [0, 0], qr, 8.0, [1.86, 1.86])
    want_r = pd_joint_torques_numpy(G_r, qr, [0, 0], ql, 8.0, [6.24, 6.24])
    assert tr.block("local_tau_cmd", 2)[0] == pytest.approx(want_l, abs=1e-12)
    assert tr.block("remote_tau_cmd", 2)[0] == pytest.approx(want_r, abs=1e-12)
    # the joint-space spring's energy is the two-port's at t = 0
    assert tr["channel_energy"][0] == pytest.approx(0.5 * 8.0 * np.sum((ql - qr) ** 2))


def test_pd_joint_synchronises_the_joints_when_its_condition_holds():
    sc = _s1(40.0, controller={"kind": "pd-joint", "kp": 8.0, **DAMPING}, subtask={"kind": "none"},
             remote=_local_table())
    assert certify(sc).holds
    res = simulate(sc)
    tr = res.trajectory
    dq = tr.block("local_q", 2)[-1] - tr.block("remote_q", 2)[-1]
    assert res.status == "finished"
    assert np.linalg.norm(dq) < 1e-3  # from 1.6 rad apart
    assert position_error(tr)[-1] < 1e-3


def test_tdpa_observed_energies_never_go_negative_under_time_varying_delay():
    """Ryu et al.'s claim, at every recorded sample; the same observers on the plain coupling
    (nP+D, no passivity controller) see the channel generate energy: the check can fail."""
    sc = _s1(20.0, controller={"kind": "tdpa", "phi": 2.0, "shaping": "atan", **DAMPING},
             **{"solver.method": "rk4", "solver.step": 1e-3, "solver.record_every": 1e-3})  # every step a row
    tr = simulate(sc).trajectory
    assert len(tr) == 20001
    for side in ("local", "remote"):
        assert np.min(tr[f"observed_energy_{side}"]) > -1e-9
    assert np.min(tr["channel_energy"]) > -1e-9
    plain = simulate(_s1(20.0)).trajectory  # the same coupling and delays, nP+D
    assert np.min(plain["observed_energy_local"]) < -0.1


def test_npd_channel_energy_is_the_spring_without_delay():
    """With (almost) no delay the coupling is a spring: E_ch(t) = sum phi int_0^e P = V3 (eq. 17)."""
    sc = _s1(5.0, **_constant_delay(1e-4))
    tr = simulate(sc).trajectory
    assert tr["channel_energy"][0] == pytest.approx(initial_coupling_energy(sc))
    assert np.asarray(tr["channel_energy"]) == pytest.approx(np.asarray(tr["lyapunov_v3"]), abs=2e-4)


@pytest.mark.parametrize("delay", ["constant", "time-varying"])
def test_wave_channel_is_passive(delay):
    """Stored energy >= 0 without the drift correction: under constant delay (Anderson & Spong)
    and under paper-s1's time-varying delay with the sqrt(1 - d') scaling (Lozano et al.); the
    tolerance is the integration's (0.1 % of the energy that flowed)."""
    ch = _constant_delay(0.2) if delay == "constant" else {}
    sc = _s1(20.0, controller={"kind": "wave", "drift_gain": 0.0, **DAMPING}, **ch)
    assert certify(sc).holds
    tr = simulate(sc).trajectory
    e = np.asarray(tr["channel_energy"])
    assert e.max() > 1e-3  # energy did flow through it
    assert e.min() > -1e-3 * e.max()


def test_wave_drift_correction_is_counted_as_the_channels_energy():
    """The control: the drift correction moves the remote command without waves, and the
    energy it injects shows as energy the channel generated (the certificate says so)."""
    sc = _s1(20.0, controller={"kind": "wave", "drift_gain": 1.0, **DAMPING})
    assert "outside the passivity argument" in certify(sc).verdict
    m = run_metrics(simulate(sc)).tracking
    assert m.energy_generated > 0.1


def test_wave_drifts_without_its_correction_and_converges_with_it():
    """Waves carry velocities: the initial offset of paper-s1's arms stays without the drift
    correction (measured), and is removed with it."""
    plain = simulate(_s1(40.0, controller={"kind": "wave", "drift_gain": 0.0, **DAMPING})).trajectory
    corrected = simulate(_s1(40.0, controller={"kind": "wave", "drift_gain": 1.0, **DAMPING})).trajectory
    assert position_error(plain)[-1] > 0.1
    assert position_error(corrected)[-1] < 1e-3


def test_wave_adaptive_agrees_with_rk4():
    sc = _s1(10.0, controller={"kind": "wave", **DAMPING})
    a = simulate(sc).trajectory
    r = simulate(sc.with_changes({"solver.method": "rk4"})).trajectory
    for col in ("remote_x", "remote_y", "local_x"):  # m; both within ~1e-6 of RK4 at h/4
        assert np.asarray(a[col]) == pytest.approx(np.asarray(r[col]), abs=2e-6)
    assert np.asarray(a["channel_energy"]) == pytest.approx(np.asarray(r["channel_energy"]), rel=1e-5, abs=1e-6)


# ----------------------------------------------------------------------------- metrics and compare
def test_delayed_tracking_error_by_hand():
    t = np.linspace(0.0, 1.0, 11)
    cols = ("t", "local_x", "local_y", "remote_x", "remote_y", "d_forward")
    rows = np.column_stack([t, t, 0 * t, t - 0.2, 0 * t + 0.1, 0 * t + 0.2])
    err = delayed_tracking_error(Trajectory(cols, rows))
    # X_l(t - 0.2) = t - 0.2 = X_r in x (held at 0 before t = 0.2); y differs by 0.1
    assert err[4:] == pytest.approx(0.1)
    assert err[0] == pytest.approx(math.hypot(0.2, 0.1))


def test_compare_writes_the_baselines_table(tmp_path):
    from bilateral.batch.compare import compare, write_comparison

    sc = _s1(3.0)
    results = compare(sc, ["npd", "wave", "tdpa"])
    assert results["tdpa"].scenario.solver.method == "rk4"
    write_comparison(sc, results, tmp_path / "cmp", figures=False)
    table = (tmp_path / "cmp" / "comparison.md").read_text()
    assert table.count("\n") == 2 + 3
    for name in ("npd", "wave", "tdpa"):
        assert f"| {name} | finished |" in table
    m = run_metrics(results["wave"]).tracking
    assert m.force_tracking_rms is None and m.contact_fraction == 0.0
    assert comparison_table({"x": {"status": "finished", "certificate_holds": False, "tracking": None}}).count("—") > 3


def test_compare_refuses_pd_joint_on_the_paper_pair():
    with pytest.raises(ScenarioError, match="same number of joints"):
        controller_variant(_s1(3.0), "pd-joint")


def test_force_tracking_in_contact():
    """paper-s3 pushes the remote into a wall: force tracking is measured over the contact."""
    sc = load_scenario("paper-s3").with_duration(30.0)
    m = run_metrics(simulate(sc)).tracking
    assert m.contact_fraction > 0.1
    assert m.force_tracking_rms is not None and m.force_tracking_rms < 5.0


def test_a_sweep_point_of_a_baseline_scheme_has_its_metrics():
    from bilateral.batch.sweep import base_table, evaluate_point

    row = evaluate_point(base_table(_s1(3.0, controller={"kind": "wave", **DAMPING})))
    assert row["status"] == "bounded", row["message"]
    assert math.isnan(row["margin_31_local"]) and math.isnan(row["margin_38_per_joint"])  # Theorem 1's, not its
    # the default wave channel is passive: energy_generated is the integration's error at most
    assert row["rms_tracking_error"] > 0 and 0 <= row["energy_generated"] < 1e-6
    assert row["theorem1_verdict"] == "wave channel passive"


def _wave_file(tmp_path):
    import tomli_w

    from bilateral.config.scenario import scenario_to_dict

    sc = _s1(5.0, controller={"kind": "wave", **DAMPING})
    path = tmp_path / "wave.toml"
    path.write_bytes(tomli_w.dumps(scenario_to_dict(sc)).encode())
    return path


def test_cli_states_a_wave_certificate_and_live_commands_refuse_the_scheme(tmp_path, capsys):
    from bilateral.cli import EXIT_INVALID, EXIT_OK, EXIT_USAGE, main
    from bilateral.live.packets import keygen

    path = _wave_file(tmp_path)
    assert main(["stability", str(path)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "wave channel certificate" in out and "(wave) forward delay rate" in out
    assert main(["console", str(path), "--record-dir", str(tmp_path / "rec")]) == EXIT_USAGE
    assert 'expected one of "npd", "pd" on a live side (the console' in capsys.readouterr().err
    keygen(tmp_path / "key")
    assert main(["node", "local", str(path), "--bind", "127.0.0.1:0", "--peer", "127.0.0.1:9", "--key",
                 str(tmp_path / "key"), "--out", str(tmp_path / "node")]) == EXIT_INVALID
    assert 'expected one of "npd", "pd", "tdpa" on a live side' in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["wave", "tdpa"])
def test_rk4_converges_on_the_baseline_schemes(kind):
    """Against RK4 at h = 0.1 ms over 10 s of paper-s1: the wave scheme is smooth but for the
    instants its delay is shorter than a step (an algebraic loop there), ~1e-7 m at the default
    step and falling; TDPA's damper switches with the sign of each port's power, a kink that
    leaves RK4 about first order (the README states the step to choose for its accuracy)."""
    ctrl = {"kind": kind, **DAMPING} if kind == "wave" else {"kind": "tdpa", "phi": 2.0, **DAMPING}
    sc = _s1(10.0, controller=ctrl, **{"solver.method": "rk4"})

    def run(h):
        return simulate(sc.with_changes({"solver.step": h})).trajectory

    ref = run(1e-4)
    errs = []
    for h in (1.6e-3, 8e-4, 4e-4):
        tr = run(h)
        errs.append(max(np.max(np.abs(np.asarray(tr[c]) - np.asarray(ref[c])))
                        for c in ("local_x", "local_y", "remote_x", "remote_y")))
    assert errs[0] > errs[1] > errs[2]
    if kind == "wave":
        assert errs[0] < 3e-7 and errs[2] < 1e-8
    else:
        assert errs[0] / errs[2] > 4.0 and errs[0] < 1e-3


@pytest.mark.slow
def test_tdpa_on_the_live_pair_keeps_both_observers_nonnegative_and_npd_does_not():
    """The two live sides through the packet network model (bilateral.live.pair): sampled TDPA
    (Ryu et al. 2010) keeps each observer >= 0 at every 1 ms tick with 5 % loss; the same
    observers on nP+D go negative."""
    from bilateral.live.pair import simulate_pair

    net = {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}}
    changes = {"channel": {"forward": net, "backward": net}, "network": {"loss": {"kind": "bernoulli", "p": 0.05}},
               "solver.method": "rk4"}
    tdpa = simulate_pair(_s1(4.0, controller={"kind": "tdpa", "phi": 2.0, **DAMPING}, **changes))
    assert tdpa.lost[0] > 100 and tdpa.lost[1] > 100
    assert tdpa.observed_energy.min() > -1e-12
    npd = simulate_pair(_s1(4.0, **changes))
    assert npd.observed_energy.min() < -0.05


def test_without_delay_the_wave_channel_stores_nothing_and_pd_joint_is_a_joint_spring():
    """Kernel-level modelling checks at zero delay: the wave channel passes power straight
    through (E_ch = int (Xd_l F_l - Xd_rd F_r) = 0 while the arms move), and joint-space P+d's
    two-port is the spring K |q_l - q_r|^2 / 2."""
    wave = simulate(_s1(10.0, controller={"kind": "wave", "drift_gain": 0.0, **DAMPING}, **_constant_delay(0.0)))
    tr = wave.trajectory
    assert np.max(np.abs(tr["local_qd1"])) > 0.05  # the operator moved the arm
    assert np.max(np.abs(np.asarray(tr["channel_energy"]))) < 1e-6
    pdj = simulate(_s1(10.0, controller={"kind": "pd-joint", "kp": 8.0, **DAMPING}, subtask={"kind": "none"},
                       remote=_local_table(), **_constant_delay(0.0))).trajectory
    dq = pdj.block("local_q", 2) - pdj.block("remote_q", 2)
    spring = 0.5 * 8.0 * np.sum(dq ** 2, axis=1)
    # to the integration's tolerance: 2e-5 J of the 11 J the spring starts with (auto, rtol 1e-6)
    assert np.asarray(pdj["channel_energy"]) == pytest.approx(spring, abs=2e-5)


@pytest.mark.slow
def test_a_stiff_wave_channel_runs_on_rk4_and_stops_at_once_where_the_adaptive_steps_collapse():
    """b = 50 N s/m: where paper-s1's delay touches 0 the channel is a stiff algebraic loop.
    RK4 runs through it (the delayed waves past the last stored time are extrapolated linearly,
    not by the cubic's derivative); the adaptive method's error control collapses there, and the
    run stops with that status after a bounded number of steps instead of millions."""
    sc = _s1(8.0, controller={"kind": "wave", "impedance": 50.0, **DAMPING})
    rk4 = simulate(sc.with_changes({"solver.method": "rk4"}))
    assert rk4.status == "finished"
    auto = simulate(sc)
    if auto.status != "finished":
        assert "the error control collapsed" in auto.message
        assert auto.steps < 200_000
