"""The robot specification: frozen dataclasses and their validation.

A spec is read from a TOML document (see ``docs/spec.md``).  Every check
raises :class:`~rfl_codegen.errors.SpecError` naming the source, the dotted
field and the reason, so a user can fix the file without reading code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SpecError

SCHEMA_VERSION = 1
JOINT_TYPES = ("revolute", "prismatic")
KINEMATICS = ("dh", "mdh", "placement")


@dataclass(frozen=True)
class Kinematics:
    """How joint i is placed relative to link i-1.

    ``kind`` is ``"dh"`` (standard Denavit-Hartenberg:
    Rz(theta) Tz(d) Tx(a) Rx(alpha)), ``"mdh"`` (modified DH, Craig:
    Rx(alpha) Tx(a) Rz(theta) Tz(d)) or ``"placement"`` (a fixed transform
    xyz/rpy followed by motion about/along ``axis``).
    """

    kind: str
    d: float = 0.0
    a: float = 0.0
    alpha: float = 0.0
    theta: float = 0.0
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Limits:
    """Joint limits; ``None`` where the spec gives none."""

    position: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None
    torque: tuple[float, float] | None = None


@dataclass(frozen=True)
class JointSpec:
    """One joint and the link it moves.

    ``com`` is the centre of mass in the link frame and ``inertia`` the 3x3
    inertia tensor about the centre of mass, in link-frame axes.
    """

    name: str
    type: str
    kinematics: Kinematics
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]
    viscous: float = 0.0
    coulomb: float = 0.0
    limits: Limits = field(default_factory=Limits)


@dataclass(frozen=True)
class DesignSpec:
    """Optional default design: operating point (a configuration name; n values from a design file)
    and Lambda diagonals."""

    at: str | tuple[float, ...] | None = None
    lambda1: tuple[float, ...] | None = None
    lambda2: tuple[float, ...] | None = None


@dataclass(frozen=True)
class RobotSpec:
    """A validated robot specification."""

    name: str
    gravity: tuple[float, float, float]
    joints: tuple[JointSpec, ...]
    configurations: dict[str, tuple[float, ...]]
    design: DesignSpec
    source: str
    sha256: str
    description: str = ""
    origin: dict | None = None  # e.g. {"format": "urdf", "base": ..., "tip": ...}

    def __repr__(self) -> str:
        return f"RobotSpec({self.name!r}, n={self.n}, source={self.source!r}, sha256={self.sha256[:12]!r})"

    @property
    def n(self) -> int:
        return len(self.joints)


# ---------------------------------------------------------------- helpers


class _Ctx:
    """Carries the source name so that every error names the file."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, path: str, reason: str) -> SpecError:
        return SpecError(self.source, path, reason)

    def table(self, value: Any, path: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(path, f"must be a table, got {_tname(value)}")
        return value

    def keys(self, table: dict, path: str, allowed: set[str], required: set[str] = frozenset()):
        for key in table:
            if key not in allowed:
                opts = ", ".join(sorted(allowed))
                raise self.fail(_join(path, key), f"unknown key (allowed: {opts})")
        for key in sorted(required):
            if key not in table:
                raise self.fail(_join(path, key), "missing required field")

    def number(self, value: Any, path: str, *, positive=False, nonneg=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(path, f"must be a number, got {_tname(value)}")
        try:
            x = float(value)
        except OverflowError:  # a TOML integer beyond any float (10**400)
            raise self.fail(path, f"must be finite, got an integer of {len(str(abs(value)))} digits") from None
        if not math.isfinite(x):
            raise self.fail(path, f"must be finite, got {x}")
        if positive and not x > 0:
            raise self.fail(path, f"must be > 0, got {x:g}")
        if nonneg and x < 0:
            raise self.fail(path, f"must be >= 0, got {x:g}")
        return x

    def vector(self, value: Any, path: str, length: int | None = None) -> tuple[float, ...]:
        if not isinstance(value, list):
            raise self.fail(path, f"must be an array of numbers, got {_tname(value)}")
        if length is not None and len(value) != length:
            raise self.fail(path, f"must have {length} elements, got {len(value)}")
        return tuple(self.number(v, f"{path}[{i}]") for i, v in enumerate(value))

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, f"must be a string, got {_tname(value)}")
        return value

    def interval(self, value: Any, path: str, symmetric_ok: bool) -> tuple[float, float]:
        if symmetric_ok and not isinstance(value, list):
            v = self.number(value, path, positive=True)
            return (-v, v)
        lo, hi = self.vector(value, path, 2)
        if lo > hi:
            raise self.fail(path, f"lower bound {lo:g} exceeds upper bound {hi:g}")
        return (lo, hi)


def read_source(path, source: str, kind: str) -> bytes:
    """The bytes of a spec or URDF file, or one SpecError naming ``source`` (``kind``: "spec", "URDF")."""
    from pathlib import Path

    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise SpecError(source, "", "file not found") from None
    except IsADirectoryError:
        raise SpecError(source, "", f"is a directory, not a {kind} file") from None
    except OSError as exc:
        raise SpecError(source, "", f"cannot read: {exc.strerror}") from None


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _tname(value: Any) -> str:
    return {dict: "table", list: "array", str: "string", bool: "boolean"}.get(
        type(value), type(value).__name__
    )


# ---------------------------------------------------------------- parsing

_TOP = {"schema", "name", "description", "gravity", "joints", "configurations", "design"}
MAX_MASS = 1e9  # kg: larger masses are typos (1e300), and their inertias overflow the dynamics
_JOINT = {"name", "type", "dh", "mdh", "placement", "mass", "com", "inertia", "friction", "limits"}
_DH = {"d", "a", "alpha", "theta"}
_PLACEMENT = {"xyz", "rpy", "axis"}
_INERTIA = {"ixx", "iyy", "izz", "ixy", "ixz", "iyz"}


def spec_from_dict(doc: dict, source: str, sha256: str) -> RobotSpec:
    """Validate a parsed TOML document and return a :class:`RobotSpec`."""
    ctx = _Ctx(source)
    ctx.keys(doc, "", _TOP, {"schema", "name", "gravity", "joints"})
    schema = doc["schema"]
    if isinstance(schema, bool) or not isinstance(schema, int):
        raise ctx.fail("schema", f"must be an integer, got {_tname(schema)}")
    if schema != SCHEMA_VERSION:
        raise ctx.fail("schema", f"unsupported schema version {schema} (this tool reads {SCHEMA_VERSION})")
    name = ctx.string(doc["name"], "name")
    if not name.strip():
        raise ctx.fail("name", "must not be empty")
    description = ctx.string(doc.get("description", ""), "description")
    gravity = ctx.vector(doc["gravity"], "gravity", 3)

    raw_joints = doc["joints"]
    if not isinstance(raw_joints, list):
        raise ctx.fail("joints", f"must be an array of tables ([[joints]]), got {_tname(raw_joints)}")
    if len(raw_joints) == 0:
        raise ctx.fail("joints", "a robot needs at least one joint")
    joints = tuple(_joint(ctx, j, f"joints[{i}]", i) for i, j in enumerate(raw_joints))
    names = [j.name for j in joints]
    for i, nm in enumerate(names):
        if nm in names[:i]:
            raise ctx.fail(f"joints[{i}].name", f"duplicate joint name {nm!r}")
    n = len(joints)

    configs: dict[str, tuple[float, ...]] = {}
    raw_cfg = ctx.table(doc.get("configurations", {}), "configurations")
    for key, value in raw_cfg.items():
        configs[key] = ctx.vector(value, f"configurations.{key}", n)

    design = DesignSpec()
    if "design" in doc:
        raw = ctx.table(doc["design"], "design")
        ctx.keys(raw, "design", {"at", "lambda1", "lambda2"})
        at = raw.get("at")
        if at is not None:
            at = ctx.string(at, "design.at")
            if at not in configs:
                raise ctx.fail("design.at", f"names no configuration (have: {', '.join(configs) or 'none'})")
        lam = {}
        for key in ("lambda1", "lambda2"):
            if key in raw:
                v = ctx.vector(raw[key], f"design.{key}", n)
                for i, x in enumerate(v):
                    if not x > 0:
                        raise ctx.fail(f"design.{key}[{i}]", f"must be > 0, got {x:g}")
                lam[key] = v
        design = DesignSpec(at=at, **lam)

    return RobotSpec(
        name=name,
        gravity=gravity,
        joints=joints,
        configurations=configs,
        design=design,
        source=source,
        sha256=sha256,
        description=description,
    )


def _joint(ctx: _Ctx, raw: Any, path: str, index: int) -> JointSpec:
    raw = ctx.table(raw, path)
    ctx.keys(raw, path, _JOINT, {"type", "mass", "com", "inertia"})
    name = ctx.string(raw.get("name", f"joint{index + 1}"), _join(path, "name"))
    if not name.strip():
        raise ctx.fail(_join(path, "name"), "must not be empty")
    jtype = ctx.string(raw["type"], _join(path, "type"))
    if jtype not in JOINT_TYPES:
        raise ctx.fail(_join(path, "type"), f"unknown joint type {jtype!r} (use one of: {', '.join(JOINT_TYPES)})")
    given = [k for k in KINEMATICS if k in raw]
    if len(given) != 1:
        what = "none" if not given else " and ".join(given)
        raise ctx.fail(path, f"needs exactly one of dh, mdh, placement (got {what})")
    kind = given[0]
    kp = _join(path, kind)
    kraw = ctx.table(raw[kind], kp)
    if kind in ("dh", "mdh"):
        ctx.keys(kraw, kp, _DH)
        kin = Kinematics(kind=kind, **{k: ctx.number(kraw.get(k, 0.0), _join(kp, k)) for k in _DH})
    else:
        ctx.keys(kraw, kp, _PLACEMENT)
        xyz = ctx.vector(kraw.get("xyz", [0.0, 0.0, 0.0]), _join(kp, "xyz"), 3)
        rpy = ctx.vector(kraw.get("rpy", [0.0, 0.0, 0.0]), _join(kp, "rpy"), 3)
        axis = ctx.vector(kraw.get("axis", [0.0, 0.0, 1.0]), _join(kp, "axis"), 3)
        norm = math.sqrt(sum(a * a for a in axis))
        if norm < 1e-9:
            raise ctx.fail(_join(kp, "axis"), "must be a non-zero vector")
        axis = tuple(a / norm for a in axis)
        kin = Kinematics(kind="placement", xyz=xyz, rpy=rpy, axis=axis)

    mass = ctx.number(raw["mass"], _join(path, "mass"), positive=True)
    if mass > MAX_MASS:
        raise ctx.fail(_join(path, "mass"), f"{mass:g} kg is beyond any manipulator (at most {MAX_MASS:g} kg; "
                                            "the dynamics would lose all precision)")
    com = ctx.vector(raw["com"], _join(path, "com"), 3)
    inertia = _inertia(ctx, raw["inertia"], _join(path, "inertia"))

    viscous = coulomb = 0.0
    if "friction" in raw:
        fp = _join(path, "friction")
        fr = ctx.table(raw["friction"], fp)
        ctx.keys(fr, fp, {"viscous", "coulomb"})
        viscous = ctx.number(fr.get("viscous", 0.0), _join(fp, "viscous"), nonneg=True)
        coulomb = ctx.number(fr.get("coulomb", 0.0), _join(fp, "coulomb"), nonneg=True)

    limits = Limits()
    if "limits" in raw:
        lp = _join(path, "limits")
        lr = ctx.table(raw["limits"], lp)
        ctx.keys(lr, lp, {"position", "velocity", "torque"})
        limits = Limits(
            position=ctx.interval(lr["position"], _join(lp, "position"), False) if "position" in lr else None,
            velocity=ctx.interval(lr["velocity"], _join(lp, "velocity"), True) if "velocity" in lr else None,
            torque=ctx.interval(lr["torque"], _join(lp, "torque"), True) if "torque" in lr else None,
        )
    return JointSpec(
        name=name,
        type=jtype,
        kinematics=kin,
        mass=mass,
        com=com,
        inertia=inertia,
        viscous=viscous,
        coulomb=coulomb,
        limits=limits,
    )


def _inertia(ctx: _Ctx, raw: Any, path: str) -> tuple[tuple[float, float, float], ...]:
    """Inertia about the COM: a table {ixx, iyy, izz, ixy, ixz, iyz} or a 3x3 array."""
    if isinstance(raw, dict):
        ctx.keys(raw, path, _INERTIA, {"ixx", "iyy", "izz"})
        v = {k: ctx.number(raw.get(k, 0.0), _join(path, k)) for k in _INERTIA}
        mat = np.array(
            [
                [v["ixx"], v["ixy"], v["ixz"]],
                [v["ixy"], v["iyy"], v["iyz"]],
                [v["ixz"], v["iyz"], v["izz"]],
            ]
        )
    elif isinstance(raw, list):
        if len(raw) != 3:
            raise ctx.fail(path, f"must be a 3x3 array, got {len(raw)} rows")
        mat = np.array([ctx.vector(r, f"{path}[{i}]", 3) for i, r in enumerate(raw)])
        if not np.allclose(mat, mat.T, rtol=1e-12, atol=1e-15):
            raise ctx.fail(path, "inertia tensor is not symmetric")
    else:
        raise ctx.fail(path, f"must be a table {{ixx, iyy, izz, ...}} or a 3x3 array, got {_tname(raw)}")
    eig = np.linalg.eigvalsh(mat)
    scale = max(float(np.max(np.abs(eig))), 1e-300)
    tol = 1e-12 * scale
    if eig[0] < -tol:
        raise ctx.fail(path, f"inertia tensor is not positive semidefinite (eigenvalues {_fmt(eig)})")
    for k in range(3):
        others = eig.sum() - eig[k]
        if eig[k] > others + tol:
            raise ctx.fail(
                path,
                f"principal moments {_fmt(eig)} break the triangle inequality "
                f"({eig[k]:.6g} > {others:.6g}); no rigid body has this inertia",
            )
    return tuple(tuple(float(x) for x in row) for row in mat)


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.6g}" for x in v) + "]"


__all__ = ["JOINT_TYPES", "KINEMATICS", "SCHEMA_VERSION", "DesignSpec", "JointSpec", "Kinematics", "Limits", "RobotSpec",
           "read_source", "spec_from_dict"]
