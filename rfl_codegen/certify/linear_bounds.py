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

__all__ = ["decay_rate", "l1_gain_matrix", "step_grid", "step_of", "sup_transition"]


def step_of(mats, rel: float = 0.01) -> float:
    """The grid's step: ln(1 + rel) / the largest ||A||_2 of ``mats`` (the step margins e^{|A| d} - I are then
    about rel)."""
    return math.log1p(rel) / max(max(float(np.linalg.norm(A, 2)) for A in mats), 1e-300)


def step_grid(AK: np.ndarray, rel: float = 0.01, d: float | None = None, m: int = 512, why: str = "no bound"):
    """The grid the bounds below step on: (d, m, Phi^0..Phi^(m-1), Phi^m, W = e^{|A_K| d} - I (rounded up), kappa,
    a, slow) with Phi = e^{A_K d}, d = :func:`step_of` unless given, m steps per block, and kappa, a the decay
    constants ||e^{A_K t}|| <= kappa e^{-a t} of a Lyapunov function of A_K + a I (a half the spectral abscissa
    slow).  A_K not Hurwitz is a DesignError saying ``why``."""
    nx = AK.shape[0]
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    if not slow > 0:
        raise DesignError(f"A_K is not Hurwitz: {why}")
    a = 0.5 * slow
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(nx)).T, -np.eye(nx))
    lp = np.linalg.eigvalsh(0.5 * (P + P.T))
    kappa = math.sqrt(lp[-1] / lp[0])
    if d is None:
        d = step_of([AK], rel)
    Phi = sla.expm(AK * d)
    powers = np.empty((m, nx, nx))
    powers[0] = np.eye(nx)
    for j in range(1, m):
        powers[j] = Phi @ powers[j - 1]
    W = np.maximum(sla.expm(np.abs(AK) * d) - np.eye(nx), 0.0) * (1.0 + 1e-12)
    return d, m, powers, Phi @ powers[-1], W, kappa, a, slow


def l1_gain_matrix(AK: np.ndarray, E: np.ndarray, rel: float = 0.01, tail_rel: float = 1e-7, C=None):
    """Rigorous upper bound on H_ik = int_0^inf |(e^{A_K s} E)_ik| ds, and a quadrature estimate; with ``C``, of
    the output's int_0^inf |(C e^{A_K s} E)_ik| ds (the step margin |C| W |h(s_j)|, the tail ||C||_2 times the
    state's).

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
    d, m, powers, Phim, W, kappa, a, slow = step_grid(AK, rel, why="the closed loop has no L1 gain")
    h0 = E.copy()
    Cm = None if C is None else np.asarray(C, dtype=float)
    ny = E.shape[0] if Cm is None else Cm.shape[0]
    cn = 1.0 if Cm is None else float(np.linalg.norm(Cm, 2)) * (1.0 + 1e-12)
    upper = np.zeros((ny, E.shape[1]))
    est = np.zeros((ny, E.shape[1]))
    horizon = 200.0 / slow
    s = 0.0
    while True:
        H = np.einsum("jab,bk->jak", powers, h0)  # (m, 2n, n)
        S = np.abs(H).sum(axis=0)
        if Cm is None:
            upper += d * (S + W @ S)
            est += d * S
        else:
            Sy = np.abs(np.einsum("ia,jak->jik", Cm, H)).sum(axis=0)
            upper += d * (Sy + np.abs(Cm) @ (W @ S))
            est += d * Sy
        h0 = Phim @ h0
        s += m * d
        tail = cn * kappa * np.linalg.norm(h0, axis=0) / a  # per column
        if np.all(tail <= tail_rel * np.maximum(upper.max(axis=0), 1e-300)) or s > horizon:
            break
    return upper + tail[None, :], est


def sup_transition(AK: np.ndarray, rel: float = 0.01, tail_rel: float = 1e-9, B=None, C=None, D=None) -> np.ndarray:
    """Rigorous entrywise upper bound on sup_{t >= 0} |e^{A_K t}| (for the transient of a start off the reference),
    or on sup_{t >= 0} |D + C e^{A_K t} B| with ``B``, ``C`` and/or ``D`` (an input's directions kept coherent;
    D a constant offset, e.g. the rest point a transient settles on: past the horizon |D| + the tail).

    The same step margins as :func:`l1_gain_matrix`: on each step of length d, |e^{A t}| <=
    |e^{A t_j}| + (e^{|A| d} - I) |e^{A t_j}| (with C: |C| times that margin); past the horizon every entry is below
    ||C||_2 ||e^{A t} B||_2 <= ||C||_2 kappa ||e^{A t_h} B||_2.
    """
    AK = np.asarray(AK, dtype=float)
    nx = AK.shape[0]
    d, m, powers, Phim, W, kappa, _a, slow = step_grid(AK, rel, why="its transient is unbounded")
    G = np.eye(nx) if B is None else np.asarray(B, dtype=float).copy()
    Cm = None if C is None else np.asarray(C, dtype=float)
    cn = 1.0 if Cm is None else float(np.linalg.norm(Cm, 2)) * (1.0 + 1e-12)
    U = np.zeros((nx if Cm is None else Cm.shape[0], G.shape[1]))
    Dm = np.zeros(U.shape) if D is None else np.broadcast_to(np.asarray(D, dtype=float), U.shape)
    s, horizon = 0.0, 200.0 / slow
    while True:
        X = np.einsum("jab,bc->jac", powers, G)
        A_ = np.abs(X).max(axis=0)
        if Cm is None:
            U = np.maximum(U, np.abs(Dm[None] + X).max(axis=0) + W @ A_)
        else:
            U = np.maximum(U, np.abs(Dm[None] + np.einsum("ia,jac->jic", Cm, X)).max(axis=0) + np.abs(Cm) @ (W @ A_))
        G = Phim @ G
        s += m * d
        tail = cn * kappa * float(np.linalg.norm(G, 2))
        if tail <= tail_rel * float(U.max()) or s > horizon:
            break
    return np.maximum(U, np.abs(Dm) + tail)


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
