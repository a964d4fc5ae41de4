"""The tracking certificate against simulation: bound / simulated worst |e_j| per joint, and its cost.

Each case is certified by `certify_tracking` (what `rfl-codegen analyze` runs) and then simulated
(nonlinear plant, RK4 at 0.1 ms, exact state feedback, start on the reference, no saturation): the
simulated worst error must lie inside the bound, and the ratio says how tight the bound is.
The sampled-data rows (:mod:`rfl_codegen.certify.sampled`) are simulated with the same sensor chain, period
and delay, so they are asserted with no allowance.
Run: ``python benchmarks/certificate.py`` (about 2 minutes, then under a minute for the sampled-data rows).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from rfl_codegen import load_robot
from rfl_codegen.certify import closed_loop as cl_
from rfl_codegen.certify import linear_bounds as lb_
from rfl_codegen.certify import small_gain as sg_
from rfl_codegen.certify import tracking as cm
from rfl_codegen.certify.tube import Budget
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.uncertain import Uncertainty, parse_uncertainty, payload_robot
from rfl_codegen.sim.references import Reference, exo4_trajectory, make_reference
from rfl_codegen.sim.sensors import preset
from rfl_codegen.sim.simulate import SimConfig, reference_grid, simulate

#: The certificate is for the continuous loop; the simulation holds the torque for each 0.1 ms period, which
#: moves the error by O(Ts) (about 1e-6 rad on exo4 under computed torque, whose continuous-time error is 0).
ZOH = 1e-5


def sim_worst(plant, design, ctrl, ref_fn, t_end, Ts=None, sensors="ideal", delay=0):
    """Worst |e_j| of simulate started on the reference (by default exact state feedback at 0.1 ms)."""
    cfg = SimConfig(t_end=t_end, Ts=Ts, sensors=preset(sensors), delay=delay, saturate=False)
    ref = ref_fn(reference_grid(cfg))
    cfg.q0, cfg.dq0 = ref.q_d[0].copy(), ref.dq_d[0].copy()
    r = simulate(plant, controller_function(design, ctrl), ref, cfg)
    return np.max(np.abs(r.e), axis=0)


def _shifted(fun, t, phase):
    """The reference started ``phase`` seconds into it, on the same time axis."""
    r = fun(t + phase)
    return Reference(f"{r.name}+{phase:g}", t, r.q_d, r.dq_d, r.ddq_d)


def row(label, tc, worst, seconds):
    if not tc.certified:
        print(f"| {label} | {tc.verdict} | | | {seconds:.1f} |")
        return
    ratio = tc.tracking_bound / np.maximum(worst, 1e-300)
    print(f"| {label} | {', '.join(f'{x:.3g}' for x in tc.tracking_bound)} | {', '.join(f'{x:.3g}' for x in worst)} "
          f"| {', '.join(f'{x:.2f}' for x in ratio)} | {seconds:.1f} |")
    assert np.all(worst <= tc.tracking_bound + ZOH), "UNSOUND: the simulation left the certified bound"


def main() -> int:
    print("| case | certified |e_j| bound [rad] | simulated worst |e_j| | bound / worst | seconds |")
    print("|---|---|---|---|--:|")
    pend = load_robot("pendulum1")
    dp = make_design(pend, "operating_point", [20.0], [100.0])
    for spec in ("setpoint", "setpoint:1.2"):
        t0 = time.perf_counter()
        tc = cm.certify_tracking(dp, "taylor_pd", spec, budget=300)
        sec = time.perf_counter() - t0
        row(f"pendulum1 Taylor-PD, {spec}", tc, sim_worst(pend, dp, "taylor_pd",
                                                         lambda t, s=spec: make_reference(s, t, 1), 5.0), sec)
    unc = parse_uncertainty("mass=0.2,payload=0.05")
    t0 = time.perf_counter()
    tc = cm.certify_tracking(dp, "taylor_pd", "setpoint:0.5", uncertainty=unc, budget=300)
    sec = time.perf_counter() - t0
    worst = np.max([sim_worst(payload_robot(pend, [s], mp), dp, "taylor_pd",
                              lambda t: make_reference("setpoint:0.5", t, 1), 3.0)
                    for s in (0.8, 1.2) for mp in (0.0, 0.05)], axis=0)
    row("pendulum1 Taylor-PD, setpoint:0.5, mass=0.2, payload=0.05 (worst of 4 vertex plants)", tc, worst, sec)

    exo = load_robot("exo4")
    de = make_design(exo)
    t0 = time.perf_counter()
    tc = cm.certify_tracking(de, "taylor_pd", "exo4", budget=300, starts="reference_t0")
    sec = time.perf_counter() - t0
    row(f"exo4 Taylor-PD, reference (36) from its t = 0 [{tc.method} certificate]", tc,
        sim_worst(exo, de, "taylor_pd", exo4_trajectory, 12.0), sec)
    # every phase: starts on the reference 0..6 s into its cycle (the audit's wrong 'certified' of issue 20)
    phases = np.linspace(0.0, 6.0, 13)[:-1]
    worst_ph = np.max([sim_worst(exo, de, "taylor_pd", lambda t, p=p: _shifted(exo4_trajectory, t, p), 12.0)
                       for p in phases], axis=0)
    print(f"| exo4 Taylor-PD, (36) started at 12 phases, simulated | | {', '.join(f'{x:.3g}' for x in worst_ph)} | "
          f"{', '.join(f'{x:.2f}' for x in worst_ph / np.maximum(tc.tracking_bound, 1e-300)) if tc.certified else '-'} "
          "(of the t = 0 bound) | |")
    t0 = time.perf_counter()
    tc = cm.certify_tracking(de, "taylor_pd", "exo4", budget=300, find_amplitude=False)
    sec = time.perf_counter() - t0
    row("exo4 Taylor-PD, reference (36), a start at any phase (the default start set)", tc, worst_ph, sec)
    if not tc.certified:
        print(f"|   why | {'; '.join(r[:160] for r in tc.reasons[:2])} | | | |")
    # small gain alone, for comparison: the largest amplitude of (36) it certifies
    tc = cm.certify_tracking(de, "taylor_pd", "exo4", budget=300, orbit=False)
    print(f"| exo4 Taylor-PD, reference (36), small gain only | {tc.verdict}: {tc.reasons[0][:90]}... | | | |")
    a = tc.amplitude or 0.0
    if a > 0:
        q_l = de.lin.point.q_l
        ref = cl_.ReferenceEnclosure("exo4", de, 10.0)
        loop = cl_.ClosedLoop(de, "taylor_pd", Uncertainty())
        E = np.vstack([np.zeros((4, 4)), np.eye(4)])
        H, _ = lb_.l1_gain_matrix(cl_.intended_AK(de, "taylor_pd"), E)
        t0 = time.perf_counter()
        r = sg_.small_gain(loop, ref, H, a, Budget(30))
        ok, tube = r.ok, r.tube
        sec = time.perf_counter() - t0

        def scaled(t):
            r = exo4_trajectory(t)
            return Reference("exo4*a", t, q_l + a * (r.q_d - q_l), a * r.dq_d, a * r.ddq_d)

        worst = sim_worst(exo, de, "taylor_pd", scaled, 12.0)
        ratio = tube[:4] / worst
        print(f"| exo4 Taylor-PD, (36) scaled by {a:.3g} about O (the largest small gain certifies) | "
              f"{', '.join(f'{x:.3g}' for x in tube[:4])} | {', '.join(f'{x:.3g}' for x in worst)} | "
              f"{', '.join(f'{x:.2f}' for x in ratio)} | {sec:.1f} |")
        assert ok and np.all(worst <= tube[:4] + ZOH), "UNSOUND"
    t0 = time.perf_counter()
    tc = cm.certify_tracking(de, "computed_torque", "exo4", budget=300, find_amplitude=False)
    sec = time.perf_counter() - t0
    row("exo4 computed torque, reference (36), exact model", tc,
        sim_worst(exo, de, "computed_torque", exo4_trajectory, 12.0), sec)
    print(f"\n(simulated: RK4 and a zero-order-hold controller at 0.1 ms, which the continuous-time certificate "
          f"does not model; soundness is asserted with an allowance of {ZOH:g} rad for it)")
    sampled_rows(pend, dp, exo, de)
    laws_rows(pend, dp, exo, de)
    return 0


def laws_rows(pend, dp, exo, de) -> None:
    """Taylor-PD and computed torque side by side under mass=0.2 (issue 13): certified bound and cost per law."""
    import shutil
    import tempfile
    from pathlib import Path

    from rfl_codegen.codegen.bench import m4f_instructions
    from rfl_codegen.codegen.emit import GenOptions, generate

    laws = ("taylor_pd", "computed_torque")
    unc = parse_uncertainty("mass=0.2")
    m4f = shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")
    print("\nBoth laws under --uncertainty mass=0.2 (continuous loop; cost of the float C; simulated worst over the "
          "2^n vertex plants of the mass factors):\n")
    print("| robot, reference | law | verdict | certified |e_j| bound [rad] | simulated worst | flops | M4F instr |")
    print("|---|---|---|---|---|--:|--:|")
    for robot, design, spec in ((pend, dp, "setpoint:0.5"), (exo, de, "setpoint")):
        with tempfile.TemporaryDirectory(prefix="rfl-bench-") as tmp:
            _, path = generate(design, Path(tmp) / "gen", GenOptions(precision="float", functions=laws))
            man = __import__("json").loads((path / "manifest.json").read_text())
            m4 = m4f_instructions(path, robot, Path(tmp) / "m4f", list(laws)) if m4f else {}
        n = robot.n
        corners = [np.array([(k >> j) & 1 for j in range(n)]) * 0.4 + 0.8 for k in range(2 ** n)]
        for law in laws:
            tc = cm.certify_tracking(design, law, spec, uncertainty=unc, budget=300)
            if tc.certified:
                worst = np.max([sim_worst(payload_robot(robot, list(c), 0.0), design, law,
                                          lambda t, s=spec, n=n, nm=robot.name: make_reference(s, t, n, nm), 3.0)
                                for c in corners], axis=0)
                assert np.all(worst <= tc.tracking_bound + ZOH), "UNSOUND"
                b, w = ", ".join(f"{x:.3g}" for x in tc.tracking_bound), ", ".join(f"{x:.3g}" for x in worst)
                verdict = "certified"
            else:
                b = w = ""
                verdict = f"not certified: {tc.reasons[0][:70]}..."
            flops = man["functions"][law]["ops"]["flops"]
            mi = f"{m4[law]:.0f}" if law in m4 else "n/a"
            print(f"| {robot.name}, {spec} | {law} | {verdict} | {b} | {w} | {flops} | {mi} |")


def sampled_rows(pend, dp, exo, de) -> None:
    """The sampled-data certificate (rfl_codegen.certify.sampled, ``analyze --ts --sensors [--delay]``) against
    simulate with the same sensor chain, period and delay."""
    from rfl_codegen.certify.sampled import certify_sampled

    print("\nSampled-data loop (analyze --ts TS --sensors NAME [--delay]; simulated with the same chain, period and "
          "delay, started on the reference):\n")
    print("| case | verdict | certified |e_j| bound [rad] | simulated worst |e_j| | bound / worst | seconds |")
    print("|---|---|---|---|---|--:|")

    def line(label, c, worst, sec):
        if not c.certified:
            print(f"| {label} | not certified: {c.reasons[0][:80]}... | | | | {sec:.1f} |")
            return
        ratio = c.tracking_bound / np.maximum(worst, 1e-300)
        print(f"| {label} | certified | {', '.join(f'{x:.3g}' for x in c.tracking_bound)} | "
              f"{', '.join(f'{x:.3g}' for x in worst)} | {', '.join(f'{x:.2f}' for x in ratio)} | {sec:.1f} |")
        assert np.all(worst <= c.tracking_bound), "UNSOUND: the simulated sampled-data loop left the certified bound"

    for delay in (0, 1):
        t0 = time.perf_counter()
        c = certify_sampled(dp, 1e-3, "pendulum", delay, reference="setpoint:1.2", budget=20)
        sec = time.perf_counter() - t0
        worst = sim_worst(pend, dp, "taylor_pd", lambda t: make_reference("setpoint:1.2", t, 1), 3.0, 1e-3, "pendulum",
                          delay)
        line(f"pendulum1, set-point 1.2 rad, pendulum chain (encoder, 50 rad/s filters), Ts 1 ms"
             f"{', delay' if delay else ''}", c, worst, sec)
    t0 = time.perf_counter()
    c = certify_sampled(de, 1e-4, "exo4", 0, reference="exo4", budget=300)
    sec = time.perf_counter() - t0
    import re

    g = re.search(r"bound / assumed = ([0-9.e+-]+)", c.reasons[0])
    why = f"the tube does not close (bound / assumed = {g.group(1)})" if g else c.reasons[0][:70] + "..."
    print(f"| exo4, reference (36), exo4 chain, Ts 0.1 ms | {c.verdict}: {why}; largest certified amplitude "
          f"{c.amplitude:.3g} | | | | {sec:.1f} |")
    a = c.amplitude or 0.0
    if a > 0:
        q_l = de.lin.point.q_l

        def scaled(t):
            r = exo4_trajectory(t)
            return Reference("exo4*a", t, q_l + a * (r.q_d - q_l), a * r.dq_d, a * r.ddq_d)

        for delay in (0, 1):
            t0 = time.perf_counter()
            ca_ = certify_sampled(de, 1e-4, "exo4", delay, reference="exo4", amplitude=a, find_amplitude=False,
                                  budget=300)
            sec = time.perf_counter() - t0
            worst = sim_worst(exo, de, "taylor_pd", scaled, 12.0, 1e-4, "exo4", delay)
            line(f"exo4, (36) scaled by {a:.3g} about O, exo4 chain (derivative 300 rad/s, low-pass 500 rad/s), "
                 f"Ts 0.1 ms{', delay' if delay else ''}", ca_, worst, sec)


if __name__ == "__main__":
    sys.exit(main())
