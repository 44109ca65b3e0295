"""The field's baseline teleoperation schemes, beside the paper's nP+D law (eq. 7), run by the
same closed loop (the compiled core) under the same delays, saturation and contact.

Every scheme is written as ``tau_k = -Theta_k + J_k^T f_k - Sigma_k phi_k`` (task-space
schemes) or ``tau_k = G_k + tau_c,k - B_k qd_k`` (joint-space P+d), where ``f_k`` [N] is the
coupling force the scheme applies to robot ``k``'s end effector; ``Theta`` (eq. 6), the remote
sub-task (eqs. 5, 45) and the joint damping are those of the paper's law.

``"wave"``: wave variables / scattering (Anderson & Spong 1989; Niemeyer & Slotine 1991,
2004), in the task space, per axis::

    u = (b Xd + F) / sqrt(2 b),   v = (b Xd - F) / sqrt(2 b),   Xd^T F = (u^T u - v^T v) / 2

with the wave impedance ``b`` [N s/m]. The local side (velocity in, force out) receives
``v_l(t) = s_r(t) v_r(t - d_r)``, feeds back ``F_l = b Xd_l - sqrt(2 b) v_l`` and sends
``u_l = sqrt(2 b) Xd_l - v_l``; the remote side receives ``u_r(t) = s_l(t) u_l(t - d_l)``, turns
it into the velocity command ``Xd_rd = (sqrt(2 b) u_r - F_r) / b`` and sends
``v_r = u_r - sqrt(2/b) F_r``, where ``F_r = kp (X_rd - X_r) + kd (Xd_rd - Xd_r)`` is the local PD
that tracks the command (its algebraic loop with ``Xd_rd`` solved in closed form,
:func:`wave_remote`). ``s_k = sqrt(1 - d_k'(t))`` is the time-varying-delay scaling of Lozano,
Chopra & Spong (2002), which keeps the channel passive for ``d' < 1``; without it (``scaling =
"none"``) the received waves are those of a constant-delay channel.

The channel's remote port is ``(d/dt X_rd, F_r)``: the power into the channel is
``p_l + p_r = Xd_l^T F_l - (d/dt X_rd)^T F_r`` [W] and its energy ``E_ch = int (p_l + p_r) dt``
[J] (``channel_energy``). With ``d/dt X_rd = Xd_rd`` (the default, ``drift_gain = 0``) ``E_ch(t)``
is the energy of the waves in transit, ``int_{t-d_l}^t u_l^2 / 2 + int_{t-d_r}^t v_r^2 / 2 >= 0``
(with the scaling, by the substitution ``s = t - d(t)``; Niemeyer & Slotine 1991, Lozano et al.
2002): the passivity the scheme is chosen for. Its price is position drift: waves carry
velocities (``d/dt (X_l(t - d_l) - X_rd) = (F_r - F_l(t - d_l)) / b`` under a constant delay), so
the remote keeps any initial offset (paper-s1's 1.48 m) and drifts under damping and
time-varying delay; the drift is measured, not hidden.

The position-drift correction is an explicit opt-in, ``drift_gain = lambda > 0`` [1/s]: the
delayed master position fed forward to the slave (Chopra, Spong & Lozano 2006),
``d/dt X_rd = Xd_rd + lambda (X_l(t - d_l) - X_rd)``. It removes the offset and the drift, but
moves the command without waves: its power ``-lambda (X_l(t - d_l) - X_rd)^T F_r`` enters
``E_ch`` unbounded, and of either sign (paper-s1 under a constant 0.5 s delay each way with
``lambda = 1`` 1/s: ``E_ch`` falls steadily to -6.9 J over 40 s). It is outside the passivity
argument, and the certificate says so. A correction restricted to its dissipative part (applied
only while ``(X_l(t - d_l) - X_rd)^T F_r < 0``) keeps ``E_ch >= 0`` but is no remedy, so it is
not offered: in damped motion the remote PD's force points along the drift, so it rarely acts,
and where it acts it breaks the drift's own cancellation over back-and-forth motion (tried:
the final drift grew from 8 to 18 mm on paper-s1's local arm on both sides).

``"tdpa"``: the time-domain passivity approach (Hannaford & Ryu 2002; Ryu, Artigas & Preusche
2010) around the task-space coupling ``f_k = -Phi P(e_k)`` of eq. (7). Each port's power into
the coupling ``p_k = -Xd_k^T f_k`` is split into input and output energies
``E_in,k = int max(p_k, 0)``, ``E_out,k = int max(-p_k, 0)``; each side sends its ``E_in`` with its
signal and observes ``W_l = E_in,r(t - d_r) - E_out,l(t)`` (Ryu et al. 2010, eq. 10; the same for
the remote side). The passivity controller is a variable damper ``f_k <- f_k - alpha_k Xd_k``:
while ``W_k > eps`` it is off, below it lets out the fraction ``W_k / eps`` of the output power and
at ``W_k <= 0`` none (``alpha_k = (1 - g) max(-p_k, 0) / |Xd_k|^2``, ``g = clip(W_k / eps, 0, 1)``):
the continuous-time form of the sampled controller, ``W_k`` never decreases through 0.

``"pd-joint"``: joint-space P+d (Nuno, Ortega, Barabanov & Basanez 2008; Nuno, Basanez, Ortega
& Spong 2009 for variable delays): ``tau_l = G_l - K (q_l - q_r(t - d_r)) - B_l qd_l``,
``tau_r = G_r - K (q_r - q_l(t - d_l)) - B_r qd_r``, for two robots with the same joints.

The energy bookkeeping is kept for every scheme, nP+D included (:func:`port_powers_npd`): the
two-port between the robots gets ``E_ch = int (p_l + p_r) dt`` [J] (energy into it: negative
values are energy the channel generated) and the four energies of the passivity observers.

The scalar laws here (:func:`wave_transform`, :func:`wave_local`, :func:`wave_remote`,
:func:`passivity_gate`, :func:`delay_rate`) are plain Python, for the tests and analysis; the
simulation runs them in the compiled core (``src/core/law/controller.hpp``, the registry built
from :func:`encode_controller`).
"""

