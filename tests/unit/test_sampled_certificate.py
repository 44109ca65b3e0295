"""The certificate of the sampled (zero-order-hold) loop: ``certify(sc, rate=...)``,
``tune(sc, rate=...)`` and ``bilateral stability/tune --rate`` (docs/sampled-loop.md)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from bilateral.analysis.stability import certify, tune
from bilateral.cli import main
from bilateral.config.scenario import load_scenario
from bilateral.config.specs import SubtaskSpec
from bilateral.sim.plan import WORKSPACE_SAMPLES, damping_rates, fastest_modes


@pytest.fixture(scope="module")
def s1():
    return load_scenario("paper-s1")


def _by_name(cert):
    return {c.name: c for c in cert.conditions}


def _point_mass_inertia(lengths, masses, q):
    """``M(q)`` of a planar chain with a point mass at the tip of each link, from scratch:
    ``M = sum_i m_i J_i^T J_i`` with ``J_i`` the Jacobian of mass ``i``'s position."""
    lengths, masses, q = map(np.asarray, (lengths, masses, q))
    n = len(q)
    s = np.cumsum(q)
    M = np.zeros((n, n))
    for i in range(n):
        Ji = np.zeros((2, n))
        for k in range(i + 1):
            Ji[0, k] = -np.sum(lengths[k:i + 1] * np.sin(s[k:i + 1]))
            Ji[1, k] = np.sum(lengths[k:i + 1] * np.cos(s[k:i + 1]))
        M += masses[i] * Ji.T @ Ji
    return M


def _lambda_numpy(spec, sigma, qs):
    """``max_q max eig(M^-1 Sigma)`` over the rows of ``qs``, by plain (non-symmetric) eigenvalues."""
    return max(float(np.max(np.linalg.eigvals(np.linalg.solve(_point_mass_inertia(
        spec.link_lengths, spec.link_masses, q), np.diag(sigma))).real)) for q in qs)


def test_without_rate_the_certificate_is_unchanged(s1):
    a, b = certify(s1), certify(s1, rate=None)
    assert a == b
    assert "rate" not in a.quantities and not any(c.name.startswith("(ZOH)") for c in a.conditions)
    assert a.proof


@pytest.mark.parametrize("rate", [200.0, 1000.0, 2000.0, 10_000.0])
def test_round_trip_grows_by_four_h(s1, rate):
    h = 1.0 / rate
    cont, samp = certify(s1), certify(s1, rate=rate)
    assert samp.round_trip_delay == pytest.approx(cont.round_trip_delay + 4 * h, rel=0, abs=1e-15)
    assert samp.delay_forward_max == pytest.approx(cont.delay_forward_max + 2 * h, rel=0, abs=1e-15)
    assert samp.delay_backward_max == pytest.approx(cont.delay_backward_max + 2 * h, rel=0, abs=1e-15)
    q = samp.quantities
    assert q["rate"] == rate and q["h"] == h
    assert q["T"] == q["T_sampled"] == samp.round_trip_delay and q["T_continuous"] == cont.round_trip_delay
    # the enlarged T enters (31), (38) per joint and Remark 2 exactly as a continuous T would
    T = samp.round_trip_delay
    same_T = certify(replace(s1, forward=_const(samp.delay_forward_max), backward=_const(samp.delay_backward_max)))
    assert same_T.round_trip_delay == pytest.approx(T, abs=1e-15)
    for key in ("sigma_over_phi_local", "sigma_over_phi_remote", "bound38_per_joint", "bound38", "remark2_b_max"):
        assert q[key] == pytest.approx(same_T.quantities[key], rel=1e-12), key
    assert q["sigma_over_phi_remote"] == pytest.approx(2 * T * 3 * samp.robots[1].jacobian2_max, rel=1e-12)


def _const(value):
    from bilateral.model.channel import ConstantDelay

    return ConstantDelay(value)


