"""The small-gain argument (certify/small_gain.py) against independent oracles: the bound on eta (and on the torque)
must lie above eta (u) evaluated pointwise on the reference itself, every time of the period, plus the tube and the
parameter box; a closed tube must lie strictly inside the box it assumed and contain the simulated error, also from
a start off the reference; a loop whose gain is not below 1 must not close.  The pendulum linearised at q = 0.6 rad
(gravity makes eta differ between the two halves of a sine's period)."""

from __future__ import annotations

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify.closed_loop import ClosedLoop, ReferenceEnclosure, intended_AK
from rfl_codegen.certify.linear_bounds import l1_gain_matrix, sup_transition
from rfl_codegen.certify.small_gain import eta_bound, small_gain
from rfl_codegen.certify.tube import Budget
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.uncertain import Uncertainty, parse_uncertainty
from rfl_codegen.sim.references import make_reference
from rfl_codegen.sim.sensors import preset
from rfl_codegen.sim.simulate import SimConfig, reference_grid, simulate

REF = "sine:0.3,2.0"
Q0 = 0.6


@pytest.fixture(scope="module")
def design():
    return make_design(load_robot("pendulum1"), [Q0], [20.0], [100.0])


def _H(d):
    return l1_gain_matrix(intended_AK(d, "taylor_pd"), np.array([[0.0], [1.0]]))[0]


def _pointwise(d, loop, T, t, rng):
    """max |eta| and max |u| at the reference's own values at the times t, errors in (and on the corners of) the tube
    and parameters in the box: lower bounds on what eta_bound must enclose."""
    k = t.size
    r = make_reference(REF, t, 1, "pendulum1", q_l=d.lin.point.q_l)
    e = np.where(rng.random((1, k)) < 0.5, -1.0, 1.0) * T[0] * np.where(rng.random((1, k)) < 0.5, 1.0, rng.random((1, k)))
    de = np.where(rng.random((1, k)) < 0.5, -1.0, 1.0) * T[1] * np.where(rng.random((1, k)) < 0.5, 1.0, rng.random((1, k)))
    plo, phi = loop.par_box
    par = plo[:, None] + rng.random((plo.size, k)) * (phi - plo)[:, None]
    eta = np.array(loop.f_eta.map(k)(r.q_d.T, r.dq_d.T, r.ddq_d.T, e, de, par))
    law = controller_function(d, "taylor_pd")
    u = np.array(law.map(k)(r.q_d.T - e, r.dq_d.T - de, r.q_d.T, r.dq_d.T, r.ddq_d.T))
    return np.abs(eta).max(axis=1), np.abs(u).max(axis=1)


@pytest.mark.parametrize("unc", ["", "mass=0.2"])
def test_eta_bound_encloses_eta_and_the_torque_at_every_time(design, unc):
    loop = ClosedLoop(design, "taylor_pd", parse_uncertainty(unc) if unc else Uncertainty())
    ref = ReferenceEnclosure(REF, design, 4.0)
    T = np.array([0.02, 0.2])
    b = eta_bound(loop, ref, T, 1.0, budget=5.0)
    assert b.finite and b.slabs >= 64
    rng = np.random.default_rng(5)
    for lo, hi in ((0.0, 1.0), (1.0, 2.0)):  # each half of the period on its own (their maxima differ)
        t = np.concatenate([np.linspace(lo, hi, 2001), rng.uniform(lo, hi, 6000)])
        eta, u = _pointwise(design, loop, T, t, rng)
        assert np.all(b.eta_upper >= eta) and np.all(b.torque_upper >= u), (lo, b.eta_upper, eta, b.torque_upper, u)
    assert np.all(b.eta_lower <= b.eta_upper)
    if unc:
        assert b.slabs > 64  # the slabs were bisected: the refinement's bookkeeping is exercised


def _sim_max(d, e0=0.0, de0=0.0, t_end=4.0):
    p = d.robot
    cfg = SimConfig(t_end=t_end, sensors=preset("ideal"), saturate=False)
    ref = make_reference(REF, reference_grid(cfg), 1, p.name, q_l=d.lin.point.q_l)
    cfg = SimConfig(t_end=t_end, sensors=preset("ideal"), saturate=False, q0=ref.q_d[0] - e0, dq0=ref.dq_d[0] - de0)
    r = simulate(p, controller_function(d, "taylor_pd"), ref, cfg)
    return np.max(np.abs(r.e)), np.max(np.abs(r.de))


def test_closed_tube_is_strictly_inside_what_it_assumed_and_holds_in_simulation(design):
    loop = ClosedLoop(design, "taylor_pd", Uncertainty())
    ref = ReferenceEnclosure(REF, design, 4.0)
    H = _H(design)
    r = small_gain(loop, ref, H, 1.0, Budget(10))
    assert r.ok, r.reason
    last = r.iterations[-1]
    assert np.all(np.asarray(r.tube) < np.asarray(last["assumed"]))
    # the tube is at least the L1 gain times eta sampled pointwise in the assumed box
    eta, _ = _pointwise(design, loop, np.asarray(last["assumed"]), np.linspace(0.0, 2.0, 4001),
                        np.random.default_rng(1))
    assert np.all(r.tube >= H @ eta)
    e, de = _sim_max(design)
    assert e <= r.tube[0] and de <= r.tube[1]


def test_start_off_the_reference_keeps_its_transient_in_the_tube(design):
    loop = ClosedLoop(design, "taylor_pd", Uncertainty())
    ref = ReferenceEnclosure(REF, design, 4.0)
    x0 = np.array([0.05, 0.3])
    tr = sup_transition(intended_AK(design, "taylor_pd")) @ x0
    r = small_gain(loop, ref, _H(design), 1.0, Budget(10), transient=tr)
    assert r.ok, r.reason
    assert np.all(r.tube >= tr) and np.all(r.tube >= x0)
    assert np.all(np.asarray(r.tube) < np.asarray(r.iterations[-1]["assumed"]))
    for s0, s1 in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        e, de = _sim_max(design, s0 * x0[0], s1 * x0[1])
        assert e <= r.tube[0] and de <= r.tube[1]


@pytest.mark.parametrize("unc, scale", [("", 50.0), ("mass=0.2", 2.0)])
def test_a_loop_gain_above_one_does_not_close(design, unc, scale):
    """H scaled up (a loop that much more sensitive to the remainder): the tube assumed is never reproduced strictly
    inside itself, and the argument must say so rather than close.  Under mass=0.2 and 2 H the sampled values stay
    inside the tube, so the enclosed bound is what refuses, step after step."""
    loop = ClosedLoop(design, "taylor_pd", parse_uncertainty(unc) if unc else Uncertainty())
    ref = ReferenceEnclosure(REF, design, 4.0)
    r = small_gain(loop, ref, scale * _H(design), 1.0, Budget(10))
    assert not r.ok and r.tube is None
    enclosed = [it for it in r.iterations[1:] if "bound" in it]
    for it in enclosed:
        assert not np.all(np.asarray(it["bound"]) < np.asarray(it["assumed"]))
    if unc:
        assert len(enclosed) >= 3