from __future__ import annotations

import math

import numpy as np

from bilateral.model.channel import delay_value
from bilateral.model.controllers import UnknownControllerError, unknown_controller_message

__all__ = [
    "CONTROLLER_CODES",
    "CTRL_NPD",
    "CTRL_PD_JOINT",
    "CTRL_TDPA",
    "CTRL_WAVE",
    "controller_code",
    "encode_controller",
    "passivity_gate",
    "pd_joint_torques_numpy",
    "wave_local",
    "wave_remote",
    "wave_transform",
]

CTRL_NPD = 0  # the nP+D law and the classical P+D (eq. 7): bilateral.model.controllers.npd
CTRL_WAVE = 1
CTRL_TDPA = 2
CTRL_PD_JOINT = 3
#: ``controller.kind`` -> the code the core reads in ``ctrl[0]`` (the kinds of
#: :data:`bilateral.model.controllers.CONTROLLERS`; the core refuses to build a closed loop with any other code).
CONTROLLER_CODES = {"npd": CTRL_NPD, "pd": CTRL_NPD, "wave": CTRL_WAVE, "tdpa": CTRL_TDPA, "pd-joint": CTRL_PD_JOINT}
CTRL_SIZE = 6
DELAY_RATE_STEP = 1e-6  # s: the central difference that gives d'(t) of any encoded profile


def controller_code(kind: object) -> int:
    """The core's code of a controller kind (:data:`CONTROLLER_CODES`).

    Raises
    ------
    bilateral.model.controllers.UnknownControllerError
        If ``kind`` is not a known kind (the message names it and the known kinds).
    """
    code = CONTROLLER_CODES.get(kind) if isinstance(kind, str) else None
    if code is None:
        raise UnknownControllerError(unknown_controller_message(kind))
    return code


def encode_controller(spec) -> np.ndarray:
    """The core's ``ctrl`` array of a :class:`bilateral.config.scenario.ControllerSpec`:
    ``[code, ...]`` with, for ``"wave"``, ``[b, drift_gain, kp, kd, scaling]``, for ``"tdpa"``
    ``[energy_margin]`` and for ``"pd-joint"`` ``[joint_kp]`` (SI units, see the module
    docstring); nothing more for ``"npd"`` and ``"pd"``.

    Raises
    ------
    bilateral.model.controllers.UnknownControllerError
        If ``spec.kind`` is not a known kind: a plan never carries a code the core does not run.
    """
    out = np.zeros(CTRL_SIZE)
    code = controller_code(spec.kind)
    out[0] = code
    if code == CTRL_WAVE:
        out[1:6] = (spec.wave_impedance, spec.drift_gain, spec.remote_kp, spec.remote_kd,
                    1.0 if spec.wave_scaling == "time-varying" else 0.0)
    elif code == CTRL_TDPA:
        out[1] = spec.energy_margin
    elif code == CTRL_PD_JOINT:
        out[1] = spec.joint_kp
    elif code != CTRL_NPD:  # a code of CONTROLLER_CODES without its parameters here
        raise UnknownControllerError(f"controller.kind = {spec.kind!r}: code {code} has no encoding")
    return out


