"""Soundness of the tracking certificate against an independent oracle (issue 25, items 2 and 4).

- Verification that must fail: an energy function whose LMI does not hold is never turned into a certificate.
- Families: certified cases (asserted certified and non-trivial: the bound is not zero and the simulated error
  is not zero) simulated by scipy's DOP853 (tests/oracle.py), not by the project's RK4, from starts at several
  phases of a periodic reference (the default start set 'reference' claims every phase), on vertex and
  interior plants of an uncertainty box.  A small set runs by default; ``RFL_SOUNDNESS_SCALE=K`` runs K times
  as many random cases (long hunts, not in CI).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify import orbit as om
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.control.design import make_design
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, parse_uncertainty, payload_robot

from .oracle import TOL, Loop

SCALE = max(1, int(os.environ.get("RFL_SOUNDNESS_SCALE", "1")))


@pytest.fixture(scope="module")
def pend():
    r = load_robot("pendulum1")
    return r, make_design(r, "operating_point", [20.0], [100.0])


def test_energy_function_failing_its_lmi_is_not_certified(monkeypatch):
    """The semidefinite program's solution with mu shrunk 100x: the level (sum mu dbar^2 / lam) and so the bound
    would be 10x smaller, but the LMI no longer holds.  The argument must verify it, find it false on the slabs,
    and not certify -- never return the smaller bound.  (A set-point off the operating point started on the
    reference: xi(0) = 0, so the level alone sets the bound; a fast design keeps the transient, and the slabs,
    short.)"""
    robot = load_robot("pendulum1")
    d = make_design(robot, "operating_point", [60.0], [900.0])
    real = om.solve_sdp
    calls = []

    def broken(*a, **k):
        s = real(*a, **k)
        calls.append(s is not None)
        if s is None:
            return None
        S, g, mu, gam, sc = s
        return S, g, mu * 0.01, gam, sc

    monkeypatch.setattr(om, "solve_sdp", broken)
    res = om.certify_orbit(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("setpoint:0.3", d, 4.0), budget=20,
                           max_iter=2)
    assert any(calls)
    assert not res.ok, (f"unsound: certified {res.tracking_bound} with an energy function whose LMI fails "
                        "(verify_negative skipped?)")
    first = res.iterations[0]
    assert np.all(np.asarray(first["provisional_bound"]) < np.asarray(first["assumed"]))  # it reached the check
    assert str(first.get("lmi", "")).startswith("not verified"), (
        f"unsound: an LMI that fails was reported {first.get('lmi')!r}")


def _phases_worst(loop: Loop, period: float, k: int, t_end: float):
    """max |e|, |de| over runs started on the reference at k phases of its period (and the per-phase maxima)."""
    runs = [loop.worst(t0, t_end) for t0 in np.linspace(0.0, period, k, endpoint=False)]
    return np.max([r[0] for r in runs], axis=0), np.max([r[1] for r in runs], axis=0), runs


def test_pendulum_every_phase_of_a_sine_inside_both_bounds(pend):
    """The default start set ('reference': any start time) on a periodic reference: both arguments' bounds
    (the reported one and the alternative) hold from starts at 8 phases, simulated by DOP853."""
    robot, d = pend
    spec = "sine:0.3,2"
    tc = certify_tracking(d, "taylor_pd", spec, budget=120, find_amplitude=False)
    assert tc.certified, tc.reasons
    assert tc.starts.kind == "reference"
    bounds = [(tc.method, np.asarray(tc.tracking_bound), np.asarray(tc.velocity_bound))]
    bounds += [(a["method"], np.asarray(a["tracking_bound"]), np.asarray(a["velocity_bound"]))
               for a in (tc.alternatives or [])]
    assert {b[0] for b in bounds} == {"small gain", "orbit"}  # both arguments certified this case
    we, wde, _ = _phases_worst(Loop(robot, d, "taylor_pd", spec), 2.0, 8, 4.0)
    assert np.all(we > 1e-4)  # non-trivial: the loop does err
    for method, b, bv in bounds:
        assert np.all(we <= b + TOL), f"unsound ({method}): a start at some phase reaches {we} > {b}"
        assert np.all(wde <= bv + TOL), f"unsound ({method}): |de| {wde} > {bv}"
        assert np.all(b <= 3.0 * we), (method, b, we)


def test_phase_family_covers_the_period_and_holds_from_every_phase(monkeypatch):
    """certify_phases (the orbit as a family over the start's phase): its phase boxes tile [0, P) exactly, the boxes
    that set the bound were halved to tighten it, and the bound holds from starts on the reference at 24 phases
    (DOP853 of tests/oracle.py) within 1.5x of the worst; tighter than the periodic part's argument, whose one
    level set must hold every start."""
    robot = load_robot("pendulum1")
    d = make_design(robot)
    spec = "sine:0.6,2"
    ref = ReferenceEnclosure(spec, d, 12.0)
    monkeypatch.setattr(om, "TIGHT_XI", 0.3)  # fewer halvings than the default 0.05: a shorter test
    r = om.certify_phases(d, "taylor_pd", Uncertainty(), ref, budget=120, tighten=10.0)
    assert r.ok, r.reason
    edges = np.array(r.phase_boxes)
    assert edges[0, 0] == 0.0 and edges[-1, 1] == 2.0 and np.array_equal(edges[1:, 0], edges[:-1, 1]), edges
    assert len(r.phase_boxes) > om.PHASE_BOXES and "halvings" in r.reason
    # each box's bound holds for its own starts only: the result's is the largest (the starts' transients differ)
    per_box = np.array(r.phase_bounds)
    assert per_box.shape == (len(r.phase_boxes), 1) and np.array_equal(r.tracking_bound, per_box.max(axis=0)), (
        f"unsound: the bound {r.tracking_bound} is not the largest over the phase boxes {per_box.ravel()}")
    assert per_box.max() > per_box.min()
    we, wde, _ = _phases_worst(Loop(robot, d, "taylor_pd", spec), 2.0, 24, 4.0)
    assert np.all(we <= r.tracking_bound + TOL) and np.all(wde <= r.velocity_bound + TOL), (
        f"unsound: a start at some phase reaches {we} > {r.tracking_bound}")
    assert np.all(r.tracking_bound <= 1.5 * we), (r.tracking_bound, we)
    periodic = om.certify_orbit(d, "taylor_pd", Uncertainty(), ref, budget=60, starts="reference")
    assert periodic.ok and np.all(r.tracking_bound < periodic.tracking_bound)


def _random_case(seed: int):
    rng = np.random.default_rng(900 + seed)
    robot = Robot(random_spec(2, seed=seed, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(2), omega=rng.uniform(10.0, 20.0, 2))
    spec = f"sine:{rng.uniform(0.02, 0.08):.4f},{rng.uniform(1.5, 3.0):.3f}"
    return robot, d, spec, rng


# seeds whose case certifies (small gain or orbit) with a non-zero error; SCALE > 1 adds unchecked seeds,
# which must then be sound whenever they certify
SEEDS = [0] + list(range(100, 100 + 3 * (SCALE - 1)))


@pytest.mark.parametrize("seed", SEEDS)
def test_random_chain_sine_every_phase_and_plant_inside_the_bound(seed):
    """A random 2-link revolute chain on a random small sine under mass=0.05: the certified bound holds from
    starts at several phases, for the nominal plant, vertex plants and an interior plant, simulated by DOP853."""
    robot, d, spec, rng = _random_case(seed)
    unc = parse_uncertainty("mass=0.05")
    # the small-gain argument alone (the orbit argument on these chains: the test after the next)
    tc = certify_tracking(d, "taylor_pd", spec, uncertainty=unc, budget=120, find_amplitude=False, orbit=False)
    if seed >= 100 and not tc.certified:
        pytest.skip(f"hunt seed {seed}: not certified ({tc.reasons[:1]})")  # only under RFL_SOUNDNESS_SCALE
    assert tc.certified, tc.reasons
    b = np.asarray(tc.tracking_bound)
    period = float(spec.split(",")[1])
    plants = [np.ones(2), np.array([0.95, 1.05]), np.array([1.05, 0.95]), rng.uniform(0.95, 1.05, 2)]
    worst = np.zeros(2)
    for s in plants:
        we, _, _ = _phases_worst(Loop(payload_robot(robot, s, 0.0), d, "taylor_pd", spec), period, 3, 2 * period)
        assert np.all(we <= b + TOL), f"unsound: plant {s} reaches {we} > certified {b} ({spec}, seed {seed})"
        worst = np.maximum(worst, we)
    assert np.all(worst > 1e-5) and np.all(b > 0)  # non-trivial


def test_three_link_set_point_under_a_mass_box_holds_at_every_vertex_plant():
    """The 3-link arm of examples/planar3.toml at its design point under mass=0.025, by the orbit argument on the
    whole box (its LMI proved by the vertex bound, its data to second order in the parameters): DOP853 runs of the
    8 vertex plants and 2 interior ones stay inside the bound, the energy function's xi is a visible part of it
    (not only the enclosed family of orbits), and the bound is within 1.35x of the worst plant (so the test bites:
    without its xi the bound, [5.00, 9.52, 15.0] mrad, is below the vertex plants' [5.02, 9.61, 15.1])."""
    import itertools
    import pathlib

    robot = load_robot(str(pathlib.Path(__file__).resolve().parent.parent / "examples" / "planar3.toml"))
    d = make_design(robot)
    spec = "setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l)
    r = om.certify_orbit(d, "taylor_pd", Uncertainty(mass=0.025), ReferenceEnclosure(spec, d, 10.0), budget=300.0)
    assert r.ok, r.reason
    b = np.asarray(r.tracking_bound)
    assert np.all(r.xi_bound[:3] > 0.03 * r.es_max[:3]), (r.xi_bound, r.es_max)
    rng = np.random.default_rng(3)
    plants = [np.array(v) for v in itertools.product((0.975, 1.025), repeat=3)] + list(rng.uniform(0.975, 1.025, (2, 3)))
    worst = np.zeros(3)
    for s in plants:
        we, _ = Loop(payload_robot(robot, s, 0.0), d, "taylor_pd", spec).worst(0.0, 6.0)
        assert np.all(we <= b + TOL), f"unsound: plant {s} reaches {we} > certified {b}"
        worst = np.maximum(worst, we)
    assert np.all(worst > 1e-3)
    assert np.all(b <= 1.35 * worst), (b, worst)  # 1.10, 1.15, 1.25 measured


# seeds whose random chain the orbit argument certifies under mass=0.05 with every phase as a start (the small-gain
# argument fails on seed 1); SCALE > 1 adds unchecked seeds
ORBIT_SEEDS = [1] + list(range(200, 200 + 2 * (SCALE - 1)))


@pytest.mark.parametrize("seed", ORBIT_SEEDS)
def test_random_chain_sine_orbit_bound_under_a_mass_box_holds_at_every_phase_and_plant(seed):
    """A random 2-link chain on a random sine under mass=0.05, with the orbit argument (a family of periodic orbits
    over the box, every phase a start): each bound reported (the chosen one and the alternatives) holds from starts
    at 3 phases for the nominal plant, two vertex plants and an interior one, simulated by DOP853."""
    robot, d, spec, rng = _random_case(seed)
    tc = certify_tracking(d, "taylor_pd", spec, uncertainty=parse_uncertainty("mass=0.05"), budget=120,
                          find_amplitude=False)
    methods = [tc.method] + [a["method"] for a in (tc.alternatives or [])]
    if seed >= 200 and not (tc.certified and "orbit" in methods):
        pytest.skip(f"hunt seed {seed}: no orbit certificate ({tc.reasons[:1]})")  # only under RFL_SOUNDNESS_SCALE
    assert tc.certified and "orbit" in methods, (tc.reasons, methods)
    assert tc.starts.kind == "reference"
    bounds = [(tc.method, np.asarray(tc.tracking_bound))]
    bounds += [(a["method"], np.asarray(a["tracking_bound"])) for a in (tc.alternatives or [])]
    period = float(spec.split(",")[1])
    plants = [np.ones(2), np.array([0.95, 1.05]), np.array([1.05, 0.95]), rng.uniform(0.95, 1.05, 2)]
    worst = np.zeros(2)
    for s in plants:
        we, _, _ = _phases_worst(Loop(payload_robot(robot, s, 0.0), d, "taylor_pd", spec), period, 3, 2 * period)
        for method, b in bounds:
            assert np.all(we <= b + TOL), f"unsound ({method}): plant {s} reaches {we} > {b} ({spec}, seed {seed})"
        worst = np.maximum(worst, we)
    assert np.all(worst > 1e-4)
    if seed < 200:  # the checked seed: a bound, not a vacuous one (3.2x, 3.6x); hunt seeds: soundness alone (2.9-10x)
        orb = dict(bounds)["orbit"]
        assert np.all(orb <= 4.5 * worst), (orb, worst)
