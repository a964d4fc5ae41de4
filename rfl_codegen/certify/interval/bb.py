"""Branch and bound on the interval enclosures of :mod:`.interval`: rigorous bounds on max |g_k| over a box.

:func:`bound_max_abs` bisects a box, enclosing ``g = W f`` on each part with
:class:`~.interval.CentredForm`, and returns rigorous upper bounds on ``max |g_k|`` (and on
``max ||g||_2``) beside rigorous lower bounds from points actually evaluated (see
:mod:`.interval` for what the bounds hold for).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.optimize
from scipy.stats import qmc

from . import ops as iv
from .function import CentredForm

__all__ = ["MaxAbsBound", "bound_max_abs"]


# ---------------------------------------------------------------- branch and bound


@dataclass(frozen=True, eq=False)
class MaxAbsBound:
    """Result of :func:`bound_max_abs`: rigorous upper bounds beside rigorous sampled lower bounds.

    Attributes
    ----------
    upper : ndarray, shape (p,)
        ``upper[k] >= max over the box of |g_k|`` (``inf`` if not certified).
    lower : ndarray, shape (p,)
        ``lower[k] <= |g_k(argmax[k])| <= max |g_k|``, from evaluated points.
    argmax : ndarray, shape (p, n_in)
        Where ``lower`` was found.
    norm_upper, norm_lower : float or None
        The same for ``||g||_2`` when asked for (``norm=True``).
    norm_argmax : ndarray or None
    boxes : int
        Boxes evaluated (the root, and two per bisection).
    active : int
        Boxes left undivided when it stopped.
    converged : bool
        Every bound met ``upper <= (1 + rtol) lower + atol``.
    stopped_by : str
        ``"tolerance"``, ``"max_boxes"``, ``"max_seconds"``, or ``"point boxes"`` (only
        zero-width boxes are left above the tolerance: rounding limits it).
    certified : bool
        Every upper bound is finite (no possible domain error in the box).
    reason : str
        Why it is not certified, or ``""``.
    seconds : float
    rtol, atol : float
    method : str
    """

    upper: np.ndarray
    lower: np.ndarray
    argmax: np.ndarray
    norm_upper: float | None
    norm_lower: float | None
    norm_argmax: np.ndarray | None
    boxes: int
    active: int
    converged: bool
    stopped_by: str
    certified: bool
    reason: str
    seconds: float
    rtol: float
    atol: float
    method: str = field(repr=False)

    @property
    def gap(self) -> np.ndarray:
        """``upper - lower`` per component."""
        return self.upper - self.lower

    @property
    def ratio(self) -> np.ndarray:
        """``upper / lower`` per component (inf where lower is 0 and upper is not)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r = self.upper / self.lower
        return np.where((self.upper == 0) & (self.lower == 0), 1.0, r)

    def as_dict(self) -> dict:
        def fl(x):
            return [float(v) for v in np.asarray(x).reshape(-1)]

        d = {
            "upper": fl(self.upper), "lower": fl(self.lower), "gap": fl(self.gap), "ratio": fl(self.ratio),
            "argmax": [fl(a) for a in self.argmax],
            "boxes": self.boxes, "active_boxes": self.active, "converged": self.converged,
            "stopped_by": self.stopped_by, "certified": self.certified, "reason": self.reason,
            "seconds": self.seconds, "rtol": self.rtol, "atol": self.atol, "method": self.method,
        }
        if self.norm_upper is not None:
            d["norm"] = {"upper": float(self.norm_upper), "lower": float(self.norm_lower),
                         "argmax": fl(self.norm_argmax)}
        return d

    def __repr__(self) -> str:
        up = np.array2string(np.asarray(self.upper), precision=4)
        lo = np.array2string(np.asarray(self.lower), precision=4)
        nm = f", norm {self.norm_upper:.4g} (>= {self.norm_lower:.4g})" if self.norm_upper is not None else ""
        state = "converged" if self.converged else f"stopped by {self.stopped_by}"
        cert = "" if self.certified else ", NOT certified"
        return (f"MaxAbsBound(upper {up}, lower {lo}{nm}; {self.boxes} boxes, {state}, "
                f"{self.seconds:.2f} s{cert})")


