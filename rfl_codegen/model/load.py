"""Read a robot spec from a bundled name or a TOML file."""

from __future__ import annotations

import hashlib
from importlib import resources
from pathlib import Path

from .. import validate
from ..errors import SpecError
from .spec import RobotSpec, spec_from_dict


def bundled_robots() -> list[str]:
    """Names of the robots shipped with the package."""
    root = resources.files("rfl_codegen") / "robots"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_spec(name_or_path: str | Path, base: str | None = None, tip: str | None = None) -> RobotSpec:
    """Load and validate a spec: a bundled robot name, a ``.toml`` spec, a ``.urdf`` file or a design file.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled robot (``"exo4"``), a TOML spec (``docs/spec.md``), a URDF file
        (``docs/urdf.md``) or a design file (a TOML naming one of those with its chain,
        operating point and Lambdas, ``docs/urdf.md``).
    base, tip : str, optional
        Select the serial chain of a URDF tree (for a design file: override its ``base``, ``tip``).

    Returns
    -------
    RobotSpec

    Raises
    ------
    SpecError
        If the file cannot be read, is not valid TOML (the message gives the
        line), or fails validation.

    Notes
    -----
    A URDF's lowered chain is cached per user (:mod:`rfl_codegen.model.cache`).
    """
    return _load(name_or_path, base, tip, allow_design=True)


def _load(name_or_path, base, tip, allow_design: bool) -> RobotSpec:
    if str(name_or_path).lower().endswith(".urdf"):
        from .cache import load_urdf_spec_cached

        return load_urdf_spec_cached(name_or_path, base=base, tip=tip)
    text, source = _read(name_or_path)
    sha = hashlib.sha256(text).hexdigest()

    def fail(reason):
        return SpecError(source, "", reason)

    # UTF-8, TOML syntax, nesting depth and field lengths: the shared checks (rfl_codegen.validate)
    doc = validate.parse_toml(validate.decode(text, source, err=fail), source, err=fail)
    from .designfile import is_design_doc, spec_from_design_doc

    if is_design_doc(doc):
        if not allow_design:
            raise SpecError(source, "", "is a design file; a design file names a URDF, a TOML spec or a bundled "
                                        "robot, not another design file")
        return spec_from_design_doc(doc, source, sha, lambda p, base=None, tip=None: _load(p, base, tip, False),
                                    base=base, tip=tip)
    if base is not None or tip is not None:
        raise SpecError(source, "--base/--tip", "select a chain of a URDF file; this is a TOML spec")
    return spec_from_dict(doc, source, sha)


def _read(name_or_path: str | Path) -> tuple[bytes, str]:
    s = str(name_or_path)
    if isinstance(name_or_path, str) and "/" not in s and not s.endswith((".toml", ".urdf")) and "\\" not in s:
        if s in bundled_robots():
            res = resources.files("rfl_codegen") / "robots" / f"{s}.toml"
            return res.read_bytes(), f"{s}.toml"
        raise SpecError(s, "", f"no such bundled robot and not a path (bundled: {', '.join(bundled_robots())})")
    return validate.read_bytes(s, s, err=lambda reason: SpecError(s, "", reason)), s


__all__ = ["bundled_robots", "load_spec"]
