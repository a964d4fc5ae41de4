"""The single-tube equilibrium certificate (certify/equilibrium.py) against independent computations, fast enough for
mutmut to run once per mutant (issue 25, item 5).

The oracle is the plant itself: a concrete :class:`Robot` per parameter vector (payload_robot), the loop's
error-state right-hand side written from its forward dynamics and the law's Function (tests/oracle.py's Loop),
integrated by scipy's DOP853.  Against it: the rest point (scipy's root on the plant's acceleration at rest), the
slowest pole (the eigenvalues of that right-hand side's Jacobian by central differences), the bounds on |e|, |e'|
and |e - e*| at the vertex and interior plants (from a start on the reference and from the corners of a start
box), each within a measured ratio of the worst plant; the first-order push against the static push
|K_P^-1 G_p| w and the peak of the linearised step response (expm); d's upper bound against |g(e* + xi, xi'; p) +
K_P xi + K_D xi'| (g = M(q; p) e'' from the plant) at points of the tube and the box, and its lower bound against
the same at the tube's corners.  The pieces on their own: the Neumann bound against (I - W)^-1, the parameters'
second-order response against DOP853 runs of the cascade, the remainder's forms and thresholds, the sampled
forcing at every corner.  The driver, with R's enclosure and the inertia's change set by hand: the tube assembled
from the start's transient, the pushes and the rest's response (expm grid, DOP853), the inertia torques the
inertia's change multiplies, the growth rule, every failure it reports (no enclosure, the loop gain, a growing
tube, the iteration limit, a spent budget) with its numbers; every refusal (a moving reference, a constant one
with a velocity, a CSV one, no rest point, an unstable rest point, an inertia not affine in the parameters or too
ill-conditioned); the windowed form (a stand-in recording what it is handed) where the single tube does not close
and with ``tighten``, and which result is kept.  Each certificate is computed in the test that asserts on it: mutmut
runs a mutant with the tests that call the function themselves, so a cached result would not be tested.

Measured (mutmut, every fifth mutant of the module: 277 of 1385, the same sample before and after; the tests:
test_equilibrium.py but its PUMA 560 test, and this file).  Before this file: 158 killed (57.0%); alive: the
windowed form's arguments and every field of its result, the failure reasons and records, the refusals' outcomes,
reasons and times, R's centre (p + p0), the inertia's change subtracted (Qp - Qq), the drive's and the
second-order response's signs, the start box's inertia torque dropped, the first-order push's l1 estimate for its
bound, the Neumann tail 1 / (1 + eta), the remainder's form thresholds, the sampled forcing's axis and centre.
After: 254 killed (91.7%; 254 of the 262 not equivalent, 96.9%).  The 23 alive: 15 equivalent (CasADi names (4);
dtype=float on float data; finfo(None); |C e^{Jt} x*| for |C e^{Jt} (-x*)|; a constant reference's hull with
t_hi = 1; v.size, always >= 1; the eigenvector's largest entry, never 0; T[:3n] of a 2n vector; Mk0 None where no
parameter is live; dM/dp reshaped in C order (it is symmetric); the inertia change's centred form over the
parameters too (a point there); Newton's stop test divided by max(1, |e*|): the same below 1 rad, and the
residual test decides).  7 shrink a rounding allowance: a factor 1 + 1e-12 divided instead of multiplied (eta and
S in _neumann, Qp, the first-order push, M0p, |G_p| w), below the linear bounds' 1% step margins and each still
rounded outward, which no floating-point test can see; and gam / (|M0| |M0^-1|) for gam * (...), the same on the
inertias the design accepts (condition below 1e8).  1 draws the single tube's sampled d unseeded: d_lower is a
diagnostic, at most d_upper whatever the draws.
"""

from __future__ import annotations

import dataclasses
import itertools
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from scipy.optimize import root

from rfl_codegen import load_robot
from rfl_codegen.certify import equilibrium as eqm
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.certify.interval.function import CentredForm, TaylorForm2
from rfl_codegen.certify.linear_bounds import l1_gain_matrix
from rfl_codegen.certify.tube import Budget, Outcome
from rfl_codegen.control.design import make_design
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, payload_robot

from .oracle import TOL, Loop

# ------------------------------------------------------------------ the plants and the oracle

@pytest.fixture(scope="module")
def pend():
    robot = load_robot("pendulum1")
    return robot, make_design(robot, "operating_point", [20.0], [100.0])


@pytest.fixture(scope="module")
def chain():
    robot = Robot(random_spec(2, seed=1, prismatic=False, friction=False))
    return robot, make_design(robot, np.zeros(2), omega=[12.0, 15.0])


def _spec(q):
    return "setpoint:" + ",".join(repr(float(x)) for x in np.atleast_1d(q))


_CERTS: dict = {}


def _certify(robot_design, q, m, **kw):
    """certify_equilibrium of taylor_pd at the set-point q under mass=m (cached per arguments: each key is used by
    one test only, since mutmut runs a mutant with the tests that call the function themselves)."""
    robot, d = robot_design
    key = (id(d), tuple(np.atleast_1d(q)), m, tuple(sorted((k, str(v)) for k, v in kw.items())))
    if key not in _CERTS or _CERTS[key][0] is not d:
        ref = ReferenceEnclosure(_spec(q), d, 10.0)
        _CERTS[key] = (d, eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=m), ref, **kw))
    return _CERTS[key][1]


_PLANT_CACHE: dict = {}


def Plant(robot, d, qd, s):
    """The cached _Plant (building a concrete robot's Functions is what costs)."""
    key = (id(d), tuple(np.atleast_1d(qd)), tuple(np.atleast_1d(s)))
    if key not in _PLANT_CACHE or _PLANT_CACHE[key][0] is not d:
        _PLANT_CACHE[key] = (d, _Plant(robot, d, qd, s))
    return _PLANT_CACHE[key][1]


class _Plant:
    """The loop of the concrete plant with link masses scaled by s at the set-point qd, in error coordinates."""

    def __init__(self, robot, d, qd, s):
        self.n = robot.n
        self.qd = np.atleast_1d(np.asarray(qd, dtype=float))
        self.loop = Loop(payload_robot(robot, s, 0.0), d, "taylor_pd", _spec(qd))

    def rhs(self, x):
        """(e', e'') at x = (e, e')."""
        n = self.n
        xx = np.concatenate([self.qd - x[:n], -x[n:]])
        return np.concatenate([x[n:], -np.array(self.loop.f(0.0, xx)).ravel()[n:]])

    def g(self, x):
        """g(e, e') = M(q) e'' at q = q_d - e, dq = -e' (the loop's restoring torque, from the plant)."""
        n = self.n
        M = np.array(self.loop.M(self.qd - x[:n]))
        return M @ self.rhs(x)[n:]

    def rest(self):
        n = self.n
        sol = root(lambda e: self.rhs(np.concatenate([e, np.zeros(n)]))[n:], np.zeros(n), tol=1e-12)
        assert np.max(np.abs(sol.fun)) < 1e-12, sol
        return sol.x

    def jac(self, x, h=1e-6):
        return np.column_stack([(self.rhs(x + h * c) - self.rhs(x - h * c)) / (2 * h) for c in np.eye(x.size)])


