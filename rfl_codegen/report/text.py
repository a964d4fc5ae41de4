"""Human-readable CLI output: aligned matrices with units."""

from __future__ import annotations

import numpy as np

from .format import eigenvalues, fmt_num, matrix, table, vector

UNITS = {
    "revolute": ("rad", "rad/s", "N m"),
    "prismatic": ("m", "m/s", "N"),
}


def info_payload(robot, q=None, dq=None) -> dict:
    s = robot.spec
    joints = []
    for j in s.joints:
        k = j.kinematics
        kin = {"kind": k.kind}
        if k.kind in ("dh", "mdh"):
            kin.update(d=k.d, a=k.a, alpha=k.alpha, theta=k.theta)
        else:
            kin.update(xyz=k.xyz, rpy=k.rpy, axis=k.axis)
        lim = j.limits
        joints.append({
            "name": j.name, "type": j.type, "kinematics": kin, "mass": j.mass, "com": j.com,
            "inertia": j.inertia, "viscous": j.viscous, "coulomb": j.coulomb,
            "limits": {"position": lim.position, "velocity": lim.velocity, "torque": lim.torque},
        })
    out = {"name": s.name, "n": s.n, "source": s.source, "sha256": s.sha256, "gravity": s.gravity,
           "joints": joints, "configurations": s.configurations}
    if q is not None:
        dq = np.zeros(robot.n) if dq is None else dq
        out["at"] = {"q": q, "dq": dq, "M": robot.mass_matrix(q), "Cdq": robot.coriolis_torque(q, dq),
                     "G": robot.gravity_torque(q)}
    return out


def info_text(robot, q=None, dq=None) -> str:
    s = robot.spec
    lines = [f"{s.name}: {s.n} joint(s)  ({s.source}, sha256 {s.sha256[:12]})"]
    if s.description:
        lines.append(s.description)
    lines.append(f"gravity = {list(s.gravity)} m/s^2")
    rows = []
    for j in s.joints:
        k = j.kinematics
        if k.kind in ("dh", "mdh"):
            kin = f"{k.kind} d={fmt_num(k.d)} a={fmt_num(k.a)} alpha={fmt_num(k.alpha)} theta={fmt_num(k.theta)}"
        else:
            kin = f"xyz={list(k.xyz)} rpy={list(k.rpy)} axis={[round(a, 6) for a in k.axis]}"
        lim = j.limits
        rows.append([j.name, j.type, kin, fmt_num(j.mass), str([fmt_num(c) for c in j.com]),
                     fmt_num(j.viscous), "-" if lim.torque is None else fmt_num(lim.torque[1])])
    lines.append(table(["joint", "type", "kinematics", "mass kg", "com m", "viscous", "|tau| max"], rows,
                       "lllrlrr"))
    if s.configurations:
        lines.append("configurations:")
        for k, v in s.configurations.items():
            lines.append(f"  {k:16s} {[fmt_num(x) for x in v]}")
    if q is not None:
        dq = np.zeros(robot.n) if dq is None else dq
        names = robot.joint_names
        lines.append("")
        lines.append(f"at q = {[fmt_num(x) for x in q]}, dq = {[fmt_num(x) for x in dq]}")
        lines.append(matrix("M(q)", robot.mass_matrix(q), "kg m^2", labels=names))
        lines.append(vector("C(q,dq) dq", robot.coriolis_torque(q, dq), "N m", labels=names))
        lines.append(vector("G(q)", robot.gravity_torque(q), "N m", labels=names))
    return "\n".join(lines)


def linearization_text(lin) -> str:
    from ..control.linearize import MODEL_EQUATION

    names = lin.robot.joint_names
    p = lin.point
    lines = [
        f"{lin.robot.name}: model {lin.model} {MODEL_EQUATION[lin.model]}: A ddq_r + D dq_r + B q_r + B0 = u + eps_f",
        f"operating point{' ' + p.name if p.name else ''}: q_l = {[fmt_num(x) for x in p.q_l]}, "
        f"dq_l = {[fmt_num(x) for x in p.dq_l]}, ddq_l = {[fmt_num(x) for x in p.ddq_l]}",
        matrix("A = M(q_l)", lin.A, "kg m^2", labels=names),
        matrix("B", lin.B, "N m/rad", labels=names),
        matrix("D", lin.D, "N m s/rad", labels=names),
        vector("B0", lin.B0, "N m", labels=names),
        f"cond(A) = {np.linalg.cond(lin.A):.4g}",
    ]
    return "\n".join(lines)


