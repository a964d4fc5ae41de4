"""Commands ``simulate`` and ``reproduce``."""

from __future__ import annotations

import tempfile

import numpy as np

from ..codegen.options import PRECISIONS
from ..control.registry import CONTROLLERS, described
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
    reference_label,
    robot_arg,
    show_progress,
)

REPRODUCE_RUNS = 24  # reproduce()'s 23 simulations and its certificate: the progress bar's length (tests/test_sim.py)


PLOT_FORMATS = ("png", "pdf", "svg", "eps", "ps")


def _positive(x, what, allow_none=False):
    if x is None and allow_none:
        return
    if x is None or not (np.isfinite(x) and x > 0):
        raise RflError(f"{what}: must be a finite number > 0, got {x}")


def check_sim_args(args) -> None:
    """The simulate options a user can get wrong, refused before any work (one line each)."""
    from ..fsatomic import writable_file

    for what, x, opt in (("--t-end", args.t_end, False), ("--dt", args.dt, False), ("--ts", args.ts, True),
                         ("--mismatch", args.mismatch, True), ("--k", args.k, False),
                         ("--window", args.window, True)):
        _positive(x, what, opt)
    if args.q0 and not all(np.isfinite(floats(args.q0, "--q0"))):
        raise RflError(f"--q0: values must be finite, got {args.q0!r}")
    kind, _, rest = (args.reference or "").partition(":")
    if kind != "csv" and rest and not all(np.isfinite(floats(rest, "--reference"))):
        raise RflError(f"--reference: values must be finite, got {args.reference!r}")
    if args.plot:
        from ..report.plots import require_matplotlib

        require_matplotlib("--plot")  # the plots extra: one line before the run, not a traceback after it
        writable_file(args.plot, "--plot", PLOT_FORMATS)
    if getattr(args, "csv", None):
        writable_file(args.csv, "--csv")


