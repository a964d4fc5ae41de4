"""The sampled-data loop: simulate's computation delay, and the sampled-data tracking certificate
(rfl_codegen.certify.sampled) against scipy and against simulate."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.signal import cont2discrete

from rfl_codegen import load_robot
from rfl_codegen.certify import sampled as S
from rfl_codegen.certify.closed_loop import intended_AK
from rfl_codegen.certify.linear_bounds import l1_gain_matrix
from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.cli import main
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import parse_uncertainty, payload_robot
from rfl_codegen.sim.references import Reference, exo4_trajectory, make_reference
from rfl_codegen.sim.sensors import initial_sensor_state, preset, sensor_function
from rfl_codegen.sim.simulate import SimConfig, initial_loop_state, reference_grid, simulate

from .conftest import need_tool


@pytest.fixture(scope="module")
def pend():
    r = load_robot("pendulum1")
    return r, make_design(r, "operating_point", [20.0], [100.0])


@pytest.fixture(scope="module")
def exo():
    r = load_robot("exo4")
    return r, make_design(r)


def _law(d):
    return controller_function(d, "taylor_pd")


# ------------------------------------------------------------------ simulate: the computation delay


@pytest.mark.parametrize("sensors", ["pendulum", "exo4"])
def test_delay_applies_the_command_of_the_previous_sample(pend, sensors):
    """With delay 1, the command applied on [t_k, t_k+1) is the law at the readings of t_k-1 (t_0 for k = 0)."""
    robot, d = pend
    law = _law(d)
    cfg = SimConfig(t_end=0.05, Ts=2e-4, sensors=preset(sensors), delay=1, saturate=False)
    ref = make_reference("sine:0.3,1", reference_grid(cfg), 1, robot.name, q_l=d.q_l)
    r = simulate(robot, law, ref, cfg)
    u = np.array([np.array(law(r.q_meas[k], r.dq_meas[k], ref.q_d[k], ref.dq_d[k], ref.ddq_d[k])).ravel()
                  for k in range(r.t.size)])
    assert np.max(np.abs(r.tau_cmd[1:] - u[:-1])) < 1e-12
    assert np.max(np.abs(r.tau_cmd[0] - u[0])) < 1e-12
    assert np.array_equal(r.tau, r.tau_cmd)  # no saturation here: applied = commanded
    # and it is a different loop from the one without delay
    r0 = simulate(robot, law, ref, dataclasses.replace(cfg, delay=0))
    assert np.max(np.abs(r0.tau_cmd - u)) < 1e-12 or np.max(np.abs(r0.q - r.q)) > 0
    assert np.max(np.abs(r0.q - r.q)) > 1e-9


def test_delay_compiled_loop_equals_simulate(exo):
    """The compiled closed loop runs the same delayed loop (state: filters, then the delayed command)."""
    need_tool("gcc")
    from rfl_codegen.sim.compiled import compile_loop, nominal_params

    robot, d = exo
    law = _law(d)
    cfg = SimConfig(t_end=0.2, Ts=2e-4, sensors=preset("exo4"), delay=1)
    ref = make_reference("exo4", reference_grid(cfg), 4, robot.name)
    r = simulate(robot, law, ref, cfg)
    R = np.vstack([ref.q_d.T, ref.dq_d.T, ref.ddq_d.T])
    s0 = initial_loop_state(robot, cfg, ref.q_d[0], ref.dq_d[0], R[:, 0], lambda *a: np.array(law(*a)))
    assert s0.size == cfg.state_size(4) == preset("exo4").state_size(4) + 4
    run = compile_loop(robot, law, cfg).run(R, nominal_params(4), np.r_[ref.q_d[0], ref.dq_d[0]], s0, record=True)
    assert np.max(np.abs(run.out[:, :8] - np.c_[r.q, r.dq])) < 1e-9
    assert np.max(np.abs(run.out[:, 16:] - np.c_[r.tau_cmd, r.tau])) < 1e-9


def test_delay_option_checked():
    from rfl_codegen.errors import DesignError

    for bad in (-1, 1.5, True, 101):
        with pytest.raises(DesignError, match="delay"):
            SimConfig(t_end=1.0, delay=bad).steps()


def test_simulate_cli_delay(capsys):
    assert main(["simulate", "pendulum1", "--t-end", "0.02", "--sensors", "pendulum", "--delay", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["delay"] == 1


# ------------------------------------------------------------------ the linear loop


def test_zoh_against_scipy():
    n, Ts = 3, 1e-3
    Phi, Gam = S.zoh_double_integrator(n, Ts)
    Ac = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]])
    E = np.vstack([np.zeros((n, n)), np.eye(n)])
    Ad, Bd, *_ = cont2discrete((Ac, E, np.eye(2 * n), np.zeros((2 * n, n))), Ts, method="zoh")
    assert np.allclose(Phi, Ad, rtol=0, atol=1e-15) and np.allclose(Gam, Bd, rtol=0, atol=1e-15)
    # Van Loan: expm([[A, B], [0, 0]] Ts) = [[Phi, Gamma], [0, I]]
    Z = sla.expm(np.block([[Ac, E], [np.zeros((n, 3 * n))]]) * Ts)
    assert np.allclose(Z[:2 * n, :2 * n], Phi, atol=1e-15) and np.allclose(Z[:2 * n, 2 * n:], Gam, atol=1e-15)


@pytest.mark.parametrize("name", ["pendulum", "exo4"])
def test_sensor_matrices_are_the_simulated_chain(name, rng):
    cfg = preset(name)
    n, Ts = 2, 1e-4
    Af, Bf, Cf, Df, dbar = S.sensor_matrices(cfg, n, Ts, [True, True])
    f = sensor_function(dataclasses.replace(cfg, encoder_counts=None), n, Ts, [True, True])
    fq = sensor_function(cfg, n, Ts, [True, True])
    for _ in range(5):
        q, dq, s = rng.normal(size=n), rng.normal(size=n), rng.normal(size=cfg.state_size(n))
        qm, dqm, sn = (np.array(v).ravel() for v in f(q, dq, s))
        assert np.allclose(Af @ s + Bf @ np.r_[q, dq], sn, atol=1e-12)
        assert np.allclose(Cf @ s + Df @ np.r_[q, dq], np.r_[qm, dqm], atol=1e-12)
        # quantisation: the reading is the linear chain's at some q + d with |d| <= dbar
        qmq = np.array(fq(q, dq, s)[0]).ravel()
        lo = np.array(f(q - dbar, dq, s)[0]).ravel()
        hi = np.array(f(q + dbar, dq, s)[0]).ravel()
        assert np.all(qmq >= np.minimum(lo, hi) - 1e-12) and np.all(qmq <= np.maximum(lo, hi) + 1e-12)
    assert np.allclose(dbar, np.pi / cfg.encoder_counts if cfg.encoder_counts else 0.0)


def test_l1_tends_to_the_continuous_gain(exo):
    """Ideal sensors, a short period: the discrete l1 gain of w -> e is the continuous L1 gain of A_K."""
    _, d = exo
    AK = intended_AK(d, "taylor_pd")
    n = 4
    Af, Bf, Cf, Df, _ = S.sensor_matrices(preset("ideal"), n, 1e-4, [True] * n)
    H, est, _, _ = S.l1_discrete(S.discrete_loop(AK[n:], Af, Bf, Cf, Df, 1e-4))
    Hc, _ = l1_gain_matrix(AK, np.vstack([np.zeros((n, n)), np.eye(n)]))
    assert np.allclose(np.diag(H[:n, n:2 * n]), np.diag(Hc[:n]), rtol=0.02)
    assert np.all(H >= est)


def test_unstable_discrete_loop_refused():
    loop = S.DiscreteLoop(np.array([[1.01]]), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), None, 1, 1.0, 0)
    from rfl_codegen.errors import DesignError

    with pytest.raises(DesignError, match="not stable"):
        S.l1_discrete(loop)


def _zero_gravity_pendulum():
    """The pendulum without gravity and friction: M constant, h = 0, so under the Taylor-PD law eta = 0 exactly
    (with friction, h at the current velocity and rho at the sampled one would differ within a period)."""
    r = load_robot("pendulum1")
    joints = tuple(dataclasses.replace(j, viscous=0.0) for j in r.spec.joints)
    return Robot(dataclasses.replace(r.spec, gravity=(0.0, 0.0, 0.0), joints=joints, name="pendulum1_flat"))


@pytest.mark.parametrize("sensors,delay", [("ideal", 0), ("pendulum_noenc", 0), ("pendulum_noenc", 1),
                                           ("exo4", 0), ("exo4", 1)])
def test_discrete_loop_is_simulate_for_a_linear_plant(sensors, delay):
    """eta = 0 (a linear plant the law cancels): the discrete loop's e_k is simulate's to 1e-9, from a start
    off the reference with the filters and the delayed command as simulate starts them."""
    robot = _zero_gravity_pendulum()
    d = make_design(robot, "operating_point", [20.0], [100.0])
    cfg_s = dataclasses.replace(preset("pendulum"), encoder_counts=None) if sensors == "pendulum_noenc" else preset(sensors)
    Ts = 1e-3
    cfg = SimConfig(t_end=1.0, dt=1e-4, Ts=Ts, sensors=cfg_s, delay=delay, saturate=False, q0=[0.3], dq0=[0.0])
    ref = make_reference("setpoint:0.5", reference_grid(cfg), 1, robot.name)
    res = simulate(robot, _law(d), ref, cfg)
    K = intended_AK(d, "taylor_pd")[1:]
    Af, Bf, Cf, Df, _ = S.sensor_matrices(cfg_s, 1, Ts, [True])
    dl = S.discrete_loop(K, Af, Bf, Cf, Df, Ts, delay)
    x0 = np.array([0.5 - 0.3, 0.0])
    sig0 = np.asarray(initial_sensor_state(cfg_s, [0.5], [0.0])) - np.asarray(initial_sensor_state(cfg_s, [0.3], [0.0]))
    xi = np.concatenate([x0, sig0])
    if delay:
        xi = np.concatenate([xi, K @ (Cf @ sig0 + Df @ x0)])
    e = []
    for _ in range(res.t.size):
        e.append(xi[0])
        xi = dl.Phi @ xi
    assert np.max(np.abs(np.array(e) - res.e[:, 0])) < 1e-9
    assert np.max(np.abs(res.e)) > 0.05  # a real transient was compared


def test_reference_mismatch_bound_holds_and_is_tight(exo):
    """The chain's error on the reference, filtered as simulate filters it, stays inside the bound."""
    robot, d = exo
    Ts = 1e-4
    cfg = preset("exo4")
    t = np.arange(0, 12.0, Ts)
    ref = exo4_trajectory(t)
    s = np.asarray(initial_sensor_state(cfg, ref.q_d[0], ref.dq_d[0]))
    Af, Bf, Cf, Df, _ = S.sensor_matrices(cfg, 4, Ts, [True] * 4)  # the chain simulate runs (tested above)
    P = np.c_[ref.q_d, ref.dq_d]
    err = np.zeros(4)
    for k in range(t.size):
        err = np.maximum(err, np.abs(P[k, 4:] - (Cf @ s + Df @ P[k])[4:]))
        s = Af @ s + Bf @ P[k]
    g = S.start_offset_gain(cfg, 4, Ts, Af, Bf, Cf)
    dq_sup, ddq_sup = np.max(np.abs(ref.dq_d), axis=0), np.max(np.abs(ref.ddq_d), axis=0)
    rq, rv = S.reference_mismatch_bound(cfg, Ts, dq_sup, ddq_sup)
    bound = rv + (g @ np.r_[np.max(np.abs(ref.q_d), axis=0), dq_sup])[4:]
    assert np.all(err <= bound)
    assert np.all(bound <= 4.0 * err)  # about (1/300 + 1/500) s max|ddq_d|: 1.4-3.5x the filtered run
    assert np.all(rq == 0) or np.all(rq < 1e-300)


