"""The certified region (certify/region.py) against what it must guarantee (issue 25, item 5).  Before this file the
module was exercised by tests/test_region.py alone, mostly through CLI subprocesses: mutmut saw no test at all for
read_certified_region (reached only in a subprocess) and paid an analyze run (about 12 s) for every other mutant.
Here, in process and in milliseconds: the box of exo4's design placed 1e-9 inside and outside every position and
velocity limit of every joint (refused with the limit named, accepted on it); operating points and gains off by
a little past their tolerances; boxes that miss a set-point, a sine or exo4's trajectory on one end of one joint;
records edited one field at a time, each refused with its one-line message, and their edges accepted (n = 1 and
64, lo == hi, a zero tube, 256-character names); the JSON round trip exact; a file or pipe read no further than
the size limit; the float bounds against the neighbouring float32 values chosen by exact comparison; and the
region test and its face states on states whose errors are exact in both precisions (NaN always outside)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import threading
import warnings
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify.region import (
    OUT_OF_REGION,
    SCHEMA,
    CertifiedRegion,
    bounds,
    face_states,
    read_certified_region,
    region_status,
)
from rfl_codegen.control.design import make_design
from rfl_codegen.errors import GenerationError
from rfl_codegen.sim.references import make_reference

WHERE = "the certified region"
OPT = "--certified-region"
HINT = "run analyze with the design options of generate (--at, --lambda1/--lambda2 or --omega)"
KEYS = ("q_lo", "q_hi", "dq_lo", "dq_hi", "tube_e", "tube_de")


@pytest.fixture(scope="module")
def exo():
    """exo4's design (4 joints, asymmetric position limits on shoulder_2, velocity limits 2 and 2.5)."""
    return make_design(load_robot("exo4"))


def _doc(d, controller="taylor_pd", margin=0.25, lambdas=False, gains=True):
    """A region record for design ``d``: a box ``margin`` inside every limit, a tube that differs per joint."""
    r = d.robot
    p = d.lin.point
    lim = [js.limits for js in r.spec.joints]
    des = {"operating_point": {"q_l": [float(x) for x in p.q_l], "dq_l": [float(x) for x in p.dq_l],
                               "ddq_l": [float(x) for x in p.ddq_l]}}
    if gains:
        g = d.gains["taylor_pd"]
        des.update(Kp=np.asarray(g.Kp, float).tolist(), Kd=np.asarray(g.Kd, float).tolist())
    if lambdas:
        des.update(lambda1=np.asarray(d.lambda1, float).tolist(), lambda2=np.asarray(d.lambda2, float).tolist())
    return {"schema": SCHEMA, "robot": r.name, "robot_sha256": r.spec.sha256, "controller": controller, "n": r.n,
            "q_lo": [x.position[0] + margin for x in lim], "q_hi": [x.position[1] - margin for x in lim],
            "dq_lo": [x.velocity[0] + margin for x in lim], "dq_hi": [x.velocity[1] - margin for x in lim],
            "tube_e": [0.01 * (j + 1) for j in range(r.n)], "tube_de": [0.1 * (j + 1) for j in range(r.n)],
            "design": des, "starts": {"kind": "reference", "e0": None}, "uncertainty": {"mass": [0.0, 0.1]},
            "method": "small-gain", "reference": ""}


def _refused(fn, message):
    """fn() raises GenerationError with exactly ``message`` (one line)."""
    with pytest.raises(GenerationError) as ei:
        fn()
    assert str(ei.value) == message
    assert "\n" not in str(ei.value)


def _edit(doc, path, value):
    """A deep copy of doc with doc[path[0]][path[1]]... set to value (or deleted when value is ...)."""
    out = json.loads(json.dumps(doc))
    node = out
    for k in path[:-1]:
        node = node[k]
    if value is ...:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


# ---------------------------------------------------------------- the JSON record

def test_round_trip_is_exact_and_keeps_every_field(exo):
    doc = _doc(exo, lambdas=True)
    doc["q_lo"][0] = 0.1 - 3.1  # not representable exactly: must survive unchanged
    doc["tube_e"] = [1 / 3, 5e-324, 0.0, 2]  # an int is read as a float
    reg = CertifiedRegion.from_json(doc)
    back = reg.to_json()
    want = {**doc, "tube_e": [1 / 3, 5e-324, 0.0, 2.0]}
    assert back == want and list(back) == list(doc)
    assert all(type(x) is float for k in KEYS for x in back[k])
    assert isinstance(reg.q_lo, tuple) and reg.q_lo[0] == 0.1 - 3.1 and reg.tube_e[1] == 5e-324
    assert json.loads(json.dumps(back)) == back and CertifiedRegion.from_json(json.loads(json.dumps(back))) == reg
    assert (reg.robot, reg.robot_sha256, reg.controller, reg.n) == ("exo4", exo.robot.spec.sha256, "taylor_pd", 4)
    assert (reg.starts, reg.uncertainty, reg.method) == (doc["starts"], doc["uncertainty"], "small-gain")
    assert reg.design == doc["design"] and reg.file is None and reg.sha256 is None
    # recorded: the record plus where it was read from; from_recorded is its inverse
    r2 = replace(reg, file="exo.json", sha256="ab" * 32)
    rec = r2.recorded()
    assert rec == {**want, "file": "exo.json", "sha256": "ab" * 32}
    assert CertifiedRegion.from_recorded(rec) == r2
    assert CertifiedRegion.from_recorded(json.loads(json.dumps(rec))) == r2
    # the optional fields default to empty
    bare = {k: v for k, v in doc.items() if k not in ("starts", "uncertainty", "method", "reference")}
    r3 = CertifiedRegion.from_json(bare)
    assert (r3.starts, r3.uncertainty, r3.method, r3.reference) == ({}, {}, "", "")
    # the design as given: gains only, Lambdas only (ints read as floats)
    only_l = _edit(_edit(doc, ("design", "Kp"), ...), ("design", "Kd"), ...)
    only_l["design"]["lambda1"] = [[int(x) for x in row] for row in only_l["design"]["lambda1"]]
    r4 = CertifiedRegion.from_json(only_l)
    assert set(r4.design) == {"operating_point", "lambda1", "lambda2"}
    assert r4.design["lambda1"] == np.asarray(exo.lambda1, float).tolist()
    assert all(type(x) is float for row in r4.design["lambda1"] for x in row)
    assert set(CertifiedRegion.from_json(_doc(exo)).design) == {"operating_point", "Kp", "Kd"}


