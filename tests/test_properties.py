"""Property-based tests (issue 15, item 16): random mutations of valid specs, URDF files and CLI option values
either work or give exactly one line on stderr and exit status 2 -- never a traceback, never a file written
outside a temporary folder, never a half package in ``generate --out``.

Each property runs a few dozen examples (a few seconds; ``RFL_PROP_SCALE=20`` hunts longer); ``@example``
pins the bugs they found and a few cases worth keeping.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import re
import tempfile
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from rfl_codegen.cli import main  # noqa: E402

SCALE = float(os.environ.get("RFL_PROP_SCALE", "1"))  # RFL_PROP_SCALE=20: a longer hunt


def fast(n: int):
    """At most ``n`` examples (times RFL_PROP_SCALE), no deadline, reproducible, no example database."""
    return settings(max_examples=max(1, int(n * SCALE)), deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


# ---------------------------------------------------------------- running the CLI


def run(capsys, argv):
    """``main(argv)`` in-process: (status, stdout, stderr)."""
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def check_outcome(rc, out, err, argv):
    """It worked (status 0) or failed with one line on stderr and status 2; never a traceback."""
    with contextlib.suppress(hypothesis.errors.InvalidArgument):  # outside a property: no statistics
        hypothesis.event(f"{argv[0]} exit {rc}"
                         + (f": {err.split(':')[2].strip()[:40]}" if rc == 2 and err.count(":") > 2 else ""))
    assert "Traceback" not in err, (argv, err)
    assert rc in (0, 2), (argv, rc, err)
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1, (argv, err)
        assert lines[0].startswith("rfl-codegen"), (argv, err)
        # the reason is the tool's, not a library's (numpy, yourdfpy or Python internals)
        assert not re.search(r"broadcast|out of bounds|could not convert|has no attribute|NoneType|"
                             r"unhashable|not subscriptable", err), (argv, err)
    else:
        assert err.strip() == "", (argv, err)


@contextlib.contextmanager
def sandbox():
    """A fresh current folder; afterwards nothing may have been written in it except under ``out/``."""
    old = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="rfl-prop-") as tmp:
        os.chdir(tmp)
        try:
            yield Path(tmp)
        finally:
            os.chdir(old)


def written(root: Path, allowed=()) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                  if not any(p.relative_to(root).parts[0] == a for a in allowed))


# ---------------------------------------------------------------- TOML specs


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_doc(doc: dict) -> str:
    """A TOML document of ``doc`` (every nested table inline; TOML allows nan and inf)."""
    return "".join(f"{json.dumps(str(k))} = {toml_value(v)}\n" for k, v in doc.items())


VALID = {
    "schema": 1,
    "name": "arm2",
    "description": "a two-link arm",
    "gravity": [0.0, -9.81, 0.0],
    "joints": [
        {"name": "shoulder", "type": "revolute", "dh": {"a": 0.3, "alpha": 0.0},
         "mass": 1.0, "com": [-0.15, 0.0, 0.0], "inertia": {"ixx": 0.001, "iyy": 0.01, "izz": 0.01},
         "friction": {"viscous": 0.1, "coulomb": 0.05},
         "limits": {"position": [-2.0, 2.0], "velocity": 5.0, "torque": [-10.0, 10.0]}},
        {"name": "elbow", "type": "revolute",
         "placement": {"xyz": [0.3, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0], "axis": [0.0, 0.0, 1.0]},
         "mass": 0.5, "com": [0.1, 0.0, 0.0],
         "inertia": [[0.0005, 0.0, 0.0], [0.0, 0.004, 0.0], [0.0, 0.0, 0.004]],
         "limits": {"torque": 5.0}},
    ],
    "configurations": {"zero": [0.0, 0.0], "up": [1.0, 0.5]},
    "design": {"at": "up", "lambda1": [20.0, 20.0], "lambda2": [100.0, 100.0]},
}

NASTY_NUMBERS = st.sampled_from([
    float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 1e300, 1e-320, -1.0, 0.0, -0.0,
    10**30, 10**400, -(10**400), 2**63 - 1, 7,
])
NASTY_STRINGS = st.sampled_from(["", " ", "x", "a\"b", "a\\b", "a\nb", "名前", "j-1", "1j", "inf", "__", "a*/b"])
SCALARS = st.one_of(NASTY_NUMBERS, NASTY_STRINGS, st.booleans(),
                    st.floats(allow_nan=True, allow_infinity=True), st.integers(-(10**20), 10**20))
NASTY = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                      st.dictionaries(st.sampled_from(["a", "d", "ixx", "x"]),
                                                                      inner, max_size=3)),
                     max_leaves=6)


def paths(doc, prefix=()):
    """Every (path) to a value in ``doc``."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out += paths(v, prefix + (k,))
    return out


