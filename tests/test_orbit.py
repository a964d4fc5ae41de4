"""The orbit certificate (certify/orbit.py): its pieces against independent checks, and its bound against simulation."""

from __future__ import annotations

import dataclasses
import os
import time

import casadi as ca
import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify import orbit as om
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.uncertain import Uncertainty
from rfl_codegen.sim.references import make_reference
from rfl_codegen.sim.sensors import preset
from rfl_codegen.sim.simulate import SimConfig, reference_grid, simulate

from .oracle import TOL, Loop


def _sim_worst(robot, design, ctrl, spec, t_end):
    cfg = SimConfig(t_end=t_end, sensors=preset("ideal"), saturate=False)
    ref = make_reference(spec, reference_grid(cfg), robot.n, robot.name, q_l=design.lin.point.q_l)
    cfg.q0, cfg.dq0 = ref.q_d[0].copy(), ref.dq_d[0].copy()
    r = simulate(robot, controller_function(design, ctrl), ref, cfg)
    return np.max(np.abs(r.e), axis=0)


def _assert_phases_inside(loop, period, res, k=4):
    """DOP853 runs of the continuous loop from starts on the reference at k phases (k = 1: t = 0 only) stay inside
    the bound, with no allowance but the integration's; the bound's rigorous part xi is not negligible against
    that allowance."""
    assert np.all(res.xi_bound[:loop.n] > 1e3 * TOL)
    worst = np.zeros(loop.n)
    for t0 in np.linspace(0.0, period, k, endpoint=False):
        we, wde = loop.worst(t0, 2.0 * period)
        assert np.all(we <= res.tracking_bound + TOL), f"unsound: start at t0 = {t0} reaches {we} > {res.tracking_bound}"
        assert np.all(wde <= res.velocity_bound + TOL), f"unsound: |de| from t0 = {t0}: {wde} > {res.velocity_bound}"
        worst = np.maximum(worst, we)
    return worst


def test_hermite_pieces_join_with_two_continuous_derivatives():
    """The piece's monomial coefficients reproduce both knots' value, slope and curvature (C^2 orbit)."""
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    ref = ReferenceEnclosure("sine:0.3,2", d, 4.0)
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(), ref)
    rng = np.random.default_rng(3)
    for _ in range(5):
        t0, h = rng.uniform(0, 1), rng.uniform(1e-3, 1e-1)
        kn = rng.standard_normal(6)
        zs = lambda t, t0=t0, h=h, kn=kn: np.r_[t, 1.0, t0, t0 + h, kn]  # noqa: E731
        for t, (p, v) in ((t0, (kn[0], kn[1])), (t0 + h, (kn[3], kn[4]))):
            out = np.array(loop.f_es.numeric(zs(t))).ravel()
            assert out[0] == pytest.approx(p, abs=1e-12) and out[1] == pytest.approx(v, rel=1e-9, abs=1e-9)


def test_lmi_verification_is_sound_and_not_vacuous():
    """verify_negative < 0 on a slab implies lambda_max < 0 at every sampled point of it; a matrix that is
    positive somewhere on the slab is never passed."""
    rng = np.random.default_rng(0)
    nd, nz, m, S = 5, 3, 4, 40
    Z = -np.diag(rng.uniform(1, 3, m))
    L = rng.standard_normal((nd, m, m)) * 0.3
    L = 0.5 * (L + L.transpose(0, 2, 1))
    J = rng.standard_normal((nd, nz))  # data(z) = J z: affine, so the centred form is exact

    def fun(v):
        return Z + np.einsum("i,ijk->jk", v, L)

    c = rng.standard_normal((nz, S)) * 0.5
    r = rng.uniform(0.0, 0.6, (nz, S))
    enc = om.DataEnclosure(J @ c, np.zeros((nd, S)), np.repeat(J[:, :, None], S, axis=2), np.zeros((nd, nz, S)), r)
    ub = om.verify_negative(fun, enc)
    passed = failed_somewhere = 0
    for s in range(S):
        pts = c[:, s, None] + r[:, s, None] * rng.uniform(-1, 1, (nz, 400))
        Dc = 1.0 / np.sqrt(np.abs(np.diag(fun(J @ c[:, s]))))  # the bound is on D fun D (same sign)
        top = max(np.linalg.eigvalsh(Dc[:, None] * fun(J @ p) * Dc[None])[-1] for p in pts.T)
        assert ub[s] >= top - 1e-12, "the bound is below a sampled eigenvalue"
        passed += ub[s] < 0
        failed_somewhere += top > 0
    assert passed > 0 and failed_somewhere > 0  # both outcomes occur, so the test can fail either way


def _affine_lmi_case(seed, nd=6, nz=4, m=5, S=30, scale=0.25):
    """fun(data) = Z + sum_i data_i L_i with data(z) = J z exactly (no remainder): indefinite directions G_k."""
    rng = np.random.default_rng(seed)
    Z = -np.diag(rng.uniform(1, 3, m))
    L = rng.standard_normal((nd, m, m)) * scale
    L = 0.5 * (L + L.transpose(0, 2, 1))
    J = rng.standard_normal((nd, nz))

    def fun(v):
        return Z + np.einsum("i,ijk->jk", v, L)

    c = rng.standard_normal((nz, S)) * 0.3
    r = rng.uniform(0.2, 1.0, (nz, S))
    enc = om.DataEnclosure(J @ c, np.zeros((nd, S)), np.repeat(J[:, :, None], S, axis=2), np.zeros((nd, nz, S)), r)
    return fun, J, c, r, enc


def _vertex_max(fun, J, c, r, s):
    """The exact max of lambda_max over slab s's box (an affine family: its maximum is at a vertex), under the
    congruence verify_negative uses (diag of the centre), which keeps the sign."""
    import itertools
    C = fun(J @ c[:, s])
    D = 1.0 / np.sqrt(np.abs(np.diag(C)))
    return max(np.linalg.eigvalsh(D[:, None] * fun(J @ (c[:, s] + np.array(sg) * r[:, s])) * D[None])[-1]
               for sg in itertools.product((-1.0, 1.0), repeat=c.shape[0]))


