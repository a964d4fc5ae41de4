"""Generated C: strict compilation, single precision for real, symbols, safety, cross-check, determinism."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rfl_codegen import GenerationError, load_robot
from rfl_codegen.codegen.build import (
    CORTEX_M4_FLAGS,
    STRICT_FLAGS,
    CLibrary,
    compile_shared,
    double_math_symbols,
    load_manifest,
    run,
)
from rfl_codegen.codegen.check import check_package
from rfl_codegen.codegen.crosscheck import FLOAT_RTOL, crosscheck_library, reference_functions, sample_states
from rfl_codegen.codegen.emit import GenOptions, c_identifier, generate, render_package
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import ParamLayout
from rfl_codegen.control.registry import CONTROLLERS
from rfl_codegen.model.lagrange import LagrangeModel
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.spec import spec_from_dict

from .conftest import need_tool

ROBOTS = ("pendulum1", "exo4")
PRECS = ("double", "float")


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen")
    out = {}
    for prec in PRECS:
        for name in ROBOTS:
            # every function: these tests cross-check, sanitise and run the plant functions too
            _, path = generate(make_design(load_robot(name)), root / prec, GenOptions(precision=prec, functions=("all",)))
            out[(name, prec)] = path
    return out


@pytest.fixture(scope="module")
def libs(packages, tmp_path_factory):
    need_tool("gcc")
    b = tmp_path_factory.mktemp("build")
    return {k: CLibrary(compile_shared(p, b / f"{k[0]}_{k[1]}"), load_manifest(p)) for k, p in packages.items()}


@pytest.mark.parametrize("prec", PRECS)
@pytest.mark.parametrize("name", ROBOTS)
def test_strict_compile_each_file(packages, tmp_path, name, prec):
    need_tool("gcc")
    pkg = packages[(name, prec)]
    for src in sorted(pkg.glob("*.c")):
        run(["gcc", *STRICT_FLAGS, "-O2", "-c", str(src), "-I", str(pkg), "-o", str(tmp_path / (src.stem + ".o"))])
    # the only -Wno- equivalent is the unused-parameter pragma, confined to the CasADi file
    for f in sorted(pkg.glob("*.[ch]")):
        text = f.read_text()
        if "diagnostic ignored" in text:
            assert f.name.endswith("_casadi.c")
            assert re.findall(r'diagnostic ignored "([^"]+)"', text) == ["-Wunused-parameter"]


@pytest.mark.parametrize("name", ROBOTS)
def test_float_build_has_no_double_maths(packages, tmp_path, name):
    need_tool("gcc", "nm")
    pkg = packages[(name, "float")]
    for src in sorted(pkg.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        run(["gcc", *STRICT_FLAGS, "-O2", "-c", str(src), "-I", str(pkg), "-o", str(obj)])
        assert double_math_symbols(obj) == set(), src.name
    # and the double build does use them (the check can fail)
    dpkg = packages[(name, "double")]
    obj = tmp_path / "d.o"
    run(["gcc", "-O2", "-c", str(next(dpkg.glob("*_casadi.c"))), "-o", str(obj)])
    assert double_math_symbols(obj) & {"sin", "cos", "sincos"}


@pytest.mark.parametrize("name", ROBOTS)
def test_float_build_on_cortex_m4_has_no_double_helpers(packages, tmp_path, name):
    need_tool("arm-none-eabi-gcc", "arm-none-eabi-nm")
    pkg = packages[(name, "float")]
    for src in sorted(pkg.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        run(["arm-none-eabi-gcc", *CORTEX_M4_FLAGS, *STRICT_FLAGS, "-O2", "-c", str(src), "-I", str(pkg), "-o", str(obj)])
        assert double_math_symbols(obj, "arm-none-eabi-nm") == set(), src.name


@pytest.mark.parametrize("prec", PRECS)
@pytest.mark.parametrize("name", ROBOTS)
def test_every_exported_symbol_has_the_prefix(packages, tmp_path, name, prec):
    need_tool("gcc", "nm")
    pkg = packages[(name, prec)]
    prefix = f"rfl_{c_identifier(name)}_"
    for src in sorted(pkg.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        run(["gcc", "-O2", "-c", str(src), "-I", str(pkg), "-o", str(obj)])
        out = run(["nm", "-g", "--defined-only", str(obj)]).stdout
        syms = [line.split()[-1] for line in out.splitlines() if line.strip()]
        assert syms and all(s.startswith(prefix) for s in syms), [s for s in syms if not s.startswith(prefix)]
    for f in sorted(pkg.glob("*.h")):
        for m in re.findall(r"^#define (\w+)", f.read_text(), re.M):
            assert m.startswith(prefix.upper()), m


@pytest.mark.parametrize("name", ROBOTS)
def test_only_math_h_no_malloc_no_stdio(packages, name):
    pkg = packages[(name, "double")]
    for f in sorted(pkg.glob("*.[ch]")):
        text = re.sub(r"/\*.*?\*/", "", f.read_text(), flags=re.S)  # code, not comments
        incs = re.findall(r'#include\s*([<"][^>"]+[>"])', text)
        assert all(i == "<math.h>" or i.startswith('"rfl_') for i in incs), (f.name, incs)
        for bad in ("malloc", "calloc", "realloc", "free(", "printf", "FILE", "stdio"):
            assert bad not in text, (f.name, bad)


@pytest.mark.parametrize("prec", PRECS)
@pytest.mark.parametrize("name", ROBOTS)
def test_crosscheck_1000_states(libs, name, prec):
    rows = crosscheck_library(libs[(name, prec)], load_robot(name), samples=1000, seed=1)
    assert {r.function for r in rows} >= set(CONTROLLERS)
    for r in rows:
        assert r.samples == 1000
        assert r.ok, r
        if prec == "double":
            assert r.max_rel <= 1e-12
        else:
            assert r.max_rel <= FLOAT_RTOL


def test_python_reference_against_independent_formulas(rng):
    """The reference is checked too: Taylor-PD against a numpy formula, computed torque against Euler-Lagrange."""
    e = load_robot("exo4")
    man = {"options": GenOptions().as_dict()}
    ref = reference_functions(e, man)["functions"]
    design = make_design(e)
    el = LagrangeModel(e.chain)
    g = design.gains["taylor_pd"]
    L = g.lin
    for _ in range(50):
        q, dq, qd, dqd, ddqd = (rng.uniform(-1, 1, 4) for _ in range(5))
        expect = (g.Kp @ (qd - q) + g.Kd @ (dqd - dq) + L.B0 + L.B @ (qd - L.point.q_l) + L.D @ (dqd - L.point.dq_l)
                  + L.A @ ddqd)
        assert np.allclose(np.array(ref["taylor_pd"](q, dq, qd, dqd, ddqd)).ravel(), expect, rtol=1e-12, atol=1e-12)
        v = ddqd + design.lambda2 @ (qd - q) + design.lambda1 @ (dqd - dq)
        ct = np.array(el.f_tau(q, dq, v)).ravel()
        assert np.allclose(np.array(ref["computed_torque"](q, dq, qd, dqd, ddqd)).ravel(), ct, rtol=1e-10, atol=1e-10)
        g1 = design.gains["u1"]
        expect1 = g1.Kp @ (qd - q) + g1.Kd @ (dqd - dq) + g1.lin.A @ ddqd
        assert np.allclose(np.array(ref["u1"](q, dq, qd, dqd, ddqd)).ravel(), expect1, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("prec", PRECS)
def test_nonfinite_input_gives_status_and_zero_torque(libs, prec):
    lib = libs[("exo4", prec)]
    ok = [np.full(4, 0.1)] * 5
    for bad in (np.nan, np.inf, -np.inf):
        for i in range(5):
            args = [a.copy() for a in ok]
            args[i][2] = bad
            for fn in ("taylor_pd", "computed_torque", "u1"):
                st, (tau,) = lib.call(fn, *args)
                assert st == -1 and np.all(tau == 0), (fn, i, bad)
    st, (tau,) = lib.call("taylor_pd", *ok)
    assert st == 0 and np.all(np.isfinite(tau)) and np.any(tau != 0)
    st, (ddq,) = lib.call("forward_dynamics", np.zeros(4), np.zeros(4), np.array([np.nan, 0, 0, 0]))
    assert st == -1 and np.all(ddq == 0)


def test_overflow_gives_output_status(libs):
    """Finite but huge inputs overflow float: ERR_OUTPUT (-2), zero torque, not ERR_INPUT."""
    lib = libs[("exo4", "float")]
    x = [np.full(4, 0.1)] * 5
    x = [a.copy() for a in x]
    x[2][:] = 3e38
    for fn in ("taylor_pd", "computed_torque"):
        st, (tau,) = lib.call(fn, *x)
        assert st == -2 and np.all(tau == 0), fn


def test_saturation_from_spec_limits(tmp_path):
    need_tool("gcc")
    e = load_robot("exo4")
    _, path = generate(make_design(e), tmp_path / "out", GenOptions(saturate=True, controllers=("taylor_pd",), plant=False))
    lib = CLibrary(compile_shared(path, tmp_path / "b"), load_manifest(path))
    hi = np.array([j.limits.torque[1] for j in e.spec.joints])
    q = e.configuration("operating_point")
    st, (tau,) = lib.call("taylor_pd", q, np.zeros(4), q + 1.0, np.zeros(4), np.zeros(4))  # 1 rad error: huge torque
    assert st == 1
    assert np.all(np.abs(tau) <= hi) and np.any(np.abs(tau) == hi)
    st, (tau,) = lib.call("taylor_pd", q, np.zeros(4), q + 1e-3, np.zeros(4), np.zeros(4))
    assert st == 0
    with pytest.raises(GenerationError, match="no torque limit"):
        render_package(make_design(Robot(_named_spec("nolimits")), lambda1=[10.0], lambda2=[100.0]), GenOptions(saturate=True))


def test_runtime_params_match_baked_and_retune(tmp_path, rng):
    need_tool("gcc")
    e = load_robot("exo4")
    _, path = generate(make_design(e), tmp_path / "out",
                       GenOptions(runtime_params=True, controllers=("taylor_pd", "computed_torque"), plant=False))
    man = load_manifest(path)
    assert man["functions"]["taylor_pd"]["n_params"] == ParamLayout.for_controller("taylor_pd", 4).size
    lib = CLibrary(compile_shared(path, tmp_path / "b"), man)
    design = make_design(e)
    lay = ParamLayout.for_controller("taylor_pd", 4)
    base = lay.pack(design.values("taylor_pd"))
    header = (path / "rfl_exo4.h").read_text()
    assert "RFL_EXO4_TAYLOR_PD_P_KP 0" in header and "rfl_exo4_taylor_pd_default_params" in header
    from rfl_codegen.control.laws import controller_function

    baked = controller_function(design, "taylor_pd")
    for _ in range(20):
        x = [rng.uniform(-1, 1, 4) for _ in range(5)]
        st, (tau,) = lib.call("taylor_pd", *x, base)
        assert st == 0 and np.allclose(tau, np.array(baked(*x)).ravel(), rtol=1e-12, atol=1e-12)
        # retune: double Kp in the field
        vals = design.values("taylor_pd")
        vals["Kp"] = 2 * vals["Kp"]
        p2 = lay.pack(vals)
        st, (tau2,) = lib.call("taylor_pd", *x, p2)
        g = design.gains["taylor_pd"]
        expect = np.array(baked(*x)).ravel() + g.Kp @ (x[2] - x[0])
        assert np.allclose(tau2, expect, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("prec", PRECS)
def test_sanitizers_clean(packages, tmp_path, prec):
    need_tool("gcc")
    from rfl_codegen.codegen.firmware import run_sanitized

    rows = run_sanitized(packages[("exo4", prec)], load_robot("exo4"), tmp_path, samples=1000)
    assert all(r.ok for r in rows), rows


@pytest.mark.parametrize("prec", PRECS)
def test_firmware_on_emulated_cortex_m4(packages, tmp_path, prec):
    need_tool("arm-none-eabi-gcc", "qemu-system-arm")
    from rfl_codegen.codegen.firmware import crosscheck_firmware

    for name in ROBOTS:
        rows = crosscheck_firmware(packages[(name, prec)], load_robot(name), tmp_path / name, samples=60)
        assert {r.function for r in rows} >= set(CONTROLLERS)
        assert all(r.ok for r in rows), rows


def test_footprint_in_manifest(tmp_path):
    need_tool("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm")
    _, path = generate(make_design(load_robot("exo4")), tmp_path, GenOptions(precision="float", footprint=True))
    fp = load_manifest(path)["footprint"]
    assert fp["compiler"].startswith("arm-none-eabi-gcc")
    for name in CONTROLLERS:
        assert fp["functions"][name]["code_bytes"] > 0 and fp["functions"][name]["stack_bytes"] > 0
    assert fp["functions"]["taylor_pd"]["code_bytes"] < fp["functions"]["computed_torque"]["code_bytes"]


# ----------------------------------------------------------- generation safety


def test_generation_is_deterministic_and_relative(tmp_path):
    e = load_robot("exo4")
    a = render_package(make_design(e), GenOptions(precision="float"))
    b = render_package(make_design(load_robot("exo4")), GenOptions(precision="float"))
    assert a.files == b.files
    _, p1 = generate(make_design(e), tmp_path / "one")
    _, p2 = generate(make_design(e), tmp_path / "two")
    for f in sorted(p1.iterdir()):
        assert f.read_bytes() == (p2 / f.name).read_bytes(), f.name
        text = f.read_text()
        assert str(tmp_path) not in text and "/work/" not in text and "/tmp/" not in text
        assert not re.search(r"20\d\d-\d\d-\d\d", text), f.name  # no dates


def test_generate_touches_only_its_folder(tmp_path):
    out = tmp_path / "out"
    (tmp_path / "sibling.txt").write_text("keep")
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    _, path = generate(make_design(load_robot("pendulum1")), out)
    after = sorted(str(p) for p in tmp_path.rglob("*"))
    added = set(after) - set(before)
    assert all(a.startswith(str(out)) for a in added)
    assert path == out / "pendulum1"
    assert not list(path.glob(".*tmp"))  # no temporaries left behind
    # regenerating with fewer functions removes the files it no longer writes, nothing else
    (path / "user_notes.txt").write_text("mine")
    generate(make_design(load_robot("pendulum1")), out, GenOptions(controllers=("taylor_pd",), plant=False))
    assert (path / "user_notes.txt").exists()


def test_failed_generation_writes_nothing(tmp_path):
    with pytest.raises(GenerationError):
        generate(make_design(load_robot("exo4")), tmp_path / "out", GenOptions(controllers=("nope",)))
    assert not (tmp_path / "out").exists()


def test_check_detects_stale_files(tmp_path):
    e = load_robot("pendulum1")
    _, path = generate(make_design(e), tmp_path)
    assert check_package(path) == ([], [])
    src = path / "rfl_pendulum1.c"
    src.write_text(src.read_text() + "\n/* edited */\n")
    problems, _ = check_package(path)
    assert any("rfl_pendulum1.c" in p for p in problems)
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", "check", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 1 and "rfl_pendulum1.c" in r.stdout
    # a stale manifest option (as if the generator changed) is caught too
    man = json.loads((path / "manifest.json").read_text())
    man["generator"]["version"] = "0.0.0"
    (path / "manifest.json").write_text(json.dumps(man))
    problems, _ = check_package(path)
    assert any("manifest.json" in p for p in problems)


def test_check_detects_spec_change(tmp_path):
    spec_path = tmp_path / "arm.toml"
    spec_path.write_text(ARM)
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", "generate", str(spec_path), "--out", str(tmp_path / "o"),
                        "--lambda1", "10,10", "--lambda2", "100,100"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pkg = tmp_path / "o" / "my_arm"
    assert check_package(pkg, str(spec_path)) == ([], [])
    spec_path.write_text(ARM.replace("mass = 1.0", "mass = 1.5"))
    problems, _ = check_package(pkg, str(spec_path))
    assert any("spec" in p and "changed" in p for p in problems)


ARM = """\
schema = 1
name = "my arm"
gravity = [0.0, 0.0, -9.81]
[[joints]]
type = "revolute"
dh = { a = 0.3, alpha = 1.5707963267948966 }
mass = 1.0
com = [-0.15, 0.0, 0.0]
inertia = { ixx = 0.001, iyy = 0.01, izz = 0.01 }
[[joints]]
type = "prismatic"
mdh = { a = 0.1 }
mass = 0.5
com = [0.0, 0.0, 0.05]
inertia = { ixx = 0.002, iyy = 0.002, izz = 0.001 }
"""


def _named_spec(name):
    doc = {"schema": 1, "name": name, "gravity": [0.0, 0.0, -9.81], "joints": [
        {"name": f"{name} joint", "type": "revolute", "dh": {"a": 0.3}, "mass": 1.0, "com": [-0.1, 0.0, 0.0],
         "inertia": {"ixx": 0.001, "iyy": 0.01, "izz": 0.01}}]}
    return spec_from_dict(doc, f"{name}.toml", "0" * 64)


@pytest.mark.parametrize("name,ident", [
    ("my robot", "my_robot"), ('quote"d', "quote_d"), ("end*/comment", "end_comment"), ("int", "int"),
    ("3dof", "r3dof"), ("robôt-ärm", "robot_arm"), ("日本", "robot"), ("__x__", "x"), ("main", "main"),
])
def test_spec_names_become_safe_c(tmp_path, name, ident):
    assert c_identifier(name) == ident
    assert re.fullmatch(r"[a-z](?:_?[a-z0-9])*", ident)
    pkg = render_package(make_design(Robot(_named_spec(name)), lambda1=[10.0], lambda2=[100.0]),
                         GenOptions(controllers=("taylor_pd",), plant=False))
    out = tmp_path / "o"
    out.mkdir()
    for fname, data in pkg.files.items():
        (out / fname).write_bytes(data)
        text = data.decode()
        if fname.endswith((".c", ".h")):
            assert text.isascii()
            # no comment is closed early by a name: every "*/" ends a comment we opened
            assert text.count("/*") == text.count("*/"), fname
    if os.environ.get("RFL_REQUIRE_TOOLCHAINS") == "1" or __import__("shutil").which("gcc"):
        for src in sorted(out.glob("*.c")):
            run(["gcc", *STRICT_FLAGS, "-c", str(src), "-I", str(out), "-o", str(tmp_path / "x.o")])


@pytest.mark.parametrize("args,needle", [
    (["generate", "exo4"], "--out"),
    (["generate", "exo4", "--out", "X", "--controllers", "pid"], "unknown pid"),
    (["generate", "exo4", "--out", "X", "--functions", "taylor_pd,fd"], "--functions: unknown fd (valid: u1, "),
    (["generate", "exo4", "--out", "X", "--functions", "u1", "--controllers", "u1"], "not together"),
    (["generate", "exo4", "--out", "X", "--functions", "plant", "--no-plant"], "contradicts"),
    (["generate", "exo4", "--out", "X", "--functions", ","], "no function named"),
    (["generate", "exo4", "--out", "X", "--precision", "half"], "invalid choice"),
    (["generate", "exo4", "--out", "X", "--omega", "1", "--lambda1", "1", "--lambda2", "1"], "not both"),
    (["crosscheck", "/nonexistent/dir"], "no such folder"),
    (["check", "/nonexistent/dir"], "no such folder"),
])
def test_generate_cli_errors(tmp_path, args, needle):
    args = [a.replace("X", str(tmp_path / "x")) for a in args]
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", *args], capture_output=True, text=True)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


def test_committed_generated_is_up_to_date():
    root = Path(__file__).resolve().parents[1] / "generated"
    dirs = sorted(p.parent for p in root.rglob("manifest.json"))
    assert {(d.parent.name, d.name) for d in dirs} == {(p, r) for p in PRECS for r in ROBOTS}
    for d in dirs:
        problems, _ = check_package(d)
        assert problems == [], problems


def test_sample_states_within_limits():
    e = load_robot("exo4")
    X = sample_states(e, 500, seed=3)
    for i, j in enumerate(e.spec.joints):
        lo, hi = j.limits.position
        assert X["q"][:, i].min() >= lo and X["q"][:, i].max() <= hi
        lo, hi = j.limits.torque
        assert X["tau"][:, i].min() >= lo and X["tau"][:, i].max() <= hi


def test_compile_cost_warning(tmp_path, monkeypatch, capsys):
    """The estimate from the op counts (calibrated in options.py by benchmarks/compile_cost.py): a 30-joint
    forward dynamics (80 000 flops, 186 CPU s measured) warns, the controllers alone at n = 30 do not."""
    from rfl_codegen.cli import main
    from rfl_codegen.codegen import options
    from rfl_codegen.codegen.options import CompileCostWarning, compile_cost, compile_warning

    c = compile_cost({"forward_dynamics": 80000, "mass_matrix": 75403})
    # within 1.5x of the 186 + 102 CPU s measured with options.py's calibration, and of the 1155 MB peak
    assert 288 / 1.5 < c["seconds"] < 288 * 1.5 and 1155 / 1.5 < c["megabytes"] < 1155 * 1.5
    assert c["largest"] == "forward_dynamics"
    assert "forward_dynamics, 80000 flops" in compile_warning({"forward_dynamics": 80000, "taylor_pd": 3825})
    assert compile_warning({"computed_torque": 6533, "taylor_pd": 3825, "u1": 3000, "u2": 3000, "u3": 3500}) is None
    monkeypatch.setattr(options, "COMPILE_WARN_S", 0.0)
    with pytest.warns(CompileCostWarning, match="expected to take about"):
        generate(make_design(load_robot("pendulum1")), tmp_path / "a")
    capsys.readouterr()
    assert main(["generate", "pendulum1", "--out", str(tmp_path / "b"), "--json"]) == 0
    out, err = capsys.readouterr()
    assert err.startswith("rfl-codegen: warning: compiling this package") and len(err.strip().splitlines()) == 1
    d = json.loads(out)
    assert d["warnings"] and set(d["compile_estimate"]) == {"seconds", "megabytes", "largest"}


def test_functions_subset_is_recorded_and_checked(tmp_path):
    """--functions: only those functions in header and manifest; check and crosscheck rebuild them; an
    old manifest (controllers, plant) reads as the same list."""
    G = GenOptions
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", "generate", "exo4", "--out", str(tmp_path),
                        "--functions", "forward_dynamics,taylor_pd"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pkg = tmp_path / "exo4"
    man = load_manifest(pkg)
    assert man["options"]["functions"] == ["taylor_pd", "forward_dynamics"]  # emission order
    assert set(man["functions"]) == {"taylor_pd", "forward_dynamics"}
    h = (pkg / "rfl_exo4.h").read_text()
    assert "rfl_exo4_forward_dynamics(" in h and "rfl_exo4_mass_matrix(" not in h and "rfl_exo4_u1(" not in h
    assert check_package(pkg) == ([], [])
    assert G.from_dict({"controllers": ["u1"], "plant": True}).selected(("u1", "u2")) == (
        "u1", "inverse_dynamics", "forward_dynamics", "mass_matrix", "coriolis_torque", "gravity_torque")
    assert G.from_dict({"controllers": None, "plant": False}).selected(("u1", "u2")) == ("u1", "u2")
    assert G().selected(("u1", "computed_torque")) == ("u1", "computed_torque")  # what firmware needs