def test_the_edges_of_a_record_are_accepted(exo):
    doc = _doc(exo)
    doc["q_lo"][2] = doc["q_hi"][2]  # a box of zero width
    doc["dq_lo"][3] = doc["dq_hi"][3]
    doc["tube_e"][1] = 0.0
    doc["tube_de"][0] = 0.0
    doc["robot"] = "r" * 256
    doc["controller"] = "c"
    reg = CertifiedRegion.from_json(doc)
    assert reg.q_lo[2] == reg.q_hi[2] and reg.tube_e[1] == 0.0 and reg.tube_de[0] == 0.0 and len(reg.robot) == 256
    for n in (1, 64):
        z = [0.0] * n
        eye = np.eye(n).tolist()
        one = {"schema": SCHEMA, "robot": "r", "robot_sha256": "s", "controller": "c", "n": n, "q_lo": z, "q_hi": z,
               "dq_lo": z, "dq_hi": z, "tube_e": z, "tube_de": z,
               "design": {"operating_point": {"q_l": z, "dq_l": z, "ddq_l": z}, "lambda1": eye, "lambda2": eye}}
        assert CertifiedRegion.from_json(one).n == n


def _bad_records(doc):
    """(edited record, the message expected after 'WHERE: ')."""
    ds = "design must name the operating point (design.operating_point.q_l, dq_l, ddq_l)"
    mat = "design.Kp must be a 4 x 4 matrix of numbers"
    return [
        (_edit(doc, ("schema",), ...), f"schema must be {SCHEMA!r} (got None)"),
        (_edit(doc, ("schema",), "rfl-certified-region/2"), f"schema must be {SCHEMA!r} (got 'rfl-certified-region/2')"),
        (_edit(doc, ("robot",), ""), "robot must be a non-empty string"),
        (_edit(doc, ("robot",), "r" * 257), "robot must be a non-empty string"),
        (_edit(doc, ("robot_sha256",), 5), "robot_sha256 must be a non-empty string"),
        (_edit(doc, ("controller",), ...), "controller must be a non-empty string"),
        (_edit(doc, ("controller",), "c" * 257), "controller must be a non-empty string"),
        (_edit(doc, ("n",), 0), "n must be an integer joint count (1..64)"),
        (_edit(doc, ("n",), 65), "n must be an integer joint count (1..64)"),
        (_edit(doc, ("n",), True), "n must be an integer joint count (1..64)"),
        (_edit(doc, ("n",), 4.0), "n must be an integer joint count (1..64)"),
        (_edit(doc, ("n",), ...), "n must be an integer joint count (1..64)"),
        (_edit(doc, ("q_lo",), ...), "q_lo must be a list of numbers"),
        (_edit(doc, ("q_hi",), (1.0, 2.0)), "q_hi must be a list of numbers"),
        (_edit(doc, ("dq_lo", 1), True), "dq_lo must be a list of numbers"),
        (_edit(doc, ("dq_hi", 3), "1.0"), "dq_hi must be a list of numbers"),
        (_edit(doc, ("tube_e",), [0.1, 0.1, 0.1]), "tube_e has 3 values, not 4"),
        (_edit(doc, ("tube_de",), [0.1] * 5), "tube_de has 5 values, not 4"),
        (_edit(doc, ("q_lo", 2), float("nan")), "q_lo has a non-finite value"),
        (_edit(doc, ("dq_hi", 0), float("inf")), "dq_hi has a non-finite value"),
        (_edit(doc, ("q_lo", 3), doc["q_hi"][3] + 1e-12), "a region's lower bound is above its upper bound"),
        (_edit(doc, ("dq_lo", 1), doc["dq_hi"][1] + 1e-12), "a region's lower bound is above its upper bound"),
        (_edit(doc, ("tube_e", 3), -1e-300), "a tube is negative"),
        (_edit(doc, ("tube_de", 2), -1e-300), "a tube is negative"),
        (_edit(doc, ("design",), ...), ds),
        (_edit(doc, ("design",), [1]), ds),
        (_edit(doc, ("design", "operating_point"), ...), ds),
        (_edit(doc, ("design", "operating_point"), [0.0] * 4), ds),
        (_edit(doc, ("design", "Kp"), [[1.0] * 4] * 3), mat),
        (_edit(doc, ("design", "Kp"), "eye"), mat),
        (_edit(doc, ("design", "Kd", 2), [1.0] * 3), "design.Kd: row has 3 values, not 4"),
        (_edit(doc, ("design", "Kd", 1, 1), float("nan")), "design.Kd: row has a non-finite value"),
        (_edit(doc, ("design", "Kd"), ...), "design must give Kp with Kd and lambda1 with lambda2"),
        (_edit(doc, ("design", "lambda2"), np.eye(4).tolist()), "design must give Kp with Kd and lambda1 with lambda2"),
        (_edit(_edit(doc, ("design", "Kd"), ...), ("design", "Kp"), ...),
         "design must give the gains (Kp, Kd) or the Lambdas (lambda1, lambda2)"),
        (_edit(doc, ("starts",), []), "starts must be a JSON object"),
        (_edit(doc, ("uncertainty",), "none"), "uncertainty must be a JSON object"),
        (_edit(doc, ("method",), 3), "method must be a string"),
        (_edit(doc, ("reference",), {}), "reference must be a string"),
    ] + [(_edit(doc, ("design", "operating_point", k), [0.0] * 3), f"design.operating_point: {k} has 3 values, not 4")
         for k in ("q_l", "dq_l", "ddq_l")]


