"""``generate --certified-region`` (issue 13, item 3): the certified box of ``analyze --json`` in the
header, and the controller's OUT_OF_REGION status equal to the Python reference predicate, on the host
(double and float, faces and NaN) and on the emulated Cortex-M4F."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify.region import OUT_OF_REGION, CertifiedRegion, bounds, face_states, region_status
from rfl_codegen.codegen.build import CLibrary, compile_shared, load_manifest
from rfl_codegen.codegen.check import check_package
from rfl_codegen.codegen.crosscheck import check_states, crosscheck_library, expected_region

from .conftest import need_tool


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "rfl_codegen", *map(str, args)], capture_output=True, text=True)


@pytest.fixture(scope="module")
def analysis(tmp_path_factory):
    """The pendulum's certificate for a set-point (a few seconds)."""
    path = tmp_path_factory.mktemp("analyze") / "pendulum1.json"
    r = _cli("analyze", "pendulum1", "--reference", "setpoint", "--json")
    assert r.returncode == 0, r.stderr
    path.write_text(r.stdout)
    assert json.loads(r.stdout)["verdict"] == "certified"
    return path


@pytest.fixture(scope="module")
def packages(analysis, tmp_path_factory):
    root = tmp_path_factory.mktemp("gen")
    out = {}
    for prec in ("double", "float"):
        r = _cli("generate", "pendulum1", "--out", root / prec, "--precision", prec, "--functions", "taylor_pd,u1",
                 "--certified-region", analysis)
        assert r.returncode == 0, r.stderr
        out[prec] = root / prec / "pendulum1"
    return out


def test_header_has_the_box_and_the_status(packages, analysis):
    doc = json.loads(analysis.read_text())
    h = (packages["double"] / "rfl_pendulum1.h").read_text()
    assert "#define RFL_PENDULUM1_OUT_OF_REGION 2" in h
    assert f"#define RFL_PENDULUM1_REGION_Q_LO {{ {doc['region']['q']['lo'][0]!r} }}" in h
    assert f"#define RFL_PENDULUM1_TUBE_E {{ {doc['tracking_bound'][0]!r} }}" in h
    for m in ("REGION_Q_HI", "REGION_DQ_LO", "REGION_DQ_HI", "TUBE_DE"):
        assert f"#define RFL_PENDULUM1_{m} {{" in h
    man = load_manifest(packages["float"])
    reg = CertifiedRegion.from_recorded(man["options"]["certified_region"])
    assert reg.controller == "taylor_pd" and len(reg.sha256) == 64 and reg.robot == "pendulum1"
    assert reg.to_json() == doc["certified_region"]  # the record analyze wrote, unchanged
    # float: rounded inward, so a state the C calls inside is inside the analysis' box
    b = bounds(reg, "float")
    assert b["q_lo"][0] >= reg.q_lo[0] and b["q_hi"][0] <= reg.q_hi[0] and b["tube_e"][0] <= reg.tube_e[0]
    assert b["q_lo"][0] > reg.q_lo[0] or np.float32(reg.q_lo[0]) == reg.q_lo[0]
    # only the certified controller tests the region
    src = (packages["double"] / "rfl_pendulum1.c").read_text()
    assert src.count("rfl_pendulum1_outside_region(q, dq, q_d, dq_d)") == 1


@pytest.mark.parametrize("prec", ["double", "float"])
def test_status_equals_the_python_predicate(packages, tmp_path, prec):
    """Random states, states at every face (one ulp inside, on, outside) and NaN: the C's status bit is
    the reference predicate's, exactly; tau is the law's either way."""
    need_tool("gcc")
    pkg = packages[prec]
    man = load_manifest(pkg)
    robot = load_robot("pendulum1")
    lib = CLibrary(compile_shared(pkg, tmp_path), man)
    rows = crosscheck_library(lib, robot, samples=300, seed=4)
    assert all(r.ok for r in rows), rows
    X = check_states(robot, man, 300, seed=4)
    want = expected_region(man, "taylor_pd", X)
    assert expected_region(man, "u1", X) is None
    assert 0 < np.count_nonzero(want == 0) < len(want)  # both sides are exercised
    st = np.array([lib.call("taylor_pd", *(X[k][i] for k in ("q", "dq", "q_d", "dq_d", "ddq_d")))[0]
                   for i in range(len(want))])
    assert np.array_equal(st, want)
    # faces: for each one, states inside and outside it
    reg = CertifiedRegion.from_recorded(man["options"]["certified_region"])
    F = face_states(reg, prec, 1, seed=0)
    fs = region_status(reg, prec, F["q"], F["dq"], F["q_d"], F["dq_d"])
    faces = fs[: 40].reshape(8, 5)  # q lo/hi, dq lo/hi, e +/-, de +/-: one ulp in, on, out, ...
    assert np.all((faces == 0).any(axis=1)) and np.all((faces == OUT_OF_REGION).any(axis=1))
    # NaN: ERR_INPUT and zero torque before any region test
    s, (tau,) = lib.call("taylor_pd", [np.nan], X["dq"][0], X["q_d"][0], X["dq_d"][0], X["ddq_d"][0])
    assert s == -1 and tau[0] == 0
    # the status is informational: inside and outside the region, tau is the law's (the Python reference's)
    from rfl_codegen.control.design import make_design
    from rfl_codegen.control.laws import controller_function

    law = controller_function(make_design(robot), "taylor_pd")
    tol = 1e-12 if prec == "double" else 5e-5
    for i in (int(np.flatnonzero(want == 0)[0]), int(np.flatnonzero(want == OUT_OF_REGION)[0])):
        x = [X[k][i] for k in ("q", "dq", "q_d", "dq_d", "ddq_d")]
        s_i, (t_i,) = lib.call("taylor_pd", *x)
        ref = np.array(law(*x)).ravel()
        assert (s_i & OUT_OF_REGION) == want[i]
        assert np.allclose(t_i, ref, rtol=tol, atol=tol), (i, t_i, ref)


