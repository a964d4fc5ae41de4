"""The tracking certificate for the loop as it runs: sampled data, sensor filters, delay, quantisation.

:func:`certify_sampled` certifies the loop :func:`~rfl_codegen.sim.simulate.simulate` models: the
continuous plant, the controller every ``Ts`` on the readings of a sensor chain
(:mod:`rfl_codegen.sim.sensors`: encoder quantisation, Tustin filters), its torque held (zero-order hold),
optionally one period late (``delay``).  The argument (docs/stability.md, "The sampled-data
certificate"):

* **The loop, exactly.** A Taylor-PD law is u = A v + rho(q_m, dq_m) with v = ddq_d(t_j) - K1 e_m - K2 de_m
  (e_m = q_d(t_j) - q_m, de_m = dq_d(t_j) - dq_m the *measured* errors at the sample t_j the torque was
  computed from; [K1, K2] the lower block row of the designed A_K) and rho affine,
  rho(q_m, dq_m) = rho(q, dq) + B_u (q_m - q) + D_u (dq_m - dq).  With the torque held, the plant gives
  ddq(t) = M(q(t))^-1 (u_j - h(q(t), dq(t))) = v_j + eta(t), and the error obeys, on each period,

      e''(t) = K1 e_m,j + K2 de_m,j + w(t),    w(t) = [ddq_d(t) - ddq_d(t_j)] - eta(t),
      eta(t) = (N(q(t)) - I) v_j + M(q(t))^-1 [rho(q(t), dq(t)) - h(q(t), dq(t)) + B_u dq_ + D_u ddq_]

  with N = M^-1 A, dq_ = q_m,j - q(t), ddq_ = dq_m,j - dq(t): the remainder mixes the sampled measured state
  (in u_j) with the current one (in h), and the reference moves within the period.
* **The linear part, exactly.** e'' = a_j (a_j = K m_j held) is a double integrator: its ZOH discretisation
  at Ts is exact in closed form, x_k+1 = Phi x_k + Gamma a_j + W_k, |W_k| <= [Ts^2/2; Ts] max|w|.  The sensor
  chain is linear but for the encoder: its matrices are the Jacobians of the very CasADi Function
  ``simulate`` runs (without quantisation), and in error coordinates it filters e_raw = e - d with
  |d| <= half a count.  The measured error adds the chain's error on the reference itself, r_k, bounded
  from the reference's enclosure (:func:`reference_mismatch_bound`).  Together: a discrete LTI loop
  (:func:`discrete_loop`) driven by (w, d, r) -- and, with a delay, by its first command.
* **From the inputs to the error.** Per output (e, de at the samples, the measured errors, the command),
  the l1 norm of the discrete impulse response (:func:`l1_discrete`: summed in floating point with a
  relative margin and a Lyapunov tail bound) times the input bounds; between the samples the error is a
  convex combination of the sample values plus Ts^2/8 max|a| + Ts^2/2 max|w| (de: + Ts max|w|).
* **Self-consistency**, as in :func:`~.tracking.certify_tracking`: assume tubes on the error (all t)
  and on the measured error (at the samples), enclose eta over them (interval arithmetic, the machinery
  of :class:`~.closed_loop.ClosedLoop`), and if the resulting bounds lie strictly inside the tubes they
  hold for all time (the first time either were reached, the bound, which depends on the past only,
  would already hold there).

Only the Taylor-PD variants (constant A, affine rho); a start on the reference (at any phase of it,
the filters started as ``simulate`` starts them).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import progress
from ..control.design import Design
from ..control.registry import controller as controller_spec
from ..errors import DesignError
from ..model.uncertain import Uncertainty
from ..sim.sensors import SensorConfig, preset
from .closed_loop import ClosedLoop, ReferenceEnclosure, intended_AK
from .interval import ops as iv
from .interval.linalg import imatmul
from .result import Starts, TrackingCertificate, Verdict
from .sampled_linear import (
    SUM_MARGIN,
    DiscreteLoop,
    decay,
    discrete_loop,
    l1_discrete,
    reference_mismatch_bound,
    sensor_matrices,
    start_offset_gain,
    zoh_double_integrator,
)
from .tracking import design_identity
from .tube import Budget, bisect_amplitude, region_and_limits

# the linear pieces live in .sampled_linear and are re-exported here
__all__ = ["SUM_MARGIN", "DiscreteLoop", "SampledCertificate", "certify_sampled", "decay", "discrete_loop", "l1_discrete",
           "reference_mismatch_bound", "sensor_matrices", "start_offset_gain", "zoh_double_integrator"]

# ------------------------------------------------------------------ the remainder


class _Remainder:
    """Rigorous enclosures of eta over the tubes (the sampled-data form; module docstring)."""

    def __init__(self, design: Design, name: str, loop: ClosedLoop, Ts: float, delay: int):
        spec = controller_spec(name)
        if not spec.taylor:
            raise DesignError(f"the sampled-data certificate covers the Taylor-PD variants (constant A, affine "
                              f"rho); {name} computes A_hat = M(q_meas) (not yet covered)")
        lin = design.gains[name].lin
        n = design.robot.n
        self.n, self.loop, self.Ts, self.delay = n, loop, Ts, delay
        self.B = np.array(lin.B, dtype=float) if spec.uses("B") else np.zeros((n, n))
        self.D = np.array(lin.D, dtype=float) if spec.uses("D") else np.zeros((n, n))
        self.Bu, self.Du = np.abs(self.B), np.abs(self.D)
        self.K1, self.K2 = np.abs(loop.K[:, :n]), np.abs(loop.K[:, n:])

    def _offsets(self, T, Tmu, Tdd, dq_sup, ddq_sup):
        """Bounds on |q_m,j - q(t)| and |dq_m,j - dq(t)|, from q_m,j - q(t) = [q_d(t_j) - q_d(t)] + [e(t) - e(t_j)]
        + [e_j - e_m,j] with t - t_j <= (1 + delay) Ts (and the same for the velocity)."""
        n = self.n
        h = (1 + self.delay) * self.Ts
        return iv.up(h * dq_sup + h * T[n:] + Tmu[:n]), iv.up(h * ddq_sup + h * Tdd + Tmu[n:])

    def sample(self, ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup, per_box: int = 4, seed: int = 0):
        """max |eta_k| at points of the boxes :meth:`enclose` covers (their centres and random points): a lower
        bound on the maximum the enclosure bounds from above."""
        n, loop = self.n, self.loop
        rng = np.random.default_rng(seed)
        lo, hi = ref_t
        jl, jh = ref_j
        K = lo.shape[1]
        dqb, ddqb = self._offsets(T, Tmu, Tdd, dq_sup, ddq_sup)
        vr = (self.K1 @ Tm[:n] + self.K2 @ Tm[n:])[:, None]
        blo = np.vstack([lo[:n] - T[:n, None], lo[n:2 * n] - T[n:, None], jl[2 * n:] - vr, -np.repeat(dqb[:, None], K, 1),
                         -np.repeat(ddqb[:, None], K, 1), np.repeat(loop.par_box[0][:, None], K, 1)])
        bhi = np.vstack([hi[:n] + T[:n, None], hi[n:2 * n] + T[n:, None], jh[2 * n:] + vr, np.repeat(dqb[:, None], K, 1),
                         np.repeat(ddqb[:, None], K, 1), np.repeat(loop.par_box[1][:, None], K, 1)])
        Z = np.hstack([0.5 * (blo + bhi)] + [blo + rng.random(blo.shape) * (bhi - blo) for _ in range(per_box - 1)])
        m = Z.shape[1]
        q, dq, v, oq, odq = (Z[i * n:(i + 1) * n] for i in range(5))
        par = Z[5 * n:]
        M = np.array(loop.f_M.numeric.map(m)(np.vstack([q, par]))).T.reshape(m, n, n).transpose(0, 2, 1)
        Dm = np.array(loop.f_D.numeric.map(m)(np.vstack([q, par]))).T.reshape(m, n, n).transpose(0, 2, 1)
        r = np.array(loop.f_r.numeric.map(m)(np.vstack([q, dq, par]))).T
        rhs = np.einsum("kij,jk->ki", Dm, v) + r + (self.B @ oq + self.D @ odq).T
        eta = np.linalg.solve(M, rhs[:, :, None])[:, :, 0]
        return np.max(np.abs(eta), axis=0)

    def enclose(self, ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup):
        """(eta_lo, eta_hi, u_lo, u_hi) per slab: ``ref_t`` the reference over the slab (the current time),
        ``ref_j`` over the slab widened by (1 + delay) Ts to the left (the sample the torque is from).

        Tubes: T (2n) on the error at all t, Tm (2n) on the measured error, Tmu (2n) on the measurement's
        error x_j - m_j at the samples, Tdd (n) on |e''| at all t."""
        n, loop = self.n, self.loop
        Te, Tde, Tme, Tmde = T[:n, None], T[n:, None], Tm[:n], Tm[n:]
        lo, hi = ref_t
        ql, qh = iv.down(lo[:n] - Te), iv.up(hi[:n] + Te)
        dql, dqh = iv.down(lo[n:2 * n] - Tde), iv.up(hi[n:2 * n] + Tde)
        dqb, ddqb = self._offsets(T, Tmu, Tdd, dq_sup, ddq_sup)
        extra = iv.up(self.Bu @ dqb + self.Du @ ddqb)[:, None]
        xl, xh = loop.solve(ql, qh, dql, dqh, r_extra=extra)  # M^-1 [A_hat - M, rho - h +- extra]
        jl, jh = ref_j
        vr = iv.up(self.K1 @ Tme + self.K2 @ Tmde)[:, None]
        vl, vh = iv.down(jl[2 * n:] - vr), iv.up(jh[2 * n:] + vr)
        tl, th = imatmul(xl[:, :, :n], xh[:, :, :n], vl.T[:, :, None], vh.T[:, :, None])
        el, eh = iv.add(tl[:, :, 0], th[:, :, 0], xl[:, :, n], xh[:, :, n])
        # the torque computed at t_j: the law at q_m = q_d(t_j) - e_m, dq_m = dq_d(t_j) - de_m
        Kj = jl.shape[1]
        zl = np.vstack([jl, np.repeat(-Tme[:, None], Kj, axis=1), np.repeat(-Tmde[:, None], Kj, axis=1)])
        zh = np.vstack([jh, np.repeat(Tme[:, None], Kj, axis=1), np.repeat(Tmde[:, None], Kj, axis=1)])
        ul, uh = loop.f_u.enclose(zl, zh)[:2]
        return el.T, eh.T, ul, uh


# ------------------------------------------------------------------ the certificate


@dataclass
class SampledCertificate(TrackingCertificate):
    """:class:`~.result.TrackingCertificate` of the sampled-data loop, with the loop it is for."""

    loop: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = super().as_dict()
        d["loop"] = self.loop
        d["remainder"]["quantity"] = ("eta = M(q)^-1 (u_j - h(q, dq)) - v_j along the sampled-data loop (ddq "
                                      "eliminated; u_j from the sampled readings), per joint, rad/s^2")
        return d


@dataclass
class _Tubes:
    """The closed tubes of the sampled-data argument: the error (all t), the measured error and the measurement's
    error (at the samples), the acceleration error, the command, and the enclosures they came from."""

    T: np.ndarray
    Tm: np.ndarray
    Tmu: np.ndarray
    Tdd: np.ndarray
    abar: np.ndarray
    eta: np.ndarray
    tau: np.ndarray
    w: np.ndarray
    lower: np.ndarray
    r: np.ndarray | None = None


@dataclass
class _Exo:
    """What the inputs of the discrete loop are bounded by, for one reference amplitude."""

    dq_sup: np.ndarray
    ddq_sup: np.ndarray
    dddq: np.ndarray  # max |ddq_d(t) - ddq_d(t_j)| over a period (plus the delay)
    r: np.ndarray  # (2n,) the chain's error on the reference
    ref_t: tuple
    ref_j: tuple


def _exogenous(ref: ReferenceEnclosure, alpha: float, Ts: float, delay: int, sensors, start_gain, slabs: int) -> _Exo:
    h = (1 + delay) * Ts
    n = ref.n
    if ref.period:
        step = max(Ts, ref.period / 200_000)
        m = np.arange(int(math.ceil(ref.period / step)) + 1) * step
        wl, wh = ref.between(m, m + step + h, alpha)
        edges = np.linspace(0.0, ref.period, slabs + 1)
        ref_t = ref.slabs(edges, alpha)
        ref_j = ref.between(edges[:-1] - h, edges[1:], alpha)
    else:
        wl, wh = ref.between(None, None, alpha)
        ref_t = ref_j = (wl, wh)
    mag = iv.mag(wl, wh).max(axis=1)
    q_sup, dq_sup, ddq_sup = mag[:n], mag[n:2 * n], mag[2 * n:]
    dddq = iv.up(np.max(wh[2 * n:] - wl[2 * n:], axis=1))
    rq, rv = reference_mismatch_bound(sensors, Ts, dq_sup, ddq_sup)
    r = iv.up(np.concatenate([rq, rv]) + start_gain @ np.concatenate([q_sup, dq_sup]))
    return _Exo(dq_sup, ddq_sup, dddq, r, ref_t, ref_j)


def _outputs(H, Zs, n, K, Df, wbar, dbar, r, Ts):
    """The tubes implied by bounds on the inputs: T (2n, all t), Tm (2n, measured, at the samples), a_bar (n,
    the command), Tmu (2n, the measurement's error)."""
    u = np.concatenate([wbar, wbar, dbar, r])
    Y = H @ u
    if Zs is not None:  # the first period's command, the one computed from the readings at t_0
        m0 = np.abs(Df[:, :n]) @ dbar + r
        Y = Y + Zs @ iv.up(np.abs(K) @ m0)
    Y = iv.up(Y * (1 + 1e-12))
    ye, yde, ym, ya, ymu = Y[:n], Y[n:2 * n], Y[2 * n:4 * n], Y[4 * n:5 * n], Y[5 * n:]
    Te = iv.up(ye + Ts * Ts / 8.0 * ya + Ts * Ts / 2.0 * wbar)
    Tde = iv.up(yde + Ts * wbar)
    return np.concatenate([Te, Tde]), ym, ya, ymu


def certify_sampled(design: Design, Ts: float, sensors: str | SensorConfig = "ideal", delay: int = 0,
                    controller: str = "taylor_pd", reference: str | None = None, uncertainty: Uncertainty | None = None,
                    region=None, budget: float = 30.0, find_amplitude: bool = True, t_end: float = 20.0,
                    slabs: int = 512, max_iter: int = 30, inflate: float = 0.15,
                    amplitude: float = 1.0) -> SampledCertificate:
    """Certify the sampled-data loop: controller period ``Ts``, the sensor chain ``sensors`` (a preset name
    of :mod:`rfl_codegen.sim.sensors` or a SensorConfig) and ``delay`` (0 or 1 period), as ``simulate``
    runs it.  The other parameters are those of :func:`~.tracking.certify_tracking`; ``slabs`` time
    slabs cut the reference's period; ``amplitude`` scales the reference's deviation from O (the
    bisection for the largest certifiable one then runs below it).  The verdict, reasons and bounds have
    the same meaning; the bounds hold for all t (between the samples too) from a start on the reference.
    """
    t_start = time.perf_counter()
    bud = Budget(float(budget))
    robot = design.robot
    n = robot.n
    unc = uncertainty or Uncertainty()
    if reference is None:
        raise DesignError("certify_sampled: give a reference (e.g. exo4, setpoint:0.5, duffing, csv:FILE)")
    if not (np.isfinite(Ts) and Ts > 0):
        raise DesignError("--ts: the controller period must be a finite number of seconds > 0")
    if delay not in (0, 1):
        raise DesignError("--delay: the sampled-data certificate models a delay of 0 or 1 controller period")
    sname = sensors if isinstance(sensors, str) else "custom"
    scfg = preset(sensors) if isinstance(sensors, str) else sensors
    design.require(controller)
    AK = intended_AK(design, controller)
    K = AK[n:, :]
    revolute = [j.type == "revolute" for j in robot.spec.joints]
    Af, Bf, Cf, Df, dbar = sensor_matrices(scfg, n, Ts, revolute)
    dl = discrete_loop(K, Af, Bf, Cf, Df, Ts, delay)
    sr = dl.spectral_radius
    loop_info = {"ts": Ts, "sensors": sname, "sensor_chain": dataclasses.asdict(scfg), "delay": delay,
                 "spectral_radius": sr, "quantisation_bound": [float(x) for x in dbar],
                 "l1_rows": ["e", "de", "e_meas", "de_meas", "a", "e - e_meas", "de - de_meas"],
                 "l1_columns": ["w (e part)", "w (de part)", "quantisation", "reference error q", "reference error dq"]}
    ref = ReferenceEnclosure(reference, design, t_end)
    notes = [f"sampled-data loop: the controller every Ts = {Ts:g} s on the readings of the sensor chain {sname!r}, "
             f"its torque held (zero-order hold){', one period late (computation delay)' if delay else ''}; "
             "the plant continuous",
             ("encoder quantisation as a bounded measurement error, |d| <= " + str([float(x) for x in dbar]))
             if scfg.encoder_counts else "no encoder quantisation in this chain",
             "start on the reference (any phase), the filters started as simulate starts them"
             + ("; the first period applies the command computed from the readings at t_0" if delay else ""),
             "the discrete l1 gains are floating-point sums with a relative margin of "
             f"{SUM_MARGIN:g} and a Lyapunov tail bound (as the continuous certificate's)"]
    reasons: list[str] = []
    base = dict(robot=robot.name, controller=controller, reference=ref.name, reference_enclosure=ref.kind,
                uncertainty=unc, notes=notes, joint_names=list(robot.joint_names), loop=loop_info,
                remainder_method=_METHOD, starts=Starts("reference"),
                design_identity=design_identity(design, controller))
    if not sr < 1.0:
        reasons.append(f"the sampled-data linear loop (ZOH at Ts = {Ts:g} s, sensors {sname!r}"
                       f"{', one-period delay' if delay else ''}) is unstable: the spectral radius of its "
                       f"transition matrix is {sr:.6g} >= 1, so no reference amplitude can be certified "
                       "(a shorter Ts, a faster chain or lower gains)")
        return SampledCertificate(verdict="not certified", reasons=reasons, tracking_bound=None, velocity_bound=None,
                                  region=None, eta_upper=None, eta_lower=None, eta_norm_upper=None,
                                  torque_upper=None, L1=np.zeros((7 * n, 5 * n)), L1_estimate=np.zeros((7 * n, 5 * n)),
                                  decay=decay(dl), iterations=[], amplitude=0.0,
                                  seconds=time.perf_counter() - t_start, **base)
    H, H_est, Zs, steps = l1_discrete(dl)
    loop_info["l1_steps"] = steps
    start_gain = start_offset_gain(scfg, n, Ts, Af, Bf, Cf)
    cl = ClosedLoop(design, controller, unc)
    rem = _Remainder(design, controller, cl, Ts, delay)
    if not ref.rigorous:
        reasons.append(f"the reference {reference!r} is known only on samples: its range is estimated, so "
                       "any bound here is conditional on that estimate")

    def fixed_point(alpha, budget_s):
        ex = _exogenous(ref, alpha, Ts, delay, scfg, start_gain, slabs)
        w = ex.dddq.copy()
        T, Tm, abar, Tmu = _outputs(H, Zs, n, K, Df, w, dbar, ex.r, Ts)
        Tdd = iv.up(ex.dddq + abar)
        tubes = [x * (1 + inflate) + 1e-12 for x in (T, Tm, Tmu, Tdd)]
        its = []
        diverged = False
        for k in range(max_iter):
            if bud.spent:
                spent_at.append(k)
                return False, None, its, f"{bud.describe()} after {k} iterations", ex
            T, Tm, Tmu, Tdd = tubes
            assumed = tubes
            el, eh, ul, uh = rem.enclose(ex.ref_t, ex.ref_j, T, Tm, Tmu, Tdd, ex.dq_sup, ex.ddq_sup)
            eta = iv.mag(el, eh).max(axis=1)
            tau = iv.mag(ul, uh).max(axis=1)
            if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(tau))):
                grew = ""
                if its:
                    g = float(np.max(np.asarray(its[-1]["bound"]) / np.maximum(its[-1]["assumed"], 1e-300)))
                    grew = (f", after the tube grew for {len(its)} iteration(s) (last step: bound / assumed = "
                            f"{g:.3g}): no self-consistent region, the loop gain of the argument is not below 1")
                return False, None, its, ("the closed loop could not be enclosed over the region (M(q) not shown "
                                          "regular by the interval solve)" + grew), ex
            w = iv.up(ex.dddq + eta)
            Tn, Tmn, abar, Tmun = _outputs(H, Zs, n, K, Df, w, dbar, ex.r, Ts)
            Tddn = iv.up(ex.dddq + abar + eta)
            new = [Tn, Tmn, Tmun, Tddn]
            its.append({"assumed": [float(x) for x in T], "bound": [float(x) for x in Tn],
                        "assumed_measured": [float(x) for x in Tm], "bound_measured": [float(x) for x in Tmn],
                        "eta_upper": [float(x) for x in eta]})
            if all(np.all(a < b) for a, b in zip(new, tubes)):
                lower = rem.sample(ex.ref_t, ex.ref_j, T, Tm, Tmu, Tdd, ex.dq_sup, ex.ddq_sup)
                return True, _Tubes(T=Tn, Tm=Tmn, Tmu=Tmun, Tdd=Tddn, abar=abar, eta=eta, tau=tau, w=w,
                                    lower=lower), its, "", ex
            if np.any(Tn > 1e3) or not np.all(np.isfinite(Tn)):
                diverged = True
                break
            tubes = [np.maximum(b, a * (1 + inflate) + 1e-12) for a, b in zip(new, tubes)]
        # the last step's ratio: its bounds over the tubes it assumed (not the tubes grown for a next step)
        g = max(float(np.max(a / np.maximum(b, 1e-300))) for a, b in zip(new, assumed))
        if not diverged:
            return False, None, its, (f"no self-consistent region after {max_iter} iterations (last step: bound / "
                                      f"assumed = {g:.3g}; the tube was still growing)"), ex
        return False, None, its, ("no self-consistent region: the bound on the error grows with the error it "
                                  f"assumes (last step: bound / assumed = {g:.3g}; the loop gain of the argument "
                                  "is not below 1)"), ex

    def attempt(alpha, budget_s):
        ok, res, its, why, ex = fixed_point(alpha * amplitude, budget_s)
        reg, lim = None, []
        if ok:
            # the acceleration error |e''| <= |ddq_d(t) - ddq_d(t_j)| + |a| + |eta|, handed to the region as
            # the part beyond |K1| T_e + |K2| T_de that _region_and_limits adds
            extra = np.maximum(0.0, res.Tdd - (np.abs(K[:, :n]) @ res.T[:n] + np.abs(K[:, n:]) @ res.T[n:]))
            reg, lim = region_and_limits(design, ref, res.T, K, iv.up(extra), res.tau, region, alpha * amplitude)
            res.r = ex.r
        return ok, res, its, why, reg, lim

    spent_at: list[int] = []
    ok, res, its, why, region_out, lim = attempt(1.0, budget)
    progress.advance(1)
    reasons += lim if ok else [why]
    verdict = (Verdict.CERTIFIED if ok and not reasons else Verdict.BUDGET_SPENT if spent_at and not ok
               else Verdict.NOT_CERTIFIED)
    found = amplitude if verdict == "certified" else None
    if (verdict != "certified" and find_amplitude and (ref.period is not None or not ref.rigorous)
            and not (ok and not lim)):
        def certifies(alpha):
            ok_m, _, _, _, _, lim_m = attempt(alpha, bud.left())
            return ok_m and not lim_m

        search = bisect_amplitude(certifies, bud, progress_step=lambda: progress.advance(1))
        found = search.amplitude * amplitude
        reasons.append(search.reason(ref.rigorous, amplitude))
    return SampledCertificate(
        verdict=verdict, reasons=reasons, tracking_bound=res.T[:n] if ok else None,
        velocity_bound=res.T[n:] if ok else None, region=region_out, eta_upper=res.eta if ok else None,
        eta_lower=res.lower if ok else None, eta_norm_upper=float(np.linalg.norm(res.eta)) if ok else None,
        torque_upper=res.tau if ok else None, L1=H, L1_estimate=H_est, decay=decay(dl), iterations=its,
        amplitude=found, seconds=time.perf_counter() - t_start,
        **{**base, "loop": {**loop_info, "amplitude_checked": amplitude,
                            **({"measured_bound": [float(x) for x in res.Tm],
                                "command_bound": [float(x) for x in res.abar],
                                "measurement_error_bound": [float(x) for x in res.Tmu],
                                "acceleration_error_bound": [float(x) for x in res.Tdd],
                                "reference_error_bound": [float(x) for x in res.r]} if ok else {})}})


_METHOD = ("interval enclosure of eta = (N - I) v_j + M(q)^-1 (rho(q, dq) - h(q, dq) + B_u (q_m - q) + D_u (dq_m - dq)) "
           "(ddq eliminated exactly, v_j and the readings of the sample the held torque is from, q, dq the current "
           "state) on time slabs of the reference, outward rounding, centred forms and an interval linear solve; "
           "lower = largest |eta| at sampled points of the same boxes")
