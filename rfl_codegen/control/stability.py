"""Stability certificates of the closed loop (11), paper section 4.

Everything the paper states is computed, and where a statement of the paper
does not hold as printed, the valid bound is computed beside it (named
``*_paper`` for the printed formula).  ``docs/stability.md`` gives the
derivations; in short:

* (18)/(19), Theorem 1: valid.  gamma1 = lambda_min(P^-1 Q) is the smallest
  generalized eigenvalue of (Q, P), so x'Qx >= gamma1 x'Px.
* (22): V' < 0 outside the ball of radius mu, but that ball is not invariant;
  trajectories end in the smallest level set of V containing it, of radius
  mu * sqrt(lambda_max(P) / lambda_min(P)) (``mu_ultimate``).
* (23): valid as printed (with P, Q, R of the Riccati equation and gamma1
  computed from that P).
* (29): uses beta2 where the inequality needs beta1: x'W_O x >= beta1 |x|^2.
  The valid contraction is V(t+T) <= (1 - beta1 / lambda_max(P)) V(t).
* (30): drops the overshoot constant; ||x(t)|| can exceed ||x(t0)|| at first
  (it does for every A_K of the form (11) with x(t0) = [e, 0]).  Valid:
  ||x(t)|| <= kappa2 exp(-gamma2 (t - t0)) ||x(t0)||.
* (32): the derivation bounds x by y = x (circular) and replaces y(w) under
  the integral by y(t); the printed radius is not shown to be a bound (no
  counterexample is known either: docs/stability.md).  Valid ultimate
  bounds: xi_bar * integral_0^inf ||e^{A_K s} E|| ds (E = [0; I], computed by
  quadrature) and the closed form kappa2 xi_bar / gamma2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.integrate
import scipy.linalg as sla

from ..errors import DesignError
from .gains import Gains, check_A


def closed_loop_matrix(A, B, D, Kp, Kd) -> np.ndarray:
    """A_K of eq. (11)."""
    n = A.shape[0]
    Ainv = np.linalg.inv(A)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-Ainv @ (B + Kp), -Ainv @ (D + Kd)]])


def open_loop_matrices(A, B, D) -> tuple[np.ndarray, np.ndarray]:
    """A_2 and B_2 of eq. (12)."""
    n = A.shape[0]
    Ainv = np.linalg.inv(A)
    A2 = np.block([[np.zeros((n, n)), np.eye(n)], [-Ainv @ B, -Ainv @ D]])
    B2 = np.vstack([np.zeros((n, n)), Ainv])
    return A2, B2


def ctrb_matrix(A2, B2) -> np.ndarray:
    """Controllability matrix (13)."""
    blocks = [B2]
    for _ in range(A2.shape[0] - 1):
        blocks.append(A2 @ blocks[-1])
    return np.hstack(blocks)


def obsv_matrix(AK, C) -> np.ndarray:
    """Observability matrix (26)."""
    blocks = [C]
    for _ in range(AK.shape[0] - 1):
        blocks.append(blocks[-1] @ AK)
    return np.vstack(blocks)


def finite_gramian(A, Q, T: float) -> np.ndarray:
    """W(T) = int_0^T e^{A s} Q e^{A' s} ds.

    For a Hurwitz A by the Lyapunov form W(T) = W - e^{A T} W e^{A' T}, W the
    infinite-horizon Gramian (A W + W A' = -Q): every factor decays, so long
    windows cannot overflow (Van Loan's block exponential contains e^{-A T},
    which overflows for T |lambda| > 700).  Otherwise by Van Loan's block
    exponential; a window over which the Gramian itself overflows is refused
    with a :class:`DesignError` naming it.
    """
    nx = A.shape[0]
    if is_hurwitz(A):
        W = lyapunov(A.T, Q)
        E = sla.expm(A * T)
        W = W - E @ W @ E.T
    else:
        H = np.block([[A, Q], [np.zeros((nx, nx)), -A.T]])
        with np.errstate(all="ignore"):
            E = sla.expm(H * T)
            W = E[:nx, nx:] @ E[:nx, :nx].T
    if not np.all(np.isfinite(W)):
        raise DesignError(f"the Gramian over T = {T:g} s overflows (A has eigenvalues with real part up to "
                          f"{float(np.max(np.linalg.eigvals(A).real)):.4g}); choose a shorter --T")
    return 0.5 * (W + W.T)


def lyapunov(A, Q) -> np.ndarray:
    """P with A' P + P A = -Q (eq. 15)."""
    P = sla.solve_continuous_lyapunov(A.T, -Q)
    return 0.5 * (P + P.T)


def is_hurwitz(A, margin: float = 0.0) -> bool:
    return bool(np.max(np.linalg.eigvals(A).real) < -margin)


@dataclass
class RiccatiResult:
    """Stabilizing solution of A_K' P + P A_K + P R P = -Q (eq. 20), if it exists."""

    exists: bool
    P: np.ndarray | None
    Q: np.ndarray
    R: np.ndarray
    residual: float
    reason: str


def solve_riccati(AK, Q, R) -> RiccatiResult:
    """Stabilizing solution of (20) through the ordered Schur form of its Hamiltonian.

    H = [[A_K, R], [-Q, -A_K']].  A stabilizing solution (A_K + R P Hurwitz)
    exists iff H has no eigenvalue on the imaginary axis and the stable
    subspace's top block U11 is invertible; then P = U21 U11^-1.
    """
    nx = AK.shape[0]
    H = np.block([[AK, R], [-Q, -AK.T]])
    ev = np.linalg.eigvals(H)
    scale = max(1.0, float(np.max(np.abs(ev))))
    if np.min(np.abs(ev.real)) < 1e-9 * scale:
        return RiccatiResult(False, None, Q, R, math.inf,
                             "the Hamiltonian has eigenvalues on the imaginary axis: no stabilizing solution "
                             "for this Q and R (R too large for this A_K; reduce R or Q)")
    try:
        T, U, sdim = sla.schur(H, output="real", sort="lhp")
    except (np.linalg.LinAlgError, ValueError) as exc:
        # LAPACK's reordering fails when eigenvalues sit too close to the imaginary axis to be sorted
        return RiccatiResult(False, None, Q, R, math.inf,
                             f"no stabilizing solution for this Q and R: the Hamiltonian's stable subspace cannot "
                             f"be separated ({exc})")
    if sdim != nx:
        return RiccatiResult(False, None, Q, R, math.inf, f"stable subspace has dimension {sdim}, not {nx}")
    U11, U21 = U[:nx, :nx], U[nx:, :nx]
    if np.linalg.cond(U11) > 1e12:
        return RiccatiResult(False, None, Q, R, math.inf, "stable subspace is not a graph (U11 singular)")
    P = np.linalg.solve(U11.T, U21.T).T
    P = 0.5 * (P + P.T)
    res = AK.T @ P + P @ AK + P @ R @ P + Q
    residual = float(np.linalg.norm(res) / max(1.0, np.linalg.norm(Q)))
    if np.linalg.eigvalsh(P)[0] <= 0:
        return RiccatiResult(False, P, Q, R, residual, "the stabilizing solution is not positive definite")
    return RiccatiResult(True, P, Q, R, residual, "stabilizing solution found (A_K + R P is Hurwitz)")


def max_riccati_scale(AK, Q, R_shape) -> float:
    """Largest r such that (20) with R = r R_shape has a stabilizing solution (bisection)."""
    lo, hi = 0.0, 1.0
    while solve_riccati(AK, Q, hi * R_shape).exists:
        lo, hi = hi, hi * 4.0
        if hi > 1e12:
            return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if solve_riccati(AK, Q, mid * R_shape).exists:
            lo = mid
        else:
            hi = mid
    return lo


def l1_impulse_norm(AK, E, horizon: float | None = None) -> float:
    """int_0^inf ||e^{A_K s} E||_2 ds by adaptive quadrature (plus an analytic tail bound)."""
    slow = -float(np.max(np.linalg.eigvals(AK).real))
    if slow <= 0:
        return math.inf
    horizon = horizon or 40.0 / slow
    f = lambda s: float(np.linalg.norm(sla.expm(AK * s) @ E, 2))  # noqa: E731
    pts = np.linspace(0.0, horizon, 41)
    total = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        total += scipy.integrate.quad(f, a, b, limit=200, epsabs=1e-13, epsrel=1e-10)[0]
    return total + f(horizon) / slow * 2.0  # the tail decays at least like the slowest mode


def best_window(AK, C, P_obs, slow: float) -> float:
    """The T of (28) maximising the valid decay rate -ln(1 - beta1(T)/lambda_max(P)) / (2T)."""
    lmax = float(np.linalg.eigvalsh(P_obs)[-1])
    best_T, best_g = 1.0 / slow, -math.inf
    for T in np.geomspace(0.1, 30.0, 40) / slow:
        b1 = float(np.linalg.eigvalsh(finite_gramian(AK.T, C.T @ C, T))[0])
        rho = 1.0 - b1 / lmax
        if 0 < rho < 1:
            g = -math.log(rho) / (2.0 * T)
            if g > best_g:
                best_T, best_g = float(T), g
    return best_T


@dataclass
class Certificate:
    """The section-4 quantities for one closed loop.  See the module docstring."""

    n: int
    A_K: np.ndarray
    A_2: np.ndarray
    B_2: np.ndarray
    eig_AK: np.ndarray
    eig_A2: np.ndarray
    ctrb: np.ndarray
    ctrb_rank: int
    obsv: np.ndarray
    obsv_rank: int
    C: np.ndarray
    T: float
    Wc_T: np.ndarray | None
    Wo_T: np.ndarray
    Wc_inf: np.ndarray | None
    Wo_inf: np.ndarray | None
    Q: np.ndarray
    P: np.ndarray
    gamma1: float
    kappa1: float
    riccati: RiccatiResult
    gamma1_riccati: float | None
    beta1: float
    beta2: float
    P_obs: np.ndarray
    alpha_paper: float
    gamma2_paper: float
    rho: float
    gamma2: float
    kappa2: float
    xi_bar: float | None
    mu: float | None
    mu_ultimate: float | None
    mu2_paper: float | None
    mu2: float | None
    mu2_l1: float | None
    notes: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        def f(x):
            return "n/a" if x is None or not np.isfinite(x) else f"{x:.4g}"

        return (f"Certificate(n={self.n}, gamma1={f(self.gamma1)}, riccati={'yes' if self.riccati.exists else 'no'}, "
                f"rho={f(self.rho)}, xi_bar={f(self.xi_bar)}, mu_ultimate={f(self.mu_ultimate)}, "
                f"mu2_l1={f(self.mu2_l1)})")

    # ---- time-domain bounds
    def bound19(self, t, x0_norm):
        """Theorem 1, (19): xi = 0."""
        return self.kappa1 * np.exp(-0.5 * self.gamma1 * np.asarray(t)) * x0_norm

    def bound23(self, t, x0_norm):
        """Theorem 2, (23), with the Riccati P, Q, R; ``nan`` if (20) has no solution."""
        t = np.asarray(t, dtype=float)
        if not self.riccati.exists or self.xi_bar is None:
            return np.full_like(t, np.nan)
        P = self.riccati.P
        lmin, lmax = np.linalg.eigvalsh(P)[[0, -1]]
        g = self.gamma1_riccati
        rmin = np.linalg.eigvalsh(self.riccati.R)[0]
        return math.sqrt(lmax / lmin) * np.exp(-0.5 * g * t) * x0_norm + math.sqrt(
            1.0 / (g * lmin * rmin)
        ) * self.xi_bar

    def bound30(self, t, x0_norm):
        """The valid form of (30): kappa2 exp(-gamma2 t) ||x0|| (xi = 0)."""
        return self.kappa2 * np.exp(-self.gamma2 * np.asarray(t)) * x0_norm

    def bound30_paper(self, t, x0_norm):
        """(30) as printed: exp(-gamma2 t) ||x0||; not a valid bound (see docs)."""
        return np.exp(-self.gamma2_paper * np.asarray(t)) * x0_norm

    def as_dict(self) -> dict:
        r = self.riccati
        return {
            "n": self.n,
            "A_K": self.A_K,
            "A_2": self.A_2,
            "B_2": self.B_2,
            "eig_AK": {"re": self.eig_AK.real, "im": self.eig_AK.imag},
            "eig_A2": {"re": self.eig_A2.real, "im": self.eig_A2.imag},
            "ctrb_rank": self.ctrb_rank,
            "obsv_rank": self.obsv_rank,
            "T": self.T,
            "gramians": {
                "Wc_T_eig": None if self.Wc_T is None else np.linalg.eigvalsh(self.Wc_T),
                "Wo_T_eig": np.linalg.eigvalsh(self.Wo_T),
                "Wc_inf": self.Wc_inf,
                "Wo_inf": self.Wo_inf,
            },
            "lyapunov": {"Q": self.Q, "P": self.P, "gamma1": self.gamma1, "kappa1": self.kappa1,
                         "decay_rate": 0.5 * self.gamma1},
            "riccati": {
                "exists": r.exists,
                "reason": r.reason,
                "Q": r.Q,
                "R": r.R,
                "P": r.P,
                "residual": r.residual,
                "gamma1": self.gamma1_riccati,
            },
            "observability": {
                "beta1": self.beta1,
                "beta2": self.beta2,
                "alpha_paper": self.alpha_paper,
                "gamma2_paper": self.gamma2_paper,
                "rho": self.rho,
                "gamma2": self.gamma2,
                "kappa2": self.kappa2,
            },
            "bounds": {
                "xi_bar": self.xi_bar,
                "mu": self.mu,
                "mu_ultimate": self.mu_ultimate,
                "mu2_paper": self.mu2_paper,
                "mu2": self.mu2,
                "mu2_l1": self.mu2_l1,
            },
            "notes": list(self.notes),
        }


def certify(
    gains: Gains | None = None,
    *,
    A=None,
    B=None,
    D=None,
    Kp=None,
    Kd=None,
    Q=None,
    R=None,
    Q_riccati=None,
    T: float | None = None,
    C=None,
    xi_bar: float | None = None,
) -> Certificate:
    """Compute the section-4 certificate of the closed loop (11).

    Parameters
    ----------
    gains : Gains, optional
        Designed gains (A, B, D come from ``gains.lin``).  Or pass A, B, D,
        Kp, Kd directly.
    Q : array, optional
        Lyapunov weight of (15); identity by default.
    R, Q_riccati : array, optional
        Weights of the Riccati equation (20).  By default Q = I and
        R = r I with r half the largest value for which (20) has a
        stabilizing solution (found by bisection).
    T : float, optional
        Gramian window of (28); by default the slowest time constant of A_K.
    C : array, optional
        Output matrix of (24); the identity, as in the paper, by default.
    xi_bar : float, optional
        Bound on ||xi|| = ||A^-1 eps_f|| (see :func:`~rfl_codegen.control.remainder.remainder_bound`).
    """
    if gains is not None:
        A, B, D, Kp, Kd = gains.lin.A, gains.lin.B, gains.lin.D, gains.Kp, gains.Kd
    if any(x is None for x in (A, B, D, Kp, Kd)):
        raise DesignError("certify needs gains, or A, B, D, Kp and Kd")
    A, B, D, Kp, Kd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (A, B, D, Kp, Kd))
    check_A(A)
    n = A.shape[0]
    nx = 2 * n
    notes: list[str] = []
    AK = closed_loop_matrix(A, B, D, Kp, Kd)
    A2, B2 = open_loop_matrices(A, B, D)
    eig_AK, eig_A2 = np.linalg.eigvals(AK), np.linalg.eigvals(A2)
    if not is_hurwitz(AK):
        raise DesignError(
            f"the closed loop A_K is not Hurwitz (max Re eigenvalue {np.max(eig_AK.real):.4g}); no certificate"
        )
    C = np.eye(nx) if C is None else np.atleast_2d(np.asarray(C, dtype=float))
    Q = np.eye(nx) if Q is None else np.asarray(Q, dtype=float)
    if np.linalg.eigvalsh(0.5 * (Q + Q.T))[0] <= 0:
        raise DesignError("Q must be symmetric positive definite")
    Cm = ctrb_matrix(A2, B2)
    Om = obsv_matrix(AK, C)
    ctrb_rank = int(np.linalg.matrix_rank(Cm))
    obsv_rank = int(np.linalg.matrix_rank(Om))
    slow = -float(np.max(eig_AK.real))
    Wo_inf = lyapunov(AK, C.T @ C)
    if T is None:
        T = best_window(AK, C, Wo_inf, slow)
        notes.append(f"T = {T:.4g} s: the Gramian window that maximises the valid gamma2 on a grid")
    T = float(T)
    if not T > 0:
        raise DesignError("T must be > 0")

    try:
        Wc_T = finite_gramian(A2, B2 @ B2.T, T)
    except DesignError as exc:  # A_2 may be unstable: its Gramian genuinely grows like e^{2 Re(lambda) T}
        Wc_T = None
        notes.append(f"controllability Gramian (14) not reported: {exc}")
    Wo_T = finite_gramian(AK.T, C.T @ C, T)
    Wc_inf = lyapunov(A2.T, B2 @ B2.T) if is_hurwitz(A2) else None
    if Wc_inf is None:
        notes.append("A_2 is not Hurwitz: the infinite-horizon controllability Gramian does not exist (Remark 5)")

    # Theorem 1
    P = lyapunov(AK, Q)
    gamma1 = float(np.min(sla.eigh(Q, P, eigvals_only=True)))
    lp = np.linalg.eigvalsh(P)
    kappa1 = math.sqrt(lp[-1] / lp[0])

    # Theorem 2: Riccati (20)
    Qr = np.eye(nx) if Q_riccati is None else np.asarray(Q_riccati, dtype=float)
    if R is None:
        rmax = max_riccati_scale(AK, Qr, np.eye(nx))
        R = 0.5 * rmax * np.eye(nx)
        notes.append(f"R = {0.5 * rmax:.4g} I: half the largest r for which (20) has a stabilizing solution")
    R = np.asarray(R, dtype=float)
    ric = solve_riccati(AK, Qr, R)
    gamma1_ric = float(np.min(sla.eigh(Qr, ric.P, eigvals_only=True))) if ric.exists else None

    # Theorems 3 and 4: observability
    wo = np.linalg.eigvalsh(Wo_T)
    beta1, beta2 = float(wo[0]), float(wo[-1])
    P_obs = Wo_inf  # Lyapunov solution with Q = C'C (Remark 5)
    po = np.linalg.eigvalsh(P_obs)
    arg = (po[-1] - beta2) / po[0]
    alpha_paper = math.sqrt(arg) if arg >= 0 else math.nan
    gamma2_paper = -math.log(alpha_paper) / T if 0 < alpha_paper < 1 else math.nan
    rho = 1.0 - beta1 / po[-1]
    if 0 < rho < 1 and math.isfinite(rho):
        gamma2 = -math.log(rho) / (2.0 * T)
        kappa2 = math.sqrt(po[-1] / (po[0] * rho))
    else:
        # rho >= 1: no contraction over this window; rho <= 0: beta1 > lambda_max(P) cannot hold in exact
        # arithmetic (W_O(T) <= W_O(inf) = P), so the Gramian was not resolved. Neither gives a rate.
        gamma2 = kappa2 = math.nan
        notes.append(f"observability rate (30) not available for T = {T:g} s (rho = {rho:.4g}): choose another --T")

    mu = mu_ult = mu2_paper = mu2 = mu2_l1 = None
    if xi_bar is not None:
        xi_bar = float(xi_bar)
        E = np.vstack([np.zeros((n, n)), np.eye(n)])
        mu2 = kappa2 * xi_bar / gamma2 if math.isfinite(gamma2) else None
        mu2_l1 = xi_bar * l1_impulse_norm(AK, E)
        if ric.exists:
            qmin = np.linalg.eigvalsh(Qr)[0]
            rmin = np.linalg.eigvalsh(R)[0]
            mu = math.sqrt(1.0 / (qmin * rmin)) * xi_bar
            lr = np.linalg.eigvalsh(ric.P)
            mu_ult = mu * math.sqrt(lr[-1] / lr[0])
            mu2_paper = (math.sqrt(beta2 * T) / beta1 * math.sqrt(1.0 / (qmin * rmin)) + beta2 * math.sqrt(T) / beta1) * xi_bar
    return Certificate(
        n=n, A_K=AK, A_2=A2, B_2=B2, eig_AK=eig_AK, eig_A2=eig_A2, ctrb=Cm, ctrb_rank=ctrb_rank,
        obsv=Om, obsv_rank=obsv_rank, C=C, T=T, Wc_T=Wc_T, Wo_T=Wo_T, Wc_inf=Wc_inf, Wo_inf=Wo_inf,
        Q=Q, P=P, gamma1=gamma1, kappa1=kappa1, riccati=ric, gamma1_riccati=gamma1_ric,
        beta1=beta1, beta2=beta2, P_obs=P_obs, alpha_paper=alpha_paper, gamma2_paper=gamma2_paper,
        rho=rho, gamma2=gamma2, kappa2=kappa2, xi_bar=xi_bar, mu=mu, mu_ultimate=mu_ult,
        mu2_paper=mu2_paper, mu2=mu2, mu2_l1=mu2_l1, notes=notes,
    )