# ------------------------------------------------------------------ the certificate against simulate


def _worst(robot, d, spec_or_ref, cfg):
    ref = spec_or_ref if isinstance(spec_or_ref, Reference) else make_reference(spec_or_ref, reference_grid(cfg),
                                                                                robot.n, robot.name)
    cfg = dataclasses.replace(cfg, q0=ref.q_d[0].copy(), dq0=ref.dq_d[0].copy())
    r = simulate(robot, _law(d), ref, cfg)
    return np.max(np.abs(r.e), axis=0), np.max(np.abs(r.de), axis=0)


def test_ideal_short_period_is_the_continuous_certificate(pend):
    _, d = pend
    tc = certify_tracking(d, "taylor_pd", "setpoint:1.2", budget=20, find_amplitude=False)
    ts = S.certify_sampled(d, 1e-4, "ideal", 0, reference="setpoint:1.2")
    assert ts.certified and tc.certified
    assert ts.tracking_bound[0] == pytest.approx(tc.tracking_bound[0], rel=0.03)


def test_pendulum_setpoints_with_its_chain_are_sound(pend):
    """Random set-points, periods and delays with the pendulum's chain (encoder 10,000 counts, 50 rad/s
    filters): the simulated error never leaves the certified bound, at the samples of a 0.1 ms RK4."""
    robot, d = pend
    rng = np.random.default_rng(7)
    for _ in range(6):
        v = float(rng.uniform(-1.2, 1.2))
        Ts = float(rng.choice([1e-4, 5e-4, 1e-3]))
        delay = int(rng.integers(0, 2))
        c = S.certify_sampled(d, Ts, "pendulum", delay, reference=f"setpoint:{v!r}")
        assert c.certified, c.reasons
        cfg = SimConfig(t_end=2.0, dt=1e-4, Ts=Ts, sensors=preset("pendulum"), delay=delay)
        we, wde = _worst(robot, d, f"setpoint:{v!r}", cfg)
        assert np.all(we <= c.tracking_bound) and np.all(wde <= c.velocity_bound)
        assert np.all(c.tracking_bound <= 10 * np.maximum(we, 1e-4))
        assert c.as_dict()["loop"] == c.loop and c.loop["ts"] == Ts and c.loop["delay"] == delay


