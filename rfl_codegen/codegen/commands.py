"""CLI commands of the C generator (registered by :mod:`rfl_codegen.cli`)."""

from __future__ import annotations


def add_commands(add, add_design_opts):
    """Register the code-generation sub-commands (none yet)."""
