"""PD gains from a desired closed-loop behaviour (section 3).

From (10), Kp = A Lambda2 - B and Kd = A Lambda1 - D, so that the closed loop
(9) with eta = 0 is e'' + Lambda1 e' + Lambda2 e = 0.  For n = 1 the gains come
from Ackermann's formula on (A2, B2) of (12), as in the paper, and the tests
check that both routes agree.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import DesignError, LinearizationError
from .linearize import Linearization

MAX_CONDITION_A = 1e8


class GainWarning(UserWarning):
    """Kp or Kd is not positive definite (allowed, but worth a look)."""


@dataclass
class Gains:
    """Kp, Kd (n x n) of eq. (8) designed on ``lin`` for Lambda1, Lambda2."""

    lin: Linearization
    lambda1: np.ndarray
    lambda2: np.ndarray
    Kp: np.ndarray
    Kd: np.ndarray
    method: str
    warnings: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        L = self.lin
        diag = (np.diag(self.lambda1) if self.lambda1 is not None else None)
        lam = "" if diag is None else ", lambda1=[" + ", ".join(f"{x:.4g}" for x in diag) + "]"
        return (f"Gains({L.robot.name!r}, model={L.model!r}, method={self.method!r}{lam}, "
                f"Kp_diag=[{', '.join(f'{x:.4g}' for x in np.diag(self.Kp))}]"
                + (f", warnings={len(self.warnings)}" if self.warnings else "") + ")")

    @property
    def n(self) -> int:
        return self.lin.n

    def as_dict(self) -> dict:
        """The ``gains --json`` payload (docs/cli.md)."""
        return {
            "robot": self.lin.robot.name,
            "model": self.lin.model,
            "method": self.method,
            "lambda1": self.lambda1,
            "lambda2": self.lambda2,
            "Kp": self.Kp,
            "Kd": self.Kd,
            "warnings": list(self.warnings),
        }


def lambdas_from_omega(omega) -> tuple[np.ndarray, np.ndarray]:
    """The paper's perfect-square choice: Lambda1 = 2 w, Lambda2 = w^2 (per joint).

    Parameters
    ----------
    omega : float or array_like
        Natural frequency per joint, rad/s.

    Returns
    -------
    (ndarray, ndarray)
        Lambda1 and Lambda2 as diagonal matrices.
    """
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    return np.diag(2.0 * w), np.diag(w * w)


def _as_matrix(x, n: int, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.ndim == 1:
        if a.size == 1 and n > 1:
            a = np.full(n, float(a[0]))
        if a.size != n:
            raise DesignError(f"{what}: needs {n} diagonal values, got {a.size}")
        a = np.diag(a)
    if a.shape != (n, n):
        raise DesignError(f"{what}: must be a scalar, {n} values or an {n}x{n} matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DesignError(f"{what}: has a non-finite value")
    sym = 0.5 * (a + a.T)
    ev = np.linalg.eigvalsh(sym)
    if ev[0] <= 0:
        raise DesignError(f"{what}: must be positive definite (eigenvalues of its symmetric part: {ev.round(6).tolist()})")
    return a


def check_A(A: np.ndarray) -> float:
    """Refuse a singular or badly conditioned inertia matrix A; return cond(A)."""
    cond = float(np.linalg.cond(A))
    if not np.isfinite(cond) or cond > MAX_CONDITION_A:
        raise LinearizationError(
            f"A = M(q_l) is singular or badly conditioned (cond = {cond:.3g} > {MAX_CONDITION_A:.0e}); "
            "check the spec's masses and inertias or choose another operating point"
        )
    return cond


def ackermann(A2: np.ndarray, B2: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Ackermann's formula K = [0 ... 0 1] C^-1 phi(A2) for a single input.

    ``poly`` holds the monic characteristic polynomial's coefficients,
    highest power first.
    """
    nx = A2.shape[0]
    # the controllability matrix [B2, A2 B2, ...] (python-control's ctrb; not imported: it is an optional extra
    # and imports matplotlib, and generate for n = 1 comes here)
    ctrb = np.hstack([np.linalg.matrix_power(A2, k) @ B2 for k in range(nx)])
    phi = np.zeros_like(A2)
    for c in poly:
        phi = phi @ A2 + c * np.eye(nx)
    last = np.zeros((1, nx))
    last[0, -1] = 1.0
    return last @ np.linalg.solve(ctrb, phi)


def design_gains(lin: Linearization, lambda1=None, lambda2=None, *, omega=None) -> Gains:
    """Kp = A Lambda2 - B, Kd = A Lambda1 - D (section 3, from eq. 10).

    Parameters
    ----------
    lin : Linearization
        The model the gains compensate (its B and D are zero for models 3/4).
    lambda1, lambda2 : float, array_like or matrix
        Desired closed-loop matrices (scalars or diagonals are expanded).
    omega : float or array_like, optional
        Per-joint natural frequency instead: Lambda1 = 2 w, Lambda2 = w^2.

    Returns
    -------
    Gains
        ``method`` is ``"ackermann"`` for n = 1 (on (A2, B2) of (12)), else ``"closed-form"``.

    Raises
    ------
    DesignError
        Lambdas that are not positive definite or of the wrong size, or both omega and Lambdas.
    LinearizationError
        A singular or badly conditioned A.

    Warns
    -----
    GainWarning
        When Kp or Kd is not positive definite.
    """
    n = lin.n
    if omega is not None:
        if lambda1 is not None or lambda2 is not None:
            raise DesignError("give either --omega or --lambda1/--lambda2, not both")
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        if w.size == 1:
            w = np.full(n, float(w[0]))
        if w.size != n or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise DesignError(f"omega: needs {n} positive finite values, got {w.tolist()}")
        lambda1, lambda2 = lambdas_from_omega(w)
    if lambda1 is None or lambda2 is None:
        raise DesignError("need both lambda1 and lambda2 (or omega)")
    L1 = _as_matrix(lambda1, n, "lambda1")
    L2 = _as_matrix(lambda2, n, "lambda2")
    check_A(lin.A)
    if n == 1:
        a, b, d = lin.A[0, 0], lin.B[0, 0], lin.D[0, 0]
        A2 = np.array([[0.0, 1.0], [-b / a, -d / a]])
        B2 = np.array([[0.0], [1.0 / a]])
        K = ackermann(A2, B2, np.array([1.0, L1[0, 0], L2[0, 0]]))
        Kp, Kd = K[:, :1], K[:, 1:]
        method = "ackermann"
    else:
        Kp = lin.A @ L2 - lin.B
        Kd = lin.A @ L1 - lin.D
        method = "closed-form"
    notes = []
    for name, K in (("Kp", Kp), ("Kd", Kd)):
        ev = np.linalg.eigvalsh(0.5 * (K + K.T))
        if ev[0] <= 0:
            msg = f"{name} is not positive definite (min eigenvalue of its symmetric part {ev[0]:.4g})"
            notes.append(msg)
            warnings.warn(msg, GainWarning, stacklevel=2)
    return Gains(lin, L1, L2, Kp, Kd, method, notes)


__all__ = ["MAX_CONDITION_A", "GainWarning", "Gains", "ackermann", "check_A", "design_gains", "lambdas_from_omega"]
