"""The sampled-data certificate's driver (certify/sampled.py) against independent computations, fast enough for
mutmut to run once per mutant (issue 25, item 5; its linear part is tests/test_mutation_sampled_linear.py).

The remainder: its terms per Taylor variant; the offsets |q_m,j - q(t)|, |dq_m,j - dq(t)| against exact rationals;
[eta] and [u] containing eta and the law's torque at random points of their boxes on a 2-link arm (the offsets at
corners, an uncertain plant at its vertices; eta from an oracle of its own: the law at the measured state, the
plant's forward dynamics at the current one), and equal to ClosedLoop's continuous enclosure where the offsets
vanish (or, for u1, do not enter); the sampled lower bound recomputed at the very points drawn (a recording
generator).  The inputs: a sine's sup, its change within (1 + delay) Ts and its slabs against the reference
sampled in them, the chain's error on it against the chain run from simulate's start.  The tubes: the l1 gains
times the inputs in exact rationals.  The driver with a remainder set by hand (a fixed or growing eta, NaN, a
spent budget): the first tubes, the growth rule, the bounds handed out, every reason with its numbers, the region
and the bisection (a limit set by hand); with the real remainder, every bound it certifies (|e|, |de|, the
measured error, the measurement's error, the command, |tau|, |e''|) against simulate from a phase of the
reference; the refusals, the unstable and the marginal loop; the notes and the record.

The first measurement (mutmut with the fast tests of test_sampled.py and test_containment.py, every fifth mutant:
181 of 248 killed, 73.0%) left alive: the velocity box of the remainder shifted, the sampled points' boxes and
centre wrong (a one-joint pendulum hides a flattened repeat), the first command's offset and the between-sample
term of _outputs, the window of ddq_d's change, the slabs unscaled by alpha, the t_end of a sampled reference,
alpha not handed to the region, the first tubes deflated, the marginal loop (spectral radius 1) let through, the
verdict and bisection conditions, and messages, notes and record keys.  With this file, all 1225 mutants: 1203
killed (98.2%); of the 22 left, 20 are equivalent (B, D of a variant's model are zero where its law lacks them;
einsum's subscripts in capitals; a finer or longer grid of windows; an unused field, argument, value or success
message; the give-up threshold 1e3; the default Starts; a condition the last one implies), and 2 are not: a tie
``bound <= tube`` accepted (no test can produce an exact tie) and the last window of the period dropped (covered
by the windows' extra step for every reference the certificate takes).  A bug it found, since fixed: the reason
after max_iter gave its ratio against the tubes already grown for the next step (at most 1 / (1 + inflate))."""

from __future__ import annotations

import dataclasses
import math
import re
from fractions import Fraction as F
from types import SimpleNamespace

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify import sampled as S
from rfl_codegen.certify.closed_loop import ClosedLoop, ReferenceEnclosure, intended_AK
from rfl_codegen.certify.tracking import design_identity
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.control.registry import REGISTRY, TAYLOR_CONTROLLERS
from rfl_codegen.errors import DesignError
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, parse_uncertainty, payload_robot
from rfl_codegen.sim.references import Reference, make_reference
from rfl_codegen.sim.sensors import initial_sensor_state, preset, sensor_function
from rfl_codegen.sim.simulate import SimConfig, reference_grid, simulate


@pytest.fixture(scope="module")
def arm():
    """A random 2-link arm (viscous friction: the law's D term is live, and so are both offsets of the remainder)."""
    robot = Robot(random_spec(2, seed=3, prismatic=False, friction=True))
    return make_design(robot, np.zeros(2), omega=[12.0, 15.0])


@pytest.fixture(scope="module")
def pend():
    return make_design(load_robot("pendulum1"), "operating_point", [20.0], [100.0])


@pytest.fixture(scope="module")
def arm_loops(arm):
    return {unc: ClosedLoop(arm, "taylor_pd", parse_uncertainty(unc)) for unc in ("", "mass=0.2")}


def _exact(x):
    return [F(float(v)) for v in np.ravel(x)]


# ------------------------------------------------------------------ the remainder: construction and offsets


def test_remainder_takes_the_terms_each_taylor_variant_uses(arm):
    """B and D of the linear model where the variant's law has them (zero otherwise), their magnitudes, and the
    magnitudes of the two blocks of K; only loop.K is read from the loop."""
    n = 2
    rng = np.random.default_rng(1)
    K = rng.normal(size=(n, 2 * n))
    loop = SimpleNamespace(K=K)
    seen = set()
    for name in TAYLOR_CONTROLLERS:
        spec = REGISTRY[name]
        lin = arm.gains[name].lin
        for Ts, delay in ((1e-3, 0), (2e-4, 1)):
            rem = S._Remainder(arm, name, loop, Ts, delay)
            assert (rem.n, rem.Ts, rem.delay) == (n, Ts, delay) and rem.loop is loop
            B = np.array(lin.B, float) if "B" in spec.terms else np.zeros((n, n))
            D = np.array(lin.D, float) if "D" in spec.terms else np.zeros((n, n))
            assert np.array_equal(rem.B, B) and np.array_equal(rem.D, D)
            assert np.array_equal(rem.Bu, np.abs(B)) and np.array_equal(rem.Du, np.abs(D))
            assert np.array_equal(rem.K1, np.abs(K[:, :n])) and np.array_equal(rem.K2, np.abs(K[:, n:]))
        seen.add(("B" in spec.terms, "D" in spec.terms))
    assert seen == {(False, False), (True, False), (True, True)}  # u1, u2, u3 / taylor_pd
    assert np.all(np.abs(arm.gains["taylor_pd"].lin.B) > 0) and np.all(np.diag(arm.gains["taylor_pd"].lin.D) > 0)


def test_remainder_refuses_computed_torque(arm):
    msg = ("the sampled-data certificate covers the Taylor-PD variants (constant A, affine rho); computed_torque "
           "computes A_hat = M(q_meas) (not yet covered)")
    with pytest.raises(DesignError, match="^" + re.escape(msg) + "$"):
        S._Remainder(arm, "computed_torque", SimpleNamespace(K=np.zeros((2, 4))), 1e-3, 0)


@pytest.mark.parametrize("delay", [0, 1])
def test_offsets_are_the_hand_derived_bounds(arm, delay):
    """|q_m,j - q(t)| <= h dq_sup + h T_de + Tmu_e and |dq_m,j - dq(t)| <= h ddq_sup + h Tdd + Tmu_de, h = (1 + delay)
    Ts, per joint; every input different so that a swapped slot shows; exact rationals, to a few ulps."""
    n, Ts = 2, 7e-4
    rem = S._Remainder(arm, "taylor_pd", SimpleNamespace(K=np.ones((n, 2 * n))), Ts, delay)
    T = np.array([0.011, 0.013, 0.17, 0.19])
    Tmu = np.array([0.0023, 0.0029, 0.031, 0.037])
    Tdd = np.array([2.3, 2.9])
    dq_sup, ddq_sup = np.array([0.7, 1.1]), np.array([5.3, 7.9])
    dqb, ddqb = rem._offsets(T, Tmu, Tdd, dq_sup, ddq_sup)
    h = F(1 + delay) * F(Ts)
    for i in range(n):
        ex_q = h * F(dq_sup[i]) + h * F(T[n + i]) + F(Tmu[i])
        ex_dq = h * F(ddq_sup[i]) + h * F(Tdd[i]) + F(Tmu[n + i])
        for got, ex in ((dqb[i], ex_q), (ddqb[i], ex_dq)):
            assert abs(F(float(got)) - ex) <= ex * F(4, 10 ** 16), (got, float(ex))


# ------------------------------------------------------------------ eta, independently


def _eta_oracle(design, plants):
    """eta = ddq - v at (q, dq, v, q_m - q, dq_m - dq) for the plant of parameters par: the law evaluated at the
    measured state on a reference at the measured state itself (so e_m = de_m = 0 and the law's v is ddq_d = v),
    the plant's forward dynamics at the current state under that torque.  ``plants``: par tuple -> Robot."""
    law = controller_function(design, "taylor_pd")

    def eta(q, dq, v, oq, odq, par=()):
        qm, dqm = q + oq, dq + odq
        u = np.array(law(qm, dqm, qm, dqm, v)).ravel()
        robot = plants[tuple(np.round(par, 12))] if len(par) else design.robot
        return robot.forward_dynamics(q, dq, u) - v

    return eta


