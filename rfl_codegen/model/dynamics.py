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

from .chain import Chain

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


@dataclass(frozen=True)
class _JointFrame:
    """Joint i re-rooted in its motion frame J_i (the frame right after the motion).

    J_i = J_{i-1} * F_i * motion_i(q_i), with F_i = post_{i-1} * pre_i constant: the
    modified-DH (Craig) shape for every convention.  Mass properties are moved
    from the link frame (J_i * post_i) into J_i.
    """

    revolute: bool
    R_F: np.ndarray  # rotation of F_i
    p_F: np.ndarray  # origin of J_i's rest frame in J_{i-1} coordinates
    axis: np.ndarray  # motion axis in J_i (unit)
    mass: float
    com: np.ndarray  # in J_i
    inertia: np.ndarray  # about the COM, J_i axes


def joint_frames(chain: Chain) -> list[_JointFrame]:
    out = []
    prev_post = np.eye(4)
    for j in chain.joints:
        F = prev_post @ j.pre
        Rp, pp = j.post[:3, :3], j.post[:3, 3]
        out.append(_JointFrame(j.revolute, F[:3, :3], F[:3, 3], np.asarray(j.axis, float), j.mass,
                               Rp @ j.com + pp, Rp @ j.inertia @ Rp.T))
        prev_post = j.post
    return out


def _rot_T(jf: _JointFrame, qi, x: ca.SX) -> ca.SX:
    """E_i x = (R_F Rm(q_i))' x: the parent-frame vector x in J_i coordinates."""
    y = ca.mtimes(_const(jf.R_F.T), x)
    if not jf.revolute:
        return y
    return ca.mtimes(axis_rotation(jf.axis, qi).T, y)


def _rot(jf: _JointFrame, qi, x: ca.SX) -> ca.SX:
    """E_i' x: a J_i vector in parent coordinates."""
    y = ca.mtimes(axis_rotation(jf.axis, qi), x) if jf.revolute else x
    return ca.mtimes(_const(jf.R_F), y)


def _origin(jf: _JointFrame, qi) -> ca.SX | None:
    """Origin of J_i in J_{i-1}: p_F for a revolute joint, p_F + R_F axis q_i for a prismatic one
    (``None`` when it is identically zero)."""
    if jf.revolute:
        return _const(jf.p_F) if np.any(jf.p_F != 0) else None
    return _const(jf.p_F) + ca.mtimes(_const(jf.R_F), _scaled(jf.axis, qi))


def _scaled(vec: np.ndarray, s) -> ca.SX:
    return ca.vertcat(*[s * float(x) if x != 0 else ca.SX(0) for x in vec])


def joint_motion(jf: _JointFrame, dqi, ddqi, a_i: ca.SX, w_i: ca.SX, dw_i: ca.SX):
    """Add joint i's own motion to the parent's (a, w, dw) already expressed in J_i (None: no such term)."""
    z = jf.axis
    if jf.revolute:
        if dqi is not None:
            wz = _scaled(z, dqi)
            dw_i = dw_i + ca.cross(w_i, wz)
            w_i = w_i + wz
        if ddqi is not None:
            dw_i = dw_i + _scaled(z, ddqi)
    else:
        if dqi is not None:
            a_i = a_i + 2 * ca.cross(w_i, _scaled(z, dqi))
        if ddqi is not None:
            a_i = a_i + _scaled(z, ddqi)
    return a_i, w_i, dw_i


def _products(w: ca.SX) -> dict[tuple[int, int], ca.SX]:
    """The six products w_a w_b (a <= b), shared by U = [dw]x + [w]x^2 and w x (I w)."""
    return {(a, b): w[a] * w[b] for a in range(3) for b in range(a, 3)}


def _U(dw: ca.SX, P: dict) -> ca.SX:
    """U = [dw]x + [w]x [w]x, so that U r = dw x r + w x (w x r) (Khalil and Dombre's W tensor)."""
    sq = [P[(0, 0)], P[(1, 1)], P[(2, 2)]]
    U = ca.SX.zeros(3, 3)
    for k in range(3):
        i, j = [x for x in range(3) if x != k]
        U[k, k] = -(sq[i] + sq[j])
    U[0, 1] = P[(0, 1)] - dw[2]
    U[1, 0] = P[(0, 1)] + dw[2]
    U[0, 2] = P[(0, 2)] + dw[1]
    U[2, 0] = P[(0, 2)] - dw[1]
    U[1, 2] = P[(1, 2)] - dw[0]
    U[2, 1] = P[(1, 2)] + dw[0]
    return U


