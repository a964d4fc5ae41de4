"""Rigid-body dynamics of a serial chain as CasADi SX expressions.

``M(q) ddq + C(q, dq) dq + F dq + G(q) = u``, eq. (2) of the paper, with
optional Coulomb friction ``Fc sign(dq)`` added to the friction torque.

Inverse dynamics is the recursive Newton-Euler algorithm in spatial-vector
form (Featherstone), each link in its own frame.  Spatial vectors are pairs of
3-vectors (angular, linear); transforms are never formed as 6x6 matrices, and
CasADi's SX folding of exact 0 and 1 constants keeps the expressions lean.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .chain import Chain, ChainJoint

_UNIT_AXES = {
    (1.0, 0.0, 0.0): ("x", 1.0),
    (-1.0, 0.0, 0.0): ("x", -1.0),
    (0.0, 1.0, 0.0): ("y", 1.0),
    (0.0, -1.0, 0.0): ("y", -1.0),
    (0.0, 0.0, 1.0): ("z", 1.0),
    (0.0, 0.0, -1.0): ("z", -1.0),
}


def _const(a) -> ca.SX:
    return ca.SX(ca.DM(np.asarray(a, dtype=float)))


def axis_rotation(axis: np.ndarray, angle) -> ca.SX:
    """Rotation by ``angle`` about a unit ``axis``, exact for coordinate axes."""
    c, s = ca.cos(angle), ca.sin(angle)
    key = tuple(float(x) for x in axis)
    if key in _UNIT_AXES:
        which, sign = _UNIT_AXES[key]
        s = sign * s
        if which == "x":
            return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
        if which == "y":
            return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
        return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
    K = _const(_skew(axis))
    return ca.SX.eye(3) + s * K + (1 - c) * ca.mtimes(K, K)


def _skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def joint_pose(j: ChainJoint, qi) -> tuple[ca.SX, ca.SX]:
    """(R, p): link frame i in frame i-1 coordinates, as SX."""
    Rpre, ppre = _const(j.pre[:3, :3]), _const(j.pre[:3, 3])
    Rpost, ppost = _const(j.post[:3, :3]), _const(j.post[:3, 3])
    if j.revolute:
        Rm = axis_rotation(j.axis, qi)
        R = ca.mtimes([Rpre, Rm, Rpost])
        p = ppre + ca.mtimes(Rpre, ca.mtimes(Rm, ppost))
    else:
        R = ca.mtimes(Rpre, Rpost)
        p = ppre + ca.mtimes(Rpre, qi * _const(j.axis) + ppost)
    return R, p


def motion_subspace(j: ChainJoint) -> tuple[np.ndarray, np.ndarray]:
    """Joint motion subspace S = (angular, linear) in link-frame coordinates."""
    Rpost, ppost = j.post[:3, :3], j.post[:3, 3]
    if j.revolute:
        return Rpost.T @ j.axis, -Rpost.T @ np.cross(ppost, j.axis)
    return np.zeros(3), Rpost.T @ j.axis


def _x_motion(E, r, w, v):
    """Plucker transform of a motion vector: (E w, E (v - r x w))."""
    return ca.mtimes(E, w), ca.mtimes(E, v - ca.cross(r, w))


def _xt_force(E, r, n, f):
    """Transpose transform of a force vector back to the parent frame."""
    Etf = ca.mtimes(E.T, f)
    return ca.mtimes(E.T, n) + ca.cross(r, Etf), Etf


def _scaled(vec: np.ndarray, s) -> ca.SX:
    return ca.vertcat(*[s * float(x) if x != 0 else ca.SX(0) for x in vec])


def rnea(chain: Chain, q, dq, ddq, gravity: bool = True) -> ca.SX:
    """Rigid-body inverse dynamics (no friction) by recursive Newton-Euler.

    Passing ``dq`` or ``ddq`` as ``None`` treats it as zero, which yields
    cheaper expressions than substituting zeros later.
    """
    n = chain.n
    zero3 = ca.SX.zeros(3, 1)
    w, v = zero3, zero3
    a_w = zero3
    a_v = _const(-chain.gravity) if gravity else zero3
    forces = []
    poses = []
    for i, j in enumerate(chain.joints):
        R, p = joint_pose(j, q[i])
        E = R.T
        poses.append((E, p))
        s_w, s_v = motion_subspace(j)
        w, v = _x_motion(E, p, w, v)
        a_w, a_v = _x_motion(E, p, a_w, a_v)
        if dq is not None:
            vj_w, vj_v = _scaled(s_w, dq[i]), _scaled(s_v, dq[i])
            w, v = w + vj_w, v + vj_v
            # a += v x_m vJ
            a_w = a_w + ca.cross(w, vj_w)
            a_v = a_v + ca.cross(w, vj_v) + ca.cross(v, vj_w)
        if ddq is not None:
            a_w = a_w + _scaled(s_w, ddq[i])
            a_v = a_v + _scaled(s_v, ddq[i])
        m, c, Ic = j.mass, _const(j.com), _const(j.inertia)
        # spatial inertia at the frame origin applied to a and v:
        # f = m (a_v - c x a_w), n = Ic a_w + c x f
        f = m * (a_v - ca.cross(c, a_w))
        nn = ca.mtimes(Ic, a_w) + ca.cross(c, f)
        if dq is not None:
            hf = m * (v - ca.cross(c, w))
            hn = ca.mtimes(Ic, w) + ca.cross(c, hf)
            # f += v x_f h
            nn = nn + ca.cross(w, hn) + ca.cross(v, hf)
            f = f + ca.cross(w, hf)
        forces.append([nn, f])
    tau = [None] * n
    for i in range(n - 1, -1, -1):
        j = chain.joints[i]
        nn, f = forces[i]
        s_w, s_v = motion_subspace(j)
        tau[i] = ca.dot(_const(s_w), nn) + ca.dot(_const(s_v), f)
        if i > 0:
            E, p = poses[i]
            pn, pf = _xt_force(E, p, nn, f)
            forces[i - 1][0] = forces[i - 1][0] + pn
            forces[i - 1][1] = forces[i - 1][1] + pf
    return ca.vertcat(*tau)


def christoffel_coriolis(M: ca.SX, q: ca.SX, dq: ca.SX) -> ca.SX:
    """C(q, dq) from the Christoffel symbols of the first kind.

    C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) dq_i, which makes
    dM/dt - 2C skew-symmetric.
    """
    n = q.shape[0]
    dM = [ca.jacobian(M[:, k], q) for k in range(n)]  # dM[k][i, l] = dM_ik / dq_l
    C = ca.SX.zeros(n, n)
    for k in range(n):
        for jj in range(n):
            acc = 0
            for i in range(n):
                ck = 0.5 * (dM[jj][k, i] + dM[i][k, jj] - dM[jj][i, k])
                acc = acc + ck * dq[i]
            C[k, jj] = acc
    return C


def cholesky_solve(M: ca.SX, b: ca.SX) -> ca.SX:
    """Solve M x = b for symmetric positive definite M by a symbolic L D L' factorisation.

    Stable without pivoting for SPD matrices (unlike a symbolic QR or LU
    without pivoting), square-root free, and about n^3/6 multiplications.
    """
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    d = [None] * n
    for j in range(n):
        acc = M[j, j]
        for k in range(j):
            acc = acc - L[j][k] * L[j][k] * d[k]
        d[j] = acc
        for i in range(j + 1, n):
            acc = M[i, j]
            for k in range(j):
                acc = acc - L[i][k] * L[j][k] * d[k]
            L[i][j] = acc / d[j]
    y = [None] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc = acc - L[i][k] * y[k]
        y[i] = acc
    x = [None] * n
    for i in range(n - 1, -1, -1):
        acc = y[i] / d[i]
        for k in range(i + 1, n):
            acc = acc - L[k][i] * x[k]
        x[i] = acc
    return ca.vertcat(*x)


@dataclass
class Dynamics:
    """The symbolic model of a chain and its CasADi Functions (built on first use)."""

    chain: Chain

    def __post_init__(self):
        n = self.chain.n
        self.q = ca.SX.sym("q", n)
        self.dq = ca.SX.sym("dq", n)
        self.ddq = ca.SX.sym("ddq", n)
        self.u = ca.SX.sym("u", n)
        self.F = np.array([j.viscous for j in self.chain.joints])
        self.Fc = np.array([j.coulomb for j in self.chain.joints])

    @property
    def n(self) -> int:
        return self.chain.n

    # --- expressions
    @cached_property
    def tau_rb(self) -> ca.SX:
        return rnea(self.chain, self.q, self.dq, self.ddq)

    def friction_of(self, dq) -> ca.SX:
        """F dq + Fc sign(dq) for a given velocity expression (exact zeros where F, Fc are zero)."""
        out = []
        for i in range(self.n):
            t = ca.SX(0)
            if self.F[i] != 0:
                t = t + float(self.F[i]) * dq[i]
            if self.Fc[i] != 0:
                t = t + float(self.Fc[i]) * ca.sign(dq[i])
            out.append(t)
        return ca.vertcat(*out)

    @cached_property
    def friction(self) -> ca.SX:
        return self.friction_of(self.dq)

    @cached_property
    def tau(self) -> ca.SX:
        return self.tau_rb + self.friction

    @cached_property
    def G(self) -> ca.SX:
        return rnea(self.chain, self.q, None, None, gravity=True)

    @cached_property
    def Cdq(self) -> ca.SX:
        return rnea(self.chain, self.q, self.dq, None, gravity=False)

    @cached_property
    def M(self) -> ca.SX:
        return ca.jacobian(rnea(self.chain, self.q, None, self.ddq, gravity=False), self.ddq)

    @cached_property
    def C(self) -> ca.SX:
        return christoffel_coriolis(self.M, self.q, self.dq)

    @cached_property
    def ddq_fd(self) -> ca.SX:
        rhs = self.u - self.Cdq - self.G - self.friction
        return cholesky_solve(self.M, rhs)

    # --- Functions
    def _fn(self, name, ins, outs, in_names, out_names):
        return ca.Function(name, ins, outs, in_names, out_names)

    @cached_property
    def f_tau(self) -> ca.Function:
        return self._fn("inverse_dynamics", [self.q, self.dq, self.ddq], [self.tau], ["q", "dq", "ddq"], ["tau"])

    @cached_property
    def f_M(self) -> ca.Function:
        return self._fn("mass_matrix", [self.q], [self.M], ["q"], ["M"])

    @cached_property
    def f_C(self) -> ca.Function:
        return self._fn("coriolis_matrix", [self.q, self.dq], [self.C], ["q", "dq"], ["C"])

    @cached_property
    def f_Cdq(self) -> ca.Function:
        return self._fn("coriolis_torque", [self.q, self.dq], [self.Cdq], ["q", "dq"], ["Cdq"])

    @cached_property
    def f_G(self) -> ca.Function:
        return self._fn("gravity_torque", [self.q], [self.G], ["q"], ["G"])

    @cached_property
    def f_friction(self) -> ca.Function:
        return self._fn("friction_torque", [self.dq], [self.friction], ["dq"], ["tau_f"])

    @cached_property
    def f_fd(self) -> ca.Function:
        return self._fn("forward_dynamics", [self.q, self.dq, self.u], [self.ddq_fd], ["q", "dq", "tau"], ["ddq"])

    @cached_property
    def f_linearization(self) -> ca.Function:
        """All first-order terms of section 2 at once: M, dG/dq, d(C dq + G)/dq,
        d(C dq + F dq)/d dq, G + C dq + F dq, d tau/dq, d tau/d dq, tau."""
        q, dq = self.q, self.dq
        outs = [
            self.M,
            ca.jacobian(self.G, q),
            ca.jacobian(self.Cdq + self.G, q),
            ca.jacobian(self.Cdq + self.friction, dq),
            self.G + self.Cdq + self.friction,
            ca.jacobian(self.tau, q),
            ca.jacobian(self.tau, dq),
            self.tau,
        ]
        return ca.Function("linearization", [q, dq, self.ddq], outs)
