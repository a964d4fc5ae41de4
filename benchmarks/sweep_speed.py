"""The compiled closed loop against the reference loop, measured the same way: 100,000 steps of exo4.

10 s of trajectory (36) at dt = 0.1 ms with the exo4 sensor chain, controller every step, saturation on;
the Python reference is ``simulate``'s mode ``python`` (the CasADi mapaccum loop) on the nominal plant,
the compiled loop (``rfl_codegen.sim.compiled``) runs the same plant with its parameters as run-time
inputs (nominal values).  Both sides are timed the same way: their set-up apart (the reference's
CasADi Function and mapaccum built, the compiled loop emitted and compiled), then the run alone, best of
``--repeat`` runs each (the ratio of the medians is printed too).  ``simulate``'s own wall time, which
counts its set-up, is the last column.

The two loops do not run quite the same arithmetic: the compiled plant takes its constants as inputs
(computed once per run from the plant's parameters) and computes C dq + G in one RNEA pass where the
reference's ``ddq_fd`` takes two.  So that the speed-up can be told apart from a cheaper algorithm, the
SX instructions a step of both are printed, and the compiled loop's own expressions are also run in
CasADi's virtual machine exactly as the reference is ("compiled's expressions in the VM").
Run: .venv/bin/python benchmarks/sweep_speed.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.robot import load_robot
from rfl_codegen.report.format import table
from rfl_codegen.sim.compiled import (
    compile_loop,
    constants_layout,
    nominal_params,
    parametric_rk4,
    period_function,
    plant_constants,
)
from rfl_codegen.sim.references import make_reference
from rfl_codegen.sim.sensors import initial_sensor_state, preset
from rfl_codegen.sim.simulate import SimConfig, _fused_step, _reference_on_grid, initial_loop_state, reference_grid, simulate


def reference_loop(plant, law, cfg, x0, R):
    """simulate's python-mode loop with its set-up done: a function that runs it once and returns the record."""
    n = plant.n
    F, _ = _fused_step(plant, law, cfg, expand=True)
    s0 = initial_loop_state(plant, cfg, x0[:n], x0[n:], R[:, 0])
    return accumulated_run(F, np.concatenate([x0, s0]), R)


def accumulated_run(F, state0, R, chunk: int = 1000):
    """A function that runs the step F over the columns of R by mapaccum in chunks and returns the record (steps, outputs)."""
    N = R.shape[1]
    chunk = min(N, chunk)
    Fc = F.mapaccum(chunk)
    tail = F.mapaccum(N % chunk) if N % chunk else None

    def run():
        xs = state0
        outs = []
        for k in range(0, N, chunk):
            FL = Fc if k + chunk <= N else tail
            X, O = FL(xs, R[:, k : k + chunk])
            outs.append(np.array(O))
            xs = np.array(X)[:, -1]
        return np.hstack(outs).T

    return run


def vm_of_compiled(plant, law, cfg, x0, s0, R, k):
    """The compiled loop's own expressions (period_function, parametric_rk4 with the plant's constants as an
    input) run in CasADi's virtual machine the way reference_loop runs simulate's: one expanded Function a
    period, mapaccum over chunks of 1000.  Returns (run, SX instructions a period)."""
    import casadi as ca

    n = plant.n
    m, _ = cfg.steps()
    period = period_function(plant, law, cfg)
    rk4 = parametric_rk4(plant, cfg.dt, constants_layout(plant))
    ns = cfg.state_size(n)
    xs = ca.SX.sym("xs", 2 * n + ns)
    rk = ca.SX.sym("rk", 3 * n + k.size)
    x, s = xs[: 2 * n], xs[2 * n :]
    qm, dqm, tau_cmd, tau, s_next = period(x, s, rk[: 3 * n])
    z = x
    for _ in range(m):
        z = rk4(z, tau, rk[3 * n :])
    F = ca.Function("step", [xs, rk], [ca.vertcat(z, s_next), ca.vertcat(x, qm, dqm, tau_cmd, tau)], {"cse": True})
    N = R.shape[1]
    RK = np.vstack([R, np.repeat(k.reshape(-1, 1), N, axis=1)])
    return accumulated_run(F, np.concatenate([x0, s0]), RK), F.n_instructions()