def _plants(n, m, interior=2, seed=0):
    rng = np.random.default_rng(seed)
    return [np.array(v) for v in itertools.product((1 - m, 1 + m), repeat=n)] + list(
        rng.uniform(1 - m, 1 + m, (interior, n)))


_WORST: dict = {}


def _worst(robot_design, q, m, e_star, x0=None, t_end=1.5):
    """max |e|, |e'|, |e - e*| over the vertex plants and an interior one (DOP853), from the start on the reference or
    from every corner of the start box x0."""
    robot, d = robot_design
    key = (id(d), tuple(np.atleast_1d(q)), m, None if x0 is None else tuple(x0))
    if key in _WORST:
        return _WORST[key]
    n = robot.n
    starts = [None] if x0 is None else [np.array(v) * x0 for v in itertools.product((-1, 1), repeat=2 * n)]
    we, wd, wx = np.zeros(n), np.zeros(n), np.zeros(n)
    for s in _plants(n, m, interior=1):
        lp = Plant(robot, d, q, s).loop
        for x in starts:
            _, e, de, _, _ = lp.run(0.0, t_end, x, points=600)
            we, wd = np.maximum(we, np.abs(e).max(0)), np.maximum(wd, np.abs(de).max(0))
            wx = np.maximum(wx, np.abs(e - e_star).max(0))
    _WORST[key] = (we, wd, wx)
    return _WORST[key]


# ------------------------------------------------------------------ the certificate against the plant

CASES = [  # (robot, set-point, mass box, start box, the ratios bound / worst plant measured for |e|, |e'|, |e - e*|)
    ("pend", [1.0], 0.2, None, (1.28, 1.57, 2.45)),
    ("pend", [0.3], 0.1, None, (1.05, 1.13, 1.21)),
    ("pend", [0.3], 0.1, (0.01, 0.05), (1.81, 2.15, 1.71)),
    ("chain", [0.1, -0.12], 0.05, None, (1.27, 1.53, 1.29)),
]


@pytest.mark.parametrize("which, q, m, x0, ratios", CASES)
def test_bounds_hold_at_every_plant_and_are_tight(request, which, q, m, x0, ratios):
    """|e|, |e'| and |e - e*| of the vertex and interior plants (DOP853, from the reference or from every corner of
    a start box) stay inside the certified bounds, each within 8% of the ratio measured (the velocity's was 2-2.7x
    while the first-order push was bounded by its l1 norm, before its step response); the rest point is scipy's and
    the slowest pole the plant's own; from the reference, the first-order push and the forcing bounds too
    (_check_first_order, _check_forcing)."""
    rd = request.getfixturevalue(which)
    robot, d = rd
    q = np.asarray(q) + (d.lin.point.q_l if which == "chain" else 0.0)
    x0 = None if x0 is None else np.asarray(x0, dtype=float)
    r = _certify(rd, q, m, windows=0, **({} if x0 is None else {"x0_box": x0}))
    assert r.ok and r.outcome is Outcome.CLOSED and r.reason == "", r.reason
    centre = Plant(robot, d, q, np.ones(robot.n))
    es = centre.rest()
    assert np.allclose(r.e_star, es, rtol=1e-9, atol=1e-13), (r.e_star, es)
    assert np.any(np.abs(es) > 1e-4)  # a real rest offset: the Taylor law is not exact at q
    eig = np.linalg.eigvals(centre.jac(np.concatenate([es, np.zeros(robot.n)])))
    assert r.slowest_pole == pytest.approx(float(np.max(eig.real)), rel=1e-6)
    we, wd, wx = _worst(rd, q, m, r.e_star, x0)
    for got, worst, ratio in ((r.tracking_bound, we, ratios[0]), (r.velocity_bound, wd, ratios[1]),
                              (r.xi_bound[:robot.n], wx, ratios[2])):
        assert np.all(worst <= got + TOL), f"unsound: a plant reaches {worst} > certified {got}"
        assert np.all(got <= 1.08 * ratio * worst), (got / worst, ratio)
    assert np.all(r.xi_bound[robot.n:] == r.velocity_bound)  # e' = xi'
    assert np.all(r.iterations[-1]["bound"] == r.xi_bound) and np.all(r.xi_bound < r.iterations[-1]["assumed"])
    assert r.seconds > 0 and r.windows is None
    if x0 is None:  # (in this test: mutmut runs a mutant with the tests that call certify_equilibrium themselves)
        _check_first_order(rd, q, m, r)
        _check_forcing(rd, q, m, r)


def _linear(plant, es):
    """K_P, K_D, G_p (by central differences of the plant's g in e, e' and its link masses) and M0."""
    n = plant.n
    x = np.concatenate([es, np.zeros(n)])
    h = 1e-6
    Gx = np.column_stack([(plant.g(x + h * c) - plant.g(x - h * c)) / (2 * h) for c in np.eye(2 * n)])
    return -Gx[:, :n], -Gx[:, n:], np.array(plant.loop.M(plant.qd - es))


def _gp(robot, d, q, es, h=1e-5):
    n = robot.n
    x = np.concatenate([es, np.zeros(n)])
    return np.column_stack([(Plant(robot, d, q, 1 + h * c).g(x) - Plant(robot, d, q, 1 - h * c).g(x)) / (2 * h)
                            for c in np.eye(n)])


def _check_first_order(rd, q, m, r):
    """The parameters' first-order push is constant in time: its bound is at or above the peak of the linearised step
    response (expm on a grid, per parameter vertex) and within 5% of it, velocity included (the l1 norm of the
    velocity's impulse response, which changes sign, would be twice it); never above linear_bounds' rigorous l1 bound
    for that linearisation; on |xi| at or above the static push |K_P^-1 G_p| w (for the pendulum, near critical
    damping, within 1%)."""
    robot, d = rd
    n = robot.n
    plant = Plant(robot, d, q, np.ones(n))
    KP, KD, M0 = _linear(plant, r.e_star)
    Gp = _gp(robot, d, q, r.e_star)
    Mi = np.linalg.inv(M0)
    J = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ KP, -Mi @ KD]])
    E = np.vstack([np.zeros((n, n)), Mi])
    step = sla.expm(J * 0.002)
    peak = np.zeros(2 * n)
    for sg in itertools.product((-1.0, 1.0), repeat=n):
        u = np.concatenate([np.zeros(n), Mi @ Gp @ (m * np.array(sg))])
        x, xs = np.zeros(2 * n), []
        integ = sla.expm(np.block([[J, u[:, None]], [np.zeros((1, 2 * n + 1))]]) * 0.002)[:2 * n, 2 * n]
        for _ in range(2000):
            x = step @ x + integ
            xs.append(x)
        peak = np.maximum(peak, np.abs(np.array(xs)).max(0))
    assert np.all(r.first_order >= peak * (1 - 1e-6)), (r.first_order, peak)
    # the step response's own peak, within the step margins (the l1 norm would be 2x on the velocity)
    assert np.all(r.first_order <= 1.05 * peak), (r.first_order / peak)
    # never above the rigorous l1 bound (not linear_bounds' quadrature estimate) of the plant's own linearisation
    assert np.all(r.first_order <= l1_gain_matrix(J, E @ Gp)[0] @ np.full(n, m) * (1 + 2e-5))
    static = np.abs(np.linalg.solve(KP, Gp)) @ np.full(n, m)
    if n == 1:
        assert r.first_order[0] == pytest.approx(static[0], rel=0.01)
    assert np.all(r.first_order[:n] >= static * (1 - 1e-6))
    assert np.all(r.first_order[:n] <= r.xi_bound[:n])