def test_check_rebuilds_and_sees_a_changed_file(packages, analysis, tmp_path):
    assert check_package(packages["double"]) == ([], [])
    r = _cli("check", packages["float"].parent)
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads(analysis.read_text())
    moved = tmp_path / "a.json"
    moved.write_text(json.dumps(doc))
    r = _cli("generate", "pendulum1", "--out", tmp_path / "g", "--certified-region", moved)
    assert r.returncode == 0, r.stderr
    assert check_package(tmp_path / "g" / "pendulum1")[0] == []
    doc["certified_region"]["tube_e"] = [0.5 * doc["certified_region"]["tube_e"][0]]
    moved.write_text(json.dumps(doc))
    problems, _ = check_package(tmp_path / "g" / "pendulum1")
    assert any("certified region" in p and "changed" in p for p in problems), problems


def _edited(analysis, tmp_path, **change):
    doc = json.loads(analysis.read_text())
    for k, v in change.items():
        doc[k] = v
    p = tmp_path / "edited.json"
    p.write_text(json.dumps(doc))
    return p


def test_refusals_are_one_line(analysis, tmp_path):
    doc = json.loads(analysis.read_text())
    cases = [
        (["pendulum1", "--certified-region", _edited(analysis, tmp_path, verdict="not certified")],
         "the certificate did not certify"),
        (["exo4", "--certified-region", analysis], "certifies robot 'pendulum1', not 'exo4'"),
        (["pendulum1", "--functions", "computed_torque", "--certified-region", analysis],
         "certifies controller 'taylor_pd', which the package does not emit"),
        (["pendulum1", "--omega", "5", "--certified-region", analysis], "certifies other gains"),
        (["pendulum1", "--certified-region", tmp_path / "none.json"], "cannot read"),
    ]
    for args, needle in cases:
        r = _cli("generate", args[0], "--out", tmp_path / "out", *args[1:])
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
    p = _edited(analysis, tmp_path, certified_region={**doc["certified_region"], "n": 2})
    r = _cli("generate", "pendulum1", "--out", tmp_path / "out", "--certified-region", p)
    assert r.returncode == 2 and "q_lo has 1 values, not 2" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def _region_cases(doc):
    """Edited region records, each of which must be refused (issue 21, item 1), with the message expected."""
    rec = doc["certified_region"]
    des = rec["design"]
    no_gains = {k: v for k, v in des.items() if k not in ("Kp", "Kd")}
    return [
        ({**rec, "design": {k: v for k, v in des.items() if k != "Kp"}}, "Kp with Kd"),
        ({**rec, "design": {**no_gains, "lambda1": [[21.0]]}}, "certifies other gains (lambda1 differs)"),
        ({**rec, "design": {**des, "Kp": [[15.0]]}}, "certifies other gains (Kp differs)"),
        ({**rec, "design": {**des, "operating_point": {**des["operating_point"], "q_l": [0.1]}}},
         "another operating point"),
        ({**rec, "robot_sha256": "0" * 64}, "another version of the robot's spec"),
        ({**rec, "q_hi": [rec["q_lo"][0] + 1e-9]}, "does not contain the range of its reference"),
        ({**rec, "q_hi": [13.0]}, "leaves its position limits"),
        ({**rec, "tube_e": ["0.1"]}, "tube_e must be a list of numbers"),
        ({**rec, "q_lo": [float("nan")]}, "non-finite"),
        ({**rec, "q_lo": [1e300]}, "lower bound is above its upper bound"),
        ({**rec, "schema": "other"}, "nor a region record"),
        ({k: v for k, v in rec.items() if k != "design"}, "design must name the operating point"),
    ]


