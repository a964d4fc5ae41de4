"""The equilibrium certificate's windowed argument (certify/equilibrium_windows.py): its linear pieces against dense
expm sampling, quadrature and a piecewise-constant convolution stepped exactly, and its bound against the DOP853
oracle on cases the single tube does not certify (planar3 under mass=0.05; off its operating point)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import scipy.linalg as sla

from rfl_codegen import load_robot
from rfl_codegen.certify import equilibrium as eqm
from rfl_codegen.certify import equilibrium_windows as ew
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.certify.interval import ops as iv
from rfl_codegen.control.design import make_design
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty

from .oracle import TOL, Loop
from .test_equilibrium import PLANAR3, _hurwitz, _vertex_worst


def _system(seed, k=4):
    rng = np.random.default_rng(seed)
    J = _hurwitz(rng, k) * rng.uniform(5.0, 20.0)
    return rng, J


@pytest.mark.parametrize("seed", [0, 1])
def test_transition_hulls_contain_dense_samples_and_are_tight(seed):
    """D + C e^{J t} B sampled every tenth of a grid step inside each window (and far past the last edge for the open
    window) lies inside the window's hull; the hull is within 3% (of the signal's range) of the samples' range."""
    rng, J = _system(seed)
    B = rng.standard_normal((4, 2))
    D = rng.standard_normal((3, 2))
    C = rng.standard_normal((3, 4))
    d = ew.step_of([J])
    edges = ew.window_edges(J, 8, d=d)
    lo, hi = ew.transition_hulls(J, B, D, edges, d=d, C=C)
    blk = d * ew.STEPS
    slow = -float(np.max(np.linalg.eigvals(J).real))
    h = d / 10  # samples every tenth of a grid step, stepped exactly: e^{J (t + h)} = e^{J h} e^{J t}
    T_end = edges[-1] * blk + 20.0 / slow
    Phi = sla.expm(J * h)
    X = B.copy()
    t = 0.0
    samples = [[] for _ in range(edges.size)]
    while t <= T_end:
        i = min(int(np.searchsorted(edges * blk, t, side="right")) - 1, edges.size - 1)
        samples[i].append(D + C @ X)
        X = Phi @ X
        t += h
    scale = max(float(np.max(np.abs(np.array(v) - D))) for v in samples if v)
    for i, v in enumerate(samples):
        S = np.array(v)
        assert np.all(S >= lo[i] - 1e-12) and np.all(S <= hi[i] + 1e-12), (i, S.min(axis=0), lo[i], S.max(axis=0), hi[i])
        if i + 1 < edges.size:
            assert np.all(lo[i] >= S.min(axis=0) - 0.03 * scale) and np.all(hi[i] <= S.max(axis=0) + 0.03 * scale)


def test_cumulative_l1_brackets_quadrature():
    """int_0^tau |C e^{J s} E| ds by a fine trapezoid (the step a thousandth of the slowest time constant) lies between
    the lower and upper tables at every fifth block, and the upper bound on L(inf) holds against a long quadrature;
    the upper ones within 3% of it."""
    rng, J = _system(3)
    E = rng.standard_normal((4, 2))
    C = rng.standard_normal((2, 4))
    d = ew.step_of([J])
    blocks = 40
    up, lo, inf = ew.cumulative_l1(J, E, blocks, d=d, C=C)
    slow = -float(np.max(np.linalg.eigvals(J).real))
    T = max(blocks * ew.STEPS * d, 60.0 / slow)
    h = T / 60000
    Phi = sla.expm(J * h)
    S = E.copy()
    vals = [np.abs(C @ S)]
    for _ in range(int(T / h)):
        S = Phi @ S
        vals.append(np.abs(C @ S))
    V = np.array(vals)
    cum = np.concatenate([np.zeros((1, 2, 2)), np.cumsum(0.5 * (V[1:] + V[:-1]) * h, axis=0)])
    for b in range(0, blocks + 1, 5):
        k = b * ew.STEPS * d / h
        k0 = int(np.floor(k))
        ref = cum[k0] + (cum[min(k0 + 1, len(cum) - 1)] - cum[k0]) * (k - k0)
        assert np.all(lo[b] <= ref * (1 + 1e-4) + 1e-12) and np.all(ref <= up[b] * (1 + 1e-4) + 1e-12), (b, lo[b], ref, up[b])
        assert np.all(up[b] <= 1.03 * ref + 0.03 * ref.max() + 1e-12)
    assert np.all(cum[-1] <= inf * (1 + 1e-4)) and np.all(inf <= 1.03 * cum[-1] + 0.03 * cum[-1].max())


