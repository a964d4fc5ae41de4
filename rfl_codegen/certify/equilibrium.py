"""The equilibrium certificate: a set-point, about the true plant's linearization at its rest point.

The small-gain certificate (:mod:`.small_gain`) asks the *designed* loop e'' = K1 e + K2 e' to explain the
error, and lumps into its remainder everything the plant does otherwise; under a parameter box that remainder
grows with the error it must bound (a UR5 under mass=0.1: sampled values 1.35x the tube).  The orbit certificate
(:mod:`.orbit`) explains it with the loop's own trajectory, but its energy function is one quadratic form for
all joints, loose on arms whose inertias span five decades.  At a set-point the loop's own trajectory is simple:
it comes to rest.  This argument linearizes the *actual* loop there and bounds the rest rigorously.

1. **The rest point.**  With the reference constant, the error obeys M(q; p) e'' = g(e, e'; p), g = -(u(e, e') -
   h(q, dq; p)) at q = q_d - e, dq = -e' (u the controller's law).  For the plant at the box's centre p0 the rest
   point e* solves g(e*, 0; p0) = 0 (Newton, in floating point: e* is a choice, nothing assumes it exact).
2. **The exact error dynamics about it.**  With xi = e - e*, M0 = M(q_d - e*; p0), K_P = -dg/de, K_D = -dg/de'
   and G_p = dg/dp at (e*, 0, p0) (floating-point matrices: choices, used identically below),

       M0 xi'' + K_D xi' + K_P xi = G_p (p - p0) + R(xi, xi'; p) - (M(q; p) - M0) xi'',
       R = g(e* + xi, xi'; p) + K_P xi + K_D xi' - G_p (p - p0),

   exactly.  R vanishes at the centre with its first derivatives in xi, xi' and p (where it is smooth), so its
   enclosure over a tube is second order in the tube and the box (a second-order Taylor form).
3. **The linear part, exactly.**  J = [[0, I], [-M0^-1 K_P, -M0^-1 K_D]] (checked Hurwitz), E = [0; M0^-1].
   The start (e = e' = 0): x* + e^{J t} (-x*), x* = (e*, 0), bounded coherently (it moves from 0 to e*), a start box
   through sup_t |e^{J t}| (:func:`~.linear_bounds.sup_transition`).  The parameters' first-order push is constant
   in time: its response is bounded per parameter by the peak of its step response (or the l1 norm of e^{J t} E G_p,
   twice that on the velocity, if smaller) times the box's half-widths (:func:`_first_order`), so each direction
   stays coherent (a UR5's mass error moves joints 2 and 3 together and leaves the others: within
   1% of the simulated worst plant).  Their second-order response through the inertia, -sum_i dp_i M_i0 xi1'' (M
   is affine in the parameters, M_i0 = dM/dp_i at the rest point), is the response of a cascade of two copies of
   the loop, also bounded per pair of parameters (:func:`_second_order`).
4. **The rest, by the loop's l1 gain.**  What is left, r = R - sum_i dp_i M_i0 (xi_start'' + xi2'' + xi_r'') -
   Q_q M0 xi'' (Q_q the inertia's change over the tube, zero at the rest point), is bounded through
   |M0 xi_r''| <= (I + L_acc) |r| (L_acc the l1 gain from a torque to the loop's restoring torque) in closed form,
   |r| <= (I - W)^-1 (...) with W = (Q_p + |Q_q|)(I + L_acc), Q_p = sum_i w_i |M_i0 M0^-1| (a Perron-scaled Neumann
   bound: W's spectral radius below 1).
5. **A closed tube.**  Assume |xi|, |xi'| <= T; enclose R (a second-order Taylor form) and Q_q (a centred form)
   over it and the box, in interval arithmetic with outward rounding; if the bound is strictly inside T it holds
   for all time (at the first time it were reached, the bound, which depends on the past only, would still hold
   there).  Then |e| <= the start's part + the bounds on xi1, xi2 and the rest's response.

Where it fails: the tube grows, not the linear loop (``benchmarks/equilibrium_slack.py``).  On the PUMA 560 under
mass=0.1, W's spectral radius is 0.43 on the first tube; but that tube must hold the push's whole travel (98 mrad on
joint 5), and R's enclosure over it and the box, [0.087, 0.197, 0.095] N m on joints 1-3, is 2.4-4.5x R's largest
sampled value over the same box and 7-30x the largest |R| along the vertex plants' trajectories: the box forgets that
xi is tied to the parameters (close to their push) and that velocity peaks early while position peaks late.  Its
response grows the tube (9.5x on joint 6) until W's radius passes 1.  Enclosures of R and Q_q 3x tighter would close
it; the centred form of R's Hessian gives 1.5-1.9x (not enough), and splitting the box does not help, since each part
still travels from e = 0.  A tube about the push's own trajectory (xi = its first-order response + a small rest, R
enclosed per time window) is what the measurements point to: :mod:`.equilibrium_windows`, tried where the single
tube does not close (it certifies the PUMA 560 and the UR5 under mass=0.1).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..control.design import Design
from ..model.uncertain import Uncertainty
from .closed_loop import ReferenceEnclosure, law_parts
from .equilibrium_windows import diverging, windowed_tube
from .interval import ops as iv
from .interval.function import CentredForm, TaylorForm2
from .linear_bounds import l1_gain_matrix, sup_transition
from .tube import Budget, Outcome

__all__ = ["EquilibriumResult", "certify_equilibrium"]

_UP = 1.0 + 1e-12  # the relative rounding of a short non-negative matrix-vector product


@dataclass
class EquilibriumResult:
    outcome: Outcome
    reason: str
    tracking_bound: np.ndarray | None = None  # (n,) |e_j| <= |e*_j| + xi_bar_j
    velocity_bound: np.ndarray | None = None  # (n,)
    e_star: np.ndarray | None = None  # (n,) the rest point of the box's centre plant
    xi_bound: np.ndarray | None = None  # (2n,) |xi|, |xi'|
    first_order: np.ndarray | None = None  # (2n,) the parameters' first-order part of the bound on |xi|, |xi'|
    d_upper: np.ndarray | None = None  # (n,) |G_p (p - p0)| + |R| + |Q M xi''| over the tube, N m
    d_lower: np.ndarray | None = None  # (n,) the same at sampled points of the tube and the box
    slowest_pole: float | None = None  # 1/s, of J
    iterations: list = field(default_factory=list)
    seconds: float = 0.0
    windows: list | None = None  # the windowed argument's window edges (s), where it is the one that closed

    @property
    def ok(self) -> bool:
        return self.outcome is Outcome.CLOSED


def _constant_reference(ref: ReferenceEnclosure):
    """(q_d, dq_d, ddq_d) of a constant closed-form reference, or None."""
    if ref.sym is None or ref.period:
        return None
    lo, hi = ref.between(None, None, 1.0)
    if not np.array_equal(lo, hi):
        return None
    n = ref.n
    v = lo[:, 0]
    return v[:n], v[n:2 * n], v[2 * n:]


def certify_equilibrium(design: Design, name: str, unc: Uncertainty, ref: ReferenceEnclosure, x0_box=None,
                        budget: Budget | float = 30.0, max_iter: int = 40, inflate: float = 0.15,
                        seed: int = 0, windows: int = 32, tighten: bool = False) -> EquilibriumResult:
    """The equilibrium certificate (module docstring) of law ``name`` on ``design`` at the set-point ``ref``, for the
    plants of ``unc``'s box: from a start on the reference (e = e' = 0, at any time: the loop is time-invariant),
    or with ``x0_box`` (2n) from any start |e(0) - 0|, |e'(0)| <= x0_box at t = 0.  Where the single tube does not
    close, the windowed argument (:mod:`.equilibrium_windows`, ``windows`` geometric time windows; 0: never); with
    ``tighten``, also where it does, keeping the tighter bound (sum over joints of the ratios), where the budget left
    allows it (:data:`TIGHTEN_COST`)."""
    if not isinstance(budget, Budget):
        budget = Budget(float(budget))
    t_start = time.perf_counter()
    b_start = budget.elapsed()
    sp = _constant_reference(ref)
    if sp is None:
        return EquilibriumResult(Outcome.NOT_APPLICABLE, "the equilibrium certificate is for a constant reference "
                                 "(a set-point) in closed form")
    qd, dqd, ddqd = sp
    parts = law_parts(design, name, unc)
    n = parts.n
    if np.any(dqd != 0) or np.any(ddqd != 0):
        return EquilibriumResult(Outcome.NOT_APPLICABLE, "the reference is constant but has a velocity or "
                                 "acceleration: not a set-point")
    K1, K2 = ca.DM(parts.K[:, :n]), ca.DM(parts.K[:, n:])
    lo_p, hi_p = (np.asarray(x, dtype=float) for x in parts.par_box)
    p0, w = 0.5 * (lo_p + hi_p), iv.up(0.5 * (hi_p - lo_p))
    P = int(p0.size)
    # g(e, e'; p) and the inertia at q = q_d - e, dq = -e'
    e, de = ca.SX.sym("e", n), ca.SX.sym("de", n)

    def at(x):
        return ca.substitute(ca.substitute(x, parts.q, ca.DM(qd) - e), parts.dq, ca.DM(dqd) - de)

    u = ca.mtimes(at(parts.Ahat), ca.DM(ddqd) - ca.mtimes(K1, e) - ca.mtimes(K2, de)) + at(parts.rho)
    g = -(u - at(parts.h))
    Mq = at(parts.M)
    pars = parts.par
    f_lin = ca.Function("g_lin", [e, de, pars], [g, ca.jacobian(g, e), ca.jacobian(g, de),
                                                ca.densify(ca.jacobian(g, pars)), Mq])
    # 1. the rest point of the centre plant
    es = np.zeros(n)
    zero = np.zeros(n)
    for _ in range(50):
        gv, Ge = (np.array(x, dtype=float) for x in f_lin(es, zero, p0)[:2])
        if not (np.all(np.isfinite(gv)) and np.all(np.isfinite(Ge))):
            break
        try:
            step = np.linalg.solve(Ge, gv.ravel())
        except np.linalg.LinAlgError:
            break
        es = es - step
        if np.max(np.abs(step)) <= 1e-15 * max(1.0, float(np.max(np.abs(es)))):
            break
    gv, Ge, Gd, Gp, M0 = (np.array(x, dtype=float) for x in f_lin(es, zero, p0))
    scale = max(1.0, float(np.max(np.abs(Ge))) * max(1e-3, float(np.max(np.abs(es)))))
    if not (np.all(np.isfinite(gv)) and np.max(np.abs(gv)) <= 1e-9 * scale):
        return EquilibriumResult(Outcome.OPEN, "no rest point of the loop near the set-point was found (Newton on "
                                 f"the centre plant did not converge: residual {np.max(np.abs(gv)):.3g} N m)",
                                 seconds=time.perf_counter() - t_start)
    Gp = Gp.reshape(n, P)
    KP, KD = -Ge, -Gd
    Mi = np.linalg.inv(M0)
    J = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ KP, -Mi @ KD]])
    eig = np.linalg.eigvals(J)
    slowest = float(np.max(eig.real))
    if not slowest < 0:
        return EquilibriumResult(Outcome.OPEN, f"the loop linearized at its rest point is not stable (an "
                                 f"eigenvalue with real part {slowest:.3g} 1/s)", e_star=es, slowest_pole=slowest,
                                 seconds=time.perf_counter() - t_start)
    E = np.vstack([np.zeros((n, n)), Mi])
    H = l1_gain_matrix(J, E)[0]  # (2n, n)
    live = np.flatnonzero(hi_p > lo_p)  # a fixed parameter (the payload of a mass-only box) is not (w rounds up to 5e-324)
    first = np.zeros(2 * n)
    if live.size:  # the parameters' first-order push, each direction coherent
        first = _first_order(J, E, Gp[:, live], w[live])
    x0 = np.zeros(2 * n) if x0_box is None else np.asarray(x0_box, dtype=float)
    # the error itself from a start on the reference: e* + [e^{J t} (-x*)], coherent (it moves from 0 towards e*), and
    # a start box x0 about it through sup |e^{J t}|
    xs = np.concatenate([es, np.zeros(n)])
    Cacc = np.hstack([-KP, -KD])
    # a start box's parts, sup |e^{J t}| x0 and sup |C e^{J t}| x0 (none from a start on the reference)
    box_x = iv.up(sup_transition(J) @ x0 * _UP) if np.any(x0) else np.zeros(2 * n)
    box_acc = iv.up(sup_transition(J, C=Cacc) @ x0 * _UP) if np.any(x0) else np.zeros(n)
    settle = sup_transition(J, B=-xs[:, None], D=xs[:, None])[:, 0]  # sup |x* + e^{J t} (-x*)|: e and e' (e*' = 0)
    start_e = iv.up(settle + box_x)  # the bound on |e|, |e'| from the start alone
    # on |xi|, |xi'|: the tube's part from the start, xi(0) = (e(0) - e*, e'(0)): e^{J t} (-x*) coherent (one direction,
    # not |x*| joint by joint), a start box x0 about it through sup |e^{J t}|
    start = iv.up(sup_transition(J, B=-xs[:, None])[:, 0] + box_x)
    # the inertia torque M0 xi'' = d - K_D xi' - K_P xi of the linear loop: from the start, from the parameters' push
    # (coherent), and per unit of the rest (its l1 gain, plus the rest itself)
    acc_start = iv.up(sup_transition(J, B=-xs[:, None], C=Cacc)[:, 0] + box_acc)
    acc_push = jacc_push = np.zeros(n)
    if live.size:  # the push's inertia torque M0 xi1'' and its acceleration xi1'' (the lower block of e^{J t} E G_p)
        U = sup_transition(J, B=E @ Gp[:, live], C=np.vstack([np.hstack([np.zeros((n, n)), M0]),
                                                              np.hstack([np.zeros((n, n)), np.eye(n)])])) @ w[live]
        acc_push, jacc_push = iv.up(U[:n] * _UP), iv.up(U[n:] * _UP)
    L_acc = l1_gain_matrix(J, E, C=Cacc)[0]
    I_L = iv.up(np.eye(n) + L_acc)
    # floating point: the linear model is J, E as computed, with Mi only nearly M0^-1.  With M0' = Mi^-1 (exactly) the
    # identities below hold for M0', and M(q; p) - M0' = (M - M0) + (M0 - M0'), (M0 - M0') Mi = M0 Mi - I: its bound
    # joins Qq; J's lower block differs from -Mi [K_P, K_D] by its matmul's rounding, a torque M0' (delta x) moved
    # into the rest (gam: n ulps of the products' magnitudes, with a margin)
    gam = 4.0 * (n + 2) * np.finfo(float).eps
    aM0, aMi = np.abs(M0), np.abs(Mi)
    inv_res = iv.up(np.abs(np.eye(n) - M0 @ Mi) + gam * (aM0 @ aMi))
    J_res = iv.up(gam * np.hstack([aMi @ np.abs(KP), aMi @ np.abs(KD)]))  # |fl(-Mi K) + Mi K|
    N_res = _neumann(inv_res)  # M0' = (I - (I - M0 Mi))^-1 M0, so |M0'| <= N_res |M0|
    if N_res is None:
        return EquilibriumResult(Outcome.OPEN, "the inertia at the rest point is too ill-conditioned to invert in "
                                 "floating point", e_star=es, seconds=time.perf_counter() - t_start)
    M0p = iv.up(N_res @ aM0 * _UP)
    if live.size:  # acc_push is of M0 xi1'': M0' xi1'' differs by (M0' - M0) xi1'' = (I - M0 Mi) M0' xi1''
        acc_push = iv.up(acc_push + inv_res @ (M0p @ jacc_push) * _UP)
    # 2. R and M - M0 over a tube: z = (xi, xi', p), centred at (0, 0, p0)
    xi, dxi = ca.SX.sym("xi", n), ca.SX.sym("dxi", n)
    z = ca.vertcat(xi, dxi, pars)
    sub_e = {"e": ca.DM(es) + xi, "de": dxi}
    g_z = ca.substitute(ca.substitute(g, e, sub_e["e"]), de, sub_e["de"])
    M_z = ca.substitute(ca.substitute(Mq, e, sub_e["e"]), de, sub_e["de"])
    R = g_z + ca.mtimes(ca.DM(KP), xi) + ca.mtimes(ca.DM(KD), dxi) - ca.mtimes(ca.DM(Gp), pars - ca.DM(p0))
    f_R = _remainder_form(ca.Function("R", [z], [R]), n, P)
    num_R = ca.Function("R_num", [z], [R])
    # the inertia's change M(q; p) - M0 = sum_i (p_i - p0_i) M_i0 + Qq M0 (M affine in the parameters: checked), M_i0 =
    # dM/dp_i at the rest point, Qq M0 = sum_i (p_i - p0_i) (M_i(q) - M_i0) + M(q; p0) - M0 (zero at the rest point)
    Mi_dm = ca.DM(Mi)
    M_p0 = ca.substitute(M_z, pars, ca.DM(p0))
    cols = [ca.vec(ca.mtimes(M_p0 - ca.DM(M0), Mi_dm))]
    Mk0 = []
    if live.size:
        dM = ca.jacobian(ca.vec(M_z), pars)
        if not ca.jacobian(ca.vec(dM), pars).is_zero():
            return EquilibriumResult(Outcome.NOT_APPLICABLE, "the inertia is not affine in the uncertain parameters",
                                     e_star=es, seconds=time.perf_counter() - t_start)
        f_dM = ca.Function("dM", [z], [dM])
        at0 = np.array(f_dM(np.concatenate([np.zeros(2 * n), p0])), dtype=float)
        Mk0 = [at0[:, int(k)].reshape(n, n, order="F") for k in live]
        cols += [ca.vec(ca.mtimes(ca.reshape(dM[:, int(k)], n, n) - ca.DM(Mk0[j]), Mi_dm)) for j, k in enumerate(live)]
    f_Q = CentredForm(ca.Function("Qq", [z], [ca.vertcat(*cols)]), wrt=np.arange(2 * n))
    push = iv.up(np.abs(Gp) @ w * _UP)  # |G_p (p - p0)|
    # the parameters' second-order response, coherent: xi2 = sum_i,k dp_i dp_k y_ik, y_ik the loop's response to the
    # torque -M_i0 xi1_k'' (xi1_k'' the first-order push's acceleration, the lower block of e^{J t} E G_p,k): the
    # cascade z' = [[J, 0], [-E M_i0 [0 I], J]] z from z(0) = [E G_p,k; 0], y_ik its second block; and its inertia
    # torque M0 xi2'' = [-K_P, -K_D] y_ik - M_i0 xi1_k''
    second, acc2, Qp = _second_order(J, E, Gp, live, w, Mk0, Cacc, Mi)

    def enclose(T):
        lo = np.concatenate([-T, lo_p])[:, None]
        hi = np.concatenate([T, hi_p])[:, None]
        rl, rh = f_R.enclose(lo, hi)[:2]
        Rb = iv.mag(rl, rh)[:, 0]
        ql, qh = f_Q.enclose(np.concatenate([-T, p0])[:, None], np.concatenate([T, p0])[:, None])[:2]
        parts_ = iv.mag(ql, qh)[:, 0].reshape(-1, n * n)
        Qq = parts_[0] + (iv.up(w[live] @ parts_[1:] * _UP) if live.size else 0.0)
        return Rb, iv.up(iv.up(Qq).reshape(n, n, order="F") + inv_res)

    T = iv.up(start + first) * (1.0 + inflate) + 1e-9
    single = None  # the single tube's result, where it closes
    its: list[dict] = []
    ratios: list[float] = []
    why = f"no self-consistent tube after {max_iter} iterations"
    for _k in range(max_iter):
        if budget.spent:
            return EquilibriumResult(Outcome.BUDGET, f"{budget.describe()} during the equilibrium certificate's "
                                     "iteration", e_star=es, iterations=its, slowest_pole=slowest,
                                     seconds=time.perf_counter() - t_start)
        Rb, Qq = enclose(T)
        if not (np.all(np.isfinite(Rb)) and np.all(np.isfinite(Qq))):
            why = "the remainder could not be enclosed over the tube (the plant's expressions over the box)"
            break
        # xi = xi_start + xi1 + xi2 + xi_r, xi_r the response to r = R - sum_i dp_i M_i0 (xi_start'' + xi2'' + xi_r'')
        # - Qq M0 xi'', with |M0 xi_r''| <= (I + L_acc) |r|:
        # |r| <= (I - (Qp + |Qq|)(I + L_acc))^-1 (|R| + Qp (acc_start + acc2) + |Qq| (acc_start + acc_push + acc2))
        Qall = iv.up(Qp + Qq)
        q_inf = float(np.max(Qall.sum(axis=1)))
        W = iv.up(Qall @ I_L * _UP)
        gain = float(np.max(np.abs(np.linalg.eigvals(W)))) if np.all(np.isfinite(W)) else math.inf  # an estimate
        N = _neumann(W)
        if N is None:
            why = (f"the inertia's change over the tube and the box, ||(M - M0) M0^-1||_inf <= {q_inf:.3g}, times the "
                   f"loop's inertia-torque gain is not below 1 (spectral radius about {gain:.3g})")
            if ratios:  # it was below 1 on a smaller tube: the tube's growth is what failed
                why += (f", after the tube grew by {', '.join(f'{x:.3g}x' for x in ratios)} (the remainder over each "
                        f"tube larger than the loop absorbs: R up to {its[0]['R_upper_max']:.3g} N m on the first)")
            its.append({"assumed": T.tolist(), "R_upper": Rb.tolist(), "R_upper_max": float(np.max(Rb)),
                        "inertia_change": q_inf, "loop_gain": gain})
            break
        drive = iv.up(Rb + Qp @ iv.up(acc_start + acc2) * _UP + Qq @ iv.up(acc_start + acc_push + acc2) * _UP
                      + M0p @ (J_res @ T) * _UP)
        rest = iv.up(N @ drive * _UP)
        rest_part = iv.up(first + second + H @ rest * _UP)
        new = iv.up(start + rest_part)
        its.append({"assumed": T.tolist(), "bound": new.tolist(), "R_upper": Rb.tolist(), "R_upper_max": float(np.max(Rb)),
                    "inertia_change": q_inf, "loop_gain": gain})
        if np.all(new < T):
            d_up = iv.up(push + rest)
            lower = _sampled_d(num_R, T, lo_p, hi_p, Gp, p0, n, seed)
            e_all = np.minimum(iv.up(np.abs(xs) + new), iv.up(start_e + rest_part))  # |e|, |e'|: both hold
            single = EquilibriumResult(Outcome.CLOSED, "", e_all[:n], e_all[n:], es, new, first, d_up,
                                       np.minimum(lower, d_up), slowest, its, time.perf_counter() - t_start)
            break
        ratio = float(np.max(new / T))
        if diverging(new, n, ratio, ratios):
            why = (f"no self-consistent tube: the bound grows with the tube it assumes (last step: bound / assumed = "
                   f"{ratio:.3g})")
            break
        ratios.append(ratio)
        T = np.maximum(T, new * (1.0 + inflate) + 1e-12)  # the components already inside keep their tube
    if single is not None and not (tighten and windows):
        return single
    if single is not None and WINDOWED_SHARE * budget.left() < TIGHTEN_COST * (budget.elapsed() - b_start):
        return single  # the windowed form would not finish in the budget (its interval programs are built unchecked)
    if windows:  # the tube about the linear response's own trajectory, per time window (equilibrium_windows.py)
        ok, why_w, info = windowed_tube(n=n, P=P, J=J, E=E, KP=KP, KD=KD, Gp=Gp, M0=M0, Mi=Mi, es=es, x0=x0, p0=p0,
                                        lo_p=lo_p, hi_p=hi_p, g_z=g_z, M_z=M_z, xi=xi, dxi=dxi, pars=pars,
                                        inv_res=inv_res, J_res=J_res, M0p=M0p, live=live, Mk0=Mk0, Qp=Qp,
                                        neumann=_neumann, budget=budget.sub(WINDOWED_SHARE),
                                        windows=windows)
        its = its + [dict(it, argument="windowed") for it in info["iterations"]]
        if ok and single is not None and float(np.sum(info["e_bound"] / np.maximum(single.tracking_bound, 1e-300))) >= n:
            single.iterations = its  # the single tube's bound is the tighter one
            single.seconds = time.perf_counter() - t_start
            return single
        if ok:
            e_all = info["e_bound"], info["de_bound"]
            d_up = iv.up(push + info["rho_upper"])
            lower = _sampled_d(num_R, info["xi_bound"], lo_p, hi_p, Gp, p0, n, seed)
            return EquilibriumResult(Outcome.CLOSED, "", e_all[0], e_all[1], es, info["xi_bound"], info["first"],
                                     d_up, np.minimum(lower, d_up), slowest, its, time.perf_counter() - t_start,
                                     windows=info["windows"])
        if single is not None:  # it closed; the windowed form did not tighten it
            single.iterations = its
            single.seconds = time.perf_counter() - t_start
            return single
        if info.get("budget"):
            return EquilibriumResult(Outcome.BUDGET, why_w, e_star=es, iterations=its, slowest_pole=slowest,
                                     seconds=time.perf_counter() - t_start)
        why = f"{why}; per time window: {why_w}"
    return EquilibriumResult(Outcome.OPEN, why, e_star=es, first_order=first, slowest_pole=slowest,
                             iterations=its, seconds=time.perf_counter() - t_start)


def _second_order(J, E, Gp, live, w, Mk0, Cacc, Mi):
    """(sup |xi2|, |xi2'| (2n), sup |M0 xi2''| (n), Qp = sum_i w_i |M_i0 M0^-1| (n, n)): the parameters' second-order
    response, coherent.  xi2 = sum_i,k dp_i dp_k y_ik with y_ik the loop's response to the torque -M_i0 xi1_k''
    (xi1_k'' the first-order push's acceleration, the lower block of e^{J t} E G_p,k): the cascade z' = [[J, 0],
    [-E M_i0 [0 I], J]] z from z(0) = [E G_p,k; 0], y_ik its second block, and M0 xi2'' = [-K_P, -K_D] y_ik - M_i0
    xi1_k''."""
    n = E.shape[1]
    Qp = np.zeros((n, n))
    second = np.zeros(2 * n)
    acc2 = np.zeros(n)
    if not live.size:
        return second, acc2, Qp
    Z2, Zn = np.zeros((2 * n, 2 * n)), np.zeros((n, n))
    sel = np.hstack([Zn, np.eye(n)])  # the lower block of a 2n state
    Bk = np.vstack([E @ Gp[:, live], np.zeros((2 * n, live.size))])
    for j, k in enumerate(live):
        Aij = np.block([[J, Z2], [-E @ Mk0[j] @ sel, J]])
        Cij = np.vstack([np.hstack([Z2, np.eye(2 * n)]), np.hstack([-Mk0[j] @ sel, Cacc])])
        U = sup_transition(Aij, B=Bk, C=Cij) @ w[live] * w[k]
        second = iv.up(second + U[:2 * n] * _UP)
        acc2 = iv.up(acc2 + U[2 * n:] * _UP)
        Qp = iv.up(Qp + w[k] * np.abs(Mk0[j] @ Mi) * _UP)
    return second, acc2, iv.up(Qp * (1.0 + 1e-9))  # (M_i0 M0^-1 in floating point)


def _first_order(J, E, Gp, w):
    """sup_t |xi1(t)| (2n), xi1 = sum_k dp_k y_k the parameters' first-order push, y_k the response of (J, E) to the
    constant torque G_p,k from 0, per parameter (coherent).  Two bounds, the smaller kept: the l1 norm of e^{J s} E G_p,k
    (loose on the velocity, whose impulse response changes sign: twice its peak), and the step response itself,
    y_k(t) = Y_k - e^{J t} Y_k with Y_k = -J^-1 E G_p,k: with Y_k as computed, y_k minus that exact response is the
    response to the residual a_k = J Y_k + E G_p,k (enclosed with its rounding), at most L1(e^{J s}) |a_k|."""
    nx = J.shape[0]
    EG = E @ Gp
    by_l1 = iv.up(l1_gain_matrix(J, EG)[0] @ w * _UP)
    Y = -np.linalg.solve(J, EG)
    gam = 4.0 * (nx + 2) * np.finfo(float).eps
    res = iv.up(np.abs(J @ Y + EG) + gam * (np.abs(J) @ np.abs(Y) + np.abs(E) @ np.abs(Gp) + np.abs(EG)))
    if not (np.all(np.isfinite(Y)) and np.all(np.isfinite(res))):
        return by_l1
    step = sup_transition(J, B=-Y, D=Y) @ w
    resid = l1_gain_matrix(J, np.eye(nx))[0] @ (res @ w)
    return np.minimum(by_l1, iv.up((step + resid) * _UP))


def _neumann(W: np.ndarray) -> np.ndarray | None:
    """An entrywise upper bound on (I - W)^-1 = sum_k W^k for W >= 0 (n, n), None where none is shown.

    With a positive scaling D (the Perron vector of W, floored), V = D^-1 W D has ||V||_inf = eta < 1 whenever the
    spectral radius of W is (for the exact Perron vector of an irreducible W), and sum_k W^k = D (sum_k V^k) D^-1
    <= D (I + V + V^2 + eta^3 / (1 - eta)) D^-1 entrywise (every entry of V^k is at most eta^k).  D is any positive
    vector: the bound holds for it whatever its accuracy."""
    n = W.shape[0]
    if not np.all(np.isfinite(W)):
        return None
    ev, vec = np.linalg.eig(W)
    v = np.abs(np.real(vec[:, int(np.argmax(np.real(ev)))]))
    top = float(np.max(v)) if v.size else 0.0
    D = np.maximum(v, 1e-6 * top) if top > 0 else np.ones(n)
    V = iv.up((W * D[None, :] / D[:, None]) * (1.0 + 1e-12))
    eta = float(np.max(V.sum(axis=1))) * _UP
    if not eta < 1.0:
        return None
    S = iv.up((np.eye(n) + V + iv.up(V @ V * _UP) + eta ** 3 / (1.0 - eta)) * _UP)
    return iv.up(S * D[:, None] / D[None, :] * (1.0 + 1e-12))


#: The windowed argument's share of what is left of the budget when the single tube does not close (the rest stays for
#: the arguments a caller tries next)
WINDOWED_SHARE = 0.6

#: With ``tighten``, the windowed form runs only if its share of the budget left is at least this many times what the
#: single tube took (it took 3.6x on planar3 and 5.0x on the PUMA 560 under mass=0.05)
TIGHTEN_COST = 6.0

#: The largest Hessian (entries: outputs x pairs of inputs) the remainder's second-order Taylor form is built with.
MAX_R_HESSIAN = 4000


def _remainder_form(f: ca.Function, n: int, P: int):
    """R's enclosure: the second-order Taylor form in (xi, xi', p) (R and its gradient vanish at the centre, so it is
    second order over the box), in (xi, p) with the mean value in xi' where that Hessian is too large, else the
    mean-value form."""
    m = 2 * n + P
    if n * m * (m + 1) // 2 <= MAX_R_HESSIAN:
        return TaylorForm2(f, second=np.arange(m))
    u = np.concatenate([np.arange(n), 2 * n + np.arange(P)])
    if n * u.size * (u.size + 1) // 2 <= MAX_R_HESSIAN:
        return TaylorForm2(f, second=u, first=n + np.arange(n))
    return CentredForm(f)


def _sampled_d(num_R, T, lo_p, hi_p, Gp, p0, n, seed, k: int = 64) -> np.ndarray:
    """max |G_p (p - p0) + R| at random corners of the tube and the box: a lower bound on the largest value of the
    forcing :func:`certify_equilibrium`'s d bound encloses."""
    rng = np.random.default_rng(seed)
    sg = np.sign(rng.standard_normal((2 * n, k)))
    Z = np.vstack([sg * T[:2 * n, None], np.where(rng.random((lo_p.size, k)) < 0.5, lo_p[:, None], hi_p[:, None])])
    r = np.array(num_R.map(k)(Z))
    return np.max(np.abs(r + Gp @ (Z[2 * n:] - p0[:, None])), axis=1)