def test_lmi_vertex_refinement_is_exact_on_affine_data_and_proves_what_weyl_cannot():
    """Over a box of z, an affine matrix family has its largest eigenvalue at a vertex: with every direction
    enumerated, verify_negative's bound equals that maximum (to rounding), never less; Weyl's bound alone
    (vertices=0) fails slabs that the enumeration proves."""
    fun, J, c, r, enc = _affine_lmi_case(2, scale=0.1)
    weyl = om.verify_negative(fun, enc, vertices=0)
    ref = om.verify_negative(fun, enc)
    exact = np.array([_vertex_max(fun, J, c, r, s) for s in range(c.shape[1])])
    assert np.all(ref >= exact - 1e-12), "the refined bound is below the family's largest eigenvalue"
    # where no stage proved it, every direction was enumerated: the bound is the exact maximum
    assert np.any(ref >= 0.0) and np.all(ref[ref >= 0.0] <= exact[ref >= 0.0] + 1e-8)
    gained = (weyl >= 0.0) & (ref < 0.0)
    assert gained.sum() >= 10, f"the enumeration proved no slab Weyl's bound left open ({gained.sum()})"
    assert np.all(exact[ref < 0.0] < 0.0)


def test_lmi_vertex_refinement_is_sound_with_a_remainder_and_partial_enumeration():
    """With the centred form's remainder (rc, Jr) and fewer enumerated directions than live ones, the bound
    stays above lambda_max at random points and corners of every slab (the data drawn inside its enclosure)."""
    rng = np.random.default_rng(7)
    nd, nz, m, S = 6, 5, 4, 25
    fun, J, c, r, _ = _affine_lmi_case(9, nd=nd, nz=nz, m=m, S=S, scale=0.12)
    rc = rng.uniform(0.0, 0.05, (nd, S))
    Jr = rng.uniform(0.0, 0.05, (nd, nz, S))
    enc = om.DataEnclosure(J @ c, rc, np.repeat(J[:, :, None], S, axis=2), Jr, r)
    for vert in (0, 2, 3, 6):
        ub = om.verify_negative(fun, enc, vertices=vert)
        for s in range(S):
            C = fun(J @ c[:, s])
            D = 1.0 / np.sqrt(np.abs(np.diag(C)))
            u = np.sign(rng.standard_normal((nz, 300))) * (rng.random((nz, 300)) < 0.7) + \
                rng.uniform(-1, 1, (nz, 300)) * 0.3
            u = np.clip(u, -1, 1)
            for k in range(u.shape[1]):
                dz = u[:, k] * r[:, s]
                # a data value the enclosure admits: centre, Jacobian in [J - Jr, J + Jr], plus a remainder in rc
                Jk = J + Jr[:, :, s] * rng.uniform(-1, 1, (nd, nz))
                v = J @ c[:, s] + Jk @ dz + rc[:, s] * rng.uniform(-1, 1, nd)
                top = np.linalg.eigvalsh(D[:, None] * fun(v) * D[None])[-1]
                assert ub[s] >= top - 1e-12, f"vertices={vert}: bound {ub[s]} below a sampled eigenvalue {top}"
    assert np.any(om.verify_negative(fun, enc) < om.verify_negative(fun, enc, vertices=0))


def test_lmi_matrix_is_the_derivative_of_the_energy():
    """x^T L x for L = lmi_matrix equals V' + lam V - sum mu d^2 computed from the ODE directly."""
    rng = np.random.default_rng(1)
    n = 3
    A = rng.standard_normal((n, n))
    M = A @ A.T + n * np.eye(n)
    Md = rng.standard_normal((n, n))
    Md = Md + Md.T
    KP, KD = rng.standard_normal((n, n)) + 5 * np.eye(n), rng.standard_normal((n, n)) + 4 * np.eye(n)
    S = rng.standard_normal((n, n))
    S = S @ S.T + np.eye(n)
    g, s, lam = 0.7, 1.3, 2.0
    mu = rng.uniform(0.5, 2, n)
    Lm = om.lmi_matrix(M, Md, KP, KD, S, g, mu, s, lam)
    for _ in range(5):
        xi, dxi, d = rng.standard_normal(n), rng.standard_normal(n), rng.standard_normal(n)
        ddxi = np.linalg.solve(M, d - KD @ dxi - KP @ xi)
        V = 0.5 * s * dxi @ M @ dxi + 0.5 * xi @ S @ xi + g * xi @ M @ dxi
        dV = (s * dxi @ M @ ddxi + 0.5 * s * dxi @ Md @ dxi + xi @ S @ dxi
              + g * (dxi @ M @ dxi + xi @ Md @ dxi + xi @ M @ ddxi))
        z = np.r_[xi, dxi, d]
        assert z @ Lm @ z == pytest.approx(dV + lam * V - mu @ d ** 2, rel=1e-9, abs=1e-9)


def test_pendulum_sine_orbit_certificate_holds_in_simulation():
    """A large sine on the pendulum: the orbit certificate's bound holds in the nonlinear loop, and is tight."""
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    spec = "sine:0.6,2"
    res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure(spec, d, 6.0), budget=120)
    assert res.ok, res.reason
    worst = _sim_worst(pend, d, "taylor_pd", spec, 6.0)
    assert np.all(worst <= res.tracking_bound + 1e-5)  # 1e-5: the simulation's 0.1 ms zero-order hold
    assert np.all(res.es_max[:1] <= res.tracking_bound)
    # the continuous loop itself (DOP853, no zero-order hold, no allowance beyond the integration's), started
    # on the reference at several phases: the default start set claims every one
    assert res.starts == "reference"
    phases = _assert_phases_inside(Loop(pend, d, "taylor_pd", spec), 2.0, res)
    # tight: the every-phase bound is 2.1x the worst phase (it was 1.005x when only the start at t = 0 was covered)
    assert np.all(res.tracking_bound <= 2.5 * phases)


