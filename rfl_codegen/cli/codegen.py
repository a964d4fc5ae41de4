"""Commands of the C generator: generate, check, crosscheck, opcount."""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..codegen.options import GROUPS, PLANT_FUNCTIONS, PRECISIONS, CompileCostWarning, GenOptions
from ..codegen.targets import TARGETS
from ..control.registry import CONTROLLERS, described
from ..errors import RflError
from .common import (
    add_design_opts,
    design_from_args,
    emit,
    json_opt,
    load_robot_arg,
    progress_opt,
    robot_arg,
    show_progress,
)


def _names(opt: str, what: str, text: str, valid: str) -> tuple[str, ...]:
    names = tuple(c.strip() for c in text.split(",") if c.strip())
    if not names:
        raise RflError(f"{opt}: no {what} named in {text!r} (use: {valid})")
    return names


def _gen_options(args) -> GenOptions:
    funcs = ctrls = None
    if args.functions is not None:
        funcs = _names("--functions", "function", args.functions, ", ".join((*CONTROLLERS, *PLANT_FUNCTIONS, *GROUPS)))
        if args.controllers is not None:
            raise RflError("--functions: not together with its alias --controllers (give the one list)")
        if args.no_plant and any(f in PLANT_FUNCTIONS or f in ("plant", "all") for f in funcs):
            raise RflError("--no-plant: contradicts --functions, which names plant functions")
    elif args.controllers is not None:
        ctrls = _names("--controllers", "controller", args.controllers, ", ".join(CONTROLLERS))
    return GenOptions(precision=args.precision, functions=funcs, controllers=ctrls,
                      runtime_params=args.runtime_params, param_form=args.param_form, saturate=args.saturate,
                      cse=not args.no_cse,
                      footprint=args.footprint, prefix=args.prefix, fp_contract=args.fp_contract)


def cmd_generate(args):
    import sys
    import warnings

    from ..codegen.emit import generate

    robot = load_robot_arg(args)
    opts = _gen_options(args)
    if args.certified_region is not None:
        import dataclasses
        import os

        from ..certify.region import read_certified_region
        from ..codegen.emit import c_identifier

        pkg_dir = Path(args.out) / c_identifier(robot.name)
        rel = Path(os.path.relpath(Path(args.certified_region).resolve(), pkg_dir.resolve())).as_posix()
        opts = dataclasses.replace(opts, certified_region=read_certified_region(args.certified_region, rel))
    design = design_from_args(args, robot)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CompileCostWarning)
        pkg, path = generate(design, args.out, opts)
    cost_warnings = [str(w.message) for w in caught if issubclass(w.category, CompileCostWarning)]
    for w in cost_warnings:
        print(f"rfl-codegen: warning: {w}", file=sys.stderr)
    lines = [f"wrote {path}/ ({', '.join(sorted(pkg.files))})"]
    for f in pkg.manifest["functions"].values():
        ops = f["ops"]
        lines.append(f"  {f['c_name']:32s} {ops['flops']:6d} flops ({ops['mul']} mul, {ops['add']} add, "
                     f"{ops['div']} div, {ops['trig']} trig)")
    if pkg.manifest.get("footprint"):
        from ..codegen.firmware import footprint_text

        lines.append(footprint_text(pkg.manifest["footprint"]))
    payload = {"robot": robot.name, "path": str(path), "manifest": str(Path(path) / "manifest.json"),
               "files": sorted(pkg.files),
               "functions": [{"function": name, "c_name": f["c_name"], **f["ops"]}
                             for name, f in pkg.manifest["functions"].items()],
               "compile_estimate": pkg.compile_cost, "warnings": cost_warnings}
    emit(args, payload, "\n".join(lines))
    return 0


def find_packages(root: Path) -> list[Path]:
    from ..codegen.check import find_packages as find

    return find(root)


def cmd_check(args):
    from ..codegen.check import check_package

    stale_any = False
    lines, packages = [], []
    for pkg_dir in find_packages(Path(args.dir)):
        problems, notes = check_package(pkg_dir, spec_path=args.spec)
        packages.append({"path": str(pkg_dir), "stale": bool(problems), "problems": problems, "notes": notes})
        for n in notes:
            lines.append(f"{pkg_dir}: note: {n}")
        if problems:
            stale_any = True
            for p in problems:
                lines.append(f"{pkg_dir}: STALE: {p}")
        else:
            lines.append(f"{pkg_dir}: up to date")
    if stale_any:
        lines.append("regenerate with: make generate (or rfl-codegen generate ...)")
    emit(args, {"stale": stale_any, "packages": packages}, "\n".join(lines))
    return 1 if stale_any else 0


