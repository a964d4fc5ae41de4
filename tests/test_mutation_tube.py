"""The certified region and its limit checks (certify/tube.py ``region_and_limits``) on both sides of every joint:
mutmut left alive a region whose lower end of q is moved up by the tube (rlo + T_e), a torque check that needs
both ends exceeded, and a user's box that is never read.  The region against the reference sampled densely plus
the tube, and limits placed just inside each end of it, computed here independently."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify.closed_loop import ReferenceEnclosure
from rfl_codegen.certify.tube import region_and_limits
from rfl_codegen.control.design import make_design
from rfl_codegen.sim.references import make_reference

SPEC = Path(__file__).resolve().parent.parent / "rfl_codegen" / "robots" / "pendulum1.toml"
LIMITS = "limits = { position = [-12.0, 12.0], velocity = 40.0, torque = 120.0 }"
REF = "sine:0.3,2.0"
TUBE = np.array([0.02, 0.15])  # T_e, T_de
K = np.array([[-400.0, -40.0]])  # the lower row of A_K: |e''| <= 400 T_e + 40 T_de + extra
EXTRA = np.array([0.5])
TAU = np.array([7.0])  # |tau| over the region (given)


def _design(tmp_path, limits: str, ref: str = REF):
    text = SPEC.read_text()
    assert LIMITS in text
    p = tmp_path / "pendulum_limited.toml"
    p.write_text(text.replace(LIMITS, f"limits = {{ {limits} }}"))
    d = make_design(load_robot(p))
    return d, ReferenceEnclosure(ref, d, 4.0)


def _expected(d, ref: str = REF):
    """The region computed here: the reference sampled over one period, widened by the tube (and e'' by K's rows)."""
    r = make_reference(ref, np.linspace(0.0, 2.0, 20001), 1, d.robot.name, q_l=d.lin.point.q_l)
    dde = np.abs(K[:, :1]) @ TUBE[:1] + np.abs(K[:, 1:]) @ TUBE[1:] + EXTRA
    return {"q": (r.q_d.min(0) - TUBE[:1], r.q_d.max(0) + TUBE[:1]),
            "dq": (r.dq_d.min(0) - TUBE[1:], r.dq_d.max(0) + TUBE[1:]),
            "ddq": (r.ddq_d.min(0) - dde, r.ddq_d.max(0) + dde)}


def test_region_is_the_reference_range_plus_the_tube_at_both_ends(tmp_path):
    d, ref = _design(tmp_path, "position = [-12.0, 12.0], velocity = 40.0, torque = 120.0")
    region, reasons = region_and_limits(d, ref, TUBE, K, EXTRA, TAU)
    assert reasons == []
    for what, (lo, hi) in _expected(d).items():
        got_lo, got_hi = np.array(region[what]["lo"]), np.array(region[what]["hi"])
        width = float(hi[0] - lo[0])
        assert np.all(got_lo <= lo + 1e-12) and np.all(got_hi >= hi - 1e-12), (
            f"unsound: the region of {what} [{got_lo}, {got_hi}] leaves out the reference plus the tube [{lo}, {hi}]")
        # and it is that range (the reference's enclosure over slabs is tight to its sampling): each end within
        # 1e-3 of the width
        assert np.all(got_lo >= lo - 1e-3 * width) and np.all(got_hi <= hi + 1e-3 * width), (what, got_lo, lo, got_hi)


@pytest.mark.parametrize("which", ["q-low", "q-high", "dq-low", "dq-high", "tau-low", "tau-high"])
def test_a_limit_just_inside_either_end_of_the_region_is_refused(tmp_path, which):
    d0, _ = _design(tmp_path, "position = [-12.0, 12.0], velocity = 40.0, torque = 120.0")
    e = _expected(d0)
    qlo, qhi = float(e["q"][0][0]), float(e["q"][1][0])
    vlo, vhi = float(e["dq"][0][0]), float(e["dq"][1][0])
    inside = 0.99
    pos = {"q-low": f"[{qlo * inside if qlo < 0 else qlo + 1e-3:.9f}, 12.0]",
           "q-high": f"[-12.0, {qhi * inside if qhi > 0 else qhi - 1e-3:.9f}]"}.get(which, "[-12.0, 12.0]")
    vel = {"dq-low": f"[{vlo * inside:.9f}, 40.0]", "dq-high": f"[-40.0, {vhi * inside:.9f}]"}.get(which, "40.0")
    tau = {"tau-low": f"[{-TAU[0] * inside:.9f}, 120.0]", "tau-high": f"[-120.0, {TAU[0] * inside:.9f}]"}.get(
        which, "120.0")
    d, ref = _design(tmp_path, f"position = {pos}, velocity = {vel}, torque = {tau}")
    _, reasons = region_and_limits(d, ref, TUBE, K, EXTRA, TAU)
    kind = {"q": "position", "dq": "velocity", "tau": "torque"}[which.split("-")[0]]
    assert len(reasons) == 1 and f"{kind} limits" in reasons[0], (
        f"unsound: a {kind} limit inside the {which.split('-')[1]} end of the region is not refused: {reasons}")


@pytest.mark.parametrize("spec", [REF, "setpoint:0.5"])
def test_a_users_box_is_checked_on_every_quantity(tmp_path, spec):
    """A user's region (half-widths about the operating point): accepted when it holds the computed region, refused
    naming the quantity when one half-width is 1% short of the region's farther end (at the set-point, off the
    operating point, only one end of q's region is outside the box)."""
    d, ref = _design(tmp_path, "position = [-12.0, 12.0], velocity = 40.0, torque = 120.0", spec)
    e = _expected(d, spec)
    p = d.lin.point
    centre = {"q": p.q_l, "dq": p.dq_l, "ddq": p.ddq_l}
    need = {w: np.maximum(centre[w] - lo, hi - centre[w]) for w, (lo, hi) in e.items()}
    _, reasons = region_and_limits(d, ref, TUBE, K, EXTRA, TAU, SimpleNamespace(**{w: 1.01 * v for w, v in need.items()}))
    assert reasons == []
    for w in need:
        box = {k: (0.99 if k == w else 1.01) * v for k, v in need.items()}
        _, reasons = region_and_limits(d, ref, TUBE, K, EXTRA, TAU, SimpleNamespace(**box))
        assert len(reasons) == 1 and f"the user's region: {w} of joint" in reasons[0], (
            f"unsound: a user's box short in {w} is accepted: {reasons}")


@pytest.mark.parametrize("what", ["tube", "torque", "user"])
def test_a_nan_bound_fails_the_limit_checks(tmp_path, what):
    """A NaN in the tube or the torque bound (an enclosure that failed) is refused by every limit it meets (a
    comparison with NaN is False, so "is it outside?" would pass it), and by a user's box."""
    d, ref = _design(tmp_path, "position = [-12.0, 12.0], velocity = 40.0, torque = 120.0")
    tube, tau, user = TUBE.copy(), TAU.copy(), None
    if what == "tube":
        tube[0] = np.nan
    elif what == "torque":
        tau[0] = np.nan
    else:
        tube[1] = np.nan
        d, ref = _design(tmp_path, "torque = 120.0")  # no position or velocity limit: the user's box alone
        user = SimpleNamespace(q=np.array([10.0]), dq=np.array([100.0]), ddq=np.array([1e4]))
    _, reasons = region_and_limits(d, ref, tube, K, EXTRA, tau, user)
    want = {"tube": "position limits", "torque": "torque limits", "user": "the user's region"}[what]
    assert any(want in r for r in reasons), f"unsound: a NaN {what} bound passed the checks: {reasons}"
