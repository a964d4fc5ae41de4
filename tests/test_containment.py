"""Every enclosure the certificates use contains every value sampled inside its box (issue 25, item 1).

An enclosure that misses a term still produces a plausible number; only sampling the quantity itself, at
random points and at the corners where the missing term is largest, shows it.  The quantities are computed
here from the model's own pieces (M, h, the law's A_hat and rho), not from the decomposition the enclosure
was built from:

- the orbit argument's defect d and its LMI data, at random (t, xi, xi') inside the closed tube, and the
  energy function's bounds (V at the starts, gamma_j >= (X^-1)_jj, the LMI) with the solution the argument used;
- the sampled-data remainder eta = M(q)^-1 (A_hat v + rho(q_m, dq_m) - h(q, dq)) - v at corners of the
  measurement offsets q_m - q, and the torque u_j;
- M(q)^-1 and the parameter terms of eta at the vertices and random points of an uncertainty box.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify import orbit as om
from rfl_codegen.certify import sampled as S
from rfl_codegen.certify.closed_loop import ClosedLoop, ReferenceEnclosure, law_parts
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, parse_uncertainty

from .oracle import TOL, Loop

X0_BOX = np.array([0.05, 0.2])  # |e(0)|, |de(0)| of the pendulum's start off the reference


class _Recorder:
    """Wraps solve_sdp and OrbitLoop to keep what the orbit argument used (its last solution, its loop)."""

    def __init__(self, mp):
        self.solutions, self.loops = [], []
        real_sdp, real_loop = om.solve_sdp, om.OrbitLoop
        rec = self

        def sdp(*a, **k):
            s = real_sdp(*a, **k)
            if s is not None:
                rec.solutions.append((a[2], s))  # (lam, solution)
            return s

        class Loop_(real_loop):
            def __init__(self, *a, **k):
                super().__init__(*a, **k)
                rec.loops.append(self)

        mp.setattr(om, "solve_sdp", sdp)
        mp.setattr(om, "OrbitLoop", Loop_)


@pytest.fixture(scope="module")
def pend_box():
    """The pendulum at rest at its operating point, started off it in a box: e_s = 0, so the bound is the
    energy function's alone (xi dominates), and d is second order in the tube (zero on the orbit)."""
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    spec = f"setpoint:{float(d.lin.point.q_l[0])!r}"
    with pytest.MonkeyPatch.context() as mp:
        rec = _Recorder(mp)
        res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure(spec, d, 4.0), budget=120,
                               starts="box", x0_box=X0_BOX)
    # not asserted certified here: the enclosures are checked on every iteration whatever the outcome
    return pend, d, spec, res, rec.loops[-1], (rec.solutions[-1][1] if rec.solutions else None)


def _certified(res, sol):
    assert res.ok, res.reason
    assert sol is not None


def _tube_points(loop, res, rng, k=40, corners=True, it=-1):
    """Random points z = (t, alpha, knots, xi, xi', par) of the slabs of the tube iteration ``it`` assumed: t
    uniform in the slab, (xi, xi') at corners of the tube (half of them) or uniform in it."""
    orbit = res.orbit
    sub = res.slabs // (orbit.t.size - 1)
    tl, th, piece = om._slabs_of(orbit, sub)
    T = np.asarray(res.iterations[it]["assumed"])
    lo, hi = loop.boxes(orbit, tl, th, piece, 1.0, T)
    idx = rng.integers(0, tl.size, k)
    Z = lo[:, idx] + rng.random((lo.shape[0], k)) * (hi[:, idx] - lo[:, idx])
    n = loop.n
    if corners:
        half = k // 2
        sgn = np.sign(rng.standard_normal((2 * n, half)))
        Z[4 + 6 * n:4 + 8 * n, :half] = sgn * T[:, None]
    return Z