CROSSCHECK_LEGEND = ("rel err = max |C - Python| / max(|Python|, median |Python| over the samples), dimensionless; "
                     "it passes when rel err <= rel tol and no bad status (a status the C API does not document, or a wrong "
                     "out-of-region bit)\nabs err = max |C - Python|, in the output's unit")
_UNITS = {"tau": ("N m", "N"), "G": ("N m", "N"), "Cdq": ("N m", "N"), "ddq": ("rad/s^2", "m/s^2"),
          "M": ("kg m^2", "kg")}


def output_unit(name: str, prismatic: list[bool]) -> str:
    """The SI unit of a package function's output ``name`` (tau, G, Cdq, ddq, M) on joints of these types:
    revolute (N m, rad/s^2, kg m^2), prismatic (N, m/s^2, kg), both (each, comma-separated; M's mixed
    entries in kg m too); "" for a name it does not know."""
    if name not in _UNITS:
        return ""
    rev, pri = _UNITS[name]
    if not any(prismatic):
        return rev
    if all(prismatic):
        return pri
    return "kg m^2, kg m, kg" if name == "M" else f"{rev}, {pri}"


def cmd_crosscheck(args):
    from ..codegen.build import CLibrary, compile_shared, load_manifest
    from ..codegen.crosscheck import crosscheck_library
    from ..codegen.manifest import robot_for_manifest, verify_package
    from ..report.format import table

    if args.samples < 1:
        raise RflError("--samples: at least 1")
    if args.seed < 0:
        raise RflError(f"--seed: must be 0 or more, got {args.seed}")
    failed = False
    rows_out, results = [], []
    for pkg_dir in find_packages(Path(args.dir)):
        man = load_manifest(pkg_dir)
        verify_package(pkg_dir, man)  # every file as generated, every exported function listed (#21)
        robot = robot_for_manifest(man, args.spec, pkg_dir, strict=True)
        with tempfile.TemporaryDirectory(prefix="rfl-crosscheck-") as tmp:
            if args.target == "host":
                lib = CLibrary(compile_shared(pkg_dir, tmp), man)
                rows = crosscheck_library(lib, robot, samples=args.samples, seed=args.seed)
            else:
                from ..codegen.firmware import crosscheck_firmware

                rows = crosscheck_firmware(pkg_dir, robot, tmp, samples=args.samples, seed=args.seed,
                                           progress=show_progress(args), target_name=args.target)
        prismatic = [j.type == "prismatic" for j in robot.spec.joints]
        for r in rows:
            failed |= not r.ok
            out_name = man["functions"][r.function]["outputs"][0][0]
            rows_out.append([man["robot"]["name"], r.function, r.precision, args.target, r.samples,
                             f"{r.max_rel:.3e}", f"{r.tol:.0e}", f"{r.max_abs:.3e}", output_unit(out_name, prismatic),
                             r.bad_status, "ok" if r.ok else "FAIL"])
            results.append({"robot": man["robot"]["name"], "path": str(pkg_dir), "function": r.function,
                            "precision": r.precision, "target": args.target, "samples": r.samples,
                            "max_abs": r.max_abs, "max_rel": r.max_rel, "tol": r.tol, "bad_status": r.bad_status,
                            "ok": bool(r.ok)})
    # the tolerance beside the error it judges (the relative one); the absolute error, for information, in its unit
    text = table(["robot", "function", "precision", "target", "samples", "max rel err [-]", "rel tol [-]",
                  "max abs err", "unit", "bad status", "result"], rows_out, "lllllrrrlrl") + "\n" + CROSSCHECK_LEGEND
    emit(args, {"ok": not failed, "target": args.target, "seed": args.seed, "results": results}, text)
    return 1 if failed else 0


