"""The continuous small-gain certificate's closed loop (certify/closed_loop.py) against independent computations
(issue 25, item 5), fast enough for mutmut to run once per mutant.

The oracle plant is built apart from the module: a concrete :class:`Robot` per parameter vector (payload_robot:
the link masses scaled, the payload merged into the last link by the parallel-axis theorem, the extra viscous
friction added by hand), its inertia read column by column from its inverse dynamics (tau(q, 0, e_i) - tau(q, 0,
0)) and solved by numpy; the loop's gains are the design's -Lambda2, -Lambda1 (or eq. 11 by hand for given gains).
Against it: every law of the registry rebuilt from law_parts (A_hat v + rho is the law's torque, at a moving
operating point so that every term of rho is live); ClosedLoop's numeric functions (M, A_hat - M, rho - h, the
torque, eta, the parameter parts by finite differences, which joints M depends on); [eta] and [u] of enclose
containing eta and u at corners and random points of reference, error and parameter boxes, the box of q and dq it
hands the solve, and the enclosures not much wider than what the corners reach on small boxes; the inertia solve
with its extra torque, its bisection (the pieces' count, its budget to the piece, NaN beyond it, also when some
pieces passed, and for a box with no axis to split) and its entrywise fallback (Coulomb friction, parameters);
the bisection's axis (the joint of largest width times scaled |dM/dq_j|, by central differences); sample_eta
against eta at the boxes' centres; the reference's slabs against the sine and the set-point by hand and a CSV
reference's sampled hull by hand; and every refusal with its message.

Before this file (mutmut on every third mutant of the module, 546 of 1625, with the fast files that reach it:
test_containment, test_mutation_small_gain, test_interval_linalg, test_mutation_tube) 302 were killed, 118
survived and 126 had no test at all (with_phase, _split, the entrywise solve, _centred).  Alive: the box of dq
handed to the solve with its upper end lowered, the torque's box at dq_d + de, the dq generators' centre and
radius, the inertia's lower generators used for both ends; the Taylor laws' -A ddq_l and D (dq - dq_l) (an
operating point at rest hides them), the viscous parameters dropped, eta of the nominal plant (ud dropped); the
refusal of a plant not affine in its parameters reduced to one of its two tests; the parameter parts, never
built; the solve's budget (none, counted from 1, never reached, reached one piece early, a failure returning
None, NaN for one box made NaN for all); every branch a smooth plant never takes (the entrywise solve, rho - h
with Coulomb friction); the sampled reference's whole hull, its kind and period; the alpha scaling (its sign,
its centre, skipped); alpha lost by slabs(None); as_dict's keys; the default of sample_eta.

With this file (the same 546, this file and those four): 510 killed (93.4 %), 36 alive, 31 of them equivalent:
names of CasADi symbols and Functions (12); numpy inferring any negative dimension of a reshape; a third, unused
list element; an unused third slice element; a float dtype dropped for a float input; the generator filter keeping
generators of zero width or zero matrices, which add nothing (7; one of them, the inertia's generator dropped when
only one of its bounds is nonzero and A_hat - M and rho - h do not depend on it, needs bounds no plant here has);
dim's initial value, always overwritten (3); 1e-300 subtracted from a diagonal of order 1; einsum's letters in upper
case; the parameters' count read from their upper bounds; a sampled reference without q_l (only the closed-form
sine uses it); dt / 3 for dt / 2 at the grid's end.  The 5 others weaken no guarantee: the default budget of
pieces 2 K + 65 for 2 K + 64, and the bisection's axis (the joints' share with n parameters' shares added, M's diagonal
at another centre, the parameters scaled or negated): 510 of the 515 non-equivalent mutants killed (99.0 %)."""

from __future__ import annotations

import dataclasses
import itertools

import casadi as ca
import numpy as np
import pytest

import rfl_codegen.certify.closed_loop as CL
from rfl_codegen import load_robot
from rfl_codegen.certify.closed_loop import ClosedLoop, LawParts, ReferenceEnclosure, SolveStats, intended_AK, law_parts
from rfl_codegen.certify.interval.function import CentredForm
from rfl_codegen.control.design import Design, given_design, make_design
from rfl_codegen.control.gains import design_gains
from rfl_codegen.control.laws import controller_function
from rfl_codegen.control.linearize import linearize
from rfl_codegen.control.registry import CONTROLLERS, REGISTRY, TAYLOR_CONTROLLERS
from rfl_codegen.errors import DesignError
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, parse_uncertainty, payload_robot

Q_L, DQ_L, DDQ_L = np.array([0.3, -0.4]), np.array([0.5, -0.7]), np.array([1.1, 0.9])
L1, L2 = np.array([[24.0, 2.0], [-1.0, 30.0]]), np.array([[144.0, 5.0], [3.0, 225.0]])
UNCS = ["", "mass=0.2,payload=0.3"]


def _moving_design(robot):
    """A design at a moving operating point (dq_l, ddq_l nonzero: every term of the Taylor laws' rho is live),
    gains from Lambda1, Lambda2 with off-diagonal entries."""
    gains = {c: design_gains(linearize(robot, Q_L, DQ_L, DDQ_L, model=REGISTRY[c].model), L1, L2)
             for c in TAYLOR_CONTROLLERS}
    return Design(robot, Q_L.copy(), L1, L2, gains)


@pytest.fixture(scope="module")
def chain():
    return Robot(random_spec(2, seed=3, prismatic=False, friction=False))


@pytest.fixture(scope="module")
def viscous_chain():
    """The chain with viscous friction on both joints and Coulomb friction on the second (rho - h not smooth)."""
    r = Robot(random_spec(2, seed=3, prismatic=False, friction=False))
    s = r.spec
    js = (dataclasses.replace(s.joints[0], viscous=0.2), dataclasses.replace(s.joints[1], viscous=0.1, coulomb=0.3))
    return Robot(dataclasses.replace(s, joints=js, name="chain_friction"))


@pytest.fixture(scope="module")
def design(chain):
    return _moving_design(chain)


_LOOPS: dict = {}


def _cached(cache, design, key, make):
    """cache[(id(design), key)], kept with the design itself (so that its id cannot be reused by another)."""
    k = (id(design), key)
    if k not in cache or cache[k][0] is not design:
        cache[k] = (design, make())
    return cache[k][1]


def _loop(design, ctrl, unc):
    return _cached(_LOOPS, design, (ctrl, unc), lambda: ClosedLoop(design, ctrl, parse_uncertainty(unc)))


# ------------------------------------------------------------------ the oracle plant

_PLANTS: dict = {}


def _plant(robot, par):
    """(plant, c): the concrete robot for par = (s_1..s_n, m_p[, c_1..c_n]) and its extra viscous friction."""
    n = robot.n
    par = np.asarray(par, dtype=float)
    key = (robot.name, tuple(par))
    if key not in _PLANTS:
        if par.size == 0:
            _PLANTS[key] = (robot, np.zeros(n))
        else:
            c = par[n + 1:] if par.size > n + 1 else np.zeros(n)
            _PLANTS[key] = (payload_robot(robot, par[:n], float(par[n])), c)
    return _PLANTS[key]


def _Mh(robot, par, q, dq):
    """M(q) and h(q, dq) = C dq + G + friction of the plant, from its inverse dynamics alone."""
    plant, c = _plant(robot, par)
    n = robot.n
    tau = plant.dynamics.f_tau
    z = np.zeros(n)
    t0 = np.array(tau(q, z, z)).ravel()
    M = np.column_stack([np.array(tau(q, z, np.eye(n)[i])).ravel() - t0 for i in range(n)])
    h = np.array(tau(q, dq, z)).ravel() + c * dq
    return M, h


_LAWS: dict = {}


