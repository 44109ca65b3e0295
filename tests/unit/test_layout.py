"""The layouts of the compiled core's flat arrays (bilateral.sim.layout): each tiles its buffer,
the per-run index the core reads agrees with the table, the state and the delay line keep the
order the core documents (src/core/closed_loop.hpp), and every recorded value lands in the column
named for it."""

from __future__ import annotations

from dataclasses import replace
from math import prod

import numpy as np
import pytest

from bilateral.model import channel as ch
from bilateral.model import forces as fo
from bilateral.model.channel import delay_value
from bilateral.model.forces import force_value, wall_force
from bilateral.model.shaping import shape_integral
from bilateral.sim import layout as L
from bilateral.sim.plan import compile_plan, initial_coupling_energy
from bilateral.sim.reference import ReferenceLoop
from bilateral.sim.run import simulate
from bilateral.sim.trajectory import trajectory_columns
from conftest import shortened

SIZES = [(1, 1, 2), (2, 3, 2), (3, 7, 3), (7, 7, 2), (6, 4, 3)]
LAYOUTS = [L.STATE, L.HISTORY, L.AUX, L.ROW]
INDEXED = [("state", L.STATE, L.StateSlot), ("history", L.HISTORY, L.HistorySlot), ("aux", L.AUX, L.AuxSlot),
           ("row", L.ROW, L.RowSlot)]


@pytest.mark.parametrize("layout", LAYOUTS, ids=lambda lay: lay.title)
@pytest.mark.parametrize("n,m,z", SIZES)
def test_layout_tiles_its_buffer_without_gaps_or_overlaps(layout, n, m, z):
    # each slot's floats, from its shape evaluated directly, laid end to end
    sizes = [prod(e(n, m, z) for e in slot.shape) for slot in layout.slots]
    assert all(s > 0 for s in sizes)
    mark = np.zeros(layout.size(n, m, z), dtype=int)
    start = 0
    for k, slot in enumerate(layout.slots):
        assert layout.offset(slot.name, n, m, z) == start
        assert layout.shape(k, n, m, z) == tuple(e(n, m, z) for e in slot.shape)
        mark[layout.slice(k, n, m, z)] += 1
        start += sizes[k]
    assert layout.size(n, m, z) == start == sum(sizes)
    assert np.all(mark == 1)


@pytest.mark.parametrize("field,layout,slots", INDEXED, ids=[f for f, _, _ in INDEXED])
@pytest.mark.parametrize("n,m,z", SIZES)
def test_kernel_index_agrees_with_the_table(field, layout, slots, n, m, z):
    assert [s.name for s in slots] == list(layout.names)
    offsets = getattr(L.kernel_index(n, m, z), field)
    assert offsets.dtype == np.int64 and offsets.shape == (len(layout.slots) + 1,)
    for slot in slots:
        assert offsets[slot] == layout.offset(slot.name, n, m, z), slot
    assert offsets[-1] == layout.size(n, m, z)


@pytest.mark.parametrize("axes", [("x", "y"), ("x", "y", "z")])
@pytest.mark.parametrize("n,m", [(2, 3), (4, 7)])
def test_row_table_names_every_column_once_in_the_documented_order(n, m, axes):
    cols = trajectory_columns(n, m, axes)
    assert len(cols) == len(set(cols)) == L.ROW.size(n, m, len(axes))
    head = (["t"] + [f"local_q{i + 1}" for i in range(n)] + [f"local_qd{i + 1}" for i in range(n)]
            + [f"local_{a}" for a in axes] + [f"remote_q{i + 1}" for i in range(m)]
            + [f"remote_qd{i + 1}" for i in range(m)] + [f"remote_{a}" for a in axes])
    assert list(cols[:len(head)]) == head
    assert cols[-5:] == ("lyapunov", "lyapunov_v1", "lyapunov_v2", "lyapunov_v3", "lyapunov_v4")


