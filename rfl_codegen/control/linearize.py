"""Taylor linearization of the robot dynamics at an operating point (section 2).

The models of the paper, selectable by name:

============================  =====  =========================================
name                          eq.    model
============================  =====  =========================================
``double-integrator``         (3)    A ddq_r = u
``gravity``                   (4)    A ddq_r + B q_r = u,   B = dG/dq
``full-derivative``           (5)    A ddq_r + D dq_r + B q_r = u
``taylor``                    (6)    A ddq_r + D dq_r + B q_r + B0 = u + eps_f
``inverse-dynamics``          --     complete first-order expansion of tau
============================  =====  =========================================

with A = M(q_l), B = d(C dq + G)/dq|_O, D = d(C dq + F dq)/d dq|_O and
B0 = [G + (C + F) dq]|_O.  The paper's (5)/(6) leave out the terms in
M(q) ddq_l; ``inverse-dynamics`` keeps them: B = d tau/dq|_O (which adds
d(M(q) ddq_l)/dq) and B0 = tau(O) (which adds M(q_l) ddq_l).  The two coincide
when ddq_l = 0.  Coulomb friction, where the spec has it, enters B0 as
Fc sign(dq_l); its derivative is zero almost everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from ..errors import DesignError, LinearizationError
from ..model.robot import Robot

MODELS = ("double-integrator", "gravity", "full-derivative", "taylor", "inverse-dynamics")
MODEL_EQUATION = {
    "double-integrator": "(3)",
    "gravity": "(4)",
    "full-derivative": "(5)",
    "taylor": "(6)",
    "inverse-dynamics": "complete expansion of tau",
}


@dataclass(frozen=True)
class OperatingPoint:
    """O(u_l, q_l, dq_l, ddq_l); u_l = tau(O) is derived, not given."""

    q_l: np.ndarray
    dq_l: np.ndarray
    ddq_l: np.ndarray
    name: str | None = None

    def __repr__(self) -> str:
        moving = "" if not (np.any(self.dq_l) or np.any(self.ddq_l)) else ", moving"
        return f"OperatingPoint({_at_text(self)}{moving})"


def _at_text(p: OperatingPoint) -> str:
    return repr(p.name) if p.name else "[" + ", ".join(f"{x:.4g}" for x in p.q_l) + "]"


@dataclass
class Linearization:
    """The linear model A ddq_r + D dq_r + B q_r + B0 = u + eps_f at an operating point.

    Attributes follow the paper's names: ``A``, ``B``, ``D`` (n x n), ``B0`` (n),
    ``point`` the operating point, ``model`` the model name.  ``u_l`` is the
    nominal torque tau(O).
    """

    robot: Robot
    point: OperatingPoint
    model: str
    A: np.ndarray
    B: np.ndarray
    D: np.ndarray
    B0: np.ndarray
    u_l: np.ndarray

    def __repr__(self) -> str:
        return (f"Linearization({self.robot.name!r}, model={self.model!r}, at={_at_text(self.point)}, "
                f"cond_A={float(np.linalg.cond(self.A)):.3g})")

    @property
    def n(self) -> int:
        return self.robot.n

    @cached_property
    def remainder(self) -> ca.Function:
        """eps_f(q, dq, ddq) = A ddq_r + D dq_r + B q_r + B0 - tau(q, dq, ddq), a CasADi Function."""
        dyn = self.robot.dynamics
        q, dq, ddq = dyn.q, dyn.dq, dyn.ddq
        p = self.point
        lin = (
            ca.mtimes(ca.DM(self.A), ddq - p.ddq_l)
            + ca.mtimes(ca.DM(self.D), dq - p.dq_l)
            + ca.mtimes(ca.DM(self.B), q - p.q_l)
            + ca.DM(self.B0)
        )
        return ca.Function("eps_f", [q, dq, ddq], [lin - dyn.tau], ["q", "dq", "ddq"], ["eps_f"])

    def predict(self, q, dq, ddq) -> np.ndarray:
        """Torque predicted by the linear model at a state."""
        p = self.point
        return self.A @ (np.asarray(ddq) - p.ddq_l) + self.D @ (np.asarray(dq) - p.dq_l) + self.B @ (
            np.asarray(q) - p.q_l
        ) + self.B0

    def as_dict(self) -> dict:
        """The ``linearize --json`` payload (docs/cli.md)."""
        return {
            "robot": self.robot.name,
            "model": self.model,
            "equation": MODEL_EQUATION[self.model],
            "operating_point": {
                "name": self.point.name,
                "q_l": self.point.q_l,
                "dq_l": self.point.dq_l,
                "ddq_l": self.point.ddq_l,
                "u_l": self.u_l,
            },
            "A": self.A,
            "B": self.B,
            "D": self.D,
            "B0": self.B0,
            "condition_A": float(np.linalg.cond(self.A)),
        }


def operating_point(robot: Robot, q_l, dq_l=None, ddq_l=None) -> OperatingPoint:
    """Build and check an operating point.

    Parameters
    ----------
    robot : Robot
    q_l : str or array_like
        A configuration name of the spec or n joint positions.
    dq_l, ddq_l : array_like, optional
        Velocity and acceleration (default zero).

    Returns
    -------
    OperatingPoint

    Raises
    ------
    DesignError
        Wrong sizes, non-finite values or an unknown configuration name.
    """
    name = q_l if isinstance(q_l, str) else None
    try:
        q = robot.configuration(q_l)
        dq = np.zeros(robot.n) if dq_l is None else robot._vec(dq_l, "dq_l")
        ddq = np.zeros(robot.n) if ddq_l is None else robot._vec(ddq_l, "ddq_l")
    except ValueError as exc:
        raise DesignError(f"operating point: {exc}") from None
    for what, v in (("q_l", q), ("dq_l", dq), ("ddq_l", ddq)):
        if not np.all(np.isfinite(v)):
            raise DesignError(f"operating point: {what} has a non-finite value")
    return OperatingPoint(q, dq, ddq, name)


def linearize(robot: Robot, q_l, dq_l=None, ddq_l=None, model: str = "taylor") -> Linearization:
    """Linearize ``robot`` at O(q_l, dq_l, ddq_l), eq. (6) by default.

    Parameters
    ----------
    robot : Robot
    q_l : str or array_like
        Operating-point position: the name of a spec configuration or n values.
    dq_l, ddq_l : array_like, optional
        Nominal velocity and acceleration (zero by default, as in the paper).
    model : str
        One of ``MODELS``.

    Returns
    -------
    Linearization
    """
    if model not in MODELS:
        raise DesignError(f"--model: unknown model {model!r} (use one of: {', '.join(MODELS)})")
    point = operating_point(robot, q_l, dq_l, ddq_l)
    f = robot.dynamics.f_linearization
    M, dG, dh, dk, b0, dtq, dtdq, tau = (np.array(x) for x in f(point.q_l, point.dq_l, point.ddq_l))
    n = robot.n
    Z = np.zeros((n, n))
    A = M
    if not np.all(np.isfinite(A)):
        raise LinearizationError("M(q_l) is not finite at the operating point")
    if model == "double-integrator":
        B, D, B0 = Z, Z, np.zeros(n)
    elif model == "gravity":
        B, D, B0 = dG, Z, np.zeros(n)
    elif model == "full-derivative":
        B, D, B0 = dh, dk, np.zeros(n)
    elif model == "taylor":
        B, D, B0 = dh, dk, b0.reshape(-1)
    else:
        B, D, B0 = dtq, dtdq, tau.reshape(-1)
    A, B, D = (chop(x) for x in (A, B, D))
    return Linearization(robot, point, model, A, B, D, chop(np.asarray(B0).reshape(-1)), tau.reshape(-1))


CHOP_RTOL = 1e-13


def chop(x: np.ndarray, rtol: float = CHOP_RTOL) -> np.ndarray:
    """Set entries below ``rtol`` times the largest magnitude to exact zeros.

    At an operating point such as q = pi, sin(pi) = 1.2e-16 leaves rounding
    noise where the model has exact zeros (1e-17 against entries of 1e2).
    Left in, the emitted law would multiply by it; chopped, the structural
    zeros fold away.  A physical coupling 1e13 times smaller than the largest
    entry is below double-precision resolution of that entry anyway.
    """
    x = np.array(x, dtype=float)
    scale = float(np.max(np.abs(x))) if x.size else 0.0
    x[np.abs(x) <= rtol * scale] = 0.0
    return x


__all__ = ["CHOP_RTOL", "MODELS", "MODEL_EQUATION", "Linearization", "OperatingPoint", "chop", "linearize",
           "operating_point"]