def _check_forcing(rd, q, m, r):
    """d_upper (|G_p (p - p0)| + the rest's forcing) is at or above |g(e* + xi, xi'; p) + K_P xi + K_D xi'| (g from
    the plant, K_P, K_D by central differences) at random points of the certified tube and the box and at its
    corners; d_lower is the largest of those at the corners of the last tube assumed (the pendulum: every corner is
    drawn), and the forcing's own part is no bigger than d_upper."""
    robot, d = rd
    n = robot.n
    KP, KD, _ = _linear(Plant(robot, d, q, np.ones(n)), r.e_star)
    x_es = np.concatenate([r.e_star, np.zeros(n)])
    assert np.max(np.abs(Plant(robot, d, q, np.ones(n)).g(x_es))) < 1e-9

    def forcing(xi, s):
        return np.abs(Plant(robot, d, q, s).g(x_es + xi) + KP @ xi[:n] + KD @ xi[n:])

    rng = np.random.default_rng(3)
    T = np.asarray(r.iterations[-1]["assumed"])
    pts = [np.array(c) * r.xi_bound for c in itertools.product((-1, 1), repeat=2 * n)]
    pts += list(rng.uniform(-1, 1, (6, 2 * n)) * r.xi_bound)
    top = np.zeros(n)
    for xi in pts:
        for s in _plants(n, m, interior=1):
            top = np.maximum(top, forcing(xi, s))
    assert np.all(top <= r.d_upper * (1 + 1e-6)), (top, r.d_upper)
    assert np.all(r.d_upper <= 30 * top)
    corner = np.zeros(n)
    for c in itertools.product((-1, 1), repeat=2 * n):
        for s in _plants(n, m, interior=0):
            corner = np.maximum(corner, forcing(np.array(c) * T, s))
    assert np.all(r.d_lower <= corner * (1 + 1e-5) + 1e-12)
    if n == 1:
        assert r.d_lower == pytest.approx(corner, rel=1e-5)
    assert np.all(r.d_lower <= r.d_upper)


# ------------------------------------------------------------------ the pieces on their own

def test_neumann_bounds_the_inverse_and_refuses_a_gain_of_one():
    """An entrywise upper bound on (I - W)^-1 = sum_k W^k: exact for a scalar (1 + a + a^2 + a^3 / (1 - a)), at or
    above numpy's inverse for random non-negative W with spectral radius 0.3 and 0.9 (within 2.1x and 6.5x measured:
    the tail eta^3 / (1 - eta) is added to every entry; one with ||W||_inf = 4.5, which only the Perron scaling
    shows below 1), the identity for W = 0; None at spectral radius 1 or above and for a NaN."""
    for a in (0.0, 0.2, 0.5, 0.9):
        N = eqm._neumann(np.array([[a]]))
        assert N.shape == (1, 1)
        assert 1.0 / (1.0 - a) <= N[0, 0] <= (1.0 + 1e-9) / (1.0 - a), (a, N)
    rng = np.random.default_rng(5)
    for _ in range(4):
        W0 = rng.uniform(0.1, 1.0, (3, 3))
        W0 = W0 / np.max(np.abs(np.linalg.eigvals(W0)))
        for rho in (0.3, 0.9):
            W = rho * W0
            N, inv = eqm._neumann(W), np.linalg.inv(np.eye(3) - W)
            assert N is not None and np.all(N >= inv * (1 - 1e-12)), (N, inv)
            assert np.all(N <= (2.3 if rho < 0.5 else 7.0) * inv), N / inv
        assert eqm._neumann(1.0001 * W0) is None
        assert eqm._neumann(W0 * (1 + 1e-9)) is None
    W = np.array([[0.1, 4.4], [0.01, 0.1]])  # radius 0.31, row sum 4.5
    N = eqm._neumann(W)
    assert N is not None and np.all(N >= np.linalg.inv(np.eye(2) - W) * (1 - 1e-12))
    assert np.all(N <= 2.0 * np.linalg.inv(np.eye(2) - W))
    # a nilpotent W: its Perron vector has a zero entry, floored (the bound still holds: (I - W)^-1 = I + W)
    W = np.array([[0.0, 3.0], [0.0, 0.0]])
    N = eqm._neumann(W)
    assert np.all(N >= np.eye(2) + W) and np.all(N <= np.eye(2) + W + 1e-9)
    N = eqm._neumann(np.zeros((2, 2)))
    assert np.all(N >= np.eye(2)) and np.all(N <= np.eye(2) * (1 + 1e-10) + 1e-300), N
    assert eqm._neumann(np.array([[1.0]])) is None and eqm._neumann(np.array([[np.nan]])) is None
    assert eqm._neumann(np.array([[0.5, np.inf], [0.0, 0.1]])) is None


def _linear_loop(seed, n=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    M0 = A @ A.T + n * np.eye(n)
    KP = np.diag([40.0, 60.0]) + rng.uniform(-3, 3, (n, n))
    KD = np.diag([9.0, 11.0]) + rng.uniform(-1, 1, (n, n))
    return rng, M0, KP, KD


@pytest.mark.parametrize("P, live, w", [(2, [0], [0.3, 0.0]), (3, [0, 2], [0.3, 0.0, 0.2])])
def test_second_order_response_bounds_the_simulated_cascade(P, live, w):
    """The parameters' second-order response xi2 (M0 xi2'' + K_D xi2' + K_P xi2 = -sum_i dp_i M_i0 xi1'', xi1 the
    response to the constant push G_p dp from rest), integrated by DOP853 at every vertex of the live parameters: its
    sup |xi2|, |xi2'| and |M0 xi2''| are inside the bound, which is within 2% of them with one live parameter
    (up to 8x with two: the sum over i's and k's
    terms, which cancel in the plant); Qp is sum_i w_i |M_i0 M0^-1|; nothing for no live parameter."""
    rng, M0, KP, KD = _linear_loop(11)
    n = 2
    Mi = np.linalg.inv(M0)
    J = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ KP, -Mi @ KD]])
    E = np.vstack([np.zeros((n, n)), Mi])
    Cacc = np.hstack([-KP, -KD])
    Gp = rng.standard_normal((n, P))
    w, live = np.asarray(w), np.asarray(live)
    Mk0 = [rng.standard_normal((n, n)) * 0.5 for _ in live]
    Mk0 = [0.5 * (X + X.T) for X in Mk0]
    second, acc2, Qp = eqm._second_order(J, E, Gp, live, w, Mk0, Cacc, Mi)
    ws, wa = np.zeros(2 * n), np.zeros(n)
    ts = np.linspace(0.0, 3.0, 3001)
    for sg in itertools.product((-1.0, 1.0), repeat=live.size):
        dp = np.zeros(P)
        dp[live] = np.array(sg) * w[live]
        Mdp = sum(dp[k] * Mk0[j] for j, k in enumerate(live))

        def f(t, x, dp=dp, Mdp=Mdp):
            x1, v1, x2, v2 = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
            a1 = Mi @ (Gp @ dp - KD @ v1 - KP @ x1)
            return np.concatenate([v1, a1, v2, Mi @ (-KD @ v2 - KP @ x2 - Mdp @ a1)])

        X = solve_ivp(f, (0, 3.0), np.zeros(4 * n), method="DOP853", rtol=1e-11, atol=1e-14, t_eval=ts).y
        a1 = Mi @ (Gp @ dp[:, None] - KD @ X[n:2 * n] - KP @ X[:n])
        acc = -KD @ X[3 * n:] - KP @ X[2 * n:3 * n] - Mdp @ a1
        ws, wa = np.maximum(ws, np.abs(X[2 * n:]).max(1)), np.maximum(wa, np.abs(acc).max(1))
    assert np.all(second >= ws * (1 - 1e-6)) and np.all(acc2 >= wa * (1 - 1e-6)), (second / ws, acc2 / wa)
    top = 1.02 if live.size == 1 else 10.0
    assert np.all(second <= top * ws) and np.all(acc2 <= top * wa), (second / ws, acc2 / wa)
    Qx = sum(w[k] * np.abs(Mk0[j] @ Mi) for j, k in enumerate(live))
    assert np.all(Qp >= Qx) and np.all(Qp <= Qx * (1 + 1e-8))
    s0, a0, Q0 = eqm._second_order(J, E, Gp, np.array([], dtype=int), w, [], Cacc, Mi)
    assert s0.shape == (2 * n,) and a0.shape == (n,) and Q0.shape == (n, n)
    assert not np.any(s0) and not np.any(a0) and not np.any(Q0)


