"""Every error a user can cause: one line on stderr, exit status 2, nothing written (issue 15)."""

import hashlib
import json

import pytest

from rfl_codegen.cli import main

ARM = """\
schema = 1
name = "arm"
gravity = [GRAVITY, 0.0, 0.0]
[[joints]]
name = "JOINT"
type = "revolute"
dh = { a = 0.3 }
mass = MASS
com = [-0.15, 0.0, 0.0]
inertia = { ixx = 0.001, iyy = 0.01, izz = 0.01 }
limits = { torque = [-5.0, 5.0] }
"""


@pytest.fixture
def cli(capsys):
    def go(*args):
        capsys.readouterr()
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:
            rc = exc.code
        return rc, *capsys.readouterr()

    return go


def one_line(rc, err, needle):
    assert rc == 2, err
    assert needle in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def arm(tmp_path, gravity="-9.81", mass="1.0", joint="j1"):
    p = tmp_path / "arm.toml"
    p.write_text(ARM.replace("GRAVITY", gravity).replace("MASS", mass).replace("JOINT", joint))
    return p


@pytest.mark.parametrize("args,needle", [
    (["exo4", "--precision", "float", "--lambda1", "10", "--lambda2", "1e300"], "--lambda2: 1e+300 is beyond any"),
    (["exo4", "--omega", "1e6"], "--omega: 1e+06 is beyond any manipulator's bandwidth (at most 10000)"),
    (["ARM:-1e308", "--precision", "float", "--lambda1", "10", "--lambda2", "100"], "check the spec"),
    (["ARM:-1e308", "--lambda1", "10", "--lambda2", "100"], "overflowed the C double"),
])
def test_constant_that_does_not_fit_is_refused(cli, tmp_path, args, needle):
    if args[0].startswith("ARM:"):
        args = [str(arm(tmp_path, gravity=args[0][4:]))] + args[1:]
    rc, _, err = cli("generate", *args, "--out", tmp_path / "out")
    one_line(rc, err, needle)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("args,needle", [
    (["--window", "-1"], "--window: must be a finite number > 0"),
    (["--window", "0"], "--window"),
    (["--window", "nan"], "--window"),
    (["--q0", "nan"], "--q0: values must be finite"),
    (["--reference", "setpoint:nan"], "--reference: values must be finite"),
    (["--k", "nan"], "--k"),
    (["--k", "-1"], "--k"),
    (["--ts", "0"], "--ts"),
    (["--plot", "/proc/x.png"], "/proc/x.png"),
    (["--plot", "PLOT.xyz"], "must end in one of .png"),
    (["--plot", "DIR"], "--plot"),
])
def test_simulate_option_errors(cli, tmp_path, args, needle):
    args = [a.replace("PLOT", str(tmp_path / "p")).replace("DIR", str(tmp_path)) for a in args]
    rc, _, err = cli("simulate", "pendulum1", "--t-end", "0.01", *args)
    one_line(rc, err, needle)
    assert not list(tmp_path.glob("p*"))


def test_reproduce_out_errors(cli, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    rc, _, err = cli("reproduce", "--out", f)
    one_line(rc, err, "exists and is not a folder")


def test_simulate_plot_is_written_atomically(cli, tmp_path):
    rc, out, err = cli("simulate", "pendulum1", "--t-end", "0.05", "--plot", tmp_path / "p.png")
    assert rc == 0, err
    assert [p.name for p in tmp_path.iterdir()] == ["p.png"] and (tmp_path / "p.png").stat().st_size > 0


@pytest.mark.parametrize("mutate,needle", [
    (lambda a: a.replace('name = "j1"', 'name = ""'), "must not be empty"),
    (lambda a: a.replace("mass = 1.0", "mass = 1e300"), "beyond any manipulator"),
])
def test_spec_errors(cli, tmp_path, mutate, needle):
    p = tmp_path / "arm.toml"
    p.write_text(mutate(ARM.replace("GRAVITY", "-9.81").replace("MASS", "1.0").replace("JOINT", "j1")))
    rc, _, err = cli("info", p)
    one_line(rc, err, needle)


URDF = """<robot name="r">
  <link name="base"/>
  <link name="LINK"><inertial><mass value="MASS"/><origin xyz="0 0 0.1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="LINK"/>
    <origin xyz="XYZ"/><axis xyz="0 0 1"/><limit effort="10" velocity="1" lower="-1" upper="1"/></joint>
  EXTRA
</robot>
"""


@pytest.mark.parametrize("subs,needle", [
    ({"XYZ": "nan 0 0"}, "must be finite"),
    ({"EXTRA": '<link name="LINK"/>'}, "two links have this name"),
    ({"MASS": "1e300"}, "beyond any manipulator"),
])
def test_urdf_errors(cli, tmp_path, subs, needle):
    text = URDF
    for k, v in {"XYZ": "0 0 0", "EXTRA": "", "MASS": "1.0", **subs}.items():
        text = text.replace(k, v)
    text = text.replace("LINK", "l1")
    p = tmp_path / "r.urdf"
    p.write_text(text)
    rc, _, err = cli("info", p)
    one_line(rc, err, needle)


def test_empty_controller_list_and_compiler_failure(cli, tmp_path):
    rc, _, err = cli("generate", "pendulum1", "--out", tmp_path / "o", "--controllers", ",")
    one_line(rc, err, "--controllers: no controller named")
    assert not (tmp_path / "o").exists()
    rc, _, err = cli("generate", "pendulum1", "--out", tmp_path / "o", "--controllers", "taylor_pd", "--no-plant")
    assert rc == 0, err
    src = tmp_path / "o" / "pendulum1" / "rfl_pendulum1.c"
    src.write_text(src.read_text() + "\nthis is not C;\n")
    rc, _, err = cli("crosscheck", tmp_path / "o" / "pendulum1", "--samples", "2")
    one_line(rc, err, "rfl_pendulum1.c is not the file the manifest records")  # verified before it is built
    mf = tmp_path / "o" / "pendulum1" / "manifest.json"
    man = json.loads(mf.read_text())
    man["files"]["rfl_pendulum1.c"] = hashlib.sha256(src.read_bytes()).hexdigest()
    mf.write_text(json.dumps(man))
    rc, _, err = cli("crosscheck", tmp_path / "o" / "pendulum1", "--samples", "2")
    one_line(rc, err, "gcc failed")
    rc, _, err = cli("crosscheck", tmp_path / "o" / "pendulum1", "--seed", "-1")
    one_line(rc, err, "--seed")
    rc, _, err = cli("crosscheck", tmp_path / "o" / "pendulum1", "--spec", "exo4")
    one_line(rc, err, "joints")