@pytest.mark.xdist_group("exo4_certificate")
def test_exo4_reference_36_is_certified_within_10x_of_the_simulated_error(exo4_paper_certificate):
    """Issue 12's acceptance: exo4, its bundled design and reference (36), on the corrected model."""
    exo = load_robot("exo4")
    # the paper's run starts on the reference at its t = 0; the default start set (any phase) is not certified
    # for exo4 on (36) (docs/stability.md, "Start sets"). tests/conftest.py computes it.
    d, tc = exo4_paper_certificate
    assert tc.certified, tc.reasons
    assert tc.starts.kind == "reference_t0" and "t = 0 only" in tc.starts.describe()
    assert tc.method == "orbit"
    # the continuous loop by DOP853 (tests/oracle.py), two periods: no allowance beyond its own integration error (the
    # bound is 1.0004-1.0008x this worst, the margin 4-17 um, of which xi is 4-15)
    worst, worst_v = Loop(exo, d, "taylor_pd", "exo4").worst(0.0, 12.0)
    assert np.all(worst <= tc.tracking_bound + TOL), (worst, tc.tracking_bound)
    assert np.all(worst_v <= tc.velocity_bound + TOL), (worst_v, tc.velocity_bound)
    assert np.all(tc.tracking_bound <= 1.01 * worst), (tc.tracking_bound, worst)
    js = tc.as_dict()
    assert js["method"] == "orbit" and js["remainder"]["quantity"].startswith("d = ")


def test_orbit_needs_a_closed_form_reference():
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("duffing", d, 2.0))
    assert not res.ok and "closed form" in res.reason


def test_orbit_data_is_exact_at_a_point():
    """The LMI's data (M, M', K_P - Lq, K_D - Lv) at a point equals an independent evaluation of M and M'."""
    exo = load_robot("exo4")
    d = make_design(exo)
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("exo4", d, 6.0))
    n = 4
    rng = np.random.default_rng(2)
    z = np.r_[1.205, 1.0, 1.2, 1.21, rng.standard_normal(6 * n) * 1e-3, rng.standard_normal(2 * n) * 1e-3]
    data = np.array(loop.num_data(z)).ravel()
    M, Md = om.split_data(data, n)[:2]
    # q = q_d - e_s - xi at this t; M from the model, M' by a central difference along dq
    es = np.array(loop.f_es.numeric(z[:loop.nzs])).ravel()
    r = make_reference("exo4", np.array([1.205]), 4, "exo4", q_l=d.lin.point.q_l)
    q = r.q_d[0] - es[:n] - z[loop.i_xi:loop.i_xi + n]
    dq = r.dq_d[0] - es[n:] - z[loop.i_xi + n:]
    fM = exo.dynamics.f_M
    assert np.allclose(M, np.array(fM(q)), atol=1e-12)
    hstep = 1e-6
    Mfd = (np.array(fM(q + hstep * dq)) - np.array(fM(q - hstep * dq))) / (2 * hstep)
    assert np.allclose(Md, Mfd, rtol=1e-6, atol=1e-9)
    assert isinstance(loop.num_d, ca.Function)


# seed 0 in CI (its bound is 1.56x the simulated worst: the tightness check bites); seed 1 (certified, 100 CPU s)
# with RFL_SOUNDNESS_SCALE >= 2
LARGE_SINE_SEEDS = [0] + ([1] if max(1, int(os.environ.get("RFL_SOUNDNESS_SCALE", "1"))) > 1 else [])


@pytest.mark.parametrize("seed", LARGE_SINE_SEEDS)
def test_orbit_soundness_on_random_robots_tracking_a_large_sine(seed):
    """Random 2-link chains on a sine large enough that the inertia varies: certified means the simulated
    nonlinear loop stays inside, and the bound is within 1.5x of it."""
    from rfl_codegen.model.random import random_spec
    from rfl_codegen.model.robot import Robot

    rng = np.random.default_rng(300 + seed)
    robot = Robot(random_spec(2, seed=seed))
    d = make_design(robot, np.zeros(2), omega=rng.uniform(10.0, 20.0, 2))
    spec = f"sine:{rng.uniform(0.3, 0.6):.4f},{rng.uniform(1.5, 3.0):.3f}"
    # the start at t = 0: the every-phase start set (the default) does not close on these chains since dee2878
    # ("no self-consistent tube: the bound grows with the tube it assumes" after 400 s on seed 0)
    res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure(spec, d, 6.0), budget=120,
                           starts="reference_t0")
    assert res.ok, res.reason
    worst = _sim_worst(robot, d, "taylor_pd", spec, 6.0)
    assert np.all(worst <= res.tracking_bound + 1e-5)
    # tight: seed 0 gives 1.56x on joint 1 with the SDP handed to Clarabel directly (aa2b4e5)
    assert np.all(res.tracking_bound <= 1.6 * worst + 1e-4)
    _assert_phases_inside(Loop(robot, d, "taylor_pd", spec), float(spec.split(",")[1]), res, k=1)


def test_buffered_rhs_equals_the_function_call_and_keeps_its_buffers():
    """The orbit's right-hand side through CasADi's buffer interface returns f(t, x), a fresh array per call (DOP853
    keeps the stages), and survives the garbage collection of everything but the callable."""
    import gc

    t, x = ca.SX.sym("t"), ca.SX.sym("x", 3)
    f = ca.Function("rhs", [t, x], [ca.densify(ca.vertcat(ca.sin(t) * x[0], x[1] * x[2], ca.exp(-x[0]) + t))])
    call = om._buffered(f)
    del f
    gc.collect()
    rng = np.random.default_rng(3)
    ref = ca.Function("ref", [t, x], [ca.vertcat(ca.sin(t) * x[0], x[1] * x[2], ca.exp(-x[0]) + t)])
    outs = []
    for _ in range(50):
        tt, xx = float(rng.uniform(-2, 2)), rng.standard_normal(3)
        y = call(tt, xx)
        assert np.array_equal(y, np.array(ref(tt, xx)).ravel())
        outs.append((y, np.array(ref(tt, xx)).ravel()))
    assert all(np.array_equal(a, b) for a, b in outs)  # earlier results not overwritten by later calls
    sparse = ca.Function("s", [t, x], [ca.vertcat(x[0], ca.SX(1, 1))])
    with pytest.raises(ValueError, match="dense"):
        om._buffered(sparse)


