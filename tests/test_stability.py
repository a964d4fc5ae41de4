"""Section-4 certificates: cross-checked against python-control and scipy, and against simulation."""

import warnings

import control as ct
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg as sla

from rfl_codegen import DesignError, load_robot
from rfl_codegen.control.gains import GainWarning, design_gains
from rfl_codegen.control.linearize import linearize
from rfl_codegen.control.stability import (
    certify,
    finite_gramian,
    max_riccati_scale,
    solve_riccati,
)
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot


def designs():
    out = []
    p = load_robot("pendulum1")
    out.append(("pendulum1", design_gains(linearize(p, "operating_point"), 20, 100)))
    e = load_robot("exo4")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)
        out.append(("exo4", design_gains(linearize(e, "operating_point"), [120, 80, 60, 80], [3600, 1600, 900, 1600])))
        r = Robot(random_spec(3, 7, friction=True))
        out.append(("random3", design_gains(linearize(r, [0.3, -0.2, 0.5]), omega=[4.0, 6.0, 8.0])))
    return out


DESIGNS = designs()
IDS = [d[0] for d in DESIGNS]


@pytest.fixture(params=DESIGNS, ids=IDS)
def cert(request):
    return certify(request.param[1], xi_bar=0.3)


def test_ranks_match_python_control(cert):
    assert cert.ctrb_rank == np.linalg.matrix_rank(ct.ctrb(cert.A_2, cert.B_2)) == 2 * cert.n
    assert cert.obsv_rank == np.linalg.matrix_rank(ct.obsv(cert.A_K, cert.C)) == 2 * cert.n
    assert np.allclose(cert.ctrb, ct.ctrb(cert.A_2, cert.B_2))
    assert np.allclose(cert.obsv, ct.obsv(cert.A_K, cert.C))


def test_finite_gramians_match_quadrature(cert):
    T = cert.T
    for A, Q, W in ((cert.A_2, cert.B_2 @ cert.B_2.T, cert.Wc_T), (cert.A_K.T, cert.C.T @ cert.C, cert.Wo_T)):
        ref = scipy.integrate.quad_vec(lambda s, A=A, Q=Q: sla.expm(A * s) @ Q @ sla.expm(A.T * s), 0, T, epsabs=1e-13)[0]
        assert np.allclose(W, ref, rtol=1e-8, atol=1e-12)
        assert np.allclose(W, W.T) and np.linalg.eigvalsh(W)[0] > 0  # nonsingular: controllable / observable


def test_infinite_gramians_and_lyapunov(cert):
    sys_o = ct.ss(cert.A_K, np.eye(2 * cert.n), cert.C, 0)
    assert np.allclose(cert.Wo_inf, ct.gram(sys_o, "o"), rtol=1e-8)
    if cert.Wc_inf is not None:
        assert np.allclose(cert.Wc_inf, ct.gram(ct.ss(cert.A_2, cert.B_2, np.eye(2 * cert.n), 0), "c"), rtol=1e-7)
    else:
        assert np.max(cert.eig_A2.real) >= 0
    # Lyapunov (15): residual, symmetry, definiteness and python-control
    P, Q, AK = cert.P, cert.Q, cert.A_K
    assert np.abs(AK.T @ P + P @ AK + Q).max() < 1e-9 * np.abs(P).max()
    assert np.allclose(P, P.T) and np.linalg.eigvalsh(P)[0] > 0
    assert np.allclose(P, ct.lyap(AK.T, Q), rtol=1e-8)


def test_gamma1_is_the_decay_of_V(cert, rng):
    """x'Qx >= gamma1 x'Px for all x, with equality at the minimising generalized eigenvector."""
    for _ in range(200):
        x = rng.normal(size=2 * cert.n)
        assert x @ cert.Q @ x >= cert.gamma1 * (x @ cert.P @ x) * (1 - 1e-10)
    w, v = sla.eigh(cert.Q, cert.P)
    x = v[:, 0]
    assert x @ cert.Q @ x == pytest.approx(cert.gamma1 * (x @ cert.P @ x), rel=1e-9)