def _R_function(n, P):
    """A smooth function of z = (xi, xi', p), one output per joint, different at every corner of the boxes below."""
    z = ca.SX.sym("z", 2 * n + P)
    xi, dxi, p = z[:n], z[n:2 * n], z[2 * n:] - 1.0
    out = [xi[j] * p[j % P] + dxi[j] * (0.3 + xi[j]) + (1 - ca.cos(xi[(j + 1) % n])) * (1 + p[0]) for j in range(n)]
    return ca.Function("R", [z], [ca.vertcat(*out)])


def test_remainder_form_by_the_size_of_its_hessian(monkeypatch):
    """n = 2 joints, P = 3 parameters: the full Hessian has n (2n + P)(2n + P + 1) / 2 = 56 entries, the one in
    (xi, p) 30.  At MAX_R_HESSIAN 56 the second-order form in all inputs, at 55 and 30 in (xi, p) with the mean
    value in xi', at 29 the mean-value form; each encloses the function at random points of a box, and the full
    form is tighter than the (xi, p) one, that one than the mean-value form, on a term made for each (the default
    4000 takes the full one)."""
    n, P = 2, 3
    z = ca.SX.sym("z", 2 * n + P)
    # dxi_0 (dxi_0 + p_0 - 1): only the full form keeps xi''s dependency; xi_1 (xi_1 + p_1 - 1): the (xi, p) one too
    f = ca.Function("R", [z], [ca.vertcat(z[2] * (z[2] + z[4] - 1), z[1] * (z[1] + z[5] - 1) + 0.1 * z[6] * z[3])])
    lo = np.concatenate([np.full(2 * n, -0.2), np.full(P, 0.9)])[:, None]
    hi = np.concatenate([np.full(2 * n, 0.2), np.full(P, 1.1)])[:, None]
    rng = np.random.default_rng(2)
    pts = lo + (hi - lo) * rng.random((2 * n + P, 200))
    vals = np.array(f.map(200)(pts))
    widths = {}
    assert isinstance(eqm._remainder_form(f, n, P), TaylorForm2) and eqm.MAX_R_HESSIAN == 4000
    for cap, kind, u in ((56, TaylorForm2, [0, 1, 2, 3, 4, 5, 6]), (55, TaylorForm2, [0, 1, 4, 5, 6]),
                         (30, TaylorForm2, [0, 1, 4, 5, 6]), (29, CentredForm, None)):
        monkeypatch.setattr(eqm, "MAX_R_HESSIAN", cap)
        form = eqm._remainder_form(f, n, P)
        assert type(form) is kind, (cap, type(form))
        if u is not None:
            assert form.u.tolist() == u and form.v.tolist() == sorted(set(range(2 * n + P)) - set(u))
        rl, rh = form.enclose(lo, hi)[:2]
        assert np.all(rl <= vals.min(1, keepdims=True)) and np.all(vals.max(1, keepdims=True) <= rh)
        widths[cap] = (rh - rl)[:, 0]
    assert widths[56][0] < 0.8 * widths[55][0] and widths[30][1] < 0.8 * widths[29][1], widths


def test_sampled_forcing_is_the_largest_at_corners_drawn():
    """max |G_p (p - p0) + R| at random corners of the tube and the box: with one joint and one parameter (8
    corners, 64 draws) exactly the largest over all corners; with two joints and two parameters (64 corners, 64
    draws) each joint's value is one of the corners' and at most their largest; a lower bound of the largest; the
    same seed the same draws, another seed others."""
    for n, P in ((1, 1), (2, 2)):
        f = _R_function(n, P)
        T = np.array([0.05, 0.2, 0.3, 0.1])[:2 * n]
        lo_p, hi_p = np.full(P, 0.8), np.full(P, 1.3)
        p0 = np.full(P, 1.0)  # R's centre (the box is not centred on it: the corners differ)
        Gp = np.array([[0.7, -0.4], [0.2, 0.9]])[:n, :P]
        got = eqm._sampled_d(f, T, lo_p, hi_p, Gp, p0, n, 0)
        assert got.shape == (n,)
        corners = []
        for c in itertools.product((-1.0, 1.0), repeat=2 * n):
            for p in itertools.product(*zip(lo_p, hi_p)):
                z = np.concatenate([np.array(c) * T, p])
                corners.append(np.abs(np.array(f(z)).ravel() + Gp @ (np.array(p) - p0)))
        corners = np.array(corners)
        assert np.all(got <= corners.max(0) * (1 + 1e-12))
        for j in range(n):
            assert np.min(np.abs(corners[:, j] - got[j])) <= 1e-12 * got[j], (j, got, corners[:, j])
        assert np.array_equal(got, eqm._sampled_d(f, T, lo_p, hi_p, Gp, p0, n, 0))  # the seed's draws
        few = [eqm._sampled_d(f, T, lo_p, hi_p, Gp, p0, n, s, k=2) for s in range(6)]
        assert np.array_equal(few[0], eqm._sampled_d(f, T, lo_p, hi_p, Gp, p0, n, 0, k=2))
        assert len({tuple(x) for x in few}) > 1
        if n == 1:
            assert got[0] == pytest.approx(corners.max(), rel=1e-12)
            assert np.sum(corners[:, 0] >= 0.999 * got[0]) == 1  # (one corner holds the largest)


# ------------------------------------------------------------------ the driver, with the remainder set by hand

class _Fake:
    """An enclosure [-v, v] with v = rule(the box's half-widths), in place of R's form or the inertia's change."""

    def __init__(self, f, rule, budget=None):
        self.n_out, self.rule, self.budget = int(f.size1_out(0)), rule, budget

    def enclose(self, lo, hi):
        if self.budget is not None:
            self.budget.used += 1.0
        v = np.broadcast_to(np.asarray(self.rule(0.5 * (hi - lo)[:, 0]), dtype=float), (self.n_out,))[:, None]
        return -v, v