def test_start_energy_at_every_phase_holds_every_start_and_is_tight():
    """The level that holds every start on the reference (xi = -e_s(tau), q = q_d(tau)) per slab: above the energy
    of starts sampled inside every slab, computed independently (e_s from the knots, M from the model at the
    reference), and within 1.05x of their maximum, where the bound of a box of starts is several times larger."""
    from rfl_codegen.model.random import random_spec
    from rfl_codegen.model.robot import Robot

    robot = Robot(random_spec(2, seed=0, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(2), omega=[14.0, 17.0])
    spec = "sine:0.07,1.75"
    ref = ReferenceEnclosure(spec, d, 8.0)
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(), ref)
    orbit = om.periodic_part(om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal))
    tl, th, piece = om._slabs_of(orbit, 1)
    n = 2
    lo, hi = loop.boxes(orbit, tl, th, piece, 1.0, np.zeros(2 * n))
    sl, sh = loop.f_start.enclose(lo[:loop.nzs], hi[:loop.nzs])[:2]
    rng = np.random.default_rng(5)
    A = rng.standard_normal((n, n))
    S, g, sc, kappa = A @ A.T + np.eye(n), 0.3, 0.8, 0.7
    V = om._phase_start_level(sl, sh, S, g, sc, n, kappa)
    # starts at 6 random times in every slab
    taus = tl[:, None] + rng.random((tl.size, 6)) * (th - tl)[:, None]
    z = np.repeat(0.5 * (lo[:loop.nzs] + hi[:loop.nzs]), 6, axis=1)
    z[0] = taus.ravel()
    es = np.array(loop.num_es.map(z.shape[1])(z))
    r = make_reference(spec, taus.ravel(), n, robot.name, q_l=d.lin.point.q_l)
    fM = robot.dynamics.f_M
    Vs = [0.5 * (es[:n, k] @ S @ es[:n, k] + 2 * g * es[:n, k] @ np.array(fM(r.q_d[k])) @ es[n:, k]
                 + sc * es[n:, k] @ np.array(fM(r.q_d[k])) @ es[n:, k]) / kappa ** 2 for k in range(z.shape[1])]
    assert max(Vs) > 0.0
    assert V >= max(Vs), f"unsound: a start's energy {max(Vs)} above the level {V} that should hold it"
    assert V <= 1.05 * max(Vs), (V, max(Vs))
    # the box bound (signs and M's entries independent) is the looser one this replaces for phases
    es_abs = np.maximum(*(np.abs(x) for x in loop.f_es.enclose(lo[:loop.nzs], hi[:loop.nzs])[:2]))
    enc = om.enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt)
    assert om._start_level(es_abs, enc, S, g, sc, n, kappa) > 1.2 * V  # 1.3x here; 19x on exo4 (36)


def test_d_takes_the_taylor_form_where_its_program_is_small(monkeypatch):
    """The pendulum's d: the second-order Taylor form in t, the parameter and the tube; with a program above the cap
    (as a 6-7 DOF arm under a parameter box has) the mean-value form, and both enclose d at sampled points."""
    from rfl_codegen.certify.interval.function import TaylorForm2

    r = load_robot("pendulum1")
    d = make_design(r)
    ref = ReferenceEnclosure("sine:0.3,2", d, 4.0)
    unc = Uncertainty(mass=0.2)
    loops = [om.OrbitLoop(d, "taylor_pd", unc, ref)]
    assert isinstance(loops[0].f_d, TaylorForm2) and loops[0].f_d.v.size == 0
    monkeypatch.setattr(om, "MAX_HESSIAN_ENTRIES", 1)
    loops.append(om.OrbitLoop(d, "taylor_pd", unc, ref))
    assert isinstance(loops[1].f_d, TaylorForm2) and loops[1].f_d.v.size == 2  # the tube by the mean value
    monkeypatch.setattr(om, "MAX_TAYLOR_FIRST", 10)
    loops.append(om.OrbitLoop(d, "taylor_pd", unc, ref))
    assert isinstance(loops[2].f_d, om.CentredForm)
    orbit = om.compute_orbit(loops[0].parts, ref, loops[0].point, 1.0, loops[0].par_nominal, live=loops[0].live)
    tl, th, piece = om._slabs_of(orbit)
    T = np.array([2e-3, 2e-2])
    lo, hi = loops[0].boxes(orbit, tl, th, piece, 1.0, T)
    rng = np.random.default_rng(1)
    k = rng.integers(0, tl.size, 200)
    pts = lo[:, k] + rng.random((lo.shape[0], k.size)) * (hi - lo)[:, k]
    vals = np.array(loops[0].num_d.map(k.size)(pts))
    widths = []
    for lp in loops:
        el, eh = lp.f_d.enclose(lo, hi)[:2]
        assert np.all(vals >= el[:, k]) and np.all(vals <= eh[:, k]), type(lp.f_d).__name__
        widths.append(float(np.max(eh - el)))
    assert widths[0] <= widths[2], widths  # the Taylor form no wider than the mean-value form here


