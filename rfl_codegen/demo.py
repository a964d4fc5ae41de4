"""`make demo`: generate C for the paper robots, compile it, cross-check it, print the op-count table.

Usage: python -m rfl_codegen.demo [--out build/demo] [--samples 1000]
"""

from __future__ import annotations

import argparse
import tempfile
import time

from .codegen.build import CLibrary, compile_shared, load_manifest, which
from .codegen.bundled import BUNDLED
from .codegen.crosscheck import crosscheck_library
from .codegen.emit import GenOptions, generate
from .codegen.opcount_report import opcount_table
from .control.design import make_design
from .control.registry import CONTROLLERS, controller
from .model.robot import load_robot
from .report.format import table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="build/demo")
    ap.add_argument("--samples", type=int, default=1000)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows, failed = [], False
    fw = which("arm-none-eabi-gcc") and which("qemu-system-arm")
    for name in BUNDLED:
        robot = load_robot(name)
        design = make_design(robot)
        for prec in ("double", "float"):
            _, path = generate(design, f"{args.out}/{prec}", GenOptions(precision=prec))
            print(f"generated {path}/")
            with tempfile.TemporaryDirectory(prefix="rfl-demo-") as tmp:
                lib = CLibrary(compile_shared(path, tmp), load_manifest(path))
                res = crosscheck_library(lib, robot, samples=args.samples)
                if fw:
                    from .codegen.firmware import crosscheck_firmware

                    fw_rows = {r.function: r for r in crosscheck_firmware(path, robot, tmp + "/fw", samples=50)}
                else:
                    fw_rows = {}
            for r in res:
                f = fw_rows.get(r.function)
                ok = r.ok and (f is None or f.ok)
                failed |= not ok
                rows.append([name, prec, r.function, f"{r.max_rel:.2e}", f"{f.max_rel:.2e}" if f else "n/a",
                             f"{r.tol:.0e}", "ok" if ok else "FAIL"])
    print()
    print(f"Cross-check of the compiled C against the Python reference ({args.samples} seeded states on the host"
          f"{', 50 on the emulated Cortex-M4F' if fw else '; no arm-none-eabi-gcc/qemu: Cortex-M4F skipped'}):")
    print(table(["robot", "precision", "function", "max rel err host", "max rel err M4F", "rel tol", "result"], rows,
                "lllrrrl"))
    print()
    print("Operation counts of the emitted controllers (CasADi algorithm; equal to the counts parsed from the C):")
    op_rows = []
    for name in BUNDLED:
        robot = load_robot(name)
        counts = {r["function"]: r for r in opcount_table(make_design(robot))}
        tp = counts["taylor_pd"]
        for c in CONTROLLERS:
            r = counts[c]
            table_key = "table1" if robot.n == 1 else "table6"  # the paper's table for this robot
            paper = controller(c).labels.get(table_key, "")
            op_rows.append([name, robot.n, c, f"{'Table 1' if robot.n == 1 else 'Table 6'}: {paper}" if paper else "",
                            r["add"], r["mul"], r["div"], r["trig"], r["flops"], f"{r['flops'] / tp['flops']:.2f}"])
    print(table(["robot", "n", "controller", "paper's label", "add", "mul", "div", "sin/cos", "flops",
                 "flops / taylor_pd"], op_rows))
    print(f"\ndone in {time.perf_counter() - t0:.1f} s: {'FAILED' if failed else 'all cross-checks passed'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["main"]
