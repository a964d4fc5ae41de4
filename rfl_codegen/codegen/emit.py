"""Emit dependency-free C: CasADi's code generator wrapped in Jinja2 templates.

The flow is ``render_package`` (everything in memory, deterministic) then
``write_package`` (atomic, inside the output folder only).  ``rfl-codegen
check`` re-renders from the manifest and compares bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import unicodedata
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .. import __version__
from ..control.laws import (
    CONTROLLER_DOC,
    CONTROLLERS,
    INPUTS,
    TAYLOR_CONTROLLERS,
    ParamLayout,
    controller_function,
    make_design,
    plant_functions,
)
from ..errors import GenerationError
from ..model.robot import Robot
from .opcount import count_ops
from .templates import template_env

PLANT = ("inverse_dynamics", "forward_dynamics", "mass_matrix", "coriolis_torque", "gravity_torque")
PRECISIONS = ("double", "float")
_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log", "sqrt",
         "pow", "fabs", "floor", "ceil", "fmod", "fmin", "fmax", "copysign", "erf", "expm1", "log1p", "hypot")
_MATH_RE = re.compile(r"(?<![\w.])(" + "|".join(_MATH) + r")\(")
_LITERAL_RE = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+|\.\d+(?:[eE][+-]?\d+)?)(?![\w.])")


def c_identifier(name: str) -> str:
    """A safe lower-case identifier part from any spec name: ASCII letters, digits and single
    underscores, starting with a letter.  It is only ever used after the ``rfl_`` prefix, so C
    keywords ("int", "main") are harmless and kept as they are."""
    s = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode("ascii").lower()
    s = re.sub(r"[^a-z0-9]+", "_", s).strip("_")
    s = re.sub(r"_+", "_", s)
    if not s:
        s = "robot"
    if s[0].isdigit():
        s = "r" + s
    return s


def c_comment(text: str) -> str:
    """Text safe inside a C block comment: printable ASCII, no comment terminators."""
    s = unicodedata.normalize("NFKD", text).encode("ascii", "replace").decode("ascii")
    s = "".join(ch if 32 <= ord(ch) < 127 else "?" for ch in s)
    return s.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")


def c_literal(x: float, precision: str) -> str:
    x = float(x)
    if not np.isfinite(x):
        raise GenerationError(f"cannot emit a non-finite constant ({x})")
    if precision == "float":
        s = np.format_float_scientific(np.float32(x), unique=True, trim="0")
        return s + "f"
    s = repr(x)
    return s if any(c in s for c in ".en") else s + ".0"


def float_c(code: str) -> str:
    """Make CasADi's C single precision for real: sinf/cosf/... and float literals."""
    code = _MATH_RE.sub(lambda m: m.group(1) + "f(", code)
    return _LITERAL_RE.sub(lambda m: c_literal(float(m.group(1)), "float"), code)


