"""Command ``sweep``: a robustness campaign of compiled closed-loop runs over sampled parameter errors."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from ..control.registry import CONTROLLERS
from ..errors import RflError
from .common import (
    REFERENCE_HELP,
    add_design_opts,
    design_from_args,
    emit,
    json_opt,
    load_robot_arg,
    progress_opt,
    reference_from_args,
    robot_arg,
    show_progress,
)


def _check_out(path: str) -> Path:
    """``--out`` can be a folder we write into, checked without creating anything."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise RflError(f"--out: {p} exists and is not a folder")
        if not os.access(p, os.W_OK | os.X_OK):
            raise RflError(f"--out: folder {p} is not writable")
        return p
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise RflError(f"--out: cannot create {p} ({parent} is not a writable folder)")
    return p


def _finite_positive(x, what, allow_none=False):
    if x is None and allow_none:
        return
    if x is None or not (math.isfinite(x) and x > 0):
        raise RflError(f"{what}: must be a finite number > 0, got {x}")


def _figure_needs() -> str | None:
    """None when errors.png can be drawn; else why not (matplotlib is the plots extra), also warned on stderr
    before the campaign: the campaign's results do not need it, so the sweep runs and says so."""
    from ..report.plots import require_matplotlib

    try:
        require_matplotlib("errors.png")
    except RflError as exc:
        print(f"rfl-codegen: warning: {exc}; the sweep runs without its figure", file=sys.stderr)
        return str(exc)
    return None


def cmd_sweep(args):
    from ..sim import sweep as sw
    from ..sim import sweep_certs

    # every user error before any work and before anything is written
    unc = sw.parse_sweep_uncertainty(args.uncertainty)
    ctrls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not ctrls:
        raise RflError("--controllers: give at least one (e.g. taylor_pd,computed_torque)")
    for c in ctrls:
        if c not in CONTROLLERS:
            raise RflError(f"--controllers: unknown {c!r} (use: {', '.join(CONTROLLERS)})")
    if len(set(ctrls)) != len(ctrls):
        raise RflError(f"--controllers: a controller named twice in {args.controllers!r}")
    if args.samples < 1:
        raise RflError(f"--samples: at least 1, got {args.samples}")
    if args.seed < 0:
        raise RflError(f"--seed: must be >= 0, got {args.seed}")
    if args.workers is not None and args.workers < 1:
        raise RflError(f"--workers: at least 1, got {args.workers}")
    for what, x, opt in (("--t-end", args.t_end, False), ("--dt", args.dt, False), ("--ts", args.ts, True),
                         ("--window", args.window, True), ("--cert-budget", args.cert_budget, False)):
        _finite_positive(x, what, opt)
    out = _check_out(args.out)
    no_figure = _figure_needs()
    robot = load_robot_arg(args)
    design = design_from_args(args, robot)
    client = sw.connect(args.scheduler) if args.scheduler else None
    try:
        spec, P, ctx = sw.prepare(design, ctrls, unc, args.samples, args.seed,
                                  reference=reference_from_args(args, design),
                                  sensors=args.sensors, t_end=args.t_end, dt=args.dt, Ts=args.ts, window=args.window,
                                  saturate=not args.no_saturate, method=args.sampling)
        # the certificates run beside the runs (forked processes) and are cached (rfl_codegen.sim.sweep_certs)
        pending = None if args.no_certificate else sweep_certs.start(design, spec, args.cert_budget,
                                                                     concurrent=client is None)
        try:
            res = sw.run_sweep(spec, P, ctx, out, workers=args.workers, client=client,
                               progress_bar=show_progress(args))
            certs = None if pending is None else pending.result()
        finally:
            if pending is not None:
                pending.close()
    finally:
        if client is not None:
            client.close()
    summ = sw.summary(res, certs)
    worst = _worst_runs(args, res, summ)
    from ..report.format import dumps

    (out / "summary.json").write_text(dumps({"schema": sw.SCHEMA, "sweep": spec.as_dict(), "summary": summ}) + "\n")
    fig = None if no_figure else sw.plot(res, summ, out / "errors.png")
    fig_text = f"not drawn ({no_figure})" if no_figure else str(fig)
    text = sw.summary_text(res, summ) + "".join(f"\nworst run of {c}, reproduced: {cmd}" for c, cmd in worst.items())
    text += f"\nresults: {out / 'runs.csv'}; figure: {fig_text}"
    payload = {"robot": spec.robot, "joints": spec.joints, "sweep": spec.as_dict(), "summary": summ,
               "runs_csv": str(out / "runs.csv"), "figure": fig and str(fig), "runs": len(res.rows), "ran": res.ran,
               "wall_time_s": res.wall_time, "cpu_time_s": res.cpu_time, "where": res.where}
    emit(args, payload, text)
    return 0


