"""The certified region: one typed record from ``analyze`` to the firmware (``generate --certified-region``).

:class:`CertifiedRegion` is what a certificate proves, named completely: the robot (and its source's
sha256), the controller and its design (gains for Taylor-PD, Lambdas for computed torque, the operating
point), the box the state stays in, the tube the error stays in, the start set and plant box it holds for,
and the argument that proved it.  ``analyze --json`` writes it (``certified_region``), ``generate
--certified-region`` reads it back (:func:`read_certified_region`) and :meth:`CertifiedRegion.check_design`
refuses a region of another design; from Python, ``GenOptions(certified_region=cert.certified_region())``.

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
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import GenerationError, RflError

OUT_OF_REGION = 2  # the status bit; SATURATED is 1 (templates/c/api.h.jinja2)
_KEYS = ("q_lo", "q_hi", "dq_lo", "dq_hi", "tube_e", "tube_de")
SCHEMA = "rfl-certified-region/1"
_MAX_BYTES = 4 << 20  # a region file (or the analyze JSON holding it) larger than this is refused unread


def _err(where: str, msg: str) -> GenerationError:
    return GenerationError(f"{where}: {msg}")


def _vector(doc: dict, key: str, n: int | None, where: str) -> tuple[float, ...]:
    v = doc.get(key)
    if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise _err(where, f"{key} must be a list of numbers")
    if n is not None and len(v) != n:
        raise _err(where, f"{key} has {len(v)} values, not {n}")
    if not all(math.isfinite(float(x)) for x in v):
        raise _err(where, f"{key} has a non-finite value")
    return tuple(float(x) for x in v)


def _matrix(doc: dict, key: str, n: int, where: str) -> tuple[tuple[float, ...], ...] | None:
    v = doc.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != n:
        raise _err(where, f"design.{key} must be a {n} x {n} matrix of numbers")
    return tuple(_vector({"row": r}, "row", n, f"{where}: design.{key}") for r in v)


@dataclass(frozen=True)
class CertifiedRegion:
    """The certified box and tube of one controller's design (module docstring).

    ``q_lo .. q_hi``, ``dq_lo .. dq_hi``: the box the state stays in; ``tube_e``, ``tube_de``: |q_d - q|,
    |dq_d - dq| per joint.  ``design`` holds ``operating_point`` (q_l, dq_l, ddq_l) and ``Kp``, ``Kd``
    (Taylor-PD) and/or ``lambda1``, ``lambda2``.  ``file``/``sha256``: where it was read from, for the
    manifest (not part of the record).
    """

    robot: str
    robot_sha256: str
    controller: str
    n: int
    q_lo: tuple[float, ...]
    q_hi: tuple[float, ...]
    dq_lo: tuple[float, ...]
    dq_hi: tuple[float, ...]
    tube_e: tuple[float, ...]
    tube_de: tuple[float, ...]
    design: dict
    starts: dict = field(default_factory=dict)
    uncertainty: dict = field(default_factory=dict)
    method: str = ""
    reference: str = ""
    file: str | None = None
    sha256: str | None = None

    # ---------------------------------------------------------------- construction

    @classmethod
    def from_certificate(cls, tc) -> CertifiedRegion:
        """The region of a certified :class:`~rfl_codegen.certify.result.TrackingCertificate`."""
        if not tc.certified:
            raise ValueError(f"the certificate is not certified (verdict {tc.verdict}): it has no region")
        ident = dict(tc.design_identity)
        reg = tc.region
        return cls.from_json({
            "schema": SCHEMA, "robot": ident["robot"], "robot_sha256": ident["robot_sha256"],
            "controller": ident["controller"], "n": ident["n"],
            "q_lo": reg["q"]["lo"], "q_hi": reg["q"]["hi"], "dq_lo": reg["dq"]["lo"], "dq_hi": reg["dq"]["hi"],
            "tube_e": [float(x) for x in tc.tracking_bound], "tube_de": [float(x) for x in tc.velocity_bound],
            "design": {k: ident[k] for k in ("operating_point", "Kp", "Kd", "lambda1", "lambda2") if k in ident},
            "starts": tc.starts.as_dict(), "uncertainty": tc.uncertainty.as_dict(), "method": tc.method,
            "reference": tc.reference,
        }, "the certificate")

    @classmethod
    def from_json(cls, doc, where: str = "the certified region") -> CertifiedRegion:
        """Validate and read a region record (every field: type, size, finiteness, order)."""
        if not isinstance(doc, dict):
            raise _err(where, "a certified region must be a JSON object")
        if doc.get("schema") != SCHEMA:
            raise _err(where, f"schema must be {SCHEMA!r} (got {doc.get('schema')!r})")
        for key in ("robot", "robot_sha256", "controller"):
            if not isinstance(doc.get(key), str) or not doc[key] or len(doc[key]) > 256:
                raise _err(where, f"{key} must be a non-empty string")
        n = doc.get("n")
        if not isinstance(n, int) or isinstance(n, bool) or not 1 <= n <= 64:
            raise _err(where, "n must be an integer joint count (1..64)")
        vec = {k: _vector(doc, k, n, where) for k in _KEYS}
        if any(a > b for a, b in zip(vec["q_lo"], vec["q_hi"])) or any(a > b for a, b in zip(vec["dq_lo"], vec["dq_hi"])):
            raise _err(where, "a region's lower bound is above its upper bound")
        if min(vec["tube_e"] + vec["tube_de"]) < 0:
            raise _err(where, "a tube is negative")
        des = doc.get("design")
        if not isinstance(des, dict) or not isinstance(des.get("operating_point"), dict):
            raise _err(where, "design must name the operating point (design.operating_point.q_l, dq_l, ddq_l)")
        op = {k: list(_vector(des["operating_point"], k, n, f"{where}: design.operating_point"))
              for k in ("q_l", "dq_l", "ddq_l")}
        mats = {k: _matrix(des, k, n, where) for k in ("Kp", "Kd", "lambda1", "lambda2")}
        if (mats["Kp"] is None) != (mats["Kd"] is None) or (mats["lambda1"] is None) != (mats["lambda2"] is None):
            raise _err(where, "design must give Kp with Kd and lambda1 with lambda2")
        if mats["Kp"] is None and mats["lambda1"] is None:
            raise _err(where, "design must give the gains (Kp, Kd) or the Lambdas (lambda1, lambda2)")
        design = {"operating_point": op, **{k: [list(r) for r in v] for k, v in mats.items() if v is not None}}
        extra = {}
        for key, typ in (("starts", dict), ("uncertainty", dict), ("method", str), ("reference", str)):
            if key in doc:
                if not isinstance(doc[key], typ):
                    raise _err(where, f"{key} must be a {'JSON object' if typ is dict else 'string'}")
                extra[key] = doc[key]
        return cls(robot=doc["robot"], robot_sha256=doc["robot_sha256"], controller=doc["controller"], n=n,
                   design=design, **vec, **extra)

    def to_json(self) -> dict:
        """The record as JSON values (what ``analyze --json`` writes under ``certified_region``)."""
        return {"schema": SCHEMA, "robot": self.robot, "robot_sha256": self.robot_sha256,
                "controller": self.controller, "n": self.n, **{k: list(getattr(self, k)) for k in _KEYS},
                "design": self.design, "starts": self.starts, "uncertainty": self.uncertainty,
                "method": self.method, "reference": self.reference}

    def recorded(self) -> dict:
        """What a package's manifest records: the record and where it was read from."""
        return {**self.to_json(), "file": self.file, "sha256": self.sha256}

    @classmethod
    def from_recorded(cls, d: dict) -> CertifiedRegion:
        """The inverse of :meth:`recorded` (a manifest's ``options.certified_region``)."""
        r = cls.from_json({k: v for k, v in d.items() if k not in ("file", "sha256")}, "manifest options.certified_region")
        return replace(r, file=d.get("file"), sha256=d.get("sha256"))

    # ---------------------------------------------------------------- checks

    def check_design(self, design, controllers) -> None:
        """GenerationError (one line) unless this region is for ``design`` exactly: robot (name, joint count,
        source sha256), a controller among ``controllers``, its gains (Taylor-PD) or Lambdas (computed torque)
        and operating point; and unless its box lies inside the robot's joint limits."""
        opt = "--certified-region"
        src = self.file or "the certified region"
        robot = design.robot
        if self.robot != robot.name:
            raise _err(opt, f"{src} certifies robot {self.robot!r}, not {robot.name!r}")
        if self.n != robot.n:
            raise _err(opt, f"{src} has {self.n} joints; {robot.name} has {robot.n}")
        if self.robot_sha256 != robot.spec.sha256:
            raise _err(opt, f"{src} was certified on another version of the robot's spec (sha256 "
                            f"{self.robot_sha256[:12]}, the spec now {robot.spec.sha256[:12]}): run analyze again")
        if self.controller not in controllers:
            raise _err(opt, f"{src} certifies controller {self.controller!r}, which the package does not emit (it "
                            f"has: {', '.join(controllers) or 'none'})")
        hint = "run analyze with the design options of generate (--at, --lambda1/--lambda2 or --omega)"
        p = design.lin.point
        for k, v in (("q_l", p.q_l), ("dq_l", p.dq_l), ("ddq_l", p.ddq_l)):
            if not np.allclose(self.design["operating_point"][k], v, rtol=1e-12, atol=1e-12):
                raise _err(opt, f"{src} certifies another operating point ({k} differs): {hint}")
        g = design.gains.get(self.controller)
        want = [("Kp", g.Kp), ("Kd", g.Kd)] if g is not None else []
        if g is None or "Kp" not in self.design:
            if design.lambda1 is None:
                raise _err(opt, f"{src}: the design has no Lambdas to compare with the region's")
            want = [("lambda1", design.lambda1), ("lambda2", design.lambda2)]
        for k, v in want:
            if k not in self.design:
                raise _err(opt, f"{src} does not give {k}: it cannot be matched with the design")
            if not np.allclose(np.asarray(self.design[k], float), v, rtol=1e-9, atol=1e-12):
                raise _err(opt, f"{src} certifies other gains ({k} differs): {hint}")
        self._check_reference(design, src)
        for j, js in enumerate(robot.spec.joints):
            lim = js.limits
            if lim.position is not None and (self.q_lo[j] < lim.position[0] or self.q_hi[j] > lim.position[1]):
                raise _err(opt, f"{src}: joint {robot.joint_names[j]}'s box [{self.q_lo[j]:.6g}, {self.q_hi[j]:.6g}] "
                                f"leaves its position limits [{lim.position[0]:g}, {lim.position[1]:g}]")
            if lim.velocity is not None and (self.dq_lo[j] < lim.velocity[0] or self.dq_hi[j] > lim.velocity[1]):
                raise _err(opt, f"{src}: joint {robot.joint_names[j]}'s box dq in [{self.dq_lo[j]:.6g}, "
                                f"{self.dq_hi[j]:.6g}] leaves its velocity limits")


    def _check_reference(self, design, src: str) -> None:
        """The box must contain the range of a closed-form reference it names (the tube is around it)."""
        from ..sim.references import symbolic_reference

        if not self.reference:
            return
        try:
            sym = symbolic_reference(self.reference, design.robot.n, design.robot.name, q_l=design.lin.point.q_l)
        except RflError:
            sym = None
        if sym is None:  # (a certified region always names a closed form: a sampled reference is never certified)
            raise _err("--certified-region", f"{src}: its reference {self.reference!r} is no closed-form reference of "
                                             f"{design.robot.name}: the box cannot be checked against it")
        from .closed_loop import ReferenceEnclosure

        lo, hi = ReferenceEnclosure(self.reference, design, 1.0).slabs(
            np.linspace(0.0, sym.period, 2001) if sym.period else None)
        n = self.n
        rq_lo, rq_hi = lo[:n].min(axis=1), hi[:n].max(axis=1)
        rv_lo, rv_hi = lo[n:2 * n].min(axis=1), hi[n:2 * n].max(axis=1)
        bad = np.flatnonzero((np.asarray(self.q_lo) > rq_lo) | (np.asarray(self.q_hi) < rq_hi)
                             | (np.asarray(self.dq_lo) > rv_lo) | (np.asarray(self.dq_hi) < rv_hi))
        if bad.size:
            j = int(bad[0])
            raise _err("--certified-region", f"{src}: the box of joint {design.robot.joint_names[j]} does not contain "
                                             f"the range of its reference {self.reference!r}")


