"""Rigorous bounds on the linear part of the loop: L1 gains, transients, a Lyapunov decay rate.

Used by :mod:`.small_gain`: the error of the closed loop is the response of the designed loop
x' = A_K x + E u to the remainder, so its per-joint bound is the L1 gain of e^{A_K s} E times a
bound on the remainder, and a start off the reference adds sup_t |e^{A_K t}| |x(0)|.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from ..errors import DesignError

__all__ = ["decay_rate", "l1_gain_matrix", "sup_transition"]


def l1_gain_matrix(AK: np.ndarray, E: np.ndarray, rel: float = 0.01, tail_rel: float = 1e-7):
    """Rigorous upper bound on H_ik = int_0^inf |(e^{A_K s} E)_ik| ds, and a quadrature estimate.

    On [s_j, s_j + d], h(s) = e^{A_K (s - s_j)} h(s_j), so entrywise |h(s) - h(s_j)|
    <= (e^{|A_K| d} - I) |h(s_j)| (the series of e^{A tau} - I bounded term by term
    with |A_K|): each step's integral is at most d (|h(s_j)| + W |h(s_j)|) with
    W = e^{|A_K| d} - I, d = ln(1 + rel) / ||A_K||.  Past the horizon S,
    ||e^{A_K s}|| <= kappa e^{-a s} (a Lyapunov function of A_K + a I, a half the
    spectral abscissa) bounds the tail by kappa ||h_:k(S)|| / a.  Floating-point
    rounding in the matrix powers (relative 1e-16 per step) is far below the
    margins.

    Returns
    -------
    upper : ndarray (2n, n)
    estimate : ndarray (2n, n)
        Trapezoid-free Riemann sum of |h| on the same grid (no margins).
    """
    AK = np.asarray(AK, dtype=float)
    E = np.asarray(E, dtype=float)
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    if not slow > 0:
        raise DesignError("A_K is not Hurwitz: the closed loop has no L1 gain")
    a = 0.5 * slow
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(AK.shape[0])).T, -np.eye(AK.shape[0]))
    lp = np.linalg.eigvalsh(0.5 * (P + P.T))
    kappa = math.sqrt(lp[-1] / lp[0])
    nrm = float(np.linalg.norm(AK, 2))
    d = math.log1p(rel) / max(nrm, 1e-300)
    m = 512
    Phi = sla.expm(AK * d)
    powers = np.empty((m, AK.shape[0], AK.shape[0]))
    powers[0] = np.eye(AK.shape[0])
    for j in range(1, m):
        powers[j] = Phi @ powers[j - 1]
    Phim = Phi @ powers[-1]
    W = sla.expm(np.abs(AK) * d) - np.eye(AK.shape[0])
    W = np.maximum(W, 0.0) * (1.0 + 1e-12)
    h0 = E.copy()
    upper = np.zeros(E.shape)
    est = np.zeros(E.shape)
    horizon = 200.0 / slow
    s = 0.0
    while True:
        H = np.einsum("jab,bk->jak", powers, h0)  # (m, 2n, n)
        S = np.abs(H).sum(axis=0)
        upper += d * (S + W @ S)
        est += d * S
        h0 = Phim @ h0
        s += m * d
        tail = kappa * np.linalg.norm(h0, axis=0) / a  # per column
        if np.all(tail <= tail_rel * np.maximum(upper.max(axis=0), 1e-300)) or s > horizon:
            break
    return upper + tail[None, :], est


def sup_transition(AK: np.ndarray, rel: float = 0.01, tail_rel: float = 1e-9) -> np.ndarray:
    """Rigorous entrywise upper bound on sup_{t >= 0} |e^{A_K t}| (for the transient of a start off the reference).

    The same step margins as :func:`l1_gain_matrix`: on each step of length d, |e^{A t}| <=
    |e^{A t_j}| + (e^{|A| d} - I) |e^{A t_j}|; past the horizon every entry is below
    ||e^{A t}||_2 <= kappa ||e^{A t_h}||_2.
    """
    AK = np.asarray(AK, dtype=float)
    nx = AK.shape[0]
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    if not slow > 0:
        raise DesignError("A_K is not Hurwitz: its transient is unbounded")
    a = 0.5 * slow
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(nx)).T, -np.eye(nx))
    lp = np.linalg.eigvalsh(0.5 * (P + P.T))
    kappa = math.sqrt(lp[-1] / lp[0])
    d = math.log1p(rel) / max(float(np.linalg.norm(AK, 2)), 1e-300)
    m = 512
    Phi = sla.expm(AK * d)
    powers = np.empty((m, nx, nx))
    powers[0] = np.eye(nx)
    for j in range(1, m):
        powers[j] = Phi @ powers[j - 1]
    Phim = Phi @ powers[-1]
    W = np.maximum(sla.expm(np.abs(AK) * d) - np.eye(nx), 0.0) * (1.0 + 1e-12)
    G = np.eye(nx)
    U = np.zeros((nx, nx))
    s, horizon = 0.0, 200.0 / slow
    while True:
        A_ = np.abs(np.einsum("jab,bc->jac", powers, G)).max(axis=0)
        U = np.maximum(U, A_ + W @ A_)
        G = Phim @ G
        s += m * d
        tail = kappa * float(np.linalg.norm(G, 2))
        if tail <= tail_rel * float(U.max()) or s > horizon:
            break
    return np.maximum(U, tail)


def decay_rate(AK: np.ndarray, frac: float = 0.9) -> dict:
    """A Lyapunov decay rate close to the slowest pole, with its overshoot constant.

    For any a below the spectral abscissa s of A_K, P solving (A_K + a I)' P +
    P (A_K + a I) = -I gives V = x'Px with V' <= -2 a V, so ||x(t)|| <=
    sqrt(cond P) e^{-a t} ||x(0)||.  This is what an LMI maximising the decay
    rate would return (its supremum is s), without an SDP solver.
    """
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    a = frac * slow
    nx = AK.shape[0]
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(nx)).T, -np.eye(nx))
    lp = np.linalg.eigvalsh(0.5 * (P + P.T))
    return {"slowest_pole": -slow, "rate": a, "overshoot": math.sqrt(lp[-1] / lp[0]), "fraction_of_slowest": frac}