def _law(design, ctrl):
    return _cached(_LAWS, design, ctrl, lambda: controller_function(design, ctrl))


def _eta(design, ctrl, robot, par, qd, dqd, ddqd, e, de):
    """eta = K1 e + K2 de - ddq_d + ddq of the plant under the law, K = [-Lambda2, -Lambda1] (a lambdas design)."""
    q, dq = qd - e, dqd - de
    u = np.array(_law(design, ctrl)(q, dq, qd, dqd, ddqd)).ravel()
    M, h = _Mh(robot, par, q, dq)
    ddq = np.linalg.solve(M, u - h)
    return -design.lambda2 @ e - design.lambda1 @ de - ddqd + ddq, u


def _params(plo, phi, rng, k):
    """k parameter vectors, alternately vertices of the box and interior points, drawn from a fixed pool per box
    (its vertices and four interior points: each plant is built once)."""
    P = plo.size
    verts = [plo + np.array(b) * (phi - plo) for b in itertools.product([0.0, 1.0], repeat=P)]
    inner = [plo + w * (phi - plo) for w in np.random.default_rng(P).random((4, P))]
    return [(verts if i % 2 == 0 else inner)[int(rng.integers(len(verts) if i % 2 == 0 else 4))] for i in range(k)]


# ------------------------------------------------------------------ intended_AK


def test_intended_AK_is_the_designed_loop(design, chain):
    n = 2
    want = np.block([[np.zeros((n, n)), np.eye(n)], [-L2, -L1]])
    for ctrl in CONTROLLERS:
        AK = intended_AK(design, ctrl)
        assert AK.shape == (4, 4)
        assert np.array_equal(AK[:n], want[:n]), ctrl  # [0, I] exactly
        assert np.allclose(AK, want, rtol=1e-10, atol=1e-9), ctrl
    # given gains (not from the Lambdas): eq. (11) by hand for each Taylor variant's own linear model; computed
    # torque keeps the Lambdas
    Kp, Kd = np.array([[90.0, 4.0], [-3.0, 70.0]]), np.array([[9.0, 1.0], [0.5, 8.0]])
    g = given_design(chain, Kp, Kd, Q_L, controllers=TAYLOR_CONTROLLERS, lambda1=np.diag([5.0, 6.0]),
                     lambda2=np.diag([7.0, 8.0]))
    for ctrl in TAYLOR_CONTROLLERS:
        lin = g.gains[ctrl].lin
        low = np.hstack([-np.linalg.solve(lin.A, lin.B + Kp), -np.linalg.solve(lin.A, lin.D + Kd)])
        AK = intended_AK(g, ctrl)
        assert np.array_equal(AK[:n], want[:n])
        assert np.allclose(AK[n:], low, rtol=1e-12, atol=1e-12), ctrl
        assert not np.allclose(AK[n:], np.hstack([-np.diag([8.0, 7.0]), -np.diag([6.0, 5.0])]))
    assert np.array_equal(intended_AK(g, "computed_torque"),
                          np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag([7.0, 8.0]), -np.diag([5.0, 6.0])]]))


# ------------------------------------------------------------------ law_parts


def _parts_fn(p):
    return ca.Function("parts", [p.q, p.dq, p.par], [p.M, p.h, p.Ahat, p.rho])


@pytest.mark.parametrize("ctrl", CONTROLLERS)
@pytest.mark.parametrize("unc", UNCS)
def test_law_parts_rebuild_the_law_and_the_plant(design, chain, ctrl, unc):
    """A_hat(q) v + rho(q, dq) with v = ddq_d - K1 e - K2 de is the law's torque; M and h are the plant's."""
    n = 2
    u_ = parse_uncertainty(unc)
    p = law_parts(design, ctrl, u_)
    assert isinstance(p, LawParts) and p.n == n and p.phase is None
    assert np.allclose(p.K, np.hstack([-L2, -L1]), rtol=1e-10, atol=1e-9)
    plo, phi = p.par_box
    if unc:
        assert p.ud is not None and p.par.shape[0] == n + 1
        assert np.array_equal(plo, [0.8, 0.8, 0.0]) and np.array_equal(phi, [1.2, 1.2, 0.3])
    else:
        assert p.ud is None and p.par.shape[0] == 0 and plo.shape == (0,) and phi.shape == (0,)
    f = _parts_fn(p)
    law = controller_function(design, ctrl)
    rng = np.random.default_rng(1)
    for par in _params(plo, phi, rng, 4):
        for _ in range(3):
            q, dq = rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)
            qd, dqd, ddqd = q + rng.uniform(-0.3, 0.3, n), dq + rng.uniform(-1, 1, n), rng.uniform(-3, 3, n)
            M, h, Ahat, rho = (np.array(x) for x in f(q, dq, par))
            Mo, ho = _Mh(chain, par, q, dq)
            assert np.allclose(M, Mo, rtol=1e-10, atol=1e-12) and np.allclose(h.ravel(), ho, rtol=1e-10, atol=1e-10)
            e, de = qd - q, dqd - dq
            v = ddqd - p.K[:, :n] @ e - p.K[:, n:] @ de
            u = np.array(law(q, dq, qd, dqd, ddqd)).ravel()
            assert np.allclose(Ahat @ v + rho.ravel(), u, rtol=1e-9, atol=1e-9), (ctrl, u, Ahat @ v + rho.ravel())
            if ctrl == "computed_torque":  # the model's own inertia and torques, whatever the plant
                Mn, hn = _Mh(chain, np.zeros(0), q, dq)
                assert np.allclose(Ahat, Mn, rtol=1e-10, atol=1e-12) and np.allclose(rho.ravel(), hn, atol=1e-10)
            else:  # A_hat = A, constant
                assert np.allclose(Ahat, design.gains[ctrl].lin.A, rtol=1e-12, atol=1e-14)


def test_law_parts_with_viscous_uncertainty(design, viscous_chain):
    d = _moving_design(viscous_chain)
    p = law_parts(d, "taylor_pd", parse_uncertainty("mass=0.1,viscous=0.05"))
    assert p.par.shape[0] == 5
    assert np.array_equal(p.par_box[0], [0.9, 0.9, 0.0, 0.0, 0.0])
    assert np.array_equal(p.par_box[1], [1.1, 1.1, 0.0, 0.05, 0.05])
    f = _parts_fn(p)
    rng = np.random.default_rng(2)
    for par in _params(*p.par_box, rng, 4):
        q, dq = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
        M, h, _, _ = (np.array(x) for x in f(q, dq, par))
        Mo, ho = _Mh(viscous_chain, par, q, dq)
        assert np.allclose(M, Mo, rtol=1e-10, atol=1e-12) and np.allclose(h.ravel(), ho, rtol=1e-10, atol=1e-10)


def test_law_parts_and_the_loop_need_the_controller_in_the_design(chain):
    g = given_design(chain, np.eye(2) * 50, np.eye(2) * 5, Q_L)
    msg = "controller 'computed_torque': this design has no Lambda1/Lambda2 for it (it has: taylor_pd)"
    for fn in (law_parts, ClosedLoop):
        with pytest.raises(DesignError) as ei:
            fn(g, "computed_torque", Uncertainty())
        assert str(ei.value) == msg