def _sine_boxes(ref, delay, Ts, slabs):
    h = (1 + delay) * Ts
    edges = np.linspace(0.0, ref.period, slabs + 1)
    return ref.slabs(edges), ref.between(edges[:-1] - h, edges[1:])


TUBES = dict(T=np.array([0.004, 0.006, 0.03, 0.05]), Tm=np.array([0.005, 0.008, 0.04, 0.07]),
             Tmu=np.array([0.002, 0.003, 0.02, 0.025]), Tdd=np.array([1.5, 2.5]))


@pytest.mark.parametrize("delay, unc", [(0, ""), (1, "mass=0.2")])
def test_enclose_contains_eta_and_the_torque_at_points_of_its_boxes(arm, arm_loops, delay, unc):
    """[eta] over the boxes contains eta (the oracle: the law at the measured state, the plant at the current
    one) at random points: q, dq in the reference slab plus the tube, the held command's reference anywhere in
    the slab widened by (1 + delay) Ts to the left, the measured error in its tube, the offsets q_m - q,
    dq_m - dq at corners of their bounds, the parameters at vertices; and [u] contains the law's torque at the
    measured state.  The largest |eta| found is within 2.5x of the enclosure's magnitude."""
    n, Ts = 2, 1e-3
    loop = arm_loops[unc]
    rem = S._Remainder(arm, "taylor_pd", loop, Ts, delay)
    ref = ReferenceEnclosure("sine:0.05,2", arm, 4.0)
    ref_t, ref_j = _sine_boxes(ref, delay, Ts, 8)
    T, Tm, Tmu, Tdd = TUBES["T"], TUBES["Tm"], TUBES["Tmu"], TUBES["Tdd"]
    dq_sup, ddq_sup = np.array([0.16, 0.16]), np.array([0.5, 0.5])
    el, eh, ul, uh = rem.enclose(ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup)
    assert el.shape == eh.shape == ul.shape == uh.shape == (n, 8)
    assert np.all(np.isfinite(el)) and np.all(np.isfinite(eh))
    h = (1 + delay) * Ts
    dqb = h * dq_sup + h * T[n:] + Tmu[:n]
    ddqb = h * ddq_sup + h * Tdd + Tmu[n:]
    plo, phi = loop.par_box
    verts = [np.where(np.array(bits), phi, plo) for bits in np.ndindex(*(2,) * plo.size)] if plo.size else []
    plants = {tuple(np.round(p, 12)): payload_robot(arm.robot, p[:n], p[n]) for p in verts}
    eta_of = _eta_oracle(arm, plants)
    law = controller_function(arm, "taylor_pd")
    K = np.array(intended_AK(arm, "taylor_pd"))[n:]
    rng = np.random.default_rng(11 + delay)
    top = np.zeros(n)
    for k in range(8):
        lo, hi, jl, jh = ref_t[0][:, k], ref_t[1][:, k], ref_j[0][:, k], ref_j[1][:, k]
        for i in range(6):
            q = rng.uniform(lo[:n] - T[:n], hi[:n] + T[:n])
            dq = rng.uniform(lo[n:2 * n] - T[n:], hi[n:2 * n] + T[n:])
            rj = rng.uniform(jl, jh)
            em, dem = rng.uniform(-Tm[:n], Tm[:n]), rng.uniform(-Tm[n:], Tm[n:])
            if i == 0:  # the measured error at a corner too: the command's |K1| Tm_e + |K2| Tm_de is reached
                em, dem = Tm[:n] * np.sign(K[:, :n].sum(1)), Tm[n:] * np.sign(K[:, n:].sum(1))
            v = rj[2 * n:] - K[:, :n] @ em - K[:, n:] @ dem
            oq = np.where(rng.random(n) < 0.5, -1.0, 1.0) * dqb
            odq = np.where(rng.random(n) < 0.5, -1.0, 1.0) * ddqb
            par = verts[rng.integers(len(verts))] if verts else ()
            eta = eta_of(q, dq, v, oq, odq, par)
            top = np.maximum(top, np.abs(eta))
            assert np.all(el[:, k] <= eta) and np.all(eta <= eh[:, k]), (k, el[:, k], eta, eh[:, k])
            qd, dqd = rj[:n], rj[n:2 * n]
            u = np.array(law(qd - em, dqd - dem, qd, dqd, rj[2 * n:])).ravel()
            assert np.all(ul[:, k] <= u) and np.all(u <= uh[:, k]), (k, ul[:, k], u, uh[:, k])
    assert np.all(top >= 0.4 * np.max(np.maximum(np.abs(el), np.abs(eh)), axis=1))


def test_enclose_without_offsets_is_the_continuous_enclosure(arm, arm_loops):
    """With no offsets (dq_sup = ddq_sup = 0, no velocity tube, Tmu = Tdd = 0), the measured error's tube equal to
    the error's and the held command's reference the current one, the sampled-data remainder is ClosedLoop's
    continuous one, operation for operation; and so it is for u1 (no B, no D: the offsets do not enter) with
    any tubes."""
    n, loop = 2, arm_loops["mass=0.2"]
    rem = S._Remainder(arm, "taylor_pd", loop, 1e-3, 1)
    ref = ReferenceEnclosure("sine:0.05,2", arm, 4.0)
    ref_t = ref.slabs(np.linspace(0.0, ref.period, 7))
    T = np.array([0.004, 0.006, 0.0, 0.0])
    got = rem.enclose(ref_t, ref_t, T, T.copy(), np.zeros(2 * n), np.zeros(n), np.zeros(n), np.zeros(n))
    want = loop.enclose(ref_t[0], ref_t[1], T)
    for g, w in zip(got, want):
        assert g.shape == w.shape and np.allclose(g, w, rtol=1e-15, atol=0)
    u1 = ClosedLoop(arm, "u1", parse_uncertainty(""))
    rem1 = S._Remainder(arm, "u1", u1, 1e-3, 0)
    T1 = np.array([0.004, 0.006, 0.03, 0.05])
    got1 = rem1.enclose(ref_t, ref_t, T1, T1.copy(), TUBES["Tmu"], TUBES["Tdd"], np.ones(n), np.ones(n))
    for g, w in zip(got1, u1.enclose(ref_t[0], ref_t[1], T1)):
        assert g.shape == w.shape and np.allclose(g, w, rtol=1e-15, atol=0)
    # and each offset widens it on every joint and slab: q_m - q (through dq_sup, B) and dq_m - dq (ddq_sup, D)
    T2 = np.array([0.004, 0.006, 0.0, 0.0])
    wide = rem.enclose(ref_t, ref_t, T2, T2.copy(), np.array([0.0, 0.0, 0.0, 0.0]), np.zeros(n), np.ones(n),
                       np.zeros(n))
    assert np.all(wide[1] > got[1]) and np.all(wide[0] < got[0])
    wide2 = rem.enclose(ref_t, ref_t, T2, T2.copy(), np.zeros(2 * n), np.zeros(n), np.zeros(n), np.ones(n) * 50)
    assert np.all(wide2[1] > got[1]) and np.all(wide2[0] < got[0])


# ------------------------------------------------------------------ the sampled lower bound


class _FakeRng:
    """Stands in for np.random.default_rng(seed): random(shape) returns fractions drawn once here, recorded."""

    def __init__(self, gen):
        self.gen, self.draws, self.seeds = gen, [], []

    def __call__(self, seed=None):
        self.seeds.append(seed)
        return self

    def random(self, shape):
        u = self.gen.random(shape)
        u[:, 0] = 0.0  # a lower corner and an upper corner among the points
        u[:, -1] = 1.0
        self.draws.append(u)
        return u


