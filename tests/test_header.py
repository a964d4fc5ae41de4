"""The API header's constants (joint names, limits, default gains), ``generate --prefix``, and what
docs/c-api.md says about arguments: order with run-time parameters, aliasing (issue 11, item 11)."""

import json
import re
import subprocess

import numpy as np
import pytest

from rfl_codegen.cli import main
from rfl_codegen.codegen.build import load_manifest, run
from rfl_codegen.codegen.cformat import c_string
from rfl_codegen.control.registry import CONTROLLERS

from .conftest import need_tool

ODD = "ODD"  # a spec whose joint names need every escape and whose limits are partial
ODD_TOML = r'''
schema = 1
name = "odd arm"
gravity = [0.0, -9.81, 0.0]
[[joints]]
name = "sh\"oul\\der */ ??= ü"
type = "revolute"
dh = { a = 0.3 }
mass = 1.0
com = [-0.15, 0.0, 0.0]
inertia = { ixx = 0.001, iyy = 0.01, izz = 0.01 }
limits = { position = [-1.5, 2.5], torque = [-5.0, 7.5], velocity = 3.0 }
[[joints]]
name = "elbow"
type = "revolute"
dh = { a = 0.2 }
mass = 0.5
com = [-0.1, 0.0, 0.0]
inertia = { ixx = 0.0005, iyy = 0.004, izz = 0.004 }
limits = { position = [-2.0, 2.0], torque = 3.0 }
[design]
lambda1 = [20.0, 30.0]
lambda2 = [100.0, 225.0]
'''


def cli(capsys, *args):
    capsys.readouterr()
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = exc.code
    return (rc, *capsys.readouterr())


def test_c_string_escapes_everything():
    assert c_string('a"b\\c') == r'"a\"b\\c"'
    assert c_string("??=") == r'"\?\?="'  # no trigraph
    assert c_string("x*/y") == r'"x\052/y"'  # no comment terminator anywhere in the file
    assert c_string("ü\n") == r'"\303\274\012"'
    assert c_string("\x001") == r'"\0001"'  # three octal digits: the 1 stays a 1


@pytest.mark.parametrize("prec", ["double", "float"])
def test_header_constants_compile_and_equal_the_design(capsys, tmp_path, prec):
    need_tool("gcc")
    spec = tmp_path / "odd.toml"
    spec.write_text(ODD_TOML, encoding="utf-8")
    rc, out, err = cli(capsys, "generate", spec, "--out", tmp_path / "gen", "--precision", prec, "--prefix", "odd")
    assert rc == 0, err
    pkg = tmp_path / "gen" / "odd_arm"
    header = (pkg / "odd.h").read_text()
    assert header.isascii() and header.count("/*") == header.count("*/")
    assert "#define ODD_DQ_MIN" not in header and "no ODD_DQ_MIN/_MAX" in header  # elbow has no velocity limit
    man = load_manifest(pkg)
    ctrls = [c for c in man["options"]["functions"] if c in CONTROLLERS]
    prints = ['for (i = 0; i < ODD_N; ++i) printf("%s\\n", names[i]);']
    arrays = {"Q_MIN": "ODD_N", "Q_MAX": "ODD_N", "TAU_MIN": "ODD_N", "TAU_MAX": "ODD_N"}
    for c in ctrls:
        for m in (("LAMBDA1", "LAMBDA2") if c == "computed_torque" else ("KP", "KD")):
            arrays[f"{c.upper()}_{m}"] = "ODD_N * ODD_N"
    decls = ["static const char *const names[ODD_N] = ODD_JOINT_NAMES;"]
    for k, size in arrays.items():
        decls.append(f"static const odd_real v_{k}[{size}] = ODD_{k};")
        prints.append(f'printf("{k}"); for (i = 0; i < (int)({size}); ++i) printf(" %.17g", (double)v_{k}[i]); '
                      'printf("\\n");')
    (tmp_path / "main.c").write_text('#include <stdio.h>\n#include "odd.h"\n' + "\n".join(decls)
                                     + "\nint main(void) {\n  int i;\n  " + "\n  ".join(prints) + "\n  return 0;\n}\n")
    exe = tmp_path / "consts"
    run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-I", str(pkg), str(tmp_path / "main.c"),
         "-o", str(exe)])
    lines = subprocess.run([str(exe)], capture_output=True, check=True).stdout.decode("utf-8").splitlines()
    assert lines[:2] == ['sh"oul\\der */ ??= ü', "elbow"]
    got = {ln.split()[0]: np.array([float(x) for x in ln.split()[1:]]) for ln in lines[2:]}
    want = {"Q_MIN": [-1.5, -2.0], "Q_MAX": [2.5, 2.0], "TAU_MIN": [-5.0, -3.0], "TAU_MAX": [7.5, 3.0]}
    for c in ctrls:
        if c == "computed_torque":
            want[f"{c.upper()}_LAMBDA1"] = np.ravel(man["lambda1"])
            want[f"{c.upper()}_LAMBDA2"] = np.ravel(man["lambda2"])
        else:
            want[f"{c.upper()}_KP"] = np.ravel(man["gains"][c]["Kp"])
            want[f"{c.upper()}_KD"] = np.ravel(man["gains"][c]["Kd"])
    assert set(got) == set(want)
    for k, v in want.items():
        v = np.asarray(v, dtype=float)
        if prec == "float":
            v = v.astype(np.float32).astype(float)
        np.testing.assert_array_equal(got[k], v, err_msg=k)


