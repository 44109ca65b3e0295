"""Stability certificate: Theorem 1 (conditions 31 and 38), Remark 2 and Remark 5.

Reads a Scenario and needs no simulation; the dissipation term ``phi_diss`` of Remark 5 can
be added from a run. Every condition is reported with its value, bound, margin and verdict.

Quantities (per robot ``k``; ``z`` task dimension, ``beta_k`` joints):

* ``Omega_k,i = sup_q |g_k,i(q)|`` (Property 4), per joint; ``Omega_k,max = max_i``;
* ``J_k,max = max_ji sup_q |J_k,ji|`` and ``J2_k,max = max_ia sup_q |(J_k^T J_k)_ia|``
  (Lemma 1; A.21, A.26);
* ``T = d_l,max + d_r,max`` (the maximum round-trip delay);
* ``N_max = sup p_j`` of the shaping function; ``omega_k = sigma_k,min / sigma_k,max``.

Condition (31): ``sigma_k,min >= 2 T beta_k phi_max J2_k,max``.
Condition (38): ``phi_max <= min_k omega_k (B_k,min - Omega_k,max - diss_k) /
(z J_k,max N_max (omega_k + 2 T))``; Remark 5 splits it as
``phi_max < min_k (phi_k,fixed - phi_k,diss)``.
Condition (38) per joint (``docs/per-joint-saturation.md``, the paper's Case 2 with each joint's own
limit, gravity bound and Jacobian column): ``phi_max <= min_k min_i omega_k (B_k,i - Omega_k,i -
diss_k) / (z J_k,i,max N_max (omega_k + 2 T))`` with ``J_k,i,max = max_j sup |J_k,ji|``. It is
implied by the paper's (38) and equal to it when every joint has the same limit, gravity bound and
column bound; the certificate requires it (the paper's (38) is reported beside it).

The model bounds are closed forms (planar chains) or proven over the joint limits (URDF robots,
:func:`bilateral.model.robots.model_bounds.model_bounds`); ``bounds="sampled"`` trades the proof for
speed and says so in the verdict.

The sampled loop (``rate`` given, ``docs/sampled-loop.md``): a live side computes eq. (7) once per
tick ``h = 1 / rate`` and holds it (zero-order hold), and sends its position once per tick. Each
one-way delay bound then grows by ``2 h`` (the packet period and the hold), so ``T -> T + 4 h`` in
every condition that uses a delay bound, and each robot adds the required condition
``(ZOH) k``: ``h lambda_k <= 1`` with ``lambda_k = max_q max eig(M_k^-1 Sigma_k)`` (a sampled
maximum over the workspace, :func:`bilateral.sim.plan.damping_rates`: not a proof, and the verdict
says so).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from bilateral.config.scenario import ControllerSpec, Scenario
from bilateral.model.controllers import UnknownControllerError, controller
from bilateral.model.robots.model_bounds import BOUND_KINDS, model_bounds
from bilateral.model.shaping import shaping_bound

__all__ = ["MAX_RATE", "MIN_RATE", "Certificate", "Condition", "RobotBounds", "certify", "check_rate",
           "robot_bounds", "tune"]

#: the tick rates [Hz] a sampled-loop certificate accepts (those a live side accepts)
MIN_RATE = 1.0
MAX_RATE = 10_000.0


def check_rate(rate, option: str = "rate") -> float:
    """``rate`` [Hz] as a float; raises :class:`ValueError` (naming ``option`` and the value) unless
    it is a finite number in ``[MIN_RATE, MAX_RATE]``."""
    if isinstance(rate, bool) or not isinstance(rate, (int, float, np.floating, np.integer)) \
            or not math.isfinite(rate) or not MIN_RATE <= rate <= MAX_RATE:
        raise ValueError(f"{option} = {rate!r}: expected ticks per second, a finite number in "
                         f"[{MIN_RATE:g}, {MAX_RATE:g}] Hz")
    return float(rate)


@dataclass(frozen=True)
class RobotBounds:
    """Model bounds of one robot (units: N m, m, m^2)."""

    name: str
    dof: int
    omega: tuple[float, ...]  # Omega_i per joint
    omega_max: float
    jacobian_max: float
    jacobian2_max: float
    torque_limit_min: float
    sigma_min: float
    sigma_max: float
    method: str
    task_dim: int = 2
    torque_limit: tuple[float, ...] = ()  # B_i per joint [N m]
    column_max: tuple[float, ...] = ()  # J_i,max = max_j sup |J_ji| per joint [m]
    bounds_kind: str = "closed form"  # "closed form", "proven" or "sampled"
    omega_attained: tuple[float, ...] = ()  # the largest |g_i| found at some configuration [N m]
    column_attained: tuple[float, ...] = ()
    jacobian2_attained: float = float("nan")
    bounds_gap: float = 0.0  # largest (bound - attained) / attained

    @property
    def sigma_ratio(self) -> float:
        """``omega_k = sigma_min / sigma_max``."""
        return self.sigma_min / self.sigma_max


@dataclass(frozen=True)
class Condition:
    """One checked inequality ``value <= bound`` (or ``>=``, see ``relation``)."""

    name: str
    equation: str
    value: float
    relation: str
    bound: float
    holds: bool
    detail: str = ""
    required: bool = True  # False: reported beside a required condition that it implies

    @property
    def margin(self) -> float:
        """Slack in the direction of the inequality (positive when it holds)."""
        return self.bound - self.value if self.relation == "<=" else self.value - self.bound


@dataclass(frozen=True)
class Certificate:
    """The stability certificate of a scenario: Theorem 1's for nP+D, the conditions its
    ``title`` names for another controller kind (the registry's ``certificate``)."""

    scenario: str
    holds: bool
    verdict: str
    round_trip_delay: float
    delay_forward_max: float
    delay_backward_max: float
    shaping_bound: float
    phi_max: float
    robots: tuple[RobotBounds, ...]
    conditions: tuple[Condition, ...]
    quantities: dict = field(default_factory=dict)
    proof: bool = True  # False when a robot's model bounds were sampled rather than proven
    title: str = "Theorem 1"  # the conditions checked (bilateral.model.controllers.CONTROLLERS[kind].certificate)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["conditions"] = [asdict(c) | {"margin": c.margin} for c in self.conditions]
        d["robots"] = [asdict(r) | {"sigma_ratio": r.sigma_ratio} for r in self.robots]
        return d


def certified_delay(profile, horizon: float):
    """The delay bounds a certificate uses: the profile's own, except for a packet-network
    channel (:class:`bilateral.model.network.NetworkDelay`), whose largest delay seen by the
    controller (network delay plus the held packet's age) is bounded from its model, not from
    one seed's draw: the profile's largest delay, the jitter and reordering, plus
    ``(longest loss burst + 1) / rate`` with the probability the loss model leaves."""
    bounds = profile.bounds(horizon)
    model_bound = getattr(profile, "model_bound", None)
    if model_bound is None:
        return bounds
    d, how = model_bound(horizon)
    return replace(bounds, maximum=max(d, bounds.maximum),
                   method=f"packet network: {how}; this seed's largest {bounds.maximum:g} s")


def robot_bounds(name: str, spec, sigma, bounds: str = "proven") -> RobotBounds:
    """Model bounds ``Omega_i``, ``J_i,max``, ``J2_max`` of one robot: the closed forms of a planar
    chain, proven upper bounds over the joint limits for a URDF robot, or (``bounds="sampled"``)
    sampled estimates (:func:`bilateral.model.robots.model_bounds.model_bounds`; how they were obtained
    is stated in ``method`` and ``bounds_kind``).

    Cached on the arguments (the robot spec, the damping gains and the kind: a sweep point that
    varies none of them reuses them; the bounds are frozen). A URDF robot's chain caches its own
    bounds per file version."""
    if bounds not in BOUND_KINDS:
        raise ValueError(f"bounds = {bounds!r}: expected one of {', '.join(map(repr, BOUND_KINDS))}")
    if spec.model != "urdf":
        try:
            return _robot_bounds(name, spec, tuple(float(s) for s in sigma), bounds)
        except TypeError:  # an unhashable spec (hand-built with list fields): computed uncached
            pass
    return _robot_bounds.__wrapped__(name, spec, sigma, bounds)


@functools.lru_cache(maxsize=256)
def _robot_bounds(name: str, spec, sigma, bounds: str = "proven") -> RobotBounds:
    chain = spec.chain()
    mb = model_bounds(chain, bounds)
    sigma = np.asarray(sigma, dtype=float)
    return RobotBounds(name, chain.dof, mb.omega, float(max(mb.omega)), mb.jacobian_max, mb.jacobian2,
                       float(min(spec.torque_limit)), float(sigma.min()), float(sigma.max()), mb.method,
                       chain.task_dim, tuple(float(b) for b in spec.torque_limit), mb.column, mb.kind,
                       mb.omega_attained, mb.column_attained, mb.jacobian2_attained, mb.gap)


def _fixed_bound(r: RobotBounds, T: float, n_max: float, diss: float = 0.0) -> float:
    """``omega (B_min - Omega_max - diss) / (z J_max N_max (omega + 2T))`` of eq. (38)."""
    w = r.sigma_ratio
    return w * (r.torque_limit_min - r.omega_max - diss) / (r.task_dim * r.jacobian_max * n_max * (w + 2 * T))


def _joint_bounds(r: RobotBounds, T: float, n_max: float, diss: float = 0.0) -> list[float]:
    """Per joint ``omega (B_i - Omega_i - diss) / (z J_i,max N_max (omega + 2T))``: the per-joint
    form of (38) (``docs/per-joint-saturation.md``, eq. (38')); a joint that does not move the end
    effector (``J_i,max = 0``) bounds nothing if its actuator holds its gravity load (+inf), and
    fails otherwise (-inf)."""
    w = r.sigma_ratio
    out = []
    for b, om, col in zip(r.torque_limit, r.omega, r.column_max):
        slack = w * (b - om - diss)
        den = r.task_dim * col * n_max * (w + 2 * T)
        out.append(slack / den if den > 0 else (np.inf if slack >= 0 else -np.inf))
    return out


def certify(sc: Scenario, dissipation: dict[str, float] | None = None, bounds: str = "proven",
            rate: float | None = None) -> Certificate:
    """Theorem 1 certificate of a scenario.

    Parameters
    ----------
    sc : Scenario
    dissipation : dict, optional
        ``{"local": ..., "remote": ...}``: the observed ``max_t max_i |(M zetadot + C zeta)_i|``
        [N m] from a run; adds ``phi_diss`` (Remark 5) to condition (38). Without it the
        certificate uses ``phi_fixed`` alone (``phi_diss = 0``, the value it converges to).
    bounds : {"proven", "sampled"}
        How a URDF robot's model bounds are obtained: proven over its joint limits (default) or
        sampled (faster; the verdict then says it is not a proof).
    rate : float, optional
        The tick rate [Hz] of a sampled (zero-order-hold) loop, in ``[MIN_RATE, MAX_RATE]``: each
        one-way delay bound grows by ``2 / rate`` (``T -> T + 4 / rate`` in every condition) and the
        conditions ``(ZOH) local`` and ``(ZOH) remote``, ``h lambda_k <= 1``, are required
        (``docs/sampled-loop.md``; ``lambda_k`` is sampled over the workspace, so the certificate
        is then not a proof). Without it: the continuous-time controller of the paper.

    Raises
    ------
    ValueError
        If ``rate`` is not a finite number in ``[MIN_RATE, MAX_RATE]``.
    bilateral.model.controllers.UnknownControllerError
        If the controller's kind is not a known one (a scenario built with
        ``dataclasses.replace``): it is never certified as another kind.
    """
    c = sc.controller
    controller(c.kind)  # an unknown kind is refused by name before any bound is computed
    h = None if rate is None else 1.0 / check_rate(rate)
    dl = certified_delay(sc.forward, sc.duration)
    dr = certified_delay(sc.backward, sc.duration)
    T_continuous = dl.maximum + dr.maximum
    if h is not None:  # the sampled loop: the packet period and the hold add 2 h to each one-way delay
        dl = replace(dl, maximum=dl.maximum + 2 * h, method=f"{dl.method}; + 2 h = {2 * h:.4g} s (sampled loop)")
        dr = replace(dr, maximum=dr.maximum + 2 * h, method=f"{dr.method}; + 2 h = {2 * h:.4g} s (sampled loop)")
    T = dl.maximum + dr.maximum
    n_max = shaping_bound(c.shaping, c.b, c.width)
    n_unit = shaping_bound(c.shaping, 1.0, c.width)
    phi_max = max(c.phi)
    robots = (robot_bounds("local", sc.local, c.sigma_local, bounds),
              robot_bounds("remote", sc.remote, c.sigma_remote, bounds))
    diss = dissipation or {}
    conditions: list[Condition] = []
    gravity_fail = []
    for spec, r in zip((sc.local, sc.remote), robots):
        for i, (b, om) in enumerate(zip(spec.torque_limit, r.omega)):
            ok = b > om
            if not ok:
                gravity_fail.append(f"{r.name} joint {i + 1}: torque limit B = {b:g} N m <= Omega = {om:.4g} N m")
            conditions.append(Condition(f"gravity {r.name} joint {i + 1}", "0 < Omega_k,i < B_k,i (Section 2)",
                                        om, "<=", b, ok, "the actuator must hold the arm against gravity"))
    fixed = {}
    for r in robots:
        coef = 2 * T * r.dof * r.jacobian2_max
        conditions.append(Condition(
            f"(31) {r.name}", "sigma_k,min >= 2 T beta_k phi_max J2_k,max", r.sigma_min, ">=", coef * phi_max,
            r.sigma_min >= coef * phi_max,
            f"sigma_{r.name} >= {coef:.4g} phi_max "
            f"(T = {T:.4g} s, beta = {r.dof}, J2_max = {r.jacobian2_max:.4g} m^2)"))
        fixed[r.name] = _fixed_bound(r, T, n_max)
    sampled = [r.name for r in robots if r.bounds_kind == "sampled"]
    caveat = (f" (model bounds of {' and '.join(sampled)} sampled, not proven: not a proof)" if sampled else "")
    zoh: list[Condition] = []
    sampled_q: dict = {}
    if h is not None:
        zoh, sampled_q = _zoh_conditions(sc, h, T_continuous, T)
        caveat += (f" (sampled loop at {1 / h:g} Hz: T = {T_continuous:.4g} + 4 h = {T:.4g} s; lambda of the ZOH "
                   "conditions sampled over the workspace, not proven: not a proof)")
    proof = not sampled and h is None
    if c.kind in ("wave", "tdpa", "pd-joint"):
        gravity = [cd for cd in conditions if cd.name.startswith("gravity")]
        cert = _certify_baseline(sc, T, dl, dr, robots, gravity + zoh, gravity_fail)
        return replace(cert, verdict=cert.verdict + caveat, proof=proof, quantities=cert.quantities | sampled_q)
    if c.kind == "pd":
        pd = _certify_pd(sc, T, dl, dr, phi_max, robots, conditions + zoh, gravity_fail)
        return replace(pd, verdict=pd.verdict + caveat, proof=proof, quantities=pd.quantities | sampled_q)
    if c.kind != "npd":  # a kind of the registry that has no certificate here
        raise UnknownControllerError(f"controller.kind = {c.kind!r}: no stability certificate for this kind")
    phi_fixed = min(fixed.values())
    phi_diss = {}
    for r in robots:
        d = diss.get(r.name, 0.0)
        phi_diss[r.name] = fixed[r.name] - _fixed_bound(r, T, n_max, d)
    bound38 = min(fixed[k] - phi_diss[k] for k in fixed)
    joint = {r.name: _joint_bounds(r, T, n_max, diss.get(r.name, 0.0)) for r in robots}
    weakest = min(((b, k, i) for k, bs in joint.items() for i, b in enumerate(bs)), default=(np.inf, "", 0))
    bound38j = float(weakest[0])
    conditions.append(Condition(
        "(38)", "phi_max <= min_k (phi_k,fixed - phi_k,diss)", phi_max, "<=", bound38,
        phi_max <= bound38 and bound38 > 0,
        "phi_fixed: local {:.4g}, remote {:.4g}; phi_diss: local {:.3g}, remote {:.3g}{}; the per-joint form "
        "below is required instead (this one implies it)".format(
            fixed["local"], fixed["remote"], phi_diss["local"], phi_diss["remote"],
            "" if dissipation else " (no run given: phi_diss = 0)"), required=False))
    conditions.append(Condition(
        "(38) per joint", "phi_max <= min_k min_i omega_k (B_k,i - Omega_k,i - diss_k) / "
        "(z J_k,i,max N_max (omega_k + 2T))", phi_max, "<=", bound38j, phi_max <= bound38j and bound38j > 0,
        f"weakest: {weakest[1]} joint {weakest[2] + 1}; per joint: local "
        + ", ".join(f"{b:.4g}" for b in joint["local"]) + "; remote " + ", ".join(f"{b:.4g}" for b in joint["remote"])
        + " (docs/per-joint-saturation.md)"))
    conditions.extend(zoh)
    # Remark 2: with Phi = I the bound on phi becomes a bound on the shaping amplitude b
    b_bounds = [min(_joint_bounds(r, T, n_unit, diss.get(r.name, 0.0))) for r in robots]
    b_max = min(min(b_bounds), 1.0)
    holds = all(cd.holds for cd in conditions if cd.required)
    if gravity_fail:
        verdict = "no gains satisfy Theorem 1: " + "; ".join(gravity_fail)
    elif bound38j <= 0:
        verdict = (f"no gains satisfy Theorem 1: condition (38) per joint bound is {bound38j:.4g} <= 0 "
                   f"({weakest[1]} joint {weakest[2] + 1}; the paper's (38) bound is {bound38:.4g})")
    elif holds and phi_max <= bound38 and bound38 > 0:
        verdict = "Theorem 1 holds: e_k, e_k^0 and Xdot_k are bounded for these delays"
    elif holds:
        verdict = ("Theorem 1 holds with (38) per joint: e_k, e_k^0 and Xdot_k are bounded for these delays "
                   f"(the paper's (38), with B_min and Omega_max, would not certify phi_max = {phi_max:.4g}: "
                   f"its bound is {bound38:.4g})")
    else:
        failed = [cd.name for cd in conditions if cd.required and not cd.holds]
        verdict = "Theorem 1 is not certified: " + ", ".join(failed) + " fail(s)"
    verdict += caveat
    quantities = {
        "T": T, "N_max": n_max, "phi_max": phi_max,
        "phi_fixed": fixed, "min_phi_fixed": phi_fixed, "phi_diss": phi_diss,
        "sigma_over_phi_local": 2 * T * robots[0].dof * robots[0].jacobian2_max,
        "sigma_over_phi_remote": 2 * T * robots[1].dof * robots[1].jacobian2_max,
        "remark2_b_max": b_max,
        "phi_joint": joint, "bound38_per_joint": bound38j, "bound38": bound38,
        "delay_method": {"forward": dl.method, "backward": dr.method},
        "delay_rate_max": {"forward": dl.max_rate, "backward": dr.max_rate},
    } | sampled_q
    return Certificate(sc.name, holds and not gravity_fail, verdict, T, dl.maximum, dr.maximum, n_max, phi_max,
                       robots, tuple(conditions), quantities, proof=proof)


def _zoh_conditions(sc: Scenario, h: float, T_continuous: float, T: float) -> tuple[list[Condition], dict]:
    """The conditions ``(ZOH) k``: ``h lambda_k <= 1``, ``lambda_k = max_q max eig(M_k^-1 Sigma_k)``
    sampled over robot ``k``'s workspace (:func:`bilateral.sim.plan.damping_rates`), and the
    sampled-loop quantities (``docs/sampled-loop.md``)."""
    from bilateral.sim.plan import WORKSPACE_SAMPLES, damping_rates

    lam = damping_rates(sc)
    conditions = [Condition(
        f"(ZOH) {k}", "h lambda_k <= 1, lambda_k = max_q max eig(M_k^-1 Sigma_k)", h * lam[k], "<=", 1.0,
        h * lam[k] <= 1.0,
        f"h = {h:.4g} s, lambda_{k} = {lam[k]:.4g} 1/s: a sampled maximum over {WORKSPACE_SAMPLES} workspace "
        f"configurations (the initial one among them), not a proven bound; the held damping keeps at least half its "
        f"continuous dissipation for h lambda <= 1 (docs/sampled-loop.md); lowest rate {lam[k]:.4g} Hz")
        for k in ("local", "remote")]
    quantities = {"rate": 1.0 / h, "h": h, "T_continuous": T_continuous, "T_sampled": T,
                  "lambda": dict(lam), "h_lambda": {k: h * v for k, v in lam.items()},
                  "lambda_method": f"sampled over {WORKSPACE_SAMPLES} workspace configurations (not proven)"}
    return conditions, quantities


def _certify_pd(sc, T, dl, dr, kp_max, robots, conditions, gravity_fail) -> Certificate:
    """The classical P+D law: only the delay condition.

    With a linear ``P`` the paper's Lyapunov-Krasovskii argument goes through unchanged while
    no actuator saturates (Case 1 of the proof of Theorem 1: Lemmas 2 and 3 hold for
    ``p(e) = e``), giving ``sigma_k,min >= 2 T beta_k k_p,max J2_k,max`` -- the task-space form
    of the delay-dependent damping conditions of the P+D teleoperation literature (Nuno et
    al. 2009; Hua & Liu 2010: damping must grow with gain times delay). The unbounded
    proportional term has no counterpart of (38): saturation is ignored at the design stage,
    so the certificate does not cover runs in which an actuator saturates.
    """
    holds = all(cd.holds for cd in conditions)
    if gravity_fail:
        verdict = "no gains satisfy the P+D condition: " + "; ".join(gravity_fail)
    elif holds:
        verdict = "P+D delay condition (31) with k_p holds; saturation is not covered by it"
    else:
        failed = [cd.name for cd in conditions if not cd.holds]
        verdict = "P+D delay condition not certified: " + ", ".join(failed) + " fail(s)"
    quantities = {
        "T": T, "N_max": None, "phi_max": kp_max, "kp_max": kp_max,
        "sigma_over_phi_local": 2 * T * robots[0].dof * robots[0].jacobian2_max,
        "sigma_over_phi_remote": 2 * T * robots[1].dof * robots[1].jacobian2_max,
        "delay_method": {"forward": dl.method, "backward": dr.method},
        "delay_rate_max": {"forward": dl.max_rate, "backward": dr.max_rate},
    }
    return Certificate(sc.name, holds and not gravity_fail, verdict, T, dl.maximum, dr.maximum, float("inf"),
                       kp_max, robots, tuple(conditions), quantities, title=controller(sc.controller.kind).certificate)


def _certify_baseline(sc, T, dl, dr, robots, conditions, gravity_fail) -> Certificate:
    """The baseline schemes' own conditions (:mod:`bilateral.model.controllers.baselines`), beside the
    gravity conditions that gravity compensation needs.

    * ``"wave"``: the scattering channel is passive for any constant delay (Anderson & Spong
      1989) and, with the ``sqrt(1 - d')`` scaling, for any delay with ``d' < 1`` (Lozano, Chopra &
      Spong 2002): ``max |d_k'| < 1``; without the scaling only constant delays (``max |d'| = 0``).
      The default has no drift correction (``drift_gain = 0``). The opt-in drift correction
      (``drift_gain > 0``, Chopra, Spong & Lozano 2006) feeds positions around the channel and
      injects energy without bound: outside that argument, stated in the verdict, not certified.
    * ``"tdpa"``: passive by construction for any bounded delay (Ryu, Artigas & Preusche 2010):
      the passivity controllers keep both observed energies >= 0; no condition on the gains.
    * ``"pd-joint"``: ``4 B_l B_r > (T_l^2 + T_r^2) K^2`` with ``B_k`` the smallest joint
      damping, ``T_k`` the largest delays and ``K`` the joint stiffness (Nuno, Basanez, Ortega &
      Spong 2009, Proposition 1, the variable-delay form of Nuno et al. 2008).
    """
    c = sc.controller
    conditions = list(conditions)
    drift_note = ""
    if c.kind == "wave":
        scaled = c.wave_scaling == "time-varying"
        for name, d in (("forward", dl), ("backward", dr)):
            if scaled:
                conditions.append(Condition(f"(wave) {name} delay rate", "max |d'| < 1 (Lozano, Chopra & Spong 2002)",
                                            d.max_rate, "<=", 1.0, d.max_rate < 1.0,
                                            "the scaled wave channel is passive while the delay grows slower than "
                                            "time"))
            else:
                conditions.append(Condition(f"(wave) {name} delay constant", "max |d'| = 0 (Anderson & Spong 1989)",
                                            d.max_rate, "<=", 0.0, d.max_rate == 0.0,
                                            "without the sqrt(1 - d') scaling the channel is passive for constant "
                                            "delays only"))
        if c.drift_gain > 0:
            drift_note = (f"; the drift correction (drift_gain = {c.drift_gain:g} 1/s) injects energy without bound "
                          "and is outside the passivity argument")
        scheme = "wave channel passive"
    elif c.kind == "tdpa":
        scheme = "passive by construction (the observers' energies are kept >= 0 for any bounded delay)"
    elif c.kind == "pd-joint":
        b_l, b_r = min(c.sigma_local), min(c.sigma_remote)
        bound = (dl.maximum ** 2 + dr.maximum ** 2) * c.joint_kp ** 2
        conditions.append(Condition("(P+d) damping", "4 B_l B_r > (T_l^2 + T_r^2) K^2 (Nuno et al. 2009)",
                                    4 * b_l * b_r, ">=", bound, 4 * b_l * b_r > bound,
                                    f"B_l = {b_l:g}, B_r = {b_r:g} N m s/rad, T_l = {dl.maximum:.4g} s, "
                                    f"T_r = {dr.maximum:.4g} s, K = {c.joint_kp:g} N m/rad"))
        scheme = "joint-space P+d damping condition holds"
    else:
        raise UnknownControllerError(f"controller.kind = {c.kind!r}: not a baseline scheme (wave, tdpa, pd-joint)")
    holds = all(cd.holds for cd in conditions if cd.required)
    if gravity_fail:
        verdict = "gravity compensation cannot hold the arms: " + "; ".join(gravity_fail)
    elif holds:
        verdict = scheme + drift_note
    else:
        verdict = f"{c.kind}: not certified: " + ", ".join(cd.name for cd in conditions if not cd.holds) + " fail(s)"
    quantities = {"T": T, "kind": c.kind, "delay_method": {"forward": dl.method, "backward": dr.method},
                  "delay_rate_max": {"forward": dl.max_rate, "backward": dr.max_rate}}
    return Certificate(sc.name, holds and not gravity_fail, verdict, T, dl.maximum, dr.maximum, float("inf"),
                       max(c.phi), robots, tuple(conditions), quantities, title=controller(c.kind).certificate)


def tune(sc: Scenario, margin: float = 0.05, bounds: str = "proven",
         rate: float | None = None) -> tuple[Scenario, Certificate]:
    """Gains ``Phi = phi I``, ``Sigma_k = sigma_k I`` meeting (31) and (38) per joint with a
    relative ``margin``: ``phi = bound / (1 + margin)`` (phi near its bound, Remark 1) with the
    per-joint form of (38) (implied by the paper's (38), so never a smaller ``phi``) and
    ``sigma_k = (1 + margin) 2 T beta_k phi J2_k,max``. ``bounds`` as in :func:`certify`.

    With ``rate`` [Hz] the gains are those of the sampled loop (:func:`certify` with ``rate``): ``T``
    is the sampled one and ``(ZOH) k``, ``h sigma_k mu_k <= 1`` with ``mu_k = max_q max eig(M_k^-1)``
    (sampled), is met with the same margin, ``sigma_k <= 1 / ((1 + margin) h mu_k)``. (31) ties
    ``sigma_k`` to ``phi`` from below, so where the ZOH condition caps ``sigma_k`` it lowers ``phi``
    with it: ``phi <= 1 / ((1 + margin)^2 h mu_k 2 T beta_k J2_k,max)``. The certificate's
    ``quantities["tune_limited_by"]`` says which condition set ``phi``.

    Raises
    ------
    ValueError
        When no gains satisfy Theorem 1 (a torque limit at or below the gravity bound), or for a
        ``rate`` that is not a finite number in ``[MIN_RATE, MAX_RATE]``.
    """
    if not margin >= 0:
        raise ValueError(f"margin = {margin!r}: expected a number >= 0")
    if sc.controller.kind != "npd":
        raise ValueError(f"controller.kind = {sc.controller.kind!r}: tune designs the nP+D law ('npd') only")
    base = certify(sc, bounds=bounds, rate=rate)
    if base.verdict.startswith("no gains"):
        raise ValueError(base.verdict)
    # with uniform Sigma, omega_k = 1 and (38) no longer depends on sigma
    uniform = replace(sc, controller=replace(sc.controller, sigma_local=(1.0,) * sc.local.dof,
                                             sigma_remote=(1.0,) * sc.remote.dof))
    cert = certify(uniform, bounds=bounds, rate=rate)
    phi = cert.quantities["bound38_per_joint"] / (1 + margin)  # (38) per joint, implied by the paper's
    limited_by = "(38) per joint"
    coef = {"local": cert.quantities["sigma_over_phi_local"], "remote": cert.quantities["sigma_over_phi_remote"]}
    if rate is not None:
        h, mu = cert.quantities["h"], cert.quantities["lambda"]  # with Sigma = I, lambda_k = mu_k
        for k in ("local", "remote"):
            cap = 1.0 / ((1 + margin) ** 2 * h * mu[k] * coef[k])
            if cap < phi:
                phi, limited_by = cap, f"(ZOH) {k} with (31) {k}"
    sig_l = (1 + margin) * coef["local"] * phi
    sig_r = (1 + margin) * coef["remote"] * phi
    ctrl: ControllerSpec = replace(sc.controller, phi=(phi,) * len(sc.controller.phi),
                                   sigma_local=(sig_l,) * sc.local.dof, sigma_remote=(sig_r,) * sc.remote.dof)
    tuned = replace(sc, controller=ctrl)
    result = certify(tuned, bounds=bounds, rate=rate)
    if rate is None:
        return tuned, result
    return tuned, replace(result, quantities=result.quantities | {"tune_limited_by": limited_by})