@pytest.fixture
def fake(monkeypatch, pend):
    """certify_equilibrium on the nominal pendulum at 0.3 (single tube only) with R's enclosure and the inertia's
    change set by hand."""
    robot, d = pend
    ref = ReferenceEnclosure(_spec([0.3]), d, 10.0)

    def run(R, Q=lambda h: 0.0, budget=None, unc=None, **kw):
        monkeypatch.setattr(eqm, "_remainder_form", lambda f, n, P: _Fake(f, R, budget))
        monkeypatch.setattr(eqm, "CentredForm", lambda f, **k: _Fake(f, Q))
        kw.setdefault("windows", 0)
        return eqm.certify_equilibrium(d, "taylor_pd", unc or Uncertainty(), ref, budget=budget or 30.0, **kw)

    return run


_GRIDS: dict = {}


def _grid_linear(pend, q=0.3):
    """(cached) _grid_of."""
    key = (id(pend[1]), q)
    if key not in _GRIDS or _GRIDS[key][0] is not pend[1]:
        _GRIDS[key] = (pend[1], _grid_of(pend, q))
    return _GRIDS[key][1]


def _grid_of(pend, q):
    """The centre plant's J (central differences) on a fine expm grid: sup |e^{J t} (-x*)|, sup |x* + e^{J t}
    (-x*)|, int |e^{J t} E| dt, int |[-K_P, -K_D] e^{J t} E| dt, sup |[-K_P, -K_D] e^{J t} x*| and sup |[-K_P, -K_D]
    e^{J t}| (entrywise), e* from scipy."""
    robot, d = pend
    plant = Plant(robot, d, [q], np.ones(1))
    es = plant.rest()
    xs = np.concatenate([es, [0.0]])
    KP, KD, M0 = _linear(plant, es)
    Mi = np.linalg.inv(M0)
    J = np.block([[np.zeros((1, 1)), np.eye(1)], [-Mi @ KP, -Mi @ KD]])
    E = np.vstack([np.zeros((1, 1)), Mi])
    C = np.hstack([-KP, -KD])
    dt = 2e-4
    step = sla.expm(J * dt)
    X, sup, sup_e, l1, l1a, acc, accX = np.eye(2), np.zeros(2), np.zeros(2), np.zeros(2), 0.0, 0.0, np.zeros(2)
    for _ in range(15000):
        sup, sup_e = np.maximum(sup, np.abs(X @ -xs)), np.maximum(sup_e, np.abs(xs - X @ xs))
        l1, l1a = l1 + np.abs(X @ E)[:, 0] * dt, l1a + float(np.abs(C @ X @ E)[0, 0]) * dt
        acc, accX = max(acc, float(np.abs(C @ X @ xs)[0])), np.maximum(accX, np.abs(C @ X)[0])
        X = step @ X
    return es, sup, sup_e, l1, l1a, (acc, accX)


def test_a_constant_remainder_gives_the_linear_loops_bound_after_the_growth_rule(fake, pend):
    """R enclosed as 0.5 N m whatever the tube, no inertia change: the first tube (the start's transient, inflated)
    is too small, the next is the last bound times 1 + inflate (plus 1e-12) where that is larger, and it closes
    there on xi_bar = sup |e^{J t} (-x*)| + 0.5 int |e^{J t} E| dt and |e| <= the smaller of |x*| + xi_bar and sup |x*
    + e^{J t} (-x*)| + 0.5 int |e^{J t} E| (expm on a fine grid: at or above it, within 2%); d_upper is R; the record
    of each step; one iteration fewer is the iteration limit; inflate 0.5 scales the first tube alone."""
    es, sup, sup_e, l1, _, _ = _grid_linear(pend)
    r = fake(lambda h: 0.5)
    assert r.ok, r.reason
    its = r.iterations
    assert len(its) == 2 and all(it["R_upper"] == [0.5] and it["R_upper_max"] == 0.5 for it in its)
    assert all(it["inertia_change"] < 1e-12 and it["loop_gain"] < 1e-12 for it in its)
    A0, B0 = np.array(its[0]["assumed"]), np.array(its[0]["bound"])
    start = (A0 - 1e-9) / 1.15
    assert np.all(start >= sup * (1 - 1e-9)) and np.all(start <= 1.01 * sup), (start, sup)
    assert np.all(B0 >= A0) and np.array_equal(its[1]["assumed"], np.maximum(A0, B0 * 1.15 + 1e-12))
    want = sup + 0.5 * l1
    assert np.all(r.xi_bound >= want * (1 - 1e-9)) and np.all(r.xi_bound <= 1.02 * want), (r.xi_bound, want)
    e_want = np.minimum(np.abs([es[0], 0.0]) + want, sup_e + 0.5 * l1)
    got = np.concatenate([r.tracking_bound, r.velocity_bound])
    assert np.all(got >= e_want * (1 - 1e-9)) and np.all(got <= 1.02 * e_want), (got, e_want)
    assert r.d_upper[0] == pytest.approx(0.5, rel=1e-9) and r.d_upper[0] >= 0.5
    assert 0 < r.d_lower[0] < 0.01  # the true R at the tube's corners (the fake is only R's enclosure)
    assert np.all(r.first_order == 0) and r.e_star[0] == pytest.approx(es[0], rel=1e-9)
    one = fake(lambda h: 0.5, max_iter=1)
    assert one.outcome is Outcome.OPEN and one.reason == "no self-consistent tube after 1 iterations"
    assert len(one.iterations) == 1 and one.first_order is not None and one.slowest_pole < 0
    wide = fake(lambda h: 0.5, inflate=0.5)
    assert np.allclose((np.array(wide.iterations[0]["assumed"]) - 1e-9) / 1.5, (A0 - 1e-9) / 1.15, rtol=1e-12)
    assert np.array_equal(wide.iterations[1]["assumed"], np.maximum(wide.iterations[0]["assumed"], B0 * 1.5 + 1e-12))
    assert np.allclose(wide.xi_bound, r.xi_bound, rtol=1e-12)


