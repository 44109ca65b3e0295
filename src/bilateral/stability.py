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
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from bilateral.scenario import ControllerSpec, Scenario
from bilateral.shaping import shaping_bound

__all__ = ["Certificate", "Condition", "RobotBounds", "certify", "robot_bounds", "tune"]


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

    @property
    def margin(self) -> float:
        """Slack in the direction of the inequality (positive when it holds)."""
        return self.bound - self.value if self.relation == "<=" else self.value - self.bound


@dataclass(frozen=True)
class Certificate:
    """The Theorem 1 certificate of a scenario."""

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

    def to_dict(self) -> dict:
        d = asdict(self)
        d["conditions"] = [asdict(c) | {"margin": c.margin} for c in self.conditions]
        d["robots"] = [asdict(r) | {"sigma_ratio": r.sigma_ratio} for r in self.robots]
        return d


def _certified_delay(profile, horizon: float):
    """The delay bounds a certificate uses: the profile's own, except for a packet-network
    channel (:class:`bilateral.live.netem.NetworkDelay`), whose largest delay seen by the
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


def robot_bounds(name: str, spec, sigma) -> RobotBounds:
    """Model bounds ``Omega_i``, ``J_max``, ``J2_max`` of one robot: the closed form of a planar
    chain (see :class:`PlanarChain`), numeric estimates over the joint limits for a URDF robot
    (:func:`bilateral.robots.suprema.numeric_suprema`; the method is stated in ``method``).

    A planar chain's bounds are cached on the arguments (the robot spec and the damping gains:
    a sweep point that varies neither reuses them; the bounds are frozen). A URDF robot's are
    not: its file may change between calls (its chain caches its own suprema per file version)."""
    if spec.model != "urdf":
        try:
            return _robot_bounds(name, spec, tuple(float(s) for s in sigma))
        except TypeError:  # an unhashable spec (hand-built with list fields): computed uncached
            pass
    return _robot_bounds.__wrapped__(name, spec, sigma)


@functools.lru_cache(maxsize=256)
def _robot_bounds(name: str, spec, sigma) -> RobotBounds:
    chain = spec.chain()
    omega = chain.gravity_bounds()
    jmax, j2max = chain.jacobian_bounds()
    sigma = np.asarray(sigma, dtype=float)
    if spec.model == "urdf":
        method = "numeric estimate over the URDF joint limits: " + chain.bounds_method
    else:
        method = "closed form (planar chain: suprema attained with the chain stretched horizontally)"
    return RobotBounds(name, chain.dof, tuple(float(x) for x in omega), float(omega.max()), jmax, j2max,
                       float(min(spec.torque_limit)), float(sigma.min()), float(sigma.max()), method,
                       chain.task_dim)


def _fixed_bound(r: RobotBounds, T: float, n_max: float, diss: float = 0.0) -> float:
    """``omega (B_min - Omega_max - diss) / (z J_max N_max (omega + 2T))`` of eq. (38)."""
    w = r.sigma_ratio
    return w * (r.torque_limit_min - r.omega_max - diss) / (r.task_dim * r.jacobian_max * n_max * (w + 2 * T))


def certify(sc: Scenario, dissipation: dict[str, float] | None = None) -> Certificate:
    """Theorem 1 certificate of a scenario.

    Parameters
    ----------
    sc : Scenario
    dissipation : dict, optional
        ``{"local": ..., "remote": ...}``: the observed ``max_t max_i |(M zetadot + C zeta)_i|``
        [N m] from a run; adds ``phi_diss`` (Remark 5) to condition (38). Without it the
        certificate uses ``phi_fixed`` alone (``phi_diss = 0``, the value it converges to).
    """
    c = sc.controller
    dl = _certified_delay(sc.forward, sc.duration)
    dr = _certified_delay(sc.backward, sc.duration)
    T = dl.maximum + dr.maximum
    n_max = shaping_bound(c.shaping, c.b)
    n_unit = shaping_bound(c.shaping, 1.0)
    phi_max = max(c.phi)
    robots = (robot_bounds("local", sc.local, c.sigma_local), robot_bounds("remote", sc.remote, c.sigma_remote))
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
    if c.kind == "pd":
        return _certify_pd(sc, T, dl, dr, phi_max, robots, conditions, gravity_fail)
    phi_fixed = min(fixed.values())
    phi_diss = {}
    for r in robots:
        d = diss.get(r.name, 0.0)
        phi_diss[r.name] = fixed[r.name] - _fixed_bound(r, T, n_max, d)
    bound38 = min(fixed[k] - phi_diss[k] for k in fixed)
    conditions.append(Condition(
        "(38)", "phi_max <= min_k (phi_k,fixed - phi_k,diss)", phi_max, "<=", bound38,
        phi_max <= bound38 and bound38 > 0,
        "phi_fixed: local {:.4g}, remote {:.4g}; phi_diss: local {:.3g}, remote {:.3g}{}".format(
            fixed["local"], fixed["remote"], phi_diss["local"], phi_diss["remote"],
            "" if dissipation else " (no run given: phi_diss = 0)")))
    # Remark 2: with Phi = I the bound on phi becomes a bound on the shaping amplitude b
    b_bounds = [_fixed_bound(r, T, n_unit, diss.get(r.name, 0.0)) for r in robots]
    b_max = min(min(b_bounds), 1.0)
    holds = all(cd.holds for cd in conditions)
    if gravity_fail:
        verdict = "no gains satisfy Theorem 1: " + "; ".join(gravity_fail)
    elif bound38 <= 0:
        verdict = f"no gains satisfy Theorem 1: condition (38) bound is {bound38:.4g} <= 0"
    elif holds:
        verdict = "Theorem 1 holds: e_k, e_k^0 and Xdot_k are bounded for these delays"
    else:
        failed = [cd.name for cd in conditions if not cd.holds]
        verdict = "Theorem 1 is not certified: " + ", ".join(failed) + " fail(s)"
    quantities = {
        "T": T, "N_max": n_max, "phi_max": phi_max,
        "phi_fixed": fixed, "min_phi_fixed": phi_fixed, "phi_diss": phi_diss,
        "sigma_over_phi_local": 2 * T * robots[0].dof * robots[0].jacobian2_max,
        "sigma_over_phi_remote": 2 * T * robots[1].dof * robots[1].jacobian2_max,
        "remark2_b_max": b_max,
        "delay_method": {"forward": dl.method, "backward": dr.method},
        "delay_rate_max": {"forward": dl.max_rate, "backward": dr.max_rate},
    }
    return Certificate(sc.name, holds and not gravity_fail, verdict, T, dl.maximum, dr.maximum, n_max, phi_max,
                       robots, tuple(conditions), quantities)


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
                       kp_max, robots, tuple(conditions), quantities)


def tune(sc: Scenario, margin: float = 0.05) -> tuple[Scenario, Certificate]:
    """Gains ``Phi = phi I``, ``Sigma_k = sigma_k I`` meeting (31) and (38) with a relative
    ``margin``: ``phi = bound38 / (1 + margin)`` (phi near its bound, Remark 1) and
    ``sigma_k = (1 + margin) 2 T beta_k phi J2_k,max``.

    Raises
    ------
    ValueError
        When no gains satisfy Theorem 1 (a torque limit at or below the gravity bound).
    """
    if not margin >= 0:
        raise ValueError(f"margin = {margin!r}: expected a number >= 0")
    if sc.controller.kind != "npd":
        raise ValueError(f"controller.kind = {sc.controller.kind!r}: tune designs the nP+D law ('npd') only")
    base = certify(sc)
    if base.verdict.startswith("no gains"):
        raise ValueError(base.verdict)
    # with uniform Sigma, omega_k = 1 and (38) no longer depends on sigma
    uniform = replace(sc, controller=replace(sc.controller, sigma_local=(1.0,) * sc.local.dof,
                                             sigma_remote=(1.0,) * sc.remote.dof))
    cert = certify(uniform)
    phi = min(cert.quantities["phi_fixed"].values()) / (1 + margin)
    sig_l = (1 + margin) * cert.quantities["sigma_over_phi_local"] * phi
    sig_r = (1 + margin) * cert.quantities["sigma_over_phi_remote"] * phi
    ctrl: ControllerSpec = replace(sc.controller, phi=(phi,) * len(sc.controller.phi),
                                   sigma_local=(sig_l,) * sc.local.dof, sigma_remote=(sig_r,) * sc.remote.dof)
    tuned = replace(sc, controller=ctrl)
    return tuned, certify(tuned)
