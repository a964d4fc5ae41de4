"""The bundled exo4 against the paper's published linear model (section 5.2; docs/model.md)."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.control.gains import design_gains
from rfl_codegen.control.linearize import linearize
from rfl_codegen.robots import paper_data

PUB = paper_data()["exo4"]


@pytest.fixture(scope="module")
def readings():
    """benchmarks/exo4_readings.py, the search over readings of Tables 4-5."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "exo4_readings.py"
    spec = importlib.util.spec_from_file_location("exo4_readings", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def lin():
    return linearize(load_robot("exo4"), "operating_point")


def _decimals(x: float) -> int:
    s = repr(float(x))
    return max(2, len(s.split(".")[1])) if "." in s else 2


@pytest.mark.parametrize("key", ["B", "B0"])
def test_published_B_and_B0_to_their_printed_digits(lin, key):
    """Every entry within one unit of its last printed digit (zeros exactly zero)."""
    P = np.asarray(PUB[key], dtype=float)
    ours = getattr(lin, key)
    tol = np.vectorize(lambda x: 10.0 ** -_decimals(x))(P)
    assert np.all(np.abs(ours - P) <= tol + 1e-12), (ours, P)
    assert np.all(ours[P == 0] == 0.0)
    # and all but B14 = B41 (ours -2.8555, printed -2.85: a truncation) within half a unit
    half = np.abs(ours - P) <= tol / 2 + 1e-12
    misses = {tuple(map(int, i)) for i in np.argwhere(~half)}
    assert misses <= {(0, 3), (3, 0)}, misses


def test_b0_joint3_closed_form(lin):
    """B0_3 = m g (c3 + l3 + c4 cos q4): the mid-link centres of mass, m3 = m4 = 2.7."""
    assert lin.B0[2] == pytest.approx(2.7 * 9.81 * (0.11 + 0.22 + 0.11 * math.cos(0.1)), rel=1e-12)


def test_published_A11_A13_A33_within_2_percent(lin):
    P = np.asarray(PUB["A"])
    for i, j in ((0, 0), (0, 2), (2, 0), (2, 2)):
        assert abs(lin.A[i, j] - P[i, j]) <= 0.02 * abs(P[i, j]), (i, j, lin.A[i, j], P[i, j])
    # the sparsity pattern is the published one
    assert np.array_equal(lin.A == 0, P == 0)


def test_published_gains_that_do_not_involve_A22_A24_A44(lin):
    """Kp = A L2 - B and Kd = A L1 - D entries of rows/columns 1 and 3 and the B-only entries.

    The printed gains carry more digits of A than the printed A does: Kp13 =
    A13 * 900 = -39.97 and Kp31 = A31 * 3600 = -159.88 pin A13 to 4 digits.
    """
    g = design_gains(lin, PUB["lambda1_diag"], PUB["lambda2_diag"])
    Kp, Kd = np.asarray(PUB["Kp"]), np.asarray(PUB["Kd"])
    for i, j in ((0, 0), (0, 2), (2, 0), (2, 2), (0, 1), (1, 0), (0, 3), (3, 0), (2, 3), (3, 2)):
        assert abs(g.Kp[i, j] - Kp[i, j]) <= 0.12, ("Kp", i, j, g.Kp[i, j], Kp[i, j])
    for i, j in ((0, 0), (0, 2), (2, 0), (2, 2)):
        assert abs(g.Kd[i, j] - Kd[i, j]) <= 0.011, ("Kd", i, j, g.Kd[i, j], Kd[i, j])


def test_a24_minus_a44_is_fixed_by_the_gravity_terms(readings):
    """docs/model.md: A24 - A44 = m4 l3 c4 cos q4 whatever link 4's inertia tensor."""
    arg = readings.a24_minus_a44_argument(seed=3)
    assert arg["min"] == pytest.approx(arg["predicted"], abs=1e-12)
    assert arg["max"] == pytest.approx(arg["predicted"], abs=1e-12)
    assert arg["predicted"] == pytest.approx(2.7 * 0.22 * 0.11 * math.cos(0.1), rel=1e-12)
    assert arg["published"] > 1.9 * arg["predicted"]


def test_gravity_on_joint1_needs_a_horizontal_joint1_axis(readings):
    """With gravity along the joint-1 axis (the old reading) joint 1 has no gravity torque."""
    from rfl_codegen.model.robot import Robot
    from rfl_codegen.model.spec import spec_from_dict

    vertical = Robot(spec_from_dict(readings.reading_doc("dh", "-z", "mid", "about-com-isotropic"), "exo4[-z]", "0"))
    lz = linearize(vertical, PUB["operating_point"])
    assert lz.B0[0] == 0.0 and lz.B[0, 1] == 0.0
    bundled = linearize(load_robot("exo4"), "operating_point")
    ly = linearize(Robot(spec_from_dict(readings.reading_doc("dh", "-y", "mid", "about-com-isotropic"), "exo4[-y]", "0")),
                   PUB["operating_point"])
    np.testing.assert_allclose(ly.A, bundled.A, atol=1e-15)
    np.testing.assert_allclose(ly.B0, bundled.B0, atol=1e-12)