def test_malformed_records_are_refused_with_their_reason(exo):
    doc = _doc(exo)
    CertifiedRegion.from_json(doc)
    for bad, msg in _bad_records(doc):
        _refused(lambda bad=bad: CertifiedRegion.from_json(bad), f"{WHERE}: {msg}")
    _refused(lambda: CertifiedRegion.from_json([doc]), f"{WHERE}: a certified region must be a JSON object")
    _refused(lambda: CertifiedRegion.from_json(_edit(doc, ("n",), 0), "x.json"),
             "x.json: n must be an integer joint count (1..64)")
    _refused(lambda: CertifiedRegion.from_recorded({**_edit(doc, ("q_lo", 0), 99.0), "file": "f"}),
             "manifest options.certified_region: a region's lower bound is above its upper bound")


def test_from_certificate_names_the_certificate_field_by_field():
    """Every field from the certificate (distinct values, so a swap is seen); an uncertified one has no region."""
    starts = SimpleNamespace(as_dict=lambda: {"kind": "box", "e0": [0.5]})
    unc = SimpleNamespace(as_dict=lambda: {"mass": [0.9, 1.1]})
    op = {"q_l": [0.25], "dq_l": [0.5], "ddq_l": [0.75]}
    tc = SimpleNamespace(
        certified=True, verdict="certified", tracking_bound=np.array([0.03]), velocity_bound=np.array([0.4]),
        region={"q": {"lo": [-1.5], "hi": [2.5]}, "dq": {"lo": [-3.5], "hi": [4.5]}},
        design_identity={"robot": "pendulum1", "robot_sha256": "f" * 64, "controller": "u2", "n": 1,
                         "operating_point": op, "lambda1": [[20.0]], "lambda2": [[100.0]], "other": 7},
        starts=starts, uncertainty=unc, method="orbit", reference="sine:0.1,2")
    reg = CertifiedRegion.from_certificate(tc)
    assert reg == CertifiedRegion(robot="pendulum1", robot_sha256="f" * 64, controller="u2", n=1, q_lo=(-1.5,),
                                  q_hi=(2.5,), dq_lo=(-3.5,), dq_hi=(4.5,), tube_e=(0.03,), tube_de=(0.4,),
                                  design={"operating_point": op, "lambda1": [[20.0]], "lambda2": [[100.0]]},
                                  starts={"kind": "box", "e0": [0.5]}, uncertainty={"mass": [0.9, 1.1]},
                                  method="orbit", reference="sine:0.1,2")
    ident = {**tc.design_identity, "Kp": [[15.0]], "Kd": [[3.5]]}
    assert set(CertifiedRegion.from_certificate(replace_ns(tc, design_identity=ident)).design) == {
        "operating_point", "Kp", "Kd", "lambda1", "lambda2"}
    with pytest.raises(ValueError) as ei:
        CertifiedRegion.from_certificate(replace_ns(tc, certified=False, verdict="not certified"))
    assert str(ei.value) == "the certificate is not certified (verdict not certified): it has no region"
    # a certificate's record that fails validation is refused as the certificate's
    _refused(lambda: CertifiedRegion.from_certificate(replace_ns(tc, tracking_bound=np.array([-0.1]))),
             "the certificate: a tube is negative")


def replace_ns(ns, **kw):
    return SimpleNamespace(**{**vars(ns), **kw})


# ---------------------------------------------------------------- read_certified_region

def test_read_certified_region_from_an_analyze_output_or_a_bare_record(exo, tmp_path):
    rec = _doc(exo)
    p = tmp_path / "an.json"
    p.write_text(json.dumps({"verdict": "certified", "reasons": [], "certified_region": rec}))
    reg = read_certified_region(p)
    assert reg.to_json() == rec and reg.file == "an.json"
    assert reg.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
    q = tmp_path / "bare.json"
    q.write_text(json.dumps(rec))
    r2 = read_certified_region(str(q), source="regions/bare.json")
    assert r2.to_json() == rec and r2.file == "regions/bare.json"
    assert r2.sha256 == hashlib.sha256(q.read_bytes()).hexdigest() != reg.sha256
    # exactly the size limit is read; one byte more is refused unread
    big = tmp_path / "big.json"
    text = json.dumps(rec)
    big.write_text(text + " " * ((4 << 20) - len(text)))
    assert read_certified_region(big).to_json() == rec
    big.write_text(text + " " * ((4 << 20) + 1 - len(text)))
    _refused(lambda: read_certified_region(big), f"{OPT}: {big} is larger than 4 MiB: not a region file")


def test_a_region_source_is_read_no_further_than_the_limit(tmp_path):
    """A pipe that would deliver 8 MiB: refused as too large after 4 MiB + 1 bytes, the rest never read (the writer
    sees the pipe closed before it has written everything)."""
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    written = []

    def writer():
        total = 0
        try:
            with open(fifo, "wb") as fh:
                for _ in range(128):
                    fh.write(b" " * 65536)
                    total += 65536
        except BrokenPipeError:
            pass
        written.append(total)

    th = threading.Thread(target=writer, daemon=True)
    th.start()
    _refused(lambda: read_certified_region(fifo), f"{OPT}: {fifo} is larger than 4 MiB: not a region file")
    th.join(10.0)
    assert written and (4 << 20) <= written[0] < (8 << 20), written


