"""The ``rfl-codegen`` command line: parse, call the API, print.  No maths here.

Every error a user can cause ends in one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np

from . import __version__
from .errors import RflError

EXAMPLES = {
    "info": "rfl-codegen info exo4 --at operating_point",
    "linearize": "rfl-codegen linearize exo4 --at operating_point --model taylor",
    "gains": "rfl-codegen gains pendulum1 --at operating_point --lambda1 20 --lambda2 100",
    "analyze": "rfl-codegen analyze exo4 --at operating_point --region q=0.1,dq=0.5,ddq=2",
    "generate": "rfl-codegen generate exo4 --out build/gen --precision float",
    "check": "rfl-codegen check generated/",
    "crosscheck": "rfl-codegen crosscheck generated/exo4_double --samples 1000",
    "opcount": "rfl-codegen opcount exo4 --json",
    "simulate": "rfl-codegen simulate exo4 --controller taylor_pd --reference exo4 --sensors exo4 --window 4",
    "reproduce": "rfl-codegen reproduce --out build/reproduce",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2
        self.exit(2, f"rfl-codegen: error: {message}\n")


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(x) for x in text.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise RflError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not vals:
        raise RflError(f"{what}: no values given")
    return vals


def _robot(args):
    from .model import load_robot

    return load_robot(args.robot, base=getattr(args, "base", None), tip=getattr(args, "tip", None))


def robot_arg(p):
    """ROBOT plus the URDF chain selection, for every command that takes a robot."""
    p.add_argument("robot", metavar="ROBOT", help="bundled name, TOML spec or URDF file")
    p.add_argument("--base", help="URDF: base link of the chain (default: the root link)")
    p.add_argument("--tip", help="URDF: tip link of the chain (needed when the tree has several)")


def _at(robot, text: str | None):
    """--at: a configuration name or comma-separated joint values; the spec's design point by default."""
    if text is None:
        text = robot.spec.design.at or ("operating_point" if "operating_point" in robot.spec.configurations else None)
        if text is None:
            return np.zeros(robot.n)
    if text in robot.spec.configurations:
        return text
    if text and (text[0].isalpha() or text[0] == "_") and not text.lower().startswith(("inf", "nan")):
        have = ", ".join(robot.spec.configurations) or "none"
        raise RflError(f"--at: no configuration named {text!r} in {robot.name} (have: {have})")
    vals = _floats(text, "--at")
    if len(vals) != robot.n:
        raise RflError(f"--at: {robot.name} has {robot.n} joints, got {len(vals)} values")
    if not all(np.isfinite(vals)):
        raise RflError("--at: values must be finite")
    return np.array(vals)


def _lambda_options(args):
    """(lambda1, lambda2, omega) as given on the command line, checked; all None if none was given."""
    if args.omega is not None:
        if args.lambda1 is not None or args.lambda2 is not None:
            raise RflError("give either --omega or --lambda1/--lambda2, not both")
        return None, None, _floats(args.omega, "--omega")
    if (args.lambda1 is None) != (args.lambda2 is None):
        raise RflError("--lambda1 and --lambda2 go together")
    if args.lambda1 is not None:
        return _floats(args.lambda1, "--lambda1"), _floats(args.lambda2, "--lambda2"), None
    return None, None, None


def _lambdas(args, robot):
    """(lambda1, lambda2, omega) from the options, falling back to the spec's [design]."""
    given = _lambda_options(args)
    if any(x is not None for x in given):
        return given
    d = robot.spec.design
    if d.lambda1 is None or d.lambda2 is None:
        raise RflError(f"{robot.name} has no [design] lambdas: give --lambda1/--lambda2 or --omega")
    return list(d.lambda1), list(d.lambda2), None


def _emit(args, payload: dict, text: str):
    from .report.format import dumps

    print(dumps(payload) if getattr(args, "json", False) else text)


# ------------------------------------------------------------------ commands


def cmd_info(args):
    from .report.text import info_payload, info_text

    robot = _robot(args)
    q = _at(robot, args.at) if args.at is not None else None
    if isinstance(q, str):
        q = robot.configuration(q)
    dq = np.array(_floats(args.dq, "--dq")) if args.dq else None
    if dq is not None and dq.size != robot.n:
        raise RflError(f"--dq: {robot.name} has {robot.n} joints, got {dq.size} values")
    _emit(args, info_payload(robot, q, dq), info_text(robot, q, dq))