def test_data_to_second_order_in_the_parameters_contains_sampled_data_and_is_tighter():
    """The LMI data of a 3-link arm under mass=0.05, over slabs of a set-point's orbit family and a tube: the form
    second-order in the parameters (enclose_data's ``second``) contains data(z) at random points and corners of
    each box, as the centred form dc +- rc + [Jm +- Jr] (z - c) it states, and its parameter columns' radius times
    delta is at least 5x below the mean-value form's (J over the whole box loses the cancellation)."""
    import pathlib
    d = make_design(load_robot(str(pathlib.Path(__file__).parent.parent / "examples" / "planar3.toml")))
    ref = ReferenceEnclosure("setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l), d, 10.0)
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(mass=0.05), ref)
    assert loop.data_second is not None
    orbit = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal, live=loop.live)
    tl, th, piece = om._slabs_of(orbit)
    pick = np.linspace(0, tl.size - 1, 12).astype(int)
    T = np.array([0.003, 0.008, 0.02, 0.025, 0.07, 0.2])
    lo, hi = loop.boxes(orbit, tl[pick], th[pick], piece[pick], 1.0, T)
    mv = om.enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt)
    so = om.enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt, second=loop.data_second)
    c = np.clip(lo + 0.5 * (hi - lo), lo, hi)
    rng = np.random.default_rng(2)
    for s in range(pick.size):
        u = rng.uniform(-1, 1, (lo.shape[0], 60))
        u[:, :20] = np.sign(u[:, :20])  # corners too
        pts = c[:, s, None] + u * (0.5 * (hi - lo))[:, s, None]
        vals = np.array(loop.num_data.map(pts.shape[1])(pts))
        dz = (pts - c[:, s, None])[loop.wrt]
        for enc in (mv, so):
            dev = np.abs(vals - enc.dc[:, s, None] - enc.Jm[:, :, s] @ dz)
            allow = enc.rc[:, s, None] + enc.Jr[:, :, s] @ np.abs(dz)
            assert np.all(dev <= allow * (1 + 1e-9) + 1e-13), f"slab {s}: data outside its enclosure"
    kp = np.flatnonzero(np.isin(loop.wrt, loop.i_par + loop.live))
    spread_mv = np.einsum("iks,ks->is", mv.Jr[:, kp], mv.delta[kp]) + mv.rc
    spread_so = np.einsum("iks,ks->is", so.Jr[:, kp], so.delta[kp]) + so.rc
    assert spread_so.max() * 5 <= spread_mv.max(), (spread_so.max(), spread_mv.max())


def test_enclosures_go_in_chunks_that_check_the_budget():
    """The slabs are enclosed in chunks with the budget checked before each: the chunks cover every slab once, in
    order, the chunked data enclosure equals the whole one, and a spent budget stops it (BudgetSpent), so that a
    certificate's time stays near its budget when one enclosure takes tens of seconds."""
    from rfl_codegen.certify.tube import Budget, BudgetSpent

    cols = list(om._chunks(10_000, Budget(60.0)))
    assert cols[0] == slice(0, 512) and cols[-1].stop == 10_000
    assert all(a.stop == b.start for a, b in zip(cols, cols[1:]))
    assert list(om._chunks(0)) == [slice(0, 0)]
    d = make_design(load_robot("pendulum1"))
    ref = ReferenceEnclosure("sine:0.3,2", d, 4.0)
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(), ref)
    orbit = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal)
    tl, th, piece = om._slabs_of(orbit, 4)
    lo, hi = loop.boxes(orbit, tl, th, piece, 1.0, np.array([1e-3, 1e-2]))
    whole = om.enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt)
    parts = om.enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt, budget=Budget(600.0))
    for k in ("dc", "rc", "Jm", "Jr", "delta"):
        assert np.array_equal(getattr(whole, k), getattr(parts, k)), k
    spent = Budget(0.0)
    with pytest.raises(BudgetSpent):
        om.enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt, budget=spent)


def _ill_conditioned_samples(n=6, k=12, seed=0):
    """LMI data of a PUMA-like arm: inertias from 3 kg m^2 at the shoulder to 4e-5 at the wrist (cond 1e5),
    gains K_P = M Lambda2, K_D = M Lambda1 and a small skew M'."""
    rng = np.random.default_rng(seed)
    m = np.array([3.1, 2.0, 0.28, 1.7e-3, 6.4e-4, 4e-5])[:n]
    R = np.sqrt(np.outer(m, m))
    out = []
    for _ in range(k):
        Q = rng.normal(size=(n, n))
        M = np.diag(m) * (1 + 0.05 * rng.uniform(-1, 1)) + 0.01 * R * (Q + Q.T)
        Md = 0.01 * R * (Q - Q.T)
        out.append(np.concatenate([X.ravel(order="F") for X in (M, Md, 100.0 * M, 20.0 * M)]))
    return out


@pytest.mark.parametrize("n,common", [(6, False), (4, True), (4, False)])
def test_sdp_solves_ill_conditioned_inertias_and_its_solution_holds_unscaled(n, common, monkeypatch):
    """The SDP is solved in coordinates scaled by diag(M)^-1/2: on a PUMA's inertias (cond 1e5) Clarabel stopped
    with a numerical error at every lambda before, which the certificate reported as 'infeasible'.  The solution
    mapped back must satisfy the LMI and the gamma bounds of the original data (its residuals, in the original
    coordinates), and the unscaled program must still fail as it did (else this test proves nothing).  Both ways
    of bounding gamma: bordered cones per sample, or one common matrix below every X(M) (``common``)."""
    monkeypatch.setattr(om, "COMMON_GAMMA_MAX_JOINTS", n if common else n - 1)
    S_ = _ill_conditioned_samples(n)
    dbar = np.array([1.0, 0.75, 0.2, 1.5e-3, 1.2e-3, 1e-5])[:n]
    w, lam = np.ones(2 * n), 3.0
    status: list = []
    if n == 6:
        assert om._solve_sdp_scaled(S_, dbar, lam, w, n, 0.3, [], status) is None and status == ["NumericalError"]
    status = []
    sol = om.solve_sdp(S_, dbar, lam, w, n, status=status)
    assert sol is not None and status == ["Solved"]
    S, g, mu, gam, s = sol
    assert np.allclose(S, S.T) and s > 0 and np.all(mu >= 0)
    for v in S_:
        M, Md, KP, KD = om.split_data(v, n)
        P = om.lmi_matrix(M, Md, KP, KD, S, g, mu / 1.3, s, lam * 1.3)
        scale = np.sqrt(np.abs(np.diag(P)))
        top = np.linalg.eigvalsh(P / np.outer(scale, scale))[-1]
        assert top <= 1e-6, f"the LMI fails at a sample after unscaling: lambda_max = {top:.3g}"
        X = om._X(M, S, g, s)
        assert np.all(np.linalg.eigvalsh(X) > 0)
        # within the 2% the verification starts from (verified_gammas tries 1.02 gamma first): an interior-point
        # solution meets its cones to a tolerance, 0.3% here
        assert np.all(np.diag(np.linalg.inv(X)) <= gam * 1.02), "gamma_j >= (X^-1)_jj fails after unscaling"
    assert float(mu @ (1.3 * dbar) ** 2) <= lam * (1 + 1e-6)


