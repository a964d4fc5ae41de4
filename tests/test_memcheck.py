"""The generated C under valgrind's memcheck: no invalid read or write, no use of uninitialised values, no leak.

The cross-checks compare the C's outputs with Python; an out-of-bounds read of a work array can still give the
right numbers on one compiler.  memcheck sees it.  CI installs valgrind (.ci/run) for this test.
"""

from __future__ import annotations

import subprocess

import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.bench import build_host_bench
from rfl_codegen.codegen.emit import generate
from rfl_codegen.codegen.options import GenOptions
from rfl_codegen.control.design import make_design

from .conftest import need_tool

CTRL = ("taylor_pd", "computed_torque")


@pytest.mark.parametrize("robot,precision", [("exo4", "float")])
def test_generated_controllers_are_clean_under_memcheck(tmp_path, robot, precision):
    need_tool("gcc", "valgrind")
    r = load_robot(robot)
    _, path = generate(make_design(r), tmp_path / "gen", GenOptions(precision=precision, controllers=CTRL, plant=False))
    exe = build_host_bench(path, r, tmp_path / "host", list(CTRL), repeats=3)
    for fn in CTRL:
        p = subprocess.run(["valgrind", "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
                            "--errors-for-leak-kinds=definite,indirect", "--track-origins=yes", "-q",
                            str(exe), "count", fn, "20"], capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, f"memcheck: {robot} {fn} exit {p.returncode}\n{p.stderr[-3000:]}"
        assert "ERROR SUMMARY" not in p.stderr or "ERROR SUMMARY: 0 errors" in p.stderr, p.stderr[-3000:]
