"""Build time and CasADi instruction counts of tau, M and C dq: RNEA against Euler-Lagrange.

Prints a table for seeded random revolute chains n = 1..12 and the fitted
growth exponent p in count ~ n^p (least squares on log-log, n >= 3).
Run: .venv/bin/python benchmarks/model_build.py [--max-n 12] [--el-max-n 8]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import casadi as ca

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fit_exponent  # noqa: E402

from rfl_codegen.model.lagrange import LagrangeModel
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.report.format import table


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--max-n", type=int, default=12)
    ap.add_argument("--el-max-n", type=int, default=8, help="Euler-Lagrange grows fast; stop it earlier")
    args = ap.parse_args()
    rows, ns = [], []
    cols = {k: [] for k in ("tau", "M", "Cdq", "el_tau", "el_M")}
    for n in range(1, args.max_n + 1):
        spec = random_spec(n, seed=0, kinds=("dh",), prismatic=False)  # nested: joints of n are a prefix of n+1
        t0 = time.perf_counter()
        r = Robot(spec)
        d = r.dynamics
        fns = [d.f_tau, d.f_M, d.f_Cdq, d.f_G, d.f_friction, d.f_fd, d.f_C]
        t_rnea = time.perf_counter() - t0
        counts = [d.f_tau.n_instructions(), d.f_M.n_instructions(), d.f_Cdq.n_instructions()]
        el_counts, t_el = ["-", "-"], float("nan")
        if n <= args.el_max_n:
            t0 = time.perf_counter()
            el = LagrangeModel(r.chain)
            f_el_tau = el.f_tau
            f_el_M = el.f_M
            t_el = time.perf_counter() - t0
            el_counts = [f_el_tau.n_instructions(), f_el_M.n_instructions()]
            cols["el_tau"].append(el_counts[0])
            cols["el_M"].append(el_counts[1])
        ns.append(n)
        for k, v in zip(("tau", "M", "Cdq"), counts):
            cols[k].append(v)
        rows.append([n, f"{t_rnea * 1e3:.1f}", *counts, f"{t_el * 1e3:.1f}", *el_counts, len(fns)])
    print(table(["n", "RNEA build ms (all 7 Functions)", "tau instr", "M instr", "C dq instr",
                 "EL build ms", "EL tau instr", "EL M instr", "functions"], rows))
    print()
    print("fitted growth exponent p (instructions ~ n^p, n >= 3):")
    print(f"  RNEA tau: {fit_exponent(ns, cols['tau']):.2f}   M: {fit_exponent(ns, cols['M']):.2f}"
          f"   C dq: {fit_exponent(ns, cols['Cdq']):.2f}")
    el_ns = ns[: len(cols["el_tau"])]
    print(f"  Euler-Lagrange tau: {fit_exponent(el_ns, cols['el_tau']):.2f}   M: {fit_exponent(el_ns, cols['el_M']):.2f}")
    print(f"casadi {ca.__version__}")


if __name__ == "__main__":
    main()