def test_with_phase_adds_one_parameter(design):
    p = law_parts(design, "taylor_pd", parse_uncertainty("mass=0.2,payload=0.3"))
    q = p.with_phase(1, 3)
    assert q.phase == 3 and p.phase is None and p.par.shape[0] == 3  # the original unchanged
    assert q.par.shape[0] == 4 and q.par[3].name() == "phase" and ca.depends_on(q.par[:3], p.par)
    assert np.array_equal(q.par_box[0], [0.8, 0.8, 0.0, 1.0]) and np.array_equal(q.par_box[1], [1.2, 1.2, 0.3, 3.0])
    assert q.par_box[0].dtype == float and q.par_box[1].dtype == float
    assert q.M is p.M and q.h is p.h and q.Ahat is p.Ahat and q.rho is p.rho and q.K is p.K
    none = law_parts(design, "taylor_pd", Uncertainty())
    z = none.with_phase(0.5, 0.5)  # a degenerate box is an interval
    assert z.phase == 0 and z.par.shape[0] == 1
    assert np.array_equal(z.par_box[0], [0.5]) and np.array_equal(z.par_box[1], [0.5])
    with pytest.raises(ValueError) as ei:
        q.with_phase(0.0, 1.0)
    assert str(ei.value) == "LawParts.with_phase: the parts already have a phase"
    for lo, hi in ((1.0, 0.5), (np.nan, 1.0), (0.0, np.nan), (-np.inf, 1.0), (0.0, np.inf)):
        with pytest.raises(ValueError) as ei:
            none.with_phase(lo, hi)
        assert str(ei.value) == f"LawParts.with_phase: the phase box [{lo}, {hi}] is not an interval"


def test_solve_stats_add_and_report():
    s = SolveStats()
    assert s.as_dict() == {"boxes": 0, "regular": 0, "positive_definite": 0, "bisections": 0}
    s.add(5, 4, 3)
    s.add(2, 1, 1)
    s.bisections += 7
    assert s.as_dict() == {"boxes": 7, "regular": 5, "positive_definite": 4, "bisections": 7}


# ------------------------------------------------------------------ ClosedLoop's functions


@pytest.mark.parametrize("ctrl", ["taylor_pd", "u1", "computed_torque"])
@pytest.mark.parametrize("unc", UNCS)
def test_loop_functions_are_the_plant_under_the_law(design, chain, ctrl, unc):
    n = 2
    loop = _loop(design, ctrl, unc)
    assert np.allclose(loop.K, np.hstack([-L2, -L1]), rtol=1e-10, atol=1e-9)
    plo, phi = loop.par_box
    assert plo.size == (3 if unc else 0)
    law = controller_function(design, ctrl)
    rng = np.random.default_rng(3)
    for par in _params(plo, phi, rng, 4):
        for _ in range(2):
            qd, dqd, ddqd = rng.uniform(-1, 1, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)
            e, de = rng.uniform(-0.2, 0.2, n), rng.uniform(-1, 1, n)
            q, dq = qd - e, dqd - de
            eta, u = _eta(design, ctrl, chain, par, qd, dqd, ddqd, e, de)
            got = np.array(loop.f_eta(qd, dqd, ddqd, e, de, par)).ravel()
            assert np.allclose(got, eta, rtol=1e-8, atol=1e-8), (got, eta)
            uu = np.array(loop.f_u.numeric(np.concatenate([qd, dqd, ddqd, e, de]))).ravel()
            assert np.allclose(uu, u, rtol=1e-12, atol=1e-10)
            assert np.allclose(uu, np.array(law(q, dq, qd, dqd, ddqd)).ravel(), rtol=1e-12, atol=1e-10)
            Mo, ho = _Mh(chain, par, q, dq)
            M = np.array(loop.f_M.numeric(np.concatenate([q, par]))).reshape(n, n).T
            D = np.array(loop.f_D.numeric(np.concatenate([q, par]))).reshape(n, n).T
            r = np.array(loop.f_r.numeric(np.concatenate([q, dq, par]))).ravel()
            Ahat = design.gains[ctrl].lin.A if ctrl != "computed_torque" else _Mh(chain, np.zeros(0), q, dq)[0]
            assert np.allclose(M, Mo, rtol=1e-10, atol=1e-12)
            assert np.allclose(D, Ahat - Mo, rtol=1e-9, atol=1e-10)
            # eta = (M^-1 A_hat - I) v + M^-1 (rho - h): the solve's right-hand side reproduces eta
            v = ddqd + L2 @ e + L1 @ de
            assert np.allclose(np.linalg.solve(Mo, D @ v + r), eta, rtol=1e-8, atol=1e-8)


def test_which_joints_the_inertia_depends_on():
    """Read from the graph; against finite differences of the plant's inertia (the base joint never)."""
    r3 = Robot(random_spec(3, seed=6, prismatic=False, friction=False))
    d3 = make_design(r3, np.zeros(3), omega=[10.0, 12.0, 15.0])
    rng = np.random.default_rng(4)
    for robot, d in ((r3, d3), (load_robot("pendulum1"), make_design(load_robot("pendulum1"), [0.6], [20.0], [100.0]))):
        n = robot.n
        loop = ClosedLoop(d, "taylor_pd", Uncertainty())
        moved = np.zeros(n, dtype=bool)
        for _ in range(3):
            q = rng.uniform(-1, 1, n)
            M0 = _Mh(robot, np.zeros(0), q, np.zeros(n))[0]
            for j in range(n):
                M1 = _Mh(robot, np.zeros(0), q + 1e-4 * np.eye(n)[j], np.zeros(n))[0]
                moved[j] |= np.max(np.abs(M1 - M0)) > 1e-12
        assert loop.M_depends.dtype == bool and np.array_equal(loop.M_depends, moved), (loop.M_depends, moved)
        assert not moved[0] and (n == 1 or moved[1:].all())


def test_parameter_parts_are_the_derivatives(design):
    """f_parts (M = sum_j p_j M_j) and f_rpar (d(rho - h)/dp) against differences of M and rho - h in p;
    built once, and absent without uncertainty."""
    n = 2
    none = _loop(design, "taylor_pd", "")
    assert none.f_parts is None and none.f_rpar is None
    loop = ClosedLoop(design, "computed_torque", parse_uncertainty("mass=0.2,payload=0.3"))
    fp, fr = loop.f_parts, loop.f_rpar
    assert isinstance(fp, CentredForm) and isinstance(fr, CentredForm)
    assert loop.f_parts is fp and loop.f_rpar is fr
    rng = np.random.default_rng(5)
    P = 3
    for _ in range(3):
        q, dq = rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)
        p = _params(*loop.par_box, rng, 1)[0]
        parts = np.array(fp.numeric(q)).ravel().reshape(P, n, n).transpose(0, 2, 1)
        M = np.array(loop.f_M.numeric(np.concatenate([q, p]))).reshape(n, n).T
        assert np.allclose(np.einsum("j,jab->ab", p, parts), M, rtol=1e-12, atol=1e-12)
        J = np.array(fr.numeric(np.concatenate([q, dq]))).ravel().reshape(P, n).T  # column-major (n, P)
        r0 = np.array(loop.f_r.numeric(np.concatenate([q, dq, p]))).ravel()
        for j in range(P):
            r1 = np.array(loop.f_r.numeric(np.concatenate([q, dq, p + np.eye(P)[j]]))).ravel()
            assert np.allclose(J[:, j], r1 - r0, rtol=1e-9, atol=1e-9)
            assert np.any(np.abs(J[:, j]) > 1e-6)


def test_a_plant_not_affine_in_its_parameters_is_refused(design, monkeypatch):
    real = CL.law_parts
    for which in ("M", "h"):
        def bent(d, name, unc, which=which):
            p = real(d, name, unc)
            return dataclasses.replace(p, **{which: getattr(p, which) * (1 + p.par[0] ** 2)})
        monkeypatch.setattr(CL, "law_parts", bent)
        with pytest.raises(ValueError) as ei:
            ClosedLoop(design, "taylor_pd", parse_uncertainty("mass=0.2"))
        assert str(ei.value) == "the plant's inertia or torques are not affine in its parameters"
    monkeypatch.setattr(CL, "law_parts", real)
    ClosedLoop(design, "taylor_pd", parse_uncertainty("mass=0.2"))


