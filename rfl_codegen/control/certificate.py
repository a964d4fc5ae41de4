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

The region the bound holds on (reference plus tube) is checked against the
joint position and velocity limits, and the torque over it against the torque
limits, since saturation would void the argument.  A user region is checked,
not trusted.  When it fails, the largest reference amplitude alpha (the
reference's deviation from O scaled by alpha) that can be certified is found
by bisection.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from .. import progress
from ..errors import DesignError
from ..model.uncertain import UncertainDynamics, Uncertainty
from ..sim.references import make_reference, symbolic_reference
from . import interval_ops as iv
from .design import Design
from .interval import CentredForm, IntervalFunction
from .interval_linalg import imatmul, isolve, isolve_param
from .laws import controller_function
from .registry import controller as controller_spec
from .stability import closed_loop_matrix, is_hurwitz

__all__ = ["ClosedLoop", "TrackingCertificate", "certify_tracking", "decay_rate", "l1_gain_matrix", "sup_transition"]


# ------------------------------------------------------------------ linear part


def l1_gain_matrix(AK: np.ndarray, E: np.ndarray, rel: float = 0.01, tail_rel: float = 1e-7):
    """Rigorous upper bound on H_ik = int_0^inf |(e^{A_K s} E)_ik| ds, and a quadrature estimate.

    On [s_j, s_j + d], h(s) = e^{A_K (s - s_j)} h(s_j), so entrywise |h(s) - h(s_j)|
    <= (e^{|A_K| d} - I) |h(s_j)| (the series of e^{A tau} - I bounded term by term
    with |A_K|): each step's integral is at most d (|h(s_j)| + W |h(s_j)|) with
    W = e^{|A_K| d} - I, d = ln(1 + rel) / ||A_K||.  Past the horizon S,
    ||e^{A_K s}|| <= kappa e^{-a s} (a Lyapunov function of A_K + a I, a half the
    spectral abscissa) bounds the tail by kappa ||h_:k(S)|| / a.  Floating-point
    rounding in the matrix powers (relative 1e-16 per step) is far below the
    margins.

    Returns
    -------
    upper : ndarray (2n, n)
    estimate : ndarray (2n, n)
        Trapezoid-free Riemann sum of |h| on the same grid (no margins).
    """
    AK = np.asarray(AK, dtype=float)
    E = np.asarray(E, dtype=float)
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    if not slow > 0:
        raise DesignError("A_K is not Hurwitz: the closed loop has no L1 gain")
    a = 0.5 * slow
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(AK.shape[0])).T, -np.eye(AK.shape[0]))
    lp = np.linalg.eigvalsh(0.5 * (P + P.T))
    kappa = math.sqrt(lp[-1] / lp[0])
    nrm = float(np.linalg.norm(AK, 2))
    d = math.log1p(rel) / max(nrm, 1e-300)
    m = 512
    Phi = sla.expm(AK * d)
    powers = np.empty((m, AK.shape[0], AK.shape[0]))
    powers[0] = np.eye(AK.shape[0])
    for j in range(1, m):
        powers[j] = Phi @ powers[j - 1]
    Phim = Phi @ powers[-1]
    W = sla.expm(np.abs(AK) * d) - np.eye(AK.shape[0])
    W = np.maximum(W, 0.0) * (1.0 + 1e-12)
    h0 = E.copy()
    upper = np.zeros(E.shape)
    est = np.zeros(E.shape)
    horizon = 200.0 / slow
    s = 0.0
    while True:
        H = np.einsum("jab,bk->jak", powers, h0)  # (m, 2n, n)
        S = np.abs(H).sum(axis=0)
        upper += d * (S + W @ S)
        est += d * S
        h0 = Phim @ h0
        s += m * d
        tail = kappa * np.linalg.norm(h0, axis=0) / a  # per column
        if np.all(tail <= tail_rel * np.maximum(upper.max(axis=0), 1e-300)) or s > horizon:
            break
    return upper + tail[None, :], est