def test_riccati_solution(cert):
    r = cert.riccati
    assert r.exists, r.reason
    P, Q, R, AK = r.P, r.Q, r.R, cert.A_K
    res = AK.T @ P + P @ AK + P @ R @ P + Q
    assert np.abs(res).max() < 1e-8 * max(1.0, np.abs(P).max()) and r.residual < 1e-9
    assert np.linalg.eigvalsh(P)[0] > 0
    assert np.max(np.linalg.eigvals(AK + R @ P).real) < 0  # stabilizing
    # scipy's CARE with -B R^-1 B' = +R (B = I, r = -R^-1)
    Ps = sla.solve_continuous_are(AK, np.eye(2 * cert.n), Q, -np.linalg.inv(R))
    assert np.allclose(P, Ps, rtol=1e-6, atol=1e-9)


def test_riccati_nonexistence_is_reported(cert):
    rmax = max_riccati_scale(cert.A_K, np.eye(2 * cert.n), np.eye(2 * cert.n))
    bad = solve_riccati(cert.A_K, np.eye(2 * cert.n), 1.2 * rmax * np.eye(2 * cert.n))
    assert not bad.exists and bad.P is None and "no stabilizing solution" in bad.reason
    ok = solve_riccati(cert.A_K, np.eye(2 * cert.n), 0.9 * rmax * np.eye(2 * cert.n))
    assert ok.exists


# ------------------------------------------------------------- simulation


def simulate(AK, x0, xi_fn, t_end, dt):
    """Exact ZOH discretization of x' = A_K x + xi with xi piecewise constant on dt."""
    nx = AK.shape[0]
    Phi = sla.expm(AK * dt)
    Gam = np.linalg.solve(AK, Phi - np.eye(nx))
    N = int(round(t_end / dt))
    xs = np.empty((N + 1, nx))
    xs[0] = x0
    x = x0.copy()
    for k in range(N):
        x = Phi @ x + Gam @ xi_fn(k * dt, x)
        xs[k + 1] = x
    return np.arange(N + 1) * dt, xs


def inputs(cert, xi_bar, rng):
    """Bounded ||xi|| <= xi_bar, xi = [0; -eta]: sign switching, Lyapunov worst case, L1 worst case."""
    n = cert.n
    freqs, phases = rng.uniform(0.5, 20, n), rng.uniform(0, 2 * np.pi, n)
    P = cert.riccati.P

    def switching(t, x):
        s = np.sign(np.sin(freqs * t + phases))
        return np.concatenate([np.zeros(n), -xi_bar * s / np.sqrt(n)])

    def lyap_worst(t, x):  # maximises dV/dt = ... + 2 x'P xi
        g = (P @ x)[n:]
        ng = np.linalg.norm(g)
        return np.concatenate([np.zeros(n), xi_bar * g / ng if ng > 0 else np.zeros(n)])

    return {"switching": switching, "lyapunov-worst": lyap_worst}


def test_simulated_norm_stays_inside_bounds(cert, rng):
    xi_bar = cert.xi_bar
    slow = -np.max(cert.eig_AK.real)
    t_end = min(12.0 / slow, 30.0)
    dt = min(1e-3, 0.02 / np.max(np.abs(cert.eig_AK)))
    for name, fn in inputs(cert, xi_bar, rng).items():
        x0 = rng.normal(size=2 * cert.n)
        t, xs = simulate(cert.A_K, x0, fn, t_end, dt)
        nx = np.linalg.norm(xs, axis=1)
        b23 = cert.bound23(t, np.linalg.norm(x0))
        assert np.all(nx <= b23 * (1 + 1e-9)), name
        # from rest, the observability-side ultimate bounds hold at every time
        t, xs = simulate(cert.A_K, np.zeros(2 * cert.n), fn, t_end, dt)
        peak = np.linalg.norm(xs, axis=1).max()
        assert peak <= cert.mu2_l1 * (1 + 1e-6) <= cert.mu2, name
        assert peak <= cert.mu_ultimate, name


