"""Design files: a small TOML that names a robot (URDF, TOML spec or bundled name) with its chain,
operating point and Lambdas, so that no command needs them repeated as flags (``docs/urdf.md``).

::

    robot = "panda.urdf"        # relative to this file
    base = "panda_link0"        # URDF only; optional
    tip = "panda_hand"

    [configurations]            # optional: named configurations added to the robot's
    ready = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]

    [design]                    # optional: the defaults of --at, --lambda1/--lambda2, --omega
    at = "ready"                # a configuration name or n values
    omega = 10                  # or lambda1 = [...], lambda2 = [...]; one value or n

A TOML file with a top-level ``robot`` key is a design file; a robot spec has
``joints`` instead.  The result is the named robot's :class:`RobotSpec` with
the configurations and ``[design]`` of the file laid over its own, whose
``source`` is the design file and whose ``sha256`` covers both files (so
``check`` sees a change in either).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

from ..errors import SpecError
from .spec import DesignSpec, RobotSpec, _Ctx

KEYS = {"robot", "base", "tip", "description", "configurations", "design"}
DESIGN_KEYS = {"at", "lambda1", "lambda2", "omega"}


def is_design_doc(doc: dict) -> bool:
    """True for a design file's document (a ``robot`` key and no ``joints``)."""
    return isinstance(doc, dict) and "robot" in doc and "joints" not in doc


def spec_from_design_doc(doc: dict, source: str, sha256: str, load_spec, base: str | None = None,
                         tip: str | None = None) -> RobotSpec:
    """The robot a design file names, with the file's configurations and design.

    Parameters
    ----------
    doc : dict
        The parsed design file.
    source : str
        Its path (relative robot paths are relative to its folder).
    sha256 : str
        The sha256 of its bytes.
    load_spec : callable
        ``load_spec(name_or_path, base=, tip=) -> RobotSpec`` for the robot it names (refusing
        another design file).
    base, tip : str, optional
        Override the file's ``base`` and ``tip`` (the command line's ``--base``/``--tip``).

    Raises
    ------
    SpecError
        Naming the design file and the key.
    """
    ctx = _Ctx(source)
    ctx.keys(doc, "", KEYS, {"robot"})
    robot = ctx.string(doc["robot"], "robot")
    base = base if base is not None else (ctx.string(doc["base"], "base") if "base" in doc else None)
    tip = tip if tip is not None else (ctx.string(doc["tip"], "tip") if "tip" in doc else None)
    ctx.string(doc.get("description", ""), "description")
    is_path = "/" in robot or "\\" in robot or robot.lower().endswith((".toml", ".urdf"))
    target = str(Path(source).parent / robot) if is_path and not Path(robot).is_absolute() else robot
    is_urdf = target.lower().endswith(".urdf")
    if (base is not None or tip is not None) and not is_urdf:
        raise SpecError(source, "base" if base is not None else "tip",
                        f"base/tip select a chain of a URDF file; {robot} is not one")
    try:
        inner = load_spec(target, base=base, tip=tip) if is_urdf else load_spec(target)
    except SpecError as exc:
        if exc.source == target and not exc.field and exc.reason == "file not found":
            raise SpecError(source, "robot", f"{robot}: file not found (relative to {Path(source).parent or '.'})") from None
        raise
    n = inner.n
    configs = dict(inner.configurations)
    raw_cfg = ctx.table(doc.get("configurations", {}), "configurations")
    for key, value in raw_cfg.items():
        configs[key] = ctx.vector(value, f"configurations.{key}", n)
    design = inner.design
    if "design" in doc:
        raw = ctx.table(doc["design"], "design")
        ctx.keys(raw, "design", DESIGN_KEYS)
        at = design.at
        if "at" in raw:
            if isinstance(raw["at"], str):
                at = raw["at"]
                if at not in configs:
                    raise ctx.fail("design.at", f"names no configuration (have: {', '.join(configs) or 'none'})")
            else:
                at = ctx.vector(raw["at"], "design.at", n)
        lam1, lam2 = design.lambda1, design.lambda2
        if "omega" in raw:
            if "lambda1" in raw or "lambda2" in raw:
                raise ctx.fail("design.omega", "give either omega or lambda1/lambda2, not both")
            w = _positive(ctx, raw["omega"], "design.omega", n)
            lam1, lam2 = tuple(2.0 * x for x in w), tuple(x * x for x in w)
        elif "lambda1" in raw or "lambda2" in raw:
            if ("lambda1" in raw) != ("lambda2" in raw):
                raise ctx.fail("design", "lambda1 and lambda2 go together")
            lam1 = _positive(ctx, raw["lambda1"], "design.lambda1", n)
            lam2 = _positive(ctx, raw["lambda2"], "design.lambda2", n)
        design = DesignSpec(at=at, lambda1=lam1, lambda2=lam2)
    both = hashlib.sha256(f"design file {sha256}\nrobot {inner.sha256}\n".encode()).hexdigest()
    return dataclasses.replace(inner, configurations=configs, design=design, source=source, sha256=both)


def _positive(ctx: _Ctx, value, path: str, n: int) -> tuple[float, ...]:
    """One positive number (for every joint) or n of them."""
    vals = (ctx.number(value, path),) if not isinstance(value, list) else ctx.vector(value, path)
    if len(vals) == 1:
        vals = vals * n
    if len(vals) != n:
        raise ctx.fail(path, f"needs 1 or {n} values, got {len(vals)}")
    from ..validate import GAIN_LIMITS

    limit = GAIN_LIMITS[path.split(".")[-1]]
    for i, x in enumerate(vals):
        where = f"{path}[{i}]" if isinstance(value, list) else path
        if not x > 0:
            raise ctx.fail(where, f"must be > 0, got {x:g}")
        if x > limit:
            raise ctx.fail(where, f"{x:g} is beyond any manipulator's bandwidth (at most {limit:g})")
    return vals


__all__ = ["DESIGN_KEYS", "KEYS", "is_design_doc", "spec_from_design_doc"]
