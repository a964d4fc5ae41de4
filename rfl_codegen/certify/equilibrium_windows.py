"""The equilibrium certificate's windowed argument: a tube about the linear response's own trajectory, per time window.

:func:`~.equilibrium.certify_equilibrium` bounds the rest R over one box of (xi, xi', p) for all time.  That box must
hold the parameters' whole push (98 mrad on a PUMA 560's joint 5 under mass=0.1), and it forgets that xi is tied to
the parameters and that the velocity error peaks early while the position error peaks late: R's enclosure there is
7-30x its values along the plants' trajectories (``benchmarks/equilibrium_slack.py``).  This argument keeps both.

With x = (xi, xi'), C = [K_P, K_D] and the linear model x' = J x + E v of the loop about its rest point (E = [0;
M0^-1]), the exact loop M(q; p) xi'' = -C x + G_p dp + R(x, p) is x' = J x + E (G_p dp + rho) with

    rho = (I + Q)^-1 (R + Q (C x - G_p dp)),   Q = (M(q; p) - M0) M0^-1,

exactly (M0 xi'' = -C x + G_p dp + rho, and M = (I + Q) M0): the inertia's change is resolved point by point, no
loop through the acceleration is left, and at rest (C x = G_p dp) its term vanishes.  So x = x_S + x_P + x_N:

* x_S(t) = e^{J t} x(0), the start (x(0) = (-e*, 0) from a start on the reference, plus a start box);
* x_P(t) = Y(t) dp, Y(t) = Y_inf + e^{J t} (-Y_inf), Y_inf = [K_P^-1 G_p; 0]: the parameters' push, linear in dp;
* x_N(t) = int_0^t e^{J (t - s)} E rho(s) ds, the rest.

Time is cut into windows W_i = [t_i, t_i+1) (geometric, the last to infinity).  On each, x_S and Y lie in rigorous
hulls (:func:`transition_hulls`: the step margins of :func:`~.linear_bounds.sup_transition`), so x = s_c + Y_c dp +
delta with s_c, Y_c the hulls' centres and |delta| <= the hulls' half-widths (times |dp|) + N_i, N_i the tube
assumed for x_N on W_i.  rho's numerator is enclosed as a function of (delta, dp) (a second-order Taylor form: the
products Y_c dp keep xi tied to dp) and |rho| <= (I - |Q|)^-1 |...| (Perron-scaled Neumann bound).  Then for t in
W_i, |x_N(t)| <= sum_{j <= i} (int over W_j of |e^{J (t - s)} E| ds) |rho_j|, bounded by the cumulative l1 norm of
the impulse response at block boundaries (:func:`cumulative_l1`; past the table, with every earlier window's tail
counted once, :func:`_beyond`).  Windows are proved in order: if the bound is
strictly inside N_i, x_N never leaves it on W_i (at the first time it did, the bound, which depends on the past only,
would still hold there).  Floating point is accounted as in :mod:`.equilibrium` (M0' = Mi^-1 exactly, J's rounding
and Y_inf's residual as torques).
"""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np

from .interval import ops as iv
from .interval.function import CentredForm, TaylorForm2
from .linear_bounds import step_grid, step_of

_UP = 1.0 + 1e-12
#: steps of the grid per block: window edges and the cumulative l1 table are on block boundaries
STEPS = 32

__all__ = ["cumulative_l1", "transition_hulls", "window_edges", "windowed_tube"]


def window_edges(J: np.ndarray, count: int = 16, d: float | None = None) -> np.ndarray:
    """Window edges 0 = t_0 < t_1 < ... < t_K (the last window is [t_K, inf)): geometric from a tenth of the fastest
    pole's time constant to 6 of the slowest's, each on a block boundary of the grid :func:`cumulative_l1` uses."""
    d, m = (step_of([J]) if d is None else d), STEPS
    ev = np.linalg.eigvals(J).real
    t_lo, t_hi = 0.1 / float(np.max(-ev)), 6.0 / float(np.min(-ev))
    blk = d * m
    raw = np.geomspace(max(t_lo, blk), max(t_hi, 2 * blk), count)
    k = np.unique(np.maximum(1, np.round(raw / blk).astype(np.int64)))
    return np.concatenate([[0], k]).astype(np.int64)  # in blocks


