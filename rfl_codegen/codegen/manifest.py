"""A package's ``manifest.json``: what ``check`` and ``crosscheck`` need to rebuild its robot and design.

The manifest records the robot (bundled name, or the source file relative to
the package folder, its sha256 and the URDF base and tip), the design
(``options`` holds the request ``at``, ``lambda1``, ``lambda2``, ``omega``
beside the generation options; ``gains`` the Kp, Kd of every emitted
controller; ``design.source`` is ``"given"`` when the gains were not designed
from the Lambdas), the emitted functions (``options.functions``, the list
``generate --functions`` resolved to; a manifest from before it has
``controllers`` and ``plant``) and their signatures.  Imports nothing of codegen
but the options.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from pathlib import Path

from ..control.design import Design, given_design, make_design
from ..errors import RflError
from ..model.load import bundled_robots, load_spec
from ..model.robot import Robot
from ..report.format import to_jsonable
from .options import GenOptions

REQUEST_KEYS = ("at", "lambda1", "lambda2", "omega")


def manifest_bytes(manifest: dict) -> bytes:
    """The manifest as written: sorted keys, two-space indent, trailing newline (deterministic)."""
    return (json.dumps(to_jsonable(manifest), indent=2, sort_keys=True) + "\n").encode("utf-8")


_TABLE, _LIST, _STR, _INT = dict, list, str, int
# what check, crosscheck and firmware read from a manifest: key -> type (None: optional key may be null)
_SHAPE = {
    "generator": _TABLE, "robot": _TABLE, "options": _TABLE, "functions": _TABLE, "files": _TABLE, "work": _TABLE,
}
_ROBOT_SHAPE = {"name": _STR, "prefix": _STR, "n": _INT, "spec": _STR, "spec_sha256": _STR}
_OPTIONAL = {"gains": _TABLE, "design": _TABLE, "footprint": _TABLE, "operating_point": _TABLE}


def validate_manifest(man, where) -> dict:
    """``man`` if it has the shape of a package manifest, else RflError in one line naming ``where``
    and the first key that is missing or of the wrong type."""
    def bad(key, want):
        kind = {dict: "a table", list: "a list", str: "a string", int: "an integer"}[want]
        return RflError(f"{where}: not a package manifest: {key} must be {kind}")

    if not isinstance(man, dict):
        raise RflError(f"{where}: not a package manifest (a JSON table is needed, got {type(man).__name__})")
    for k, t in _SHAPE.items():
        if not isinstance(man.get(k), t):
            raise bad(k, t)
    for k, t in _OPTIONAL.items():
        if k in man and not isinstance(man[k], t):
            raise bad(k, t)
    for k, t in _ROBOT_SHAPE.items():
        v = man["robot"].get(k)
        if not isinstance(v, t) or isinstance(v, bool):
            raise bad(f"robot.{k}", t)
    if man["robot"]["n"] < 1:
        raise RflError(f"{where}: not a package manifest: robot.n must be at least 1")
    for k in ("chain",):
        if man["robot"].get(k) is not None and not isinstance(man["robot"][k], dict):
            raise bad(f"robot.{k}", _TABLE)
    for k in ("source",):
        if man["robot"].get(k) is not None and not isinstance(man["robot"][k], str):
            raise bad(f"robot.{k}", _STR)
    opts = man["options"]
    if opts.get("precision") not in ("double", "float"):
        raise RflError(f"{where}: not a package manifest: options.precision must be \"double\" or \"float\"")
    for key in ("functions", "controllers"):
        if opts.get(key) is not None and not (isinstance(opts[key], list) and all(isinstance(c, str) for c in opts[key])):
            raise bad(f"options.{key}", _LIST)
    if opts.get("certified_region") is not None and not isinstance(opts["certified_region"], dict):
        raise bad("options.certified_region", _TABLE)
    for name, f in man["functions"].items():
        if not isinstance(f, dict):
            raise bad(f"functions.{name}", _TABLE)
        if not isinstance(f.get("c_name"), str):
            raise bad(f"functions.{name}.c_name", _STR)
        for io in ("inputs", "outputs"):
            v = f.get(io)
            if not (isinstance(v, list) and all(isinstance(a, list) and len(a) == 2 and isinstance(a[0], str)
                                                and isinstance(a[1], int) for a in v)):
                raise RflError(f"{where}: not a package manifest: functions.{name}.{io} must be a list of "
                               "[name, size] pairs")
        if not f["outputs"]:
            raise RflError(f"{where}: not a package manifest: functions.{name}.outputs is empty")
    for c, g in man.get("gains", {}).items():
        if not isinstance(g, dict):
            raise bad(f"gains.{c}", _TABLE)
        for k in ("Kp", "Kd"):
            if k in g and not _matrix(g[k]):
                raise RflError(f"{where}: not a package manifest: gains.{c}.{k} must be a matrix (a list of rows of "
                               "finite numbers)")
    _check_request(man, where)
    return man


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _matrix(x) -> bool:
    return (isinstance(x, list) and len(x) > 0 and all(isinstance(r, list) and len(r) == len(x[0]) and
                                                        all(_number(v) for v in r) for r in x))


def _check_request(man: dict, where) -> None:
    """The fields design_from_manifest and options_of read, each of its type (a string where a list of
    numbers belongs was a ValueError traceback in crosscheck)."""
    opts, robot = man["options"], man["robot"]

    def fail(key, kind):
        return RflError(f"{where}: not a package manifest: {key} must be {kind}")

    at = opts.get("at")
    if at is not None and not isinstance(at, str) and not (isinstance(at, list) and all(_number(v) for v in at)):
        raise fail("options.at", "a configuration name or a list of finite numbers")
    for k in ("lambda1", "lambda2", "omega"):
        v = opts.get(k)
        if v is not None and not _number(v) and not (isinstance(v, list) and all(_number(x) for x in v)):
            raise fail(f"options.{k}", "a finite number or a list of them")
    for k in ("runtime_params", "saturate", "cse", "footprint", "fp_contract", "plant"):
        if opts.get(k) is not None and not isinstance(opts[k], bool):
            raise fail(f"options.{k}", "true or false")
    for k in ("param_form", "prefix"):
        if opts.get(k) is not None and not isinstance(opts[k], str):
            raise fail(f"options.{k}", "a string")
    source = man.get("design", {}).get("source", "lambdas")
    if source not in ("lambdas", "given"):
        raise fail("design.source", '"lambdas" or "given"')
    if source == "given":
        for c, g in man.get("gains", {}).items():
            if not (_matrix(g.get("Kp")) and _matrix(g.get("Kd"))):
                raise fail(f"gains.{c}.Kp and Kd", "matrices (a design of given gains)")
    if robot.get("bundled") is not None and not isinstance(robot["bundled"], bool):
        raise fail("robot.bundled", "true or false")
    for k in ("base", "tip"):
        v = (robot.get("chain") or {}).get(k)
        if v is not None and not isinstance(v, str):
            raise fail(f"robot.chain.{k}", "a link name (a string)")


_DECL = re.compile(r"^\s*int\s+([A-Za-z_]\w*)\s*\(([^)]*)\)\s*;", re.M)
_ARRAY = re.compile(r"^(const\s+)?[A-Za-z_]\w*\s+([A-Za-z_]\w*)\s*\[\s*(\d+)\s*\]$")
_POINTER = re.compile(r"^(const\s+)?([A-Za-z_]\w*)\s*\*\s*([A-Za-z_]\w*)$")


def header_functions(header_text: str, prefix: str) -> dict[str, tuple[list, list]]:
    """The functions a package's API header exports: {C name: (inputs, outputs)}, each a list of
    [name, size] as in the manifest (the params struct ``p`` has size None); the re-entrant ``_r``
    twins are folded into their function."""
    out = {}
    for name, params in _DECL.findall(header_text):
        if not name.startswith(prefix + "_"):
            continue
        ins, outs = [], []
        for arg in (a.strip() for a in params.split(",")):
            if arg in ("", "void"):
                continue
            m = _ARRAY.match(arg)
            if m:
                (ins if m.group(1) else outs).append([m.group(2), int(m.group(3))])
                continue
            m = _POINTER.match(arg)
            if m and m.group(3) == "p":
                ins.append(["p", None])
            elif m and m.group(3) == "work" and name.endswith("_r"):
                continue
            else:
                ins.append([arg, None])  # an argument of no known form: it cannot match the manifest
        if name.endswith("_r") and name[:-2] in out:
            continue
        out[name] = (ins, outs)
    return out


def verify_package(pkg_dir: str | Path, man: dict) -> None:
    """Before a package is cross-checked: every file the manifest lists has the sha256 it records (an
    edited C file is not the generated one), and every function the API header exports is listed in
    the manifest under its own name with the header's signature, so that the cross-check covers it.

    Raises
    ------
    RflError
        In one line, naming the package and the first file or function that does not match.
    """
    from ..validate import MAX_FILE_BYTES, read_bytes

    pkg_dir = Path(pkg_dir)
    prefix = man["robot"]["prefix"]
    files = man["files"]
    for name in (f"{prefix}.h", f"{prefix}.c", f"{prefix}_casadi.c", f"{prefix}_casadi.h"):
        if name not in files:
            raise RflError(f"{pkg_dir}: the manifest lists no sha256 of {name}: not a package this tool generated")
    texts = {}
    for name, sha in sorted(files.items()):
        if not isinstance(sha, str) or not re.fullmatch(r"[0-9a-f]{64}", sha):
            raise RflError(f"{pkg_dir}: manifest files.{name} must be a sha256 (64 hex digits)")
        if Path(name).name != name or name in (".", ".."):
            raise RflError(f"{pkg_dir}: manifest files lists {name!r}, which is not a file of the package folder")
        data = read_bytes(pkg_dir / name, f"{pkg_dir}: {name}", 16 * MAX_FILE_BYTES)
        got = hashlib.sha256(data).hexdigest()
        if got != sha:
            raise RflError(f"{pkg_dir}: {name} is not the file the manifest records (sha256 {got[:12]}, manifest "
                           f"{sha[:12]}): it was edited after generation; regenerate the package")
        texts[name] = data
    try:
        header = texts[f"{prefix}.h"].decode("utf-8")
    except UnicodeDecodeError:
        raise RflError(f"{pkg_dir}: {prefix}.h is not UTF-8 text") from None
    exported = header_functions(header, prefix)
    listed = {f["c_name"]: (name, f) for name, f in man["functions"].items()}
    for c_name, (ins, outs) in exported.items():
        if c_name not in listed:
            raise RflError(f"{pkg_dir}: {prefix}.h exports {c_name}, which the manifest does not list, so it would "
                           "not be cross-checked; regenerate the package")
        name, f = listed[c_name]
        want_in = [[a, None if a == "p" else k] for a, k in f["inputs"]]
        if ins != want_in or outs != [list(o) for o in f["outputs"]]:
            raise RflError(f"{pkg_dir}: the manifest's signature of {name} ({_sig(f['inputs'], f['outputs'])}) is not "
                           f"the one {prefix}.h declares ({_sig(ins, outs)})")
    for c_name, (name, _) in listed.items():
        if c_name != f"{prefix}_{name}":
            raise RflError(f"{pkg_dir}: manifest functions.{name}.c_name is {c_name!r}, not {prefix}_{name}")
        if c_name not in exported:
            raise RflError(f"{pkg_dir}: the manifest lists {name}, which {prefix}.h does not declare")


def _sig(ins, outs) -> str:
    def one(a):
        return a[0] if a[1] is None else f"{a[0]}[{a[1]}]"

    return ", ".join(one(a) for a in ins) + " -> " + ", ".join(one(a) for a in outs)


def is_bundled(robot: Robot) -> bool:
    """True if ``robot`` was loaded from a bundled spec by name."""
    spec = robot.spec
    return spec.source == f"{robot.name}.toml" and robot.name in bundled_robots()


def source_ref(robot: Robot, pkg_dir: str | Path) -> str | None:
    """The robot's source file relative to the package folder ``pkg_dir`` (None if bundled or not a file)."""
    src = robot.spec.source
    if is_bundled(robot) or not Path(src).is_file():
        return None
    return Path(os.path.relpath(Path(src).resolve(), Path(pkg_dir).resolve())).as_posix()


