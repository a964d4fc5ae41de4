"""Taylor-PD in factored form (issue 14, item 1): equal to eq. (8), no worse in float, and the
factored run-time parameter set."""

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.build import CLibrary, compile_shared, load_manifest
from rfl_codegen.codegen.crosscheck import crosscheck_library
from rfl_codegen.codegen.emit import generate, render_package
from rfl_codegen.codegen.options import GenOptions
from rfl_codegen.control.design import given_design, make_design
from rfl_codegen.control.laws import ParamLayout, controller_function, law_form
from rfl_codegen.control.registry import TAYLOR_CONTROLLERS
from rfl_codegen.errors import DesignError, GenerationError
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from tests.conftest import need_tool


def _cases():
    return [("exo4", load_robot("exo4"), {}), ("puma560", load_robot("puma560"), {}),
            ("random6", Robot(random_spec(6, 3)), {"omega": [4.0, 5.0, 6.0, 7.0, 8.0, 9.0], "at": [0.1] * 6})]


@pytest.mark.parametrize("label,robot,kw", _cases(), ids=[c[0] for c in _cases()])
def test_factored_equals_eq8(label, robot, kw, rng):
    """Derivation check: every variant's factored law equals eq. (8) to double rounding, also away
    from the operating point."""
    d = make_design(robot, **kw)
    for c in TAYLOR_CONTROLLERS:
        f, fd = controller_function(d, c), controller_function(d, c, law="direct")
        for _ in range(10):
            x = [rng.uniform(-2, 2, robot.n) for _ in range(5)]
            a, b = np.array(f(*x)).ravel(), np.array(fd(*x)).ravel()
            assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b))), (c, a, b)


@pytest.mark.parametrize("label,robot,kw", _cases(), ids=[c[0] for c in _cases()])
def test_float_error_no_worse_than_direct(label, robot, kw, tmp_path):
    """The float C of the factored law against eq. (8) in double, beside the direct law's: within 25%
    (measured: exo4 and PUMA 560 slightly better, dense random chains up to 15% worse, all ~3e-7)."""
    need_tool("gcc")
    d = make_design(robot, **kw)
    g = given_design(robot, {c: d.gains[c].Kp for c in TAYLOR_CONTROLLERS},
                     {c: d.gains[c].Kd for c in TAYLOR_CONTROLLERS}, kw.get("at"), controllers=TAYLOR_CONTROLLERS)
    err = {}
    for form, des in (("factored", d), ("direct", g)):
        _, path = generate(des, tmp_path / form, GenOptions(precision="float", controllers=TAYLOR_CONTROLLERS,
                                                            plant=False))
        man = load_manifest(path)
        assert {c: man["functions"][c]["form"] for c in TAYLOR_CONTROLLERS} == dict.fromkeys(TAYLOR_CONTROLLERS, form)
        lib = CLibrary(compile_shared(path, tmp_path / f"b_{form}"), man)
        rows = crosscheck_library(lib, robot, samples=1000, seed=3)
        assert all(r.ok for r in rows), rows
        err[form] = {r.function: r.max_rel for r in rows}
    for c in TAYLOR_CONTROLLERS:
        assert err["factored"][c] <= 1.25 * err["direct"][c], (c, err)


def test_runtime_params_factored_layout(tmp_path, rng):
    need_tool("gcc")
    e = load_robot("exo4")
    design = make_design(e)
    opts = GenOptions(runtime_params=True, param_form="factored", controllers=("u2", "taylor_pd"), plant=False)
    _, path = generate(design, tmp_path / "out", opts)
    man = load_manifest(path)
    assert man["options"]["param_form"] == "factored"
    lay = ParamLayout.for_controller("taylor_pd", 4, "factored")
    assert [f[0] for f in lay.fields] == ["A", "B", "D", "B0", "lambda1", "lambda2", "q_l", "dq_l", "ddq_l"]
    assert man["functions"]["taylor_pd"]["n_params"] == lay.size
    header = (path / "rfl_exo4.h").read_text()
    assert "RFL_EXO4_TAYLOR_PD_P_LAMBDA2" in header and "RFL_EXO4_TAYLOR_PD_P_KP" not in header
    lib = CLibrary(compile_shared(path, tmp_path / "b"), man)
    assert all(r.ok for r in crosscheck_library(lib, e, samples=200, seed=2))
    base = lay.pack(design.values("taylor_pd"))
    baked = controller_function(design, "taylor_pd", law="direct")
    vals = design.values("taylor_pd")
    vals["lambda2"] = 2 * vals["lambda2"]  # retune the closed loop in the field: Kp becomes A (2 L2) - B
    p2 = lay.pack(vals)
    g = design.gains["taylor_pd"]
    for _ in range(10):
        x = [rng.uniform(-1, 1, 4) for _ in range(5)]
        st, (tau,) = lib.call("taylor_pd", *x, base)
        assert st == 0 and np.allclose(tau, np.array(baked(*x)).ravel(), rtol=1e-12, atol=1e-12)
        st, (tau2,) = lib.call("taylor_pd", *x, p2)
        expect = np.array(baked(*x)).ravel() + g.lin.A @ design.lambda2 @ (x[2] - x[0])
        assert np.allclose(tau2, expect, rtol=1e-12, atol=1e-9)


def test_factored_param_form_needs_lambdas_and_runtime_params():
    e = load_robot("exo4")
    d = make_design(e)
    g = given_design(e, d.gains["taylor_pd"].Kp, d.gains["taylor_pd"].Kd)
    with pytest.raises(DesignError, match="do not come from Lambda1, Lambda2"):
        render_package(g, GenOptions(runtime_params=True, param_form="factored", plant=False))
    with pytest.raises(GenerationError, match="only with --runtime-params"):
        render_package(d, GenOptions(param_form="factored", plant=False))
    with pytest.raises(GenerationError, match="--param-form: must be one of"):
        render_package(d, GenOptions(runtime_params=True, param_form="fast", plant=False))
    assert law_form(g, "taylor_pd", True, "direct") == "direct"
    assert law_form(d, "computed_torque") == "direct"


def test_cli_param_form(tmp_path, capsys):
    import json

    from rfl_codegen.cli import main

    def run(*args):
        try:
            return main([str(a) for a in args])
        except SystemExit as exc:
            return exc.code

    out = tmp_path / "out"
    assert run("generate", "exo4", "--out", out, "--runtime-params", "--param-form", "factored", "--no-plant",
               "--controllers", "taylor_pd") in (0, None)
    man = json.loads((out / "exo4" / "manifest.json").read_text())
    assert man["options"]["param_form"] == "factored" and man["functions"]["taylor_pd"]["form"] == "factored"
    capsys.readouterr()
    assert run("generate", "exo4", "--out", out, "--param-form", "factored") == 2
    err = capsys.readouterr().err
    assert "only with --runtime-params" in err and len(err.strip().splitlines()) == 1