def transition_hulls(J: np.ndarray, B: np.ndarray, D: np.ndarray, edges_blk: np.ndarray, rel: float = 0.01,
                     tail_rel: float = 1e-12, d: float | None = None, C: np.ndarray | None = None):
    """Rigorous entrywise hulls of D + C e^{J t} B (C = I by default) over each window [t_i, t_i+1) (edges in blocks
    of the grid), the last [t_K, inf): (lo, hi), each (K, ny, nc).  On each step [t_k, t_k + d], |e^{J t} B - X_k| <=
    W |X_k| (W = e^{|J| d} - I), so |C e^{J t} B - C X_k| <= |C| W |X_k|; past the horizon every entry is within
    ||C||_2 kappa ||e^{J t_h} B||_2 of D."""
    d, m, powers, Phim, W, kappa, _a, slow = step_grid(J, rel, d, STEPS)
    B = np.asarray(B, dtype=float)
    Cm = np.eye(J.shape[0]) if C is None else np.asarray(C, dtype=float)
    aC = np.abs(Cm)
    cn = float(np.linalg.norm(Cm, 2)) * (1.0 + 1e-12)
    shape = (Cm.shape[0], B.shape[1])
    D = np.broadcast_to(np.asarray(D, dtype=float), shape)
    K = edges_blk.size  # windows 0..K-1 end at edges 1..K-1 and the last is open
    lo = np.full((K,) + shape, np.inf)
    hi = np.full((K,) + shape, -np.inf)
    G = B.copy()
    blk, horizon = 0, 200.0 / slow
    scale = max(float(np.max(np.abs(B))), 1e-300)
    while True:
        X = np.einsum("jab,bc->jac", powers, G)
        Y = X if C is None else np.einsum("ia,jac->jic", Cm, X)
        M_ = aC @ (W @ np.abs(X).max(axis=0))  # one margin for the block: W |X_k| <= W max_k |X_k|
        i = min(int(np.searchsorted(edges_blk, blk, side="right")) - 1, K - 1)  # the window this block lies in
        lo[i] = np.minimum(lo[i], (D[None] + Y).min(axis=0) - M_)
        hi[i] = np.maximum(hi[i], (D[None] + Y).max(axis=0) + M_)
        G = Phim @ G
        blk += 1
        tail = cn * kappa * float(np.linalg.norm(G, 2))
        if (blk >= edges_blk[-1] and tail <= tail_rel * scale) or blk * m * d > horizon:
            break
    i = min(int(np.searchsorted(edges_blk, blk, side="right")) - 1, K - 1)
    lo[i:] = np.minimum(lo[i:], D[None] - tail)
    hi[i:] = np.maximum(hi[i:], D[None] + tail)
    return iv.down(lo * 1.0), iv.up(hi * 1.0)