def cmd_opcount(args):
    from ..codegen.opcount_report import opcount_table
    from ..report.format import table

    robot = load_robot_arg(args)
    rows = opcount_table(design_from_args(args, robot))
    headers = ["function", "add", "mul", "div", "trig", "sqrt", "other", "flops"]
    text = table(headers, [[r["function"]] + [r[k] for k in headers[1:]] for r in rows])
    emit(args, {"robot": robot.name, "n": robot.n, "functions": rows}, text)
    return 0


def register(add) -> None:
    """Add generate, check, crosscheck and opcount with ``add(name, func, help) -> parser``."""
    p = add("generate", cmd_generate, "Emit the controllers and plant functions as dependency-free C into OUT/<robot>/.")
    robot_arg(p)
    p.add_argument("--out", required=True, help="output folder; files go to OUT/<robot>/ and nowhere else")
    p.add_argument("--precision", default="double", choices=PRECISIONS, help="C real type (default double)")
    p.add_argument("--prefix", help="C symbol prefix, a C identifier (default rfl_<robot>); macros are it upper-cased")
    p.add_argument("--functions", metavar="LIST",
                   help="comma-separated C functions to emit: controllers "
                        f"({', '.join(CONTROLLERS)}), plant functions ({', '.join(PLANT_FUNCTIONS)}) or the groups "
                        "controllers, plant, all; default: what firmware needs, every controller of the design "
                        "and no plant function")
    p.add_argument("--controllers", metavar="LIST",
                   help=f"alias of --functions for a list of controllers: {described()}")
    add_design_opts(p, model=False)
    p.add_argument("--runtime-params", action="store_true", help="pass gains and operating point at run time")
    p.add_argument("--param-form", default="direct", choices=("direct", "factored"),
                   help="with --runtime-params, the Taylor-PD parameters: direct (Kp, Kd, A, B, D, B0, ...) or "
                        "factored (A, B, D, B0, Lambda1, Lambda2, ...; gains from Lambdas); default direct")
    p.add_argument("--saturate", action="store_true", help="clamp tau to the spec's torque limits")
    p.add_argument("--fp-contract", action="store_true",
                   help="let the compiler fuse a * b + c (-ffp-contract=fast in the build files and in every "
                        "cross-check build; default off: ISO C rounding, as the Python reference)")
    p.add_argument("--no-plant", action="store_true",
                   help="alias kept from before --functions: no plant function, which is now the default")
    p.add_argument("--certified-region", metavar="FILE",
                   help="the JSON of rfl-codegen analyze ROBOT --json (certified, same robot, a controller of the "
                        "package): its box as header macros and the status OUT_OF_REGION of that controller")
    p.add_argument("--no-cse", action="store_true", help="do not apply CasADi's common-subexpression elimination")
    p.add_argument("--footprint", action="store_true",
                   help="measure flash, RAM and worst-case stack per function on each Cortex-M target "
                        "(M0, M4F, M7, M33) with arm-none-eabi-gcc: printed, and into the manifest")
    json_opt(p)

    p = add("check", cmd_check, "Exit 1, naming the files, if generated output is stale against spec and generator.")
    p.add_argument("dir", metavar="DIR", help="a package folder or a folder of packages (e.g. generated/)")
    p.add_argument("--spec", help="spec file (default: the bundled robot or the source the manifest names)")
    json_opt(p)

    p = add("crosscheck", cmd_crosscheck, "Compile generated C and compare it with the Python reference.")
    p.add_argument("dir", metavar="DIR", help="a package folder or a folder of packages")
    p.add_argument("--target", default="host", choices=("host", *TARGETS),
                   help="host gcc, or an emulated Cortex-M under qemu: cortex-m0 (microbit, soft float), cortex-m4 "
                        "(mps2-an386, single-precision FPU), cortex-m7 (mps2-an500, double-precision FPU), "
                        "cortex-m33 (mps2-an505, single-precision FPU)")
    p.add_argument("--samples", type=int, default=1000, help="seeded random states (default 1000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spec", help="spec file (default: the bundled robot or the source the manifest names)")
    progress_opt(p)
    json_opt(p)

    p = add("opcount", cmd_opcount, "Operation counts of every controller and plant function, by kind.")
    robot_arg(p)
    add_design_opts(p, model=False)
    json_opt(p)


__all__ = ["CROSSCHECK_LEGEND", "cmd_check", "cmd_crosscheck", "cmd_generate", "cmd_opcount", "find_packages",
           "output_unit", "register"]