def test_read_certified_region_refusals_are_one_line(exo, tmp_path):
    rec = _doc(exo)

    def write(name, data):
        p = tmp_path / name
        p.write_bytes(data if isinstance(data, bytes) else json.dumps(data).encode())
        return p

    missing = tmp_path / "none.json"
    _refused(lambda: read_certified_region(missing), f"{OPT}: cannot read {missing} (No such file or directory)")
    p = write("latin.json", b'{"a": "\xe9"}')
    _refused(lambda: read_certified_region(p), f"{OPT}: {p} is not UTF-8 text")
    p = write("deep.json", b"[" * 200000 + b"]" * 200000)
    _refused(lambda: read_certified_region(p), f"{OPT}: {p} is nested too deeply to be a region file")
    p = write("trunc.json", b'{"verdict": ')
    with pytest.raises(GenerationError) as ei:
        read_certified_region(p)
    assert str(ei.value).startswith(f"{OPT}: {p} is not JSON (Expecting value: line 1 column")
    long = "x" * 1000
    p = write("nc.json", {"verdict": "not certified", "reasons": [long, "second"], "certified_region": rec})
    _refused(lambda: read_certified_region(p), f"{OPT}: {p}: the certificate did not certify (verdict 'not certified')"
                                               f": {long[:298]}; there is no certified region to write")
    for reasons in (None, [], [3], "a reason"):
        p = write("nc2.json", {"verdict": "refuted", "reasons": reasons})
        _refused(lambda p=p: read_certified_region(p), f"{OPT}: {p}: the certificate did not certify (verdict 'refuted'); "
                                                   "there is no certified region to write")
    p = write("old.json", {"verdict": "certified"})
    _refused(lambda: read_certified_region(p), f"{OPT}: {p} has a verdict but no certified_region (an analyze output "
                                               "of an older version: run analyze --json again)")
    for doc in ([rec], {**rec, "schema": "rfl-certified-region/0"}, 3):
        p = write("other.json", doc)
        _refused(lambda p=p: read_certified_region(p), f"{OPT}: {p} is neither the output of rfl-codegen analyze --json "
                                                   f"nor a region record ({SCHEMA})")
    p = write("badrec.json", {"verdict": "certified", "certified_region": {**rec, "tube_e": [-1.0] * 4}})
    _refused(lambda: read_certified_region(p), f"{OPT}: {p}: a tube is negative")
    p = write("badbare.json", {**rec, "n": 65})
    _refused(lambda: read_certified_region(p), f"{OPT}: {p}: n must be an integer joint count (1..64)")


# ---------------------------------------------------------------- check_design

def test_a_box_inside_every_limit_or_on_it_is_accepted(exo):
    CertifiedRegion.from_json(_doc(exo)).check_design(exo, ("taylor_pd",))
    CertifiedRegion.from_json(_doc(exo, margin=0.0)).check_design(exo, ("u1", "taylor_pd"))  # the box = the limits
    CertifiedRegion.from_json(_doc(exo, margin=1e-9, lambdas=True)).check_design(exo, ("taylor_pd",))


def test_a_box_leaving_a_limit_by_a_little_is_refused_with_the_limit(exo):
    """Every joint, every end of q and dq, 1e-9 past the limit (the rest of the box well inside)."""
    base = _doc(exo)
    lim = [js.limits for js in exo.robot.spec.joints]
    for j, name in enumerate(exo.robot.joint_names):
        for key, side, val in (("q_lo", 0, lim[j].position[0] - 1e-9), ("q_hi", 1, lim[j].position[1] + 1e-9)):
            doc = _edit(base, (key, j), val)
            reg = CertifiedRegion.from_json(doc)
            lo, hi = doc["q_lo"][j], doc["q_hi"][j]
            _refused(lambda reg=reg: reg.check_design(exo, ("taylor_pd",)),
                     f"{OPT}: {WHERE}: joint {name}'s box [{lo:.6g}, {hi:.6g}] leaves its position limits "
                     f"[{lim[j].position[0]:g}, {lim[j].position[1]:g}]")
            # just inside: accepted
            CertifiedRegion.from_json(_edit(base, (key, j), val + (2e-9 if side == 0 else -2e-9))).check_design(
                exo, ("taylor_pd",))
        for key, side, val in (("dq_lo", 0, lim[j].velocity[0] - 1e-9), ("dq_hi", 1, lim[j].velocity[1] + 1e-9)):
            doc = _edit(base, (key, j), val)
            reg = replace(CertifiedRegion.from_json(doc), file="exo.json")
            lo, hi = doc["dq_lo"][j], doc["dq_hi"][j]
            _refused(lambda reg=reg: reg.check_design(exo, ("taylor_pd",)),
                     f"{OPT}: exo.json: joint {name}'s box dq in [{lo:.6g}, {hi:.6g}] leaves its velocity limits")
            CertifiedRegion.from_json(_edit(base, (key, j), val + (2e-9 if side == 0 else -2e-9))).check_design(
                exo, ("taylor_pd",))


def test_a_region_of_another_robot_or_controller_is_refused(exo):
    reg = CertifiedRegion.from_json(_doc(exo))
    _refused(lambda: replace(reg, robot="exo5").check_design(exo, ("taylor_pd",)),
             f"{OPT}: {WHERE} certifies robot 'exo5', not 'exo4'")
    _refused(lambda: replace(reg, n=3).check_design(exo, ("taylor_pd",)), f"{OPT}: {WHERE} has 3 joints; exo4 has 4")
    sha = exo.robot.spec.sha256
    _refused(lambda: replace(reg, robot_sha256="0123456789abcdef" + sha[16:], file="r.json").check_design(
        exo, ("taylor_pd",)), f"{OPT}: r.json was certified on another version of the robot's spec (sha256 "
                              f"0123456789ab, the spec now {sha[:12]}): run analyze again")
    _refused(lambda: reg.check_design(exo, ("u1", "computed_torque")),
             f"{OPT}: {WHERE} certifies controller 'taylor_pd', which the package does not emit (it has: u1, "
             "computed_torque)")
    _refused(lambda: reg.check_design(exo, ()),
             f"{OPT}: {WHERE} certifies controller 'taylor_pd', which the package does not emit (it has: none)")