# ------------------------------------------------------------------ enclose


def _ref_boxes(rng, K, width):
    c = np.vstack([Q_L[:, None] + rng.uniform(-0.3, 0.3, (2, K)), rng.uniform(-1, 1, (2, K)),
                   rng.uniform(-2, 2, (2, K))])
    w = width * np.array([1.0, 0.5, 2.0, 1.5, 3.0, 0.7])[:, None] * rng.uniform(0.5, 1.0, (6, K))
    return c - w, c + w


def _corner(rng, lo, hi):
    return np.where(rng.random(lo.shape) < 0.5, lo, hi)


@pytest.mark.parametrize("ctrl", ["taylor_pd", "u2", "computed_torque"])
@pytest.mark.parametrize("unc", UNCS)
def test_enclose_contains_eta_and_the_torque(design, chain, ctrl, unc):
    n = 2
    loop = _loop(design, ctrl, unc)
    rng = np.random.default_rng(6)
    K = 3
    lo, hi = _ref_boxes(rng, K, 0.01)
    T = np.array([0.004, 0.002, 0.03, 0.05])
    el, eh, ul, uh = loop.enclose(lo, hi, T)
    assert el.shape == eh.shape == ul.shape == uh.shape == (n, K)
    assert np.isfinite(el).all() and np.isfinite(eh).all() and np.isfinite(ul).all() and np.isfinite(uh).all()
    plo, phi = loop.par_box
    span_eta = [np.full(n, np.inf), np.full(n, -np.inf)]
    for k in range(K):
        lk, hk = lo[:, k], hi[:, k]
        for i, par in enumerate(_params(plo, phi, rng, 6)):
            for j in range(4):
                z = _corner(rng, lk, hk) if (i + j) % 2 else rng.uniform(lk, hk)
                e = (np.where(rng.random(n) < 0.5, -1, 1) * T[:n]) if j % 2 else rng.uniform(-T[:n], T[:n])
                de = (np.where(rng.random(n) < 0.5, -1, 1) * T[n:]) if j < 2 else rng.uniform(-T[n:], T[n:])
                eta, u = _eta(design, ctrl, chain, par, z[:n], z[n:2 * n], z[2 * n:], e, de)
                # the oracle's own rounding (computed torque on the exact plant: eta = 0, computed as 1e-14)
                tol = 1e-11 * (1 + np.max(np.abs(z)))
                assert np.all(el[:, k] - tol <= eta) and np.all(eta <= eh[:, k] + tol), (
                    f"unsound: [eta] = [{el[:, k]}, {eh[:, k]}] excludes eta = {eta}")
                assert np.all(ul[:, k] <= u) and np.all(u <= uh[:, k]), (
                    f"unsound: [u] = [{ul[:, k]}, {uh[:, k]}] excludes u = {u}")
                if k == 0:
                    span_eta = [np.minimum(span_eta[0], eta), np.maximum(span_eta[1], eta)]
    # and not loose: the samples of the first box reach a good part of its enclosure
    assert np.all(span_eta[1] - span_eta[0] >= 0.1 * (eh[:, 0] - el[:, 0]))


def test_enclose_is_tight_on_a_point():
    """A degenerate box and a zero tube: [eta] and [u] are eta and u there, to rounding."""
    pend = load_robot("pendulum1")
    d = make_design(pend, [0.6], [20.0], [100.0])
    for ctrl in ("taylor_pd", "computed_torque"):
        loop = ClosedLoop(d, ctrl, Uncertainty())
        z = np.array([[0.7], [0.4], [-1.3]])
        el, eh, ul, uh = loop.enclose(z, z, np.zeros(2))
        eta = np.array(loop.f_eta(0.7, 0.4, -1.3, 0.0, 0.0, np.zeros(0))).ravel()
        M, h = _Mh(pend, np.zeros(0), np.array([0.7]), np.array([0.4]))
        u = np.array(controller_function(d, ctrl)(0.7, 0.4, 0.7, 0.4, -1.3)).ravel()
        assert np.allclose(eta, np.linalg.solve(M, u - h) + 1.3, rtol=1e-10, atol=1e-10)
        assert np.all(el <= eta) and np.all(eta <= eh) and np.all(eh - el <= 1e-9 * (1 + abs(eta)))
        assert np.all(ul <= u) and np.all(u <= uh) and np.all(uh - ul <= 1e-9 * (1 + abs(u)))


def _corners(*halves):
    """Every corner of the box 0 +- half (one array of half-widths per block): a list of lists of arrays."""
    sizes = [h.size for h in halves]
    out = []
    for signs in itertools.product([-1.0, 1.0], repeat=sum(sizes)):
        sg, i = np.array(signs), 0
        pt = []
        for h, k in zip(halves, sizes):
            pt.append(sg[i:i + k] * h)
            i += k
        out.append(pt)
    return out


@pytest.mark.parametrize("ctrl", ["taylor_pd", "computed_torque"])
def test_enclose_is_tight_on_small_boxes(design, chain, ctrl):
    """On a small box the enclosure is about as wide as what eta = X[:, :n] v + X[:, n] reaches at the corners of
    (q, dq, v, p), X = M^-1 [A_hat - M, rho - h] of the plants (the enclosure's own decoupling of q from e: q in
    q_d +- T_e, v in ddq_d +- (|K1| T_e + |K2| T_de)); and contains it."""
    n = 2
    loop = _loop(design, ctrl, "mass=0.01,payload=0.01")
    r = np.array([0.4, -0.2, 0.3, 0.6, -1.0, 2.0])
    hw = np.array([1e-4, 2e-4, 5e-4, 3e-4, 1e-3, 2e-3])  # the reference box's half-widths
    T = np.array([1e-4, 3e-4, 2e-3, 1e-3])
    el, eh, ul, uh = loop.enclose((r - hw)[:, None], (r + hw)[:, None], T)
    plo, phi = loop.par_box
    vr = np.abs(L2) @ T[:n] + np.abs(L1) @ T[n:]
    etas = []
    for dqr, dq_, dpar in _corners(hw[:n] + T[:n], hw[n:2 * n] + T[n:], 0.5 * (phi - plo)):
        X = _X(chain, design, ctrl, 0.5 * (plo + phi) + dpar, r[:n] + dqr, r[n:2 * n] + dq_)
        for (dv,) in _corners(hw[2 * n:] + vr):
            etas.append(X[:, :n] @ (r[2 * n:] + dv) + X[:, n])
    etas = np.array(etas)
    lo_s, hi_s = etas.min(axis=0), etas.max(axis=0)
    assert np.all(el[:, 0] <= lo_s) and np.all(hi_s <= eh[:, 0])
    # (the product [X] [v] takes each entry of X at its own worst plant: 1.2 to 1.4 times wider here)
    assert np.all(eh[:, 0] - el[:, 0] <= 1.6 * (hi_s - lo_s) + 1e-12), (eh[:, 0] - el[:, 0], hi_s - lo_s)
    # the torque: u over the same box, at its corners (q_d, dq_d, ddq_d, e, de)
    us = []
    for dz, de, dde in _corners(hw, T[:n], T[n:]):
        z = r + dz
        us.append(np.array(_law(design, ctrl)(z[:n] - de, z[n:2 * n] - dde, z[:n], z[n:2 * n], z[2 * n:])).ravel())
    us = np.array(us)
    assert np.all(ul[:, 0] <= us.min(axis=0)) and np.all(us.max(axis=0) <= uh[:, 0])
    assert np.all(uh[:, 0] - ul[:, 0] <= 1.15 * (us.max(axis=0) - us.min(axis=0)) + 1e-12)


