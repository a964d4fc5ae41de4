"""The protocol every argument of the certificate shares.

Each argument (:mod:`.small_gain`, :mod:`.orbit`, :mod:`.sampled`) assumes a tube around the reference,
encloses its remainder over it, bounds the error from that enclosure, and inflates the tube until the
bound lies strictly inside the tube it assumed (then it holds for all time: the first time the error
reached the tube's boundary, the bound, which depends on the past only, would already hold there).
What they share is here, once:

- :class:`Budget`: the work and wall-time allowance of a run; running out is its own outcome
  (:attr:`Outcome.BUDGET`), never reported as "not certified";
- :class:`ArgumentResult`: what one argument returns (typed, no positional tuples, no reasons matched as
  strings for control flow);
- :func:`region_and_limits`: the region a bound holds on (reference plus tube) and the joint limits it
  must respect (saturation or a joint stop would void every argument);
- :func:`bisect_amplitude`: the largest reference amplitude (the deviation from O scaled by alpha) an
  argument certifies.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from .interval import ops as iv

__all__ = ["ArgumentResult", "Budget", "BudgetSpent", "Outcome", "bisect_amplitude", "region_and_limits"]


class Outcome(StrEnum):
    """How one argument ended."""

    CLOSED = "closed"  # the tube closed: a bound holds
    OPEN = "open"  # the argument reached its own conclusion that it cannot close (the reason says why)
    BUDGET = "budget"  # the budget ran out first: nothing is concluded
    NOT_APPLICABLE = "not applicable"  # the argument does not cover this loop (the reason says why)


class BudgetSpent(Exception):
    """Raised inside an argument when its :class:`Budget` is spent (caught by the driver)."""


def _clock_name() -> str:
    c = os.environ.get("RFL_BUDGET_CLOCK", "wall")
    return c if c in ("wall", "cpu") else "wall"


_CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


@dataclass
class Budget:
    """A time allowance (seconds from creation) and an optional work allowance (units an argument counts:
    slabs enclosed, ODE right-hand-side evaluations...).  ``check()`` raises :class:`BudgetSpent`.

    The clock is wall time (what ``--budget`` caps), or with ``RFL_BUDGET_CLOCK=cpu`` this process's CPU time,
    which a loaded machine stretches far less: the test suite uses it so that a verdict does not depend on
    what else the machine runs.
    """

    seconds: float
    work: float = float("inf")
    clock: str = field(default_factory=_clock_name)
    start: float | None = None
    used: float = 0.0

    def __post_init__(self):
        if self.start is None:
            self.start = _CLOCKS[self.clock]()

    def elapsed(self) -> float:
        return _CLOCKS[self.clock]() - self.start

    def left(self) -> float:
        return max(0.0, self.seconds - self.elapsed())

    @property
    def spent(self) -> bool:
        return self.elapsed() > self.seconds or self.used > self.work

    def charge(self, units: float = 1.0) -> None:
        self.used += units
        self.check()

    def check(self) -> None:
        if self.spent:
            raise BudgetSpent(self.describe())

    def sub(self, fraction: float) -> Budget:
        """A budget for one part of the work: ``fraction`` of what is left, same clock."""
        return Budget(self.elapsed() + fraction * self.left(), clock=self.clock, start=self.start)

    def describe(self) -> str:
        kind = "" if self.clock == "wall" else " of CPU time"
        return f"the budget of {self.seconds:.3g} s{kind} was spent ({self.elapsed():.3g} s elapsed)"


@dataclass
class ArgumentResult:
    """What one argument concludes: the tube (2n: |e|, |de|) when it closed, and how it got there."""

    method: str
    outcome: Outcome
    reason: str = ""
    tube: np.ndarray | None = None
    iterations: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    detail: object = None  # the argument's own record (the orbit, the small-gain bound, ...)

    @property
    def ok(self) -> bool:
        return self.outcome is Outcome.CLOSED


def region_and_limits(design, ref, tube: np.ndarray, K: np.ndarray, accel_extra: np.ndarray,
                      torque_upper: np.ndarray, user_region=None, alpha: float = 1.0):
    """The certified region (reference range plus ``tube``) and the limit checks: (region dict, reasons).

    ``K`` is the lower block row of the loop's A_K, so |e''| <= |K1| T_e + |K2| T_de + ``accel_extra``;
    ``torque_upper`` bounds |tau| over the region.  Every limit of the spec is checked against the
    outward-rounded region, and so is a user's box (``--region``: checked, never trusted).
    """
    robot = design.robot
    n = robot.n
    p = design.lin.point
    edges = np.linspace(0.0, ref.period, 2001) if ref.period else None
    lo, hi = ref.slabs(edges, alpha)
    rlo, rhi = lo.min(axis=1), hi.max(axis=1)
    Te, Tde = tube[:n], tube[n:]
    dde = iv.up(np.abs(K[:, :n]) @ Te + np.abs(K[:, n:]) @ Tde + accel_extra)
    q_lo, q_hi = iv.down(rlo[:n] - Te), iv.up(rhi[:n] + Te)
    dq_lo, dq_hi = iv.down(rlo[n:2 * n] - Tde), iv.up(rhi[n:2 * n] + Tde)
    ddq_lo, ddq_hi = iv.down(rlo[2 * n:] - dde), iv.up(rhi[2 * n:] + dde)
    region = {"q": {"lo": q_lo.tolist(), "hi": q_hi.tolist()}, "dq": {"lo": dq_lo.tolist(), "hi": dq_hi.tolist()},
              "ddq": {"lo": ddq_lo.tolist(), "hi": ddq_hi.tolist()}}
    reasons = []
    names = robot.joint_names
    for j, js in enumerate(robot.spec.joints):
        lim = js.limits
        # each check written as "not inside", so that a NaN end (a failed enclosure) is refused, never passed
        if lim.position is not None and not (q_lo[j] >= lim.position[0] and q_hi[j] <= lim.position[1]):
            reasons.append(f"joint {names[j]}: the region q in [{q_lo[j]:.4g}, {q_hi[j]:.4g}] leaves the position "
                           f"limits [{lim.position[0]:g}, {lim.position[1]:g}]")
        if lim.velocity is not None and not (dq_lo[j] >= lim.velocity[0] and dq_hi[j] <= lim.velocity[1]):
            reasons.append(f"joint {names[j]}: the region dq in [{dq_lo[j]:.4g}, {dq_hi[j]:.4g}] leaves the velocity "
                           f"limits [{lim.velocity[0]:g}, {lim.velocity[1]:g}]")
        if lim.torque is not None and not (-torque_upper[j] >= lim.torque[0] and torque_upper[j] <= lim.torque[1]):
            reasons.append(f"joint {names[j]}: |tau| up to {torque_upper[j]:.4g} N m over the region exceeds the torque "
                           f"limits [{lim.torque[0]:g}, {lim.torque[1]:g}] (saturation would void the argument)")
    if user_region is not None:
        for what, lo_, hi_, c in (("q", q_lo, q_hi, p.q_l), ("dq", dq_lo, dq_hi, p.dq_l),
                                  ("ddq", ddq_lo, ddq_hi, p.ddq_l)):
            hw = np.asarray(getattr(user_region, what))
            out = np.flatnonzero(~((lo_ >= c - hw) & (hi_ <= c + hw)))
            if out.size:
                j = int(out[0])
                reasons.append(f"the user's region: {what} of joint {names[j]} needs [{lo_[j]:.4g}, {hi_[j]:.4g}] "
                               f"(reference plus the error tube), outside the given box "
                               f"[{c[j] - hw[j]:.4g}, {c[j] + hw[j]:.4g}]")
    return region, reasons


@dataclass
class AmplitudeSearch:
    """The result of :func:`bisect_amplitude`: the largest amplitude shown to certify (0: none) and the steps."""

    amplitude: float
    steps: int
    budget_spent: bool

    def reason(self, rigorous: bool, scale: float = 1.0) -> str:
        a = self.amplitude * scale
        cond = "" if rigorous else ", conditional on the sampled range of the reference"
        spent = "; the budget ended the bisection early" if self.budget_spent else ""
        if a <= 0:
            return "no amplitude of the reference could be certified" + spent
        return (f"largest certified amplitude of the reference's deviation from O: {a:.3g} (bisection, {self.steps} "
                f"steps; the reference scaled about O by this factor is certified{cond}{spent})")


def bisect_amplitude(certifies: Callable[[float], bool], budget: Budget, steps: int = 7,
                     progress_step: Callable[[], None] | None = None) -> AmplitudeSearch:
    """Bisect alpha in (0, 1) for the largest amplitude ``certifies(alpha)`` proves, within ``budget``."""
    lo_a, hi_a, k = 0.0, 1.0, 0
    spent = False
    while k < steps:
        if budget.spent:
            spent = True
            break
        mid = 0.5 * (lo_a + hi_a)
        try:
            ok = certifies(mid)
        except BudgetSpent:
            spent = True
            break
        lo_a, hi_a = (mid, hi_a) if ok else (lo_a, mid)
        k += 1
        if progress_step is not None:
            progress_step()
    return AmplitudeSearch(lo_a, k, spent)