def read_certified_region(path: str | Path, source: str | None = None) -> CertifiedRegion:
    """The region in the ``analyze --json`` output (or bare region record) at ``path``; ``source``: the path as
    the manifest should name it (default: the file name).

    Raises
    ------
    GenerationError
        One line: unreadable, too large, not UTF-8 JSON, not certified (with the certificate's first reason),
        or a record that fails :meth:`CertifiedRegion.from_json`.
    """
    opt = "--certified-region"
    try:
        with open(path, "rb") as fh:
            data = fh.read(_MAX_BYTES + 1)
    except OSError as exc:
        raise GenerationError(f"{opt}: cannot read {path} ({exc.strerror})") from None
    if len(data) > _MAX_BYTES:
        raise GenerationError(f"{opt}: {path} is larger than {_MAX_BYTES >> 20} MiB: not a region file")
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise GenerationError(f"{opt}: {path} is not UTF-8 text") from None
    except RecursionError:
        raise GenerationError(f"{opt}: {path} is nested too deeply to be a region file") from None
    except ValueError as exc:
        raise GenerationError(f"{opt}: {path} is not JSON ({exc})") from None
    if isinstance(doc, dict) and doc.get("schema") == SCHEMA:
        rec = doc
    elif isinstance(doc, dict) and "verdict" in doc:
        if doc["verdict"] != "certified":
            why = doc.get("reasons") if isinstance(doc.get("reasons"), list) else []
            first = f": {why[0]}" if why and isinstance(why[0], str) else ""
            raise GenerationError(f"{opt}: {path}: the certificate did not certify (verdict {doc['verdict']!r}"
                                  f"){first[:300]}; there is no certified region to write")
        rec = doc.get("certified_region")
        if rec is None:
            raise GenerationError(f"{opt}: {path} has a verdict but no certified_region (an analyze output of an "
                                  "older version: run analyze --json again)")
    else:
        raise GenerationError(f"{opt}: {path} is neither the output of rfl-codegen analyze --json nor a region "
                              f"record ({SCHEMA})")
    region = CertifiedRegion.from_json(rec, f"{opt}: {path}")
    return replace(region, file=source or Path(path).name, sha256=hashlib.sha256(data).hexdigest())