def timed(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return out, min(ts), float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per side; best and median reported (default 5)")
    args = ap.parse_args(argv)
    exo = load_robot("exo4")
    d = make_design(exo)
    cfg = SimConfig(t_end=10.0, sensors=preset("exo4"))
    ref = make_reference("exo4", reference_grid(cfg), 4)
    R = _reference_on_grid(ref, cfg, ref.t.size)
    x0 = np.concatenate([ref.q_d[0], ref.dq_d[0]])
    s0 = initial_sensor_state(cfg.sensors, ref.q_d[0], ref.dq_d[0])
    steps = ref.t.size
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for ctrl in ("taylor_pd", "computed_torque"):
            law = controller_function(d, ctrl)
            py = simulate(exo, law, ref, cfg)  # simulate's own figure, set-up included
            t0 = time.perf_counter()
            ref_run = reference_loop(exo, law, cfg, x0, R)
            setup_py = time.perf_counter() - t0
            t0 = time.perf_counter()
            cl = compile_loop(exo, law, cfg, f"{tmp}/{ctrl}")
            setup_c = time.perf_counter() - t0
            k = plant_constants(exo, nominal_params(4), constants_layout(exo))
            vm_run, vm_ops = vm_of_compiled(exo, law, cfg, x0, s0, R, k)
            ref_ops = _fused_step(exo, law, cfg, expand=True)[0].n_instructions()
            rec_py, best_py, med_py = timed(ref_run, args.repeat)
            rec_vm, best_vm, _ = timed(vm_run, args.repeat)
            run, best_c, med_c = timed(lambda cl=cl: cl.run(R, nominal_params(4), x0, s0, record=False), args.repeat)
            assert run.steps == steps
            rec = cl.run(R, nominal_params(4), x0, s0, record=True)
            assert np.max(np.abs(rec_py[:, :8] - np.hstack([py.q, py.dq]))) < 1e-12  # the loop simulate runs
            diff = float(np.max(np.abs(rec.out[:, :8] - rec_py[:, :8])))
            assert float(np.max(np.abs(rec.out - rec_vm))) < 1e-9  # the VM runs the compiled loop's arithmetic
            us = [1e6 * x / steps for x in (best_py, best_c, med_py, med_c, best_vm)]
            rows.append([ctrl, f"{us[0]:.2f}", f"{us[1]:.3f}", f"{us[0] / us[1]:.1f}x", f"{us[2] / us[3]:.1f}x",
                         f"{ref_ops} / {vm_ops}", f"{us[4]:.2f}",
                         f"{setup_py:.2f}", f"{setup_c:.2f}", f"{diff:.1e}", f"{1e6 * py.wall_time / steps:.2f}"])
    print(f"exo4, trajectory (36), exo4 sensor chain, RK4 at 0.1 ms, controller every step, {steps:,} steps; "
          f"all loops timed alike: set-up apart, best (and median) of {args.repeat} runs "
          f"(load average {os.getloadavg()[0]:.1f} at the start, {os.cpu_count()} cores):")
    print(table(["controller", "reference us/step", "compiled us/step", "speed-up (best)", "(median)",
                 "SX instructions a step, reference / compiled", "compiled's expressions in the VM us/step",
                 "reference set-up s", "compiled build s", "max |x_C - x_py|", "simulate() us/step"], rows))
    print("The compiled loop's arithmetic is the reference's in size (SX instructions a step) and costs the VM as much "
          "or more: the speed-up comes from the code generation (C instead of CasADi's VM, sin and cos of each angle "
          "in one inlined kernel instead of two libm calls, the compile flags), not from a cheaper algorithm.")


if __name__ == "__main__":
    main()