def test_another_operating_point_or_other_gains_are_refused(exo):
    base = _doc(exo, lambdas=True)
    for k in ("q_l", "dq_l", "ddq_l"):
        for j in (0, 3):
            v = base["design"]["operating_point"][k][j]
            bad = _edit(base, ("design", "operating_point", k, j), v + 1e-10 * max(1.0, abs(v)))
            _refused(lambda bad=bad: CertifiedRegion.from_json(bad).check_design(exo, ("taylor_pd",)),
                     f"{OPT}: {WHERE} certifies another operating point ({k} differs): {HINT}")
    # q_l[1] = pi/2 + 0.1: a difference far below the tolerance is accepted
    ok = _edit(base, ("design", "operating_point", "q_l", 1), base["design"]["operating_point"]["q_l"][1] * (1 + 1e-15))
    CertifiedRegion.from_json(ok).check_design(exo, ("taylor_pd",))
    def other_gains(doc, k, i, j, value):
        bad = _edit(doc, ("design", k, i, j), value)
        _refused(lambda: CertifiedRegion.from_json(bad).check_design(exo, ("taylor_pd",)),
                 f"{OPT}: {WHERE} certifies other gains ({k} differs): {HINT}")

    for k in ("Kp", "Kd"):
        v = base["design"][k][2][2]
        other_gains(base, k, 2, 2, v * (1 + 1e-7))
        other_gains(base, k, 0, 3, 1e-9)  # an off-diagonal entry that should be 0
        near = _edit(base, ("design", k, 2, 2), v * (1 + 1e-12))
        CertifiedRegion.from_json(near).check_design(exo, ("taylor_pd",))
    # a Taylor-PD region with Lambdas only is compared by its Lambdas
    only_l = _edit(_edit(base, ("design", "Kp"), ...), ("design", "Kd"), ...)
    CertifiedRegion.from_json(only_l).check_design(exo, ("taylor_pd",))
    for k in ("lambda1", "lambda2"):
        other_gains(only_l, k, 1, 1, only_l["design"][k][1][1] * (1 + 1e-7))
    # computed torque has no Taylor gains: its Lambdas are compared, and a region without them cannot be matched
    ct = _edit(base, ("controller",), "computed_torque")
    CertifiedRegion.from_json(ct).check_design(exo, ("computed_torque",))
    bad = _edit(ct, ("design", "lambda2", 0, 0), ct["design"]["lambda2"][0][0] + 1.0)
    _refused(lambda: CertifiedRegion.from_json(bad).check_design(exo, ("computed_torque",)),
             f"{OPT}: {WHERE} certifies other gains (lambda2 differs): {HINT}")
    no_l = _doc(exo, controller="computed_torque")
    _refused(lambda: CertifiedRegion.from_json(no_l).check_design(exo, ("computed_torque",)),
             f"{OPT}: {WHERE} does not give lambda1: it cannot be matched with the design")
    given = replace(exo, lambda1=None, lambda2=None)
    _refused(lambda: CertifiedRegion.from_json(ct).check_design(given, ("computed_torque",)),
             f"{OPT}: {WHERE}: the design has no Lambdas to compare with the region's")


def test_the_box_must_contain_a_set_point_reference(exo):
    """exo4's set-point is q = pi/4 on every joint, dq = 0: a box with an end on it is accepted, one 1e-9 short
    of it on any end of any joint refused with that joint named."""
    base = _doc(exo, margin=0.0)
    base["reference"] = "setpoint"
    qd = math.pi / 4
    CertifiedRegion.from_json(base).check_design(exo, ("taylor_pd",))
    for j in range(4):
        CertifiedRegion.from_json(_edit(_edit(base, ("q_lo", j), qd), ("dq_hi", j), 0.0)).check_design(
            exo, ("taylor_pd",))
        CertifiedRegion.from_json(_edit(_edit(base, ("q_hi", j), qd), ("dq_lo", j), 0.0)).check_design(
            exo, ("taylor_pd",))
    name = exo.robot.joint_names
    for j, key, val in ((0, "q_lo", qd + 1e-9), (3, "q_hi", qd - 1e-9), (2, "dq_lo", 1e-9), (1, "dq_hi", -1e-9)):
        doc = _edit(base, (key, j), val)
        if key == "dq_hi":
            doc["dq_lo"][j] = -1.0
        _refused(lambda doc=doc: CertifiedRegion.from_json(doc).check_design(exo, ("taylor_pd",)),
                 f"{OPT}: {WHERE}: the box of joint {name[j]} does not contain the range of its reference 'setpoint'")


def test_the_box_must_contain_a_periodic_reference(exo):
    """sine:0.2,2 around exo4's q_l: q in q_l -+ 0.2, dq in -+ 0.2 pi (closed form); the box 1e-3 short of the
    top of joint 2's q range is refused, one 1e-3 beyond every end of the range accepted."""
    q_l = np.asarray(exo.lin.point.q_l, float)
    amp, w = 0.2, 2 * math.pi / 2.0
    doc = _doc(exo)
    doc["reference"] = "sine:0.2,2.0"
    doc["q_lo"], doc["q_hi"] = list(q_l - amp - 1e-3), list(q_l + amp + 1e-3)
    doc["dq_lo"], doc["dq_hi"] = [-amp * w - 1e-3] * 4, [amp * w + 1e-3] * 4
    CertifiedRegion.from_json(doc).check_design(exo, ("taylor_pd",))
    bad = _edit(doc, ("q_hi", 2), q_l[2] + amp - 1e-3)
    _refused(lambda: CertifiedRegion.from_json(bad).check_design(exo, ("taylor_pd",)),
             f"{OPT}: {WHERE}: the box of joint shoulder_3 does not contain the range of its reference 'sine:0.2,2.0'")


