"""What every command shares: the robot argument, the design options, parsing helpers, output.

The design options (``--at``, ``--model``, ``--lambda1``, ``--lambda2``,
``--omega``) are declared once, by :func:`add_design_opts`, and read once, by
:func:`design_from_args` (every controller, each on its own model) or
:func:`gains_from_args` (one model's gains).
"""

from __future__ import annotations

import argparse
import re
import warnings

import numpy as np

from ..errors import RflError

NEGATIVE_VALUE = re.compile(r"^-\.?\d[\d.eE+\-,;:]*$")
"""A command-line word that is a negative number or a list starting with one (``-0.5,-1.57,0``)."""


class Parser(argparse.ArgumentParser):
    """argparse with the project's error format: one line, status 2 (one JSON object under ``--json``)."""

    json_errors = False  # set by cli.main when the command line has --json

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # a value that starts with a minus and a digit is a value, not an option: argparse's own test
        # covers one number (-0.5) but not a list (--at -0.5,-1.57,1.57 or --lambda1 -1e-3,2)
        self._negative_number_matcher = NEGATIVE_VALUE

    def error(self, message):
        if Parser.json_errors:
            emit_error(message, "UsageError")
            self.exit(2)
        self.exit(2, f"rfl-codegen: error: {message}\n")

    def parse_args(self, args=None, namespace=None):
        ns = super().parse_args(args, namespace)
        try:
            check_numbers(ns)  # sizes and times bounded before anything is allocated or forked
        except RflError as exc:
            self.error(str(exc))
        return ns

    def _get_values(self, action, arg_strings):
        # argparse (Python < 3.12) strips a value "--" (``--ts=--``) and hands the option an empty list
        if action.nargs is None and action.option_strings and arg_strings == ["--"]:
            self.error(f"argument {'/'.join(action.option_strings)}: expected one value, got '--'")
        return super()._get_values(action, arg_strings)