ALL_PATHS = paths(VALID)


@st.composite
def mutated_spec(draw):
    doc = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(ALL_PATHS))
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            key = path[-1]
            parent[key]  # noqa: B018 (still there after an earlier mutation?)
        except (KeyError, IndexError, TypeError):
            continue
        op = draw(st.sampled_from(["drop", "replace", "retype", "lengthen", "shorten", "number", "number"]))
        if op == "number":  # a number where a number belongs: extreme, non-finite, negative, tiny
            if isinstance(parent[key], (int, float)) and not isinstance(parent[key], bool):
                parent[key] = draw(st.one_of(NASTY_NUMBERS, st.floats(), st.floats(-1e6, 1e6).map(
                    lambda x, v=parent[key]: v * x)))
        elif op == "drop":
            del parent[key]
        elif op == "replace":
            parent[key] = draw(NASTY)
        elif op == "retype":
            v = parent[key]
            parent[key] = ([v] if not isinstance(v, list) else {"x": v}) if draw(st.booleans()) else str(v)
        elif op == "lengthen" and isinstance(parent[key], list):
            parent[key] = parent[key] + [copy.deepcopy(parent[key][-1]) if parent[key] else 0.0]
        elif op == "shorten" and isinstance(parent[key], list):
            parent[key] = parent[key][:-1]
    return doc


@fast(40)
@given(doc=mutated_spec())
@example(doc={**VALID, "gravity": [10**400, 0.0, 0.0]})  # an integer beyond a float: OverflowError
@example(doc={**VALID, "joints": [{**VALID["joints"][0], "inertia": {"ixx": 1e300, "iyy": 1e300, "izz": 1e300}},
                                  VALID["joints"][1]]})
def test_mutated_toml_spec_works_or_one_line(capsys, doc):
    with sandbox() as tmp:
        (tmp / "arm.toml").write_text(toml_doc(doc), encoding="utf-8")
        for argv in (["info", "arm.toml", "--at", "0.3,0.2"], ["gains", "arm.toml", "--json"]):
            rc, out, err = run(capsys, argv)
            if "--json" in argv:  # errors are one JSON object on stdout, status 2
                assert rc in (0, 2) and "Traceback" not in err and err.strip() == "", (argv, err)
                payload = json.loads(out)
                assert ("error" in payload) == (rc == 2)
            else:
                check_outcome(rc, out, err, argv)
                if rc == 0:
                    assert "nan" not in out.lower(), out
        assert written(tmp) == ["arm.toml"]


# ---------------------------------------------------------------- URDF files

URDF_LINK = ('<link name="{name}"><inertial><origin xyz="{cxyz}" rpy="0 0 0"/><mass value="{mass}"/>'
             '<inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="{ixy}" ixz="0" iyz="0"/></inertial></link>')
URDF_JOINT = ('<joint name="{name}" type="{type}"><parent link="{parent}"/><child link="{child}"/>'
              '<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
              '<limit lower="-2" upper="2" effort="{effort}" velocity="3"/></joint>')

URDF_TWO = "\n".join(['<?xml version="1.0"?>', '<robot name="r">', '<link name="base"/>',
                      URDF_LINK.format(name="l1", cxyz="0.1 0 0", mass="1.0", ixx="0.01", iyy="0.01", izz="0.01",
                                       ixy="0"),
                      URDF_JOINT.format(name="j1", type="revolute", parent="base", child="l1", xyz="0 0 0.2",
                                        rpy="0 0 0", axis="0 0 1", effort="10"),
                      "</robot>"])