def gains_text(g) -> str:
    names = g.lin.robot.joint_names
    lines = [
        f"{g.lin.robot.name}: gains for model {g.lin.model} ({g.method}): Kp = A Lambda2 - B, Kd = A Lambda1 - D",
        matrix("Lambda1", g.lambda1, "1/s", labels=names),
        matrix("Lambda2", g.lambda2, "1/s^2", labels=names),
        matrix("Kp", g.Kp, "N m/rad", labels=names),
        matrix("Kd", g.Kd, "N m s/rad", labels=names),
    ]
    lines += [f"warning: {w}" for w in g.warnings]
    return "\n".join(lines)


def analysis_text(g, rb, c) -> str:
    def f(x):
        return "n/a" if x is None else fmt_num(float(x), 5)

    lines = [gains_text(g), ""]
    ev = c.eig_AK
    lines.append(f"closed loop A_K eigenvalues: {eigenvalues(ev)}")
    lines.append(f"open loop A_2 eigenvalues:   {eigenvalues(c.eig_A2)}")
    lines.append(f"rank of controllability matrix (13): {c.ctrb_rank} of {2 * c.n};"
                 f" observability matrix (26): {c.obsv_rank} of {2 * c.n}")
    lines.append("")
    lines.append(f"remainder: xi_bar = {f(rb.xi_bar)}  [{rb.label}]")
    lines.append(f"  over |q - q_l| <= {rb.region.q.tolist()}, |dq - dq_l| <= {rb.region.dq.tolist()}, "
                 f"|ddq - ddq_l| <= {rb.region.ddq.tolist()}")
    lines.append(f"  method: {rb.method}")
    lines.append("")
    lines.append("Theorem 1 (Lyapunov, Q = I):")
    lines.append(f"  gamma1 = {f(c.gamma1)}, decay rate gamma1/2 = {f(c.gamma1 / 2)} 1/s, "
                 f"overshoot sqrt(lmax/lmin) = {f(c.kappa1)}")
    r = c.riccati
    lines.append("Theorem 2 (Riccati (20)):")
    lines.append(f"  {r.reason}; residual {r.residual:.3g}")
    if r.exists:
        lines.append(f"  gamma1 = {f(c.gamma1_riccati)}; mu (22) = {f(c.mu)} (paper's radius, not invariant);"
                     f" valid ultimate radius = {f(c.mu_ultimate)}")
    lines.append(f"Theorems 3-4 (observability, T = {c.T:.4g} s):")
    lines.append(f"  beta1 = {f(c.beta1)}, beta2 = {f(c.beta2)}")
    lines.append(f"  paper (29)/(30): alpha = {f(c.alpha_paper)}, gamma2 = {f(c.gamma2_paper)}  (uses beta2: not valid)")
    lines.append(f"  valid: rho = {f(c.rho)}, gamma2 = {f(c.gamma2)} 1/s, overshoot kappa2 = {f(c.kappa2)}")
    lines.append(f"  paper mu2 (32) = {f(c.mu2_paper)} (not validly derived);  valid mu2 = kappa2 xi_bar/gamma2 = {f(c.mu2)};"
                 f"  L1 bound = {f(c.mu2_l1)}")
    for note in c.notes:
        lines.append(f"note: {note}")
    return "\n".join(lines)




# ------------------------------------------------------------------ analyze: the tracking certificate


def _sampled_lines(tc, loop) -> list[str]:
    """The sampled-data certificate's own lines: the loop, its linear part and the measured-error tube."""
    lines = [f"remainder eta along the sampled-data loop: {tc.remainder_method}",
             f"discrete loop (exact ZOH of the error dynamics, the sensor chain {loop['sensors']}, "
             f"{'one-period delay' if loop['delay'] else 'no delay'}): spectral radius {loop['spectral_radius']:.8g}"
             + (f"; l1 gains summed over {loop['l1_steps']} samples plus a tail bound" if "l1_steps" in loop else "")]
    if "measured_bound" in loop:
        n = len(tc.joint_names)
        mb = loop["measured_bound"]
        lines.append(f"measured error at the samples: |e_m| <= {_vec(mb[:n])} rad, |de_m| <= {_vec(mb[n:])} rad/s; "
                     f"the chain's error on the reference: {_vec(loop['reference_error_bound'])}")
    return lines