@pytest.mark.parametrize("ctrl", ["taylor_pd", "computed_torque"])
def test_solve_is_tight_on_small_boxes(design, chain, ctrl):
    """The inertia solve over a small box (and over the parameter box alone, q and dq fixed) is about as wide
    as what M^-1 [A_hat - M, rho - h] of the plants reaches at its corners."""
    n = 2
    loop = _loop(design, ctrl, "mass=0.01,payload=0.01")
    plo, phi = loop.par_box
    q0, dq0 = np.array([0.2, -0.7]), np.array([0.9, -0.4])
    for w, wd in ((np.zeros(n), np.zeros(n)), (np.array([1e-4, 2e-4]), np.array([1e-3, 5e-4]))):
        xl, xh = loop.solve((q0 - w)[:, None], (q0 + w)[:, None], (dq0 - wd)[:, None], (dq0 + wd)[:, None])
        Xs = np.array([_X(chain, design, ctrl, 0.5 * (plo + phi) + dp, q0 + dq_, dq0 + ddq_)
                       for dq_, ddq_, dp in _corners(w, wd, 0.5 * (phi - plo))])
        lo_s, hi_s = Xs.min(axis=0), Xs.max(axis=0)
        assert np.all(xl[0] <= lo_s) and np.all(hi_s <= xh[0])
        assert np.all(xh[0] - xl[0] <= 1.15 * (hi_s - lo_s) + 1e-12), (xh[0] - xl[0], hi_s - lo_s)
    # computed torque on the model itself: X = 0 (A_hat = M, rho = h), to rounding
    if ctrl == "computed_torque":
        bare = _loop(design, ctrl, "")
        w, wd = np.array([1e-3, 2e-3]), np.array([1e-2, 5e-3])
        xl, xh = bare.solve((q0 - w)[:, None], (q0 + w)[:, None], (dq0 - wd)[:, None], (dq0 + wd)[:, None])
        assert np.all(xl <= 0) and np.all(xh >= 0) and np.max(np.abs([xl, xh])) < 1e-9


# ------------------------------------------------------------------ solve


def _X(robot, design, ctrl, par, q, dq):
    """M^-1 [A_hat - M, rho - h] of the plant: rho - h from the law at e = de = ddq_d = 0 minus A_hat v."""
    n = robot.n
    M, h = _Mh(robot, par, q, dq)
    Ahat = design.gains[ctrl].lin.A if ctrl != "computed_torque" else _Mh(robot, np.zeros(0), q, dq)[0]
    z = np.zeros(n)
    u0 = np.array(_law(design, ctrl)(q, dq, q, dq, z)).ravel()  # v = 0: u = rho
    return np.linalg.solve(M, np.column_stack([Ahat - M, u0 - h]))


def test_solve_contains_the_plants_and_its_extra_torque(design, chain):
    n = 2
    loop = _loop(design, "taylor_pd", UNCS[1])
    rng = np.random.default_rng(7)
    K = 3
    c, cd = rng.uniform(-1, 1, (n, K)), rng.uniform(-2, 2, (n, K))
    w, wd = np.array([0.02, 0.01])[:, None], np.array([0.1, 0.3])[:, None]
    extra = np.array([0.5, 2.0])
    xl, xh = loop.solve(c - w, c + w, cd - wd, cd + wd, r_extra=extra)
    yl, yh = loop.solve(c - w, c + w, cd - wd, cd + wd)
    assert xl.shape == (K, n, n + 1) and np.isfinite(xl).all() and np.isfinite(yl).all()
    assert np.array_equal(xl[:, :, :n], yl[:, :, :n]) and np.array_equal(xh[:, :, :n], yh[:, :, :n])
    for k in range(K):
        for i, par in enumerate(_params(*loop.par_box, rng, 4)):
            q = _corner(rng, c[:, k] - w[:, 0], c[:, k] + w[:, 0]) if i % 2 else rng.uniform(c[:, k] - w[:, 0], c[:, k] + w[:, 0])
            dq = rng.uniform(cd[:, k] - wd[:, 0], cd[:, k] + wd[:, 0])
            X = _X(chain, design, "taylor_pd", par, q, dq)
            assert np.all(yl[k] <= X) and np.all(X <= yh[k])
            M, _ = _Mh(chain, par, q, dq)
            for s in (np.array([1, 1]), np.array([1, -1]), np.array([-1, 1]), np.array([-1, -1])):
                x = X[:, n] + np.linalg.solve(M, s * extra)
                assert np.all(xl[k, :, n] <= x) and np.all(x <= xh[k, :, n]), "the extra torque is not enclosed"


@pytest.fixture(scope="module")
def wide():
    """A random 3-link chain (its base joint not in M), its design and its loop under mass=0.3: boxes of q on it
    that the solve must bisect.  (Shared: the tests read differences of its stats.)"""
    r3 = Robot(random_spec(3, seed=6, prismatic=False, friction=False))
    d3 = make_design(r3, np.zeros(3), omega=[10.0, 12.0, 15.0])
    return r3, d3, ClosedLoop(d3, "taylor_pd", parse_uncertainty("mass=0.3"))


def _delta(loop, fn):
    before = loop.stats.as_dict()
    out = fn()
    after = loop.stats.as_dict()
    return out, SolveStats(**{k: after[k] - before[k] for k in after})


def test_solve_bisects_within_its_budget_and_gives_up_beyond_it(wide):
    r3, d3, loop = wide
    n = 3
    rng = np.random.default_rng(8)
    c = np.array([[0.2], [0.9], [-0.6]])
    w = np.array([[0.3], [0.1], [0.1]])
    cd, wd = np.zeros((n, 1)), np.full((n, 1), 0.5)
    (xl, xh), st = _delta(loop, lambda: loop.solve(c - w, c + w, cd - wd, cd + wd))
    assert st.bisections > 0, "the box is solved at once: not a test of the bisection"
    assert np.isfinite(xl).all()
    assert st.boxes == 1 + 2 * st.bisections and st.regular == st.boxes - st.bisections
    assert st.positive_definite == st.regular
    for i, par in enumerate(_params(*loop.par_box, rng, 12)):
        for _ in range(2):
            q = _corner(rng, (c - w)[:, 0], (c + w)[:, 0]) if i % 2 else rng.uniform((c - w)[:, 0], (c + w)[:, 0])
            dq = rng.uniform((cd - wd)[:, 0], (cd + wd)[:, 0])
            X = _X(r3, d3, "taylor_pd", par, q, dq)
            assert np.all(xl[0] <= X) and np.all(X <= xh[0])
    # the budget: exactly the pieces it needed suffice, one fewer gives NaN (and only for that box)
    need = st.boxes
    loop2 = loop
    ql, qh = np.hstack([c - w, c - 0.01]), np.hstack([c + w, c + 0.01])  # and a small box solved at once
    dl, dh = np.hstack([cd - wd, cd - wd]), np.hstack([cd + wd, cd + wd])
    a_l, a_h = loop2.solve(ql, qh, dl, dh, max_boxes=need + 1)
    assert np.isfinite(a_l).all() and np.allclose(a_l[0], xl[0]) and np.allclose(a_h[0], xh[0])
    b_l, b_h = loop2.solve(ql, qh, dl, dh, max_boxes=need)
    assert np.isnan(b_l[0]).all() and np.isnan(b_h[0]).all() and np.isfinite(b_l[1]).all()
    assert np.array_equal(b_l[1], a_l[1])
    # the default budget, 2 K + 64 pieces, covers it
    d_l, _ = loop2.solve(ql, qh, dl, dh)
    assert np.array_equal(d_l, a_l)
    # a box three times wider: some pieces pass before the budget runs out, and their hull alone is no enclosure
    w3 = np.array([[0.3], [0.3], [0.3]])
    (e_l, e_h), st3 = _delta(loop, lambda: loop.solve(c - w3, c + w3, cd - wd, cd + wd))
    assert st3.regular > 0 and st3.boxes == 63, st3
    assert np.isnan(e_l).all() and np.isnan(e_h).all()


