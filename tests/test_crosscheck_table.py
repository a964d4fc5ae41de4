"""The crosscheck table a user reads (issue 22): the tolerance in the column beside the error it judges (the
relative one), the absolute error with its output's unit, and a legend saying what each error is."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rfl_codegen.cli import main
from rfl_codegen.cli.codegen import CROSSCHECK_LEGEND, output_unit

from .conftest import need_tool

ROOT = Path(__file__).resolve().parents[1]


def _rows(text: str) -> tuple[list[str], list[dict[str, str]]]:
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    return header, [dict(zip(header, (c.strip() for c in ln.strip("|").split("|")))) for ln in lines[2:]]


def test_the_tolerance_is_beside_its_error_and_every_error_has_its_unit(capsys):
    need_tool("gcc")
    pkg = ROOT / "generated" / "float" / "exo4"
    assert main(["crosscheck", str(pkg), "--samples", "30", "--seed", "3", "--no-progress"]) == 0
    text = capsys.readouterr().out
    header, rows = _rows(text)
    assert header.index("rel tol [-]") == header.index("max rel err [-]") + 1
    assert header.index("unit") == header.index("max abs err") + 1
    assert text.rstrip("\n").endswith(CROSSCHECK_LEGEND)
    man = json.loads((pkg / "manifest.json").read_text())
    assert {r["function"] for r in rows} == set(man["functions"])
    units = {"computed_torque": "N m", "taylor_pd": "N m", "u1": "N m", "u2": "N m", "u3": "N m",
             "inverse_dynamics": "N m", "gravity_torque": "N m", "coriolis_torque": "N m",
             "forward_dynamics": "rad/s^2", "mass_matrix": "kg m^2"}  # exo4's joints are all revolute
    for r in rows:
        assert r["unit"] == units[r["function"]], r
        assert float(r["rel tol [-]"]) == 5e-5  # float's tolerance (codegen/crosscheck.py FLOAT_RTOL)
        assert r["result"] == ("ok" if float(r["max rel err [-]"]) <= float(r["rel tol [-]"]) else "FAIL")
    # the same figures as --json, column by column
    assert main(["crosscheck", str(pkg), "--samples", "30", "--seed", "3", "--no-progress", "--json"]) == 0
    results = {x["function"]: x for x in json.loads(capsys.readouterr().out)["results"]}
    for r in rows:
        x = results[r["function"]]
        assert (r["max rel err [-]"], r["rel tol [-]"], r["max abs err"]) == \
            (f"{x['max_rel']:.3e}", f"{x['tol']:.0e}", f"{x['max_abs']:.3e}")


@pytest.mark.parametrize("name,prismatic,unit", [
    ("tau", [False, False], "N m"), ("tau", [True], "N"), ("tau", [False, True], "N m, N"),
    ("G", [True, True], "N"), ("Cdq", [False], "N m"),
    ("ddq", [False], "rad/s^2"), ("ddq", [True], "m/s^2"), ("ddq", [True, False], "rad/s^2, m/s^2"),
    ("M", [False], "kg m^2"), ("M", [True], "kg"), ("M", [False, True], "kg m^2, kg m, kg"),
    ("something_else", [False], ""),
])
def test_output_units_by_joint_type(name, prismatic, unit):
    assert output_unit(name, prismatic) == unit
