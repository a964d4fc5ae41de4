"""Compile cost of each emitted function against its op count: the calibration of the
``generate`` warning (rfl_codegen/codegen/options.py, COMPILE_*).

For a seeded random DH chain of n revolute joints, every function is emitted alone
(CasADi codegen with the options of emit.py) and compiled with ``gcc -std=c99 -O2 -c``
under ``/usr/bin/time``: wall seconds, CPU seconds (user + system: what the estimate is fitted to) and
peak resident memory, beside the flops of the manifest's op count.  Usage:
python benchmarks/compile_cost.py [N ...] (default 6 10 15 20 25 30, the calibration's; about 15 CPU
minutes, most of it n = 25 and 30).  The ratios of the last calibration are in docs/performance.md.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca

from rfl_codegen.codegen.opcount import count_ops
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function, plant_functions
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot

NAMES = ("taylor_pd", "computed_torque", "inverse_dynamics", "mass_matrix", "forward_dynamics")


def measure(f: ca.Function, tmp: Path) -> tuple[float, float, int]:
    """(wall s, CPU s = user + system, peak resident kB) of gcc -O2 -c on ``f`` emitted alone."""
    cg = ca.CodeGenerator(f"cc_{f.name()}", {"with_export": False, "casadi_int": "int", "casadi_real": "double",
                                            "with_header": False, "avoid_stack": False})
    cg.add(f)
    src = tmp / f"{f.name()}.c"
    src.write_text(cg.dump())
    r = subprocess.run(["/usr/bin/time", "-f", "%e %U %S %M", "gcc", "-std=c99", "-O2", "-c", str(src), "-o",
                        str(tmp / "x.o")], capture_output=True, text=True, check=True)
    sec, user, system, kb = r.stderr.strip().splitlines()[-1].split()
    return float(sec), float(user) + float(system), int(kb)


def main(ns) -> None:
    # CPU seconds are what the estimate predicts (the wall time on a free core): on a shared machine the
    # wall time is longer by however busy the other cores are
    print(f"{'n':>3} {'function':18s} {'flops':>8} {'gcc -O2 s':>10} {'CPU s':>8} {'peak MB':>8} {'build s':>8}",
          flush=True)
    for n in ns:
        t0 = time.perf_counter()
        robot = Robot(random_spec(n, seed=0, kinds=("dh",), prismatic=False, name=f"chain{n}"))
        design = make_design(robot, [0.0] * n, omega=[10.0] * n)
        fns = {c: controller_function(design, c, fname=c, cse=True) for c in NAMES[:2]}
        fns.update(plant_functions(robot, cse=True))
        build = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            for name in NAMES:
                sec, cpu, kb = measure(fns[name], Path(tmp))
                print(f"{n:3d} {name:18s} {count_ops(fns[name])['flops']:8d} {sec:10.2f} {cpu:8.2f} {kb / 1024:8.0f} "
                      f"{build:8.1f}", flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [6, 10, 15, 20, 25, 30])