def cmd_linearize(args):
    from .control.linearize import linearize
    from .report.text import linearization_text

    robot = _robot(args)
    lin = linearize(robot, _at(robot, args.at), model=args.model)
    _emit(args, lin.as_dict(), linearization_text(lin))


def _design(args, robot):
    from .control.gains import design_gains
    from .control.linearize import linearize

    lin = linearize(robot, _at(robot, args.at), model=args.model)
    l1, l2, om = _lambdas(args, robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return design_gains(lin, l1, l2, omega=om)


def cmd_gains(args):
    from .report.text import gains_text

    gains = _design(args, _robot(args))
    _emit(args, gains.as_dict(), gains_text(gains))


def cmd_analyze(args):
    from .control.remainder import make_region, parse_region, remainder_bound
    from .control.stability import certify
    from .report.text import analysis_text

    robot = _robot(args)
    gains = _design(args, robot)
    region = parse_region(args.region, robot.n) if args.region else make_region(robot.n)
    if args.samples < 16:
        raise RflError("--samples: at least 16")
    rb = remainder_bound(gains.lin, region, samples=args.samples)
    cert = certify(gains, xi_bar=rb.xi_bar, T=args.T)
    payload = {"gains": gains.as_dict(), "remainder": rb.as_dict(), "certificate": cert.as_dict()}
    _emit(args, payload, analysis_text(gains, rb, cert))


def _add_design_opts(p, model_default="taylor"):
    from .control.linearize import MODELS

    p.add_argument("--at", help="operating point: a configuration name or q1,q2,... (default: the spec's design point)")
    p.add_argument("--model", default=model_default, choices=MODELS, help=f"linear model (default {model_default})")
    p.add_argument("--lambda1", help="Lambda1 diagonal, comma-separated (or one value for all joints)")
    p.add_argument("--lambda2", help="Lambda2 diagonal, comma-separated (or one value for all joints)")
    p.add_argument("--omega", help="per-joint natural frequency w: Lambda1 = 2w, Lambda2 = w^2")


def build_parser() -> argparse.ArgumentParser:
    from .codegen import commands as cg

    parser = _Parser(
        prog="rfl-codegen",
        description="Robust feedback linearization (Taylor-PD) of robot manipulators, emitted as verified C.",
        epilog=("ROBOT is a bundled name (pendulum1, exo4, puma560), a TOML spec or a URDF file "
                "(--base/--tip select the chain). Errors exit with status 2."),
    )
    parser.add_argument("--version", action="version", version=f"rfl-codegen {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def add(name, func, help_text):
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=f"example: {EXAMPLES[name]}")
        p.set_defaults(func=func)
        return p

    p = add("info", cmd_info, "List a robot's joints and parameters; at --at, print M, C dq and G.")
    robot_arg(p)
    p.add_argument("--at", help="configuration name or q1,q2,...")
    p.add_argument("--dq", help="joint velocities for C dq (default zero)")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = add("linearize", cmd_linearize, "The linear model A, B, D, B0 at an operating point (eqs. 3-6).")
    robot_arg(p)
    from .control.linearize import MODELS

    p.add_argument("--at", help="operating point: a configuration name or q1,q2,...")
    p.add_argument("--model", default="taylor", choices=MODELS, help="linear model (default taylor, eq. 6)")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = add("gains", cmd_gains, "PD gains Kp = A Lambda2 - B, Kd = A Lambda1 - D (section 3).")
    robot_arg(p)
    _add_design_opts(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = add("analyze", cmd_analyze, "Stability certificate (section 4) with a remainder bound over a region.")
    robot_arg(p)
    _add_design_opts(p)
    p.add_argument("--region", help="half-widths of the box around O: q=..,dq=..,ddq=.. (a:b:c per joint)")
    p.add_argument("--samples", type=int, default=4096, help="Sobol samples for the remainder estimate")
    p.add_argument("--T", type=float, default=None, help="Gramian window of (28), seconds")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    cg.add_commands(add, _add_design_opts)
    from .sim import commands as simcmd

    simcmd.add_commands(add, _add_design_opts)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except RflError as exc:
        print(f"rfl-codegen: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rfl-codegen: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    raise SystemExit(main())
