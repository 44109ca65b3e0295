"""A stability certificate as text (Theorem 1, P+D delay or a baseline's own), as stability and tune print it."""

from __future__ import annotations


def certificate_table(cert) -> str:
    q = cert.quantities
    baseline = "kind" in q  # a baseline scheme's own conditions (bilateral.analysis.stability._certify_baseline)
    delays = (f"  T = d_l,max + d_r,max = {cert.delay_forward_max:.4g} + {cert.delay_backward_max:.4g} = "
              f"{cert.round_trip_delay:.4g} s")
    rows = [f"{cert.title} certificate for {cert.scenario}",
            delays if baseline else f"{delays};  N_max = {cert.shaping_bound:.4g};  phi_max = {cert.phi_max:.4g}"]
    for r in cert.robots:
        rows.append(f"  {r.name:6s}: Omega = [{', '.join(f'{x:.4g}' for x in r.omega)}] N m "
                    f"(Omega_max = {r.omega_max:.4g}), J_max = {r.jacobian_max:.4g} m, "
                    f"J2_max = {r.jacobian2_max:.4g} m^2, "
                    f"B_min = {r.torque_limit_min:.4g} N m, omega = sigma_min/sigma_max = {r.sigma_ratio:.4g}")
        rows.append(f"          J_i,max = [{', '.join(f'{x:.4g}' for x in r.column_max)}] m, "
                    f"B = [{', '.join(f'{x:.4g}' for x in r.torque_limit)}] N m")
        rows.append(f"          bounds ({r.bounds_kind}): {r.method}")
        if r.bounds_kind == "proven":
            rows.append(f"          attained: Omega = [{', '.join(f'{x:.4g}' for x in r.omega_attained)}] N m, "
                        f"J_i,max = [{', '.join(f'{x:.4g}' for x in r.column_attained)}] m, "
                        f"J2_max = {r.jacobian2_attained:.4g} m^2 (largest gap {r.bounds_gap:.2%})")
    if "rate" in q:  # the sampled loop (docs/sampled-loop.md)
        rows.append(f"  sampled loop at {q['rate']:g} Hz: h = {q['h']:.4g} s, each one-way delay + 2 h, "
                    f"T = {q['T_continuous']:.4g} + 4 h = {q['T_sampled']:.4g} s; lambda = max eig(M^-1 Sigma) "
                    f"local {q['lambda']['local']:.4g}, remote {q['lambda']['remote']:.4g} 1/s (sampled, not proven)")
    if "sigma_over_phi_local" in q:
        rows.append(f"  (31) needs sigma_l >= {q['sigma_over_phi_local']:.4g} phi_max, "
                    f"sigma_r >= {q['sigma_over_phi_remote']:.4g} phi_max")
    if "phi_fixed" in q:
        rows.append(f"  Remark 5: phi_fixed local = {q['phi_fixed']['local']:.4g}, "
                    f"remote = {q['phi_fixed']['remote']:.4g}; min_k phi_k,fixed = {q['min_phi_fixed']:.4g}")
        rows.append(f"  Remark 2 (Phi = I): b_max = {q['remark2_b_max']:.4g}")
    rows.append("")
    rows.append(f"  {'condition':24s} {'value':>12s}    {'bound':>12s} {'margin':>12s}  verdict")
    for c in cert.conditions:
        rows.append(f"  {c.name:24s} {c.value:12.6g} {c.relation:2s} {c.bound:12.6g} {c.margin:12.4g}  "
                    f"{'pass' if c.holds else 'FAIL'}")
    rows.append("")
    rows.append(f"  verdict: {cert.verdict}")
    return "\n".join(rows)
