"""Every error a user can cause: one line on stderr, exit status 2, nothing written (issue 15)."""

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
    (["exo4", "--precision", "float", "--lambda1", "10", "--lambda2", "1e300"], "does not fit a C float"),
    (["ARM:-1e308", "--precision", "float", "--lambda1", "10", "--lambda2", "100"], "check the spec"),
    (["ARM:-1e308", "--lambda1", "10", "--lambda2", "100"], "overflowed the C double"),
])
def test_constant_that_does_not_fit_is_refused(cli, tmp_path, args, needle):
    if args[0].startswith("ARM:"):
        args = [str(arm(tmp_path, gravity=args[0][4:]))] + args[1:]
    rc, _, err = cli("generate", *args, "--out", tmp_path / "out")
    one_line(rc, err, needle)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
