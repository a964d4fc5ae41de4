"""Closed-loop simulation: integrator, hold, sensors, references, SIL against Python, the report."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from rfl_codegen import DesignError, load_robot
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.sim.metrics import mean_abs, mse
from rfl_codegen.sim.references import duffing, exo4_trajectory, from_csv, make_reference, setpoint
from rfl_codegen.sim.sensors import SensorConfig, preset, sensor_function
from rfl_codegen.sim.simulate import SimConfig, external_law, reference_grid, scaled_robot, simulate

from .conftest import need_tool


@pytest.fixture(scope="module")
def pend():
    return load_robot("pendulum1")


@pytest.fixture(scope="module")
def exo():
    return load_robot("exo4")


def zero_law(n):
    import casadi as ca

    xs = [ca.SX.sym(k, n) for k in ("q", "dq", "q_d", "dq_d", "ddq_d")]
    return ca.Function("zero", xs, [ca.SX.zeros(n, 1)])


def test_rk4_matches_an_independent_ode_solver(pend):
    """Free pendulum from q = 1: against scipy's DOP853 on 0.1852 ddq + 0.019 dq + 2.6 sin q = 0."""
    cfg = SimConfig(t_end=2.0, dt=1e-3, q0=[1.0], dq0=[0.0], saturate=False)
    ref = setpoint(reference_grid(cfg), 0.0, 1)
    r = simulate(pend, zero_law(1), ref, cfg)
    sol = scipy.integrate.solve_ivp(lambda t, x: [x[1], -(0.019 * x[1] + 2.6 * np.sin(x[0])) / 0.1852], (0, 2),
                                    [1.0, 0.0], method="DOP853", t_eval=r.t, rtol=1e-12, atol=1e-12)
    err = np.abs(r.q[:, 0] - sol.y[0]).max()
    assert err < 1e-9
    # fourth order: halving dt divides the error by about 16
    cfg2 = SimConfig(t_end=2.0, dt=2e-2, q0=[1.0], dq0=[0.0], saturate=False)
    cfg3 = SimConfig(t_end=2.0, dt=1e-2, Ts=2e-2, q0=[1.0], dq0=[0.0], saturate=False)
    r2 = simulate(pend, zero_law(1), setpoint(reference_grid(cfg2), 0.0, 1), cfg2)
    r3 = simulate(pend, zero_law(1), setpoint(reference_grid(cfg3), 0.0, 1), cfg3)
    ref2 = scipy.integrate.solve_ivp(lambda t, x: [x[1], -(0.019 * x[1] + 2.6 * np.sin(x[0])) / 0.1852], (0, 2),
                                     [1.0, 0.0], method="DOP853", t_eval=r2.t, rtol=1e-12, atol=1e-12).y[0]
    e2, e3 = np.abs(r2.q[:, 0] - ref2).max(), np.abs(r3.q[:, 0] - ref2).max()
    assert 10 < e2 / e3 < 22


def test_zero_order_hold_against_a_manual_loop(pend):
    """Ts = 20 dt: the torque is computed once per period and held; compare with scipy integrating each period."""
    d = make_design(pend)
    law = controller_function(d, "taylor_pd")
    cfg = SimConfig(t_end=0.5, dt=5e-4, Ts=1e-2, q0=[0.0], dq0=[0.0], saturate=False)
    ref = setpoint(reference_grid(cfg), 0.5, 1)
    r = simulate(pend, law, ref, cfg)
    x = np.array([0.0, 0.0])
    for k in range(len(r.t)):
        assert abs(x[0] - r.q[k, 0]) < 1e-8
        u = float(law([x[0]], [x[1]], [0.5], [0.0], [0.0]))
        assert abs(u - r.tau[k, 0]) < 1e-6
        sol = scipy.integrate.solve_ivp(lambda t, z, u=u: [z[1], (u - 0.019 * z[1] - 2.6 * np.sin(z[0])) / 0.1852],
                                        (0, 1e-2), x, method="DOP853", rtol=1e-12, atol=1e-13)
        x = sol.y[:, -1]