@pytest.mark.parametrize("delay", [0, 1])
def test_sample_is_eta_at_the_centres_and_at_the_points_drawn(arm, arm_loops, monkeypatch, delay):
    """max |eta| over the boxes' centres and the points lo + u (hi - lo) for the fractions u the generator gave,
    the boxes built here from the tubes (q, dq: slab +- tube; v: the held reference's ddq_d +- |K1| Tm_e +
    |K2| Tm_de; the offsets +- their bounds) and eta from the oracle; below the enclosure's magnitude."""
    n, Ts, loop = 2, 1e-3, arm_loops[""]
    rem = S._Remainder(arm, "taylor_pd", loop, Ts, delay)
    ref = ReferenceEnclosure("sine:0.05,2", arm, 4.0)
    ref_t, ref_j = _sine_boxes(ref, delay, Ts, 3)
    T, Tm, Tmu, Tdd = TUBES["T"], TUBES["Tm"], TUBES["Tmu"], TUBES["Tdd"]
    dq_sup, ddq_sup = np.array([0.16, 0.2]), np.array([0.5, 0.6])
    fake = _FakeRng(np.random.default_rng(3))
    monkeypatch.setattr(S.np.random, "default_rng", fake)
    got = rem.sample(ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup, per_box=3, seed=5)
    monkeypatch.undo()
    assert fake.seeds == [5] and len(fake.draws) == 2 and fake.draws[0].shape == (5 * n, 3)
    h = (1 + delay) * Ts
    dqb, ddqb = h * dq_sup + h * T[n:] + Tmu[:n], h * ddq_sup + h * Tdd + Tmu[n:]
    vr = np.abs(loop.K[:, :n]) @ Tm[:n] + np.abs(loop.K[:, n:]) @ Tm[n:]
    eta_of = _eta_oracle(arm, {})
    want = np.zeros(n)
    for k in range(3):
        lo = np.concatenate([ref_t[0][:n, k] - T[:n], ref_t[0][n:2 * n, k] - T[n:], ref_j[0][2 * n:, k] - vr, -dqb, -ddqb])
        hi = np.concatenate([ref_t[1][:n, k] + T[:n], ref_t[1][n:2 * n, k] + T[n:], ref_j[1][2 * n:, k] + vr, dqb, ddqb])
        for z in [0.5 * (lo + hi)] + [lo + u[:, k] * (hi - lo) for u in fake.draws]:
            want = np.maximum(want, np.abs(eta_of(*(z[i * n:(i + 1) * n] for i in range(5)))))
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12)
    el, eh, _, _ = rem.enclose(ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup)
    assert np.all(got <= np.max(np.maximum(np.abs(el), np.abs(eh)), axis=1))
    # the defaults: four points per box (the centre and three drawn), seed 0, reproducible
    a = rem.sample(ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup)
    fake2 = _FakeRng(np.random.default_rng(4))
    monkeypatch.setattr(S.np.random, "default_rng", fake2)
    rem.sample(ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup)
    monkeypatch.undo()
    assert fake2.seeds == [0] and len(fake2.draws) == 3
    assert np.array_equal(a, rem.sample(ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup, per_box=4, seed=0))


