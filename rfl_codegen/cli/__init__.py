"""The ``rfl-codegen`` command line: parse, call the API, print.  No maths here.

This package imports the library and nothing in the library imports it
(``tests/test_layers.py``).  ``common`` holds what the commands share (the
robot argument and the one definition of the design options); ``model``,
``analyze``, ``codegen`` and ``sim`` register their commands.  Every error a user can cause
ends in one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys

from .._version import __version__
from ..errors import RflError
from . import analyze, codegen, model, sim, sweep
from .common import Parser, emit_error

EXAMPLES = {
    "info": "rfl-codegen info exo4 --at operating_point",
    "linearize": "rfl-codegen linearize exo4 --at operating_point --model taylor",
    "gains": "rfl-codegen gains pendulum1 --at operating_point --lambda1 20 --lambda2 100",
    "analyze": "rfl-codegen analyze exo4 --reference exo4 --uncertainty mass=0.2",
    "generate": "rfl-codegen generate exo4 --out build/gen --precision float",
    "check": "rfl-codegen check generated/",
    "crosscheck": "rfl-codegen crosscheck generated/double/exo4 --samples 1000",
    "opcount": "rfl-codegen opcount exo4 --json",
    "simulate": "rfl-codegen simulate exo4 --controller taylor_pd --reference exo4 --sensors exo4 --window 4",
    "reproduce": "rfl-codegen reproduce --out build/reproduce",
    "sweep": ("rfl-codegen sweep exo4 --controllers taylor_pd,computed_torque --uncertainty mass=0.2,payload=0.5,"
              "viscous=0.05 --sensors exo4 --reference exo4 --samples 500 --seed 1 --out build/sweep"),
}


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command (each with help and an example)."""
    parser = Parser(
        prog="rfl-codegen",
        description="Robust feedback linearization (Taylor-PD) of robot manipulators, emitted as verified C.",
        epilog=("ROBOT is a bundled name (pendulum1, exo4, puma560), a TOML spec or a URDF file "
                "(--base/--tip select the chain). Errors exit with status 2."),
    )
    parser.add_argument("--version", action="version", version=f"rfl-codegen {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)

    def add(name, func, help_text):
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=f"example: {EXAMPLES[name]}")
        p.set_defaults(func=func)
        return p

    model.register(add)
    analyze.register(add)
    codegen.register(add)
    sim.register(add)
    sweep.register(add)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status.

    Under ``--json`` an error is one JSON object on stdout (``{"schema", "error": {"message", "type"}}``),
    still with exit status 2.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    Parser.json_errors = "--json" in argv
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (one line, already printed) or --help: the status, returned
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        import numpy as np

        # overflow on the way (a mass of 1e300, gravity -1e308) ends in a one-line error from the
        # finite checks of the design or the generator, not in numpy warnings on stderr
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            rc = args.func(args)
    except RflError as exc:
        if getattr(args, "json", False):
            emit_error(str(exc), type(exc).__name__)
        else:
            print(f"rfl-codegen: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rfl-codegen: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. head, which closed early
        sys.stdout = open(os.devnull, "w")  # no second error at interpreter exit
        return 0
    return int(rc or 0)


__all__ = ["EXAMPLES", "build_parser", "main"]
