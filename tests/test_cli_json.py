"""`--json` everywhere: a top-level "schema", generate/check/crosscheck payloads, errors as one JSON
object (exit 2), simulate's joint names and time series, --csv; progress only when asked or on a terminal."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from rfl_codegen.cli.common import JSON_SCHEMA
from tests.conftest import need_tool


def run(*args):
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", *args], capture_output=True, text=True)
    return r.returncode, r.stdout, r.stderr


@pytest.mark.parametrize("args", [["info", "pendulum1"], ["linearize", "pendulum1"], ["gains", "pendulum1"],
                                  ["opcount", "pendulum1"]])
def test_every_json_output_has_the_schema(args):
    rc, out, err = run(*args, "--json")
    assert rc == 0, err
    assert json.loads(out)["schema"] == JSON_SCHEMA


@pytest.mark.parametrize("args,kind,needle", [
    (["gains", "exo4", "--at", "1,2"], "RflError", "4 joints, got 2"),
    (["gains", "exo4", "--lambda1", "-1", "--lambda2", "1"], "DesignError", "positive definite"),
    (["info", "nosuch"], "SpecError", "no such bundled robot"),
    (["linearize", "exo4", "--model", "cubic"], "UsageError", "invalid choice"),
    (["check", "/nonexistent/folder"], "RflError", "no such folder"),
])
def test_errors_under_json_are_one_object_status_2(args, kind, needle):
    rc, out, err = run(*args, "--json")
    assert rc == 2
    d = json.loads(out)
    assert d["schema"] == JSON_SCHEMA and d["error"]["type"] == kind and needle in d["error"]["message"]
    assert err == ""


def test_generate_check_crosscheck_json(tmp_path):
    need_tool("gcc")
    rc, out, err = run("generate", "pendulum1", "--out", str(tmp_path), "--json")
    assert rc == 0, err
    g = json.loads(out)
    assert g["schema"] == JSON_SCHEMA and g["robot"] == "pendulum1" and "manifest.json" in g["files"]
    assert {f["function"] for f in g["functions"]} >= {"taylor_pd", "computed_torque"}
    assert next(f for f in g["functions"] if f["function"] == "taylor_pd")["flops"] > 0
    pkg = g["path"]
    rc, out, err = run("check", pkg, "--json")
    c = json.loads(out)
    assert rc == 0 and c["stale"] is False and c["packages"][0]["problems"] == []
    rc, out, err = run("crosscheck", pkg, "--samples", "20", "--json")
    x = json.loads(out)
    assert rc == 0 and x["ok"] is True and x["target"] == "host"
    assert {r["function"] for r in x["results"]} == {f["function"] for f in g["functions"]}
    assert all(r["ok"] and r["samples"] == 20 for r in x["results"])
    # a stale package: exit 1 and the problem in the JSON
    h = tmp_path / "pendulum1" / "rfl_pendulum1.h"
    h.write_text(h.read_text() + "\n")
    rc, out, err = run("check", pkg, "--json")
    c = json.loads(out)
    assert rc == 1 and c["stale"] is True and any("rfl_pendulum1.h" in p for p in c["packages"][0]["problems"])


def test_simulate_json_series_and_csv(tmp_path):
    path = tmp_path / "run.csv"
    rc, out, err = run("simulate", "exo4", "--reference", "sine:0.2,2", "--t-end", "1", "--json",
                       "--series-dt", "0.1", "--csv", str(path))
    assert rc == 0, err
    d = json.loads(out)
    assert d["schema"] == JSON_SCHEMA and d["joints"] == ["shoulder_1", "shoulder_2", "shoulder_3", "elbow"]
    s = d["series"]
    assert d["series_dt"] == pytest.approx(0.1) and len(s["t"]) == 10 and np.allclose(s["t"], np.arange(10) * 0.1)
    assert np.array(s["q"]).shape == (10, 4) and set(s) == {"t", "q_d", "q", "e", "tau_cmd", "tau"}
    # q_d = q_l + 0.2 sin(pi t) around the operating point [0, pi/2 + 0.1, 0, 0.1]
    q_l = np.array([0.0, np.pi / 2 + 0.1, 0.0, 0.1])
    assert np.allclose(np.array(s["q_d"]), q_l + 0.2 * np.sin(np.pi * np.array(s["t"]))[:, None])
    assert np.allclose(np.array(s["e"]), np.array(s["q_d"]) - np.array(s["q"]))
    with path.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:3] == ["t", "q_d_shoulder_1", "q_d_shoulder_2"] and "tau_elbow" in rows[0]
    assert len(rows) == 1 + 10 and len(rows[1]) == 1 + 5 * 4  # every --series-dt, as the JSON
    assert np.allclose([float(r[0]) for r in rows[1:]], s["t"], rtol=0, atol=1e-12)
    rc, out, err = run("simulate", "exo4", "--t-end", "0.01", "--series-dt", "-1")
    assert rc == 2 and "--series-dt" in err


def test_progress_is_silent_off_a_terminal_and_shown_when_asked():
    rc, out, err = run("simulate", "pendulum1", "--t-end", "0.5")  # stderr is a pipe here
    assert rc == 0 and err == ""
    rc, out, err = run("simulate", "pendulum1", "--t-end", "0.5", "--progress")
    assert rc == 0 and "simulate pendulum1" in err and "100%" in err
    rc, out, err = run("simulate", "pendulum1", "--t-end", "0.5", "--no-progress")
    assert err == ""


def test_ambient_progress_counts_inner_work():
    from rfl_codegen import progress

    with progress.ambient(3, "outer", flag=False) as bar:
        progress.advance(0.5)
        progress.advance(2.5)
        progress.advance(1.0)  # more than announced: the total grows, never over 100%
    assert bar.n == pytest.approx(4.0)
    progress.advance(1.0)  # no ambient bar: nothing happens
