"""Errors a user can cause. The CLI turns each into one line and exit status 2."""

from __future__ import annotations


class RflError(Exception):
    """Base class of every error the toolchain raises on bad input."""


class SpecError(RflError):
    """A robot specification is malformed or physically invalid.

    Parameters
    ----------
    source : str
        The file (or bundled robot name) the spec came from.
    field : str
        Dotted path of the offending field, e.g. ``joints[2].mass``.
    reason : str
        What is wrong with it.
    """

    def __init__(self, source: str, field: str, reason: str):
        self.source = source
        self.field = field
        self.reason = reason
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {reason}")


class LinearizationError(RflError):
    """The model cannot be linearized or used at the requested point (e.g. singular A)."""


class DesignError(RflError):
    """Bad design parameters: non-positive Lambdas, bad operating point, bad option."""


class GenerationError(RflError):
    """C generation failed or was asked for something inconsistent."""


class BuildError(RflError):
    """A compiler, linker or emulator step failed."""


__all__ = ["BuildError", "DesignError", "GenerationError", "LinearizationError", "RflError", "SpecError"]