def test_state_vector_is_the_one_the_core_documents_and_the_plan_builds():
    # src/core/closed_loop.hpp: y = [q_l (n), qd_l (n), q_r (m), qd_r (m), E_op, E_env, W_l, W1_l, W_r, W1_r]
    n, m, z = 2, 3, 2
    # then the baseline schemes' [X_rd (z), U_l (z), V_r (z)] and the two-port's five energies
    q = 2 * n + 2 * m
    documented = {"local_q": 0, "local_qd": n, "remote_q": 2 * n, "remote_qd": 2 * n + m, "E_op": q,
                  "E_env": q + 1, "local_W": q + 2, "remote_W": q + 4, "wave_target": q + 6,
                  "wave_sent": q + 6 + z, "port_energy": q + 6 + 3 * z}
    assert {name: L.STATE.offset(name, n, m, z) for name in L.STATE.names} == documented
    assert L.STATE.size(n, m, z) == q + 6 + 3 * z + 5
    # the delay line: [X_l, X_r, W_l, W1_l, W_r, W1_r], then [q_l, q_r, U_l, V_r, E_in_l, E_in_r]
    assert [L.HISTORY.offset(name, n, m, z) for name in L.HISTORY.names] == [
        0, z, 2 * z, 2 * z + 2, 2 * z + 4, 2 * z + 4 + n, 2 * z + 4 + n + m, 4 * z + 4 + n + m]
    sc = shortened("paper-s1", 0.1)
    plan = compile_plan(sc)
    assert plan.y0.shape == (L.STATE.size(plan.n, plan.m, plan.z),)
    assert np.array_equal(plan.y0[L.STATE.slice("remote_q", plan.n, plan.m, plan.z)], sc.remote.q0)
    assert np.all(plan.y0[L.STATE.offset("E_op", plan.n, plan.m, plan.z):L.STATE.offset(
        "port_energy", plan.n, plan.m, plan.z)] == 0.0)  # nP+D: no wave command
    stored = initial_coupling_energy(sc)
    assert stored > 0
    assert plan.y0[L.STATE.slice("port_energy", plan.n, plan.m, plan.z)] == pytest.approx(
        [stored, stored / 2, 0.0, stored / 2, 0.0])


@pytest.mark.parametrize("name", ["paper-s1", "panda-wall"])
def test_record_row_puts_each_known_value_in_the_column_named_for_it(name):
    from bilateral.config.scenario import load_scenario
    from bilateral.sim.core_structures import closed_loop

    sc = load_scenario(name)
    plan = compile_plan(sc)
    n, m, axes = plan.n, plan.m, sc.task_axes
    z = len(axes)
    trees = tuple(spec.chain().kinematic_tree() if spec.model == "urdf" else None for spec in (sc.local, sc.remote))
    loop = closed_loop(plan, *trees)
    cols = trajectory_columns(n, m, axes)
    rng = np.random.default_rng(5)
    y = rng.uniform(1.0, 2.0, loop.state_size)
    aux = rng.uniform(3.0, 4.0, L.AUX.size(n, m, z))
    lX, rX = rng.uniform(5.0, 6.0, z), rng.uniform(7.0, 8.0, z)
    hist_val = rng.uniform(9.0, 10.0, (2, loop.history_columns))
    hist_der = np.zeros_like(hist_val)
    t_grid = np.array([0.0, 0.3])
    dmax_fwd, dmax_bwd = plan.dmax_fwd, plan.dmax_bwd
    t = min(dmax_fwd, dmax_bwd)  # both delayed times at or before t_grid[0]: the delay line gives hist_val[0]
    assert t > 0.0
    row = np.asarray(loop.record_row(t, 1, y, aux, lX, rX, t_grid, hist_val, hist_der))
    got = dict(zip(cols, row.tolist(), strict=True))
    # the state and the delay line in the order src/core/closed_loop.hpp documents
    qb = 2 * n + 2 * m
    expected = {"t": t}
    for i in range(n):
        expected[f"local_q{i + 1}"], expected[f"local_qd{i + 1}"] = y[i], y[n + i]
    for i in range(m):
        expected[f"remote_q{i + 1}"], expected[f"remote_qd{i + 1}"] = y[2 * n + i], y[2 * n + m + i]
    for j, a in enumerate(axes):
        expected[f"local_{a}"], expected[f"remote_{a}"] = lX[j], rX[j]
    # the outputs by their name in aux
    for slot in L.RECORDED_OUTPUTS:
        values = aux[L.AUX.slice(slot.name, n, m, z)]
        if slot.columns is None:
            names = [slot.name]
        elif "{axis}" in slot.columns:
            names = [slot.columns.format(axis=a) for a in axes]
        else:
            names = [slot.columns.format(joint=i + 1) for i in range(len(values))]
        expected.update(zip(names, values, strict=True))
    v1, v3 = aux[L.AUX.offset("lyapunov_v1", n, m, z)], aux[L.AUX.offset("lyapunov_v3", n, m, z)]
    v2 = y[qb] + y[qb + 1]
    expected.update(lyapunov_v1=v1, lyapunov_v2=v2, lyapunov_v3=v3)
    # V4 and the total are the kernel's quadratures: checked against independent ones of the recorded
    # states, not re-derived here (tests/system/test_sampled_lyapunov.py::test_sampled_v_matches_the_offline_kernels_v)
    assert set(expected) | {"lyapunov", "lyapunov_v4"} == set(cols)
    assert {k: got[k] for k in expected} == pytest.approx(expected, rel=1e-15, abs=0)


