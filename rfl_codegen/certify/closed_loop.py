"""The closed loop as it is, enclosed rigorously: eta over boxes of reference, error and parameters.

:class:`ClosedLoop` encloses the remainder eta of the tracking-error dynamics (the paper's
A^-1 eps_f at the loop's own acceleration) and the torque; :class:`ReferenceEnclosure` encloses a
reference over time slabs.  :mod:`.small_gain` and :mod:`.orbit` turn them into a guaranteed error bound.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
from .interval.linalg import imatmul, isolve_affine, ispd

__all__ = ["ClosedLoop", "LawParts", "ReferenceEnclosure", "SolveStats", "intended_AK", "law_parts"]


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
    phase: int | None = None  # the index in par of the reference's phase (:func:`with_phase`), if it is one

    def with_phase(self, lo: float, hi: float) -> LawParts:
        """These parts with the reference's phase as one more parameter, last in ``par``, over [lo, hi] s: the loop
        then tracks q_d(t + phase), which M, h, A_hat and rho do not depend on (the orbit certificate's starts on
        a periodic reference at every phase of a box: :func:`~.orbit.certify_orbit`'s ``phase_box``)."""
        if self.phase is not None:
            raise ValueError("LawParts.with_phase: the parts already have a phase")
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ValueError(f"LawParts.with_phase: the phase box [{lo}, {hi}] is not an interval")
        phi = ca.SX.sym("phase")
        box = (np.append(self.par_box[0], float(lo)), np.append(self.par_box[1], float(hi)))
        return replace(self, par=ca.vertcat(self.par, phi), par_box=box, phase=int(self.par.shape[0]))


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
        ud = UncertainDynamics(robot, friction=unc.viscous > 0)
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


@dataclass
class SolveStats:
    """What the inertia solves of a :class:`ClosedLoop` needed: boxes solved (with the pieces of bisection), how
    many passed the regularity test, on how many M was proved positive definite, and the bisections."""

    boxes: int = 0
    regular: int = 0
    positive_definite: int = 0
    bisections: int = 0

    def add(self, boxes: int, regular: int, pd: int) -> None:
        self.boxes += boxes
        self.regular += regular
        self.positive_definite += pd

    def as_dict(self) -> dict:
        return {"boxes": self.boxes, "regular": self.regular, "positive_definite": self.positive_definite,
                "bisections": self.bisections}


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
    :func:`~.interval.linalg.isolve_affine`.
    """

    def __init__(self, design: Design, name: str, unc: Uncertainty):
        parts = law_parts(design, name, unc)
        n = self.n = parts.n
        dyn = design.robot.dynamics
        ud = parts.ud
        q, dq, par, Mt, h, Ahat, rho = parts.q, parts.dq, parts.par, parts.M, parts.h, parts.Ahat, parts.rho
        self.K = parts.K
        self.par_box = parts.par_box
        self._lazy: dict = {}
        if ud is not None:
            # the inertia and the torques are affine in the parameters (checked): solve with the parameters as
            # generators (interval.linalg.isolve_affine), M = M(q, p_c) + sum_j (p_j - p_c,j) M_j(q)
            r_par = ca.jacobian(rho - h, par)
            if ca.depends_on(ca.jacobian(ca.vec(Mt), par), par) or ca.depends_on(r_par, par):
                raise ValueError("the plant's inertia or torques are not affine in its parameters")
            # only the entrywise fallback (a graph that is not smooth) needs these: built on first use
            self._lazy["parts"] = lambda: ca.Function("M_parts", [q], [ca.vertcat(*[ca.vec(Mj) for Mj in ud.M_parts(q)])])
            self._lazy["rpar"] = lambda: ca.Function("rho_minus_h_par", [q, dq], [ca.vec(r_par)])
        self.f_M = CentredForm(ca.Function("M_plant", [q, par], [ca.vec(Mt)]))
        self.f_D = CentredForm(ca.Function("Ahat_minus_M", [q, par], [ca.vec(Ahat - Mt)]))
        self.f_r = CentredForm(ca.Function("rho_minus_h", [q, dq, par], [rho - h]))
        # which joint positions the inertia depends on, read from its expression graph (the first joint's never,
        # for a fixed base: turning the whole arm about its first axis leaves the kinetic energy unchanged)
        self.M_depends = np.array([bool(ca.depends_on(ca.vec(Mt), q[j])) for j in range(n)])
        self.stats = SolveStats()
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
        xl, xh = self.solve(ql, qh, dql, dqh)
        # v = ddq_d - K1 e - K2 de over the box
        vr = iv.up(np.abs(self.K[:, :n]) @ T[:n] + np.abs(self.K[:, n:]) @ T[n:])[:, None]
        vl, vh = iv.down(ddl - vr), iv.up(ddh + vr)
        tl, th = imatmul(xl[:, :, :n], xh[:, :, :n], vl.T[:, :, None], vh.T[:, :, None])
        el, eh = iv.add(tl[:, :, 0], th[:, :, 0], xl[:, :, n], xh[:, :, n])
        zl = np.vstack([qdl, dqdl, ddl, np.repeat(-Te, K, axis=1), np.repeat(-Tde, K, axis=1)])
        zh = np.vstack([qdh, dqdh, ddh, np.repeat(Te, K, axis=1), np.repeat(Tde, K, axis=1)])
        ul, uh = self.f_u.enclose(zl, zh)[:2]
        return el.T, eh.T, ul, uh

    def _centred(self, key: str):
        f = self._lazy.get(key)
        if f is None:
            return None
        if not isinstance(f, CentredForm):
            f = self._lazy[key] = CentredForm(f())
        return f

    @property
    def f_parts(self):
        """The parts M_j(q) of M = sum_j p_j M_j, stacked (None without uncertainty)."""
        return self._centred("parts")

    @property
    def f_rpar(self):
        """d(rho - h)/dp (vec, column-major) as a function of (q, dq) (None without uncertainty)."""
        return self._centred("rpar")

    def solve(self, ql, qh, dql, dqh, r_extra=None, max_boxes: int | None = None):
        """Enclose X = M^-1 [A_hat - M, rho - h] over q in [ql, qh], dq in [dql, dqh] ((n, K) boxes) and the
        parameter box (``r_extra`` (n, 1): a symmetric interval added to rho - h).  Returns (xl, xh) (K, n, n + 1),
        NaN for a box that could not be enclosed.

        Each box is solved by :func:`~.interval.linalg.isolve_affine` (preconditioning by the inverse of the
        midpoint, an H-matrix test, the componentwise bound and Krawczyk sweeps, the parameters as generators);
        where the test fails the box is bisected, along the parameter or the joint position (among those M
        depends on) that contributes most to I - C M, and the result is the hull over its pieces, up to
        ``max_boxes`` pieces per call (default 2 K + 64: bisection is for the few boxes where the test fails, not a
        way to cover a tube that has grown too wide).  :attr:`stats` counts the boxes and proves M positive definite on each
        piece (:func:`~.interval.linalg.ispd`).
        """
        n = self.n
        K = ql.shape[1]
        plo = np.repeat(self.par_box[0][:, None], K, axis=1)
        phi = np.repeat(self.par_box[1][:, None], K, axis=1)
        max_boxes = 2 * K + 64 if max_boxes is None else max_boxes
        extra = np.zeros((n, 1)) if r_extra is None else np.asarray(r_extra, dtype=float).reshape(n, 1)
        xl = np.full((K, n, n + 1), np.inf)
        xh = np.full((K, n, n + 1), -np.inf)
        failed = np.zeros(K, dtype=bool)
        owner = np.arange(K)
        cur = [np.asarray(a, dtype=float) for a in (ql, qh, dql, dqh, plo, phi)]
        used = 0
        while owner.size:
            res, pd = self._solve_boxes(*cur, extra)
            used += owner.size
            self.stats.add(owner.size, int(np.count_nonzero(res.ok)), int(np.count_nonzero(pd)))
            good = res.ok
            np.minimum.at(xl, owner[good], res.lo[good])
            np.maximum.at(xh, owner[good], res.hi[good])
            bad = np.flatnonzero(~good)
            if not bad.size:
                break
            if used + 2 * bad.size > max_boxes or not np.all(np.isfinite(res.share[bad])):
                failed[owner[bad]] = True
                break
            halves = self._split([a[:, bad] for a in cur], res.share[bad])
            if halves is None:
                failed[owner[bad]] = True
                break
            cur = halves
            owner = np.concatenate([owner[bad], owner[bad]])
            self.stats.bisections += bad.size
        failed |= ~np.isfinite(xl).all(axis=(1, 2))
        xl[failed], xh[failed] = np.nan, np.nan
        return xl, xh

    def _solve_boxes(self, ql, qh, dql, dqh, plo, phi, extra):
        """One :func:`~.interval.linalg.isolve_affine` per box, with the deviations of q, dq (from the box centre)
        and of the parameters (from their midpoint) as its generators: by the mean-value theorem applied entry by
        entry, M(q, p) = M(c, p_c) + sum_k (q_k - c_k) dM/dq_k(xi, p_c) + sum_j (p_j - p_c,j) M_j(q) with the
        derivatives enclosed over the box (CasADi's exact Jacobian in intervals), and the same for
        [A_hat - M, rho - h].  (M is linear in p and rho - h affine, checked at construction.)  So x = M^-1 b keeps
        its first-order dependence on each joint and parameter, which boxes of M and b entry by entry lose.
        Falls back to entrywise enclosures where a graph is not smooth (Coulomb friction in rho - h)."""
        n = self.n
        K = ql.shape[1]
        P = plo.shape[0]
        pm = 0.5 * (plo + phi)
        cq, cdq = 0.5 * (ql + qh), 0.5 * (dql + dqh)
        wq = iv.up(np.maximum(qh - cq, cq - ql))
        wdq = iv.up(np.maximum(dqh - cdq, cdq - dql))
        dp = iv.up(np.maximum(phi - pm, pm - plo))

        def both(f, lo, hi, c):
            """(value at the box, value at c, Jacobian over the box (n_in, n_out, K)) or None if not smooth."""
            if f.both is None:
                return None
            bl, bh = f.both.eval_raw(np.hstack([lo, c]), np.hstack([hi, c]))
            p_, m_ = f.n_out, f.n_in
            J = (bl[p_:, :K].reshape(m_, p_, K), bh[p_:, :K].reshape(m_, p_, K))
            return (bl[:p_, :K], bh[:p_, :K]), (bl[:p_, K:], bh[:p_, K:]), J

        def mat(x, lead=()):
            return x.T.reshape(*lead, K, n, n)  # (.., n*n, K) column-major -> (.., K, col, row)

        zM = (np.vstack([ql, pm]), np.vstack([qh, pm]), np.vstack([cq, pm]))
        zr = (np.vstack([ql, dql, pm]), np.vstack([qh, dqh, pm]), np.vstack([cq, cdq, pm]))
        eM, eD, er = both(self.f_M, *zM), both(self.f_D, *zM), both(self.f_r, *zr)
        if eM is None or eD is None:
            return self._solve_boxes_entrywise(ql, qh, dql, dqh, plo, phi, extra)
        G = 2 * n + P
        w = np.vstack([wq, wdq, dp]).T  # (K, G)
        # M and A_hat - M: value at the centre, generators dM/dq_k (k < n), none for dq, M_j for the parameters
        M0 = [mat(x).transpose(0, 2, 1) for x in eM[1]]  # (K, n, n) rows, cols
        D0 = [mat(x).transpose(0, 2, 1) for x in eD[1]]
        Mg = [np.zeros((K, G, n, n)) for _ in range(2)]
        Dg = [np.zeros((K, G, n, n)) for _ in range(2)]
        for t in range(2):
            JM = eM[2][t].transpose(2, 0, 1).reshape(K, n + P, n, n).transpose(0, 1, 3, 2)  # (K, in, row, col)
            JD = eD[2][t].transpose(2, 0, 1).reshape(K, n + P, n, n).transpose(0, 1, 3, 2)
            Mg[t][:, :n], Mg[t][:, 2 * n:] = JM[:, :n], JM[:, n:]
            Dg[t][:, :n], Dg[t][:, 2 * n:] = JD[:, :n], JD[:, n:]
        # rho - h: the mean-value form where smooth, else its natural enclosure (only the parameters as generators)
        rg = [np.zeros((K, G, n)) for _ in range(2)]
        if er is not None:
            r0 = list(er[1])
            for t in range(2):
                rg[t][:] = er[2][t].transpose(2, 0, 1)
        else:
            r0 = list(self.f_r.enclose(zr[0], zr[1])[:2])
            if P:
                Jl, Jh = self.f_rpar.enclose(np.vstack([ql, dql]), np.vstack([qh, dqh]))[:2]
                rg[0][:, 2 * n:] = Jl.T.reshape(K, P, n)
                rg[1][:, 2 * n:] = Jh.T.reshape(K, P, n)
        r0 = [iv.down(r0[0] - extra), iv.up(r0[1] + extra)]
        B0 = [np.concatenate([D0[t], r0[t].T[:, :, None]], axis=2) for t in range(2)]
        Bg = [np.concatenate([Dg[t], rg[t][:, :, :, None]], axis=3) for t in range(2)]
        # drop the generators that are zero everywhere (a joint M, A_hat - M and rho - h do not depend on)
        live = np.any(w > 0, axis=0) & (np.any(Mg[0] != 0, axis=(0, 2, 3)) | np.any(Mg[1] != 0, axis=(0, 2, 3))
                                        | np.any(Bg[0] != 0, axis=(0, 2, 3)) | np.any(Bg[1] != 0, axis=(0, 2, 3)))
        idx = np.flatnonzero(live)
        res = isolve_affine(M0[0], M0[1], B0[0], B0[1], Mg[0][:, idx], Mg[1][:, idx], Bg[0][:, idx], Bg[1][:, idx],
                            delta=w[:, idx])
        share = np.zeros((K, 1 + P))
        full = np.zeros((K, G))
        full[:, idx] = res.share[:, 1:]
        share[:, 0] = np.maximum(res.share[:, 0], full[:, :2 * n].sum(axis=1))
        share[:, 1:] = full[:, 2 * n:]
        res.share = share
        # M(c, p_c) positive definite (proved) and every M of the box regular (the test above): the plants' M(q, p)
        # form a connected set of symmetric matrices none of which is singular, so all are positive definite
        pd, _, _ = ispd(*M0)
        return res, pd & res.ok

    def _solve_boxes_entrywise(self, ql, qh, dql, dqh, plo, phi, extra):
        n = self.n
        K = ql.shape[1]
        P = plo.shape[0]
        pm = 0.5 * (plo + phi)

        def mat(x):
            return x.T.reshape(K, n, n).transpose(0, 2, 1)  # column-major vec -> (K, n, n)

        Ml, Mh = (mat(x) for x in self.f_M.enclose(np.vstack([ql, pm]), np.vstack([qh, pm]))[:2])
        Dl, Dh = (mat(x) for x in self.f_D.enclose(np.vstack([ql, pm]), np.vstack([qh, pm]))[:2])
        rl, rh = self.f_r.enclose(np.vstack([ql, dql, pm]), np.vstack([qh, dqh, pm]))[:2]
        rl, rh = iv.down(rl - extra), iv.up(rh + extra)
        B0 = (np.concatenate([Dl, rl.T[:, :, None]], axis=2), np.concatenate([Dh, rh.T[:, :, None]], axis=2))
        if not P:
            res = isolve_affine(Ml, Mh, *B0)
        else:
            delta = iv.up(np.maximum(phi - pm, pm - plo)).T  # (K, P)
            Pl, Ph = (x.T.reshape(K, P, n, n).transpose(0, 1, 3, 2) for x in self.f_parts.enclose(ql, qh)[:2])
            Jl, Jh = (x.T.reshape(K, P, n).transpose(0, 1, 2) for x in
                      self.f_rpar.enclose(np.vstack([ql, dql]), np.vstack([qh, dqh]))[:2])
            # d(A_hat - M)/dp_j = -M_j, d(rho - h)/dp_j = the column j of the Jacobian
            Bj = (np.concatenate([-Ph, Jl[:, :, :, None]], axis=3), np.concatenate([-Pl, Jh[:, :, :, None]], axis=3))
            res = isolve_affine(Ml, Mh, *B0, Pl, Ph, *Bj, delta=delta)
        pd, _, _ = ispd(Ml, Mh)  # M at the parameters' centre; with regularity over the box, M is PD on all of it
        return res, pd & res.ok

    def _split(self, boxes, share):
        """Bisect each box along a parameter (when the parameters' share of I - C M dominates) or along the joint
        position M depends on with the largest width times |dM/dq_j| (scaled by M's diagonal)."""
        ql, qh, dql, dqh, plo, phi = boxes
        n, K = self.n, ql.shape[1]
        P = plo.shape[0]
        q_dims = np.flatnonzero(self.M_depends)
        dim = np.full(K, -1)
        on_par = np.zeros(K, dtype=bool)
        if P:
            jp = np.argmax(share[:, 1:], axis=1)
            on_par = share[np.arange(K), 1 + jp] >= share[:, 0]
            dim = np.where(on_par, jp, -1)
        if q_dims.size and np.any(~on_par):
            c = 0.5 * (ql + qh)
            Mc = np.array(self.f_M.numeric.map(K)(np.vstack([c, 0.5 * (plo + phi)]))).T.reshape(K, n, n)
            d = np.sqrt(np.abs(np.diagonal(Mc, axis1=1, axis2=2))) + 1e-300
            jm = self.f_M.enclose(np.vstack([ql, 0.5 * (plo + phi)]), np.vstack([qh, 0.5 * (plo + phi)]))[4]
            if jm is None:
                score = (qh - ql)[q_dims].T
            else:
                jm = np.nan_to_num(jm[:, :n], nan=np.inf).reshape(n, n, n, K)  # (row, col, q_j, K), column-major vec
                scale = 1.0 / (d.T[:, None, :] * d.T[None, :, :])  # (n, n, K)
                sens = np.einsum("abjk,bak->jk", jm, scale)
                score = ((qh - ql) * sens)[q_dims].T
            jq = q_dims[np.argmax(score, axis=1)]
            dim = np.where(on_par, dim, jq)
        elif not q_dims.size and np.any(~on_par):
            return None
        lo1 = [a.copy() for a in boxes]
        lo2 = [a.copy() for a in boxes]
        for k in range(K):
            if on_par[k]:
                j = dim[k]
                m = 0.5 * (plo[j, k] + phi[j, k])
                lo1[5][j, k] = m
                lo2[4][j, k] = m
            else:
                j = dim[k]
                m = 0.5 * (ql[j, k] + qh[j, k])
                lo1[1][j, k] = m
                lo2[0][j, k] = m
        return [np.hstack([a, b]) for a, b in zip(lo1, lo2)]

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
