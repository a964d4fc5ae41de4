"""Seeded random serial chains, for tests and scaling benchmarks."""

from __future__ import annotations

import numpy as np

from .spec import RobotSpec, spec_from_dict


def random_inertia(rng: np.random.Generator) -> dict:
    """A physical inertia tensor: principal moments from a random box, randomly rotated."""
    m = 1.0
    dims = rng.uniform(0.05, 0.4, 3)
    a, b, c = dims
    moments = m / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    Qm, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    I = Qm @ np.diag(moments) @ Qm.T
    return {"ixx": I[0, 0], "iyy": I[1, 1], "izz": I[2, 2], "ixy": I[0, 1], "ixz": I[0, 2], "iyz": I[1, 2]}


def random_spec(n: int, seed: int = 0, kinds=("dh", "mdh", "placement"), prismatic: bool = True,
                friction: bool = True, name: str | None = None) -> RobotSpec:
    """A random n-joint chain mixing revolute/prismatic joints and DH, modified DH and placements.

    DH twists are drawn from {0, +-pi/2} half the time, as in real arms.
    """
    rng = np.random.default_rng(seed)
    joints = []
    for i in range(n):
        kind = kinds[int(rng.integers(len(kinds)))]
        jtype = "prismatic" if prismatic and rng.random() < 0.3 else "revolute"
        if kind in ("dh", "mdh"):
            alpha = float(rng.choice([0.0, np.pi / 2, -np.pi / 2])) if rng.random() < 0.5 else float(rng.uniform(-3, 3))
            kin = {"d": float(rng.uniform(-0.3, 0.3)), "a": float(rng.uniform(-0.3, 0.3)), "alpha": alpha,
                   "theta": float(rng.uniform(-1, 1))}
        else:
            axis = rng.normal(size=3)
            kin = {"xyz": rng.uniform(-0.3, 0.3, 3).tolist(), "rpy": rng.uniform(-3, 3, 3).tolist(),
                   "axis": (axis / np.linalg.norm(axis)).tolist()}
        joint = {
            "name": f"j{i + 1}",
            "type": jtype,
            kind: kin,
            "mass": float(rng.uniform(0.5, 5.0)),
            "com": rng.uniform(-0.2, 0.2, 3).tolist(),
            "inertia": {k: float(v) for k, v in random_inertia(rng).items()},
        }
        if friction:
            joint["friction"] = {"viscous": float(rng.uniform(0, 0.5))}
        joints.append(joint)
    g = rng.normal(size=3)
    doc = {"schema": 1, "name": name or f"random{n}_s{seed}", "gravity": (9.81 * g / np.linalg.norm(g)).tolist(),
           "joints": joints, "configurations": {"zero": [0.0] * n}}
    return spec_from_dict(doc, f"<random n={n} seed={seed}>", f"random-{n}-{seed}")


__all__ = ["random_inertia", "random_spec"]