def test_orbit_d_contains_d_sampled_in_the_tube(pend_box):
    """|d(t, xi, xi')| at random points of each tube the iteration assumed (corners included) is below the
    d_upper enclosed for it, and the closed tube's is the certified d_upper."""
    _, _, _, res, loop, _ = pend_box
    assert res.orbit is not None and res.iterations
    rng = np.random.default_rng(11)
    for i, it in enumerate(res.iterations):
        Z = _tube_points(loop, res, rng, 200, it=i)
        worst = np.abs(np.array(loop.num_d.map(Z.shape[1])(Z))).max(axis=1)
        bound = np.asarray(it["d_upper"])
        assert np.all(worst <= bound), (f"unsound: d enclosure {bound} below |d| = {worst} sampled in the tube "
                                        f"{it['assumed']} (iteration {i})")
        assert np.all(worst >= 0.05 * bound)  # and d is not zero there: the check can fail
    assert res.ok, res.reason
    assert np.array_equal(res.d_upper, res.iterations[-1]["d_upper"])


def test_orbit_energy_function_holds_at_points_of_the_tube(pend_box):
    """With the solution the argument used: the LMI is negative definite, and (X^-1)_jj is below the gamma_j
    behind the bound, at random points of the tube (independent of verify_negative / verified_gammas)."""
    _, _, _, res, loop, sol = pend_box
    _certified(res, sol)
    Sm, g, mu, _gam, s = sol
    n = loop.n
    rng = np.random.default_rng(12)
    Z = _tube_points(loop, res, rng, 60)
    data = np.array(loop.num_data.map(Z.shape[1])(Z))
    kappa = float(np.max(res.d_upper))
    c = max(res.V0, res.level)
    gam_used = res.xi_bound ** 2 / (2.0 * c) / kappa ** 2  # xi_bar = sqrt(2 gamma kappa^2 c)
    for i in range(Z.shape[1]):
        M, Md, KP, KD = om.split_data(data[:, i], n)
        top = np.linalg.eigvalsh(om.lmi_matrix(M, Md, KP, KD, Sm, g, mu, s, res.lam))[-1]
        assert top < 0.0, f"unsound: the LMI is not negative at a point of the tube (lambda_max {top:.3g})"
        Xi = np.linalg.inv(om._X(M, Sm, g, s))
        assert np.all(np.diag(Xi) <= gam_used * (1 + 1e-9)), "unsound: gamma_j below (X^-1)_jj in the tube"


def test_orbit_start_level_and_simulated_energy(pend_box):
    """V at the corners of the start box is below the argument's V0, and along the simulated loop (DOP853)
    from those corners V stays below max(V0, level): the invariant the bound rests on, checked directly."""
    pend, d, spec, res, _, sol = pend_box
    _certified(res, sol)
    Sm, g, _mu, _gam, s = sol
    kappa = float(np.max(res.d_upper))
    c = max(res.V0, res.level)
    loop = Loop(pend, d, "taylor_pd", spec)
    fM = pend.dynamics.f_M
    for sg in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        x0 = X0_BOX * np.array(sg)
        ts, e, de, _, X = loop.run(0.0, 3.0, x0)
        V = np.array([0.5 * np.r_[e[k], de[k]] @ om._X(np.array(fM(X[:1, k])), Sm, g, s) @ np.r_[e[k], de[k]]
                      for k in range(0, ts.size, 7)]) / kappa ** 2
        assert V[0] <= res.V0, f"unsound: V at the start corner {x0} = {V[0]:.6g} > V0 = {res.V0:.6g}"
        assert np.all(V <= c * (1 + 1e-9)), f"unsound: V leaves its level set ({V.max():.6g} > {c:.6g})"
        assert np.max(np.abs(e)) <= res.tracking_bound[0] + TOL, "unsound: |e| above the certified bound"
        assert np.max(np.abs(de)) <= res.velocity_bound[0] + TOL, "unsound: |de| above the certified bound"


# ------------------------------------------------------------------ the sampled-data remainder


