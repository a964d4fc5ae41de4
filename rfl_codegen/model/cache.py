"""A user cache of lowered URDF models, so that a URDF robot loads in milliseconds after the first time.

Loading a URDF cost about 3 s when yourdfpy read it (importing it and
trimesh behind it); lowering the chain itself takes milliseconds.  The cache
stores the lowered spec document (plain JSON) keyed by the sha256 of the
file's bytes, the requested base and tip, the cache format and the package
version, in ``$XDG_CACHE_HOME/rfl_codegen`` (else ``~/.cache/rfl_codegen``).
``RFL_CACHE_DIR`` names another folder; ``RFL_NO_CACHE=1`` turns it off.

Safe against corruption: an entry is written to a temporary file and renamed
into place (never half-written), carries its key and a sha256 of its payload,
and any entry that fails to read, parse, match or validate is ignored and
rebuilt.  A cache that cannot be written (read-only home) is skipped silently.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path

from .._version import __version__
from ..errors import SpecError
from .spec import RobotSpec

CACHE_FORMAT = 1  # bump when the lowering in model/urdf.py changes what it produces


def cache_dir() -> Path | None:
    """The cache folder (not created here), or None when ``RFL_NO_CACHE`` is set."""
    if os.environ.get("RFL_NO_CACHE", "") not in ("", "0"):
        return None
    if os.environ.get("RFL_CACHE_DIR"):
        return Path(os.environ["RFL_CACHE_DIR"])
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return root / "rfl_codegen"


def urdf_key(data: bytes, base: str | None, tip: str | None) -> str:
    """The cache key of a URDF file's bytes with the requested chain."""
    h = hashlib.sha256(f"rfl_codegen urdf cache {CACHE_FORMAT} {__version__}\nbase={base}\ntip={tip}\n".encode())
    h.update(data)
    return h.hexdigest()


def _checksum(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _entry_path(key: str) -> Path | None:
    d = cache_dir()
    return None if d is None else d / "urdf" / f"{key}.json"


def _read(path: Path, key: str) -> dict | None:
    """The lowered model stored at ``path`` for ``key``, or None if absent or not exactly right."""
    try:
        entry = json.loads(path.read_text(encoding="utf-8"))
        payload = entry["payload"]
        if entry.get("key") != key or entry.get("checksum") != _checksum(payload):
            return None
        if not all(k in payload for k in ("doc", "sha256", "base", "tip", "where")):
            return None
        return payload
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _write(path: Path, key: str, payload: dict) -> None:
    """Store atomically (temporary file, then rename); any failure leaves the cache as it was."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        text = json.dumps({"key": key, "checksum": _checksum(payload), "payload": payload}, sort_keys=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=path.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError:
        pass


def load_urdf_spec_cached(path: str | Path, base: str | None = None, tip: str | None = None) -> RobotSpec:
    """:func:`~rfl_codegen.model.urdf.load_urdf_spec` through the cache (same result, same errors).

    A hit needs neither yourdfpy nor the XML parser; a miss (or a bad entry) lowers the file and
    stores the result.  Only successful loads are stored.
    """
    source = str(path)
    from ..validate import read_bytes

    # a regular file of at most 16 MiB (a FIFO or a device would block): the shared file limits
    data = read_bytes(path, source, err=lambda reason: SpecError(source, "", reason))
    key = urdf_key(data, base, tip)
    entry = _entry_path(key)
    from .urdf_lowered import spec_from_lowered

    if entry is not None and entry.is_file():
        payload = _read(entry, key)
        if payload is not None:
            try:
                return spec_from_lowered(payload, source)
            except (SpecError, ValueError, KeyError, TypeError):
                pass  # a stale or damaged entry that still parsed: rebuild below
    from .urdf import lower_urdf

    lowered = lower_urdf(path, base, tip)
    spec = spec_from_lowered(lowered, source)
    if entry is not None:
        _write(entry, key, lowered)
    return spec


__all__ = ["CACHE_FORMAT", "cache_dir", "load_urdf_spec_cached", "urdf_key"]