def bounds(region: dict, precision: str) -> dict[str, np.ndarray]:
    """The bounds as the C holds them: values of ``precision`` rounded inward (see the module docstring)."""
    dt = np.float64 if precision == "double" else np.float32
    out = {}
    for k in _KEYS:
        x = np.asarray(getattr(region, k), dtype=np.float64)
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


def _ordered(x, dt):
    """The float ``x`` of type ``dt`` as an integer ordered like the floats (-0 and +0 both 0)."""
    it = np.int64 if dt is np.float64 else np.int32
    i = int(np.array(x, dtype=dt).view(it))
    return i if i >= 0 else -(i & int(np.iinfo(it).max))


def _unordered(k: int, dt):
    it = np.int64 if dt is np.float64 else np.int32
    i = k if k >= 0 else (-k) | int(np.iinfo(it).min)
    return np.array(i, dtype=it).view(dt)[()]


def _tube_face(centre, t, sign: int, dt) -> list:
    """Five values of q_d about the tube's face on the ``sign`` side as the C sees it (e = q_d - centre computed in
    ``dt``, inside where sign e <= t): the last two inside and the first two outside, adjacent floats, and one more
    inside.  Found by bisection over the floats between centre (inside) and a value outside, so it holds where
    q_d - centre rounds coarsely (centre + sign t far below centre in magnitude), where stepping from the nearest
    float to centre + sign t may find no value outside at all."""
    s = dt(sign)

    def inside(v):
        with np.errstate(over="ignore", invalid="ignore"):
            return bool(s * dt(dt(v) - centre) <= t)

    far = dt(centre + s * dt(2) * (t + dt(1)))
    if inside(far) or not np.isfinite(far):
        far = dt(s * np.finfo(dt).max)
    last, out = _ordered(centre, dt), _ordered(far, dt)  # inside (e = 0); outside, unless the tube passes the largest
    if inside(_unordered(out, dt)):
        last = out
    while abs(out - last) > 1:  # e is monotone in q_d: keep an inside end and an outside end
        m = (last + out) // 2
        if inside(_unordered(m, dt)):
            last = m
        else:
            out = m
    step = 1 if sign > 0 else -1
    return [_unordered(last + k * step, dt) for k in (-2, -1, 0, 1, 2)]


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
                for v in _tube_face(centre, b[tube][i], sign, dt):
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


__all__ = ["OUT_OF_REGION", "SCHEMA", "CertifiedRegion", "bounds", "face_states", "read_certified_region",
           "region_status"]