def _convolution(seed):
    """A random loop (J, E) with 2 inputs, its windows (in blocks), the table's span and its cumulative l1 table."""
    rng, J = _system(seed)
    E = rng.standard_normal((4, 2))
    d = ew.step_of([J])
    edges = ew.window_edges(J, 10, d=d)
    span = int(edges[-1]) + max(1, int(edges[-1] - edges[-2]))
    return rng, J, E, d, edges, edges.size, span, ew.cumulative_l1(J, E, span, d=d)


@pytest.mark.parametrize("seed", [0, 1])
def test_window_sum_bounds_an_exact_piecewise_constant_convolution(seed):
    """x' = J x + E r(t), x(0) = 0, with r piecewise constant on blocks, each block's value of random sign within
    the bound of its window: |x(t)| at every block boundary and inside blocks stays within _window_sum's bound of the
    window (stepped exactly with the ZOH of (J, E))."""
    rng, J, E, d, edges, K, span, (Lu, Ll, Linf) = _convolution(seed)
    rho = rng.uniform(0.2, 1.0, (K, 2))
    bounds = [ew._window_sum(Lu, Ll, Linf, edges, span, i, rho, rho[i]) for i in range(K)]
    blk = d * ew.STEPS
    sub = 8  # samples per block
    h = blk / sub
    Mz = sla.expm(np.block([[J, E], [np.zeros((2, 6))]]) * h)
    Phi, Gam = Mz[:4, :4], Mz[:4, 4:]
    x = np.zeros(4)
    worst = np.zeros((K, 4))
    steps = 2 * span * sub
    for k in range(steps):
        b = k // sub
        i = min(int(np.searchsorted(edges, b, side="right")) - 1, K - 1)
        x = Phi @ x + Gam @ (rho[i] * np.sign(rng.standard_normal(2)))
        j = min(int(np.searchsorted(edges, (k + 1) / sub, side="right")) - 1, K - 1)
        worst[j] = np.maximum(worst[j], np.abs(x))
    for i in range(K):
        assert np.all(worst[i] <= bounds[i] * (1 + 1e-9)), (i, worst[i], bounds[i])
    # the bound is not vacuous: the input of each window's bound, signs matched to the impulse response of the first
    # state at the end of the table, reaches at least half of it
    t_end = span * sub
    Hk = [E.copy()]
    for _ in range(t_end):
        Hk.append(Phi @ Hk[-1])
    x = np.zeros(4)
    for k in range(t_end):
        i = min(int(np.searchsorted(edges, k // sub, side="right")) - 1, K - 1)
        x = Phi @ x + Gam @ (rho[i] * np.sign(Hk[t_end - 1 - k][0]))
    assert x[0] <= bounds[-1][0] * (1 + 1e-9) and x[0] >= 0.5 * bounds[-1][0], (x[0], bounds[-1][0])


def test_windowed_argument_certifies_a_mass_box_the_single_tube_cannot():
    """planar3 at its design point under mass=0.05 (issue 20's acceptance case): the single tube does not close (its
    remainder over one box holding the push's whole travel); the windowed argument does, sound at the 8 vertex plants
    and 3 interior ones (DOP853), within 1.2x of their worst (1.05-1.12x measured; before the last window counted
    each earlier window's tail once (``_beyond``) it did not close at all)."""
    d = make_design(load_robot(PLANAR3))
    spec = "setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l)
    ref = ReferenceEnclosure(spec, d, 10.0)
    plain = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.05), ref, budget=60, windows=0)
    assert not plain.ok and plain.outcome.value == "open", plain.reason
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.05), ref, budget=60)
    assert r.ok, r.reason
    assert r.windows is not None and len(r.windows) > 10
    worst = _vertex_worst(d.robot, d, spec, 0.05, t_end=3.0)
    assert np.all(worst <= r.tracking_bound + TOL), f"unsound: a plant reaches {worst} > certified {r.tracking_bound}"
    assert np.all(r.tracking_bound <= 1.2 * worst), (r.tracking_bound, worst)
    assert np.all(r.tracking_bound >= r.first_order[:3])