def cmd_simulate(args):
    from ..control.laws import controller_function
    from ..sim.compiled import nominal_params, plant_robot
    from ..sim.metrics import mean_abs, mse
    from ..sim.plant import describe_plant, parse_plant
    from ..sim.references import make_reference
    from ..sim.sensors import preset
    from ..sim.simulate import SimConfig, external_law, reference_grid, simulate

    check_sim_args(args)
    robot = load_robot_arg(args)
    if args.controller not in CONTROLLERS:
        raise RflError(f"--controller: unknown {args.controller!r} (use: {', '.join(CONTROLLERS)})")
    if args.plant is not None and args.mismatch is not None:
        raise RflError("give either --plant or --mismatch (the same as --plant mass=F), not both")
    p = parse_plant(args.plant, robot.n) if args.plant is not None else nominal_params(robot.n)
    if args.mismatch is not None:
        p[: robot.n] = args.mismatch
    design = design_from_args(args, robot)
    plant = plant_robot(robot, p)
    plant_desc = describe_plant(p, robot.n)
    q0 = floats(args.q0, "--q0") if args.q0 else None
    if q0 is not None and len(q0) != robot.n:
        raise RflError(f"--q0: {robot.name} has {robot.n} joints, got {len(q0)} values")
    cfg = SimConfig(t_end=args.t_end, dt=args.dt, Ts=args.ts, sensors=preset(args.sensors),
                    saturate=not args.no_saturate, q0=q0, dq0=[0.0] * robot.n if q0 is not None else None,
                    delay=1 if args.delay else 0)
    if not args.series_dt >= 0:
        raise RflError("--series-dt: must be >= 0")
    cfg.steps()  # the configuration's errors before any work
    cfg.progress = show_progress(args)
    reference = reference_from_args(args, design)
    ref = make_reference(reference, reference_grid(cfg), robot.n, robot.name, q_l=design.q_l)
    ref_text = reference_label(reference, args)
    mode = "python"
    with tempfile.TemporaryDirectory(prefix="rfl-sim-") as tmp:
        if args.sil or args.sil_api:
            from ..codegen.build import CLibrary, compile_shared, load_manifest
            from ..codegen.emit import generate
            from ..codegen.options import GenOptions

            opts = GenOptions(precision=args.precision, controllers=(args.controller,), plant=False)
            _, pkg = generate(design, f"{tmp}/gen", opts)
            if args.sil:
                res = simulate(plant, external_law(pkg, f"{tmp}/ext", args.controller), ref, cfg, mode="sil")
                mode = "sil"
            else:
                lib = CLibrary(compile_shared(pkg, f"{tmp}/b"), load_manifest(pkg))
                res = simulate(plant, None, ref, cfg, mode="sil-api", clib=lib, c_name=args.controller)
                mode = "sil-api"
        else:
            res = simulate(plant, controller_function(design, args.controller), ref, cfg)
    m = mse(res.e, res.t, k=args.k, last=args.window)
    u = mean_abs(res.tau, res.t, last=args.window)
    payload = {
        "robot": robot.name, "controller": args.controller,
        "reference": reference if reference.startswith("setpoint") else ref.name, "mode": mode,
        "precision": args.precision if mode != "python" else "double", "t_end": args.t_end, "dt": args.dt,
        "Ts": cfg.Ts or cfg.dt, "sensors": args.sensors, "delay": cfg.delay,
        "mismatch_mass_scale": float(p[0]) if np.all(p[: robot.n] == p[0]) else None,
        "plant": {"mass": p[: robot.n], "payload": float(p[robot.n]), "viscous": p[robot.n + 1:]},
        "window_s": args.window, "k": args.k, "mse": m, "mean_abs_tau": u,
        "max_abs_e": np.max(np.abs(res.e), axis=0), "saturated_fraction": float(np.mean(np.any(res.tau != res.tau_cmd, axis=1))),
        "wall_time_s": res.wall_time,
    }
    if res.status is not None:
        payload["bad_status_count"] = int(np.sum(res.status < 0))
    payload["joints"] = robot.joint_names
    if args.json:
        payload["series_dt"], payload["series"] = _series(res, args.series_dt)
    win = f"last {args.window:g} s" if args.window else "whole run"
    text = "\n".join([
        f"{robot.name}: {args.controller} tracking {ref_text} for {args.t_end:g} s ({mode}, dt {args.dt:g} s, "
        f"Ts {cfg.Ts or cfg.dt:g} s, sensors {args.sensors}{', one-period delay' if cfg.delay else ''}, "
        f"{plant_desc})",
        f"MSE [rad^2] (k = {args.k:g}, {win}):   " + "  ".join(f"{x:.4g}" for x in m),
        f"mean |tau| [N m] ({win}): " + "  ".join(f"{x:.4g}" for x in u),
        "max |e| [rad]:             " + "  ".join(f"{x:.4g}" for x in payload["max_abs_e"]),
        f"saturated {100 * payload['saturated_fraction']:.1f}% of periods; wall time {res.wall_time:.2f} s",
    ])
    if args.plot:
        from ..report.plots import plot_runs
        from ..report.reproduce import Run

        plot_runs(args.plot, [Run(args.controller, res)], f"{robot.name}: {args.controller} tracking {ref_text} "
                  f"({mode}, sensors {args.sensors}, {plant_desc})", robot=plant)
        text += f"\nplot: {args.plot}"
    if args.csv:
        _write_csv(args.csv, _series(res, args.series_dt)[1], robot.joint_names)
        text += f"\ncsv: {args.csv}"
    emit(args, payload, text)
    return 0


SERIES = ("q_d", "q", "e", "tau_cmd", "tau")


def _series(res, every: float):
    """The run's time series for ``--json``, every ``every`` seconds (0: every controller period)."""
    Ts = float(res.t[1] - res.t[0]) if res.t.size > 1 else 1.0
    stride = max(1, int(round(every / Ts))) if every > 0 else 1
    idx = np.arange(0, res.t.size, stride)
    out = {"t": res.t[idx]}
    for k in SERIES:
        out[k] = getattr(res, k)[idx]
    return stride * Ts, out