def test_sample_with_parameters_takes_them_from_their_box(arm, arm_loops, monkeypatch):
    """With an uncertain plant the parameters are drawn in their box too: the fractions 0 and 1 are its vertices."""
    n, Ts, loop = 2, 1e-3, arm_loops["mass=0.2"]
    rem = S._Remainder(arm, "taylor_pd", loop, Ts, 0)
    ref = ReferenceEnclosure("setpoint:0.05", arm, 4.0)
    box = ref.between(None, None)
    T, Tm, Tmu, Tdd = TUBES["T"], TUBES["Tm"], TUBES["Tmu"], TUBES["Tdd"]
    z0 = np.zeros(n)
    fake = _FakeRng(np.random.default_rng(8))
    monkeypatch.setattr(S.np.random, "default_rng", fake)
    got = rem.sample(box, box, T, Tm, Tmu, Tdd, z0, z0, per_box=3)
    monkeypatch.undo()
    plo, phi = loop.par_box
    assert fake.draws[0].shape == (5 * n + plo.size, 1)
    dqb, ddqb = Ts * T[n:] + Tmu[:n], Ts * Tdd + Tmu[n:]
    vr = np.abs(loop.K[:, :n]) @ Tm[:n] + np.abs(loop.K[:, n:]) @ Tm[n:]
    lo = np.concatenate([box[0][:n, 0] - T[:n], box[0][n:2 * n, 0] - T[n:], box[0][2 * n:, 0] - vr, -dqb, -ddqb, plo])
    hi = np.concatenate([box[1][:n, 0] + T[:n], box[1][n:2 * n, 0] + T[n:], box[1][2 * n:, 0] + vr, dqb, ddqb, phi])
    pts = [0.5 * (lo + hi)] + [lo + u[:, 0] * (hi - lo) for u in fake.draws]
    plants = {tuple(np.round(z[5 * n:], 12)): payload_robot(arm.robot, z[5 * n:5 * n + n], z[5 * n + n]) for z in pts}
    eta_of = _eta_oracle(arm, plants)
    want = np.max([np.abs(eta_of(*(z[i * n:(i + 1) * n] for i in range(5)), z[5 * n:])) for z in pts], axis=0)
    assert np.allclose(got, want, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ the inputs of the discrete loop


@pytest.mark.parametrize("delay", [0, 1])
def test_exogenous_bounds_a_sine_and_its_windows(arm, delay):
    """For q_d = q_l + a sin(w t): dq_sup = a w, ddq_sup = a w^2 (enclosures: not below, and close), the change of
    ddq_d within (1 + delay) Ts not below 2 a w^2 sin(w h / 2) and not above its value over h + one step; the
    slabs contain the reference at their points, the widened slabs the reference (1 + delay) Ts earlier; r the
    chain's error plus the start-up offset's, as reference_mismatch_bound and start_offset_gain give them."""
    n, Ts, a, P = 2, 1e-3, 0.05, 2.0
    w = 2 * math.pi / P
    ref = ReferenceEnclosure(f"sine:{a},{P}", arm, 4.0)
    scfg = preset("pendulum")
    G = np.arange(16.0).reshape(4, 4) / 16.0 + 0.5  # a stand-in start gain: every entry different
    ex = S._exogenous(ref, 1.0, Ts, delay, scfg, G, 16)
    h = (1 + delay) * Ts
    assert np.all(ex.dq_sup >= a * w) and np.all(ex.dq_sup <= a * w * (1 + 1e-6))
    assert np.all(ex.ddq_sup >= a * w * w) and np.all(ex.ddq_sup <= a * w * w * (1 + 1e-6))
    step = Ts
    assert np.all(ex.dddq >= 2 * a * w * w * math.sin(w * h / 2))
    assert np.all(ex.dddq <= 2 * a * w * w * math.sin(w * (h + step) / 2) * (1 + 1e-3))
    q_l = np.array(arm.lin.point.q_l, float)
    q_sup = np.maximum(np.abs(q_l + a), np.abs(q_l - a))
    rq, rv = S.reference_mismatch_bound(scfg, Ts, ex.dq_sup, ex.ddq_sup)
    r = np.concatenate([rq, rv]) + G @ np.concatenate([q_sup, ex.dq_sup])
    assert np.all(ex.r >= r) and np.all(ex.r <= r * (1 + 1e-9))
    # alpha scales the deviation from the operating point (q_l = 0 here) in every box
    half = S._exogenous(ref, 0.5, Ts, delay, scfg, G, 16)
    for a_, b_ in ((half.ref_t, ex.ref_t), (half.ref_j, ex.ref_j)):
        assert np.allclose(a_[0], 0.5 * b_[0], rtol=1e-12, atol=1e-300) and np.all(a_[0] <= 0.5 * b_[0])
        assert np.allclose(a_[1], 0.5 * b_[1], rtol=1e-12, atol=1e-300) and np.all(a_[1] >= 0.5 * b_[1])
    assert np.allclose(half.dddq, 0.5 * ex.dddq, rtol=1e-9) and np.allclose(half.dq_sup, 0.5 * ex.dq_sup, rtol=1e-12)
    # the slabs against the reference sampled inside them, and (1 + delay) Ts before them
    edges = np.linspace(0.0, P, 17)
    assert ex.ref_t[0].shape == ex.ref_j[0].shape == (3 * n, 16)
    grid = np.linspace(0.0, 1.0, 41)
    for k in range(16):
        t = edges[k] + grid * (edges[k + 1] - edges[k])
        now = make_reference(f"sine:{a},{P}", t, n, arm.robot.name, q_l=arm.lin.point.q_l)
        back = make_reference(f"sine:{a},{P}", np.concatenate([t - h, t - h * grid]), n, arm.robot.name,
                              q_l=arm.lin.point.q_l)
        for box, r_ in ((ex.ref_t, now), (ex.ref_j, now), (ex.ref_j, back)):
            x = np.hstack([r_.q_d, r_.dq_d, r_.ddq_d]).T
            assert np.all(box[0][:, k:k + 1] <= x + 1e-15) and np.all(x - 1e-15 <= box[1][:, k:k + 1])
        # and the widened slab is not wider than the reference over [t_k - h, t_k+1] (plus rounding)
        span = make_reference(f"sine:{a},{P}", np.linspace(edges[k] - h, edges[k + 1], 200), n, arm.robot.name,
                              q_l=arm.lin.point.q_l)
        x = np.hstack([span.q_d, span.dq_d, span.ddq_d]).T
        tol = 1e-6 * np.array([1.0, 1.0, w, w, w * w, w * w])[:, None] + 1e-9
        assert np.all(ex.ref_j[0][:, k:k + 1] >= x.min(axis=1, keepdims=True) - tol - 2e-5)
        assert np.all(ex.ref_j[1][:, k:k + 1] <= x.max(axis=1, keepdims=True) + tol + 2e-5)


def test_exogenous_of_a_setpoint_and_a_scaled_reference(arm):
    """A set-point: one box, its own reference for both the slab and the held sample, no change of ddq_d; alpha
    scales the deviation from the operating point (the set-point 0.3 at alpha 0.5 is the set-point 0.15 about
    q_l = 0)."""
    n, Ts = 2, 1e-3
    G = np.zeros((4, 4))
    ex = S._exogenous(ReferenceEnclosure("setpoint:0.3", arm, 4.0), 0.5, Ts, 1, preset("ideal"), G, 8)
    assert ex.ref_t[0].shape == (3 * n, 1)
    for box in (ex.ref_t, ex.ref_j):
        assert np.allclose(box[0][:n], 0.15, rtol=1e-12) and np.allclose(box[1][:n], 0.15, rtol=1e-12)
        assert np.all(box[0][:n] <= 0.15) and np.all(box[1][:n] >= 0.15)
    assert np.all(ex.dddq >= 0) and np.all(ex.dddq <= 1e-300)
    assert np.all(ex.dq_sup <= 1e-300) and np.all(ex.ddq_sup <= 1e-300) and np.all(ex.r <= 1e-300)
    # the start-up offset's gain acts on the positions' magnitude (not their deviation) and the velocities
    G2 = np.eye(4) + np.ones((4, 4))
    ex2 = S._exogenous(ReferenceEnclosure("setpoint:0.3", arm, 4.0), 1.0, Ts, 0, preset("ideal"), G2, 8)
    want = G2 @ np.array([0.3, 0.3, 0.0, 0.0])
    assert np.all(ex2.r >= want) and np.all(ex2.r <= want * (1 + 1e-12))


def test_exogenous_r_bounds_the_chain_on_the_reference_from_simulates_start(arm):
    """r bounds |p_d(t_k) - the chain's output| for the sensor chain run on the sine from initial_sensor_state at
    t = 0 (as simulate starts it), over two periods; and it is not far above it."""
    n, Ts, a, P = 2, 1e-3, 0.05, 0.5
    scfg = preset("pendulum")
    Af, Bf, Cf, Df, _ = S.sensor_matrices(scfg, n, Ts, [True, True])
    G = S.start_offset_gain(scfg, n, Ts, Af, Bf, Cf)
    ex = S._exogenous(ReferenceEnclosure(f"sine:{a},{P}", arm, 4.0), 1.0, Ts, 0, scfg, G, 16)
    t = np.arange(0, 2 * P, Ts)
    ref = make_reference(f"sine:{a},{P}", t, n, arm.robot.name, q_l=arm.lin.point.q_l)
    f = sensor_function(dataclasses.replace(scfg, encoder_counts=None), n, Ts, [True, True])
    s = np.asarray(initial_sensor_state(scfg, ref.q_d[0], ref.dq_d[0]), float)
    worst = np.zeros(2 * n)
    for k in range(t.size):
        qm, vm, s = (np.array(x, float).ravel() for x in f(ref.q_d[k], ref.dq_d[k], s))
        worst = np.maximum(worst, np.abs(np.concatenate([ref.q_d[k] - qm, ref.dq_d[k] - vm])))
    assert np.all(worst <= ex.r) and np.all(ex.r <= 3.0 * worst)


# ------------------------------------------------------------------ from the inputs to the tubes


def _hand_outputs(H, Zs, n, K, Df, wbar, dbar, r, Ts):
    """Exact rationals: Y = H [w; w; d; r] (+ Zs |K| (|Df_q| d + r)) with its relative margin of 1e-12, e between
    the samples: + Ts^2/8 |a| + Ts^2/2 w, de: + Ts w."""
    u = _exact(np.concatenate([wbar, wbar, dbar, r]))
    Y = [sum(F(float(H[i, j])) * u[j] for j in range(len(u))) for i in range(H.shape[0])]
    if Zs is not None:
        m0 = [sum(abs(F(float(Df[i, j]))) * F(float(dbar[j])) for j in range(n)) + F(float(r[i]))
              for i in range(Df.shape[0])]
        km = [sum(abs(F(float(K[i, j]))) * m0[j] for j in range(K.shape[1])) for i in range(n)]
        Y = [Y[i] + sum(F(float(Zs[i, j])) * km[j] for j in range(n)) for i in range(len(Y))]
    Y = [y * (1 + F(1, 10 ** 12)) for y in Y]
    ts, w = F(Ts), _exact(wbar)
    Te = [Y[i] + ts * ts / 8 * Y[4 * n + i] + ts * ts / 2 * w[i] for i in range(n)]
    Tde = [Y[n + i] + ts * w[i] for i in range(n)]
    return Te + Tde, Y[2 * n:4 * n], Y[4 * n:5 * n], Y[5 * n:]


@pytest.mark.parametrize("with_delay", [False, True])
def test_outputs_are_the_l1_gains_times_the_inputs(with_delay):
    """T, Tm, a_bar, Tmu against exact rationals (with the 1e-12 margin on the l1 part): not below them but for
    rounding, and not above them by more.  Rows e, de, e_m, de_m, a, e - e_m, de - de_m; columns w (e), w (de), d, r."""
    n, Ts = 2, 3e-3
    rng = np.random.default_rng(2 + with_delay)
    H = rng.uniform(0.1, 2.0, size=(7 * n, 5 * n))
    Zs = rng.uniform(0.1, 1.0, size=(7 * n, n)) if with_delay else None
    K = rng.normal(size=(n, 2 * n)) * 10
    Df = rng.normal(size=(2 * n, 2 * n))
    wbar, dbar, r = rng.uniform(0.5, 3.0, n), rng.uniform(1e-4, 1e-3, n), rng.uniform(1e-3, 1e-2, 2 * n)
    got = S._outputs(H, Zs, n, K, Df, wbar, dbar, r, Ts)
    want = _hand_outputs(H, Zs, n, K, Df, wbar, dbar, r, Ts)
    assert [len(g) for g in got] == [2 * n, 2 * n, n, 2 * n]
    for g, w_ in zip(got, want):
        for gi, wi in zip(g, w_):
            assert F(float(gi)) >= wi * (1 - F(1, 10 ** 15)), (float(gi), float(wi))
            assert F(float(gi)) <= wi * (1 + F(1, 10 ** 14)), (float(gi), float(wi))


# ------------------------------------------------------------------ the driver: refusals and the unstable loop


def test_certify_sampled_refusals(pend):
    def refused(msg, **kw):
        args = dict(Ts=1e-3, sensors="pendulum", delay=0, reference="setpoint:0.5") | kw
        with pytest.raises(DesignError, match="^" + re.escape(msg) + "$"):
            S.certify_sampled(pend, **args)

    refused("certify_sampled: give a reference (e.g. exo4, setpoint:0.5, duffing, csv:FILE)", reference=None, Ts=-1.0)
    for Ts in (0.0, -1e-3, math.nan, math.inf):
        refused("--ts: the controller period must be a finite number of seconds > 0", Ts=Ts, delay=5)
    for delay in (2, -1):
        refused("--delay: the sampled-data certificate models a delay of 0 or 1 controller period", delay=delay)
    with pytest.raises(DesignError, match="Taylor-PD"):  # the remainder's refusal, reached past the linear loop
        S.certify_sampled(pend, 1e-3, "pendulum", 0, controller="computed_torque", reference="setpoint:0.5")


def _loop_of(design, Ts, sensors, delay, controller="taylor_pd"):
    n = design.robot.n
    K = intended_AK(design, controller)[n:]
    Af, Bf, Cf, Df, dbar = S.sensor_matrices(preset(sensors), n, Ts, [True] * n)
    return S.discrete_loop(K, Af, Bf, Cf, Df, Ts, delay), dbar


@pytest.mark.parametrize("delay", [0, 1])
def test_an_unstable_sampled_loop_is_refused_with_its_spectral_radius(pend, delay):
    Ts = 0.2
    dl, dbar = _loop_of(pend, Ts, "pendulum", delay)
    sr = float(np.max(np.abs(np.linalg.eigvals(dl.Phi))))
    assert sr >= 1.0
    c = S.certify_sampled(pend, Ts, "pendulum", delay, reference="setpoint:0.5")
    assert c.verdict == "not certified" and not c.certified and c.amplitude == 0.0
    d = ", one-period delay" if delay else ""
    assert c.reasons == [f"the sampled-data linear loop (ZOH at Ts = 0.2 s, sensors 'pendulum'{d}) is unstable: the "
                         f"spectral radius of its transition matrix is {sr:.6g} >= 1, so no reference amplitude can "
                         "be certified (a shorter Ts, a faster chain or lower gains)"]
    for k in ("tracking_bound", "velocity_bound", "region", "eta_upper", "eta_lower", "eta_norm_upper",
              "torque_upper"):
        assert getattr(c, k) is None, k
    assert c.iterations == [] and c.L1.shape == c.L1_estimate.shape == (7, 5)
    assert not np.any(c.L1) and not np.any(c.L1_estimate)
    assert c.decay == S.decay(dl)
    assert c.loop["spectral_radius"] == pytest.approx(sr, rel=1e-12) and "l1_steps" not in c.loop
    assert c.loop["ts"] == Ts and c.loop["delay"] == delay and c.loop["sensors"] == "pendulum"
    assert c.as_dict()["verdict"] == "not certified" and 0 <= c.seconds < 60


def test_a_marginal_loop_is_refused_too(pend, monkeypatch):
    """Zero gains and ideal sensors: the discrete loop is the double integrator, its spectral radius exactly 1, which
    is not below 1: refused as unstable (not left to the l1 sums)."""
    monkeypatch.setattr(S, "intended_AK", lambda d, c: np.block([[np.zeros((1, 1)), np.eye(1)], [np.zeros((1, 2))]]))
    c = S.certify_sampled(pend, 1e-3, "ideal", 0, reference="setpoint:0.5")
    assert c.loop["spectral_radius"] == 1.0 and c.verdict == "not certified" and "is 1 >= 1" in c.reasons[0]


# ------------------------------------------------------------------ the tube iteration, with a remainder set by hand


class _Rem:
    """A remainder whose enclosure is given: eta(tubes) per joint (a function of the assumed tubes), tau fixed;
    records what it is asked."""

    calls: list = []
    eta_of = None
    tau = None
    lower = None

    def __init__(self, design, name, loop, Ts, delay):
        self.args, self.loop = (name, Ts, delay), loop
        _Rem.made.append(self)

    def enclose(self, ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup):
        _Rem.calls.append(dict(T=T.copy(), Tm=Tm.copy(), Tmu=Tmu.copy(), Tdd=Tdd.copy(), ref_t=ref_t, ref_j=ref_j,
                               dq_sup=dq_sup, ddq_sup=ddq_sup))
        e = np.asarray(_Rem.eta_of(len(_Rem.calls), T), float)
        K = ref_t[0].shape[1]
        # different values per slab and end: the largest magnitude is eta's lower end and u's upper end
        el, eh = -np.outer(e, np.linspace(1.0, 0.5, K)), np.outer(e, np.linspace(0.25, 1.0, K))
        ul, uh = -np.outer(_Rem.tau, np.linspace(0.5, 1.0, K)), np.outer(_Rem.tau, np.linspace(1.0, 0.1, K))
        return el, eh, ul, uh

    def sample(self, ref_t, ref_j, T, Tm, Tmu, Tdd, dq_sup, ddq_sup):
        _Rem.sampled.append((T.copy(), Tm.copy(), Tmu.copy(), Tdd.copy()))
        return _Rem.lower


@pytest.fixture
def fake_rem(monkeypatch):
    _Rem.calls, _Rem.made, _Rem.sampled = [], [], []
    _Rem.tau, _Rem.lower = np.array([3.0]), np.array([0.5])
    monkeypatch.setattr(S, "_Remainder", _Rem)
    return _Rem


def _setup(design, Ts, sensors, delay, spec, alpha=1.0, slabs=512, controller="taylor_pd"):
    """The discrete loop's pieces and the inputs' bounds, from sampled_linear (tested on its own) and _exogenous."""
    n = design.robot.n
    dl, dbar = _loop_of(design, Ts, sensors, delay, controller)
    H, _, Zs, _ = S.l1_discrete(dl)
    scfg = preset(sensors)
    Af, Bf, Cf, Df, _ = S.sensor_matrices(scfg, n, Ts, [True] * n)
    G = S.start_offset_gain(scfg, n, Ts, Af, Bf, Cf)
    ex = S._exogenous(ReferenceEnclosure(spec, design, 20.0), alpha, Ts, delay, scfg, G, slabs)
    K = intended_AK(design, controller)[n:]
    return SimpleNamespace(H=H, Zs=Zs, K=K, Df=Df, dbar=dbar, ex=ex, n=n, Ts=Ts)


def _tubes(s, eta):
    """The hand-derived tubes for a remainder bound eta: (T, Tm, a_bar, Tmu, Tdd), floats."""
    w = s.ex.dddq + eta
    T, Tm, a, Tmu = (np.array([float(x) for x in v]) for v in _hand_outputs(s.H, s.Zs, s.n, s.K, s.Df, w, s.dbar,
                                                                            s.ex.r, s.Ts))
    return T, Tm, a, Tmu, s.ex.dddq + a + eta


def _close(a, b, rel=1e-12):
    return np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=rel, atol=1e-300)


