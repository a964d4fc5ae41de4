"""Every validation error of the spec format names the file, the field and the reason."""

import subprocess
import sys

import pytest

from rfl_codegen import SpecError, load_spec

GOOD = """\
schema = 1
name = "arm"
gravity = [0.0, 0.0, -9.81]

[[joints]]
name = "j1"
type = "revolute"
dh = { d = 0.1, a = 0.2, alpha = 0.0 }
mass = 1.0
com = [-0.1, 0.0, 0.0]
inertia = { ixx = 0.01, iyy = 0.02, izz = 0.02 }
friction = { viscous = 0.1 }
limits = { position = [-1.0, 1.0], velocity = 2.0, torque = 5.0 }

[configurations]
home = [0.0]
"""


def write(tmp_path, text, name="arm.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def err(tmp_path, text) -> SpecError:
    p = write(tmp_path, text)
    with pytest.raises(SpecError) as info:
        load_spec(p)
    e = info.value
    assert str(p) in str(e)
    return e


def test_good_spec_loads(tmp_path):
    s = load_spec(write(tmp_path, GOOD))
    assert s.name == "arm" and s.n == 1
    assert s.joints[0].limits.torque == (-5.0, 5.0)
    assert s.configurations["home"] == (0.0,)
    assert len(s.sha256) == 64


@pytest.mark.parametrize(
    "old,new,field,reason",
    [
        ('name = "arm"', 'name = "arm"\ncolour = "red"', "colour", "unknown key"),
        ("mass = 1.0", "mass = 1.0\nmas = 2.0", "joints[0].mas", "unknown key"),
        ("d = 0.1,", "d = 0.1, q = 1.0,", "joints[0].dh.q", "unknown key"),
        ("mass = 1.0\n", "", "joints[0].mass", "missing required field"),
        ('gravity = [0.0, 0.0, -9.81]\n', "", "gravity", "missing required field"),
        ("mass = 1.0", 'mass = "heavy"', "joints[0].mass", "must be a number, got string"),
        ("gravity = [0.0, 0.0, -9.81]", "gravity = [0.0, -9.81]", "gravity", "must have 3 elements, got 2"),
        ("com = [-0.1, 0.0, 0.0]", "com = [-0.1, 0.0]", "joints[0].com", "must have 3 elements"),
        ("home = [0.0]", "home = [0.0, 1.0]", "configurations.home", "must have 1 elements, got 2"),
        ("mass = 1.0", "mass = -1.0", "joints[0].mass", "must be > 0"),
        ("mass = 1.0", "mass = 0.0", "joints[0].mass", "must be > 0"),
        ("mass = 1.0", "mass = nan", "joints[0].mass", "must be finite"),
        ("com = [-0.1, 0.0, 0.0]", "com = [-0.1, inf, 0.0]", "joints[0].com[1]", "must be finite"),
        ('type = "revolute"', 'type = "spherical"', "joints[0].type", "unknown joint type 'spherical'"),
        ("position = [-1.0, 1.0]", "position = [1.0, -1.0]", "joints[0].limits.position",
         "lower bound 1 exceeds upper bound -1"),
        ("velocity = 2.0", "velocity = [3.0, 2.0]", "joints[0].limits.velocity", "lower bound 3 exceeds"),
        ("ixx = 0.01, iyy = 0.02, izz = 0.02", "ixx = 0.01, iyy = 0.02, izz = 0.05", "joints[0].inertia",
         "triangle inequality"),
        ("ixx = 0.01, iyy = 0.02, izz = 0.02", "ixx = -0.01, iyy = 0.02, izz = 0.02", "joints[0].inertia",
         "not positive semidefinite"),
        ("ixx = 0.01, iyy = 0.02, izz = 0.02", "ixx = 0.01, iyy = 0.02, izz = 0.02, ixy = 0.5",
         "joints[0].inertia", "not positive semidefinite"),
        ("inertia = { ixx = 0.01, iyy = 0.02, izz = 0.02 }",
         "inertia = [[0.01, 0.001, 0.0], [0.0, 0.02, 0.0], [0.0, 0.0, 0.02]]", "joints[0].inertia",
         "not symmetric"),
        ("schema = 1", "schema = 7", "schema", "unsupported schema version 7"),
        ('dh = { d = 0.1, a = 0.2, alpha = 0.0 }', "", "joints[0]", "needs exactly one of dh, mdh, placement"),
        ('dh = { d = 0.1, a = 0.2, alpha = 0.0 }',
         'dh = { d = 0.1 }\nmdh = { a = 0.1 }', "joints[0]", "got dh and mdh"),
        ("friction = { viscous = 0.1 }", "friction = { viscous = -0.1 }", "joints[0].friction.viscous",
         "must be >= 0"),
    ],
)
def test_validation_errors(tmp_path, old, new, field, reason):
    assert old in GOOD
    e = err(tmp_path, GOOD.replace(old, new, 1))
    assert e.field == field, str(e)
    assert reason in e.reason, str(e)


def test_zero_joints(tmp_path):
    text = 'schema = 1\nname = "x"\ngravity = [0.0, 0.0, -9.81]\njoints = []\n'
    e = err(tmp_path, text)
    assert e.field == "joints" and "at least one joint" in e.reason


def test_placement_axis_zero(tmp_path):
    text = GOOD.replace("dh = { d = 0.1, a = 0.2, alpha = 0.0 }", "placement = { axis = [0.0, 0.0, 0.0] }")
    e = err(tmp_path, text)
    assert e.field == "joints[0].placement.axis"


def test_malformed_toml_names_line(tmp_path):
    text = GOOD.replace("mass = 1.0", "mass = = 1.0")
    e = err(tmp_path, text)
    assert "malformed TOML" in e.reason
    assert "line 9" in e.reason  # "mass" is on line 9 of GOOD


def test_missing_file_and_unknown_name(tmp_path):
    with pytest.raises(SpecError, match="file not found"):
        load_spec(tmp_path / "nope.toml")
    with pytest.raises(SpecError, match="no such bundled robot"):
        load_spec("nosuchrobot")


def test_duplicate_joint_names(tmp_path):
    block = GOOD[GOOD.index("[[joints]]") : GOOD.index("[configurations]")]
    text = GOOD.replace("[configurations]", block + "[configurations]").replace("home = [0.0]", "home = [0.0, 0.0]")
    e = err(tmp_path, text)
    assert e.field == "joints[1].name" and "duplicate" in e.reason


def test_cli_spec_error_is_one_line_exit_2(tmp_path):
    p = write(tmp_path, GOOD.replace("mass = 1.0", "mass = -1.0"))
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", "info", str(p)], capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "joints[0].mass" in lines[0] and str(p) in lines[0]
    assert "Traceback" not in r.stderr


def test_cli_malformed_toml_exit_2(tmp_path):
    p = write(tmp_path, "schema = \n")
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", "info", str(p)], capture_output=True, text=True)
    assert r.returncode == 2 and "line 1" in r.stderr and "Traceback" not in r.stderr


def test_worked_example_in_docs_loads(tmp_path):
    """docs/spec.md's worked example is a valid spec (the docs stay true to the code)."""
    import re
    from pathlib import Path

    from rfl_codegen import load_robot

    doc = (Path(__file__).resolve().parents[1] / "docs" / "spec.md").read_text()
    block = re.search(r"```toml\n(.*?)```", doc, re.S).group(1)
    p = tmp_path / "planar2.toml"
    p.write_text(block)
    r = load_robot(str(p))
    assert r.n == 2 and r.spec.design.at == "operating_point"
    assert r.spec.joints[0].limits.torque == (-40.0, 40.0)