def test_the_box_must_contain_the_exo4_reference_joint_by_joint(exo):
    """exo4's trajectory (36) has a different range on every joint: a box fitted to each joint's range, sampled
    every 0.1 ms (the samples lie inside the true range), widened by 1e-6, is accepted; the elbow's dq box 1e-6
    short of its sampled maximum is refused."""
    r = make_reference("exo4", np.linspace(0.0, 6.0, 60001), 4, "exo4")
    doc = _doc(exo)
    doc["reference"] = "exo4"
    doc["q_lo"], doc["q_hi"] = list(r.q_d.min(axis=0) - 1e-6), list(r.q_d.max(axis=0) + 1e-6)
    doc["dq_lo"], doc["dq_hi"] = list(r.dq_d.min(axis=0) - 1e-6), list(r.dq_d.max(axis=0) + 1e-6)
    assert np.ptp(r.dq_d.max(axis=0)) > 0.1 and np.ptp(r.q_d.min(axis=0)) > 0.1  # the joints' ranges differ
    CertifiedRegion.from_json(doc).check_design(exo, ("taylor_pd",))
    bad = _edit(doc, ("dq_hi", 3), float(r.dq_d[:, 3].max()) - 1e-6)
    _refused(lambda: CertifiedRegion.from_json(bad).check_design(exo, ("taylor_pd",)),
             f"{OPT}: {WHERE}: the box of joint elbow does not contain the range of its reference 'exo4'")


def test_a_sampled_reference_is_refused_not_skipped(exo):
    doc = _doc(exo)
    doc["reference"] = "csv:/nonexistent/reference.csv"
    doc["q_lo"], doc["q_hi"] = [0.5] * 4, [0.5] * 4  # would not contain any reference
    with pytest.raises(GenerationError, match="no closed-form reference"):
        CertifiedRegion.from_json(doc).check_design(exo, ("taylor_pd",))


# ---------------------------------------------------------------- bounds, region_status, face_states

def _f32_neighbours(x):
    """The float32 values around x (as float64), found from the bit patterns next to float32(x)."""
    with np.errstate(over="ignore"):
        i = int(np.array([x], np.float32).view(np.int32)[0])
    cand = np.array([i + k for k in range(-3, 4) if -2 ** 31 <= i + k < 2 ** 31], np.int64).astype(np.int32)
    with np.errstate(invalid="ignore"):
        v = cand.view(np.float32).astype(np.float64)
    return v[np.isfinite(v)]


def _region(**vals):
    n = len(vals["q_lo"])
    z = [0.0] * n
    return CertifiedRegion(robot="r", robot_sha256="s", controller="c", n=n, design={}, **{
        k: tuple(vals.get(k, z)) for k in KEYS})


def test_float_bounds_are_rounded_inward_and_double_bounds_are_exact():
    x_lo = [0.1, -0.1, 1 / 3, 0.5, -1e300, 1e-50, -1e-50]
    x_hi = [0.2, 0.1, 2 / 3, 0.75, 1e300, 1e-50, 1e-50]
    tube = [0.1, 1 / 3, 0.25, 1e-50, 1e300, 0.0, 3e-3]
    reg = _region(q_lo=x_lo, q_hi=x_hi, dq_lo=[-t for t in tube], dq_hi=tube, tube_e=tube, tube_de=x_hi)
    b64 = bounds(reg, "double")
    for k in KEYS:
        assert b64[k].dtype == np.float64 and b64[k].tolist() == list(getattr(reg, k))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 1e300 does not fit a float: the cast's overflow is expected, not reported
        b32 = bounds(reg, "float")
    for k in KEYS:
        assert b32[k].dtype == np.float32
        for got, x in zip(b32[k].astype(np.float64), getattr(reg, k)):
            nb = _f32_neighbours(x)
            want = nb[nb >= x].min() if k.endswith("_lo") else nb[nb <= x].max()  # the nearest float32 inside
            assert got == want, (k, x, got, want)
    assert b32["q_lo"][4] == -np.finfo(np.float32).max and b32["tube_e"][4] == np.finfo(np.float32).max
    assert float(b32["q_lo"][0]) > 0.1 and float(b32["q_hi"][1]) < 0.1 and b32["tube_e"][5] == 0.0


def _status_region():
    # exact in float32 as in double: the box faces, the tube radii and the errors used below
    # the box's midpoint is 0, so that an error q_d - q is q_d exactly
    return _region(q_lo=[-1.0, -3.0], q_hi=[1.0, 3.0], dq_lo=[-2.0, -0.5], dq_hi=[2.0, 0.5], tube_e=[0.25, 0.125],
                   tube_de=[0.5, 1.0])


@pytest.mark.parametrize("prec", ["double", "float"])
def test_region_status_on_every_face_and_nan(prec):
    reg = _status_region()
    dt = np.float64 if prec == "double" else np.float32
    b = bounds(reg, prec)
    mid = {"q": np.zeros(2), "dq": np.zeros(2)}
    rows, want = [], []

    def add(q, dq, q_d, dq_d, inside):
        rows.append((q, dq, q_d, dq_d))
        want.append(0 if inside else OUT_OF_REGION)

    add(mid["q"], mid["dq"], mid["q"], mid["dq"], True)
    for j in range(2):
        for key, lo, hi in (("q", "q_lo", "q_hi"), ("dq", "dq_lo", "dq_hi")):
            for edge, out in ((b[lo][j], -np.inf), (b[hi][j], np.inf)):
                for v, inside in ((edge, True), (np.nextafter(edge, dt(out)), False),
                                  (np.nextafter(edge, dt(-out)), True)):
                    s = {k: m.copy() for k, m in mid.items()}
                    s[key][j] = v
                    add(s["q"], s["dq"], s["q"], s["dq"], inside)  # the error stays zero
        for key, tube in (("q", "tube_e"), ("dq", "tube_de")):
            for sign in (1.0, -1.0):
                r = float(b[tube][j])
                for d, inside in ((r, True), (float(np.nextafter(dt(r), dt(np.inf))), False), (0.9 * r, True)):
                    s = {k: m.copy() for k, m in mid.items()}
                    ref = {k: m.copy() for k, m in mid.items()}
                    ref[key][j] += sign * d  # e = q_d - q: the desired state off by the tube
                    add(s["q"], s["dq"], ref["q"], ref["dq"], inside)
    for pos in range(4):  # NaN anywhere is outside
        for j in range(2):
            a = [mid["q"].copy(), mid["dq"].copy(), mid["q"].copy(), mid["dq"].copy()]
            a[pos][j] = np.nan
            add(*a, False)
    arr = [np.array([r[i] for r in rows]) for i in range(4)]
    got = region_status(reg, prec, *arr)
    assert got.shape == (len(rows),) and got.tolist() == want
    for r, w in zip(rows[:3], want[:3]):  # one state at a time (1-D input)
        assert region_status(reg, prec, *r).tolist() == [w]


