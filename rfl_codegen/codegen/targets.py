"""The Cortex-M targets the firmware cross-check and benchmarks build for, each an emulated qemu board
with its own linker script (``templates/firmware/<board>.ld``) and start-up
(``templates/firmware/startup.c.jinja2``, which enables the FPU where there is one)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import BuildError


@dataclass(frozen=True)
class Target:
    name: str  # the --target value
    core: str  # what the tables print
    board: str  # qemu -M
    flags: tuple[str, ...]  # arm-none-eabi-gcc code generation flags
    fpu: str | None  # None (soft float), "single" or "double": the precisions in hardware
    linker_script: str  # under templates/firmware/

    @property
    def hard_double(self) -> bool:
        return self.fpu == "double"

    def hardware(self, precision: str) -> bool:
        """True if ``precision`` arithmetic runs on the FPU (else in newlib's software float)."""
        return self.fpu == "double" or (self.fpu == "single" and precision == "float")


TARGETS: dict[str, Target] = {t.name: t for t in (
    Target("cortex-m0", "Cortex-M0", "microbit", ("-mcpu=cortex-m0", "-mthumb", "-mfloat-abi=soft"), None,
           "microbit.ld"),
    Target("cortex-m4", "Cortex-M4F", "mps2-an386",
           ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"), "single", "mps2_an386.ld"),
    Target("cortex-m7", "Cortex-M7", "mps2-an500",
           ("-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16"), "double", "mps2_an500.ld"),
    Target("cortex-m33", "Cortex-M33", "mps2-an505",
           ("-mcpu=cortex-m33", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-sp-d16"), "single", "mps2_an505.ld"),
)}
DEFAULT = "cortex-m4"


def target(name: str) -> Target:
    """The target called ``name``; BuildError naming the valid ones otherwise."""
    try:
        return TARGETS[name]
    except KeyError:
        raise BuildError(f"--target: unknown {name!r} (valid: host, {', '.join(TARGETS)})") from None


__all__ = ["DEFAULT", "TARGETS", "Target", "target"]
