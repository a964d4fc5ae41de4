"""One vocabulary across the commands (issue 22): negative list values, the shared default reference,
and ``simulate --plant`` running a sweep's sample again."""

import json
import shlex

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.cli import build_parser, main
from rfl_codegen.errors import RflError
from rfl_codegen.sim.plant import parse_plant, plant_text

from .conftest import need_tool


def _json(capsys, *argv):
    capsys.readouterr()
    rc = main([*argv, "--json"])
    out = capsys.readouterr().out
    assert rc == 0, out
    return json.loads(out)


@pytest.mark.parametrize("argv,dest,value", [
    (["info", "exo4", "--at", "-0.5,-1.57,1.57,0"], "at", "-0.5,-1.57,1.57,0"),
    (["info", "exo4", "--dq", "-1e-3,2,-3,4"], "dq", "-1e-3,2,-3,4"),
    (["gains", "exo4", "--lambda1", "-1,2,3,4", "--lambda2", "1"], "lambda1", "-1,2,3,4"),
    (["simulate", "exo4", "--q0", "-0.1,1.6,-.2,0"], "q0", "-0.1,1.6,-.2,0"),
    (["simulate", "exo4", "--at", "-0.5;-1.57;1.57;0"], "at", "-0.5;-1.57;1.57;0"),
    (["analyze", "exo4", "--e0", "-0.01"], "e0", "-0.01"),
    (["sweep", "exo4", "--at", "-0.2,1.6,0,0", "--out", "x"], "at", "-0.2,1.6,0,0"),
])
def test_negative_values_parse_in_list_options(argv, dest, value):
    assert getattr(build_parser().parse_args(argv), dest) == value


def test_negative_operating_point_reaches_the_model(capsys):
    d = _json(capsys, "info", "exo4", "--at", "-0.5,-1.57,1.57,0")
    q = np.array([-0.5, -1.57, 1.57, 0.0])
    np.testing.assert_allclose(d["at"]["M"], load_robot("exo4").mass_matrix(q), rtol=1e-12)
    # an option name is still an option (and a word starting with '-' and a letter is not a value)
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(["info", "exo4", "--at", "-x"])
    assert e.value.code == 2


def test_simulate_and_analyze_agree_on_the_default_reference(capsys):
    """No --reference: both a set-point at the design's operating point, and both say its values."""
    sim = _json(capsys, "simulate", "pendulum1", "--t-end", "0.01", "--series-dt", "0.01")
    ana = _json(capsys, "analyze", "pendulum1", "--budget", "5", "--samples", "16")
    q_l = load_robot("pendulum1").configuration("operating_point")
    assert sim["reference"] == ana["tracking"]["reference"] == "setpoint:" + ",".join(repr(float(x)) for x in q_l)
    np.testing.assert_array_equal(np.asarray(sim["series"]["q_d"])[0], q_l)
    capsys.readouterr()
    main(["simulate", "exo4", "--t-end", "0.01"])
    assert "tracking setpoint:0,1.671,0,0.1 (the operating point)" in capsys.readouterr().out


def test_plant_text_round_trips_and_bad_plants_are_one_line():
    p = np.array([1.1, 0.9000000000000001, 1.0, 1.2, 0.3, 0.01, 0.0, 1e-17, 0.02])
    np.testing.assert_array_equal(parse_plant(plant_text(p, 4), 4), p)
    np.testing.assert_array_equal(parse_plant("mass=1.1,payload=0.3", 2), [1.1, 1.1, 0.3, 0.0, 0.0])
    np.testing.assert_array_equal(parse_plant("viscous=0.5,0.25", 2), [1.0, 1.0, 0.0, 0.5, 0.25])
    for bad, needle in [("mass=1,2,3", "1 or 2 values"), ("mass=0,1", "> 0"), ("payload=-1", ">= 0 kg"),
                        ("payload=1,2", "one mass"), ("viscous=-0.1", ">= 0"), ("mass=1,mass=2", "twice"),
                        ("inertia=2", "unknown key"), ("1.1", "key=value"), ("mass=x", "not a number"),
                        ("mass=nan", "finite"), ("", "no values")]:
        with pytest.raises(RflError, match=needle):
            parse_plant(bad, 2)


def test_plant_and_mismatch_on_the_command_line(capsys):
    a = _json(capsys, "simulate", "pendulum1", "--t-end", "0.2", "--mismatch", "1.2", "--reference", "setpoint:0.5")
    b = _json(capsys, "simulate", "pendulum1", "--t-end", "0.2", "--plant", "mass=1.2", "--reference", "setpoint:0.5")
    assert a["max_abs_e"] == b["max_abs_e"] and a["max_abs_e"][0] > 1e-4
    assert b["plant"] == {"mass": [1.2], "payload": 0.0, "viscous": [0.0]} and b["mismatch_mass_scale"] == 1.2
    assert main(["simulate", "pendulum1", "--plant", "mass=1.2", "--mismatch", "1.1"]) == 2
    assert main(["simulate", "pendulum1", "--plant", "mass=1.2,1.1"]) == 2
    assert "--plant: mass takes 1 or 1 values" in capsys.readouterr().err


def test_plant_reproduces_a_sweep_row(tmp_path, capsys):
    """The sweep prints its worst sample as a simulate command line; that command runs the same plant (its
    parameters bit for bit) and measures the same max |e_j| and MSE as the sweep's row (the compiled loop
    against the Python reference loop: equal to rounding)."""
    need_tool("gcc")
    out = tmp_path / "sw"
    capsys.readouterr()
    assert main(["sweep", "exo4", "--controllers", "taylor_pd", "--samples", "4", "--t-end", "0.5",
                 "--uncertainty", "mass=0.2,payload=0.5,viscous=0.05", "--sensors", "exo4", "--window", "0.25",
                 "--reference", "sine:0.2,1", "--at", "0.1,1.6,-0.2,0.3", "--workers", "1", "--no-certificate",
                 "--no-progress", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    line = next(x for x in text.splitlines() if x.startswith("worst run of taylor_pd, reproduced: "))
    argv = shlex.split(line.split(": ", 1)[1])
    assert argv[:2] == ["rfl-codegen", "simulate"]
    summ = json.loads((out / "summary.json").read_text())["summary"]["taylor_pd"]
    import csv

    rows = list(csv.DictReader(open(out / "runs.csv")))
    row = next(r for r in rows if int(r["sample"]) == summ["worst_sample"])
    joints = ["shoulder_1", "shoulder_2", "shoulder_3", "elbow"]
    p_row = [float(row[f"s_{j}"]) for j in joints] + [float(row["m_p"])] + [float(row[f"c_{j}"]) for j in joints]
    plant = argv[argv.index("--plant") + 1]
    np.testing.assert_array_equal(parse_plant(plant, 4), p_row)
    sim = _json(capsys, *argv[1:])
    e_row = [float(row[f"max_e_{j}"]) for j in joints]
    mse_row = [float(row[f"mse_{j}"]) for j in joints]
    assert max(e_row) > 1e-4  # a run with something to reproduce
    np.testing.assert_allclose(sim["max_abs_e"], e_row, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sim["mse"], mse_row, rtol=1e-7, atol=1e-15)
