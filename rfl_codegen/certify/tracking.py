"""``certify_tracking``: run the arguments within one budget and keep the tightest bound that holds.

The error x = [e; de], e = q_d - q, of the robot under a controller obeys

    x' = A_K x + [0; -eta],     eta = K1 e + K2 de - ddq_d + ddq,

where [K1, K2] is the lower block row of the intended linear closed loop A_K (eq. 11; for Taylor-PD with
gains from Lambdas, K1 = -Lambda2, K2 = -Lambda1) and ddq is what the plant does under the law.  Three
arguments prove a bound on it (docs/stability.md):

- :mod:`.small_gain`: the L1 gain of the designed loop against a rigorous enclosure of eta over a tube;
- :mod:`.equilibrium` (a set-point): the loop linearized at its own rest point, the parameters' first-order push
  through it coherently, the rest by its L1 gain over one tube or per time window about the push's own trajectory
  (:mod:`.equilibrium_windows`: where one tube does not close, and under a parameter box also where it does, the
  tighter kept);
- :mod:`.orbit`: a validated enclosure of the loop's own computed orbit, with an energy function in the
  true inertia (much tighter where the plant's inertia scales the designed gains, as on exo4 along (36)).

Each runs within the budget (the orbit not where the equilibrium argument has certified a set-point); each bound
that holds is a guarantee for the stated start set, the tightest is reported and the others kept under
``alternatives``.  The region the bound holds on is checked against the
joint limits (:func:`~.tube.region_and_limits`).  On failure, the largest reference amplitude the small-gain
argument certifies is bisected.  The verdict is ``certified``, ``not certified`` (an argument concluded it
cannot close, or a limit is violated) or ``budget spent`` (no argument reached a conclusion in time).
"""

from __future__ import annotations

import time

import numpy as np

from .. import progress
from ..control.design import Design
from ..control.stability import is_hurwitz
from ..errors import DesignError
from ..model.uncertain import Uncertainty
from .closed_loop import ClosedLoop, ReferenceEnclosure, intended_AK
from .equilibrium import certify_equilibrium
from .interval import ops as iv
from .linear_bounds import decay_rate, l1_gain_matrix, sup_transition
from .orbit import certify_orbit, certify_phases, largest_over
from .result import Starts, TrackingCertificate, Verdict
from .small_gain import eta_bound, small_gain
from .tube import ArgumentResult, Budget, Outcome, bisect_amplitude, region_and_limits

__all__ = ["certify_tracking", "design_identity"]


def design_identity(design: Design, controller: str) -> dict:
    """What names a design completely, for a region file: robot and its source's sha256, controller, operating
    point, gains (Taylor-PD) or Lambdas (computed torque)."""
    g = design.gains.get(controller)
    p = design.lin.point
    out = {"robot": design.robot.name, "robot_sha256": design.robot.spec.sha256, "controller": controller,
           "n": design.robot.n,
           "operating_point": {"q_l": [float(x) for x in p.q_l], "dq_l": [float(x) for x in p.dq_l],
                               "ddq_l": [float(x) for x in p.ddq_l]}}
    if g is not None:
        out["Kp"] = np.asarray(g.Kp, dtype=float).tolist()
        out["Kd"] = np.asarray(g.Kd, dtype=float).tolist()
    if design.lambda1 is not None:
        out["lambda1"] = np.asarray(design.lambda1, dtype=float).tolist()
        out["lambda2"] = np.asarray(design.lambda2, dtype=float).tolist()
    return out


def _start(v, n: int, what: str) -> np.ndarray:
    if v is None:
        return np.zeros(n)
    a = np.abs(np.broadcast_to(np.asarray(v, dtype=float).reshape(-1), (n,)) if np.size(v) in (1, n) else
               np.asarray(v, dtype=float))
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise DesignError(f"{what}: needs 1 or {n} finite values")
    return a


def _fmt(x) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in np.asarray(x)) + "]"


def _hints(sg: ArgumentResult, orb, reasons: list[str]) -> list[str]:
    """What is predicted to help, from how the arguments failed (labelled as predictions)."""
    out = []
    text = " ".join([sg.reason, getattr(orb, "reason", "") or ""] + reasons)
    if "loop gain" in text or "grows with the tube" in text:
        out.append("predicted to help: a faster closed loop (larger Lambda1, Lambda2, i.e. --omega), a smaller "
                   "reference amplitude or a smaller uncertainty box (the bound grows with the error it assumes)")
    if "not shown regular" in text:
        out.append("predicted to help: a smaller region (reference amplitude) or a better-conditioned inertia "
                   "(M(q) could not be shown regular over the tube)")
    if "level set holding every start" in text:
        out.append("predicted to help: --starts reference_t0 when the loop starts at the reference's t = 0 (a start "
                   "at any phase is what failed)")
    if any("limits" in r for r in reasons):
        out.append("predicted to help: a reference, region or design that keeps the certified box inside the joint "
                   "limits (see the limit reasons above)")
    return out