@pytest.mark.parametrize("delay", [0, 1])
def test_iteration_with_a_fixed_remainder_closes_at_once_on_the_hand_derived_tubes(pend, fake_rem, delay):
    """A remainder bound E that does not depend on the tubes: the first tubes are those of eta = 0 inflated by
    15% (+1e-12), and the bounds they give (those of E) lie inside them, so the certificate holds at the first
    iteration with exactly those bounds, handed out as they are."""
    E = np.array([1e-3])
    fake_rem.eta_of = lambda k, T: E
    Ts, spec = 1e-3, "setpoint:0.5"
    s = _setup(pend, Ts, "pendulum", delay, spec)
    c = S.certify_sampled(pend, Ts, "pendulum", delay, reference=spec)
    assert c.certified, c.reasons
    assert [m.args for m in fake_rem.made] == [("taylor_pd", Ts, delay)]
    T0, Tm0, a0, Tmu0, _ = _tubes(s, 0.0)
    first = fake_rem.calls[0]
    assert _close(first["T"], T0 * 1.15 + 1e-12) and _close(first["Tm"], Tm0 * 1.15 + 1e-12)
    assert _close(first["Tmu"], Tmu0 * 1.15 + 1e-12) and _close(first["Tdd"], (s.ex.dddq + a0) * 1.15 + 1e-12)
    for k in ("dq_sup", "ddq_sup"):
        assert np.array_equal(first[k], getattr(s.ex, k))
    assert np.array_equal(first["ref_t"][0], s.ex.ref_t[0]) and np.array_equal(first["ref_j"][1], s.ex.ref_j[1])
    T, Tm, a, Tmu, Tdd = _tubes(s, E)
    assert len(fake_rem.calls) == 1 and len(c.iterations) == 1
    assert _close(c.tracking_bound, T[:1]) and _close(c.velocity_bound, T[1:])
    assert _close(c.loop["measured_bound"], Tm) and _close(c.loop["command_bound"], a)
    assert _close(c.loop["measurement_error_bound"], Tmu) and _close(c.loop["acceleration_error_bound"], Tdd)
    assert _close(c.loop["reference_error_bound"], s.ex.r, 0)
    assert _close(c.eta_upper, E, 0) and _close(c.torque_upper, fake_rem.tau, 0)
    assert c.eta_norm_upper == pytest.approx(float(np.linalg.norm(E)), rel=1e-15)
    assert np.array_equal(c.eta_lower, fake_rem.lower)
    # the lower bound is sampled over the tubes the enclosure was taken over
    assert len(fake_rem.sampled) == 1 and all(np.array_equal(x, first[k]) for x, k in
                                              zip(fake_rem.sampled[0], ("T", "Tm", "Tmu", "Tdd")))
    it = c.iterations[0]
    assert _close(it["assumed"], first["T"], 0) and _close(it["bound"], T) and _close(it["eta_upper"], E, 0)
    assert _close(it["assumed_measured"], first["Tm"], 0) and _close(it["bound_measured"], Tm)
    assert c.amplitude == 1.0 and c.loop["amplitude_checked"] == 1.0 and c.loop["l1_steps"] > 0
    assert c.reasons == []