def test_windowed_argument_off_the_operating_point_is_tight():
    """planar3's nominal plant at a set-point 0.1-0.3 rad off its operating point: it travels to its rest point e*
    (up to 97 mrad), which one tube cannot hold; per window the start's transient is a known signal, and the bound
    is within 3% of DOP853's error."""
    d = make_design(load_robot(PLANAR3))
    spec = "setpoint:0.3,0.2,-0.1"
    ref = ReferenceEnclosure(spec, d, 10.0)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ref, budget=60)
    assert r.ok, r.reason
    assert r.windows is not None
    assert np.max(np.abs(r.e_star)) > 0.09
    worst, _ = Loop(d.robot, d, "taylor_pd", spec).worst(0.0, 4.0)
    assert np.all(worst <= r.tracking_bound + TOL), f"unsound: the plant reaches {worst} > certified {r.tracking_bound}"
    assert np.all(r.tracking_bound <= 1.03 * worst), (r.tracking_bound, worst)


def test_tighten_keeps_the_windowed_bound_where_it_is_tighter_and_it_holds():
    """planar3 under mass=0.01, where the single tube closes: with tighten the windowed form runs too and its bound
    (tighter here: the start and the push per window rather than their sup and l1 norms) is returned; it holds at
    the vertex plants and 3 interior ones (DOP853)."""
    d = make_design(load_robot(PLANAR3))
    spec = "setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l)
    ref = ReferenceEnclosure(spec, d, 10.0)
    single = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.01), ref, budget=60)
    assert single.ok and single.windows is None
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.01), ref, budget=60, tighten=True)
    assert r.ok and r.windows is not None
    assert np.sum(r.tracking_bound / single.tracking_bound) < 3 and np.all(r.tracking_bound <= single.tracking_bound)
    worst = _vertex_worst(d.robot, d, spec, 0.01, t_end=3.0)
    assert np.all(worst <= r.tracking_bound + TOL), f"unsound: a plant reaches {worst} > certified {r.tracking_bound}"
    # with a budget whose share left is under TIGHTEN_COST times what the single tube took, the windowed form is not
    # started (its interval programs are built without a budget check): the single tube's bound, within the budget
    short = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.01), ref, budget=5.0, tighten=True)
    assert short.ok and short.windows is None and np.array_equal(short.tracking_bound, single.tracking_bound)
    assert not any(it.get("argument") == "windowed" for it in short.iterations)


