"""Interval matrix products and an enclosure of the solution set of M X = B, batched over boxes.

A symbolic L D L' solve evaluated in intervals loses the correlation between
M's entries at every pivot and blows up (exo4: the natural enclosure of
M(q)^-1 A is 0.5 wide on a 1e-3 rad box while M itself is 1e-3 wide, and
unbounded on a 1e-2 box).  Here M is enclosed first (tight: its entries are
trigonometric polynomials) and the system is solved by the preconditioned
residual form (Krawczyk, Hansen): with C ~ mid(M)^-1 and G = I - C [M],
beta = ||G||_inf < 1 gives ||x||_inf <= ||C b||_inf / (1 - beta) and x in
C b + G [-X, X], refined once by x in C b + G x.  Every operation rounds
outward (the kernels of :mod:`.interval_ops`); ``beta >= 1`` returns NaN (not
enclosed).
"""

from __future__ import annotations

import numpy as np

from . import ops as iv

__all__ = ["imatmul", "isolve", "isolve_param"]

_UP = 1.0 + 4.0 * np.finfo(float).eps


def imatmul(Alo, Ahi, Blo, Bhi):
    """[A] [B] for batches: A (K, n, m), B (K, m, p) -> (K, n, p), outward rounded."""
    K, n, m = Alo.shape
    p = Blo.shape[2]
    lo = np.zeros((K, n, p))
    hi = np.zeros((K, n, p))
    for j in range(m):
        tl, th = iv.mul(Alo[:, :, j, None], Ahi[:, :, j, None], Blo[:, None, j, :], Bhi[:, None, j, :])
        lo, hi = iv.add(lo, hi, tl, th)
    return lo, hi


def _mag(lo, hi):
    return np.maximum(np.abs(lo), np.abs(hi))


def isolve(Mlo, Mhi, Blo, Bhi):
    """Enclose {M^-1 B : M in [M], B in [B]} for batches M (K, n, n), B (K, n, p).

    Returns
    -------
    lo, hi : ndarray, shape (K, n, p)
        NaN for a box whose [M] is not shown regular (beta >= 1) or has
        non-finite entries.
    beta : ndarray, shape (K,)
        ||I - C [M]||_inf per box (< 1 where enclosed).
    """
    Mlo, Mhi, Blo, Bhi = (np.asarray(x, dtype=float) for x in (Mlo, Mhi, Blo, Bhi))
    K, n, _ = Mlo.shape
    finite = np.isfinite(Mlo).all(axis=(1, 2)) & np.isfinite(Mhi).all(axis=(1, 2))
    mid = 0.5 * (np.where(np.isfinite(Mlo), Mlo, 0.0) + np.where(np.isfinite(Mhi), Mhi, 0.0))
    with np.errstate(all="ignore"):
        C = np.stack([np.linalg.pinv(m) for m in mid]) if K else np.zeros((0, n, n))
        CMlo, CMhi = imatmul(C, C, Mlo, Mhi)
    return _residual_solve(C, CMlo, CMhi, Blo, Bhi, finite)


