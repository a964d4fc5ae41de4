"""MISRA C:2012 on a generated package: cppcheck's MISRA addon, and the record of its deviations.

The addon (``cppcheck --addon=misra``; Debian's ``cppcheck`` ships ``addons/misra.py``) checks
the package's two C files as one program.  Two of its rules are whole-program ones: 2.5 (a macro
no translation unit uses) and 8.7 (an external function referenced from one translation unit
only).  A package is a library without a ``main``: its header's macros (joint names, limits,
gains) and its entry points exist for the firmware that includes it, so the analysis adds the
client of :func:`client_source`, which uses each public macro and calls each entry point once as
firmware would, and nothing else.  Every finding is reported, the client's too.

Rule numbers and categories only: the rule texts are MISRA's, not shipped with cppcheck.
"""

from __future__ import annotations

import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..errors import BuildError
from .build import load_manifest, run

CLIENT = "misra_client.c"


@dataclass(frozen=True)
class Finding:
    file: str  # the file's name (no folder)
    line: int
    rule: str  # "15.5"

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: MISRA C:2012 rule {self.rule}"


def _sizes(header: str, macro: str) -> dict[str, int]:
    """Public brace-initialiser macros of the header and their element counts."""
    out = {}
    for m in re.finditer(r"^#define (" + re.escape(macro) + r"_\w+) \{ (.*?) \}(?:  /\*.*)?$", header, re.M):
        body = re.sub(r'"(?:[^"\\]|\\.)*"', "s", m.group(2))
        out[m.group(1)] = body.count(",") + 1
    return out


def client_source(pkg_dir: str | Path) -> str:
    """A translation unit that uses the package's public API once, as firmware would: every macro
    of the header (the brace initialisers into arrays of their size, the status codes compared
    against a call's status) and every entry point, plain and ``_r``."""
    pkg_dir = Path(pkg_dir)
    man = load_manifest(pkg_dir)
    prefix, n = man["robot"]["prefix"], man["robot"]["n"]
    macro = prefix.upper()
    header = (pkg_dir / f"{prefix}.h").read_text()
    zero = "0.0f" if man["options"]["precision"] == "float" else "0.0"
    lines = [f"/* MISRA analysis client of {prefix} (rfl_codegen): uses its public API once. Not part of the package. */",
             f'#include "{prefix}.h"', "", f"int {prefix}_misra_client(void);", "",
             f"int {prefix}_misra_client(void)", "{"]
    arrays, uses = [], []
    for k, (name, count) in enumerate(sorted(_sizes(header, macro).items())):
        if name.endswith("_JOINT_NAMES"):
            arrays.append(f"  static const char *const c{k}[{count}] = {name};")
            uses.append(f"  if (c{k}[0][0] == '\\0') {{ status = {macro}_ERR_INPUT; }}")
        else:
            arrays.append(f"  static const {prefix}_real c{k}[{count}] = {name};")
            uses.append(f"  if (c{k}[0] > x[0]) {{ x[0] = c{k}[0]; }}")
    big = max([n] + [sz for f in man["functions"].values() for _, sz in f["inputs"] + f["outputs"]])
    lines += arrays
    lines += [f"  static {prefix}_real x[{big}];", f"  static {prefix}_real y[{big}];",
              f"  static {prefix}_work work;", f"  int status = {macro}_OK;", "  int s;"]
    if re.search(rf"^#define {macro}_N ", header, re.M):
        lines.append(f"  x[{macro}_N - 1] = {zero};")
    lines.append(f"  x[0] = (({macro}_SZ_W > 0) && ({macro}_SZ_IW > 0)) ? {zero} : x[0];")
    lines += uses
    for name, f in man["functions"].items():
        args = [f"&{prefix}_{name}_default_params" if nm == "p" else "x" for nm, _ in f["inputs"]] + ["y"]
        for call in (f"{prefix}_{name}({', '.join(args)})", f"{prefix}_{name}_r({', '.join(args)}, &work)"):
            lines += [f"  s = {call};", "  if (s < 0) {", "    status = s;", "  }"]
    codes = [m for m in ("SATURATED", "OUT_OF_REGION", "ERR_OUTPUT", "SATURATION")
             if re.search(rf"^#define {macro}_{m} ", header, re.M)]
    for c in codes:
        lines.append(f"  if (status == {macro}_{c}) {{ status = {macro}_OK; }}")
    if re.search(rf"^#define {macro}_\w+_NP ", header, re.M):
        for m in re.finditer(rf"^#define ({macro}_\w+_(?:P_\w+|NP)) ", header, re.M):
            lines.append(f"  if ({m.group(1)} < 0) {{ status = {macro}_ERR_INPUT; }}")
    lines += ["  return status;", "}", ""]
    return "\n".join(lines)


def cppcheck() -> str | None:
    return shutil.which("cppcheck")


def run_misra(pkg_dir: str | Path, client: bool = True, timeout: float = 600) -> list[Finding]:
    """Findings of cppcheck's MISRA addon on the package's C (and :func:`client_source`), sorted.

    Raises BuildError without cppcheck or when the addon does not run."""
    exe = cppcheck()
    if exe is None:
        raise BuildError("cppcheck not found on PATH (install it, e.g. apt-get install cppcheck)")
    pkg_dir = Path(pkg_dir)
    man = load_manifest(pkg_dir)
    prefix = man["robot"]["prefix"]
    with tempfile.TemporaryDirectory(prefix="rfl-misra-") as tmp:
        d = Path(tmp)
        names = [f"{prefix}.c", f"{prefix}.h", f"{prefix}_casadi.c", f"{prefix}_casadi.h"]
        for nm in names:
            shutil.copy(pkg_dir / nm, d / nm)
        srcs = [f"{prefix}.c", f"{prefix}_casadi.c"]
        if client:
            (d / CLIENT).write_text(client_source(pkg_dir))
            srcs.append(CLIENT)
        r = run([exe, "--addon=misra", "--std=c99", "--language=c", "-q", "--error-exitcode=0",
                 "--template={file}:{line}:{id}", *srcs], cwd=d, timeout=timeout)
        text = r.stderr + r.stdout
    out, bad = set(), []
    for line in text.splitlines():
        m = re.match(r"^(.+?):(\d+):misra-c2012-(\d+\.\d+)$", line.strip())
        if m:
            out.add(Finding(Path(m.group(1)).name, int(m.group(2)), m.group(3)))
        elif line.strip():
            bad.append(line.strip())
    if bad:
        raise BuildError("cppcheck's MISRA addon did not run cleanly: " + "; ".join(bad[:5]))
    return sorted(out, key=lambda f: (f.file, f.line, f.rule))


__all__ = ["CLIENT", "Finding", "client_source", "cppcheck", "run_misra"]