def cumulative_l1(J: np.ndarray, E: np.ndarray, blocks: int, rel: float = 0.01, tail_rel: float = 1e-9,
                  d: float | None = None, C: np.ndarray | None = None):
    """Bounds on L(tau) = int_0^tau |C e^{J s} E| ds (entrywise, (ny, nu); C = I by default) at tau = b blocks, b =
    0..blocks: (upper, lower), each (blocks + 1, ny, nu), and an upper bound on L(inf).  The margins of
    :func:`~.linear_bounds.l1_gain_matrix`: on a step, |C h(s)| lies within |C| W |h(s_j)| of |C h(s_j)|."""
    d, m, powers, Phim, W, kappa, a, slow = step_grid(J, rel, d, STEPS)
    nx, nu = E.shape
    Cm = np.eye(nx) if C is None else np.asarray(C, dtype=float)
    aC = np.abs(Cm)
    cn = float(np.linalg.norm(Cm, 2)) * (1.0 + 1e-12)
    ny = Cm.shape[0]
    up = np.zeros((blocks + 1, ny, nu))
    lo = np.zeros((blocks + 1, ny, nu))
    h0 = np.asarray(E, dtype=float).copy()
    acc_u, acc_l = np.zeros((ny, nu)), np.zeros((ny, nu))
    b = 0
    horizon = 200.0 / slow
    while True:
        H = np.einsum("jab,bk->jak", powers, h0)
        A_ = np.abs(H)
        Yh = A_ if C is None else np.abs(np.einsum("ia,jak->jik", Cm, H))
        WS = np.einsum("ib,jbk->jik", aC @ W, A_)
        acc_u = acc_u + d * (Yh + WS).sum(axis=0)
        acc_l = acc_l + d * np.maximum(Yh - WS, 0.0).sum(axis=0)
        h0 = Phim @ h0
        b += 1
        if b <= blocks:
            up[b], lo[b] = acc_u, acc_l
        tail = cn * kappa * np.linalg.norm(h0, axis=0) / a
        if (b >= blocks and np.all(tail <= tail_rel * np.maximum(acc_u.max(axis=0), 1e-300))) or b * m * d > horizon:
            break
    if b < blocks:  # the horizon came first: every later L is at most L(inf)
        up[b + 1:] = (acc_u + tail[None, :])[None]
        lo[b + 1:] = acc_l[None]
    return iv.up(up * _UP), np.maximum(lo * (1.0 - 1e-9), 0.0), iv.up((acc_u + tail[None, :]) * _UP)


#: R's enclosure on a window is the largest over the parameter box halved in (up to) this many parameters
SPLIT_PARAMETERS = 7


def _split_enclose(form, lo, hi, dims, k: int) -> np.ndarray:
    """max |form| over the box [lo, hi] (one column) cut in half along each of the first k inputs in ``dims``: the
    parts cover the box, so the largest of their enclosures encloses it."""
    if k == 0:
        a, b = form.enclose(lo, hi)[:2]
        return iv.mag(a, b)[:, 0]
    dims = np.asarray(dims[:k], dtype=int)
    mid = 0.5 * (lo[dims, 0] + hi[dims, 0])
    corners = np.array(list(itertools.product((0, 1), repeat=k)), dtype=bool).T  # (k, 2^k)
    L = np.repeat(lo, corners.shape[1], axis=1)
    H = np.repeat(hi, corners.shape[1], axis=1)
    L[dims] = np.where(corners, mid[:, None], lo[dims])
    H[dims] = np.where(corners, hi[dims], mid[:, None])
    a, b = form.enclose(L, H)[:2]
    return iv.mag(a, b).max(axis=1)


def diverging(bound: np.ndarray, n: int, ratio: float, ratios: list) -> bool:
    """A tube iteration to stop: its bound not finite, past 10 rad, or its bound / assumed at least the last step's
    and above 1 (growing at least as fast as before)."""
    return (not np.all(np.isfinite(bound)) or bool(np.any(bound[:n] > 10.0))
            or (len(ratios) >= 2 and ratio >= ratios[-1] > 1.0))


def _window_sum(Lu, Ll, Linf, edges, span, i, rho, rho_i):
    """An upper bound on sup over W_i of |sum_j int_{W_j, s <= t} h(t - s) rho(s) ds| for |rho| <= rho_j on W_j (j < i)
    and rho_i on W_i, from the cumulative l1 norms L of |h| at block boundaries: for t in block [b, b + 1), W_j =
    [a, c) contributes at most L(b + 1 - a) - L_lo(b - c), W_i at most L(b + 1 - t_i); the last window, past the
    table, L(inf) - L_lo(span - c) and L(inf)."""
    K = edges.size
    last = i + 1 == K
    t_i = int(edges[i])
    subs = np.arange(t_i, int(edges[i + 1]) if not last else span)
    tot = np.zeros((subs.size, Lu.shape[1]))
    for j in range(i):
        a_, c_ = int(edges[j]), int(edges[j + 1])
        G = iv.up(Lu[np.minimum(subs + 1 - a_, span)] - Ll[np.clip(subs - c_, 0, span)])
        tot = iv.up(tot + G @ rho[j])
    tot = iv.up(tot + Lu[np.minimum(subs + 1 - t_i, span)] @ rho_i)
    out = tot.max(axis=0)
    if last:
        out = np.maximum(out, _beyond(Linf, Ll, edges, span, i, rho, rho_i))
    return out