def test_iteration_grows_the_tubes_by_the_rule_until_they_hold(pend, fake_rem):
    """A larger fixed E: the first bounds exceed the first tubes; the next tubes are max(tube, bound * 1.15 +
    1e-12) entry by entry, and those hold (a fixed E gives the same bounds again)."""
    E = np.array([6.0])
    fake_rem.eta_of = lambda k, T: E
    Ts, spec = 1e-3, "setpoint:0.5"
    s = _setup(pend, Ts, "pendulum", 1, spec)
    c = S.certify_sampled(pend, Ts, "pendulum", 1, reference=spec, inflate=0.3)
    assert c.certified, c.reasons
    T0, Tm0, a0, Tmu0, _ = _tubes(s, 0.0)
    T, Tm, a, Tmu, Tdd = _tubes(s, E)
    first, second = fake_rem.calls
    assert _close(first["T"], T0 * 1.3 + 1e-12)
    assert np.any(T > first["T"])  # the first step does not hold
    for key, new in (("T", T), ("Tm", Tm), ("Tmu", Tmu), ("Tdd", Tdd)):
        assert _close(second[key], np.maximum(first[key], new * 1.3 + 1e-12)), key
    assert len(c.iterations) == 2 and _close(c.tracking_bound, T[:1]) and _close(c.loop["measured_bound"], Tm)


def test_iteration_that_diverges_says_by_how_much(pend, fake_rem):
    """eta growing with the assumed tube (ten times its error part): the bound grows with the tube and passes
    1e3, where the iteration stops; the reason gives the last bound / assumed ratio."""
    fake_rem.eta_of = lambda k, T: np.array([1e4 * T[0] + 1.0])
    Ts, spec = 1e-3, "setpoint:0.5"
    s = _setup(pend, Ts, "pendulum", 0, spec)
    c = S.certify_sampled(pend, Ts, "pendulum", 0, reference=spec, max_iter=50)
    assert c.verdict == "not certified" and c.tracking_bound is None and c.amplitude is None
    bounds = [max(it["bound"]) for it in c.iterations]
    assert bounds[-1] > 1e3 and all(b <= 1e3 for b in bounds[:-1]) and len(bounds) < 50
    last = fake_rem.calls[-1]
    eta = 1e4 * last["T"][0] + 1.0
    new = _tubes(s, np.array([eta]))
    new = [new[0], new[1], new[3], new[4]]
    tubes = [last[k] for k in ("T", "Tm", "Tmu", "Tdd")]
    g = max(float(np.max(a / np.maximum(b, 1e-300))) for a, b in zip(new, tubes))
    assert c.reasons == [f"no self-consistent region: the bound on the error grows with the error it assumes (last "
                         f"step: bound / assumed = {g:.3g}; the loop gain of the argument is not below 1)"]
    assert c.loop["amplitude_checked"] == 1.0 and "measured_bound" not in c.loop
    # a jump from small tubes (all below 1) to a bound past 1e3: the ratio against those small tubes
    fake_rem.calls.clear()
    fake_rem.eta_of = lambda k, T: np.array([0.01 if k == 1 else 1e6])
    c = S.certify_sampled(pend, Ts, "pendulum", 0, reference=spec)
    last = fake_rem.calls[-1]
    assert len(c.iterations) == 2 and max(float(np.max(last[k])) for k in ("T", "Tm", "Tmu", "Tdd")) < 1
    new = _tubes(s, np.array([1e6]))
    g = max(float(np.max(a / last[k])) for a, k in zip([new[0], new[1], new[3], new[4]], ("T", "Tm", "Tmu", "Tdd")))
    assert f"(last step: bound / assumed = {g:.3g};" in c.reasons[0]


def test_max_iter_reason_gives_the_last_steps_ratio(pend, fake_rem):
    """The reason's ratio is that of the last step: its bounds over the tubes it assumed (> 1: it did not hold)."""
    fake_rem.eta_of = lambda k, T: np.array([0.01 * 2.0 ** k])
    Ts, spec = 1e-3, "setpoint:0.5"
    s = _setup(pend, Ts, "pendulum", 0, spec)
    c = S.certify_sampled(pend, Ts, "pendulum", 0, reference=spec, max_iter=4)
    last = fake_rem.calls[-1]
    T, Tm, _, Tmu, Tdd = _tubes(s, np.array([0.01 * 2.0 ** 4]))
    g = max(float(np.max(a / b)) for a, b in zip([T, Tm, Tmu, Tdd], [last[k] for k in ("T", "Tm", "Tmu", "Tdd")]))
    assert g > 1
    assert f"bound / assumed = {g:.3g};" in c.reasons[0]


def test_iteration_stops_at_max_iter(pend, fake_rem):
    """A bound that keeps growing, slowly (it never passes 1e3): max_iter iterations (30 unless told), then the
    reason."""
    fake_rem.eta_of = lambda k, T: np.array([0.01 * 2.0 ** k])
    Ts, spec = 1e-3, "setpoint:0.5"
    c = S.certify_sampled(pend, Ts, "pendulum", 0, reference=spec, max_iter=4)
    assert len(fake_rem.calls) == 4 and len(c.iterations) == 4 and not c.certified
    assert re.fullmatch(r"no self-consistent region after 4 iterations \(last step: bound / assumed = [0-9.e+-]+; the "
                        r"tube was still growing\)", c.reasons[0])
    fake_rem.calls.clear()
    fake_rem.eta_of = lambda k, T: np.array([0.02 * 1.3 ** k])
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="setpoint:0.5")
    assert len(c.iterations) == 30 and max(c.iterations[-1]["bound"]) < 1e3 and not c.certified


@pytest.mark.parametrize("where", ["eta", "tau"])
def test_an_enclosure_that_fails_is_reported(pend, fake_rem, where):
    """NaN from the enclosure (M(q) not shown regular), at once or after the tube grew for two iterations."""
    base = "the closed loop could not be enclosed over the region (M(q) not shown regular by the interval solve)"

    def eta(k, T):
        return np.array([math.nan if (where == "eta" and k == 1) else 6.0 * k])

    fake_rem.eta_of = eta
    fake_rem.tau = np.array([math.nan if where == "tau" else 3.0])
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="setpoint:0.5")
    assert c.verdict == "not certified" and c.reasons == [base] and c.iterations == []
    # after growing: eta NaN at the third call
    fake_rem.calls.clear()
    fake_rem.tau = np.array([3.0])
    # (small tubes, below 1, and the ratio of the last iteration, not of the first)
    fake_rem.eta_of = lambda k, T: np.array([math.nan if k == 4 else 0.05 * 4.0 ** k])
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="setpoint:0.5")
    its = c.iterations
    assert len(its) == 3 and max(its[-1]["assumed"]) < 1 and max(its[-1]["bound"]) < 1
    g = float(np.max(np.asarray(its[-1]["bound"]) / np.asarray(its[-1]["assumed"])))
    g1 = float(np.max(np.asarray(its[1]["bound"]) / np.asarray(its[1]["assumed"])))
    assert g > 1 and f"{g:.3g}" != f"{g1:.3g}"
    assert c.reasons == [base + f", after the tube grew for 3 iteration(s) (last step: bound / assumed = {g:.3g}): no "
                         "self-consistent region, the loop gain of the argument is not below 1"]


class _Budget:
    """A budget spent after ``after`` looks at it (the iteration looks once per iteration)."""

    after = 0

    def __init__(self, seconds):
        self.seconds, self.looks = seconds, 0

    @property
    def spent(self):
        self.looks += 1
        return self.looks > _Budget.after

    def left(self):
        return 0.0

    def describe(self):
        return f"the budget of {self.seconds:g} s was spent"


@pytest.mark.parametrize("after", [0, 2])
def test_a_spent_budget_stops_the_iteration(pend, fake_rem, monkeypatch, after):
    fake_rem.eta_of = lambda k, T: np.array([30.0 * k])  # never closes
    _Budget.after = after
    monkeypatch.setattr(S, "Budget", _Budget)
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="setpoint:0.5", budget=7.0)
    assert c.verdict == "budget spent" and c.tracking_bound is None and c.amplitude is None
    assert c.reasons == [f"the budget of 7 s was spent after {after} iterations"]
    assert len(c.iterations) == after == len(fake_rem.calls)
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="setpoint:0.5")  # 30 s unless told
    assert c.reasons == [f"the budget of 30 s was spent after {after} iterations"]


# ------------------------------------------------------------------ limits, amplitude, the reference's kind


