"""The orbit certificate: a validated enclosure of the loop's own trajectory, proved with an energy function.

The small-gain certificate (:mod:`.small_gain`) bounds the error by the worst response of the
*designed* loop to a bounded remainder.  Along the exoskeleton's reference (36) the loop the robot runs
has up to 23x different gains from the designed one (N = M(q)^-1 A has eigenvalues 0.23-5.4), and no
tube closes.  This certificate does not ask the designed loop to explain the error: it computes the
error the nonlinear loop actually makes and proves how far the true error can be from it.

1. **A computed orbit.**  The nominal closed loop is integrated (DOP853, tolerance 1e-12) from a start
   on the reference until it is periodic with the reference (or at rest, for a set-point).  Its error
   e*, e*' and e*'' at knots (1 ms apart while the start's transient lasts, 10 ms on the periodic orbit)
   define e_s(t): the quintic Hermite interpolant of those values, C^2 exactly (each piece is written
   in the Hermite basis of its two knots' values, so adjacent pieces agree in real arithmetic) and
   periodic after the transient (the last knot repeats the first of the period).  e_s(0) = e_s'(0) =
   0 for a start on the reference.  e_s is only a guess: nothing below assumes it is accurate.
2. **The exact error dynamics about it.**  With e = q_d - q, the law u = A_hat v + rho, v = ddq_d -
   K1 e - K2 e' (:class:`~.closed_loop.LawParts`) and the plant M ddq + h = u,

       M(q) e'' + K_D(q) e' + K_P(q) e = w,   K_P = -A_hat K1, K_D = -A_hat K2,
       w = (M - A_hat) ddq_d + h - rho,

   so xi = e - e_s obeys M xi'' + K_D xi' + K_P xi = d with d = w(q, dq, ddq_d) - M e_s'' - K_D e_s'
   - K_P e_s at q = q_d - e_s - xi: d is the defect of the computed orbit plus the change of w across
   the tube, enclosed rigorously on every piece (interval evaluation with outward rounding, the
   second-order Taylor form in t, the parameters and the tube: :class:`~.interval.function.TaylorForm2`;
   finer slabs where the tube does not close).
3. **An energy function with the true inertia.**  V = 1/2 xi'^T (s M(q)) xi' + 1/2 xi^T S xi + g xi^T
   M(q) xi', i.e. V = 1/2 x^T X x, X = [[S, g M], [g M, s M]].  Along the loop V' is affine in (M, M',
   K_P, K_D).  If

       [[Psi(M, M', K_P, K_D) + lam/2 X(M), Psi_xd], [Psi_xd^T, -diag(mu)]] <= 0        (LMI)

   on the region, then V' + lam V <= sum_k mu_k d_k^2 <= lam (with sum_k mu_k dbar_k^2 = lam): V <=
   max(V(0), 1) for all time, and |xi_j| <= sqrt(2 gamma_j max(V(0), 1)), gamma_j >= (X^-1)_jj.
   (s, S, g, mu, gamma) come from a semidefinite program (Clarabel) on sampled data; the LMI
   and the gamma bounds are then *verified* on every slab: the LMI is affine in the data, the data
   has a centred form in (t, xi, xi'), so over a slab it is a centre matrix plus a perturbation
   bounded entrywise by R, and lambda_max(centre) + ||R||_2 < 0 proves it (Weyl).
4. **A closed tube.**  The tube of xi is iterated until the bound is strictly inside the tube it
   assumed; then |e_j| <= max_t |e_s,j| + xi_bar_j for all time.

The result is as rigorous as the small-gain one, and much tighter when it applies, but it is a
certificate of one plant: under ``--uncertainty`` the orbit is the nominal plant's and d carries the
parameters' whole effect, so the tube is that of the worst-case energy bound.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..control.design import Design
from ..model.uncertain import Uncertainty
from .closed_loop import ReferenceEnclosure, law_parts
from .interval import ops as iv
from .interval.function import CentredForm, IntervalFunction, TaylorForm2, require_degenerate, varying_inputs
from .tube import Budget, BudgetSpent, Outcome

__all__ = ["OrbitLoop", "OrbitResult", "certify_orbit"]


# ------------------------------------------------------------------ the LMI, its SDP and its verification


def _sym(X):
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def _blk(a, b, c, d):
    """[[a, b], [c, d]] over the last two axes (leading axes broadcast): np.block for batches."""
    lead = np.broadcast_shapes(a.shape[:-2], b.shape[:-2], c.shape[:-2], d.shape[:-2])
    a, b, c, d = (np.broadcast_to(x, lead + x.shape[-2:]) for x in (a, b, c, d))
    return np.concatenate([np.concatenate([a, b], axis=-1), np.concatenate([c, d], axis=-1)], axis=-2)


def _col(x):
    """A scalar (or a batch of them, shape (B,)) as an (.., 1, 1) factor of matrices."""
    return np.asarray(x, dtype=float)[..., None, None]


def lmi_matrix(M, Md, KP, KD, S, g, mu, s, lam):
    """The matrix of (LMI) at one point of data (numpy), for V = 1/2 x^T [[S, g M], [g M, s M]] x.

    The variables may be batches (S (B, n, n), g and s (B,), mu (B, n)): the matrices of each, (B, 3n, 3n)."""
    n = M.shape[0]
    I = np.eye(n)
    g, s, mu = _col(g), _col(s), np.asarray(mu, dtype=float)
    X = _X(M, S, g, s)
    Pee = -g * _sym(KP)
    Ped = 0.5 * (S - s * KP.T + g * Md - g * KD)
    Pdd = s * (-_sym(KD) + 0.5 * Md) + g * M
    Pxx = _blk(Pee, Ped, np.swapaxes(Ped, -1, -2), Pdd) + 0.5 * lam * X
    Pxw = np.concatenate(np.broadcast_arrays(0.5 * g * I, 0.5 * s * I), axis=-2)
    return _sym(_blk(Pxx, Pxw, np.swapaxes(Pxw, -1, -2), -mu[..., :, None] * I))


def split_data(v, n):
    """data vector (4 n^2,) -> M, M', K_P, K_D (column-major vec, as CasADi stores them)."""
    return [np.asarray(v[k * n * n:(k + 1) * n * n]).reshape(n, n, order="F") for k in range(4)]



@dataclass
class DataEnclosure:
    """data(z) in [dc - rc, dc + rc] + J (z - c), J in [Jm - Jr, Jm + Jr], |z - c| <= delta, per slab."""

    dc: np.ndarray  # (ndata, S)
    rc: np.ndarray
    Jm: np.ndarray  # (ndata, nz, S)
    Jr: np.ndarray
    delta: np.ndarray  # (nz, S)

    @property
    def finite(self) -> bool:
        return bool(all(np.all(np.isfinite(x)) for x in (self.dc, self.rc, self.Jm, self.Jr, self.delta)))

    def radius(self) -> np.ndarray:
        """Entrywise half-width of the data over each slab, (ndata, S)."""
        return iv.up(self.rc + np.einsum("iks,ks->is", np.abs(self.Jm) + self.Jr, self.delta))


#: Seconds of work per chunk of an enclosure, between two checks of the budget.
CHUNK_SECONDS = 2.0


def _chunks(S: int, budget: Budget | None = None, first: int = 512):
    """Column ranges covering S slabs, checking ``budget`` before each (:class:`~.tube.BudgetSpent`); after the first
    ``first`` slabs each chunk is sized from the time the last one took, to about :data:`CHUNK_SECONDS` (a slab of a
    6-DOF arm under a parameter box costs 100 times one of the pendulum)."""
    if S == 0:
        if budget is not None:
            budget.check()
        yield slice(0, 0)
        return
    a, size = 0, min(first, S)
    while a < S:
        if budget is not None:
            budget.check()
        b = min(a + size, S)
        t0 = time.perf_counter()
        yield slice(a, b)
        per = (time.perf_counter() - t0) / (b - a)
        size = S if per <= 0.0 else int(min(S, max(64, CHUNK_SECONDS / per)))
        a = b


def enclose_data(f: IntervalFunction, nd: int, lo, hi, wrt=None, budget: Budget | None = None,
                 second=None) -> DataEnclosure:
    """The mean-value form of data(z) over boxes [lo, hi]; f evaluates [data; vec(d data / dz[wrt])].

    ``wrt``: the inputs the Jacobian is taken with respect to (default: all); the boxes must be points in the
    others (checked), so the form is data(c) + J (z - c) over those alone, and the enclosure's Jacobian and
    delta have a row per input of ``wrt``.  With a ``budget``, the boxes go in chunks (:func:`_chunks`) with the
    budget checked before each (:class:`~.tube.BudgetSpent`).

    ``second`` = (u, H): inputs u (of ``wrt``) taken to second order, H the interval program of the upper triangle
    of each data entry's Hessian in u (rows: entry-major, then the pairs a <= b of ``np.triu_indices``).  Then

        data(u, v) = data(c_u, v) + J_u(c_u, v) (u - c_u) + 1/2 (u - c_u)^T H(X) (u - c_u)      (Taylor in u)
        data(c_u, v) = data(c) + J_v(c_u, X_v) (v - c_v)                                          (mean value in v)

    so the Jacobian (every column) is enclosed over the box with u at its centre, and the remainder's bound
    1/2 sum_ab |H_ab(X)| delta_a delta_b goes into rc.  Where data's first-order terms in u nearly cancel across
    large ones (the LMI's stiffness along a family of orbits parametrised by the plant: the orbit's sensitivities
    to the parameters solve the variational equation), J_u over the whole box loses the cancellation: on a 3-link
    arm under mass=0.05, J_u's radius is 100x its sampled spread, the form above 10x below it.
    """
    if budget is not None:
        parts = [enclose_data(f, nd, lo[:, cols], hi[:, cols], wrt, second=second)
                 for cols in _chunks(lo.shape[1], budget)]
        return DataEnclosure(*(np.concatenate([getattr(p, k) for p in parts], axis=-1)
                               for k in ("dc", "rc", "Jm", "Jr", "delta")))
    wrt, fixed = varying_inputs(lo.shape[0], wrt)
    require_degenerate(lo, hi, fixed, "enclose_data")
    c = np.clip(lo + 0.5 * (hi - lo), lo, hi)
    S = lo.shape[1]
    nz = wrt.size
    blo, bhi = lo, hi
    if second is not None:
        u = np.asarray(second[0], dtype=int)
        if not np.all(np.isin(u, wrt)):
            raise ValueError("enclose_data: the second-order inputs must be among wrt")
        blo, bhi = lo.copy(), hi.copy()
        blo[u], bhi[u] = c[u], c[u]
    bl, bh = f.eval(np.hstack([c, blo]), np.hstack([c, bhi]))
    cl, ch = bl[:nd, :S], bh[:nd, :S]
    Jl = bl[nd:, S:].reshape(nz, nd, S).transpose(1, 0, 2)  # column-major vec of the (nd, nz) Jacobian
    Jh = bh[nd:, S:].reshape(nz, nd, S).transpose(1, 0, 2)
    rc = iv.up(0.5 * (ch - cl))
    if second is not None:
        hl, hh = second[1].eval(lo, hi)
        iu, ju = np.triu_indices(u.size)
        habs = iv.mag(hl, hh).reshape(nd, iu.size, S)
        habs[~np.isfinite(habs)] = np.inf
        du = iv.up(np.maximum(hi[u] - c[u], c[u] - lo[u]))  # (nu, S)
        # 1/2 sum_ab H_ab da db over the upper triangle: the diagonal's 1/2, each off-diagonal pair twice
        w = iv.up(np.where(iu == ju, 0.5, 1.0)[:, None] * iv.up(du[iu] * du[ju]))  # (npair, S)
        r2 = iv.up(np.einsum("ips,ps->is", habs, w) * (1 + 1e-12))
        rc = iv.up(rc + r2)
    return DataEnclosure(0.5 * (cl + ch), rc, 0.5 * (Jl + Jh), iv.up(0.5 * (Jh - Jl)),
                         iv.up(np.maximum(hi[wrt] - c[wrt], c[wrt] - lo[wrt])))