def _beyond(Linf, Ll, edges, span, i, rho, rho_i):
    """The last window's bound past the table (t >= span blocks): sum_j rho_j s_j(t) + rho_i s_i(t), s_j(t) the
    integral of |h| over the lags t - W_j (disjoint for one t), s_i <= L(inf).  Two bounds, the smaller kept:

    * each s_j(t) <= L(inf) - L_lo(span - c_j) (the lags past span - c_j): sum_j rho_j (L(inf) - L_lo(span - c_j));
    * by Abel summation with the suffix maxima r_j = max(rho_j, ..., rho_{i-1}, rho_i) >= rho_j (non-increasing in j)
      and d_j = r_j - r_j+1 >= 0 (r_i+1 = 0): sum_j r_j s_j = sum_k d_k S_k, S_k = sum_{j <= k} s_j the integral
      over the lags past t - c_k, at most L(inf) - L_lo(span - c_k) (k < i) or L(inf) (k = i).  The first bound
      counts the overlapping tails [span - c_j, inf) once per window; this one once in all where the last window's
      rest is the largest, which it is where the loop settles (on a 3-link arm the first was 3x L(inf) rho_i).
    Rounding: each d_k is rounded up, so sum_{k >= j} d_k >= r_j still."""
    tails = [iv.up(Linf - Ll[np.clip(span - int(edges[j + 1]), 0, span)]) for j in range(i)]
    plain = iv.up(Linf @ rho_i)
    for j in range(i):
        plain = iv.up(plain + tails[j] @ rho[j])
    r_next = rho_i  # r_i
    abel = iv.up(Linf @ rho_i)  # d_i = r_i = rho_i
    for k in range(i - 1, -1, -1):
        r_k = np.maximum(rho[k], r_next)
        abel = iv.up(abel + tails[k] @ iv.up(r_k - r_next))
        r_next = r_k
    return np.minimum(plain, abel)