def sup_transition(AK: np.ndarray, rel: float = 0.01, tail_rel: float = 1e-9) -> np.ndarray:
    """Rigorous entrywise upper bound on sup_{t >= 0} |e^{A_K t}| (for the transient of a start off the reference).

    The same step margins as :func:`l1_gain_matrix`: on each step of length d, |e^{A t}| <=
    |e^{A t_j}| + (e^{|A| d} - I) |e^{A t_j}|; past the horizon every entry is below
    ||e^{A t}||_2 <= kappa ||e^{A t_h}||_2.
    """
    AK = np.asarray(AK, dtype=float)
    nx = AK.shape[0]
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    if not slow > 0:
        raise DesignError("A_K is not Hurwitz: its transient is unbounded")
    a = 0.5 * slow
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(nx)).T, -np.eye(nx))
    lp = np.linalg.eigvalsh(0.5 * (P + P.T))
    kappa = math.sqrt(lp[-1] / lp[0])
    d = math.log1p(rel) / max(float(np.linalg.norm(AK, 2)), 1e-300)
    m = 512
    Phi = sla.expm(AK * d)
    powers = np.empty((m, nx, nx))
    powers[0] = np.eye(nx)
    for j in range(1, m):
        powers[j] = Phi @ powers[j - 1]
    Phim = Phi @ powers[-1]
    W = np.maximum(sla.expm(np.abs(AK) * d) - np.eye(nx), 0.0) * (1.0 + 1e-12)
    G = np.eye(nx)
    U = np.zeros((nx, nx))
    s, horizon = 0.0, 200.0 / slow
    while True:
        A_ = np.abs(np.einsum("jab,bc->jac", powers, G)).max(axis=0)
        U = np.maximum(U, A_ + W @ A_)
        G = Phim @ G
        s += m * d
        tail = kappa * float(np.linalg.norm(G, 2))
        if tail <= tail_rel * float(U.max()) or s > horizon:
            break
    return np.maximum(U, tail)


def decay_rate(AK: np.ndarray, frac: float = 0.9) -> dict:
    """A Lyapunov decay rate close to the slowest pole, with its overshoot constant.

    For any a below the spectral abscissa s of A_K, P solving (A_K + a I)' P +
    P (A_K + a I) = -I gives V = x'Px with V' <= -2 a V, so ||x(t)|| <=
    sqrt(cond P) e^{-a t} ||x(0)||.  This is what an LMI maximising the decay
    rate would return (its supremum is s), without an SDP solver.
    """
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    a = frac * slow
    nx = AK.shape[0]
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(nx)).T, -np.eye(nx))
    lp = np.linalg.eigvalsh(0.5 * (P + P.T))
    return {"slowest_pole": -slow, "rate": a, "overshoot": math.sqrt(lp[-1] / lp[0]), "fraction_of_slowest": frac}


# ------------------------------------------------------------------ the nonlinear part


def _intended_AK(design: Design, name: str) -> np.ndarray:
    """A_K of the loop the controller is designed for (eq. 11; computed torque: [[0, I], [-L2, -L1]])."""
    n = design.robot.n
    if controller_spec(name).taylor:
        g = design.gains[name]
        return closed_loop_matrix(g.lin.A, g.lin.B, g.lin.D, g.Kp, g.Kd)
    L1, L2 = np.asarray(design.lambda1), np.asarray(design.lambda2)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-L2, -L1]])


