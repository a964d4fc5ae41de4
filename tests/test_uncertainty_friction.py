"""Viscous friction as a parameter of the certificates: ``--uncertainty ...,viscous=C`` (issue 20 item 3).

An extra viscous friction c_j in [0, C] N m s/rad on each joint, independently (the meaning ``sweep`` and
``simulate --plant`` give it), enters the dynamics linearly: h(q, dq; s, m_p, c) = h(q, dq; s, m_p) + c * dq, so
the arguments carry c as n more generators of the same affine parameter box.  Checked here against the plant
built independently (the joint's ``viscous`` raised by c, :func:`rfl_codegen.sim.compiled.plant_robot`) and
against DOP853 runs (tests/oracle.py) of the vertex plants.
"""

from __future__ import annotations

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.control.design import make_design
from rfl_codegen.errors import DesignError
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import UncertainDynamics, Uncertainty, parse_uncertainty
from rfl_codegen.sim.compiled import plant_robot

from .oracle import TOL, Loop


def test_parse_and_describe():
    u = parse_uncertainty("mass=0.1,viscous=0.05")
    assert (u.mass, u.payload, u.viscous) == (0.1, 0.0, 0.05)
    assert not u.none and Uncertainty(viscous=0.0).none
    assert "viscous friction 0..0.05 N m s/rad" in str(u)
    assert u.as_dict() == {"mass": 0.1, "payload": 0.0, "viscous": 0.05}
    assert u.scaled(0.5) == Uncertainty(0.05, 0.0, 0.025)
    for bad, what in (("viscous=-0.1", ">= 0"), ("viscous=nan", "finite"), ("viscous=inf", "finite"),
                      ("viscous=x", "not a number"), ("viscous=0.1,viscous=0.2", "twice")):
        with pytest.raises(DesignError, match=what):
            parse_uncertainty(bad)


def test_dynamics_with_friction_parameters_match_the_plant_built_independently():
    """h(q, dq; s, m_p, c) and M(q; s, m_p, c) of the parametric model equal those of the concrete plant (link
    masses scaled, joint friction raised by c), at random states and parameters; the parts of M sum to M."""
    robot = Robot(random_spec(3, seed=4))
    n = robot.n
    ud = UncertainDynamics(robot, friction=True)
    assert ud.params.numel() == 2 * n + 1
    lo, hi = ud.box(Uncertainty(mass=0.2, payload=0.3, viscous=0.4))
    assert np.array_equal(lo[n + 1:], np.zeros(n)) and np.array_equal(hi[n + 1:], np.full(n, 0.4))
    import casadi as ca

    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    f = ca.Function("f", [q, dq, ud.params], [ud.h(q, dq), ud.M(q), ca.vertcat(*[ca.vec(m) for m in ud.M_parts(q)])])
    rng = np.random.default_rng(0)
    for _ in range(5):
        p = rng.uniform(lo, hi)
        x, v = rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)
        h, M, parts = (np.array(a) for a in f(x, v, p))
        plant = plant_robot(robot, p).dynamics
        M_ref = np.array(plant.f_M(x))
        h_ref = np.array(plant.f_Cdq(x, v) + plant.f_G(x) + plant.f_friction(v))
        assert np.allclose(M, M_ref, rtol=1e-12, atol=1e-12)
        assert np.allclose(h.ravel(), h_ref.ravel(), rtol=1e-11, atol=1e-11)
        assert np.allclose(parts.reshape(len(p), n * n).T @ p, M.ravel(order="F"), atol=1e-12)
    with pytest.raises(ValueError, match="friction=True"):
        UncertainDynamics(robot).box(Uncertainty(viscous=0.1))


@pytest.mark.parametrize("ctrl", ["taylor_pd", "computed_torque"])
def test_pendulum_sine_under_viscous_friction_certified_and_sound(ctrl):
    """The pendulum on sine 0.3,2 under viscous=0.5 (26x its model's 0.019): certified, every bound the
    certificate returns (the reported one and the alternative) holds for the vertex plants c = 0, 0.5 and an
    interior one from starts at four phases (DOP853), within 3x; and the friction did enter: the plant c = 0.5
    errs far more than the nominal certificate's bound, so a certificate that dropped c would be caught."""
    robot = load_robot("pendulum1")
    d = make_design(robot, "operating_point", [20.0], [100.0])
    spec = "sine:0.3,2"
    tc = certify_tracking(d, ctrl, spec, uncertainty=parse_uncertainty("viscous=0.5"), budget=120,
                          find_amplitude=False, orbit=ctrl == "taylor_pd")
    assert tc.certified, tc.reasons
    assert tc.uncertainty.viscous == 0.5
    bounds = [(tc.method, np.asarray(tc.tracking_bound))]
    bounds += [(a["method"], np.asarray(a["tracking_bound"])) for a in (tc.alternatives or [])]
    worst = 0.0
    for c in (0.0, 0.2, 0.5):
        plant = plant_robot(robot, np.r_[1.0, 0.0, c])
        loop = Loop(plant, d, ctrl, spec)
        we = max(loop.worst(t0, 4.0)[0][0] for t0 in np.linspace(0.0, 2.0, 4, endpoint=False))
        for method, b in bounds:
            assert we <= b[0] + TOL, f"unsound ({method}): plant c = {c} reaches {we} > certified {b}"
        worst = max(worst, we)
    for method, b in bounds:
        assert b[0] <= 3.0 * worst, (method, b, worst)
    nominal = certify_tracking(d, ctrl, spec, budget=60, find_amplitude=False, orbit=False)
    assert nominal.certified and worst > 5.0 * nominal.tracking_bound[0], (worst, nominal.tracking_bound)
