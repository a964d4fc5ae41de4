"""``rfl-codegen analyze``: the tracking certificate and its verdict, then the section-4 analysis."""

from __future__ import annotations

import numpy as np

from ..control.registry import described
from ..errors import RflError
from .common import (
    REFERENCE_HELP,
    add_design_opts,
    design_from_args,
    emit,
    floats,
    json_opt,
    load_robot_arg,
    progress_opt,
    reference_from_args,
    robot_arg,
    show_progress,
)


def _starts(args, e0, de0) -> str | None:
    if args.starts is not None and (e0 is not None or de0 is not None):
        raise RflError("--starts: a start off the reference is given by --e0/--de0; give one or the other")
    return args.starts


def cmd_analyze(args):
    from ..certify import certify_tracking
    from ..control.registry import controller
    from ..control.remainder import make_region, parse_region, remainder_bound
    from ..control.stability import certify
    from ..model.uncertain import parse_uncertainty
    from ..report.text import tracking_payload, tracking_text

    robot = load_robot_arg(args)
    design = design_from_args(args, robot)
    ctrl = args.controller
    controller(ctrl)
    design.require(ctrl)
    unc = parse_uncertainty(args.uncertainty)
    if not (args.budget > 0 and np.isfinite(args.budget)):
        raise RflError("--budget: seconds must be a finite number > 0")
    if args.samples < 16:
        raise RflError("--samples: at least 16")
    if args.T is not None and not (args.T > 0 and np.isfinite(args.T)):
        raise RflError("--T: the Gramian window must be a finite number of seconds > 0")
    if args.region:  # a key named twice is refused, every value finite and within any joint's range
        from ..validate import finite_values, keyvals

        for k, v in keyvals(args.region, "--region", ("q", "dq", "ddq"), "q=0.1,dq=0.5,ddq=2").items():
            finite_values(floats(v.replace(":", ","), f"--region {k}"), f"--region {k}")
    user_region = parse_region(args.region, robot.n) if args.region else None
    reference = reference_from_args(args, design)  # the default every command shares: a set-point at O
    e0 = floats(args.e0, "--e0") if args.e0 else None
    de0 = floats(args.de0, "--de0") if args.de0 else None
    from .. import progress

    if args.ts is not None:
        return _analyze_sampled(args, design, ctrl, reference, unc, user_region, e0, de0)
    if args.sensors is not None or args.delay:
        raise RflError("--sensors and --delay describe the sampled-data loop: give --ts too")
    # one step for the certificate; the amplitude search, when it fails, adds up to 7 more
    with progress.ambient(1, "analyze", "step", show_progress(args)):
        tc = certify_tracking(design, ctrl, reference, uncertainty=unc, region=user_region, budget=args.budget,
                              e0=e0, de0=de0, starts=_starts(args, e0, de0))
    # the sampled search of the remainder eps_f over the box the certificate covers (or the user's box)
    p = design.lin.point
    if tc.region is not None:
        hw = {k: np.maximum(np.asarray(tc.region[k]["hi"]) - c, c - np.asarray(tc.region[k]["lo"]))
              for k, c in (("q", p.q_l), ("dq", p.dq_l), ("ddq", p.ddq_l))}
        sregion = make_region(robot.n, **hw)
    else:
        sregion = user_region or make_region(robot.n)
    if controller(ctrl).taylor:
        gains = design.gains[ctrl]
        sampled = remainder_bound(gains.lin, sregion, samples=args.samples)
        cert = certify(gains, xi_bar=tc.eta_norm_upper, T=args.T)
    else:  # computed torque: the section-4 analysis of its own loop, e'' + L1 e' + L2 e = -eta
        gains, sampled = None, None
        n = robot.n
        Z = np.zeros((n, n))
        cert = certify(A=np.eye(n), B=Z, D=Z, Kp=design.lambda2, Kd=design.lambda1, xi_bar=tc.eta_norm_upper,
                       T=args.T)
    emit(args, tracking_payload(tc, sampled, cert, gains), tracking_text(tc, sampled, cert, gains))
    return 0