class ClosedLoop:
    """Rigorous enclosures of eta (and of the torque) over boxes of reference, error and parameters.

    Every controller of the registry is u = A_hat(q) v + rho(q, dq) with v = ddq_d - K1 e - K2 de
    ([K1, K2] the lower block row of A_K; A_hat = A for the Taylor-PD variants, whose rho =
    B q_r + D dq_r + B0 - A ddq_l with the terms the variant uses; A_hat = M_model(q) and rho = h_model
    for computed torque).  With the plant M ddq + h = u and N = M^-1 A_hat,

        eta = K1 e + K2 de - ddq_d + ddq = (N - I) v + M^-1 (rho - h),

    so the exact elimination of ddq keeps the cancellation of the PD action (the gains enter only
    through (N - I) v).  M and A_hat - M are enclosed by the centred form (their entries are
    trigonometric polynomials), and M^-1 [A_hat - M, rho - h] by the interval solve of
    :func:`~.interval_linalg.isolve`.
    """

    def __init__(self, design: Design, name: str, unc: Uncertainty):
        robot = design.robot
        n = robot.n
        self.n = n
        design.require(name)
        dyn = robot.dynamics
        self.f_parts = None
        AK = _intended_AK(design, name)
        self.K = AK[n:, :]
        q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
        if unc.none:
            par = ca.SX.sym("par", 0)
            Mt = dyn.f_M(q)
            h = dyn.f_Cdq(q, dq) + dyn.f_G(q) + dyn.friction_of(dq)
            self.par_box = (np.zeros(0), np.zeros(0))
        else:
            ud = UncertainDynamics(robot)
            par = ud.params
            Mt = ud.M(q)
            h = ud.h(q, dq)
            self.par_box = ud.box(unc)
            # the inertia is linear in the parameters: solve with its parts (interval_linalg.isolve_param)
            self.f_parts = CentredForm(ca.Function("M_parts", [q], [ca.vertcat(*[ca.vec(Mj) for Mj in ud.M_parts(q)])]))
        spec = controller_spec(name)
        if spec.taylor:
            L = design.gains[name].lin
            pt = L.point
            Ahat = ca.DM(L.A)
            rho = -ca.mtimes(Ahat, ca.DM(pt.ddq_l))
            if spec.uses("B"):
                rho = rho + ca.mtimes(ca.DM(L.B), q - pt.q_l)
            if spec.uses("D"):
                rho = rho + ca.mtimes(ca.DM(L.D), dq - pt.dq_l)
            if spec.uses("B0"):
                rho = rho + ca.DM(L.B0)
        else:
            Ahat = dyn.f_M(q)
            rho = dyn.f_Cdq(q, dq) + dyn.f_G(q) + dyn.friction_of(dq)
        self.f_M = CentredForm(ca.Function("M_plant", [q, par], [ca.vec(Mt)]))
        self.f_D = CentredForm(ca.Function("Ahat_minus_M", [q, par], [ca.vec(Ahat - Mt)]))
        self.f_r = CentredForm(ca.Function("rho_minus_h", [q, dq, par], [rho - h]))
        # the torque, over (q_d, dq_d, ddq_d, e, de): u depends on q = q_d - e and on the reference
        law = controller_function(design, name, cse=False)
        qd, dqd, ddqd, e, de = (ca.SX.sym(k, n) for k in ("q_d", "dq_d", "ddq_d", "e", "de"))
        self.f_u = CentredForm(ca.Function("u", [qd, dqd, ddqd, e, de], [law(qd - e, dqd - de, qd, dqd, ddqd)]))
        # eta itself, numerically (for the lower bounds): the plant's forward dynamics under the law
        uu = law(qd - e, dqd - de, qd, dqd, ddqd)
        if unc.none:
            ddq = dyn.f_fd(qd - e, dqd - de, uu)
        else:
            ddq = ud.forward(qd - e, dqd - de, uu)
        eta = ca.mtimes(ca.DM(self.K[:, :n]), e) + ca.mtimes(ca.DM(self.K[:, n:]), de) - ddqd + ddq
        self.f_eta = ca.Function("eta", [qd, dqd, ddqd, e, de, par], [eta])

    def enclose(self, ref_lo, ref_hi, T):
        """[eta] and [u] per box.

        ref_lo, ref_hi : (3n, K) boxes of (q_d, dq_d, ddq_d); T : (2n,) the error tube.
        Returns eta_lo, eta_hi, u_lo, u_hi, each (n, K).
        """
        n = self.n
        K = ref_lo.shape[1]
        Te, Tde = T[:n, None], T[n:, None]
        qdl, qdh = ref_lo[:n], ref_hi[:n]
        dqdl, dqdh = ref_lo[n:2 * n], ref_hi[n:2 * n]
        ddl, ddh = ref_lo[2 * n:], ref_hi[2 * n:]
        ql, qh = iv.down(qdl - Te), iv.up(qdh + Te)
        dql, dqh = iv.down(dqdl - Tde), iv.up(dqdh + Tde)
        plo = np.repeat(self.par_box[0][:, None], K, axis=1)
        phi = np.repeat(self.par_box[1][:, None], K, axis=1)

        def mat(x):
            return x.T.reshape(K, n, n).transpose(0, 2, 1)  # column-major vec -> (K, n, n)

        Dl, Dh = (mat(x) for x in self.f_D.enclose(np.vstack([ql, plo]), np.vstack([qh, phi]))[:2])
        rl, rh = self.f_r.enclose(np.vstack([ql, dql, plo]), np.vstack([qh, dqh, phi]))[:2]
        rhs = (np.concatenate([Dl, rl.T[:, :, None]], axis=2), np.concatenate([Dh, rh.T[:, :, None]], axis=2))
        if self.f_parts is None:
            Ml, Mh = (mat(x) for x in self.f_M.enclose(np.vstack([ql, plo]), np.vstack([qh, phi]))[:2])
            xl, xh, _ = isolve(Ml, Mh, *rhs)
        else:
            Pl, Ph = self.f_parts.enclose(ql, qh)[:2]
            P = self.par_box[0].size
            Pc = np.array(self.f_parts.numeric.map(K)(0.5 * (ql + qh)))
            Pl, Ph, Pc = (x.T.reshape(K, P, n, n).transpose(0, 1, 3, 2) for x in (Pl, Ph, Pc))
            xl, xh, _ = isolve_param(Pl, Ph, Pc, self.par_box[0], self.par_box[1], n, *rhs)
        # v = ddq_d - K1 e - K2 de over the box
        vr = iv.up(np.abs(self.K[:, :n]) @ T[:n] + np.abs(self.K[:, n:]) @ T[n:])[:, None]
        vl, vh = iv.down(ddl - vr), iv.up(ddh + vr)
        tl, th = imatmul(xl[:, :, :n], xh[:, :, :n], vl.T[:, :, None], vh.T[:, :, None])
        el, eh = iv.add(tl[:, :, 0], th[:, :, 0], xl[:, :, n], xh[:, :, n])
        zl = np.vstack([qdl, dqdl, ddl, np.repeat(-Te, K, axis=1), np.repeat(-Tde, K, axis=1)])
        zh = np.vstack([qdh, dqdh, ddh, np.repeat(Te, K, axis=1), np.repeat(Tde, K, axis=1)])
        ul, uh = self.f_u.enclose(zl, zh)[:2]
        return el.T, eh.T, ul, uh

    def sample_eta(self, ref_lo, ref_hi, T, per_box: int = 4, seed: int = 0):
        """max |eta_k| at random points of the boxes: a lower bound on the maximum over them."""
        n = self.n
        rng = np.random.default_rng(seed)
        K = ref_lo.shape[1]
        lo = np.vstack([ref_lo, np.repeat(-T[:, None], K, axis=1), np.repeat(self.par_box[0][:, None], K, axis=1)])
        hi = np.vstack([ref_hi, np.repeat(T[:, None], K, axis=1), np.repeat(self.par_box[1][:, None], K, axis=1)])
        pts = [0.5 * (lo + hi)] + [lo + rng.random(lo.shape) * (hi - lo) for _ in range(per_box - 1)]
        Z = np.hstack(pts)
        nz = Z.shape[1]
        sizes = [n, n, n, n, n, int(self.par_box[0].size)]
        offs = np.cumsum([0] + sizes)
        args = [Z[offs[i]:offs[i + 1]] for i in range(len(sizes))]
        val = np.array(self.f_eta.map(nz)(*args))
        return np.max(np.abs(val), axis=1)


