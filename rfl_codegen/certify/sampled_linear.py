"""The linear part of the sampled-data certificate (:mod:`.sampled`): the exact ZOH of the error dynamics,
the sensor chain ``simulate`` runs as a linear system, the discrete closed loop, its rigorous l1 gains, and
the chain's error on the reference.

Everything here is exact linear algebra on the discrete loop, in floating point with stated margins
(:data:`SUM_MARGIN`) and Lyapunov tail bounds whose contraction is checked.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..errors import DesignError
from ..sim.sensors import SensorConfig, initial_sensor_state, sensor_function
from .interval import ops as iv

__all__ = ["SUM_MARGIN", "DiscreteLoop", "decay", "discrete_loop", "l1_discrete", "reference_mismatch_bound",
           "sensor_matrices", "start_offset_gain", "zoh_double_integrator"]

#: relative margin on the floating-point sums of the discrete impulse response (their rounding error is
#: about 1e-16 per step times the number of steps, far below it)
SUM_MARGIN = 1e-6


# ------------------------------------------------------------------ the linear loop


def zoh_double_integrator(n: int, Ts: float):
    """Phi, Gamma of x' = [[0, I], [0, 0]] x + [0; I] a with a held over Ts (exact: e^{A Ts} = [[I, Ts I], [0, I]])."""
    I, Z = np.eye(n), np.zeros((n, n))
    Phi = np.block([[I, Ts * I], [Z, I]])
    Gamma = np.vstack([0.5 * Ts * Ts * I, Ts * I])
    return Phi, Gamma


def sensor_matrices(sensors: SensorConfig, n: int, Ts: float, revolute):
    """(A_f, B_f, C_f, D_f, d_bar) of the sensor chain ``simulate`` runs, without its quantisation.

    s_next = A_f s + B_f [q; dq], [q_m; dq_m] = C_f s + D_f [q; dq]: the Jacobians of
    :func:`~rfl_codegen.sim.sensors.sensor_function` (linear once the encoder's rounding is taken out);
    ``d_bar`` (n,) bounds the encoder's rounding error |quantised q - q| (half a count; 0 without an encoder).
    """
    lin = dataclasses.replace(sensors, encoder_counts=None)
    f = sensor_function(lin, n, Ts, list(revolute))
    ns = lin.state_size(n)
    q, dq, s = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("s", ns)
    qm, dqm, sn = f(q, dq, s)
    y, p = ca.vertcat(qm, dqm), ca.vertcat(q, dq)
    jac = ca.Function("sensor_jacobians", [q, dq, s],
                      [ca.jacobian(sn, s), ca.jacobian(sn, p), ca.jacobian(y, s), ca.jacobian(y, p)])
    Af, Bf, Cf, Df = (np.array(M, dtype=float).reshape(sz) for M, sz in
                      zip(jac(np.zeros(n), np.zeros(n), np.zeros(ns)), [(ns, ns), (ns, 2 * n), (2 * n, ns), (2 * n, 2 * n)]))
    # the chain must be linear once the rounding is out (it is for every Tustin filter): checked at a point
    z = np.linspace(0.3, 1.7, 2 * n + ns)
    got = np.concatenate([np.array(v, dtype=float).reshape(-1) for v in f(z[:n], z[n:2 * n], z[2 * n:])])
    lin_ = np.concatenate([Cf @ z[2 * n:] + Df @ z[:2 * n], Af @ z[2 * n:] + Bf @ z[:2 * n]])
    if not np.allclose(got, lin_, rtol=1e-12, atol=1e-12):
        raise DesignError("the sensor chain is not linear without its quantisation: the certificate does not cover it")
    if sensors.encoder_counts:
        d_bar = np.array([math.pi / sensors.encoder_counts if r else 0.5e-6 for r in revolute])
        d_bar = iv.up(d_bar * (1.0 + 1e-12) + 1e-12)  # and the rounding of floor(q / res + 0.5) * res
    else:
        d_bar = np.zeros(n)
    return Af, Bf, Cf, Df, d_bar


