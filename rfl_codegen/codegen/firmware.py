"""Cortex-M firmware (bare metal on the qemu boards of :mod:`.targets`) and host sanitizer runs of a
fixed vector set, plus the flash/RAM/stack footprint of a package."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..errors import BuildError
from ..model.robot import Robot
from .build import STRICT_FLAGS, contract_flags, load_manifest, require, run, sources
from .cformat import c_literal
from .crosscheck import CheckRow, check_states, compare, expected_region, reference_outputs
from .stack import load_call_graph, stack_of
from .targets import DEFAULT, Target, target
from .templates import template_env

QEMU = "qemu-system-arm"
ARM_CC = "arm-none-eabi-gcc"


def _fmt_row(row, prec: str) -> str:
    return ", ".join(c_literal(float(x), prec) for x in row)


def render_vectors_main(pkg_dir: Path, man: dict, X: dict) -> str:
    """A C main that runs the samples ``X`` through every function and prints the outputs."""
    prec = man["options"]["precision"]
    prefix = man["robot"]["prefix"]
    n = man["robot"]["n"]
    used = sorted({nm for f in man["functions"].values() for nm, _ in f["inputs"] if nm != "p"})
    vectors = {nm: [_fmt_row(r, prec) for r in X[nm]] for nm in used}
    calls, max_out = [], 1
    for name, f in man["functions"].items():
        args = []
        for nm, _ in f["inputs"]:
            args.append(f"&{prefix}_{name}_default_params" if nm == "p" else f"v_{nm}[k]")
        out = f["outputs"][0][1]
        max_out = max(max_out, out)
        calls.append({"name": name, "args": ", ".join(args), "out": out})
    banner = f"Test harness for {prefix} (rfl_codegen). Not part of the generated package."
    return template_env().get_template("c/vectors_main.c.jinja2").render(
        banner=banner, api_header=f"{prefix}.h", prefix=prefix, n=n, samples=len(X["q"]), vectors=vectors,
        calls=calls, max_out=max_out, fmt="%.17e" if prec == "double" else "%.9e")


def parse_output(text: str, man: dict, samples: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Parse "<function> <k> <status> <y...>" lines into per-function status and outputs."""
    if "done" not in text.split():
        tail = "\n".join(text.strip().splitlines()[-3:])
        raise BuildError(f"the vector program did not finish (last output: {tail!r})")
    res = {name: (np.full(samples, -99), np.full((samples, f["outputs"][0][1]), np.nan))
           for name, f in man["functions"].items()}
    for line in text.splitlines():
        parts = line.split()
        if len(parts) < 3 or parts[0] not in res:
            continue
        st, ys = res[parts[0]]
        k = int(parts[1])
        st[k] = int(parts[2])
        ys[k] = [float(v) for v in parts[3:]]
    return res


def _compare_all(man, robot, X, parsed) -> list[CheckRow]:
    prec = man["options"]["precision"]
    dtype = np.float64 if prec == "double" else np.float32
    rows = []
    for name, (_, r_out) in reference_outputs(robot, man, X, dtype).items():
        st, c_out = parsed[name]
        rows.append(compare(name, prec, r_out, c_out, st, expected_region(man, name, X)))
    return rows


def _quantize(X: dict, prec: str) -> dict:
    dt = np.float64 if prec == "double" else np.float32
    return {k: v.astype(dt).astype(np.float64) for k, v in X.items()}


