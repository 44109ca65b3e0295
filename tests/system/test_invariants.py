"""Invariants over every controller kind x delay kind x integrator (as dm_control runs its suite
tests over every task): a short run of each combination finishes, its state stays finite, the
applied torque never exceeds its limit (eq. 2), the run is the same bit for bit for a seed, and
the recorded energy bookkeeping holds (the Lyapunov-Krasovskii terms V1, V3 >= 0, the passive
schemes' channel energy bounded below); and for the law Theorem 1 is about (nP+D), over every
delay kind and integrator, the functional V never rises where the theorem certifies the gains.
The kinds are the schema's, so a new one is covered (or refused here) without editing this file."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bilateral.analysis.lyapunov import largest_increase
from bilateral.analysis.stability import certify, tune
from bilateral.config import sweep_rules
from bilateral.config.declarations import SOLVER_METHODS
from bilateral.config.scenario import load_scenario
from bilateral.model.controllers import CONTROLLERS
from bilateral.sim.run import simulate

DURATION = 1.5  # s: past the first round trip of every delay below
DAMPING = {"sigma_local": 1.86, "sigma_remote": 6.24}  # paper-s1's [N m s/rad]
CONTROLLER_TABLES = {
    "npd": {"kind": "npd", "phi": 2.0, **DAMPING},
    "pd": {"kind": "pd", "kp": 2.0, **DAMPING},
    "wave": {"kind": "wave", **DAMPING},
    "tdpa": {"kind": "tdpa", "phi": 2.0, **DAMPING},
    "pd-joint": {"kind": "pd-joint", "kp": 12.0, **DAMPING},
}
DELAY_TABLES = {
    "constant": {"kind": "constant", "value": 0.1},
    "sinusoid": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0},
    "piecewise-linear": {"kind": "piecewise-linear", "points": [[0.0, 0.05], [0.7, 0.2], [1.5, 0.1]]},
    "random": {"kind": "random", "offset": 0.1, "amplitude": 0.05, "bandwidth": 2.0, "seed": 3},
    "expression": {"kind": "expression", "expr": "0.1 + 0.05*sin(3*t)"},
    "network": {"kind": "network", "delay": {"kind": "sinusoid", "offset": 0.1, "amplitude": 0.1, "frequency": 1.0}},
    "trace": None,  # a CSV file: written per test
}
METHODS = ("rk4", "auto")
#: the same-joint pair pd-joint needs: paper-s1's local arm as the remote too, no sub-task
SAME_JOINTS = {"remote": {"model": "planar", "link_lengths": [0.38, 0.38], "link_masses": [0.3, 0.3], "gravity": 9.81,
                          "torque_limit": 20.0, "q0": [0.5235987755982988, 1.0471975511965976], "qd0": [0.0, 0.0]},
               "subtask": {"kind": "none"}}


def test_the_tables_cover_every_kind_the_schema_declares():
    assert set(CONTROLLER_TABLES) == set(sweep_rules.kinds("controller")) == set(CONTROLLERS)
    assert set(DELAY_TABLES) == set(sweep_rules.kinds("channel.forward"))
    assert set(METHODS) == set(SOLVER_METHODS)


def _scenario(controller: str, delay: str, method: str, tmp_path):
    table = DELAY_TABLES[delay]
    if table is None:
        trace = tmp_path / "delay.csv"
        trace.write_text("".join(f"{t:.2f}, {0.1 + 0.05 * np.sin(2 * t):.6f}\n" for t in np.arange(0.0, 2.01, 0.05)))
        table = {"kind": "trace", "file": str(trace)}
    changes = {"duration": DURATION, "channel": {"forward": table, "backward": table},
               "controller": CONTROLLER_TABLES[controller], "solver": {"method": method}}
    if controller == "pd-joint":
        changes.update(SAME_JOINTS)
    if controller == "wave" and delay == "network":  # waves over packets are held, not scaled (refused otherwise)
        changes["controller"] = {**CONTROLLER_TABLES["wave"], "scaling": "none"}
    return load_scenario("paper-s1").with_changes(changes)


CASES = [c for c in itertools.product(CONTROLLER_TABLES, DELAY_TABLES, METHODS)
         if not (c[0] == "tdpa" and c[2] == "auto")]  # TDPA runs on RK4 only (its kind refuses "auto")


@pytest.mark.slow
@pytest.mark.parametrize("controller, delay, method", CASES)
def test_every_kind_runs_finite_within_its_torque_limits_and_deterministically(controller, delay, method, tmp_path):
    sc = _scenario(controller, delay, method, tmp_path)
    first, again = simulate(sc, progress=False), simulate(sc, progress=False)
    assert first.status == "finished", first.message
    tr = first.trajectory
    assert tr.t[-1] == pytest.approx(DURATION)
    values = np.column_stack([tr[c] for c in tr.columns])
    assert np.all(np.isfinite(values))
    for side, spec in (("local", sc.local), ("remote", sc.remote)):
        tau = tr.block(f"{side}_tau", spec.dof)
        assert np.all(np.abs(tau) <= np.asarray(spec.torque_limit) * (1 + 1e-12))  # eq. (2)
    assert np.array_equal(values, np.column_stack([again.trajectory[c] for c in again.trajectory.columns]))
    assert np.all(tr["lyapunov_v1"] >= 0) and np.all(tr["lyapunov_v3"] >= 0)
    if controller in ("wave", "tdpa"):  # passive by construction: the channel gives out no more than it took
        assert np.min(tr["channel_energy"]) > -1e-6


def test_tdpa_refuses_the_adaptive_method_by_name(tmp_path):
    from bilateral.errors import ScenarioError

    with pytest.raises(ScenarioError, match="tdpa"):
        _scenario("tdpa", "constant", "auto", tmp_path)


def _certified(sc):
    """``sc`` when Theorem 1 certifies it, else with the gains :func:`tune` finds (a packet
    network's held delay makes the round trip longer than paper-s1's gains allow)."""
    return sc if certify(sc).holds else tune(sc)[0]


@pytest.mark.slow
@pytest.mark.parametrize("delay, method", list(itertools.product(DELAY_TABLES, METHODS)))
def test_the_functional_never_rises_where_theorem_1_certifies_the_gains(delay, method, tmp_path):
    sc = _certified(_scenario("npd", delay, method, tmp_path))
    assert certify(sc).holds
    v = simulate(sc, progress=False).trajectory["lyapunov"]
    assert largest_increase(v) <= 1e-9 * v[0]  # up to integration error (eqs. 15-18, Theorem 1)
    assert v[-1] < v[0]


@pytest.mark.slow
def test_the_functional_rises_where_the_gains_break_theorem_1(tmp_path):
    """The check above can fail: a stiff spring on light damping over a long round trip."""
    sc = _scenario("npd", "constant", "rk4", tmp_path).with_changes({
        "controller.phi": 40.0, "controller.sigma_local": 0.1, "controller.sigma_remote": 0.3,
        "channel.forward": {"kind": "constant", "value": 0.3}, "channel.backward": {"kind": "constant", "value": 0.3}})
    assert not certify(sc).holds
    v = simulate(sc, progress=False).trajectory["lyapunov"]
    assert largest_increase(v) > v[0]  # measured: 4.0 V(0) over 1.5 s


@pytest.mark.parametrize("controller", CONTROLLER_TABLES)
def test_each_kind_is_certified_by_the_conditions_its_registry_entry_names(controller, tmp_path):
    cert = certify(_scenario(controller, "constant", "rk4", tmp_path))
    assert cert.title == CONTROLLERS[controller].certificate
    assert cert.to_dict()["title"] == cert.title  # summary.json says which conditions it checked