def test_the_failures_of_the_iteration_say_why(fake, pend):
    """A remainder growing with the tube (500 N m per rad): the bound / assumed ratio does not fall, it stops on the
    third step and gives that step's ratio; the inertia's change 2 (whatever the tube): the loop gain 2 (1 + L_acc)
    is not below 1 on the first tube (L_acc by expm on a grid), with no growth to report; a change growing with the
    tube and a remainder too: it fails on the third, after the growth of the first two steps; a NaN enclosure of R
    or of the inertia's change is no enclosure."""
    _, _, _, _, l1a, _ = _grid_linear(pend)
    r = fake(lambda h: 500.0 * h[0])
    its = r.iterations
    ratio = float(np.max(np.array(its[-1]["bound"]) / np.array(its[-1]["assumed"])))
    assert r.outcome is Outcome.OPEN and len(its) == 3 and r.e_star is not None
    assert r.reason == ("no self-consistent tube: the bound grows with the tube it assumes (last step: bound / "
                        f"assumed = {ratio:.3g})"), r.reason
    assert ratio > 10
    r = fake(lambda h: 0.5, lambda h: 2.0)
    gain = r.iterations[0]["loop_gain"]
    assert gain == pytest.approx(2.0 * (1.0 + l1a), rel=0.02) and gain >= 2.0 * (1.0 + l1a) * (1 - 1e-6)
    assert r.reason == ("the inertia's change over the tube and the box, ||(M - M0) M0^-1||_inf <= 2, times the "
                        f"loop's inertia-torque gain is not below 1 (spectral radius about {gain:.3g})")
    assert len(r.iterations) == 1 and "bound" not in r.iterations[0]
    assert r.iterations[0]["inertia_change"] == pytest.approx(2.0, rel=1e-12) and r.iterations[0]["R_upper"] == [0.5]
    r = fake(lambda h: 0.5 + 20.0 * h[0], lambda h: 10.0 * h[0])
    its = r.iterations
    grew = [float(np.max(np.array(it["bound"]) / np.array(it["assumed"]))) for it in its[:-1]]
    assert len(its) == 3 and its[2]["inertia_change"] == pytest.approx(10.0 * its[2]["assumed"][0], rel=1e-9)
    assert r.reason == ("the inertia's change over the tube and the box, ||(M - M0) M0^-1||_inf <= "
                        f"{its[2]['inertia_change']:.3g}, times the loop's inertia-torque gain is not below 1 (spectral "
                        f"radius about {its[2]['loop_gain']:.3g}), after the tube grew by {grew[0]:.3g}x, {grew[1]:.3g}x "
                        f"(the remainder over each tube larger than the loop absorbs: R up to {its[0]['R_upper_max']:.3g} "
                        "N m on the first)"), r.reason
    assert its[0]["R_upper_max"] == pytest.approx(0.5 + 20.0 * its[0]["assumed"][0], rel=1e-12)
    for R, Q in ((lambda h: np.nan, lambda h: 0.0), (lambda h: 0.5, lambda h: np.inf)):
        r = fake(R, Q)
        assert r.outcome is Outcome.OPEN and r.iterations == []
        assert r.reason == "the remainder could not be enclosed over the tube (the plant's expressions over the box)"


def test_a_budget_spent_during_the_iteration_is_its_own_outcome(fake):
    """A work allowance of half a unit, one unit charged per enclosure of R: the first step runs, the second finds
    the budget spent (a BUDGET outcome, not OPEN, with the step recorded); the same from the start with 1e-9 s."""
    b = Budget(1e6, work=0.5)
    r = fake(lambda h: 0.5, budget=b)
    assert r.outcome is Outcome.BUDGET and not r.ok and len(r.iterations) == 1
    assert r.reason.startswith("the budget of 1e+06 s of CPU time was spent (") or r.reason.startswith(
        "the budget of 1e+06 s was spent (")
    assert r.reason.endswith(" s elapsed) during the equilibrium certificate's iteration"), r.reason
    assert r.e_star is not None and r.slowest_pole < 0 and 0 <= r.seconds < 60
    r = fake(lambda h: 0.5, budget=Budget(1e-9))
    assert r.outcome is Outcome.BUDGET and r.iterations == [] and r.reason.endswith("certificate's iteration")


# ------------------------------------------------------------------ refusals

def _refused(r, outcome, reason, timed=True):
    assert r.outcome is outcome and not r.ok and r.reason == reason, (r.outcome, r.reason)
    assert r.tracking_bound is None and r.xi_bound is None and (0 < r.seconds < 60 if timed else r.seconds == 0)


def test_refusals_of_what_is_not_a_set_point(pend, tmp_path):
    """A sine, a CSV reference (even a constant one: not in closed form), a hull that moves, a constant reference
    with a velocity or an acceleration: not applicable, each with its reason; a sine of amplitude 0 is a set-point
    (at q_l) and certifies."""
    robot, d = pend
    unc = Uncertainty(mass=0.1)
    not_constant = "the equilibrium certificate is for a constant reference (a set-point) in closed form"
    _refused(eqm.certify_equilibrium(d, "taylor_pd", unc, ReferenceEnclosure("sine:0.3,2", d, 4.0)),
             Outcome.NOT_APPLICABLE, not_constant, timed=False)
    csv = tmp_path / "still.csv"
    csv.write_text("t,q1\n" + "".join(f"{0.01 * k:.2f},0.3\n" for k in range(400)))
    _refused(eqm.certify_equilibrium(d, "taylor_pd", unc, ReferenceEnclosure(f"csv:{csv}", d, 3.0)),
             Outcome.NOT_APPLICABLE, not_constant, timed=False)
    base = ReferenceEnclosure(_spec([0.3]), d, 4.0)

    def fake_ref(lo, hi):
        return SimpleNamespace(sym=base.sym, period=None, n=1, between=lambda a, b, alpha=1.0: (
            np.array(lo, dtype=float)[:, None], np.array(hi, dtype=float)[:, None]))

    _refused(eqm.certify_equilibrium(d, "taylor_pd", unc, fake_ref([0.3, 0, 0], [0.31, 0, 0])),
             Outcome.NOT_APPLICABLE, not_constant, timed=False)
    moving = "the reference is constant but has a velocity or acceleration: not a set-point"
    for v in ([0.3, 0.2, 0.0], [0.3, 0.0, -0.1]):
        _refused(eqm.certify_equilibrium(d, "taylor_pd", unc, fake_ref(v, v)), Outcome.NOT_APPLICABLE, moving,
                 timed=False)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), fake_ref([0.3, 0, 0], [0.3, 0, 0]), windows=0)
    r0 = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), base, windows=0)
    assert r.ok and np.array_equal(r.tracking_bound, r0.tracking_bound)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("sine:0,2", d, 4.0), windows=0)
    assert r.ok and np.all(r.tracking_bound < 1e-9)  # q_l = 0 is the design point: the Taylor law is exact there


def test_refusals_of_a_loop_with_no_stable_rest_point(monkeypatch):
    """The pendulum under weak gains (K1 = 4, K2 = 4): at q_d = 1 no rest point is found (the residual given), at
    q_d = 2 the rest point (scipy's from there) is unstable, the eigenvalue given is the plant's own; an inertia
    not affine in the parameters is not applicable; an inertia too ill-conditioned to invert is refused."""
    robot = load_robot("pendulum1")
    d = make_design(robot, "operating_point", [4.0], [4.0])
    unc = Uncertainty(mass=0.1)
    r = eqm.certify_equilibrium(d, "taylor_pd", unc, ReferenceEnclosure(_spec([1.0]), d, 4.0))
    assert r.outcome is Outcome.OPEN and r.e_star is None and 0 <= r.seconds < 60
    assert r.reason.startswith("no rest point of the loop near the set-point was found (Newton on the centre plant "
                               "did not converge: residual "), r.reason
    res = float(r.reason.split("residual ")[1].split(" N m")[0])
    assert res > 1e-3 and r.reason.endswith(" N m)")
    r = eqm.certify_equilibrium(d, "taylor_pd", unc, ReferenceEnclosure(_spec([2.0]), d, 4.0))
    plant = Plant(robot, d, [2.0], np.ones(1))
    x = np.concatenate([r.e_star, [0.0]])
    assert np.max(np.abs(plant.rhs(x))) < 1e-9  # a rest point of the plant's loop
    pole = float(np.max(np.linalg.eigvals(plant.jac(x)).real))
    assert pole > 0.5 and r.slowest_pole == pytest.approx(pole, rel=1e-6)
    _refused(r, Outcome.OPEN, f"the loop linearized at its rest point is not stable (an eigenvalue with real part "
             f"{r.slowest_pole:.3g} 1/s)")
    dp = eqm.law_parts

    def not_affine(*a):
        p = dp(*a)
        return dataclasses.replace(p, M=p.M * (1 + (p.par[0] - 1) ** 2))

    monkeypatch.setattr(eqm, "law_parts", not_affine)
    r = eqm.certify_equilibrium(d, "taylor_pd", unc, ReferenceEnclosure(_spec([0.3]), d, 4.0))
    _refused(r, Outcome.NOT_APPLICABLE, "the inertia is not affine in the uncertain parameters")
    assert r.e_star is not None and abs(r.e_star[0]) > 1e-4
    monkeypatch.setattr(eqm, "law_parts", dp)
    # (the design refuses an inertia of condition above 1e8 first: the check is reached by hand)
    nm = eqm._neumann
    monkeypatch.setattr(eqm, "_neumann", lambda W: None if W.shape == (1, 1) and W[0, 0] < 1e-6 else nm(W))
    r = eqm.certify_equilibrium(d, "taylor_pd", unc, ReferenceEnclosure(_spec([0.3]), d, 4.0))
    _refused(r, Outcome.OPEN, "the inertia at the rest point is too ill-conditioned to invert in floating point")
    assert r.e_star is not None