def run_sanitized(pkg_dir: str | Path, robot: Robot, build_dir: str | Path, samples: int = 1000,
                  seed: int = 0) -> list[CheckRow]:
    """Host build with -fsanitize=address,undefined of the vector program; compare with the reference."""
    pkg_dir, build_dir = Path(pkg_dir), Path(build_dir)
    man = load_manifest(pkg_dir)
    X = _quantize(check_states(robot, man, samples, seed), man["options"]["precision"])
    main_c = build_dir / "vectors_main.c"
    build_dir.mkdir(parents=True, exist_ok=True)
    main_c.write_text(render_vectors_main(pkg_dir, man, X))
    exe = build_dir / "vectors_asan"
    run([require("gcc"), *STRICT_FLAGS, *contract_flags(man), "-O1", "-g", "-fsanitize=address,undefined",
         "-fno-sanitize-recover=all",
         "-fno-omit-frame-pointer", "-I", str(pkg_dir), str(main_c), *map(str, sources(pkg_dir, man)), "-o", str(exe),
         "-lm"])
    r = run([str(exe)], timeout=600)
    if r.stderr.strip():
        raise BuildError(f"sanitizer reported:\n{r.stderr[:2000]}")
    return _compare_all(man, robot, X, parse_output(r.stdout, man, len(X["q"])))


def build_firmware(pkg_dir: str | Path, build_dir: str | Path, main_source: str, name: str = "fw",
                   opt: str = "-O2", target_name: str = DEFAULT) -> Path:
    """Link a bare-metal image of the package with ``main_source`` for the target ``target_name``
    (:data:`~rfl_codegen.codegen.targets.TARGETS`): its start-up, linker script and flags."""
    pkg_dir, build_dir = Path(pkg_dir), Path(build_dir)
    man = load_manifest(pkg_dir)
    tg = target(target_name)
    build_dir.mkdir(parents=True, exist_ok=True)
    env = template_env()
    banner = f"Firmware start-up for {man['robot']['prefix']} (rfl_codegen)."
    (build_dir / "startup.c").write_text(env.get_template("firmware/startup.c.jinja2").render(
        banner=banner, core=tg.core, board=tg.board, fpu=tg.fpu))
    from .templates import templates_dir

    ld = templates_dir() / "firmware" / tg.linker_script
    (build_dir / f"{name}_main.c").write_text(main_source)
    elf = build_dir / f"{name}.elf"
    cc = require(ARM_CC)
    run([cc, *tg.flags, opt, "-std=c99", *contract_flags(man), "-ffunction-sections", "-fdata-sections",
         "-I", str(pkg_dir),
         str(build_dir / "startup.c"), str(build_dir / f"{name}_main.c"), *map(str, sources(pkg_dir, man)),
         "-nostartfiles", "--specs=rdimon.specs", "-T", str(ld), "-Wl,--gc-sections", "-o", str(elf), "-lm"])
    return elf


def _qemu_cmd(elf, tg: Target, icount: bool = False) -> list[str]:
    cmd = [require(QEMU), "-M", tg.board, "-nographic", "-semihosting-config", "enable=on,target=native",
           "-kernel", str(elf)]
    if icount:
        cmd[1:1] = ["-icount", "shift=0"]
    return cmd


def run_qemu(elf: str | Path, timeout: float = 300, icount: bool = False, target_name: str = DEFAULT) -> str:
    r = run(_qemu_cmd(elf, target(target_name), icount), timeout=timeout)
    return r.stdout


def crosscheck_firmware(pkg_dir: str | Path, robot: Robot, build_dir: str | Path, samples: int = 200,
                        seed: int = 0, progress: bool | None = False, target_name: str = DEFAULT) -> list[CheckRow]:
    """Run the vector set on an emulated Cortex-M and compare the printed outputs with the reference.

    Parameters
    ----------
    pkg_dir : str or Path
        A generated package.
    robot : Robot
        The robot it was generated from (the reference).
    build_dir : str or Path
        Where the firmware is built.
    samples : int
        Seeded random states.
    seed : int
    progress : bool or None
        A bar on stderr over the emulated calls (None: only on a terminal).
    target_name : str
        A key of :data:`~rfl_codegen.codegen.targets.TARGETS` (default the Cortex-M4F).

    Returns
    -------
    list of CheckRow
        One per function.
    """
    from .. import progress as prog

    pkg_dir = Path(pkg_dir)
    man = load_manifest(pkg_dir)
    tg = target(target_name)
    X = _quantize(check_states(robot, man, samples, seed), man["options"]["precision"])
    samples = len(X["q"])
    bar = prog.bar(samples * len(man["functions"]), f"crosscheck {man['robot']['name']} on {tg.name}", "call",
                   progress)
    try:
        bar.set_description_str(f"crosscheck {man['robot']['name']} on {tg.name} (building)")
        elf = build_firmware(pkg_dir, build_dir, render_vectors_main(pkg_dir, man, X), target_name=tg.name)
        bar.set_description_str(f"crosscheck {man['robot']['name']} on {tg.name}")
        out = _run_qemu_counting(_qemu_cmd(elf, tg), set(man["functions"]), bar)
    finally:
        bar.close()
    return _compare_all(man, robot, X, parse_output(out, man, samples))