def test_a_box_that_cannot_be_split_is_not_enclosed(monkeypatch):
    """The pendulum's M depends on no joint: when its solve fails (forced here) and the joints' share decides, there
    is no axis to split, and the box is NaN (not the hull of nothing, not an error)."""
    pend = load_robot("pendulum1")
    d = make_design(pend, [0.6], [20.0], [100.0])
    loop = ClosedLoop(d, "taylor_pd", Uncertainty())
    real = loop._solve_boxes

    def failing(*a):
        res, pd = real(*a)
        res.ok = np.zeros_like(res.ok)
        return res, pd & res.ok

    monkeypatch.setattr(loop, "_solve_boxes", failing)
    one = np.ones((1, 2))
    xl, xh = loop.solve(0.5 * one, 0.7 * one, -one, one)
    assert xl.shape == (2, 1, 2) and np.isnan(xl).all() and np.isnan(xh).all()
    assert loop.stats.as_dict() == {"boxes": 2, "regular": 0, "positive_definite": 0, "bisections": 0}


def test_enclose_hands_the_solve_the_box_every_q_and_dq_lies_in(design, monkeypatch):
    """q = q_d - e and dq = dq_d - de over the reference's box and the tube: [q_d_lo - T_e, q_d_hi + T_e] rounded
    outward by at most one step, and no extra torque."""
    n = 2
    loop = _loop(design, "taylor_pd", "")
    seen = []
    real = loop.solve

    def spy(ql, qh, dql, dqh, r_extra=None, max_boxes=None):
        seen.append((ql, qh, dql, dqh, r_extra, max_boxes))
        return real(ql, qh, dql, dqh, r_extra, max_boxes)

    monkeypatch.setattr(loop, "solve", spy)
    rng = np.random.default_rng(12)
    lo, hi = _ref_boxes(rng, 3, 0.1)
    T = np.array([0.01, 0.02, 0.3, 0.5])
    loop.enclose(lo, hi, T)
    (ql, qh, dql, dqh, extra, mb), = seen
    assert extra is None and mb is None
    for got_lo, got_hi, want_lo, want_hi in ((ql, qh, lo[:n] - T[:n, None], hi[:n] + T[:n, None]),
                                             (dql, dqh, lo[n:2 * n] - T[n:, None], hi[n:2 * n] + T[n:, None])):
        assert got_lo.shape == got_hi.shape == (n, 3)
        assert np.all(got_lo <= want_lo) and np.all(got_lo >= np.nextafter(want_lo, -np.inf))
        assert np.all(got_hi >= want_hi) and np.all(got_hi <= np.nextafter(want_hi, np.inf))


def test_entrywise_fallback_contains_the_plants(viscous_chain):
    """Without the mean-value form of M (a graph that is not smooth) the solve encloses M and [A_hat - M, rho - h]
    entry by entry; rho - h with Coulomb friction is never smooth.  Both, with and without parameters."""
    n = 2
    d = _moving_design(viscous_chain)
    rng = np.random.default_rng(9)
    for unc in ("", "mass=0.1,payload=0.2,viscous=0.05"):
        loop = ClosedLoop(d, "taylor_pd", parse_uncertainty(unc))
        assert loop.f_r.both is None  # Coulomb friction: not smooth
        K = 2
        c, cd = rng.uniform(-1, 1, (n, K)), np.array([[0.5, -0.8], [0.02, 0.6]])  # dq2 crosses 0 in one box
        w, wd = np.array([0.02, 0.01])[:, None], np.array([0.1, 0.3])[:, None]
        extra = np.array([0.3, 1.0])
        outs = [loop.solve(c - w, c + w, cd - wd, cd + wd)]
        loop.f_M.both = None  # force the entrywise solve
        outs.append(loop.solve(c - w, c + w, cd - wd, cd + wd))
        outs.append(loop.solve(c - w, c + w, cd - wd, cd + wd, r_extra=extra))
        for j, (xl, xh) in enumerate(outs):
            assert np.isfinite(xl).all()
            for k in range(K):
                for par in _params(*loop.par_box, rng, 6):
                    q = _corner(rng, c[:, k] - w[:, 0], c[:, k] + w[:, 0])
                    dq = rng.uniform(cd[:, k] - wd[:, 0], cd[:, k] + wd[:, 0])
                    X = _X(viscous_chain, d, "taylor_pd", par, q, dq)
                    if j == 2:  # the extra torque at its corners
                        M, _ = _Mh(viscous_chain, par, q, dq)
                        X[:, n] += np.linalg.solve(M, np.where(rng.random(n) < 0.5, -1.0, 1.0) * extra)
                    assert np.all(xl[k] <= X) and np.all(X <= xh[k]), (j, k, xl[k], X, xh[k])
        # and the entrywise enclosure is not far wider than the mean-value one (they enclose the same set; it
        # loses the dependence of the entries on q: up to 9 times wider here in A_hat - M, as wide in rho - h)
        assert np.all(outs[1][1] - outs[1][0] <= 20 * (outs[0][1] - outs[0][0]) + 1e-9)
        assert np.all(outs[1][1][:, :, n] - outs[1][0][:, :, n] <= 1.5 * (outs[0][1][:, :, n] - outs[0][0][:, :, n]))
        assert loop.stats.positive_definite == loop.stats.boxes == 3 * K
        if unc:  # q and dq fixed: the parameters alone vary, and the entrywise solve is about as wide as the plants
            q0, dq0 = np.array([0.2, -0.7]), np.array([0.9, -0.4])
            xl, xh = loop.solve(q0[:, None], q0[:, None], dq0[:, None], dq0[:, None])
            plo, phi = loop.par_box
            Xs = np.array([_X(viscous_chain, d, "taylor_pd", 0.5 * (plo + phi) + dp, q0, dq0)
                           for (dp,) in _corners(0.5 * (phi - plo))])
            assert np.all(xl[0] <= Xs.min(axis=0)) and np.all(Xs.max(axis=0) <= xh[0])
            assert np.all(xh[0] - xl[0] <= 1.6 * (Xs.max(axis=0) - Xs.min(axis=0))), (xh[0] - xl[0]) / (
                Xs.max(axis=0) - Xs.min(axis=0))


# ------------------------------------------------------------------ the bisection's axis


