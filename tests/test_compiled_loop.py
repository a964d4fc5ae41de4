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


@pytest.mark.parametrize("name", ["exo4", "puma560"])
def test_compiled_plant_is_the_reference_plant(name):
    """The compiled plant (its constants a run-time input, computed once per run from p) has the forward dynamics
    of plant_robot(robot, p), the Python reference's plant, for random plants (payload included, which fills the
    last link's inertia) and states: the same to rounding."""
    from rfl_codegen.sim.compiled import constants_layout, plant_constants, plant_fd

    robot = load_robot(name)
    n = robot.n
    layout = constants_layout(robot)
    fd = plant_fd(robot, layout)
    rng = np.random.default_rng(3)
    for k in range(12):
        p = nominal_params(n) if k == 0 else pack_params(n, rng.uniform(0.8, 1.2, n), rng.uniform(0, 0.5),
                                                        rng.uniform(0, 0.05, n))
        ref = plant_robot(robot, p).dynamics.f_fd
        for _ in range(3):
            q, dq, u = rng.uniform(-3, 3, n), rng.normal(0, 2, n), rng.normal(0, 20, n)
            got = np.array(fd(q, dq, u, plant_constants(robot, p, layout))).reshape(-1)
            want = np.array(ref(q, dq, u)).reshape(-1)
            assert np.max(np.abs(got - want)) <= 1e-10 * (1 + np.max(np.abs(want))), (k, got, want)


def test_a_constant_outside_the_layout_is_refused():
    """A plant whose constant the compiled code holds as an exact zero is refused, not silently run wrong."""
    from rfl_codegen.errors import DesignError
    from rfl_codegen.sim.compiled import constants_layout, plant_constants, plant_constants_full

    exo = load_robot("exo4")
    layout = constants_layout(exo)
    full = plant_constants_full(exo)
    assert np.all(np.delete(full, list(layout)) == 0)
    nonzero = [i for i in layout if full[i] != 0]
    with pytest.raises(DesignError, match="exact zero"):
        plant_constants(exo, nominal_params(4), tuple(i for i in layout if i != nonzero[0]))


def test_merge_sincos_pairs_only_the_same_value():
    from rfl_codegen.sim.compiled import merge_sincos

    code = "\n".join(["static int f(void) {", "  a01=sin(a00);", "  a09=a01*a01;", "  a02=cos(a00);",  # a pair
                      "  a03=sin(a04);", "  a04=(a04+a09);", "  a05=cos(a04);",  # a04 changed in between: no pair
                      "  a06=cos(a06);", "  a07=sin(a06);",  # cos overwrote its argument: no pair
                      "  a08=sin(a10);", "}", "static int g(void) {", "  a11=cos(a10);", "}"])  # other function
    out, pairs = merge_sincos(code)
    assert pairs == 1
    lines = out.split("\n")
    assert lines[1] == "  casadi_real rfl_sc0; rfl_sincos(a00, &a01, &rfl_sc0);" and lines[3] == "  a02=rfl_sc0;"
    assert lines[4:] == code.split("\n")[4:]


def test_inlined_sincos_is_within_one_ulp(tmp_path):
    """The closed loop's sin and cos kernel against long double (x87, 64-bit mantissa) sin and cos: under
    1 ulp on the ranges a joint angle takes, near multiples of pi/2 (the reduction's cancellation), for tiny
    and large arguments, and libm's beyond 1e5 (inf and NaN included).  Where long double is double, within
    1 ulp of libm's instead."""
    import ctypes
    import math

    from rfl_codegen.codegen.build import require, run
    from rfl_codegen.codegen.templates import template_env

    need_tool("gcc")
    c = tmp_path / "sc.c"
    c.write_text(template_env().get_template("c/closed_loop_sincos.c.jinja2").render()
                 + "void rfl_sc_vec(const double* x, double* s, double* c, long n)\n"
                   "{ for (long i = 0; i < n; ++i) rfl_sincos(x[i], s + i, c + i); }\n")
    so = tmp_path / "libsc.so"
    run([require("gcc"), "-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off", str(c), "-o", str(so), "-lm"])
    lib = ctypes.CDLL(str(so))
    dp = ctypes.POINTER(ctypes.c_double)
    rng = np.random.default_rng(11)
    k = rng.integers(-30000, 30000, 40000)
    x = np.concatenate([rng.uniform(-np.pi / 4, np.pi / 4, 40000), rng.uniform(-4, 4, 40000),
                        rng.uniform(-1e5, 1e5, 40000), k * (np.pi / 2) + rng.uniform(-1e-6, 1e-6, k.size),
                        rng.uniform(-1e-7, 1e-7, 1000), [0.0, -0.0, np.pi / 4, -np.pi / 4, np.pi / 2, np.pi, 1e5,
                                                        -1e5, 3e5, 1e300]])
    s, co = np.empty_like(x), np.empty_like(x)
    lib.rfl_sc_vec(x.ctypes.data_as(dp), s.ctypes.data_as(dp), co.ctypes.data_as(dp), ctypes.c_long(x.size))
    if np.finfo(np.longdouble).nmant >= 63:  # x86-64 (80-bit) or quad precision: under 1 ulp of the true values
        xl = x.astype(np.longdouble)
        for got, want in ((s, np.sin(xl)), (co, np.cos(xl))):
            ulps = np.abs(got.astype(np.longdouble) - want) / np.spacing(np.abs(want.astype(np.float64)))
            assert float(np.max(ulps)) < 1.0, x[np.argmax(ulps)]
    else:  # long double is double here: within 1 ulp of libm's (math.sin, math.cos)
        for got, f in ((s, math.sin), (co, math.cos)):
            want = np.array([f(v) for v in x])
            assert np.all(np.abs(got - want) <= np.spacing(np.abs(want)))
    bad = np.array([np.inf, -np.inf, np.nan])
    s3, c3 = np.empty(3), np.empty(3)
    lib.rfl_sc_vec(bad.ctypes.data_as(dp), s3.ctypes.data_as(dp), c3.ctypes.data_as(dp), ctypes.c_long(3))
    assert np.all(np.isnan(s3)) and np.all(np.isnan(c3))