@dataclass
class DiscreteLoop:
    """The linear loop at the samples: xi_k+1 = Phi xi_k + G u_k, y_k = C xi_k + D u_k.

    xi = [x (2n); sensor state; delayed command (n, with a delay)]; u = [omega1, omega2 (the held input's
    two weighted averages of w, |.| <= max|w|); d (quantisation); r_q, r_v (the chain's error on the
    reference)]; y = [e; de; e_m; de_m; a; mu] (a = K m, the command's acceleration part; mu = x - m, the
    measurement's error in error coordinates).  ``Ez`` maps the
    initial delayed command into xi.
    """

    Phi: np.ndarray
    G: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ez: np.ndarray | None
    n: int
    Ts: float
    delay: int

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.Phi))))


def discrete_loop(K: np.ndarray, Af, Bf, Cf, Df, Ts: float, delay: int = 0) -> DiscreteLoop:
    """The discrete loop of the designed feedback K = [K1, K2] through the sensor chain, ZOH and delay."""
    n = K.shape[0]
    nf = Af.shape[0]
    Phi0, Gam = zoh_double_integrator(n, Ts)
    Gw = np.block([[0.5 * Ts * Ts * np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), Ts * np.eye(n)]])
    P = np.vstack([np.eye(n), np.zeros((n, n))])  # the quantisation enters the position input
    Z = np.zeros
    # measured errors m = Cf s + Df x - Df P d + r, command a = K m
    Cm = np.hstack([Df, Cf])
    Dm = np.hstack([Z((2 * n, 2 * n)), -Df @ P, np.eye(2 * n)])
    if delay == 0:
        Phi = np.block([[Phi0 + Gam @ K @ Df, Gam @ K @ Cf], [Bf, Af]])
        G = np.block([[Gw, Gam @ K @ Dm[:, 2 * n:]], [Z((nf, 2 * n)), -Bf @ P, Z((nf, 2 * n))]])
        Cx = np.hstack([np.eye(2 * n), Z((2 * n, nf))])
        C = np.vstack([Cx, Cm, K @ Cm, Cx - Cm])
        Ez = None
    elif delay == 1:
        Phi = np.block([[Phi0, Z((2 * n, nf)), Gam], [Bf, Af, Z((nf, n))], [K @ Df, K @ Cf, Z((n, n))]])
        G = np.block([[Gw, Z((2 * n, 3 * n))], [Z((nf, 2 * n)), -Bf @ P, Z((nf, 2 * n))],
                      [Z((n, 2 * n)), K @ Dm[:, 2 * n:]]])
        Cm1 = np.hstack([Cm, Z((2 * n, n))])
        Cx = np.hstack([np.eye(2 * n), Z((2 * n, nf + n))])
        C = np.vstack([Cx, Cm1, K @ Cm1, Cx - Cm1])
        Ez = np.vstack([Z((2 * n + nf, n)), np.eye(n)])
    else:
        raise DesignError("the sampled-data certificate models a delay of 0 or 1 controller period")
    D = np.vstack([Z((2 * n, 5 * n)), Dm, K @ Dm, -Dm])
    return DiscreteLoop(Phi, G, C, D, Ez, n, Ts, delay)


def _lyapunov(Phi: np.ndarray, rho: float):
    """P with (Phi/rho)' P (Phi/rho) - P = -I, so ||Phi x||_P <= rho ||x||_P; None if it fails."""
    A = Phi / rho
    with warnings.catch_warnings():  # ill-conditioned solves are caught by the check below, not trusted
        warnings.simplefilter("ignore", sla.LinAlgWarning)
        P = sla.solve_discrete_lyapunov(A.T, np.eye(Phi.shape[0]))
    P = 0.5 * (P + P.T)
    ev = np.linalg.eigvalsh(P)
    # the contraction, checked: P - A'PA must be positive definite (it is I up to rounding)
    chk = np.linalg.eigvalsh(P - A.T @ P @ A)
    if not (ev[0] > 0 and chk[0] > 0.5):
        return None
    return P


