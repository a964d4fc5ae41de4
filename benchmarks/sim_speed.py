"""Wall time of closed-loop simulation: 10 s of exo4 at dt = 0.1 ms (100,000 RK4 steps), target <= 2 s.

Python reference and compiled C (software in the loop through casadi.external) in the same run,
and the ctypes API loop for comparison (1 s only: it is a Python loop).
Run: .venv/bin/python benchmarks/sim_speed.py
"""

from __future__ import annotations

import tempfile
import time

from rfl_codegen.codegen.build import CLibrary, compile_shared, load_manifest
from rfl_codegen.codegen.emit import GenOptions, generate
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.robot import load_robot
from rfl_codegen.report.format import table
from rfl_codegen.sim.references import make_reference
from rfl_codegen.sim.sensors import preset
from rfl_codegen.sim.simulate import SimConfig, external_law, reference_grid, simulate


def main():
    exo = load_robot("exo4")
    d = make_design(exo)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for ctrl in ("taylor_pd", "computed_torque"):
            _, pkg = generate(d, f"{tmp}/{ctrl}", GenOptions(controllers=(ctrl,), plant=False))
            for mode, t_end in (("python", 10.0), ("sil", 10.0), ("sil-api", 1.0)):
                cfg = SimConfig(t_end=t_end, sensors=preset("exo4"))
                ref = make_reference("exo4", reference_grid(cfg), 4)
                t0 = time.perf_counter()
                if mode == "python":
                    r = simulate(exo, controller_function(d, ctrl), ref, cfg)
                elif mode == "sil":
                    r = simulate(exo, external_law(pkg, f"{tmp}/ext_{ctrl}", ctrl), ref, cfg, mode="sil")
                else:
                    lib = CLibrary(compile_shared(pkg, f"{tmp}/b_{ctrl}"), load_manifest(pkg))
                    r = simulate(exo, None, ref, cfg, mode="sil-api", clib=lib, c_name=ctrl)
                total = time.perf_counter() - t0
                steps = int(round(t_end / cfg.dt))
                rows.append([ctrl, mode, f"{t_end:g}", steps, f"{r.wall_time:.2f}", f"{total:.2f}",
                             f"{1e6 * r.wall_time / steps:.1f}"])
    print("exo4, trajectory (36), exo4 sensor chain, RK4 at 0.1 ms, controller every step:")
    print(table(["controller", "mode", "simulated s", "RK4 steps", "loop wall s", "with set-up s", "us/step"], rows))


if __name__ == "__main__":
    main()