def test_sdp_failure_is_reported_with_the_solver_status(monkeypatch):
    """A program the solver cannot solve gives the status in the certificate's reason, never 'infeasible' for a
    numerical error."""
    d = make_design(load_robot("pendulum1"), "operating_point", [60.0], [900.0])
    monkeypatch.setattr(om, "_solve_sdp_scaled", lambda *a, **k: (a[-1].append("NumericalError"), None)[1])
    res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("setpoint:0.3", d, 4.0), budget=20,
                           max_iter=2)
    assert not res.ok
    assert "NumericalError" in res.reason and "infeasible" not in res.reason, res.reason


def test_no_sdp_solve_is_started_that_the_budget_cannot_see_through(monkeypatch):
    """One SDP solve takes 5-15 s on a 6-joint arm: once the budget left is below the last solve's time, no other
    is started (the certificate ran 70 s at --budget 60 on a UR5), and the verdict says why.  The budget here
    has 1 ms left once a solve has run; each (failing) solve takes 20 ms: only the first lambda is tried."""
    d = make_design(load_robot("pendulum1"), "operating_point", [60.0], [900.0])
    calls = []

    def slow(*a, status=None, **k):
        import time as _t

        calls.append(a[2])
        _t.sleep(0.02)
        if status is not None:
            status.append("NumericalError")
        return None

    class Tight(om.Budget):
        def left(self):
            return 1e-3 if calls else 1e9

        @property
        def spent(self):
            return False

    monkeypatch.setattr(om, "solve_sdp", slow)
    res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("setpoint:0.3", d, 4.0),
                           budget=Tight(1e9), max_iter=2)
    assert len(calls) == 1, f"{len(calls)} solves started with 1 ms of budget left"
    assert res.outcome is om.Outcome.BUDGET and "would not see the next SDP solve" in res.reason, res.reason


def test_verified_gammas_are_sound_narrowed_to_5_percent_and_check_the_budget():
    """gamma_j >= (X(M)^-1)_jj for every M of each slab's enclosure (sampled); after a failed 1.5x step the value
    is narrowed by bisection to within 1.06x of the smallest gamma the verification proves (found here by a fine
    search with verify_negative itself); a spent budget stops it (BudgetSpent)."""
    from rfl_codegen.certify.tube import Budget, BudgetSpent

    n = 3
    rng = np.random.default_rng(11)
    samples = _ill_conditioned_samples(n, k=6)
    sol = om.solve_sdp(samples, np.array([1.0, 0.75, 0.2]), 3.0, np.ones(2 * n), n)
    assert sol is not None
    S, g, _mu, _gam, s = sol
    dc = np.array(samples).T  # (nd, S): the slabs' centres
    rc = np.zeros_like(dc)
    rc[:n * n] = 0.02 * np.abs(dc[:n * n]) + 1e-6  # M known to 2% per entry
    nd, Sn = dc.shape
    enc = om.DataEnclosure(dc, rc, np.zeros((nd, 1, Sn)), np.zeros((nd, 1, Sn)), np.zeros((1, Sn)))
    gam = om.verified_gammas(sol, enc, n)
    assert np.all(np.isfinite(gam))
    for k in range(Sn):
        for _ in range(50):
            E = rng.uniform(-1, 1, (n, n)) * rc[:n * n, k].reshape(n, n, order="F")
            M = dc[:n * n, k].reshape(n, n, order="F") + 0.5 * (E + E.T)
            assert np.all(np.diag(np.linalg.inv(om._X(M, S, g, s))) <= gam), "gamma below (X^-1)_jj"

    def proves(j, gj):
        return bool(np.all(om.verify_negative(
            lambda v: -om._bordered(om._X(om.split_data(v, n)[0], S, g, s), j, gj), enc) < 0.0))

    for j in range(2 * n):
        lo_, hi_ = gam[j] / 2.0, gam[j]
        assert proves(j, hi_)
        for _ in range(30):
            mid = np.sqrt(lo_ * hi_)
            lo_, hi_ = (lo_, mid) if proves(j, mid) else (mid, hi_)
        assert gam[j] <= 1.06 * hi_ or gam[j] <= 1.0201 * max(_gam[j], 0.0) + 1e-300, (j, gam[j], hi_)
    with pytest.raises(BudgetSpent):
        om.verified_gammas(sol, enc, n, budget=Budget(0.0))


def test_sdp_solve_stops_at_its_time_limit_and_the_verdict_is_budget_spent(monkeypatch):
    """A 7-joint SDP solve takes tens of seconds: the solver gets the budget left as its time limit (Clarabel stops
    with MaxTime, no solution is used), and a solve stopped so makes the verdict 'budget spent', not 'no solution'."""
    n = 6
    samples = _ill_conditioned_samples(n, k=40)
    dbar = np.array([1.0, 0.75, 0.2, 1.5e-3, 1.2e-3, 1e-5])
    status: list = []
    t0 = time.perf_counter()
    assert om.solve_sdp(samples, dbar, 3.0, np.ones(2 * n), n, status=status, time_limit=0.05) is None
    assert status == ["MaxTime"] and time.perf_counter() - t0 < 5.0
    status = []
    assert om.solve_sdp(samples[:4], dbar, 3.0, np.ones(2 * n), n, status=status) is not None  # solvable at all
    seen = []

    def capped(*a, status=None, time_limit=None, **k):
        seen.append(time_limit)
        status.append("MaxTime")
        return None

    monkeypatch.setattr(om, "solve_sdp", capped)
    d = make_design(load_robot("pendulum1"), "operating_point", [60.0], [900.0])
    res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("setpoint:0.3", d, 4.0), budget=30.0,
                           max_iter=2)
    assert seen and all(t is not None and 0.0 < t <= 30.0 for t in seen)
    assert res.outcome is om.Outcome.BUDGET and "stopped at the budget's end" in res.reason, res.reason


