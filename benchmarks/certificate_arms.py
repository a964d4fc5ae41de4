"""The tracking certificate on real arms at a set-point (issue 20 item 2): verdict, bound, simulated worst, seconds.

Per arm and uncertainty: the certificate ``certify_tracking`` (what ``rfl-codegen analyze`` runs; by default the
small-gain and equilibrium arguments, ``--analyze`` adds the orbit argument as ``analyze`` does), the boxes its inertia
solves needed, and the worst |e_j| simulated (the compiled loop of ``sweep``, 0.1 ms, exact state feedback, start
on the reference) over the vertex plants of the mass box (all of them up to 64, else 64 of them) and a Sobol sample
of interior plants.  A certified bound below a simulated error is a soundness failure and stops the run.

The machine is shared: a fixed single-threaded reference workload is timed before the table and after each
row, and each row's time is also given in units of it (seconds / baseline seconds), so runs under different
loads compare.

Run: ``python benchmarks/certificate_arms.py [--analyze] [--budget S] [--arms puma560,ur5,planar3,panda]
[--controllers taylor_pd,computed_torque] [--uncertainties none,mass=0.05]``.
The UR5 and the Panda come from example-robot-data (installed with pinocchio) through design files written to
a temporary directory; without it their rows say so.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rfl_codegen import load_robot
from rfl_codegen.certify import tracking as cm
from rfl_codegen.control.design import make_design
from rfl_codegen.model.uncertain import parse_uncertainty
from rfl_codegen.sim.sweep import SweepUncertainty, prepare, run_batch, sample_params

ROOT = Path(__file__).resolve().parents[1]
#: the certificate is for the continuous loop; the simulation holds the torque for each 0.1 ms step
ZOH = 1e-5

def baseline() -> float:
    """Seconds of a fixed single-threaded workload (numpy small-matrix products and a Python loop)."""
    rng = np.random.default_rng(0)
    A = rng.normal(size=(64, 6, 6))
    t0 = time.perf_counter()
    acc = 0.0
    for _ in range(3000):
        A = np.tanh(A @ A) * 0.5
        acc += float(A[0, 0, 0])
    for i in range(200000):
        acc += i * 1e-9
    return time.perf_counter() - t0


def erd() -> Path | None:
    try:
        import pinocchio
    except ImportError:
        return None
    for parent in Path(pinocchio.__file__).resolve().parents:
        cand = parent / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if cand.exists():
            return cand
    return None


def design_file(tmp: Path, name: str, urdf: Path, at: list[float], tip: str | None = None) -> Path:
    p = tmp / f"{name}.rfl.toml"
    lines = [f'robot = "{urdf}"'] + ([f'tip = "{tip}"'] if tip else [])
    lines += ["", "[design]", f"at = [{', '.join(repr(float(x)) for x in at)}]", "omega = 10"]
    p.write_text("\n".join(lines) + "\n")
    return p


def arms(tmp: Path) -> dict:
    """name -> (robot source or None, the reason it is missing)."""
    out = {"puma560": ("puma560", ""), "planar3": (str(ROOT / "examples" / "planar3.toml"), "")}
    base = erd()
    if base is None:
        out["ur5"] = out["panda"] = (None, "example-robot-data not installed (pip install pin)")
        return out
    out["ur5"] = (str(design_file(tmp, "ur5", base / "ur_description/urdf/ur5_robot.urdf",
                                  [0.0, -np.pi / 2, np.pi / 2, 0.0, np.pi / 2, 0.0])), "")
    out["panda"] = (str(design_file(tmp, "panda", base / "panda_description/urdf/panda.urdf",
                                    [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], tip="panda_hand")), "")
    return out


def plants(n: int, mass: float, interior: int, seed: int = 0) -> np.ndarray:
    """(k, 2n + 1) sweep parameters (s, m_p, c): vertices of the mass box (all up to 64, else a random 64) and
    ``interior`` Sobol points; the nominal plant alone without uncertainty."""
    if mass == 0:
        return np.concatenate([np.ones(n), np.zeros(n + 1)])[None]
    if 2**n <= 64:
        V = np.array(list(itertools.product([1 - mass, 1 + mass], repeat=n)))
    else:
        rng = np.random.default_rng(seed)
        V = np.vstack([np.full(n, 1 - mass), np.full(n, 1 + mass),
                       1 + mass * (2 * rng.integers(0, 2, (62, n)) - 1)])
    V = np.hstack([V, np.zeros((V.shape[0], n + 1))])
    return np.vstack([V, sample_params(n, SweepUncertainty(mass=mass), interior, seed)])


def sim_worst(design, reference: str, mass: float, t_end: float, interior: int,
              controller: str = "taylor_pd") -> tuple[np.ndarray, int]:
    """Worst |e_j| over the plants of :func:`plants`, by the sweep's compiled loop (no saturation)."""
    n = design.robot.n
    spec, _, ctx = prepare(design, [controller], SweepUncertainty(mass=mass), 1, 0, reference=reference,
                           sensors="ideal", t_end=t_end, saturate=False)
    P = plants(n, mass, interior)
    rows, _ = run_batch(ctx, [(i, controller, list(p)) for i, p in enumerate(P)])
    E = np.array([r[2 + P.shape[1]: 2 + P.shape[1] + n] for r in rows], dtype=float)
    return E.max(axis=0), P.shape[0]