def options_of(man: dict) -> GenOptions:
    """The generation options of a package."""
    return GenOptions.from_dict(man["options"])


def design_from_manifest(robot: Robot, man: dict) -> Design:
    """Rebuild the design a package was generated from (lambdas re-designed, given gains read back)."""
    req = {k: man["options"].get(k) for k in REQUEST_KEYS}
    if man.get("design", {}).get("source", "lambdas") == "given":
        gains = man.get("gains", {})
        return given_design(robot, {c: g["Kp"] for c, g in gains.items()}, {c: g["Kd"] for c, g in gains.items()},
                            req["at"], controllers=tuple(gains), lambda1=req["lambda1"], lambda2=req["lambda2"])
    return make_design(robot, req["at"], req["lambda1"], req["lambda2"], req["omega"])


def robot_for_manifest(man: dict, spec_path: str | None = None, pkg_dir: str | Path | None = None,
                       strict: bool = False) -> Robot:
    """The robot a package was generated from: ``spec_path`` if given, else bundled by name, else the
    source file the manifest names (relative to ``pkg_dir``), with the URDF chain it records.

    Raises
    ------
    RflError
        If the robot cannot be found; with ``strict`` (crosscheck, which needs the very robot) also if
        it is not the one the package was generated from (``check`` reports a changed spec as stale).
    """
    robot = _robot_for_manifest(man, spec_path, pkg_dir)
    if strict:
        r = man["robot"]
        what = f"--spec {spec_path}" if spec_path else f"the spec of {r['name']!r}"
        if robot.n != r["n"]:
            raise RflError(f"{what} has {robot.n} joints; the package was generated for {r['n']}")
        if robot.spec.sha256 != r["spec_sha256"]:
            raise RflError(f"{what} (sha256 {robot.spec.sha256[:12]}) is not the spec the package was generated "
                           f"from (sha256 {r['spec_sha256'][:12]}): regenerate it, or give that spec")
    return robot


def _robot_for_manifest(man: dict, spec_path: str | None, pkg_dir) -> Robot:
    r = man["robot"]
    chain = r.get("chain") or {}
    if spec_path:
        return Robot(load_spec(spec_path, base=chain.get("base"), tip=chain.get("tip")))
    if r.get("bundled") and r["name"] in bundled_robots():
        return Robot(load_spec(r["name"]))
    if r.get("source") and pkg_dir is not None:
        path = Path(pkg_dir) / r["source"]
        if not path.is_file():
            raise RflError(f"package of {r['name']!r} names its source {r['source']} (relative to {pkg_dir}), "
                           "which is not there: give --spec PATH")
        return Robot(load_spec(str(path), base=chain.get("base"), tip=chain.get("tip")))
    raise RflError(f"package of {r['name']!r} was generated from {r['spec']}, not a bundled robot: give --spec PATH")


__all__ = ["design_from_manifest", "header_functions", "is_bundled", "manifest_bytes", "options_of",
           "robot_for_manifest", "source_ref", "validate_manifest", "verify_package"]