def windowed_tube(*, n, P, J, E, KP, KD, Gp, M0, Mi, es, x0, p0, lo_p, hi_p, g_z, M_z, xi, dxi, pars, inv_res, J_res,
                  M0p, live, Mk0, Qp, neumann, budget, windows: int = 32, max_iter: int = 30, inflate: float = 0.15):
    """The windowed argument (module docstring).  Returns (ok, why, info): info holds "e_bound", "de_bound",
    "xi_bound" (2n), "first" (2n), "rho_upper" (n: |rho| = |c + tau_r + rho_N|, the forcing beyond G_p dp),
    "iterations", "windows" (the edges in seconds)."""
    w = iv.up(0.5 * (hi_p - lo_p))
    C = np.hstack([KP, KD])
    aC = np.abs(C)
    nx = 2 * n
    Z2, Zn = np.zeros((nx, nx)), np.zeros((n, n))
    sel = np.hstack([Zn, np.eye(n)])
    # Y_inf = [K_P^-1 G_p; 0] in floating point; x_P = Y(t) dp, Y(t) = Y_inf - e^{J t} Y_inf, obeys x_P' = J x_P +
    # E (G_p dp + tau_r) with |tau_r| <= tau_res (the residual G_p - K_P Y_x and J's rounding on Y_x, rigorous)
    gam = 4.0 * (n + 2) * np.finfo(float).eps
    Yx = np.linalg.solve(KP, Gp) if P else np.zeros((n, 0))
    Yinf = np.vstack([Yx, np.zeros((n, P))])
    res_t = iv.up(np.abs(Gp - KP @ Yx) + gam * (np.abs(KP) @ np.abs(Yx) + np.abs(Gp)) + M0p @ (J_res[:, :n] @ np.abs(Yx)))
    tau_res = iv.up(res_t @ w) if P else np.zeros(n)
    # the second-order push x_2 = sum_i,k dp_i dp_k y_ik: the loop's response to c(t) = -sum_i dp_i M_i0 xi_P''(t),
    # the cascade z' = [[J, 0], [-E M_i0 [0 I], J]] z from z(0) = [x_P'(0) per unit dp_k; 0] = [-J Y_inf; 0]
    Acas = [np.block([[J, Z2], [-E @ Mk0[j] @ sel, J]]) for j in range(len(live))]
    d = step_of([J] + Acas)
    edges = window_edges(J, windows, d=d)
    blk_s = d * STEPS
    K = edges.size
    xs = np.concatenate([es, np.zeros(n)])
    # hulls per window: the start's e^{J t} (-x*), Y(t), e^{J t} itself (a start box); and the start's C x_S
    Bcols = np.hstack([-xs[:, None], -Yinf, np.eye(nx)])
    Dcols = np.hstack([np.zeros((nx, 1)), Yinf, np.zeros((nx, nx))])
    hl, hh = transition_hulls(J, Bcols, Dcols, edges, d=d)
    s_lo, s_hi = hl[:, :, 0], hh[:, :, 0]
    Y_lo, Y_hi = hl[:, :, 1:1 + P], hh[:, :, 1:1 + P]
    Ph_mag = iv.mag(hl[:, :, 1 + P:], hh[:, :, 1 + P:])  # sup |e^{J t}| per window
    s_box = iv.up(Ph_mag @ x0) if np.any(x0) else np.zeros((K, nx))  # the start box's part
    s_c = 0.5 * (s_lo + s_hi)
    s_hw = iv.up(np.maximum(s_hi - s_c, s_c - s_lo) + s_box)
    Y_c = 0.5 * (Y_lo + Y_hi)
    Y_hw = iv.up(np.maximum(Y_hi - Y_c, Y_c - Y_lo))
    cl, ch = transition_hulls(J, -xs[:, None], np.zeros((n, 1)), edges, d=d, C=C)
    a_S = iv.up(iv.mag(cl, ch)[:, :, 0] + (aC @ np.einsum("kab,b->ka", Ph_mag, x0).T).T) if np.any(x0) \
        else iv.mag(cl, ch)[:, :, 0]  # |C x_S| = |M0' xi_S''| up to J's rounding
    # the cascade per window: |x_2| and |c - C x_2| (= M0' xi_2'' up to rounding)
    x2 = np.zeros((K, nx))
    a_2 = np.zeros((K, n))
    z0 = np.vstack([-J @ Yinf, np.zeros((nx, P))])
    for j, k in enumerate(live):
        Cc = np.vstack([np.hstack([Z2, np.eye(nx)]), np.hstack([-Mk0[j] @ sel, -C])])
        zl, zh = transition_hulls(Acas[j], z0, np.zeros((nx + n, P)), edges, d=d, C=Cc)
        mg = iv.mag(zl, zh)
        x2 = iv.up(x2 + mg[:, :nx] @ w * w[k])
        a_2 = iv.up(a_2 + mg[:, nx:] @ w * w[k])
    # the cumulative l1 of e^{J s} E and of C e^{J s} E up to the end of the table (past it: L(inf))
    span = int(edges[-1]) + max(1, int(edges[-1] - edges[-2])) if K > 1 else 1
    Lu, Ll, Linf = cumulative_l1(J, E, span, d=d)
    LuC, LlC, LinfC = cumulative_l1(J, E, span, d=d, C=C)
    # the functions of (u, dp, Y): x = Y dp + u (u = x_S + x_2 + x_N, Y = Y(t) in its hull); with Q = Q_lin + Q_q,
    # Q_lin = sum_i dp_i M_i0 M0^-1 and Q_q = (M(q; p0) - M0) M0^-1 + sum_i dp_i (M_i(q) - M_i0) M0^-1 (zero at the
    # rest point symbolically: M is affine in p), the rest rho_N = rho - c - tau_r obeys
    #     (I + Q') rho_N = psi + Q' (C x_S + (C x_2 - c) + C x_N) + (floating-point terms),
    #     psi = R + Q_q (C Y - G_p) dp,  Q' = Q + (M0 Mi - I)
    us = ca.SX.sym("u", nx)
    Ycs = ca.SX.sym("Y", nx * P)
    dp = pars - ca.DM(p0)
    Ysym = ca.reshape(Ycs, nx, P)
    x_of = us + (ca.mtimes(Ysym, dp) if P else 0)
    gx = ca.substitute(ca.substitute(g_z, xi, x_of[:n]), dxi, x_of[n:])
    Mx = ca.substitute(ca.substitute(M_z, xi, x_of[:n]), dxi, x_of[n:])
    Gdp = ca.mtimes(ca.DM(Gp), dp) if P else ca.SX.zeros(n)
    R = gx + ca.mtimes(ca.DM(C), x_of) - Gdp
    Mi_dm = ca.DM(Mi)
    Qq = ca.mtimes(ca.substitute(Mx, pars, ca.DM(p0)) - ca.DM(M0), Mi_dm)
    if live.size:
        dMx = ca.jacobian(ca.vec(Mx), pars)
        for j, k in enumerate(live):
            Mk = ca.reshape(ca.substitute(dMx[:, int(k)], pars, ca.DM(p0)), n, n)
            Qq = Qq + dp[int(k)] * ca.mtimes(Mk - ca.DM(Mk0[j]), Mi_dm)
    # psi = R: Q_q (C Y - G_p) dp is bounded by |Q_q| times the push's own inertia-torque hull (coherent per parameter),
    # and |Q_lin| by Qp
    zin = ca.vertcat(us, pars, Ycs)
    m_var = nx + P
    var = np.arange(m_var)
    yv = nx + P + np.arange(nx * P)
    if n * m_var * (m_var + 1) // 2 <= 6000:
        f_psi = TaylorForm2(ca.Function("psi", [zin], [R]), second=var, first=yv)
    else:
        f_psi = CentredForm(ca.Function("psi", [zin], [R]))
    f_Q = CentredForm(ca.Function("Qq", [zin], [ca.vec(Qq)]))
    # |(C Y(t) - G_p) dp| per window: C Y(t) - G_p = (C Y_inf - G_p) - C e^{J t} Y_inf, a transition with output C
    pl_, ph_ = transition_hulls(J, -Yinf, C @ Yinf - Gp, edges, d=d, C=C) if P else (None, None)
    a_P = [iv.up(iv.up(iv.mag(pl_[i], ph_[i]) + gam * (aC @ np.abs(Yinf) + np.abs(Gp))) @ w) if P else np.zeros(n)
           for i in range(K)]
    Ymax = [iv.up(np.abs(Y_c[i]) + Y_hw[i]) for i in range(K)]
    split = int(min(live.size, SPLIT_PARAMETERS))  # R is enclosed over 2^split parts of the parameter box
    Yw = [iv.up(Ymax[i] @ w) if P else np.zeros(nx) for i in range(K)]  # sup |Y(t) dp|
    rho = np.zeros((K, n))
    N = np.zeros((K, nx))
    its: list[dict] = []
    eye = np.eye(n)
    for i in range(K):
        last = i + 1 == K
        r_i = rho[i - 1].copy() if i else np.zeros(n)
        Ni = iv.up(_window_sum(Lu, Ll, Linf, edges, span, i, rho, r_i) * (1.0 + inflate)) + 1e-12
        r_i = iv.up(r_i * (1.0 + inflate)) + 1e-15
        ok = False
        why = ""
        ratios: list[float] = []
        for _k in range(max_iter):
            if budget.spent:
                return False, f"{budget.describe()} during the windowed equilibrium argument (window {i + 1} of {K})", \
                    {"iterations": its, "budget": True}
            ub = iv.up(s_hw[i] + x2[i] + Ni)
            lo = np.concatenate([iv.down(s_c[i] - ub), lo_p, Y_lo[i].ravel(order="F")])[:, None]
            hi = np.concatenate([iv.up(s_c[i] + ub), hi_p, Y_hi[i].ravel(order="F")])[:, None]
            psi_b = _split_enclose(f_psi, lo, hi, nx + live[:split], split)
            ql, qh = f_Q.enclose(lo, hi)[:2]
            Qqb = iv.mag(ql, qh)[:, 0].reshape(n, n, order="F")
            Qb = iv.up(Qp + Qqb + inv_res)  # |Q'| <= sum_i w_i |M_i0 M0^-1| + |Q_q| + |M0 Mi - I|
            if not (np.all(np.isfinite(psi_b)) and np.all(np.isfinite(Qb))):
                why = f"the rest could not be enclosed on window {i + 1} of {K}"
                break
            Nq = neumann(Qb)
            if Nq is None:
                why = (f"the inertia's change on window {i + 1} of {K} ([{edges[i] * blk_s:.3g}, "
                       f"{'inf' if last else f'{edges[i + 1] * blk_s:.3g}'}) s) is not shown below 1 "
                       f"(||Q||_inf <= {float(np.max(Qb.sum(axis=1))):.3g})")
                break
            xmax = iv.up(np.abs(s_c[i]) + s_hw[i] + Yw[i] + x2[i] + Ni)
            e_fp = iv.up(M0p @ (J_res @ xmax))  # |M0' Delta_J x_.| for each part x_. of x
            yN = _window_sum(LuC, LlC, LinfC, edges, span, i, rho, r_i)  # |C x_N| on W_i while |rho_N| <= r_i
            terms = {"R": psi_b, "inertia_push": iv.up(Qqb + inv_res) @ a_P[i],
                     "inertia_known": Qb @ iv.up(a_S[i] + a_2[i]), "inertia_rest": Qb @ yN,
                     "rounding": iv.up((eye + 4.0 * Qb) @ e_fp + (eye + Qb) @ tau_res)}
            drive = iv.up(sum(terms.values()))
            r_new = iv.up(Nq @ drive * _UP)
            n_new = _window_sum(Lu, Ll, Linf, edges, span, i, rho, r_new)
            its.append({"window": [float(edges[i] * blk_s), None if last else float(edges[i + 1] * blk_s)],
                        "assumed": Ni.tolist(), "bound": n_new.tolist(), "R_upper": psi_b.tolist(),
                        "rho_assumed": r_i.tolist(), "rho": r_new.tolist(),
                        "inertia_change": float(np.max(Qb.sum(axis=1))),
                        "drive": {k: np.asarray(v).tolist() for k, v in terms.items()}, "second": x2[i].tolist()})
            if np.all(n_new < Ni) and np.all(r_new < r_i):
                rho[i], N[i] = r_new, n_new
                ok = True
                break
            ratio = max(float(np.max(n_new / Ni)), float(np.max(r_new / r_i)))
            if diverging(n_new, n, ratio, ratios):
                why = (f"no self-consistent tube on window {i + 1} of {K}: the bound grows with the tube it assumes "
                       f"(last step: bound / assumed = {ratio:.3g})")
                break
            ratios.append(ratio)
            Ni = np.maximum(Ni, n_new * (1.0 + inflate) + 1e-12)
            r_i = np.maximum(r_i, r_new * (1.0 + inflate) + 1e-15)
        if not ok:
            return False, why or f"no self-consistent tube on window {i + 1} of {K} after {max_iter} iterations", \
                {"iterations": its}
    # |e| <= |e* + x_S| + |Y dp| + |x_2| + N per window (e = e* + xi; e' = xi')
    lin_part = np.array([iv.up(np.maximum(np.abs(s_lo[i] + xs), np.abs(s_hi[i] + xs)) + s_box[i] + Yw[i] + x2[i])
                         for i in range(K)])
    tot = iv.up(lin_part + N)
    xi_b = np.array([iv.up(np.maximum(np.abs(s_lo[i]), np.abs(s_hi[i])) + s_box[i] + Yw[i] + x2[i] + N[i])
                     for i in range(K)])
    return True, "", {"e_bound": tot[:, :n].max(axis=0), "de_bound": tot[:, n:].max(axis=0),
                      "xi_bound": xi_b.max(axis=0), "first": np.max(np.array(Yw), axis=0),
                      "rho_upper": iv.up(rho.max(axis=0) + np.max([Qp @ a for a in a_P], axis=0) + tau_res),
                      "iterations": its,
                      "windows": (edges * blk_s).tolist()}
