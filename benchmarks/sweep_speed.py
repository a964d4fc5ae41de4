"""The compiled closed loop against today's reference loop, in the same run: 100,000 steps of exo4.

10 s of trajectory (36) at dt = 0.1 ms with the exo4 sensor chain, controller every step, saturation on;
the Python reference is ``simulate`` in mode ``python`` (the CasADi mapaccum loop) on the nominal plant,
the compiled loop (``rfl_codegen.sim.compiled``) runs the same plant with its parameters as run-time
inputs (nominal values).  Set-up (emitting and compiling the C) is printed apart from the run.
Run: .venv/bin/python benchmarks/sweep_speed.py
"""

from __future__ import annotations

import tempfile
import time

import numpy as np

from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.robot import load_robot
from rfl_codegen.report.format import table
from rfl_codegen.sim.compiled import compile_loop, nominal_params
from rfl_codegen.sim.references import make_reference
from rfl_codegen.sim.sensors import initial_sensor_state, preset
from rfl_codegen.sim.simulate import SimConfig, _reference_on_grid, reference_grid, simulate


def main():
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
            py = simulate(exo, law, ref, cfg)
            t0 = time.perf_counter()
            cl = compile_loop(exo, law, cfg, f"{tmp}/{ctrl}")
            setup = time.perf_counter() - t0
            best = np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                run = cl.run(R, nominal_params(4), x0, s0, record=False)
                best = min(best, time.perf_counter() - t0)
            rec = cl.run(R, nominal_params(4), x0, s0, record=True)
            diff = float(np.max(np.abs(rec.out[:, :8] - np.hstack([py.q, py.dq]))))
            assert run.steps == steps
            us_py, us_c = 1e6 * py.wall_time / steps, 1e6 * best / steps
            rows.append([ctrl, steps, f"{us_py:.2f}", f"{us_c:.3f}", f"{us_py / us_c:.0f}x", f"{setup:.2f}",
                         f"{diff:.1e}"])
    print("exo4, trajectory (36), exo4 sensor chain, RK4 at 0.1 ms, controller every step, 100,000 steps:")
    print(table(["controller", "steps", "reference us/step", "compiled us/step", "speed-up", "build s",
                 "max |x_C - x_py|"], rows))


if __name__ == "__main__":
    main()