NUM_TEXT = st.one_of(st.sampled_from(["0", "1", "0.3", "-0.1", "nan", "inf", "-inf", "1e400", "1e300", "-1e300",
                                      "abc", "", "1,2", "0x10", "1e-320"]),
                     st.floats(allow_nan=False, allow_infinity=False, min_value=-5, max_value=5).map(repr))
VEC_TEXT = st.one_of(st.lists(NUM_TEXT, min_size=0, max_size=4).map(" ".join),
                     st.sampled_from(["0 0 1", "1 0 0", "0 0 0", "0 0 1e-13", "nan 0 1"]))


@st.composite
def urdf_doc(draw):
    n = draw(st.integers(1, 3))
    links = ["base"] + [f"l{i + 1}" for i in range(n)]
    joints = [f"j{i + 1}" for i in range(n)]
    if draw(st.booleans()):  # a duplicated or empty name
        which = draw(st.sampled_from(["link", "joint"]))
        names = links if which == "link" else joints
        i = draw(st.integers(0, len(names) - 1))
        names[i] = draw(st.sampled_from(["", " ", names[i - 1] if len(names) > 1 else "", "a&amp;b", "x y"]))
    parts = ['<?xml version="1.0"?>', '<robot name="{}">'.format(draw(st.sampled_from(["r", "", "r-2", "a b"])))]
    parts.append(f'<link name="{links[0]}"/>')

    def mutate(default, strat):
        return draw(strat) if draw(st.integers(0, 5)) == 0 else default

    for i in range(n):
        parts.append(URDF_LINK.format(
            name=links[i + 1], cxyz=mutate("0.1 0 0", VEC_TEXT), mass=mutate("1.0", NUM_TEXT),
            ixx=mutate("0.01", NUM_TEXT), iyy=mutate("0.01", NUM_TEXT), izz=mutate("0.01", NUM_TEXT),
            ixy=mutate("0", NUM_TEXT)))
        parts.append(URDF_JOINT.format(
            name=joints[i], type=mutate("revolute", st.sampled_from(
                ["revolute", "continuous", "prismatic", "fixed", "floating", "planar", "spherical", "", "REVOLUTE"])),
            parent=links[i], child=links[i + 1], xyz=mutate("0 0 0.2", VEC_TEXT), rpy=mutate("0 0 0", VEC_TEXT),
            axis=mutate("0 0 1", VEC_TEXT), effort=mutate("10", NUM_TEXT)))
    parts.append("</robot>")
    return "\n".join(parts)


@fast(40)
@given(text=urdf_doc())
@example(text=URDF_LINK)  # not XML at all (and names no robot)
# an origin of two numbers, an axis of none, a mass that is no number: were numpy's messages
@example(text=URDF_TWO.replace('xyz="0 0 0.2"', 'xyz="0 0.2"'))
@example(text=URDF_TWO.replace('<axis xyz="0 0 1"/>', '<axis xyz=""/>'))
@example(text=URDF_TWO.replace('<mass value="1.0"/>', '<mass value="abc"/>'))
def test_mutated_urdf_works_or_one_line(capsys, text):
    with sandbox() as tmp:
        (tmp / "arm.urdf").write_text(text, encoding="utf-8")
        argv = ["info", "arm.urdf", "--at", "zero"]
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        if rc == 0:
            assert "nan" not in out.lower(), out
        assert written(tmp) == ["arm.urdf"]


# ---------------------------------------------------------------- CLI option values

OPT_TEXT = st.one_of(
    st.sampled_from(["", ",", ";", " ", "0", "1", "-1", "0.5", "nan", "inf", "-inf", "1e999", "1e300", "-1e300",
                     "1,2", "1,2,3", "0.1;0.2", "a", "--", "zero", "operating_point", "1e-320", "1_0", "١"]),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=3).map(
        lambda v: ",".join(repr(x) for x in v)),
    st.text(alphabet="0123456789.,;:=-+eEinfaqd_ ", max_size=12),
)


def opt(name, values=OPT_TEXT):
    return st.one_of(st.just([]), values.map(lambda v: [f"{name}={v}"]))


@fast(40)
@given(at=opt("--at"), dq=opt("--dq"), model=opt("--model", st.sampled_from(["taylor", "gravity", "x", ""])),
       l1=opt("--lambda1"), l2=opt("--lambda2"), omega=opt("--omega"),
       cmd=st.sampled_from(["info", "linearize", "gains"]), robot=st.sampled_from(["pendulum1", "exo4"]))