def test_region_status_in_double_uses_the_double_bounds():
    """Bounds that are not float values (0.1, 0.3, 1/3): in double a state on the face is inside, one ulp past it
    outside (the float's inward rounding would put 0.1 itself outside)."""
    reg = _region(q_lo=[0.1], q_hi=[0.3], dq_lo=[-1 / 3], dq_hi=[0.7], tube_e=[0.1], tube_de=[0.2])
    for q, dq, inside in ((0.1, 0.0, True), (0.3, -1 / 3, True), (0.2, 0.7, True),
                          (np.nextafter(0.1, 0.0), 0.0, False), (np.nextafter(0.3, 1.0), 0.0, False),
                          (0.2, np.nextafter(-1 / 3, -1.0), False), (0.2, np.nextafter(0.7, 1.0), False)):
        assert region_status(reg, "double", [q], [dq], [q], [dq]).tolist() == [0 if inside else OUT_OF_REGION]
    assert region_status(reg, "float", [0.1], [0.0], [0.1], [0.0]).tolist() == [0]  # float32(0.1) > 0.1
    assert region_status(reg, "float", [0.3], [0.0], [0.3], [0.0]).tolist() == [OUT_OF_REGION]  # float32(0.3) > 0.3


def test_region_status_computes_the_error_in_float_for_float():
    """q_d - q rounded to float32: q = 1 + 2^-23 (one float32 ulp above 1), q_d = q + tube exactly in double but
    (q_d = 1.25 + 2^-23 rounds to 1.25 in float32) e = 0.25 - 2^-23 in float: in double it is on the face."""
    reg = _region(q_lo=[-4.0], q_hi=[4.0], dq_lo=[-1.0], dq_hi=[1.0], tube_e=[0.25], tube_de=[1.0])
    q = 1.0 + 2.0 ** -23
    q_d = q + 0.25 + 2.0 ** -30  # just past the tube in double; float32 rounds q_d to 1.25 + 2^-23 or 1.25
    assert region_status(reg, "double", [q], [0.0], [q_d], [0.0]).tolist() == [OUT_OF_REGION]
    e32 = np.float32(q_d) - np.float32(q)
    assert e32 <= np.float32(0.25)  # independently: inside in float32
    assert region_status(reg, "float", [q], [0.0], [q_d], [0.0]).tolist() == [0]


# exact: midpoints away from 0 and errors q_d - q exact in both precisions (the statuses at a face are known); decimal:
# bounds that are not float values (the float states must be floats, the double faces the double bounds).  In both,
# mid -+ tube lies within a factor 2 of mid, so that q_d - q is exact (Sterbenz) and the five states at a tube face
# straddle it (with q_d near 0 and q not, q_d's ulps vanish in q_d - q: all five would be inside)
FACE_REGIONS = {
    "exact": dict(q_lo=[0.5, -3.0], q_hi=[1.5, 1.0], dq_lo=[1.0, -0.5], dq_hi=[3.0, 0.5], tube_e=[0.25, 0.125],
                  tube_de=[0.5, 1.0]),
    "decimal": dict(q_lo=[0.1, 0.3], q_hi=[0.7, 4 / 3], dq_lo=[0.2, -0.9], dq_hi=[1.1, -0.1], tube_e=[0.05, 0.3],
                    tube_de=[0.11, 0.2]),
    # mid - tube far below mid in magnitude: q_d - mid rounds coarsely there, so the floats next to the nearest one
    # to mid - tube all give the same error (helper-13's case: the old rows never left the tube on that side)
    "far": dict(q_lo=[999.0, -0.5], q_hi=[1001.0, 0.5], dq_lo=[-1.0, -1.0], dq_hi=[1.0, 1.0], tube_e=[999.99, 0.1],
                tube_de=[0.5, 2.0 - 1e-9]),
}


