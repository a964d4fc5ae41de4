"""The certificate's record (certify/result.py ``TrackingCertificate.as_dict``, ``Starts``): what ``--json`` and the
region file carry.  mutmut left alive an as_dict that drops the bound, the remainder or the torque enclosure (the
CLI's JSON tests run in a subprocess, where mutmut's coverage does not see them).  A certified pendulum set-point:
every number of the record equals the certificate's own array, through a JSON round trip, and Starts round-trips."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify.result import Starts, Verdict
from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.control.design import make_design


@pytest.fixture(scope="module")
def tc():
    d = make_design(load_robot("pendulum1"), "operating_point", [20.0], [100.0])
    tc = certify_tracking(d, "taylor_pd", "setpoint:0.5", budget=60, find_amplitude=False, orbit=False)
    assert tc.certified, tc.reasons
    return tc


def test_the_record_carries_every_bound_of_the_certificate(tc):
    rec = json.loads(json.dumps(tc.as_dict()))
    assert rec["verdict"] == "certified" and Verdict(rec["verdict"]) is Verdict.CERTIFIED
    arrays = {"tracking_bound": tc.tracking_bound, "velocity_bound": tc.velocity_bound,
              "torque_upper": tc.torque_upper}
    for key, want in arrays.items():
        assert want is not None and rec[key] is not None, f"the record drops {key}"
        assert np.array_equal(np.asarray(rec[key], dtype=float), np.asarray(want, dtype=float).ravel()), key
    rem = rec["remainder"]
    assert np.array_equal(rem["upper"], np.asarray(tc.eta_upper, dtype=float).ravel())
    assert np.array_equal(rem["lower"], np.asarray(tc.eta_lower, dtype=float).ravel())
    assert rem["norm_upper"] == tc.eta_norm_upper and rem["method"] == tc.remainder_method
    assert rem["quantity"] == tc.remainder_quantity
    assert rec["region"] == json.loads(json.dumps(tc.region))
    for k in ("q", "dq", "ddq"):
        assert rec["region"][k]["lo"] <= rec["region"][k]["hi"]
    assert [np.asarray(r, dtype=float).tolist() for r in rec["l1_gain"]["upper"]] == [
        np.asarray(r, dtype=float).ravel().tolist() for r in tc.L1]
    assert rec["method"] == tc.method and rec["robot"] == tc.robot and rec["controller"] == tc.controller
    assert rec["reference"] == tc.reference and rec["reference_enclosure"] == tc.reference_enclosure
    assert rec["reasons"] == list(tc.reasons) and rec["notes"] == list(tc.notes)
    assert rec["uncertainty"] == json.loads(json.dumps(tc.uncertainty.as_dict()))
    assert Starts.from_dict(rec["starts"]) == tc.starts


@pytest.mark.parametrize("starts", [Starts(), Starts("reference_t0"), Starts("box", (0.01, 0.02), (0.1, 0.3))])
def test_starts_round_trip_and_say_what_they_cover(starts):
    rec = json.loads(json.dumps(starts.as_dict()))
    assert Starts.from_dict(rec) == starts
    assert rec["kind"] == starts.kind and rec["description"] == starts.describe()
    text = starts.describe()
    if starts.kind == "box":
        assert "off the reference" in text and str(list(starts.e0)) in text and str(list(starts.de0)) in text
    elif starts.kind == "reference":
        assert "any time" in text
    else:
        assert "t = 0 only" in text and "not covered" in text


def test_an_unknown_start_set_is_refused_by_name():
    with pytest.raises(ValueError, match="Starts.kind: 'anywhere' is not"):
        Starts("anywhere")