@example(at=["--at=1e-320"], dq=[], model=[], l1=[], l2=[], omega=[], cmd="info", robot="pendulum1")
def test_model_commands_options(capsys, at, dq, model, l1, l2, omega, cmd, robot):
    argv = [cmd, robot, *at]
    if cmd == "info":
        argv += dq
    else:
        argv += model
    if cmd == "gains":
        argv += l1 + l2 + omega
    with sandbox() as tmp:
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        assert written(tmp) == []


REFERENCES = st.one_of(
    st.sampled_from(["setpoint", "setpoint:0.1", "setpoint:nan", "setpoint:1e300", "setpoint:1,2", "sine",
                     "sine:0.1,2", "sine:0.1,0", "sine:-1,1", "sine:inf", "sine:0.1,1e-300", "duffing", "exo4",
                     "csv:", "csv:missing.csv", "csv:/", "x", "", ":", "setpoint:", "sine:,", "duffing:1"]),
    OPT_TEXT.map(lambda v: "setpoint:" + v), OPT_TEXT.map(lambda v: "sine:" + v))


@fast(10)
@given(ref=opt("--reference", REFERENCES),
       unc=opt("--uncertainty", st.one_of(st.sampled_from(["mass=0.2", "mass=nan", "mass=-1", "payload=inf",
                                                            "payload=-0.1", "mass=0.2,payload=0.1", "mass", "=",
                                                            "x=1", "mass=1e-320"]), OPT_TEXT)),
       e0=opt("--e0"), region=opt("--region", st.one_of(
           st.sampled_from(["q=0.1", "q=nan", "q=-1", "dq=inf", "q=0.1,dq=0.5,ddq=2", "q=1:2", "q=0", "ddq=1e300",
                            "q", "x=1", "q=a"]), OPT_TEXT)))
@example(ref=[], unc=[], e0=[], region=["--region=q=nan"])  # pinned: non-finite values of each option
@example(ref=[], unc=[], e0=["--e0=nan"], region=[])
@example(ref=["--reference=sine:0.1,0"], unc=[], e0=[], region=[])
def test_analyze_options(capsys, ref, unc, e0, region):
    argv = ["analyze", "pendulum1", "--budget", "1", "--samples", "16", *ref, *unc, *e0, *region]
    with sandbox() as tmp:
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        assert written(tmp) == []


@fast(30)
@given(precision=opt("--precision", st.sampled_from(["float", "double", "half", "", "FLOAT"])),
       ctrls=opt("--controllers", st.one_of(
           st.sampled_from(["taylor_pd", "taylor_pd,computed_torque", ",", "", "u1,u1", "x", "taylor_pd,,u2",
                            " taylor_pd ", "computed_torque,nope"]), OPT_TEXT)),
       l1=opt("--lambda1"), l2=opt("--lambda2"), at=opt("--at"),
       prefix=opt("--prefix", st.one_of(st.sampled_from(["ctl", "My_Ctl2", "_x", "__x", "_X", "int", "1a", "a-b", "",
                                                         "a" * 41, "a" * 40, "ü", "a/b", "../x"]), OPT_TEXT)))
@example(precision=[], ctrls=["--controllers=,"], l1=[], l2=[], at=[], prefix=[])
def test_generate_options(capsys, precision, ctrls, l1, l2, at, prefix):
    with sandbox() as tmp:
        argv = ["generate", "pendulum1", "--out", "out", "--no-plant", *precision, *ctrls, *l1, *l2, *at, *prefix]
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        outdir = tmp / "out"
        if rc == 0:
            assert (outdir / "pendulum1" / "manifest.json").is_file()
        else:  # no half package
            assert not outdir.exists() or not any(outdir.iterdir()), written(tmp)
        assert all(p.startswith("out") for p in written(tmp)), written(tmp)


SIM_NUM = st.one_of(OPT_TEXT, st.sampled_from(["0.01", "0.02", "1e-3", "0.015", "2", "1e-300"]))