def test_decay_rates_not_exceeded(cert, rng):
    slow = -np.max(cert.eig_AK.real)
    dt = min(1e-3, 0.02 / np.max(np.abs(cert.eig_AK)))
    zero = lambda t, x: np.zeros(2 * cert.n)  # noqa: E731
    for _ in range(3):
        x0 = rng.normal(size=2 * cert.n)
        t, xs = simulate(cert.A_K, x0, zero, min(10.0 / slow, 20.0), dt)
        nx = np.linalg.norm(xs, axis=1)
        assert np.all(nx <= cert.bound19(t, np.linalg.norm(x0)) * (1 + 1e-9))  # Theorem 1 (19)
        assert np.all(nx <= cert.bound30(t, np.linalg.norm(x0)) * (1 + 1e-9))  # valid form of (30)


def test_paper_30_and_29_do_not_hold():
    """(30) as printed has no overshoot constant, and (29) uses beta2 where beta1 is needed."""
    g = DESIGNS[0][1]  # pendulum, Lambda1 = 20, Lambda2 = 100
    c = certify(g, xi_bar=0.1, T=0.05)
    # a pure position error: the velocity grows at once, so ||x|| exceeds ||x0|| = exp(-gamma2*0) ||x0||
    t, xs = simulate(c.A_K, np.array([1.0, 0.0]), lambda t, x: np.zeros(2), 0.2, 1e-4)
    assert np.linalg.norm(xs, axis=1).max() > 1.0 + 1.0  # for any gamma2 >= 0, (30) would cap it at 1
    # (29): ||x(t+T)|| <= alpha ||x(t)||.  On exo4 with T = 0.1 s the paper's alpha is 1.37,
    # but the worst initial direction grows by sigma_max(e^{A_K T}) = 4.49 over one window
    c2 = certify(DESIGNS[1][1], xi_bar=0.1, T=0.1)
    worst = np.linalg.norm(sla.expm(c2.A_K * c2.T), 2)
    assert c2.alpha_paper < worst
    # the valid contraction V(t+T) <= rho V(t) holds for every direction
    Pm = c2.P_obs
    Phi = sla.expm(c2.A_K * c2.T)
    M = Phi.T @ Pm @ Phi
    assert np.max(sla.eigh(M, Pm, eigvals_only=True)) <= c2.rho + 1e-12


def test_mu_ball_is_not_invariant():
    """(22): V' < 0 outside radius mu, but trajectories starting on that sphere leave the ball."""
    g = DESIGNS[0][1]
    c = certify(g, xi_bar=0.3)
    P = c.riccati.P
    # on the mu-sphere, pick the point where ||x|| grows fastest with xi = 0
    th = np.linspace(0, 2 * np.pi, 721)
    X = c.mu * np.stack([np.cos(th), np.sin(th)], axis=1)
    growth = np.einsum("ij,jk,ik->i", X, c.A_K, X)
    x0 = X[np.argmax(growth)]
    assert growth.max() > 0
    t, xs = simulate(c.A_K, x0, lambda t, x: np.zeros(2), 0.5, 1e-4)
    assert np.linalg.norm(xs, axis=1).max() > c.mu * 1.01
    assert np.linalg.norm(xs, axis=1).max() <= c.mu * np.sqrt(np.linalg.cond(P))  # the valid ultimate radius


def test_certify_refuses_unstable_loop():
    e = load_robot("pendulum1")
    lin = linearize(e, "operating_point")
    with pytest.raises(DesignError, match="not Hurwitz"):
        certify(A=lin.A, B=lin.B, D=lin.D, Kp=np.array([[-10.0]]), Kd=np.array([[1.0]]))


def test_van_loan_against_lyapunov_limit():
    A = np.array([[0.0, 1.0], [-4.0, -1.0]])
    Q = np.eye(2)
    W = finite_gramian(A, Q, 60.0)
    assert np.allclose(W, sla.solve_continuous_lyapunov(A, -Q), rtol=1e-10)
