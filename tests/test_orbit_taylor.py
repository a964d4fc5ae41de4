"""The orbit's Taylor polynomial in the plant's parameters (certify/orbit.py, ``order``): its coefficients against
finite differences of orbits integrated separately at perturbed plants, and its remainder's order."""

from __future__ import annotations

import numpy as np
import pytest

from rfl_codegen.certify import orbit as om
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.control.design import make_design
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty


@pytest.fixture(scope="module")
def case():
    """A random 2-link revolute chain on a sine, its mass factors in [0.8, 1.2] (two live parameters)."""
    robot = Robot(random_spec(2, seed=4, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(2), omega=[12.0, 16.0])
    ref = ReferenceEnclosure("sine:0.1,2.0", d, 4.0)
    loop = om.OrbitLoop(d, "taylor_pd", Uncertainty(mass=0.2), ref, order=2)
    assert loop.live.size == 2 and loop.basis == ((0,), (1,), (0, 0), (0, 1), (1, 1))
    orbit = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal, live=loop.live, order=2)
    assert orbit is not None and orbit.sens[0].shape[2] == 5
    return loop, ref, orbit


def _at(orbit, ts):
    """e, e'' of an orbit at times ts (its quintic Hermite interpolant, accurate to far below the differences)."""
    assert ts[-1] <= orbit.t[-1], "outside the computed knots"
    k = np.clip(np.searchsorted(orbit.t, ts, side="right") - 1, 0, orbit.t.size - 2)
    kn = [orbit.e[k], orbit.de[k], orbit.dde[k], orbit.e[k + 1], orbit.de[k + 1], orbit.dde[k + 1]]
    es, _, ddes = om._hermite(kn, ts[:, None], orbit.t[k][:, None], orbit.t[k + 1][:, None])
    return es, ddes


def _coef(orbit, ts, col):
    k = np.clip(np.searchsorted(orbit.t, ts, side="right") - 1, 0, orbit.t.size - 2)
    s = [x[:, :, col] for x in orbit.sens]
    kn = [s[0][k], s[1][k], s[2][k], s[0][k + 1], s[1][k + 1], s[2][k + 1]]
    es, _, ddes = om._hermite(kn, ts[:, None], orbit.t[k][:, None], orbit.t[k + 1][:, None])
    return es, ddes


def _plant(loop, ref, dp):
    p = loop.par_nominal.copy()
    p[loop.live] += dp
    return om.compute_orbit(loop.parts, ref, loop.point, 1.0, p)


TS = np.linspace(0.0, 3.0, 121)  # within every orbit's knots (t_b >= 0.05, period pi)


def test_taylor_coefficients_equal_finite_differences_of_separate_orbits(case):
    """d e / d p_l by central differences, d^2 e / d p_l d p_m by second differences (h = 1e-3), each of orbits
    integrated at the perturbed plant without sensitivities: the integrated coefficients agree to the
    differences' own truncation (h^2 relative)."""
    loop, ref, orbit = case
    e0, dd0 = _at(orbit, TS)

    def grid(h):
        E = {(0, 0): (e0, dd0)}
        for a in (-1, 0, 1):
            for b in (-1, 0, 1):
                if (a, b) != (0, 0):
                    E[a, b] = _at(_plant(loop, ref, h * np.array([a, b], dtype=float)), TS)
        return E

    # first differences at h = 1e-3; second ones at h = 1e-2, where the integration's own error (about 1e-9 in e'')
    # divided by h^2 stays below their truncation error
    h1, h2 = 1e-3, 1e-2
    E1, E2 = grid(h1), grid(h2)
    fd = {(0,): [(E1[1, 0][i] - E1[-1, 0][i]) / (2 * h1) for i in range(2)],
          (1,): [(E1[0, 1][i] - E1[0, -1][i]) / (2 * h1) for i in range(2)],
          (0, 0): [(E2[1, 0][i] - 2 * E2[0, 0][i] + E2[-1, 0][i]) / h2 ** 2 for i in range(2)],
          (1, 1): [(E2[0, 1][i] - 2 * E2[0, 0][i] + E2[0, -1][i]) / h2 ** 2 for i in range(2)],
          (0, 1): [(E2[1, 1][i] - E2[1, -1][i] - E2[-1, 1][i] + E2[-1, -1][i]) / (4 * h2 * h2) for i in range(2)]}
    for col, term in enumerate(loop.basis):
        for i, what in enumerate(("e", "e''")):
            got, want = _coef(orbit, TS, col)[i], fd[term][i]
            scale = np.max(np.abs(want))
            assert scale > 1e-6, (term, what, "a coefficient that is zero tests nothing")
            err = np.max(np.abs(got - want))
            tol = 1e-5 if len(term) == 1 else 2e-3  # measured: 1e-6 and 3.4e-4
            assert err <= tol * scale, (f"the orbit's coefficient {term} of {what} is off its finite difference by "
                                         f"{err:.3g} (scale {scale:.3g})")


def test_second_order_remainder_is_third_order_and_below_the_first_order_one(case):
    """Along a direction of the box, e(p0 + s v) minus the Taylor polynomial: the first-order polynomial's error
    falls 4x when s halves, the second-order one's 8x, and it is far smaller at the box's edge."""
    loop, ref, orbit = case
    v = np.array([1.0, -0.7])
    e0, _ = _at(orbit, TS)
    c = [_coef(orbit, TS, col)[0] for col in range(len(loop.basis))]
    r1, r2 = [], []
    for s in (0.2, 0.1, 0.05):
        dp = s * v
        e, _ = _at(_plant(loop, ref, dp), TS)
        t1 = e0 + sum(om.monomial(term, dp) * c[k] for k, term in enumerate(loop.basis) if len(term) == 1)
        t2 = e0 + sum(om.monomial(term, dp) * c[k] for k, term in enumerate(loop.basis))
        r1.append(np.max(np.abs(e - t1)))
        r2.append(np.max(np.abs(e - t2)))
    assert r2[0] < 0.25 * r1[0], (r1, r2)
    assert 3.0 < r1[1] / r1[2] < 5.0, r1  # second order: 4x per halving
    assert r2[1] / r2[2] > 6.0, r2  # third order: 8x per halving


def test_order_and_basis_are_checked(case):
    loop, ref, orbit = case
    with pytest.raises(ValueError, match="must be 1 or 2"):
        om.taylor_basis(2, 3)
    first = om.compute_orbit(loop.parts, ref, loop.point, 1.0, loop.par_nominal, live=loop.live, order=1)
    tl, th, piece = om._slabs_of(first)
    with pytest.raises(ValueError, match="of the loop's order"):
        loop.boxes(first, tl, th, piece, 1.0, np.zeros(4))  # an order-1 orbit in an order-2 loop
