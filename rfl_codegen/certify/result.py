"""The result types every argument of the certificate returns (typed records, never tuples or strings to match).

- :class:`Verdict`: ``certified``, ``not certified`` or ``budget spent`` (the work or time budget ran out
  before the argument reached its own conclusion: a fact about the run, not about the loop);
- :class:`Starts`: the set of initial states a bound is proved for (text, JSON and the region file state it);
- :class:`TrackingCertificate`: the verdict, the bounds, the region and what they assume.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from ..model.uncertain import Uncertainty

__all__ = ["Starts", "TrackingCertificate", "Verdict"]


class Verdict(StrEnum):
    """The outcome of a certificate; compares equal to its text (``Verdict.CERTIFIED == "certified"``)."""

    CERTIFIED = "certified"
    NOT_CERTIFIED = "not certified"
    BUDGET_SPENT = "budget spent"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Starts:
    """The initial states a bound holds for.

    ``kind`` is one of

    - ``"reference"``: on the reference, e(t0) = de(t0) = 0, at *any* start time t0 (every phase of a
      periodic reference);
    - ``"reference_t0"``: on the reference at its t = 0 only (the paper's experiment);
    - ``"box"``: off the reference at t = 0, |e(0)| <= e0, |de(0)| <= de0 per joint.
    """

    kind: str = "reference"
    e0: tuple[float, ...] | None = None
    de0: tuple[float, ...] | None = None

    def __post_init__(self):
        if self.kind not in ("reference", "reference_t0", "box"):
            raise ValueError(f"Starts.kind: {self.kind!r} is not reference, reference_t0 or box")

    def describe(self) -> str:
        if self.kind == "reference":
            return "a start on the reference (e = de = 0) at any time: every phase of a periodic reference"
        if self.kind == "reference_t0":
            return ("a start on the reference (e = de = 0) at the reference's t = 0 only (other start times, i.e. "
                    "other phases, are not covered)")
        return (f"a start off the reference at t = 0: |e(0)| <= {list(self.e0)} rad, |de(0)| <= {list(self.de0)} "
                "rad/s")

    def as_dict(self) -> dict:
        return {"kind": self.kind, "e0": None if self.e0 is None else list(self.e0),
                "de0": None if self.de0 is None else list(self.de0), "description": self.describe()}

    @classmethod
    def from_dict(cls, d: dict) -> Starts:
        e0, de0 = d.get("e0"), d.get("de0")
        return cls(str(d["kind"]), None if e0 is None else tuple(float(x) for x in e0),
                   None if de0 is None else tuple(float(x) for x in de0))


@dataclass
class TrackingCertificate:
    """The verdict and the bounds of :func:`~rfl_codegen.certify.certify_tracking` (docs/stability.md)."""

    verdict: Verdict
    reasons: list[str]
    robot: str
    controller: str
    reference: str
    reference_enclosure: str
    uncertainty: Uncertainty
    tracking_bound: np.ndarray | None
    velocity_bound: np.ndarray | None
    region: dict | None
    eta_upper: np.ndarray | None
    eta_lower: np.ndarray | None
    eta_norm_upper: float | None
    torque_upper: np.ndarray | None
    L1: np.ndarray
    L1_estimate: np.ndarray
    decay: dict
    iterations: list[dict]
    amplitude: float | None
    seconds: float
    remainder_method: str
    notes: list[str] = field(default_factory=list)
    joint_names: list[str] = field(default_factory=list)
    method: str = "small gain"
    remainder_label: str = "eta"
    remainder_quantity: str = "eta = A^-1 eps_f along the closed loop (ddq eliminated), per joint, rad/s^2"
    starts: Starts = field(default_factory=Starts)
    seconds_per_method: dict = field(default_factory=dict)
    alternatives: list[dict] = field(default_factory=list)  # other arguments that also held, with their bounds
    design_identity: dict = field(default_factory=dict)  # what CertifiedRegion needs to name the design

    def __post_init__(self):
        self.verdict = Verdict(self.verdict)

    @property
    def certified(self) -> bool:
        return self.verdict is Verdict.CERTIFIED

    def __repr__(self) -> str:
        b = "" if self.tracking_bound is None else f", |e| <= {np.array2string(self.tracking_bound, precision=3)}"
        return f"TrackingCertificate({self.robot!r}, {self.controller}, {self.reference}: {self.verdict.value}{b})"

    def certified_region(self):
        """The :class:`~rfl_codegen.certify.region.CertifiedRegion` of a certified result (None otherwise)."""
        from .region import CertifiedRegion

        return CertifiedRegion.from_certificate(self) if self.certified else None

    def as_dict(self) -> dict:
        def fl(x):
            return None if x is None else [float(v) for v in np.asarray(x).reshape(-1)]

        return {
            "verdict": self.verdict.value,
            "reasons": list(self.reasons),
            "method": self.method,
            "robot": self.robot,
            "controller": self.controller,
            "reference": self.reference,
            "reference_enclosure": self.reference_enclosure,
            "uncertainty": self.uncertainty.as_dict(),
            "starts": self.starts.as_dict(),
            "tracking_bound": fl(self.tracking_bound),
            "velocity_bound": fl(self.velocity_bound),
            "region": self.region,
            "remainder": {
                "upper": fl(self.eta_upper),
                "lower": fl(self.eta_lower),
                "norm_upper": self.eta_norm_upper,
                "quantity": self.remainder_quantity,
                "method": self.remainder_method,
            },
            "torque_upper": fl(self.torque_upper),
            "l1_gain": {"upper": [fl(r) for r in self.L1], "estimate": [fl(r) for r in self.L1_estimate]},
            "decay": self.decay,
            "iterations": self.iterations,
            "largest_certified_amplitude": self.amplitude,
            "seconds": self.seconds,
            "seconds_per_method": dict(self.seconds_per_method),
            "alternatives": list(self.alternatives),
            "design": dict(self.design_identity),
            "notes": list(self.notes),
        }
