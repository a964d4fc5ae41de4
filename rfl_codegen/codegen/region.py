"""``generate --certified-region``: the certified box of ``rfl-codegen analyze --json`` in the firmware.

The analysis certifies the loop of one controller while the state stays in a box around the
reference (``region``: q and dq within [lo, hi]) and the tracking error in a tube
(``|q_d - q| <= tracking_bound``, ``|dq_d - dq| <= velocity_bound``, per joint).  The package
writes that box into its header as macros and the controller's entry point sets the status bit
``OUT_OF_REGION`` when the measured state (q, dq) leaves the box or the error (q_d - q,
dq_d - dq, computed in the package's precision) leaves the tube.  tau is computed all the same:
the status is information for the caller.

The bounds are written in the package's precision rounded inward (a lower bound up, an upper
bound and a tube radius down, to the next representable value), so a state the C calls inside
is inside the certified box.  :func:`region_status` is the Python reference of the C test,
value for value (the cross-check compares them exactly).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from ..errors import GenerationError

OUT_OF_REGION = 2  # the status bit; SATURATED is 1 (templates/c/api.h.jinja2)
_KEYS = ("q_lo", "q_hi", "dq_lo", "dq_hi", "tube_e", "tube_de")


def read_certified_region(path: str | Path, source: str | None = None) -> dict:
    """The region record of the analyze JSON at ``path``: ``{"controller", "robot", "n", "q_lo",
    "q_hi", "dq_lo", "dq_hi", "tube_e", "tube_de", "sha256", "file", "gains"}`` (``file``: ``source``,
    the path as the manifest should name it, else the file name; ``path``: as given, for messages;
    ``gains``: Kp, Kd of the file, if any, to compare with the design; neither is recorded).

    Raises
    ------
    GenerationError
        One line: unreadable, not JSON, not an analyze output, not certified, or not finite.
    """
    opt = "--certified-region"
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise GenerationError(f"{opt}: cannot read {path} ({exc.strerror})") from None
    try:
        doc = json.loads(data)
    except ValueError as exc:
        raise GenerationError(f"{opt}: {path} is not JSON ({exc})") from None
    if not isinstance(doc, dict) or "verdict" not in doc or not isinstance(doc.get("region"), dict):
        raise GenerationError(f"{opt}: {path} is not the output of rfl-codegen analyze --json (no verdict and region)")
    if doc["verdict"] != "certified":
        raise GenerationError(f"{opt}: {path} is not certified (verdict {doc['verdict']!r}): "
                              "there is no certified region to write")
    track = doc.get("tracking") if isinstance(doc.get("tracking"), dict) else {}
    robot, ctrl = doc.get("robot", track.get("robot")), doc.get("controller", track.get("controller"))
    if not isinstance(robot, str) or not isinstance(ctrl, str):
        raise GenerationError(f"{opt}: {path} names no robot and controller (tracking.robot, tracking.controller)")
    reg = doc["region"]
    try:
        rec = {"q_lo": reg["q"]["lo"], "q_hi": reg["q"]["hi"], "dq_lo": reg["dq"]["lo"], "dq_hi": reg["dq"]["hi"],
               "tube_e": doc["tracking_bound"], "tube_de": doc["velocity_bound"]}
        rec = {k: [float(x) for x in v] for k, v in rec.items()}
    except (KeyError, TypeError, ValueError):
        raise GenerationError(f"{opt}: {path}: region.q, region.dq (lo, hi), tracking_bound and velocity_bound "
                              "must be lists of numbers") from None
    sizes = {len(v) for v in rec.values()}
    if len(sizes) != 1:
        raise GenerationError(f"{opt}: {path}: the region's lists have different lengths {sorted(sizes)}")
    if not all(math.isfinite(x) for v in rec.values() for x in v):
        raise GenerationError(f"{opt}: {path}: the region has a non-finite bound")
    n = sizes.pop()
    if any(a > b for a, b in zip(rec["q_lo"], rec["q_hi"])) or any(
            a > b for a, b in zip(rec["dq_lo"], rec["dq_hi"])) or min(rec["tube_e"] + rec["tube_de"]) < 0:
        raise GenerationError(f"{opt}: {path}: a region's lower bound is above its upper bound, or a tube is negative")
    gains = doc.get("gains") if isinstance(doc.get("gains"), dict) else {}
    return {"controller": ctrl, "robot": robot, "n": n, **rec, "sha256": hashlib.sha256(data).hexdigest(),
            "file": source or Path(path).name, "path": str(path),
            "gains": {k: gains[k] for k in ("Kp", "Kd") if k in gains}}


def check_region(region: dict, robot, controllers, design=None) -> None:
    """GenerationError (one line) if ``region`` is not for ``robot`` (name, joint count), for a controller
    among ``controllers`` (the package's), or (with ``design`` and gains in the file) for its gains."""
    opt = "--certified-region"
    src = region.get("path", region.get("file", "the file"))
    if region["robot"] != robot.name:
        raise GenerationError(f"{opt}: {src} certifies robot {region['robot']!r}, not {robot.name!r}")
    if region["n"] != robot.n:
        raise GenerationError(f"{opt}: {src} has {region['n']} joints; {robot.name} has {robot.n}")
    if region["controller"] not in controllers:
        raise GenerationError(f"{opt}: {src} certifies controller {region['controller']!r}, which the package does "
                              f"not emit (it has: {', '.join(controllers) or 'none'})")
    g = region.get("gains") or {}
    if design is not None and g and region["controller"] in design.gains:
        mine = design.gains[region["controller"]]
        for k, v in (("Kp", mine.Kp), ("Kd", mine.Kd)):
            if k in g and not np.allclose(np.asarray(g[k], float), v, rtol=1e-9, atol=1e-12):
                raise GenerationError(f"{opt}: {src} certifies other gains ({k} differs): run analyze with the "
                                      "design options of generate (--at, --lambda1/--lambda2 or --omega)")


def recorded(region: dict) -> dict:
    """What the manifest records of a region (the gains are only checked, not kept)."""
    return {k: region[k] for k in ("controller", "robot", "n", *_KEYS, "sha256", "file")}


def bounds(region: dict, precision: str) -> dict[str, np.ndarray]:
    """The bounds as the C holds them: values of ``precision`` rounded inward (see the module docstring)."""
    dt = np.float64 if precision == "double" else np.float32
    out = {}
    for k in _KEYS:
        x = np.asarray(region[k], dtype=np.float64)
        with np.errstate(over="ignore"):
            r = x.astype(dt)
        if k.endswith("_lo"):
            r = np.where(r.astype(np.float64) < x, np.nextafter(r, dt(np.inf)), r)
        else:
            r = np.where(r.astype(np.float64) > x, np.nextafter(r, dt(-np.inf)), r)
        out[k] = r.astype(dt)
    return out


def region_status(region: dict, precision: str, q, dq, q_d, dq_d) -> np.ndarray:
    """The Python reference of the C's region test: OUT_OF_REGION (2) per sample (rows) where the state
    leaves the box or the error the tube, else 0; computed in ``precision`` as the C computes it.
    A NaN anywhere counts as outside (the C returns ERR_INPUT before it tests the region)."""
    dt = np.float64 if precision == "double" else np.float32
    b = bounds(region, precision)
    q, dq, q_d, dq_d = (np.atleast_2d(np.asarray(a, dtype=np.float64)).astype(dt) for a in (q, dq, q_d, dq_d))
    e, de = q_d - q, dq_d - dq
    inside = ((q >= b["q_lo"]) & (q <= b["q_hi"]) & (dq >= b["dq_lo"]) & (dq <= b["dq_hi"])
              & (e <= b["tube_e"]) & (e >= -b["tube_e"]) & (de <= b["tube_de"]) & (de >= -b["tube_de"]))
    return np.where(inside.all(axis=1), 0, OUT_OF_REGION)


def face_states(region: dict, precision: str, robot_n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """States at every face of the box and the tube, one ulp (of ``precision``) inside, on and outside,
    plus states drawn inside; q, dq, q_d, dq_d as the C sees them (rows), ddq_d random."""
    dt = np.float64 if precision == "double" else np.float32
    b = bounds(region, precision)
    rng = np.random.default_rng(seed)
    n = robot_n
    mid_q = ((b["q_lo"].astype(np.float64) + b["q_hi"]) / 2).astype(dt)
    mid_dq = ((b["dq_lo"].astype(np.float64) + b["dq_hi"]) / 2).astype(dt)
    rows = []

    def base():
        return {"q": mid_q.copy(), "dq": mid_dq.copy(), "q_d": mid_q.copy(), "dq_d": mid_dq.copy()}

    def around(x):
        up, dn = np.nextafter(x, dt(np.inf)), np.nextafter(x, dt(-np.inf))
        return [dn, x, up, np.nextafter(up, dt(np.inf)), np.nextafter(dn, dt(-np.inf))]

    for i in range(n):
        for key, lo, hi in (("q", "q_lo", "q_hi"), ("dq", "dq_lo", "dq_hi")):
            for edge in (b[lo][i], b[hi][i]):
                for v in around(edge):
                    s = base()
                    s[key][i] = v
                    s[f"{key}_d"][i] = v  # error zero: only the box face is tested
                    rows.append(s)
        for key, tube in (("q", "tube_e"), ("dq", "tube_de")):
            centre = base()[key][i]
            for sign in (1, -1):
                for v in around(dt(centre + dt(sign) * b[tube][i])):
                    s = base()
                    s[f"{key}_d"][i] = v
                    rows.append(s)
    for _ in range(4 * n + 8):  # inside the box, within the tube
        s = base()
        s["q"] = (b["q_lo"] + rng.random(n) * (b["q_hi"] - b["q_lo"])).astype(dt)
        s["dq"] = (b["dq_lo"] + rng.random(n) * (b["dq_hi"] - b["dq_lo"])).astype(dt)
        s["q_d"] = (s["q"] + rng.uniform(-1, 1, n) * b["tube_e"]).astype(dt)
        s["dq_d"] = (s["dq"] + rng.uniform(-1, 1, n) * b["tube_de"]).astype(dt)
        rows.append(s)
    out = {k: np.array([r[k] for r in rows], dtype=np.float64) for k in ("q", "dq", "q_d", "dq_d")}
    out["ddq_d"] = rng.uniform(-5, 5, (len(rows), n))
    return out


__all__ = ["OUT_OF_REGION", "bounds", "check_region", "face_states", "read_certified_region", "recorded",
           "region_status"]
