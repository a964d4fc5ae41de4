"""Issue 21: the newer commands under awkward input.  One test per silent wrong answer (items 2-6; each
fails on the code before the fix), the traceback classes, and the corpus of awkward inputs
(``tests/awkward_corpus.py``) run against every command."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil

import numpy as np
import pytest

from rfl_codegen.cli import main
from rfl_codegen.errors import DesignError, RflError

from .conftest import need_tool


@pytest.fixture
def cli(capsys):
    def go(*args):
        capsys.readouterr()
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:
            rc = exc.code
        return rc, *capsys.readouterr()

    return go


def one_line(rc, err, needle):
    assert rc == 2, err
    assert needle in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def write_csv(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


# ---------------------------------------------------------------- item 2: a sweep's identity is what it reads


def _campaign(reference, samples=2):
    from rfl_codegen.control.design import make_design
    from rfl_codegen.model import load_robot
    from rfl_codegen.sim import sweep as sw

    d = make_design(load_robot("pendulum1"), None, [20.0], [100.0])
    return sw.prepare(d, ["taylor_pd"], sw.SweepUncertainty(mass=0.2), samples, 0, reference=reference,
                      sensors="ideal", t_end=0.02, dt=1e-3)


def test_sweep_does_not_resume_after_its_csv_reference_changed(tmp_path, monkeypatch):
    """A reference CSV edited in place, or the same relative name read from another folder, is another
    campaign: refused (its sweep.json differs), never resumed from the stale rows."""
    from rfl_codegen.sim import sweep as sw

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    write_csv(a / "ref.csv", ["t", "q1"], [[0, 0.1], [1, 0.2]])
    write_csv(b / "ref.csv", ["t", "q1"], [[0, 0.5], [1, 0.9]])
    out = tmp_path / "out"
    monkeypatch.chdir(a)
    first = sw.run_sweep(*_campaign("csv:ref.csv"), out, workers=1)
    assert first.ran == 2
    # the same name from another folder: other samples of q_d, the rows of the first are stale
    monkeypatch.chdir(b)
    with pytest.raises(DesignError, match="different sweep"):
        sw.run_sweep(*_campaign("csv:ref.csv"), out, workers=1)
    # edited in place
    monkeypatch.chdir(a)
    write_csv(a / "ref.csv", ["t", "q1"], [[0, 0.1], [1, 0.3]])
    with pytest.raises(DesignError, match="different sweep"):
        sw.run_sweep(*_campaign("csv:ref.csv"), out, workers=1)
    # unchanged content: resumed, nothing rerun
    write_csv(a / "ref.csv", ["t", "q1"], [[0, 0.1], [1, 0.2]])
    again = sw.run_sweep(*_campaign("csv:ref.csv"), out, workers=1)
    assert again.ran == 0 and again.rows == first.rows


# ---------------------------------------------------------------- item 3: every reference value finite


@pytest.mark.parametrize("header,rows,needle", [
    (["t", "q1", "dq1"], [[0, 0.1, "nan"], [1, 0.2, 0.1]], "column dq1"),
    (["t", "q1", "dq1", "ddq1"], [[0, 0.1, 0, 0], [1, 0.2, 0.1, "inf"]], "column ddq1"),
    (["t", "q1", "ddq1"], [[0, 0.1, "-inf"], [1, 0.2, 0.0]], "column ddq1"),
    (["t", "q1", "dq1"], [[0, 0.1, 1e300], [1, 0.2, 0.1]], "beyond any joint"),
])
def test_csv_reference_with_a_non_finite_derivative_is_refused(tmp_path, cli, header, rows, needle):
    from rfl_codegen.sim.references import make_reference

    p = write_csv(tmp_path / "ref.csv", header, rows)
    with pytest.raises(DesignError, match=needle):
        make_reference(f"csv:{p}", np.arange(0, 0.05, 1e-3), 1)
    rc, out, err = cli("simulate", "pendulum1", "--reference", f"csv:{p}", "--t-end", "0.05", "--dt", "1e-3")
    one_line(rc, err, needle)
    assert out == ""


@pytest.mark.parametrize("ref", ["sine:1e300,1", "sine:0.1,1e-300", "setpoint:1e300"])
def test_every_reference_form_is_checked_for_finite_values(ref):
    from rfl_codegen.sim.references import make_reference

    with pytest.raises(DesignError, match="not finite|beyond any joint"):
        make_reference(ref, np.arange(0, 0.05, 1e-3), 1, q_l=[0.0])


# ---------------------------------------------------------------- item 4: crosscheck verifies the package


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    need_tool("gcc")
    out = tmp_path_factory.mktemp("pkg")
    assert main(["generate", "pendulum1", "--out", str(out), "--functions", "taylor_pd,computed_torque"]) == 0
    return out / "pendulum1"


def _copy(package, tmp_path):
    dst = tmp_path / "pendulum1"
    shutil.copytree(package, dst)
    return dst, json.loads((dst / "manifest.json").read_text())


def _rehash(pkg, man, name):
    man["files"][name] = hashlib.sha256((pkg / name).read_bytes()).hexdigest()


@pytest.mark.parametrize("rehash", [False, True], ids=["manifest-hash-stale", "manifest-hash-updated"])
def test_crosscheck_refuses_an_edited_package_whose_manifest_drops_the_function(package, tmp_path, cli, rehash):
    """computed_torque's C edited to return twice the torque and dropped from the manifest: the old
    crosscheck compared only what the manifest listed and passed."""
    pkg, man = _copy(package, tmp_path)
    src = pkg / "rfl_pendulum1.c"
    text = src.read_text()
    marker = "int rfl_pendulum1_computed_torque_r("
    assert marker in text
    head, tail = text.split(marker, 1)
    body, rest = tail.split("\n}\n", 1)
    assert "return status;" in body
    body = body.replace("return status;", "tau[0] *= 2; return status;")
    src.write_text(head + marker + body + "\n}\n" + rest)
    del man["functions"]["computed_torque"]
    if rehash:
        _rehash(pkg, man, "rfl_pendulum1.c")
    (pkg / "manifest.json").write_text(json.dumps(man))
    rc, out, err = cli("crosscheck", pkg, "--samples", "5")
    one_line(rc, err, "computed_torque, which the manifest does not list" if rehash else
             "rfl_pendulum1.c is not the file the manifest records")


def test_crosscheck_refuses_a_manifest_signature_unlike_its_header(package, tmp_path, cli):
    pkg, man = _copy(package, tmp_path)
    man["functions"]["taylor_pd"]["inputs"][0] = ["q", 3]
    (pkg / "manifest.json").write_text(json.dumps(man))
    rc, _, err = cli("crosscheck", pkg, "--samples", "5")
    one_line(rc, err, "signature of taylor_pd")


def test_crosscheck_of_the_untouched_package_passes(package, cli):
    rc, out, err = cli("crosscheck", package, "--samples", "20")
    assert rc == 0 and err == "", err
    assert out.count(" ok ") == 2, out


# ---------------------------------------------------------------- item 5: duplicate keys


@pytest.mark.parametrize("text", ["mass=0.1,mass=0.3", "payload=1,mass=0.1,payload=2", "mass=0.1, mass =0.1"])
def test_duplicate_uncertainty_keys_are_refused(text):
    from rfl_codegen.model.uncertain import parse_uncertainty
    from rfl_codegen.sim.sweep import parse_sweep_uncertainty

    with pytest.raises(DesignError, match="given twice"):
        parse_uncertainty(text)
    with pytest.raises(DesignError, match="given twice"):
        parse_sweep_uncertainty(text + ",viscous=0.1")
    with pytest.raises(DesignError, match="given twice"):
        parse_sweep_uncertainty("viscous=0.1,viscous=0.2")


@pytest.mark.parametrize("args", [["--uncertainty", "mass=0.1,mass=0.3"], ["--region", "q=0.1,dq=1,q=0.2"]])
def test_duplicate_keys_on_the_command_line_are_one_line(cli, args):
    rc, out, err = cli("analyze", "pendulum1", "--budget", "1", *args)
    one_line(rc, err, "given twice")


# ---------------------------------------------------------------- item 6: resumed rows keep their format


def test_resumed_runs_csv_has_the_format_of_a_fresh_one(tmp_path):
    from rfl_codegen.sim import sweep as sw

    campaign = _campaign("setpoint:0.3", samples=3)
    fresh = tmp_path / "fresh"
    sw.run_sweep(*campaign, fresh, workers=1)
    lines = (fresh / "runs.csv").read_text().splitlines(keepends=True)
    assert len(lines) == 4
    resumed = tmp_path / "resumed"
    sw.run_sweep(*campaign, resumed, workers=1)
    (resumed / "runs.csv").write_text("".join(lines[:2]) + lines[2][:10])  # interrupted: one row and a torn line
    res = sw.run_sweep(*campaign, resumed, workers=1)
    assert res.ran == 2
    assert sorted((resumed / "runs.csv").read_text().splitlines()) == sorted(x.rstrip("\n") for x in lines)
    # a reader that works on a fresh file works on the resumed one: integer columns are integers
    for path in (fresh, resumed):
        for row in csv.DictReader(open(path / "runs.csv")):
            int(row["sample"]), int(row["periods"]), int(row["diverged"])


# ---------------------------------------------------------------- sweeps: lock, all diverged, nothing half-written


def test_a_second_sweep_into_the_same_folder_is_refused(tmp_path):
    fcntl = pytest.importorskip("fcntl")
    from rfl_codegen.sim import sweep as sw

    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".sweep.lock", "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running sweep holds it
        with pytest.raises(DesignError, match="another sweep is running"):
            sw.run_sweep(*_campaign("setpoint:0.3", samples=1), out, workers=1)
    assert not (out / "runs.csv").exists()
    assert sw.run_sweep(*_campaign("setpoint:0.3", samples=1), out, workers=1).ran == 1


def test_a_sweep_in_which_every_run_diverges_writes_its_summary_and_figure(tmp_path, cli):
    out = tmp_path / "out"
    # a controller period of 1e-2 s with Lambda1 = 2e4, no saturation, a moving reference: every run blows up
    rc, stdout, err = cli("sweep", "pendulum1", "--controllers", "taylor_pd", "--samples", "2", "--t-end", "1",
                          "--dt", "1e-2", "--lambda1", "2e4", "--lambda2", "1e8", "--no-certificate", "--workers", "1",
                          "--no-saturate", "--reference", "sine:0.3,0.5", "--out", out, "--json")
    assert rc == 0 and err == "", err
    doc = json.loads(stdout)
    assert doc["summary"]["taylor_pd"]["diverged"] == 2
    assert (out / "errors.png").stat().st_size > 0
    assert json.loads((out / "summary.json").read_text())["summary"]["taylor_pd"]["diverged"] == 2


@pytest.mark.parametrize("args,needle", [
    (["--reference", "csv:MISSING"], "file not found"),
    (["--reference", "setpoint:nan"], "finite"),
    (["--uncertainty", "mass=0.1,mass=0.2"], "given twice"),
    (["--samples", "100000000"], "--samples: at most"),
    (["--workers", "100000"], "--workers: at most"),
    (["--sensors", "nope"], "nope"),
])
def test_sweep_input_errors_write_nothing(tmp_path, cli, args, needle):
    out = tmp_path / "out"
    args = [a.replace("MISSING", str(tmp_path / "none.csv")) for a in args]
    rc, _, err = cli("sweep", "pendulum1", "--samples", "2", "--t-end", "0.01", "--no-certificate", *args, "--out", out)
    one_line(rc, err, needle)
    assert not out.exists()


# ---------------------------------------------------------------- files: encoding, depth, length


@pytest.mark.parametrize("content,needle", [
    (b"schema = 1\nname = '\xff'\n", "not UTF-8"),
    (("schema = 1\nx = " + "[" * 50000 + "]" * 50000 + "\n").encode(), "nested deeper than"),
    (("schema = 1\nname = '" + "a" * 100000 + "'\n").encode(), "a string of 100000 characters"),
    (("robot = 'pendulum1'\n[design]\nat = " + "[" * 5000 + "]" * 5000 + "\n").encode(), "nested deeper than"),
])
def test_spec_and_design_file_limits(tmp_path, cli, content, needle):
    p = tmp_path / "x.toml"
    p.write_bytes(content)
    rc, _, err = cli("info", p)
    one_line(rc, err, needle)


@pytest.mark.parametrize("content,needle", [
    ("[" * 100000 + "]" * 100000, "nested deeper than"),
    (b'{"a": "\xff"}', "not UTF-8"),
    ('{"files": NaN}', "not valid JSON"),
])
def test_manifest_limits(package, tmp_path, cli, content, needle):
    pkg, _ = _copy(package, tmp_path)
    (pkg / "manifest.json").write_bytes(content if isinstance(content, bytes) else content.encode())
    for cmd in ("check", "crosscheck"):
        rc, _, err = cli(cmd, pkg)
        one_line(rc, err, needle)


def test_a_sweep_json_nested_deep_is_another_sweep(tmp_path):
    from rfl_codegen.sim import sweep as sw

    out = tmp_path / "out"
    out.mkdir()
    (out / "sweep.json").write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(DesignError, match="different sweep"):
        sw.run_sweep(*_campaign("setpoint:0.3", samples=1), out, workers=1)


# ---------------------------------------------------------------- options


@pytest.mark.parametrize("cmd,args,needle", [
    ("analyze", ["--samples", "1000000000000"], "--samples: at most"),
    ("analyze", ["--T", "1e-300"], "--T: must be >="),
    ("analyze", ["--e0", "1e300"], "--e0: 1e+300 is beyond any joint"),
    ("analyze", ["--at", "1e300"], "--at: 1e+300 is beyond any joint"),
    ("simulate", ["--series-dt", "inf", "--json"], "--series-dt"),
    ("simulate", ["--t-end", "1e300"], "--t-end: at most"),
    ("simulate", ["--dt", "1e-300"], "--dt: must be >="),
    ("crosscheck", ["--samples", "1000000000000"], "--samples: at most"),
])
def test_numeric_option_bounds(cli, cmd, args, needle, tmp_path):
    rc, out, err = cli(cmd, "pendulum1", *args)  # refused at parsing, before crosscheck looks for DIR
    if "--json" in args:
        assert rc == 2 and err == ""
        doc = json.loads(out)
        assert needle in doc["error"]["message"]
    else:
        one_line(rc, err, needle)


@pytest.mark.parametrize("prefix,needle", [("_x", "starts with an underscore"), ("a__b", "two underscores"),
                                           ("ab_", "ends with an underscore")])
def test_prefix_that_casadi_refuses(cli, tmp_path, prefix, needle):
    rc, _, err = cli("generate", "pendulum1", "--out", tmp_path / "o", "--prefix", prefix)
    one_line(rc, err, needle)
    assert not (tmp_path / "o").exists()


def test_scheduler_that_is_not_dask_is_one_line_within_the_timeout():
    import socket
    import threading
    import time

    from rfl_codegen.sim.sweep import connect

    pytest.importorskip("distributed")
    for reply in (b"", b"HTTP/1.1 200 OK\r\n\r\n"):
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        conns = []

        def serve(srv=srv, reply=reply, conns=conns):
            c, _ = srv.accept()
            conns.append(c)
            if reply:
                c.sendall(reply)

        threading.Thread(target=serve, daemon=True).start()
        t0 = time.monotonic()
        with pytest.raises(RflError, match="not a Dask scheduler"):
            connect(f"tcp://127.0.0.1:{srv.getsockname()[1]}", timeout=1.0)
        assert time.monotonic() - t0 < 5
        for c in conns:
            c.close()
        srv.close()


# ---------------------------------------------------------------- the corpus


def test_awkward_corpus(tmp_path):
    """Every case of tests/awkward_corpus.py: the documented result or one line and exit 2 (one JSON
    object under --json), no traceback, nothing half-written."""
    from . import awkward_corpus

    failures = awkward_corpus.run_all(tmp_path)
    assert not failures, "\n".join(failures)
