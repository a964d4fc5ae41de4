"""The design flows down: a Design a user builds in Python is emitted as it is, the manifest records
what check and crosscheck need, and one controller registry serves laws, emitter, report and CLI."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from rfl_codegen import DesignError, GenerationError, load_robot
from rfl_codegen.cli import main
from rfl_codegen.codegen.build import CLibrary, compile_shared, load_manifest
from rfl_codegen.codegen.check import check_package
from rfl_codegen.codegen.crosscheck import crosscheck_library
from rfl_codegen.codegen.emit import GenOptions, generate, render_package
from rfl_codegen.control.design import given_design, make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.control.registry import CONTROLLERS, REGISTRY, TAYLOR_CONTROLLERS, controller, labelled

from .conftest import need_tool

PENDULUM = Path(__file__).resolve().parents[1] / "rfl_codegen" / "robots" / "pendulum1.toml"


def test_registry_is_the_one_table():
    assert CONTROLLERS == ("u1", "u2", "u3", "taylor_pd", "computed_torque")
    assert TAYLOR_CONTROLLERS == CONTROLLERS[:4]
    assert [REGISTRY[c].terms for c in TAYLOR_CONTROLLERS] == [("A",), ("A", "B"), ("A", "B", "D"), ("A", "B", "D", "B0")]
    assert labelled("table1") == {"u1": "(3)", "u2": "(4)", "u3": "(5)"}
    assert labelled("table6") == {"u1": "u1", "u2": "u2", "taylor_pd": "u3", "computed_torque": "u4"}
    assert not controller("computed_torque").taylor and controller("computed_torque").model is None
    with pytest.raises(DesignError, match="unknown controller"):
        controller("u9")
    with pytest.raises(dataclasses.FrozenInstanceError):
        REGISTRY["u1"].name = "x"


@pytest.mark.parametrize("name", TAYLOR_CONTROLLERS)
def test_law_has_exactly_the_registry_terms(name):
    """Zeroing a term of the linear model changes the law iff the registry says the law uses it."""
    e = load_robot("exo4")
    d = make_design(e, np.array([0.1, 1.5, 0.2, 0.3]))
    x = [np.full(4, v) for v in (0.1, 0.2, 0.4, 0.5, 0.7)]
    lin = d.gains[name].lin
    base = np.array(controller_function(d, name)(*x)).ravel()
    for term in ("B", "D", "B0"):
        if not np.any(getattr(lin, term)):
            continue
        saved = getattr(lin, term)
        setattr(lin, term, np.zeros_like(saved))
        changed = not np.allclose(np.array(controller_function(d, name)(*x)).ravel(), base)
        setattr(lin, term, saved)
        assert changed == REGISTRY[name].uses(term), term


def test_design_records_where_its_gains_came_from():
    p = load_robot("pendulum1")
    d = make_design(p)
    assert d.source == "lambdas" and d.controllers == CONTROLLERS
    g = given_design(p, [[30.0]], [[4.0]])
    assert g.source == "given" and g.controllers == ("taylor_pd",) and g.lambda1 is None
    assert g.gains["taylor_pd"].method == "given" and "given" in repr(g)
    with pytest.raises(DesignError, match="no Lambda1/Lambda2"):
        controller_function(g, "computed_torque")
    with pytest.raises(GenerationError, match="nothing for computed_torque"):
        render_package(g, GenOptions(controllers=("computed_torque",)))


def test_given_gains_are_emitted_and_crosscheck(tmp_path):
    """Kp, Kd a user built in Python (not from Lambdas) reach the C unchanged and match the Python reference."""
    need_tool("gcc")
    e = load_robot("exo4")
    rng = np.random.default_rng(3)
    Kp = np.diag([500.0, 300.0, 200.0, 100.0]) + 0.1 * rng.standard_normal((4, 4))
    Kd = np.diag([40.0, 30.0, 20.0, 10.0])
    d = given_design(e, Kp, Kd, "operating_point", controllers=("u2", "taylor_pd"), lambda1=[10.0] * 4,
                     lambda2=[25.0] * 4)
    assert d.controllers == ("u2", "taylor_pd", "computed_torque")
    pkg, path = generate(d, tmp_path, GenOptions(plant=False))
    man = load_manifest(path)
    assert man["design"] == {"source": "given"}
    assert np.array_equal(man["gains"]["taylor_pd"]["Kp"], Kp) and np.array_equal(man["gains"]["u2"]["Kd"], Kd)
    header = pkg.files["rfl_exo4.h"].decode()
    assert "Gains given by the user, with model taylor" in header
    lib = CLibrary(compile_shared(path, tmp_path / "b"), man)
    rows = crosscheck_library(lib, e, samples=200)
    assert {r.function for r in rows} == {"u2", "taylor_pd", "computed_torque"}
    assert all(r.ok for r in rows), rows
    # the reference is the user's law, not a re-design from Lambdas
    q, dq, qd, dqd, ddqd = (rng.uniform(-1, 1, 4) for _ in range(5))
    L = d.gains["taylor_pd"].lin
    expect = Kp @ (qd - q) + Kd @ (dqd - dq) + L.B0 + L.B @ (qd - L.point.q_l) + L.D @ dqd + L.A @ ddqd
    _, (tau,) = lib.call("taylor_pd", q, dq, qd, dqd, ddqd)
    assert np.allclose(tau, expect, rtol=1e-12, atol=1e-9)
    assert check_package(path) == ([], [])


def test_given_design_without_lambdas_says_so_in_the_header():
    pkg = render_package(given_design(load_robot("pendulum1"), [[30.0]], [[4.0]]), GenOptions(plant=False))
    assert "Kp, Kd given by the user (no Lambda1, Lambda2, so no computed torque)." in pkg.files["rfl_pendulum1.h"].decode()


def _spec_without_design(tmp_path) -> Path:
    text = PENDULUM.read_text()
    text = text.split("[design]")[0]
    p = tmp_path / "specs" / "arm1.toml"
    p.parent.mkdir()
    p.write_text(text.replace('name = "pendulum1"', 'name = "arm1"'))
    return p


def test_a_users_file_needs_no_spec_to_check_or_crosscheck(tmp_path, capsys):
    """The manifest names the source (relative to the package) and its hash; no --spec needed."""
    need_tool("gcc")
    spec = _spec_without_design(tmp_path)
    assert main(["generate", str(spec), "--out", str(tmp_path / "gen"), "--omega", "6", "--no-plant"]) == 0
    man = json.loads((tmp_path / "gen" / "arm1" / "manifest.json").read_text())
    assert man["robot"]["source"] == "../../specs/arm1.toml" and not man["robot"]["bundled"]
    assert man["options"]["omega"] == [6.0]
    capsys.readouterr()
    assert main(["check", str(tmp_path / "gen")]) == 0
    assert "up to date" in capsys.readouterr().out
    assert main(["crosscheck", str(tmp_path / "gen"), "--samples", "50"]) == 0
    spec.write_text(spec.read_text() + "\n# edited\n")
    assert main(["check", str(tmp_path / "gen")]) == 1
    assert "changed (sha256" in capsys.readouterr().out


@pytest.mark.parametrize("cmd", [["opcount"], ["gains"], ["simulate", "--t-end", "0.01"]])
def test_commands_that_need_gains_take_the_design_options(tmp_path, capsys, cmd):
    spec = _spec_without_design(tmp_path)
    assert main([cmd[0], str(spec), *cmd[1:]]) == 2
    assert "no [design] lambdas: give --lambda1/--lambda2 or --omega" in capsys.readouterr().err
    assert main([cmd[0], str(spec), *cmd[1:], "--omega", "10", "--at", "0.2"]) == 0
