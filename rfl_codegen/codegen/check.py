"""Staleness check of generated packages: re-render from the manifest and compare bytes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..errors import RflError, SpecError
from ..model.load import bundled_robots, load_spec
from ..model.robot import Robot
from .build import load_manifest, which
from .emit import GenOptions, manifest_bytes, render_package


def robot_for_manifest(man: dict, spec_path: str | None = None) -> Robot:
    """The robot a package was generated from: bundled by name, else ``spec_path``."""
    r = man["robot"]
    if spec_path:
        chain = r.get("chain") or {}
        return Robot(load_spec(spec_path, base=chain.get("base"), tip=chain.get("tip")))
    if r.get("bundled") and r["name"] in bundled_robots():
        return Robot(load_spec(r["name"]))
    raise RflError(f"package of {r['name']!r} was generated from {r['spec']}, not a bundled robot: give --spec PATH")


def check_package(pkg_dir: str | Path, spec_path: str | None = None) -> tuple[list[str], list[str]]:
    """Return (problems, notes); no problems means the package is byte-identical to a fresh generation."""
    pkg_dir = Path(pkg_dir)
    man = load_manifest(pkg_dir)
    problems, notes = [], []
    try:
        robot = robot_for_manifest(man, spec_path)
    except SpecError as exc:
        return [f"spec cannot be loaded: {exc}"], notes
    if robot.spec.sha256 != man["robot"]["spec_sha256"]:
        problems.append(f"spec {man['robot']['spec']} changed (sha256 {man['robot']['spec_sha256'][:12]} -> "
                        f"{robot.spec.sha256[:12]})")
    opts = GenOptions.from_dict(man["options"])
    keep_footprint = opts.footprint and which("arm-none-eabi-gcc") is None
    if keep_footprint:
        opts.footprint = False
    pkg = render_package(robot, opts)
    files = dict(pkg.files)
    if keep_footprint:
        new_man = dict(pkg.manifest)
        new_man["options"] = dict(new_man["options"], footprint=True)
        if "footprint" in man:
            new_man["footprint"] = man["footprint"]
        files["manifest.json"] = manifest_bytes(new_man)
        notes.append("arm-none-eabi-gcc not found: footprint not re-measured, kept from the manifest")
    for name, data in sorted(files.items()):
        p = pkg_dir / name
        if not p.exists():
            problems.append(f"{name}: missing")
        elif p.read_bytes() != data:
            problems.append(f"{name}: differs from a fresh generation ({_why(name, p.read_bytes(), data)})")
    listed = set(json.loads((pkg_dir / "manifest.json").read_text()).get("files", {}))
    for p in sorted(pkg_dir.iterdir()):
        if p.is_file() and p.name not in files and (p.name in listed or not p.name.startswith(".")):
            problems.append(f"{p.name}: not produced by the generator any more")
    return problems, notes


def _why(name: str, old: bytes, new: bytes) -> str:
    a, b = old.decode("utf-8", "replace").splitlines(), new.decode("utf-8", "replace").splitlines()
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"first difference at line {i + 1}"
    return f"sha256 {hashlib.sha256(old).hexdigest()[:12]} vs {hashlib.sha256(new).hexdigest()[:12]}"
