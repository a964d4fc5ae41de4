"""The sampled-data certificate's linear part (certify/sampled_linear.py) against independent computations, fast
enough for mutmut to run once per mutant: the ZOH against expm of the augmented matrix, the sensor chain's
matrices against stepping sensor_function itself, the discrete loop against a hand-built simulation (the plant's
ZOH, the chain and the command stepped sample by sample), the l1 gains against long direct sums of the impulse
response (and after one block, the Lyapunov tail alone), the chain's error on the reference against the chain run
on a slow sine, the start-up offset against the chain run from simulate's initial state and from the ramp's
steady state, and the decay envelope against ||Phi^k|| over many k.

A first version left alive (mutmut, 89.2% killed): the l1 tail's norm of c in P^-1 without its margin (or doubled,
or at least 1), a stopping rule on the whole matrix's largest entry or that stops late, steps not counted, the
rounding margins of the reference's error dropped, a 0 / dq_sup for a joint at rest (nan), the decay's overshoot
sqrt(max * min) of P's eigenvalues, a default delay of 1 and a default decay fraction of 1.9, and the refusals'
messages; the exact checks below (the tail recomputed with a Cholesky factor of P, the stopping rule, rationals
for the lags, P from a Kronecker solve) kill them (93.6%; the 53 left are equivalent but for the message of
start_offset_gain's refusal, which takes 200 000 steps (3 s) to reach)."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

import rfl_codegen.certify.sampled_linear as SL
from rfl_codegen.errors import DesignError
from rfl_codegen.sim.sensors import PRESETS, SensorConfig, initial_sensor_state, sensor_function

# every branch of the chain: encoder + both low-passes, derivative + low-pass, derivative alone, position low-pass
# with the derivative, a derivative filter with a Ts > 2 (its alpha negative), and none
CONFIGS = {
    "pendulum": PRESETS["pendulum"],
    "exo4": PRESETS["exo4"],
    "deriv-only": SensorConfig(velocity="derivative", derivative_highpass=200.0),
    "poslp-deriv": SensorConfig(encoder_counts=4096, position_lowpass=80.0, velocity="derivative",
                                derivative_highpass=250.0, velocity_lowpass=400.0),
    "vel-lp-only": SensorConfig(velocity_lowpass=120.0),
    "ideal": PRESETS["ideal"],
}


def _step_chain(f, q, dq, s):
    qm, vm, sn = f(q, dq, s)
    return (np.array(qm, float).reshape(-1), np.array(vm, float).reshape(-1), np.array(sn, float).reshape(-1))


# ------------------------------------------------------------------ ZOH


@pytest.mark.parametrize("n, Ts", [(1, 0.01), (2, 0.37), (3, 1.9)])
def test_zoh_is_expm_of_the_augmented_matrix(n, Ts):
    A = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, 2 * n))]])
    B = np.vstack([np.zeros((n, n)), np.eye(n)])
    M = np.zeros((3 * n, 3 * n))
    M[:2 * n, :2 * n], M[:2 * n, 2 * n:] = A, B
    E = sla.expm(M * Ts)
    Phi, Gam = SL.zoh_double_integrator(n, Ts)
    assert Phi.shape == (2 * n, 2 * n) and Gam.shape == (2 * n, n)
    assert np.allclose(Phi, E[:2 * n, :2 * n], rtol=1e-13, atol=1e-14)
    assert np.allclose(Gam, E[:2 * n, 2 * n:], rtol=1e-13, atol=1e-14)


# ------------------------------------------------------------------ the sensor chain


@pytest.mark.parametrize("name", list(CONFIGS))
def test_sensor_matrices_step_the_chain(name):
    cfg, n, Ts = CONFIGS[name], 2, 1e-3
    rev = [True, False]
    Af, Bf, Cf, Df, d_bar = SL.sensor_matrices(cfg, n, Ts, rev)
    ns = cfg.state_size(n)
    assert Af.shape == (ns, ns) and Bf.shape == (ns, 2 * n) and Cf.shape == (2 * n, ns) and Df.shape == (2 * n, 2 * n)
    f = sensor_function(dataclasses.replace(cfg, encoder_counts=None), n, Ts, rev)
    rng = np.random.default_rng(3)
    for _ in range(4):
        q, dq, s = rng.normal(size=n), rng.normal(size=n), rng.normal(size=ns)
        qm, vm, sn = _step_chain(f, q, dq, s)
        p = np.concatenate([q, dq])
        assert np.allclose(np.concatenate([qm, vm]), Cf @ s + Df @ p, rtol=1e-12, atol=1e-12)
        assert np.allclose(sn, Af @ s + Bf @ p, rtol=1e-12, atol=1e-12)
    if cfg.encoder_counts:
        half = np.array([math.pi / cfg.encoder_counts, 0.5e-6])
        assert np.all(d_bar >= half) and np.all(d_bar <= half * (1 + 1e-9) + 1e-11)
        # and the quantised chain's rounding is within it (its state holds the quantised position after the
        # position low-pass's output: every encoder configuration here has one)
        assert cfg.position_lowpass
        fq = sensor_function(cfg, n, Ts, rev)
        worst = np.zeros(n)
        for q in rng.uniform(-3.0, 3.0, size=(200, n)):
            raw = _step_chain(fq, q, np.zeros(n), np.zeros(ns))[2][n:2 * n]
            worst = np.maximum(worst, np.abs(raw - q))
        assert np.all(worst <= d_bar) and np.all(worst > 0.9 * half)
    else:
        assert np.array_equal(d_bar, np.zeros(n))


def test_sensor_matrices_refuse_a_chain_that_is_not_linear(monkeypatch):
    """A chain with a (small) nonlinearity in its state: its Jacobians at 0 do not reproduce it, and it is refused."""
    real = SL.sensor_function

    def bent(cfg, n, Ts, rev):
        f = real(cfg, n, Ts, rev)
        q, dq, s = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("s", f.size1_in(2))
        qm, vm, sn = f(q, dq, s)
        return ca.Function("bent", [q, dq, s], [qm, vm, sn + 1e-9 * s * s])

    monkeypatch.setattr(SL, "sensor_function", bent)
    with pytest.raises(DesignError, match="^the sensor chain is not linear without its quantisation"):
        SL.sensor_matrices(PRESETS["exo4"], 2, 1e-3, [True, True])
    monkeypatch.setattr(SL, "sensor_function", real)
    SL.sensor_matrices(PRESETS["exo4"], 2, 1e-3, [True, True])


# ------------------------------------------------------------------ the discrete loop


def _gains(n, w, z):
    return np.hstack([-w * w * np.eye(n), -2 * z * w * np.eye(n)]) * np.linspace(1.0, 1.3, n)[:, None]


@pytest.mark.parametrize("name", ["pendulum", "poslp-deriv", "ideal"])
@pytest.mark.parametrize("delay", [0, 1])
def test_discrete_loop_is_the_loop_stepped_by_hand(name, delay):
    """x_k+1 = Phi0 x + Gam a + [Ts^2/2 om1; Ts om2], the chain fed [e - d; de], m = its output + r, a = K m now
    (delay 0) or one sample later (delay 1); y = [x; m; K m; x - m]."""
    cfg, n, Ts = CONFIGS[name], 2, 2e-3
    rev = [True, True]
    Af, Bf, Cf, Df, _ = SL.sensor_matrices(cfg, n, Ts, rev)
    f = sensor_function(dataclasses.replace(cfg, encoder_counts=None), n, Ts, rev)
    K = _gains(n, 20.0, 0.7) + 0.3 * np.arange(2 * n * n).reshape(n, 2 * n) / (2 * n * n)
    dl = SL.discrete_loop(K, Af, Bf, Cf, Df, Ts, delay)
    assert (dl.n, dl.Ts, dl.delay) == (n, Ts, delay)
    ns = Af.shape[0]
    rng = np.random.default_rng(7 + delay)
    x, s, z = rng.normal(size=2 * n), rng.normal(size=ns), rng.normal(size=n)
    xi = np.concatenate([x, s] + ([z] if delay else []))
    if delay:
        assert np.array_equal(dl.Ez @ z, np.concatenate([np.zeros(2 * n + ns), z]))
    else:
        assert dl.Ez is None
    for _ in range(6):
        u = rng.normal(size=5 * n)
        om1, om2, d, r = u[:n], u[n:2 * n], u[2 * n:3 * n], u[3 * n:]
        qm, vm, sn = _step_chain(f, x[:n] - d, x[n:], s)
        m = np.concatenate([qm, vm]) + r
        a = K @ m
        y = np.concatenate([x, m, a, x - m])
        assert np.allclose(dl.C @ xi + dl.D @ u, y, rtol=1e-11, atol=1e-11)
        acc = z if delay else a
        x = np.concatenate([x[:n] + Ts * x[n:] + 0.5 * Ts * Ts * (acc + om1), x[n:] + Ts * (acc + om2)])
        s = sn
        z = a
        xi = dl.Phi @ xi + dl.G @ u
        assert np.allclose(xi, np.concatenate([x, s] + ([z] if delay else [])), rtol=1e-11, atol=1e-11)
    with pytest.raises(DesignError, match="^the sampled-data certificate models a delay of 0 or 1"):
        SL.discrete_loop(K, Af, Bf, Cf, Df, Ts, 2)
    if not delay:  # no delay unless asked for
        dflt = SL.discrete_loop(K, Af, Bf, Cf, Df, Ts)
        assert dflt.delay == 0 and dflt.Ez is None and np.array_equal(dflt.Phi, dl.Phi)


def test_spectral_radius_is_the_largest_eigenvalue_modulus():
    Phi = np.array([[0.2, 5.0], [0.0, -0.7]])
    dl = SL.DiscreteLoop(Phi, np.eye(2), np.eye(2), np.zeros((2, 2)), None, 1, 0.1, 0)
    assert dl.spectral_radius == pytest.approx(0.7, rel=1e-14)


# ------------------------------------------------------------------ l1 gains


def _direct(dl, steps):
    """sum_k |h_k| (h_0 = D, h_k = C Phi^(k-1) G) and max_k |C Phi^k Ez| over the first `steps` samples."""
    tot = np.abs(dl.D).copy()
    Gk = dl.G.copy()
    Zk = None if dl.Ez is None else dl.Ez.copy()
    zs = None if Zk is None else np.zeros((dl.C.shape[0], Zk.shape[1]))
    for _ in range(steps):
        tot += np.abs(dl.C @ Gk)
        Gk = dl.Phi @ Gk
        if Zk is not None:
            zs = np.maximum(zs, np.abs(dl.C @ Zk))
            Zk = dl.Phi @ Zk
    return tot, zs


def _tail(dl, K):
    """The Lyapunov tail after K samples, computed here with a Cholesky factor of P (P = L L'): ||c_i||_{P^-1} =
    |L^-1 c_i|, ||Phi^K g||_P = |L' Phi^K g|, the tail sum_{k >= K} |c_i' Phi^k g_j| <= their product / (1 - rho),
    and the same bound on sup_{k >= K} |c_i' Phi^k z| (without the 1 / (1 - rho))."""
    rho = math.sqrt(dl.spectral_radius)
    P = SL._lyapunov(dl.Phi, rho)
    L = np.linalg.cholesky(P)
    cn = np.linalg.norm(sla.solve_triangular(L, dl.C.T, lower=True), axis=0)
    PK = np.linalg.matrix_power(dl.Phi, K)
    gn = np.linalg.norm(L.T @ PK @ dl.G, axis=0)
    zt = None if dl.Ez is None else np.outer(cn, np.linalg.norm(L.T @ PK @ dl.Ez, axis=0))
    return np.outer(cn, gn) / (1.0 - rho), zt


def _loop(name, delay, Ts=2e-3, w=20.0):
    cfg, n = CONFIGS[name], 2
    Af, Bf, Cf, Df, _ = SL.sensor_matrices(cfg, n, Ts, [True, True])
    return SL.discrete_loop(_gains(n, w, 0.6), Af, Bf, Cf, Df, Ts, delay)


@pytest.mark.parametrize("name, delay", [("pendulum", 1), ("exo4", 0), ("ideal", 1)])
def test_l1_discrete_is_above_the_direct_sum_and_close_to_it(name, delay):
    dl = _loop(name, delay)
    up, est, zsup, steps = SL.l1_discrete(dl)
    ny, nu = dl.C.shape[0], dl.G.shape[1]
    assert up.shape == est.shape == (ny, nu) and steps % 512 == 0 and steps >= 512
    true, ztrue = _direct(dl, 6000)  # 12 s, e^{-0.6 * 20 * 12}: settled far below the margins
    scale = true.max(axis=1, keepdims=True)
    assert np.all(up >= true)
    assert np.all(up <= true * (1 + 1e-5) + 1e-8 * scale)
    assert np.allclose(est, true, rtol=1e-6, atol=1e-9 * scale.max())
    if delay:
        assert np.all(zsup >= ztrue) and np.all(zsup <= ztrue * (1 + 1e-5) + 1e-8 * ztrue.max())
    else:
        assert zsup is None
    # the sum runs to the first block whose tail is below tail_rel of its entry (or of 1e-2 of its row's largest),
    # and the bound is that sum with its margin plus that tail
    assert steps > 512
    assert np.allclose(est, _direct(dl, steps)[0], rtol=1e-9, atol=1e-14)

    def small(tot):
        return 1e-7 * np.maximum(tot, 1e-2 * tot.max(axis=1, keepdims=True))

    tail = _tail(dl, steps)[0]
    assert np.all(tail <= small(est) * (1 + 1e-9))
    assert not np.all(_tail(dl, steps - 512)[0] <= small(_direct(dl, steps - 512)[0]))
    base = est * (1 + SL.SUM_MARGIN)
    assert np.all(up >= (base + tail) * (1 - 1e-13))
    assert np.all(up <= base * (1 + 1e-12) + tail * (1 + 1e-8) + 1e-300)  # the tail with a rounding margin at most


@pytest.mark.parametrize("kw", [{"tail_rel": 1e12}, {"max_steps": 1}], ids=["tail_rel", "max_steps"])
def test_l1_discrete_tail_alone_bounds_what_follows_the_first_block(kw):
    """A slow loop (poles near 1.5 rad/s at Ts = 1 ms: 512 samples are half a second, before the response has
    peaked): stopped after its first block, the bound is the Lyapunov tail, and it must still hold."""
    dl = _loop("pendulum", 1, Ts=1e-3, w=1.5)
    up, est, zsup, steps = SL.l1_discrete(dl, **kw)
    assert steps == 512
    true, ztrue = _direct(dl, 30000)
    first, zfirst = _direct(dl, 512)
    assert np.any(true > 1.5 * first) and np.any(ztrue > 1.05 * zfirst)  # the tails matter
    assert np.all(up >= true) and np.all(zsup >= ztrue)
    assert np.allclose(est, first, rtol=1e-9, atol=1e-12)
    # what is reported is the first block's sum with its margin plus the Lyapunov tail, computed here independently
    tail, ztail = _tail(dl, 512)
    base = first * (1 + SL.SUM_MARGIN)
    assert np.all(up >= (base + tail) * (1 - 1e-12))
    assert np.all(up <= base * (1 + 1e-12) + tail * (1 + 1e-8) + 1e-300)
    zbase = zfirst * (1 + SL.SUM_MARGIN)
    assert np.all(zsup >= np.maximum(zbase, ztail) * (1 - 1e-12))
    assert np.all(zsup <= np.maximum(zbase * (1 + 1e-12), ztail * (1 + 1e-8)) + 1e-300)


def test_l1_discrete_stops_at_max_steps():
    dl = _loop("pendulum", 1)
    for cap in (512, 1024):
        up, est, _, steps = SL.l1_discrete(dl, tail_rel=0.0, max_steps=cap)
        assert steps == cap
        assert np.allclose(est, _direct(dl, cap)[0], rtol=1e-9, atol=1e-14)


def test_l1_discrete_stops_with_an_output_that_sees_nothing():
    """An output row of C and D that is zero (a coupling the loop does not have): its sum and its tail are 0, and
    it must not keep the sum running to max_steps."""
    Phi = np.array([[0.5, 0.3], [0.0, 0.4]])
    C, D = np.array([[1.0, 0.0], [0.0, 0.0]]), np.zeros((2, 1))
    dl = SL.DiscreteLoop(Phi, np.array([[0.0], [1.0]]), C, D, None, 1, 0.1, 0)
    up, est, _, steps = SL.l1_discrete(dl)
    assert steps == 512 and np.all(up[1] <= 1e-300)
    exact = 0.3 / (1 - 0.5) / (1 - 0.4)  # sum_k |(Phi^k g)_1|, (Phi^k g)_1 = 0.3 (0.5^k - 0.4^k) / 0.1
    assert exact * (1 - 1e-12) <= up[0, 0] <= exact * (1 + 1e-5)


def test_l1_discrete_and_decay_refuse_without_a_lyapunov_function(monkeypatch):
    dl = _loop("pendulum", 1)
    monkeypatch.setattr(SL, "_lyapunov", lambda Phi, rho: None)
    with pytest.raises(DesignError, match="^no Lyapunov function for the tail"):
        SL.l1_discrete(dl)
    d = SL.decay(dl)
    assert d["rate"] is None and d["overshoot"] is None and d["spectral_radius"] < 1


def test_l1_discrete_refuses_an_unstable_loop_and_takes_a_deadbeat_one():
    dl = _loop("ideal", 0, w=20.0)
    bad = dataclasses.replace(dl, Phi=dl.Phi * 1.5)
    with pytest.raises(DesignError, match="not stable"):
        SL.l1_discrete(bad)
    edge = dataclasses.replace(dl, Phi=np.diag([1.0, 0.5, 0.5, 0.5]))
    with pytest.raises(DesignError, match="not stable"):
        SL.l1_discrete(edge)
    # spectral radius 0 (nilpotent): the response is h_1 = C G, h_2 = C Phi G and nothing after
    Phi = np.array([[0.0, 2.0], [0.0, 0.0]])
    G, C, D = np.array([[1.0], [-1.0]]), np.array([[1.0, 1.0], [0.5, -3.0]]), np.array([[0.25], [0.0]])
    nil = SL.DiscreteLoop(Phi, G, C, D, np.array([[0.0], [1.0]]), 1, 0.1, 1)
    assert nil.spectral_radius == 0.0
    up, est, zsup, _ = SL.l1_discrete(nil)
    exact = np.abs(D) + np.abs(C @ G) + np.abs(C @ Phi @ G)
    assert np.allclose(est, exact, rtol=1e-15) and np.all(up >= exact) and np.all(up <= exact * (1 + 1e-5))
    zex = np.maximum(np.abs(C @ nil.Ez), np.abs(C @ Phi @ nil.Ez))
    assert np.all(zsup >= zex) and np.all(zsup <= zex * (1 + 1e-5))


def test_lyapunov_is_checked():
    Phi = np.array([[0.5, 3.0], [0.0, 0.8]])
    P = SL._lyapunov(Phi, 0.9)
    A = Phi / 0.9
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    assert np.allclose(P - A.T @ P @ A, np.eye(2), atol=1e-9)
    assert SL._lyapunov(Phi, 0.75) is None  # Phi / 0.75 is not a contraction in any norm


# ------------------------------------------------------------------ the reference through the chain


def _chain_error(cfg, Ts, amp, w, n_warm):
    """max_k |q_d(t_k) - q_m_k|, |dq_d(t_k) - dq_m_k| over t_k in [0, pi / w] (the largest slope at both ends, the
    largest curvature between), with the chain (no encoder) run on q_d = amp sin(w t) from t = -n_warm Ts, a
    warm-up long enough for its start to be forgotten."""
    n = len(amp)
    f = sensor_function(dataclasses.replace(cfg, encoder_counts=None), n, Ts, [True] * n)
    t0 = -n_warm * Ts
    s = np.asarray(initial_sensor_state(cfg, amp * np.sin(w * t0), amp * w * np.cos(w * t0)), float)
    eq, ev = np.zeros(n), np.zeros(n)
    for k in range(-n_warm, int(math.pi / w / Ts) + 2):
        t = k * Ts
        q, dq = amp * np.sin(w * t), amp * w * np.cos(w * t)
        qm, vm, s = _step_chain(f, q, dq, s)
        if k >= 0:
            eq, ev = np.maximum(eq, np.abs(q - qm)), np.maximum(ev, np.abs(dq - vm))
    return eq, ev


@pytest.mark.parametrize("name, tight", [("pendulum", 1.05), ("exo4", 1.05), ("deriv-only", 1.05),
                                         ("poslp-deriv", 1.05), ("vel-lp-only", 1.05),
                                         ("neg-alpha", None)])
def test_reference_mismatch_bounds_the_chain_on_a_slow_sine(name, tight):
    """On a sine slow against the filters, the error is what a ramp (position) or a parabola (velocity) gets: the
    lags add up with one sign and the bound is nearly reached.  With a*Ts > 2 (alpha < 0) it is only an upper bound."""
    Ts = 1e-3
    cfg = CONFIGS.get(name) or SensorConfig(position_lowpass=3000.0, velocity="derivative", derivative_highpass=2500.0,
                                            velocity_lowpass=2200.0)
    amp, w = np.array([1.0, 0.4]), 4.0
    eq, ev = _chain_error(cfg, Ts, amp, w, 400)
    rq, rv = SL.reference_mismatch_bound(cfg, Ts, amp * w, amp * w * w)
    assert rq.shape == rv.shape == (2,)
    assert np.all(rq >= eq) and np.all(rv >= ev)
    if tight:
        if cfg.position_lowpass:
            assert np.all(rq <= tight * eq)
        if cfg.velocity == "derivative" or cfg.velocity_lowpass:
            assert np.all(rv <= tight * ev)
    if not cfg.position_lowpass:
        assert np.all(rq <= 1e-300)  # zero, rounded up
    assert np.all(np.isfinite(rq)) and np.all(np.isfinite(rv))


def test_reference_mismatch_is_above_its_exact_value():
    """A Tustin low-pass's lag (alpha + beta) / (1 - alpha) is 1 / (a Ts) in exact arithmetic: the position bound is
    dq_sup / a and a tachometer's low-passed bound ddq_sup / a, and the rounded bounds must not fall below them."""
    from fractions import Fraction as F

    cfg = PRESETS["pendulum"]
    for Ts in (1e-3, 7e-4, 3.3e-3):
        dq, ddq = [0.7, 3.1, 1e-3], [2.9, 0.011, 45.0]
        rq, rv = SL.reference_mismatch_bound(cfg, Ts, dq, ddq)
        for i in range(3):
            assert F(float(rq[i])) >= F(dq[i]) / F(cfg.position_lowpass)
            assert F(float(rv[i])) >= F(ddq[i]) / F(cfg.velocity_lowpass)
            assert rq[i] <= dq[i] / cfg.position_lowpass * (1 + 1e-9)


def test_reference_mismatch_is_zero_for_ideal_sensors():
    rq, rv = SL.reference_mismatch_bound(PRESETS["ideal"], 1e-3, [0.0, 3.0], [5.0, 0.0])
    assert np.all(rq >= 0) and np.all(rq <= 1e-300) and np.all(rv >= 0) and np.all(rv <= 1e-300)  # 0, rounded up


# ------------------------------------------------------------------ the start-up offset


@pytest.mark.parametrize("name", ["pendulum", "exo4", "poslp-deriv", "vel-lp-only", "ideal"])
def test_start_offset_gain_is_the_chain_from_simulates_start(name):
    """Column j: the chain run on the ramp p_k = p0 + k [Ts dq0; 0] (p0 the j-th unit vector) from simulate's state
    initial_sensor_state(q0, dq0), against the same chain started on the ramp extended far into the past (its
    ramp steady state); the entrywise sup of the difference of their outputs."""
    cfg, n, Ts = CONFIGS[name], 2, 2e-3
    Af, Bf, Cf, _, _ = SL.sensor_matrices(cfg, n, Ts, [True, True])
    G = SL.start_offset_gain(cfg, n, Ts, Af, Bf, Cf)
    assert G.shape == (2 * n, 2 * n)
    if Af.shape[0] == 0:
        assert np.array_equal(G, np.zeros((2 * n, 2 * n)))
        return
    # all 2n columns at once: column j of each array is the run of the j-th unit vector p0
    f = sensor_function(dataclasses.replace(cfg, encoder_counts=None), n, Ts, [True] * n).map(2 * n)
    past, ahead = 400, 150
    Q0, DQ0 = np.eye(2 * n)[:n], np.eye(2 * n)[n:]

    def start(q, dq):
        return np.column_stack([initial_sensor_state(cfg, q[:, j], dq[:, j]) for j in range(2 * n)])

    s_sim, s_old = start(Q0, DQ0), start(Q0 - past * Ts * DQ0, DQ0)
    true = np.zeros((2 * n, 2 * n))
    for k in range(-past, ahead):
        q = Q0 + k * Ts * DQ0
        qo, vo, s_old = (np.array(v, float) for v in f(q, DQ0, s_old))
        if k >= 0:
            qs, vs, s_sim = (np.array(v, float) for v in f(q, DQ0, s_sim))
            true = np.maximum(true, np.abs(np.vstack([qs - qo, vs - vo])))
    # the position low-pass and the derivative start settled for a constant, not the ramp; a velocity low-pass
    # alone starts in the ramp's steady state (its input, dq0, is constant): no offset at all
    assert np.any(true > 1e-3) if (cfg.position_lowpass or cfg.velocity == "derivative") else np.all(true < 1e-12)
    assert np.all(G >= true)
    assert np.all(G <= true * (1 + 1e-6) + 1e-9)


# ------------------------------------------------------------------ decay


@pytest.mark.parametrize("name, delay", [("pendulum", 1), ("exo4", 0), ("ideal", 0)])
@pytest.mark.parametrize("frac", [0.5, 0.9])
def test_decay_envelope_holds_over_many_samples(name, delay, frac):
    dl = _loop(name, delay)
    d = SL.decay(dl, frac)
    sr = float(np.max(np.abs(np.linalg.eigvals(dl.Phi))))
    assert d["spectral_radius"] == pytest.approx(sr, rel=1e-12)
    assert d["slowest_pole"] == pytest.approx(math.log(sr) / dl.Ts, rel=1e-12)
    assert d["fraction_of_slowest"] == frac
    r = sr ** frac
    assert d["rate"] == pytest.approx(-math.log(r) / dl.Ts, rel=1e-12)
    X, g = np.eye(dl.Phi.shape[0]), []
    for k in range(3000):
        g.append(np.linalg.norm(X, 2) / r ** k)
        X = dl.Phi @ X
    g = np.array(g)
    assert g.max() <= d["overshoot"]
    assert g.max() > 1.5  # the envelope is exercised: the loop is non-normal
    # the constant is the condition number's root of the Lyapunov function of Phi / r, P - A'PA = I, solved here
    # as the linear system vec(P) - (A' kron A') vec(P) = vec(I)
    A = dl.Phi / r
    m = A.shape[0]
    P = np.linalg.solve(np.eye(m * m) - np.kron(A.T, A.T), np.eye(m).reshape(-1)).reshape(m, m)
    ev = np.linalg.eigvalsh(0.5 * (P + P.T))
    assert d["overshoot"] == pytest.approx(math.sqrt(ev[-1] / ev[0]), rel=1e-6)
    assert d["kind"].startswith("discrete loop: ||xi_k|| <= overshoot")


def test_decay_default_fraction_is_below_the_slowest_pole():
    dl = _loop("pendulum", 1)
    d = SL.decay(dl)
    sr = dl.spectral_radius
    assert d["rate"] is not None and 0 < d["rate"] < -math.log(sr) / dl.Ts
    assert d["fraction_of_slowest"] == pytest.approx(d["rate"] / (-math.log(sr) / dl.Ts), rel=1e-12)


def test_decay_of_unstable_deadbeat_and_marginal_loops():
    dl = _loop("ideal", 0)
    for Phi in (dl.Phi * 1.5, np.diag([1.0, 0.5, 0.5, 0.5])):
        d = SL.decay(dataclasses.replace(dl, Phi=Phi))
        assert d["rate"] is None and d["overshoot"] is None and d["spectral_radius"] >= 1.0
    # frac = 1: the envelope at the spectral radius itself has no Lyapunov function (Phi / rho is not a contraction)
    d = SL.decay(dl, frac=1.0)
    assert d["rate"] is None and d["overshoot"] is None
    nil = SL.DiscreteLoop(np.array([[0.0, 2.0], [0.0, 0.0]]), np.eye(2), np.eye(2), np.zeros((2, 2)), None, 1, 0.1, 0)
    d = SL.decay(nil)
    assert d["slowest_pole"] == -math.inf and d["spectral_radius"] == 0.0
    assert d["rate"] > 0
    r = math.exp(-d["rate"] * 0.1)
    for k, X in enumerate([np.eye(2), nil.Phi, nil.Phi @ nil.Phi]):
        assert np.linalg.norm(X, 2) <= d["overshoot"] * r ** k
