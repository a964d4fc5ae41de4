"""The equilibrium certificate (certify/equilibrium.py): its linear pieces against direct quadrature, its bound
against the DOP853 oracle at vertex and interior plants, and the pieces whose loss it must not survive."""

from __future__ import annotations

import itertools
import pathlib

import numpy as np
import pytest
import scipy.linalg as sla

from rfl_codegen import load_robot
from rfl_codegen.certify import equilibrium as eqm
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.certify.linear_bounds import l1_gain_matrix, sup_transition
from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.control.design import make_design
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, payload_robot

from .oracle import TOL, Loop

PLANAR3 = str(pathlib.Path(__file__).resolve().parent.parent / "examples" / "planar3.toml")


def _hurwitz(rng, k):
    A = rng.standard_normal((k, k))
    return A - (np.max(np.linalg.eigvals(A).real) + rng.uniform(0.5, 2.0)) * np.eye(k)


def test_output_and_input_forms_of_the_linear_bounds_hold_and_are_tight():
    """sup_t |C e^{A t} B| and int |C e^{A t} E| dt (the coherent forms the equilibrium argument uses) against a fine
    grid of expm: at or above it everywhere, within 3% of it plus 3% of its largest entry; the identity forms unchanged."""
    rng = np.random.default_rng(4)
    for _ in range(3):
        A = _hurwitz(rng, 4)
        B, C, E = rng.standard_normal((4, 2)), rng.standard_normal((3, 4)), rng.standard_normal((4, 2))
        ts = np.linspace(0.0, 40.0 / -np.max(np.linalg.eigvals(A).real), 40001)
        step = sla.expm(A * (ts[1] - ts[0]))
        X, Y = np.eye(4), []
        for _t in ts:
            Y.append(X)
            X = step @ X
        Y = np.array(Y)
        sup = np.abs(np.einsum("ia,tab,bk->tik", C, Y, B)).max(axis=0)
        got = sup_transition(A, B=B, C=C)
        # (the step margin |C| W |e^{A t} B| is relative to the state, so a small entry of the output gets more)
        assert np.all(got >= sup * (1 - 1e-9)) and np.all(got <= 1.03 * sup + 0.03 * sup.max()), (got, sup)
        f = np.abs(np.einsum("ia,tab,bk->tik", C, Y, E))
        l1 = np.trapezoid(f, ts, axis=0) if hasattr(np, "trapezoid") else np.trapz(f, ts, axis=0)
        up = l1_gain_matrix(A, E, C=C)[0]
        assert np.all(up >= l1 * (1 - 1e-6)) and np.all(up <= 1.03 * l1 + 0.03 * l1.max()), (up, l1)
        assert np.allclose(sup_transition(A), sup_transition(A, B=np.eye(4)))
        assert np.allclose(l1_gain_matrix(A, E)[0], l1_gain_matrix(A, E, C=np.eye(4))[0], rtol=1e-9)


def _vertex_worst(robot, d, spec, m, t_end=3.0, interior=3, seed=0, ctrl="taylor_pd"):
    n = robot.n
    rng = np.random.default_rng(seed)
    plants = [np.array(v) for v in itertools.product((1 - m, 1 + m), repeat=n)] + list(
        rng.uniform(1 - m, 1 + m, (interior, n)))
    worst = np.zeros(n)
    for s in plants:
        we, _ = Loop(payload_robot(robot, s, 0.0), d, ctrl, spec).worst(0.0, t_end)
        worst = np.maximum(worst, we)
    return worst


def test_three_link_set_point_under_a_mass_box_holds_at_every_plant_and_is_tight():
    """examples/planar3.toml at its design point under mass=0.01: DOP853 runs of the 8 vertex plants and 3 interior
    ones stay inside the bound, which is within 1.2x of the worst plant (1.04-1.12x measured), and the bound's
    rigorous rest is what holds the worst plant (the first-order push alone is below it: the test bites)."""
    robot = load_robot(PLANAR3)
    d = make_design(robot)
    spec = "setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.01), ReferenceEnclosure(spec, d, 10.0), budget=60)
    assert r.ok, r.reason
    worst = _vertex_worst(robot, d, spec, 0.01)
    assert np.all(worst <= r.tracking_bound + TOL), f"unsound: a plant reaches {worst} > certified {r.tracking_bound}"
    assert np.all(r.tracking_bound <= 1.2 * worst), (r.tracking_bound, worst)
    assert np.any(worst > r.first_order[:3] + np.abs(r.e_star) + 1e-7), (worst, r.first_order)
    assert np.all(r.d_lower <= r.d_upper) and np.all(r.d_upper > 0)


SEEDS = [0, 1, 2]


@pytest.mark.parametrize("seed", SEEDS)
def test_random_chain_set_point_off_the_operating_point_holds_at_every_plant(seed):
    """A random 2-link chain at a set-point away from its operating point (the Taylor law is not exact there: the
    centre plant rests at e* != 0, found by Newton) under mass=0.05: certified, the bound holds for the vertex
    plants and an interior one from a start on the reference (DOP853), and the nominal plant settles at e*."""
    rng = np.random.default_rng(700 + seed)
    robot = Robot(random_spec(2, seed=seed, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(2), omega=rng.uniform(10.0, 20.0, 2))
    q = d.lin.point.q_l + rng.uniform(-0.15, 0.15, 2)
    spec = "setpoint:" + ",".join(repr(float(x)) for x in q)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.05), ReferenceEnclosure(spec, d, 10.0), budget=60)
    assert r.ok, r.reason
    assert np.any(np.abs(r.e_star) > 1e-6)  # off the operating point: a real rest offset
    _, e, _, _, _ = Loop(robot, d, "taylor_pd", spec).run(0.0, 30.0)
    assert np.allclose(e[-1], r.e_star, rtol=1e-5, atol=1e-9), (e[-1], r.e_star)
    worst = _vertex_worst(robot, d, spec, 0.05, t_end=4.0, interior=1, seed=seed)
    assert np.all(worst <= r.tracking_bound + TOL), f"unsound: a plant reaches {worst} > certified {r.tracking_bound}"
    assert np.all(worst > 1e-5)


