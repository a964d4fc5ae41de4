"""Emit dependency-free C: CasADi's code generator wrapped in Jinja2 templates.

The flow is ``render_package`` (everything in memory, deterministic) then
``write_package`` (all at once, inside the output folder only).  ``rfl-codegen
check`` re-renders from the manifest and compares bytes.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi as ca
import numpy as np

from .. import fsatomic
from .._version import __version__
from ..certify.region import bounds as region_bounds
from ..control.design import Design
from ..control.laws import ParamLayout, controller_function, law_form, plant_functions
from ..control.registry import REGISTRY
from ..errors import GenerationError
from .casadi_c import casadi_code
from .cformat import c_comment, c_identifier, c_literal
from .constants import constant_macros
from .firmware import measure_footprints
from .manifest import is_bundled, manifest_bytes, source_ref
from .opcount import count_ops
from .options import PLANT_FUNCTIONS, CompileCostWarning, GenOptions, compile_cost, compile_warning
from .templates import template_env

PLANT = PLANT_FUNCTIONS


@dataclass
class Package:
    """A rendered package: file name -> bytes (manifest included)."""

    robot: str
    c_name: str
    files: dict[str, bytes]
    manifest: dict
    functions: dict[str, ca.Function] = field(default_factory=dict)

    @property
    def compile_cost(self) -> dict:
        """The expected cost of ``gcc -O2`` on the package (:func:`~rfl_codegen.codegen.options.compile_cost`)."""
        return compile_cost({k: f["ops"]["flops"] for k, f in self.manifest["functions"].items()})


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


def affine_propagates(design, name: str, f: ca.Function | None = None) -> bool:
    """True if every input element of the affine Taylor-PD law ``name`` reaches the output.

    Read from the structure of its algorithm ``f`` (default: the law as
    :func:`~rfl_codegen.control.laws.controller_function` emits it, direct or factored):
    every input element has a structurally non-zero derivative on some output.  Exact zeros
    are folded away, so every remaining product is by a non-zero finite constant; a NaN or
    +-inf input then always gives a non-finite output (non-finite values stay non-finite
    under subtraction, sums and such products), and the C can check the cheap output first
    and the inputs only to classify a failure.
    """
    if not REGISTRY[name].taylor:
        return False
    f = f if f is not None else controller_function(design, name)
    ins = f.sx_in()
    out = f.call(ins)[0]
    for x in ins[:5]:  # q, dq, q_d, dq_d, ddq_d
        if len(set(ca.jacobian(out, x).sparsity().get_col())) != x.numel():
            return False
    return True


def render_package(design: Design, opts: GenOptions | None = None, source: str | None = None) -> Package:
    """Render every file of the package of ``design`` in memory (deterministic; no footprint).

    Parameters
    ----------
    design : Design
        The robot, operating point and gains, emitted as they are.
    opts : GenOptions, optional
        How to generate (default: every controller of the design, double, no plant function).
    source : str, optional
        The robot's source file as the manifest should name it (relative to the package folder,
        see :func:`~rfl_codegen.codegen.manifest.source_ref`); None for a bundled robot.

    Returns
    -------
    Package
    """
    robot = design.robot
    opts = opts or GenOptions()
    opts.validate(robot, design.controllers)
    opts = opts.resolved(design.controllers)
    region = opts.certified_region
    if region is not None:
        region.check_design(design, opts.controller_names)
    real = opts.precision
    cid = c_identifier(robot.name)
    prefix = opts.prefix or f"rfl_{cid}"  # a C identifier (GenOptions.validate)
    macro = prefix.upper()
    cg_prefix = f"{prefix}_cg"
    n = robot.n

    funcs: dict[str, ca.Function] = {}
    forms: dict[str, str] = {}
    entries = []
    for name in opts.controller_names:
        f = controller_function(design, name, runtime_params=opts.runtime_params, fname=f"{cg_prefix}_{name}",
                                cse=opts.cse, param_form=opts.param_form)
        form = law_form(design, name, opts.runtime_params, opts.param_form)
        forms[name] = form
        funcs[name] = f
        params = None
        details = ["Inputs: q, dq (measured), q_d, dq_d, ddq_d (reference), absolute joint values.",
                   "Output: tau, the joint torques (forces for prismatic joints)."]
        if REGISTRY[name].taylor and form == "factored":
            terms = {"B": " + B (q - q_l)", "D": " + D (dq - dq_l)", "B0": " + B0"}
            details.append("Emitted factored, equal to the law above with Kp = A Lambda2 - B, Kd = A Lambda1 - D: "
                           "tau = A (ddq_dr + Lambda1 de + Lambda2 e)"
                           + "".join(t for k, t in terms.items() if REGISTRY[name].uses(k)) + ".")
        if opts.runtime_params:
            lay = ParamLayout.for_controller(name, n, form)
            params = [{"name": nm, "offset": off, "size": sz} for nm, off, sz in lay.fields]
            details.append(f"p: run-time parameters, see {macro}_{name.upper()}_P_*; start from "
                           f"{prefix}_{name}_default_params.")
        elif not REGISTRY[name].taylor:
            details.append("Lambda1, Lambda2 are constants (the file's header; manifest.json).")
        else:
            g = design.gains[name]
            how = "given by the user, with" if g.method == "given" else "designed on"
            details.append(f"Gains {how} model {g.lin.model}, constants (also in manifest.json), row-major:")
            details += _matrix_lines("Kp", g.Kp) + _matrix_lines("Kd", g.Kd)
            if REGISTRY[name].uses("B0"):
                details.append("B0 = { " + ", ".join(f"{x:.6g}" for x in g.lin.B0) + " }")
        if opts.saturate:
            details.append("tau is clamped to the spec's torque limits (status SATURATED when it was).")
        in_region = region is not None and region.controller == name
        if in_region:
            details.append(f"Status bit {macro}_OUT_OF_REGION when (q, dq) leaves {macro}_REGION_* or q_d - q, dq_d - dq "
                           f"leave {macro}_TUBE_*; tau is computed all the same.")
        entry = _fn_entry(name, f, f"{cg_prefix}_{name}", prefix, f"{name}: {REGISTRY[name].doc}",
                          details, params, opts.saturate)
        entry["inputs_first"] = opts.runtime_params or not affine_propagates(design, name, f)
        entry["region"] = in_region
        entries.append(entry)
    if opts.plant_names:
        pf = plant_functions(robot, prefix=f"{cg_prefix}_", cse=opts.cse)
        pdoc = {
            "inverse_dynamics": ("tau = M(q) ddq + C(q,dq) dq + F dq + G(q) (RNEA), eq. (2)", []),
            "forward_dynamics": ("ddq = M(q)^-1 (tau - C(q,dq) dq - F dq - G(q)) by an L D L' solve", []),
            "mass_matrix": ("M(q), row-major n x n", []),
            "coriolis_torque": ("C(q,dq) dq", []),
            "gravity_torque": ("G(q)", []),
        }
        for name in opts.plant_names:
            f = pf[name]
            funcs[name] = f
            entries.append({**_fn_entry(name, f, f"{cg_prefix}_{name}", prefix, f"{name}: {pdoc[name][0]}",
                                        pdoc[name][1]), "region": False})

    code = casadi_code(funcs, cg_prefix, real)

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
    diag_text = lambda L: None if L is None else ", ".join(f"{x:.6g}" for x in np.diag(L))  # noqa: E731
    ctx = dict(
        banner=banner, prefix=prefix, macro=macro, cg_prefix=cg_prefix, real=real, precision=real, n=n,
        casadi_version=ca.__version__, functions=entries, code=code, sz_w=sz_w, sz_iw=sz_iw,
        saturate=opts.saturate, fp_contract=opts.fp_contract, robot_comment=c_comment(robot.name),
        zero="0.0f" if real == "float" else "0.0",
        need_chk=any(a["size"] > 16 for e in entries for a in e["inputs"] + e["outputs"]),
        joint_comment=c_comment(", ".join(robot.joint_names)),
        q_l_text=", ".join(f"{x:.6g}" for x in design.q_l), at_name=c_comment(design.at_name or ""),
        lambda1_text=diag_text(design.lambda1), lambda2_text=diag_text(design.lambda2),
        constants=constant_macros(design, opts.controller_names, macro, real),
        **files_names,
    )
    if opts.saturate:
        ctx["tau_lo_text"] = ", ".join(c_literal(j.limits.torque[0], real) for j in spec.joints)
        ctx["tau_hi_text"] = ", ".join(c_literal(j.limits.torque[1], real) for j in spec.joints)
    ctx["region"] = None
    if region is not None:
        b = region_bounds(region, real)
        ctx["region"] = {
            "controller": region.controller, "file": c_comment(os.path.basename(region.file or "(from Python)")),
            "sha256": region.sha256 or "-",
            **{k: ", ".join(c_literal(v, real) for v in b[k]) for k in b},
        }
    if opts.runtime_params:
        for e in entries:
            if e["params"]:
                lay = ParamLayout.for_controller(e["name"], n, forms[e["name"]])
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

    lin = design.lin
    manifest = {
        "generator": {"name": "rfl_codegen", "version": __version__, "casadi": ca.__version__},
        "robot": {"name": robot.name, "c_name": cid, "prefix": prefix, "n": n, "joints": robot.joint_names,
                  "spec": src_name, "bundled": is_bundled(robot), "spec_sha256": spec.sha256,
                  "chain": spec.origin},
        "options": {**opts.as_dict(), **design.request},
        "operating_point": {"name": design.at_name, "q_l": design.q_l, "dq_l": lin.point.dq_l,
                            "ddq_l": lin.point.ddq_l},
        "lambda1": design.lambda1,
        "lambda2": design.lambda2,
        "linear_model": {"A": lin.A, "B": lin.B, "D": lin.D, "B0": lin.B0},
        "gains": {c: {"model": g.lin.model, "Kp": g.Kp, "Kd": g.Kd} for c, g in design.gains.items()
                  if c in opts.controller_names},
        "functions": {e["name"]: {"c_name": f"{prefix}_{e['name']}", "inputs": e["signature"]["inputs"],
                                  "outputs": e["signature"]["outputs"], "n_params": e["np"],
                                  **({"form": forms[e["name"]]} if e["name"] in forms and
                                     REGISTRY[e["name"]].taylor else {}),
                                  "ops": count_ops(funcs[e["name"]])} for e in entries},
        "work": {"sz_w": sz_w, "sz_iw": sz_iw, "bytes": sz_w * (8 if real == "double" else 4) + sz_iw * 4},
        "files": {k: hashlib.sha256(v).hexdigest() for k, v in sorted(files.items())},
    }
    if design.source != "lambdas":
        manifest["design"] = {"source": design.source}
    if source is not None:
        manifest["robot"]["source"] = source
    files["manifest.json"] = manifest_bytes(manifest)
    return Package(robot.name, cid, files, manifest, funcs)


def with_footprint(pkg: Package, footprint: dict | None = None) -> Package:
    """``pkg`` with its footprint in the manifest (the Cortex-M4F's, and per target under ``targets``):
    measured from the rendered files (arm-none-eabi-gcc), or ``footprint`` as given (e.g. kept from an
    earlier manifest)."""
    files = {k: v for k, v in pkg.files.items() if k != "manifest.json"}
    manifest = dict(pkg.manifest)
    manifest["footprint"] = footprint if footprint is not None else measure_footprints(files, manifest)
    files["manifest.json"] = manifest_bytes(manifest)
    return replace(pkg, files=files, manifest=manifest)


def write_package(pkg: Package, out_dir: str | Path) -> Path:
    """Write ``pkg`` into ``out_dir/<c_name>/``, all at once.

    The package is built complete in a hidden sibling folder and swapped in
    (:func:`~rfl_codegen.fsatomic.replace_folder`: Linux ``RENAME_EXCHANGE``,
    else two renames repaired on the next run), so at every instant the folder
    holds the complete old package or the complete new one.  A lock beside it
    refuses a second concurrent generate into the same folder; leftovers of an
    interrupted run are removed (or, after the fallback's gap, the old package
    put back) before writing.  Files in the folder that no generation produced
    (a user's notes) are carried over, hard-linked; the old package's files,
    and temporary files of earlier versions, are not.  Nothing outside
    ``out_dir/<c_name>/`` is touched but the lock file and the temporary sibling.
    """
    out = fsatomic.writable_folder(out_dir, "--out")
    target = out / pkg.c_name
    with fsatomic.folder_lock(target):
        try:
            fsatomic.recover_folder(target)
        except OSError as exc:
            raise GenerationError(f"--out: cannot repair the leftovers beside {target}: {exc.strerror}") from None
        keep = _user_files(target, pkg)
        if _unchanged(target, pkg):
            return target
        try:
            staged = fsatomic.new_folder(target)
        except OSError as exc:
            raise GenerationError(f"--out: cannot write into {out}: {exc.strerror}") from None
        try:
            for name in sorted(pkg.files):
                _write_new(staged / name, pkg.files[name])
            for src in keep:
                _carry(src, staged / src.name)
            os.chmod(staged, 0o755)
            fsatomic.replace_folder(staged, target)
        except OSError as exc:
            shutil.rmtree(staged, ignore_errors=True)
            raise GenerationError(f"--out: cannot write {target}: {exc.strerror or exc}") from None
        except BaseException:
            shutil.rmtree(staged, ignore_errors=True)
            raise
    return target


_OLD_TMP = re.compile(r"^\..+\.[A-Za-z0-9_]{6,}\.tmp$")  # per-file temporaries of earlier versions


def _user_files(target: Path, pkg: Package) -> list[Path]:
    """Entries of an existing package folder to carry into the new one (refusing what cannot be replaced)."""
    if not target.exists():
        return []
    if not target.is_dir():
        raise GenerationError(f"--out: {target} exists and is not a folder")
    if not os.access(target, os.W_OK | os.X_OK):
        raise GenerationError(f"--out: package folder {target} is read-only")
    old = set()
    try:
        man = json.loads((target / "manifest.json").read_text())
        if isinstance(man, dict) and isinstance(man.get("files"), dict):
            old = set(man["files"])
    except (OSError, ValueError, RecursionError):
        pass
    keep = []
    for p in sorted(target.iterdir()):
        if p.name in pkg.files and p.is_dir():
            raise GenerationError(f"--out: {p} is a folder where the package's file {p.name} belongs; remove it")
        if p.name in pkg.files or p.name in old or p.name == "manifest.json" or _OLD_TMP.match(p.name):
            continue
        keep.append(p)
    return keep


def _unchanged(target: Path, pkg: Package) -> bool:
    """True if ``target`` already holds exactly ``pkg``'s files (then nothing is rewritten)."""
    try:
        if any((target / k).read_bytes() != v for k, v in pkg.files.items()):
            return False
        old = json.loads((target / "manifest.json").read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError, RecursionError):
        return False
    names = {p.name for p in target.iterdir()}
    return set(old) <= set(pkg.files) and not any(_OLD_TMP.match(n) for n in names)


def _write_new(path: Path, data: bytes) -> None:
    with open(path, "xb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.chmod(path, 0o644)


def _carry(src: Path, dst: Path) -> None:
    """Hard-link (else copy) a user's file or folder into the new package folder."""
    def link(a, b):
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    if src.is_dir() and not src.is_symlink():
        shutil.copytree(src, dst, symlinks=True, copy_function=link)
    elif src.is_symlink():
        os.symlink(os.readlink(src), dst)
    else:
        link(src, dst)


def generate(design: Design, out_dir: str | Path, options: GenOptions | None = None) -> tuple[Package, Path]:
    """Render the C package of ``design``, measure its footprint if asked, and write it to ``out_dir/<robot>/``.

    Parameters
    ----------
    design : Design
        From :func:`~rfl_codegen.control.design.make_design`,
        :func:`~rfl_codegen.control.design.given_design`, or built by hand.
    out_dir : str or Path
        Files go to ``out_dir/<robot>/`` and nowhere else.
    options : GenOptions, optional
        How to generate; default :class:`GenOptions()`.

    Returns
    -------
    (Package, Path)
        The rendered package and the folder it was written to.

    Warns
    -----
    CompileCostWarning
        When ``gcc -O2`` on the package is expected to take long or much memory
        (:func:`~rfl_codegen.codegen.options.compile_warning`).
    """
    options = options or GenOptions()
    pkg = render_package(design, options, source_ref(design.robot, Path(out_dir) / c_identifier(design.robot.name)))
    msg = compile_warning({k: f["ops"]["flops"] for k, f in pkg.manifest["functions"].items()})
    if msg:
        warnings.warn(msg, CompileCostWarning, stacklevel=2)
    if options.footprint:
        pkg = with_footprint(pkg)
    return pkg, write_package(pkg, out_dir)


__all__ = ["GenOptions", "Package", "c_identifier", "generate", "render_package", "with_footprint", "write_package"]