@fast(30)
@given(window=opt("--window", SIM_NUM), k=opt("--k", SIM_NUM), ts=opt("--ts", SIM_NUM),
       ref=opt("--reference", REFERENCES), q0=opt("--q0"))
@example(window=[], k=[], ts=["--ts=0.015"], ref=[], q0=[])  # not a multiple of --dt
@example(window=["--window=1e300"], k=[], ts=[], ref=[], q0=[])
@example(window=[], k=[], ts=["--ts=--"], ref=[], q0=[])  # argparse < 3.12 gave the option an empty list
@example(window=[], k=[], ts=[], ref=["--reference=sine:0.1,1e-300"], q0=[])
def test_simulate_options(capsys, window, k, ts, ref, q0):
    argv = ["simulate", "pendulum1", "--t-end", "0.05", "--dt", "1e-3", *window, *k, *ts, *ref, *q0]
    with sandbox() as tmp:
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        assert written(tmp) == []


def test_option_value_double_dash_is_one_line(capsys):
    """``--at=--``: argparse (Python < 3.12) strips the "--" and handed ``parse_at`` an empty list."""
    for argv in (["info", "pendulum1", "--at=--"], ["simulate", "pendulum1", "--window=--"]):
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        assert rc == 2 and "expected one value" in err, err


# ---------------------------------------------------------------- issue 21: the newer files and options

CSV_CELL = st.one_of(st.sampled_from(["0", "0.1", "-0.2", "nan", "inf", "-inf", "1e308", "1e7", "", "x", " 1 ", "1e-320"]),
                     st.floats(allow_nan=True, allow_infinity=True).map(repr))
CSV_HEADERS = st.sampled_from([["t", "q1"], ["t", "q1", "dq1"], ["t", "q1", "ddq1"], ["t", "q1", "dq1", "ddq1"],
                               ["t", "dq1"], ["q1", "t"], ["t", "q1", "q1"], ["t", "q1", "extra"]])


@st.composite
def csv_reference(draw):
    header = draw(CSV_HEADERS)
    rows = draw(st.lists(st.lists(CSV_CELL, min_size=len(header), max_size=len(header)), min_size=0, max_size=4))
    times = draw(st.sampled_from(["increasing", "as drawn"]))
    if times == "increasing" and "t" in header:
        k = header.index("t")
        for i, r in enumerate(rows):
            r[k] = repr(0.01 * i)
    return header, rows