class _Reference:
    """The reference enclosed on slabs of time (rigorous for a closed form; a hull of samples otherwise)."""

    def __init__(self, spec: str, design: Design, t_end: float):
        robot = design.robot
        self.n = robot.n
        self.point = design.lin.point
        self.sym = symbolic_reference(spec, robot.n, robot.name, q_l=self.point.q_l)
        if self.sym is not None:
            self.name = spec
            self.period = self.sym.period
            self.rigorous = True
            self.kind = "closed form over one period" if self.period else "constant (closed form)"
            self._iv = IntervalFunction(self.sym.f)
        else:
            self.name = spec
            self.period = None
            self.rigorous = False
            self.kind = "sampled: hull of 0.1 ms samples widened by one step's change (an estimate)"
            dt = 1e-4
            t = np.arange(0.0, t_end + dt / 2, dt)
            ref = make_reference(spec, t, robot.n, robot.name, q_l=self.point.q_l)
            lo, hi = [], []
            for x in (ref.q_d, ref.dq_d, ref.ddq_d):
                step = np.max(np.abs(np.diff(x, axis=0)), axis=0) if x.shape[0] > 1 else np.zeros(x.shape[1])
                lo.append(x.min(axis=0) - step)
                hi.append(x.max(axis=0) + step)
            self._box = (np.concatenate(lo)[:, None], np.concatenate(hi)[:, None])

    def slabs(self, edges: np.ndarray | None, alpha: float = 1.0):
        """(lo, hi) of shape (3n, S) for the slabs between ``edges`` (or the one box), scaled by alpha."""
        if self.sym is None:
            lo, hi = self._box
        elif self.period is None:
            lo, hi = self._iv.eval(np.zeros((1, 1)), np.zeros((1, 1)))
        else:
            lo, hi = self._iv.eval(edges[None, :-1], edges[None, 1:])
        if alpha != 1.0:
            c = np.concatenate([self.point.q_l, self.point.dq_l, self.point.ddq_l])[:, None]
            lo, hi = iv.down(c + alpha * (lo - c)), iv.up(c + alpha * (hi - c))
        return lo, hi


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
                "quantity": "eta = A^-1 eps_f along the closed loop (ddq eliminated), per joint, rad/s^2",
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


