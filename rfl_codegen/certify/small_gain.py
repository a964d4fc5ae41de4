"""The small-gain argument: the designed loop's L1 gain against a rigorous enclosure of the remainder.

The error x = [e; de], e = q_d - q, of the robot under a controller obeys

    x' = A_K x + [0; -eta],     eta = K1 e + K2 de - ddq_d + ddq,

where [K1, K2] is the lower block row of the intended linear closed loop A_K
(eq. 11; for Taylor-PD with gains from Lambdas, K1 = -Lambda2, K2 = -Lambda1)
and ddq is what the plant does under the law: ddq = M(q)^-1 (u(q, dq, ref) -
h(q, dq)).  Substituting that ddq eliminates the acceleration *exactly*, so
eta is a function of (t, e, de) and of the plant's parameters only: no
assumption on ddq, no small-gain step through A - M(q).  (eta equals the
paper's A^-1 eps_f evaluated at the closed loop's own ddq.)

The argument (docs/stability.md, "The tracking certificate"):

1. Assume the error stays in a box |e_j| <= T_j, |de_j| <= T'_j.  Over that
   box, every t of the reference (one period covers all time) and every
   parameter in the uncertainty box, an interval branch-and-bound
   (:mod:`.interval`) gives rigorous bounds |eta_k| <= eta_bar_k.
2. From a start on the reference (x(0) = 0), x(t) = -int e^{A_K s} E
   eta(t - s) ds, so |x_i(t)| <= sum_k H_ik eta_bar_k with H_ik the L1 norm
   of the impulse response (e^{A_K s} E)_ik, bounded from above rigorously by
   :func:`l1_gain_matrix`.
3. If that bound is strictly inside the assumed box, the error can never
   reach the box's boundary (the first time it did, the bound would already
   hold there): the bound holds for all time.  The box is iterated (bound ->
   inflated box -> bound) until this holds or it diverges.

The bound is time-invariant: it holds for a start on the reference at any time (every phase of a
periodic reference).  :func:`~.tracking.certify_tracking` runs this argument and the orbit argument
(:mod:`.orbit`) and keeps the tightest bound that holds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .closed_loop import ClosedLoop, ReferenceEnclosure
from .interval import ops as iv
from .tube import ArgumentResult, Budget, Outcome

__all__ = ["SmallGainBound", "eta_bound", "small_gain"]


@dataclass
class SmallGainBound:
    eta_upper: np.ndarray
    eta_lower: np.ndarray
    torque_upper: np.ndarray
    slabs: int
    seconds: float
    finite: bool
    #: the inertia solves behind the bound (:class:`~.closed_loop.SolveStats`: boxes, how many were shown
    #: regular and positive definite, bisections where the regularity test failed)
    inertia: dict | None = None


def eta_bound(loop: ClosedLoop, ref: ReferenceEnclosure, T: np.ndarray, alpha: float, budget: float,
               slabs0: int = 64, rtol: float = 0.1, max_slabs: int = 8192) -> SmallGainBound:
    """Upper bounds on |eta_k| (and |u_k|) over the reference (all t) plus the tube T, and lower bounds.

    A periodic reference is cut into time slabs; the slabs whose bound exceeds (1 + rtol) times the
    largest sampled value are bisected, worst first, until none does, a round improves the largest
    bound by less than 1%, or ``max_slabs`` is reached (the bound is valid at every stage: the
    maximum over a cover of the period).
    """
    t0 = time.perf_counter()
    before = loop.stats.as_dict()
    if ref.period:
        a_ = np.linspace(0.0, ref.period, slabs0 + 1)
        tl, th = a_[:-1], a_[1:]
    else:
        tl = th = None

    def enclose(tlo, thi):
        lo, hi = ref.between(tlo, thi, alpha)
        el, eh, ul, uh = loop.enclose(lo, hi, T)
        m = iv.mag(el, eh)
        m[~np.isfinite(m)] = np.inf
        mu = iv.mag(ul, uh)
        mu[~np.isfinite(mu)] = np.inf
        return lo, hi, m, mu

    lo, hi, m, mu = enclose(tl, th)
    lower = loop.sample_eta(lo, hi, T, per_box=2)
    best = m.max(axis=1)
    while tl is not None and time.perf_counter() - t0 < budget and tl.size < max_slabs:
        need = np.any(m > (1.0 + rtol) * lower[:, None], axis=0)
        if not np.any(need):
            break
        worst = np.max(m / np.maximum(lower[:, None], 1e-300), axis=0)
        idx = np.flatnonzero(need)
        idx = idx[np.argsort(-worst[idx])][: max(1, min(idx.size, max_slabs - tl.size, 512))]
        mid = 0.5 * (tl[idx] + th[idx])
        keep = np.ones(tl.size, dtype=bool)
        keep[idx] = False
        ntl = np.concatenate([tl[idx], mid])
        nth = np.concatenate([mid, th[idx]])
        nlo, nhi, nm, nmu = enclose(ntl, nth)
        lower = np.maximum(lower, loop.sample_eta(nlo, nhi, T, per_box=2, seed=tl.size))
        tl, th = np.concatenate([tl[keep], ntl]), np.concatenate([th[keep], nth])
        lo, hi = np.hstack([lo[:, keep], nlo]), np.hstack([hi[:, keep], nhi])
        m, mu = np.hstack([m[:, keep], nm]), np.hstack([mu[:, keep], nmu])
        now = m.max(axis=1)
        if np.all(np.isfinite(now)) and np.all(now >= 0.99 * best):
            break  # splitting time no longer helps: what is left is the width of the error tube
        best = np.minimum(best, now)
    up = m.max(axis=1)
    inertia = {k: v - before[k] for k, v in loop.stats.as_dict().items()}
    return SmallGainBound(up, np.minimum(lower, up), mu.max(axis=1), int(m.shape[1]), time.perf_counter() - t0,
                          bool(np.all(np.isfinite(up)) and np.all(np.isfinite(mu))), inertia)


def small_gain(loop: ClosedLoop, ref: ReferenceEnclosure, H: np.ndarray, alpha: float, budget: Budget,
               max_iter: int = 30, inflate: float = 0.15, transient=None) -> ArgumentResult:
    """Iterate box -> eta bound -> tube until the tube is strictly inside the box (module docstring).

    ``transient`` (2n,) is sup_t |e^{A_K t}| |x(0)| for a start off the reference, added to every tube.
    The result's ``detail`` is the :class:`SmallGainBound` of the last enclosure (None before the first).
    """
    n = loop.n
    t0 = time.perf_counter()
    x0 = np.zeros(2 * n) if transient is None else np.asarray(transient, dtype=float)
    T = x0 * (1.0 + inflate) + (1e-12 if transient is not None else 0.0)
    its: list[dict] = []
    b = None

    def result(outcome, reason="", tube=None):
        return ArgumentResult("small gain", outcome, reason, tube, its, time.perf_counter() - t0, b)

    for k in range(max_iter):
        if budget.spent:
            return result(Outcome.BUDGET, f"{budget.describe()} after {k} iterations of the small-gain argument")
        if k > 0:  # cheap first: while sampled values already violate the tube, no enclosure can close it
            lo, hi = ref.slabs(np.linspace(0.0, ref.period, 257) if ref.period else None, alpha)
            guess = H @ loop.sample_eta(lo, hi, T, per_box=2) + x0
            if np.any(guess >= T):
                its.append({"assumed": [float(x) for x in T], "sampled_bound": [float(x) for x in guess]})
                if np.any(guess > 10.0) or len(its) >= max_iter:
                    return result(Outcome.OPEN, _sampled_gain_reason(guess, T, growing=True))
                # a component the sampled values already violate (often one the enclosure showed ~0) is
                # doubled past them: 15% steps took 30 iterations on the UR5 under mass=0.01
                T = np.maximum(T * (1.0 + inflate), np.where(guess >= T, 2.0 * guess, 0.0)) + 1e-12
                continue
        b = eta_bound(loop, ref, T, alpha, budget=0.5 * budget.left())  # refining slabs: half of what is left
        if not b.finite:
            its.append({"assumed": [float(x) for x in T], "enclosed": False, "slabs": b.slabs,
                        "inertia_boxes": b.inertia, "seconds": b.seconds})
            if k > 0 and np.any(H @ b.eta_lower + x0 >= T):
                return result(Outcome.OPEN, _sampled_gain_reason(H @ b.eta_lower + x0, T, growing=False))
            ib = b.inertia or {}
            grew = ""
            if any("bound" in it for it in its[:-1]):
                last = [it for it in its if "bound" in it][-1]
                g = float(np.max(np.asarray(last["bound"]) / np.maximum(np.asarray(last["assumed"]), 1e-300)))
                grew = (f", after the tube grew for {len(its) - 1} iteration(s) to {_fmt(T[:n])} rad (last enclosed step: "
                        f"bound / assumed = {g:.3g}): no self-consistent region, the loop gain of the argument is not "
                        "below 1")
            return result(Outcome.OPEN, "the closed loop could not be enclosed over the region (M(q) not shown "
                                        f"regular by the interval solve on {ib.get('boxes', 0)} boxes, "
                                        f"{ib.get('bisections', 0)} of them bisected){grew}")
        tube = iv.up(H @ b.eta_upper + x0)
        its.append({"assumed": [float(x) for x in T], "bound": [float(x) for x in tube],
                    "eta_upper": [float(x) for x in b.eta_upper], "eta_lower": [float(x) for x in b.eta_lower],
                    "slabs": b.slabs, "inertia_boxes": b.inertia, "seconds": b.seconds})
        if (k > 0 or transient is not None) and np.all(tube < T):
            return result(Outcome.CLOSED, tube=tube)
        if np.any(tube > 1e3):
            break
        T = tube * (1.0 + inflate) + 1e-12
    why = "no self-consistent region: the bound on the error grows with the error it assumes"
    if len(its) >= 2 and "bound" in its[-1]:
        g = np.max(np.asarray(its[-1]["bound"]) / np.maximum(np.asarray(its[-1]["assumed"]), 1e-300))
        why += f" (last step: bound / assumed = {g:.3g}; the loop gain of the argument is not below 1)"
    return result(Outcome.OPEN, why)


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in np.asarray(x)) + "]"


def _sampled_gain_reason(bound: np.ndarray, T: np.ndarray, growing: bool) -> str:
    """Why the iteration stops when values of eta actually sampled inside the tube already violate it."""
    g = float(np.max(bound / np.maximum(T, 1e-300)))
    grows = ", growing without bound" if growing else ""
    return ("no self-consistent region: values of eta sampled inside the assumed tube give a bound "
            f"{g:.3g}x the tube{grows} (the loop gain of the argument is not below 1, however tight the enclosure)")