def _run_qemu_counting(cmd: list[str], names: set[str], bar, timeout: float = 600) -> str:
    """:func:`run_qemu`, reading the output as it comes and moving ``bar`` by one per function call printed."""
    import subprocess
    import threading

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    timer = threading.Timer(timeout, proc.kill)
    timer.start()
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            head = line.split(" ", 1)[0]
            if head in names:
                bar.update(1)
        err = proc.stderr.read()
        rc = proc.wait()
    finally:
        timer.cancel()
    if rc != 0:
        if rc < 0:
            raise BuildError(f"timed out after {timeout:.0f} s: {' '.join(cmd[:3])} ...")
        msg = (err or "".join(lines)).strip().splitlines()
        raise BuildError(f"{Path(cmd[0]).name} failed (exit {rc}):\n" + "\n".join(msg[:20]))
    return "".join(lines)


# ------------------------------------------------------------------ footprint


def _sym(table: dict[str, int], name: str) -> int:
    """Size of a symbol including GCC's clones of it (``name.constprop.0``, ``name.isra.0``, ...)."""
    hits = [v for k, v in table.items() if k == name or k.startswith(name + ".")]
    return max(hits) if hits else 0


def measure_footprint(files: dict[str, bytes], manifest: dict, target_name: str = DEFAULT) -> dict:
    """Flash, RAM and stack of the package on a Cortex-M target (arm-none-eabi-gcc -O2; default the M4F).

    ``stack_bytes`` is the deepest path of frames from the plain entry point through the compiler's
    call graph (``-fstack-usage -fcallgraph-info=su``: the entry, its ``_r`` twin, the CasADi function
    and every clone it calls); the C library functions on the way (``sinf``, ``cosf``) are named in
    ``stack_library_calls``, not counted."""
    cc = require(ARM_CC)
    size_tool = require("arm-none-eabi-size")
    nm_tool = require("arm-none-eabi-nm")
    prefix = manifest["robot"]["prefix"]
    flags = list(target(target_name).flags)
    with tempfile.TemporaryDirectory(prefix="rfl-footprint-") as tmp:
        d = Path(tmp)
        for name, data in files.items():
            (d / name).write_bytes(data)
        objs = []
        for src in (f"{prefix}.c", f"{prefix}_casadi.c"):
            obj = d / (src[:-2] + ".o")
            run([cc, *flags, "-O2", "-std=c99", *contract_flags(manifest), "-ffunction-sections",
                 "-fdata-sections", "-fstack-usage",
                 "-fcallgraph-info=su", "-I", str(d), "-c", str(d / src), "-o", str(obj)])
            objs.append(obj)
        version = run([cc, "-dumpversion"]).stdout.strip()
        sizes = {}
        r = run([size_tool, *map(str, objs)])
        for line in r.stdout.splitlines()[1:]:
            t, dt, b = (int(x) for x in line.split()[:3])
            key = Path(line.split()[-1]).name
            sizes[key] = {"text": t, "data": dt, "bss": b}
        code = {}
        r = run([nm_tool, "-S", "--size-sort", *map(str, objs)])
        for line in r.stdout.splitlines():
            parts = line.split()
            if len(parts) == 4 and parts[2] in "tTrRdDbB":
                code[parts[3]] = int(parts[1], 16)
        graph = load_call_graph(sorted(d.glob("*.ci")))
    per_fn = {}
    for i, name in enumerate(manifest["functions"]):
        # API wrapper -> CasADi entry -> its algorithm (CASADI_PREFIX renames casadi_f<i>)
        chain = [f"{prefix}_{name}_r", f"{prefix}_cg_{name}", f"{prefix}_cg_f{i}"]
        st = stack_of(graph, f"{prefix}_{name}")
        if not st["bounded"]:
            raise BuildError(f"{prefix}_{name}: the compiler reports a dynamic or recursive stack")
        per_fn[name] = {
            "code_bytes": sum(_sym(code, s) for s in chain) + _sym(code, f"{prefix}_{name}"),
            "stack_bytes": st["bytes"],
            "stack_path": st["path"],
            "stack_library_calls": st["library"],
        }
    return {
        "compiler": f"arm-none-eabi-gcc {version}",
        "flags": " ".join(flags + ["-O2", *contract_flags(manifest)]),
        "objects": sizes,
        "static_work_bytes": manifest["work"]["bytes"],
        "functions": per_fn,
    }