def _vec(x, d=4) -> str:
    return "n/a" if x is None else "[" + ", ".join(fmt_num(float(v), d) for v in np.asarray(x).reshape(-1)) + "]"


def _section4_bounds(c, tube_norm):
    """The section-4 norm bounds, each labelled valid, vacuous (larger than the certified tube) or not a bound."""
    out = {}
    for key, label in (("mu", "paper's mu (22): V' < 0 outside, the ball is not invariant: not a bound"),
                       ("mu_ultimate", "valid ultimate radius from (22)"),
                       ("mu2_paper", "paper's mu2 (32): not validly derived, not shown to be a bound (docs/stability.md)"),
                       ("mu2", "valid closed form kappa2 xi_bar / gamma2"),
                       ("mu2_l1", "valid L1 bound xi_bar * int ||e^{A_K s} E|| ds")):
        v = getattr(c, key)
        if v is None or not np.isfinite(v):
            status = "not available"
        elif key == "mu":
            status = "not a bound"
        elif key == "mu2_paper":
            status = "unproven"
        elif tube_norm is not None and v > tube_norm:
            status = "vacuous (larger than the certified tube)"
        else:
            status = "valid"
        out[key] = {"value": v, "status": status, "label": label}
    return out


def tracking_payload(tc, sampled, cert, gains) -> dict:
    """The JSON of ``analyze`` (docs/cli.md): verdict first, the section-4 certificate under ``certificate``."""
    d = tc.as_dict()
    rem = d.pop("remainder")
    rem["sampled"] = sampled.as_dict() if sampled is not None else None
    out = {
        "verdict": d.pop("verdict"),
        "reasons": d.pop("reasons"),
        "tracking_bound": d.pop("tracking_bound"),
        "velocity_bound": d.pop("velocity_bound"),
        "region": d.pop("region"),
        "starts": d.pop("starts"),
        "certified_region": (tc.certified_region().to_json() if tc.certified and getattr(tc, "design_identity", None)
                             else None),
        "method": d.pop("method"),
        "remainder": rem,
        "tracking": d,
    }
    if "loop" in d:  # the sampled-data certificate: the loop it is for, at the top level
        out["loop"] = d.pop("loop")
    if cert is not None:
        c = cert.as_dict()
        tube = None if tc.tracking_bound is None else float(np.linalg.norm(np.r_[tc.tracking_bound, tc.velocity_bound]))
        kind = ("rigorous upper bound" if tc.certified and tc.eta_norm_upper is not None else
                f"none (the {tc.method} certificate bounds d, not eta)" if tc.certified else
                "none (no certified remainder bound)")
        c["bounds"] = {"xi_bar": tc.eta_norm_upper, "xi_bar_kind": kind, **_section4_bounds(cert, tube)}
        out["certificate"] = c
    if gains is not None:
        out["gains"] = gains.as_dict()
    return out