def test_region_is_handed_the_bounds_and_the_acceleration_beyond_the_gains(arm, fake_rem, monkeypatch):
    """region_and_limits gets the error tube, K, the part of the acceleration error bound beyond |K1| T_e +
    |K2| T_de, the torque bound, the user's region and the scaled amplitude; its region is the certificate's."""
    fake_rem.eta_of = lambda k, T: np.array([0.4, 0.3])
    fake_rem.tau, fake_rem.lower = np.array([3.0, 2.0]), np.array([0.1, 0.1])
    seen = []
    real = S.region_and_limits

    def spy(design, ref, tube, K, extra, tau, region, alpha):
        seen.append(SimpleNamespace(tube=tube, K=K, extra=extra, tau=tau, region=region, alpha=alpha))
        return real(design, ref, tube, K, extra, tau, region, alpha)

    monkeypatch.setattr(S, "region_and_limits", spy)
    Ts, spec = 1e-3, "setpoint:0.04"
    s = _setup(arm, Ts, "ideal", 0, spec, alpha=0.5)
    c = S.certify_sampled(arm, Ts, "ideal", 0, reference=spec, amplitude=0.5)
    assert c.certified, c.reasons
    (x,) = seen
    T, Tm, a, Tmu, Tdd = _tubes(s, np.array([0.4, 0.3]))
    assert _close(x.tube, T) and np.array_equal(x.K, s.K) and x.alpha == 0.5 and x.region is None
    K1, K2 = np.abs(s.K[:, :2]), np.abs(s.K[:, 2:])
    extra = np.maximum(0.0, Tdd - (K1 @ T[:2] + K2 @ T[2:]))
    assert _close(x.extra, extra)
    assert np.array_equal(x.tau, np.array([3.0, 2.0]))
    assert c.region == real(arm, ReferenceEnclosure(spec, arm, 20.0), x.tube, s.K, x.extra, x.tau, None, 0.5)[0]
    assert c.amplitude == 0.5 and c.loop["amplitude_checked"] == 0.5
    # a user's region is handed on, checked, and refuses when the bounds leave it
    box = SimpleNamespace(q=np.full(2, 0.02), dq=np.full(2, 1.0), ddq=np.full(2, 100.0))
    c = S.certify_sampled(arm, Ts, "ideal", 0, reference=spec, amplitude=0.5, region=box)
    assert seen[-1].region is box and c.verdict == "not certified"
    assert len(c.reasons) == 1 and c.reasons[0].startswith("the user's region: q of joint j1 needs [")


def _limited(monkeypatch, threshold):
    """region_and_limits with a limit that the reference passes above ``threshold`` (its scaled amplitude)."""
    real = S.region_and_limits
    calls = []

    def fake(design, ref, tube, K, extra, tau, region, alpha):
        calls.append(alpha)
        reg, lim = real(design, ref, tube, K, extra, tau, region, alpha)
        return reg, lim + ([f"a limit at {alpha:g}"] if alpha > threshold else [])

    monkeypatch.setattr(S, "region_and_limits", fake)
    return calls


def test_a_limit_refuses_and_the_bisection_finds_the_amplitude(pend, fake_rem, monkeypatch):
    """A periodic reference that meets a limit: not certified, the limit named, and the bisection (7 halvings of
    (0, 1) in units of the amplitude given) finds the largest dyadic amplitude below the limit's."""
    fake_rem.eta_of = lambda k, T: np.array([0.4])
    calls = _limited(monkeypatch, 0.3)
    steps = []
    monkeypatch.setattr(S.progress, "advance", steps.append)
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="sine:0.2,2", amplitude=2.0, slabs=16)
    assert steps == [1] * 8  # the progress bar: one unit per attempt
    assert c.verdict == "not certified" and c.tracking_bound is not None
    assert c.reasons[0] == "a limit at 2"
    lo = math.floor(0.15 * 128) / 128  # alpha * 2 > 0.3 fails
    assert c.amplitude == pytest.approx(lo * 2.0, rel=1e-15)
    assert calls[0] == 2.0 and len(calls) == 8 and all(a <= 2.0 for a in calls)
    assert c.reasons[1] == (f"largest certified amplitude of the reference's deviation from O: {lo * 2:.3g} (bisection, "
                            "7 steps; the reference scaled about O by this factor is certified)")
    # no search when it is not asked for, nor for a set-point (there is no amplitude to scale in time)
    calls.clear()
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="sine:0.2,2", amplitude=2.0, slabs=16,
                          find_amplitude=False)
    assert c.reasons == ["a limit at 2"] and c.amplitude is None and calls == [2.0]
    calls.clear()
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="setpoint:0.5", amplitude=2.0)
    assert c.reasons == ["a limit at 2"] and c.amplitude is None and calls == [2.0]


def test_a_failing_reference_is_bisected_from_its_failure(pend, fake_rem, monkeypatch):
    """Not self-consistent at the full amplitude: the bisection runs too (and finds nothing if nothing closes)."""
    fake_rem.eta_of = lambda k, T: np.array([math.nan])
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="sine:0.2,2", slabs=16)
    assert c.verdict == "not certified" and c.amplitude == 0.0
    assert c.reasons[-1] == "no amplitude of the reference could be certified"
    assert len(fake_rem.calls) == 8


def test_a_reference_known_on_samples_is_conditional(pend, fake_rem, tmp_path):
    """duffing is known only on samples: the bound is computed but the verdict is not "certified", and the reason
    says why; it comes before the outcome."""
    fake_rem.eta_of = lambda k, T: np.array([0.4])
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="duffing", t_end=2.0, amplitude=0.1,
                          find_amplitude=False)
    assert c.verdict == "not certified" and c.tracking_bound is not None
    notice = ("the reference 'duffing' is known only on samples: its range is estimated, so any bound here is "
              "conditional on that estimate")
    assert c.reasons == [notice] and c.amplitude is None
    assert c.reference_enclosure == ReferenceEnclosure("duffing", pend, 2.0).kind
    # the range is the one of t_end's samples (2 s here, 20 s unless told), scaled by the amplitude
    for t_end in (2.0, None):
        fake_rem.calls.clear()
        kw = {} if t_end is None else {"t_end": t_end}
        c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="duffing", amplitude=0.1, **kw)
        box = ReferenceEnclosure("duffing", pend, t_end or 20.0).between(None, None, 0.1)
        assert np.array_equal(fake_rem.calls[0]["ref_t"][0], box[0]) and np.array_equal(fake_rem.calls[0]["ref_j"][1],
                                                                                         box[1])
        assert c.reasons == [notice] and c.amplitude is None  # the bound holds: nothing to search
    # a reference whose range grows with time (a ramp in a file): the range of the first t_end seconds
    csv = tmp_path / "ramp.csv"
    t = np.arange(0.0, 25.001, 0.01)
    np.savetxt(csv, np.c_[t, 0.002 * t], delimiter=",", header="t,q1", comments="")
    for t_end in (20.0, 11.0):
        fake_rem.calls.clear()
        kw = {} if t_end == 20.0 else {"t_end": t_end}
        S.certify_sampled(pend, 1e-3, "pendulum", 0, reference=f"csv:{csv}", find_amplitude=False, **kw)
        box = ReferenceEnclosure(f"csv:{csv}", pend, t_end).between(None, None)
        assert np.array_equal(fake_rem.calls[0]["ref_t"][1], box[1])
        assert 0.002 * t_end <= box[1][0, 0] <= 0.002 * (t_end + 0.02)
    # failing, it is bisected like a periodic reference, conditionally
    fake_rem.eta_of = lambda k, T: np.array([math.nan])
    c = S.certify_sampled(pend, 1e-3, "pendulum", 0, reference="duffing", t_end=2.0, amplitude=0.1)
    assert c.amplitude == 0.0 and c.reasons[0] == notice
    assert c.reasons[-1] == "no amplitude of the reference could be certified"


# ------------------------------------------------------------------ the real remainder, against simulate