def _affine_parts(fun, nd):
    z = fun(np.zeros(nd))
    return z, np.stack([fun(np.eye(nd)[i]) - z for i in range(nd)])


#: Most directions of a slab's box whose vertices :func:`verify_negative` enumerates (2^m eigenvalue problems a slab).
VERTEX_DIRECTIONS = 6


def verify_negative(fun, enc: DataEnclosure, vertices: int = VERTEX_DIRECTIONS, witnesses: dict | None = None):
    """Per slab, an upper bound on lambda_max(D fun(data(z)) D) over the slab (negative: proved there).

    ``fun`` is affine in the data: fun = Z + sum_i data_i L_i.  With the centred form of the data,
    fun(data(z)) = C + sum_k (z_k - c_k) G_k + E, G_k = sum_i Jm_ik L_i, and entrywise

        |sum_k (z_k - c_k) G_k| <= sum_k delta_k |G_k|,
        |E| <= R_E = sum_i rc_i |L_i| + sum_k delta_k sum_i Jr_ik |L_i|

    (G_k keeps the entries of M that move together coherent), so lambda_max <= lambda_max(C) + ||R||_2 with
    R = sum_k delta_k |G_k| + R_E by Weyl's inequality.  D = diag(|C_ii|)^-1/2 is a congruence: it keeps
    each eigenvalue's sign and balances the units.  A margin of 1e-10 ||.||_F covers the rounding of
    the (backward stable) eigenvalue solver and of forming C and R.

    On a slab where that bound is not negative, the ``vertices`` directions k with the largest delta_k ||G_k||
    (up to :data:`VERTEX_DIRECTIONS`, typically the plant's parameters, whose G_k are indefinite: Weyl charges
    each in full although it moves the top eigenvalue little) are taken exactly instead: lambda_max is convex in
    the matrix, so over the box of those z_k its affine part C + sum_k (z_k - c_k) G_k has its largest eigenvalue
    at a vertex, and

        lambda_max <= max over the 2^m vertices of lambda_max(C + sum_k +-delta_k G_k) + ||R_E + rest||_2

    with the other directions in ``rest`` as above.  The smaller of the two bounds is returned.

    ``witnesses``: a dict that receives, for each slab left unproved, a data vector of the slab's box (its centred
    form's linear part at a corner: the signs of the enumerated vertex with the largest eigenvalue, the others by
    v^T G_k v, v its top eigenvector), where the matrix is largest to first order: a sample for the next SDP.
    """
    nd = enc.dc.shape[0]
    z, Li = _affine_parts(fun, nd)
    used = np.flatnonzero(np.any(Li != 0.0, axis=(1, 2)))  # data entries the matrix depends on
    Li = Li[used]
    aL = np.abs(Li)
    live = np.flatnonzero(np.any(enc.delta > 0.0, axis=1))  # inputs that vary over some slab (t, xi, xi', par)
    dc, rc = enc.dc[used], enc.rc[used]
    Jm, Jr, delta = enc.Jm[used][:, live], enc.Jr[used][:, live], enc.delta[live]
    C = z[None] + np.einsum("is,ijk->sjk", dc, Li, optimize=True)
    RE = np.einsum("is,ijk->sjk", rc, aL, optimize=True)
    RE += np.einsum("is,ijm->sjm", np.einsum("ks,iks->is", delta, Jr), aL, optimize=True)
    coh = np.einsum("iks,ijm->skjm", Jm, Li, optimize=True)  # (S, k, m, m): G_k per slab
    dG = np.abs(coh) * delta.T[:, :, None, None]  # delta_k |G_k|
    R = RE + dG.sum(axis=1)
    dg = np.abs(np.einsum("sii->si", C))
    D = 1.0 / np.sqrt(np.maximum(dg, 1e-300 + 1e-30 * dg.max(axis=1, keepdims=True)))
    DD = D[:, :, None] * D[:, None, :]
    C, R, RE = C * DD, R * DD, RE * DD

    def fro(A):
        return np.sqrt((A * A).sum(axis=(-2, -1)))

    def norm2(A):  # an upper bound on ||A||_2 of entrywise non-negative matrices
        return np.minimum(np.sqrt(A.sum(axis=-2).max(axis=-1) * A.sum(axis=-1).max(axis=-1)), fro(A)) * (1 + 1e-12)

    top = np.linalg.eigvalsh(C)[:, -1]
    out = top + norm2(R) + 1e-10 * (fro(C) + fro(R))
    mmax = min(int(vertices), live.size)
    last = None  # the last stage's (slabs, directions, delta_k G_k of them, signs, vertex of the top eigenvalue)
    for m in sorted({min(2, mmax), min(4, mmax), mmax} - {0}):  # 4, 16, then 64 vertices, on the slabs still open
        bad = np.flatnonzero(out >= 0.0)
        if not bad.size:
            break
        Gb = coh[bad] * delta.T[bad][:, :, None, None] * DD[bad][:, None]  # delta_k G_k, scaled, (B, k, m, m)
        pick = np.argsort(-fro(Gb), axis=1)[:, :m]  # per slab, the directions taken exactly
        take = np.zeros(Gb.shape[:2], dtype=bool)
        np.put_along_axis(take, pick, True, axis=1)
        rest = RE[bad] + np.where(take[:, :, None, None], 0.0, dG[bad] * DD[bad][:, None]).sum(axis=1)
        Gp = np.take_along_axis(Gb, pick[:, :, None, None], axis=1)  # (B, m, m, m)
        signs = np.array(np.meshgrid(*([[-1.0, 1.0]] * m), indexing="ij")).reshape(m, -1).T  # (2^m, m)
        best = np.full(bad.size, -np.inf)
        arg = np.zeros(bad.size, dtype=int)
        for chunk in np.array_split(np.arange(bad.size), max(1, bad.size * signs.shape[0] // 20000)):
            V = C[bad[chunk]][:, None] + np.einsum("vk,bkij->bvij", signs, Gp[chunk], optimize=True)
            tops = np.linalg.eigvalsh(V)[..., -1]
            best[chunk], arg[chunk] = tops.max(axis=1), tops.argmax(axis=1)
        refined = best + norm2(rest) + 1e-10 * (fro(C[bad]) + fro(Gp).sum(axis=1) + fro(rest))
        out[bad] = np.minimum(out[bad], refined)
        last = (bad, pick, Gb, signs, arg)
    if witnesses is not None:
        _witnesses(witnesses, np.flatnonzero(out >= 0.0), C, last, enc, live)
    return out


def _witnesses(into: dict, still, C, last, enc: DataEnclosure, live) -> None:
    """:func:`verify_negative`'s ``witnesses`` for the slabs ``still`` unproved, from its last stage ``last``
    (those slabs are among its slabs): the enumerated directions at the vertex of the top eigenvalue found there,
    the others by the sign of v^T G_k v, v the top eigenvector at that vertex."""
    if not still.size:
        return
    if last is None:  # no direction varies: the centre is the only point
        for s in still:
            into[int(s)] = enc.dc[:, s].copy()
        return
    slabs, pick, Gb, signs, arg = last
    pos = np.searchsorted(slabs, still)
    G, pk, chosen = Gb[pos], pick[pos], signs[arg[pos]]  # (B, k, m, m), (B, mm), (B, mm)
    Vb = C[still] + np.einsum("bk,bkij->bij", chosen, np.take_along_axis(G, pk[:, :, None, None], axis=1))
    v = np.linalg.eigh(Vb)[1][..., -1]  # (B, m)
    sg = np.where(np.einsum("bi,bkij,bj->bk", v, G, v) >= 0.0, 1.0, -1.0)
    np.put_along_axis(sg, pk, chosen, axis=1)
    for i, s in enumerate(still):
        into[int(s)] = enc.dc[:, s] + enc.Jm[:, live, s] @ (sg[i] * enc.delta[live, s])


def _svec(A: np.ndarray) -> np.ndarray:
    """Clarabel's PSD-triangle vector of a symmetric matrix: the upper triangle by columns, off-diagonals times
    sqrt(2) (so that inner products are kept)."""
    d = A.shape[-1]
    iu, ju = np.triu_indices(d)
    order = np.lexsort((iu, ju))  # column-major
    iu, ju = iu[order], ju[order]
    scale = np.where(iu == ju, 1.0, math.sqrt(2.0))
    return A[..., iu, ju] * scale


def _affine_columns(fun, nv: int):
    """fun(x) affine in x (nv,): its value at 0 and the change per unit of each variable (numpy arrays)."""
    f0 = fun(np.zeros(nv))
    return f0, [fun(np.eye(nv)[i]) - f0 for i in range(nv)]


def solve_sdp(samples, dbar, lam, weights, n, margin=0.3, starts=(), status: list | None = None,
              time_limit: float | None = None):
    """(S, g, mu, gamma, s) minimising weights . gamma on sampled data, or None (``status``, a list: the
    solver's status is appended to it).

    The LMI is imposed with lam (1 + margin), mu / (1 + margin) and dbar (1 + margin), which leaves
    room for the verification's perturbation between samples.  ``starts``: pairs (x0, M) of start states
    (in the program's scaled units) and the inertia there, each constrained to V(x0) = 1/2 x0^T X(M) x0
    <= 1 / (1 + margin), so that the level set V <= 1 holds the starts (every phase of a periodic
    reference); V(t0) is then verified rigorously over the slabs (``_start_level``), never taken from here.
    ``time_limit`` (seconds): the solver stops there (status ``MaxTime``, no solution): a 7-joint solve takes
    tens of seconds, which no budget check between solves can cut short.

    The program goes to Clarabel in its own conic form (every constraint is affine in the variables, so its
    columns are the matrices' changes per unit of each variable): building it through a modelling layer took
    90% of the certificate's time.  Nothing of the solution is trusted: the LMI, the gamma bounds and the
    level are verified afterwards.

    The program is solved in joint coordinates scaled by D = diag(mean M_jj)^-1/2 (xi = D zeta): the error
    dynamics become (D M D) zeta'' + (D K_D D) zeta' + (D K_P D) zeta = D w, the same LMI in the scaled data, and
    its energy functions map one to one onto the original family (S = D^-1 S~ D^-1, mu_k = mu~_k D_k^2, gamma_j
    = D_j^2 gamma~_j), so the feasible set is unchanged.  Without it a PUMA, whose wrist inertias are 1e-5 of the
    shoulder's, stopped Clarabel with a numerical error at every lambda.
    """
    Dm = np.mean([np.diag(split_data(v, n)[0]) for v in samples], axis=0) if samples else np.ones(n)
    if not np.all(np.isfinite(Dm)) or np.any(Dm <= 0.0):
        return None
    Dv = 1.0 / np.sqrt(Dm)
    DD = np.outer(Dv, Dv)
    scaled = [np.concatenate([(X * DD).ravel(order="F") for X in split_data(v, n)]) for v in samples]
    Dx = np.concatenate([Dv, Dv])
    out = _solve_sdp_scaled(scaled, np.asarray(dbar, dtype=float) * Dv, lam, np.asarray(weights) * Dx ** 2, n,
                            margin, [(np.asarray(x0) / Dx, M * DD) for x0, M in starts], status,
                            time_limit=time_limit)
    if out is None:
        return None
    S, g, mu, gam, s_ = out
    return S / DD, g, mu * Dv ** 2, gam * Dx ** 2, s_


#: Up to this many joints the SDP bounds gamma through one common matrix (``_solve_sdp_scaled(common=)``).
COMMON_GAMMA_MAX_JOINTS = 4


def _solve_sdp_scaled(samples, dbar, lam, weights, n, margin, starts, status, common: bool | None = None,
                      time_limit: float | None = None):
    """:func:`solve_sdp` on data already scaled.

    ``common``: bound gamma through one matrix Y <= X(M) at every sample, gamma_j >= (Y^-1)_jj >= (X(M)^-1)_jj
    (one 2n x 2n cone per sample and 2n bordered ones in all), instead of 2n bordered (2n + 1)-cones per sample:
    a restriction of the program (its gammas can only be larger; on exo4 (36) the bound is the same to 1e-4).
    Default: up to :data:`COMMON_GAMMA_MAX_JOINTS` joints, where Clarabel solves it 3-4x faster (exo4's paper
    run: 0.6 s a solve against 1.9); from 5 joints on it is slower than the bordered cones (the common matrix
    couples every cone: 22 s against 15 on a 6-joint arm)."""
    import clarabel
    import scipy.sparse as sp

    if common is None:
        common = n <= COMMON_GAMMA_MAX_JOINTS
    iu, ju = np.triu_indices(n)
    nS = iu.size
    m2 = 2 * n
    iy, jy = np.triu_indices(m2)
    # x = [S (upper triangle), g, s, mu (n), gamma (2n)] (+ Y (upper triangle) with ``common``)
    i_g, i_s, i_mu, i_gam = nS, nS + 1, nS + 2, nS + 2 + n
    i_Y = i_gam + 2 * n
    nv = i_Y + (iy.size if common else 0)
    lam_s = lam * (1.0 + margin)

    def unpack(x):
        """The variables of x (nv,), or of a batch (B, nv): S (.., n, n), g, s, mu (.., n), gamma (.., 2n)."""
        S = np.zeros(x.shape[:-1] + (n, n))
        S[..., iu, ju] = x[..., :nS]
        S[..., ju, iu] = x[..., :nS]
        return S, x[..., i_g], x[..., i_s], x[..., i_mu:i_gam], x[..., i_gam:i_Y]

    rows_A, rhs, cones = [], [], []
    units = np.vstack([np.zeros(nv), np.eye(nv)])  # x = 0 and each variable alone, one batch
    Y_u = None
    if common:
        Y_u = np.zeros((nv + 1, m2, m2))
        Y_u[:, iy, jy] = units[:, i_Y:]
        Y_u[:, jy, iy] = units[:, i_Y:]

    def psd(fun):
        """fun(x) >= 0 (a symmetric matrix affine in x, evaluated on a batch of x): s = b - A x, s = svec(fun(x))."""
        F = fun(units)
        f0, cols = F[0], F[1:] - F[0]
        rows_A.append(-_svec(cols).T)
        rhs.append(_svec(f0))
        cones.append(clarabel.PSDTriangleConeT(f0.shape[0]))

    S_u, g_u, s_u, _, gam_units = unpack(units)  # each variable's part of the batch ``units``

    def gamma_cones(B_u):
        """gamma_j >= (B^-1)_jj for each j, B affine in x (given on the batch ``units``)."""
        for j in range(2 * n):
            psd(lambda _x, j=j: _bordered(B_u, j, gam_units[:, j]))

    def nonneg(fun):
        """fun(x) >= 0 componentwise (affine in x)."""
        f0, cols = _affine_columns(lambda x: np.atleast_1d(fun(x)), nv)
        rows_A.append(-np.stack(cols, axis=1))
        rhs.append(f0)
        cones.append(clarabel.NonnegativeConeT(f0.size))

    for v in samples:
        M, Md, KP, KD = split_data(v, n)

        def neg_lmi(x, M=M, Md=Md, KP=KP, KD=KD):
            S, g, s_, mu, _ = unpack(x)
            return -lmi_matrix(M, Md, KP, KD, S, g, mu / (1.0 + margin), s_, lam_s)

        psd(neg_lmi)
        X_u = _X(M, S_u, _col(g_u), _col(s_u))  # (nv + 1, 2n, 2n)
        if common:
            psd(lambda _x, X_u=X_u: X_u - Y_u)
        else:
            gamma_cones(X_u)
    if common:
        gamma_cones(Y_u)
    w = (np.asarray(dbar, dtype=float) * (1.0 + margin)) ** 2
    nonneg(lambda x: np.concatenate([[lam - w @ unpack(x)[3], unpack(x)[2]], unpack(x)[3]]))
    for x0, M in starts:
        e, de = np.asarray(x0[:n]), np.asarray(x0[n:])

        def v0(x, e=e, de=de, M=M):
            S, g, s_, _, _ = unpack(x)
            return 1.0 / (1.0 + margin) - 0.5 * (e @ S @ e + 2.0 * g * float(e @ M @ de) + s_ * float(de @ M @ de))

        nonneg(v0)
    A = sp.csc_matrix(np.vstack(rows_A))
    b = np.concatenate(rhs)
    q = np.zeros(nv)
    q[i_gam:i_Y] = weights
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # 1e-6 rather than Clarabel's 1e-8: the constraints carry a 30% margin and nothing of the solution is trusted
    # (exo4 (36): 40% fewer iterations, the bound the same to 3e-5)
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-6
    if time_limit is not None:
        settings.time_limit = float(max(time_limit, 0.05))
    try:
        sol = clarabel.DefaultSolver(sp.csc_matrix((nv, nv)), q, A, b, cones, settings).solve()
    except Exception as exc:  # noqa: BLE001 - a failed solve is a reported fact, never a certificate
        if status is not None:
            status.append(f"solver error {type(exc).__name__}")
        return None
    if status is not None:
        status.append(str(sol.status))
    if str(sol.status) not in ("Solved", "AlmostSolved"):  # verified afterwards either way
        return None
    x = np.asarray(sol.x, dtype=float)
    if not np.all(np.isfinite(x)):
        return None
    S, g, s_, mu, gam = unpack(x)
    return S, float(g), np.maximum(mu, 0.0), gam, float(max(s_, 0.0))


def _X(M, S, g, s):
    """X = [[S, g M], [g M, s M]] (g, s scalars, or (B, 1, 1) factors with S (B, n, n))."""
    g, s = np.asarray(g, dtype=float), np.asarray(s, dtype=float)
    return _blk(np.asarray(S, dtype=float), g * M, g * M, s * M)


def _bordered(X, j: int, gam):
    """[[X, u_j], [u_j^T, gam]] over the last two axes (X (.., m, m), gam a scalar or (..,)): positive
    semidefinite with X > 0 exactly when gam >= (X^-1)_jj."""
    X = np.asarray(X, dtype=float)
    u = np.zeros(X.shape[:-1] + (1,))
    u[..., j, 0] = 1.0
    return _sym(_blk(X, u, np.swapaxes(u, -1, -2), np.asarray(gam, dtype=float)[..., None, None]))


def verified_gammas(sol, enc: DataEnclosure, n: int, tries: int = 8, bisect: int = 3,
                    budget: Budget | None = None) -> np.ndarray:
    """gamma_j >= (X(M)^-1)_jj on every slab, proved as [[X, u_j], [u_j^T, gamma_j]] >= 0 (inf where not); from
    the solver's value up by 1.5x steps, the last step narrowed by ``bisect`` geometric bisections (to 1.05x).
    With a ``budget``, it is checked before each verification (:class:`~.tube.BudgetSpent`): on a 7-joint arm one
    takes seconds."""
    S, g, _mu, gam, s = sol
    out = np.empty(2 * n)
    # the start: the solver's gamma, or (X^-1)_jj at the slab centres where that is larger (the SDP sees samples
    # only; a guess, proved below)
    nn = n * n
    Mc = enc.dc[:nn].reshape(n, n, -1, order="F").transpose(2, 0, 1)
    with np.errstate(all="ignore"):
        try:
            Xi = np.linalg.inv(_X(Mc, np.broadcast_to(S, Mc.shape), g, s))
            at_centres = np.max(np.diagonal(Xi, axis1=1, axis2=2), axis=0)
        except np.linalg.LinAlgError:
            at_centres = np.zeros(2 * n)
    at_centres = np.where(np.isfinite(at_centres), at_centres, 0.0)
    def proved(j, gj):
        if budget is not None:
            budget.check()

        def bord(v):
            return -_bordered(_X(split_data(v, n)[0], S, g, s), j, gj)

        return bool(np.all(verify_negative(bord, enc) < 0.0))

    for j in range(2 * n):
        gj = max(float(gam[j]), float(at_centres[j]), 1e-300) * 1.02
        failed = None  # the largest gamma tried that was not proved
        for _ in range(tries):
            if proved(j, gj):
                break
            failed, gj = gj, gj * 1.5
        else:
            gj = math.inf
        if failed is not None and math.isfinite(gj):  # a 1.5x step: narrow it (geometric bisection, 3 steps)
            for _ in range(bisect):
                mid = math.sqrt(failed * gj)
                if proved(j, mid):
                    gj = mid
                else:
                    failed = mid
        out[j] = gj
    return out


# ------------------------------------------------------------------ the computed orbit


@dataclass
class Orbit:
    """Knots of the computed error: times, and e, e', e'' at each (K, n); the periodic part starts at t_b.

    Under a parameter box the orbit is a family, a Taylor polynomial in the live parameters ``live`` about
    ``par0``: ``sens`` holds the knots' coefficients for e, e', e'' (each (K, n, C)), one column per monomial of
    ``basis``, and e_s(t; par) = e_s(t; par0) + sum_c phi_c(par - par0) sens_c(t) with phi_(l,) = dp_l (the
    first-order forward sensitivities d e / d par_l) and, at ``order`` 2, phi_(l, m) = dp_l dp_m for l < m and
    phi_(l, l) = dp_l^2 / 2 (the second-order ones d^2 e / d par_l d par_m), all integrated with the loop.
    """

    t: np.ndarray
    e: np.ndarray
    de: np.ndarray
    dde: np.ndarray
    t_b: float
    period: float | None
    settle: float  # max |x(t) - x(t + P)| (or - x_end) past t_b, as integrated
    seconds: float
    sens: tuple | None = None
    live: np.ndarray | None = None
    par0: np.ndarray | None = None  # the live parameters' values (in the order of live) the family expands about
    basis: tuple = ()  # the monomials of sens's columns: (l,) or (l, m), positions in live

    def restrict(self, k: int) -> Orbit:
        """The knots from the k-th on."""
        sens = None if self.sens is None else tuple(x[k:] for x in self.sens)
        return Orbit(self.t[k:], self.e[k:], self.de[k:], self.dde[k:], self.t_b, self.period, self.settle,
                     self.seconds, sens, self.live, self.par0, self.basis)


def taylor_basis(L: int, order: int) -> tuple:
    """The monomials of a Taylor polynomial in L parameters without its constant: (l,) for each, and at order 2
    (l, m) for l <= m."""
    if order not in (1, 2):
        raise ValueError(f"the orbit's Taylor order in the parameters must be 1 or 2, got {order}")
    first = tuple((l,) for l in range(L))
    return first if order == 1 else first + tuple((l, m) for l in range(L) for m in range(l, L))


def monomial(term: tuple, dp):
    """phi_term(dp): dp_l, dp_l dp_m (l < m) or dp_l^2 / 2 (the Taylor coefficients are plain derivatives)."""
    if len(term) == 1:
        return dp[term[0]]
    l, m = term
    return dp[l] * dp[m] if l != m else 0.5 * dp[l] * dp[l]


def _buffered(f: ca.Function):
    """``f(t, x)`` (a scalar and a dense vector in, one dense vector out) as a Python callable through CasADi's
    buffer interface: the same evaluation as ``f(t, x)``, without the conversions of each call (4 us a call
    instead of 50 on exo4's loop; DOP853 at 1e-12 makes 200,000 of them)."""
    if not (f.sparsity_in(1).is_dense() and f.sparsity_out(0).is_dense()):
        raise ValueError(f"_buffered: {f.name()} needs a dense input and output")
    buf, run = f.buffer()
    t_in = np.zeros(1)
    x_in = np.zeros(f.nnz_in(1))
    out = np.zeros(f.nnz_out(0))
    buf.set_arg(0, memoryview(t_in))
    buf.set_arg(1, memoryview(x_in))
    buf.set_res(0, memoryview(out))

    def call(t, x):
        t_in[0] = t
        x_in[:] = x
        run()
        return out.copy()

    call.keep = (f, buf, t_in, x_in, out)  # the buffer holds raw pointers into these: they live as long as call
    return call


#: Where the integration of an orbit along a periodic reference may stop, in periods (the last is its end).
ORBIT_STAGES = (1.25, 1.5, 2.0, 3.0)


class _Staged:
    """The dense outputs of consecutive ``solve_ivp`` stages as one: ``sol(t)`` from the stage holding each t."""

    def __init__(self, stages: list):
        self.stages = stages
        self.ends = np.array([s.t[-1] for s in stages])

    def sol(self, ts):
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        k = np.minimum(np.searchsorted(self.ends, ts), len(self.stages) - 1)
        out = None
        for i in np.unique(k):
            at = k == i
            v = self.stages[int(i)].sol(ts[at])
            if out is None:
                out = np.empty((v.shape[0], ts.size))
            out[:, at] = v
        return out


def blocks_of(n: int, P: int, order: int) -> list:
    """The blocks of the integrated state judged on their own scale when settling: x, its first-order sensitivities,
    the second-order ones (the family of orbits settles when they do, and a family cut off while they still move
    leaves its whole transient in d)."""
    return [slice(0, 2 * n)] + ([slice(2 * n, 2 * n * (1 + P))] if P else []) \
        + ([slice(2 * n * (1 + P), None)] if P and order == 2 else [])


def _settled_at(sol, T_end: float, Pd, blocks, quarter: bool = False):
    """(t_b, settle) of an integration over [0, T_end]: the loop is within 1e-9 (each block relative to its size) of
    itself a period later (or of its end state, without a period) from t_b on, on a 10 ms grid; settle is the state's
    largest such gap from t_b on.  None where it has not settled (past 1.5 periods, or 0.9 of the window at rest), or,
    with ``quarter``, where it has been settled for less than a quarter period."""
    grid = np.arange(0.0, T_end - (Pd or 0.0) + 1e-12, 0.01)
    if grid.size < 2:
        return None
    Xall = sol.sol(grid)
    Nall = sol.sol(grid + Pd) if Pd else Xall[:, -1:]
    gap = np.zeros(grid.size)
    for b in blocks:
        sc_b = max(1.0, float(np.max(np.abs(Xall[b]))))
        gap = np.maximum(gap, np.max(np.abs(Xall[b] - Nall[b]), axis=0) / sc_b)
    ok = np.flatnonzero(gap > 1e-9)
    t_b = float(grid[ok[-1] + 1]) if ok.size and ok[-1] + 1 < grid.size else (0.0 if not ok.size else None)
    if t_b is None or (Pd and t_b > 1.5 * Pd) or (not Pd and t_b > 0.9 * T_end):
        return None
    if quarter and grid[-1] - t_b < 0.25 * Pd:
        return None
    t_b = max(t_b, 0.05)
    n2 = blocks[0].stop
    gap_x = np.max(np.abs(Xall[:n2] - Nall[:n2]), axis=0)
    settle = float(np.max(gap_x[grid >= t_b])) if np.any(grid >= t_b) else 0.0
    return t_b, settle


def compute_orbit(parts, ref: ReferenceEnclosure, point, alpha: float, par, h_fast: float = 1e-3,
                  h_slow: float = 1e-2, budget: Budget | None = None, live=None, h_mid: float = 1e-2,
                  order: int = 1) -> Orbit | None:
    """Integrate the loop at parameters ``par`` from a start on the reference until periodic (or at rest);
    None if it does not settle.  ``live`` (indices of parameters): integrate the forward sensitivities to them too,
    of first order, or of first and second with ``order=2`` (the second-order ones are the first-order
    sensitivities of the augmented system [x; S] to the parameters: d/dt dS/dp = J_[x;S] G [S; dS/dp] + J_p G).

    The integration checks ``budget`` every 2000 right-hand-side evaluations (:class:`~.tube.BudgetSpent`):
    a loop with Coulomb friction makes DOP853 at 1e-12 crawl across the sign(dq) switches.
    """
    from scipy.integrate import solve_ivp

    t0 = time.perf_counter()
    n = parts.n
    K1, K2 = parts.K[:, :n], parts.K[:, n:]
    live = np.zeros(0, dtype=int) if live is None else np.asarray(live, dtype=int)
    P = live.size
    t = ca.SX.sym("t")
    sp = ca.SX.sym("sp", P)  # the live parameters
    full = ca.SX(ca.DM(np.asarray(par, dtype=float)))
    for i, k in enumerate(live):
        full[int(k)] = sp[i]
    # the reference's phase, where it is a parameter (LawParts.with_phase): the loop tracks q_d(t + phase)
    r_q, r_dq, r_dd = ref.sym.f(t if parts.phase is None else t + full[parts.phase])
    qd = point.q_l + alpha * (r_q - point.q_l)
    dqd = point.dq_l + alpha * (r_dq - point.dq_l)
    ddqd = point.ddq_l + alpha * (r_dd - point.ddq_l)
    sub = ca.Function("parts", [parts.q, parts.dq, parts.par], [parts.M, parts.h, parts.Ahat, parts.rho])
    x = ca.SX.sym("x", 2 * n)
    q, dq = x[:n], x[n:]
    M, h, Ah, rho = sub(q, dq, full)
    e, de = qd - q, dqd - dq
    u = ca.mtimes(Ah, ddqd - ca.mtimes(ca.DM(K1), e) - ca.mtimes(ca.DM(K2), de)) + rho
    ddq = ca.solve(M, u - h)
    fx = ca.vertcat(dq, ddq)
    errx = ca.vertcat(e, de, ddqd - ddq)
    p0 = np.asarray(par, dtype=float)[live]
    basis = taylor_basis(P, order) if P else ()
    if P:
        Sm = ca.SX.sym("S", 2 * n, P)
        dS = ca.mtimes(ca.jacobian(fx, x), Sm) + ca.jacobian(fx, sp)
        dErr = ca.mtimes(ca.jacobian(errx, x), Sm) + ca.jacobian(errx, sp)
        X = ca.vertcat(x, ca.vec(Sm))
        rhs_x, err_x = ca.vertcat(fx, ca.vec(dS)), ca.vertcat(errx, ca.vec(dErr))
        if order == 2:  # the sensitivities of Y = [x; vec(S)] to par: [S; T], T = d vec(S) / d par (2n P, P)
            Tm = ca.SX.sym("T", 2 * n * P, P)
            YS = ca.vertcat(Sm, Tm)
            G1 = ca.vec(dS)
            dT = ca.mtimes(ca.jacobian(G1, X), YS) + ca.jacobian(G1, sp)
            E1 = ca.vec(dErr)
            dE2 = ca.mtimes(ca.jacobian(E1, X), YS) + ca.jacobian(E1, sp)  # (3n P, P): d^2 err_i / d p_l d p_m
            X = ca.vertcat(X, ca.vec(Tm))
            rhs_x, err_x = ca.vertcat(rhs_x, ca.vec(dT)), ca.vertcat(err_x, ca.vec(dE2))
        f = ca.Function("rhs", [t, X], [ca.densify(ca.substitute(rhs_x, sp, ca.DM(p0)))])
        err = ca.Function("err", [t, X], [ca.substitute(err_x, sp, ca.DM(p0))])
    else:
        f = ca.Function("rhs", [t, x], [ca.densify(fx)])
        err = ca.Function("err", [t, x], [errx])
    Pd = ref.period
    if Pd:  # the integration's end: ORBIT_STAGES, below
        stage_ends = [Pd * k for k in ORBIT_STAGES]
    else:
        AK = np.block([[np.zeros((n, n)), np.eye(n)], [K1, K2]])
        stage_ends = [300.0 / float(np.min(-np.linalg.eigvals(AK).real))]  # the plant's softest direction is slower
    # a start on the reference: x(0) = (q_d(0), dq_d(0)) depends on the parameters only through the phase; its
    # sensitivities (first, and second at order 2) start there, those of e = q_d - q at zero
    xr0 = ca.substitute(ca.vertcat(qd, dqd), t, ca.DM(0.0))
    start = [xr0]
    if P:
        S0 = ca.jacobian(xr0, sp)  # (2n, P)
        start.append(ca.vec(S0))
        if order == 2:
            start.append(ca.vec(ca.jacobian(ca.vec(S0), sp)))  # (2n P, P): d S0 / d par, as Tm
    x0 = np.array(ca.Function("x0", [sp], [ca.vertcat(*start)])(p0)).ravel()
    if x0.size != f.nnz_in(1):
        raise AssertionError("compute_orbit: the start's layout does not match the integrated state")
    calls = [0]
    f_fast = _buffered(f)

    def rhs(tt, xx):
        calls[0] += 1
        if budget is not None and calls[0] % 2000 == 0:
            budget.check()
        return f_fast(tt, xx)

    # a periodic reference: integrated in stages of up to 3 periods, stopping once the loop has been periodic (to
    # 1e-9) for a quarter period past where it settled: exo4's (36) 9 s instead of 18, half of each orbit's time
    sols = []
    t_a, x_a = 0.0, x0
    got = None
    for T_k in stage_ends:
        s_k = solve_ivp(rhs, (t_a, T_k), x_a, method="DOP853", rtol=1e-12, atol=1e-13, dense_output=True)
        if not s_k.success:
            return None
        sols.append(s_k)
        t_a, x_a = T_k, s_k.y[:, -1]
        if Pd:
            got = _settled_at(_Staged(sols), T_k, Pd, blocks_of(n, P, order), quarter=True)
            if got is not None:
                break
    sol = _Staged(sols)

    def at(ts):
        out = np.array(err.map(ts.size)(ts[None, :], sol.sol(ts)))  # (3n (1 + P), K)
        base = [out[i * n:(i + 1) * n].T for i in range(3)]
        if not P:
            return base, None
        Sx = out[3 * n:3 * n * (1 + P)].reshape(3 * n, P, ts.size, order="F")  # column-major vec of (3n, P)
        cols = [Sx[:, l] for (l,) in basis[:P]]
        if order == 2:  # column-major vec of the (3n P, P) second derivatives: entry (i + 3n l, m)
            H = out[3 * n * (1 + P):].reshape(3 * n, P, P, ts.size, order="F")
            cols += [H[:, l, m] for (l, m) in basis[P:]]
        C = np.stack(cols, axis=1)  # (3n, C, K)
        return base, tuple(C[i * n:(i + 1) * n].transpose(2, 0, 1) for i in range(3))  # (K, n, C) each

    # where the loop has settled: onto the period (x(t) = x(t + P)) or onto its rest point (found above where the
    # stages stopped early; at the last stage without the quarter-period requirement)
    if got is None:
        got = _settled_at(sol, t_a, Pd, blocks_of(n, P, order))
    if got is None:
        return None
    t_b, settle = got
    # knots h_fast apart while the start's transient is fast (the first t_fast), h_mid apart after it: the
    # settling tail is smooth, and e_s is only a guess (its defect is in d).  h_mid = 10 ms rather than 1 ms: a
    # 3-link arm's set-point under mass=0.025 on 430 slabs instead of 2500, 5.6 CPU s instead of 12.7, the bound
    # 0.2% wider; exo4's paper run 0.02% wider
    t_fast = min(t_b, 0.2)
    kt = np.linspace(0.0, t_fast, int(math.ceil(t_fast / h_fast)) + 1)
    if t_b > t_fast:
        kt = np.concatenate([kt, np.linspace(t_fast, t_b, int(math.ceil((t_b - t_fast) / h_mid)) + 1)[1:]])
    if Pd:
        kp = np.linspace(t_b, t_b + Pd, int(math.ceil(Pd / h_slow)) + 1)
        ts = np.concatenate([kt, kp[1:]])
    else:
        ts = kt
    (E, dE, ddE), sens = at(ts)
    E[0], dE[0] = 0.0, 0.0  # a start on the reference, exactly
    if sens is not None:
        sens[0][0], sens[1][0] = 0.0, 0.0
    if Pd:  # the period's last knot is its first: e_s is periodic and C^2 at every wrap
        k = kt.size - 1
        for arr in (E, dE, ddE) + (sens or ()):
            arr[-1] = arr[k]
    else:  # at rest after t_b
        dE[-1], ddE[-1] = 0.0, 0.0
        if sens is not None:
            sens[1][-1], sens[2][-1] = 0.0, 0.0
    return Orbit(ts, E, dE, ddE, t_b, Pd, settle, time.perf_counter() - t0, sens, live, p0, basis)


# ------------------------------------------------------------------ the certificate


def _hermite(kn, t, k0, k1):
    """The quintic Hermite piece through knots kn = (p0, v0, a0, p1, v1, a1) at times k0, k1: (e_s, e_s', e_s'').

    In monomial form with coefficients that are exact combinations of the knots' values (so e_s(1) = p1,
    e_s'(1) = v1, e_s''(1) = a1 in real arithmetic), evaluated by Horner: the coefficients are of the size of
    the change over the piece, so the interval stays narrow.
    """
    hh = k1 - k0
    sv = (t - k0) / hh
    p0, v0, a0, p1, v1, a1 = kn
    dp, hv0, hv1, h2a0, h2a1 = p1 - p0, hh * v0, hh * v1, hh * hh * a0, hh * hh * a1
    c = [p0, hv0, 0.5 * h2a0,
         10 * dp - 6 * hv0 - 4 * hv1 - 1.5 * h2a0 + 0.5 * h2a1,
         -15 * dp + 8 * hv0 + 7 * hv1 + 1.5 * h2a0 - h2a1,
         6 * dp - 3 * hv0 - 3 * hv1 - 0.5 * h2a0 + 0.5 * h2a1]
    es = c[0] + sv * (c[1] + sv * (c[2] + sv * (c[3] + sv * (c[4] + sv * c[5]))))
    des = (c[1] + sv * (2 * c[2] + sv * (3 * c[3] + sv * (4 * c[4] + sv * 5 * c[5])))) / hh
    ddes = (2 * c[2] + sv * (6 * c[3] + sv * (12 * c[4] + sv * 20 * c[5]))) / (hh * hh)
    return es, des, ddes


#: The largest first-order program of d (values and Jacobian, instructions) for which d also gets its second-order
#: Taylor form: the Hessian's program is 4-60x that one (exo4 under mass=0.2: 24k -> 251k; a Panda under mass=0.01:
#: 418k -> 4.4 million, built in 120 s), and the larger arms under a parameter box keep the mean-value form.
MAX_TAYLOR_FIRST = 30_000
#: The most Hessian entries (outputs x pairs of inputs) for the Taylor form in the tube too.
MAX_HESSIAN_ENTRIES = 400
#: The largest program (entries x parameter pairs) of the LMI data's Hessian in the parameters (enclose_data's
#: ``second``): a 4-joint arm under mass factors has 64 x 10 (6 s to build), a 6-joint one 144 x 21 (38 s).
MAX_DATA_HESSIAN_ENTRIES = 1000


def _d_form(f: ca.Function, n: int, u, v):
    """The enclosure of d over slabs: the second-order Taylor form in t, the live parameters ``u`` and the tube ``v``
    where its programs stay small (:data:`MAX_TAYLOR_FIRST`, :data:`MAX_HESSIAN_ENTRIES`), else in t and the
    parameters with the mean value in the tube, else the mean-value form in all."""
    u, v = np.asarray(u, dtype=int), np.asarray(v, dtype=int)
    mv = CentredForm(f, wrt=np.concatenate([u, v]))
    if mv.both is None or len(mv.both._prog) > MAX_TAYLOR_FIRST:
        return mv
    pairs = (u.size + v.size) * (u.size + v.size + 1) // 2
    if n * pairs <= MAX_HESSIAN_ENTRIES:
        return TaylorForm2(f, second=np.concatenate([u, v]))
    return TaylorForm2(f, second=u, first=v)


class OrbitLoop:
    """d and the LMI's data as functions of z, enclosed on slabs.

    z = (t, alpha, t0, t1, knots (6n), knot sensitivities (6 n C), par (P), xi (n), xi' (n)): the time, the
    reference's amplitude, the piece's knot times, the orbit's values e, e', e'' at both knots, their Taylor
    coefficients in the L live parameters of the box (C columns, :func:`taylor_basis` of ``order``: so the knots,
    and e_s, depend on par: the orbit of each plant of the box, to first or second order; d carries the rest),
    the plant's parameters, and the tube.
    """

    def __init__(self, design: Design, name: str, unc: Uncertainty, ref: ReferenceEnclosure, par_box=None,
                 order: int = 1, phase_box=None):
        if ref.sym is None:
            raise ValueError("the orbit certificate needs a closed-form reference")
        parts = self.parts = law_parts(design, name, unc)
        if phase_box is not None:  # the reference's phase, one more parameter (last): q_d(t + phase)
            if not ref.period:
                raise ValueError("OrbitLoop: a phase box needs a periodic reference")
            parts = self.parts = parts.with_phase(*phase_box)
        n = self.n = parts.n
        K1, K2 = parts.K[:, :n], parts.K[:, n:]
        self.full_box = parts.par_box  # the uncertainty's whole box (par_box and :meth:`for_box` take sub-boxes)
        self.live = np.flatnonzero(parts.par_box[1] > parts.par_box[0])
        self._set_box(parts.par_box if par_box is None else par_box)
        self._lazy: dict = {}  # built on first use, shared with the loops of :meth:`for_box`
        self.point = design.lin.point
        self.ref = ref
        self.design, self.name = design, name
        pt = self.point
        q, dq, par = parts.q, parts.dq, parts.par
        P = int(par.shape[0])
        self.order = int(order)
        self.basis = taylor_basis(int(self.live.size), self.order) if self.live.size else ()
        L = len(self.basis)  # columns of the knots' Taylor coefficients
        dd = ca.SX.sym("dd", n)
        fw = ca.Function("w", [q, dq, dd, par], [ca.mtimes(parts.M - parts.Ahat, dd) + parts.h - parts.rho])
        fM = ca.Function("M", [q, par], [parts.M])
        fA = ca.Function("Ahat", [q], [parts.Ahat])
        fMd = ca.Function("Mdot", [q, dq, par], [ca.reshape(ca.mtimes(ca.jacobian(ca.vec(parts.M), q), dq), n, n)])
        self.i_sens = 4 + 6 * n
        self.i_par = self.i_sens + 6 * n * L
        self.i_pc = self.i_par + P  # the live parameters' expansion centre: an input, so that :meth:`for_box` can move it
        self.i_xi = self.i_pc + int(self.live.size)
        self.nzs = self.i_xi  # e_s depends on z[:nzs]
        nz = self.i_xi + 2 * n
        self.nz = nz
        z = ca.SX.sym("z", nz)
        t, a, k0, k1 = z[0], z[1], z[2], z[3]
        pz = z[self.i_par:self.i_pc]
        xi, dxi = z[self.i_xi:self.i_xi + n], z[self.i_xi + n:]
        kn = [z[4 + i * n:4 + (i + 1) * n] for i in range(6)]  # p0, v0, a0, p1, v1, a1
        r_q, r_dq, r_dd = ref.sym.f(t if parts.phase is None else t + pz[parts.phase])
        qd = pt.q_l + a * (r_q - pt.q_l)
        dqd = pt.dq_l + a * (r_dq - pt.dq_l)
        ddqd = pt.ddq_l + a * (r_dd - pt.ddq_l)
        es, des, ddes = _hermite(kn, t, k0, k1)
        if L:  # e_s(t; par) = e_s(t; par0) + sum_c phi_c(par - par0) e_s,c(t), each a Hermite piece of point knots
            dp = [pz[int(k)] - z[self.i_pc + j] for j, k in enumerate(self.live)]
            for col, term in enumerate(self.basis):
                kl = [ca.reshape(z[self.i_sens + i * n * L:self.i_sens + (i + 1) * n * L], n, L)[:, col]
                      for i in range(6)]
                el, del_, ddel = _hermite(kl, t, k0, k1)
                phi = monomial(term, dp)
                es, des, ddes = es + phi * el, des + phi * del_, ddes + phi * ddel
        qq, dqq = qd - es - xi, dqd - des - dxi
        Aq = fA(qq)
        KP, KD = -ca.mtimes(Aq, ca.DM(K1)), -ca.mtimes(Aq, ca.DM(K2))
        Mq = fM(qq, pz)
        d_full = fw(qq, dqq, ddqd, pz) - ca.mtimes(Mq, ddes) - ca.mtimes(KD, des) - ca.mtimes(KP, es)
        # the part of d linear in the tube, taken at the orbit (xi = xi' = 0), moves to the left: the LMI's
        # stiffness and damping become K_P - Lq, K_D - Lv, and what is left of d is second order in the tube
        zero = ca.DM.zeros(n)
        lin = ca.Function("lin", [z], [ca.jacobian(d_full, xi), ca.jacobian(d_full, dxi)])
        z0 = ca.vertcat(z[:self.i_xi], zero, zero)
        Lq, Lv = lin(z0)
        d = d_full - ca.mtimes(Lq, xi) - ca.mtimes(Lv, dxi)
        KP, KD = KP - Lq, KD - Lv
        data = ca.vertcat(ca.vec(Mq), ca.vec(fMd(qq, dqq, pz)), ca.vec(KP), ca.vec(KD))
        self.ndata = int(data.shape[0])
        # a slab's box varies only in t, the live parameters and the tube (alpha, the knot times, the knots and their
        # sensitivities are points of it: :meth:`boxes`): the mean-value forms need the Jacobian in those alone
        self.wrt = np.concatenate([[0], self.i_par + self.live, self.i_xi + np.arange(2 * n)]).astype(int)
        self.wrt_es = np.concatenate([[0], self.i_par + self.live]).astype(int)
        # d over a slab by its second-order Taylor form in everything the slab varies in: along the family of orbits
        # d's first-order terms in t and the parameters cancel at every time and its linear part in the tube is zero
        # (moved to the left above), which a Jacobian over the whole slab (the mean-value form) loses: on exo4 (36)
        # under mass=0.2 d at the smallest tube is 3-8x smaller, on a 3-link arm at a set-point 10x
        self.f_d = _d_form(ca.Function("d", [z], [d]), n, np.concatenate([[0], self.i_par + self.live]),
                           self.i_xi + np.arange(2 * n))
        self.iv_data = IntervalFunction(ca.Function("data_jac", [z], [ca.vertcat(data, ca.vec(ca.densify(
            ca.jacobian(data, z[self.wrt.tolist()]))))]))
        # the data to second order in the live parameters (enclose_data's ``second``): built on first use
        self._data_expr = (z, data)
        self.num_d = ca.Function("d_num", [z], [d])
        self.num_data = ca.Function("data_num", [z], [data])
        zs = z[:self.nzs]
        self.f_es = CentredForm(ca.Function("e_s", [zs], [ca.vertcat(es, des)]), wrt=self.wrt_es)
        # a start on the reference at time tau: x(tau) = 0, so xi = -e_s, xi' = -e_s' and q = q_d(tau): the energy
        # there, 1/2 (e_s^T S e_s + 2 g e_s^T M e_s' + s e_s'^T M e_s'), is linear in these, enclosed per slab once
        Mqd = fM(qd, pz)
        self.f_start = CentredForm(ca.Function("start", [zs], [ca.vertcat(
            ca.vec(ca.mtimes(es, es.T)), ca.mtimes([es.T, Mqd, des]), ca.mtimes([des.T, Mqd, des]))]),
            wrt=self.wrt_es)
        self.num_es = ca.Function("e_s_num", [zs], [ca.vertcat(es, des)])

    def _set_box(self, par_box) -> None:
        lo, hi = (np.asarray(x, dtype=float) for x in par_box)
        flo, fhi = self.full_box
        if lo.shape != flo.shape or hi.shape != flo.shape or np.any(lo < flo) or np.any(hi > fhi) or np.any(lo > hi):
            raise ValueError("OrbitLoop: par_box must lie inside the uncertainty's box")
        if not np.array_equal(np.flatnonzero(hi > lo), self.live):
            raise ValueError("OrbitLoop: par_box must keep every live parameter of the uncertainty's box live")
        self.parts = dataclasses.replace(self.parts, par_box=(lo, hi))
        self.par_box = (lo, hi)
        self.par_nominal = 0.5 * (lo + hi)

    def for_box(self, par_box) -> OrbitLoop:
        """This loop on a sub-box ``par_box`` (lo, hi) of the uncertainty's box, with the same live parameters: its
        symbolic programs are shared (they take the expansion centre as an input), only the box and its centre change,
        so a split of the box builds them once (2-4 s of each sub-box's 6-10 s on a 3-link arm)."""
        other = copy.copy(self)
        other._set_box(par_box)
        return other

    @property
    def data_second(self):
        """(inputs, program) of the LMI data's Hessian in the live parameters for :func:`enclose_data`'s ``second``,
        built on first use (seconds on a 4-joint arm: only where the first-order form fails) and shared with the loops
        of :meth:`for_box`; None without live parameters or above :data:`MAX_DATA_HESSIAN_ENTRIES` (a 6-joint arm's
        took 38 s to build)."""
        if "second" not in self._lazy:
            self._lazy["second"] = self._build_data_second()
        return self._lazy["second"]

    def _build_data_second(self):
        z, data = self._data_expr
        ip = (self.i_par + self.live).tolist()
        iu, ju = np.triu_indices(len(ip))
        if not ip or self.ndata * iu.size > MAX_DATA_HESSIAN_ENTRIES:
            return None
        Jp = ca.densify(ca.jacobian(data, z[ip]))
        H = ca.densify(ca.jacobian(ca.vec(Jp), z[ip]))  # row i + nd a, column b: d2 data_i / dp_a dp_b
        nd = self.ndata
        return np.asarray(ip, dtype=int), IntervalFunction(ca.Function("data_hess_p", [z], [
            ca.vertcat(*[H[i + nd * int(a), int(b)] for i in range(nd) for a, b in zip(iu, ju)])]))

    def boxes(self, orbit: Orbit, tl, th, piece, alpha: float, T: np.ndarray):
        """Input boxes for slabs [tl, th] inside knot pieces ``piece`` (index of the piece's first knot)."""
        S = tl.size
        kd = [orbit.e, orbit.de, orbit.dde]
        k0, k1 = piece, piece + 1
        rows = [tl[None], np.full((1, S), alpha), orbit.t[k0][None], orbit.t[k1][None]]
        rows += [x[k0].T for x in kd] + [x[k1].T for x in kd]
        if self.live.size:
            if orbit.sens is None or tuple(orbit.basis) != tuple(self.basis):
                raise ValueError("OrbitLoop.boxes: a parameter box needs the orbit's sensitivities, of the loop's order")
            # each (n, L) sensitivity block, column-major, per slab: (n L, S)
            rows += [sk[k].transpose(1, 2, 0).reshape(-1, S, order="F") for k in (k0, k1) for sk in orbit.sens]
        # a point: the family's expansion centre, the orbit's own (which is the box's centre where the orbit is this
        # loop's: certify_orbit), so e_s and the knots' sensitivities cannot disagree on it
        centre = [np.repeat(np.asarray(orbit.par0, dtype=float)[:, None], S, axis=1)] if self.live.size else []
        mid_lo = np.vstack(rows + [np.repeat(self.par_box[0][:, None], S, axis=1)] + centre)
        mid_hi = np.vstack([th[None]] + rows[1:] + [np.repeat(self.par_box[1][:, None], S, axis=1)] + centre)
        lo = np.vstack([mid_lo, np.repeat(-T[:, None], S, axis=1)])
        hi = np.vstack([mid_hi, np.repeat(T[:, None], S, axis=1)])
        return lo, hi


@dataclass
class OrbitResult:
    outcome: Outcome
    reason: str
    tracking_bound: np.ndarray | None = None  # (n,) |e_j| <= max |e_s,j| + xi_bar_j
    velocity_bound: np.ndarray | None = None
    es_max: np.ndarray | None = None  # (2n,) max |e_s|, |e_s'| (enclosed)
    xi_bound: np.ndarray | None = None
    d_upper: np.ndarray | None = None
    d_lower: np.ndarray | None = None
    lam: float | None = None
    slabs: int = 0
    iterations: list = field(default_factory=list)
    orbit: Orbit | None = None
    seconds: float = 0.0
    tube_grew: bool = False  # the tube did not close because the bound grew with it (finer slabs may help)
    level: float | None = None  # the verified level c of V <= max(V(t0), c) (scaled units)
    V0: float | None = None  # the bound on V at the start (scaled units)
    starts: str = "reference_t0"  # which starts the bound covers (certify.result.Starts.kind)
    d_slabs: np.ndarray | None = field(default=None, repr=False)  # |d| per slab (n, S) at the tube last enclosed
    loop: OrbitLoop | None = field(default=None, repr=False)  # the loop it was computed on (certify_orbit's loop=)
    phase_box: tuple | None = None  # (lo, hi) s: the reference's phases of the starts covered (certify_phases)
    phase_boxes: list = field(default_factory=list)  # certify_phases: the phase boxes certified, in order
    phase_bounds: list = field(default_factory=list)  # certify_phases: each box's |e_j| bound (the result's is the max)
    slab_level: int = 1  # slabs per knot piece of the last pass (certify_orbit's slab_levels)

    @property
    def ok(self) -> bool:
        return self.outcome is Outcome.CLOSED


def _slabs_of(orbit: Orbit, sub: int = 1):
    """``sub`` slabs per knot piece: (tl, th, piece index)."""
    K = orbit.t.size
    idx = np.repeat(np.arange(K - 1), sub)
    f = np.tile(np.arange(sub), K - 1)
    t0, h = orbit.t[idx], orbit.t[idx + 1] - orbit.t[idx]
    tl = t0 + h * f / sub
    th = np.where(f == sub - 1, orbit.t[idx + 1], t0 + h * (f + 1) / sub)
    return tl, th, idx


def periodic_part(orbit: Orbit) -> Orbit:
    """The computed orbit's periodic part alone: its knots over [t_b, t_b + P] (the last repeats the first)."""
    return orbit.restrict(int(np.searchsorted(orbit.t, orbit.t_b - 1e-12)))


def certify_orbit(design: Design, name: str, unc: Uncertainty, ref: ReferenceEnclosure, alpha: float = 1.0,
                  budget: Budget | float = 60.0, x0_box=None, starts: str = "reference", max_iter: int = 8,
                  inflate: float = 0.3, seed: int = 0, par_box=None, order: int = 1,
                  loop: OrbitLoop | None = None, slab_levels: tuple = (1, 4, 16), tube0=None) -> OrbitResult:
    """The orbit certificate (module docstring) of ``name`` on ``design`` along ``ref`` scaled by ``alpha``.

    ``starts`` is the start set the bound must cover (:class:`~.result.Starts`):

    - ``"reference_t0"``: a start on the reference at its t = 0; e_s is the computed orbit from there
      (transient and periodic part), xi(0) = 0;
    - ``"reference"``: a start on the reference at *any* time.  A constant reference has one such start up
      to a time shift (as ``reference_t0``).  For a periodic one, e_s is the orbit's periodic part on its own,
      for all time, and a start at time tau (any phase) has x(tau) = 0, so xi(tau) = -e_s(tau): V(tau) is
      bounded on every slab from the enclosure of e_s there, and the bound covers the worst phase;
    - ``"box"``: a start at t = 0 with |xi(0)| = |x(0)| <= ``x0_box``.

    With a ``loop`` whose parts have the reference's phase as a parameter (``OrbitLoop(..., phase_box=)``; see
    :func:`certify_phases`), the start is on the reference at local time 0 of q_d(t + phase) for every phase of
    the box (``starts`` must be ``"reference"``): the orbit is the family over the phases, xi(0) = 0, and the result's
    ``phase_box`` says which phases it covers.

    ``par_box`` (lo, hi): a sub-box of the uncertainty's parameter box to certify instead of the whole, with the
    same live parameters.  ``loop``: an :class:`OrbitLoop` of the same design, law, uncertainty, reference and
    ``order`` (a result's ``loop``) to reuse instead of building one, on ``par_box`` through :meth:`OrbitLoop.for_box`.

    ``slab_levels``: the slabs per knot piece tried in turn while the tube grows (finer slabs shrink d); the
    result's ``slab_level`` is the one it ended on.

    ``tube0`` (2n): the tube of xi, xi' the iteration starts from (at least its own first guess), e.g. a neighbouring
    phase box's closed one: a guess that saves iterations, never an assumption (the tube is proved as always).

    ``order``: the orbit's Taylor order in the live parameters (:class:`Orbit`).  2 makes the orbit's own
    parametric error third order (exo4 under mass=0.2: d sampled at the vertex plants [0.025, 0.010, 0.087, 0.0024]
    N m against [0.12, 0.042, 0.45, 0.0078] at order 1), but its enclosure over the box loses more to the dependency
    between e_s's quadratic terms and the plant's than it gains: [0.34, 0.30, 0.77, 0.098] against [0.19, 0.073,
    0.57, 0.027] at order 1 with the second-order Taylor form of d (and [0.58, 0.63, 1.5, 0.21] with the mean-value
    form), and the orbit takes 10x longer to integrate.  So the default stays 1; a third-order form of d would be
    what makes 2 pay.
    """
    if not isinstance(budget, Budget):
        budget = Budget(float(budget))
    t_start = time.perf_counter()
    if ref.sym is None:
        return OrbitResult(Outcome.NOT_APPLICABLE,
                           "the reference is known only on samples (the orbit certificate needs its closed form)")
    try:
        import clarabel  # noqa: F401
    except ImportError:
        return OrbitResult(Outcome.NOT_APPLICABLE, "the orbit certificate needs clarabel (pip install clarabel)")
    if starts == "box" and x0_box is None:
        raise ValueError("certify_orbit: starts='box' needs x0_box")
    if loop is None:
        loop = OrbitLoop(design, name, unc, ref, par_box, order=order)
    else:
        if loop.ref is not ref or loop.order != int(order) or loop.name != name or loop.design is not design:
            raise ValueError("certify_orbit: the loop given is not of this design, law, reference and order")
        loop = loop.for_box(loop.full_box if par_box is None else par_box)
    try:
        orbit = compute_orbit(loop.parts, ref, loop.point, alpha, loop.par_nominal, budget=budget, live=loop.live,
                              order=loop.order)
    except BudgetSpent:
        coul = any(j.coulomb > 0 for j in design.robot.spec.joints)
        why = " (the plant has Coulomb friction: the integration crawls across the sign(dq) switches)" if coul else ""
        return OrbitResult(Outcome.BUDGET, f"{budget.describe()} while computing the orbit{why}",
                           seconds=time.perf_counter() - t_start, starts=starts, loop=loop)
    if orbit is None:
        span = "1.5 periods" if ref.period else "the integration window"
        return OrbitResult(Outcome.OPEN,
                           f"the computed loop did not settle (onto the reference's period, or at rest) within {span}",
                           seconds=time.perf_counter() - t_start, starts=starts, loop=loop)
    phase = loop.parts.phase
    if phase is not None and starts != "reference":
        raise ValueError("certify_orbit: a loop with a phase box is for starts on the reference ('reference')")
    phases = starts == "reference" and bool(ref.period) and phase is None
    if phases:
        orbit = periodic_part(orbit)
    x0 = np.asarray(x0_box, dtype=float) if starts == "box" else None
    res = None
    for sub in slab_levels:  # finer slabs when the tube does not close: d's enclosure shrinks with them
        res = _iterate(loop, orbit, _slabs_of(orbit, sub), alpha, x0, phases, budget, max_iter, inflate, seed,
                       tube0 if sub == slab_levels[0] else None)
        res.slab_level = sub
        if res.outcome is not Outcome.OPEN or not res.tube_grew or sub == slab_levels[-1]:
            break
        if res.d_slabs is not None and not _finer_helps(loop, orbit, alpha, sub,
                                                        np.asarray(res.iterations[-1]["assumed"]), res.d_slabs):
            res.reason += (" (finer slabs were not tried: 4x finer, d's largest enclosure shrinks by less than 10% at "
                           "the last tube, as where d comes from the parameter box or the tube rather than the time "
                           "slabs)")
            break
    res.starts = starts  # a constant reference: every start time is the t = 0 one shifted (time invariance)
    res.seconds = time.perf_counter() - t_start
    res.loop = loop
    if phase is not None:
        res.phase_box = (float(loop.par_box[0][phase]), float(loop.par_box[1][phase]))
    return res


#: Phase boxes a period is first cut into by :func:`certify_phases`, and how often a box that fails is halved.
PHASE_BOXES = 8
PHASE_HALVINGS = 3
#: certify_phases halves a box that sets the bound while its xi exceeds this fraction of its max |e_s|.
TIGHT_XI = 0.05


def certify_phases(design: Design, name: str, unc: Uncertainty, ref: ReferenceEnclosure,
                   budget: Budget | float = 60.0, boxes: int = PHASE_BOXES, halvings: int = PHASE_HALVINGS,
                   order: int = 1, par_box=None, progress=None, tighten: float = 1.0) -> OrbitResult:
    """The orbit certificate for a start on a periodic reference at *any* phase, as a family of orbits over the phase.

    A start on the reference at time tau is the start at local time 0 of the loop tracking q_d(t + tau): the phase
    is one more parameter of the orbit (``LawParts.with_phase``), whose family x(t; tau) is integrated with its
    sensitivity to tau, as the plant's parameters are.  The period is cut into ``boxes`` phase boxes; each is
    certified as a start at local time 0 (xi(0) = 0, so the tube is the family's own defect, not the periodic
    orbit's size as with :func:`certify_orbit`'s ``"reference"`` starts, whose level set must hold every -e_s(tau)),
    a box that does not close is halved up to ``halvings`` times, and the bound is the largest over the boxes.  All
    boxes share one :class:`OrbitLoop` (:meth:`OrbitLoop.for_box`).  On exo4's (36) the family's second-order
    remainder is 0.03-0.09 mrad for a 0.1 s box and 0.3-2.2 mrad for 0.5 s (finite differences of DOP853 orbits,
    docs/stability.md).

    ``tighten``: the halvings that tighten the bound get at most this many times the covering's time.

    Outcome CLOSED when every phase of [0, P) is covered (``phase_box`` (0, P)); BUDGET when the budget ends first
    (the reason says how much of the period was covered); OPEN or the failing box's outcome when a box still fails
    after its halvings.  ``par_box``: a sub-box of the uncertainty's box for the plant's parameters.
    """
    if not isinstance(budget, Budget):
        budget = Budget(float(budget))
    t_start = time.perf_counter()
    Pd = ref.period
    if ref.sym is None or not Pd:
        return OrbitResult(Outcome.NOT_APPLICABLE, "the phase family needs a periodic closed-form reference",
                           starts="reference")
    if boxes < 1 or halvings < 0:
        raise ValueError("certify_phases: boxes >= 1 and halvings >= 0")
    loop = OrbitLoop(design, name, unc, ref, order=order, phase_box=(0.0, float(Pd)))  # each box: for_box
    plo, phi = (x[:-1] for x in loop.full_box)
    if par_box is not None:
        plo, phi = (np.asarray(x, dtype=float) for x in par_box)
    edges = np.linspace(0.0, float(Pd), boxes + 1)
    todo = [(float(a), float(b), 0) for a, b in zip(edges[:-1], edges[1:])]
    done: list[OrbitResult] = []
    its: list = []
    levels = (1, 4, 16)  # the slabs per knot piece: from the finest a box needed on (its neighbours need as many)
    guess: list = [None]  # the last closed box's tube (certify_orbit's tube0)

    def one(a: float, b: float) -> OrbitResult:
        """The starts at phases [a, b], on the shared loop (its iterations kept, labelled with the box)."""
        r = certify_orbit(design, name, unc, ref, 1.0, budget=budget, starts="reference", order=order, loop=loop,
                          par_box=(np.append(plo, a), np.append(phi, b)), slab_levels=levels, tube0=guess[0])
        if r.ok:  # the next box (a neighbour, or a half of this one) starts from this box's closed tube
            guess[0] = np.asarray(r.iterations[-1]["assumed"], dtype=float)
        its.extend(dict(it, phase_box=[a, b]) for it in r.iterations)
        if progress is not None:
            progress()
        return r

    def spent(why: str) -> OrbitResult:
        covered = sum(x.phase_box[1] - x.phase_box[0] for x in done) / Pd
        return OrbitResult(Outcome.BUDGET, f"{why} in the phase family after covering {covered:.0%} of the period "
                           f"({len(done)} phase boxes certified)", iterations=its,
                           seconds=time.perf_counter() - t_start, starts="reference", loop=loop)

    while todo:
        a, b, depth = todo.pop(0)
        if budget.spent:
            return spent(budget.describe())
        r = one(a, b)
        if r.ok:
            done.append(r)
            levels = tuple(x for x in (1, 4, 16) if x >= r.slab_level)
            continue
        if r.outcome is Outcome.BUDGET:
            return spent(f"{r.reason},")
        if depth >= halvings:
            return OrbitResult(r.outcome, f"the start at phases [{a:.4g}, {b:.4g}] s of the period: {r.reason}",
                               iterations=its, seconds=time.perf_counter() - t_start, starts="reference", loop=loop,
                               tube_grew=r.tube_grew)
        m = 0.5 * (a + b)
        todo[:0] = [(a, m, depth + 1), (m, b, depth + 1)]
    # tighten: the bound is the largest over the boxes, so halve a box that sets it while its xi (the family's
    # second-order remainder in the phase, 4x smaller per halving) is a sizeable part of its bound, until the budget
    # ends or ``tighten`` times the covering's time is spent (the boxes certified so far stand), or no such box is left
    halved = 0
    final: set = set()
    t_cover = time.perf_counter() - t_start
    while not budget.spent and time.perf_counter() - t_start < (1.0 + tighten) * t_cover:
        B = np.max([x.tracking_bound for x in done], axis=0)
        k = next((i for i, x in enumerate(done) if x.phase_box not in final
                  and np.any(x.tracking_bound >= B * (1 - 1e-12))), None)
        if k is None:
            break
        r = done[k]
        a, b = r.phase_box
        if np.all(r.xi_bound[:loop.n] <= TIGHT_XI * r.es_max[:loop.n]) or b - a < 1e-3 * Pd:
            final.add(r.phase_box)
            continue
        m = 0.5 * (a + b)
        halves = []
        for lo_, hi_ in ((a, m), (m, b)):
            h = one(lo_, hi_)
            if not h.ok:
                break
            halves.append(h)
        if len(halves) < 2:  # a half did not close (or the budget ended): this box stays as it is
            final.add(r.phase_box)
            continue
        if np.all(np.maximum(halves[0].tracking_bound, halves[1].tracking_bound) >= 0.99 * r.tracking_bound):
            final.update(h.phase_box for h in halves)  # halving no longer helps here
        done[k:k + 1] = halves
        halved += 1

    return largest_over(done, iterations=its, seconds=time.perf_counter() - t_start, starts="reference",
                        phase_box=(0.0, float(Pd)), phase_boxes=[x.phase_box for x in done],
                        phase_bounds=[x.tracking_bound.tolist() for x in done],
                        reason=f"{len(done)} phase boxes, after {halved} halvings to tighten the bound")


def largest_over(parts: list[OrbitResult], **changes) -> OrbitResult:
    """One result for a cover by closed results (the sub-boxes of a parameter box, the phase boxes of a period): each
    bound holds for its own plants and starts, so the elementwise largest (and the smallest lambda, the total slabs)
    holds for the union; ``changes`` set the rest (iterations, seconds, what the union is)."""
    def most(k):
        return np.max([getattr(x, k) for x in parts], axis=0)

    return dataclasses.replace(
        parts[0], tracking_bound=most("tracking_bound"), velocity_bound=most("velocity_bound"), es_max=most("es_max"),
        xi_bound=most("xi_bound"), d_upper=most("d_upper"), d_lower=most("d_lower"), lam=min(x.lam for x in parts),
        level=float(most("level")), V0=float(most("V0")), slabs=sum(x.slabs for x in parts), d_slabs=None, **changes)


def _finer_helps(loop: OrbitLoop, orbit: Orbit, alpha: float, sub: int, T: np.ndarray, m: np.ndarray,
                 top: int = 8) -> bool:
    """Whether 4x finer slabs shrink d's largest enclosure by 10% or more at the tube T, where ``m`` (n, S) is |d| on
    the ``sub`` slabs there: the slabs carrying each joint's largest d (``top`` per joint) are cut in 4 (slab i's
    quarters are slabs 4i..4i+3 of ``_slabs_of(orbit, 4 sub)``) and enclosed again.  A pass at 4x the slabs costs
    4x; where d comes from the parameter box or the tube, not from the slabs' time width, it cannot close the tube."""
    big = np.unique(np.argsort(-m, axis=1)[:, :top])
    kids = (4 * big[:, None] + np.arange(4)).ravel()
    tl4, th4, piece4 = (x[kids] for x in _slabs_of(orbit, 4 * sub))
    dl4, dh4 = loop.f_d.enclose(*loop.boxes(orbit, tl4, th4, piece4, alpha, T))[:2]
    m4 = iv.mag(dl4, dh4)
    m4[~np.isfinite(m4)] = np.inf
    return bool(np.any(m4.max(axis=1) < 0.9 * m.max(axis=1)))


def _start_level(x0: np.ndarray, enc: DataEnclosure, S, g, sc, n: int, kappa: float) -> float:
    """An upper bound on V at the start, 1/2 x0^T X(M) x0 / kappa^2, with |x0| <= ``x0`` (2n, slabs) per slab and
    M(q) over each slab's data enclosure (the start state lies in the slab's box)."""
    nn = n * n
    M0 = enc.dc[:nn].reshape(n, n, -1, order="F").transpose(2, 0, 1)
    Mr = enc.radius()[:nn].reshape(n, n, -1, order="F").transpose(2, 0, 1)
    cols = np.flatnonzero(np.any(x0 > 0.0, axis=0))
    if cols.size == 0:
        return 0.0
    M0, Mr, xs = M0[cols], Mr[cols], x0[:, cols].T  # (C, n, n), (C, 2n)
    Z = np.zeros_like(M0)
    Xa = np.abs(np.block([[np.broadcast_to(S, M0.shape), g * M0], [g * M0, sc * M0]]))
    Xa = Xa + np.block([[Z, abs(g) * Mr], [abs(g) * Mr, sc * Mr]])
    v = 0.5 * np.einsum("ci,cij,cj->c", xs, Xa, xs) / kappa ** 2
    return float(iv.up(v.max() * (1 + 1e-12)))


def _phase_start_level(start_lo, start_hi, S, g, sc, n: int, kappa: float) -> float:
    """An upper bound on V at a start on the reference at any time of the slabs, 1/2 (<S, e_s e_s^T> + 2 g e_s^T M
    e_s' + s e_s'^T M e_s') / kappa^2, from the enclosures of e_s e_s^T, e_s^T M e_s' and e_s'^T M e_s' over each
    slab (``OrbitLoop.f_start``): the signs of e_s and e_s' and the entries of M keep their correlation, which
    the bound of a box of starts (:func:`_start_level`) must drop."""
    coef = np.concatenate([0.5 * np.asarray(S, dtype=float).ravel(order="F"), [float(g), 0.5 * float(sc)]])
    lo, hi = np.zeros(start_lo.shape[1]), np.zeros(start_lo.shape[1])
    for k, c in enumerate(coef):
        tl, th = iv.mul_const(start_lo[k], start_hi[k], float(c))
        lo, hi = iv.add(lo, hi, tl, th)
    if not np.all(np.isfinite(hi)):
        return math.inf
    return float(iv.up(max(float(hi.max()), 0.0) / kappa ** 2 * (1 + 1e-12)))


def _iterate(loop: OrbitLoop, orbit: Orbit, slabs, alpha, x0, phases: bool, budget: Budget, max_iter, inflate,
             seed, tube0=None) -> OrbitResult:
    """The tube's fixed-point iteration of :func:`certify_orbit` on the given slabs.

    The start: ``x0`` (2n,) bounds |xi(0)| on the first slab (a start off the reference at t = 0), or with
    ``phases`` every slab may hold the start, with |xi| <= the enclosure of |e_s|, |e_s'| there; else xi(0) = 0.
    """
    t_start = time.perf_counter()
    n = loop.n
    tl, th, piece = slabs
    S_n = tl.size
    rng = np.random.default_rng(seed)

    def spent():
        """(why, outcome, grew) of an iteration the budget ended."""
        return f"{budget.describe()} during the orbit certificate's iteration", Outcome.BUDGET, False

    def enclose_d(T):
        """d over every slab, in chunks of slabs with the budget checked between them (one enclosure of 40,000
        slabs takes tens of seconds)."""
        lo_all, hi_all = loop.boxes(orbit, tl, th, piece, alpha, T)
        m = np.empty((n, S_n))
        for cols in _chunks(S_n, budget):
            lo, hi = lo_all[:, cols], hi_all[:, cols]
            dl, dh = loop.f_d.enclose(lo, hi)[:2]
            m[:, cols] = iv.mag(dl, dh)
        m[~np.isfinite(m)] = np.inf
        return lo_all, hi_all, m

    lo0, hi0 = loop.boxes(orbit, tl, th, piece, alpha, np.zeros(2 * n))
    el, eh = loop.f_es.enclose(lo0[:loop.nzs], hi0[:loop.nzs])[:2]
    es_abs = iv.up(iv.mag(el, eh))  # (2n, S): |e_s|, |e_s'| on each slab, enclosed
    es_max = es_abs.max(axis=1)
    start_enc = None
    if phases:
        x0s = es_abs
        sl, sh = loop.f_start.enclose(lo0[:loop.nzs], hi0[:loop.nzs])[:2]
        start_enc = (np.where(np.isnan(sl), -np.inf, sl), np.where(np.isnan(sh), np.inf, sh))
    else:
        x0s = np.zeros((2 * n, S_n))
        if x0 is not None:
            x0s[:, 0] = x0
    x0max = x0s.max(axis=1)
    T = np.concatenate([np.full(n, 1e-6), np.full(n, 1e-5)]) + x0max * (1.0 + inflate)
    if tube0 is not None:  # a first guess (a neighbouring phase box's closed tube): iterations saved, not assumed true
        T = np.maximum(T, np.asarray(tube0, dtype=float))
    its: list[dict] = []
    lam_best = None
    samples_extra: list[np.ndarray] = []
    m = None  # |d| per slab at the tube last enclosed
    AK = np.block([[np.zeros((n, n)), np.eye(n)], [loop.parts.K[:, :n], loop.parts.K[:, n:]]])
    rate = float(np.min(-np.linalg.eigvals(AK).real))
    why = f"no self-consistent tube after {max_iter} iterations"
    grew = True
    outcome = Outcome.OPEN
    ratios: list[float] = []
    sdp_seconds = 0.0  # the last SDP solve's duration
    use_second = False  # the LMI data to second order in the parameters: once the first-order form has failed
    for _k in range(max_iter):
        if budget.spent:
            why, outcome, grew = spent()
            break
        try:
            lo, hi, m = enclose_d(T)
            dbar = iv.up(m.max(axis=1))
            enc = enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt, budget=budget,
                               second=loop.data_second if use_second else None)
        except BudgetSpent:
            why, outcome, grew = spent()
            break
        if not (np.all(np.isfinite(dbar)) and enc.finite):
            why, grew = "the error dynamics about the computed orbit could not be enclosed over the tube", False
            break
        dbar = np.maximum(dbar, 1e-300)
        # sampled data: slab centres at random corners of the tube, and the enclosures' centres
        pick = np.linspace(0, tl.size - 1, min(tl.size, 24)).astype(int)
        pts = 0.5 * (lo[:, pick] + hi[:, pick])
        pts[loop.i_xi:loop.i_xi + 2 * n] = np.sign(rng.standard_normal((2 * n, pick.size))) * T[:, None]
        for k in loop.live:  # the plants at random vertices of the parameter box
            pts[loop.i_par + k] = np.where(rng.random(pick.size) < 0.5, loop.par_box[0][k], loop.par_box[1][k])
        vals = np.array(loop.num_data.map(pick.size)(pts))
        samples = [vals[:, i] for i in range(pick.size)] + [enc.dc[:, i] for i in pick[::2]] + samples_extra
        weights = 1.0 / np.maximum(T, 1e-12) ** 2
        weights = weights / weights.max()
        # the LMI is homogeneous in (S, g, s, mu): solve for d / kappa (a well-scaled program) and scale
        # back, V = V' / kappa^2, gamma = kappa^2 gamma'
        kappa = float(dbar.max())
        dsc = iv.up(dbar / kappa)
        cands = [lam_best] if lam_best else [rate * f for f in (0.03, 0.1, 0.3)]
        best_s = None
        starts = []
        if phases:  # the starts at every phase: xi(tau) = -e_s(tau) at the slab centres, in the level-1 set
            spick = np.unique(np.concatenate([pick, np.argmax(es_abs, axis=1)]))
            es_c = np.array(loop.num_es.map(spick.size)(0.5 * (lo[:loop.nzs, spick] + hi[:loop.nzs, spick])))
            starts = [(es_c[:, i] / kappa, split_data(enc.dc[:, spick[i]], n)[0]) for i in range(spick.size)]
        if budget.spent:
            why, outcome, grew = spent()
            break
        status: list[str] = []
        budget_cut = False
        for lam in cands:
            # one solve takes 5-15 s on a 6-joint arm: none is started that the budget would not see to its end
            # (judged by the last one), and the budget is checked between them
            if budget.left() < sdp_seconds:  # (left() >= 0: never before the first solve)
                budget_cut = True
                break
            t_sdp = time.perf_counter()
            s_ = solve_sdp(samples, dsc, lam, weights, n, starts=starts, status=status, time_limit=budget.left())
            sdp_seconds = time.perf_counter() - t_sdp
            if s_ is not None and (best_s is None or weights @ s_[3] < weights @ best_s[1][3]):
                best_s = (lam, s_)
        timed_out = "MaxTime" in status  # the solver stopped at the budget's end
        if best_s is None and (budget.spent or budget_cut or timed_out):
            why = (spent()[0] if budget.spent else
                   f"the SDP solver stopped at the budget's end ({sdp_seconds:.3g} s into a solve)" if timed_out else
                   f"the budget's {budget.left():.3g} s left would not see the next SDP solve through (the last took "
                   f"{sdp_seconds:.3g} s)")
            outcome, grew = Outcome.BUDGET, False
            break
        if best_s is None:
            told = sorted(set(status))
            what = ("is infeasible" if told and all("Infeasible" in x for x in told) else
                    f"has no solution: the solver reported {', '.join(told) or 'nothing'} at lambda = "
                    + ", ".join(f"{x:.3g}" for x in cands))
            why, grew = f"no energy function was found for the inertias along the orbit (the semidefinite program {what})", False
            its.append({"assumed": T.tolist(), "d_upper": dbar.tolist(), "lmi": "no solution", "solver": told})
            break
        lam, s_ = best_s
        lam_best = lam
        S, g, mu, gam_sdp, sc = s_
        # the level: V' + lam V <= sum_k mu_k d_k^2 <= sum_k mu_k dbar_k^2 = lam c, so V <= max(V(t0), c), with c
        # computed here in outward rounding (never the solver's claim that the sum is <= lam)
        level = float(iv.up(iv.up(np.sum(iv.up(mu * iv.up(dsc * dsc)))) / lam) * (1 + 1e-12))
        if start_enc is not None:  # every phase: the exact start state of each slab (tighter than the box of it)
            V0 = min(_start_level(x0s, enc, S, g, sc, n, kappa),
                     _phase_start_level(*start_enc, S, g, sc, n, kappa))
        else:
            V0 = _start_level(x0s, enc, S, g, sc, n, kappa)
        c = max(V0, level)
        provisional = np.sqrt(2.0 * np.maximum(gam_sdp, 0.0) * kappa ** 2 * c)
        it = {"assumed": T.tolist(), "d_upper": dbar.tolist(), "lambda": lam, "V0": V0, "level": level,
              "provisional_bound": provisional.tolist()}
        if not np.all(provisional < T):  # not closed even on the samples: grow the tube, verify nothing yet
            its.append(it)
            ratio = float(np.max(provisional / T))
            grows = len(ratios) >= 2 and ratio >= ratios[-1] > 1.0  # the step stopped shrinking the excess
            ratios.append(ratio)
            if np.any(provisional > 10.0) or grows:
                why = "no self-consistent tube: the bound grows with the tube it assumes"
                if V0 > level:  # the start, not d, sets the bound: finer slabs (a smaller d) cannot help
                    why += (f" (the start's energy V(t0) = {V0:.3g} exceeds the level {level:.3g} that d alone "
                            "sets: the level set holding every start on the reference is too large)")
                    grew = False
                break
            T = np.maximum(T, provisional) * (1.0 + inflate) + 1e-12
            continue

        def fun(v, s_=s_, lam=lam):
            S_, g_, mu_, _gam, sc_ = s_
            return lmi_matrix(*split_data(v, n), S_, g_, mu_, sc_, lam)

        if budget.spent:
            why, outcome, grew = spent()
            break
        while True:
            wit: dict = {}
            worst = verify_negative(fun, enc, witnesses=wit)
            bad = np.flatnonzero(worst >= 0.0)
            if not bad.size or use_second or loop.data_second is None:
                break
            # the data to second order in the parameters (tighter where their first-order terms cancel), from here on
            use_second = True
            try:
                enc = enclose_data(loop.iv_data, loop.ndata, lo, hi, loop.wrt, budget=budget, second=loop.data_second)
            except BudgetSpent:
                enc = None
                break
        if enc is None:
            why, outcome, grew = spent()
            break
        if bad.size:  # the LMI fails between samples: the worst corners of those slabs become samples, step redone
            it["lmi"] = f"not verified on {bad.size} of {worst.size} slabs"
            its.append(it)
            samples_extra += [wit[int(i)] for i in bad[np.argsort(-worst[bad])][:8]]
            if len(samples_extra) > 40:
                why, grew = ("no energy function was verified for the inertias along the orbit (the semidefinite "
                             "program's solutions fail the verification between samples)"), False
                break
            continue
        try:
            gam = verified_gammas(s_, enc, n, budget=budget) * kappa ** 2
        except BudgetSpent:
            why, outcome, grew = spent()
            its.append(it)
            break
        if not np.all(np.isfinite(gam)):
            why, grew = "the energy function is not shown positive definite over the tube", False
            its.append(it)
            break
        new = iv.up(np.sqrt(2.0 * gam * c) * (1 + 1e-12))
        it.update({"bound": new.tolist(), "lmi": "verified on every slab", "seconds": time.perf_counter() - t_start})
        its.append(it)
        if np.all(new < T):
            lower = np.max(np.abs(np.array(loop.num_d.map(tl.size)(0.5 * (lo + hi)))), axis=1)
            tube = iv.up(es_max + new)
            return OrbitResult(Outcome.CLOSED, "", tube[:n], tube[n:], es_max, new, dbar, np.minimum(lower, dbar), lam,
                               int(tl.size), its, orbit, time.perf_counter() - t_start, level=level, V0=V0)
        T = np.maximum(T, new) * (1.0 + inflate) + 1e-12
    return OrbitResult(outcome, why, lam=lam_best, slabs=int(tl.size), iterations=its, orbit=orbit,
                       seconds=time.perf_counter() - t_start, tube_grew=grew, d_slabs=m)
