"""An attempt at certifying exo4 on (36) (issue #12): a parameter-dependent Lyapunov function.

NOT part of the certificate: this script reproduces the figures docs/stability.md gives for the
attempt ("A parameter-dependent Lyapunov function, tried").  Run: ``python benchmarks/energy_attempt.py``
(about 2.5 minutes; needs cvxpy, in the `.[bench]` extra).  It prints each iteration of the tube: the first energy function is found and
verified rigorously over every slab, but the worst case over all bounded d lets the velocity error
reach 1-4 rad/s (against 0.02-0.24 simulated), and over that tube d's bound grows from under 1 N m
to 17 N m, so the tube does not close.

The method, as built:

The small-gain certificate of :mod:`.certificate` treats the loop's inertia error as a gain, eta =
(N - I) v + ..., N = M(q)^-1 A_hat.  Along the exoskeleton's reference (36) N has eigenvalues from
0.23 to 5.4, so that gain is far above 1 and no tube closes, although the loop is plainly stable.
This module keeps the inertia where it is.  Written exactly, the error e = q_d - q obeys

    M(q) e'' + K_D(q) e' + K_P(q) e = w,      w = (M - A_hat) ddq_d + h - rho,

with K_P = -A_hat K1, K_D = -A_hat K2 (the law is u = A_hat v + rho, v = ddq_d - K1 e - K2 e',
:class:`~.closed_loop.LawParts`).  w depends on (q, dq) and on the reference's acceleration, never on
the plant's own ddq.  Two steps make the bound tight:

1. **Quasi-static split.**  On a closed-form reference the error is almost e_s(t) = K_P(O)^-1
   w(q_d(t), dq_d(t), ddq_d(t)): a known function of time, differentiated symbolically.  Any smooth
   e_s gives, exactly, with xi = e - e_s,

       M xi'' + K_D xi' + K_P xi = d,   d = w(q, dq, ddq_d) - M e_s'' - K_D e_s' - K_P e_s,

   and d is small: it is w's change across the tube plus the slow e_s's own dynamics.
2. **An energy function with the true inertia.**  V = 1/2 xi'^T M(q) xi' + 1/2 xi^T S xi +
   xi^T G M(q) xi', i.e. V = 1/2 x^T X(M) x with X(M) = [[S, G M], [M G^T, M]], x = [xi; xi'].
   Along the loop (M' = dM/dq . dq)

       V' = -xi'^T K_D xi' + 1/2 xi'^T M' xi' + xi'^T G M xi' + xi^T (S - K_P^T + G M' - G K_D) xi'
            - xi^T G K_P xi + (xi' + G^T xi)^T d,

   affine in (M, M', K_P, K_D) for fixed (S, G).  If the matrix inequality

       [[Psi(M, M', K_P, K_D) + lam/2 X(M), Psi_xd], [Psi_xd^T, -diag(mu)]] <= 0       (LMI)

   holds over the region, then V' + lam V <= sum_k mu_k d_k^2 <= lam when sum_k mu_k dbar_k^2 = lam,
   so V(t) <= max(V(0), 1) and |xi_j| <= sqrt(2 gamma_j max(V(0), 1)) with gamma_j >= (X(M)^-1)_jj.

(S, G, mu) come from a semidefinite program (cvxpy, Clarabel) on sampled (M, M', K_P, K_D); the
result is then *verified* over every time slab of the reference and the whole tube: the LMI is affine
in the data, so over an interval box of data it is the centre's matrix plus a perturbation bounded
entrywise by R, and lambda_max(centre) + ||R||_2 < 0 proves it (Weyl), with ||R||_2 <= sqrt(||R||_1
||R||_inf) and a margin for the eigenvalue solver's rounding.  The tube (xi, xi') is iterated to
self-consistency as in the small-gain certificate: the bound must come out strictly inside the tube
it assumed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rfl_codegen.control import interval_ops as iv
from rfl_codegen.control.closed_loop import ReferenceEnclosure, law_parts
from rfl_codegen.control.design import Design
from rfl_codegen.control.interval import CentredForm, IntervalFunction
from rfl_codegen.model.uncertain import Uncertainty

_DEBUG = True
_SCALAR_G = True
_LAST: dict = {}

__all__ = ["EnergyLoop", "EnergyResult", "energy_fixed_point"]


def _sym(X):
    return 0.5 * (X + X.T)


class EnergyLoop:
    """The exact error dynamics split about the quasi-static error, as functions of (t, alpha, xi, xi', par)."""

    def __init__(self, design: Design, name: str, unc: Uncertainty, ref: ReferenceEnclosure):
        if ref.sym is None:
            raise ValueError("the energy certificate needs a closed-form reference")
        parts = law_parts(design, name, unc)
        n = self.n = parts.n
        self.K = parts.K
        K1, K2 = parts.K[:, :n], parts.K[:, n:]
        self.par_box = parts.par_box
        self.period = ref.period
        pt = design.lin.point
        q, dq, par = parts.q, parts.dq, parts.par
        dd = ca.SX.sym("dd", n)
        fw = ca.Function("w", [q, dq, dd, par], [ca.mtimes(parts.M - parts.Ahat, dd) + parts.h - parts.rho])
        fM = ca.Function("M", [q, par], [parts.M])
        fA = ca.Function("Ahat", [q], [parts.Ahat])
        Mdot_sym = ca.reshape(ca.mtimes(ca.jacobian(ca.vec(parts.M), q), dq), n, n)
        fMd = ca.Function("Mdot", [q, dq, par], [Mdot_sym])
        par_nom = 0.5 * (self.par_box[0] + self.par_box[1])
        self.KP0 = -np.array(fA(pt.q_l)) @ K1
        KP0inv = np.linalg.inv(self.KP0)

        P = int(par.shape[0])
        zz = ca.SX.sym("z", 5 + 2 * n + P)
        t, a, ph = zz[0], zz[1], zz[2:5]
        xi, dxi, pz = zz[5:5 + n], zz[5 + n:5 + 2 * n], zz[5 + 2 * n:]
        r_q, r_dq, r_dd = ref.sym.f(t)
        qd = pt.q_l + a * (r_q - pt.q_l)
        dqd = pt.dq_l + a * (r_dq - pt.dq_l)
        ddqd = pt.ddq_l + a * (r_dd - pt.ddq_l)
        eq = ca.mtimes(ca.DM(KP0inv), fw(qd, dqd, ddqd, ca.DM(par_nom)))  # the quasi-static error
        deq = ca.jacobian(eq, t)
        ddeq = ca.jacobian(deq, t)
        # ramped in from a start on the reference: e_s = phi(t) e_q, phi = 1 - e^(-beta t) (1 + beta t)
        es = ph[0] * eq
        des = ph[1] * eq + ph[0] * deq
        ddes = ph[2] * eq + 2 * ph[1] * deq + ph[0] * ddeq
        qq = qd - es - xi
        dqq = dqd - des - dxi
        Mq = fM(qq, pz)
        Aq = fA(qq)
        KP = -ca.mtimes(Aq, ca.DM(K1))
        KD = -ca.mtimes(Aq, ca.DM(K2))
        d = fw(qq, dqq, ddqd, pz) - ca.mtimes(Mq, ddes) - ca.mtimes(KD, des) - ca.mtimes(KP, es)
        data = ca.vertcat(ca.vec(Mq), ca.vec(fMd(qq, dqq, pz)), ca.vec(KP), ca.vec(KD))
        self.f_d = CentredForm(ca.Function("d", [zz], [d]))
        # the LMI's data and its Jacobian in z, for the centred form of the LMI itself (see _verify_neg)
        self.iv_data = IntervalFunction(ca.Function("data_jac", [zz], [ca.vertcat(data, ca.vec(ca.densify(
            ca.jacobian(data, zz))))]))
        self.ndata = int(data.shape[0])
        self.f_es = CentredForm(ca.Function("e_s", [zz[:5]], [ca.vertcat(es, des)]))
        AK = np.block([[np.zeros((n, n)), np.eye(n)], [K1, K2]])
        self.beta = float(np.min(-np.linalg.eigvals(AK).real))  # the designed loop's slowest rate
        self.num_data = ca.Function("data_num", [zz], [data])

    def slabs(self, per_period: int, ramp: int = 32):
        """Time slabs and the ramp's (phi, phi', phi'') on each: (tl, th, phi_lo (3, S), phi_hi (3, S)).

        The ramp's slabs cover [0, t_r] in real time, t_r = 12 / beta; after it, the periodic
        reference's slabs cover one period with phi in [phi(t_r), 1] (a constant reference: one slab).
        phi, phi', phi'' are enclosed from their monotonicity: phi rises; phi' = beta^2 t e^(-beta t)
        peaks at 1/beta; phi'' = beta^2 (1 - beta t) e^(-beta t) has its minimum at 2/beta.
        """
        b = self.beta
        tr = 12.0 / b

        def f(t):
            t = np.asarray(t, dtype=float)
            e = np.exp(-b * t)
            return np.stack([1.0 - e * (1.0 + b * t), b * b * t * e, b * b * (1.0 - b * t) * e])

        def rng(a, c, crit):
            fa, fc = f(a), f(c)
            lo, hi = np.minimum(fa, fc), np.maximum(fa, fc)
            for k, tc in crit:
                inside = (a < tc) & (tc < c)
                v = f(tc)[k]
                lo[k] = np.where(inside, np.minimum(lo[k], v), lo[k])
                hi[k] = np.where(inside, np.maximum(hi[k], v), hi[k])
            pad = 1e-12 * (1.0 + np.abs(lo) + np.abs(hi)) + 1e-15 * b * b
            return lo - pad, hi + pad

        crit = [(1, 1.0 / b), (2, 2.0 / b)]
        e_ = np.linspace(0.0, tr, ramp + 1)
        rl, rh = rng(e_[:-1], e_[1:], crit)
        ft = f(tr)  # t >= t_r > 2 / beta: phi in [phi(t_r), 1], phi' in [0, phi'(t_r)], phi'' in [phi''(t_r), 0]
        tail_lo = np.array([[ft[0]], [0.0], [ft[2]]]) - 1e-12
        tail_hi = np.array([[1.0], [ft[1]], [0.0]]) + 1e-12
        if self.period:
            p_ = np.linspace(0.0, self.period, per_period + 1)
            pl, ph_ = p_[:-1], p_[1:]
        else:
            pl = ph_ = np.zeros(1)
        S = pl.size
        tl = np.concatenate([e_[:-1], pl])
        th = np.concatenate([e_[1:], ph_])
        phl = np.hstack([rl, np.repeat(tail_lo, S, axis=1)])
        phh = np.hstack([rh, np.repeat(tail_hi, S, axis=1)])
        return tl, th, phl, phh

    def boxes(self, sl, alpha: float, T: np.ndarray):
        """(lo, hi) of the inputs z = (t, alpha, phi, phi', phi'', xi, xi', par) over the slabs ``sl`` and the tube T."""
        tl, th, phl, phh = sl
        S = tl.size
        lo = np.vstack([tl[None], np.full((1, S), alpha), phl, np.repeat(-T[:, None], S, axis=1),
                        np.repeat(self.par_box[0][:, None], S, axis=1)])
        hi = np.vstack([th[None], np.full((1, S), alpha), phh, np.repeat(T[:, None], S, axis=1),
                        np.repeat(self.par_box[1][:, None], S, axis=1)])
        return lo, hi


# ------------------------------------------------------------------ the LMI and its verification


def _lmi(M, Md, KP, KD, S, G, mu, sig, lam):
    """The matrix of (LMI), numerically, for one point of data (numpy arrays)."""
    n = M.shape[0]
    I = np.eye(n)
    X = np.block([[S, G @ M], [(G @ M).T, sig * M]])
    Pee = -_sym(G @ KP)
    Ped = 0.5 * (S - sig * KP.T + G @ Md - G @ KD)
    Pdd = sig * (-_sym(KD) + 0.5 * Md) + _sym(G @ M)
    Pxx = np.block([[Pee, Ped], [Ped.T, Pdd]]) + 0.5 * lam * X
    Pxw = np.vstack([0.5 * G, 0.5 * sig * I])
    return _sym(np.block([[Pxx, Pxw], [Pxw.T, -np.diag(mu)]]))


def _split(v, n):
    """data vector (4 n^2,) -> M, M', K_P, K_D (column-major vec, as CasADi stores them)."""
    return [v[k * n * n:(k + 1) * n * n].reshape(n, n, order="F") for k in range(4)]


def _norm2_up(R):
    """A rigorous-enough upper bound on the spectral norm of a nonnegative matrix."""
    return float(min(np.sqrt(np.abs(R).sum(axis=0).max() * np.abs(R).sum(axis=1).max()), np.linalg.norm(R)) * (1 + 1e-12))


def _affine_parts(fun, ndata):
    """Value at 0 and the coefficient matrices of an affine matrix function of a data vector."""
    z = fun(np.zeros(ndata))
    return z, np.stack([fun(np.eye(ndata)[i]) - z for i in range(ndata)])


def _verify_neg(fun, enc: _DataEnclosure, scale=None):
    """Per slab: an upper bound on lambda_max(D fun(data(z)) D) over the slab's box of z.

    fun is affine in the data: fun = Z + sum_i data_i L_i.  With the mean-value form of the data
    (:class:`_DataEnclosure`), fun(data(z)) = C + Delta with C = Z + sum_i dc_i L_i and, entrywise,

        |Delta| <= R = sum_i rc_i |L_i| + sum_k delta_k |sum_i Jm_ik L_i| + sum_k delta_k sum_i Jr_ik |L_i|,

    which keeps the entries of M moving together (the middle term), so lambda_max <= lambda_max(C) +
    ||R||_2 (Weyl), ||R||_2 <= sqrt(||R||_1 ||R||_inf).  D is a congruence (default diag(|C_ii|)^-1/2):
    it keeps every eigenvalue's sign and balances the units.  1e-10 ||.||_F covers the eigenvalue
    solver's rounding (backward stable: far below that).
    Returns (bound per slab, ||R||_2 bound per slab), in the scaled units.
    """
    nd = enc.dc.shape[0]
    z, Li = _affine_parts(fun, nd)
    aL = np.abs(Li)
    Lc = z[None] + np.einsum("is,ijk->sjk", enc.dc, Li)
    R = np.einsum("is,ijk->sjk", enc.rc, aL)
    R += np.einsum("ks,skjm->sjm", enc.delta, np.abs(np.einsum("iks,ijm->skjm", enc.Jm, Li)))
    R += np.einsum("ks,iks,ijm->sjm", enc.delta, enc.Jr, aL)
    if scale is None:
        dg = np.abs(np.einsum("sii->si", Lc))
        D = 1.0 / np.sqrt(np.maximum(dg, 1e-300 + 1e-30 * dg.max(axis=1, keepdims=True)))
    else:
        D = np.broadcast_to(np.asarray(scale, dtype=float), (Lc.shape[0], Lc.shape[1]))
    Lc = Lc * D[:, :, None] * D[:, None, :]
    R = R * D[:, :, None] * D[:, None, :]
    lam = np.linalg.eigvalsh(Lc)[:, -1]
    rn = np.array([_norm2_up(Rs) for Rs in R])
    return lam + rn + 1e-10 * (np.linalg.norm(Lc, axis=(1, 2)) + np.linalg.norm(R, axis=(1, 2))), rn


def _solve_sdp(samples, dbar, lam, weights, n, scale, eps, margin=0.3):
    """(S, G, mu, gamma) minimising sum_j weights_j gamma_j on sampled data, or None if infeasible."""
    import cvxpy as cp

    S = cp.Variable((n, n), symmetric=True)
    G = (cp.Variable() * np.eye(n)) if _SCALAR_G else cp.Variable((n, n))
    mu = cp.Variable(n, nonneg=True)
    gam = cp.Variable(2 * n)
    sig = cp.Variable(nonneg=True)
    I = np.eye(n)
    Dm = None if scale is None else np.diag(np.asarray(scale, dtype=float))
    cons = []
    lam_s = lam * (1.0 + margin)
    for v in samples:
        M, Md, KP, KD = _split(v, n)
        GM = G @ M
        X = cp.bmat([[S, GM], [GM.T, sig * M]])
        Pee = -(G @ KP + (G @ KP).T) / 2
        Ped = (S + G @ Md - G @ KD - sig * KP.T) / 2
        Pdd = (GM + GM.T) / 2 + sig * (0.5 * Md - _sym(KD))
        Pxx = cp.bmat([[Pee, Ped], [Ped.T, Pdd]]) + X * (lam_s / 2)
        Pxw = cp.vstack([G / 2, sig * (I / 2)])
        Lm = cp.bmat([[Pxx, Pxw], [Pxw.T, -cp.diag(mu) / (1.0 + margin)]])
        if scale is None:
            cons.append((Lm + Lm.T) / 2 << 0)
        else:  # in balanced units, with room for the verification's perturbation
            cons.append(Dm @ ((Lm + Lm.T) / 2) @ Dm << -eps * np.eye(3 * n))
        Xs = (X + X.T) / 2
        for j in range(2 * n):
            u = np.zeros((2 * n, 1))
            u[j] = 1.0
            cons.append(cp.bmat([[Xs, cp.Constant(u)], [cp.Constant(u.T), cp.reshape(gam[j], (1, 1), order="F")]]) >> 0)
    cons.append(mu @ ((dbar * (1.0 + margin)) ** 2) <= lam)
    prob = cp.Problem(cp.Minimize(weights @ gam), cons)
    try:
        prob.solve(solver="CLARABEL")
    except Exception:  # noqa: BLE001 - a failed solve is a reported fact, never a certificate
        return None
    if prob.status not in ("optimal", "optimal_inaccurate") or S.value is None:  # verified afterwards
        return None
    return S.value, G.value, np.maximum(mu.value, 0.0), np.asarray(gam.value), float(sig.value)


@dataclass
class EnergyResult:
    ok: bool
    tube: np.ndarray | None  # (2n,) bound on |e|, |e'| (quasi-static part plus xi)
    xi_tube: np.ndarray | None
    es_max: np.ndarray | None
    d_upper: np.ndarray | None
    lam: float | None
    V0: float | None
    slabs: int
    iterations: list
    reason: str
    seconds: float


@dataclass
class _DataEnclosure:
    """data(z) in [dc - rc, dc + rc] + J (z - c), J in [Jm - Jr, Jm + Jr], |z - c| <= delta (per slab)."""

    dc: np.ndarray  # (ndata, S)
    rc: np.ndarray
    Jm: np.ndarray  # (ndata, nz, S)
    Jr: np.ndarray
    delta: np.ndarray  # (nz, S)

    @property
    def finite(self) -> bool:
        return bool(all(np.all(np.isfinite(x)) for x in (self.dc, self.rc, self.Jm, self.Jr)))


def _data_boxes(loop: EnergyLoop, sl, alpha, T):
    lo, hi = loop.boxes(sl, alpha, T)
    dl, dh = loop.f_d.enclose(lo, hi)[:2]
    c = np.clip(lo + 0.5 * (hi - lo), lo, hi)
    nd, nz, S = loop.ndata, lo.shape[0], lo.shape[1]
    bl, bh = loop.iv_data.eval(np.hstack([c, lo]), np.hstack([c, hi]))
    cl, ch = bl[:nd, :S], bh[:nd, :S]
    Jl = bl[nd:, S:].reshape(nz, nd, S).transpose(1, 0, 2)  # column-major vec of the (nd, nz) Jacobian
    Jh = bh[nd:, S:].reshape(nz, nd, S).transpose(1, 0, 2)
    enc = _DataEnclosure(0.5 * (cl + ch), iv.up(0.5 * (ch - cl)), 0.5 * (Jl + Jh), iv.up(0.5 * (Jh - Jl)),
                         iv.up(np.maximum(hi - c, c - lo)))
    return lo, hi, np.maximum(np.abs(dl), np.abs(dh)), enc


def energy_fixed_point(loop: EnergyLoop, alpha: float, budget: float, x0_box=None, slabs: int = 128,
                       max_iter: int = 12, inflate: float = 0.2, seed: int = 0) -> EnergyResult:
    """Iterate tube -> (d, data) enclosure -> SDP -> verified bound until the bound lies strictly inside the tube.

    ``x0_box`` (2n,): |e(0)| <= e0, |e'(0)| <= de0 (a start off the reference); default a start on it.
    """
    t0 = time.perf_counter()
    n = loop.n
    rng = np.random.default_rng(seed)
    sl = loop.slabs(slabs)
    tl = sl[0]
    # the quasi-static error, rigorously over the slabs; at t = 0 it is zero (phi(0) = phi'(0) = 0)
    zl, zh = np.vstack([sl[0], np.full(tl.size, alpha), sl[2]]), np.vstack([sl[1], np.full(tl.size, alpha), sl[3]])
    el, eh = loop.f_es.enclose(zl, zh)[:2]
    es_max = iv.up(np.maximum(np.abs(el), np.abs(eh)).max(axis=1))
    x0 = np.zeros(2 * n) if x0_box is None else np.asarray(x0_box, dtype=float)
    xi0 = x0  # |xi(0)| = |e(0) - e_s(0)| = |e(0)|
    if not (np.all(np.isfinite(es_max)) and np.all(np.isfinite(xi0))):
        return EnergyResult(False, None, None, None, None, None, None, tl.size, [], "the quasi-static error could "
                            "not be enclosed", time.perf_counter() - t0)
    # the first tube: the size of the quasi-static error's own dynamics
    T = np.maximum(xi0, 0.2 * es_max) * (1.0 + inflate) + 1e-9
    its: list[dict] = []
    samples: list[np.ndarray] = []
    lam_best = None
    eps = 0.0
    why = "no self-consistent tube"
    for _k in range(max_iter):
        if time.perf_counter() - t0 > budget:
            why = f"time budget ({budget:g} s) spent"
            break
        lo, hi, dmag, enc = _data_boxes(loop, sl, alpha, T)
        dbar = iv.up(dmag.max(axis=1))
        if not (np.all(np.isfinite(dbar)) and enc.finite):
            why = "the error dynamics could not be enclosed over the tube"
            break
        gc = enc.dc
        # samples: slab centres at random corners of the tube, and the data boxes' centres
        pts = lo + rng.random(lo.shape) * (hi - lo)
        pts[5:5 + 2 * n] = np.sign(rng.standard_normal((2 * n, tl.size))) * T[:, None]
        vals = np.array(loop.num_data.map(tl.size)(pts))
        pick = np.linspace(0, tl.size - 1, min(tl.size, 24)).astype(int)
        base = [vals[:, i] for i in pick] + [gc[:, i] for i in pick[::2]]
        weights = 1.0 / np.maximum(T, 1e-12) ** 2
        sol = None
        # lam: a fraction of the designed loop's slowest rate (the SDP is solved for a few and the best kept)
        rate = float(np.min(np.abs(np.linalg.eigvals(np.block([[np.zeros((n, n)), np.eye(n)], [loop.K[:, :n],
                                                                                             loop.K[:, n:]]])).real)))
        cands = [lam_best] if lam_best else [rate * f for f in (0.02, 0.05, 0.12, 0.3)]
        scale = None
        for _round in range(5):
            best = None
            for lam in cands:
                s = _solve_sdp(base + samples, dbar, lam, weights, n, scale, eps)
                if s is not None and (best is None or weights @ s[3] < weights @ best[1][3]):
                    best = (lam, s)
            if best is None:
                if _DEBUG:
                    print("energy: SDP infeasible for", cands, "eps", eps)
                break
            lam, (Sm, Gm, mu, gam, sig) = best

            def fun(v, Sm=Sm, Gm=Gm, mu=mu, sig=sig, lam=lam):
                return _lmi(*_split(v, n), Sm, Gm, mu, sig, lam)

            if scale is None:  # balanced units: the ellipsoid's extents and the remainder's bounds
                scale = np.concatenate([np.sqrt(np.maximum(gam, 1e-300)), 1.0 / np.sqrt(np.maximum(mu, 1e-300))])
            w1, r1 = _verify_neg(fun, enc, scale)
            w2, r2 = _verify_neg(fun, enc)  # each congruence is a proof of its own: keep the better per slab
            worst, rnorm = np.minimum(w1, w2), r1
            if _DEBUG:
                _LAST.update(fun=fun, enc=enc, sol=best, T=T, dbar=dbar)
            bad = np.flatnonzero(worst >= 0.0)
            if _DEBUG:
                print("energy: lam", lam, "gamma", gam, "bad slabs", bad.size, "worst", worst.max(), "eps", eps,
                      "max ||R||", rnorm.max())
            if bad.size == 0:
                sol = best
                break
            samples += [gc[:, i] for i in bad[np.argsort(-worst[bad])][:8]]
            eps = max(eps, float(np.max(rnorm[bad])))
            cands = [lam]
        if sol is None:
            why = "no energy function found for the sampled inertias (the semidefinite program is infeasible)"
            its.append({"assumed": T.tolist(), "d_upper": dbar.tolist(), "lmi": "infeasible or not verified"})
            break
        lam, (Sm, Gm, mu, gam, sig) = sol
        lam_best = lam
        # gamma_j >= (X(M)^-1)_jj over every slab: [[X, u], [u^T, g]] >= 0, verified like the LMI
        g_ok = np.empty(2 * n)
        for j in range(2 * n):
            g = gam[j] * 1.02
            for _ in range(6):
                def bord(v, g=g, j=j, Sm=Sm, Gm=Gm, sig=sig):
                    M = _split(v, n)[0]
                    X = np.block([[Sm, Gm @ M], [(Gm @ M).T, sig * M]])
                    u = np.zeros((2 * n, 1))
                    u[j] = 1.0
                    return -_sym(np.block([[X, u], [u.T, np.array([[g]])]]))

                if np.all(_verify_neg(bord, enc)[0] < 0.0):
                    break
                g *= 1.5
            else:
                g = math.inf
            g_ok[j] = g
        if not np.all(np.isfinite(g_ok)):
            why = "the energy function is not shown positive definite over the tube"
            break
        # V(0) <= 1/2 |x0|^T (|X_c| + R) |x0| over the slab holding t = 0
        Mc0 = _split(enc.dc[:, 0], n)[0]
        Mr0 = _split(enc.rc[:, 0] + np.einsum("ik,k->i", np.abs(enc.Jm[:, :, 0]) + enc.Jr[:, :, 0], enc.delta[:, 0]), n)[0]
        Xc = np.block([[Sm, Gm @ Mc0], [(Gm @ Mc0).T, sig * Mc0]])
        Xr = np.block([[np.zeros((n, n)), np.abs(Gm) @ Mr0], [(np.abs(Gm) @ Mr0).T, sig * Mr0]])
        V0 = float(iv.up(0.5 * xi0 @ (np.abs(Xc) + Xr) @ xi0) * (1 + 1e-12))
        c = max(V0, 1.0)
        new = iv.up(np.sqrt(2.0 * g_ok * c) * (1 + 1e-12))
        its.append({"assumed": T.tolist(), "bound": new.tolist(), "d_upper": dbar.tolist(), "lambda": lam,
                    "V0": V0, "seconds": time.perf_counter() - t0})
        if np.all(new < T):
            tube = iv.up(es_max + new)
            return EnergyResult(True, tube, new, es_max, dbar, lam, V0, tl.size, its, "", time.perf_counter() - t0)
        if np.any(new > 10.0):
            why = "no self-consistent tube: the bound grows with the tube it assumes"
            break
        T = np.maximum(T, new) * (1.0 + inflate) + 1e-12
    else:
        why = f"no self-consistent tube after {max_iter} iterations"
    return EnergyResult(False, None, None, es_max, None, lam_best, None, tl.size, its, why, time.perf_counter() - t0)


def main() -> int:
    from rfl_codegen import load_robot
    from rfl_codegen.control.design import make_design

    exo = load_robot("exo4")
    de = make_design(exo)
    ref = ReferenceEnclosure("exo4", de, 10.0)
    loop = EnergyLoop(de, "taylor_pd", Uncertainty(), ref)
    r = energy_fixed_point(loop, 1.0, budget=300.0, slabs=512)
    print(f"exo4 Taylor-PD on (36): {'closed' if r.ok else 'not closed'}: {r.reason} ({r.seconds:.0f} s)")
    print(f"quasi-static error max |e_s|, |e_s'|: {np.array2string(r.es_max, precision=4)}")
    for k, it in enumerate(r.iterations):
        print(f"iteration {k}: " + ", ".join(f"{key} {np.array2string(np.asarray(v), precision=4)}"
                                             for key, v in it.items() if key != "seconds"))
    return 0


if __name__ == "__main__":
    import warnings

    warnings.filterwarnings("ignore")
    raise SystemExit(main())