@fast(40)
@given(ref=csv_reference())
@example(ref=(["t", "q1", "dq1"], [["0", "0.1", "nan"], ["1", "0.2", "0"]]))  # #21 item 3: a NaN velocity
@example(ref=(["t", "q1"], [["1000001.0", "0"]]))  # a late sample time is a time, not a joint value
def test_csv_reference_works_only_when_every_value_is_finite(capsys, ref):
    """simulate with a random CSV reference: one line and exit 2, or a run, and a run only when every
    value of every column it reads is a finite number within 1e6 (never NaN clamped into a run)."""
    header, rows = ref
    with sandbox() as tmp:
        with open(tmp / "ref.csv", "w") as fh:
            fh.write(",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows))
        argv = ["simulate", "pendulum1", "--t-end", "0.02", "--dt", "1e-3", "--reference", "csv:ref.csv", "--json"]
        rc, out, err = run(capsys, argv)
        assert "Traceback" not in err and rc in (0, 2), (argv, err)
        doc = json.loads(out)
        if rc == 2:
            assert "error" in doc and err == ""
            return
        read = [c for c in header if c in ("t", "q1", "dq1", "ddq1")]
        for r in rows:
            for c in read:
                x = float(r[header.index(c)])
                assert math.isfinite(x) and (c == "t" or abs(x) <= 1e6), (header, rows)  # t: any finite time
        assert all(math.isfinite(v) for v in doc["max_abs_e"])
        assert written(tmp) == ["ref.csv"]


@pytest.fixture(scope="module")
def small_package(tmp_path_factory):
    out = tmp_path_factory.mktemp("prop-pkg")
    assert main(["generate", "pendulum1", "--out", str(out), "--functions", "taylor_pd"]) == 0
    return out / "pendulum1"


def _manifest_paths(man):
    return [p for p in paths(man) if p[0] in ("robot", "options", "functions", "files", "generator")]


@fast(20)
@given(data=st.data())
def test_mutated_manifest_check_and_crosscheck_one_line(capsys, small_package, data):
    """A manifest with one value replaced (a string where a matrix belongs, a nested list, a huge
    number, a wrong size): check and crosscheck end in a result (0 or 1) or one line and exit 2; a
    crosscheck that passes had a manifest whose files and functions are the generated ones."""
    import shutil

    man = json.loads((small_package / "manifest.json").read_text())
    path = data.draw(st.sampled_from(_manifest_paths(man)))
    value = data.draw(st.one_of(NASTY.filter(lambda v: not (isinstance(v, float) and not math.isfinite(v))),
                                st.just([["q", 2]]), st.just("0" * 64)))
    doc = copy.deepcopy(man)
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    with sandbox() as tmp:
        pkg = tmp / "pkg"
        shutil.copytree(small_package, pkg)
        (pkg / "manifest.json").write_text(json.dumps(doc))
        for argv in (["check", pkg], ["crosscheck", pkg, "--samples", "3"]):
            rc, out, err = run(capsys, argv)
            assert "Traceback" not in err and rc in (0, 1, 2), (path, value, err)
            if rc == 2:
                assert len(err.strip().splitlines()) == 1, (path, value, err)
            if argv[0] == "crosscheck" and rc == 0:  # only what does not change the checked package passes
                assert doc["files"] == man["files"] and doc["functions"].keys() == man["functions"].keys()
                for f in doc["functions"]:
                    assert doc["functions"][f]["inputs"] == man["functions"][f]["inputs"], (path, value)


SWEEP_OPT = st.one_of(OPT_TEXT, st.sampled_from(["1", "2", "0", "-3", "1048577", "99999999999", "3"]))


@fast(12)
@given(samples=opt("--samples", SWEEP_OPT), workers=opt("--workers", SWEEP_OPT), seed=opt("--seed", SWEEP_OPT),
       unc=opt("--uncertainty", st.sampled_from(["mass=0.2", "mass=0.1,mass=0.2", "viscous=0.1,payload=1",
                                                  "viscous=nan", "payload=0.1,payload=0.1", "mass=", ",,"])),
       ref=opt("--reference", REFERENCES))
@example(samples=[], workers=[], seed=[], unc=["--uncertainty=mass=0.1,mass=0.3"], ref=[])
def test_sweep_options_work_or_one_line_and_nothing_written(capsys, samples, workers, seed, unc, ref):
    argv = ["sweep", "pendulum1", "--controllers", "taylor_pd", "--t-end", "0.01", "--dt", "1e-3", "--no-certificate",
            "--out", "out", *samples, *workers, *seed, *unc, *ref]
    if not samples:
        argv += ["--samples", "2"]
    with sandbox() as tmp:
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        if rc == 0:
            assert {"runs.csv", "sweep.json", "summary.json", "errors.png"} <= {p.name for p in (tmp / "out").iterdir()}
        else:
            assert not (tmp / "out").exists(), written(tmp)


@fast(15)
@given(doc=NASTY, deep=st.integers(0, 3))
def test_any_sweep_json_is_this_sweep_or_refused(capsys, doc, deep):
    """Whatever DIR/sweep.json holds (any JSON, nested deep, not JSON at all), a sweep into DIR is
    refused in one line or runs; it never resumes another campaign's rows."""
    with sandbox() as tmp:
        (tmp / "out").mkdir()
        text = json.dumps(doc)
        text = {0: text, 1: "[" * 10000 + "]" * 10000, 2: text[: len(text) // 2], 3: "\udcff"}[deep]
        (tmp / "out" / "sweep.json").write_bytes(text.encode("utf-8", "surrogateescape"))
        (tmp / "out" / "runs.csv").write_text("sample,controller\n0,taylor_pd\n")
        argv = ["sweep", "pendulum1", "--controllers", "taylor_pd", "--samples", "1", "--t-end", "0.01", "--dt", "1e-3",
                "--no-certificate", "--workers", "1", "--out", "out"]
        rc, out, err = run(capsys, argv)
        check_outcome(rc, out, err, argv)
        assert rc == 2 and "different sweep" in err, err