def test_split_halves_each_box_along_one_axis(wide, monkeypatch):
    loop = wide[2]
    n = 3
    ql = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, 0.1, 0.1, 0.1], [0.2, 0.2, 0.2, 0.2]])
    qh = ql + np.array([[5.0, 5.0, 5.0, 5.0], [1.0, 1e-6, 1.0, 1.0], [1e-6, 1.0, 1e-6, 1e-6]])
    dl, dh = -np.ones((n, 4)), np.ones((n, 4))
    plo = np.repeat(loop.par_box[0][:, None], 4, axis=1)
    phi = np.repeat(loop.par_box[1][:, None], 4, axis=1)
    # the share of I - C M: the joints' first, then each parameter's; the last box ties joints and parameter 2
    share = np.array([[1.0, 0.1, 0.2, 0.3, 0.1], [1.0, 0.0, 0.0, 0.0, 0.0], [0.1, 0.2, 0.5, 0.3, 0.0],
                      [0.5, 0.1, 0.5, 0.2, 0.0]])
    out = loop._split([ql, qh, dl, dh, plo, phi], share)
    assert len(out) == 6 and all(a.shape[1] == 8 for a in out)
    boxes = [ql, qh, dl, dh, plo, phi]
    # expected axis per box: joint 1 (the wide one M depends on; never the base joint 0 however wide), joint 2,
    # parameter 1, parameter 1 (a tie goes to the parameter)
    want = [("q", 1), ("q", 2), ("p", 1), ("p", 1)]
    for k, (kind, j) in enumerate(want):
        a = [x[:, k] for x in out]
        b = [x[:, 4 + k] for x in out]
        lo_i, hi_i = (0, 1) if kind == "q" else (4, 5)
        m = 0.5 * (boxes[lo_i][j, k] + boxes[hi_i][j, k])
        assert a[hi_i][j] == m and b[lo_i][j] == m and a[lo_i][j] == boxes[lo_i][j, k] and b[hi_i][j] == boxes[hi_i][j, k]
        for i in range(6):  # nothing else moved
            ra, rb = a[i].copy(), b[i].copy()
            if i == hi_i:
                ra[j] = boxes[i][j, k]
            if i == lo_i:
                rb[j] = boxes[i][j, k]
            assert np.array_equal(ra, boxes[i][:, k]) and np.array_equal(rb, boxes[i][:, k]), (k, i)
    # the inputs are not modified
    assert np.array_equal(qh[1], [1.1, 0.1 + 1e-6, 1.1, 1.1])
    # with the mean-value form of M missing, the widths alone choose
    monkeypatch.setattr(loop.f_M, "both", None)
    out2 = loop._split([ql, qh, dl, dh, plo, phi], np.array([[1.0, 0, 0, 0, 0]] * 4))
    assert [int(np.flatnonzero(out2[1][:, k] != qh[:, k])[0]) for k in range(4)] == [1, 2, 1, 1]


def test_split_weighs_each_joint_by_the_inertia_it_moves(wide):
    """On a small box, the joint split is the one of largest width_j * sum_ab |dM_ab/dq_j| / sqrt(M_aa M_bb)
    (M at the box's centre and the parameters' midpoint; dM/dq_j here by central differences of the plant's
    inertia).  The widths are chosen so that neither the widths alone nor the unscaled |dM/dq_j| pick that joint,
and so that it wins by 5 % only: the scaling by M's diagonal at the right point decides."""
    r3, _, loop = wide
    n = 3
    c = np.array([0.3, 0.5, -0.8])
    plo, phi = loop.par_box
    pm = 0.5 * (plo + phi)
    d = np.sqrt(np.diag(_Mh(r3, pm, c, np.zeros(n))[0]))
    scaled, unscaled = np.zeros(n), np.zeros(n)
    for j in (1, 2):
        h = 1e-6 * np.eye(n)[j]
        dM = (_Mh(r3, pm, c + h, np.zeros(n))[0] - _Mh(r3, pm, c - h, np.zeros(n))[0]) / 2e-6
        scaled[j], unscaled[j] = np.sum(np.abs(dM) / np.outer(d, d)), np.sum(np.abs(dM))
    w = np.array([1e-4, 1e-4, 1.05e-4 * scaled[1] / scaled[2]])  # joint 2 wins by 5 %
    want = 1 + int(np.argmax(w[1:] * scaled[1:]))
    assert want != 1 + int(np.argmax(w[1:])) and want != 1 + int(np.argmax(w[1:] * unscaled[1:]))
    assert want != 1 + int(np.argmax((2 * c * scaled)[1:]))  # nor the positions in place of the widths
    one = np.ones((n, 1))
    box = [(c - w)[:, None], (c + w)[:, None], -one, one, plo[:, None], phi[:, None]]
    out = loop._split(box, np.array([[1.0, 0.0, 0.0, 0.0, 0.0]]))
    assert np.flatnonzero(out[1][:, 0] != box[1][:, 0]).tolist() == [want]
    assert out[1][want, 0] == c[want] and out[0][want, 1] == c[want]


def test_split_of_an_inertia_that_depends_on_no_joint():
    """The pendulum's M is constant: only a parameter can be split, and without one there is nothing to split."""
    pend = load_robot("pendulum1")
    d = make_design(pend, [0.6], [20.0], [100.0])
    bare = ClosedLoop(d, "taylor_pd", Uncertainty())
    one = np.ones((1, 1))
    assert bare._split([-one, one, -one, one, np.zeros((0, 1)), np.zeros((0, 1))], np.ones((1, 1))) is None
    loop = ClosedLoop(d, "taylor_pd", parse_uncertainty("mass=0.2,payload=0.3"))
    plo, phi = (x[:, None] for x in loop.par_box)
    assert loop._split([-one, one, -one, one, plo, phi], np.array([[1.0, 0.0, 2.0]])) is not None
    assert loop._split([-one, one, -one, one, plo, phi], np.array([[3.0, 0.0, 2.0]])) is None
    out = loop._split([-one, one, -one, one, plo, phi], np.array([[1.0, 0.0, 2.0]]))
    assert np.array_equal(out[5][:, 0], [1.2, 0.15]) and np.array_equal(out[4][:, 1], [0.8, 0.15])


# ------------------------------------------------------------------ sample_eta


@pytest.mark.parametrize("unc", UNCS)
def test_sample_eta_is_eta_at_points_of_the_boxes(design, chain, unc):
    n = 2
    loop = _loop(design, "taylor_pd", unc)
    rng = np.random.default_rng(10)
    lo, hi = _ref_boxes(rng, 3, 0.05)
    T = np.array([0.01, 0.02, 0.1, 0.05])
    plo, phi = loop.par_box
    one = loop.sample_eta(lo, hi, T, per_box=1)
    c = 0.5 * (lo + hi)
    want = np.zeros(n)
    for k in range(3):  # the centres: the reference's, zero error, the parameters' midpoint
        eta, _ = _eta(design, "taylor_pd", chain, 0.5 * (plo + phi), c[:n, k], c[n:2 * n, k], c[2 * n:, k],
                      np.zeros(n), np.zeros(n))
        want = np.maximum(want, np.abs(eta))
    assert one.shape == (n,) and np.allclose(one, want, rtol=1e-9, atol=1e-12)
    many = loop.sample_eta(lo, hi, T, per_box=16, seed=3)
    el, eh, _, _ = loop.enclose(lo, hi, T)
    assert np.all(many >= one) and np.any(many > one)
    assert np.all(many <= np.max(np.maximum(np.abs(el), np.abs(eh)), axis=1))
    assert not np.array_equal(many, loop.sample_eta(lo, hi, T, per_box=16, seed=4))
    # two points per box: the centre and one more (which reaches further for some seed)
    assert any(np.any(loop.sample_eta(lo, hi, T, per_box=2, seed=s) > one) for s in range(3))
    for i in range(16):  # the defaults: four points per box (the centre and three more), seed 0
        lo_i, hi_i = _ref_boxes(np.random.default_rng(20 + i), 1, 0.05)
        assert np.array_equal(loop.sample_eta(lo_i, hi_i, T), loop.sample_eta(lo_i, hi_i, T, per_box=4, seed=0))


# ------------------------------------------------------------------ ReferenceEnclosure


@pytest.fixture(scope="module")
def pend_design():
    return make_design(load_robot("pendulum1"), [0.6], [20.0], [100.0])


