"""Staleness check of generated packages: rebuild robot and design from the manifest, re-render, compare bytes."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from .. import fsatomic
from ..errors import RflError, SpecError
from .build import load_manifest, which
from .emit import render_package, with_footprint
from .manifest import design_from_manifest, options_of, robot_for_manifest

_TMP = re.compile(r"^\..+\.[A-Za-z0-9_]{6,}\.tmp$")  # per-file temporaries of earlier versions


def _looks_generated(d: Path) -> bool:
    """A folder that held a package (API header beside its CasADi header), with or without manifest."""
    return any(h.name.endswith("_casadi.h") and (d / (h.name[: -len("_casadi.h")] + ".h")).is_file()
               for h in d.glob("*_casadi.h"))


def _hidden(p: Path, root: Path) -> bool:
    return any(part.startswith(".") for part in p.relative_to(root).parts)


def find_packages(root: str | Path) -> list[Path]:
    """The package folders at or below ``root`` (a folder with manifest.json, or with the generated
    headers but no manifest); hidden folders, such as an interrupted generate's leftovers, are not
    descended into.  RflError in one line if there is none."""
    root = Path(root)
    if root.is_dir() and ((root / "manifest.json").exists() or _looks_generated(root)):
        return [root]
    if not root.is_dir():
        olds = [p for p in fsatomic.leftovers(root) if fsatomic.OLD_TAG in p.name]
        if olds:
            raise RflError(f"{root} is missing: a generate was interrupted while swapping it in; the old package "
                           f"is in {olds[-1].name} and the next generate into {root.parent} puts it back")
        raise RflError(f"{root}: no such folder")
    found = sorted({p.parent for p in root.rglob("manifest.json") if not _hidden(p.parent, root)}
                   | {d for d in root.rglob("*") if d.is_dir() and not _hidden(d, root) and _looks_generated(d)})
    if not found:
        raise RflError(f"{root}: no generated package (manifest.json) below it")
    return found


def check_package(pkg_dir: str | Path, spec_path: str | None = None) -> tuple[list[str], list[str]]:
    """Return (problems, notes); no problems means the package is byte-identical to a fresh generation.

    The robot comes from the manifest (bundled name or recorded source file) unless ``spec_path``
    is given; the design from the manifest's design record (:func:`design_from_manifest`).  Every
    entry of the folder that the generator does not produce is a problem (hidden files, folders,
    temporary files); leftovers of an interrupted generate beside the folder are a note.

    Raises
    ------
    RflError
        If the manifest is not one (one line), or ``spec_path`` cannot be loaded.
    """
    pkg_dir = Path(pkg_dir)
    notes = [f"{p.name} beside it is left from an interrupted generate (the next generate removes it)"
             for p in fsatomic.leftovers(pkg_dir)]
    mf = pkg_dir / "manifest.json"
    if not mf.exists():
        return ["manifest.json: missing (it names what generated the other files; regenerate)"], notes
    if mf.is_dir():
        return ["manifest.json: a folder, not the package's manifest (remove it and regenerate)"], notes
    man = load_manifest(pkg_dir)
    problems = []
    if spec_path:
        robot = robot_for_manifest(man, spec_path, pkg_dir)  # an unloadable --spec is the user's error
    else:
        try:
            robot = robot_for_manifest(man, None, pkg_dir)
        except SpecError as exc:
            return [f"spec cannot be loaded: {exc}"], notes
    if robot.spec.sha256 != man["robot"]["spec_sha256"]:
        problems.append(f"spec {man['robot']['spec']} changed (sha256 {man['robot']['spec_sha256'][:12]} -> "
                        f"{robot.spec.sha256[:12]})")
    opts = options_of(man)
    region = opts.certified_region
    if region is not None and isinstance(region.file, str):
        rf = pkg_dir / region.file
        if not rf.is_file():
            notes.append(f"certified region {region.file} (relative to the package) not found: the box is "
                         "checked against the manifest only")
        elif hashlib.sha256(rf.read_bytes()).hexdigest() != region.sha256:
            problems.append(f"certified region {region.file} changed (sha256 {str(region.sha256)[:12]} -> "
                            f"{hashlib.sha256(rf.read_bytes()).hexdigest()[:12]}): regenerate with it")
    try:
        design = design_from_manifest(robot, man)
    except RflError as exc:
        return problems + [f"design cannot be rebuilt: {exc}"], notes
    except (KeyError, TypeError, ValueError) as exc:
        return problems + [f"design cannot be rebuilt from manifest.json ({type(exc).__name__}: {exc})"], notes
    keep_footprint = opts.footprint and which("arm-none-eabi-gcc") is None
    try:
        pkg = render_package(design, opts, man["robot"].get("source"))
    except RflError as exc:
        return problems + [f"cannot be regenerated with the recorded options: {exc}"], notes
    if opts.footprint:
        pkg = with_footprint(pkg, man.get("footprint") if keep_footprint else None)
    if keep_footprint:
        notes.append("arm-none-eabi-gcc not found: footprint not re-measured, kept from the manifest")
    files = pkg.files
    for name, data in sorted(files.items()):
        p = pkg_dir / name
        if not p.exists():
            problems.append(f"{name}: missing")
        elif p.is_dir():
            problems.append(f"{name}: a folder, not the generated file")
        elif p.read_bytes() != data:
            problems.append(f"{name}: differs from a fresh generation ({_why(name, p.read_bytes(), data)})")
    listed = set(json.loads(mf.read_text()).get("files", {}))
    for p in sorted(pkg_dir.iterdir()):
        if p.name in files:
            continue
        if _TMP.match(p.name):
            problems.append(f"{p.name}: temporary file left by an interrupted generate")
        elif p.is_dir():
            problems.append(f"{p.name}/: a folder the generator does not produce")
        elif p.name in listed:
            problems.append(f"{p.name}: not produced by the generator any more")
        else:
            problems.append(f"{p.name}: not produced by the generator")
    return problems, notes


def _why(name: str, old: bytes, new: bytes) -> str:
    a, b = old.decode("utf-8", "replace").splitlines(), new.decode("utf-8", "replace").splitlines()
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"first difference at line {i + 1}"
    return f"sha256 {hashlib.sha256(old).hexdigest()[:12]} vs {hashlib.sha256(new).hexdigest()[:12]}"


__all__ = ["check_package", "find_packages"]