@pytest.mark.slow
def test_zoh_value_is_h_lambda_over_the_same_samples(s1):
    """The ZOH value against an independent NumPy computation over the same workspace draws
    (the sampler's seed and order: local then remote, initial pose and q = 0 first)."""
    rate = 1000.0
    cert = certify(s1, rate=rate)
    rng = np.random.default_rng(12345)
    expected = {}
    for name, spec, sigma in (("local", s1.local, s1.controller.sigma_local),
                              ("remote", s1.remote, s1.controller.sigma_remote)):
        qs = rng.uniform(-np.pi, np.pi, (WORKSPACE_SAMPLES, spec.dof))
        qs[0], qs[1] = spec.q0, 0.0
        expected[name] = _lambda_numpy(spec, sigma, qs)
        # the initial pose alone is a lower bound on the sampled maximum
        assert _lambda_numpy(spec, sigma, [spec.q0]) <= cert.quantities["lambda"][name] * (1 + 1e-12)
    zoh = _by_name(cert)
    for name in ("local", "remote"):
        assert cert.quantities["lambda"][name] == pytest.approx(expected[name], rel=1e-9)
        assert zoh[f"(ZOH) {name}"].value == pytest.approx(expected[name] / rate, rel=1e-9)
        assert zoh[f"(ZOH) {name}"].bound == 1.0 and zoh[f"(ZOH) {name}"].required
        assert "sampled" in zoh[f"(ZOH) {name}"].detail and "not a proven" in zoh[f"(ZOH) {name}"].detail
    # the remote arm of paper-s1 (measured elsewhere: 1442 1/s at its fastest, 783 1/s at q0)
    assert cert.quantities["lambda"]["remote"] == pytest.approx(1442, abs=1)
    assert _lambda_numpy(s1.remote, s1.controller.sigma_remote, [s1.remote.q0]) == pytest.approx(783, abs=1)


def test_per_robot_rates_match_fastest_modes(s1):
    lam = damping_rates(s1)
    modes = fastest_modes(s1)
    assert max(lam.values()) == modes.damping_rate
    assert max(lam, key=lam.__getitem__) == modes.damping_robot
    assert lam["local"] < lam["remote"]


def test_paper_s1_at_1000_hz_fails_on_zoh_remote(s1):
    cont, samp = certify(s1), certify(s1, rate=1000)
    assert cont.holds
    c = _by_name(samp)
    assert c["(ZOH) remote"].value == pytest.approx(1.442, abs=1e-3) and not c["(ZOH) remote"].holds
    assert c["(ZOH) local"].holds
    assert not samp.holds and "(ZOH) remote" in samp.verdict
    assert "not a proof" in samp.verdict and not samp.proof


def test_paper_s1_at_2000_hz_passes_zoh(s1):
    samp = certify(s1, rate=2000)
    c = _by_name(samp)
    assert c["(ZOH) remote"].holds and c["(ZOH) local"].holds
    assert c["(ZOH) remote"].value == pytest.approx(0.721, abs=1e-3)
    # paper-s1's gains sit on (31) at the continuous T: the 4 h more makes (31) remote fail
    assert not c["(31) remote"].holds and "(ZOH)" not in samp.verdict.split(" fail(s)")[0]


def _of_kind(s1, kind: str):
    """paper-s1 with another controller kind, made as that kind needs (bilateral.config.rules):
    TDPA on RK4; joint-space P+d on two robots with the same joints (the remote arm twice, its
    damping unchanged) and no sub-task."""
    c = s1.controller.as_kind(kind)
    if kind == "tdpa":
        return replace(s1, controller=c, solver=replace(s1.solver, method="rk4"))
    if kind == "pd-joint":
        return replace(s1, local=s1.remote, subtask=SubtaskSpec("none"),
                       controller=replace(c, sigma_local=(c.sigma_local[0],) * s1.remote.dof))
    return replace(s1, controller=c)