def test_sine_slabs_contain_the_sine_and_scale_about_the_point(design):
    """q_d = q_l + a sin(w t), dq_d = a w cos(w t), ddq_d = -a w^2 sin(w t) on every joint, by hand."""
    a, per = 0.3, 2.0
    ref = ReferenceEnclosure(f"sine:{a},{per}", design, 4.0)
    assert ref.rigorous and ref.period == per and ref.name == f"sine:{a},{per}" and ref.n == 2
    assert ref.kind == "closed form over one period"
    edges = np.linspace(0.0, per, 17)
    w = 2 * np.pi / per
    rng = np.random.default_rng(11)
    for alpha in (1.0, 0.5):
        lo, hi = ref.slabs(edges, alpha)
        bl, bh = ref.between(edges[:-1], edges[1:], alpha)
        assert lo.shape == (6, 16) and np.array_equal(lo, bl) and np.array_equal(hi, bh)
        for k in range(16):
            for t in np.concatenate([edges[k:k + 2], rng.uniform(edges[k], edges[k + 1], 20)]):
                s, co = np.sin(w * t), np.cos(w * t)
                r = np.concatenate([Q_L + alpha * a * s, np.full(2, alpha * a * w * co), np.full(2, -alpha * a * w * w * s)])
                # DQ_L, DDQ_L of the moving point: alpha scales the deviation from O
                r = r + (1 - alpha) * np.concatenate([np.zeros(2), DQ_L, DDQ_L])
                assert np.all(lo[:, k] <= r + 1e-15) and np.all(r - 1e-15 <= hi[:, k]), (alpha, k, t)
        # and tight: each slab's width is about the sine's change over 1/16 of a period
        rate = np.repeat([a * w, a * w ** 2, a * w ** 3], 2)[:, None]  # |d/dt| of q_d, dq_d, ddq_d at most
        assert np.all(hi - lo <= alpha * rate * (per / 16) * 1.001 + 1e-12)
        assert np.all(hi[:2] - lo[:2] >= 0.01 * alpha * a)
    # the one box of a periodic reference without times: its value at t = 0
    lo0, hi0 = ref.between(None, None)
    assert np.allclose(lo0[:, 0], np.concatenate([Q_L, [a * w, a * w], [0, 0]]), atol=1e-14)
    assert np.all(hi0 - lo0 <= 1e-14) and np.array_equal(ref.slabs(None)[0], lo0)
    for got, want in zip(ref.slabs(None, 0.5), ref.between(None, None, 0.5)):
        assert np.array_equal(got, want)
    c = np.concatenate([Q_L, DQ_L, DDQ_L])
    assert np.allclose(ref.slabs(None, 0.5)[0][:, 0], c + 0.5 * (lo0[:, 0] - c), rtol=0, atol=1e-14)


def test_alpha_scales_about_the_operating_point_and_rounds_outward(pend_design):
    ref = ReferenceEnclosure("sine:0.3,2", pend_design, 4.0)
    c = np.array([0.6, 0.0, 0.0])
    lo1, hi1 = ref.between(np.array([0.1]), np.array([0.2]))
    for alpha in (0.25, 0.7, 3.0):
        lo, hi = ref.between(np.array([0.1]), np.array([0.2]), alpha)
        want_lo, want_hi = c + alpha * (lo1[:, 0] - c), c + alpha * (hi1[:, 0] - c)
        assert np.all(lo[:, 0] <= want_lo) and np.all(want_hi <= hi[:, 0])
        assert np.all(lo[:, 0] >= np.nextafter(np.nextafter(want_lo, -np.inf), -np.inf))
        assert np.all(hi[:, 0] <= np.nextafter(np.nextafter(want_hi, np.inf), np.inf))


def test_setpoint_is_one_exact_box(pend_design):
    ref = ReferenceEnclosure("setpoint:0.4", pend_design, 4.0)
    assert ref.rigorous and ref.period is None and ref.kind == "constant (closed form)" and ref.name == "setpoint:0.4"
    for lo, hi in (ref.between(None, None), ref.between(np.array([0.0, 1.0]), np.array([1.0, 3.0])), ref.slabs(None)):
        assert lo.shape == (3, 1) and np.array_equal(lo[:, 0], [0.4, 0.0, 0.0]) and np.array_equal(hi, lo)
    lo, hi = ref.between(None, None, 0.5)  # scaled towards q_l = 0.6
    assert lo[0, 0] <= 0.5 <= hi[0, 0] and hi[0, 0] - lo[0, 0] <= 2e-16


def test_a_sampled_reference_is_the_hull_of_its_samples_widened_by_one_step(design, tmp_path):
    """A CSV reference, linear between its rows: the box is [min - step, max + step] of its 0.1 ms samples
    from 0 to t_end inclusive, step the largest change between two samples, per quantity and joint (by hand)."""
    f = tmp_path / "r.csv"
    # joint 1 peaks between two samples (t = 0.01234), joint 2 rises to the end (its maximum at t_end)
    rows = [(0.0, 0.1, 0.0, 2.0, 0.5, 0.0, -1.0), (0.01234, 0.3, 0.1, -1.0, 0.6, 3.0, -0.5),
            (0.02, 0.25, 0.2, 0.5, 0.7, -1.0, 0.0), (1.0, 0.2, 20.0, 0.5, 9.0, 0.0, 50.0)]
    cols = "t,q1,q2,dq1,dq2,ddq1,ddq2"
    f.write_text(cols + "\n" + "".join(",".join(repr(x) for x in r) + "\n" for r in rows))
    ts = np.array([r[0] for r in rows])
    t_end = 0.03
    ref = ReferenceEnclosure(f"csv:{f}", design, t_end)
    assert not ref.rigorous and ref.period is None and ref.name == f"csv:{f}"
    assert ref.kind == "sampled: hull of 0.1 ms samples widened by one step's change (an estimate)"

    def box(N):
        grid = np.arange(N) * 1e-4
        lo, hi = [], []
        for i in range(6):
            x = np.interp(grid, ts, [r[1 + i] for r in rows])
            step = np.max(np.abs(np.diff(x))) if N > 1 else 0.0
            lo.append(x.min() - step)
            hi.append(x.max() + step)
        return np.array(lo), np.array(hi)

    lo, hi = ref.between(None, None)
    want_lo, want_hi = box(301)
    assert lo.shape == (6, 1)
    assert np.allclose(lo[:, 0], want_lo, rtol=0, atol=1e-12) and np.allclose(hi[:, 0], want_hi, rtol=0, atol=1e-12)
    assert lo[0, 0] < 0.1 and hi[0, 0] > 0.3 and hi[4, 0] > 3.0  # the row values between samples are inside
    l2, h2 = ref.between(np.array([0.0]), np.array([0.001]))  # the times are ignored: one box
    assert np.array_equal(l2, lo) and np.array_equal(h2, hi) and np.array_equal(ref.slabs(None)[0], lo)
    # one sample (t_end = 0): no step; two samples: one step
    for t_end, N in ((0.0, 1), (1e-4, 2)):
        lo1, hi1 = ReferenceEnclosure(f"csv:{f}", design, t_end).between(None, None)
        want_lo, want_hi = box(N)
        assert np.allclose(lo1[:, 0], want_lo, rtol=0, atol=1e-12) and np.allclose(hi1[:, 0], want_hi, rtol=0,
                                                                                   atol=1e-12), t_end
    # alpha scales about the operating point (moving: dq_l, ddq_l nonzero)
    c = np.concatenate([Q_L, DQ_L, DDQ_L])
    ls, hs = ref.between(None, None, 0.5)
    assert np.allclose(ls[:, 0], c + 0.5 * (lo[:, 0] - c), rtol=0, atol=1e-14)
    assert np.allclose(hs[:, 0], c + 0.5 * (hi[:, 0] - c), rtol=0, atol=1e-14)
    assert np.all(ls[:, 0] <= c + 0.5 * (lo[:, 0] - c)) and np.all(hs[:, 0] >= c + 0.5 * (hi[:, 0] - c))


def test_a_reference_for_another_robot_is_refused_with_its_name(design):
    with pytest.raises(DesignError) as ei:
        ReferenceEnclosure("exo4", design, 1.0)
    assert str(ei.value) == "--reference exo4 is the 4-DOF trajectory (36); random2_s3 has 2 joints"
    with pytest.raises(DesignError) as ei:
        ReferenceEnclosure("duffing", design, 1.0)
    assert str(ei.value) == "--reference duffing is the 1-DOF reference (34); random2_s3 has 2 joints"