def _eta_bound(loop: ClosedLoop, ref: _Reference, T: np.ndarray, alpha: float, budget: float,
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
        if tlo is None:
            lo, hi = ref.slabs(None, alpha)
        else:
            lo, hi = ref._iv.eval(tlo[None, :], thi[None, :])
            if alpha != 1.0:
                c = np.concatenate([ref.point.q_l, ref.point.dq_l, ref.point.ddq_l])[:, None]
                lo, hi = iv.down(c + alpha * (lo - c)), iv.up(c + alpha * (hi - c))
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


def _fixed_point(loop: ClosedLoop, ref: _Reference, H: np.ndarray, alpha: float, budget: float,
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
                    g = float(np.max(guess / np.maximum(T, 1e-300)))
                    return False, None, b, its, (
                        "no self-consistent region: values of eta sampled inside the assumed tube give a bound "
                        f"{g:.3g}x the tube, growing without bound (the loop gain of the argument is not below 1, "
                        "however tight the enclosure)")
                T = np.maximum(T, guess) * (1.0 + inflate) + 1e-12
                continue
        b = _eta_bound(loop, ref, T, alpha, budget=budget)
        if not b.finite:
            if k > 0 and np.any(H @ b.eta_lower + x0 >= T):
                g = float(np.max((H @ b.eta_lower + x0) / np.maximum(T, 1e-300)))
                return False, None, b, its, (
                    "no self-consistent region: values of eta sampled inside the assumed tube already give a bound "
                    f"{g:.3g}x the tube (the loop gain of the argument is not below 1, however tight the enclosure)")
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


def certify_tracking(design: Design, controller: str = "taylor_pd", reference: str | None = None,
                     uncertainty: Uncertainty | None = None, region=None, budget: float = 30.0,
                     find_amplitude: bool = True, t_end: float = 20.0, e0=None, de0=None) -> TrackingCertificate:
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
        Seconds for the fixed-point iteration (the amplitude search gets as much again).
    find_amplitude : bool
        On failure, bisect for the largest certifiable reference amplitude.
    t_end : float
        Horizon of a sampled reference.
    e0, de0 : array_like, optional
        A start off the reference: |e(0)| <= e0, |de(0)| <= de0 per joint (rad, rad/s).  The bound then
        adds the transient sup_t |e^{A_K t}| [e0; de0] (:func:`sup_transition`).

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
    AK = _intended_AK(design, controller)
    if not is_hurwitz(AK):
        raise DesignError(f"the closed loop A_K of {controller} is not Hurwitz: no certificate")
    E = np.vstack([np.zeros((n, n)), np.eye(n)])
    H, H_est = l1_gain_matrix(AK, E)
    ref = _Reference(reference, design, t_end)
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
    if ok:
        reasons += lim
    else:
        reasons.append(why)
    verdict = "certified" if ok and not reasons else "not certified"
    amplitude = 1.0 if verdict == "certified" else None
    if verdict != "certified" and find_amplitude and ref.rigorous and ref.period is not None:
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
        reasons.append(f"largest certified amplitude of the reference's deviation from O: {amplitude:.3g} "
                       f"(bisection, {steps} steps; the reference scaled about O by this factor is certified)"
                       if amplitude > 0 else "no amplitude of the reference could be certified")
    eta_up = b.eta_upper if ok else None
    method = ("interval enclosure of eta = (N - I) v + M^-1 (rho - h) (N = M^-1 A_hat, ddq eliminated exactly) "
              "on time slabs of the reference, outward rounding, centred forms and an interval linear solve; "
              "slabs bisected where the bound exceeds 1.1x the sampled value; lower = largest |eta| at sampled "
              "points")
    return TrackingCertificate(
        verdict=verdict, reasons=reasons, robot=robot.name, controller=controller, reference=ref.name,
        reference_enclosure=ref.kind, uncertainty=unc,
        tracking_bound=tube[:n] if ok else None, velocity_bound=tube[n:] if ok else None,
        region=region_out, eta_upper=eta_up, eta_lower=b.eta_lower if ok else None,
        eta_norm_upper=float(np.linalg.norm(eta_up)) if ok else None, torque_upper=b.torque_upper if ok else None,
        L1=H, L1_estimate=H_est, decay=decay_rate(AK), iterations=its, amplitude=amplitude,
        seconds=time.perf_counter() - t_start, remainder_method=method, notes=notes,
        joint_names=list(robot.joint_names),
    )


def _start(v, n: int, what: str) -> np.ndarray:
    if v is None:
        return np.zeros(n)
    a = np.abs(np.broadcast_to(np.asarray(v, dtype=float).reshape(-1), (n,)) if np.size(v) in (1, n) else
               np.asarray(v, dtype=float))
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise DesignError(f"--{what}: needs 1 or {n} finite values")
    return a


def _region_and_limits(design, ref: _Reference, tube, b: _Bound, loop: ClosedLoop, user_region, alpha: float = 1.0):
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