def tracking_text(tc, sampled, cert, gains) -> str:
    """The text of ``analyze``: the verdict on the first line."""
    n = len(tc.joint_names)
    lines = []
    loop = getattr(tc, "loop", None)
    what = f"{tc.controller}, reference {tc.reference}, uncertainty {tc.uncertainty}"
    if loop:
        what += (f"; sampled-data loop: Ts {loop['ts']:g} s, sensors {loop['sensors']}, "
                 f"{'one-period delay' if loop['delay'] else 'no delay'}")
    if tc.certified:
        lines.append(f"certified: |q_d - q| <= {_vec(tc.tracking_bound)} rad per joint for all t ({what})")
    else:
        lines.append(f"{tc.verdict} ({what})")
    lines.append(f"  starts: the bounds are proved for {tc.starts.describe()}")
    for r in tc.reasons:
        lines.append(f"  reason: {r}")
    lines.append("")
    if tc.certified:
        names = tc.joint_names
        lab = tc.remainder_label
        lines.append(table(["joint", "|e| bound [rad]", "|de| bound [rad/s]", f"|{lab}| upper", f"|{lab}| sampled",
                            "|tau| upper [N m]"],
                           [[names[j], fmt_num(tc.tracking_bound[j], 4), fmt_num(tc.velocity_bound[j], 4),
                             fmt_num(tc.eta_upper[j], 4),
                             "-" if tc.eta_lower is None else fmt_num(tc.eta_lower[j], 4),
                             fmt_num(tc.torque_upper[j], 4)]
                            for j in range(n)]))
        reg = tc.region
        lines.append(f"region (reference plus error tube): q in {_vec(reg['q']['lo'])} .. {_vec(reg['q']['hi'])}")
        lines.append(f"  dq in {_vec(reg['dq']['lo'])} .. {_vec(reg['dq']['hi'])}")
        lines.append(f"  ddq in {_vec(reg['ddq']['lo'])} .. {_vec(reg['ddq']['hi'])}")
    lines.append(f"reference enclosure: {tc.reference_enclosure}")
    dec = tc.decay
    if loop:
        lines += _sampled_lines(tc, loop)
        if dec.get("rate") is not None:
            lines.append(f"decay of the discrete loop: ||xi_k|| <= {fmt_num(dec['overshoot'], 4)} exp(-"
                         f"{fmt_num(dec['rate'], 4)} k Ts) ||xi_0|| (valid; spectral radius "
                         f"{dec['spectral_radius']:.8g}, {dec['fraction_of_slowest']:.0%} of its rate "
                         f"{fmt_num(-dec['slowest_pole'], 4)} 1/s)")
    else:
        if tc.method in ("orbit", "equilibrium"):
            lines.append(f"method: the {tc.method} certificate (docs/stability.md); remainder {tc.remainder_quantity}: "
                         f"{tc.remainder_method}")
        else:
            lines.append(f"remainder eta = A^-1 eps_f along the loop: {tc.remainder_method}")
        lines.append(f"decay: ||x(t)|| <= {fmt_num(dec['overshoot'], 4)} exp(-{fmt_num(dec['rate'], 4)} t) ||x(0)|| "
                     f"(valid; {dec['fraction_of_slowest']:.0%} of the slowest pole {fmt_num(dec['slowest_pole'], 4)})")
    for note in tc.notes:
        lines.append(f"assumes: {note}")
    lines.append(f"({tc.seconds:.1f} s; {len(tc.iterations)} iterations)")
    if sampled is not None:
        lines.append("")
        lines.append(f"sampled remainder over the same box around O: xi_bar = {fmt_num(sampled.xi_bar, 5)} "
                     f"[{sampled.label}] from {sampled.samples} points (--samples rounded up to a power of 2, "
                     "where a Sobol sequence is balanced, plus the box's corners when there are at most 2^12)")
    if cert is not None:
        lines.append("")
        lines.append("section 4 of the paper (closed loop A_K with input xi = [0; -eta]):")
        ev = cert.eig_AK
        lines.append(f"  A_K eigenvalues: {eigenvalues(ev)}")
        lines.append(f"  rank of controllability matrix (13): {cert.ctrb_rank} of {2 * cert.n};"
                     f" observability matrix (26): {cert.obsv_rank} of {2 * cert.n}")
        lines.append(f"  Theorem 1 (Q = I): decay rate gamma1/2 = {fmt_num(cert.gamma1 / 2, 4)} 1/s (valid)")
        lines.append(f"  Theorem 2: {cert.riccati.reason}")
        lines.append(f"  Theorems 3-4 (T = {cert.T:.4g} s): valid rho = {fmt_num(cert.rho, 5)}, gamma2 = "
                     f"{fmt_num(cert.gamma2, 4)} 1/s; the paper's alpha, gamma2 use beta2 (not valid)")
        tube = None if tc.tracking_bound is None else float(np.linalg.norm(np.r_[tc.tracking_bound, tc.velocity_bound]))
        xi = ("rigorous" if tc.certified and tc.eta_norm_upper is not None else
              f"none: the {tc.method} certificate bounds d, not eta" if tc.certified else
              "none: no certified bound on eta")
        lines.append(f"  norm bounds with xi_bar = {fmt_num(tc.eta_norm_upper, 5) if tc.eta_norm_upper else 'n/a'} "
                     f"({xi}):")
        for key, b in _section4_bounds(cert, tube).items():
            v = "n/a" if b["value"] is None else fmt_num(b["value"], 4)
            lines.append(f"    {key} = {v}: {b['status']} ({b['label']})")
        for note in cert.notes:
            lines.append(f"  note: {note}")
    return "\n".join(lines)


__all__ = ["UNITS", "analysis_text", "gains_text", "info_payload", "info_text", "linearization_text", "tracking_payload",
           "tracking_text"]