# ------------------------------------------------------------------ the windowed form: when it runs, what is kept

@pytest.fixture
def windowed(monkeypatch):
    """equilibrium_windows.windowed_tube replaced by a stand-in recording its arguments: it closes with |e| bounded
    by ``scale`` times ``single`` (the single tube's bound), or fails (``budget``: by its budget)."""
    def install(ok, single=None, scale=1.0, budget=False):
        calls = []

        def wt(**kw):
            calls.append(kw)
            n = kw["n"]
            info = {"iterations": [{"assumed": [9.0] * (2 * n), "bound": [8.0] * (2 * n)}]}
            if ok:
                e = scale * np.asarray(single)
                info.update(e_bound=e, de_bound=2 * e, rho_upper=np.full(n, 0.25),
                            xi_bound=np.concatenate([e, 2 * e]) * 0.9, first=np.full(2 * n, 1e-4),
                            windows=[0.0, 0.1, 1.0])
            if budget:
                info["budget"] = True
            return ok, "the windowed reason", info

        monkeypatch.setattr(eqm, "windowed_tube", wt)
        return calls

    return install


def test_the_windowed_form_runs_where_the_single_tube_fails_or_to_tighten(pend, fake, windowed):
    """windows = 0 never runs it; a closed single tube does not, unless ``tighten``: then the windowed bound is kept
    where its joints' ratios to the single one sum below n (0.5 n here), the single one at n or above (a tie) or where
    the windowed form fails, with both arguments' steps recorded.  Where the single tube fails, the windowed result
    (every field from it: |e|, |e'|, the tube, d = |G_p| w + its rest, d's sampled value at its tube) or its reason
    after the single tube's, or a BUDGET outcome.  It is handed the start box, the windows and 0.6 of the budget
    left."""
    robot, d = pend
    ref = ReferenceEnclosure(_spec([0.3]), d, 10.0)
    base = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ref, windows=0)
    calls = windowed(True, base.tracking_bound, 0.5)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ref, windows=5)
    assert not calls and r.ok and r.windows is None and np.array_equal(r.tracking_bound, base.tracking_bound)
    B = Budget(100.0)
    x0 = np.array([1e-3, 2e-3])
    box = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ref, windows=0, x0_box=x0)
    calls = windowed(True, box.tracking_bound, 0.5)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ref, windows=5, tighten=True, x0_box=x0, budget=B)
    kw = calls[0]
    assert len(calls) == 1 and kw["windows"] == 5 and np.array_equal(kw["x0"], x0) and kw["n"] == 1 and kw["P"] == 0
    assert np.array_equal(kw["es"], box.e_star) and kw["neumann"] is eqm._neumann
    assert kw["budget"].start == B.start and 0.6 * 100 * 0.95 < kw["budget"].seconds <= 0.6 * 100 + 5
    assert r.ok and r.windows == [0.0, 0.1, 1.0] and r.reason == "" and 0 < r.seconds < 60
    assert np.allclose(r.tracking_bound, 0.5 * box.tracking_bound, rtol=1e-15)
    assert np.allclose(r.velocity_bound, box.tracking_bound, rtol=1e-15)
    assert np.allclose(r.xi_bound, [0.45 * box.tracking_bound[0], 0.9 * box.tracking_bound[0]], rtol=1e-15)
    assert np.all(r.first_order == 1e-4) and 0.25 <= r.d_upper[0] <= 0.25 * (1 + 1e-12) and 0 < r.d_lower[0] <= 0.25
    assert len(r.iterations) == len(box.iterations) + 1 and r.iterations[-1]["argument"] == "windowed"
    assert "argument" not in r.iterations[0] and r.e_star[0] == box.e_star[0] and r.slowest_pole < 0
    for scale in (1.0, 1.5):
        windowed(True, base.tracking_bound, scale)
        r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ref, windows=5, tighten=True)
        assert r.ok and r.windows is None and np.array_equal(r.tracking_bound, base.tracking_bound)
        assert len(r.iterations) == len(base.iterations) + 1 and r.iterations[-1]["argument"] == "windowed"
        assert np.array_equal(r.xi_bound, base.xi_bound) and 0 <= r.seconds < 60
    windowed(False)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ref, windows=5, tighten=True)
    assert r.ok and r.windows is None and np.array_equal(r.tracking_bound, base.tracking_bound)
    assert len(r.iterations) == len(base.iterations) + 1
    # the single tube failing (R not enclosed)
    nan = "the remainder could not be enclosed over the tube (the plant's expressions over the box)"
    windowed(True, base.tracking_bound, 3.0)
    r = fake(lambda h: np.nan, windows=5)
    assert r.ok and r.windows == [0.0, 0.1, 1.0] and np.allclose(r.tracking_bound, 3 * base.tracking_bound)
    assert r.reason == "" and 0 < r.seconds < 60
    windowed(False)
    r = fake(lambda h: np.nan, windows=5)
    assert r.outcome is Outcome.OPEN and r.reason == f"{nan}; per time window: the windowed reason"
    assert r.iterations[-1]["argument"] == "windowed" and r.e_star is not None
    windowed(False, budget=True)
    r = fake(lambda h: np.nan, windows=5)
    assert r.outcome is Outcome.BUDGET and r.reason == "the windowed reason" and len(r.iterations) == 1
    assert 0 <= r.seconds < 60 and r.slowest_pole < 0
    calls = windowed(False)
    r = fake(lambda h: np.nan, windows=0)
    assert not calls and r.reason == nan


