"""The CLI: JSON output, readable text, one-line errors with status 2, help with examples."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rfl_codegen.cli import EXAMPLES, build_parser, main


def run(*args):
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", *args], capture_output=True, text=True)
    return r.returncode, r.stdout, r.stderr


def test_info_json_matches_api():
    rc, out, err = run("info", "exo4", "--at", "operating_point", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["n"] == 4 and [j["name"] for j in d["joints"]][0] == "shoulder_1"
    from rfl_codegen import load_robot

    e = load_robot("exo4")
    q = e.configuration("operating_point")
    assert np.allclose(d["at"]["M"], e.mass_matrix(q))
    assert np.allclose(d["at"]["G"], e.gravity_torque(q))


def test_info_text_has_units_and_aligned_matrix():
    rc, out, _ = run("info", "pendulum1", "--at", "0.5")
    assert rc == 0
    assert "M(q)  [kg m^2]" in out and "G(q)  [N m]" in out
    assert "1.24651" in out  # 2.6 sin(0.5) = 1.246513...


def test_linearize_and_gains_json():
    rc, out, err = run("gains", "pendulum1", "--at", "operating_point", "--lambda1", "20", "--lambda2", "100",
                       "--model", "gravity", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["Kp"] == [[pytest.approx(15.92)]] and d["Kd"] == [[pytest.approx(3.704)]]
    rc, out, _ = run("linearize", "exo4", "--json")
    d = json.loads(out)
    assert d["model"] == "taylor" and len(d["B0"]) == 4 and d["operating_point"]["name"] == "operating_point"


def test_analyze_json_says_estimate():
    """The sampled remainder search stays an estimate beside the certificate's rigorous bound."""
    rc, out, err = run("analyze", "pendulum1", "--region", "q=0.5,dq=1,ddq=5", "--samples", "256", "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["verdict"] == "certified"
    assert d["remainder"]["sampled"]["kind"] == "estimate"
    assert d["certificate"]["riccati"]["exists"] is True
    assert d["certificate"]["bounds"]["mu2_l1"]["value"] > 0
    rc, out, _ = run("analyze", "pendulum1", "--samples", "256")
    assert "estimate" in out and "Theorem 1" in out and "not valid" in out


@pytest.mark.parametrize(
    "args,needle",
    [
        (["info", "nosuch"], "no such bundled robot"),
        (["gains", "exo4", "--at", "1,2"], "4 joints, got 2"),
        (["gains", "exo4", "--at", "nowhere"], "no configuration named 'nowhere'"),
        (["gains", "exo4", "--lambda1", "1,x", "--lambda2", "1"], "comma-separated numbers"),
        (["gains", "exo4", "--lambda1", "1"], "--lambda1 and --lambda2 go together"),
        (["gains", "exo4", "--lambda1", "-1", "--lambda2", "1"], "positive definite"),
        (["gains", "exo4", "--omega", "1", "--lambda1", "1", "--lambda2", "1"], "not both"),
        (["analyze", "exo4", "--region", "z=1"], "unknown key 'z'"),
        (["linearize", "exo4", "--model", "cubic"], "invalid choice"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_errors_are_one_line_status_2(args, needle):
    rc, out, err = run(*args)
    assert rc == 2
    assert needle in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_every_command_has_help_and_example(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert set(sub.choices) <= set(EXAMPLES)
    for name, p in sub.choices.items():
        assert p.description, name
        assert EXAMPLES[name] in (p.epilog or ""), name
        assert EXAMPLES[name].startswith(f"rfl-codegen {name} ")


def test_examples_in_help_run(tmp_path, monkeypatch):
    """The examples printed in --help work (those that do not need generated files)."""
    monkeypatch.chdir(tmp_path)
    for name in ("info", "linearize", "gains"):
        argv = EXAMPLES[name].split()[1:]
        assert main(argv) == 0, name


def test_wheel_ships_the_templates(tmp_path):
    """The design keeps templates/ at top level: an installed wheel must still find them."""
    import zipfile

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(root)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.fail(f"pip wheel failed: {r.stderr[-2000:]}")
    wheel = next(tmp_path.glob("rfl_codegen-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for t in ("c/api.h.jinja2", "c/api.c.jinja2", "c/casadi.c.jinja2", "firmware/startup.c.jinja2",
              "firmware/mps2_an386.ld", "build/CMakeLists.txt.jinja2", "c/bench.c.jinja2",
              "cpp/pinocchio_bench.cpp.jinja2", "firmware/bench_main.c.jinja2", "c/vectors_main.c.jinja2"):
        assert f"rfl_codegen/templates/{t}" in names, t
    assert "rfl_codegen/robots/exo4.toml" in names and "rfl_codegen/robots/paper.json" in names
    # and from an unpacked copy (not the source tree) the generator finds them
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import rfl_codegen.codegen.templates as t, sys; p = t.templates_dir(); "
            "assert str(p).startswith(sys.argv[1]), p; print(p)")
    r = subprocess.run([sys.executable, "-c", code, str(site)], capture_output=True, text=True,
                       env={**__import__("os").environ, "PYTHONPATH": str(site)}, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
