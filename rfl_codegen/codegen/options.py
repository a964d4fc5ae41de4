"""Generation options: how to emit a design, apart from the design itself (imports nothing else of codegen)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import GenerationError
from ..model.robot import Robot

if TYPE_CHECKING:
    from ..certify.region import CertifiedRegion

PRECISIONS = ("double", "float")
PLANT_FUNCTIONS = ("inverse_dynamics", "forward_dynamics", "mass_matrix", "coriolis_torque", "gravity_torque")
GROUPS = ("controllers", "plant", "all")  # --functions shorthands: the design's controllers, PLANT_FUNCTIONS, both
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
    functions : tuple of str or None
        The C functions to emit: controller names (``control.registry.CONTROLLERS``), plant
        function names (:data:`PLANT_FUNCTIONS`) and the groups of :data:`GROUPS`
        (``controllers``: every controller the design drives; ``plant``; ``all``).  None: what
        firmware needs, every controller of the design and no plant function (the plant's
        forward dynamics is O(n^3) and dominates the compile time of a long chain).
    controllers : tuple of str or None
        Alias kept from before ``functions``: these controllers (None: all of the design's).
        Not together with ``functions``.
    plant : bool
        Alias kept from before ``functions``: also the plant functions (default False, what
        firmware needs).  Not together with ``functions``.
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
    certified_region : CertifiedRegion or None
        The certified box of one controller (:class:`~rfl_codegen.certify.region.CertifiedRegion`, e.g.
        ``cert.certified_region()`` or :func:`~rfl_codegen.certify.region.read_certified_region`):
        header macros and the status bit ``OUT_OF_REGION`` of that controller's entry point.
    fp_contract : bool
        Let the C compiler contract a * b + c into fused multiply-adds (``-ffp-contract=fast`` in the
        package's build files and in every build the cross-check makes of it; the C is the same).
        Off by default: ISO C, one rounding per operation, as the Python reference.  Fewer
        Cortex-M4F instructions with it (docs/performance.md); the cross-check then covers that
        rounding on the target it runs on.
    """

    precision: str = "double"
    functions: tuple[str, ...] | None = None
    controllers: tuple[str, ...] | None = None
    plant: bool = False
    runtime_params: bool = False
    param_form: str = "direct"
    saturate: bool = False
    cse: bool = True
    footprint: bool = False
    prefix: str | None = None
    certified_region: CertifiedRegion | None = None
    fp_contract: bool = False

    def selected(self, available: tuple[str, ...]) -> tuple[str, ...]:
        """The functions to emit, in emission order (controllers in the registry's order, then the plant
        in :data:`PLANT_FUNCTIONS` order), for a design that drives the controllers ``available``.

        Raises
        ------
        GenerationError
            One line naming the option (``--functions``, or the alias ``--controllers`` used) for an
            unknown name (listing the valid ones), a controller the design has nothing for, a name
            listed twice, ``functions`` together with an alias, or nothing to generate.
        """
        from ..control.registry import CONTROLLERS

        valid = (*CONTROLLERS, *PLANT_FUNCTIONS)
        if self.functions is not None:
            if self.controllers is not None or self.plant:
                raise GenerationError("--functions: not together with its aliases --controllers / --no-plant "
                                      "(GenOptions.controllers / plant); give the one list")
            opt, names = "--functions", tuple(self.functions)
        else:
            opt = "--controllers"
            names = (tuple(available) if self.controllers is None else tuple(self.controllers)) + (
                PLANT_FUNCTIONS if self.plant else ())
        bad = [f for f in names if f not in valid and f not in GROUPS]
        if bad or (opt == "--controllers" and any(f in GROUPS for f in names)):
            bad = bad or [f for f in names if f in GROUPS]
            if opt == "--controllers":
                raise GenerationError(f"--controllers: unknown {', '.join(bad)} "
                                      f"(use: {', '.join(CONTROLLERS)})")
            raise GenerationError(f"--functions: unknown {', '.join(bad)} (valid: "
                                  f"{', '.join(valid)}, or the groups {', '.join(GROUPS)})")
        twice = sorted({f for f in names if names.count(f) > 1})
        if twice:
            what = "a controller is" if opt == "--controllers" else f"{', '.join(twice)}"
            raise GenerationError(f"{opt}: {what} listed twice")
        expand = {"controllers": tuple(available), "plant": PLANT_FUNCTIONS,
                  "all": (*available, *PLANT_FUNCTIONS)}
        want = {g for f in names for g in expand.get(f, (f,))}
        missing = [c for c in CONTROLLERS if c in want and c not in available]
        if missing:
            raise GenerationError(f"{opt}: the design has nothing for {', '.join(missing)} "
                                  f"(it drives: {', '.join(available) or 'none'})")
        if not want:
            raise GenerationError("nothing to generate: --functions names no function" if opt == "--functions"
                                  else "nothing to generate: no controllers and no plant functions")
        return tuple(f for f in valid if f in want)

    def resolved(self, available: tuple[str, ...]) -> GenOptions:
        """A copy with ``functions`` the explicit list :meth:`selected` (the aliases folded in)."""
        from dataclasses import replace

        return replace(self, functions=self.selected(available), controllers=None, plant=False)

    @property
    def controller_names(self) -> tuple[str, ...]:
        """The controllers among ``functions`` (of a :meth:`resolved` copy)."""
        from ..control.registry import CONTROLLERS

        return tuple(f for f in self.functions or () if f in CONTROLLERS)

    @property
    def plant_names(self) -> tuple[str, ...]:
        """The plant functions among ``functions`` (of a :meth:`resolved` copy)."""
        return tuple(f for f in self.functions or () if f in PLANT_FUNCTIONS)

    def validate(self, robot: Robot, available: tuple[str, ...]) -> None:
        """Raise GenerationError for options that cannot be generated for ``robot`` and a design
        that drives the controllers ``available``."""
        if self.precision not in PRECISIONS:
            raise GenerationError(f"--precision: must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        self.selected(available)
        if self.param_form not in PARAM_FORMS:
            raise GenerationError(f"--param-form: must be one of {', '.join(PARAM_FORMS)}, got {self.param_form!r}")
        if self.param_form != "direct" and not self.runtime_params:
            raise GenerationError("--param-form: only with --runtime-params (constants are always emitted "
                                  "in the cheapest exact form)")
        if self.prefix is not None:
            check_prefix(self.prefix)
        if self.saturate:
            for j in robot.spec.joints:
                if j.limits.torque is None:
                    raise GenerationError(f"--saturate: joint {j.name!r} has no torque limit in {robot.spec.source}")

    def as_dict(self) -> dict:
        """The options as plain JSON values (``functions`` as a list; the aliases only when set)."""
        return {
            "precision": self.precision,
            "functions": None if self.functions is None else list(self.functions),
            **({"controllers": list(self.controllers)} if self.controllers is not None else {}),
            **({"plant": True} if self.plant else {}),
            "runtime_params": self.runtime_params,
            **({"param_form": self.param_form} if self.param_form != "direct" else {}),
            "saturate": self.saturate,
            "cse": self.cse,
            "footprint": self.footprint,
            **({"prefix": self.prefix} if self.prefix is not None else {}),
            **({"certified_region": self.certified_region.recorded()} if self.certified_region is not None else {}),
            **({"fp_contract": True} if self.fp_contract else {}),
        }

    @classmethod
    def from_dict(cls, d: dict) -> GenOptions:
        """The inverse of :meth:`as_dict`; unknown keys (a manifest's design request) are ignored.

        A manifest from before ``functions`` (``controllers`` and ``plant``, whose default was True)
        reads as the same selection."""
        kw = {k: d[k] for k in ("precision", "runtime_params", "param_form", "saturate", "cse",
                                "footprint", "prefix", "fp_contract") if k in d}
        if isinstance(d.get("certified_region"), dict):
            from ..certify.region import CertifiedRegion

            kw["certified_region"] = CertifiedRegion.from_recorded(d["certified_region"])
        if d.get("functions") is not None:
            kw["functions"] = tuple(d["functions"])
        else:
            kw["plant"] = bool(d.get("plant", "controllers" in d))
            if d.get("controllers") is not None:
                kw["controllers"] = tuple(d["controllers"])
        return cls(**kw)


# Compile cost of the emitted C from the op count, calibrated by `python benchmarks/compile_cost.py
# 6 10 15 20 25 30` (gcc 12.2 -std=c99 -O2 -c, one function emitted alone, seeded random DH chains, on the
# development machine, 2 cores, 2026-12-16, at load average 5-7): CPU seconds (user + system) and peak
# resident memory of each of taylor_pd, computed_torque, inverse_dynamics, mass_matrix and forward_dynamics.
# Least squares in log space over the 30 functions: seconds = 0.15 + 1.0e-4 flops^1.25 (0.15 s: gcc's start,
# once per file), each measurement within 0.77-1.38x of it; megabytes = 30 + 6.1e-3 flops^1.05 (the fit of
# 2026-12-14, 0.8-1.3x of these peaks).  Measured points (docs/performance.md has all 30):
#   n = 10 forward_dynamics    8488 flops    8.2 s   104 MB (estimate 8.3 s)
#   n = 20 forward_dynamics   34042 flops   58.0 s   380 MB (46 s)
#   n = 30 mass_matrix        75403 flops  102.5 s   911 MB (125 s)
#   n = 30 forward_dynamics   80000 flops  185.6 s  1155 MB (135 s, 1.38x)
#   n = 30 computed_torque     5568 flops    5.4 s    86 MB (5.0 s)
# The same functions took 3.3-3.8x fewer seconds on 2026-12-14 (wall seconds on a quieter machine: n = 30
# forward_dynamics 56 s, mass_matrix 32 s): on this shared machine the time per flop moves that much with
# the load, the exponent (1.2-1.25) does not.
COMPILE_S = (0.15, 1.0e-4, 1.25)
COMPILE_MB = (30.0, 6.1e-3, 1.05)
COMPILE_WARN_S = 30.0  # generate warns above this estimate (n = 30's mass matrix and forward dynamics: 260 s)
COMPILE_WARN_MB = 1000.0


class CompileCostWarning(UserWarning):
    """:func:`~rfl_codegen.codegen.emit.generate` wrote a package that is expensive to compile."""


def compile_cost(flops: dict[str, int]) -> dict:
    """The expected ``gcc -O2`` cost of a package with the functions ``flops`` (name -> flops).

    Returns ``{"seconds", "megabytes", "largest"}``: the seconds add up over the functions, the
    peak memory is that of the largest function (GCC optimises one function at a time); see
    :data:`COMPILE_S` for the calibration (within 1.5x of the CPU seconds it was fitted to; the
    machine's load moves the time per flop by more).
    """
    largest = max(flops, key=lambda k: (flops[k], k)) if flops else None
    start, a, p = COMPILE_S
    base, b, q = COMPILE_MB
    return {"seconds": round(start + sum(a * f ** p for f in flops.values()), 1),
            "megabytes": round(base + b * (flops[largest] if largest else 0) ** q),
            "largest": largest}


def compile_warning(flops: dict[str, int]) -> str | None:
    """A one-line warning when :func:`compile_cost` is above :data:`COMPILE_WARN_S` or
    :data:`COMPILE_WARN_MB`, naming the largest function; else None."""
    c = compile_cost(flops)
    if c["seconds"] < COMPILE_WARN_S and c["megabytes"] < COMPILE_WARN_MB:
        return None
    big = c["largest"]
    return (f"compiling this package with gcc -O2 is expected to take about {c['seconds']:.0f} s and "
            f"{c['megabytes']:.0f} MB (mostly {big}, {flops[big]} flops); leave out what the target does not "
            "call with --functions")


def check_prefix(prefix) -> str:
    """``prefix`` if it can start every C symbol of a package: an identifier (ASCII letters, digits,
    underscores, not starting with a digit), not a C keyword, not reserved to the implementation
    (``_X...``, ``__...``), at most :data:`MAX_PREFIX` characters; else GenerationError.

    CasADi's names (``<prefix>_cg_<function>``) also refuse a leading underscore (reserved in C at
    file scope too), two underscores in a row anywhere and so a trailing one: refused here, up front."""
    if not isinstance(prefix, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix):
        raise GenerationError(f"--prefix: must be a C identifier (letters, digits, underscores, not starting with a "
                              f"digit), got {prefix!r}")
    if prefix in C_KEYWORDS:
        raise GenerationError(f"--prefix: {prefix!r} is a C keyword")
    if prefix.startswith("__") or re.match(r"_[A-Z]", prefix):
        raise GenerationError(f"--prefix: {prefix!r} is reserved to the C implementation (leading __ or _ and a "
                              "capital)")
    if prefix.startswith("_"):
        raise GenerationError(f"--prefix: {prefix!r} starts with an underscore (reserved in C at file scope, and "
                              "refused in CasADi's function names); start with a letter")
    if "__" in prefix:
        raise GenerationError(f"--prefix: {prefix!r} has two underscores in a row, which CasADi's function names "
                              "refuse; use single underscores")
    if prefix.endswith("_"):
        raise GenerationError(f"--prefix: {prefix!r} ends with an underscore, which makes two in a row before the "
                              "function names (refused by CasADi); drop it")
    if len(prefix) > MAX_PREFIX:
        raise GenerationError(f"--prefix: at most {MAX_PREFIX} characters, got {len(prefix)}")
    return prefix


__all__ = ["COMPILE_WARN_MB", "COMPILE_WARN_S", "GROUPS", "MAX_PREFIX", "PARAM_FORMS", "PLANT_FUNCTIONS", "PRECISIONS",
           "CompileCostWarning", "GenOptions", "check_prefix", "compile_cost", "compile_warning"]
