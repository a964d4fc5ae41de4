"""The closed loop as it is, enclosed rigorously: eta over boxes of reference, error and parameters.

:class:`ClosedLoop` encloses the remainder eta of the tracking-error dynamics (the paper's
A^-1 eps_f at the loop's own acceleration) and the torque; :class:`ReferenceEnclosure` encloses a
reference over time slabs.  :mod:`.certificate` turns them into a guaranteed error bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..control.design import Design
from ..control.laws import controller_function
from ..control.registry import controller as controller_spec
from ..control.stability import closed_loop_matrix
from ..model.uncertain import UncertainDynamics, Uncertainty
from ..sim.references import make_reference, symbolic_reference
from .interval import ops as iv
from .interval.function import CentredForm, IntervalFunction
from .interval.linalg import imatmul, isolve, isolve_param

__all__ = ["ClosedLoop", "LawParts", "ReferenceEnclosure", "intended_AK", "law_parts"]


def intended_AK(design: Design, name: str) -> np.ndarray:
    """A_K of the loop the controller is designed for (eq. 11; computed torque: [[0, I], [-L2, -L1]])."""
    n = design.robot.n
    if controller_spec(name).taylor:
        g = design.gains[name]
        return closed_loop_matrix(g.lin.A, g.lin.B, g.lin.D, g.Kp, g.Kd)
    L1, L2 = np.asarray(design.lambda1), np.asarray(design.lambda2)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-L2, -L1]])


@dataclass
class LawParts:
    """A controller written as u = A_hat(q) v + rho(q, dq), v = ddq_d - K1 e - K2 de, and the plant M ddq + h = u.

    Symbolic (CasADi SX) in q, dq and the plant's parameters ``par`` (empty without uncertainty);
    K = [K1, K2] is the lower block row of the intended A_K.
    """

    n: int
    q: ca.SX
    dq: ca.SX
    par: ca.SX
    M: ca.SX
    h: ca.SX
    Ahat: ca.SX
    rho: ca.SX
    K: np.ndarray
    par_box: tuple
    ud: UncertainDynamics | None


def law_parts(design: Design, name: str, unc: Uncertainty) -> LawParts:
    """The pieces every certificate of ``name`` on ``design`` under ``unc`` is built from (see :class:`LawParts`)."""
    robot = design.robot
    n = robot.n
    design.require(name)
    dyn = robot.dynamics
    K = intended_AK(design, name)[n:, :]
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    ud = None
    if unc.none:
        par = ca.SX.sym("par", 0)
        Mt = dyn.f_M(q)
        h = dyn.f_Cdq(q, dq) + dyn.f_G(q) + dyn.friction_of(dq)
        par_box = (np.zeros(0), np.zeros(0))
    else:
        ud = UncertainDynamics(robot)
        par = ud.params
        Mt = ud.M(q)
        h = ud.h(q, dq)
        par_box = ud.box(unc)
    spec = controller_spec(name)
    if spec.taylor:
        L = design.gains[name].lin
        pt = L.point
        Ahat = ca.SX(ca.DM(L.A))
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
    return LawParts(n, q, dq, par, Mt, h, Ahat, rho, K, par_box, ud)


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
        parts = law_parts(design, name, unc)
        n = self.n = parts.n
        dyn = design.robot.dynamics
        ud = parts.ud
        q, dq, par, Mt, h, Ahat, rho = parts.q, parts.dq, parts.par, parts.M, parts.h, parts.Ahat, parts.rho
        self.K = parts.K
        self.par_box = parts.par_box
        self.f_parts = None
        if ud is not None:
            # the inertia is linear in the parameters: solve with its parts (interval_linalg.isolve_param)
            self.f_parts = CentredForm(ca.Function("M_parts", [q], [ca.vertcat(*[ca.vec(Mj) for Mj in ud.M_parts(q)])]))
        self.f_M = CentredForm(ca.Function("M_plant", [q, par], [ca.vec(Mt)]))
        self.f_D = CentredForm(ca.Function("Ahat_minus_M", [q, par], [ca.vec(Ahat - Mt)]))
        self.f_r = CentredForm(ca.Function("rho_minus_h", [q, dq, par], [rho - h]))
        # the torque, over (q_d, dq_d, ddq_d, e, de): u depends on q = q_d - e and on the reference
        law = controller_function(design, name, cse=False)
        qd, dqd, ddqd, e, de = (ca.SX.sym(k, n) for k in ("q_d", "dq_d", "ddq_d", "e", "de"))
        self.f_u = CentredForm(ca.Function("u", [qd, dqd, ddqd, e, de], [law(qd - e, dqd - de, qd, dqd, ddqd)]))
        # eta itself, numerically (for the lower bounds): the plant's forward dynamics under the law
        uu = law(qd - e, dqd - de, qd, dqd, ddqd)
        if ud is None:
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


class ReferenceEnclosure:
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
        if edges is None:
            return self.between(None, None, alpha)
        return self.between(edges[:-1], edges[1:], alpha)

    def between(self, t_lo, t_hi, alpha: float = 1.0):
        """(lo, hi) of shape (3n, S) over the time slabs [t_lo, t_hi] (None: the one box of a constant or
        sampled reference), the reference's deviation from O scaled by alpha."""
        if self.sym is None:
            lo, hi = self._box
        elif self.period is None or t_lo is None:
            lo, hi = self._iv.eval(np.zeros((1, 1)), np.zeros((1, 1)))
        else:
            lo, hi = self._iv.eval(np.asarray(t_lo)[None, :], np.asarray(t_hi)[None, :])
        if alpha != 1.0:
            c = np.concatenate([self.point.q_l, self.point.dq_l, self.point.ddq_l])[:, None]
            lo, hi = iv.down(c + alpha * (lo - c)), iv.up(c + alpha * (hi - c))
        return lo, hi
