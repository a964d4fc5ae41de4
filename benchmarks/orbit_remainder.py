"""How tightly the orbit certificate encloses its remainder d, by form: the second-order Taylor form against the
mean-value form, both against d sampled at the vertex plants.

Per case: the family of orbits over the parameter box (first-order sensitivities), its knot pieces as slabs, the
tube at zero (d is then the family's own parametric error), and per joint

* ``Taylor``: ``max |d|`` over the slabs by what the certificate uses (``OrbitLoop.f_d``: the second-order Taylor
  form where its program is small, :func:`rfl_codegen.certify.orbit._d_form`);
* ``mean value``: the same by the mean-value form (``CentredForm``, the Jacobian over the whole slab);
* ``sampled``: ``max |d|`` at the slab centres for every vertex plant of the box (a lower bound on the truth).

Both forms are rigorous; the ratio to ``sampled`` is their overestimate.  Then the seconds of each enclosure.
Run: ``.venv/bin/python benchmarks/orbit_remainder.py [--cases exo4,planar3,pendulum]``.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

from rfl_codegen import load_robot
from rfl_codegen.certify import orbit as om
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.certify.interval.function import CentredForm
from rfl_codegen.control.design import make_design
from rfl_codegen.model.uncertain import parse_uncertainty
from rfl_codegen.report.format import table

ROOT = Path(__file__).resolve().parents[1]


def cases():
    """name -> (robot source, reference (None: a set-point at the design point), uncertainty)."""
    return {"exo4": ("exo4", "exo4", "mass=0.2"),
            "planar3": (str(ROOT / "examples" / "planar3.toml"), None, "mass=0.05"),
            "pendulum": ("pendulum1", "setpoint:0.5", "mass=0.2")}


def measure(src: str, reference: str | None, unc: str):
    robot = load_robot(src)
    d = make_design(robot)
    reference = reference or "setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l)
    ref = ReferenceEnclosure(reference, d, 6.0)
    loop = om.OrbitLoop(d, "taylor_pd", parse_uncertainty(unc), ref)
    orbit = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal, live=loop.live)
    tl, th, piece = om._slabs_of(orbit, 1)
    n = robot.n
    lo, hi = loop.boxes(orbit, tl, th, piece, 1.0, np.zeros(2 * n))
    out = {}
    forms = {"Taylor": loop.f_d, "mean value": CentredForm(loop.f_d.numeric, wrt=loop.wrt)}
    for name, form in forms.items():
        t0 = time.process_time()
        el, eh = form.enclose(lo, hi)[:2]
        out[name] = (np.max(np.maximum(np.abs(el), np.abs(eh)), axis=1), time.process_time() - t0)
    c = 0.5 * (lo + hi)
    worst = np.zeros(n)
    for corner in itertools.product((0, 1), repeat=loop.live.size):
        z = c.copy()
        for k, side in zip(loop.live, corner):
            z[loop.i_par + k] = loop.par_box[side][k]
        worst = np.maximum(worst, np.abs(np.array(loop.num_d.map(z.shape[1])(z))).max(axis=1))
    return type(loop.f_d).__name__, tl.size, out, worst


def fmt(x) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in np.asarray(x)) + "]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="exo4,planar3,pendulum")
    args = ap.parse_args(argv)
    rows = []
    for name in args.cases.split(","):
        src, reference, unc = cases()[name]
        form, slabs, out, worst = measure(src, reference, unc)
        tf, mv = out["Taylor"], out["mean value"]
        rows.append([f"{name} ({reference or 'set-point at O'}, {unc})", form, str(slabs), fmt(tf[0]), fmt(mv[0]),
                     fmt(worst), fmt(tf[0] / np.maximum(worst, 1e-300)), fmt(mv[0] / np.maximum(worst, 1e-300)),
                     f"{tf[1]:.2f} / {mv[1]:.2f}"])
    print(table(["case", "f_d", "slabs", "max |d| Taylor [N m]", "max |d| mean value [N m]",
                 "sampled at the vertex plants [N m]", "Taylor / sampled", "mean value / sampled",
                 "CPU s, Taylor / mean value"], rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