def test_random_gains_chains_periods_and_references_are_sound():
    """Random Lambdas (omega 5-25 rad/s), chains (ideal, pendulum, exo4), periods (0.1-2 ms), delays and
    references (set-points, sines): every certified bound holds in simulate with the same loop (a sweep of
    40 such cases found the smallest bound / simulated worst 1.003)."""
    robot = load_robot("pendulum1")
    rng = np.random.default_rng(123)
    checked = 0
    for _ in range(8):
        d = make_design(robot, "operating_point", omega=float(rng.uniform(5, 25)))
        sens = str(rng.choice(["ideal", "pendulum", "exo4"]))
        Ts = float(rng.choice([1e-4, 5e-4, 1e-3, 2e-3]))
        delay = int(rng.integers(0, 2))
        spec = (f"setpoint:{rng.uniform(-1.5, 1.5)!r}" if rng.random() < 0.4
                else f"sine:{rng.uniform(0.05, 0.6)!r},{rng.uniform(1, 4)!r}")
        c = S.certify_sampled(d, Ts, sens, delay, reference=spec, find_amplitude=False)
        if not c.certified:
            continue
        cfg = SimConfig(t_end=4.0, dt=1e-4, Ts=Ts, sensors=preset(sens), delay=delay)
        ref = make_reference(spec, reference_grid(cfg), 1, robot.name, q_l=d.q_l)
        we, wde = _worst(robot, d, ref, cfg)
        assert np.all(we <= c.tracking_bound) and np.all(wde <= c.velocity_bound), (sens, Ts, delay, spec)
        checked += 1
    assert checked >= 6