def measure_footprints(files: dict[str, bytes], manifest: dict) -> dict:
    """:func:`measure_footprint` on the Cortex-M4F (the manifest's ``footprint``, as before), with
    ``targets``: per target of :data:`~rfl_codegen.codegen.targets.TARGETS` its flags, flash (text +
    data of the two objects), RAM (data + bss: the static work area and the constants' copies) and
    per function code and worst-case stack bytes."""
    from concurrent.futures import ThreadPoolExecutor

    from .targets import TARGETS

    with ThreadPoolExecutor(max_workers=2) as pool:
        got = dict(zip(TARGETS, pool.map(lambda t: measure_footprint(files, manifest, t), TARGETS)))
    out = dict(got[DEFAULT])
    out["targets"] = {
        t: {"flags": fp["flags"],
            "flash_bytes": sum(o["text"] + o["data"] for o in fp["objects"].values()),
            "ram_bytes": sum(o["data"] + o["bss"] for o in fp["objects"].values()),
            "functions": {k: {"code_bytes": f["code_bytes"], "stack_bytes": f["stack_bytes"]}
                          for k, f in fp["functions"].items()}}
        for t, fp in got.items()}
    return out


def footprint_text(fp: dict) -> str:
    """The footprint of a manifest as terminal lines: per target flash and RAM, then code and worst-case
    stack bytes per function and target (the C library's frames, e.g. sinf, not counted)."""
    from ..report.format import table

    tg = fp.get("targets") or {DEFAULT: {"flash_bytes": sum(o["text"] + o["data"] for o in fp["objects"].values()),
                                         "ram_bytes": sum(o["data"] + o["bss"] for o in fp["objects"].values()),
                                         "functions": fp["functions"]}}
    from .targets import TARGETS

    names = [t for t in TARGETS if t in tg] + sorted(t for t in tg if t not in TARGETS)  # the manifest sorts keys
    rows = [["flash (text+data)", *[tg[t]["flash_bytes"] for t in names]],
            ["RAM (data+bss)", *[tg[t]["ram_bytes"] for t in names]]]
    for fn in tg[names[0]]["functions"]:
        rows.append([f"{fn} code / stack", *[f"{tg[t]['functions'][fn]['code_bytes']} / "
                                            f"{tg[t]['functions'][fn]['stack_bytes']}" for t in names]])
    return (f"footprint, bytes ({fp['compiler']} -O2; code and stack without the C library's: sinf, cosf and "
            "the M0's software float; stack: the worst path from the entry point):\n"
            + table(["", *names], rows, "l" + "r" * len(names)))


__all__ = ["ARM_CC", "QEMU", "build_firmware", "crosscheck_firmware", "footprint_text", "measure_footprint",
           "measure_footprints", "parse_output", "render_vectors_main", "run_qemu", "run_sanitized"]
