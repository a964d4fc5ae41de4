"""Compiled C against the Python reference, on seeded states within the spec's limits.

The reference is the CasADi Function of the same controller or plant
function, evaluated numerically in Python (never the generated code); for the
Taylor-PD laws it is eq. (8) as written (direct), also when the package emits
the factored form, so the check covers the factoring.  Its torques
clamped to the spec's limits when the package saturates, as the C does;
``tests/test_crosscheck.py`` checks that reference against independent
formulas (numpy Taylor-PD, Euler-Lagrange computed torque).

Error measure, per function and sample: ``|c - r|_inf / max(|r|_inf, s)`` with
``s`` the median ``|r|_inf`` of that function over the sample set (so that a
near-zero output is judged against the function's typical size, not against
zero).  Tolerances: ``1e-12`` in double; in float ``FLOAT_RTOL``, see
``docs/c-api.md``: inputs are rounded to float (relative 6e-8), and the
outputs' sensitivity to them (gains up to ~1e3 times angles up to ~3 rad, and
trigonometry of angles up to the limits) with some hundred float operations
gives errors of a few 1e-6 of the typical output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..certify.region import OUT_OF_REGION, CertifiedRegion, face_states, region_status
from ..control.laws import ParamLayout, controller_function, law_form, plant_functions
from ..control.registry import REGISTRY
from ..model.robot import Robot
from .build import CLibrary
from .manifest import design_from_manifest, options_of

MAX_SAMPLES = 1_000_000  # the CLI's bound too (cli.common.NUMBER_LIMITS)
DOUBLE_RTOL = 1e-12
FLOAT_RTOL = 5e-5


def _box(lim, default):
    return (lim[0], lim[1]) if lim is not None else (-default, default)


def sample_states(robot: Robot, count: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Seeded random states within the spec's limits (defaults where a limit is missing)."""
    rng = np.random.default_rng(seed)
    n = robot.n
    pos = np.array([_box(j.limits.position, np.pi if j.type == "revolute" else 0.5) for j in robot.spec.joints])
    vel = np.array([_box(j.limits.velocity, 2.0) for j in robot.spec.joints])
    trq = np.array([_box(j.limits.torque, 50.0) for j in robot.spec.joints])

    def u(b):
        return b[:, 0] + rng.random((count, n)) * (b[:, 1] - b[:, 0])

    q = u(pos)
    return {
        "q": q,
        "dq": u(vel),
        "q_d": np.clip(q + rng.uniform(-0.3, 0.3, (count, n)), pos[:, 0], pos[:, 1]),
        "dq_d": u(vel),
        "ddq_d": rng.uniform(-5, 5, (count, n)),
        "ddq": rng.uniform(-5, 5, (count, n)),
        "tau": u(trq),
    }


def check_states(robot: Robot, man: dict, count: int, seed: int = 0) -> dict[str, np.ndarray]:
    """:func:`sample_states`, and with a certified region the states at its faces
    (:func:`~rfl_codegen.certify.region.face_states`) after them."""
    X = sample_states(robot, count, seed)
    region = man["options"].get("certified_region")
    if region:
        F = face_states(CertifiedRegion.from_recorded(region), man["options"]["precision"], robot.n, seed)
        m = len(F["q"])
        extra = sample_states(robot, m, seed + 1)
        extra.update(F)
        X = {k: np.concatenate([X[k], extra[k]]) for k in X}
    return X


def expected_region(man: dict, name: str, X: dict) -> np.ndarray | None:
    """The OUT_OF_REGION bit the C should return per sample for function ``name`` (None: not tested)."""
    region = man["options"].get("certified_region")
    if not region or region.get("controller") != name:
        return None
    return region_status(CertifiedRegion.from_recorded(region), man["options"]["precision"], X["q"], X["dq"],
                         X["q_d"], X["dq_d"])


def reference_functions(robot: Robot, manifest: dict) -> dict:
    """The Python reference of every function in a package, from the design its manifest records."""
    design = design_from_manifest(robot, manifest)
    opts = options_of(manifest).resolved(design.controllers)
    refs = {}
    for name in opts.controller_names:
        # eq. (8) as written, whichever form the package emits: the check covers the factoring
        refs[name] = controller_function(design, name, runtime_params=opts.runtime_params,
                                         param_form=opts.param_form, law="direct")
    if opts.plant_names:
        plant = plant_functions(robot)
        refs.update({name: plant[name] for name in opts.plant_names})
    params = {c: ParamLayout.for_controller(c, robot.n, law_form(design, c, opts.runtime_params, opts.param_form))
              .pack(design.values(c)) for c in opts.controller_names}
    return {"functions": refs, "params": params, "runtime": opts.runtime_params}