def test_pendulum_uncertain_plant_is_sound(pend):
    robot, d = pend
    unc = parse_uncertainty("mass=0.2")
    c = S.certify_sampled(d, 1e-3, "pendulum", 1, reference="setpoint:0.5", uncertainty=unc)
    assert c.certified, c.reasons
    assert np.all(c.eta_lower <= c.eta_upper) and np.all(c.eta_lower > 0)
    cfg = SimConfig(t_end=2.0, dt=1e-4, Ts=1e-3, sensors=preset("pendulum"), delay=1)
    for s in (0.8, 1.2):
        we, _ = _worst(payload_robot(robot, [s], 0.0), d, "setpoint:0.5", cfg)
        assert np.all(we <= c.tracking_bound)


EXO_AMPLITUDE = 0.1  # (36) scaled about O; the bisection of certify_sampled finds about 0.109 at 0.1 ms


@pytest.mark.parametrize("delay", [0, 1])
def test_exo4_with_its_chain_is_sound(exo, delay):
    """exo4 with the exo4 chain (derivative filter 300 rad/s, low-pass 500 rad/s) at 0.1 ms, (36) scaled:
    certified, and simulate with the same chain, period and delay, started on the reference at random
    phases, stays inside the bound."""
    robot, d = exo
    c = S.certify_sampled(d, 1e-4, "exo4", delay, reference="exo4", amplitude=EXO_AMPLITUDE, find_amplitude=False)
    assert c.certified, c.reasons
    # the enclosure against values sampled in the same boxes: above them, and not far above (0.75-0.9 of it)
    assert np.all(c.eta_lower <= c.eta_upper) and np.all(c.eta_upper <= 2.0 * c.eta_lower)
    q_l = d.lin.point.q_l
    rng = np.random.default_rng(delay)
    cfg = SimConfig(t_end=6.0, Ts=1e-4, sensors=preset("exo4"), delay=delay, saturate=False)
    t = reference_grid(cfg)
    for t0 in rng.uniform(0.0, 6.0, 2):
        r = exo4_trajectory(t + t0)
        ref = Reference("exo4*a", t, q_l + EXO_AMPLITUDE * (r.q_d - q_l), EXO_AMPLITUDE * r.dq_d,
                        EXO_AMPLITUDE * r.ddq_d)
        we, wde = _worst(robot, d, ref, cfg)
        assert np.all(we <= c.tracking_bound) and np.all(wde <= c.velocity_bound)
        assert np.all(c.tracking_bound <= 10 * we)