def isolve_param(Plo, Phi, Pc, theta_lo, theta_hi, spd: int, Blo, Bhi):
    """Enclose {M^-1 B : M = sum_j theta_j M_j(q), q in the box, theta in [theta], B in [B]}.

    For the plant's inertia with per-link mass factors and a payload, M = sum_i s_i M_i + m_p M_p with
    every part positive semidefinite.  With Li ~ chol(M_c)^-1 (M_c the parts at the box centre
    ``Pc``, theta at its midpoint), S = Li M Li' = S0 + D_theta + D_q where S0 ~ I, and for the first
    ``spd`` parts, whose factors lie within delta of their midpoints relative to them,
    -delta S_spd <= D_theta <= delta S_spd (the parts are PSD), so ||D_theta||_2 <= delta ||S_spd||_2
    whatever the conditioning of M; the other parts add |theta_j - mid_j| ||Li M_j Li'||_2, and the
    variation over the q box ||Li [M_j - M_j(c)] Li'||_F.  With beta = ||S - I||_2 < 1,
    x = Li' S^-1 Li b lies within ||row_i(Li')|| beta / (1 - beta) ||Li b|| of Li' Li b.

    Plo, Phi : (K, P, n, n) enclosures of the parts over the box; Pc : (K, P, n, n) the parts at its
    centre; theta_lo, theta_hi : (P,); B : (K, n, p).  Returns lo, hi (K, n, p) and beta (K,).
    """
    Plo, Phi, Pc, Blo, Bhi = (np.asarray(x, dtype=float) for x in (Plo, Phi, Pc, Blo, Bhi))
    tl, th = np.asarray(theta_lo, dtype=float), np.asarray(theta_hi, dtype=float)
    K, P, n, _ = Plo.shape
    p = Blo.shape[2]
    tm = 0.5 * (tl + th)
    xlo = np.full((K, n, p), np.nan)
    xhi = np.full((K, n, p), np.nan)
    beta = np.full(K, np.inf)
    with np.errstate(all="ignore"):
        for k in range(K):
            if not (np.isfinite(Plo[k]).all() and np.isfinite(Phi[k]).all() and np.isfinite(Blo[k]).all()
                    and np.isfinite(Bhi[k]).all()):
                continue
            Mc = np.einsum("j,jab->ab", tm, Pc[k])
            try:
                Li = np.linalg.inv(np.linalg.cholesky(0.5 * (Mc + Mc.T)))
            except np.linalg.LinAlgError:
                continue
            norm2 = lambda A: float(np.linalg.norm(A, 2)) * (1 + 1e-12) + 1e-300  # noqa: E731
            S0 = Li @ Mc @ Li.T
            b = norm2(S0 - np.eye(n))
            Sspd = Li @ np.einsum("j,jab->ab", tm[:spd], Pc[k, :spd]) @ Li.T
            rel = np.max(np.where(tm[:spd] > 0, np.maximum(th[:spd] - tm[:spd], tm[:spd] - tl[:spd]) / tm[:spd], 0.0))
            b += rel * norm2(Sspd)
            for j in range(spd, P):
                b += max(th[j] - tm[j], tm[j] - tl[j]) * norm2(Li @ Pc[k, j] @ Li.T)
            # the variation over the q box, for theta anywhere in its box
            mag_t = np.maximum(np.abs(tl), np.abs(th))
            dq = np.einsum("j,jab->ab", mag_t, np.maximum(np.abs(Phi[k] - Pc[k]), np.abs(Pc[k] - Plo[k])))
            b += float(np.linalg.norm(np.abs(Li) @ dq @ np.abs(Li.T), "fro")) * (1 + 1e-12)
            beta[k] = b
            if not b < 1.0:
                continue
            cl, ch = imatmul(Li[None], Li[None], Blo[k][None], Bhi[k][None])  # c = Li b
            yl, yh = imatmul(Li.T[None], Li.T[None], cl, ch)  # Li' c
            cn = np.linalg.norm(np.maximum(np.abs(cl[0]), np.abs(ch[0])), axis=0) * (1 + 1e-12)  # (p,)
            rad = np.linalg.norm(Li.T, axis=1)[:, None] * cn[None, :] * (b / (1.0 - b)) * (1 + 1e-12)
            xlo[k], xhi[k] = iv.down(yl[0] - rad), iv.up(yh[0] + rad)
    return xlo, xhi, beta


def _residual_solve(C, CMlo, CMhi, Blo, Bhi, finite):
    K, n, _ = C.shape
    Blo, Bhi = np.asarray(Blo, dtype=float), np.asarray(Bhi, dtype=float)
    finite = finite & np.isfinite(Blo).all(axis=(1, 2)) & np.isfinite(Bhi).all(axis=(1, 2))
    with np.errstate(all="ignore"):
        eye = np.broadcast_to(np.eye(n), (K, n, n))
        Glo, Ghi = iv.sub(eye, eye, CMlo, CMhi)
        Gmag = _mag(Glo, Ghi)
        rows = Gmag.sum(axis=2) * _UP  # (K, n)
        beta = rows.max(axis=1)
        ylo, yhi = imatmul(C, C, Blo, Bhi)  # C [B]
        X = _mag(ylo, yhi).max(axis=1) / np.maximum(1.0 - beta, 1e-300)[:, None] * _UP  # (K, p)
        rad = rows[:, :, None] * X[:, None, :] * _UP  # (K, n, p)
        xlo, xhi = iv.down(ylo - rad), iv.up(yhi + rad)
        glo, ghi = imatmul(Glo, Ghi, xlo, xhi)  # refine: x in C b + G x
        rlo, rhi = iv.add(ylo, yhi, glo, ghi)
        xlo, xhi = np.maximum(xlo, rlo), np.minimum(xhi, rhi)
    fail = ~finite | ~(beta < 1.0)
    xlo[fail], xhi[fail] = np.nan, np.nan
    return xlo, xhi, beta