@dataclass
class GenOptions:
    """What to generate.  Stored in the manifest so that ``check`` can regenerate."""

    precision: str = "double"
    controllers: tuple[str, ...] = CONTROLLERS
    plant: bool = True
    runtime_params: bool = False
    saturate: bool = False
    at: str | list[float] | None = None
    lambda1: list[float] | None = None
    lambda2: list[float] | None = None
    omega: list[float] | None = None
    cse: bool = True
    footprint: bool = False

    def validate(self, robot: Robot) -> None:
        if self.precision not in PRECISIONS:
            raise GenerationError(f"--precision: must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        bad = [c for c in self.controllers if c not in CONTROLLERS]
        if bad:
            raise GenerationError(f"--controllers: unknown {', '.join(bad)} (use: {', '.join(CONTROLLERS)})")
        if not self.controllers and not self.plant:
            raise GenerationError("nothing to generate: no controllers and --no-plant")
        if len(set(self.controllers)) != len(self.controllers):
            raise GenerationError("--controllers: a controller is listed twice")
        if self.saturate:
            for j in robot.spec.joints:
                if j.limits.torque is None:
                    raise GenerationError(f"--saturate: joint {j.name!r} has no torque limit in {robot.spec.source}")

    def as_dict(self) -> dict:
        return {
            "precision": self.precision,
            "controllers": list(self.controllers),
            "plant": self.plant,
            "runtime_params": self.runtime_params,
            "saturate": self.saturate,
            "at": self.at,
            "lambda1": self.lambda1,
            "lambda2": self.lambda2,
            "omega": self.omega,
            "cse": self.cse,
            "footprint": self.footprint,
        }

    @classmethod
    def from_dict(cls, d: dict) -> GenOptions:
        d = dict(d)
        d["controllers"] = tuple(d.get("controllers", ()))
        return cls(**d)


@dataclass
class Package:
    """A rendered package: file name -> bytes (manifest included)."""

    robot: str
    c_name: str
    files: dict[str, bytes]
    manifest: dict
    functions: dict[str, ca.Function] = field(default_factory=dict)


def _fn_entry(name, f: ca.Function, cg_name, prefix, doc, details, params=None, saturate=False):
    ins = [(f.name_in(i), f.size1_in(i) * f.size2_in(i)) for i in range(f.n_in())]
    outs = [(f.name_out(i), f.size1_out(i) * f.size2_out(i)) for i in range(f.n_out())]
    args, call, inputs = [], [], []
    for nm, sz in ins:
        if nm == "p":
            args.append(f"const {prefix}_{name}_params *p")
            call.append("p")
            inputs.append({"expr": "p->v", "size": sz})
        else:
            args.append(f"const {prefix}_real {nm}[{sz}]")
            call.append(nm)
            inputs.append({"expr": nm, "size": sz})
    for nm, sz in outs:
        args.append(f"{prefix}_real {nm}[{sz}]")
        call.append(nm)
    return {
        "name": name,
        "cg_name": cg_name,
        "doc": c_comment(doc),
        "details": [c_comment(d) for d in details],
        "c_args": ", ".join(args),
        "call_args": ", ".join(call),
        "inputs": inputs,
        "outputs": [{"name": nm, "size": sz} for nm, sz in outs],
        "sz_arg": max(1, f.sz_arg()),
        "sz_res": max(1, f.sz_res()),
        "params": params or [],
        "np": sum(p["size"] for p in params) if params else 0,
        "saturate": saturate,
        "inputs_first": True,
        "check_in": [ln for a in inputs for ln in _check_lines(a["expr"], a["size"], prefix)],
        "check_out": [ln for nm, sz in outs for ln in _check_lines(nm, sz, prefix)],
        "signature": {"inputs": ins, "outputs": outs},
    }


def _matrix_lines(name: str, M: np.ndarray) -> list[str]:
    rows = ["{ " + ", ".join(f"{x:.6g}" for x in row) + " }" for row in np.atleast_2d(M)]
    return [f"{name} = {{ {rows[0]}" + ("," if len(rows) > 1 else " }")] + [
        " " * (len(name) + 5) + r + ("," if i < len(rows) - 2 else " }") for i, r in enumerate(rows[1:])]


def _check_lines(expr: str, size: int, prefix: str) -> list[str]:
    """C lines accumulating x - x over an array (unrolled for joint-sized arrays)."""
    if size <= 16:
        return [f"chk += {expr}[{i}] - {expr}[{i}];" for i in range(size)]
    return [f"chk += {prefix}_chk({expr}, {size});"]


def affine_propagates(design, name: str) -> bool:
    """True if every input element of the affine Taylor-PD law ``name`` has a non-zero coefficient.

    Then a NaN or +-inf input always gives a non-finite output (non-finite values stay
    non-finite under subtraction, sums and products with non-zero finite constants), and
    the C can check the cheap output first and the inputs only to classify a failure.
    """
    if name not in TAYLOR_CONTROLLERS:
        return False
    g = design.gains[name]
    L = g.lin
    nz = lambda M: np.any(M != 0, axis=0)  # noqa: E731  (columns with a non-zero)
    B = L.B if name in ("u2", "u3", "taylor_pd") else np.zeros_like(L.B)
    D = L.D if name in ("u3", "taylor_pd") else np.zeros_like(L.D)
    cols = [nz(g.Kp), nz(g.Kd), nz(g.Kp) | nz(B), nz(g.Kd) | nz(D), nz(L.A)]  # q, dq, q_d, dq_d, ddq_d
    return bool(all(np.all(c) for c in cols))


def render_package(robot: Robot, opts: GenOptions) -> Package:
    """Render every file of the package for ``robot`` in memory (deterministic)."""
    opts.validate(robot)
    real = opts.precision
    cid = c_identifier(robot.name)
    prefix = f"rfl_{cid}"
    macro = prefix.upper()
    cg_prefix = f"{prefix}_cg"
    n = robot.n
    design = make_design(robot, opts.at, opts.lambda1, opts.lambda2, opts.omega)

    funcs: dict[str, ca.Function] = {}
    entries = []
    for name in opts.controllers:
        f = controller_function(design, name, runtime_params=opts.runtime_params, fname=f"{cg_prefix}_{name}",
                                cse=opts.cse)
        funcs[name] = f
        params = None
        details = ["Inputs: q, dq (measured), q_d, dq_d, ddq_d (reference), absolute joint values.",
                   "Output: tau, the joint torques (forces for prismatic joints)."]
        if opts.runtime_params:
            lay = ParamLayout.for_controller(name, n)
            params = [{"name": nm, "offset": off, "size": sz} for nm, off, sz in lay.fields]
            details.append(f"p: run-time parameters, see {macro}_{name.upper()}_P_*; start from "
                           f"{prefix}_{name}_default_params.")
        elif name == "computed_torque":
            details.append("Lambda1, Lambda2 are constants (the file's header; manifest.json).")
        else:
            g = design.gains[name]
            details.append(f"Gains designed on model {g.lin.model}, constants (also in manifest.json), row-major:")
            details += _matrix_lines("Kp", g.Kp) + _matrix_lines("Kd", g.Kd)
            if name == "taylor_pd":
                details.append("B0 = { " + ", ".join(f"{x:.6g}" for x in g.lin.B0) + " }")
        if opts.saturate:
            details.append("tau is clamped to the spec's torque limits (status SATURATED when it was).")
        entry = _fn_entry(name, f, f"{cg_prefix}_{name}", prefix, f"{name}: {CONTROLLER_DOC[name]}",
                          details, params, opts.saturate)
        entry["inputs_first"] = opts.runtime_params or not affine_propagates(design, name)
        entries.append(entry)
    if opts.plant:
        pf = plant_functions(robot, prefix=f"{cg_prefix}_", cse=opts.cse)
        pdoc = {
            "inverse_dynamics": ("tau = M(q) ddq + C(q,dq) dq + F dq + G(q) (RNEA), eq. (2)", []),
            "forward_dynamics": ("ddq = M(q)^-1 (tau - C(q,dq) dq - F dq - G(q)) by an L D L' solve", []),
            "mass_matrix": ("M(q), row-major n x n", []),
            "coriolis_torque": ("C(q,dq) dq", []),
            "gravity_torque": ("G(q)", []),
        }
        for name in PLANT:
            f = pf[name]
            funcs[name] = f
            entries.append(_fn_entry(name, f, f"{cg_prefix}_{name}", prefix, f"{name}: {pdoc[name][0]}",
                                     pdoc[name][1]))

    cg = ca.CodeGenerator(cg_prefix, {"with_export": False, "casadi_int": "int", "casadi_real": real,
                                      "with_header": False, "avoid_stack": False})
    for f in funcs.values():
        cg.add(f)
    code = cg.dump()
    # our API wrappers always pass every argument and result pointer: drop CasADi's null
    # checks, which cost a branch per access and make GCC duplicate the whole algorithm
    code = re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", code)
    code = re.sub(r"if \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)", r"\2", code)
    # casadi_real/casadi_int are defined once, by our template
    code = re.sub(r"^#ifndef casadi_(real|int)\n#define casadi_\1 \w+\n#endif\n\n?", "", code, flags=re.M)
    if real == "float":
        code = float_c(code)

    sz_w = max([1] + [f.sz_w() for f in funcs.values()])
    sz_iw = max([1] + [f.sz_iw() for f in funcs.values()])
    spec = robot.spec
    src_name = os.path.basename(spec.source)
    banner = (f"Generated by rfl_codegen {__version__} (CasADi {ca.__version__}) from {c_comment(src_name)} "
              f"sha256 {spec.sha256}. DO NOT EDIT.")
    files_names = {
        "api_header": f"{prefix}.h",
        "api_source": f"{prefix}.c",
        "casadi_source": f"{prefix}_casadi.c",
        "casadi_header": f"{prefix}_casadi.h",
    }
    lam1, lam2 = np.diag(design.lambda1), np.diag(design.lambda2)
    ctx = dict(
        banner=banner, prefix=prefix, macro=macro, cg_prefix=cg_prefix, real=real, precision=real, n=n,
        casadi_version=ca.__version__, functions=entries, code=code, sz_w=sz_w, sz_iw=sz_iw,
        saturate=opts.saturate, robot_comment=c_comment(robot.name),
        need_chk=any(a["size"] > 16 for e in entries for a in e["inputs"] + e["outputs"]),
        joint_comment=c_comment(", ".join(robot.joint_names)),
        q_l_text=", ".join(f"{x:.6g}" for x in design.q_l), at_name=c_comment(design.at_name or ""),
        lambda1_text=", ".join(f"{x:.6g}" for x in lam1), lambda2_text=", ".join(f"{x:.6g}" for x in lam2),
        **files_names,
    )
    if opts.saturate:
        ctx["tau_lo_text"] = ", ".join(c_literal(j.limits.torque[0], real) for j in spec.joints)
        ctx["tau_hi_text"] = ", ".join(c_literal(j.limits.torque[1], real) for j in spec.joints)
    if opts.runtime_params:
        for e in entries:
            if e["params"]:
                lay = ParamLayout.for_controller(e["name"], n)
                vals = lay.pack(design.values(e["name"]))
                e["default_text"] = ", ".join(c_literal(v, real) for v in vals)

    env = template_env()
    files: dict[str, bytes] = {}

    def render(tpl, out):
        files[out] = env.get_template(tpl).render(**ctx).encode("utf-8")

    render("c/api.h.jinja2", files_names["api_header"])
    render("c/api.c.jinja2", files_names["api_source"])
    render("c/casadi.c.jinja2", files_names["casadi_source"])
    render("c/casadi.h.jinja2", files_names["casadi_header"])
    render("build/CMakeLists.txt.jinja2", "CMakeLists.txt")
    render("build/robot.mk.jinja2", f"{prefix}.mk")

    from ..model.load import bundled_robots

    bundled = spec.source == f"{robot.name}.toml" and robot.name in bundled_robots()
    manifest = {
        "generator": {"name": "rfl_codegen", "version": __version__, "casadi": ca.__version__},
        "robot": {"name": robot.name, "c_name": cid, "prefix": prefix, "n": n, "joints": robot.joint_names,
                  "spec": src_name, "bundled": bundled, "spec_sha256": spec.sha256,
                  "chain": spec.origin},
        "options": opts.as_dict(),
        "operating_point": {"name": design.at_name, "q_l": design.q_l,
                            "dq_l": design.gains["taylor_pd"].lin.point.dq_l,
                            "ddq_l": design.gains["taylor_pd"].lin.point.ddq_l},
        "lambda1": design.lambda1,
        "lambda2": design.lambda2,
        "linear_model": {"A": design.gains["taylor_pd"].lin.A, "B": design.gains["taylor_pd"].lin.B,
                         "D": design.gains["taylor_pd"].lin.D, "B0": design.gains["taylor_pd"].lin.B0},
        "gains": {c: {"model": g.lin.model, "Kp": g.Kp, "Kd": g.Kd} for c, g in design.gains.items()
                  if c in opts.controllers},
        "functions": {e["name"]: {"c_name": f"{prefix}_{e['name']}", "inputs": e["signature"]["inputs"],
                                  "outputs": e["signature"]["outputs"], "n_params": e["np"],
                                  "ops": count_ops(funcs[e["name"]])} for e in entries},
        "work": {"sz_w": sz_w, "sz_iw": sz_iw, "bytes": sz_w * (8 if real == "double" else 4) + sz_iw * 4},
        "files": {k: hashlib.sha256(v).hexdigest() for k, v in sorted(files.items())},
    }
    if opts.footprint:
        from .firmware import measure_footprint

        manifest["footprint"] = measure_footprint(files, manifest)
    files["manifest.json"] = manifest_bytes(manifest)
    return Package(robot.name, cid, files, manifest, funcs)


def manifest_bytes(manifest: dict) -> bytes:
    from ..report.format import to_jsonable

    return (json.dumps(to_jsonable(manifest), indent=2, sort_keys=True) + "\n").encode("utf-8")


def write_package(pkg: Package, out_dir: str | Path) -> Path:
    """Write ``pkg`` into ``out_dir/<c_name>/`` atomically, file by file.

    Each file is written to a temporary file in the same folder and renamed
    over the target, so a reader never sees half a file.  Files of an earlier
    generation that this one no longer produces are removed; nothing outside
    ``out_dir/<c_name>/`` is touched.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise GenerationError(f"--out: {out} exists and is not a folder")
    target = out / pkg.c_name
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GenerationError(f"--out: cannot create {target}: {exc.strerror}") from None
    old = set()
    mf = target / "manifest.json"
    if mf.exists():
        try:
            old = set(json.loads(mf.read_text()).get("files", {}))
        except (OSError, ValueError):
            old = set()
    # manifest last: it names the files that are complete
    order = [k for k in sorted(pkg.files) if k != "manifest.json"] + ["manifest.json"]
    for name in order:
        _atomic_write(target / name, pkg.files[name])
    for name in sorted(old - set(pkg.files)):
        p = target / name
        if p.is_file() and p.parent == target:
            p.unlink()
    return target


def _atomic_write(path: Path, data: bytes) -> None:
    if path.exists() and path.read_bytes() == data:
        return
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def generate(robot: Robot, out_dir: str | Path, opts: GenOptions | None = None) -> tuple[Package, Path]:
    """Render and write the C package of ``robot`` into ``out_dir/<robot>/``."""
    pkg = render_package(robot, opts or GenOptions())
    return pkg, write_package(pkg, out_dir)


__all__ = ["GenOptions", "Package", "c_identifier", "generate", "render_package", "write_package", "INPUTS"]
