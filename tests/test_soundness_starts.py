"""Soundness family: starts in a box off the reference at t = 0 (issue 25, item 4: "... and starts off it").

``certify_tracking(..., e0=, de0=)`` claims |e_j(t)| <= bound_j for every t >= 0 and every start with
|e(0)| <= e0, |de(0)| <= de0 (the small-gain argument with the transient of the start).  Each case is a random
2- or 3-link revolute chain at a set-point off its operating point or on a slow small sine, certified, then
simulated independently (scipy's DOP853 on the continuous loop, tests/oracle.py) from every corner of the start
box and from random interior starts; the maximum of each |e_j| is refined on the solver's dense output.  The
comparison allows only the integration's error (oracle.TOL = 1e-9 rad, about 1e-7 of these bounds).

Each case of the default set is asserted certified and non-trivial: the simulated error leaves the start box
(the bound is more than the start) and the bound is within 3x the simulated worst (it bites).
``RFL_SOUNDNESS_SCALE=K`` adds 4 (K - 1) random seeds; one that does not certify is skipped ("hunt seed"), one
that does must be sound.
"""

from __future__ import annotations

import itertools
import os

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.control.design import make_design
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot

from .oracle import TOL, Loop

SCALE = max(1, int(os.environ.get("RFL_SOUNDNESS_SCALE", "1")))
TIGHT = 3.0  # the bound must be within this factor of the simulated worst (default set)
INTERIOR = 8  # random interior starts per case, besides the 2^(2n) corners


def _case(n: int, kind: str, seed: int):
    """A random n-link revolute chain designed at q = 0 with random gains, a set-point within 0.1 (2/n) rad of
    q = 0 or a sine of 0.02..0.06 rad and period 3..6 s (slow against the loop's 15..25 rad/s), and a random
    start box; the 3-link boxes and set-points are scaled by 2/3."""
    rng = np.random.default_rng([n, seed, 0 if kind == "setpoint" else 1])
    sc = 2.0 / n
    robot = Robot(random_spec(n, seed=seed, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(n), omega=rng.uniform(15.0, 25.0, n))
    if kind == "setpoint":
        spec = "setpoint:" + ",".join(f"{v:.4f}" for v in rng.uniform(-0.1, 0.1, n) * sc)
        period = None
    else:
        amp, period = rng.uniform(0.02, 0.06), rng.uniform(3.0, 6.0)
        spec = f"sine:{amp:.4f},{period:.3f}"
        period = float(f"{period:.3f}")
    e0 = rng.uniform(0.005, 0.02, n) * sc
    de0 = rng.uniform(0.05, 0.2, n) * sc
    return robot, d, spec, period, e0, de0, rng


def _starts(e0, de0, rng):
    """Every corner of the box |e| <= e0, |de| <= de0, then INTERIOR random points inside it: (K, 2n)."""
    half = np.concatenate([e0, de0])
    corners = np.array(list(itertools.product([-1.0, 1.0], repeat=half.size))) * half
    return np.vstack([corners, rng.uniform(-1.0, 1.0, (INTERIOR, half.size)) * half])


def _simulate(loop: Loop, X0err, t_end: float):
    """The loop from each start (rows of ``X0err``: e(0), de(0)) at the reference's t = 0, all K starts
    integrated as one system by DOP853 (rtol 1e-11, as oracle.Loop.run): max |e_j| and max |de_j| per start,
    each refined from the grid's best point by a bounded search on the dense output; (K, n) each."""
    n, K = loop.n, X0err.shape[0]
    r0 = np.array(ca.vertcat(*loop.ref(0.0))).ravel()
    F = loop.f.map(K)

    def rhs(t, y):
        return np.asarray(F(np.full((1, K), t), y.reshape(K, 2 * n).T)).T.ravel()

    sol = solve_ivp(rhs, (0.0, t_end), (r0[None, :] - X0err).ravel(), method="DOP853", rtol=1e-11, atol=1e-12,
                    dense_output=True)
    assert sol.success, sol.message
    ts = np.unique(np.concatenate([np.linspace(0.0, t_end, 4001), sol.t]))
    qd, dqd = loop.ref.map(ts.size)(ts[None, :])
    Y = sol.sol(ts).reshape(K, 2 * n, ts.size)
    E = np.vstack([np.array(qd), np.array(dqd)])[None, :, :] - Y  # (K, 2n, T): e then de

    def peak(k, i, m):  # the largest |E[k, i]| near grid point m, on the dense output
        lo, hi = ts[max(m - 1, 0)], ts[min(m + 1, ts.size - 1)]

        def neg(t):
            r = np.concatenate([np.array(c).ravel() for c in loop.ref(t)])
            return -abs(r[i] - sol.sol(t)[2 * n * k + i])

        return -minimize_scalar(neg, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10}).fun

    worst = np.max(np.abs(E), axis=2)
    for i in range(2 * n):  # refined where a start's maximum is within 1e-4 of the largest (the rest cannot matter)
        for k in np.flatnonzero(worst[:, i] >= (1 - 1e-4) * worst[:, i].max()):
            worst[k, i] = max(worst[k, i], peak(k, i, int(np.argmax(np.abs(E[k, i])))))
    return worst[:, :n], worst[:, n:]


