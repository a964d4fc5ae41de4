"""Taylor linearization (section 2) against finite differences and closed forms."""

import numpy as np
import pytest

from rfl_codegen import DesignError, load_robot
from rfl_codegen.control.linearize import MODELS, linearize
from rfl_codegen.control.remainder import make_region, parse_region, remainder_bound
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot

ROBOTS = [load_robot("pendulum1"), load_robot("exo4"), Robot(random_spec(3, 4)), Robot(random_spec(5, 2))]


def fd_jac(f, x, h=1e-6):
    cols = [(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(x.size)]
    return np.array(cols).T


def test_pendulum_models():
    p = load_robot("pendulum1")
    lin = {m: linearize(p, "operating_point", model=m) for m in MODELS}
    assert lin["taylor"].A[0, 0] == pytest.approx(0.1852, abs=1e-15)
    assert lin["taylor"].B[0, 0] == pytest.approx(2.60, abs=1e-13)
    assert lin["taylor"].D[0, 0] == pytest.approx(0.019, abs=1e-15)
    assert lin["taylor"].B0[0] == pytest.approx(0.0, abs=1e-15)
    assert lin["double-integrator"].B[0, 0] == 0 and lin["double-integrator"].D[0, 0] == 0
    assert lin["gravity"].B[0, 0] == pytest.approx(2.60) and lin["gravity"].D[0, 0] == 0
    # at the set-point pi/4, B0 = G(q_l) = 2.6 sin(pi/4): the term the paper's (3)/(4) lack
    s = linearize(p, "setpoint")
    assert s.B0[0] == pytest.approx(2.6 * np.sin(np.pi / 4), rel=1e-12)
    assert s.B[0, 0] == pytest.approx(2.6 * np.cos(np.pi / 4), rel=1e-12)


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_taylor_terms_match_finite_differences(robot, rng):
    n = robot.n
    q_l, dq_l = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    lin = linearize(robot, q_l, dq_l)
    h_q = lambda q: robot.coriolis_torque(q, dq_l) + robot.gravity_torque(q)  # noqa: E731
    k_dq = lambda dq: robot.coriolis_torque(q_l, dq) + robot.friction_torque(dq)  # noqa: E731
    assert np.allclose(lin.B, fd_jac(h_q, q_l), atol=1e-6)
    assert np.allclose(lin.D, fd_jac(k_dq, dq_l), atol=1e-6)
    assert np.allclose(lin.A, robot.mass_matrix(q_l), atol=0)
    b0 = robot.gravity_torque(q_l) + robot.coriolis_torque(q_l, dq_l) + robot.friction_torque(dq_l)
    assert np.allclose(lin.B0, b0, atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_complete_expansion_coincides_at_zero_acceleration(robot, rng):
    n = robot.n
    q_l, dq_l = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    a = linearize(robot, q_l, dq_l, model="taylor")
    b = linearize(robot, q_l, dq_l, np.zeros(n), model="inverse-dynamics")
    for x, y in ((a.A, b.A), (a.B, b.B), (a.D, b.D), (a.B0, b.B0)):
        assert np.allclose(x, y, rtol=1e-12, atol=1e-12)
    # with ddq_l != 0 the complete expansion adds exactly the M(q) ddq_l terms
    ddq_l = rng.uniform(-2, 2, n)
    c = linearize(robot, q_l, dq_l, ddq_l, model="inverse-dynamics")
    a2 = linearize(robot, q_l, dq_l, ddq_l, model="taylor")
    Mdd = lambda q: robot.mass_matrix(q) @ ddq_l  # noqa: E731
    assert np.allclose(c.B - a2.B, fd_jac(Mdd, q_l), atol=1e-6)
    assert np.allclose(c.B0 - a2.B0, robot.mass_matrix(q_l) @ ddq_l, atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: r.name)
def test_remainder_is_second_order(robot, rng):
    n = robot.n
    lin = linearize(robot, rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), model="inverse-dynamics")
    p = lin.point
    d = rng.normal(size=(3, n))
    assert np.abs(np.array(lin.remainder(p.q_l, p.dq_l, p.ddq_l))).max() < 1e-12
    e = [np.linalg.norm(np.array(lin.remainder(p.q_l + h * d[0], p.dq_l + h * d[1], p.ddq_l + h * d[2])))
         for h in (1e-2, 5e-3)]
    assert 3.5 < e[0] / e[1] < 4.5  # halving the step quarters eps_f


def test_pendulum_remainder_closed_form():
    """For the pendulum eps_f = 2.6 (q - sin q) exactly, so xi_bar = 2.6 (r - sin r) / 0.1852."""
    p = load_robot("pendulum1")
    lin = linearize(p, "operating_point")
    for q in (-0.7, 0.2, 1.3):
        assert float(lin.remainder([q], [0.4], [1.0])) == pytest.approx(2.6 * (q - np.sin(q)), rel=1e-12)
    rb = remainder_bound(lin, make_region(1, q=0.5, dq=1.0, ddq=3.0))
    assert rb.xi_bar == pytest.approx(2.6 * (0.5 - np.sin(0.5)) / 0.1852, rel=1e-9)
    assert not rb.rigorous and "estimate" in rb.label


def test_remainder_estimate_not_below_sampled_values(rng):
    e = load_robot("exo4")
    lin = linearize(e, "operating_point")
    reg = make_region(4, q=0.1, dq=0.5, ddq=2.0)
    rb = remainder_bound(lin, reg, samples=512)
    A = lin.A
    p = lin.point
    for _ in range(200):
        q = p.q_l + rng.uniform(-1, 1, 4) * reg.q
        dq = p.dq_l + rng.uniform(-1, 1, 4) * reg.dq
        ddq = p.ddq_l + rng.uniform(-1, 1, 4) * reg.ddq
        eta = np.linalg.solve(A, np.array(lin.remainder(q, dq, ddq)).ravel())
        assert np.linalg.norm(eta) <= rb.xi_bar * (1 + 1e-9)


def test_bad_inputs():
    e = load_robot("exo4")
    with pytest.raises(DesignError, match="unknown model"):
        linearize(e, "operating_point", model="quadratic")
    with pytest.raises(DesignError, match="4 elements"):
        linearize(e, [0.0, 1.0])
    with pytest.raises(DesignError, match="non-finite"):
        linearize(e, [0.0, np.nan, 0.0, 0.0])
    with pytest.raises(DesignError, match="unknown key"):
        parse_region("x=1", 4)
    with pytest.raises(DesignError, match="non-negative"):
        parse_region("q=-1", 4)
