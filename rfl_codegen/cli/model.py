"""Commands on the model and its design: info, linearize, gains (analyze is in :mod:`.analyze`)."""

from __future__ import annotations

import numpy as np

from ..errors import RflError
from .common import add_design_opts, emit, floats, gains_from_args, json_opt, load_robot_arg, parse_at, robot_arg


def cmd_info(args):
    from ..report.text import info_payload, info_text

    robot = load_robot_arg(args)
    q = parse_at(robot, args.at) if args.at is not None else None
    if isinstance(q, str):
        q = robot.configuration(q)
    dq = np.array(floats(args.dq, "--dq")) if args.dq else None
    if dq is not None and dq.size != robot.n:
        raise RflError(f"--dq: {robot.name} has {robot.n} joints, got {dq.size} values")
    emit(args, info_payload(robot, q, dq), info_text(robot, q, dq))


def cmd_linearize(args):
    from ..control.linearize import linearize
    from ..report.text import linearization_text

    robot = load_robot_arg(args)
    lin = linearize(robot, parse_at(robot, args.at), model=args.model)
    emit(args, lin.as_dict(), linearization_text(lin))


def cmd_gains(args):
    from ..report.text import gains_text

    gains = gains_from_args(args, load_robot_arg(args))
    emit(args, gains.as_dict(), gains_text(gains))


def register(add) -> None:
    """Add info, linearize and gains with ``add(name, func, help) -> parser``."""
    p = add("info", cmd_info, "List a robot's joints and parameters; at --at, print M, C dq and G.")
    robot_arg(p)
    p.add_argument("--at", help="configuration name or q1,q2,...")
    p.add_argument("--dq", help="joint velocities for C dq (default zero)")
    json_opt(p)

    p = add("linearize", cmd_linearize, "The linear model A, B, D, B0 at an operating point (eqs. 3-6).")
    robot_arg(p)
    add_design_opts(p, lambdas=False)
    json_opt(p)

    p = add("gains", cmd_gains, "PD gains Kp = A Lambda2 - B, Kd = A Lambda1 - D (section 3).")
    robot_arg(p)
    add_design_opts(p)
    json_opt(p)