def _stack_box(lo, hi, n_in):
    def flat(v):
        if isinstance(v, (list, tuple)):
            return np.concatenate([np.atleast_1d(np.asarray(x, dtype=float)).reshape(-1, order="F") for x in v])
        return np.atleast_1d(np.asarray(v, dtype=float)).reshape(-1, order="F")

    lo, hi = flat(lo), flat(hi)
    if lo.shape != (n_in,) or hi.shape != (n_in,):
        raise ValueError(f"box: expected {n_in} lower and upper values, got {lo.size} and {hi.size}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("box: bounds must be finite")
    if np.any(lo > hi):
        raise ValueError(f"box: lo > hi at index {int(np.argmax(lo > hi))}")
    return lo, hi


def _mig(lo, hi):
    """Smallest |x| over enclosures (0 where they contain 0, NaN -> 0)."""
    m = np.where(lo > 0, lo, np.where(hi < 0, -hi, 0.0))
    return np.where(np.isnan(m), 0.0, m)


def _mag(lo, hi):
    """Largest |x| over enclosures (NaN -> inf)."""
    m = np.maximum(-lo, hi)
    return np.where(np.isnan(m), np.inf, m)


def _norm_up(mag):
    """Upper bound on sqrt(sum mag_i^2) over axis 0, rounded outward."""
    with np.errstate(all="ignore"):
        s = np.zeros(mag.shape[1:])
        for row in mag:
            s = iv.up(s + iv.up(row * row))
        return iv.up(np.sqrt(s))


def _norm_down(mig):
    with np.errstate(all="ignore"):
        s = np.zeros(mig.shape[1:])
        for row in mig:
            s = np.maximum(iv.down(s + np.maximum(iv.down(row * row), 0.0)), 0.0)
        return np.maximum(iv.down(np.sqrt(s)), 0.0)


def bound_max_abs(f, lo, hi, *, weights=None, norm: bool = False, rtol: float = 0.05, atol: float = 0.0,
                  max_boxes: int = 200_000, max_seconds: float = 30.0, batch: int = 256, samples: int = 1024,
                  vertices: bool | None = None, local_search: bool = True, starts: int = 2,
                  seed: int = 0) -> MaxAbsBound:
    """Rigorous upper bounds on ``max |g_k(z)|`` (and ``max ||g(z)||_2``) over a box, ``g = W f``.

    Parameters
    ----------
    f : casadi.Function or CentredForm
        SX Function; its inputs stacked (each dense, column-major) are ``z``,
        its outputs stacked and densified are ``f``.  A prepared
        :class:`CentredForm` is reused as is (``weights`` must then be None).
    lo, hi : array_like
        The box, ``n_in`` values each (or one array per input of ``f``).
    weights : array_like, optional
        A (p, n_out) matrix ``W`` applied exactly (its doubles as given), e.g.
        a computed ``A^-1`` for ``eta = A^-1 eps_f``.
    norm : bool
        Also bound the Euclidean norm of ``g``.
    rtol, atol : float
        Stop when every bound satisfies ``upper <= (1 + rtol) * lower + atol``.
    max_boxes, max_seconds : int, float
        Budgets.  When one stops the search, the upper bounds are still valid
        (the maximum over the boxes not yet divided), only looser.
    batch : int
        Boxes bisected per vectorised pass.
    samples : int
        Scrambled Sobol points (rounded up to a power of two) for the lower bound.
    vertices : bool, optional
        Also evaluate the box's vertices (default: when there are <= 4096).
    local_search : bool
        L-BFGS-B maximisation of each ``g_k^2`` (and ``||g||^2``) from the best
        ``starts`` points, with CasADi gradients; the results are then
        enclosed, so the lower bound stays rigorous.
    seed : int
        Sobol scrambling seed.

    Returns
    -------
    MaxAbsBound

    Notes
    -----
    Each box is enclosed by :class:`CentredForm`.  The search keeps a list of
    boxes and, per target (component ``k`` or the norm), bisects those whose
    bound exceeds ``(1 + rtol) * lower + atol``, the worst first, ``batch`` at
    a time.  A box is split at its midpoint along the dimension ``j``
    maximising ``width_j * |J_kj(X)|`` (its share of the mean-value excess),
    ``J`` the interval Jacobian row of the target that selected it (for the
    norm, ``sum_i |g_i| |J_ij|``).  Boxes that no target needs any more are
    retired, their bounds kept in a running maximum, so the final upper bound
    is the maximum over a cover of the box.
    """
    t0 = time.perf_counter()
    if isinstance(f, CentredForm):
        if weights is not None:
            raise ValueError("weights: pass them to CentredForm, not with a prepared one")
        form = f
    else:
        form = CentredForm(f, weights)
    n, p = form.n_in, form.n_out
    lo, hi = _stack_box(lo, hi, n)
    T = p + (1 if norm else 0)  # targets: components, then the norm
    width0 = hi - lo
    free = width0 > 0

    lower = np.zeros(T)
    argmax = np.tile(lo + 0.5 * width0, (T, 1))

    def update_lower(pts, g_lo, g_hi):
        """pts (n, K); g enclosures (p, K) at those points."""
        if pts.shape[1] == 0:
            return
        mig = _mig(g_lo, g_hi)
        vals = np.vstack([mig, _norm_down(mig)[None]]) if norm else mig
        best = np.argmax(vals, axis=1)
        for t in range(T):
            v = vals[t, best[t]]
            if v > lower[t]:
                lower[t] = v
                argmax[t] = pts[:, best[t]]

    # --- lower bound: Sobol points, vertices, local search
    pts = [lo[:, None] + 0.5 * width0[:, None]]
    if samples > 0 and n > 0:
        m = 1 << max(1, int(math.ceil(math.log2(samples))))
        sob = qmc.Sobol(d=n, scramble=True, seed=seed).random(m)
        pts.append((lo + sob * width0).T)
    nfree = int(free.sum())
    if vertices is None:
        vertices = nfree <= 12
    if vertices and 0 < nfree <= 16:
        bits = (np.arange(1 << nfree)[:, None] >> np.arange(nfree)[None]) & 1
        V = np.tile(lo, (1 << nfree, 1))
        V[:, free] = np.where(bits == 1, hi[free], lo[free])
        pts.append(V.T)
    P = np.clip(np.hstack(pts), lo[:, None], hi[:, None])
    g_lo, g_hi = form.values.eval_raw(P, P)
    update_lower(P, g_lo, g_hi)
    if local_search and nfree > 0:
        gnum = np.array(form.numeric.map(P.shape[1])(P))
        vals = np.abs(gnum)
        if norm:
            vals = np.vstack([vals, np.sqrt(np.sum(gnum**2, axis=0))[None]])
        z = ca.SX.sym("z", n)
        gz = form.numeric(z)
        found = []
        for t in range(T):
            obj = ca.sumsqr(gz) if t == p else gz[t] ** 2
            fg = ca.Function("obj", [z], [obj, ca.gradient(obj, z)])

            def neg(x, fg=fg):
                v, g = fg(x)
                return -float(v), -np.array(g).reshape(-1)

            for k in np.argsort(vals[t])[::-1][:starts]:
                try:
                    res = scipy.optimize.minimize(neg, P[:, k], jac=True, method="L-BFGS-B",
                                                  bounds=list(zip(lo, hi)), options={"maxiter": 200})
                    found.append(np.clip(res.x, lo, hi))
                except (ValueError, RuntimeError, FloatingPointError):
                    pass
        if found:
            F = np.array(found).T
            g_lo, g_hi = form.values.eval_raw(F, F)
            update_lower(F, g_lo, g_hi)

    # --- branch and bound
    def evaluate(blo, bhi):
        """Per-target upper bounds (T, N) and bisection dimension per target (T, N)."""
        with np.errstate(all="ignore"):
            return _evaluate(blo, bhi)

    def _evaluate(blo, bhi):
        e_lo, e_hi, c_lo, c_hi, jmag, c = form.enclose(blo, bhi)
        update_lower(c, c_lo, c_hi)
        mag = _mag(e_lo, e_hi)
        ub = np.vstack([mag, _norm_up(mag)[None]]) if norm else mag
        w = bhi - blo  # (n, N)
        if jmag is None:
            score = np.broadcast_to((w / np.where(free, width0, 1.0)[:, None])[None], (T, n, w.shape[1]))
        else:
            s = jmag * w[None]  # (p, n, N)
            if norm:
                s = np.concatenate([s, np.nansum(mag[:, None, :] * s, axis=0)[None]], axis=0)
            fallback = (w / np.where(free, width0, 1.0)[:, None])[None]
            ok = np.isfinite(s).all(axis=1, keepdims=True) & (s.max(axis=1, keepdims=True) > 0)
            score = np.where(ok, s, fallback)
        score = np.where(free[None, :, None], score, -1.0)
        return ub, np.argmax(score, axis=1)

    ub, dim = evaluate(lo[:, None], hi[:, None])
    A_lo, A_hi = lo[:, None].copy(), hi[:, None].copy()
    boxes = 1
    retired = np.zeros(T)
    stopped_by = "tolerance"
    while True:
        thr = np.maximum((1.0 + rtol) * lower + atol, 1e-300)
        U = np.maximum(retired, ub.max(axis=1) if ub.shape[1] else 0.0)
        need = U > thr
        if not need.any():
            break
        over = (ub > thr[:, None]) & need[:, None]  # (T, N)
        keep = over.any(axis=0)
        if not keep.all():
            retired = np.maximum(retired, ub[:, ~keep].max(axis=1))
            A_lo, A_hi, ub, dim, over = A_lo[:, keep], A_hi[:, keep], ub[:, keep], dim[:, keep], over[:, keep]
        if boxes >= max_boxes:
            stopped_by = "max_boxes"
            break
        if time.perf_counter() - t0 >= max_seconds:
            stopped_by = "max_seconds"
            break
        ratio = np.where(over, ub / thr[:, None], 0.0)
        tsel = np.argmax(ratio, axis=0)
        prio = ratio[tsel, np.arange(ratio.shape[1])]
        splittable = (A_hi > A_lo).any(axis=0)
        prio = np.where(splittable, prio, -1.0)
        k = min(batch, int(np.sum(prio > 0)), max(1, (max_boxes - boxes) // 2))
        if k <= 0:  # only point boxes left over the threshold: nothing more to gain
            stopped_by = "point boxes"
            break
        sel = np.argpartition(-prio, k - 1)[:k] if k < prio.size else np.arange(prio.size)
        d = dim[tsel[sel], sel]
        s_lo, s_hi = A_lo[:, sel], A_hi[:, sel]
        cols = np.arange(k)
        mid = np.clip(s_lo[d, cols] + 0.5 * (s_hi[d, cols] - s_lo[d, cols]), s_lo[d, cols], s_hi[d, cols])
        l_hi = s_hi.copy()
        l_hi[d, cols] = mid
        r_lo = s_lo.copy()
        r_lo[d, cols] = mid
        c_lo, c_hi = np.hstack([s_lo, r_lo]), np.hstack([l_hi, s_hi])
        c_ub, c_dim = evaluate(c_lo, c_hi)
        boxes += 2 * k
        rest = np.ones(A_lo.shape[1], dtype=bool)
        rest[sel] = False
        A_lo, A_hi = np.hstack([A_lo[:, rest], c_lo]), np.hstack([A_hi[:, rest], c_hi])
        ub, dim = np.hstack([ub[:, rest], c_ub]), np.hstack([dim[:, rest], c_dim])

    U = np.maximum(retired, ub.max(axis=1) if ub.shape[1] else 0.0)
    certified = bool(np.all(np.isfinite(U)))
    reason = "" if certified else (
        "an enclosure is unbounded or undefined on part of the box (division by an interval containing zero, "
        "a domain error such as sqrt or log of a negative number, tan across a pole, or overflow)")
    converged = bool(np.all(U <= np.maximum((1.0 + rtol) * lower + atol, 1e-300)))
    method = ("interval branch-and-bound: natural extension intersected with the mean-value form "
              "(CasADi Jacobian in intervals), outward rounding" if form.smooth else
              "interval branch-and-bound: natural extension only (the graph has non-smooth operations), "
              "outward rounding")
    method += f"; lower bound from {P.shape[1]} Sobol/vertex points, box centres and local search"
    return MaxAbsBound(
        upper=U[:p].copy(), lower=lower[:p].copy(), argmax=argmax[:p].copy(),
        norm_upper=float(U[p]) if norm else None, norm_lower=float(lower[p]) if norm else None,
        norm_argmax=argmax[p].copy() if norm else None,
        boxes=boxes, active=int(A_lo.shape[1]), converged=converged, stopped_by=stopped_by if not converged
        else "tolerance", certified=certified, reason=reason, seconds=time.perf_counter() - t0,
        rtol=float(rtol), atol=float(atol), method=method,
    )