def test_the_windowed_form_is_handed_the_loop_and_adds_the_parameters_push(pend, windowed):
    """Under mass=0.1 (parameters: the mass scale, live, and the payload, fixed at 0) the windowed form is handed the
    plant's loop: K_P, K_D, G_p (central differences), M0 and its inverse, J and E, e* (scipy), the box and its
    centre, g and M over (xi, xi', p) (equal to the plant's at a point), the rounding terms, M_10 = M0 (the inertia
    linear in its scale), Qp = w, the Neumann bound and the budget; its d bound is |G_p| w plus the rest's forcing
    it reports."""
    robot, d = pend
    calls = windowed(True, np.array([0.005]), 2.0)
    B = Budget(50.0)
    r = _certify(pend, [0.3], 0.1, max_iter=0, windows=3, budget=B)
    kw = calls[0]
    plant = Plant(robot, d, [0.3], np.ones(1))
    es = plant.rest()
    KP, KD, M0 = _linear(plant, es)
    Gp = _gp(robot, d, [0.3], es)
    # (the payload, fixed at 0, is not live: its half-width rounded up is 5e-324, but its box has no width)
    assert kw["n"] == 1 and kw["P"] == 2 and kw["live"].tolist() == [0] and kw["windows"] == 3
    for k, want in (("KP", KP), ("KD", KD), ("M0", M0), ("Mi", np.linalg.inv(M0)), ("es", es)):
        assert np.allclose(kw[k], want, rtol=1e-6, atol=1e-12), (k, kw[k], want)
    assert np.allclose(kw["Gp"][:, :1], Gp, rtol=1e-6) and kw["Gp"].shape == (1, 2)
    J = np.block([[np.zeros((1, 1)), np.eye(1)], [-np.linalg.solve(M0, KP), -np.linalg.solve(M0, KD)]])
    assert np.allclose(kw["J"], J, rtol=1e-6) and np.allclose(kw["E"], [[0.0], [1.0 / M0[0, 0]]], rtol=1e-9)
    assert np.array_equal(kw["x0"], [0.0, 0.0]) and np.array_equal(kw["p0"], [1.0, 0.0])
    assert np.array_equal(kw["lo_p"], [0.9, 0.0]) and np.array_equal(kw["hi_p"], [1.1, 0.0])
    gz = ca.Function("gz", [kw["xi"], kw["dxi"], kw["pars"]], [kw["g_z"], kw["M_z"]])
    xi = np.array([0.01, -0.02])
    g_at, M_at = (np.array(v, dtype=float).ravel() for v in gz(xi[:1], xi[1:], [1.05, 0.0]))
    other = Plant(robot, d, [0.3], np.full(1, 1.05))
    assert np.allclose(g_at, other.g(np.concatenate([es, [0.0]]) + xi), rtol=1e-9)
    assert np.allclose(M_at, np.array(other.loop.M([0.3] - es - xi[:1])).ravel(), rtol=1e-12)
    assert kw["inv_res"].shape == (1, 1) and 0 <= kw["inv_res"][0, 0] < 1e-14
    assert kw["J_res"].shape == (1, 2) and np.all(kw["J_res"] >= 0) and np.all(kw["J_res"] < 1e-10)
    assert M0[0, 0] * (1 - 1e-9) <= kw["M0p"][0, 0] <= M0[0, 0] * (1 + 1e-9)
    assert len(kw["Mk0"]) == 1 and np.allclose(kw["Mk0"][0], M0, rtol=1e-9)
    assert kw["Qp"].shape == (1, 1) and 0.1 <= kw["Qp"][0, 0] <= 0.1 * (1 + 1e-8)
    assert kw["neumann"] is eqm._neumann and kw["budget"].start == B.start and kw["budget"].seconds < 50
    push = np.abs(Gp) @ [0.1]
    assert r.ok and r.d_upper[0] == pytest.approx(push[0] + 0.25, rel=1e-6) and r.d_upper[0] > 0.25
    assert r.d_lower[0] <= r.d_upper[0]


def test_the_inertia_change_multiplies_the_inertia_torques(fake, pend):
    """Under mass=0.1 with R enclosed as 0 and the inertia's change as c = 0 or 0.05 (|Qq| = c (1 + w)): the rest's
    forcing is N (Qp A + |Qq| B) (N = 1 / (1 - W) for one joint, W the loop gain recorded), Qp = 0.1 (the
    pendulum's inertia is linear in its mass scale), A = the inertia torques of the start and of the second-order
    push, B = A + that of the first-order push.  A is sup |[-K_P, -K_D] e^{J t} x*| (expm grid) + w |G_p| w and B - A
    is |G_p| w (the pushes' torques at t = 0, G_p by central differences), each at or above and within 2%; a start
    box x0 adds sup_t |[-K_P, -K_D] e^{J t}| x0 to A.  The tube is the start's sup |e^{J t} (-x*)| + the first-order
    push + the second-order one (DOP853) + int |e^{J t} E| times the rest's forcing (within 2%)."""
    robot, d = pend
    unc = Uncertainty(mass=0.1)
    es, sup, _, l1, _, (acc_start, acc_X) = _grid_linear(pend)
    push = float(np.abs(_gp(robot, d, [0.3], es))[0, 0]) * 0.1
    drive, gains, runs = [], [], []
    for c in (0.0, 0.05):
        r = fake(lambda h: 0.0, lambda h, c=c: c, unc=unc)
        assert r.ok, r.reason
        gains.append(r.iterations[-1]["loop_gain"])
        drive.append((r.d_upper[0] - push) * (1.0 - gains[-1]))
        runs.append(r)
    # the tube: the start's transient + the first- and second-order pushes + the rest's response; the second-order
    # response integrated by DOP853 (M0 xi2'' + K_D xi2' + K_P xi2 = -dp M0 xi1'', M_10 = M0) at dp = +-w
    KP, KD, M0 = (float(x[0, 0]) for x in _linear(Plant(robot, d, [0.3], np.ones(1)), es))
    Gp = float(_gp(robot, d, [0.3], es)[0, 0])
    second = np.zeros(2)
    for dp in (-0.1, 0.1):
        def f(t, x, dp=dp):
            a1 = (Gp * dp - KD * x[1] - KP * x[0]) / M0
            return [x[1], a1, x[3], (-KD * x[3] - KP * x[2] - dp * M0 * a1) / M0]

        X = solve_ivp(f, (0, 2.0), np.zeros(4), method="DOP853", rtol=1e-11, atol=1e-14,
                      t_eval=np.linspace(0, 2.0, 4001)).y
        second = np.maximum(second, np.abs(X[2:]).max(1))
    r = runs[0]
    want = sup + r.first_order + second + l1 * (r.d_upper[0] - push)
    assert np.all(r.xi_bound >= want * (1 - 1e-4)) and np.all(r.xi_bound <= 1.02 * want), (r.xi_bound, want)
    cq = 0.05 * (1 + 0.1)  # c in M(q; p0) - M0 and in M_1(q) - M_10, the latter times w
    assert gains[1] == pytest.approx((0.1 + cq) / 0.1 * gains[0], rel=1e-6)  # W = (Qp + |Qq|)(1 + L_acc)
    Qp = 0.1
    A = drive[0] / Qp
    B = (drive[1] - Qp * A) / cq
    a_want = acc_start + 0.1 * push  # the second-order push's torque -dp M_10 xi1'' is w |G_p| w at t = 0
    assert a_want * (1 - 1e-6) <= A <= 1.02 * a_want, (A, a_want)
    # from a start box x0: A grows by the box's inertia torque, sup_t |[-K_P, -K_D] e^{J t}| x0 entrywise
    x0 = np.array([0.01, 0.05])
    r = fake(lambda h: 0.0, unc=unc, x0_box=x0)
    box = (r.d_upper[0] - push) * (1.0 - r.iterations[-1]["loop_gain"]) / Qp - A
    assert acc_X @ x0 * (1 - 1e-6) <= box <= 1.02 * acc_X @ x0, (box, acc_X @ x0)
    assert push * (1 - 1e-6) <= B - A <= 1.02 * push, (B - A, push)
