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

from . import interval_ops as iv

__all__ = ["imatmul", "isolve"]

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
    finite = (np.isfinite(Mlo).all(axis=(1, 2)) & np.isfinite(Mhi).all(axis=(1, 2))
              & np.isfinite(Blo).all(axis=(1, 2)) & np.isfinite(Bhi).all(axis=(1, 2)))
    mid = 0.5 * (np.where(np.isfinite(Mlo), Mlo, 0.0) + np.where(np.isfinite(Mhi), Mhi, 0.0))
    with np.errstate(all="ignore"):
        C = np.stack([np.linalg.pinv(m) for m in mid]) if K else np.zeros((0, n, n))
        CMlo, CMhi = imatmul(C, C, Mlo, Mhi)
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