def _split_orbit(design, controller, unc, ref, bud: Budget, x0, starts, whole, max_live: int = 2):
    """The orbit argument on each half of the parameter box along every live parameter (2^L sub-boxes, L <=
    ``max_live``), each with its own orbit and sensitivities: the parameters' second-order effect in d drops
    4x per halving.  Returns (result, reason): when every sub-box closes, one result for the whole box, its bounds
    the elementwise largest over the sub-boxes (each is a bound for its plants, so the largest holds for the
    whole box), else None and why not."""
    import itertools

    from .closed_loop import law_parts

    lo, hi = law_parts(design, controller, unc).par_box
    live = np.flatnonzero(hi > lo)
    if not 0 < live.size <= max_live:
        return None, f"{live.size} live parameters (the split is tried for 1 to {max_live})"
    mid = 0.5 * (lo + hi)
    subs = []
    for i, corner in enumerate(itertools.product((0, 1), repeat=live.size)):
        # not enough time left for another orbit (judged by twice the last sub-box's, or the whole box's, which also
        # built the programs the sub-boxes share): keep the whole box's
        last, took = (subs[-1].seconds, f"sub-box {i} took") if subs else (whole.seconds, "the whole box took")
        if bud.left() < 2.0 * last:
            return None, (f"the budget's {bud.left():.3g} s left would not see sub-box {i + 1} of {2 ** live.size} "
                          f"through ({took} {last:.3g} s)")
        slo, shi = lo.copy(), hi.copy()
        for k, c in zip(live, corner):
            slo[k], shi[k] = (lo[k], mid[k]) if c == 0 else (mid[k], hi[k])
        r = certify_orbit(design, controller, unc, ref, 1.0, budget=bud, x0_box=x0, starts=starts,
                          par_box=(slo, shi), loop=whole.loop)  # the whole box's programs, on the sub-box
        if not r.ok:
            return None, f"sub-box {i + 1} of {2 ** live.size}: {r.reason}"
        subs.append(r)

    return largest_over(subs, iterations=whole.iterations + [it for r in subs for it in r.iterations],
                        seconds=whole.seconds + sum(r.seconds for r in subs)), ""


