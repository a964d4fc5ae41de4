"""The symbolic dynamics against an independent Euler-Lagrange model, closed forms and physics."""

import casadi as ca
import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.model.lagrange import LagrangeModel
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.spec import spec_from_dict

from .conftest import rel_err

RANDOM = [(n, seed) for n in range(1, 8) for seed in (0, 1)]


def robots():
    out = [load_robot("pendulum1"), load_robot("exo4")]
    out += [Robot(random_spec(n, seed)) for n, seed in RANDOM]
    return out


ROBOTS = robots()
IDS = [r.name for r in ROBOTS]


def states(robot, rng, k=20):
    n = robot.n
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)) for _ in range(k)]


def test_random_chains_mix_joint_types_and_conventions():
    kinds, types = set(), set()
    for n, seed in RANDOM:
        s = random_spec(n, seed)
        kinds |= {j.kinematics.kind for j in s.joints}
        types |= {j.type for j in s.joints}
    assert kinds == {"dh", "mdh", "placement"} and types == {"revolute", "prismatic"}


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_rnea_matches_euler_lagrange(robot, rng):
    el = LagrangeModel(robot.chain)
    for q, dq, ddq in states(robot, rng):
        tau = robot.inverse_dynamics(q, dq, ddq)
        tau_el = np.array(el.f_tau(q, dq, ddq)).ravel()
        assert rel_err(tau, tau_el) < 1e-10
        assert rel_err(robot.mass_matrix(q), np.array(el.f_M(q))) < 1e-10
        assert rel_err(robot.gravity_torque(q), np.array(el.f_G(q)).ravel()) < 1e-10


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_mass_matrix_symmetric_positive_definite(robot, rng):
    for q, _, _ in states(robot, rng):
        M = robot.mass_matrix(q)
        assert np.allclose(M, M.T, rtol=0, atol=1e-13 * max(1, np.abs(M).max()))
        assert np.linalg.eigvalsh(M)[0] > 0


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_dM_minus_2C_is_skew(robot, rng):
    d = robot.dynamics
    Mdot = ca.Function("Mdot", [d.q, d.dq], [ca.reshape(ca.jtimes(ca.vec(d.M), d.q, d.dq), robot.n, robot.n)])
    for q, dq, _ in states(robot, rng, 10):
        S = np.array(Mdot(q, dq)) - 2 * robot.coriolis_matrix(q, dq)
        assert np.abs(S + S.T).max() < 1e-10 * max(1.0, np.abs(S).max())
        # and C dq from Christoffel symbols equals the RNEA velocity term
        assert rel_err(robot.coriolis_matrix(q, dq) @ dq, robot.coriolis_torque(q, dq)) < 1e-10


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_gravity_is_gradient_of_potential(robot, rng):
    el = LagrangeModel(robot.chain)
    _, P = el.energies
    fP = ca.Function("P", [el.q], [P])
    h = 1e-6
    for q, _, _ in states(robot, rng, 5):
        num = np.array([(float(fP(q + h * e)) - float(fP(q - h * e))) / (2 * h) for e in np.eye(robot.n)])
        assert np.abs(num - robot.gravity_torque(q)).max() < 1e-6 * max(1, np.abs(num).max())


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_power_balance(robot, rng):
    """dq' (tau - F dq) = dE/dt with E = T + P (no Coulomb friction in these specs)."""
    el = LagrangeModel(robot.chain)
    T, P = el.energies
    E = T + P
    dE = ca.Function("dE", [el.q, el.dq, el.ddq], [ca.jtimes(E, el.q, el.dq) + ca.jtimes(E, el.dq, el.ddq)])
    for q, dq, ddq in states(robot, rng, 10):
        tau = robot.inverse_dynamics(q, dq, ddq)
        lhs = dq @ (tau - robot.friction_torque(dq))
        assert abs(lhs - float(dE(q, dq, ddq))) < 1e-9 * max(1.0, abs(lhs))


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_forward_dynamics_inverts_inverse_dynamics(robot, rng):
    for q, dq, ddq in states(robot, rng, 10):
        tau = robot.inverse_dynamics(q, dq, ddq)
        assert rel_err(robot.forward_dynamics(q, dq, tau), ddq) < 1e-9


