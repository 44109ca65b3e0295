"""The adaptive default integrator (``solver.method = "auto"``): the Rosenbrock-W method
ROS34PW2 with an embedded error estimate and step control. The step loop is the compiled
core's (``src/core/integrate/ros34pw2.hpp``, no Python per step); this module holds the
method's tableau (the core's coefficients are checked against it to the last bit), the step
controller's constants and the driver that runs the core's loop in pauses.

Why this method (measured, see ``benchmarks/RESULTS.md``): the closed loop is stiff only
through the joint damping ``-Sigma (qd - zeta)`` of eq. (7) (``eig(M^-1 Sigma)`` reaches
1.4e3 1/s on the paper's remote arm) and, in contact, the wall's spring and damper; the
solution's own time scales are seconds. A linearly implicit method needs one linear solve
per stage and no Newton iteration, and a *W*-method keeps its order with any approximation
``A`` of the Jacobian (Rang & Angermann 2005), so ``A`` holds exactly the stiff terms, in
closed form (no finite differences):

    A = [[0, I], [-M^-1 K, -M^-1 D]]     (state (q, qd) of each robot, eq. 1)
    D = Sigma (joints not saturated, eq. 2) + c J^T n n^T J  (wall in contact)
    K = k J^T n n^T J                                        (wall in contact)

with ``M``, ``J``, the saturation and the contact state taken at the start of the step.
``I - h gamma A`` is then solved robot by robot through the symmetric positive-definite
``M / (h gamma) + D + h gamma K`` (Cholesky), ``n x n`` and ``m x m``. The quadratures of
the Lyapunov functional are not stiff (their rows of ``A`` are 0).

ROS34PW2: 4 stages, order 3, embedded order 2, L-stable, stiffly accurate, W-method of
order 3 (J. Rang, L. Angermann, "New Rosenbrock W-methods of order 3 for partial
differential algebraic equations of index 1", BIT 45 (2005) 761-787, Table 4.1). It is
used in the transformed variables of Hairer & Wanner (Solving ODEs II, sec. IV.7, eq. 7.25),
so a stage needs no product with ``A``.

Step control: weighted RMS norm of the embedded error over the joint angles and rates,
``atol + rtol max(|y_n|, |y_n+1|)``; ``h_new = h min(5, max(0.2, 0.9 err^(-1/3)))``, no
growth right after a rejection. Steps land on every breakpoint (``Plan.knots``: force
profiles, piecewise-linear delays and traces, the end). A contact onset or release inside a
step is located on the cubic Hermite interpolant of the penetration and the step is retaken
up to it, as the RK4 kernel does.

Delays: delayed values come from the step history (cubic Hermite on accepted steps, exact
derivatives, ``src/core/channel/delay_line.hpp``). When the delayed time falls inside the
current step (the delay is shorter than the step; the paper's profile touches 0) the
interpolant of the last accepted interval is extended over the step, an O(h^4)
extrapolation that the error estimate does not see; its effect on the results is measured
against RK4 at a 16x smaller step in ``benchmarks/work_precision.py``. Outputs at
``solver.record_every`` are the cubic Hermite interpolant of the step (O(h^4)) with the
right-hand side evaluated there, so recorded rows need no step to land on them.
"""

from __future__ import annotations

import numpy as np

from bilateral.sim import status as K

__all__ = ["ROS34PW2", "run_in_pauses", "transformed_coefficients"]

# ROS34PW2 in the standard form (Rang & Angermann 2005, Table 4.1):
#   (I - h gamma A) k_i = h f(t + alpha_i h, y + sum_j alpha_ij k_j) + h A sum_j gamma_ij k_j
#   y_n+1 = y_n + sum_i b_i k_i, embedded y^_n+1 = y_n + sum_i bhat_i k_i
GAMMA = 4.3586652150845900e-01
ROS34PW2 = {
    "gamma": GAMMA,
    "alpha": np.array([[0.0, 0.0, 0.0, 0.0],
                       [8.7173304301691801e-01, 0.0, 0.0, 0.0],
                       [8.4457060015369423e-01, -1.1299064236484185e-01, 0.0, 0.0],
                       [0.0, 0.0, 1.0, 0.0]]),
    "gammas": np.array([[GAMMA, 0.0, 0.0, 0.0],
                        [-8.7173304301691801e-01, GAMMA, 0.0, 0.0],
                        [-9.0338057013044082e-01, 5.4180672388095326e-02, GAMMA, 0.0],
                        [2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, GAMMA]]),
    "b": np.array([2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00, GAMMA]),
    "bhat": np.array([3.7810903145819369e-01, -9.6042292212423178e-02, 0.5, 2.1793326075422950e-01]),
}


