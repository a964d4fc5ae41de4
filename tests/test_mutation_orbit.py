"""The orbit family's settle check (certify/orbit.py ``compute_orbit``; benchmarks/mutation.py, edit
``family-settle-x-only``): under a parameter box the knots stop at t_b + period, and the Taylor coefficients of the
orbit in the parameters (d e / d p) are wrapped there as periodic from t_b.  A t_b where the nominal orbit has
settled but the family has not leaves the family's transient in e_s's wrap (and in d).  Checked against finite
differences of orbits of the perturbed plants integrated by DOP853 (tests/oracle.py), not the sensitivity ODE."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from rfl_codegen.certify import orbit as om
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.control.design import make_design
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, payload_robot

from .oracle import Loop


def _error_at(loop: Loop, ts: np.ndarray) -> np.ndarray:
    """(e, e') of the loop started on the reference at t = 0, at times ts (the solver's dense output)."""
    r0 = np.array(np.concatenate([np.array(v, dtype=float).ravel() for v in loop.ref(0.0)]))
    sol = solve_ivp(lambda tt, xx: np.array(loop.f(tt, xx)).ravel(), (0.0, float(ts.max())), r0, method="DOP853",
                    rtol=1e-12, atol=1e-13, dense_output=True)
    assert sol.success, sol.message
    X = sol.sol(ts)
    R = np.array([np.concatenate([np.array(v, dtype=float).ravel() for v in loop.ref(float(t))]) for t in ts]).T
    return (R - X).T  # (K, 2n)


def test_the_family_of_orbits_has_settled_at_t_b():
    """A 2-link chain under mass=0.2 (two live mass factors): d(e, e')/d p_l by central differences of DOP853 orbits
    at p0 +- h e_l is periodic from the orbit's t_b on (to 1e-7 of its size), and is not at t_b / 2 (the family has
    a transient there to settle from, so this tests the check)."""
    robot = Robot(random_spec(2, seed=4, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(2), omega=[12.0, 16.0])
    spec = "sine:0.1,2.0"
    ref = ReferenceEnclosure(spec, d, 4.0)
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(mass=0.2), ref)
    assert loop.live.tolist() == [0, 1] and np.allclose(loop.par_nominal[:2], 1.0)
    orbit = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal, live=loop.live)
    assert orbit is not None and orbit.period
    Pd, t_b = float(orbit.period), float(orbit.t_b)
    ts = np.array([0.5 * t_b, t_b, 0.5 * t_b + Pd, t_b + Pd])
    h = 1e-2
    gaps, early, scale = [], [], 0.0
    for col in range(2):
        runs = []
        for sgn in (1.0, -1.0):
            s = np.ones(2)
            s[col] += sgn * h
            runs.append(_error_at(Loop(payload_robot(robot, s, 0.0), d, "taylor_pd", spec), ts))
        fd = (runs[0] - runs[1]) / (2 * h)  # (4, 2n): d(e, e')/d p at the four times
        scale = max(scale, float(np.max(np.abs(fd))))
        early.append(float(np.max(np.abs(fd[0] - fd[2]))))
        gaps.append(float(np.max(np.abs(fd[1] - fd[3]))))
    assert max(early) > 1e-5 * scale, ("no transient in the family to settle from: this tests nothing", early)
    assert max(gaps) <= 1e-7 * scale, (f"the family of orbits has not settled at t_b = {t_b}: d(e, e')/dp differs by "
                                       f"{max(gaps):.3g} one period later (size {scale:.3g}); its transient is cut off")
