"""The Cortex-M targets (#24 item 2): each built with its own start-up and linker script, run on its
emulated qemu board and cross-checked against the Python reference like the M4F; soft float where
the core has no FPU, hardware double only on the M7.  One robot per target by default."""

import json
import subprocess
import sys

import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.build import nm_undefined, run
from rfl_codegen.codegen.emit import GenOptions, generate
from rfl_codegen.codegen.targets import TARGETS
from rfl_codegen.control.design import make_design
from rfl_codegen.control.registry import CONTROLLERS

from .conftest import need_tool

# (target, robot, precision): the acceptance's M0 and M7 on the PUMA 560 and exo4, the M33, and the
# M7's hardware double
CASES = [("cortex-m0", "exo4", "float"), ("cortex-m7", "puma560", "float"), ("cortex-m33", "pendulum1", "float"),
         ("cortex-m7", "exo4", "double")]


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    root = tmp_path_factory.mktemp("targets")
    out = {}
    for _, robot, prec in CASES:
        if (robot, prec) not in out:
            out[(robot, prec)] = generate(make_design(load_robot(robot)), root / prec, GenOptions(precision=prec))[1]
    return out


@pytest.mark.parametrize("tname,robot,prec", CASES, ids=[f"{t}-{r}-{p}" for t, r, p in CASES])
def test_crosscheck_on_the_emulated_board(packages, tmp_path, tname, robot, prec):
    need_tool("arm-none-eabi-gcc", "qemu-system-arm")
    from rfl_codegen.codegen.firmware import crosscheck_firmware

    rows = crosscheck_firmware(packages[(robot, prec)], load_robot(robot), tmp_path, samples=30, target_name=tname)
    assert {r.function for r in rows} == set(CONTROLLERS)
    assert all(r.ok for r in rows), rows


def _undefined(pkg, tmp_path, tname):
    """Undefined symbols of the package's CasADi object built for ``tname``."""
    src = next(pkg.glob("*_casadi.c"))
    obj = tmp_path / f"{tname}.o"
    run(["arm-none-eabi-gcc", *TARGETS[tname].flags, "-O2", "-std=c99", "-I", str(pkg), "-c", str(src), "-o", str(obj)])
    return nm_undefined(obj, "arm-none-eabi-nm")


def test_float_arithmetic_where_the_core_has_it(packages, tmp_path):
    """The M0 has no FPU: its float build calls the software routines (__aeabi_fmul, ...); the M4F, M7 and
    M33 multiply in hardware.  Double on the M4F is software, on the M7 hardware."""
    need_tool("arm-none-eabi-gcc", "arm-none-eabi-nm")
    f, d = packages[("exo4", "float")], packages[("exo4", "double")]
    assert {"__aeabi_fmul", "__aeabi_fadd"} <= _undefined(f, tmp_path, "cortex-m0")
    for t in ("cortex-m4", "cortex-m7", "cortex-m33"):
        assert not {s for s in _undefined(f, tmp_path, t) if s.startswith("__aeabi_f")}, t
    assert "__aeabi_dmul" in _undefined(d, tmp_path, "cortex-m4")
    assert not {s for s in _undefined(d, tmp_path, "cortex-m7") if s.startswith("__aeabi_d")}
    assert [t.name for t in TARGETS.values() if t.hardware("double")] == ["cortex-m7"]


def test_cli_crosscheck_target(packages, tmp_path):
    need_tool("arm-none-eabi-gcc", "qemu-system-arm")
    cli = [sys.executable, "-m", "rfl_codegen"]
    r = subprocess.run([*cli, "crosscheck", str(packages[("pendulum1", "float")]), "--target", "cortex-m0",
                        "--samples", "10", "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["ok"] and doc["target"] == "cortex-m0"
    assert {x["target"] for x in doc["results"]} == {"cortex-m0"}
    r = subprocess.run([*cli, "crosscheck", str(tmp_path), "--target", "cortex-m9"], capture_output=True, text=True)
    assert r.returncode == 2 and "cortex-m9" in r.stderr and "Traceback" not in r.stderr


def test_footprint_per_target_in_the_manifest_and_on_the_terminal(tmp_path):
    """generate --footprint measures every target; the terminal table prints the manifest's figures."""
    need_tool("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm")
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", "generate", "pendulum1", "--out", str(tmp_path),
                        "--precision", "float", "--footprint"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    fp = json.loads((tmp_path / "pendulum1" / "manifest.json").read_text())["footprint"]
    assert set(fp["targets"]) == set(TARGETS)
    assert fp["targets"]["cortex-m4"]["functions"] == {k: {"code_bytes": f["code_bytes"], "stack_bytes": f["stack_bytes"]}
                                                       for k, f in fp["functions"].items()}
    head = next(ln for ln in r.stdout.splitlines() if "cortex-m0" in ln)
    columns = [c.strip() for c in head.strip().strip("|").split("|")]
    assert columns[1:] == list(TARGETS)
    for t, d in fp["targets"].items():
        assert d["ram_bytes"] >= fp["static_work_bytes"] and d["flash_bytes"] > 0, t
        for name, f in d["functions"].items():
            assert f["code_bytes"] > 0 and f["stack_bytes"] > 0, (t, name)
            row = next(ln for ln in r.stdout.splitlines() if ln.startswith(f"| {name} code / stack"))
            cells = [c.strip() for c in row.strip("|").split("|")]
            assert cells[columns.index(t)] == f"{f['code_bytes']} / {f['stack_bytes']}"
    # Thumb-1 without an FPU: more code for the same law than the M4F's Thumb-2 with vmul/vadd
    tpd = {t: d["functions"]["taylor_pd"]["code_bytes"] for t, d in fp["targets"].items()}
    assert tpd["cortex-m0"] > tpd["cortex-m4"]