def _per_sample(out: np.ndarray, samples: int) -> np.ndarray:
    """A mapped Function's output [Y_1 | Y_2 | ...] as one column-major flattened Y_k per row
    (the storage order of CasADi and so of the C arrays; the mass matrix is emitted as M')."""
    rows, cols = out.shape[0], out.shape[1] // samples
    return out.reshape(rows, samples, cols).transpose(1, 2, 0).reshape(samples, rows * cols)


@dataclass
class CheckRow:
    function: str
    precision: str
    samples: int
    max_abs: float
    max_rel: float
    tol: float
    bad_status: int

    @property
    def ok(self) -> bool:
        return self.max_rel <= self.tol and self.bad_status == 0


def reference_outputs(robot: Robot, man: dict, X: dict, dtype) -> dict[str, tuple[list, np.ndarray]]:
    """Per function: (input columns as the C sees them, reference outputs), one sample per row."""
    ref = reference_functions(robot, man)
    saturate = bool(man["options"].get("saturate"))
    samples = len(X["q"])
    out = {}
    for name, f in man["functions"].items():
        rf = ref["functions"][name]
        in_names = [nm for nm, _ in f["inputs"]]
        cols = [X[nm] if nm != "p" else np.tile(ref["params"][name], (samples, 1)) for nm in in_names]
        # the reference sees exactly the values the C sees (rounded to float in float builds)
        cols = [c.astype(dtype).astype(np.float64) for c in cols]
        r_out = _per_sample(np.array(rf.map(samples)(*[c.T for c in cols])), samples)
        if saturate and name in REGISTRY:
            # the C clamps tau to the spec's torque limits, written as literals of its precision
            lo, hi = (np.array([j.limits.torque[k] for j in robot.spec.joints]).astype(dtype).astype(np.float64)
                      for k in (0, 1))
            r_out = np.clip(r_out, lo, hi)
        out[name] = (cols, r_out)
    return out


def compare(name: str, prec: str, r_out: np.ndarray, c_out: np.ndarray, status: np.ndarray,
            region: np.ndarray | None = None) -> CheckRow:
    """Error of C outputs against the reference (see the module docstring for the measure); with
    ``region`` (the expected OUT_OF_REGION bit per sample) a status whose bit differs is bad too."""
    err = np.abs(c_out - r_out).max(axis=1)
    mag = np.abs(r_out).max(axis=1)
    scale = max(float(np.median(mag)), 1e-300)
    rel = err / np.maximum(mag, scale)
    tol = DOUBLE_RTOL if prec == "double" else FLOAT_RTOL
    if region is None:
        bad = int(np.sum(~np.isin(status, (0, 1))))
    else:
        bad = int(np.sum(~np.isin(status, (0, 1, 2, 3)) | ((status & OUT_OF_REGION) != region)))
    return CheckRow(name, prec, len(r_out), float(err.max()), float(rel.max()), tol, bad)


def crosscheck_library(lib: CLibrary, robot: Robot, samples: int = 1000, seed: int = 0) -> list[CheckRow]:
    """Compare every function of a compiled package (called through ctypes) with the Python reference.

    The package's files and exported functions are verified first by the CLI
    (:func:`~rfl_codegen.codegen.manifest.verify_package`); call it too before building ``lib``."""
    from ..errors import RflError

    if not (isinstance(samples, int) and 1 <= samples <= MAX_SAMPLES):  # before the sample arrays are allocated
        raise RflError(f"--samples: from 1 to {MAX_SAMPLES}, got {samples}")
    man = lib.manifest
    prec = man["options"]["precision"]
    X = check_states(robot, man, samples, seed)
    count = len(X["q"])
    rows = []
    for name, (cols, r_out) in reference_outputs(robot, man, X, lib.dtype).items():
        c_out = np.empty_like(r_out)
        status = np.empty(count, dtype=int)
        for k in range(count):
            status[k], outs = lib.call(name, *[c[k] for c in cols])
            c_out[k] = outs[0]
        want = expected_region(man, name, X)
        row = compare(name, prec, r_out, c_out, status, want)
        if want is not None:  # a NaN in each input: ERR_INPUT (-1) before the region test, zero torque
            for i, (nm, _) in enumerate(man["functions"][name]["inputs"]):
                if nm == "p":
                    continue
                args = [c[0].copy() for c in cols]
                args[i][0] = np.nan
                st, outs = lib.call(name, *args)
                row.bad_status += int(st != -1 or np.any(outs[0] != 0))
        rows.append(row)
    return rows


__all__ = ["CheckRow", "check_states", "crosscheck_library", "expected_region", "reference_functions",
           "sample_states"]
