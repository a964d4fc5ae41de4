"""One validation layer for every file and option value the tool reads (issue 21).

Every reader goes through the same few steps, each ending in one :class:`~rfl_codegen.errors.RflError`
line that names the file (or option) and the place:

* :func:`read_bytes`: the file exists, is a file, is readable and at most :data:`MAX_FILE_BYTES`
  (a spec, design file, manifest or ``sweep.json`` of megabytes is not one; CSV references may be
  larger, :data:`MAX_CSV_BYTES`);
* :func:`decode`: UTF-8 text;
* :func:`parse_json` / :func:`parse_toml`: the syntax, without Python's recursion limit being hit;
  JSON's ``NaN`` and ``Infinity`` extensions are refused;
* :func:`check_tree`: nested at most :data:`MAX_DEPTH` deep, no string or key longer than
  :data:`MAX_STRING`, no list longer than :data:`MAX_ITEMS`, every number finite.

The per-format schemas sit beside their readers and use these steps: specs
(:mod:`rfl_codegen.model.spec`, read by :mod:`rfl_codegen.model.load`), design files
(:mod:`rfl_codegen.model.designfile`), manifests (:func:`rfl_codegen.codegen.manifest.validate_manifest`),
``sweep.json`` and ``runs.csv`` (:mod:`rfl_codegen.sim.sweep`), CSV references
(:func:`rfl_codegen.sim.references.from_csv`).  Option values share :func:`keyvals` (``key=value`` lists,
a key named twice is refused), :func:`bounded_int` and :func:`bounded_float`.  ``docs/cli.md``
("Input policy") lists the limits.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import stat
from pathlib import Path

from .errors import RflError

MAX_FILE_BYTES = 16 * 2**20
"""Largest spec, design file, manifest or sweep.json read (16 MiB; the bundled ones are a few kB)."""
MAX_CSV_BYTES = 256 * 2**20
"""Largest CSV reference read (256 MiB: 2e7 samples of a few joints)."""
MAX_DEPTH = 32
"""Deepest nesting of tables and lists in a TOML or JSON file (the formats need at most 6)."""
MAX_STRING = 4096
"""Longest string or key in a file (names, paths, descriptions)."""
MAX_ITEMS = 10_000_000
"""Longest list in a file."""
MAX_ABS_VALUE = 1e6
"""Largest magnitude of a joint position, velocity or acceleration value in an option or reference
(rad, m, per second): larger values are typos (1e300) and overflow the dynamics."""


def _fail(where: str, err):
    return err if err is not None else (lambda reason: RflError(f"{where}: {reason}"))


GAIN_LIMITS = {"lambda1": 2e4, "lambda2": 1e8, "omega": 1e4}
"""Largest Lambda1 (1/s), Lambda2 (1/s^2) and natural frequency w (rad/s, Lambda1 = 2w, Lambda2 = w^2): a
bandwidth of 1.6 kHz is beyond any manipulator's actuators, and larger values break the analysis's
numerics (a LinAlgError at Lambda2 = 1e12, a loop reported not Hurwitz at 1e300)."""


def gain_values(values, what: str, key: str):
    """``values`` (Lambda1, Lambda2 or w entries) if each is at most :data:`GAIN_LIMITS` ``[key]`` in
    magnitude (positivity is the design's check); else one line naming the limit."""
    import numpy as np

    limit = GAIN_LIMITS[key]
    a = np.asarray(values, dtype=float).reshape(-1)
    big = ~(np.abs(a) <= limit)  # NaN too: the design names it, but it is refused here first
    if big.any():
        raise RflError(f"{what}: {a[big][0]:g} is beyond any manipulator's bandwidth (at most {limit:g})")
    return values


def read_bytes(path: str | Path, where: str, limit: int = MAX_FILE_BYTES, err=None) -> bytes:
    """The bytes of ``path``, or ``err`` in one line naming ``where``.

    ``err(reason)`` builds the exception (default: RflError ``"{where}: {reason}"``; the spec reader
    passes one that builds a SpecError)."""
    err = _fail(where, err)
    p = Path(path)
    try:
        st = os.stat(p)
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError
        if not stat.S_ISREG(st.st_mode):  # a FIFO or a device would block or never end
            raise err("not a regular file")
        with open(p, "rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError:
        raise err("file not found") from None
    except IsADirectoryError:
        raise err("is a folder, not a file") from None
    except OSError as exc:
        raise err(f"cannot read ({exc.strerror or exc})") from None
    if len(data) > limit:
        raise err(f"larger than {limit // 2**20} MiB, not a file this tool reads")
    return data


def decode(data: bytes, where: str, err=None) -> str:
    """``data`` as UTF-8 text, or one line naming the byte."""
    err = _fail(where, err)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise err(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _no_constant(name):
    raise ValueError(f"{name} is not JSON (numbers must be finite)")


def parse_json(text: str, where: str, err=None):
    """The JSON document of ``text``: syntax, depth, lengths and finiteness checked (:func:`check_tree`)."""
    err = _fail(where, err)
    try:
        doc = json.loads(text, parse_constant=_no_constant)
    except RecursionError:
        raise err(f"nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:
        raise err(f"not valid JSON ({str(exc).splitlines()[0][:200]})") from None
    check_tree(doc, where, err=err)
    return doc


def parse_toml(text: str, where: str, err=None):
    """The TOML document of ``text``: syntax, depth, lengths and finiteness checked (:func:`check_tree`)."""
    import tomllib

    err = _fail(where, err)
    try:
        doc = tomllib.loads(text)
    except RecursionError:
        raise err(f"nested deeper than {MAX_DEPTH} levels") from None
    except tomllib.TOMLDecodeError as exc:
        raise err(f"malformed TOML: {exc}") from None
    check_tree(doc, where, finite=False, err=err)  # the spec's own checks name a non-finite value's field
    return doc


def check_tree(doc, where: str, finite: bool = True, err=None):
    """``doc`` (parsed JSON or TOML) if nested at most :data:`MAX_DEPTH`, no string or key longer than
    :data:`MAX_STRING`, no list longer than :data:`MAX_ITEMS` and (with ``finite``) every number finite;
    else one line naming the path of the first offender."""
    err = _fail(where, err)
    stack = [(doc, "", 0)]
    while stack:
        v, path, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise err(f"nested deeper than {MAX_DEPTH} levels (at {path or 'the top'})")
        if isinstance(v, dict):
            for k, x in v.items():
                if len(k) > MAX_STRING:
                    raise err(f"a key of {len(k)} characters (at most {MAX_STRING}) in {path or 'the top'}")
                stack.append((x, f"{path}.{k}" if path else k, depth + 1))
        elif isinstance(v, list):
            if len(v) > MAX_ITEMS:
                raise err(f"{path}: a list of {len(v)} items (at most {MAX_ITEMS})")
            stack.extend((x, f"{path}[{i}]", depth + 1) for i, x in enumerate(v))
        elif isinstance(v, str):
            if len(v) > MAX_STRING:
                raise err(f"{path or 'the top'}: a string of {len(v)} characters (at most {MAX_STRING})")
        elif isinstance(v, float) and finite and not math.isfinite(v):
            raise err(f"{path}: must be finite, got {v}")
    return doc


def load_json(path: str | Path, where: str | None = None, err=None):
    """:func:`read_bytes`, :func:`decode` and :func:`parse_json` of one file."""
    where = str(path) if where is None else where
    return parse_json(decode(read_bytes(path, where, err=err), where, err=err), where, err=err)


def sha256_file(path: str | Path, where: str, limit: int = MAX_CSV_BYTES) -> str:
    """The sha256 of a file this tool reads (one line if it cannot be read)."""
    return hashlib.sha256(read_bytes(path, where, limit)).hexdigest()


# ---------------------------------------------------------------- option values


def keyvals(text: str | None, what: str, keys, example: str = "", err=RflError) -> dict[str, str]:
    """``k1=v1,k2=v2`` as {key: value text}; an unknown key, a part without ``=`` or a key named twice
    is one line (``err``, an RflError class; a duplicate is refused rather than the last one silently winning)."""
    out: dict[str, str] = {}
    if not text:
        return out
    hint = f" (e.g. {example})" if example else ""
    for part in text.split(","):
        if not part.strip():
            continue
        k, eq, v = part.partition("=")
        if not eq:
            raise err(f"{what}: expected key=value, got {part!r}{hint}")
        k = k.strip()
        if k not in keys:
            raise err(f"{what}: unknown key {k!r} (use {', '.join(keys)})")
        if k in out:
            raise err(f"{what}: {k} given twice ({k}={out[k]} and {k}={v.strip()}); give each key once")
        out[k] = v.strip()
    return out


def bounded_int(x, what: str, lo: int, hi: int, why: str = "") -> int:
    """``x`` if an integer in [lo, hi], else one line naming the limit."""
    if isinstance(x, bool) or not isinstance(x, int):
        raise RflError(f"{what}: expected an integer, got {x!r}")
    if x < lo:
        raise RflError(f"{what}: at least {lo}, got {x}")
    if x > hi:
        raise RflError(f"{what}: at most {hi}{f' ({why})' if why else ''}, got {x}")
    return x


def bounded_float(x, what: str, lo: float, hi: float, unit: str = "", lo_open: bool = False) -> float:
    """``x`` if a finite number in [lo, hi] (or (lo, hi] with ``lo_open``), else one line naming the range."""
    u = f" {unit}" if unit else ""
    if x is None or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise RflError(f"{what}: must be a finite number, got {x}")
    if (x <= lo) if lo_open else (x < lo):
        raise RflError(f"{what}: must be {'>' if lo_open else '>='} {lo:g}{u}, got {x:g}")
    if x > hi:
        raise RflError(f"{what}: at most {hi:g}{u}, got {x:g}")
    return float(x)


def finite_values(values, what: str, limit: float = MAX_ABS_VALUE):
    """``values`` if every one is finite and at most ``limit`` in magnitude; else one line with the first."""
    import numpy as np

    a = np.asarray(values, dtype=float)
    bad = ~np.isfinite(a)
    if bad.any():
        raise RflError(f"{what}: values must be finite, got {a[bad].flat[0]}")
    big = np.abs(a) > limit
    if big.any():
        raise RflError(f"{what}: {a[big].flat[0]:g} is beyond any joint (magnitudes at most {limit:g})")
    return values


def usable_cpus() -> int:
    """The processors this process may run on (its affinity set where the OS has one)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


__all__ = ["GAIN_LIMITS", "MAX_ABS_VALUE", "MAX_CSV_BYTES", "MAX_DEPTH", "MAX_FILE_BYTES", "MAX_ITEMS", "MAX_STRING",
           "bounded_float", "bounded_int", "check_tree", "decode", "finite_values", "gain_values", "keyvals", "load_json",
           "parse_json", "parse_toml", "read_bytes", "sha256_file", "usable_cpus"]
