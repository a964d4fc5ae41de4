"""Gain design (section 3) and the paper's published gains."""

import warnings

import numpy as np
import pytest

from rfl_codegen import DesignError, LinearizationError, load_robot
from rfl_codegen.control.gains import GainWarning, ackermann, design_gains
from rfl_codegen.control.linearize import Linearization, OperatingPoint, linearize
from rfl_codegen.control.stability import closed_loop_matrix
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.robots import paper_data


def test_table1_pendulum_gains():
    p = load_robot("pendulum1")
    for row in paper_data()["pendulum1"]["table1"]:
        g = design_gains(linearize(p, "operating_point", model=row["model"]), 20.0, 100.0)
        # printed to 2 decimals: within half a unit of the last digit
        assert abs(g.Kp[0, 0] - row["Kp"]) <= 0.005 + 1e-9, row
        assert abs(g.Kd[0, 0] - row["Kd"]) <= 0.005 + 1e-9, row
        assert g.method == "ackermann"


def published_lin(robot):
    d = paper_data()["exo4"]
    n = 4
    pt = OperatingPoint(np.array(d["operating_point"]), np.zeros(n), np.zeros(n))
    return Linearization(robot, pt, "taylor", np.array(d["A"]), np.array(d["B"]), np.zeros((n, n)),
                         np.array(d["B0"]), np.array(d["B0"]))


def test_exo4_published_gains_from_published_model():
    """Kp = A L2 - B, Kd = A L1 - D from the published (rounded) A and B.

    A and B are printed to 2 decimals, so each entry is off by at most 0.005;
    with diagonal Lambdas |dKp_ij| <= 0.005 L2_jj + 0.005 (B) + 0.005 (Kp's own
    rounding) and |dKd_ij| <= 0.005 L1_jj + 0.005 (D = 0 exactly: no friction).
    """
    d = paper_data()["exo4"]
    L1, L2 = np.array(d["lambda1_diag"]), np.array(d["lambda2_diag"])
    g = design_gains(published_lin(load_robot("exo4")), L1, L2)
    tol_p = 0.005 * L2[None, :] + 0.010 + 1e-9
    tol_d = 0.005 * L1[None, :] + 0.005 + 1e-9
    err_p = np.abs(g.Kp - np.array(d["Kp"]))
    err_d = np.abs(g.Kd - np.array(d["Kd"]))
    assert np.all(err_p <= tol_p), err_p - tol_p
    assert np.all(err_d <= tol_d), err_d - tol_d
    # the entries that do not involve A are reproduced to the printed digits
    mask = np.array(d["A"]) == 0
    assert np.all(err_p[mask] <= 0.01 + 1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_ackermann_equals_closed_form(seed):
    rng = np.random.default_rng(seed)
    a, b, d = rng.uniform(0.05, 2), rng.uniform(-5, 5), rng.uniform(0, 1)
    l1, l2 = rng.uniform(1, 50), rng.uniform(1, 500)
    A2 = np.array([[0, 1], [-b / a, -d / a]])
    B2 = np.array([[0], [1 / a]])
    K = ackermann(A2, B2, np.array([1, l1, l2]))
    assert np.allclose(K, [[a * l2 - b, a * l1 - d]], rtol=1e-10)
    # the closed-loop characteristic polynomial is s^2 + l1 s + l2
    assert np.allclose(np.poly(A2 - B2 @ K), [1, l1, l2], rtol=1e-10)


@pytest.mark.parametrize("robot", [load_robot("exo4"), Robot(random_spec(5, 3))], ids=lambda r: r.name)
def test_closed_loop_is_the_desired_one(robot, rng):
    lin = linearize(robot, rng.uniform(-1, 1, robot.n), rng.uniform(-0.5, 0.5, robot.n))
    L1 = np.diag(rng.uniform(5, 30, robot.n))
    L2 = np.diag(rng.uniform(20, 400, robot.n))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)
        g = design_gains(lin, L1, L2)
    AK = closed_loop_matrix(lin.A, lin.B, lin.D, g.Kp, g.Kd)
    n = robot.n
    assert np.allclose(AK[n:, :n], -L2, atol=1e-9) and np.allclose(AK[n:, n:], -L1, atol=1e-9)


def test_omega_perfect_square():
    e = load_robot("exo4")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)  # A L2 with unequal L2 is not symmetric
        g = design_gains(linearize(e, "operating_point"), omega=[10, 20, 30, 40])
    AK = closed_loop_matrix(g.lin.A, g.lin.B, g.lin.D, g.Kp, g.Kd)
    ev = np.sort(np.linalg.eigvals(AK).real)
    assert np.allclose(ev, np.repeat([-40, -30, -20, -10], 2), atol=1e-4)


def test_refusals_and_warnings():
    e = load_robot("exo4")
    lin = linearize(e, "operating_point")
    with pytest.raises(DesignError, match="positive definite"):
        design_gains(lin, [1, 1, -1, 1], [1, 1, 1, 1])
    with pytest.raises(DesignError, match="positive definite"):
        design_gains(lin, 1, 0)
    with pytest.raises(DesignError, match="omega"):
        design_gains(lin, omega=[1, 2])
    with pytest.raises(DesignError, match="not both"):
        design_gains(lin, 1, 1, omega=1)
    sing = Linearization(e, lin.point, "taylor", np.diag([1.0, 1.0, 1.0, 1e-12]), lin.B, lin.D, lin.B0, lin.u_l)
    with pytest.raises(LinearizationError, match="badly conditioned"):
        design_gains(sing, 10, 100)
    # a large positive B makes Kp = A L2 - B indefinite: warn, do not refuse
    big = Linearization(e, lin.point, "taylor", lin.A, 100 * np.eye(4), lin.D, lin.B0, lin.u_l)
    with pytest.warns(GainWarning, match="Kp is not positive definite"):
        g = design_gains(big, 10, 100)
    assert g.warnings