@pytest.mark.parametrize("kind", sorted(FACE_REGIONS))
@pytest.mark.parametrize("prec", ["double", "float"])
def test_face_states_straddle_every_face(prec, kind):
    reg = _region(**FACE_REGIONS[kind])
    n = 2
    dt = np.float64 if prec == "double" else np.float32
    fs = face_states(reg, prec, n, seed=3)
    rows = 2 * 2 * 5 * n + 2 * 2 * 5 * n
    total = rows + 4 * n + 8
    assert set(fs) == {"q", "dq", "q_d", "dq_d", "ddq_d"}
    assert all(fs[k].shape == (total, n) and fs[k].dtype == np.float64 for k in fs)
    assert np.all(np.abs(fs["ddq_d"]) <= 5.0) and np.ptp(fs["ddq_d"]) > 1.0
    for k in ("q", "dq", "q_d", "dq_d"):  # values of the precision, as the C sees them
        assert np.array_equal(fs[k].astype(dt).astype(np.float64), fs[k]), k
    st = region_status(reg, prec, fs["q"], fs["dq"], fs["q_d"], fs["dq_d"])
    b = bounds(reg, prec)
    # the drawn states lie inside, spread over the box and the tube, each joint drawn on its own
    assert np.all(st[rows:] == 0)
    for k, lo, hi, tube in (("q", "q_lo", "q_hi", "tube_e"), ("dq", "dq_lo", "dq_hi", "tube_de")):
        x = fs[k][rows:]
        width = np.array(getattr(reg, hi)) - getattr(reg, lo)
        assert np.all(x >= getattr(reg, lo)) and np.all(x <= getattr(reg, hi))
        assert np.all(np.ptp(x, axis=0) > 0.3 * width)
        frac = (x - getattr(reg, lo)) / width
        assert np.max(np.abs(frac[:, 0] - frac[:, 1])) > 0.1
        err = (fs[f"{k}_d"][rows:] - x) / np.array(getattr(reg, tube))
        assert np.all(np.abs(err) <= 1.0 + 1e-6) and np.max(np.abs(err[:, 0] - err[:, 1])) > 0.1
        assert np.ptp(err[:, 0]) > 0.5
    mid = {k: ((b[lo].astype(np.float64) + b[hi]) / 2).astype(dt).astype(np.float64)
           for k, lo, hi in (("q", "q_lo", "q_hi"), ("dq", "dq_lo", "dq_hi"))}
    assert np.all(mid["q"] > reg.q_lo) and np.all(mid["q"] < reg.q_hi)
    assert np.all(mid["dq"] > reg.dq_lo) and np.all(mid["dq"] < reg.dq_hi)
    face = {k: fs[k][:rows] for k in ("q", "dq", "q_d", "dq_d")}

    def around(x, k=2):
        vals, up, dn = [dt(x)], dt(x), dt(x)
        for _ in range(k):
            up, dn = np.nextafter(up, dt(np.inf)), np.nextafter(dn, dt(-np.inf))
            vals += [up, dn]
        return sorted(float(v) for v in vals)

    for j in range(n):
        for key, lo, hi in (("q", "q_lo", "q_hi"), ("dq", "dq_lo", "dq_hi")):
            for edge in (b[lo][j], b[hi][j]):
                want = around(edge)
                sel = [i for i in range(rows) if face[key][i, j] in want and face[f"{key}_d"][i, j] == face[key][i, j]]
                assert sorted(face[key][sel, j].tolist()) == want, (key, j, edge)
                assert sorted(st[sel].tolist()) == [0, 0, 0, OUT_OF_REGION, OUT_OF_REGION]
        for key, tube in (("q", "tube_e"), ("dq", "tube_de")):
            for sign in (1, -1):
                # the face as the C sees it, found by walking the floats from the nearest one to mid + sign tube:
                # the last q_d with sign (q_d - mid) <= tube in the precision, two more inside, two outside
                c, t, s_ = dt(mid[key][j]), b[tube][j], dt(sign)
                toward, back = dt(sign * np.inf), dt(-sign * np.inf)

                def ins(x, c=c, t=t, s_=s_):
                    return bool(s_ * dt(x - c) <= t)

                v = dt(c + s_ * t)
                while not ins(v):
                    v = np.nextafter(v, back)
                while ins(np.nextafter(v, toward)):
                    v = np.nextafter(v, toward)
                vals = [v, np.nextafter(v, back), np.nextafter(np.nextafter(v, back), back), np.nextafter(v, toward),
                        np.nextafter(np.nextafter(v, toward), toward)]
                want = sorted(float(x) for x in vals)
                sel = [i for i in range(rows) if face[f"{key}_d"][i, j] in want and face[key][i, j] == mid[key][j]]
                assert sorted(face[f"{key}_d"][sel, j].tolist()) == want, (key, j, sign)
                assert sorted(st[sel].tolist()) == [0, 0, 0, OUT_OF_REGION, OUT_OF_REGION], (key, j, sign)
    for i in range(rows):  # one coordinate off the midpoint (q_d with q for a box face), the rest on it
        off = [(k, j) for k in ("q", "dq") for j in range(n) if face[k][i, j] != mid[k][j]]
        offd = [(k, j) for k in ("q", "dq") for j in range(n) if face[f"{k}_d"][i, j] != mid[k][j]]
        assert len(offd) == 1 and (off == [] or off == offd), i
    again = face_states(reg, prec, n, seed=3)
    assert all(np.array_equal(fs[k], again[k]) for k in fs)
    other = face_states(reg, prec, n, seed=4)
    assert np.array_equal(other["q"][:rows], fs["q"][:rows]) and not np.array_equal(other["q"], fs["q"])
    default = face_states(reg, prec, n)  # the documented default seed
    assert all(np.array_equal(default[k], face_states(reg, prec, n, seed=0)[k]) for k in fs)


def test_a_region_naming_no_closed_form_reference_of_the_robot_is_refused():
    """A certified region always names a closed-form reference (a sampled one is never certified), so a region whose
    reference is not one of this robot's (duffing on a 4-joint arm, a csv file) cannot have its box checked against
    it and is refused, naming the reference (helper-13: it used to pass unchecked)."""
    import dataclasses

    from rfl_codegen import load_robot
    from rfl_codegen.certify.region import CertifiedRegion
    from rfl_codegen.control.design import make_design
    from rfl_codegen.errors import GenerationError

    d = make_design(load_robot("exo4"))
    n = d.robot.n
    base = CertifiedRegion(robot="exo4", robot_sha256="x", controller="taylor_pd", n=n, q_lo=(-1.0,) * n,
                           q_hi=(1.0,) * n, dq_lo=(-1.0,) * n, dq_hi=(1.0,) * n, tube_e=(0.01,) * n,
                           tube_de=(0.01,) * n, design={}, reference="duffing")
    for ref in ("duffing", "csv:/nonexistent.csv"):
        with pytest.raises(GenerationError, match="no closed-form reference"):
            dataclasses.replace(base, reference=ref)._check_reference(d, "r.json")
    dataclasses.replace(base, reference="setpoint:0.1,0.1,0.1,0.1")._check_reference(d, "r.json")  # inside: accepted