def certify_tracking(design: Design, controller: str = "taylor_pd", reference: str | None = None,
                     uncertainty: Uncertainty | None = None, region=None, budget: float = 120.0,
                     find_amplitude: bool = True, t_end: float = 20.0, e0=None, de0=None,
                     orbit: bool = True, starts: str | None = None) -> TrackingCertificate:
    """Certify that the robot under ``controller`` tracks ``reference`` within a guaranteed bound.

    Parameters
    ----------
    design : Design
    controller : str
        ``taylor_pd`` or another Taylor-PD variant, or ``computed_torque``.
    reference : str
        A reference name as for ``simulate`` (``exo4``, ``setpoint[:...]``, ``sine:A,W``, ``duffing``,
        ``csv:FILE``).  Closed-form references are enclosed rigorously over a period; sampled ones by the
        hull of their samples, which makes the result conditional and the verdict "not certified".
    uncertainty : Uncertainty, optional
        Parameter box of the plant (per-link mass factors, tip payload, viscous friction).
    region : Region, optional
        Half-widths around O (q, dq, ddq) that the certified region must lie in (checked, not trusted).
    budget : float
        Wall-time allowance in seconds for the whole call, every argument and the amplitude search included;
        when it runs out before an argument concludes, the verdict is ``budget spent``.
    find_amplitude : bool
        On failure, bisect for the largest certifiable reference amplitude (within what is left of the budget).
    t_end : float
        Horizon of a sampled reference.
    e0, de0 : array_like, optional
        A start off the reference at t = 0: |e(0)| <= e0, |de(0)| <= de0 per joint (rad, rad/s).
    orbit : bool
        Also try the orbit argument (:mod:`.orbit`) on a closed-form reference.
    starts : str, optional
        The start set to prove the bound for: ``reference`` (default: a start on the reference at any time,
        i.e. every phase of a periodic reference), ``reference_t0`` (on the reference at its t = 0 only, the
        paper's experiment) or ``box`` (implied by ``e0``/``de0``).

    Returns
    -------
    TrackingCertificate
        Its ``starts`` says which starts the bound covers.
    """
    bud = Budget(float(budget))
    robot = design.robot
    n = robot.n
    unc = uncertainty or Uncertainty()
    if reference is None:
        raise DesignError("certify_tracking: give a reference (e.g. exo4, setpoint:0.5, duffing, csv:FILE)")
    boxed = e0 is not None or de0 is not None
    if starts is None:
        starts = "box" if boxed else "reference"
    if starts not in ("reference", "reference_t0", "box"):
        raise DesignError(f"the start set: {starts!r} is not reference, reference_t0 or box")
    if (starts == "box") != boxed:
        raise DesignError("the start set: a start off the reference (box) is given by e0/de0, and only by them")
    design.require(controller)
    AK = intended_AK(design, controller)
    if not is_hurwitz(AK):
        raise DesignError(f"the closed loop A_K of {controller} is not Hurwitz: no certificate")
    E = np.vstack([np.zeros((n, n)), np.eye(n)])
    H, H_est = l1_gain_matrix(AK, E)
    ref = ReferenceEnclosure(reference, design, t_end)
    loop = ClosedLoop(design, controller, unc)
    transient = None
    x0 = None
    if boxed:
        x0 = np.concatenate([_start(e0, n, "the start's |e(0)|"), _start(de0, n, "the start's |de(0)|")])
        transient = iv.up(sup_transition(AK) @ x0)
        start = Starts("box", tuple(float(v) for v in x0[:n]), tuple(float(v) for v in x0[n:]))
    else:
        start = Starts(starts)
    notes = ["continuous-time loop with exact state feedback (no sensor filters, delay or quantisation)",
             f"the bounds hold for {start.describe()}"]
    reasons: list[str] = []
    if not ref.rigorous:
        reasons.append(f"the reference {reference!r} is known only on samples: its range is estimated, so "
                       "any bound here is conditional on that estimate")
    secs: dict[str, float] = {}

    def sg_attempt(alpha: float, b: Budget):
        r = small_gain(loop, ref, H, alpha, b, transient=transient)
        lim, reg = [], None
        if r.ok:
            reg, lim = region_and_limits(design, ref, r.tube, loop.K, r.detail.eta_upper, r.detail.torque_upper,
                                         region, alpha)
        return r, reg, lim

    # 1. small gain: valid for a start on the reference at any time, and (with the transient) off it at t = 0
    t0 = time.perf_counter()
    sg, sg_reg, sg_lim = sg_attempt(1.0, bud.sub(0.6 if orbit and ref.rigorous else 1.0))  # it usually ends early
    secs["small gain"] = time.perf_counter() - t0
    progress.advance(1)
    cands: list[tuple[ArgumentResult, dict, list, dict]] = []
    if sg.ok:
        b = sg.detail
        cands.append((sg, sg_reg, sg_lim, dict(
            eta_upper=b.eta_upper, eta_lower=b.eta_lower, eta_norm_upper=float(np.linalg.norm(b.eta_upper)),
            torque_upper=b.torque_upper, method="small gain",
            remainder_method=("interval enclosure of eta = (N - I) v + M^-1 (rho - h) (N = M^-1 A_hat, ddq "
                              "eliminated exactly) on time slabs of the reference, outward rounding, centred forms "
                              "and an interval linear solve; slabs bisected where the bound exceeds 1.1x the sampled "
                              "value; lower = largest |eta| at sampled points"))))
    def torque_and_limits(tube):
        """The torque over the region of a tube (an argument that bounds d, not eta), and the region and limits."""
        b = eta_bound(loop, ref, tube, 1.0, budget=min(bud.left(), 10.0))
        return (b, *region_and_limits(design, ref, tube, loop.K, b.eta_upper, b.torque_upper, region, 1.0))

    # 2. a set-point: the loop linearized at its own rest point (equilibrium.py), seconds even on a 7-joint arm
    eq = None
    if ref.rigorous and ref.sym is not None and not ref.period and not bud.spent:
        t0 = time.perf_counter()
        # under a parameter box, the windowed form also where the single tube closes (tighten): on the PUMA 560 under
        # mass=0.05 it takes the bound from 1.10-2.25x to 1.01-1.05x the worst plant's error, 30 CPU s instead of 14
        eq = certify_equilibrium(design, controller, unc, ref, x0_box=x0, budget=bud, tighten=not unc.none)
        secs["equilibrium"] = time.perf_counter() - t0
        if eq.ok:
            tube = np.concatenate([eq.tracking_bound, eq.velocity_bound])
            b, reg, lim = torque_and_limits(tube)
            note = (f"equilibrium certificate: |e_j| <= |e*_j| + xi_j about the rest point e* = {_fmt(eq.e_star)} rad "
                    f"of the box's centre plant, the loop linearized there (slowest pole {eq.slowest_pole:.3g} 1/s); "
                    f"the parameters' first-order push {_fmt(eq.first_order[:n])} rad of xi, "
                    + ("the rest by the linearized loop's l1 gain" if eq.windows is None else
                       f"the rest per time window ({len(eq.windows)} windows to {eq.windows[-1]:.3g} s and past it) "
                       "about the push's own trajectory"))
            cands.append((ArgumentResult("equilibrium", Outcome.CLOSED, tube=tube, iterations=eq.iterations), reg,
                          lim, dict(eta_upper=eq.d_upper, eta_lower=eq.d_lower, eta_norm_upper=None,
                                    method="equilibrium", remainder_label="d", torque_upper=b.torque_upper, note=note,
                                    remainder_method=("the parameters' first-order push G_p (p - p0) through the "
                                                      "linearized loop per parameter (coherent), the rest enclosed "
                                                      + ("over the tube and the box" if eq.windows is None else
                                                         "per time window about the push's trajectory") +
                                                      " (second-order Taylor form, outward rounding); lower = "
                                                      "largest |G_p (p - p0) + R| at sampled corners"),
                                    remainder_quantity=("d = G_p (p - p0) + R - (M(q; p) - M0) xi'', the forcing of "
                                                        "the loop linearized at its rest point, per joint, N m"))))
    # 3. the orbit argument, within what is left of the budget
    orb = None
    orbit_notes: list[str] = []  # the orbit argument's own notes: kept only where its bound is the one chosen
    # the orbit argument to tighten a bound small gain already proves: only up to 4 joints (its interval programs
    # grow as n^4, and one step on a 6-joint arm runs minutes past any budget check); not at a set-point the
    # equilibrium argument has certified (the orbit's minutes buy little there)
    tighten = (not sg.ok or n <= 4) and not (eq is not None and eq.ok)
    if orbit and ref.rigorous and not bud.spent and tighten:
        t0 = time.perf_counter()
        orb = certify_orbit(design, controller, unc, ref, 1.0, budget=bud, x0_box=x0, starts=starts)
        split = None
        if orb.ok and not unc.none:
            split, _ = _split_orbit(design, controller, unc, ref, bud, x0, starts, orb)
        elif orb.outcome is Outcome.OPEN and not unc.none and not bud.spent:
            # the whole box did not close: each half along every live parameter (up to 3: 8 sub-boxes) may, the
            # parameters' second-order part of d dropping 4x; the bound is the largest over them
            halves, why = _split_orbit(design, controller, unc, ref, bud, x0, starts, orb, max_live=3)
            if halves is None:
                orb.reason += f"; on the parameter box split in halves: {why}"
            else:
                orb = halves
                orbit_notes.append("orbit certificate on the parameter box split in halves along each live parameter "
                                   "(one orbit per sub-box, the bound the largest over them): the box as a whole did "
                                   "not close")
        # every phase of a periodic reference, as a family of orbits over the start's phase (certify_phases): each
        # start begins at xi = 0 rather than inside one level set holding every -e_s(tau), so it is tighter (a random
        # 2-link chain under mass=0.05: 1.4x the simulated worst against 4.2-4.7x) and dearer; where an argument has
        # already closed, it gets 10x the orbit argument's time (at least 5 s, at most a quarter of the budget: a larger
        # budget buys a tighter bound) to tighten it, else what is left (half, with the amplitude search to come);
        # where it is still covering the period when its budget ends, the verdict is "budget spent" (more would do)
        if starts == "reference" and ref.period and n <= 4 and not bud.spent:
            cap = bud.sub(0.5) if find_amplitude else bud
            if orb.ok or sg.ok:
                allow = min(0.25 * bud.seconds, max(5.0, 10.0 * orb.seconds))
                cap = bud.sub(min(1.0, allow / max(bud.left(), 1e-9)))
            ph = certify_phases(design, controller, unc, ref, budget=cap)
            # judged against the tightest bound already proved (the split's, where it tightened the whole box's)
            best = None if not orb.ok else (orb.tracking_bound if split is None else
                                            np.minimum(orb.tracking_bound, split.tracking_bound))
            if ph.ok and (best is None or float(np.sum(ph.tracking_bound / best)) < n):
                if orb.ok:
                    orbit_notes.append(f"orbit certificate as a family of orbits over the start's phase ({ph.reason}): |e| <= "
                                       f"{_fmt(ph.tracking_bound)} rad, against {_fmt(best)} from the periodic part with "
                                       f"every start in one level set{' (its parameter box split)' if split else ''}")
                else:
                    orbit_notes.append(f"orbit certificate as a family of orbits over the start's phase ({ph.reason}): "
                                       f"the periodic part's argument did not close ({orb.reason})")
                orb, split = ph, None
            elif not orb.ok:
                orb.reason += f"; as a family of orbits over the start's phase: {ph.reason}"
                if ph.outcome is Outcome.BUDGET:
                    orb.outcome = Outcome.BUDGET
        if orb.ok:
            tube = np.concatenate([orb.tracking_bound, orb.velocity_bound])
            if split is not None:
                tube = np.minimum(tube, np.concatenate([split.tracking_bound, split.velocity_bound]))
                orbit_notes.append(f"orbit certificate on the parameter box split in halves along each live parameter "
                                   f"(one orbit per sub-box; the bound is the largest over them): |e| <= "
                                   f"{_fmt(split.tracking_bound)} rad, against {_fmt(orb.tracking_bound)} for the box as a "
                                   f"whole")
            b, reg, lim = torque_and_limits(tube)
            o = orb.orbit
            fam = ("the family of orbits over the start's phase" if orb.phase_box is not None else
                   f"the computed orbit{', its periodic part' if starts == 'reference' and ref.period else ''}")
            note = (f"orbit certificate: |e_j| <= max |e_s,j| + xi_j with max |e_s| = {_fmt(orb.es_max[:n])} rad ({fam}, "
                    f"enclosed) and xi <= {_fmt(orb.xi_bound[:n])} rad (energy function, lambda = {orb.lam:.3g} 1/s, "
                    f"V <= max(V(t0) = {orb.V0:.3g}, {orb.level:.3g}) verified on {orb.slabs} slabs); orbit settled "
                    f"after {o.t_b:.3g} s to {o.settle:.1e}")
            cands.append((ArgumentResult("orbit", Outcome.CLOSED, tube=tube, iterations=orb.iterations), reg, lim, dict(
                eta_upper=orb.d_upper, eta_lower=orb.d_lower, eta_norm_upper=None, method="orbit",
                remainder_label="d", torque_upper=b.torque_upper, note=note,
                remainder_method=("interval enclosure of d, the defect of the computed orbit plus the tube's "
                                  f"second-order effect, on {orb.slabs} slabs of its knot pieces (outward rounding, "
                                  "centred form); lower = largest |d| at the slab centres on the orbit"),
                remainder_quantity=("d = w(q, dq, ddq_d) - M e_s'' - K_D e_s' - K_P e_s less its part linear in the "
                                    "tube (the orbit certificate's remainder), per joint, N m"))))
        secs["orbit"] = time.perf_counter() - t0
    # the tightest bound that holds and respects the limits (or, failing that, the tightest that holds)
    its = (list(sg.iterations) + ([{"equilibrium": it} for it in eq.iterations] if eq is not None else [])
           + ([{"orbit": it} for it in orb.iterations] if orb is not None else []))
    chosen = None
    alternatives = []
    if cands:
        emin = np.min([c[0].tube[:n] for c in cands], axis=0)
        # the tightest (sum over joints of bound / the smallest bound), the small-gain one on a near tie (within
        # 2% per joint on average: its eta bound also feeds the section-4 analysis)
        score = [(bool(c[2]), float(np.sum(c[0].tube[:n] / np.maximum(emin, 1e-300)))
                  - (0.02 * n if c[3]["method"] == "small gain" else 0.0)) for c in cands]
        order = sorted(range(len(cands)), key=lambda i: score[i])
        chosen = cands[order[0]]
        alternatives = [{"method": cands[i][3]["method"], "tracking_bound": cands[i][0].tube[:n].tolist(),
                         "velocity_bound": cands[i][0].tube[n:].tolist(), "limit_reasons": list(cands[i][2])}
                        for i in order[1:]]
    if chosen is not None:
        reasons += chosen[2]
        verdict = Verdict.CERTIFIED if not reasons else Verdict.NOT_CERTIFIED
    else:
        outs = [sg] + ([orb] if orb is not None else [])
        spent = [r for r in outs if r.outcome is Outcome.BUDGET]
        if bud.spent and orbit and ref.rigorous and orb is None:
            spent.append(sg)
            reasons.append(f"the orbit argument: not tried ({bud.describe()})")
        reasons.append(f"the small-gain argument: {sg.reason}")
        if eq is not None:
            reasons.append(f"the equilibrium argument: {eq.reason}")
            if eq.outcome is Outcome.BUDGET:
                spent.append(eq)
        if orb is not None:
            reasons.append(f"the orbit argument: {orb.reason}")
        verdict = Verdict.BUDGET_SPENT if spent else Verdict.NOT_CERTIFIED
    amplitude = 1.0 if verdict is Verdict.CERTIFIED else None
    only_sampled = chosen is not None and not chosen[2]  # the full reference failed only for being sampled
    if (verdict is not Verdict.CERTIFIED and find_amplitude and (ref.period is not None or not ref.rigorous)
            and not only_sampled):
        t0 = time.perf_counter()

        def certifies(alpha):
            r, _, lim = sg_attempt(alpha, bud)
            return r.ok and not lim

        search = bisect_amplitude(certifies, bud, progress_step=lambda: progress.advance(1))
        secs["amplitude search"] = time.perf_counter() - t0
        amplitude = search.amplitude
        reasons.append(search.reason(ref.rigorous) + " (the small-gain argument"
                       + (", with the whole uncertainty box)" if not unc.none else ")"))
    if verdict is not Verdict.CERTIFIED and find_amplitude and not unc.none and ref.rigorous and not bud.spent:
        t0 = time.perf_counter()

        def certifies_unc(beta):
            sub = unc.scaled(beta)
            r = small_gain(ClosedLoop(design, controller, sub), ref, H, 1.0, bud, transient=transient)
            if not r.ok:
                return False
            _, lim = region_and_limits(design, ref, r.tube, loop.K, r.detail.eta_upper, r.detail.torque_upper,
                                       region, 1.0)
            return not lim

        us = bisect_amplitude(certifies_unc, bud, steps=5, progress_step=lambda: progress.advance(1))
        secs["uncertainty search"] = time.perf_counter() - t0
        b = us.amplitude
        reasons.append((f"largest certified uncertainty (the small-gain argument, the full reference): "
                        f"{unc.scaled(b)} ({b:.3g} of the box, bisection, {us.steps} steps"
                        f"{'; the budget ended it early' if us.budget_spent else ''})") if b > 0 else
                       "no part of the uncertainty box could be certified with the full reference (the small-gain "
                       "argument)")
    if verdict is Verdict.NOT_CERTIFIED:
        reasons += _hints(sg, orb, reasons)
    st = loop.stats.as_dict()
    if st.get("boxes"):
        notes.append(f"inertia M(q) over the boxes of the small-gain argument: {st['boxes']} boxes solved "
                     f"({st['regular']} shown regular, M proved positive definite on {st['positive_definite']}, "
                     f"{st.get('bisections', 0)} bisections)")
    if chosen is not None:
        res, region_out, _, rem = chosen
        tube = res.tube
        if sg.ok and rem["eta_norm_upper"] is None:  # small gain holds too: its rigorous eta bound, for section 4
            rem["eta_norm_upper"] = float(np.linalg.norm(sg.detail.eta_upper))
        note = rem.pop("note", None)
        if note:
            notes.append(note)
        if rem["method"] == "orbit":
            notes += orbit_notes
    else:
        tube, region_out, rem = None, None, dict(
            eta_upper=None, eta_lower=None, eta_norm_upper=None, torque_upper=None,
            remainder_method="no argument closed: no remainder bound")
    return TrackingCertificate(
        verdict=verdict, reasons=reasons, robot=robot.name, controller=controller, reference=ref.name,
        reference_enclosure=ref.kind, uncertainty=unc,
        tracking_bound=None if tube is None else tube[:n], velocity_bound=None if tube is None else tube[n:],
        region=region_out, L1=H, L1_estimate=H_est, decay=decay_rate(AK), iterations=its, amplitude=amplitude,
        seconds=bud.elapsed(), notes=notes, joint_names=list(robot.joint_names), starts=start,
        seconds_per_method=secs, alternatives=alternatives, design_identity=design_identity(design, controller),
        **rem,
    )
