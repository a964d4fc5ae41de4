"""Compile generated packages (host gcc, arm-none-eabi-gcc) and call them through ctypes."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np

from ..errors import BuildError

STRICT_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Wdouble-promotion",
                "-Wfloat-conversion", "-Werror"]
CORTEX_M4_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]
DOUBLE_MATH = ("sin", "cos", "tan", "sincos", "asin", "acos", "atan", "atan2", "sqrt", "exp", "log", "pow", "fabs",
               "floor", "ceil", "fmod", "sinh", "cosh", "tanh", "__aeabi_dadd", "__aeabi_dmul", "__aeabi_ddiv",
               "__aeabi_dsub", "__aeabi_f2d", "__aeabi_d2f")


def contract_flags(manifest: dict) -> list[str]:
    """The compiler flags of the package's ``fp_contract`` option: every build of it uses these."""
    return ["-ffp-contract=fast"] if manifest.get("options", {}).get("fp_contract") else ["-ffp-contract=off"]


def which(tool: str) -> str | None:
    return shutil.which(tool)


def require(tool: str) -> str:
    path = which(tool)
    if path is None:
        raise BuildError(f"{tool} not found on PATH (install it, e.g. apt-get install gcc-arm-none-eabi qemu-system-arm)")
    return path


def run(cmd: list[str], cwd: str | Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    try:
        r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise BuildError(f"timed out after {timeout:.0f} s: {' '.join(cmd[:3])} ...") from None
    if r.returncode != 0:
        msg = [ln.strip() for ln in (r.stderr or r.stdout).strip().splitlines() if ln.strip()]
        first = next((ln for ln in msg if "error" in ln.lower()), msg[0] if msg else "no output")
        more = f" (and {len(msg) - 1} more lines)" if len(msg) > 1 else ""
        raise BuildError(f"{Path(cmd[0]).name} failed (exit {r.returncode}): {first}{more}")
    return r


def load_manifest(pkg_dir: str | Path) -> dict:
    """A package's manifest.json, checked for the shape the tools read (BuildError in one line if not)."""
    from ..validate import load_json
    from .manifest import validate_manifest

    p = Path(pkg_dir) / "manifest.json"
    if not p.exists():
        raise BuildError(f"{pkg_dir}: no manifest.json (not a generated package)")
    if p.is_dir():
        raise BuildError(f"{p} is a folder, not the package's manifest")
    # size, UTF-8, JSON syntax, nesting depth, field lengths, finite numbers: rfl_codegen.validate
    man = load_json(p, str(p), err=lambda reason: BuildError(f"{p}: {reason}"))
    return validate_manifest(man, p)


def sources(pkg_dir: Path, manifest: dict) -> list[Path]:
    prefix = manifest["robot"]["prefix"]
    return [pkg_dir / f"{prefix}.c", pkg_dir / f"{prefix}_casadi.c"]


def compile_shared(pkg_dir: str | Path, build_dir: str | Path, extra: list[str] | None = None,
                   cc: str = "gcc", tag: str = "") -> Path:
    """Build ``lib<prefix><tag>.so`` from a package with the strict flags (plus ``extra``)."""
    pkg_dir, build_dir = Path(pkg_dir), Path(build_dir)
    man = load_manifest(pkg_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    out = build_dir / f"lib{man['robot']['prefix']}{tag}.so"
    cmd = [require(cc), *STRICT_FLAGS, *contract_flags(man), "-O2", "-fPIC", "-shared", *(extra or []), "-I", str(pkg_dir),
           *map(str, sources(pkg_dir, man)), "-o", str(out), "-lm"]
    run(cmd)
    return out


def loader_source(manifest: dict) -> str:
    """CasADi's loader interface (``<name>_n_in``, ``_sparsity_in``, ``_work``, ...) of a package's
    functions, written from its manifest for :func:`compile_casadi_external`.  The package leaves
    CasADi's own out (no firmware calls it; docs/misra.md); every input and output is a dense column
    of the size the manifest gives."""
    cg = f"{manifest['robot']['prefix']}_cg"
    sz_w = manifest["work"]["sz_w"]
    out = ["/* CasADi loader interface for casadi.external (rfl_codegen, build only). */",
           "typedef long long casadi_int;", ""]
    for name, f in manifest["functions"].items():
        fn = f"{cg}_{name}"
        sigs = {"in": f["inputs"], "out": f["outputs"]}
        for kind, sig in sigs.items():
            pats = ", ".join(f"{{{sz}, 1, 1}}" for _, sz in sig)
            names = ", ".join(f'"{nm}"' for nm, _ in sig)
            out += [f"static const casadi_int {fn}_sp_{kind}[{len(sig)}][3] = {{{pats}}};",
                    f"static const char *const {fn}_names_{kind}[{len(sig)}] = {{{names}}};",
                    f"casadi_int {fn}_n_{kind}(void) {{ return {len(sig)}; }}",
                    f"const char *{fn}_name_{kind}(casadi_int i) {{ return (i >= 0 && i < {len(sig)}) ? "
                    f"{fn}_names_{kind}[i] : 0; }}",
                    f"const casadi_int *{fn}_sparsity_{kind}(casadi_int i) {{ return (i >= 0 && i < {len(sig)}) ? "
                    f"{fn}_sp_{kind}[i] : 0; }}"]
        out += [f"int {fn}_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w) {{",
                f"  if (sz_arg) *sz_arg = {len(f['inputs'])};",
                f"  if (sz_res) *sz_res = {len(f['outputs'])};",
                "  if (sz_iw) *sz_iw = 0;",
                f"  if (sz_w) *sz_w = {sz_w};",
                "  return 0;", "}", ""]
    return "\n".join(out)


def compile_casadi_external(pkg_dir: str | Path, build_dir: str | Path, cc: str = "gcc") -> Path:
    """The package's CasADi source alone as a shared library that ``casadi.external`` can load
    (its interface needs ``casadi_int`` = long long, ``<PREFIX>_CG_INT`` in the package; the arithmetic is
    the shipped code), with the
    loader interface of :func:`loader_source`."""
    pkg_dir, build_dir = Path(pkg_dir), Path(build_dir)
    man = load_manifest(pkg_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    out = build_dir / f"lib{man['robot']['prefix']}_external.so"
    loader = build_dir / f"{man['robot']['prefix']}_loader.c"
    loader.write_text(loader_source(man))
    run([require(cc), "-std=c99", "-O2", "-fPIC", "-shared", f"-D{man['robot']['prefix'].upper()}_CG_INT=long long",
         str(pkg_dir / f"{man['robot']['prefix']}_casadi.c"), str(loader), "-o", str(out), "-lm"])
    return out


class CLibrary:
    """A compiled package called through ctypes, with numpy in and out."""

    def __init__(self, so_path: str | Path, manifest: dict):
        self.manifest = manifest
        self.lib = ctypes.CDLL(str(so_path))
        self.real = ctypes.c_double if manifest["options"]["precision"] == "double" else ctypes.c_float
        self.dtype = np.float64 if self.real is ctypes.c_double else np.float32
        self._fns = {}
        for name, f in manifest["functions"].items():
            fn = getattr(self.lib, f["c_name"])
            nargs = len(f["inputs"]) + len(f["outputs"])
            fn.argtypes = [ctypes.POINTER(self.real)] * nargs
            fn.restype = ctypes.c_int
            self._fns[name] = (fn, f)

    def call(self, name: str, *inputs) -> tuple[int, list[np.ndarray]]:
        fn, f = self._fns[name]
        args, outs = [], []
        for (nm, sz), x in zip(f["inputs"], inputs):
            a = np.ascontiguousarray(np.asarray(x, dtype=self.dtype).reshape(-1))
            if a.size != sz:
                raise ValueError(f"{name}: input {nm} needs {sz} values, got {a.size}")
            args.append(a)
        for _, sz in f["outputs"]:
            outs.append(np.zeros(sz, dtype=self.dtype))
        ptrs = [a.ctypes.data_as(ctypes.POINTER(self.real)) for a in args + outs]
        status = fn(*ptrs)
        return int(status), outs

    def functions(self) -> list[str]:
        return list(self._fns)


def nm_undefined(obj: str | Path, nm: str = "nm") -> set[str]:
    r = run([require(nm), "-u", str(obj)])
    return {line.split()[-1] for line in r.stdout.splitlines() if line.strip()}


def double_math_symbols(obj: str | Path, nm: str = "nm") -> set[str]:
    """Undefined double-precision maths symbols an object file needs."""
    return {s for s in nm_undefined(obj, nm) if s in DOUBLE_MATH}
