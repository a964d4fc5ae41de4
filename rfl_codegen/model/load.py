"""Read a robot spec from a bundled name or a TOML file."""

from __future__ import annotations

import hashlib
import tomllib
from importlib import resources
from pathlib import Path

from ..errors import SpecError
from .spec import RobotSpec, spec_from_dict


def bundled_robots() -> list[str]:
    """Names of the robots shipped with the package."""
    root = resources.files("rfl_codegen") / "robots"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_spec(name_or_path: str | Path, base: str | None = None, tip: str | None = None) -> RobotSpec:
    """Load and validate a spec: a bundled robot name, a ``.toml`` spec or a ``.urdf`` file.

    ``base`` and ``tip`` select the serial chain of a URDF tree (``docs/urdf.md``).

    Raises
    ------
    SpecError
        If the file cannot be read, is not valid TOML (the message gives the
        line), or fails validation.
    """
    if str(name_or_path).lower().endswith(".urdf"):
        from .urdf import load_urdf_spec

        return load_urdf_spec(name_or_path, base=base, tip=tip)
    if base is not None or tip is not None:
        raise SpecError(str(name_or_path), "--base/--tip", "select a chain of a URDF file; this is a TOML spec")
    text, source = _read(name_or_path)
    sha = hashlib.sha256(text).hexdigest()
    try:
        doc = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise SpecError(source, "", f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(source, "", f"malformed TOML: {exc}") from None
    return spec_from_dict(doc, source, sha)


def _read(name_or_path: str | Path) -> tuple[bytes, str]:
    s = str(name_or_path)
    if isinstance(name_or_path, str) and "/" not in s and not s.endswith((".toml", ".urdf")) and "\\" not in s:
        if s in bundled_robots():
            res = resources.files("rfl_codegen") / "robots" / f"{s}.toml"
            return res.read_bytes(), f"{s}.toml"
        raise SpecError(s, "", f"no such bundled robot and not a path (bundled: {', '.join(bundled_robots())})")
    path = Path(s)
    try:
        return path.read_bytes(), s
    except FileNotFoundError:
        raise SpecError(s, "", "file not found") from None
    except IsADirectoryError:
        raise SpecError(s, "", "is a directory, not a spec file") from None
    except OSError as exc:
        raise SpecError(s, "", f"cannot read: {exc.strerror}") from None