def test_pendulum_closed_form(rng):
    """Section 5.1: M ddq + R dq + G sin q = u with M = 0.1852, R = 0.019, G = 2.60."""
    p = load_robot("pendulum1")
    for _ in range(50):
        q, dq, ddq = rng.uniform(-4, 4, 3)
        expected = 0.1852 * ddq + 0.019 * dq + 2.60 * np.sin(q)
        assert abs(p.inverse_dynamics([q], [dq], [ddq])[0] - expected) < 1e-13
        assert abs(p.mass_matrix([q])[0, 0] - 0.1852) < 1e-15
    assert p.coriolis_torque([1.0], [3.0])[0] == 0.0


def planar2_spec(m1=1.3, m2=0.8, l1=0.7, l2=0.5, lc1=0.3, lc2=0.2, I1=0.05, I2=0.02):
    joints = []
    for m, lc, l, I in ((m1, lc1, l1, I1), (m2, lc2, l2, I2)):
        joints.append({"type": "revolute", "dh": {"a": l}, "mass": m, "com": [lc - l, 0.0, 0.0],
                       "inertia": {"ixx": 1e-4, "iyy": I, "izz": I}})
    doc = {"schema": 1, "name": "planar2", "gravity": [0.0, -9.81, 0.0], "joints": joints}
    return spec_from_dict(doc, "<planar2>", "x")


def test_two_link_planar_arm_textbook(rng):
    """Spong, Hutchinson & Vidyasagar, Robot Modeling and Control, sec. 7.4 (planar elbow arm)."""
    m1, m2, l1, l2, lc1, lc2, I1, I2, g = 1.3, 0.8, 0.7, 0.5, 0.3, 0.2, 0.05, 0.02, 9.81
    r = Robot(planar2_spec(m1, m2, l1, l2, lc1, lc2, I1, I2))
    for _ in range(20):
        q, dq = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
        d12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
        d22 = m2 * lc2**2 + I2
        h = -m2 * l1 * lc2 * s2
        Cdq = np.array([2 * h * dq[0] * dq[1] + h * dq[1] ** 2, -h * dq[0] ** 2])
        G = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + m2 * lc2 * g * np.cos(q[0] + q[1]),
                      m2 * lc2 * g * np.cos(q[0] + q[1])])
        assert np.allclose(r.mass_matrix(q), [[d11, d12], [d12, d22]], rtol=1e-13, atol=1e-14)
        assert np.allclose(r.coriolis_torque(q, dq), Cdq, rtol=1e-12, atol=1e-13)
        assert np.allclose(r.gravity_torque(q), G, rtol=1e-12, atol=1e-13)
        C = r.coriolis_matrix(q, dq)  # Spong's Christoffel form
        assert np.allclose(C, [[h * dq[1], h * (dq[0] + dq[1])], [-h * dq[0], 0.0]], rtol=1e-12, atol=1e-13)


def test_dh_quarter_turns_fold_to_exact_zeros():
    """alpha = +-pi/2 gives structural zeros: exo4's M has exact zeros where the paper's A has them."""
    e = load_robot("exo4")
    M = e.mass_matrix(e.configuration("operating_point"))
    for i, j in [(0, 1), (0, 3), (1, 2), (2, 3)]:
        assert M[i, j] == 0.0 and M[j, i] == 0.0


def test_functions_reachable():
    e = load_robot("exo4")
    d = e.dynamics
    for f in (d.f_tau, d.f_M, d.f_C, d.f_Cdq, d.f_G, d.f_friction, d.f_fd):
        assert isinstance(f, ca.Function)
    assert d.f_M.size_out(0) == (4, 4)