def _eta_oracle(parts, n):
    """eta = M(q)^-1 (A_hat(q_m) v + rho(q_m, dq_m) - h(q, dq)) - v with q_m = q + oq, dq_m = dq + odq: the held
    torque of the law at the measured state, the plant at the current one (Taylor-PD: A_hat constant)."""
    q, dq, par = parts.q, parts.dq, parts.par
    v, oq, odq = ca.SX.sym("v", n), ca.SX.sym("oq", n), ca.SX.sym("odq", n)
    rho_m = ca.substitute(parts.rho, ca.vertcat(q, dq), ca.vertcat(q + oq, dq + odq))
    A_m = ca.substitute(parts.Ahat, q, q + oq)
    u = ca.mtimes(A_m, v) + rho_m
    eta = ca.solve(parts.M, u - parts.h) - v
    return ca.Function("eta", [q, dq, v, oq, odq, par], [eta])


@pytest.mark.parametrize("spec,unc", [("setpoint:0.5", ""), ("sine:0.4,2", "mass=0.2")])
def test_sampled_remainder_contains_eta_at_offset_corners(spec, unc):
    """[eta] of the sampled-data argument over its boxes contains eta at random points with the measurement
    offsets q_m - q, dq_m - dq at the corners of their bounds (where B_u |q_m - q| + D_u |dq_m - dq| is largest),
    and the torque enclosure contains the law's torque at points of the measured-error tube."""
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    n, Ts, delay = 1, 1e-3, 1
    uncertainty = parse_uncertainty(unc)
    cl = ClosedLoop(d, "taylor_pd", uncertainty)
    rem = S._Remainder(d, "taylor_pd", cl, Ts, delay)
    assert np.any(rem.Bu > 0)  # the law's B term is live: the offsets matter
    ref = ReferenceEnclosure(spec, d, 4.0)
    h = (1 + delay) * Ts
    if ref.period:
        edges = np.linspace(0.0, ref.period, 41)
        ref_t, ref_j = ref.slabs(edges), ref.between(edges[:-1] - h, edges[1:])
    else:
        ref_t = ref_j = ref.between(None, None)
    T = np.array([0.01, 0.05])
    Tm, Tmu, Tdd = np.array([0.02, 0.1]), np.array([0.03, 0.3]), np.array([2.0])
    mag = np.maximum(np.abs(ref_t[0]), np.abs(ref_t[1])).max(axis=1)
    dq_sup, ddq_sup = mag[n:2 * n], mag[2 * n:]
    el, eh, ul, uh = rem.enclose(ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup)
    assert np.all(np.isfinite(el)) and np.all(np.isfinite(eh))
    dqb, ddqb = rem._offsets(T, Tmu, Tdd, dq_sup, ddq_sup)
    f = _eta_oracle(law_parts(d, "taylor_pd", uncertainty), n)
    law = controller_function(d, "taylor_pd")
    K1, K2 = cl.K[:, :n], cl.K[:, n:]
    rng = np.random.default_rng(5)
    plo, phi = cl.par_box
    top = 0.0
    for k in range(ref_t[0].shape[1]):
        lo, hi, jl, jh = ref_t[0][:, k], ref_t[1][:, k], ref_j[0][:, k], ref_j[1][:, k]
        for _ in range(16):
            q = rng.uniform(lo[:n] - T[:n], hi[:n] + T[:n])
            dq = rng.uniform(lo[n:2 * n] - T[n:], hi[n:2 * n] + T[n:])
            rj = rng.uniform(jl, jh)  # the reference at the sample t_j the torque is from
            em, dem = rng.uniform(-Tm[:n], Tm[:n]), rng.uniform(-Tm[n:], Tm[n:])
            v = rj[2 * n:] - K1 @ em - K2 @ dem  # v = ddq_d - K1 e_m - K2 de_m
            oq = np.sign(rng.standard_normal(n)) * dqb
            odq = np.sign(rng.standard_normal(n)) * ddqb
            par = plo + (rng.random(plo.size) < 0.5) * (phi - plo)  # vertices of the parameter box
            eta = np.array(f(q, dq, v, oq, odq, par)).ravel()
            top = max(top, float(np.max(np.abs(eta))))
            assert np.all(el[:, k] <= eta) and np.all(eta <= eh[:, k]), (
                f"unsound: the sampled-data remainder enclosure [{el[:, k]}, {eh[:, k]}] excludes eta = {eta}")
            qd, dqd = rj[:n], rj[n:2 * n]
            u = np.array(law(qd - em, dqd - dem, qd, dqd, rj[2 * n:])).ravel()
            assert np.all(ul[:, k] <= u) and np.all(u <= uh[:, k]), "unsound: the torque enclosure excludes u_j"
    assert top >= 0.3 * float(np.max(np.maximum(np.abs(el), np.abs(eh))))  # and it is not loose