def test_sensor_models():
    Ts = 1e-3
    cfg = SensorConfig(encoder_counts=10000, position_lowpass=50.0, velocity="true", velocity_lowpass=50.0)
    f = sensor_function(cfg, 1, Ts, [True])
    # encoder: multiples of 2 pi / 10000
    qm, _, _ = f([0.123456], [0.0], [0.123456, 0.12345, 0.0, 0.0])
    raw = float(np.round(0.123456 / (2 * np.pi / 10000)) * 2 * np.pi / 10000)
    # low-pass output after one step from a settled state equals the Tustin recursion
    al, be = (2 - 50 * Ts) / (2 + 50 * Ts), 50 * Ts / (2 + 50 * Ts)
    assert float(qm) == pytest.approx(al * 0.123456 + be * (raw + 0.12345), rel=1e-14)
    # the Tustin low-pass equals scipy's bilinear discretisation of 50/(s+50)
    b, a = scipy.signal.bilinear([50.0], [1.0, 50.0], fs=1 / Ts)
    cfg2 = SensorConfig(velocity="true", velocity_lowpass=50.0)
    f2 = sensor_function(cfg2, 1, Ts, [True])
    u = np.sin(np.linspace(0, 20, 400))
    s = [0.0, 0.0]
    ys = []
    for uk in u:
        _, y, s = f2([0.0], [uk], s)
        ys.append(float(y))
        s = np.array(s).ravel()
    assert np.allclose(ys, scipy.signal.lfilter(b, a, u), atol=1e-12)
    # the velocity estimate 300 s/(s+300) then 500/(s+500) of a ramp converges to its slope
    f3 = sensor_function(preset("exo4"), 1, Ts, [True])
    s = np.array([0.0, 0.0, 0.0, 0.0])
    for k in range(2000):
        _, v, s = f3([0.7 * k * Ts], [0.0], s)
        s = np.array(s).ravel()
    assert float(v) == pytest.approx(0.7, rel=1e-6)


def test_saturation_and_mismatch(pend):
    d = make_design(pend)
    cfg = SimConfig(t_end=0.2, q0=[0.0], dq0=[0.0])
    ref = setpoint(reference_grid(cfg), 11.0, 1)  # 11 rad away: Kp e = 175 > 120
    r = simulate(pend, controller_function(d, "taylor_pd"), ref, cfg)
    assert np.abs(r.tau).max() <= 120.0 and np.abs(r.tau_cmd).max() > 120.0
    heavy = scaled_robot(pend, 1.2)
    assert heavy.mass_matrix([0.3])[0, 0] == pytest.approx(1.2 * 0.1852, rel=1e-12)
    assert heavy.gravity_torque([0.3])[0] == pytest.approx(1.2 * 2.6 * np.sin(0.3), rel=1e-12)
    with pytest.raises(DesignError):
        scaled_robot(pend, -1)


def test_references(tmp_path):
    t = np.arange(0, 5, 1e-3)
    for ref in (duffing(t), exo4_trajectory(t)):
        assert np.allclose(np.gradient(ref.q_d, t, axis=0)[5:-5], ref.dq_d[5:-5], atol=2e-3 * np.abs(ref.dq_d).max())
        assert np.allclose(np.gradient(ref.dq_d, t, axis=0)[5:-5], ref.ddq_d[5:-5], atol=5e-3 * np.abs(ref.ddq_d).max())
    e = exo4_trajectory(np.array([0.0]))
    assert np.allclose(e.q_d[0], [0.0, np.pi / 2 - 0.4, -0.2, 0.55])
    p = tmp_path / "ref.csv"
    tt = np.linspace(0, 2, 201)
    p.write_text("t,q1,q2\n" + "".join(f"{a},{np.sin(a)},{a * a}\n" for a in tt))
    r = from_csv(p, t[:2000], 2)
    assert np.allclose(r.q_d[:, 0], np.sin(t[:2000]), atol=1e-4)
    # linear interpolation: the derivative is piecewise constant, exact to the CSV spacing (0.01 s)
    assert np.allclose(r.dq_d[100:-100, 1], 2 * t[100:1900], atol=0.0101)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,q1\n0,1\n0,2\n")
    with pytest.raises(DesignError, match="increase strictly"):
        from_csv(bad, t, 1)
    bad.write_text("t,x\n0,1\n")
    with pytest.raises(DesignError, match="missing column"):
        from_csv(bad, t, 1)
    bad.write_text("t,q1\n0,abc\n")
    with pytest.raises(DesignError, match="line 2, column q1"):
        from_csv(bad, t, 1)
    with pytest.raises(DesignError, match="1-DOF"):
        make_reference("duffing", t, 4)


def test_metrics_match_their_definitions():
    t = np.arange(10.0)
    e = np.arange(20.0).reshape(10, 2)
    assert np.allclose(mse(e, t), 100 * np.mean(e**2, axis=0))
    assert np.allclose(mse(e, t, k=1.0, last=4.0), np.mean(e[6:] ** 2, axis=0))
    assert np.allclose(mean_abs(-e, t, last=2.0), np.mean(e[8:], axis=0))


