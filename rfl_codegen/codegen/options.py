"""Generation options: how to emit a design, apart from the design itself (imports nothing else of codegen)."""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import GenerationError
from ..model.robot import Robot

PRECISIONS = ("double", "float")
PARAM_FORMS = ("direct", "factored")  # = control.laws.FORMS; options imports nothing of control
C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int long "
    "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
    "_Bool _Complex _Imaginary".split())
MAX_PREFIX = 40  # + "_cg_" + a function name stays within the 63 significant characters C99 guarantees


@dataclass
class GenOptions:
    """How to generate (the design, its operating point and gains, is a separate record).

    Attributes
    ----------
    precision : str
        C real type, ``"double"`` or ``"float"``.
    controllers : tuple of str or None
        Controllers to emit; None: every controller the design can drive.
    plant : bool
        Also emit inverse/forward dynamics, M, C dq, G.
    runtime_params : bool
        Gains, linear model and operating point as a run-time parameter struct.
    param_form : str
        With ``runtime_params``, the Taylor-PD parameter set: ``"direct"`` (Kp, Kd, A, B, D,
        B0, q_l, dq_l, ddq_l; eq. (8) as written) or ``"factored"`` (A, B, D, B0, Lambda1,
        Lambda2, q_l, dq_l, ddq_l; needs gains from Lambdas).  Constants are always emitted
        in the cheapest exact form (``control.laws.law_form``).
    saturate : bool
        Clamp tau to the spec's torque limits.
    cse : bool
        CasADi's common-subexpression elimination.
    footprint : bool
        Measure Cortex-M4F flash/RAM/stack after rendering (needs arm-none-eabi-gcc).
    prefix : str or None
        The C symbol prefix (a C identifier; macros are it upper-cased); None: ``rfl_<robot>``.
    """

    precision: str = "double"
    controllers: tuple[str, ...] | None = None
    plant: bool = True
    runtime_params: bool = False
    param_form: str = "direct"
    saturate: bool = False
    cse: bool = True
    footprint: bool = False
    prefix: str | None = None

    def resolved(self, available: tuple[str, ...]) -> GenOptions:
        """A copy with ``controllers`` filled in from ``available`` (the design's) when None."""
        from dataclasses import replace

        return self if self.controllers is not None else replace(self, controllers=tuple(available))

    def validate(self, robot: Robot, available: tuple[str, ...]) -> None:
        """Raise GenerationError for options that cannot be generated for ``robot`` and a design
        that drives the controllers ``available``."""
        from ..control.registry import CONTROLLERS

        if self.precision not in PRECISIONS:
            raise GenerationError(f"--precision: must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        ctrls = tuple(available) if self.controllers is None else tuple(self.controllers)
        bad = [c for c in ctrls if c not in CONTROLLERS]
        if bad:
            raise GenerationError(f"--controllers: unknown {', '.join(bad)} (use: {', '.join(CONTROLLERS)})")
        missing = [c for c in ctrls if c not in available]
        if missing:
            raise GenerationError(f"--controllers: the design has nothing for {', '.join(missing)} "
                                  f"(it drives: {', '.join(available) or 'none'})")
        if self.param_form not in PARAM_FORMS:
            raise GenerationError(f"--param-form: must be one of {', '.join(PARAM_FORMS)}, got {self.param_form!r}")
        if self.param_form != "direct" and not self.runtime_params:
            raise GenerationError("--param-form: only with --runtime-params (constants are always emitted "
                                  "in the cheapest exact form)")
        if not ctrls and not self.plant:
            raise GenerationError("nothing to generate: no controllers and --no-plant")
        if len(set(ctrls)) != len(ctrls):
            raise GenerationError("--controllers: a controller is listed twice")
        if self.prefix is not None:
            check_prefix(self.prefix)
        if self.saturate:
            for j in robot.spec.joints:
                if j.limits.torque is None:
                    raise GenerationError(f"--saturate: joint {j.name!r} has no torque limit in {robot.spec.source}")

    def as_dict(self) -> dict:
        """The options as plain JSON values (``controllers`` as a list)."""
        return {
            "precision": self.precision,
            "controllers": None if self.controllers is None else list(self.controllers),
            "plant": self.plant,
            "runtime_params": self.runtime_params,
            **({"param_form": self.param_form} if self.param_form != "direct" else {}),
            "saturate": self.saturate,
            "cse": self.cse,
            "footprint": self.footprint,
            **({"prefix": self.prefix} if self.prefix is not None else {}),
        }

    @classmethod
    def from_dict(cls, d: dict) -> GenOptions:
        """The inverse of :meth:`as_dict`; unknown keys (a manifest's design request) are ignored."""
        kw = {k: d[k] for k in ("precision", "plant", "runtime_params", "param_form", "saturate", "cse",
                                         "footprint", "prefix") if k in d}
        if d.get("controllers") is not None:
            kw["controllers"] = tuple(d["controllers"])
        return cls(**kw)


def check_prefix(prefix) -> str:
    """``prefix`` if it can start every C symbol of a package: an identifier (ASCII letters, digits,
    underscores, not starting with a digit), not a C keyword, not reserved to the implementation
    (``_X...``, ``__...``), at most :data:`MAX_PREFIX` characters; else GenerationError."""
    if not isinstance(prefix, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix):
        raise GenerationError(f"--prefix: must be a C identifier (letters, digits, underscores, not starting with a "
                              f"digit), got {prefix!r}")
    if prefix in C_KEYWORDS:
        raise GenerationError(f"--prefix: {prefix!r} is a C keyword")
    if prefix.startswith("__") or re.match(r"_[A-Z]", prefix):
        raise GenerationError(f"--prefix: {prefix!r} is reserved to the C implementation (leading __ or _ and a "
                              "capital)")
    if len(prefix) > MAX_PREFIX:
        raise GenerationError(f"--prefix: at most {MAX_PREFIX} characters, got {len(prefix)}")
    return prefix


__all__ = ["MAX_PREFIX", "PARAM_FORMS", "PRECISIONS", "GenOptions", "check_prefix"]
