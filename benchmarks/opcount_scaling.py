"""Operation counts against the number of joints: Taylor-PD (eq. 8) and computed torque (eq. 35).

Counts the CasADi algorithm of each emitted controller (equal to the counts parsed from the
emitted C; tests/test_opcount.py) for seeded random chains n = 1..12 and the bundled robots,
fits count ~ n^p on n >= 3 and writes a log-log plot.

Run: .venv/bin/python benchmarks/opcount_scaling.py [--plot build/bench/opcount_scaling.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import fit_exponent as fit  # noqa: E402
from common import scaling_robots  # noqa: E402

from rfl_codegen.codegen.opcount import count_ops  # noqa: E402
from rfl_codegen.codegen.opcount_report import computed_torque_explicit  # noqa: E402
from rfl_codegen.control.design import make_design  # noqa: E402
from rfl_codegen.control.laws import controller_function  # noqa: E402
from rfl_codegen.report.format import table  # noqa: E402

SERIES = ("taylor_pd", "u1", "computed_torque", "computed_torque_explicit")


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--plot", default="build/bench/opcount_scaling.png")
    ap.add_argument("--max-n", type=int, default=12)
    args = ap.parse_args()
    rows, data = [], {s: {} for s in SERIES}
    for label, robot, kw in scaling_robots(args.max_n):
        design = make_design(robot, **kw)
        c = {s: count_ops(controller_function(design, s)) for s in ("taylor_pd", "u1", "computed_torque")}
        c["computed_torque_explicit"] = count_ops(computed_torque_explicit(design))
        for s in SERIES:
            if label.startswith("chain"):
                data[s][robot.n] = c[s]
        rows.append([label, robot.n] + [f"{c[s]['mul']}/{c[s]['add']}" for s in SERIES]
                    + [f"{c['computed_torque']['flops'] / c['taylor_pd']['flops']:.2f}"])
    print("multiplications/additions of each controller (CasADi algorithm of the emitted C, cse on):")
    print(table(["robot", "n", "taylor_pd", "u1", "computed_torque (RNEA)", "computed_torque (explicit M)",
                 "CT/TPD flops"], rows))
    ns = sorted(data["taylor_pd"])
    print("\nfitted exponent p of multiplications ~ n^p (random chains, n >= 3):")
    for s in SERIES:
        print(f"  {s:26s} p = {fit(ns, [data[s][n]['mul'] for n in ns]):.2f}")
    tp = np.polyfit(ns, [data["taylor_pd"][n]["mul"] for n in ns], 2)
    ct = np.polyfit([n for n in ns if n >= 4], [data["computed_torque"][n]["mul"] for n in ns if n >= 4], 1)
    roots = [r.real for r in np.roots(tp - np.concatenate([[0.0], ct])) if abs(r.imag) < 1e-9 and r.real > 0]
    print(f"\nquadratic fit of taylor_pd: {tp[0]:.2f} n^2 + {tp[1]:.1f} n + {tp[2]:.1f}; linear fit of computed_torque"
          f" (n >= 4): {ct[0]:.1f} n + {ct[1]:.1f}; multiplications cross at n = {max(roots) if roots else float('nan'):.0f}")
    print("\nWhat this measures against the paper's O(n) vs O(n^2) claim (section 5.2): the Taylor-PD law is")
    print("dense matrix-vector products (factored: A (ddq_dr + L1 de + L2 e) + B q_r + D dq_r, three of them),")
    print("so its multiplications grow as n^2;")
    print("computed torque from a customised Newton-Euler recursion grows as n.  The claim holds the other way")
    print("round; Taylor-PD is still cheaper at every n measured here, because its n^2 has a small constant.")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib not installed: no plot)")
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for s, style in zip(SERIES, ("o-", "s--", "^-", "v:")):
        ax.loglog(ns, [data[s][n]["mul"] for n in ns], style, label=f"{s} (p={fit(ns, [data[s][n]['mul'] for n in ns]):.2f})")
    ax.loglog(ns, [4 * n * n for n in ns], "k:", lw=0.8, label="4 n^2")
    ax.loglog(ns, [110 * n for n in ns], "k-.", lw=0.8, label="110 n")
    ax.set_xlabel("joints n")
    ax.set_ylabel("multiplications per control step")
    ax.set_title("Emitted controllers: multiplications against n (random DH chains)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(args.plot, dpi=120)
    print(f"\nplot: {args.plot}")


if __name__ == "__main__":
    main()
