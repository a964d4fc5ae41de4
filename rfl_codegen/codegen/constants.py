"""The API header's constants: joint names, joint limits and the design's default gains as macros.

Every macro is a brace initialiser (``static const char *const names[] = RFL_EXO4_JOINT_NAMES;``,
``rfl_exo4_real kp[RFL_EXO4_N * RFL_EXO4_N] = RFL_EXO4_TAYLOR_PD_KP;``); names are C string
literals (:func:`~.cformat.c_string`), numbers C literals of the package's real type
(:func:`~.cformat.c_literal`), comments through :func:`~.cformat.c_comment`: nothing from a spec is
pasted unescaped.
"""

from __future__ import annotations

import numpy as np

from ..control.registry import REGISTRY
from ..errors import GenerationError
from .cformat import c_comment, c_literal, c_string

LIMITS = (("position", "Q", "rad or m"), ("velocity", "DQ", "rad/s or m/s"), ("torque", "TAU", "N m or N"))


def _macro(name: str, values: list[str], comment: str) -> dict:
    return {"name": name, "value": "{ " + ", ".join(values) + " }", "comment": c_comment(comment)}


def _note(comment: str) -> dict:
    return {"name": None, "value": None, "comment": c_comment(comment)}


def constant_macros(design, controllers, macro: str, real: str) -> list[dict]:
    """The constants of the header of ``design``'s package: ``[{"name", "value", "comment"}]``
    (``name`` None: a comment only, e.g. why a limit macro is absent).

    Parameters
    ----------
    design : Design
    controllers : sequence of str
        The package's controllers (their gains: Kp, Kd for Taylor-PD laws, Lambda1, Lambda2 for
        computed torque, row-major n x n).
    macro : str
        The macro prefix (the C prefix upper-cased).
    real : str
        ``"double"`` or ``"float"``.
    """
    robot = design.robot
    joints = robot.spec.joints
    out = [_macro(f"{macro}_JOINT_NAMES", [c_string(nm) for nm in robot.joint_names],
                  "joint names, base to tip, exactly as in the spec (UTF-8)")]
    for key, short, unit in LIMITS:
        lims = [getattr(j.limits, key) for j in joints]
        missing = [j.name for j, lim in zip(joints, lims) if lim is None]
        if missing:
            out.append(_note(f"no {macro}_{short}_MIN/_MAX: the spec gives no {key} limit for "
                             f"{', '.join(missing)}"))
            continue
        try:
            lo = [c_literal(lim[0], real) for lim in lims]
            hi = [c_literal(lim[1], real) for lim in lims]
        except GenerationError:  # a limit beyond a C float: left out, not rounded to something else
            out.append(_note(f"no {macro}_{short}_MIN/_MAX: a {key} limit does not fit a C {real}"))
            continue
        out.append(_macro(f"{macro}_{short}_MIN", lo, f"{key} lower limits, {unit}"))
        out.append(_macro(f"{macro}_{short}_MAX", hi, f"{key} upper limits, {unit}"))
    for ctrl in controllers:
        if REGISTRY[ctrl].taylor:
            g = design.gains[ctrl]
            mats = (("KP", g.Kp, "Kp"), ("KD", g.Kd, "Kd"))
            what = f"the design's gains of {ctrl} (model {g.lin.model})"
        else:
            mats = (("LAMBDA1", design.lambda1, "Lambda1"), ("LAMBDA2", design.lambda2, "Lambda2"))
            what = f"the desired closed loop of {ctrl}"
        for suffix, M, label in mats:
            vals = [c_literal(x, real) for x in np.asarray(M, dtype=float).ravel()]
            out.append(_macro(f"{macro}_{ctrl.upper()}_{suffix}", vals, f"{label}, {what}, row-major n x n"))
    return out


__all__ = ["constant_macros"]
