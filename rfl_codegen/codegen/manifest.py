"""A package's ``manifest.json``: what ``check`` and ``crosscheck`` need to rebuild its robot and design.

The manifest records the robot (bundled name, or the source file relative to
the package folder, its sha256 and the URDF base and tip), the design
(``options`` holds the request ``at``, ``lambda1``, ``lambda2``, ``omega``
beside the generation options; ``gains`` the Kp, Kd of every emitted
controller; ``design.source`` is ``"given"`` when the gains were not designed
from the Lambdas) and the functions' signatures.  Imports nothing of codegen
but the options.
"""

from __future__ import annotations

import json
import os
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


def robot_for_manifest(man: dict, spec_path: str | None = None, pkg_dir: str | Path | None = None) -> Robot:
    """The robot a package was generated from: ``spec_path`` if given, else bundled by name, else the
    source file the manifest names (relative to ``pkg_dir``), with the URDF chain it records.

    Raises
    ------
    RflError
        If the robot cannot be found, or its source changed since generation (crosscheck needs the
        same robot; ``check`` reports a changed spec as stale instead, see ``check_package``).
    """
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


__all__ = ["design_from_manifest", "is_bundled", "manifest_bytes", "options_of", "robot_for_manifest", "source_ref"]
