"""The paper's qualitative claims for Scenarios 1-3 (Section 6), and the acceptance claims of
the spatial ``panda-wall`` scenario and its certified variant ``panda-wall-lan``, checked on our
runs.

Each check returns the measured number next to the claim so a disagreement shows as a
number, not a silent pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bilateral.sim.trajectory import Trajectory, position_error

__all__ = ["Claim", "check_claims"]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper, the measured value and whether our run agrees."""

    scenario: str
    claim: str
    measured: str
    holds: bool


PANDA_PRESS_START = 20.0  # s: the operator starts pressing down in panda-wall.toml
#: the scenarios of one timeline (push 0-4 s, press 20-37 s, end 60 s) checked by the same claims:
#: panda-wall and its nearest certified variant
PANDA_WALL_SCENARIOS = ("panda-wall", "panda-wall-lan")


def _panda_wall_claims(name: str, tr: Trajectory, summary: dict) -> list[Claim]:
    """Free-motion convergence after the push, bounded error in contact, STE -> 0, and
    convergence after the release (the operator stops pressing at 37 s)."""
    t = tr.t
    err = position_error(tr)
    free = (t >= PANDA_PRESS_START - 1.0) & (t < PANDA_PRESS_START)
    contact = tr["penetration"] > 0
    ste = np.linalg.norm(tr.block("ste", summary["remote_dof"]), axis=1)
    out = [Claim(name, "free motion: |X_l - X_r| < 1 mm after the operator's push (19-20 s)",
                 f"{err[free].max() * 1e3:.4f} mm" if free.any() else f"the run ends at {t[-1]:g} s",
                 bool(free.any() and err[free].max() < 1e-3))]
    out.append(Claim(name, "the Panda touches the table and |X_l - X_r| stays bounded (< 0.2 m) in contact",
                     f"contact {contact.mean() * 100:.1f} % of the run, "
                     f"max |X_l - X_r| = {err[contact].max() * 1e3:.1f} mm, "
                     f"max table force {np.max(tr['env_fz']) if 'env_fz' in tr.columns else float('nan'):.3f} N"
                     if contact.any() else "no contact", bool(contact.any() and err[contact].max() < 0.2)))
    out.append(Claim(name, "STE -> 0: |STE| < 1e-6 rad/s at the end", f"{ste[-1]:.2e} rad/s", bool(ste[-1] < 1e-6)))
    out.append(Claim(name, "after the release |X_l - X_r| < 1 mm at the end", f"{err[-1] * 1e3:.4f} mm",
                     bool(err[-1] < 1e-3)))
    return out


def check_claims(name: str, tr: Trajectory, summary: dict) -> list[Claim]:
    """Claims for ``paper-s1``, ``paper-s2``, ``paper-s3``, ``panda-wall`` or ``panda-wall-lan``
    (empty for other scenarios)."""
    out: list[Claim] = []
    if summary.get("status") != "finished":
        return [Claim(name, "the run finishes", summary.get("message", ""), False)]
    if name in PANDA_WALL_SCENARIOS:
        return _panda_wall_claims(name, tr, summary)
    e_f = summary["final_position_error"]
    ste_f = summary["final_ste_norm"]
    lyap = summary["lyapunov_largest_increase"]
    v0 = abs(summary["lyapunov_initial"]) or 1.0
    if name in ("paper-s1", "paper-s2"):
        out.append(Claim(name, "end-effectors converge: |X_l - X_r| < 1 mm at the end", f"{e_f * 1e3:.4f} mm",
                         e_f < 1e-3))
        out.append(Claim(name, "sub-task tracking error -> 0: |STE| < 1e-5 at the end", f"{ste_f:.2e} rad/s",
                         ste_f < 1e-5))
    if name == "paper-s1":
        early = tr.t <= 10
        i = int(np.argmax(tr["local_x"][early]))
        rise = float(tr["local_x"][early][i] - tr["local_x"][0])
        fx = float(tr["operator_fx"][early][i])
        out.append(Claim(name, "the local arm first moves toward +X although the operator pushes along -X (Fig. 3)",
                         f"X_l rises by {rise * 1e3:.0f} mm to t = {tr.t[early][i]:.2f} s while F_x = {fx:.2f} N",
                         rise > 0 and fx < 0))
    if name == "paper-s2":
        ratio = summary["min_local_manip_det"] / summary["initial_local_manip_det"]
        out.append(Claim(name, "local arm approaches its singularity (Remark 3): min det(J_l J_l^T) / initial < 1e-2",
                         f"{ratio:.2e}", ratio < 1e-2))
    if name in ("paper-s1", "paper-s3"):
        out.append(Claim(name, "V is non-increasing (Theorem 1): largest rise of V < 1e-6 V(0)",
                         f"{lyap:.2e} J (V(0) = {summary['lyapunov_initial']:.4g} J)", lyap < 1e-6 * v0))
    if name == "paper-s3":
        t = tr.t
        err = position_error(tr)
        contact = tr["penetration"] > 0
        steady = (t >= 60) & (t <= 90)
        fw = tr["env_fx"][steady]
        co = tr["coordination_fx"][steady]
        rel = float(np.max(np.abs(fw - co) / np.maximum(np.abs(co), 1e-12))) if steady.any() else np.inf
        out.append(Claim(name, "contact happens and the X error stays bounded during contact",
                         f"contact {contact.mean() * 100:.1f} % of the run, "
                         f"max |X_l - X_r| = {err[contact].max() * 1e3:.1f} mm"
                         if contact.any() else "no contact", bool(contact.any() and np.isfinite(err).all())))
        out.append(Claim(name, "wall force tracks phi_1 p_1(e_r1) within 10 % in steady contact (60-90 s)",
                         f"max relative difference {rel * 100:.2f} %", rel < 0.10))
        after = t >= 110
        d = np.diff(err[after])
        rise = float(d.max()) if d.size else 0.0
        out.append(Claim(name, "after release |X_l - X_r| shrinks monotonically (110-150 s)",
                         f"largest rise between samples {rise:.2e} m", rise <= 1e-9))
        out.append(Claim(name, "|X_l - X_r| < 2 mm at 150 s", f"{e_f * 1e3:.3f} mm", e_f < 2e-3))
        out.append(Claim(name, "sub-task tracking error -> 0 (Figure 15): |STE| < 1e-4 at the end",
                         f"{ste_f:.2e} rad/s",
                         ste_f < 1e-4))
    return out
