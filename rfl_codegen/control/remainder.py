"""A numerical estimate of the Taylor remainder bound xi_bar (the paper leaves it symbolic).

xi = [0; -A^-1 eps_f] in (11), so ||xi|| = ||A^-1 eps_f(q, dq, ddq)||.  Over a box
around the operating point we estimate

    xi_bar = max ||A^-1 eps_f||   over |q - q_l| <= r_q, |dq - dq_l| <= r_dq, |ddq - ddq_l| <= r_ddq

by (1) a scrambled Sobol sample of the box (seeded, so reproducible) plus the
box's vertices when there are few enough, evaluated in one vectorised CasADi
call, then (2) bounded local maximisation (L-BFGS-B with the exact CasADi
gradient) from the best samples.  The result is the largest value found: a
lower bound on the true maximum and so an *estimate* of xi_bar, not a
rigorous bound; the output says so.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize
from scipy.stats import qmc

from ..errors import DesignError
from .linearize import Linearization


@dataclass
class Region:
    """Half-widths of the box around O, per joint."""

    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray

    def as_dict(self) -> dict:
        return {"q": self.q, "dq": self.dq, "ddq": self.ddq}


def make_region(n: int, q=0.1, dq=0.5, ddq=2.0) -> Region:
    def vec(x, what):
        a = np.atleast_1d(np.asarray(x, dtype=float))
        if a.size == 1:
            a = np.full(n, float(a[0]))
        if a.size != n or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise DesignError(f"--region: {what} needs 1 or {n} non-negative values, got {a.tolist()}")
        return a

    return Region(vec(q, "q"), vec(dq, "dq"), vec(ddq, "ddq"))


def parse_region(text: str, n: int) -> Region:
    """Parse ``q=0.1,dq=0.5,ddq=2`` (a value may be ``a:b:c`` per joint)."""
    vals = {}
    for part in text.split(","):
        if not part.strip():
            continue
        if "=" not in part:
            raise DesignError(f"--region: expected key=value, got {part!r} (e.g. q=0.1,dq=0.5,ddq=2)")
        k, v = (s.strip() for s in part.split("=", 1))
        if k not in ("q", "dq", "ddq"):
            raise DesignError(f"--region: unknown key {k!r} (use q, dq, ddq)")
        try:
            vals[k] = [float(x) for x in v.split(":")]
        except ValueError:
            raise DesignError(f"--region: {k}={v!r} is not a number list") from None
    return make_region(n, **vals)


@dataclass
class RemainderBound:
    xi_bar: float
    argmax: dict
    region: Region
    samples: int
    starts: int
    rigorous: bool
    method: str

    @property
    def label(self) -> str:
        return "rigorous bound" if self.rigorous else "estimate (largest value found; a lower bound on the true max)"

    def as_dict(self) -> dict:
        return {
            "xi_bar": self.xi_bar,
            "kind": "bound" if self.rigorous else "estimate",
            "label": self.label,
            "argmax": self.argmax,
            "region": self.region.as_dict(),
            "samples": self.samples,
            "local_starts": self.starts,
            "method": self.method,
        }


def remainder_bound(lin: Linearization, region: Region, samples: int = 4096, starts: int = 8,
                    seed: int = 0) -> RemainderBound:
    """Estimate xi_bar = max ||A^-1 eps_f|| over ``region`` (see module docstring)."""
    n = lin.n
    p = lin.point
    lo = np.concatenate([p.q_l - region.q, p.dq_l - region.dq, p.ddq_l - region.ddq])
    hi = np.concatenate([p.q_l + region.q, p.dq_l + region.dq, p.ddq_l + region.ddq])
    z = ca.SX.sym("z", 3 * n)
    eps = lin.remainder(z[:n], z[n : 2 * n], z[2 * n :])
    eta = ca.solve(ca.DM(lin.A), eps) if n > 1 else eps / float(lin.A[0, 0])
    val = ca.dot(eta, eta)
    f = ca.Function("eta2", [z], [val, ca.gradient(val, z)])
    width = hi - lo
    free = width > 0
    m = 1 << max(1, int(np.ceil(np.log2(max(samples, 2)))))
    sob = qmc.Sobol(d=3 * n, scramble=True, seed=seed).random(m)
    pts = lo + sob * width
    if int(free.sum()) <= 12:
        corners = np.array(list(itertools.product([0.0, 1.0], repeat=3 * n)))[: 1 << min(12, 3 * n)]
        pts = np.vstack([pts, lo + corners * width]) if 3 * n <= 12 else pts
    fm = f.map(pts.shape[0])
    vals = np.array(fm(pts.T)[0]).reshape(-1)
    order = np.argsort(vals)[::-1][:starts]
    best, best_z = float(vals[order[0]]), pts[order[0]]

    def neg(x):
        v, g = f(x)
        return -float(v), -np.array(g).reshape(-1)

    bounds = list(zip(lo, hi))
    for k in order:
        res = scipy.optimize.minimize(neg, pts[k], jac=True, method="L-BFGS-B", bounds=bounds,
                                      options={"maxiter": 200})
        if -res.fun > best:
            best, best_z = float(-res.fun), res.x
    argmax = {"q": best_z[:n], "dq": best_z[n : 2 * n], "ddq": best_z[2 * n :]}
    return RemainderBound(
        xi_bar=float(np.sqrt(max(best, 0.0))),
        argmax=argmax,
        region=region,
        samples=int(pts.shape[0]),
        starts=len(order),
        rigorous=False,
        method=f"scrambled Sobol sample (seed {seed}) of the box, plus vertices when 3n <= 12, "
        f"then L-BFGS-B from the {len(order)} best points with exact CasADi gradients",
    )