def test_a_region_names_its_design_completely(analysis, tmp_path):
    """Every field of the region record is checked (issue 21, item 1): a record edited to another design,
    a partial one, or one with bad values is refused with one line and exit 2; nothing is written."""
    doc = json.loads(analysis.read_text())
    assert doc["certified_region"]["starts"]["kind"] == "reference"
    for i, (rec, needle) in enumerate(_region_cases(doc)):
        p = tmp_path / f"r{i}.json"
        p.write_text(json.dumps(rec))  # a bare region record is read as well as an analyze output
        r = _cli("generate", "pendulum1", "--out", tmp_path / "out", "--certified-region", p)
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, (needle, r.stderr)
    assert not (tmp_path / "out").exists()
    p = tmp_path / "bare.json"
    p.write_text(json.dumps(doc["certified_region"]))
    r = _cli("generate", "pendulum1", "--out", tmp_path / "ok", "--certified-region", p)
    assert r.returncode == 0, r.stderr


def test_computed_torque_region_is_checked_against_its_lambdas(tmp_path):
    """A computed-torque certificate carries Lambda1, Lambda2: with other Lambdas the package refuses it
    (before issue 21 nothing was compared for computed torque)."""
    r = _cli("analyze", "pendulum1", "--controller", "computed_torque", "--reference", "setpoint", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["verdict"] == "certified", doc["reasons"]
    des = doc["certified_region"]["design"]
    assert "lambda1" in des and "Kp" not in des
    p = tmp_path / "ct.json"
    p.write_text(r.stdout)
    r = _cli("generate", "pendulum1", "--out", tmp_path / "a", "--functions", "computed_torque", "--certified-region", p)
    assert r.returncode == 0, r.stderr
    r = _cli("generate", "pendulum1", "--out", tmp_path / "b", "--functions", "computed_torque", "--omega", "7",
             "--certified-region", p)
    assert r.returncode == 2 and "certifies other gains (lambda1 differs)" in r.stderr, r.stderr


def test_region_record_round_trips_from_python(analysis):
    from rfl_codegen.certify import certify_tracking
    from rfl_codegen.control.design import make_design

    d = make_design(load_robot("pendulum1"))
    tc = certify_tracking(d, "taylor_pd", "setpoint", budget=60)
    reg = tc.certified_region()
    assert isinstance(reg, CertifiedRegion) and CertifiedRegion.from_json(reg.to_json()) == reg
    reg.check_design(d, ("taylor_pd",))
    assert np.allclose(reg.tube_e, tc.tracking_bound) and reg.starts["kind"] == "reference"


def test_cortex_m4_status_where_the_reference_says_outside(packages, tmp_path):
    """Acceptance (issue 13): the float firmware on the emulated Cortex-M4F returns OUT_OF_REGION exactly
    where the Python reference says the state is outside the box (crosscheck_firmware compares the
    printed status of every state, faces included, with the predicate)."""
    need_tool("arm-none-eabi-gcc", "qemu-system-arm")
    from rfl_codegen.codegen.firmware import crosscheck_firmware

    robot = load_robot("pendulum1")
    rows = crosscheck_firmware(packages["float"], robot, tmp_path, samples=60, seed=2)
    assert all(r.ok for r in rows), rows
    man = load_manifest(packages["float"])
    want = expected_region(man, "taylor_pd", check_states(robot, man, 60, seed=2))
    assert np.count_nonzero(want == 0) > 10 and np.count_nonzero(want == OUT_OF_REGION) > 10


def test_saturated_and_out_of_region_is_both_bits(analysis, tmp_path):
    need_tool("gcc")
    r = _cli("generate", "pendulum1", "--out", tmp_path, "--saturate", "--functions", "taylor_pd",
             "--certified-region", analysis)
    assert r.returncode == 0, r.stderr
    pkg = tmp_path / "pendulum1"
    man = load_manifest(pkg)
    lib = CLibrary(compile_shared(pkg, tmp_path / "b"), man)
    assert all(r.ok for r in crosscheck_library(lib, load_robot("pendulum1"), samples=200, seed=1))
    reg = CertifiedRegion.from_recorded(man["options"]["certified_region"])
    q = reg.q_lo[0] + 0.5 * (reg.q_hi[0] - reg.q_lo[0])
    st_in = lib.call("taylor_pd", [q], [0.0], [q], [0.0], [0.0])[0]
    st_both = lib.call("taylor_pd", [q], [0.0], [q + 3.0], [0.0], [5000.0])[0]  # far off: clamped (120) and outside
    assert (st_in, st_both) == (0, 1 | OUT_OF_REGION)