@pytest.mark.parametrize("delay", [0, 1])
def test_certified_bounds_hold_in_simulate(arm, delay):
    """The arm with the pendulum's chain (encoder and 50 rad/s filters) at 1 ms on a sine: every bound the
    certificate gives holds in simulate's run of the same loop from the reference (at a phase of it), at the samples: |e|, |de|,
    the measured error, the measurement's error, the command K m, |tau| and |e''| (from the plant's forward
    dynamics under the applied torque); eta_lower <= eta_upper; and the error bound is within 20x of the run."""
    Ts, spec = 1e-3, "sine:0.02,2"
    c = S.certify_sampled(arm, Ts, "pendulum", delay, reference=spec, slabs=64, find_amplitude=False)
    assert c.certified, c.reasons
    robot, n = arm.robot, 2
    cfg = SimConfig(t_end=2.0, dt=1e-4, Ts=Ts, sensors=preset("pendulum"), delay=delay, saturate=False)
    t = reference_grid(cfg)
    t0 = 0.37 + 0.5 * delay  # a start on the reference at some phase of it
    r0 = make_reference(spec, t + t0, n, robot.name, q_l=arm.lin.point.q_l)
    ref = Reference(spec, t, r0.q_d, r0.dq_d, r0.ddq_d)
    cfg = dataclasses.replace(cfg, q0=ref.q_d[0].copy(), dq0=ref.dq_d[0].copy())
    r = simulate(robot, controller_function(arm, "taylor_pd"), ref, cfg)
    e, de = r.q_d - r.q, r.dq_d - r.dq
    em, dem = r.q_d - r.q_meas, r.dq_d - r.dq_meas
    K = intended_AK(arm, "taylor_pd")[n:]
    a = np.hstack([em, dem]) @ K.T
    ddq = np.array([robot.forward_dynamics(r.q[k], r.dq[k], r.tau[k]) for k in range(r.t.size)])
    checks = [("e", e, c.tracking_bound), ("de", de, c.velocity_bound),
              ("e_m", np.hstack([em, dem]), c.loop["measured_bound"]),
              ("e - e_m", np.hstack([r.q_meas - r.q, r.dq_meas - r.dq]), c.loop["measurement_error_bound"]),
              ("a", a, c.loop["command_bound"]), ("tau", r.tau_cmd, c.torque_upper),
              ("e''", r.ddq_d - ddq, c.loop["acceleration_error_bound"])]
    for what, x, bound in checks:
        worst = np.max(np.abs(x), axis=0)
        assert np.all(worst <= np.asarray(bound)), (what, worst, bound)
    assert np.all(c.eta_lower <= c.eta_upper) and np.all(c.eta_lower > 0)
    assert np.all(c.tracking_bound <= 20.0 * np.max(np.abs(e), axis=0))  # 10x and 14x measured
    assert c.eta_norm_upper == pytest.approx(float(np.linalg.norm(c.eta_upper)), rel=1e-15)


def test_the_amplitude_scales_the_reference_about_the_operating_point(arm):
    """sine:0.04 at amplitude 0.5 is sine:0.02 (q_l = 0): the same bounds, to rounding."""
    kw = dict(Ts=1e-3, sensors="exo4", delay=1, slabs=32, find_amplitude=False)
    a = S.certify_sampled(arm, reference="sine:0.04,0.5", amplitude=0.5, **kw)
    b = S.certify_sampled(arm, reference="sine:0.02,0.5", **kw)
    assert a.certified and b.certified
    assert np.allclose(a.tracking_bound, b.tracking_bound, rtol=1e-6)
    assert np.allclose(a.torque_upper, b.torque_upper, rtol=1e-6) and a.amplitude == 0.5 and b.amplitude == 1.0


# ------------------------------------------------------------------ what the certificate says about itself


@pytest.mark.parametrize("sensors, delay", [("pendulum", 1), ("ideal", 0)])
def test_notes_loop_record_and_json(pend, fake_rem, sensors, delay):
    fake_rem.eta_of = lambda k, T: np.array([0.4])
    Ts = 2e-3
    c = S.certify_sampled(pend, Ts, sensors, delay, reference="setpoint:0.5")
    assert c.certified
    cfg = preset(sensors)
    dl, dbar = _loop_of(pend, Ts, sensors, delay)
    late = ", one period late (computation delay)" if delay else ""
    quant = (f"encoder quantisation as a bounded measurement error, |d| <= {[float(x) for x in dbar]}"
             if cfg.encoder_counts else "no encoder quantisation in this chain")
    if cfg.encoder_counts:
        assert math.pi / cfg.encoder_counts <= dbar[0] <= math.pi / cfg.encoder_counts * (1 + 1e-8)
    first = "; the first period applies the command computed from the readings at t_0" if delay else ""
    assert c.notes == [
        f"sampled-data loop: the controller every Ts = 0.002 s on the readings of the sensor chain '{sensors}', its "
        f"torque held (zero-order hold){late}; the plant continuous", quant,
        "start on the reference (any phase), the filters started as simulate starts them" + first,
        f"the discrete l1 gains are floating-point sums with a relative margin of {S.SUM_MARGIN:g} and a Lyapunov "
        "tail bound (as the continuous certificate's)"]
    L = c.loop
    assert L["ts"] == Ts and L["sensors"] == sensors and L["delay"] == delay
    assert L["sensor_chain"] == dataclasses.asdict(cfg) and L["quantisation_bound"] == [float(x) for x in dbar]
    assert L["spectral_radius"] == pytest.approx(float(np.max(np.abs(np.linalg.eigvals(dl.Phi)))), rel=1e-12)
    assert L["l1_steps"] == S.l1_discrete(dl)[3]
    # the layout of the l1 matrix (tests/test_mutation_sampled_linear.py: y = [x; m; K m; x - m], u = [w, w, d, r])
    assert L["l1_rows"] == ["e", "de", "e_meas", "de_meas", "a", "e - e_meas", "de - de_meas"]
    assert L["l1_columns"] == ["w (e part)", "w (de part)", "quantisation", "reference error q", "reference error dq"]
    assert c.L1.shape == (7, 5) and np.array_equal(c.L1, S.l1_discrete(dl)[0])
    assert np.array_equal(c.L1_estimate, S.l1_discrete(dl)[1])
    assert c.starts.kind == "reference" and c.controller == "taylor_pd" and c.reference == "setpoint:0.5"
    assert c.reference_enclosure == "constant (closed form)" and 0 <= c.seconds < 60
    assert c.design_identity == design_identity(pend, "taylor_pd")
    assert c.robot == "pendulum1" and c.joint_names == list(pend.robot.joint_names)
    out = c.as_dict()
    assert out["loop"] == L
    q = out["remainder"]["quantity"]
    assert q == ("eta = M(q)^-1 (u_j - h(q, dq)) - v_j along the sampled-data loop (ddq eliminated; u_j from the "
                 "sampled readings), per joint, rad/s^2")
    method = out["remainder"]["method"]
    assert method.startswith("interval enclosure of eta = (N - I) v_j + M(q)^-1 (rho(q, dq) - h(q, dq) + B_u (q_m - q)")
    assert method.endswith("lower = largest |eta| at sampled points of the same boxes")


def test_custom_sensor_chain_is_named_custom(pend, fake_rem):
    fake_rem.eta_of = lambda k, T: np.array([0.4])
    cfg = dataclasses.replace(preset("pendulum"), encoder_counts=4096)
    c = S.certify_sampled(pend, 1e-3, cfg, 0, reference="setpoint:0.5")
    assert c.loop["sensors"] == "custom" and c.loop["sensor_chain"]["encoder_counts"] == 4096
    assert math.pi / 4096 <= c.loop["quantisation_bound"][0] <= math.pi / 4096 * (1 + 1e-8)
    assert "'custom'" in c.notes[0]


def test_defaults_and_the_uncertainty_reach_the_loop(pend, fake_rem):
    """Unless told: ideal sensors, no delay, the Taylor-PD law, 512 slabs of a periodic reference, no uncertainty;
    an uncertainty given reaches the closed loop (its parameter box) and the record."""
    fake_rem.eta_of = lambda k, T: np.array([1e-3])
    c = S.certify_sampled(pend, 1e-3, reference="sine:0.05,2", find_amplitude=False)
    assert c.loop["sensors"] == "ideal" and c.loop["delay"] == 0 and c.uncertainty == Uncertainty()
    assert [m.args for m in fake_rem.made] == [("taylor_pd", 1e-3, 0)] and fake_rem.made[0].loop.par_box[0].size == 0
    ex = S._exogenous(ReferenceEnclosure("sine:0.05,2", pend, 20.0), 1.0, 1e-3, 0, preset("ideal"), np.zeros((2, 2)), 512)
    first = fake_rem.calls[0]
    for k in (0, 1):
        assert np.array_equal(first["ref_t"][k], ex.ref_t[k]) and np.array_equal(first["ref_j"][k], ex.ref_j[k])
    unc = parse_uncertainty("mass=0.1")
    c = S.certify_sampled(pend, 1e-3, reference="setpoint:0.5", uncertainty=unc)
    plo, phi = fake_rem.made[-1].loop.par_box
    assert c.uncertainty == unc and np.allclose(plo[:1], 0.9) and np.allclose(phi[:1], 1.1)