def l1_discrete(loop: DiscreteLoop, tail_rel: float = 1e-7, max_steps: int = 4_000_000):
    """Upper bounds on sum_k |h_k| (the l1 norm of the impulse response, per output and input) and on
    sup_k |C Phi^k Ez| (the response to the initial delayed command), and the plain sums.

    h_0 = D, h_k = C Phi^(k-1) G.  The sum runs in blocks of 512 powers until the tail, bounded with a
    Lyapunov function of Phi / rho (rho = sqrt of the spectral radius): |c_i' Phi^k g| <= ||c_i||_{P^-1}
    rho^(k-K) ||Phi^K g||_P, so sum_{k >= K} <= ||c_i||_{P^-1} ||Phi^K g||_P / (1 - rho), is below
    ``tail_rel`` of the sum; the sums get a relative margin :data:`SUM_MARGIN` for rounding.

    Returns (upper (7n, 5n), estimate (7n, 5n), z_sup (7n, n) or None, steps).
    """
    Phi, G, C, D = loop.Phi, loop.G, loop.C, loop.D
    nx = Phi.shape[0]
    sr = loop.spectral_radius
    if not sr < 1.0:
        raise DesignError(f"the discrete loop is not stable (spectral radius {sr:.6g})")
    rho = math.sqrt(sr) if sr > 0 else 0.5
    P = _lyapunov(Phi, rho)
    if P is None:
        raise DesignError("no Lyapunov function for the tail of the discrete loop's impulse response")
    Pinv = np.linalg.inv(P)
    cn = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", C, Pinv, C), 0.0)) * (1 + 1e-9)
    m = 512
    powers = np.empty((m, nx, nx))
    powers[0] = np.eye(nx)
    for j in range(1, m):
        powers[j] = Phi @ powers[j - 1]
    Phim = Phi @ powers[-1]
    total = np.abs(D).copy()
    Gk = G.copy()
    Zk = None if loop.Ez is None else loop.Ez.copy()
    zsup = None if Zk is None else np.zeros((C.shape[0], Zk.shape[1]))
    steps = 0
    while True:
        Hb = np.einsum("ia,jab,bk->jik", C, powers, Gk, optimize=True)  # (m, ny, nu)
        total += np.abs(Hb).sum(axis=0)
        if Zk is not None:
            zsup = np.maximum(zsup, np.abs(np.einsum("ia,jab,bk->jik", C, powers, Zk, optimize=True)).max(axis=0))
            Zk = Phim @ Zk
        Gk = Phim @ Gk
        steps += m
        gn = np.sqrt(np.maximum(np.einsum("ak,ab,bk->k", Gk, P, Gk), 0.0))
        tail = np.outer(cn, gn) / (1.0 - rho)
        # done when every entry's tail is below tail_rel of it, or (an entry that is zero in exact arithmetic,
        # a coupling the loop does not have) below 1e-9 of its row's largest
        small = tail_rel * np.maximum(total, 1e-2 * total.max(axis=1, keepdims=True))
        if np.all(tail <= small) or steps >= max_steps:
            break
    upper = iv.up(total * (1.0 + SUM_MARGIN) + tail)
    if zsup is not None:
        zn = np.sqrt(np.maximum(np.einsum("ak,ab,bk->k", Zk, P, Zk), 0.0))
        zsup = iv.up(np.maximum(zsup * (1.0 + SUM_MARGIN), np.outer(cn, zn)))
    return upper, total, zsup, steps


# ------------------------------------------------------------------ the reference through the chain


def _lp(a: float, Ts: float):
    d = 2.0 + a * Ts
    al, be = (2.0 - a * Ts) / d, a * Ts / d
    lag = abs(al + be) / (1.0 - abs(al))  # l1 of (alpha + beta) / (1 - alpha z^-1)
    l1 = abs(be) + abs(be * (1.0 + al)) / (1.0 - abs(al))  # l1 of the low-pass itself
    return lag, l1


