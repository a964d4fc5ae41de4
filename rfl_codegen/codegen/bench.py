"""Speed of the emitted C: host ns per call, callgrind instructions, and executed instructions per call on the
emulated Cortex-M targets (qemu -icount: instructions, not cycles; docs/performance.md)."""

from __future__ import annotations

import re
from pathlib import Path

from ..model.robot import Robot
from .build import contract_flags, load_manifest, require, run, sources
from .crosscheck import sample_states
from .firmware import _fmt_row, build_firmware, run_qemu
from .targets import DEFAULT, target
from .templates import template_env

NSTATES = 64


def _context(man: dict, robot: Robot, functions: list[str]) -> dict:
    prec = man["options"]["precision"]
    prefix = man["robot"]["prefix"]
    X = sample_states(robot, NSTATES, seed=7)
    used = sorted({nm for f in functions for nm, _ in man["functions"][f]["inputs"] if nm != "p"})
    calls, max_out = [], 1
    for name in functions:
        f = man["functions"][name]
        args = [f"&{prefix}_{name}_default_params" if nm == "p" else f"v_{nm}[s]" for nm, _ in f["inputs"]]
        out = f["outputs"][0][1]
        max_out = max(max_out, out)
        calls.append({"name": name, "args": ", ".join(args), "out": out})
    return dict(banner=f"Benchmark harness for {prefix} (rfl_codegen). Not part of the generated package.",
                api_header=f"{prefix}.h", prefix=prefix, n=man["robot"]["n"], nstates=NSTATES,
                vectors={nm: [_fmt_row(r, prec) for r in X[nm]] for nm in used}, calls=calls, max_out=max_out)


def build_host_bench(pkg_dir: str | Path, robot: Robot, build_dir: str | Path, functions: list[str],
                     repeats: int = 31) -> Path:
    pkg_dir, build_dir = Path(pkg_dir), Path(build_dir)
    man = load_manifest(pkg_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    src = build_dir / "bench.c"
    src.write_text(template_env().get_template("c/bench.c.jinja2").render(repeats=repeats,
                                                                           **_context(man, robot, functions)))
    exe = build_dir / "bench"
    run([require("gcc"), "-O2", "-std=c99", *contract_flags(man), "-I", str(pkg_dir), str(src),
         *map(str, sources(pkg_dir, man)),
         "-o", str(exe), "-lm"])
    return exe


def host_ns_per_call(exe: Path, function: str, calls: int = 20000) -> tuple[float, float, float]:
    """(median, 25th, 75th percentile) ns per call."""
    out = run([str(exe), "time", function, str(calls)]).stdout.split()
    return float(out[1]), float(out[2]), float(out[3])


def callgrind_instructions(exe: Path, function: str, calls: int = 2000) -> float:
    """Instructions per call counted by valgrind's callgrind (deterministic), loop overhead included."""
    vg = require("valgrind")
    outfile = exe.parent / f"callgrind.{function}.out"
    run([vg, "--tool=callgrind", f"--callgrind-out-file={outfile}", f"--toggle-collect=run_{function}",
         str(exe), "count", function, str(calls)], timeout=600)
    text = outfile.read_text()
    m = re.search(r"^(?:summary|totals):\s*(\d+)", text, re.M)
    if not m:
        raise RuntimeError(f"no totals in {outfile}")
    return int(m.group(1)) / calls


def target_instructions(pkg_dir: str | Path, robot: Robot, build_dir: str | Path, functions: list[str],
                        calls: int = 200, target_name: str = DEFAULT) -> dict[str, float]:
    """Executed instructions per call on an emulated Cortex-M target (qemu -icount shift=0, SysTick,
    NOP-calibrated; default the M4F).  Instructions, not cycles: qemu counts one per instruction
    whatever it costs on a real core (wait states, caches, FPU and divide latencies)."""
    pkg_dir = Path(pkg_dir)
    man = load_manifest(pkg_dir)
    ctx = _context(man, robot, functions)
    main = template_env().get_template("firmware/bench_main.c.jinja2").render(ncalls=calls, core=target(target_name).core,
                                                                              **ctx)
    elf = build_firmware(pkg_dir, build_dir, main, name="bench", target_name=target_name)
    out = run_qemu(elf, icount=True, target_name=target_name)
    res = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in functions:
            res[parts[0]] = float(parts[1])
    return res


def m4f_instructions(pkg_dir: str | Path, robot: Robot, build_dir: str | Path, functions: list[str],
                     calls: int = 200) -> dict[str, float]:
    """:func:`target_instructions` on the Cortex-M4F."""
    return target_instructions(pkg_dir, robot, build_dir, functions, calls, "cortex-m4")


__all__ = ["build_host_bench", "callgrind_instructions", "host_ns_per_call", "m4f_instructions", "target_instructions"]