def fmt(x) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in np.asarray(x)) + "]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--analyze", action="store_true", help="the orbit argument too, as analyze runs it")
    ap.add_argument("--budget", type=float, default=30.0, help="the certificate's budget per row, s (default 30)")
    ap.add_argument("--arms", default="puma560,ur5,planar3,panda")
    ap.add_argument("--interior", type=int, default=8, help="Sobol interior plants per uncertain row (default 8)")
    ap.add_argument("--t-end", type=float, default=3.0, help="simulated seconds per plant (default 3)")
    ap.add_argument("--controllers", default="taylor_pd",
                    help="comma-separated laws, one row each (default taylor_pd; e.g. taylor_pd,computed_torque)")
    ap.add_argument("--uncertainties", help="comma-separated subset of each arm's rows to run (none, mass=0.01, ...)")
    args = ap.parse_args(argv)
    # the acceptance rows of issue 20 (mass=0.1, planar3 0.05), a smaller box that the small-gain argument does close,
    # and the half box the equilibrium argument closes on the 6- and 7-joint arms
    cases = {"puma560": ["", "mass=0.02", "mass=0.05", "mass=0.1"], "ur5": ["", "mass=0.01", "mass=0.05", "mass=0.1"],
             "planar3": ["", "mass=0.01", "mass=0.05"], "panda": ["", "mass=0.01", "mass=0.05", "mass=0.1"]}
    b0 = baseline()
    what = "small gain, equilibrium and orbit (analyze)" if args.analyze else "small gain and equilibrium"
    print(f"baseline workload: {b0:.2f} s; arguments: {what}"
          f", budget {args.budget:g} s")
    print()
    print("| arm | law | uncertainty | verdict | |e_j| bound [rad] | simulated worst |e_j| (plants) | bound / worst | "
          "inertia boxes (bisected) | seconds | baseline s | seconds / baseline |")
    print("|---|---|---|---|---|---|---|---|--:|--:|--:|")
    unsound = False
    with tempfile.TemporaryDirectory() as tmp:
        table = arms(Path(tmp))
        for name in args.arms.split(","):
            src, why = table[name]
            for unc_text, law in itertools.product(cases[name], args.controllers.split(",")):
                label = unc_text or "none"
                if args.uncertainties and label not in args.uncertainties.split(","):
                    continue
                if src is None:
                    print(f"| {name} | {law} | {label} | not run: {why} | | | | | | | |")
                    continue
                robot = load_robot(src)
                design = make_design(robot)
                reference = "setpoint:" + ",".join(repr(float(x)) for x in design.lin.point.q_l)
                unc = parse_uncertainty(unc_text) if unc_text else None
                t0 = time.perf_counter()
                tc = cm.certify_tracking(design, law, reference, uncertainty=unc, budget=args.budget,
                                         orbit=args.analyze, find_amplitude=False)
                sec = time.perf_counter() - t0
                mass = unc.mass if unc is not None else 0.0
                worst, k = sim_worst(design, reference, mass, args.t_end, args.interior, law)
                boxes = [it.get("inertia_boxes") for it in tc.iterations if it.get("inertia_boxes")]
                nb = sum(b["boxes"] for b in boxes)
                nbis = sum(b["bisections"] for b in boxes)
                bl = baseline()
                if tc.certified:
                    bound = tc.tracking_bound
                    ok = bool(np.all(worst <= bound + ZOH))
                    unsound |= not ok
                    ratio = fmt(bound / worst) if np.all(worst > 1e-9) else "(no error to compare)"
                    cell = fmt(bound) + ("" if ok else " UNSOUND")
                    verdict = "certified"
                else:
                    cell, ratio = "", ""
                    # each argument's reason (the small gain's and the orbit's), shortened
                    verdict = f"{tc.verdict}: " + "; ".join(r[:140] for r in tc.reasons
                                                            if r.startswith("the ") and "argument" in r[:30])
                print(f"| {name} | {law} | {label} | {verdict} | {cell} | {fmt(worst)} ({k}) | {ratio} | {nb} ({nbis}) | "
                      f"{sec:.1f} | {bl:.2f} | {sec / bl:.1f} |", flush=True)
    print()
    print(f"baseline workload after: {baseline():.2f} s")
    if unsound:
        print("UNSOUND: a simulated error left its certified bound", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
