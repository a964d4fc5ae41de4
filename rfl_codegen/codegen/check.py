"""Staleness check of generated packages: rebuild robot and design from the manifest, re-render, compare bytes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..errors import RflError, SpecError
from .build import load_manifest, which
from .emit import render_package, with_footprint
from .manifest import design_from_manifest, options_of, robot_for_manifest


def check_package(pkg_dir: str | Path, spec_path: str | None = None) -> tuple[list[str], list[str]]:
    """Return (problems, notes); no problems means the package is byte-identical to a fresh generation.

    The robot comes from the manifest (bundled name or recorded source file) unless ``spec_path``
    is given; the design from the manifest's design record (:func:`design_from_manifest`).
    """
    pkg_dir = Path(pkg_dir)
    man = load_manifest(pkg_dir)
    problems, notes = [], []
    try:
        robot = robot_for_manifest(man, spec_path, pkg_dir)
    except SpecError as exc:
        return [f"spec cannot be loaded: {exc}"], notes
    if robot.spec.sha256 != man["robot"]["spec_sha256"]:
        problems.append(f"spec {man['robot']['spec']} changed (sha256 {man['robot']['spec_sha256'][:12]} -> "
                        f"{robot.spec.sha256[:12]})")
    opts = options_of(man)
    try:
        design = design_from_manifest(robot, man)
    except RflError as exc:
        return problems + [f"design cannot be rebuilt: {exc}"], notes
    keep_footprint = opts.footprint and which("arm-none-eabi-gcc") is None
    pkg = render_package(design, opts, man["robot"].get("source"))
    if opts.footprint:
        pkg = with_footprint(pkg, man.get("footprint") if keep_footprint else None)
    if keep_footprint:
        notes.append("arm-none-eabi-gcc not found: footprint not re-measured, kept from the manifest")
    files = pkg.files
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
