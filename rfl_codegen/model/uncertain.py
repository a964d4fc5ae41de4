"""Parametric uncertainty of the plant: per-link mass scale factors, a tip payload and extra viscous friction.

The rigid-body inverse dynamics is linear in each link's inertial parameters
(mass, first moment m c, inertia about the joint).  Scaling all three of link
i by one factor s_i (the link stays a physical body: the same centre of mass,
its inertia tensor scaled) scales that link's contribution, so

    tau(q, dq, ddq; s, m_p, c) = sum_i s_i tau_i(q, dq, ddq) + m_p tau_p(q, dq, ddq) + (F + diag c) dq + Fc sign(dq)

with tau_i the inverse dynamics of the chain in which only link i has mass and
tau_p that of a unit point mass at the origin of the last link frame (the
tip).  ``--uncertainty mass=0.2,payload=0.5,viscous=0.05`` means s_i in
[0.8, 1.2], independently per link, m_p in [0, 0.5] kg, and an extra viscous
friction c_j in [0, 0.05] N m s/rad added to each joint j's, independently:
the same meaning as ``simulate --plant`` and ``sweep --uncertainty``
(``scaled_robot`` is the special case of one common s).  Friction is linear in
c, as the inertial terms are in s and m_p, so the certificates treat c as
n more generators of the same affine parameter box.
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
    viscous : float
        An extra viscous friction in [0, viscous] N m s/rad added to each joint's, independently per joint.
    """

    mass: float = 0.0
    payload: float = 0.0
    viscous: float = 0.0

    def __post_init__(self):
        if not (0.0 <= self.mass < 1.0):
            raise DesignError(f"--uncertainty: mass must be in [0, 1), got {self.mass:g}")
        if not (0.0 <= self.payload < 1e6) or not np.isfinite(self.payload):
            raise DesignError(f"--uncertainty: payload must be a finite mass >= 0 kg, got {self.payload:g}")
        if not (0.0 <= self.viscous < 1e6) or not np.isfinite(self.viscous):
            raise DesignError(f"--uncertainty: viscous must be a finite friction >= 0 N m s/rad, got {self.viscous:g}")

    @property
    def none(self) -> bool:
        return self.mass == 0.0 and self.payload == 0.0 and self.viscous == 0.0

    def scaled(self, beta: float) -> Uncertainty:
        """The box shrunk by ``beta`` in every parameter (the uncertainty bisection)."""
        return Uncertainty(beta * self.mass, beta * self.payload, beta * self.viscous)

    def as_dict(self) -> dict:
        return {"mass": self.mass, "payload": self.payload, "viscous": self.viscous}

    def __str__(self) -> str:
        if self.none:
            return "none (the model is the plant)"
        parts = []
        if self.mass:
            parts.append(f"link masses +-{100 * self.mass:g}% (independent)")
        if self.payload:
            parts.append(f"payload 0..{self.payload:g} kg at the tip")
        if self.viscous:
            parts.append(f"extra viscous friction 0..{self.viscous:g} N m s/rad per joint (independent)")
        return ", ".join(parts)


def parse_uncertainty(text: str | None) -> Uncertainty:
    """Parse ``mass=0.2,payload=0.5,viscous=0.05`` (any key may be left out)."""
    from ..validate import keyvals

    vals: dict[str, float] = {}
    # a key named twice is refused, not the last one silently taken (docs/cli.md, input policy)
    for k, v in keyvals(text, "--uncertainty", ("mass", "payload", "viscous"), "mass=0.2,payload=0.5,viscous=0.05",
                       err=DesignError).items():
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
    """Symbolic dynamics with the parameters as extra SX symbols ``s`` (n), ``m_p`` (1) and, with
    ``friction``, ``c`` (n: the extra viscous friction per joint).

    Parameters
    ----------
    robot : Robot
        The nominal model (s = 1, m_p = 0, c = 0 gives exactly its dynamics).
    friction : bool
        Include ``c`` in :attr:`params` (an :class:`Uncertainty` with ``viscous > 0``); without it, c = 0.
    """

    def __init__(self, robot: Robot, friction: bool = False):
        self.robot = robot
        n = robot.n
        self.s = ca.SX.sym("s", n)
        self.m_p = ca.SX.sym("m_p")
        self.friction = bool(friction)
        self.c = ca.SX.sym("c", n) if friction else ca.SX.zeros(n)
        self._chains = [_massless_except(robot, i) for i in range(n)]
        self._tip = _massless_except(robot, None, tip_unit_mass=True)

    @property
    def params(self) -> ca.SX:
        return ca.vertcat(self.s, self.m_p, self.c) if self.friction else ca.vertcat(self.s, self.m_p)

    def tau_rb(self, q, dq, ddq, gravity: bool = True) -> ca.SX:
        """sum_i s_i tau_i + m_p tau_p (no friction)."""
        out = self.m_p * rnea(self._tip, q, dq, ddq, gravity=gravity)
        for i, ch in enumerate(self._chains):
            out = out + self.s[i] * rnea(ch, q, dq, ddq, gravity=gravity)
        return out

    def M_parts(self, q) -> list:
        """[M_1(q), ..., M_n(q), M_p(q)] (and n zero parts for c with ``friction``), one per parameter:
        M(q; s, m_p) = sum_i s_i M_i + m_p M_p (each part PSD; friction does not enter M)."""
        n = self.robot.n
        ddq = ca.SX.sym("ddq_aux", n)
        out = [ca.jacobian(rnea(ch, q, None, ddq, gravity=False), ddq) for ch in (*self._chains, self._tip)]
        return out + ([ca.SX.zeros(n, n)] * n if self.friction else [])

    def M(self, q) -> ca.SX:
        ddq = ca.SX.sym("ddq_aux", self.robot.n)
        return ca.jacobian(self.tau_rb(q, None, ddq, gravity=False), ddq)

    def h(self, q, dq) -> ca.SX:
        """C(q, dq) dq + G(q) + friction (the model's and c dq), with the parameters."""
        return self.tau_rb(q, dq, None, gravity=True) + self.robot.dynamics.friction_of(dq) + self.c * dq

    def forward(self, q, dq, u) -> ca.SX:
        """ddq = M(q; s, m_p)^-1 (u - h(q, dq; s, m_p)) by the symbolic L D L' solve."""
        return cholesky_solve(self.M(q), u - self.h(q, dq))

    @cached_property
    def f_tau(self) -> ca.Function:
        d = self.robot.dynamics
        tau = self.tau_rb(d.q, d.dq, d.ddq) + d.friction + self.c * d.dq
        extra = [self.c] if self.friction else []
        return ca.Function("tau_uncertain", [d.q, d.dq, d.ddq, self.s, self.m_p, *extra], [tau],
                           ["q", "dq", "ddq", "s", "m_p"] + ["c"] * len(extra), ["tau"])

    def box(self, unc: Uncertainty) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of (s, m_p) (and c with ``friction``) for an :class:`Uncertainty`."""
        n = self.robot.n
        if unc.viscous > 0 and not self.friction:
            raise ValueError("UncertainDynamics.box: an uncertainty with viscous > 0 needs friction=True")
        lo = np.concatenate([np.full(n, 1.0 - unc.mass), [0.0]] + ([np.zeros(n)] if self.friction else []))
        hi = np.concatenate([np.full(n, 1.0 + unc.mass), [unc.payload]]
                            + ([np.full(n, unc.viscous)] if self.friction else []))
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
