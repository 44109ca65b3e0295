"""The compiled core's planar side (``src/core``, :mod:`bilateral._core`) against the numba
functions it replaces on the live path (:func:`bilateral.live.side.side_rhs`,
:func:`bilateral.live.side.plant_step`): a differential test, like MJX against MuJoCo, over
every shipped planar scenario, both sides, coupled and not, at random states. The law agrees to
round-off (1e-12), the simulated robot over 2 000 RK4 ticks to 1e-10 (libm's sin and cos
may differ in the last bit between the two compilers); and the core refuses malformed input
with a named error instead of reading out of bounds."""

from __future__ import annotations

import numpy as np
import pytest

from bilateral import _core
from bilateral.live.side import models_plan, operator_encodings, plant_step, side_rhs
from bilateral.scenario import load_scenario
from bilateral.sim.core_structures import planar_law, side_model
from bilateral.sim.layout import kernel_index, scratch_size, scratch_views

PLANAR = ("paper-s1", "paper-s2", "paper-s3")
FIELDS = ("X", "Xdot", "tau_cmd", "tau", "coordination", "zeta", "ste", "M", "C", "G", "J", "Jdot")


def _numba_side(sc, which):
    plan = models_plan(sc)
    remote = which == "remote"
    n = (sc.remote if remote else sc.local).dof
    robot = scratch_views(np.zeros(scratch_size(1, n, 2)), kernel_index(1, n, 2))[1]
    ops = operator_encodings(sc)
    args = ((plan.rgeom, plan.rgrav, plan.rB, plan.rsigma) if remote
            else (plan.lgeom, plan.lgrav, plan.lB, plan.lsigma))
    law_args = (*args, plan.phi, plan.shaping_code, plan.b, plan.sub_code, plan.Q, plan.cvec, plan.sub_gain, ops,
                plan.env_code, plan.env_params)
    plant_args = (args[0], args[1], ops, plan.env_code, plan.env_params)
    return plan, n, robot, law_args, plant_args, ops


@pytest.mark.parametrize("name", PLANAR)
@pytest.mark.parametrize("which", ["local", "remote"])
def test_the_core_law_is_the_numba_law_to_round_off(name, which):
    sc = load_scenario(name)
    plan, n, robot, law_args, _, ops = _numba_side(sc, which)
    law = planar_law(plan, which, ops[:2])
    F = np.zeros(2)
    rng = np.random.default_rng(7)
    worst = 0.0
    for k in range(300):
        y = rng.uniform(-3.0, 3.0, 2 * n)
        t = rng.uniform(0.0, 150.0)
        peer = rng.uniform(-1.5, 1.5, 2)
        coupled = k % 4 != 0
        side_rhs(t, y, np.zeros(2 * n), which == "remote", peer, coupled, *law_args, robot, F, np.zeros(n))
        law.outputs(t, y, peer if coupled else None)
        for f in FIELDS:
            worst = max(worst, float(np.max(np.abs(np.asarray(getattr(robot, f)) - getattr(law, f)))))
        worst = max(worst, float(np.max(np.abs(F - law.F))))
    assert worst <= 1e-12


@pytest.mark.parametrize("name", PLANAR)
@pytest.mark.parametrize("which", ["local", "remote"])
def test_the_core_plant_is_the_numba_plant_over_two_thousand_ticks(name, which):
    sc = load_scenario(name)
    plan, n, robot, _, plant_args, ops = _numba_side(sc, which)
    plant = _core.SimulatedPlanar(model=side_model(plan, which, ops[:2]))
    spec = sc.remote if which == "remote" else sc.local
    y_numba = np.concatenate([spec.q0, spec.qd0]).astype(float)
    y_core = y_numba.copy()
    bufs = tuple(np.zeros(2 * n) for _ in range(5))
    F = np.zeros(2)
    rng = np.random.default_rng(3)
    h = 1e-3
    for k in range(2000):  # 2 s of 1 kHz ticks under random held torques (and paper-s3's wall)
        tau = rng.uniform(-2.0, 2.0, n)
        plant_step(k * h, h, y_numba, tau, which == "remote", *plant_args, robot, F, *bufs)
        plant.step(k * h, h, y_core, tau)
    assert np.all(np.isfinite(y_core))
    assert np.max(np.abs(y_core - y_numba)) <= 1e-10


def test_a_planar_live_side_runs_on_the_core_and_sets_its_gains_and_force_in_place():
    from bilateral.console.loop import console_scenario
    from bilateral.live.side import Side

    sc = console_scenario(load_scenario("paper-s1"))  # constant operator profiles, set from outside
    side = Side(sc, "local", 1000.0)
    assert side._law is not None and side.driver._core is not None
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
    law = planar_law(plan, "local", ops)
    with pytest.raises(ValueError, match="y: expected 4 entries, got 3"):
        law.outputs(0.0, np.zeros(3), None)
    with pytest.raises(ValueError, match="peer: expected 2 entries, got 3"):
        law.outputs(0.0, np.zeros(4), np.zeros(3))
    plant = _core.SimulatedPlanar(model=side_model(plan, "local", ops))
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
    committed = Path(__file__).parents[1] / "src" / "bilateral" / "_core.pyi"
    assert out.read_text() == committed.read_text(), "regenerate: python -m nanobind.stubgen -m bilateral._core " \
        "-o src/bilateral/_core.pyi"


@pytest.mark.parametrize("name", PLANAR)
def test_the_core_law_agrees_with_an_independent_numpy_derivation(name):
    # the offline reference loop's own law (sim/reference.py: zeta through numpy.linalg.pinv and
    # the product rule on J^+, eq. (7) by npd_torque_numpy), against the core's at common states
    from bilateral.controllers.npd import npd_torque_numpy

    sc = load_scenario(name)
    plan = models_plan(sc)
    ops = operator_encodings(sc)[:2]
    law = planar_law(plan, "remote", ops)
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


@pytest.mark.parametrize("kind", ["npd", "tdpa"])
@pytest.mark.parametrize("which", ["local", "remote"])
def test_the_cores_whole_tick_is_the_python_composition_of_its_parts(kind, which):
    # Side.step on a simulated planar robot is one compiled call (law, passivity observer and
    # TDPA's damper, plant, law); the same side stepped through the Python composition of the
    # parts (outputs, passivity_step, the driver's write) over 3 000 ticks of random peers and
    # energies, with dropouts. nP+D agrees to round-off; TDPA to 1e-6 rad, as its damper switches
    # on the sign of W and NumPy's dot products round (fused multiply-adds) otherwise than the core
    from bilateral.live.side import Side

    sc = load_scenario("paper-s1")
    if kind == "tdpa":
        sc = sc.with_changes({"controller": {"kind": "tdpa", "phi": 2.0, "sigma_local": 1.86, "sigma_remote": 6.24}})
    fused, composed = Side(sc, which, 1000.0), Side(sc, which, 1000.0)
    assert fused._tick is not None
    composed._tick = None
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
    assert fused.t == composed.t and fused.driver.t == composed.driver.t
    assert worst <= (1e-12 if kind == "npd" else 1e-6)
    assert (dampers > 0) == (kind == "tdpa")  # the damper acts (7-11 ticks here) for TDPA only
