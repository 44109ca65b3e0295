"""The compiled core's side (``src/core/side.hpp``, :mod:`bilateral._core`) as the live path
runs it: its law against an independent NumPy derivation (``numpy.linalg.pinv``, the product
rule), its simulated robot against an independent NumPy RK4 of eq. (1), its fused tick against
the composition of its parts, and its refusals of malformed input by name."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral import _core
from bilateral.config.scenario import load_scenario
from bilateral.live.side import models_plan, operator_encodings
from bilateral.sim.core_structures import side_law, side_model

PLANAR = ("paper-s1", "paper-s2", "paper-s3")


def _numpy_plant_step(chain, t, h, y, tau, F_of):
    """Classical RK4 of eq. (1), M qdd = tau + J^T F - C qd - G, with the robot's own terms
    (the Python chain: bilateral.model.robots.planar / Pinocchio) and F_of(t, X, Xdot) the force [N]."""
    n = len(tau)

    def f(s, x):
        q, qd = x[:n], x[n:]
        M, C, G, X, J, _ = chain.terms(q, qd)
        F = F_of(s, X, J @ qd)
        return np.concatenate([qd, np.linalg.solve(M, tau + J.T @ F - C @ qd - G)])

    k1 = f(t, y)
    k2 = f(t + h / 2, y + h / 2 * k1)
    k3 = f(t + h / 2, y + h / 2 * k2)
    k4 = f(t + h, y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.slow
@pytest.mark.parametrize("name", PLANAR)
@pytest.mark.parametrize("which", ["local", "remote"])
def test_the_core_plant_is_an_independent_numpy_rk4_over_two_thousand_ticks(name, which):
    from bilateral.model import forces as fo

    sc = load_scenario(name)
    plan = models_plan(sc)
    ops = operator_encodings(sc)
    plant = _core.SimulatedPlant(model=side_model(plan, which, ops[:2]))
    spec = sc.remote if which == "remote" else sc.local
    chain = spec.chain()
    env = sc.environment

    def force(t, X, Xd):
        if which == "local":
            return np.array([fo.force_value(ops[j], t) for j in range(2)])
        if env is None:
            return np.zeros(2)
        F = np.zeros(2)
        fo.wall_force(plan.env_params, X, Xd, F)
        return F

    y_ref = np.concatenate([spec.q0, spec.qd0]).astype(float)
    y_core = y_ref.copy()
    rng = np.random.default_rng(3)
    h = 1e-3
    for k in range(2000):  # 2 s of 1 kHz ticks under random held torques (and paper-s3's wall)
        tau = rng.uniform(-2.0, 2.0, chain.dof)
        y_ref = _numpy_plant_step(chain, k * h, h, y_ref, tau, force)
        plant.step(k * h, h, y_core, tau)
    assert np.all(np.isfinite(y_core))
    assert np.max(np.abs(y_core - y_ref)) <= 1e-9  # two codes of one RK4, round-off over 2 000 ticks


def test_a_planar_live_side_runs_on_the_core_and_sets_its_gains_and_force_in_place():
    from bilateral.console.loop import console_scenario
    from bilateral.live.side import Side

    sc = console_scenario(load_scenario("paper-s1"))  # constant operator profiles, set from outside
    side = Side(sc, "local", 1000.0)
    assert side._tick is not None
    side.set_operator_force([1.5, -0.5])
    side.outputs(None)
    assert np.allclose(side.F, [1.5, -0.5])
    side.set_gains(phi=3.0, sigma=[0.5, 0.25])
    assert np.allclose(side._law.phi, 3.0) and np.allclose(side._law.sigma, [0.5, 0.25])
    side.outputs(None)
    qd = side.y[side.n:]
    # uncoupled and at rest, the law is gravity compensation minus the damping (eq. 46)
    assert np.allclose(side.robot.tau_cmd, side.robot.G - np.array([0.5, 0.25]) * qd, atol=1e-12)


@pytest.mark.parametrize("change, match", [
    (dict(geometry=np.zeros((3, 2))), "geometry: expected 4 rows"),
    (dict(torque_limit=np.array([1.0])), "torque_limit: expected one per joint"),
    (dict(torque_limit=np.array([1.0, -1.0])), "torque_limit: expected every entry > 0"),
    (dict(environment=7), "environment code 7"),
    (dict(operator_force=[np.array([1.0, 0.0, 1.0, 5.0])]), "expected one profile per task axis"),
    (dict(operator_force=[np.array([1.0, 9.0, 1.0, 0.0]), np.array([1.0, 0.0, 1.0, 0.0])]), "term kind 9"),
    (dict(operator_force=[np.array([3.0, 0.0, 1.0, 0.0]), np.array([1.0, 0.0, 1.0, 0.0])]), "truncated"),
])
def test_the_core_refuses_a_malformed_model_by_name(change, match):
    kwargs = dict(geometry=np.ones((4, 2)), gravity=9.81, is_remote=False, torque_limit=np.array([1.0, 1.0]),
                  subtask_code=0, Q=np.zeros((3, 3)), c=np.zeros(3), subtask_gain=0.0, environment=0,
                  environment_params=np.zeros(5),
                  operator_force=[np.array([1.0, 0.0, 1.0, 0.0]), np.array([1.0, 0.0, 1.0, 0.0])])
    kwargs.update(change)
    with pytest.raises(ValueError, match=match):
        _core.SideModel(**kwargs)


def test_the_core_refuses_states_of_the_wrong_size():
    sc = load_scenario("paper-s1")
    plan = models_plan(sc)
    ops = operator_encodings(sc)[:2]
    law = side_law(plan, "local", ops)
    with pytest.raises(ValueError, match="y: expected 4 entries, got 3"):
        law.outputs(0.0, np.zeros(3), None)
    with pytest.raises(ValueError, match="peer: expected 2 entries, got 3"):
        law.outputs(0.0, np.zeros(4), np.zeros(3))
    plant = _core.SimulatedPlant(model=side_model(plan, "local", ops))
    with pytest.raises(ValueError, match="h: expected a finite step"):
        plant.step(0.0, float("nan"), np.zeros(4), np.zeros(2))
    with pytest.raises(TypeError):
        plant.step(0.0, 1e-3, np.zeros(4, dtype=np.float32), np.zeros(2))  # not silently converted in place


def test_the_cores_type_stub_is_the_one_the_core_gives(tmp_path):
    # src/bilateral/_core.pyi is what mypy reads; written by nanobind's stub generator from the
    # built module, it must not fall behind the bindings
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "_core.pyi"
    subprocess.run([sys.executable, "-m", "nanobind.stubgen", "-q", "-m", "bilateral._core", "-o", str(out)],
                   check=True, capture_output=True)
    committed = Path(__file__).parents[2] / "src" / "bilateral" / "_core.pyi"
    assert out.read_text() == committed.read_text(), "regenerate: python -m nanobind.stubgen -m bilateral._core " \
        "-o src/bilateral/_core.pyi"


@pytest.mark.parametrize("name", PLANAR)
def test_the_core_law_agrees_with_an_independent_numpy_derivation(name):
    # the offline reference loop's own law (sim/reference.py: zeta through numpy.linalg.pinv and
    # the product rule on J^+, eq. (7) by npd_torque_numpy), against the core's at common states
    from bilateral.model.controllers.npd import npd_torque_numpy

    sc = load_scenario(name)
    plan = models_plan(sc)
    ops = operator_encodings(sc)[:2]
    law = side_law(plan, "remote", ops)
    chain = sc.remote.chain()
    Q, c = np.asarray(plan.Q), np.asarray(plan.cvec)
    ctrl = sc.controller
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(100):
        y = rng.uniform(-2.5, 2.5, 2 * law.q.shape[0])
        peer = rng.uniform(-1.0, 1.0, 2)
        q, qd = y[:len(y) // 2], y[len(y) // 2:]
        M, C, G, X, J, Jd = chain.terms(q, qd)
        psi, psid = -(Q @ q + c), -(Q @ qd)
        Jp, Ai = np.linalg.pinv(J), np.linalg.inv(J @ J.T)
        Jpd = Jd.T @ Ai - J.T @ Ai @ (Jd @ J.T + J @ Jd.T) @ Ai
        N = np.eye(len(q)) - Jp @ J
        zeta, zetad = N @ psi, -(Jpd @ J + Jp @ Jd) @ psi + N @ psid
        tau = npd_torque_numpy(M, C, G, J, zeta, zetad, qd, X - peer, ctrl.phi, ctrl.shaping, ctrl.b,
                               np.asarray(ctrl.sigma_remote))
        law.outputs(0.0, y, peer)
        worst = max(worst, float(np.max(np.abs(law.tau_cmd - tau)) / (1.0 + np.max(np.abs(tau)))))
    assert worst < 1e-12  # measured 1.1e-15: two derivations of zetadot (pinv and the product rule) agree


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["npd", "tdpa"])
@pytest.mark.parametrize("which", ["local", "remote"])
def test_the_cores_whole_tick_is_the_python_composition_of_its_parts(kind, which):
    # Side.step on a simulated robot is one compiled call (law, passivity observer and TDPA's
    # damper, plant, law); the same side on a driver that is not the simulated robot class (so
    # stepped through the composition of its parts: outputs, passivity_step, the driver's write)
    # over 3 000 ticks of random peers and energies, with dropouts: the same numbers
    from bilateral.live.side import Side, SimulatedRobot
    from conftest import PassThroughDriver as Driver

    sc = load_scenario("paper-s1")
    if kind == "tdpa":
        sc = sc.with_changes({"controller": {"kind": "tdpa", "phi": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24}})
    fused = Side(sc, which, 1000.0)
    composed = Side(sc, which, 1000.0, driver=Driver(SimulatedRobot(sc, which, 1000.0)))
    assert fused._tick is not None and composed._tick is None
    rng = np.random.default_rng(5)
    worst = 0.0
    dampers = 0
    for k in range(3000):
        peer = None if k % 97 == 0 else fused.robot.X + rng.normal(0.0, 0.05, 2)
        energy = None if k % 13 == 0 else float(rng.uniform(-0.5, 1.5))
        fused.step(peer, energy)
        composed.step(peer, energy)
        dampers += fused.damper > 0
        worst = max(worst, float(np.max(np.abs(fused.y - composed.y))), abs(fused.observed_energy -
                    composed.observed_energy), float(np.max(np.abs(fused.robot.tau - composed.robot.tau))))
    assert fused.t == composed.t and fused.driver.t == composed.driver.robot.t
    assert worst <= 1e-12
    assert (dampers > 0) == (kind == "tdpa")  # the damper acts (7-11 ticks here) for TDPA only
