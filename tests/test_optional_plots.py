"""matplotlib and python-control are optional extras (``plots``, ``control``; issue 22's install size): a runtime
install has neither.  Every command that draws a figure says so in one line when matplotlib is missing (exit 2
before any work, or for ``sweep`` the campaign without its figure), and the runtime commands never import it.

"Missing" is simulated in a subprocess by ``sys.modules['matplotlib'] = None``, which makes every
``import matplotlib...`` raise ImportError as on an install without the extra (python-control imports
matplotlib, so it is missing with it)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

EXTRA_LINE = "needs matplotlib, which is not installed: pip install 'rfl_codegen[plots]'"

RUN = textwrap.dedent("""
    import json, sys
    if {block}:
        sys.modules["matplotlib"] = None  # as without the plots extra
    from rfl_codegen.cli import main
    rc = main({argv!r})
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("matplotlib", "control") and sys.modules[m])
    print("\\nLOADED=" + json.dumps(loaded))
    sys.exit(rc)
""")


def _cli(argv, block_matplotlib: bool, cwd):
    """(exit status, stdout without the last line, stderr, the matplotlib/control modules loaded by the end)."""
    r = subprocess.run([sys.executable, "-c", RUN.format(block=block_matplotlib, argv=[str(a) for a in argv])],
                       capture_output=True, text=True, cwd=cwd, timeout=600)
    out, _, last = r.stdout.rstrip("\n").rpartition("\n")
    assert last.startswith("LOADED="), r.stdout + r.stderr
    return r.returncode, out, r.stderr, json.loads(last[len("LOADED="):])


@pytest.mark.parametrize("argv,needs", [
    (["simulate", "pendulum1", "--t-end", "0.01", "--plot", "{d}/run.png"], "--plot"),
    (["simulate", "exo4", "--reference", "sine:0.1,1", "--t-end", "0.01", "--plot", "{d}/run.png", "--json"],
     "--plot"),
    (["reproduce", "--out", "{d}/reproduce"], "reproduce (its figures)"),
], ids=["simulate-plot", "simulate-plot-json", "reproduce"])
def test_a_plot_without_matplotlib_is_one_line_and_exit_2(tmp_path, argv, needs):
    argv = [a.format(d=tmp_path) for a in argv]
    rc, out, err, loaded = _cli(argv, True, tmp_path)
    assert rc == 2, out + err
    assert "Traceback" not in err and loaded == []
    message = f"{needs} {EXTRA_LINE}"
    if "--json" in argv:  # the error as the one JSON object on stdout
        assert json.loads(out)["error"]["message"] == message and err == ""
    else:
        assert err == f"rfl-codegen: error: {message}\n" and out == ""
    assert list(tmp_path.iterdir()) == [], "nothing is written"  # refused before any work


def test_sweep_without_matplotlib_runs_the_campaign_and_says_the_figure_is_not_drawn(tmp_path):
    out_dir = tmp_path / "sweep"
    rc, out, err, loaded = _cli(["sweep", "pendulum1", "--controllers", "taylor_pd", "--samples", "2", "--t-end",
                                 "0.05", "--no-certificate", "--workers", "1", "--out", out_dir], True, tmp_path)
    assert rc == 0, out + err
    assert loaded == [] and "Traceback" not in err
    assert err.strip().splitlines() == [f"rfl-codegen: warning: errors.png {EXTRA_LINE}; the sweep runs without "
                                        "its figure"]
    assert out.splitlines()[-1] == f"results: {out_dir / 'runs.csv'}; figure: not drawn (errors.png {EXTRA_LINE})"
    assert not (out_dir / "errors.png").exists()
    rows = (out_dir / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 2, rows  # header and the two runs: the results stand without the figure
    summary = json.loads((out_dir / "summary.json").read_text())["summary"]
    assert set(summary) == {"taylor_pd"}


def test_runtime_commands_never_import_matplotlib(tmp_path):
    """generate, crosscheck and simulate without --plot, with matplotlib installed: not imported (nor
    python-control, which would import it)."""
    outs = {}
    for argv in (["generate", "pendulum1", "--out", tmp_path / "gen"],
                 ["crosscheck", tmp_path / "gen" / "pendulum1", "--samples", "20", "--no-progress"],
                 ["simulate", "pendulum1", "--t-end", "0.01"]):
        rc, outs[argv[0]], err, loaded = _cli(argv, False, tmp_path)
        assert rc == 0, outs[argv[0]] + err
        assert loaded == [], (argv[0], loaded)
    functions = json.loads((tmp_path / "gen" / "pendulum1" / "manifest.json").read_text())["functions"]
    assert outs["crosscheck"].count("| ok ") == len(functions) >= 5, outs["crosscheck"]  # each compared, passed
    # and they run as well without it
    rc, out, err, loaded = _cli(["generate", "pendulum1", "--out", tmp_path / "gen2"], True, tmp_path)
    assert rc == 0 and loaded == [], out + err
    assert (tmp_path / "gen2" / "pendulum1" / "manifest.json").read_text() == \
        (tmp_path / "gen" / "pendulum1" / "manifest.json").read_text()


def test_require_matplotlib_and_the_python_control_bridge_without_their_extras(monkeypatch):
    import rfl_codegen as rfl
    from rfl_codegen.errors import RflError
    from rfl_codegen.report.plots import require_matplotlib

    require_matplotlib("--plot")  # installed here: no error
    gains = rfl.make_design(rfl.load_robot("pendulum1")).gains["taylor_pd"]
    assert (rfl.closed_loop_ss(gains).poles().real < 0).all()  # installed here: a python-control system
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(RflError, match=r"^--plot needs matplotlib, which is not installed: pip install "
                                       r"'rfl_codegen\[plots\]'$"):
        require_matplotlib("--plot")
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(RflError, match=r"^closed_loop_ss returns a python-control system, and python-control is "
                                       r"not installed: pip install 'rfl_codegen\[control\]'$"):
        rfl.closed_loop_ss(gains)
    with pytest.raises(RflError, match=r"^linear_model_ss returns a python-control system"):
        rfl.linear_model_ss(gains.lin)