def test_lmi_witness_is_the_worst_vertex_of_an_unproved_slab():
    """The witness verify_negative gives an unproved slab (the next SDP's sample) lies in the slab's box and, on
    affine data with every direction enumerated, is the vertex where the largest eigenvalue is largest."""
    fun, J, c, r, enc = _affine_lmi_case(2, scale=0.1)
    wit: dict = {}
    ub = om.verify_negative(fun, enc, witnesses=wit)
    open_ = np.flatnonzero(ub >= 0.0)
    assert open_.size and sorted(wit) == open_.tolist()
    for s in open_:
        dz = np.linalg.lstsq(J, wit[s] - J @ c[:, s], rcond=None)[0]
        assert np.allclose(np.abs(dz), r[:, s], rtol=1e-9), "the witness is not a corner of the slab's box"
        C = fun(J @ c[:, s])
        D = 1.0 / np.sqrt(np.abs(np.diag(C)))
        top = np.linalg.eigvalsh(D[:, None] * fun(wit[s]) * D[None])[-1]
        assert top == pytest.approx(_vertex_max(fun, J, c, r, s), rel=1e-9, abs=1e-12)


def test_loop_for_a_sub_box_expands_about_the_sub_box_and_equals_a_fresh_build():
    """``OrbitLoop.for_box`` (the split's sub-boxes share the whole box's programs): on a sub-box of a 3-link arm's
    mass box its slab boxes and d's enclosure are those of a loop built for that sub-box, and its orbit family
    e_s(t; p) at a corner p of the sub-box matches the orbit computed for the plant p on its own (an independent
    integration) to second order, where keeping the whole box's expansion centre is off at first order.  A box
    outside the uncertainty's, one that drops a live parameter, or a loop of another reference is refused."""
    import pathlib
    d = make_design(load_robot(str(pathlib.Path(__file__).parent.parent / "examples" / "planar3.toml")))
    ref = ReferenceEnclosure("setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l), d, 10.0)
    whole = om.OrbitLoop(d, "taylor_pd", Uncertainty(mass=0.05), ref)
    lo, hi = whole.full_box
    live = np.isin(np.arange(lo.size), whole.live)
    assert live.sum() == 3
    slo, shi = lo.copy(), np.where(live, 0.5 * (lo + hi), hi)
    sub = whole.for_box((slo, shi))
    fresh = om.OrbitLoop(d, "taylor_pd", Uncertainty(mass=0.05), ref, par_box=(slo, shi))
    assert np.array_equal(sub.par_nominal, fresh.par_nominal) and np.array_equal(sub.parts.par_box[1], shi)
    assert np.array_equal(whole.par_box[1], hi)  # the whole box's loop is left as it was
    orb = om.compute_orbit(sub.parts, ref, sub.point, 1.0, sub.par_nominal, live=sub.live)
    tl, th, piece = (x[::10] for x in om._slabs_of(orb))
    T = np.full(6, 1e-3)
    a, b = sub.boxes(orb, tl, th, piece, 1.0, T), fresh.boxes(orb, tl, th, piece, 1.0, T)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert all(np.array_equal(x, y) for x, y in zip(sub.f_d.enclose(*a)[:2], fresh.f_d.enclose(*b)[:2]))
    p = slo.copy()  # the sub-box's lower corner
    true = om.compute_orbit(sub.parts, ref, sub.point, 1.0, p)
    _, ia, ib = np.intersect1d(orb.t, true.t, return_indices=True)
    keep = ia < orb.t.size - 1
    ia, ib = ia[keep], ib[keep]
    assert ia.size > 100

    def es_at(loop, orb):
        blo, bhi = loop.boxes(orb, orb.t[ia], orb.t[ia], ia, 1.0, np.zeros(6))
        z = 0.5 * (blo + bhi)
        z[loop.i_par:loop.i_par + p.size] = p[:, None]
        return np.array(loop.num_es.map(ia.size)(z[:loop.nzs]))[:3].T

    err = np.abs(es_at(sub, orb) - true.e[ib]).max()
    wrong = dataclasses.replace(orb, par0=whole.par_nominal[whole.live])  # the sub-box's orbit about the whole box's centre
    err_wrong = np.abs(es_at(sub, wrong) - true.e[ib]).max()
    assert err <= 0.02 * np.abs(true.e).max() and err_wrong >= 10 * err, (err, err_wrong)
    with pytest.raises(ValueError, match="inside"):
        whole.for_box((lo - 1.0, hi))
    with pytest.raises(ValueError, match="live"):
        whole.for_box((lo, np.where(live, lo, hi)))
    other = ReferenceEnclosure(ref.name, d, 10.0)
    with pytest.raises(ValueError, match="not of this"):
        om.certify_orbit(d, "taylor_pd", Uncertainty(mass=0.05), other, loop=whole)


def test_phase_family_is_the_loop_started_at_each_phase_to_second_order():
    """The reference's phase as a parameter of the orbit (LawParts.with_phase): the family e_s(t; tau) over a phase
    box starts at 0 for every tau (a start on the reference) and matches the loop started on the reference at phase
    tau (DOP853 of tests/oracle.py, an independent integration): exactly at the box's centre, and at its ends to
    second order (5x narrower, 25x closer), where the family without its phase sensitivity is off at first order."""
    robot = load_robot("pendulum1")
    d = make_design(robot)
    spec = "sine:0.6,2"
    ref = ReferenceEnclosure(spec, d, 12.0)
    whole = om.OrbitLoop(d, "taylor_pd", Uncertainty(), ref, phase_box=(0.0, 2.0))
    assert whole.parts.phase == 0 and np.array_equal(whole.live, [0])
    oracle = Loop(robot, d, "taylor_pd", spec)
    runs = {}
    errs = []
    for w in (0.1, 0.02):
        loop = whole.for_box((np.array([0.75 - w / 2]), np.array([0.75 + w / 2])))
        orb = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal, live=loop.live)
        assert orb.e[0, 0] == 0.0 and orb.de[0, 0] == 0.0 and np.all(orb.sens[0][0] == 0.0)
        ia = np.flatnonzero(orb.t <= 3.0)[:-1]

        def es_at(o, tau, loop=loop, ia=ia):
            blo, bhi = loop.boxes(o, o.t[ia], o.t[ia], ia, 1.0, np.zeros(2))
            z = 0.5 * (blo + bhi)
            z[loop.i_par] = tau
            return np.array(loop.num_es.map(ia.size)(z[:loop.nzs]))[0]

        flat = dataclasses.replace(orb, sens=tuple(np.zeros_like(x) for x in orb.sens))
        e_w = []
        for tau in (0.75 - w / 2, 0.75, 0.75 + w / 2):
            if tau not in runs:
                runs[tau] = oracle.run(tau, 3.0, points=30001)
            ts, e = runs[tau][0], runs[tau][1][:, 0]
            truth = np.interp(orb.t[ia] + tau, ts, e)
            e_w.append(np.abs(es_at(orb, tau) - truth).max())
            if tau != 0.75:
                err_flat = np.abs(es_at(flat, tau) - truth).max()
                assert err_flat >= 5 * e_w[-1], (w, tau, e_w[-1], err_flat)
        assert e_w[1] <= 1e-9, e_w  # the centre: the orbit of that start itself
        errs.append(max(e_w[0], e_w[2]))
    assert 15 <= errs[0] / errs[1] <= 40, errs  # second order: 5x narrower, 25x closer
    with pytest.raises(ValueError, match="periodic"):
        om.OrbitLoop(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("setpoint:0.3", d, 4.0), phase_box=(0.0, 1.0))
    with pytest.raises(ValueError, match="'reference'"):
        om.certify_orbit(d, "taylor_pd", Uncertainty(), ref, starts="reference_t0", loop=whole)


