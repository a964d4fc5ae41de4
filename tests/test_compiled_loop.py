"""The compiled closed loop (rfl_codegen.sim.compiled) against the Python reference loop (simulate, mode python)."""

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.sim.compiled import compile_loop, nominal_params, pack_params, plant_robot
from rfl_codegen.sim.references import make_reference
from rfl_codegen.sim.sensors import initial_sensor_state, preset
from rfl_codegen.sim.simulate import SimConfig, _fused_step, _reference_on_grid, reference_grid, simulate

from .conftest import need_tool

P_EXO = pack_params(4, [1.15, 0.85, 1.1, 0.9], 0.4, [0.02, 0.01, 0.05, 0.03])


@pytest.fixture(scope="module")
def exo_design():
    return make_design(load_robot("exo4"))


def _record(r):
    return np.hstack([r.q, r.dq, r.q_meas, r.dq_meas, r.tau_cmd, r.tau])


@pytest.mark.parametrize("ctrl", ["taylor_pd", "computed_torque"])
def test_whole_run_equals_the_python_reference(exo_design, ctrl, tmp_path):
    """exo4 sensors (no quantisation), perturbed masses, payload and friction: the same run to 1e-9."""
    need_tool("gcc")
    exo = exo_design.robot
    cfg = SimConfig(t_end=0.3, sensors=preset("exo4"))
    ref = make_reference("exo4", reference_grid(cfg), 4)
    law = controller_function(exo_design, ctrl)
    cl = compile_loop(exo, law, cfg, tmp_path)
    py = simulate(plant_robot(exo, P_EXO), law, ref, cfg)
    x0 = np.concatenate([ref.q_d[0], ref.dq_d[0]])
    s0 = initial_sensor_state(cfg.sensors, ref.q_d[0], ref.dq_d[0])
    R = _reference_on_grid(ref, cfg, ref.t.size)
    run = cl.run(R, P_EXO, x0, s0, record=True)
    assert run.steps == ref.t.size and run.finite
    assert np.max(np.abs(run.out - _record(py))) < 1e-9
    # the metrics the driver computes are those of the record
    e = ref.q_d - py.q
    np.testing.assert_allclose(run.max_abs_e, np.max(np.abs(e), axis=0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.sum_e2, np.sum(e**2, axis=0), rtol=1e-7, atol=1e-15)
    np.testing.assert_allclose(run.peak_tau, np.max(np.abs(py.tau), axis=0), rtol=0, atol=1e-7)
    assert run.saturated == int(np.sum(np.any(py.tau != py.tau_cmd, axis=1)))


def test_per_step_from_the_same_state_with_quantisation_and_saturation(tmp_path):
    """Random states (true and sensor), references and plant parameters: one period of the compiled loop
    equals one period of the Python reference (encoder quantisation, filters, saturation active), 1e-9."""
    need_tool("gcc")
    pend = load_robot("pendulum1")
    d = make_design(pend)
    cfg = SimConfig(t_end=1e-3, dt=1e-4, Ts=5e-4, sensors=preset("pendulum"))  # 5 RK4 steps per period
    law = controller_function(d, "taylor_pd")
    cl = compile_loop(pend, law, cfg, tmp_path)
    rng = np.random.default_rng(7)
    n, ns = 1, cfg.sensors.state_size(1)
    saturated = 0
    for k in range(60):
        p = pack_params(n, rng.uniform(0.8, 1.2, n), rng.uniform(0, 0.5), rng.uniform(0, 0.05, n))
        F, _ = _fused_step(plant_robot(pend, p), law, cfg, expand=True)
        x = rng.normal(0, 1, 2 * n)
        s = rng.normal(0, 1, ns)
        r = rng.normal(0, 1, 3 * n) * [3.0, 5.0, 50.0]
        X, O = (np.array(v).reshape(-1) for v in F(np.concatenate([x, s]), r))
        run = cl.run(r.reshape(-1, 1), p, x, s, record=True)
        assert np.max(np.abs(run.out[0] - O)) < 1e-9, k
        assert np.max(np.abs(np.concatenate([run.x, run.s]) - X)) < 1e-9, k
        saturated += run.saturated
    assert 0 < saturated < 60  # both regimes were exercised


def test_nominal_parameters_are_the_nominal_robot(exo_design):
    exo = exo_design.robot
    assert plant_robot(exo, nominal_params(4)) is exo
    pr = plant_robot(exo, P_EXO)
    assert [j.viscous for j in pr.spec.joints] == pytest.approx(
        [j.viscous + c for j, c in zip(exo.spec.joints, P_EXO[5:])])


def test_divergence_is_reported(tmp_path):
    need_tool("gcc")
    pend = load_robot("pendulum1")
    d = make_design(pend)
    cfg = SimConfig(t_end=1.0, sensors=preset("ideal"), saturate=False)
    cl = compile_loop(pend, controller_function(d, "taylor_pd"), cfg, tmp_path)
    R = np.zeros((3, 100))
    R[0] = 1e308  # the error overflows at once
    run = cl.run(R, nominal_params(1), [0.0, 0.0], [], k_window=0)
    assert run.steps < 100 and not run.finite