def _check(n: int, kind: str, seed: int, hunt: bool):
    robot, d, spec, period, e0, de0, rng = _case(n, kind, seed)
    # the small-gain argument: its transient term covers the start box (the orbit argument's box start is
    # tested in test_containment; here it would spend the whole budget on these chains without concluding)
    tc = certify_tracking(d, "taylor_pd", spec, budget=20, find_amplitude=False, e0=e0, de0=de0, orbit=False)
    if hunt and not tc.certified:
        pytest.skip(f"hunt seed {seed}: not certified ({tc.reasons[:1]})")  # only under RFL_SOUNDNESS_SCALE
    assert tc.certified, tc.reasons
    assert tc.starts.kind == "box" and np.allclose(tc.starts.e0, e0) and np.allclose(tc.starts.de0, de0)
    b, bv = np.asarray(tc.tracking_bound), np.asarray(tc.velocity_bound)
    assert np.all(b > e0) and np.all(bv > de0), (  # the corners start on the box's faces
        f"unsound: the bound {b}, {bv} is not above the start box {e0}, {de0} (the start's transient left out?)")
    loop = Loop(robot, d, "taylor_pd", spec)
    X0 = _starts(e0, de0, rng)
    # the slowest closed-loop pole of these designs is about -15/s: 1 s is 15 time constants of the transient
    we, wde = _simulate(loop, X0, 1.0)
    if period is not None:  # and a whole period of the sine from the start that erred most
        k = int(np.argmax(np.max(we / b, axis=1)))
        we2, wde2 = _simulate(loop, X0[k:k + 1], 1.0 + period)
        we, wde = np.vstack([we, we2]), np.vstack([wde, wde2])
    w, wv = np.max(we, axis=0), np.max(wde, axis=0)
    where = f"{robot.n}-link seed {seed}, {spec}, box e0={e0}, de0={de0}"
    assert np.all(w <= b + TOL), f"unsound: a start in the box reaches |e| = {w} > certified {b} ({where})"
    assert np.all(wv <= bv + TOL), f"unsound: a start in the box reaches |de| = {wv} > certified {bv} ({where})"
    assert np.all(w >= e0 * (1 - 1e-12))  # the corners start at e0: the simulation is of the box
    if not hunt:
        assert np.any(w > 1.01 * e0), (w, e0)  # non-trivial: the error leaves the start box
        assert np.all(b <= TIGHT * w), f"the bound {b} is not within {TIGHT}x the simulated worst {w} ({where})"
    return b, w


# (n, kind, seed) of the default set: each certifies with the small-gain argument
CASES = [(2, "setpoint", 0), (2, "sine", 2), (3, "setpoint", 4), (3, "sine", 4)]
HUNT = [(n, kind, s) for s in range(100, 100 + (SCALE - 1)) for n in (2, 3) for kind in ("setpoint", "sine")]


@pytest.mark.parametrize("n,kind,seed", CASES + HUNT, ids=[f"{n}link-{k}-{s}" for n, k, s in CASES + HUNT])
def test_random_chain_start_box_inside_the_bound(n, kind, seed):
    """Every corner and random interior points of the start box stay within the certified |e|, |de| bounds."""
    _check(n, kind, seed, hunt=seed >= 100)
