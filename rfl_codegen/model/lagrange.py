"""An independent Euler-Lagrange (energy-based) model, used to check RNEA.

It shares nothing with :mod:`.dynamics` but the lowered chain: forward
kinematics by homogeneous transforms, kinetic and potential energy summed
over the links, and the Lagrange equations by automatic differentiation:

    tau = d/dt(dL/d dq) - dL/dq + F dq + Fc sign(dq),   L = T - P.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from .chain import Chain


def _rodrigues(axis: np.ndarray, angle) -> ca.SX:
    K = ca.SX(ca.DM(np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * ca.mtimes(K, K)


def forward_kinematics(chain: Chain, q) -> list[ca.SX]:
    """World 4x4 transforms of every link frame (as SX)."""
    T = ca.SX.eye(4)
    out = []
    for i, j in enumerate(chain.joints):
        if j.revolute:
            Rm = _rodrigues(j.axis, q[i])
            pm = ca.SX.zeros(3, 1)
        else:
            Rm = ca.SX.eye(3)
            pm = q[i] * ca.SX(ca.DM(j.axis))
        Tm = ca.vertcat(ca.horzcat(Rm, pm), ca.horzcat(ca.SX.zeros(1, 3), 1))
        T = ca.mtimes([T, ca.SX(ca.DM(j.pre)), Tm, ca.SX(ca.DM(j.post))])
        out.append(T)
    return out


@dataclass
class LagrangeModel:
    chain: Chain

    def __post_init__(self):
        n = self.chain.n
        self.q = ca.SX.sym("q", n)
        self.dq = ca.SX.sym("dq", n)
        self.ddq = ca.SX.sym("ddq", n)

    @cached_property
    def energies(self) -> tuple[ca.SX, ca.SX]:
        q, dq = self.q, self.dq
        T_kin = 0
        P = 0
        g = ca.DM(self.chain.gravity)
        for j, Tw in zip(self.chain.joints, forward_kinematics(self.chain, q)):
            R, p = Tw[:3, :3], Tw[:3, 3]
            pc = p + ca.mtimes(R, ca.DM(j.com))
            vc = ca.jtimes(pc, q, dq)
            Rdot = ca.jtimes(ca.reshape(R, 9, 1), q, dq)
            Rdot = ca.reshape(Rdot, 3, 3)
            W = ca.mtimes(R.T, Rdot)  # body angular velocity, skew
            wb = ca.vertcat(W[2, 1], W[0, 2], W[1, 0])
            T_kin = T_kin + 0.5 * j.mass * ca.dot(vc, vc) + 0.5 * ca.dot(wb, ca.mtimes(ca.DM(j.inertia), wb))
            P = P - j.mass * ca.dot(g, pc)
        return T_kin, P

    @cached_property
    def f_energy(self) -> ca.Function:
        T, P = self.energies
        return ca.Function("energy", [self.q, self.dq], [T, P], ["q", "dq"], ["T", "P"])

    @cached_property
    def tau(self) -> ca.SX:
        T, P = self.energies
        L = T - P
        dLdqd = ca.gradient(L, self.dq)
        ddt = ca.jtimes(dLdqd, self.q, self.dq) + ca.jtimes(dLdqd, self.dq, self.ddq)
        fr = []
        for i, j in enumerate(self.chain.joints):
            fr.append(j.viscous * self.dq[i] + j.coulomb * ca.sign(self.dq[i]))
        return ddt - ca.gradient(L, self.q) + ca.vertcat(*fr)

    @cached_property
    def f_tau(self) -> ca.Function:
        return ca.Function("tau_el", [self.q, self.dq, self.ddq], [self.tau])

    @cached_property
    def f_M(self) -> ca.Function:
        T, _ = self.energies
        return ca.Function("M_el", [self.q], [ca.hessian(T, self.dq)[0]])

    @cached_property
    def f_G(self) -> ca.Function:
        _, P = self.energies
        return ca.Function("G_el", [self.q], [ca.gradient(P, self.q)])


__all__ = ["LagrangeModel", "forward_kinematics"]
