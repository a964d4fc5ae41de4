"""Parametric uncertainty of the plant: per-link mass scale factors and a tip payload.

The rigid-body inverse dynamics is linear in each link's inertial parameters
(mass, first moment m c, inertia about the joint).  Scaling all three of link
i by one factor s_i (the link stays a physical body: the same centre of mass,
its inertia tensor scaled) scales that link's contribution, so

    tau(q, dq, ddq; s, m_p) = sum_i s_i tau_i(q, dq, ddq) + m_p tau_p(q, dq, ddq) + F dq + Fc sign(dq)

with tau_i the inverse dynamics of the chain in which only link i has mass and
tau_p that of a unit point mass at the origin of the last link frame (the
tip).  ``--uncertainty mass=0.2,payload=0.5`` means s_i in [0.8, 1.2],
independently per link, and m_p in [0, 0.5] kg: the same meaning as the
plant-mismatch options of ``simulate`` and ``sweep`` (``scaled_robot`` is the
special case of one common s).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..errors import DesignError
from .chain import build_chain
from .dynamics import cholesky_solve, rnea
from .robot import Robot

__all__ = ["Uncertainty", "UncertainDynamics", "parse_uncertainty"]


@dataclass(frozen=True)
class Uncertainty:
    """Bounds of the parameter errors.

    Attributes
    ----------
    mass : float
        Relative: every link's mass, first and second moments scaled by its own
        factor in [1 - mass, 1 + mass] (0 <= mass < 1).
    payload : float
        A point mass in [0, payload] kg at the tip (the last link frame's origin).
    """

    mass: float = 0.0
    payload: float = 0.0

    def __post_init__(self):
        if not (0.0 <= self.mass < 1.0):
            raise DesignError(f"--uncertainty: mass must be in [0, 1), got {self.mass:g}")
        if not (0.0 <= self.payload < 1e6) or not np.isfinite(self.payload):
            raise DesignError(f"--uncertainty: payload must be a finite mass >= 0 kg, got {self.payload:g}")

    @property
    def none(self) -> bool:
        return self.mass == 0.0 and self.payload == 0.0

    def as_dict(self) -> dict:
        return {"mass": self.mass, "payload": self.payload}

    def __str__(self) -> str:
        if self.none:
            return "none (the model is the plant)"
        parts = []
        if self.mass:
            parts.append(f"link masses +-{100 * self.mass:g}% (independent)")
        if self.payload:
            parts.append(f"payload 0..{self.payload:g} kg at the tip")
        return ", ".join(parts)


def parse_uncertainty(text: str | None) -> Uncertainty:
    """Parse ``mass=0.2,payload=0.5`` (either key may be left out)."""
    from ..validate import keyvals

    vals: dict[str, float] = {}
    # a key named twice is refused, not the last one silently taken (docs/cli.md, input policy)
    for k, v in keyvals(text, "--uncertainty", ("mass", "payload"), "mass=0.2,payload=0.5", err=DesignError).items():
        try:
            vals[k] = float(v)
        except ValueError:
            raise DesignError(f"--uncertainty: {k}={v!r} is not a number") from None
    return Uncertainty(**vals)


def _massless_except(robot: Robot, keep: int | None, tip_unit_mass: bool = False):
    s = robot.spec
    zero = ((0.0, 0.0, 0.0),) * 3
    joints = []
    for i, j in enumerate(s.joints):
        if tip_unit_mass and i == s.n - 1:
            joints.append(dataclasses.replace(j, mass=1.0, com=(0.0, 0.0, 0.0), inertia=zero))
        elif i == keep:
            joints.append(j)
        else:
            joints.append(dataclasses.replace(j, mass=0.0, inertia=zero))
    return build_chain(dataclasses.replace(s, joints=tuple(joints)))


class UncertainDynamics:
    """Symbolic dynamics with the parameters as extra SX symbols ``s`` (n) and ``m_p`` (1).

    Parameters
    ----------
    robot : Robot
        The nominal model (s = 1, m_p = 0 gives exactly its dynamics).
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        n = robot.n
        self.s = ca.SX.sym("s", n)
        self.m_p = ca.SX.sym("m_p")
        self._chains = [_massless_except(robot, i) for i in range(n)]
        self._tip = _massless_except(robot, None, tip_unit_mass=True)

    @property
    def params(self) -> ca.SX:
        return ca.vertcat(self.s, self.m_p)

    def tau_rb(self, q, dq, ddq, gravity: bool = True) -> ca.SX:
        """sum_i s_i tau_i + m_p tau_p (no friction)."""
        out = self.m_p * rnea(self._tip, q, dq, ddq, gravity=gravity)
        for i, ch in enumerate(self._chains):
            out = out + self.s[i] * rnea(ch, q, dq, ddq, gravity=gravity)
        return out

    def M_parts(self, q) -> list:
        """[M_1(q), ..., M_n(q), M_p(q)]: M(q; s, m_p) = sum_i s_i M_i + m_p M_p (each part PSD)."""
        ddq = ca.SX.sym("ddq_aux", self.robot.n)
        return [ca.jacobian(rnea(ch, q, None, ddq, gravity=False), ddq) for ch in (*self._chains, self._tip)]

    def M(self, q) -> ca.SX:
        ddq = ca.SX.sym("ddq_aux", self.robot.n)
        return ca.jacobian(self.tau_rb(q, None, ddq, gravity=False), ddq)

    def h(self, q, dq) -> ca.SX:
        """C(q, dq) dq + G(q) + friction, with the parameters."""
        return self.tau_rb(q, dq, None, gravity=True) + self.robot.dynamics.friction_of(dq)

    def forward(self, q, dq, u) -> ca.SX:
        """ddq = M(q; s, m_p)^-1 (u - h(q, dq; s, m_p)) by the symbolic L D L' solve."""
        return cholesky_solve(self.M(q), u - self.h(q, dq))

    @cached_property
    def f_tau(self) -> ca.Function:
        d = self.robot.dynamics
        tau = self.tau_rb(d.q, d.dq, d.ddq) + d.friction
        return ca.Function("tau_uncertain", [d.q, d.dq, d.ddq, self.s, self.m_p], [tau],
                           ["q", "dq", "ddq", "s", "m_p"], ["tau"])

    def box(self, unc: Uncertainty) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of (s, m_p) for an :class:`Uncertainty`."""
        n = self.robot.n
        lo = np.concatenate([np.full(n, 1.0 - unc.mass), [0.0]])
        hi = np.concatenate([np.full(n, 1.0 + unc.mass), [unc.payload]])
        return lo, hi


def payload_robot(robot: Robot, s, m_p: float, name_suffix: str = "_plant") -> Robot:
    """A concrete plant: link i's mass and inertia scaled by ``s[i]``, a point mass ``m_p`` at the tip.

    The payload is merged into the last link as a rigid body (parallel-axis
    theorem), so the result is an ordinary :class:`Robot` for ``simulate``.
    """
    spec = robot.spec
    s = np.broadcast_to(np.asarray(s, dtype=float), (robot.n,))
    joints = []
    for i, j in enumerate(spec.joints):
        m = j.mass * s[i]
        c = np.asarray(j.com, dtype=float)
        Ic = np.asarray(j.inertia, dtype=float) * s[i]
        if i == robot.n - 1 and m_p > 0:
            mt = m + m_p
            ct = (m * c) / mt  # payload at the frame origin
            # inertia about the new centre: each body's about its own centre plus the parallel-axis terms
            def pa(mass, r):
                r = np.asarray(r, dtype=float)
                return mass * (float(r @ r) * np.eye(3) - np.outer(r, r))
            Ic = Ic + pa(m, c - ct) + pa(m_p, -ct)
            m, c = mt, ct
        joints.append(dataclasses.replace(j, mass=float(m), com=tuple(map(float, c)),
                                          inertia=tuple(tuple(map(float, r)) for r in Ic)))
    return Robot(dataclasses.replace(spec, joints=tuple(joints), name=spec.name + name_suffix))