def _analyze_sampled(args, design, ctrl, reference, unc, user_region, e0, de0):
    """``analyze --ts``: the certificate of the sampled-data loop (rfl_codegen.certify.sampled)."""
    from .. import progress
    from ..certify import certify_sampled
    from ..control.registry import controller
    from ..report.text import tracking_payload, tracking_text
    from ..sim.sensors import preset

    if not (np.isfinite(args.ts) and args.ts > 0):
        raise RflError("--ts: the controller period must be a finite number of seconds > 0")
    if e0 is not None or de0 is not None:
        raise RflError("--e0/--de0: the sampled-data certificate (--ts) starts on the reference only, for now")
    if not controller(ctrl).taylor:
        raise RflError(f"--ts: the sampled-data certificate covers the Taylor-PD variants, not {ctrl} (for now)")
    sensors = args.sensors or "ideal"
    preset(sensors)  # an unknown name fails here, before any work
    with progress.ambient(1, "analyze", "step", show_progress(args)):
        tc = certify_sampled(design, args.ts, sensors, 1 if args.delay else 0, ctrl, reference, uncertainty=unc,
                             region=user_region, budget=args.budget)
    gains = design.gains[ctrl]
    emit(args, tracking_payload(tc, None, None, gains), tracking_text(tc, None, None, gains))
    return 0


def register(add) -> None:
    """Add ``analyze`` with ``add(name, func, help) -> parser``."""
    p = add("analyze", cmd_analyze,
            "Certify tracking: a guaranteed per-joint error bound for a controller, reference and parameter "
            "uncertainty (rigorous interval bound of the remainder along the closed loop), then the section-4 "
            "analysis (ranks, Gramians, Lyapunov and Riccati) with its bounds computed from that bound.")
    robot_arg(p)
    add_design_opts(p, model=False)  # each controller is certified on its own linear model: --controller
    p.add_argument("--controller", default="taylor_pd",
                   help=f"one of {described()} (default taylor_pd, eq. 8)")
    p.add_argument("--reference", help=REFERENCE_HELP)
    p.add_argument("--uncertainty", help="plant parameter box: mass=REL (each link's mass, first and second "
                                         "moments scaled by its own factor in [1-REL, 1+REL]), payload=KG "
                                         "(a point mass up to KG at the tip), viscous=C (an extra viscous friction "
                                         "in [0, C] N m s/rad added to each joint's, independently; as for sweep)")
    p.add_argument("--region", help="a box around O to check the certified region against: q=..,dq=..,ddq=.. "
                                    "(a:b:c per joint); checked, not trusted")
    p.add_argument("--e0", help="a start off the reference: |e(0)| per joint, rad (one value or n; default 0)")
    p.add_argument("--de0", help="a start off the reference: |de(0)| per joint, rad/s (one value or n; default 0)")
    p.add_argument("--ts", type=float, default=None,
                   help="certify the sampled-data loop instead: the controller every TS seconds (e.g. 1e-4), its "
                        "torque held; with --sensors and --delay the loop simulate runs")
    p.add_argument("--sensors", default=None,
                   help="with --ts: the sensor chain, ideal | pendulum | exo4 (as simulate --sensors; default ideal)")
    p.add_argument("--delay", action="store_true",
                   help="with --ts: the rig's one-sample computation delay (as simulate --delay)")
    p.add_argument("--budget", type=float, default=120.0,
                   help="wall-time seconds for the whole certificate, every argument and the amplitude search "
                        "included (default 120); when it runs out first the verdict is 'budget spent'")
    p.add_argument("--starts", choices=("reference", "reference_t0"), default=None,
                   help="the start set to prove: reference (default: on the reference at any time, every phase of "
                        "a periodic reference) or reference_t0 (on the reference at its t = 0 only, the paper's run)")
    p.add_argument("--samples", type=int, default=4096, help="Sobol samples of the sampled remainder search")
    p.add_argument("--T", type=float, default=None, help="Gramian window of (28), seconds")
    progress_opt(p)
    json_opt(p)


__all__ = ["cmd_analyze", "register"]
