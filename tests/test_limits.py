"""The certificate's premises: a bound is certified only when its region respects every joint limit (issue 25,
item 3).  The pendulum's spec with one limit tightened: the same set-point is refused, with the limit named,
when the certified region (reference range plus tube, the torque enclosure over it) leaves the limit, and
certified when the limit is just outside the region."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.control.design import make_design

SPEC = Path(__file__).resolve().parent.parent / "rfl_codegen" / "robots" / "pendulum1.toml"
LIMITS = "limits = { position = [-12.0, 12.0], velocity = 40.0, torque = 120.0 }"
REF = "setpoint:0.5"


def _certify(tmp_path, limits: str):
    text = SPEC.read_text()
    assert LIMITS in text
    p = tmp_path / "pendulum_limited.toml"
    p.write_text(text.replace(LIMITS, f"limits = {{ {limits} }}"))
    d = make_design(load_robot(p), "operating_point", [20.0], [100.0])
    return certify_tracking(d, "taylor_pd", REF, budget=60, find_amplitude=False, orbit=False)


@pytest.fixture(scope="module")
def free(tmp_path_factory):
    """The certificate with the bundled (loose) limits: the region the tightened limits are placed around."""
    tc = _certify(tmp_path_factory.mktemp("free"), "position = [-12.0, 12.0], velocity = 40.0, torque = 120.0")
    assert tc.certified, tc.reasons
    assert tc.torque_upper is not None and tc.region is not None
    return tc


def test_limits_just_outside_the_region_certify(free, tmp_path):
    q_hi = 0.5 + float(free.tracking_bound[0])
    tau = float(free.torque_upper[0])
    tc = _certify(tmp_path, f"position = [-12.0, {q_hi * 1.01 + 1e-3:.6f}], velocity = 40.0, torque = {tau * 1.01:.6f}")
    assert tc.certified, tc.reasons  # certified because the limits hold (the next tests move them inside)
    assert np.allclose(tc.tracking_bound, free.tracking_bound)


@pytest.mark.parametrize("which", ["position", "velocity", "torque"])
def test_limit_inside_the_region_is_refused_with_its_name(free, tmp_path, which):
    q_hi = 0.5 + float(free.tracking_bound[0])
    # inside every argument's region, not only the chosen one's (another argument's may be smaller in velocity)
    vel = min([float(free.velocity_bound[0])] + [float(a["velocity_bound"][0]) for a in free.alternatives])
    tau = float(free.torque_upper[0])
    lim = {"position": f"position = [-12.0, {0.5 + 0.5 * (q_hi - 0.5):.9f}], velocity = 40.0, torque = 120.0",
           "velocity": f"position = [-12.0, 12.0], velocity = {0.5 * vel:.9g}, torque = 120.0",
           "torque": f"position = [-12.0, 12.0], velocity = 40.0, torque = {0.9 * tau:.9g}"}[which]
    tc = _certify(tmp_path, lim)
    assert not tc.certified, f"unsound: certified although the region leaves the {which} limit"
    assert tc.verdict == "not certified"
    assert any(f"{which} limit" in r for r in tc.reasons), tc.reasons
