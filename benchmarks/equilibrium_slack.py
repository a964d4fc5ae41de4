"""Where the equilibrium certificate's single tube loses on a set-point it does not close (issue 20: mass=0.1 on
6-joint arms; the windowed form of :mod:`rfl_codegen.certify.equilibrium_windows`, which closes some of them, is
left out here: ``windows=0``).

Per case (an arm at its design point under a mass box), four measurements:

1. **The certificate** (:func:`rfl_codegen.certify.equilibrium.certify_equilibrium`): its verdict, and per iteration
   the tube it assumed, the bound, the remainder R's enclosure and the loop gain (W's spectral radius, an estimate).
2. **R on its first tube:** the enclosure the certificate used (``R_upper``), the largest |R| at 512 random points of
   that tube and the parameter box (a lower bound on R's supremum over the box: the enclosure's own overestimate is
   the ratio), and the largest |R(t)| along the loop's trajectories (DOP853, rtol 1e-9, the model's own dynamics)
   for vertex plants of the box, from a start on the reference: what R really is where the loop goes.  The gap
   between the last two is what a box of (xi, xi', p) loses: xi is tied to the parameters (xi is close to their
   first-order push, a linear function of p - p0), and the velocities peak early while the position error peaks
   late.
3. **The first-order push** against the simulated worst: it is exact to first order.
4. **What-if** (not a certificate): the run repeated with R's and the inertia change Q_q's enclosures multiplied by
   a factor, to show how much tighter they must be to close.  A factor below 1 is *unsound*; the row only says
   what an enclosure that much tighter would give.

Run: ``.venv/bin/python benchmarks/equilibrium_slack.py [--cases puma560:mass=0.1,examples/planar3.toml:mass=0.05]
[--plants 16] [--factors 0.5,0.3,0.1]``.
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from rfl_codegen import load_robot
from rfl_codegen.certify import equilibrium as eqm
from rfl_codegen.certify.closed_loop import ReferenceEnclosure, law_parts
from rfl_codegen.control.design import make_design
from rfl_codegen.model.uncertain import parse_uncertainty


def fmt(x, scale=1.0, digits=3) -> str:
    return "[" + ", ".join(f"{v * scale:.{digits}g}" for v in np.asarray(x, dtype=float)) + "]"


class _Scaled:
    """An enclosure whose output is multiplied by ``k`` about zero (what-if only: unsound for k < 1)."""

    def __init__(self, inner, k: float):
        self.inner, self.k = inner, k

    def enclose(self, lo, hi):
        out = list(self.inner.enclose(lo, hi))
        out[0], out[1] = out[0] * self.k, out[1] * self.k
        return tuple(out)


def what_if(design, unc, ref, k: float):
    form, centred = eqm._remainder_form, eqm.CentredForm
    eqm._remainder_form = lambda *a: _Scaled(form(*a), k)
    eqm.CentredForm = lambda *a, **kw: _Scaled(centred(*a, **kw), k)
    try:
        return eqm.certify_equilibrium(design, "taylor_pd", unc, ref, budget=120, windows=0)
    finally:
        eqm._remainder_form, eqm.CentredForm = form, centred


def model(design, unc):
    """g(e, e'; p), M(e; p) and the linear model about the centre plant's rest point, recomputed independently of the
    certificate (same definitions: e = q_d - q at the design point's set-point)."""
    n = design.robot.n
    qd = np.asarray(design.lin.point.q_l, dtype=float)
    parts = law_parts(design, "taylor_pd", unc)
    K1, K2 = ca.DM(parts.K[:, :n]), ca.DM(parts.K[:, n:])
    e, de = ca.SX.sym("e", n), ca.SX.sym("de", n)

    def at(x):
        return ca.substitute(ca.substitute(x, parts.q, ca.DM(qd) - e), parts.dq, -de)

    u = ca.mtimes(at(parts.Ahat), -ca.mtimes(K1, e) - ca.mtimes(K2, de)) + at(parts.rho)
    g = -(u - at(parts.h))
    F = ca.Function("F", [e, de, parts.par], [g, at(parts.M), ca.jacobian(g, e), ca.jacobian(g, de),
                                              ca.densify(ca.jacobian(g, parts.par))])
    lo, hi = (np.asarray(x, dtype=float) for x in parts.par_box)
    p0 = 0.5 * (lo + hi)
    es = np.zeros(n)
    for _ in range(50):
        gv, _, Ge, _, _ = (np.array(x, dtype=float) for x in F(es, np.zeros(n), p0))
        step = np.linalg.solve(Ge, gv.ravel())
        es = es - step
        if np.max(np.abs(step)) < 1e-15:
            break
    _, _, Ge, Gd, Gp = (np.array(x, dtype=float) for x in F(es, np.zeros(n), p0))
    return F, es, -Ge, -Gd, Gp.reshape(n, -1), lo, hi, p0


def remainder(F, es, KP, KD, Gp, p0, x, p):
    n = es.size
    xi, dxi = x[:n] - es, x[n:]
    gv = np.array(F(x[:n], x[n:], p)[0], dtype=float).ravel()
    return gv + KP @ xi + KD @ dxi - Gp @ (p - p0)


def case(spec: str, plants: int, factors, seed: int = 0) -> None:
    src, unc_text = spec.split(":", 1)
    design = make_design(load_robot(src))
    n = design.robot.n
    unc = parse_uncertainty(unc_text)
    point = "setpoint:" + ",".join(repr(float(x)) for x in design.lin.point.q_l)
    ref = ReferenceEnclosure(point, design, 10.0)
    t0 = time.process_time()
    r = eqm.certify_equilibrium(design, "taylor_pd", unc, ref, budget=120, windows=0)
    cpu = time.process_time() - t0
    print(f"\n## {src} under {unc_text} at its design point: {r.outcome.value} ({cpu:.1f} CPU s)")
    if r.reason:
        print(f"reason: {r.reason}")
    print("| iteration | tube assumed (mrad) | bound (mrad) | R_upper (N m) | loop gain |\n|--:|---|---|---|--:|")
    for k, it in enumerate(r.iterations):
        print(f"| {k + 1} | {fmt(it['assumed'][:n], 1e3)} | {fmt(it['bound'][:n], 1e3) if 'bound' in it else '-'} | "
              f"{fmt(it['R_upper'])} | {it.get('loop_gain', float('nan')):.3g} |")
    if not r.iterations:
        return
    F, es, KP, KD, Gp, lo, hi, p0 = model(design, unc)
    rng = np.random.default_rng(seed)
    T1 = np.asarray(r.iterations[0]["assumed"], dtype=float)
    live = np.flatnonzero(hi > lo)
    box_max = np.zeros(n)
    for _ in range(512):
        signs = np.where(rng.random(2 * n) < 0.7, np.sign(rng.standard_normal(2 * n)), rng.uniform(-1, 1, 2 * n))
        x = np.concatenate([es, np.zeros(n)]) + T1 * signs
        p = p0.copy()
        p[live] = np.where(rng.random(live.size) < 0.5, lo[live], hi[live])
        box_max = np.maximum(box_max, np.abs(remainder(F, es, KP, KD, Gp, p0, x, p)))
    along, worst = np.zeros(n), np.zeros(n)
    ts = np.linspace(0.0, 3.0, 601)
    for _ in range(plants):
        p = p0.copy()
        p[live] = np.where(rng.random(live.size) < 0.5, lo[live], hi[live])

        def rhs(_t, x, p=p):
            gv, Mv = (np.array(v, dtype=float) for v in F(x[:n], x[n:], p)[:2])
            return np.concatenate([x[n:], np.linalg.solve(Mv, gv.ravel())])

        sol = solve_ivp(rhs, (0.0, 3.0), np.zeros(2 * n), method="DOP853", rtol=1e-9, atol=1e-12, dense_output=True)
        for x in sol.sol(ts).T:
            along = np.maximum(along, np.abs(remainder(F, es, KP, KD, Gp, p0, x, p)))
            worst = np.maximum(worst, np.abs(x[:n]))
    Rb = np.asarray(r.iterations[0]["R_upper"], dtype=float)
    print(f"\nR on the first tube (N m): enclosure {fmt(Rb)}; sampled over the tube and the box {fmt(box_max)} "
          f"(enclosure / sampled {fmt(Rb / np.maximum(box_max, 1e-300))}); along {plants} vertex plants' "
          f"trajectories {fmt(along)} (box / along {fmt(box_max / np.maximum(along, 1e-300))})")
    if r.first_order is not None:
        print(f"first-order push {fmt(r.first_order[:n], 1e3)} mrad; the simulated worst of those plants "
              f"{fmt(worst, 1e3)} mrad")
    print("\nwhat-if (NOT a certificate: R's and Q_q's enclosures multiplied by the factor)\n\n"
          "| factor | outcome | bound (mrad) | bound / simulated worst |\n|--:|---|---|---|")
    for k in factors:
        w = what_if(design, unc, ref, k)
        b = w.tracking_bound
        print(f"| {k:g} | {w.outcome.value} | {fmt(b, 1e3) if b is not None else '-'} | "
              f"{fmt(b / np.maximum(worst, 1e-12)) if b is not None else '-'} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="puma560:mass=0.1,examples/planar3.toml:mass=0.05",
                    help="comma-separated ROBOT:UNCERTAINTY (a bundled name or a design file)")
    ap.add_argument("--plants", type=int, default=16, help="vertex plants simulated per case")
    ap.add_argument("--factors", default="0.5,0.3,0.1", help="what-if factors on R's and Q_q's enclosures")
    a = ap.parse_args(argv)
    factors = [float(x) for x in a.factors.split(",") if x]
    for spec in a.cases.split(","):
        case(spec, a.plants, factors)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