@pytest.mark.parametrize("name,refname,sensors", [("pendulum1", "duffing", "pendulum"), ("exo4", "exo4", "exo4")])
def test_software_in_the_loop_equals_python(tmp_path, name, refname, sensors):
    need_tool("gcc")
    from rfl_codegen.codegen.build import CLibrary, compile_shared, load_manifest
    from rfl_codegen.codegen.emit import GenOptions, generate

    robot = load_robot(name)
    d = make_design(robot)
    cfg = SimConfig(t_end=0.3, sensors=preset(sensors), Ts=2e-4)
    ref = make_reference(refname, reference_grid(cfg), robot.n)
    for ctrl in ("taylor_pd", "computed_torque"):
        py = simulate(robot, controller_function(d, ctrl), ref, cfg)
        _, pkg = generate(d, tmp_path / ctrl, GenOptions(controllers=(ctrl,), plant=False))
        sil = simulate(robot, external_law(pkg, tmp_path / f"ext_{ctrl}", ctrl), ref, cfg, mode="sil")
        lib = CLibrary(compile_shared(pkg, tmp_path / f"b_{ctrl}"), load_manifest(pkg))
        api = simulate(robot, None, ref, cfg, mode="sil-api", clib=lib, c_name=ctrl)
        for other in (sil, api):
            assert np.abs(other.q - py.q).max() <= 1e-9
            assert np.abs(other.tau - py.tau).max() <= 1e-9 * max(1.0, np.abs(py.tau).max())
        assert np.all(api.status == 0)
        # float: reported, not hidden -- and small
        _, fpkg = generate(d, tmp_path / f"f_{ctrl}", GenOptions(precision="float", controllers=(ctrl,), plant=False))
        flib = CLibrary(compile_shared(fpkg, tmp_path / f"fb_{ctrl}"), load_manifest(fpkg))
        fl = simulate(robot, None, ref, cfg, mode="sil-api", clib=flib, c_name=ctrl)
        diff = np.abs(fl.q - py.q).max()
        print(f"{name} {ctrl}: float SIL vs double Python, max |q| difference {diff:.3e} rad")
        assert 0 < diff < 1e-3


def test_simulate_cli_json_and_errors(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", "simulate", "exo4", "--reference", "exo4", "--sensors",
                        "exo4", "--t-end", "1", "--window", "0.5", "--json", "--plot", str(tmp_path / "p.png")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["mode"] == "python" and len(d["mse"]) == 4 and d["wall_time_s"] > 0
    assert (tmp_path / "p.png").stat().st_size > 1000
    for args, needle in ((["--reference", "duffing"], "1-DOF"), (["--controller", "pid"], "unknown 'pid'"),
                         (["--sensors", "radar"], "unknown preset"), (["--ts", "0.00015"], "whole multiple")):
        r = subprocess.run([sys.executable, "-m", "rfl_codegen", "simulate", "exo4", "--t-end", "0.1", *args],
                           capture_output=True, text=True)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


@pytest.mark.xdist_group("exo4_certificate")
def test_reproduce_report(tmp_path, exo4_paper_certificate):
    from rfl_codegen import progress
    from rfl_codegen.cli.sim import REPRODUCE_RUNS
    from rfl_codegen.report.reproduce import reproduce

    d, tc = exo4_paper_certificate  # the report's certificate, computed once for this and tests/test_orbit.py
    with pytest.raises(ValueError, match="not the report's"):  # one of another start set: refused, nothing written
        reproduce(tmp_path / "x", t_pend=0.1, t_set=0.1, t_exo=0.1, certificate=dataclasses.replace(
            tc, starts=dataclasses.replace(tc.starts, kind="reference")))
    assert not (tmp_path / "x").exists()
    with progress.ambient(REPRODUCE_RUNS, "reproduce", flag=False) as bar:
        path = reproduce(tmp_path, t_pend=3.0, t_set=3.0, t_exo=13.0, certificate=tc)
    assert bar.n == pytest.approx(REPRODUCE_RUNS)  # the progress bar's length is the number of simulations
    text = path.read_text()
    for needle in ("Table 1", "Table 2", "Table 3", "Table 6", "Table 7", "Fig. 2(a)", "Fig. 4", "Fig. 5",
                   "set-point", "certificate", "18.52"):
        assert needle in text, needle
    for png in ("fig2a_pendulum_tracking.png", "fig2b_pendulum_setpoint.png", "fig4_exo4_tracking.png",
                "fig5_exo4_mae.png", "fig_setpoint_linearization.png"):
        assert (tmp_path / png).stat().st_size > 5000
    assert "OUTSIDE" not in text