@pytest.mark.slow
def test_recorded_outputs_of_a_run_are_the_quantities_their_columns_name():
    # every output column recomputed from the recorded joint states with independent NumPy
    # code: a column written to another column's slot breaks one of these identities. Two
    # different delays and two different operator forces keep the paired columns apart.
    sc = shortened("paper-s3", 6.0)
    sc = replace(sc, backward=ch.ConstantDelay(0.05), operator_y=fo.ConstantForce(0.4))
    res = simulate(sc, progress=False)
    assert res.status == "finished" and res.contact_events >= 1
    tr, plan = res.trajectory, res.plan
    n, m = plan.n, plan.m
    loop = ReferenceLoop(sc, plan)
    local, remote = sc.local.chain(), sc.remote.chain()
    ql, qdl = tr.block("local_q", n), tr.block("local_qd", n)
    qr, qdr = tr.block("remote_q", m), tr.block("remote_qd", m)
    phi, b = np.asarray(sc.controller.phi), sc.controller.b
    in_contact = 0
    for k, t in enumerate(tr.t):
        Ml, _, _, Xl, Jl, _ = local.terms(ql[k], qdl[k])
        Mr, Cr, Gr, Xr, Jr, Jdr = remote.terms(qr[k], qdr[k])
        zeta, zetad = loop.zeta_terms(qr[k], qdr[k], Jr, Jdr)
        psi = -(plan.Q @ qr[k] + plan.cvec)
        F_env = np.zeros(2)
        pen = wall_force(plan.env_params, Xr, Jr @ qdr[k], F_env)
        in_contact += pen > 0
        row = {c: tr[c][k] for c in tr.columns}
        expect = {
            "local_x": Xl[0], "local_y": Xl[1], "remote_x": Xr[0], "remote_y": Xr[1],
            "operator_fx": force_value(plan.op_x, t), "operator_fy": force_value(plan.op_y, t),
            "env_fx": F_env[0], "env_fy": F_env[1], "penetration": pen,
            "d_forward": delay_value(plan.fwd_code, plan.fwd_params, t), "d_backward": 0.05,
            "dissipation_remote": np.abs(Mr @ zetad + Cr @ zeta).max(),
            "local_manip_det": np.linalg.det(Jl @ Jl.T), "remote_manip_det": np.linalg.det(Jr @ Jr.T),
            "lyapunov_v1": 0.5 * qdl[k] @ Ml @ qdl[k] + 0.5 * (qdr[k] - zeta) @ Mr @ (qdr[k] - zeta),
            "lyapunov_v3": sum(phi[j] * shape_integral(0, b, Xl[j] - Xr[j]) for j in range(2)),
        }
        w = qdr[k] - psi  # eq. (45): the sub-task tracking error is the null-space part of qd - Psi
        ste = w - np.linalg.pinv(Jr) @ (Jr @ w)
        for i in range(m):
            expect[f"ste{i + 1}"] = ste[i]
        # eq. (7) on the remote side, with its recorded coordination force Phi P(e_r)
        coord = np.array([row["coordination_fx"], row["coordination_fy"]])
        tau_cmd = Mr @ zetad + Cr @ zeta + Gr - Jr.T @ coord - plan.rsigma * (qdr[k] - zeta)
        for i in range(m):
            expect[f"remote_tau_cmd{i + 1}"] = tau_cmd[i]
        for side, B, count in (("local", plan.lB, n), ("remote", plan.rB, m)):
            for i in range(count):  # eq. (2): the applied torque is the saturated command
                expect[f"{side}_tau{i + 1}"] = np.clip(row[f"{side}_tau_cmd{i + 1}"], -B[i], B[i])
        got = {c: row[c] for c in expect}
        assert got == pytest.approx(expect, rel=1e-9, abs=1e-11), t
        parts = row["lyapunov_v1"] + row["lyapunov_v2"] + row["lyapunov_v3"] + row["lyapunov_v4"]
        assert row["lyapunov"] == pytest.approx(parts, rel=1e-12, abs=1e-14)
    assert in_contact > 10
    # the coordination force is Phi P(e_r) with e_r = X_r(t) - X_l(0) while t - d_l(t) < 0 (eq. 7)
    early = tr.t < tr["d_forward"]
    assert early.sum() >= 5
    e_r = tr.positions("remote")[early] - tr.positions("local")[0]
    assert np.allclose(tr["coordination_fx"][early], phi[0] * b * np.arctan(e_r[:, 0]), rtol=0, atol=1e-12)
    assert np.allclose(tr["coordination_fy"][early], phi[1] * b * np.arctan(e_r[:, 1]), rtol=0, atol=1e-12)