# ----------------------------------------------------------------------------- the laws
def wave_transform(b: float, Xd: float, F: float) -> tuple[float, float]:
    """``(u, v) = ((b Xd + F) / sqrt(2 b), (b Xd - F) / sqrt(2 b))`` of one axis (Niemeyer &
    Slotine 1991): ``b`` [N s/m], ``Xd`` [m/s], ``F`` [N]; ``u, v`` in sqrt(W)."""
    r = math.sqrt(2.0 * b)
    return (b * Xd + F) / r, (b * Xd - F) / r


def wave_local(b: float, Xd: float, v: float) -> tuple[float, float]:
    """The local (velocity-in, force-out) end of the wave channel on one axis: given the
    measured ``Xd`` [m/s] and the received ``v``, the force ``F`` [N] the robot applies to the
    channel (it feels ``-F``) and the wave ``u`` it sends: ``(F, u)``."""
    r = math.sqrt(2.0 * b)
    F = b * Xd - r * v
    return F, r * Xd - v


def wave_remote(b: float, kp: float, kd: float, u: float, Xd: float,
                position_error: float) -> tuple[float, float, float]:
    """The remote end of the wave channel on one axis with the PD that tracks its velocity
    command: given the received ``u``, the robot's ``Xd`` [m/s] and ``X_rd - X_r`` [m], the PD
    force ``F`` [N] on the robot, the command ``Xd_rd`` [m/s] and the wave ``v`` it sends:
    ``(F, Xd_rd, v)``. ``F = kp (X_rd - X_r) + kd (Xd_rd - Xd)`` with
    ``Xd_rd = (sqrt(2 b) u - F) / b`` is solved for ``F``:
    ``F = (kp (X_rd - X_r) + kd (sqrt(2/b) u - Xd)) / (1 + kd / b)``."""
    s = math.sqrt(2.0 / b)
    F = (kp * position_error + kd * (s * u - Xd)) / (1.0 + kd / b)
    Xd_cmd = (math.sqrt(2.0 * b) * u - F) / b
    return F, Xd_cmd, u - s * F


def passivity_gate(W: float, eps: float) -> float:
    """The fraction ``g`` in [0, 1] of a port's output power that the passivity controller lets
    through at the observed energy ``W`` [J] with the margin ``eps`` [J]: 1 above ``eps``, 0 at
    or below 0, ``W / eps`` between."""
    if eps <= W:
        return 1.0
    if W <= 0.0:
        return 0.0
    return W / eps


def delay_rate(code: int, params, t: float, stack=None) -> float:
    """``d'(t)`` [s/s] of an encoded delay profile by a central difference of
    ``h =`` :data:`DELAY_RATE_STEP` (exact for piecewise-linear profiles away from their knots, error
    ``O(1e-12) d'''`` for smooth ones) over ``[max(t - h, 0), t + h]``.

    Parameters
    ----------
    code : int
        The profile's code, as from a profile's ``encode()`` (:mod:`bilateral.model.channel`).
    params : (k,) float array
        The profile's parameters, from the same ``encode()``.
    t : float
        Time [s].
    stack : optional
        Not used: the delays come from :func:`bilateral.model.channel.delay_value`. Accepted so that
        calls written for the former numba kernel, which passed an expression stack, still work.

    Returns
    -------
    float
        ``d'(t)`` [s/s].
    """
    h = DELAY_RATE_STEP
    lo = max(t - h, 0.0)
    return (float(delay_value(code, params, t + h)) - float(delay_value(code, params, lo))) / (t + h - lo)


# ----------------------------------------------------------------------------- NumPy references
def pd_joint_torques_numpy(G, q, qd, q_peer_delayed, kp: float, damping) -> np.ndarray:
    """Joint-space P+d (Nuno et al. 2008, eq. 4): ``G - K (q - q_peer(t - d)) - B qd`` [N m]."""
    return np.asarray(G) - kp * (np.asarray(q) - np.asarray(q_peer_delayed)) - np.asarray(damping) * np.asarray(qd)