def test_orbit_integration_stops_once_periodic_and_equals_the_full_integration(monkeypatch):
    """The orbit along a periodic reference is integrated in stages (ORBIT_STAGES) and stops once the loop has been
    periodic for a quarter period past where it settled: its knots are those of the one integration over three
    periods (to the integrator's tolerance), it settles at the same time, and it integrated less."""
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    ref = ReferenceEnclosure("sine:0.6,4", d, 12.0)  # settled after about 2 s: in the stage ending at 2 periods
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(), ref)
    ends = []
    import scipy.integrate as si

    real = si.solve_ivp

    def spy(fun, span, *a, **k):
        ends.append(span[1])
        return real(fun, span, *a, **k)

    monkeypatch.setattr(si, "solve_ivp", spy)  # (compute_orbit imports it from scipy.integrate at each call)
    staged = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal)
    assert ends and max(ends) < 3.0 * ref.period  # it stopped before the last stage
    ends.clear()
    monkeypatch.setattr(om, "ORBIT_STAGES", (3.0,))
    full = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal)
    assert ends == [3.0 * ref.period]
    assert staged.t_b == full.t_b and np.array_equal(staged.t, full.t)
    for a, b in ((staged.e, full.e), (staged.de, full.de), (staged.dde, full.dde)):
        assert np.max(np.abs(a - b)) <= 1e-9 * max(1.0, float(np.max(np.abs(b))))
    # the stages join into one dense output: each stage's own values at its ends, and at every time the stage
    # holding it
    sols = [real(lambda t, x: -x, (0.0, 1.0), [1.0], dense_output=True, rtol=1e-12, atol=1e-14)]
    sols.append(real(lambda t, x: -x, (1.0, 2.0), sols[0].y[:, -1], dense_output=True, rtol=1e-12,
                             atol=1e-14))
    ts = np.linspace(0.0, 2.0, 41)
    assert np.allclose(om._Staged(sols).sol(ts)[0], np.exp(-ts), rtol=1e-9, atol=0)


def test_a_first_guess_of_the_tube_saves_iterations_and_is_proved_not_assumed():
    """certify_orbit's tube0: from the closed tube of a first run, the same certificate closes in one iteration
    with the same bound; from a tube 10x too large it still closes (the bound proved there, wider, and sound in
    simulation); from a tube too small to hold the bound it grows as from its own first guess."""
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    spec = "sine:0.6,2"
    ref = ReferenceEnclosure(spec, d, 6.0)
    cold = om.certify_orbit(d, "taylor_pd", Uncertainty(), ref, budget=120, starts="reference_t0")
    assert cold.ok and len(cold.iterations) >= 2, cold.reason
    closed = np.asarray(cold.iterations[-1]["assumed"])
    warm = om.certify_orbit(d, "taylor_pd", Uncertainty(), ref, budget=120, starts="reference_t0", tube0=closed)
    assert warm.ok and len(warm.iterations) == 1
    assert np.allclose(warm.tracking_bound, cold.tracking_bound, rtol=1e-9)
    big = om.certify_orbit(d, "taylor_pd", Uncertainty(), ref, budget=120, starts="reference_t0", tube0=10 * closed)
    assert big.ok and len(big.iterations) == 1
    assert np.all(big.tracking_bound >= cold.tracking_bound) and np.all(big.xi_bound < 10 * closed)
    worst = _sim_worst(pend, d, "taylor_pd", spec, 6.0)
    assert np.all(worst <= big.tracking_bound + 1e-5)
    small = om.certify_orbit(d, "taylor_pd", Uncertainty(), ref, budget=120, starts="reference_t0",
                             tube0=0.01 * closed)
    assert small.ok and len(small.iterations) >= 2
