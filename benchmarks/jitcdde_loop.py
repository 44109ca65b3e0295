"""Benchmark-only peer of the compiled closed loop in ``jitcdde`` (an adaptive, compiled DDE
solver: Bogacki-Shampine 3(2) with cubic Hermite interpolation of the past).

The same closed loop as :mod:`bilateral.sim.kernel` (eqs. 1-7 of the paper, Section 6 models)
is written symbolically in SymEngine, compiled to C by jitcdde, and integrated adaptively.
Only the two robots are integrated (state ``[q_l, qd_l, q_r, qd_r]``, no Lyapunov
quadratures); the delayed signals ``X_l(t - d_l(t))`` and ``X_r(t - d_r(t))`` are the forward
kinematics of the delayed joint angles ``y(i, t - d)``.

    .venv/bin/python benchmarks/jitcdde_loop.py [--t-end 20 150] [--rtol 1e-10] [--atol 1e-10]
                                               [paper-s1 paper-s3]

prints one JSON line per scenario and end time: jitcdde's result (``seconds``,
``compile_seconds``, ``x_final``, accepted ``steps``), our kernel's ``x_final`` and wall
time, and ``max_diff = max |x_final - ours|`` [m].

Conventions and limitations:

* Initial past: constant (the initial state) for ``t <= 0``. Because the delays depend on
  time, ``step_on_discontinuities`` is not available (jitcdde raises for non-constant delays);
  the start is handled with ``adjust_diff`` (jitcdde's documented alternative): it replaces the
  derivative of the last anchor by the true ``f(0, y0)``. The delayed components (the joint
  angles) have ``qd0 = 0`` and so stay exactly constant in the past (``q`` is C^1 at 0); the
  past of the joint rates is never read. The remaining jump (in ``qdd`` at ``t = 0``, seen by
  the other robot through ``t - d(t) = 0`` two derivatives further down) is left to the
  adaptive step control, as are the delay touching 0 (jitcdde iterates when the past lies
  within the step).
* Non-smooth terms are written exactly, without smoothing: saturation ``min(B, max(-B, tau))``
  (C ``fmin``/``fmax``), the clipped delay ``max(0, d)``, the wall ``max(0, k delta - c n.Xd)``
  while ``delta > 0`` and the operator profiles as ``Piecewise`` (C ternaries). jitcdde does
  not locate these events; its error control shrinks the step around them. With wall damping
  ``c > 0`` the force jumps at contact onset and the step has to shrink to about tol/jump:
  pass ``min_step=1e-16`` to :func:`run_scenario` then (the paper's walls have ``c = 0``).
* The null-space singularity guard of the kernel (``zeta = 0`` when ``det(J J^T) <= 1e-14``)
  is reproduced with a ``Piecewise``.
* Supported: quadratic-family sub-tasks, delay profiles that encode as sums of sinusoids
  (constant, sinusoid, random) or linear tables, forces constant / piecewise-linear / Hann /
  sums, the wall environment, shaping ``atan`` / ``tanh``, models ``planar`` and
  ``planar-rods``; the rest raises ``NotImplementedError``.
* jitcxde_common compiles through ``setuptools.setup()``, which reads ``pyproject.toml`` in
  the working directory; the compile therefore runs in a scratch directory.
* ``seconds`` includes jitcdde's per-step Python driver loop (``integrate``); jitcdde
  compiles with ``-O3 -ffast-math -march=native``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
import time
import warnings
from dataclasses import replace

import numpy as np
import symengine as se

__all__ = ["build", "our_x_final", "run_jitcdde", "run_scenario"]


# ----------------------------------------------------------------------------- symbolic pieces
class _Helpers:
    """Collects jitcdde helpers (symbol, expression): straight-line code for the C compiler."""

    def __init__(self) -> None:
        self.items: list[tuple[se.Symbol, se.Expr]] = []

    def __call__(self, name: str, expr):
        expr = se.sympify(expr)
        if expr.is_Number:
            return expr
        s = se.Symbol(f"hlp_{name}_{len(self.items)}")
        self.items.append((s, expr))
        return s


def _chain_terms(H: _Helpers, tag: str, chain, q, qd):
    """``M, C, G, X, J, Jdot`` of a planar chain (see :func:`bilateral.model.robots.planar.planar_terms`),
    as helper symbols. ``q, qd`` are symbolic lists."""
    n = len(q)
    L = [float(v) for v in chain.lengths]
    r = [float(v) for v in chain.levers]
    mass = [float(v) for v in chain.masses]
    inert = [float(v) for v in chain.inertias]
    g = float(chain.gravity)
    th = [H(f"{tag}th{a}", sum(q[: a + 1])) for a in range(n)]
    om = [H(f"{tag}om{a}", sum(qd[: a + 1])) for a in range(n)]
    c = [H(f"{tag}c{a}", se.cos(th[a])) for a in range(n)]
    s = [H(f"{tag}s{a}", se.sin(th[a])) for a in range(n)]

    def point_jac(k, lever):
        """Columns i <= k of the Jacobian of the point on link k at ``lever`` and its rate."""
        jx, jy, jdx, jdy = [0] * n, [0] * n, [0] * n, [0] * n
        ax = -lever * s[k]
        ay = lever * c[k]
        adx = -lever * c[k] * om[k]
        ady = -lever * s[k] * om[k]
        for i in range(k, -1, -1):
            if i < k:
                ax = ax - L[i] * s[i]
                ay = ay + L[i] * c[i]
                adx = adx - L[i] * c[i] * om[i]
                ady = ady - L[i] * s[i] * om[i]
            jx[i], jy[i], jdx[i], jdy[i] = ax, ay, adx, ady
        return jx, jy, jdx, jdy

    M = [[0] * n for _ in range(n)]
    C = [[0] * n for _ in range(n)]
    G = [0] * n
    for k in range(n):
        jx, jy, jdx, jdy = point_jac(k, r[k])
        jx = [H(f"{tag}J{k}x{i}", jx[i]) for i in range(n)]
        jy = [H(f"{tag}J{k}y{i}", jy[i]) for i in range(n)]
        jdx = [H(f"{tag}Jd{k}x{i}", jdx[i]) for i in range(n)]
        jdy = [H(f"{tag}Jd{k}y{i}", jdy[i]) for i in range(n)]
        for i in range(k + 1):
            G[i] = G[i] + g * mass[k] * jy[i]
            for j in range(k + 1):
                M[i][j] = M[i][j] + mass[k] * (jx[i] * jx[j] + jy[i] * jy[j]) + inert[k]
                C[i][j] = C[i][j] + mass[k] * (jx[i] * jdx[j] + jy[i] * jdy[j])
    M = [[H(f"{tag}M{i}{j}", M[i][j]) for j in range(n)] for i in range(n)]
    C = [[H(f"{tag}C{i}{j}", C[i][j]) for j in range(n)] for i in range(n)]
    G = [H(f"{tag}G{i}", G[i]) for i in range(n)]
    jx, jy, jdx, jdy = point_jac(n - 1, L[n - 1])
    J = [[H(f"{tag}Jx{i}", jx[i]) for i in range(n)], [H(f"{tag}Jy{i}", jy[i]) for i in range(n)]]
    Jd = [[H(f"{tag}Jdx{i}", jdx[i]) for i in range(n)], [H(f"{tag}Jdy{i}", jdy[i]) for i in range(n)]]
    X = [H(f"{tag}X", sum(L[a] * c[a] for a in range(n))), H(f"{tag}Y", sum(L[a] * s[a] for a in range(n)))]
    return M, C, G, X, J, Jd


def _tip(H: _Helpers, tag: str, lengths, q):
    """End-effector position of a planar chain at (delayed) joint angles ``q``."""
    th = 0
    x = 0
    yy = 0
    for a, L in enumerate(lengths):
        th = th + q[a]
        tha = H(f"{tag}th{a}", th)
        x = x + float(L) * se.cos(tha)
        yy = yy + float(L) * se.sin(tha)
    return [H(f"{tag}X", x), H(f"{tag}Y", yy)]


def _table(points_t, points_v, tt):
    """Linear interpolation in a table, held constant outside (``channel.table_value``)."""
    ts = [float(v) for v in points_t]
    vs = [float(v) for v in points_v]
    pieces = [(vs[0], tt <= ts[0])]
    for k in range(len(ts) - 1):
        t0, t1, v0, v1 = ts[k], ts[k + 1], vs[k], vs[k + 1]
        if t1 > t0:
            pieces.append((v0 + (v1 - v0) * (tt - t0) / (t1 - t0), tt < t1))
    pieces.append((vs[-1], True))
    return se.Piecewise(*pieces)


def _delay_expr(profile, tt):
    """``d(t)`` of a delay profile, clipped at 0 like ``channel.delay_value``."""
    code, p = profile.encode()
    p = [float(v) for v in p]
    if code == 0:  # offset, n, (a, w, phase) * n
        d = p[0]
        for i in range(int(p[1])):
            a, w, ph = p[2 + 3 * i : 5 + 3 * i]
            d = d + a * se.sin(w * tt + ph)
    elif code == 1:  # K, t..., d...
        K = int(p[0])
        d = _table(p[1 : 1 + K], p[1 + K : 1 + 2 * K], tt)
    else:
        raise NotImplementedError(f"delay profile {type(profile).__name__} (expression) is not supported here")
    return se.Max(0, d)


def _force_expr(profile, tt):
    """Operator force [N] of one axis (``forces.force_value``)."""
    from bilateral.model import forces as fo

    if isinstance(profile, fo.ConstantForce):
        return se.sympify(float(profile.value))
    if isinstance(profile, fo.PiecewiseLinearForce):
        return _table([pt[0] for pt in profile.points], [pt[1] for pt in profile.points], tt)
    if isinstance(profile, fo.HannPulse):
        a, t0, w = float(profile.amplitude), float(profile.start), float(profile.width)
        return se.Piecewise((a * se.sin(se.pi * (tt - t0) / w) ** 2, se.And(tt >= t0, tt <= t0 + w)), (0, True))
    if isinstance(profile, fo.SumForce):
        return sum((_force_expr(term, tt) for term in profile.terms_), se.sympify(0))
    raise NotImplementedError(f"force profile {type(profile).__name__}")


def _solve_spd(H: _Helpers, tag: str, A, b):
    """``A x = b`` by Gaussian elimination without pivoting (A symmetric positive definite)."""
    n = len(b)
    A = [list(row) for row in A]
    b = list(b)
    for k in range(n):
        inv = H(f"{tag}inv{k}", 1 / A[k][k])
        for i in range(k + 1, n):
            f = H(f"{tag}f{i}{k}", A[i][k] * inv)
            for j in range(k + 1, n):
                A[i][j] = H(f"{tag}A{i}{j}_{k}", A[i][j] - f * A[k][j])
            b[i] = H(f"{tag}b{i}_{k}", b[i] - f * b[k])
        A[k][k] = inv  # keep the reciprocal of the pivot
    x = [0] * n
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc = acc - A[i][j] * x[j]
        x[i] = H(f"{tag}x{i}", acc * A[i][i])
    return x


def build(sc):
    """Right-hand side, helpers, initial state and maximum delay of a scenario's closed loop.

    Returns ``(f_sym, helpers, y0, max_delay)`` for ``jitcdde(f_sym, helpers=helpers, ...)``.
    State ``[q_l (n), qd_l (n), q_r (m), qd_r (m)]``.
    """
    from jitcdde import t, y

    from bilateral.model.subtask import quadratic_cost_matrices

    ctl = sc.controller
    if ctl.kind != "npd":
        raise NotImplementedError(f"controller {ctl.kind!r}")
    lch, rch = sc.local.chain(), sc.remote.chain()
    n, m = lch.dof, rch.dof
    z = 2
    st = sc.subtask
    if st.kind == "manipulability":
        raise NotImplementedError("manipulability sub-task is not implemented in the jitcdde peer")
    Q, cvec = quadratic_cost_matrices(st.kind, m, {"Q": st.Q, "c": st.c, "center": st.center, "weight": st.weight})
    phi = [float(v) for v in ctl.phi]
    b = float(ctl.b)
    if ctl.shaping == "atan":
        shape = lambda e: b * se.atan(e)
    elif ctl.shaping == "tanh":
        shape = lambda e: b * se.tanh(e)
    else:
        raise NotImplementedError(f"shaping {ctl.shaping!r}")
    sig_l = [float(v) for v in ctl.sigma_local]
    sig_r = [float(v) for v in ctl.sigma_remote]
    B_l = np.broadcast_to(np.asarray(sc.local.torque_limit, dtype=float), (n,))
    B_r = np.broadcast_to(np.asarray(sc.remote.torque_limit, dtype=float), (m,))

    H = _Helpers()
    ql = [y(i) for i in range(n)]
    qdl = [y(n + i) for i in range(n)]
    qr = [y(2 * n + i) for i in range(m)]
    qdr = [y(2 * n + m + i) for i in range(m)]
    lM, lC, lG, lX, lJ, _lJd = _chain_terms(H, "l", lch, ql, qdl)
    rM, rC, rG, rX, rJ, rJd = _chain_terms(H, "r", rch, qr, qdr)

    # delays and delayed positions, eq. (4): e_l = X_l - X_r(t - d_r), e_r = X_r - X_l(t - d_l)
    d_f = _delay_expr(sc.forward, t)    # d_l, local -> remote
    d_b = _delay_expr(sc.backward, t)   # d_r, remote -> local
    qr_del = [H(f"qrdel{i}", y(2 * n + i, t - d_b)) for i in range(m)]
    ql_del = [H(f"qldel{i}", y(i, t - d_f)) for i in range(n)]
    Xr_del = _tip(H, "rdel", rch.lengths, qr_del)
    Xl_del = _tip(H, "ldel", lch.lengths, ql_del)
    cl = [H(f"coordl{j}", phi[j] * shape(lX[j] - Xr_del[j])) for j in range(z)]
    cr = [H(f"coordr{j}", phi[j] * shape(rX[j] - Xl_del[j])) for j in range(z)]

    # remote null-space velocity, eq. (5): Psi = -(Q q + c), Psidot = -Q qd
    psi = [H(f"psi{i}", -(sum(float(Q[i, k]) * qr[k] for k in range(m)) + float(cvec[i]))) for i in range(m)]
    psid = [H(f"psid{i}", -sum(float(Q[i, k]) * qdr[k] for k in range(m))) for i in range(m)]
    a00 = H("A00", sum(rJ[0][i] * rJ[0][i] for i in range(m)))
    a01 = H("A01", sum(rJ[0][i] * rJ[1][i] for i in range(m)))
    a11 = H("A11", sum(rJ[1][i] * rJ[1][i] for i in range(m)))
    det = H("detA", a00 * a11 - a01 * a01)
    idet = H("idetA", 1 / det)
    Ai = [[a11 * idet, -a01 * idet], [-a01 * idet, a00 * idet]]
    v = [H(f"v{a}", sum(rJ[a][i] * psi[i] for i in range(m))) for a in range(z)]
    u = [H(f"u{a}", sum(Ai[a][c_] * v[c_] for c_ in range(z))) for a in range(z)]
    jtu = [H(f"jtu{i}", sum(rJ[a][i] * u[a] for a in range(z))) for i in range(m)]
    jdtu = [H(f"jdtu{i}", sum(rJd[a][i] * u[a] for a in range(z))) for i in range(m)]
    # udot = Ai (Jdot Psi + J Psidot - (Jdot J^T + J Jdot^T) u)
    w = [H(f"w{a}", sum(rJd[a][i] * psi[i] + rJ[a][i] * psid[i] - rJd[a][i] * jtu[i] - rJ[a][i] * jdtu[i]
                        for i in range(m))) for a in range(z)]
    ud = [H(f"ud{a}", sum(Ai[a][c_] * w[c_] for c_ in range(z))) for a in range(z)]
    ok = det > 1e-14  # the kernel's singularity guard (null_space_velocity)
    zeta = [H(f"zeta{i}", se.Piecewise((psi[i] - jtu[i], ok), (0, True))) for i in range(m)]
    zetad = [H(f"zetad{i}", se.Piecewise((psid[i] - jdtu[i] - sum(rJ[a][i] * ud[a] for a in range(z)), ok),
                                         (0, True))) for i in range(m)]

    # controllers, eq. (7), and saturation, eq. (2)
    tl = [H(f"taul{i}", lG[i] - sum(lJ[j][i] * cl[j] for j in range(z)) - sig_l[i] * qdl[i]) for i in range(n)]
    tr = [H(f"taur{i}", sum(rM[i][a] * zetad[a] + rC[i][a] * zeta[a] for a in range(m)) + rG[i]
            - sum(rJ[j][i] * cr[j] for j in range(z)) - sig_r[i] * (qdr[i] - zeta[i])) for i in range(m)]
    tl = [H(f"satl{i}", se.Min(float(B_l[i]), se.Max(-float(B_l[i]), tl[i]))) for i in range(n)]
    tr = [H(f"satr{i}", se.Min(float(B_r[i]), se.Max(-float(B_r[i]), tr[i]))) for i in range(m)]

    # operator and environment
    Fop = [H("Fopx", _force_expr(sc.operator_x, t)), H("Fopy", _force_expr(sc.operator_y, t))]
    env = sc.environment
    if env is None:
        Fenv = [0, 0]
    else:
        nrm = np.asarray(env.normal, dtype=float)
        nrm = nrm / np.linalg.norm(nrm)
        rXd = [sum(rJ[j][i] * qdr[i] for i in range(m)) for j in range(z)]
        delta = H("pen", float(env.position) - sum(float(nrm[j]) * rX[j] for j in range(z)))
        nv = sum(float(nrm[j]) * rXd[j] for j in range(z))
        mag = H("wallmag", se.Piecewise(
            (se.Max(0, float(env.stiffness) * delta - float(env.damping) * nv), delta > 0), (0, True)))
        Fenv = [H(f"Fenv{j}", float(nrm[j]) * mag) for j in range(z)]

    # dynamics, eq. (1): M qdd = S(tau) + J^T F - C qd - G
    bl = [H(f"bl{i}", tl[i] - lG[i] + sum(lJ[j][i] * Fop[j] for j in range(z))
            - sum(lC[i][k] * qdl[k] for k in range(n))) for i in range(n)]
    br = [H(f"br{i}", tr[i] - rG[i] + sum(rJ[j][i] * Fenv[j] for j in range(z))
            - sum(rC[i][k] * qdr[k] for k in range(m))) for i in range(m)]
    qddl = _solve_spd(H, "sl", lM, bl)
    qddr = _solve_spd(H, "sr", rM, br)
    f_sym = [*qdl, *qddl, *qdr, *qddr]
    y0 = np.array([*sc.local.q0, *sc.local.qd0, *sc.remote.q0, *sc.remote.qd0], dtype=float)
    max_delay = max(sc.forward.bounds(sc.duration).maximum, sc.backward.bounds(sc.duration).maximum)
    return f_sym, H.items, y0, float(max_delay)


def _tip_numeric(lengths, q) -> tuple[float, float]:
    th = np.cumsum(q)
    L = np.asarray(lengths, dtype=float)
    return float(np.sum(L * np.cos(th))), float(np.sum(L * np.sin(th)))


# ----------------------------------------------------------------------------- runs
def run_jitcdde(name: str, t_end: float, rtol: float = 1e-10, atol: float = 1e-10, *,
                chunk: float = 1.0) -> dict:
    """Integrate scenario ``name`` up to ``t_end`` [s] with jitcdde.

    Returns ``{"seconds", "compile_seconds", "x_final", ...}``: integration wall time [s]
    (initial-past handling and the adaptive loop), symbolic generation plus C compilation
    [s], ``[X_l_x, X_l_y, X_r_x, X_r_y]`` at ``t_end`` [m]; extra keys ``symbolic_seconds``
    (the symbolic part of ``compile_seconds``) and ``steps`` (accepted steps).
    """
    from bilateral.config.scenario import load_scenario

    return run_scenario(replace(load_scenario(name), duration=float(t_end)), rtol, atol, chunk=chunk)


def run_scenario(sc, rtol: float = 1e-10, atol: float = 1e-10, *, chunk: float = 1.0, **integration) -> dict:
    """:func:`run_jitcdde` for a scenario object, integrated up to ``sc.duration``. The
    integration goes in chunks of ``chunk`` s so that jitcdde can forget the past beyond
    ``max_delay`` (the adaptive steps do not stop at the chunk ends). ``integration``
    overrides jitcdde's ``set_integration_parameters`` (defaults here: ``first_step=1e-3``,
    ``max_step=0.05``)."""
    from jitcdde import jitcdde

    t_end = float(sc.duration)
    n = sc.local.dof
    m = sc.remote.dof
    t0 = time.perf_counter()
    f_sym, helpers, y0, max_delay = build(sc)
    dde = jitcdde(f_sym, helpers=helpers, n=len(f_sym), max_delay=max_delay, verbose=False)
    symbolic_seconds = time.perf_counter() - t0
    # jitcxde_common builds the extension with setuptools.setup(), which reads a
    # pyproject.toml in the working directory (the project's own one would be validated and,
    # with this setuptools, rejected): compile from an empty scratch directory
    with tempfile.TemporaryDirectory(prefix="jitcdde_build_") as scratch, contextlib.chdir(scratch):
        dde.compile_C(simplify=False, do_cse=False)
    compile_seconds = time.perf_counter() - t0

    counter = {"steps": 0}
    plain_try = dde.try_single_step

    def counted_try(length):
        accepted = plain_try(length)
        counter["steps"] += bool(accepted)
        return accepted

    dde.try_single_step = counted_try  # integrate() calls self.try_single_step

    t1 = time.perf_counter()
    dde.constant_past(y0, time=0.0)
    dde.set_integration_parameters(**{"rtol": rtol, "atol": atol, "first_step": 1e-3, "max_step": 0.05,
                                      **integration})
    # delays depend on t: step_on_discontinuities is not applicable; adjust_diff sets the
    # derivative of the t = 0 anchor to f(0, y0) (the delayed angles stay exactly constant)
    dde.adjust_diff()
    targets = [*np.arange(chunk, t_end, chunk), t_end]
    state = None
    for target in targets:
        state = dde.integrate(float(target))
    seconds = time.perf_counter() - t1
    xl = _tip_numeric(sc.local.link_lengths, state[:n])
    xr = _tip_numeric(sc.remote.link_lengths, state[2 * n: 2 * n + m])
    return {"seconds": seconds, "compile_seconds": compile_seconds, "x_final": [*xl, *xr],
            "symbolic_seconds": symbolic_seconds, "steps": counter["steps"]}


def our_x_final(name: str, t_end: float) -> tuple[list[float], float, dict]:
    """Our kernel's ``x_final``, its wall time [s] and a few diagnostics."""
    from bilateral.config.scenario import load_scenario
    from bilateral.sim.run import simulate

    sc = replace(load_scenario(name), duration=t_end)
    r = simulate(sc, progress=False)
    tr = r.trajectory
    ours = [float(tr["local_x"][-1]), float(tr["local_y"][-1]), float(tr["remote_x"][-1]), float(tr["remote_y"][-1])]
    tau_cmd = max(float(np.abs(tr[c]).max()) for c in tr.columns if "tau_cmd" in c)
    diag = {"step": r.step, "steps": r.steps, "max_abs_tau_cmd": tau_cmd,
            "min_remote_manip_det": float(tr["remote_manip_det"].min()), "contact_events": r.contact_events}
    return ours, r.wall_seconds, diag


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, nargs="+", default=[20.0, 150.0])
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--atol", type=float, default=1e-10)
    ap.add_argument("scenarios", nargs="*", default=["paper-s1", "paper-s3"])
    args = ap.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    for t_end in args.t_end:
        for name in args.scenarios:
            res = run_jitcdde(name, t_end, rtol=args.rtol, atol=args.atol)
            ours, our_seconds, diag = our_x_final(name, t_end)
            diff = max(abs(a - b) for a, b in zip(res["x_final"], ours))
            print(json.dumps({"scenario": name, "t_end": t_end, "rtol": args.rtol, "atol": args.atol, **res,
                              "ours_x_final": ours, "ours_seconds": our_seconds, "ours": diag,
                              "max_diff": diff}), flush=True)


if __name__ == "__main__":
    main()