def _write_csv(path, series: dict, names) -> None:
    """The ``series`` of :func:`_series`: t, then q_d, q, e, tau_cmd, tau per joint (columns ``<quantity>_<joint>``)."""
    import csv

    cols = [series[k] for k in SERIES]
    try:
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t"] + [f"{k}_{nm}" for k in SERIES for nm in names])
            for i, t in enumerate(series["t"]):
                w.writerow([repr(float(t))] + [repr(float(c[i, j])) for c in cols for j in range(len(names))])
    except OSError as exc:
        raise RflError(f"--csv: {path}: {exc.strerror}") from None


def cmd_reproduce(args):
    from ..fsatomic import writable_folder
    from ..report.plots import require_matplotlib

    require_matplotlib("reproduce (its figures)")
    writable_folder(args.out, "--out")
    from .. import progress
    from ..report.reproduce import reproduce

    with progress.ambient(REPRODUCE_RUNS, "reproduce", "run", show_progress(args)):
        path = reproduce(args.out)
    print(f"wrote {path} and its figures")
    return 0


def register(add) -> None:
    """Add simulate and reproduce with ``add(name, func, help) -> parser``."""
    p = add("simulate", cmd_simulate, "Closed-loop simulation of the nonlinear robot (RK4, sensors, ZOH, saturation).")
    robot_arg(p)
    p.add_argument("--controller", default="taylor_pd", help=f"one of {described()} (default taylor_pd)")
    p.add_argument("--reference", default=None, help=REFERENCE_HELP)
    p.add_argument("--t-end", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--dt", type=float, default=1e-4, help="RK4 step, seconds (default 1e-4, the paper's)")
    p.add_argument("--ts", type=float, default=None, help="controller period, a multiple of --dt (default --dt)")
    p.add_argument("--sensors", default="ideal", help="ideal | pendulum | exo4 (the paper's sensor chains)")
    p.add_argument("--delay", action="store_true",
                   help="the rig's one-sample computation delay: the torque computed from the measurement at t_k "
                        "is applied on [t_k+1, t_k+2) (the first period applies the one from t_0)")
    p.add_argument("--plant", help="the simulated plant, a point of the box analyze and sweep --uncertainty "
                                   "describe: mass=S (or S1,...,Sn: link i's mass, first and second moments "
                                   "x S_i), payload=KG (a point mass at the tip), viscous=C (or C1,...,Cn: extra "
                                   "N m s/rad per joint); e.g. the sweep's worst sample, which it prints "
                                   "(default: the model itself)")
    p.add_argument("--mismatch", type=float, default=None, help="the same as --plant mass=MISMATCH")
    p.add_argument("--no-saturate", action="store_true", help="ignore the spec's torque limits")
    p.add_argument("--q0", help="initial joint positions (default: the reference at t = 0)")
    add_design_opts(p, model=False)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--sil", action="store_true", help="the generated C (CasADi part) in the loop, double")
    g.add_argument("--sil-api", action="store_true", help="the generated C API through ctypes (any precision)")
    p.add_argument("--precision", default="double", choices=PRECISIONS, help="for --sil-api")
    p.add_argument("--k", type=float, default=100.0, help="MSE scaling factor (the paper's k = 100)")
    p.add_argument("--window", type=float, default=None, help="metrics over the last WINDOW seconds")
    p.add_argument("--plot", help="write a PNG: position, error and torque per joint, with the limits")
    p.add_argument("--csv", help="write the time series (every --series-dt seconds) to this CSV file")
    p.add_argument("--series-dt", type=float, default=0.01,
                   help="--json and --csv: time series every SERIES_DT seconds (default 0.01; 0 = every "
                        "controller period)")
    progress_opt(p)
    json_opt(p)

    p = add("reproduce", cmd_reproduce, "Reproduce the paper's experiments in simulation: report.md plus figures.")
    p.add_argument("--out", default="build/reproduce", help="output folder (default build/reproduce)")
    progress_opt(p)


__all__ = ["REPRODUCE_RUNS", "SERIES", "cmd_reproduce", "cmd_simulate", "register"]