@pytest.mark.parametrize("shape", ["settling", "decaying", "random"])
def test_window_sum_past_the_table_counts_the_tails_once(shape):
    """The last window's bound past the table: x' = J x + E r(t) stepped exactly (ZOH) to 6x the table's span, r of
    random sign within each window's bound, stays inside it; where the last window's rest is the largest (a settling
    loop) the bound is L(inf) times it, not the sum of every window's tail (which counts the overlapping tails
    [span - c_j, inf) once per window); where the earlier windows' are larger, it is at most the tails' sum."""
    rng, J, E, d, edges, K, span, (Lu, Ll, Linf) = _convolution(3)
    base = rng.uniform(0.5, 1.0, 2)
    if shape == "settling":
        rho = base[None] * np.linspace(0.3, 1.0, K)[:, None]
    elif shape == "decaying":
        rho = base[None] * np.linspace(1.0, 0.1, K)[:, None]
    else:
        rho = rng.uniform(0.1, 1.0, (K, 2))
    bound = ew._window_sum(Lu, Ll, Linf, edges, span, K - 1, rho, rho[-1])
    past = ew._beyond(Linf, Ll, edges, span, K - 1, rho, rho[-1])
    tails = sum(iv.up(Linf - Ll[np.clip(span - int(edges[j + 1]), 0, span)]) @ rho[j] for j in range(K - 1))
    plain = Linf @ rho[-1] + tails
    assert np.all(past <= plain * (1 + 1e-12)) and np.all(past <= bound)
    if shape == "settling":
        assert np.all(past <= Linf @ rho[-1] * (1 + 1e-9)), (past, Linf @ rho[-1])
        assert np.any(plain > 1.2 * past)  # the tails' sum is loose (1.29x here, 3x on planar3 under mass=0.03)
    blk = d * ew.STEPS
    sub = 4
    Mz = sla.expm(np.block([[J, E], [np.zeros((2, 6))]]) * (blk / sub))
    Phi, Gam = Mz[:4, :4], Mz[:4, 4:]
    for trial in range(3):
        x = np.zeros(4)
        worst = np.zeros(4)
        for k in range(6 * span * sub):
            i = min(int(np.searchsorted(edges, k // sub, side="right")) - 1, K - 1)
            x = Phi @ x + Gam @ (rho[i] * (np.sign(rng.standard_normal(2)) if trial else 1.0))
            if (k + 1) / sub >= edges[-1]:
                worst = np.maximum(worst, np.abs(x))
        assert np.all(worst <= bound * (1 + 1e-9)), (shape, trial, worst, bound)


#: random chains of the soundness hunt (2-3 links, a set-point up to 0.3 rad off the operating point, mass 0.01-0.1,
#: either law) that only the windowed form certifies: 13 (2 links, mass=0.1) and 2 (3 links, computed torque, mass=0.02:
#: 2.47x its worst plant before the last window counted the earlier windows' tails once, 1.10x now) in CI, more with
#: RFL_SOUNDNESS_SCALE > 1
HUNT_SEEDS = [13, 2] + ([24, 37] if max(1, int(os.environ.get("RFL_SOUNDNESS_SCALE", "1"))) > 1 else [])


@pytest.mark.parametrize("seed", HUNT_SEEDS)
def test_windowed_argument_on_random_chains_holds_at_every_plant(seed):
    """A random chain the single tube does not certify: the windowed form does (asserted, so the case is not
    trivial), and DOP853 runs of every vertex plant and two interior ones from a start on the reference stay inside
    the bound, within 1.3x of their worst (1.01-1.19x measured on these seeds)."""
    rng = np.random.default_rng(5000 + seed)
    n = int(rng.integers(2, 4))
    robot = Robot(random_spec(n, seed=seed, prismatic=False, friction=bool(rng.random() < 0.3)))
    d = make_design(robot, np.zeros(n), omega=rng.uniform(6.0, 25.0, n))
    q = d.lin.point.q_l + rng.uniform(-0.3, 0.3, n)
    spec = "setpoint:" + ",".join(repr(float(x)) for x in q)
    m = float(rng.choice([0.01, 0.02, 0.05, 0.1]))
    ctrl = "taylor_pd" if rng.random() < 0.7 else "computed_torque"
    ref = ReferenceEnclosure(spec, d, 10.0)
    single = eqm.certify_equilibrium(d, ctrl, Uncertainty(mass=m), ref, budget=60, windows=0)
    assert not single.ok, "the single tube certifies this chain: the case does not test the windowed form"
    r = eqm.certify_equilibrium(d, ctrl, Uncertainty(mass=m), ref, budget=60)
    assert r.ok and r.windows is not None, r.reason
    worst = _vertex_worst(robot, d, spec, m, t_end=6.0, interior=2, seed=seed, ctrl=ctrl)
    assert np.all(worst <= r.tracking_bound + TOL), f"unsound: a plant reaches {worst} > certified {r.tracking_bound}"
    assert np.all(r.tracking_bound <= 1.3 * worst), (r.tracking_bound, worst)