@pytest.mark.parametrize("kind", ["pd", "pd-joint", "wave", "tdpa"])
def test_other_kinds_get_the_enlarged_delay_and_zoh(s1, kind):
    sc = _of_kind(s1, kind)
    cont, samp = certify(sc), certify(sc, rate=1000)
    assert samp.round_trip_delay == pytest.approx(cont.round_trip_delay + 4e-3, abs=1e-15)
    c = _by_name(samp)
    assert not c["(ZOH) remote"].holds and not samp.holds
    assert "rate" in samp.quantities and "not a proof" in samp.verdict


@pytest.mark.parametrize("rate", [0, 0.5, -1, 10_001, math.nan, math.inf, True, "1000"])
def test_bad_rate_refused(s1, rate):
    with pytest.raises(ValueError, match="rate"):
        certify(s1, rate=rate)


@pytest.mark.parametrize("rate", [200.0, 1000.0, 2000.0])
def test_tune_meets_the_sampled_certificate(s1, rate):
    tuned, cert = tune(s1, rate=rate)
    assert cert.holds, cert.verdict
    again = certify(tuned, rate=rate)
    assert again.conditions == cert.conditions and again.holds
    c = _by_name(cert)
    assert c["(ZOH) remote"].holds and c["(31) remote"].holds and c["(38) per joint"].holds
    # the margin (5 %) is kept on the ZOH condition as on (31)
    assert c["(ZOH) remote"].value <= 1 / 1.05 * (1 + 1e-12)
    if rate <= 1000:  # the ZOH condition caps sigma, and with it phi, below the continuous tuning
        assert "(ZOH) remote" in cert.quantities["tune_limited_by"]
        assert tuned.controller.phi[0] < tune(s1)[0].controller.phi[0]


def test_tune_without_rate_unchanged(s1):
    _, cert = tune(s1)
    assert "tune_limited_by" not in cert.quantities and "rate" not in cert.quantities


def test_cli_stability_rate_prints_zoh(capsys):
    code = main(["stability", "paper-s1", "--rate", "1000"])
    out = capsys.readouterr().out
    assert code == 4
    rows = [line for line in out.splitlines() if line.strip().startswith("(ZOH)")]
    assert len(rows) == 2
    remote = next(r for r in rows if "remote" in r)
    assert remote.rstrip().endswith("FAIL") and "1.44224" in remote
    assert next(r for r in rows if "local" in r).rstrip().endswith("pass")
    assert "sampled loop at 1000 Hz" in out and "0.404" in out


def test_cli_stability_rate_2000_zoh_passes(capsys):
    main(["stability", "paper-s1", "--rate", "2000", "--json"])
    import json

    d = json.loads(capsys.readouterr().out)
    zoh = {c["name"]: c for c in d["conditions"] if c["name"].startswith("(ZOH)")}
    assert zoh["(ZOH) remote"]["holds"] and zoh["(ZOH) local"]["holds"]
    assert d["quantities"]["rate"] == 2000.0


@pytest.mark.parametrize("command", ["stability", "tune"])
@pytest.mark.parametrize("value", ["0", "nan", "inf", "-5", "20000", "fast"])
def test_cli_bad_rate_exit_64(capsys, command, value):
    assert main([command, "paper-s1", "--rate", value]) == 64
    err = capsys.readouterr().err
    assert "--rate" in err and repr(value) in err and "[1, 10000]" in err


def test_cli_tune_rate_gains_pass_the_sampled_certificate(tmp_path, capsys):
    target = tmp_path / "tuned.toml"
    assert main(["tune", "paper-s1", "--rate", "1000", "--write", str(target)]) == 0
    out = capsys.readouterr().out
    assert "sampled loop at 1000 Hz" in out and "phi set by (ZOH) remote" in out
    cert = certify(load_scenario(str(target)), rate=1000)
    assert cert.holds, cert.verdict
    assert main(["stability", str(target), "--rate", "1000"]) == 0