def reference_mismatch_bound(sensors: SensorConfig, Ts: float, dq_sup, ddq_sup):
    """Bounds (r_q, r_v) on |q_d(t_k) - F_q[q_d]_k| and |dq_d(t_k) - F_v[q_d, dq_d]_k| for all k, the chain's
    error on the reference itself, for a reference extended into the past as a ramp (the filters then in
    their ramp steady state; :func:`certify_sampled` adds the difference to the state ``simulate`` starts
    them in).

    A Tustin low-pass G has 1 - G = (alpha + beta)(1 - z^-1) / (1 - alpha z^-1), so its error is at most
    lag * max|increment| with lag the l1 norm of (alpha + beta) / (1 - alpha z^-1); the increments of
    q_d over a period are at most Ts max|dq_d|.  The derivative filter is (1 - z^-1)/Ts * Q(z),
    Q = (1 - alpha_h)/(1 - alpha_h z^-1): with w_k = (q_d(t_k) - q_d(t_k-1))/Ts,
    dq_d(t_k) - LP Q w = (dq_d(t_k) - w_k) + (1 - LP) w + LP (1 - Q) w, and |dq_d(t_k) - w_k| <= Ts/2 max|ddq_d|,
    |w_k - w_k-1| <= Ts max|ddq_d|.
    """
    dq_sup, ddq_sup = np.asarray(dq_sup, float), np.asarray(ddq_sup, float)
    rq = _lp(sensors.position_lowpass, Ts)[0] * Ts * dq_sup if sensors.position_lowpass else 0.0 * dq_sup
    lag_v, l1_v = _lp(sensors.velocity_lowpass, Ts) if sensors.velocity_lowpass else (0.0, 1.0)
    if sensors.velocity == "derivative":
        a = sensors.derivative_highpass
        ah = (2.0 - a * Ts) / (2.0 + a * Ts)
        ch = abs(ah) / (1.0 - abs(ah))
        rv = Ts * ddq_sup * (0.5 + lag_v + l1_v * ch)
    else:
        rv = lag_v * Ts * ddq_sup
    return iv.up(rq * (1.0 + 1e-12)), iv.up(rv * (1.0 + 1e-12))


def start_offset_gain(sensors: SensorConfig, n: int, Ts: float, Af, Bf, Cf):
    """Entrywise sup_k |C_f A_f^k S| with S = d(s0 - s_ramp)/d[q0; dq0]: the chain's extra error on the
    reference from the state ``simulate`` starts it in (settled for a constant, not for a ramp)."""
    nf = Af.shape[0]
    if nf == 0:
        return np.zeros((2 * n, 2 * n))
    cols = []
    IA = np.eye(nf) - Af
    for j in range(2 * n):
        p0 = np.zeros(2 * n)
        p0[j] = 1.0
        q0, dq0 = p0[:n], p0[n:]
        s0 = np.asarray(initial_sensor_state(sensors, q0, dq0), dtype=float)
        c = np.concatenate([Ts * dq0, np.zeros(n)])  # ramp p_k = p0 + k c
        b = np.linalg.solve(IA, Bf @ c)
        a = np.linalg.solve(IA, Bf @ p0 - b)
        cols.append(s0 - a)
    S = np.column_stack(cols)
    sup = np.zeros((2 * n, 2 * n))
    X = S.copy()
    for _ in range(200_000):
        sup = np.maximum(sup, np.abs(Cf @ X))
        X = Af @ X
        if np.max(np.abs(X)) < 1e-18 * max(1.0, float(np.max(np.abs(S)))):
            break
    else:
        raise DesignError("the sensor chain's start-up transient does not decay")
    return iv.up(sup * (1.0 + 1e-9) + 1e-15)


def decay(dl: DiscreteLoop, frac: float = 0.9) -> dict:
    """||xi_k|| <= kappa r^k ||xi_0|| with r = rho^frac (rho the spectral radius), as a continuous rate -ln(r)/Ts."""
    sr = dl.spectral_radius
    out = {"spectral_radius": sr, "slowest_pole": math.log(sr) / dl.Ts if sr > 0 else -math.inf,
           "fraction_of_slowest": frac, "kind": "discrete loop: ||xi_k|| <= overshoot exp(-rate k Ts) ||xi_0||"}
    if not sr < 1.0:
        return {**out, "rate": None, "overshoot": None}
    r = sr ** frac if sr > 0 else 0.5
    P = _lyapunov(dl.Phi, r)
    if P is None:
        return {**out, "rate": None, "overshoot": None}
    ev = np.linalg.eigvalsh(P)
    return {**out, "rate": -math.log(r) / dl.Ts, "overshoot": math.sqrt(ev[-1] / ev[0])}