def transformed_coefficients(tableau: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The method in the variables ``u_i = sum_j gamma_ij k_j`` (Hairer & Wanner IV.7.25):

        (1/(h gamma) I - A) u_i = f(t + c_i h, y + sum_j a_ij u_j) + sum_j (cc_ij / h) u_j
        y_n+1 = y_n + sum_i m_i u_i,  error = sum_i e_i u_i

    Returns ``(a, cc, c, m, e)``: ``a = alpha Gamma^-1``, ``cc = diag(1/gamma) - Gamma^-1``
    (both strictly lower triangular), the stage times ``c = alpha 1``, ``m = b Gamma^-1`` and
    ``e = (b - bhat) Gamma^-1``."""
    ginv = np.linalg.inv(tableau["gammas"])
    a = tableau["alpha"] @ ginv
    cc = np.diag(1.0 / np.diag(tableau["gammas"])) - ginv
    c = tableau["alpha"].sum(axis=1)
    m = tableau["b"] @ ginv
    e = (tableau["b"] - tableau["bhat"]) @ ginv
    return np.tril(a, -1), np.tril(cc, -1), c, m, e


A, CC, C, MW, EW = transformed_coefficients(ROS34PW2)  # the core holds the same doubles (tests check them)
STAGES = 4
ERROR_ORDER = 3.0  # the embedded error is O(h^3): the controller's exponent is 1/3
GROW_MAX = 5.0
SHRINK_MIN = 0.2
SAFETY = 0.9
KNOT_STRETCH = 1.05  # a step that would end within 5 % before a knot is stretched onto it
# a collapse of the error control: more than MAX_TINY_STEPS attempts whose step is at or below
# MIN_STEP_FRACTION max(1, t) [s] (a nanosecond, far below any time scale of a teleoperator)
# since the step was last above RECOVERED_FRACTION max(1, t) (a microsecond). A run whose steps
# collapse for good (a stiff wave channel where its delay touches 0 took millions of steps of
# 1e-12 s) stops soon with that status; the few such steps where the contact force switches on
# at a tight tolerance (paper-s3 at rtol 1e-8 goes down to 3.5e-9 s at an impact, then recovers)
# are taken. A step shortened to land on a knot is only held to round-off.
MIN_STEP_FRACTION = 1e-9
RECOVERED_FRACTION = 1e-6
MAX_TINY_STEPS = 1000


def run_in_pauses(advance, fctl, T, chunks, history, limit, on_pause=None):
    """Drive a resumable adaptive loop to its end: ``advance(t_grid, hist_val, hist_der,
    t_pause) -> status`` is called with pauses every ``T / chunks`` of simulated time [s]
    (``on_pause(t)`` after each, e.g. a progress bar), and with the step ``history`` (``t_grid,
    hist_val, hist_der``) doubled whenever the loop returns
    :data:`~bilateral.sim.status.STATUS_NEEDS_ROOM`, up to ``limit`` bytes for both histories
    (beyond: :data:`~bilateral.sim.status.STATUS_STEP_TOO_SMALL`). Returns ``(status, history)``."""
    t_grid, hist_val, hist_der = history
    cols = hist_val.shape[1]
    pause = 0.0
    while True:
        pause = min(T, pause + T / chunks) if fctl[0] >= pause else pause
        status = advance(t_grid, hist_val, hist_der, pause)
        if on_pause is not None:
            on_pause(float(fctl[0]))
        if status == K.STATUS_NEEDS_ROOM:
            new = 2 * t_grid.shape[0]
            if 2 * new * cols * 8 > limit:
                return K.STATUS_STEP_TOO_SMALL, (t_grid, hist_val, hist_der)
            t_grid = np.concatenate([t_grid, np.zeros(new - t_grid.shape[0])])
            hist_val = np.concatenate([hist_val, np.zeros((new - hist_val.shape[0], cols))])
            hist_der = np.concatenate([hist_der, np.zeros((new - hist_der.shape[0], cols))])
            continue
        if status != K.STATUS_RUNNING:
            return status, (t_grid, hist_val, hist_der)