@pytest.mark.parametrize("seed", [0, 2])
def test_nominal_set_point_off_the_operating_point_is_tight_from_its_coherent_start(seed):
    """The nominal plant of a random 3-link chain off its operating point: it moves from e = 0 to its rest point
    e* along one direction, so the start's transient is bounded as e^{J t} (-x*) (coherent), not through |x*| joint
    by joint (which gives 1.074x on seed 0's first joint).  Sound against DOP853 and within 5%."""
    rng = np.random.default_rng(900 + seed)
    robot = Robot(random_spec(3, seed=seed, prismatic=False, friction=False))
    d = make_design(robot, np.zeros(3), omega=rng.uniform(10.0, 20.0, 3))
    q = d.lin.point.q_l + rng.uniform(-0.15, 0.15, 3)
    spec = "setpoint:" + ",".join(repr(float(x)) for x in q)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ReferenceEnclosure(spec, d, 10.0), budget=60)
    assert r.ok, r.reason
    assert np.all(np.abs(r.e_star) > 1e-4)
    worst, _ = Loop(robot, d, "taylor_pd", spec).worst(0.0, 6.0)
    assert np.all(worst <= r.tracking_bound + TOL), f"unsound: the plant reaches {worst} > certified {r.tracking_bound}"
    assert np.all(r.tracking_bound <= 1.05 * worst), (r.tracking_bound, worst)


def test_dropping_the_rest_or_the_second_order_response_is_caught(monkeypatch):
    """With the remainder R enclosed as zero, or the parameters' second-order response dropped, the bound falls below
    the worst vertex plant on planar3 under mass=0.02: the soundness comparison above would fail."""
    robot = load_robot(PLANAR3)
    d = make_design(robot)
    spec = "setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l)
    ref = ReferenceEnclosure(spec, d, 10.0)
    worst = _vertex_worst(robot, d, spec, 0.02, interior=0)
    good = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.02), ref, budget=60)
    assert good.ok and np.all(worst <= good.tracking_bound + TOL)

    class Zero:
        def __init__(self, f, *a, **k):
            self.n_out = int(f.size1_out(0))

        def enclose(self, lo, hi):
            return np.zeros((self.n_out, lo.shape[1])), np.zeros((self.n_out, lo.shape[1]))

    monkeypatch.setattr(eqm, "_remainder_form", lambda f, n, P: Zero(f))
    monkeypatch.setattr(eqm, "CentredForm", Zero)  # the inertia's change over the tube as zero too
    monkeypatch.setattr(eqm, "_second_order", lambda J, E, Gp, live, w, Mk0, Cacc, Mi: (
        np.zeros(J.shape[0]), np.zeros(E.shape[1]), np.zeros((E.shape[1], E.shape[1]))))
    broken = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.02), ref, budget=60)
    assert broken.ok
    assert np.any(worst > broken.tracking_bound + TOL), (worst, broken.tracking_bound)


def test_not_for_a_moving_reference_and_budget_is_its_own_outcome():
    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(), ReferenceEnclosure("sine:0.3,2", d, 4.0))
    assert r.outcome.value == "not applicable" and not r.ok
    from rfl_codegen.certify.tube import Budget

    b = Budget(1e-9)
    r = eqm.certify_equilibrium(d, "taylor_pd", Uncertainty(mass=0.1), ReferenceEnclosure("setpoint:0.3", d, 4.0),
                                budget=b)
    assert r.outcome.value == "budget" and not r.ok


def test_certify_tracking_takes_the_equilibrium_bound_at_a_set_point_of_a_six_joint_arm():
    """The PUMA 560 at its design point under mass=0.02: certify_tracking certifies with the equilibrium argument
    (small gain also closes there, looser) in its windowed form (under a parameter box it is tried where the single
    tube closes too, and is the tighter here), the bound holds at two vertex plants and the nominal one (DOP853), and
    the orbit argument is not run (its minutes buy little at a set-point the equilibrium argument proved)."""
    robot = load_robot("puma560")
    d = make_design(robot)
    spec = "setpoint:" + ",".join(repr(float(x)) for x in d.lin.point.q_l)
    tc = certify_tracking(d, "taylor_pd", spec, Uncertainty(mass=0.02), budget=120, find_amplitude=False)
    assert tc.certified and tc.method == "equilibrium", (tc.method, tc.reasons)
    assert "orbit" not in tc.seconds_per_method
    assert any("per time window" in x for x in tc.notes), tc.notes
    b = np.asarray(tc.tracking_bound)
    for s in (np.ones(6), np.full(6, 1.02), np.array([0.98, 1.02, 0.98, 1.02, 0.98, 1.02])):
        we, _ = Loop(payload_robot(robot, s, 0.0), d, "taylor_pd", spec).worst(0.0, 2.0)
        assert np.all(we <= b + TOL), f"unsound: plant {s} reaches {we} > certified {b}"
    others = {a["method"]: np.asarray(a["tracking_bound"]) for a in tc.alternatives}
    assert "small gain" in others and np.sum(b / others["small gain"]) < 6
