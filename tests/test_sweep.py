"""rfl-codegen sweep: sampling, determinism over worker counts and a Dask cluster, resume, the certificate, bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.control.design import make_design
from rfl_codegen.errors import DesignError
from rfl_codegen.sim import sweep as sw

from .conftest import need_tool


@pytest.fixture(scope="module")
def campaign():
    need_tool("gcc")
    d = make_design(load_robot("pendulum1"))
    unc = sw.parse_sweep_uncertainty("mass=0.2,payload=0.3,viscous=0.05")
    return d, sw.prepare(d, ["taylor_pd", "computed_torque"], unc, 6, 11, reference="setpoint:0.5",
                         sensors="pendulum", t_end=0.5)


def test_samples_fill_the_box_with_the_uncertainty_meaning():
    unc = sw.parse_sweep_uncertainty("mass=0.2,payload=0.5,viscous=0.05")
    for method in sw.METHODS:
        P = sw.sample_params(4, unc, 100, 3, method)
        assert P.shape == (100, 9)
        assert np.all((P[:, :4] >= 0.8) & (P[:, :4] <= 1.2)) and np.ptp(P[:, :4]) > 0.35
        assert np.all((P[:, 4] >= 0) & (P[:, 4] <= 0.5)) and np.all((P[:, 5:] >= 0) & (P[:, 5:] <= 0.05))
        np.testing.assert_array_equal(P, sw.sample_params(4, unc, 100, 3, method))
        assert not np.array_equal(P, sw.sample_params(4, unc, 100, 4, method))
    # Sobol: a longer campaign extends a shorter one of the same seed
    np.testing.assert_array_equal(sw.sample_params(2, unc, 16, 5)[:8], sw.sample_params(2, unc, 8, 5))
    # mass and payload are analyze's Uncertainty
    assert sw.parse_sweep_uncertainty("mass=0.1,payload=2").certified_part == \
        __import__("rfl_codegen.model.uncertain", fromlist=["parse_uncertainty"]).parse_uncertainty("mass=0.1,payload=2")


@pytest.mark.parametrize("text", ["mass=0.2,foo=1", "mass=-0.1", "payload=-1", "viscous=-0.01", "mass=nan",
                                  "viscous=nan", "payload=nan", "viscous=inf", "mass=1.5", "mass"])
def test_bad_uncertainty_is_refused(text):
    with pytest.raises(DesignError):
        sw.parse_sweep_uncertainty(text)


def test_same_seed_same_results_whatever_the_workers(campaign, tmp_path):
    d, (spec, P, ctx) = campaign
    one = sw.run_sweep(spec, P, ctx, tmp_path / "w1", workers=1)
    two = sw.run_sweep(spec, P, ctx, tmp_path / "w2", workers=2, batch_size=1)
    assert one.where == "in-process" and two.where == "2 local processes"
    assert len(one.rows) == 12 and one.rows == two.rows
    assert (tmp_path / "w1" / "runs.csv").read_text().splitlines()[0] == ",".join(one.columns)
    assert sorted(sw.read_rows(tmp_path / "w2" / "runs.csv", two.columns)) == sorted(two.rows)
    # the rows are what the compiled loop measures: not all equal, finite, the parameters as sampled
    E = one.metric("taylor_pd", "max_e")
    assert np.all(np.isfinite(E)) and np.ptp(E) > 0
    np.testing.assert_array_equal(np.array([r[2:2 + 3] for r in one.rows if r[1] == "taylor_pd"]), P)


def test_dask_cluster_gives_the_same_results(campaign, tmp_path):
    distributed = pytest.importorskip("distributed")
    d, (spec, P, ctx) = campaign
    ref = sw.run_sweep(spec, P, ctx, tmp_path / "local", workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        client = sw.connect(cluster.scheduler_address)
        try:
            res = sw.run_sweep(spec, P, ctx, tmp_path / "dask", client=client, batch_size=2)
        finally:
            client.close()
        # the command line on the same cluster
        rc, so, se = _cli("sweep", "pendulum1", "--samples", "3", "--t-end", "0.2", "--no-certificate", "--json",
                          "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "cli"))
    assert res.where.startswith("dask tcp://127.0.0.1") and res.rows == ref.rows
    assert rc == 0, se
    js = json.loads(so)
    assert js["where"].startswith("dask tcp://127.0.0.1") and js["runs"] == 6


def test_a_restarted_sweep_resumes(campaign, tmp_path):
    d, (spec, P, ctx) = campaign
    full = sw.run_sweep(spec, P, ctx, tmp_path / "a", workers=1)
    out = tmp_path / "b"
    sw.run_sweep(spec, P, ctx, out, workers=1)
    lines = (out / "runs.csv").read_text().splitlines(keepends=True)
    (out / "runs.csv").write_text("".join(lines[:5]) + lines[5][:17])  # 4 rows and a torn line: killed mid-write
    again = sw.run_sweep(spec, P, ctx, out, workers=1)
    assert again.ran == 8 and again.rows == full.rows
    assert len(sw.read_rows(out / "runs.csv", again.columns)) == 12
    assert sw.run_sweep(spec, P, ctx, out, workers=1).ran == 0
    # another campaign into the same folder is refused
    other = sw.SweepSpec(**{**spec.__dict__, "seed": spec.seed + 1})
    with pytest.raises(DesignError, match="different sweep"):
        sw.run_sweep(other, P, ctx, out, workers=1)


def _cli(*args):
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", *args], capture_output=True, text=True, timeout=300)
    return r.returncode, r.stdout, r.stderr


def test_cli_campaign_inside_the_certificate(tmp_path):
    """A small campaign on the pendulum's set-point: the worst case is inside the certified bound for the same
    mass and payload box (ideal sensors, the certificate's own assumptions but sampling)."""
    need_tool("gcc")
    out = tmp_path / "sw"
    rc, so, se = _cli("sweep", "pendulum1", "--uncertainty", "mass=0.2", "--reference", "setpoint:0.5",
                      "--samples", "16", "--t-end", "2", "--seed", "1", "--workers", "2", "--out", str(out), "--json")
    assert rc == 0, se
    js = json.loads(so)
    assert js["schema"] == 1 and js["runs"] == 32
    for c in ("taylor_pd", "computed_torque"):
        s = js["summary"][c]
        assert s["diverged"] == 0 and s["certificate"]["verdict"] == "certified"
        assert s["certificate"]["inside"] and max(s["max_e_worst"]) < min(s["certificate"]["bound"])
    assert (out / "errors.png").stat().st_size > 10_000 and (out / "summary.json").exists()
    rc, so, se = _cli("sweep", "pendulum1", "--uncertainty", "mass=0.2", "--reference", "setpoint:0.5",
                      "--samples", "16", "--t-end", "2", "--seed", "1", "--out", str(out), "--no-certificate")
    assert rc == 0, se
    assert "0 run(s)" in so and "32 resumed" in so and "certified bound" in so


@pytest.mark.parametrize("args, msg", [
    (["--uncertainty", "mass=0.2,friction=1"], "unknown key 'friction'"),
    (["--uncertainty", "viscous=-0.05"], "viscous must be"),
    (["--uncertainty", "mass=nan"], "mass must be"),
    (["--uncertainty", "payload=-0.5"], "payload must be"),
    (["--samples", "0"], "--samples"),
    (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler: cannot reach"),
    (["--controllers", "taylor_pd,nope"], "unknown 'nope'"),
    (["--seed", "-1"], "--seed"),
])
def test_cli_bad_input_one_line_exit_2_nothing_written(tmp_path, args, msg):
    out = tmp_path / "never"
    rc, so, se = _cli("sweep", "pendulum1", "--samples", "4", "--t-end", "0.1", "--out", str(out), *args)
    assert rc == 2 and msg in se and len(se.strip().splitlines()) == 1 and so == "", se
    assert not out.exists()