def _gyro_coefficients(I: np.ndarray) -> np.ndarray:
    """C[k, a, b] with (w x I w)_k = sum_{a<=b} C[k, a, b] w_a w_b (exact, from I)."""
    C = np.zeros((3, 3, 3))
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    # (w x I w)_k = eps_kij w_i I_jl w_l
    full = np.einsum("kij,jl->kil", eps, I)
    for a in range(3):
        for b in range(a, 3):
            C[:, a, b] = full[:, a, b] + (full[:, b, a] if a != b else 0.0)
    C[np.abs(C) < 1e-15 * max(1.0, np.abs(I).max())] = 0.0
    return C


def _gyro(I: np.ndarray, P: dict) -> ca.SX:
    C = _gyro_coefficients(I)
    out = []
    for k in range(3):
        acc = ca.SX(0)
        for (a, b), prod in P.items():
            if C[k, a, b] != 0:
                acc = acc + float(C[k, a, b]) * prod
        out.append(acc)
    return ca.vertcat(*out)


def rnea(chain: Chain, q, dq, ddq, gravity: bool = True) -> ca.SX:
    """Rigid-body inverse dynamics (no friction) by the recursive Newton-Euler algorithm.

    Craig's outward/inward recursion in the motion frames J_i (see
    :class:`_JointFrame`), customised as in Khalil and Dombre: the tensor
    U = [dw]x + [w]x^2 is formed once per link from the six products w_a w_b
    and serves both the centre-of-mass acceleration and the next joint's
    origin; the gyroscopic term w x (I w) reuses the same products.  Every
    offset and inertia is a numeric constant, so exact quarter-turn twists
    fold to zeros and ones.  Passing ``dq`` or ``ddq`` as ``None`` treats it as
    zero (cheaper than substituting zeros).
    """
    frames = joint_frames(chain)
    zero3 = ca.SX.zeros(3, 1)
    w, dw = zero3, zero3  # angular velocity and acceleration of J_{i-1}, in J_{i-1}
    a = _const(-chain.gravity) if gravity else zero3  # linear acceleration of the origin of J_{i-1}
    U = None
    F_list, N_list = [], []
    for i, jf in enumerate(frames):
        p = _origin(jf, q[i])
        # origin of J_i, seen from J_{i-1}: a + dw x p + w x (w x p) = a + U p
        a_par = a + ca.mtimes(U, p) if (p is not None and U is not None) else a
        a_i, w_i, dw_i = joint_motion(jf, None if dq is None else dq[i], None if ddq is None else ddq[i],
                                      *(_rot_T(jf, q[i], x) for x in (a_par, w, dw)))
        P = _products(w_i)
        U = _U(dw_i, P)
        c = _const(jf.com)
        Ic = jf.inertia
        F_list.append(jf.mass * (a_i + ca.mtimes(U, c)))
        N_list.append(ca.mtimes(_const(Ic), dw_i) + _gyro(Ic, P))
        w, dw, a = w_i, dw_i, a_i
    return ca.vertcat(*backward_pass(frames, q, F_list, N_list, [_const(jf.com) for jf in frames]))


def backward_pass(frames, q, F_list, N_list, coms) -> list:
    """The RNEA's backward recursion: the joint torques (a list) from each link's inertial force and moment about its
    centre of mass, F_list and N_list, with the centres ``coms`` (constants, or run-time inputs)."""
    n = len(frames)
    tau = [None] * n
    f_next = n_next = None
    for i in range(n - 1, -1, -1):
        jf = frames[i]
        f = F_list[i]
        nn = N_list[i] + ca.cross(coms[i], F_list[i])
        if f_next is not None:
            nxt = frames[i + 1]
            f_par = _rot(nxt, q[i + 1], f_next)
            f = f + f_par
            nn = nn + _rot(nxt, q[i + 1], n_next)
            p = _origin(nxt, q[i + 1])
            if p is not None:
                nn = nn + ca.cross(p, f_par)
        tau[i] = ca.dot(_const(jf.axis), nn if jf.revolute else f)
        f_next, n_next = f, nn
    return tau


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


__all__ = ["Dynamics", "axis_rotation", "cholesky_solve", "christoffel_coriolis", "joint_frames", "rnea"]
