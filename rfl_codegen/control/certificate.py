"""A tracking certificate that is a guarantee: the closed loop as it is, a rigorous remainder, a verdict.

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

When this small-gain argument does not close on a closed-form reference (exo4 on (36): the
plant's inertia scales the designed gains by 0.23-5.4 along it), the orbit certificate of
:mod:`.orbit` is tried: a validated enclosure of the loop's own computed trajectory, proved with
an energy function in the true inertia; the result's ``method`` says which argument holds.

The region the bound holds on (reference plus tube) is checked against the
joint position and velocity limits, and the torque over it against the torque
limits, since saturation would void the argument.  A user region is checked,
not trusted.  When it fails, the largest reference amplitude alpha (the
reference's deviation from O scaled by alpha) that can be certified is found
by bisection.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import progress
from ..errors import DesignError
from ..model.uncertain import Uncertainty
from . import interval_ops as iv
from .closed_loop import ClosedLoop, ReferenceEnclosure, intended_AK
from .design import Design
from .linear_bounds import decay_rate, l1_gain_matrix, sup_transition
from .orbit import certify_orbit
from .stability import is_hurwitz

# ClosedLoop, ReferenceEnclosure, intended_AK and the linear bounds are re-exported for convenience
__all__ = ["ClosedLoop", "ReferenceEnclosure", "TrackingCertificate", "certify_tracking", "decay_rate", "intended_AK",
           "l1_gain_matrix", "sup_transition"]


# ------------------------------------------------------------------ the certificate


@dataclass
class TrackingCertificate:
    """The verdict and the bounds of :func:`certify_tracking` (see the module docstring)."""

    verdict: str
    reasons: list[str]
    robot: str
    controller: str
    reference: str
    reference_enclosure: str
    uncertainty: Uncertainty
    tracking_bound: np.ndarray | None
    velocity_bound: np.ndarray | None
    region: dict | None
    eta_upper: np.ndarray | None
    eta_lower: np.ndarray | None
    eta_norm_upper: float | None
    torque_upper: np.ndarray | None
    L1: np.ndarray
    L1_estimate: np.ndarray
    decay: dict
    iterations: list[dict]
    amplitude: float | None
    seconds: float
    remainder_method: str
    notes: list[str] = field(default_factory=list)
    joint_names: list[str] = field(default_factory=list)
    method: str = "small gain"
    remainder_label: str = "eta"
    remainder_quantity: str = "eta = A^-1 eps_f along the closed loop (ddq eliminated), per joint, rad/s^2"

    @property
    def certified(self) -> bool:
        return self.verdict == "certified"

    def __repr__(self) -> str:
        b = "" if self.tracking_bound is None else f", |e| <= {np.array2string(self.tracking_bound, precision=3)}"
        return f"TrackingCertificate({self.robot!r}, {self.controller}, {self.reference}: {self.verdict}{b})"

    def as_dict(self) -> dict:
        def fl(x):
            return None if x is None else [float(v) for v in np.asarray(x).reshape(-1)]

        return {
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "method": self.method,
            "robot": self.robot,
            "controller": self.controller,
            "reference": self.reference,
            "reference_enclosure": self.reference_enclosure,
            "uncertainty": self.uncertainty.as_dict(),
            "tracking_bound": fl(self.tracking_bound),
            "velocity_bound": fl(self.velocity_bound),
            "region": self.region,
            "remainder": {
                "upper": fl(self.eta_upper),
                "lower": fl(self.eta_lower),
                "norm_upper": self.eta_norm_upper,
                "quantity": self.remainder_quantity,
                "method": self.remainder_method,
            },
            "torque_upper": fl(self.torque_upper),
            "l1_gain": {"upper": [fl(r) for r in self.L1], "estimate": [fl(r) for r in self.L1_estimate]},
            "decay": self.decay,
            "iterations": self.iterations,
            "largest_certified_amplitude": self.amplitude,
            "seconds": self.seconds,
            "notes": list(self.notes),
        }


@dataclass
class _Bound:
    eta_upper: np.ndarray
    eta_lower: np.ndarray
    torque_upper: np.ndarray
    slabs: int
    seconds: float
    finite: bool


def _eta_bound(loop: ClosedLoop, ref: ReferenceEnclosure, T: np.ndarray, alpha: float, budget: float,
               slabs0: int = 64, rtol: float = 0.1, max_slabs: int = 8192) -> _Bound:
    """Upper bounds on |eta_k| (and |u_k|) over the reference (all t) plus the tube T, and lower bounds.

    A periodic reference is cut into time slabs; the slabs whose bound exceeds (1 + rtol) times the
    largest sampled value are bisected, worst first, until none does, a round improves the largest
    bound by less than 1%, or ``max_slabs`` is reached (the bound is valid at every stage: the
    maximum over a cover of the period).
    """
    t0 = time.perf_counter()
    if ref.period:
        a_ = np.linspace(0.0, ref.period, slabs0 + 1)
        tl, th = a_[:-1], a_[1:]
    else:
        tl = th = None

    def enclose(tlo, thi):
        lo, hi = ref.between(tlo, thi, alpha)
        el, eh, ul, uh = loop.enclose(lo, hi, T)
        m = np.maximum(np.abs(el), np.abs(eh))
        m[~np.isfinite(m)] = np.inf
        mu = np.maximum(np.abs(ul), np.abs(uh))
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
    return _Bound(up, np.minimum(lower, up), mu.max(axis=1), int(m.shape[1]), time.perf_counter() - t0,
                  bool(np.all(np.isfinite(up)) and np.all(np.isfinite(mu))))


def _fixed_point(loop: ClosedLoop, ref: ReferenceEnclosure, H: np.ndarray, alpha: float, budget: float,
                 max_iter: int = 30, inflate: float = 0.15, transient=None):
    """Iterate box -> eta bound -> tube until the tube is strictly inside the box.

    ``transient`` (2n,) is sup_t |e^{A_K t}| |x(0)| for a start off the reference, added to every tube.
    Returns (ok, tube, bound, iterations, reason).
    """
    n = loop.n
    x0 = np.zeros(2 * n) if transient is None else np.asarray(transient, dtype=float)
    T = x0 * (1.0 + inflate) + (1e-12 if transient is not None else 0.0)
    its: list[dict] = []
    t0 = time.perf_counter()
    b = None
    for k in range(max_iter):
        if time.perf_counter() - t0 > budget:  # a safety cap: the iteration normally ends on its own criteria
            return False, None, b, its, f"time budget ({budget:g} s) spent after {k} iterations"
        if k > 0:  # cheap first: while sampled values already violate the tube, no enclosure can close it
            lo, hi = ref.slabs(np.linspace(0.0, ref.period, 257) if ref.period else None, alpha)
            guess = H @ loop.sample_eta(lo, hi, T, per_box=2) + x0
            if np.any(guess >= T):
                its.append({"assumed": [float(x) for x in T], "sampled_bound": [float(x) for x in guess]})
                if np.any(guess > 10.0) or len(its) >= max_iter:
                    return False, None, b, its, _sampled_gain_reason(guess, T, growing=True)
                T = np.maximum(T, guess) * (1.0 + inflate) + 1e-12
                continue
        b = _eta_bound(loop, ref, T, alpha, budget=budget)
        if not b.finite:
            if k > 0 and np.any(H @ b.eta_lower + x0 >= T):
                return False, None, b, its, _sampled_gain_reason(H @ b.eta_lower + x0, T, growing=False)
            return False, None, b, its, ("the closed loop could not be enclosed over the region (M(q) not shown "
                                         "regular by the interval solve)")
        tube = iv.up(H @ b.eta_upper + x0)
        its.append({"assumed": [float(x) for x in T], "bound": [float(x) for x in tube],
                    "eta_upper": [float(x) for x in b.eta_upper], "eta_lower": [float(x) for x in b.eta_lower],
                    "slabs": b.slabs, "seconds": b.seconds})
        if (k > 0 or transient is not None) and np.all(tube < T):
            return True, tube, b, its, ""
        if np.any(tube > 1e3):
            break
        T = tube * (1.0 + inflate) + 1e-12
    grow = [it["bound"] for it in its]
    why = "no self-consistent region: the bound on the error grows with the error it assumes"
    if len(grow) >= 2:
        g = np.max(np.asarray(grow[-1]) / np.maximum(np.asarray(its[-1]["assumed"]), 1e-300))
        why += f" (last step: bound / assumed = {g:.3g}; the loop gain of the argument is not below 1)"
    return False, None, b, its, why


def _sampled_gain_reason(bound: np.ndarray, T: np.ndarray, growing: bool) -> str:
    """Why the iteration stops when values of eta actually sampled inside the tube already violate it."""
    g = float(np.max(bound / np.maximum(T, 1e-300)))
    grows = ", growing without bound" if growing else ""
    return ("no self-consistent region: values of eta sampled inside the assumed tube give a bound "
            f"{g:.3g}x the tube{grows} (the loop gain of the argument is not below 1, however tight the enclosure)")


def certify_tracking(design: Design, controller: str = "taylor_pd", reference: str | None = None,
                     uncertainty: Uncertainty | None = None, region=None, budget: float = 30.0,
                     find_amplitude: bool = True, t_end: float = 20.0, e0=None, de0=None,
                     orbit: bool = True) -> TrackingCertificate:
    """Certify that the robot under ``controller`` tracks ``reference`` within a guaranteed bound.

    Parameters
    ----------
    design : Design
    controller : str
        ``taylor_pd`` or another Taylor-PD variant, or ``computed_torque``.
    reference : str
        A reference name as for ``simulate`` (``exo4``, ``setpoint[:...]``,
        ``duffing``, ``csv:FILE``).  Closed-form references are enclosed
        rigorously over a period; sampled ones by the hull of their samples,
        which makes the result conditional and the verdict "not certified".
    uncertainty : Uncertainty, optional
        Parameter box of the plant (per-link mass factors, tip payload).
    region : Region, optional
        Half-widths around O (q, dq, ddq) that the certified region must lie in.
    budget : float
        Seconds for the fixed-point iteration (the amplitude search gets as much again, the orbit
        certificate four times as much; each is a safety cap, the iterations end on their own criteria).
    find_amplitude : bool
        On failure, bisect for the largest certifiable reference amplitude.
    t_end : float
        Horizon of a sampled reference.
    e0, de0 : array_like, optional
        A start off the reference: |e(0)| <= e0, |de(0)| <= de0 per joint (rad, rad/s).  The bound then
        adds the transient sup_t |e^{A_K t}| [e0; de0] (:func:`sup_transition`).
    orbit : bool
        When the small-gain argument does not close on a closed-form reference, try the orbit
        certificate (:mod:`.orbit`: a validated enclosure of the loop's computed trajectory); the
        result's ``method`` says which argument holds.

    Returns
    -------
    TrackingCertificate
    """
    t_start = time.perf_counter()
    robot = design.robot
    n = robot.n
    unc = uncertainty or Uncertainty()
    if reference is None:
        raise DesignError("certify_tracking: give a reference (e.g. exo4, setpoint:0.5, duffing, csv:FILE)")
    design.require(controller)
    AK = intended_AK(design, controller)
    if not is_hurwitz(AK):
        raise DesignError(f"the closed loop A_K of {controller} is not Hurwitz: no certificate")
    E = np.vstack([np.zeros((n, n)), np.eye(n)])
    H, H_est = l1_gain_matrix(AK, E)
    ref = ReferenceEnclosure(reference, design, t_end)
    loop = ClosedLoop(design, controller, unc)
    reasons: list[str] = []
    transient = None
    if e0 is None and de0 is None:
        start = "start on the reference: e(0) = de(0) = 0"
    else:
        x0 = np.concatenate([_start(e0, n, "e0"), _start(de0, n, "de0")])
        transient = iv.up(sup_transition(AK) @ x0)
        start = (f"start off the reference: |e(0)| <= {x0[:n].tolist()} rad, |de(0)| <= {x0[n:].tolist()} rad/s "
                 "(transient sup_t |e^(A_K t)| |x(0)| added)")
    notes = ["continuous-time loop with exact state feedback (no sensor filters, delay or quantisation)", start]
    if not ref.rigorous:
        reasons.append(f"the reference {reference!r} is known only on samples: its range is estimated, so "
                       "any bound here is conditional on that estimate")

    def attempt(alpha, budget_s):
        ok, tube, b, its, why = _fixed_point(loop, ref, H, alpha, budget_s, transient=transient)
        lim = []
        reg = None
        if ok:
            reg, lim = _region_and_limits(design, ref, tube, b, loop, region, alpha)
        return ok, tube, b, its, why, reg, lim

    ok, tube, b, its, why, region_out, lim = attempt(1.0, budget)
    progress.advance(1)
    orb = None
    if not ok and ref.rigorous and orbit:
        # the small-gain argument does not close: prove the loop's own computed orbit instead (control/orbit.py)
        orb = certify_orbit(design, controller, unc, ref, 1.0, budget=4 * budget,
                            x0_box=None if transient is None else x0)
        if orb.ok:
            ok, tube = True, np.concatenate([orb.tracking_bound, orb.velocity_bound])
            b = _eta_bound(loop, ref, tube, 1.0, budget=min(budget, 10.0))  # the torque over the region
            region_out, lim = _region_and_limits(design, ref, tube, b, loop, region, 1.0)
            its = its + [{"orbit": it} for it in orb.iterations]
        else:
            why += f"; the orbit certificate: {orb.reason}"
    if ok:
        reasons += lim
    else:
        reasons.append(why)
    verdict = "certified" if ok and not reasons else "not certified"
    amplitude = 1.0 if verdict == "certified" else None
    amplitude_ok = ok and not lim  # the full reference failed only for being sampled: nothing to bisect
    if verdict != "certified" and find_amplitude and (ref.period is not None or not ref.rigorous) and not amplitude_ok:
        lo_a, hi_a = 0.0, 1.0
        t_amp = time.perf_counter()
        steps = 0
        while steps < 7 and time.perf_counter() - t_amp < 3 * budget:  # the time is a safety cap only
            mid = 0.5 * (lo_a + hi_a)
            ok_m, _, _, _, _, _, lim_m = attempt(mid, budget)
            lo_a, hi_a = (mid, hi_a) if ok_m and not lim_m else (lo_a, mid)
            steps += 1
            progress.advance(1)
        amplitude = lo_a
        cond = "" if ref.rigorous else ", conditional on the sampled range of the reference"
        reasons.append(f"largest certified amplitude of the reference's deviation from O: {amplitude:.3g} "
                       f"(bisection, {steps} steps; the reference scaled about O by this factor is certified{cond})"
                       if amplitude > 0 else "no amplitude of the reference could be certified")
    if orb is not None and orb.ok:  # the orbit certificate holds: its remainder is d (N m), not eta
        o = orb.orbit
        rem = dict(
            eta_upper=orb.d_upper, eta_lower=orb.d_lower, eta_norm_upper=None, method="orbit", remainder_label="d",
            remainder_method=("interval enclosure of d, the defect of the computed orbit plus the tube's "
                              f"second-order effect, on {orb.slabs} slabs of its knot pieces (outward rounding, "
                              "centred form); lower = largest |d| at the slab centres on the orbit"),
            remainder_quantity=("d = w(q, dq, ddq_d) - M e_s'' - K_D e_s' - K_P e_s less its part linear in the "
                                "tube (the orbit certificate's remainder), per joint, N m"))
        notes = notes + [
            f"orbit certificate: |e_j| <= max |e_s,j| + xi_j with max |e_s| = {_fmt(orb.es_max[:n])} rad (the "
            f"computed orbit, enclosed) and xi <= {_fmt(orb.xi_bound[:n])} rad (energy function, lambda = "
            f"{orb.lam:.3g} 1/s, verified on {orb.slabs} slabs); orbit settled after {o.t_b:.3g} s to {o.settle:.1e}"]
    else:
        eta_up = b.eta_upper if ok else None
        rem = dict(
            eta_upper=eta_up, eta_lower=b.eta_lower if ok else None,
            eta_norm_upper=float(np.linalg.norm(eta_up)) if ok else None,
            remainder_method=("interval enclosure of eta = (N - I) v + M^-1 (rho - h) (N = M^-1 A_hat, ddq "
                              "eliminated exactly) on time slabs of the reference, outward rounding, centred forms and "
                              "an interval linear solve; slabs bisected where the bound exceeds 1.1x the sampled value; "
                              "lower = largest |eta| at sampled points"))
    return TrackingCertificate(
        verdict=verdict, reasons=reasons, robot=robot.name, controller=controller, reference=ref.name,
        reference_enclosure=ref.kind, uncertainty=unc,
        tracking_bound=tube[:n] if ok else None, velocity_bound=tube[n:] if ok else None,
        region=region_out, torque_upper=b.torque_upper if ok else None,
        L1=H, L1_estimate=H_est, decay=decay_rate(AK), iterations=its, amplitude=amplitude,
        seconds=time.perf_counter() - t_start, notes=notes, joint_names=list(robot.joint_names), **rem,
    )


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in np.asarray(x)) + "]"


def _start(v, n: int, what: str) -> np.ndarray:
    if v is None:
        return np.zeros(n)
    a = np.abs(np.broadcast_to(np.asarray(v, dtype=float).reshape(-1), (n,)) if np.size(v) in (1, n) else
               np.asarray(v, dtype=float))
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise DesignError(f"--{what}: needs 1 or {n} finite values")
    return a


def _region_and_limits(design, ref: ReferenceEnclosure, tube, b: _Bound, loop: ClosedLoop, user_region, alpha: float = 1.0):
    """The certified region (reference range plus tube) and the limit checks; (region dict, reasons)."""
    robot = design.robot
    n = robot.n
    p = design.lin.point
    edges = np.linspace(0.0, ref.period, 2001) if ref.period else None
    lo, hi = ref.slabs(edges, alpha)
    rlo, rhi = lo.min(axis=1), hi.max(axis=1)
    Te, Tde = tube[:n], tube[n:]
    K = loop.K
    dde = iv.up(np.abs(K[:, :n]) @ Te + np.abs(K[:, n:]) @ Tde + b.eta_upper)
    q_lo, q_hi = iv.down(rlo[:n] - Te), iv.up(rhi[:n] + Te)
    dq_lo, dq_hi = iv.down(rlo[n:2 * n] - Tde), iv.up(rhi[n:2 * n] + Tde)
    ddq_lo, ddq_hi = iv.down(rlo[2 * n:] - dde), iv.up(rhi[2 * n:] + dde)
    region = {"q": {"lo": q_lo.tolist(), "hi": q_hi.tolist()}, "dq": {"lo": dq_lo.tolist(), "hi": dq_hi.tolist()},
              "ddq": {"lo": ddq_lo.tolist(), "hi": ddq_hi.tolist()}}
    torque_up = b.torque_upper
    reasons = []
    names = robot.joint_names
    for j, js in enumerate(robot.spec.joints):
        lim = js.limits
        if lim.position is not None and (q_lo[j] < lim.position[0] or q_hi[j] > lim.position[1]):
            reasons.append(f"joint {names[j]}: the region q in [{q_lo[j]:.4g}, {q_hi[j]:.4g}] leaves the position "
                           f"limits [{lim.position[0]:g}, {lim.position[1]:g}]")
        if lim.velocity is not None and (dq_lo[j] < lim.velocity[0] or dq_hi[j] > lim.velocity[1]):
            reasons.append(f"joint {names[j]}: the region dq in [{dq_lo[j]:.4g}, {dq_hi[j]:.4g}] leaves the velocity "
                           f"limits [{lim.velocity[0]:g}, {lim.velocity[1]:g}]")
        if lim.torque is not None and (-torque_up[j] < lim.torque[0] or torque_up[j] > lim.torque[1]):
            reasons.append(f"joint {names[j]}: |tau| up to {torque_up[j]:.4g} N m over the region exceeds the torque "
                           f"limits [{lim.torque[0]:g}, {lim.torque[1]:g}] (saturation would void the argument)")
    if user_region is not None:
        for what, lo_, hi_, c in (("q", q_lo, q_hi, p.q_l), ("dq", dq_lo, dq_hi, p.dq_l),
                                  ("ddq", ddq_lo, ddq_hi, p.ddq_l)):
            hw = np.asarray(getattr(user_region, what))
            out = np.flatnonzero((lo_ < c - hw) | (hi_ > c + hw))
            if out.size:
                j = int(out[0])
                reasons.append(f"--region: {what} of joint {names[j]} needs [{lo_[j]:.4g}, {hi_[j]:.4g}] (reference "
                               f"plus the error tube), outside the given box [{c[j] - hw[j]:.4g}, {c[j] + hw[j]:.4g}]")
    return region, reasons
