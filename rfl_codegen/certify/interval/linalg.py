"""Interval linear algebra for the inertia matrix over a box: products, solves, eigenvalue bounds, batched.

A symbolic L D L' solve evaluated in intervals loses the correlation between M's entries at every pivot and
blows up (exo4: 0.5 wide on a 1e-3 rad box where M is 1e-3 wide), and a real arm's inertia is badly scaled
(wrist entries 1e-4..1e-5 of the shoulder's), which defeats ``||I - C [M]||_inf < 1``.  Here (docs/interval.md,
"Interval linear algebra"):

- :func:`isolve_affine` encloses M^-1 B for M = M0 + sum_j d_j M_j, B = B0 + sum_j d_j B_j (the generators:
  deviations of the configuration and of the plant's parameters): preconditioning by the midpoint's inverse,
  an H-matrix test (a verified u > 0 with (I - |E|) u > 0: scale-invariant), the componentwise
  Hansen-Bliek-Rohn / Neumaier bound and Krawczyk sweeps that keep each generator's first-order effect;
- :func:`isolve` is its case without generators (an interval matrix and right-hand side);
- :func:`isym_eig` bounds the eigenvalues of every symmetric matrix of an interval matrix (Weyl, and the
  midpoint's float eigendecomposition verified through Ostrowski's theorem);
- :func:`ispd` proves positive definiteness whatever the conditioning (congruence with chol(mid)^-1);

Every operation rounds outward (the kernels of :mod:`.ops`); what is not proved is returned as NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import ops as iv

__all__ = ["AffineSolve", "imatmul", "isolve", "isolve_affine", "isym_eig", "ispd"]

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
    r = isolve_affine(Mlo, Mhi, Blo, Bhi)
    return r.lo, r.hi, r.gamma


# ------------------------------------------------------------------ the affine solve with an H-matrix test

_EPS = np.finfo(float).eps
_TINY = 2.0**-1022  # absorbs the underflow of a product in a sum of nonnegative terms


def _up_nonneg(x, terms: int):
    """An upper bound on the exact value of ``x``, a float sum of ``terms`` nonnegative products."""
    return iv.up(x * (1.0 + 2.0 * (terms + 2) * _EPS) + terms * _TINY)


def _mm_up(A, B):
    """An upper bound on A @ B for nonnegative A (..., n, m) and B (..., m, p)."""
    return _up_nonneg(A @ B, A.shape[-1])


def _solve_each(A, B):
    """np.linalg.solve over a batch, NaN for a box whose matrix is singular (instead of failing the batch)."""
    try:
        return np.linalg.solve(A, B)
    except np.linalg.LinAlgError:
        out = np.full(B.shape, np.nan)
        for k in range(A.shape[0]):
            try:
                out[k] = np.linalg.solve(A[k], B[k])
            except np.linalg.LinAlgError:
                pass
        return out


def _inv_each(A):
    n = A.shape[-1]
    return _solve_each(A, np.broadcast_to(np.eye(n), A.shape).copy())


@dataclass
class AffineSolve:
    """The result of :func:`isolve_affine`, per box k of a batch.

    lo, hi : (K, n, p) the enclosure (NaN where not enclosed); ok : (K,) whether the H-matrix test passed;
    gamma : (K,) the contraction ||E||_u < 1 it proved (inf where it failed): E = I - C M in the weighted max
    norm of the positive vector u that certifies it.
    """

    lo: np.ndarray
    hi: np.ndarray
    ok: np.ndarray
    gamma: np.ndarray
    share: np.ndarray | None = None  # (K, 1 + P) rho(|E0|), rho(delta_j |C M_j|) (float estimates, to choose a split)


def isolve_affine(M0lo, M0hi, B0lo, B0hi, Mjlo=None, Mjhi=None, Bjlo=None, Bjhi=None, delta=None,
                  sweeps: int = 3) -> AffineSolve:
    """Enclose {M^-1 B : M = M0 + sum_j d_j M_j, B = B0 + sum_j d_j B_j, |d_j| <= delta_j} per box.

    M0 in [M0] (K, n, n), B0 in [B0] (K, n, p), M_j in [M_j] (K, P, n, n), B_j in [B_j] (K, P, n, p) (each
    entry anywhere in its interval: a box of a configuration enters only through these enclosures), and the
    same d for M and B (``delta`` (P,), or (K, P) per box): the plant's inertia and torques are affine in its
    parameters, and keeping the parameters as generators keeps what interval boxes lose, that one link's
    mass moves every entry at once.

    With C ~ mid([M0])^-1 (a float matrix: any C is valid, a good one makes E small), x = M^-1 b obeys
    x = C b + E x with E = I - C M = E0 - sum_j d_j C M_j, E0 = I - C M0, so componentwise
    |x| <= xi + |E| |x| with xi = |C B0| + sum_j delta_j |C B_j| and |E| <= Emag = |E0| + sum_j delta_j |C M_j|.

    1. **H-matrix test** (strong regularity of the preconditioned family): a vector u > 0 with
       (I - Emag) u > 0, checked in outward rounding, proves rho(Emag) < 1 (Perron-Frobenius), so every
       M of the family is nonsingular (C M = I - E, rho(|E|) < 1) and (I - Emag)^-1 >= 0.  Unlike
       ||Emag||_inf < 1 this is invariant under diagonal scaling, which is what an inertia with wrist
       entries 1e-5 of the shoulder's needs.
    2. **Componentwise bound** (the Hansen-Bliek-Rohn / Neumaier bound of the preconditioned system):
       |x| <= (I - Emag)^-1 xi <= w, w a float solution raised along u until (I - Emag) w >= xi is
       verified in outward rounding.
    3. **Krawczyk refinement**, ``sweeps`` times: with [x] = c + [-r, r],
       x in C B0 + E0 [x] + sum_j [-delta_j, delta_j] (|C B_j - C M_j c| + |C M_j| r), intersected with
       [x]: the first-order effect of each parameter, C (B_j - M_j x), is evaluated at one point and so
       keeps its cancellations.
    """
    M0lo, M0hi, B0lo, B0hi = (np.asarray(x, dtype=float) for x in (M0lo, M0hi, B0lo, B0hi))
    K, n, _ = M0lo.shape
    p = B0lo.shape[2]
    P = 0 if delta is None else 1
    arrs = [M0lo, M0hi, B0lo, B0hi]
    if P:
        Mjlo, Mjhi, Bjlo, Bjhi = (np.asarray(x, dtype=float) for x in (Mjlo, Mjhi, Bjlo, Bjhi))
        arrs += [Mjlo, Mjhi, Bjlo, Bjhi]
        delta = np.asarray(delta, dtype=float)
        P = delta.shape[-1]
        dl = iv.up(np.abs(np.broadcast_to(delta, (K, P))))  # per box, or one (P,) for all
    finite = np.ones(K, dtype=bool)
    for a in arrs:
        finite &= np.isfinite(a).reshape(K, -1).all(axis=1)
    nan = np.full((K, n, p), np.nan)
    if not np.any(finite):
        return AffineSolve(nan, nan.copy(), finite, np.full(K, np.inf))
    eye = np.broadcast_to(np.eye(n), (K, n, n))
    with np.errstate(all="ignore"):
        mid = np.where(finite[:, None, None], 0.5 * (M0lo + M0hi), eye)
        C = _inv_each(mid)
        C = np.where(np.isfinite(C), C, 0.0)
        tl, th = imatmul(C, C, np.where(finite[:, None, None], M0lo, 0.0), np.where(finite[:, None, None], M0hi, 0.0))
        E0lo, E0hi = iv.sub(eye, eye, tl, th)
        Cb0lo, Cb0hi = imatmul(C, C, np.nan_to_num(B0lo), np.nan_to_num(B0hi))
        Emag = iv.mag(E0lo, E0hi)
        xi = iv.mag(Cb0lo, Cb0hi)
        if P:
            Cr = np.repeat(C, P, axis=0)
            Ejlo, Ejhi = (x.reshape(K, P, n, n) for x in imatmul(Cr, Cr, np.nan_to_num(Mjlo).reshape(K * P, n, n),
                                                                np.nan_to_num(Mjhi).reshape(K * P, n, n)))
            Cbjlo, Cbjhi = (x.reshape(K, P, n, p) for x in imatmul(Cr, Cr, np.nan_to_num(Bjlo).reshape(K * P, n, p),
                                                                 np.nan_to_num(Bjhi).reshape(K * P, n, p)))
            Ejmag = iv.mag(Ejlo, Ejhi)
            Emag = _up_nonneg(Emag + np.einsum("kj,kjab->kab", dl, Ejmag), 2 * P + 1)
            xi = _up_nonneg(xi + np.einsum("kj,kjab->kab", dl, iv.mag(Cbjlo, Cbjhi)), 2 * P + 1)
        A = eye - Emag  # float: only its solutions are used, every claim is re-verified below
        # 1. the H-matrix test
        u = _solve_each(A, np.ones((K, n, 1)))
        u = np.where(np.isfinite(u) & (u > 0), u, np.nan)
        Eu = _mm_up(Emag, u)
        g = iv.down(u - Eu)  # (I - Emag) u, from below
        ok = finite & np.all(g > 0, axis=(1, 2))
        gamma = np.where(ok, iv.up(np.max(Eu / u, axis=(1, 2))), np.inf)
        # 2. the componentwise bound w >= (I - Emag)^-1 xi
        w = np.maximum(np.nan_to_num(_solve_each(A, xi), nan=0.0, posinf=0.0, neginf=0.0), 0.0)
        gs = np.where(g > 0, g, np.nan)
        uu = np.nan_to_num(u)
        for _ in range(4):
            r = iv.down(w - iv.up(_mm_up(Emag, w) + xi))
            if np.all(r[ok] >= 0):
                break
            # the largest over the rows where g > 0 (np.nanmax's value, without its warning on a box where no
            # row has g > 0: there t = 0, and the box is already not ok)
            q = np.maximum(-r, 0.0) / gs
            t = np.max(np.where(np.isnan(q), -np.inf, q), axis=1, keepdims=True)  # (K, 1, p)
            t = np.nan_to_num(t, nan=0.0, posinf=0.0, neginf=0.0)
            w = iv.up(w + iv.up(2.0 * t * uu + 2.0 * _TINY))
        r = iv.down(w - iv.up(_mm_up(Emag, w) + xi))
        ok &= np.all(r >= 0, axis=(1, 2)) & np.isfinite(w).all(axis=(1, 2))
        xlo, xhi = -w, w.copy()
        # 3. Krawczyk sweeps
        for _ in range(sweeps):
            c = 0.5 * (xlo + xhi)
            rad = iv.up(np.maximum(xhi - c, c - xlo))
            slo, shi = imatmul(E0lo, E0hi, xlo, xhi)
            slo, shi = iv.add(Cb0lo, Cb0hi, slo, shi)
            if P:
                cr = np.repeat(c, P, axis=0)
                ecl, ech = (x.reshape(K, P, n, p) for x in imatmul(Ejlo.reshape(K * P, n, n), Ejhi.reshape(K * P, n, n),
                                                                   cr, cr))
                dlo, dhi = iv.sub(Cbjlo, Cbjhi, ecl, ech)
                first = iv.mag(dlo, dhi) + _mm_up(Ejmag, np.repeat(rad[:, None], P, axis=1))
                R = _up_nonneg(np.einsum("kj,kjab->kab", dl, _up_nonneg(first, n + 1)), P)
                slo, shi = iv.down(slo - R), iv.up(shi + R)
            xlo, xhi = np.maximum(xlo, slo), np.minimum(xhi, shi)
        share = np.zeros((K, 1 + P))
        for k in np.flatnonzero(~ok & finite):  # what to split where the test failed (heuristic only)
            share[k, 0] = np.max(np.abs(np.linalg.eigvals(iv.mag(E0lo[k], E0hi[k]))))
            for j in range(P):
                share[k, 1 + j] = dl[k, j] * np.max(np.abs(np.linalg.eigvals(Ejmag[k, j])))
    xlo, xhi = np.where(ok[:, None, None], xlo, np.nan), np.where(ok[:, None, None], xhi, np.nan)
    return AffineSolve(xlo, xhi, ok, gamma, share)


# ------------------------------------------------------------------ symmetric interval matrices: eigenvalues


def _frob_up(X):
    """An upper bound on the Frobenius norm of nonnegative X (..., n, m), so on its 2-norm."""
    m = X.shape[-1] * X.shape[-2]
    return iv.up(np.sqrt(_up_nonneg(np.sum(X * X, axis=(-2, -1)), m)))


def isym_eig(Alo, Ahi):
    """Bounds on the eigenvalues of every symmetric matrix in [A] (batches (K, n, n)), ascending: (lo, hi) (K, n).

    Weyl: with A = Ac + F, |F| <= Delta, |lambda_i(A) - lambda_i(Ac)| <= ||F||_2 <= ||Delta||_2, bounded by the
    smaller of ||Delta||_inf (Delta symmetric) and ||Delta||_F.  The eigenvalues of the float midpoint Ac are
    themselves enclosed rigorously from a float eigendecomposition Ac ~ V L V': Ostrowski's theorem gives
    lambda_i(V' Ac V) = theta_i lambda_i(Ac) with theta_i in [sigma_min(V)^2, sigma_max(V)^2], within
    ||V' V - I||_2 of 1, and Weyl again places lambda_i(V' Ac V) (enclosed in intervals) within the norm of its
    off-diagonal part (and of its diagonal's radius) of its sorted diagonal.  NaN where [A] holds no symmetric
    matrix or is not finite.
    """
    Alo, Ahi = np.asarray(Alo, dtype=float), np.asarray(Ahi, dtype=float)
    K, n, _ = Alo.shape
    lo = np.maximum(Alo, np.swapaxes(Alo, 1, 2))
    hi = np.minimum(Ahi, np.swapaxes(Ahi, 1, 2))
    good = np.isfinite(lo).all(axis=(1, 2)) & np.isfinite(hi).all(axis=(1, 2)) & np.all(lo <= hi, axis=(1, 2))
    with np.errstate(all="ignore"):
        Ac = np.where(good[:, None, None], 0.5 * lo + 0.5 * hi, 0.0)
        Ac = 0.5 * (Ac + np.swapaxes(Ac, 1, 2))  # exactly symmetric
        Dl = iv.mag(iv.sub(lo, lo, Ac, Ac)[0], iv.sub(hi, hi, Ac, Ac)[1])
        D = np.where(good[:, None, None], Dl, 0.0)
        rD = np.minimum(_up_nonneg(D.sum(axis=2), n).max(axis=1), _frob_up(D))
        _, V = np.linalg.eigh(Ac)
        Vt = np.swapaxes(V, 1, 2)
        tl, th = imatmul(Vt, Vt, Ac, Ac)
        Bl, Bh = imatmul(tl, th, V, V)  # encloses V' Ac V
        Gl, Gh = imatmul(Vt, Vt, V, V)
        eye = np.broadcast_to(np.eye(n), (K, n, n))
        eV = _frob_up(iv.mag(*iv.sub(Gl, Gh, eye, eye)))  # >= ||V'V - I||_2
        dm = 0.5 * (np.diagonal(Bl, axis1=1, axis2=2) + np.diagonal(Bh, axis1=1, axis2=2))
        Rl, Rh = iv.sub(Bl, Bh, dm[:, :, None] * eye, dm[:, :, None] * eye)
        eB = _frob_up(iv.mag(Rl, Rh))  # >= ||V' Ac V - diag(dm)||_2
        ds = np.sort(dm, axis=1)
        bl, bh = iv.down(ds - eB[:, None]), iv.up(ds + eB[:, None])
        t_lo, t_hi = iv.down(1.0 - eV), iv.up(1.0 + eV)  # theta's range
        ok = good & (t_lo > 0)
        cands_lo = np.minimum(iv.down(bl / t_lo[:, None]), iv.down(bl / t_hi[:, None]))
        cands_hi = np.maximum(iv.up(bh / t_lo[:, None]), iv.up(bh / t_hi[:, None]))
        lam_lo, lam_hi = iv.down(cands_lo - rD[:, None]), iv.up(cands_hi + rD[:, None])
    lam_lo[~ok], lam_hi[~ok] = np.nan, np.nan
    return lam_lo, lam_hi


def ispd(Mlo, Mhi):
    """Prove every symmetric M in [M] positive definite, whatever its conditioning (batches (K, n, n)).

    The congruence S = Li M Li' with Li ~ chol(mid M)^-1 (a float matrix, nonsingular: triangular with a
    nonzero diagonal) keeps the inertia (Sylvester) and maps an ill-conditioned M to S ~ I; [S] is enclosed in
    intervals and its eigenvalues bounded by :func:`isym_eig`.  Returns (ok (K,), lam_S (K,) a lower bound on
    lambda_min(S), lam_M (K,) a lower bound on lambda_min(M) = theta lambda_min(S), theta >= 1 / ||Li||_F^2).
    """
    Mlo, Mhi = np.asarray(Mlo, dtype=float), np.asarray(Mhi, dtype=float)
    K, n, _ = Mlo.shape
    finite = np.isfinite(Mlo).all(axis=(1, 2)) & np.isfinite(Mhi).all(axis=(1, 2))
    Li = np.zeros((K, n, n))
    with np.errstate(all="ignore"):
        for k in range(K):
            if not finite[k]:
                continue
            m = 0.5 * (Mlo[k] + Mhi[k])
            try:
                Li[k] = np.linalg.inv(np.linalg.cholesky(0.5 * (m + m.T)))
            except np.linalg.LinAlgError:
                finite[k] = False
        Lt = np.swapaxes(Li, 1, 2)
        tl, th = imatmul(Li, Li, np.nan_to_num(Mlo), np.nan_to_num(Mhi))
        Sl, Sh = imatmul(tl, th, Lt, Lt)
        lam_lo, _ = isym_eig(Sl, Sh)
        lamS = np.where(finite, lam_lo[:, 0], np.nan)
        ok = finite & (lamS > 0)
        fl = _frob_up(np.abs(Li))
        lamM = np.where(ok, iv.down(lamS / iv.up(fl * fl)), np.nan)
    return ok, lamS, lamM