def test_sampled_torque_bound_holds_in_simulate():
    """The certified torque bound of the sampled-data loop against the commands simulate applies."""
    from rfl_codegen.sim.references import make_reference
    from rfl_codegen.sim.sensors import preset
    from rfl_codegen.sim.simulate import SimConfig, reference_grid, simulate

    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    c = S.certify_sampled(d, 1e-3, "pendulum", 1, reference="sine:0.3,2", find_amplitude=False)
    assert c.certified, c.reasons
    cfg = SimConfig(t_end=4.0, dt=1e-4, Ts=1e-3, sensors=preset("pendulum"), delay=1, saturate=False)
    ref = make_reference("sine:0.3,2", reference_grid(cfg), 1, pend.name, q_l=d.lin.point.q_l)
    cfg.q0, cfg.dq0 = ref.q_d[0].copy(), ref.dq_d[0].copy()
    r = simulate(pend, controller_function(d, "taylor_pd"), ref, cfg)
    worst = np.max(np.abs(r.tau_cmd), axis=0)
    assert np.all(worst <= c.torque_upper), f"unsound: |tau| {worst} above the certified {c.torque_upper}"
    assert np.all(worst > 0.1)  # the commands are not trivially small (the bound is 19x above them: loose, sound)


# ------------------------------------------------------------------ M(q)^-1 and the parameter terms


@pytest.mark.parametrize("ctrl,unc", [("taylor_pd", "mass=0.2"), ("computed_torque", "mass=0.1,payload=0.3")])
def test_eta_enclosure_contains_vertex_and_interior_plants(ctrl, unc):
    """ClosedLoop's [eta] (M(q)^-1 by the interval solve, the parameters as its generators: isolve_affine) on a random 2-link
    chain contains eta of plants at the vertices and random points of the parameter box."""
    robot = Robot(random_spec(2, seed=3, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(2), omega=[12.0, 15.0])
    loop = ClosedLoop(d, ctrl, parse_uncertainty(unc))
    rng = np.random.default_rng(9)
    plo, phi = loop.par_box
    T = np.array([0.01, 0.01, 0.05, 0.05])
    checked = 0
    for _ in range(6):
        c = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.5, 0.5, 2), rng.uniform(-1, 1, 2)])
        lo, hi = c[:, None] - 0.01, c[:, None] + 0.01
        el, eh, _, _ = loop.enclose(lo, hi, T)
        assert np.all(np.isfinite(el)), "M(q) not shown regular on a small box of a well-conditioned chain"
        for i in range(24):
            z = lo[:, 0] + rng.random(6) * (hi[:, 0] - lo[:, 0])
            e, de = rng.uniform(-T[:2], T[:2]), rng.uniform(-T[2:], T[2:])
            w = rng.random(plo.size)
            par = plo + ((w < 0.5) if i % 2 else w) * (phi - plo)  # vertices, then interior plants
            eta = np.array(loop.f_eta(z[:2], z[2:4], z[4:], e, de, par)).ravel()
            assert np.all(el[:, 0] <= eta) and np.all(eta <= eh[:, 0]), (
                f"unsound: [eta] = [{el[:, 0]}, {eh[:, 0]}] excludes eta = {eta} of the plant {par}")
            checked += 1
    assert checked == 144