def test_prefix_package_crosschecks_checks_and_keeps_to_its_prefix(capsys, tmp_path):
    need_tool("gcc", "nm")
    rc, out, err = cli(capsys, "generate", "exo4", "--out", tmp_path, "--prefix", "Exo_ctl", "--runtime-params")
    assert rc == 0, err
    pkg = tmp_path / "exo4"
    assert sorted(p.name for p in pkg.iterdir()) == sorted(
        ["CMakeLists.txt", "Exo_ctl.c", "Exo_ctl.h", "Exo_ctl.mk", "Exo_ctl_casadi.c", "Exo_ctl_casadi.h",
         "manifest.json"])
    man = json.loads((pkg / "manifest.json").read_text())
    assert man["robot"]["prefix"] == "Exo_ctl" and man["options"]["prefix"] == "Exo_ctl"
    for src in sorted(pkg.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        run(["gcc", "-O2", "-c", str(src), "-I", str(pkg), "-o", str(obj)])
        syms = [ln.split()[-1] for ln in run(["nm", "-g", "--defined-only", str(obj)]).stdout.splitlines() if ln]
        assert syms and all(s.startswith("Exo_ctl_") for s in syms), syms
    for h in sorted(pkg.glob("*.h")):
        text = h.read_text()
        assert "rfl_exo4" not in text and "RFL_EXO4" not in text, h.name
        assert all(m.startswith("EXO_CTL_") for m in re.findall(r"^#define (\w+)", text, re.M)), h.name
    rc, out, err = cli(capsys, "crosscheck", pkg, "--samples", "200")
    assert rc == 0, out + err
    rc, out, err = cli(capsys, "check", pkg)
    assert rc == 0 and "up to date" in out, out + err
    (pkg / "Exo_ctl.h").write_text((pkg / "Exo_ctl.h").read_text().replace("EXO_CTL_Q_MAX", "EXO_CTL_QMAX"))
    rc, out, err = cli(capsys, "check", pkg)
    assert rc == 1 and "Exo_ctl.h" in out, out + err


@pytest.mark.parametrize("prefix,needle", [
    ("1abc", "C identifier"), ("a-b", "C identifier"), ("", "C identifier"), ("ä", "C identifier"),
    ("a b", "C identifier"), ("int", "C keyword"), ("__x", "reserved"), ("_X", "reserved"),
    ("a" * 41, "at most 40"), ("x;y", "C identifier"), ("x\n", "C identifier"),
])
def test_bad_prefix_is_one_line(capsys, tmp_path, prefix, needle):
    rc, out, err = cli(capsys, "generate", "pendulum1", "--out", tmp_path / "o", f"--prefix={prefix}")
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


ALIAS_C = r'''
#include <stdio.h>
#include <string.h>
#include "rfl_exo4.h"
int main(void) {
  rfl_exo4_real q[4] = {0.1, 1.2, -0.3, 0.4}, dq[4] = {0.5, -0.2, 0.1, 0.3}, ddq[4] = {1, -2, 0.5, 3};
  rfl_exo4_real q2[4], dq2[4], t1[4], t2[4], p[RFL_EXO4_TAYLOR_PD_NP];
  int bad = 0;
  memcpy(q2, q, sizeof q); memcpy(dq2, dq, sizeof dq);
  memcpy(p, rfl_exo4_taylor_pd_default_params.v, sizeof p);
  /* inputs may alias each other: q_d = q (zero error), and the same buffer for dq, dq_d, ddq_d */
  bad |= rfl_exo4_taylor_pd(q, dq, q, dq, dq, &rfl_exo4_taylor_pd_default_params, t1) < 0;
  bad |= rfl_exo4_taylor_pd(q, dq, q2, dq2, dq, &rfl_exo4_taylor_pd_default_params, t2) < 0;
  bad |= memcmp(t1, t2, sizeof t1) != 0;
  bad |= rfl_exo4_computed_torque(q, q, q, q, q, &rfl_exo4_computed_torque_default_params, t1) < 0;
  bad |= rfl_exo4_computed_torque(q, q2, q2, q2, q2, &rfl_exo4_computed_torque_default_params, t2) < 0;
  bad |= memcmp(t1, t2, sizeof t1) != 0;
  bad |= rfl_exo4_inverse_dynamics(q, ddq, ddq, t1) < 0;
  bad |= memcmp(q, q2, sizeof q) != 0 || memcmp(dq, dq2, sizeof dq) != 0;  /* inputs untouched */
  (void)p;
  printf("%s\n", bad ? "FAIL" : "ok");
  return bad;
}
'''


def test_inputs_may_alias_each_other(capsys, tmp_path):
    """docs/c-api.md: inputs are const and only read, so they may share buffers; p comes after the inputs."""
    need_tool("gcc")
    rc, out, err = cli(capsys, "generate", "exo4", "--out", tmp_path, "--runtime-params",
                       "--functions", "taylor_pd,computed_torque,inverse_dynamics")
    assert rc == 0, err
    pkg = tmp_path / "exo4"
    (tmp_path / "alias.c").write_text(ALIAS_C)
    exe = tmp_path / "alias"
    run(["gcc", "-std=c99", "-O2", "-Wall", "-Werror", "-I", str(pkg), str(tmp_path / "alias.c"),
         str(pkg / "rfl_exo4.c"), str(pkg / "rfl_exo4_casadi.c"), "-o", str(exe), "-lm"])
    r = subprocess.run([str(exe)], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stdout + r.stderr


def test_outputs_are_written_before_every_input_is_read():
    """Why docs/c-api.md says an output must not alias an input: CasADi's algorithm stores tau[0]
    before it has read the last input (here in the committed exo4 package)."""
    from pathlib import Path

    code = (Path(__file__).resolve().parents[1] / "generated" / "double" / "exo4" / "rfl_exo4_casadi.c").read_text()
    body = code[code.index("static int casadi_f0("):]
    body = body[: body.index("\n}\n")]
    assert body.index("res[0][0]=") < max(m.start() for m in re.finditer(r"arg\[\d\]\[\d+\]", body))
