"""Speed of the emitted C, Taylor-PD against computed torque: the table `make bench` prints.

For each robot (seeded random chains n = 1..12 and the bundled robots), float build:
ops (flops of the CasADi algorithm), host ns per call (median over 31 repeats of 20,000 calls,
IQR in brackets), host instructions per call from valgrind --tool=callgrind (deterministic),
Cortex-M4F executed instructions per call (qemu -icount shift=0, SysTick, NOP-calibrated), the
loop rate at 168 MHz if every instruction took one cycle (an upper bound: loads, FPU divides and
wait states take more), and the ratio computed torque / Taylor-PD.  Then, for the bundled arms
(exo4, puma560), executed instructions per call on every emulated target: Cortex-M0 (soft float),
M4F, M7, M33.  Every qemu figure is an instruction count, not cycles (docs/performance.md).

Run: .venv/bin/python benchmarks/speed.py [--robots exo4,puma560] [--no-m4f] [--no-targets]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from common import scaling_robots  # noqa: E402

from rfl_codegen.codegen.bench import (  # noqa: E402
    build_host_bench,
    callgrind_instructions,
    host_ns_per_call,
    m4f_instructions,
    target_instructions,
)
from rfl_codegen.codegen.emit import GenOptions, generate  # noqa: E402
from rfl_codegen.codegen.targets import TARGETS  # noqa: E402
from rfl_codegen.control.design import make_design  # noqa: E402
from rfl_codegen.report.format import table  # noqa: E402

CTRL = ("taylor_pd", "computed_torque")
F_CPU = 168e6
TARGET_ROBOTS = ("exo4", "puma560")  # the per-target table (every target, both laws)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robots", help="comma-separated labels (default: all)")
    ap.add_argument("--precision", default="float", choices=("float", "double"))
    ap.add_argument("--no-m4f", action="store_true", help="skip the emulated Cortex-M4F")
    ap.add_argument("--fp-contract", action="store_true", help="generate with --fp-contract (fused multiply-adds)")
    ap.add_argument("--no-targets", action="store_true", help="skip the per-target table (M0, M4F, M7, M33)")
    args = ap.parse_args()
    want = set(args.robots.split(",")) if args.robots else None
    m4f = not args.no_m4f and shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")
    cg = shutil.which("valgrind")
    rows, ratios, per_target = [], [], []
    with tempfile.TemporaryDirectory(prefix="rfl-bench-") as tmp:
        for label, robot, kw in scaling_robots():
            if want and label not in want:
                continue
            d = Path(tmp) / label
            pkg, path = generate(make_design(robot, **kw), d / "gen",
                                 GenOptions(precision=args.precision, controllers=CTRL, plant=False,
                                            fp_contract=args.fp_contract))
            exe = build_host_bench(path, robot, d / "host", list(CTRL))
            m4 = m4f_instructions(path, robot, d / "m4f", list(CTRL)) if m4f else {}
            if m4f and not args.no_targets and label in TARGET_ROBOTS:
                per_target.append((label, robot.n, {t: target_instructions(path, robot, d / t, list(CTRL), target_name=t)
                                                    for t in TARGETS}))
            if m4f and args.fp_contract:  # the fused build is the one the cross-check proves
                from rfl_codegen.codegen.firmware import crosscheck_firmware

                bad = [r for r in crosscheck_firmware(path, robot, d / "xc", samples=50) if not r.ok]
                assert not bad, bad
            res = {}
            for c in CTRL:
                med, q1, q3 = host_ns_per_call(exe, c)
                ins = callgrind_instructions(exe, c) if cg else float("nan")
                res[c] = (pkg.manifest["functions"][c]["ops"]["flops"], med, q1, q3, ins, m4.get(c, float("nan")))
            col = 5 if m4f else 4  # M4F instructions, else callgrind's
            ratio = res["computed_torque"][col] / res["taylor_pd"][col]
            for c in CTRL:
                flops, med, q1, q3, ins, mi = res[c]
                rows.append([label, robot.n, c, flops, f"{med:.1f} [{q1:.1f}-{q3:.1f}]", f"{ins:.0f}",
                             f"{mi:.0f}" if m4f else "n/a",
                             f"{F_CPU / mi / 1e3:.0f}" if m4f else "n/a", f"{ratio:.2f}" if c == "computed_torque" else ""])
            ratios.append((label, robot.n, ratio))
            print(f"  measured {label}", file=sys.stderr)
    fma = ", --fp-contract (fused multiply-adds, cross-checked)" if args.fp_contract else ""
    print(f"Emitted C ({args.precision}{fma}), Taylor-PD (eq. 8, factored) against computed torque (eq. 35, "
          "customised RNEA):")
    print(table(["robot", "n", "controller", "flops", "host ns/call [IQR]", "host instr (callgrind)",
                 "M4F instr (qemu)", "kHz @168MHz if 1 instr/cycle", "CT/TPD (M4F instr)"], rows))
    if per_target:
        print(f"\nExecuted instructions per call under qemu -icount shift=0 ({args.precision}{fma}; instructions, "
              "not cycles: a real core adds wait states, cache misses and FPU latencies, docs/performance.md):")
        trows = []
        for label, n, res in per_target:
            for c in CTRL:
                trows.append([label, n, c] + [f"{res[t][c]:.0f}" for t in TARGETS])
            trows.append([label, n, "CT/TPD"] + [f"{res[t]['computed_torque'] / res[t]['taylor_pd']:.2f}"
                                                 for t in TARGETS])
        print(table(["robot", "n", "controller"] + [f"{TARGETS[t].core} ({TARGETS[t].board})" for t in TARGETS],
                    trows))
    what = "Cortex-M4F" if m4f else "host (callgrind)"
    print(f"\nratio computed torque / Taylor-PD in {what} instructions per call, by n (goal at n = 6: >= 5):")
    print("  " + ", ".join(f"{lab} (n={n}): {r:.2f}" for lab, n, r in ratios))
    # where the two laws would cross, from the random chains (n >= 3): quadratic Taylor-PD, linear CT
    col = 6 if m4f else 5
    chains = [(int(r[1]), float(r[col]), r[2]) for r in rows if str(r[0]).startswith("chain") and int(r[1]) >= 3]
    tp = [(n, y) for n, y, c in chains if c == "taylor_pd"]
    ct = [(n, y) for n, y, c in chains if c == "computed_torque"]
    if len(tp) >= 3 and len(ct) >= 2:
        a = np.polyfit([n for n, _ in tp], [y for _, y in tp], 2)
        b = np.polyfit([n for n, _ in ct], [y for _, y in ct], 1)
        roots = [x.real for x in np.roots(a - np.r_[0.0, b]) if abs(x.imag) < 1e-9 and x.real > 0]
        cross = f"n = {max(roots):.0f}" if roots else "never"
        print(f"  {what} instructions: Taylor-PD {a[0]:.2f} n^2 + {a[1]:.1f} n + {a[2]:.0f}, computed torque "
              f"{b[0]:.1f} n + {b[1]:.0f}: they cross at {cross}")


if __name__ == "__main__":
    main()
