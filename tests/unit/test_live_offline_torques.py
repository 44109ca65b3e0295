"""A live side and the offline closed loop command the same torque at a common state, for every
controller kind a node runs (nP+D, P+D, TDPA with its energy margin), planar and URDF robots:
the live Side (``bilateral.live.side``: the core's SideLaw and passivity observer) against one
right-hand side of the offline loop (``bilateral._core.ClosedLoop``) whose delay line holds the
peer's position and input energy that the live side received. Before the core, the live TDPA
ignored ``energy_margin`` (offline, 0.01 -> 5.0 J moved the remote arm by up to 0.477 m; live, by
exactly 0.0)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bilateral.config.scenario import load_scenario
from bilateral.live.side import Side, SimulatedRobot
from bilateral.sim.core_structures import closed_loop
from bilateral.sim.layout import AUX, HISTORY, STATE
from bilateral.sim.plan import compile_plan
from conftest import PassThroughDriver as _Driver

DAMPING = {"sigma_local": 1.86, "sigma_remote": 6.24}
KINDS = {
    "npd": {},
    "npd-width": {"controller": {"kind": "npd", "phi": 2.0, "width": 0.05, **DAMPING}},
    "pd": {"controller": {"kind": "pd", "kp": 2.0, **DAMPING}},
    "tdpa-0.01": {"controller": {"kind": "tdpa", "phi": 2.0, "energy_margin": 0.01, **DAMPING}},
    "tdpa-5": {"controller": {"kind": "tdpa", "phi": 2.0, "energy_margin": 5.0, **DAMPING}},
}


def _scenario(name, kind):
    sc = load_scenario(name).with_changes({"solver.method": "rk4", "solver.step": 1e-3})
    if name == "panda-wall" and kind != "npd":  # its own gains per axis
        change = dict(KINDS[kind])
        change["controller"] = {**change["controller"], "sigma_local": list(sc.controller.sigma_local),
                                "sigma_remote": list(sc.controller.sigma_remote)}
        return sc.with_changes(change)
    return sc.with_changes(KINDS[kind]) if KINDS[kind] else sc


def _trees(sc):
    return tuple(spec.chain().kinematic_tree() if spec.model == "urdf" else None for spec in (sc.local, sc.remote))


def _offline_torques(sc, plan, loop, y, x_peer, e_in_peer, t):
    """One right-hand side at (t, y) with a delay line that holds, at every past time, the local
    and remote positions x_peer = (X_l, X_r) and input energies e_in_peer = (E_in_l, E_in_r)."""
    n, m, z = plan.n, plan.m, plan.z
    cols = HISTORY.size(n, m, z)
    hist_val, hist_der = np.zeros((2, cols)), np.zeros((2, cols))
    hist_val[0, HISTORY.slice("local_position", n, m, z)] = x_peer[0]
    hist_val[0, HISTORY.slice("remote_position", n, m, z)] = x_peer[1]
    hist_val[0, HISTORY.slice("energy_in", n, m, z)] = e_in_peer
    loop.rhs(t, y, 0, False, np.array([0.0, 1.0]), hist_val, hist_der)
    aux = np.asarray(loop.aux)
    return aux[AUX.slice("local_tau_cmd", n, m, z)], aux[AUX.slice("remote_tau_cmd", n, m, z)]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-s1", "panda-wall"])
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_live_and_offline_command_the_same_torque_at_a_common_state(name, kind):
    sc = _scenario(name, kind)
    plan = compile_plan(sc)
    loop = closed_loop(plan, *_trees(sc))
    n, m, z = plan.n, plan.m, plan.z
    sides = {w: Side(sc, w, 1000.0, driver=_Driver(SimulatedRobot(sc, w, 1000.0))) for w in ("local", "remote")}
    rng = np.random.default_rng(17)
    worst, damped, compared = 0.0, 0, 0
    for _ in range(60):
        y = np.array(plan.y0, dtype=float)
        q_l = np.asarray(sc.local.q0) + rng.normal(0.0, 0.3, n)
        q_r = np.asarray(sc.remote.q0) + rng.normal(0.0, 0.3, m)
        qd_l, qd_r = rng.normal(0.0, 1.0, n), rng.normal(0.0, 1.0, m)
        for slot, v in (("local_q", q_l), ("local_qd", qd_l), ("remote_q", q_r), ("remote_qd", qd_r)):
            y[STATE.slice(slot, n, m, z)] = v
        e_out = rng.uniform(0.0, 2.0, 2)  # E_out_l, E_out_r [J]
        # the input energies E_in_l, E_in_r: each side's observer W = E_in,peer - E_out mostly in the
        # gate's range (0, 5 J), sometimes below 0
        e_in = e_out[::-1] + rng.uniform(-0.5, 6.0, 2)
        port = STATE.slice("port_energy", n, m, z)  # [E_ch, E_in_l, E_out_l, E_in_r, E_out_r]
        y[port] = [0.0, e_in[0], e_out[0], e_in[1], e_out[1]]
        X = {}
        for w, q, qd in (("local", q_l, qd_l), ("remote", q_r, qd_r)):
            sides[w].y[:] = np.concatenate([q, qd])
            sides[w].outputs(None)
            X[w] = np.array(sides[w].robot.X)
        x_peer = (X["local"] + rng.normal(0.0, 0.05, z), X["remote"] + rng.normal(0.0, 0.05, z))
        t = 0.5
        tau_l, tau_r = _offline_torques(sc, plan, loop, y, x_peer, e_in, t)
        for w, peer, peer_energy, own_out, offline in (("local", x_peer[1], e_in[1], e_out[0], tau_l),
                                                       ("remote", x_peer[0], e_in[0], e_out[1], tau_r)):
            side = sides[w]
            side.t = t
            side.energy_out = own_out
            side.outputs(peer)
            side.passivity_step(peer_energy)
            p = float(np.dot(side.robot.Xdot, side.robot.coordination))
            if side.damper > 0.0:
                damped += 1
                # the sampled guarantee (a tick lets out at most max(W, 0)) holds, here without acting
                # beyond the continuous law's damper
                assert -p * side.h <= max(peer_energy - own_out, 0.0) + 1e-12
            worst = max(worst, float(np.max(np.abs(np.asarray(side.robot.tau_cmd) - offline))))
            compared += 1
    assert compared == 120
    assert worst <= 1e-12, worst
    assert (damped > 0) == kind.startswith("tdpa")


def test_the_live_energy_margin_changes_the_live_torque():
    """The same live TDPA side at the same state with margins 0.01 and 5 J: within the gate
    (0 < W < 5 J) the larger margin damps more. Before: exactly the same torque."""
    taus = {}
    for margin in (0.01, 5.0):
        sc = _scenario("paper-s1", "tdpa-5").with_changes({"controller.energy_margin": margin})
        side = Side(sc, "remote", 1000.0, driver=_Driver(SimulatedRobot(sc, "remote", 1000.0)))
        side.y[side.n:] = [1.0, -0.5, 0.8]  # moving, so the port has power
        side.outputs(None)
        peer = np.array(side.robot.X) + 0.3 * np.array(side.robot.Xdot) / np.linalg.norm(side.robot.Xdot)
        side.outputs(peer)
        assert float(np.dot(side.robot.Xdot, side.robot.coordination)) < 0.0  # energy flows out of the port
        side.energy_out = 0.0
        side.passivity_step(1.0)  # W = 1 J
        taus[margin] = (np.array(side.robot.tau_cmd), side.damper)
    assert taus[0.01][1] == 0.0 and taus[5.0][1] > 0.0
    assert np.max(np.abs(taus[0.01][0] - taus[5.0][0])) > 1e-3
    assert math.isfinite(taus[5.0][1])