def _worst_runs(args, res, summ) -> dict[str, str]:
    """Per controller: the ``simulate`` command line that runs its worst sample again (the same plant, to the
    last digit, with the campaign's reference, sensors, timing and design); also ``summ[c]["worst_plant"]``."""
    import shlex

    from ..sim.plant import plant_text

    sp = res.spec
    n = len(sp.joints)
    cols = res.columns
    par = slice(cols.index(f"s_{sp.joints[0]}"), cols.index(f"c_{sp.joints[-1]}") + 1)
    common = [args.robot]
    for opt in ("base", "tip", "at", "lambda1", "lambda2", "omega"):
        if getattr(args, opt, None) is not None:
            common += [f"--{opt}", getattr(args, opt)]
    common += ["--reference", sp.reference, "--sensors", sp.sensors, "--t-end", f"{sp.t_end!r}", "--dt", f"{sp.dt!r}"]
    if args.ts is not None:
        common += ["--ts", f"{args.ts!r}"]
    if sp.window is not None:
        common += ["--window", f"{sp.window!r}"]
    if not sp.saturate:
        common.append("--no-saturate")
    out = {}
    for c, d in summ.items():
        row = next(r for r in res.rows if r[1] == c and r[0] == d["worst_sample"])
        d["worst_plant"] = plant_text(row[par], n)
        words = ["rfl-codegen", "simulate", *common, "--controller", c, "--plant", d["worst_plant"]]
        out[c] = " ".join(shlex.quote(str(w)) for w in words)
    return out


def register(add) -> None:
    """Add ``sweep`` with ``add(name, func, help) -> parser``."""
    p = add("sweep", cmd_sweep,
            "A robustness campaign: the compiled closed loop run over Sobol (or Latin-hypercube) samples of the "
            "plant's parameter errors, per controller; per-run max |e_j|, MSE, peak torque and time saturated to "
            "DIR/runs.csv (a restart resumes), a summary table, DIR/errors.png and the certificate's bound beside "
            "the worst case.")
    robot_arg(p)
    p.add_argument("--controllers", default="taylor_pd,computed_torque",
                   help="comma-separated (default taylor_pd,computed_torque); every sample runs under each")
    p.add_argument("--uncertainty", default="mass=0.2",
                   help="the sampled box: mass=REL (each link's mass, first and second moments scaled by its own "
                        "factor in [1-REL, 1+REL], as analyze --uncertainty), payload=KG (a point mass in [0, KG] at "
                        "the tip), viscous=F (an extra viscous friction in [0, F] N m s/rad on each joint); "
                        "default mass=0.2")
    p.add_argument("--samples", type=int, default=64, help="parameter samples (default 64); runs = samples x controllers")
    p.add_argument("--sampling", default="sobol", choices=("sobol", "lhs"),
                   help="scrambled Sobol (default) or Latin hypercube")
    p.add_argument("--seed", type=int, default=0, help="seed of the samples (default 0): same seed, same results")
    p.add_argument("--reference", default=None, help=REFERENCE_HELP)
    p.add_argument("--sensors", default="ideal", help="ideal | pendulum | exo4 (as for simulate)")
    p.add_argument("--t-end", type=float, default=10.0, help="seconds per run (default 10)")
    p.add_argument("--dt", type=float, default=1e-4, help="RK4 step, seconds (default 1e-4)")
    p.add_argument("--ts", type=float, default=None, help="controller period, a multiple of --dt (default --dt)")
    p.add_argument("--window", type=float, default=None, help="MSE over the last WINDOW seconds (default: whole run)")
    p.add_argument("--no-saturate", action="store_true", help="ignore the spec's torque limits")
    add_design_opts(p, model=False)
    p.add_argument("--out", required=True, help="folder of runs.csv, sweep.json, summary.json, errors.png")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local processes (default: one per core)")
    g.add_argument("--scheduler", help="tcp://HOST:PORT of a Dask distributed scheduler (pip install "
                                       "'rfl_codegen[cluster]')")
    p.add_argument("--no-certificate", action="store_true",
                   help="skip the tracking certificate for the uncertainty box (certify_tracking)")
    p.add_argument("--cert-budget", type=float, default=10.0, help="seconds per controller for the certificate "
                                                                    "(default 10)")
    progress_opt(p)
    json_opt(p)


__all__ = ["cmd_sweep", "register"]
