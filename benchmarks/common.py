"""Shared set-up of the benchmarks: the robots of the scaling study."""

from __future__ import annotations

import numpy as np

from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot, load_robot


def scaling_robots(max_n: int = 12):
    """(label, robot, design kwargs): seeded random revolute DH chains n = 1..max_n (each a prefix
    of the next, twists of +-90 deg half the time, as in real arms), then the bundled robots."""
    out = []
    for n in range(1, max_n + 1):
        spec = random_spec(n, seed=0, kinds=("dh",), prismatic=False, name=f"chain{n}")
        out.append((f"chain{n}", Robot(spec), {"at": [0.3] * n, "omega": [10.0] * n}))
    for name in ("pendulum1", "exo4", "puma560"):
        out.append((name, load_robot(name), {}))
    return out


def fit_exponent(ns, ys, n_min: int = 3) -> float:
    """p in ys ~ ns^p, least squares on log-log over ns >= n_min."""
    ns, ys = np.asarray(ns, float), np.asarray(ys, float)
    keep = ns >= n_min
    return float(np.polyfit(np.log(ns[keep]), np.log(ys[keep]), 1)[0])