def floats(text: str, what: str) -> list[float]:
    """Comma- (or semicolon-) separated numbers from option ``what``."""
    try:
        vals = [float(x) for x in text.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise RflError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise RflError(f"{what}: no values given")
    return vals


DAY = 86400.0
NUMBER_LIMITS = {
    # (command or None for every command, dest): (kind, low, high, low is excluded, unit)
    ("analyze", "samples"): ("int", 16, 1_000_000, False, ""),
    ("crosscheck", "samples"): ("int", 1, 1_000_000, False, ""),
    ("sweep", "samples"): ("int", 1, 2**20, False, ""),
    (None, "seed"): ("int", 0, 2**63 - 1, False, ""),
    (None, "t_end"): ("float", 0.0, 1e6, True, "s"),
    (None, "dt"): ("float", 1e-9, 1.0, False, "s"),
    (None, "ts"): ("float", 1e-9, 1e3, False, "s"),
    (None, "window"): ("float", 0.0, 1e6, True, "s"),
    (None, "T"): ("float", 1e-6, 1e6, False, "s"),
    (None, "budget"): ("float", 0.0, 7 * DAY, True, "s"),
    (None, "cert_budget"): ("float", 0.0, 7 * DAY, True, "s"),
    (None, "series_dt"): ("float", 0.0, 1e6, False, "s"),
    (None, "k"): ("float", 0.0, 1e12, True, ""),
    (None, "mismatch"): ("float", 0.0, 1e3, True, ""),
}
"""The range of every numeric option (docs/cli.md, input policy): a value outside is one line naming the
limit, checked right after parsing, before any work."""
JOINT_LISTS = ("q0", "e0", "de0")
"""List options of joint values: finite and within :data:`~rfl_codegen.validate.MAX_ABS_VALUE` (``--at`` too,
by :func:`parse_at`)."""


def check_numbers(args) -> None:
    """Every numeric option of ``args`` within :data:`NUMBER_LIMITS`, ``--workers`` within the processors
    this process may use; RflError in one line naming the option and its limit."""
    from ..validate import bounded_float, bounded_int, finite_values, usable_cpus

    cmd = getattr(args, "command", None)
    for dest in {d for _, d in NUMBER_LIMITS}:
        x = getattr(args, dest, None)
        lim = NUMBER_LIMITS.get((cmd, dest)) or NUMBER_LIMITS.get((None, dest))
        if x is None or lim is None:
            continue
        kind, lo, hi, lo_open, unit = lim
        what = "--" + dest.replace("_", "-")
        if kind == "int":
            bounded_int(x, what, lo, hi)
        else:
            if lo_open and not (isinstance(x, (int, float)) and x > lo and x < float("inf")):
                raise RflError(f"{what}: must be a finite number > {lo:g}, got {x}")
            bounded_float(x, what, lo, hi, unit, lo_open)
    workers = getattr(args, "workers", None)
    if workers is not None:
        bounded_int(workers, "--workers", 1, usable_cpus(), "the processors this machine lets the sweep run on")
    for dest in JOINT_LISTS:
        text = getattr(args, dest, None)
        if isinstance(text, str) and text:
            finite_values(floats(text, "--" + dest), "--" + dest)


def robot_arg(p: argparse.ArgumentParser) -> None:
    """ROBOT plus the URDF chain selection, for every command that takes a robot."""
    p.add_argument("robot", metavar="ROBOT", help="bundled name, TOML spec or URDF file")
    p.add_argument("--base", help="URDF: base link of the chain (default: the root link)")
    p.add_argument("--tip", help="URDF: tip link of the chain (needed when the tree has several)")


def json_opt(p: argparse.ArgumentParser) -> None:
    """``--json``: machine-readable output (docs/cli.md)."""
    p.add_argument("--json", action="store_true", help="machine-readable output")


def load_robot_arg(args):
    """The robot named by ROBOT, --base, --tip."""
    from ..model import load_robot

    return load_robot(args.robot, base=getattr(args, "base", None), tip=getattr(args, "tip", None))


def parse_at(robot, text: str | None):
    """--at: a configuration name or comma-separated joint values; the spec's design point when None."""
    from ..control.design import default_at

    if text is None:
        return default_at(robot)
    if text in robot.spec.configurations:
        return text
    if text and (text[0].isalpha() or text[0] == "_") and not text.lower().startswith(("inf", "nan")):
        have = ", ".join(robot.spec.configurations) or "none"
        raise RflError(f"--at: no configuration named {text!r} in {robot.name} (have: {have})")
    vals = floats(text, "--at")
    if len(vals) != robot.n:
        raise RflError(f"--at: {robot.name} has {robot.n} joints, got {len(vals)} values")
    if not all(np.isfinite(vals)):
        raise RflError("--at: values must be finite")
    from ..validate import finite_values

    finite_values(vals, "--at")  # and within any joint's range (1e300 overflowed the analysis)
    return np.array(vals)


def add_design_opts(p: argparse.ArgumentParser, *, model: bool = True, lambdas: bool = True,
                    model_default: str = "taylor") -> None:
    """Declare the design options, the one definition every command that needs gains uses.

    Parameters
    ----------
    p : argparse.ArgumentParser
    model : bool
        Declare ``--model`` (commands that design one model's gains); commands that
        design every controller on its own model (generate, simulate, opcount) leave it out.
    lambdas : bool
        Declare ``--lambda1``, ``--lambda2``, ``--omega`` (``linearize`` needs no gains).
    model_default : str
        Default of ``--model``.
    """
    from ..control.linearize import MODELS

    p.add_argument("--at", help="operating point: a configuration name or q1,q2,... (default: the spec's design point)")
    if model:
        p.add_argument("--model", default=model_default, choices=MODELS, help=f"linear model (default {model_default})")
    if lambdas:
        p.add_argument("--lambda1", help="Lambda1 diagonal, comma-separated (or one value for all joints; "
                                         "default: the spec's [design])")
        p.add_argument("--lambda2", help="Lambda2 diagonal, comma-separated (or one value for all joints)")
        p.add_argument("--omega", help="per-joint natural frequency w: Lambda1 = 2w, Lambda2 = w^2")


def lambda_options(args) -> tuple[list | None, list | None, list | None]:
    """(lambda1, lambda2, omega) as given on the command line, checked (each at most
    :data:`~rfl_codegen.validate.GAIN_LIMITS`); all None if none was given."""
    from ..validate import gain_values

    if args.omega is not None:
        if args.lambda1 is not None or args.lambda2 is not None:
            raise RflError("give either --omega or --lambda1/--lambda2, not both")
        return None, None, gain_values(floats(args.omega, "--omega"), "--omega", "omega")
    if (args.lambda1 is None) != (args.lambda2 is None):
        raise RflError("--lambda1 and --lambda2 go together")
    if args.lambda1 is not None:
        return (gain_values(floats(args.lambda1, "--lambda1"), "--lambda1", "lambda1"),
                gain_values(floats(args.lambda2, "--lambda2"), "--lambda2", "lambda2"), None)
    return None, None, None


def _lambdas_or_spec(args, robot):
    given = lambda_options(args)
    if any(x is not None for x in given):
        return given
    d = robot.spec.design
    if d.lambda1 is None or d.lambda2 is None:
        raise RflError(f"{robot.name} has no [design] lambdas: give --lambda1/--lambda2 or --omega")
    return list(d.lambda1), list(d.lambda2), None


def design_from_args(args, robot):
    """The :class:`~rfl_codegen.control.design.Design` the design options ask for (every controller,
    each on its own model); unset options fall back to the spec's ``[design]``."""
    from ..control.design import make_design

    at = parse_at(robot, args.at) if args.at is not None else None
    lambda1, lambda2, omega = lambda_options(args)
    if lambda1 is None and omega is None:
        _lambdas_or_spec(args, robot)  # the CLI's message when the spec has no [design]
    return make_design(robot, at, lambda1, lambda2, omega)


def gains_from_args(args, robot):
    """The :class:`~rfl_codegen.control.gains.Gains` of ``--model`` at ``--at`` for the Lambdas."""
    from ..control.gains import design_gains
    from ..control.linearize import linearize

    lin = linearize(robot, parse_at(robot, args.at), model=args.model)
    l1, l2, om = _lambdas_or_spec(args, robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return design_gains(lin, l1, l2, omega=om)


REFERENCE_HELP = ("setpoint[:v1,...] (bare: pi/4 on every joint) | sine[:AMP[,PERIOD]] (any n: q_l + AMP "
                  "sin(2 pi t/PERIOD), default 0.1 rad, 4 s) | duffing (n = 1) | exo4 (n = 4) | csv:PATH; "
                  "default: a set-point at the operating point (as every command)")


def reference_from_args(args, design) -> str:
    """``--reference`` as given, or the default every command shares (simulate, analyze, sweep): a set-point
    at the design's operating point, regulation where the controller was designed, written out in full."""
    if getattr(args, "reference", None):
        return args.reference
    return "setpoint:" + ",".join(repr(float(x)) for x in np.asarray(design.q_l, dtype=float).reshape(-1))


def reference_label(spec: str, args=None) -> str:
    """``spec`` for text output: a set-point's values at 4 digits, and "(the operating point)" when it was the
    default (``args.reference`` not given)."""
    from ..report.format import describe_reference

    spec = describe_reference(spec)
    if args is not None and not getattr(args, "reference", None):
        spec += " (the operating point)"
    return spec


JSON_SCHEMA = 1
"""Version of the ``--json`` output, the top-level ``"schema"`` of every JSON object the CLI prints.

Keys are only added within a version; a rename or removal bumps it (CHANGELOG.md records both)."""


def with_schema(payload: dict) -> dict:
    """``payload`` with the top-level ``"schema"`` key every JSON output carries (docs/cli.md)."""
    return {"schema": JSON_SCHEMA, **payload}


def emit(args, payload: dict, text: str) -> None:
    """Print ``payload`` as JSON (with ``"schema"``) under ``--json``, else ``text``."""
    from ..report.format import dumps

    print(dumps(with_schema(payload)) if getattr(args, "json", False) else text)


def emit_error(message: str, kind: str) -> None:
    """An error under ``--json``: one JSON object on stdout, ``{"schema", "error": {"message", "type"}}``."""
    from ..report.format import dumps

    print(dumps(with_schema({"error": {"message": message, "type": kind}})))


def progress_opt(p: argparse.ArgumentParser) -> None:
    """``--progress`` / ``--no-progress``: progress on stderr (default: a bar on a terminal, else a line every 10 s)."""
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress on stderr (default: a bar when stderr is a terminal, else a line every 10 s "
                        "of long work; --no-progress: nothing)")


def show_progress(args) -> bool | None:
    """``--progress`` as given (True/False), or None (decide by whether stderr is a terminal)."""
    return getattr(args, "progress", None)


__all__ = ["JSON_SCHEMA", "NUMBER_LIMITS", "REFERENCE_HELP", "Parser", "add_design_opts", "check_numbers",
           "design_from_args", "emit", "emit_error",
           "floats", "gains_from_args", "json_opt", "lambda_options", "load_robot_arg", "parse_at", "progress_opt",
           "reference_from_args", "reference_label", "robot_arg", "show_progress", "with_schema"]