def test_exo4_full_reference_is_not_certified(exo):
    """(36) at full amplitude: not certified, with the reason and the largest amplitude (one bisection step)."""
    _, d = exo
    c = S.certify_sampled(d, 1e-4, "exo4", 0, reference="exo4", find_amplitude=False, max_iter=8)
    assert not c.certified and c.tracking_bound is None
    assert any("self-consistent" in r or "could not be enclosed" in r for r in c.reasons)


def test_too_long_a_period_is_not_certified(exo):
    """At 5 ms the exo4 chain's sampled-data loop is unstable: "not certified", saying why."""
    _, d = exo
    c = S.certify_sampled(d, 5e-3, "exo4", 1, reference="exo4", amplitude=0.05)
    assert c.verdict == "not certified" and c.loop["spectral_radius"] >= 1
    assert "unstable" in c.reasons[0] and c.amplitude == 0.0
    assert c.as_dict()["verdict"] == "not certified"


def test_computed_torque_not_covered(exo):
    from rfl_codegen.errors import DesignError

    _, d = exo
    with pytest.raises(DesignError, match="Taylor-PD"):
        S.certify_sampled(d, 1e-4, "exo4", 0, controller="computed_torque", reference="exo4")


# ------------------------------------------------------------------ the command line


def test_analyze_ts_json(capsys):
    assert main(["analyze", "pendulum1", "--reference", "setpoint:0.5", "--ts", "1e-3", "--sensors", "pendulum",
                 "--delay", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "certified"
    assert out["loop"]["ts"] == 1e-3 and out["loop"]["sensors"] == "pendulum" and out["loop"]["delay"] == 1
    for k in ("reasons", "tracking_bound", "velocity_bound", "region", "remainder"):
        assert k in out
    assert len(out["tracking_bound"]) == 1


def test_analyze_ts_text_and_errors(capsys):
    assert main(["analyze", "pendulum1", "--reference", "setpoint:0.5", "--ts", "1e-3", "--sensors", "pendulum"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("certified:") and "sampled-data loop: Ts 0.001 s, sensors pendulum" in first
    assert main(["analyze", "pendulum1", "--sensors", "pendulum"]) == 2
    assert "--ts" in capsys.readouterr().err
    assert main(["analyze", "pendulum1", "--ts", "1e-3", "--sensors", "nope"]) == 2
    assert main(["analyze", "pendulum1", "--ts", "-1"]) == 2
    assert main(["analyze", "pendulum1", "--ts", "1e-3", "--e0", "0.01"]) == 2
    assert main(["analyze", "exo4", "--ts", "1e-4", "--controller", "computed_torque"]) == 2
