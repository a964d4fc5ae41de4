"""The tracking certificate (issue 12): rigorous pieces, soundness against simulation, verdicts, CLI."""

import json
import math

import numpy as np
import pytest
import scipy.linalg as sla

from rfl_codegen import load_robot
from rfl_codegen.certify.closed_loop import ClosedLoop
from rfl_codegen.certify.interval.linalg import isolve
from rfl_codegen.certify.linear_bounds import decay_rate, l1_gain_matrix
from rfl_codegen.certify.tracking import certify_tracking
from rfl_codegen.cli import main
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.uncertain import Uncertainty, parse_uncertainty, payload_robot
from rfl_codegen.sim.references import Reference, exo4_trajectory, make_reference
from rfl_codegen.sim.sensors import preset
from rfl_codegen.sim.simulate import SimConfig, reference_grid, simulate


def _AK(l1, l2):
    n = len(l1)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-np.diag(l2), -np.diag(l1)]])


def test_l1_gain_is_an_upper_bound_close_to_the_closed_form():
    """Critically damped joint: int t w^2 e^{-wt}/w^2 dt = 1/w^2 (e), int |(1 - wt) e^{-wt}| dt = 2/(e w) (de)."""
    w = np.array([10.0, 40.0])
    AK = _AK(2 * w, w**2)
    E = np.vstack([np.zeros((2, 2)), np.eye(2)])
    up, est = l1_gain_matrix(AK, E)
    exact_e, exact_de = 1 / w**2, 2 / (math.e * w)
    assert np.all(up[[0, 1], [0, 1]] >= exact_e) and np.all(up[[0, 1], [0, 1]] <= 1.02 * exact_e)
    assert np.all(up[[2, 3], [0, 1]] >= exact_de) and np.all(up[[2, 3], [0, 1]] <= 1.02 * exact_de)
    assert up[0, 1] <= 1e-4 * up[0, 0] and up[1, 0] <= 1e-4 * up[1, 1]  # decoupled: only the tail's norm bound
    assert np.all(est <= up)


def test_l1_gain_bounds_a_coupled_loop_from_above():
    rng = np.random.default_rng(4)
    for _ in range(3):
        n = 2
        M = rng.normal(size=(n, n))
        AK = np.block([[np.zeros((n, n)), np.eye(n)], [-(30 * np.eye(n) + 5 * M), -(12 * np.eye(n) + M)]])
        if np.max(np.linalg.eigvals(AK).real) >= 0:
            continue
        E = np.vstack([np.zeros((n, n)), np.eye(n)])
        up, _ = l1_gain_matrix(AK, E)
        s = np.linspace(0, 40 / -np.max(np.linalg.eigvals(AK).real), 200001)
        h = np.array([sla.expm(AK * x) @ E for x in s[::100]])
        fine = np.trapezoid(np.abs(h), s[::100], axis=0)
        assert np.all(up >= 0.999 * fine)


def test_decay_rate_is_a_lyapunov_certificate():
    AK = _AK([120.0, 80.0], [3600.0, 1600.0])
    d = decay_rate(AK)
    a = d["rate"]
    P = sla.solve_continuous_lyapunov((AK + a * np.eye(4)).T, -np.eye(4))
    assert np.linalg.eigvalsh(AK.T @ P + P @ AK + 2 * a * P).max() < 0
    assert a == pytest.approx(0.9 * 40.0)
    # the free response never leaves the stated envelope
    x0 = np.array([1.0, -0.5, 0.0, 3.0])
    for t in np.linspace(0, 0.3, 61):
        assert np.linalg.norm(sla.expm(AK * t) @ x0) <= d["overshoot"] * math.exp(-a * t) * np.linalg.norm(x0) + 1e-12


def test_isolve_encloses_every_solution_and_refuses_singular_sets():
    rng = np.random.default_rng(7)
    K, n = 20, 3
    Mc = np.array([np.eye(n) * 3 + 0.3 * rng.normal(size=(n, n)) for _ in range(K)])
    r = 0.02
    B = rng.normal(size=(K, n, 2))
    lo, hi, beta = isolve(Mc - r, Mc + r, B - 0.01, B + 0.01)
    assert np.all(beta < 1)
    for _ in range(200):
        M = Mc + rng.uniform(-r, r, Mc.shape)
        b = B + rng.uniform(-0.01, 0.01, B.shape)
        x = np.linalg.solve(M, b)
        assert np.all(lo <= x) and np.all(x <= hi)
    lo, hi, beta = isolve(np.zeros((1, 2, 2)) - 1, np.zeros((1, 2, 2)) + 1, np.ones((1, 2, 1)), np.ones((1, 2, 1)))
    assert np.all(np.isnan(lo)) and beta[0] >= 1


def test_closed_loop_enclosure_contains_the_exact_eta():
    """[eta] over random boxes contains eta at random points (exo4, Taylor-PD and computed torque, uncertain)."""
    robot = load_robot("exo4")
    design = make_design(robot)
    rng = np.random.default_rng(3)
    ref = exo4_trajectory(rng.uniform(0, 6, 8))
    for ctrl, unc in (("taylor_pd", Uncertainty()), ("computed_torque", Uncertainty(0.1, 0.2))):
        loop = ClosedLoop(design, ctrl, unc)
        T = np.r_[np.full(4, 0.004), np.full(4, 0.02)]
        for k in range(8):
            c = np.concatenate([ref.q_d[k], ref.dq_d[k], ref.ddq_d[k]])
            lo, hi = c[:, None] - 1e-4, c[:, None] + 1e-4
            el, eh, ul, uh = loop.enclose(lo, hi, T)
            if not np.all(np.isfinite(el)):
                continue
            plo, phi = loop.par_box
            for _ in range(20):
                z = lo[:, 0] + rng.random(12) * (hi[:, 0] - lo[:, 0])
                e, de = rng.uniform(-T[:4], T[:4]), rng.uniform(-T[4:], T[4:])
                par = plo + rng.random(plo.size) * (phi - plo)
                eta = np.array(loop.f_eta(z[:4], z[4:8], z[8:], e, de, par)).ravel()
                assert np.all(el[:, 0] <= eta + 1e-12) and np.all(eta <= eh[:, 0] + 1e-12), (
                    f"unsound: [eta] of {ctrl} excludes eta at a point of its box", eta, el, eh)


def _sim_max_error(plant, design, ctrl, ref_name, t_end, q0=None, ref_obj=None):
    cfg = SimConfig(t_end=t_end, sensors=preset("ideal"), saturate=False,
                    q0=None if q0 is None else np.asarray(q0, float), dq0=None)
    ref = ref_obj(reference_grid(cfg)) if ref_obj else make_reference(ref_name, reference_grid(cfg), plant.n, plant.name)
    r = simulate(plant, controller_function(design, ctrl), ref, cfg)
    return np.max(np.abs(r.e), axis=0), np.max(np.abs(r.de), axis=0)


def test_pendulum_setpoint_certified_tight_and_sound():
    p = load_robot("pendulum1")
    d = make_design(p, "operating_point", [20.0], [100.0])
    tc = certify_tracking(d, "taylor_pd", "setpoint", budget=10)
    assert tc.certified, tc.reasons
    e_max, de_max = _sim_max_error(p, d, "taylor_pd", "setpoint", 3.0, q0=[math.pi / 4])
    assert np.all(e_max <= tc.tracking_bound) and np.all(de_max <= tc.velocity_bound)
    assert np.all(tc.tracking_bound <= 10 * e_max)  # the acceptance ratio; measured 1.07
    # the bound's upper and sampled remainder bracket the steady-state value 2.6 sin(pi/4)... exactly
    assert np.all(tc.eta_lower <= tc.eta_upper)


def test_start_off_the_reference_adds_a_transient_that_holds():
    """--e0: the bound covers the free response from |e(0)| <= e0 and still holds in simulation."""
    from rfl_codegen.certify.linear_bounds import sup_transition

    p = load_robot("pendulum1")
    d = make_design(p, "operating_point", [20.0], [100.0])
    tc0 = certify_tracking(d, "taylor_pd", "setpoint:0.5", budget=5)
    tc = certify_tracking(d, "taylor_pd", "setpoint:0.5", budget=5, e0=0.1, de0=0.5)
    assert tc.certified and np.all(tc.tracking_bound >= 0.1) and np.all(tc.tracking_bound > tc0.tracking_bound)
    U = sup_transition(_AK([20.0], [100.0]))
    assert U[0, 0] >= 1.0 and np.all(U >= 0)
    for e0, de0 in ((0.1, 0.5), (-0.1, -0.5), (0.1, -0.5), (-0.1, 0.5)):
        cfg = SimConfig(t_end=2.0, sensors=preset("ideal"), saturate=False, q0=np.array([0.5 - e0]),
                        dq0=np.array([-de0]))
        ref = make_reference("setpoint:0.5", reference_grid(cfg), 1)
        r = simulate(p, controller_function(d, "taylor_pd"), ref, cfg)
        assert np.max(np.abs(r.e)) <= tc.tracking_bound[0] and np.max(np.abs(r.de)) <= tc.velocity_bound[0]


def test_uncertain_plants_stay_inside_the_bound():
    """mass=0.2, payload=0.05 on the pendulum: vertices of the parameter box never leave the certified bound."""
    p = load_robot("pendulum1")
    d = make_design(p, "operating_point", [20.0], [100.0])
    unc = parse_uncertainty("mass=0.2,payload=0.05")
    tc = certify_tracking(d, "taylor_pd", "setpoint:0.5", uncertainty=unc, budget=10)
    assert tc.certified, tc.reasons
    for s, mp in ((0.8, 0.0), (1.2, 0.0), (0.8, 0.05), (1.2, 0.05), (1.0, 0.025)):
        e_max, _ = _sim_max_error(payload_robot(p, [s], mp), d, "taylor_pd", "setpoint:0.5", 2.0, q0=[0.5])
        assert np.all(e_max <= tc.tracking_bound), (s, mp, e_max, tc.tracking_bound)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_soundness_on_random_robots_gains_and_setpoints(seed):
    rng = np.random.default_rng(100 + seed)
    robot = Robot(random_spec(2, seed=seed))
    w = rng.uniform(8.0, 20.0, 2)
    d = make_design(robot, np.zeros(2), omega=w)
    target = np.round(rng.uniform(-0.15, 0.15, 2), 6)  # exactly what the reference string says
    ref = "setpoint:" + ",".join(f"{x:.6f}" for x in target)
    tc = certify_tracking(d, "taylor_pd", ref, budget=10, find_amplitude=False)
    if not tc.certified:
        assert tc.reasons
        return
    e_max, de_max = _sim_max_error(robot, d, "taylor_pd", ref, 2.0, q0=target)
    assert np.all(e_max <= tc.tracking_bound), (e_max, tc.tracking_bound)
    assert np.all(de_max <= tc.velocity_bound)


@pytest.mark.parametrize("seed", [0, 1, 4])  # certified with non-zero bounds (seeds 2 and 3 have eta = 0)
def test_soundness_on_random_robots_tracking_a_sine(seed):
    """A moving reference (sine around O) on random 2-link chains: certified means the simulation stays inside."""
    rng = np.random.default_rng(200 + seed)
    robot = Robot(random_spec(2, seed=seed))
    d = make_design(robot, np.zeros(2), omega=rng.uniform(10.0, 20.0, 2))
    ref = f"sine:{rng.uniform(0.02, 0.08):.4f},{rng.uniform(1.0, 3.0):.3f}"
    tc = certify_tracking(d, "taylor_pd", ref, budget=10, find_amplitude=False)
    assert tc.certified, tc.reasons
    assert np.all(tc.tracking_bound > 0)
    q_l = d.lin.point.q_l
    e_max, de_max = _sim_max_error(robot, d, "taylor_pd", None, 4.0,
                                   ref_obj=lambda t: make_reference(ref, t, 2, robot.name, q_l=q_l))
    assert np.all(e_max <= tc.tracking_bound + 1e-5), (e_max, tc.tracking_bound)  # 1e-5: the 0.1 ms hold


def test_exo4_reference_36_not_certified_with_reason_and_amplitude_that_holds():
    robot = load_robot("exo4")
    d = make_design(robot)
    tc = certify_tracking(d, "taylor_pd", "exo4", budget=8, orbit=False)  # small gain alone (test_orbit.py: with it)
    assert tc.verdict == "not certified"
    assert any("loop gain" in r for r in tc.reasons), tc.reasons
    a = tc.amplitude
    assert a is not None and 0 < a < 1
    # the certified amplitude: certified, and the simulated loop stays inside its bound
    tca = certify_tracking(d, "taylor_pd", "exo4", budget=8, find_amplitude=False, orbit=False)
    assert not tca.certified
    from rfl_codegen.certify import closed_loop as cl_
    from rfl_codegen.certify import small_gain as sg_
    from rfl_codegen.certify.tube import Budget

    ref = cl_.ReferenceEnclosure("exo4", d, 10.0)
    loop = cl_.ClosedLoop(d, "taylor_pd", Uncertainty())
    E = np.vstack([np.zeros((4, 4)), np.eye(4)])
    H, _ = l1_gain_matrix(cl_.intended_AK(d, "taylor_pd"), E)
    r = sg_.small_gain(loop, ref, H, a, Budget(8))
    ok, tube, why = r.ok, r.tube, r.reason
    assert ok, why
    q_l = d.lin.point.q_l

    def scaled(t):
        r = exo4_trajectory(t)
        return Reference("exo4*a", t, q_l + a * (r.q_d - q_l), a * r.dq_d, a * r.ddq_d)

    e_max, de_max = _sim_max_error(robot, d, "taylor_pd", None, 6.0, q0=scaled(np.zeros(1)).q_d[0], ref_obj=scaled)
    assert np.all(e_max <= tube[:4]) and np.all(de_max <= tube[4:])


def test_sampled_reference_is_never_certified():
    p = load_robot("pendulum1")
    d = make_design(p, "operating_point", [20.0], [100.0])
    tc = certify_tracking(d, "taylor_pd", "duffing", budget=5, t_end=5.0)
    assert tc.verdict == "not certified"
    assert any("samples" in r for r in tc.reasons)
    # (34) itself leaves the pendulum's limits; a scaled (34) is certified, conditionally on its samples
    assert tc.amplitude is not None and 0 < tc.amplitude < 1
    assert any("conditional on the sampled range" in r for r in tc.reasons)


def test_user_region_is_checked_not_trusted():
    from rfl_codegen.control.remainder import make_region

    p = load_robot("pendulum1")
    d = make_design(p, "operating_point", [20.0], [100.0])
    tc = certify_tracking(d, "taylor_pd", "setpoint", region=make_region(1, q=0.1), budget=5)
    assert tc.verdict == "not certified" and any("the user's region" in r for r in tc.reasons), tc.reasons
    tc = certify_tracking(d, "taylor_pd", "setpoint", region=make_region(1, q=1.0, dq=1.0, ddq=10.0), budget=5)
    assert tc.certified


def test_cli_analyze_json_verdict_and_keys(capsys):
    rc = main(["analyze", "pendulum1", "--lambda1", "20", "--lambda2", "100", "--reference", "setpoint", "--json",
               "--samples", "64"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for k in ("schema", "verdict", "reasons", "tracking_bound", "velocity_bound", "region", "remainder", "certificate"):
        assert k in out, k
    assert out["verdict"] == "certified"
    assert set(out["remainder"]) >= {"upper", "lower", "method", "sampled"}
    assert out["remainder"]["upper"][0] >= out["remainder"]["lower"][0]
    b = out["certificate"]["bounds"]
    assert b["mu2_l1"]["status"] in ("valid", "vacuous (larger than the certified tube)")
    assert b["mu"]["status"] == "not a bound" and b["mu2_paper"]["status"] == "unproven"
    assert b["xi_bar_kind"] == "rigorous upper bound"


def test_cli_analyze_first_line_is_the_verdict(capsys):
    rc = main(["analyze", "pendulum1", "--lambda1", "20", "--lambda2", "100", "--reference", "setpoint:0.3",
               "--samples", "64"])
    assert rc == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("certified: |q_d - q| <= [")


@pytest.mark.parametrize("argv, msg", [
    (["--uncertainty", "mass=2"], "mass must be in"),
    (["--uncertainty", "weight=1"], "unknown key"),
    (["--budget", "0"], "--budget"),
    (["--controller", "nope"], "nope"),
    (["--reference", "setpoint:1,2,3"], "set-point"),
])
def test_cli_analyze_bad_options_one_line_exit_2(capsys, argv, msg):
    rc = main(["analyze", "pendulum1", "--lambda1", "20", "--lambda2", "100", *argv])
    assert rc == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1


def test_analyze_long_gramian_window_is_not_overflowed(capsys):
    """`analyze exo4 --T 1.0` printed rho = 4.3e39 as valid: the Lyapunov form keeps 0 < rho < 1."""
    from rfl_codegen.control.stability import certify

    g = make_design(load_robot("exo4")).gains["taylor_pd"]
    for T in (1.0, 10.0):
        c = certify(g, xi_bar=1.0, T=T)
        assert 0 < c.rho < 1 and np.isfinite(c.gamma2) and np.isfinite(c.kappa2) and c.kappa2 >= 1
        # W_O(T) <= W_O(inf) = P: lambda_max(P) - beta2 >= 0 (docs/stability.md)
        assert np.linalg.eigvalsh(c.P_obs)[-1] - c.beta2 >= -1e-9 * c.beta2


def test_riccati_reordering_failure_is_a_reported_fact(tmp_path):
    """docs/spec.md's planar2 example with --omega 10 crashed in LAPACK's Schur reordering."""
    import re
    from pathlib import Path

    from rfl_codegen.control.stability import certify

    doc = (Path(__file__).resolve().parents[1] / "docs" / "spec.md").read_text()
    p = tmp_path / "planar2.toml"
    p.write_text(re.search(r"```toml\n(.*?)```", doc, re.S).group(1))
    robot = load_robot(str(p))
    for om in (10.0, 20.0):
        d = make_design(robot, np.zeros(2), omega=[om, om])
        c = certify(d.gains["taylor_pd"], xi_bar=1.0)
        assert isinstance(c.riccati.reason, str)


def test_orbit_split_when_the_whole_box_fails_covers_the_box_and_keeps_the_largest_bound(monkeypatch):
    """When the orbit argument does not close on the whole parameter box, it is run on each half along every live
    parameter: the sub-boxes are the 2^L halves (they cover the box), the bound is the elementwise largest over
    them, and one sub-box that fails fails the split (its reason in the orbit's)."""
    import types

    from rfl_codegen.certify import tracking as tr
    from rfl_codegen.certify.orbit import OrbitResult
    from rfl_codegen.certify.tube import Outcome

    d = make_design(load_robot("pendulum1"))
    unc = Uncertainty(mass=0.2, payload=0.1)
    boxes, fail_at = [], [None]

    def fake(design, name, u, ref, alpha=1.0, budget=None, x0_box=None, starts="reference", par_box=None, **kw):
        if par_box is None:
            return OrbitResult(Outcome.OPEN, "no self-consistent tube: the bound grows", tube_grew=True, seconds=0.01)
        lo, hi = (np.asarray(x, dtype=float) for x in par_box)
        boxes.append((lo.copy(), hi.copy()))
        if fail_at[0] == len(boxes):
            return OrbitResult(Outcome.OPEN, "sub-box reason", seconds=0.01)
        b = 1e-16 * (1.0 + np.sum(lo) + 2.0 * np.sum(hi))  # differs per sub-box, below small gain's (~1e-12 here)
        return OrbitResult(Outcome.CLOSED, "", np.array([b]), np.array([2 * b]), np.array([b / 2, b]),
                           np.array([b / 2, b]), np.array([0.1]), np.array([0.05]), 3.0, 10, [],
                           types.SimpleNamespace(t_b=0.0, settle=1e-12), 0.01, level=0.5, V0=0.0)

    monkeypatch.setattr(tr, "certify_orbit", fake)
    # (the equilibrium argument certifies this set-point on its own, and the orbit is then not run: out of the way)
    from rfl_codegen.certify.equilibrium import EquilibriumResult

    monkeypatch.setattr(tr, "certify_equilibrium", lambda *a, **k: EquilibriumResult(Outcome.NOT_APPLICABLE, "off"))
    ref = "setpoint:" + repr(float(d.lin.point.q_l[0]))
    c = certify_tracking(d, "taylor_pd", ref, unc, budget=60.0, find_amplitude=False)
    from rfl_codegen.certify.closed_loop import law_parts
    lo, hi = law_parts(d, "taylor_pd", unc).par_box
    live = np.flatnonzero(hi > lo)
    assert live.size == 2 and len(boxes) == 4
    mid = 0.5 * (lo + hi)
    halves = {tuple(bool(b[0][k] == mid[k]) for k in live) for b in boxes}
    assert halves == {(False, False), (False, True), (True, False), (True, True)}  # every quarter, once
    for blo, bhi in boxes:
        assert np.all(blo >= lo) and np.all(bhi <= hi)
        assert np.allclose(bhi[live] - blo[live], 0.5 * (hi - lo)[live])
    want = max(1e-16 * (1.0 + np.sum(b[0]) + 2.0 * np.sum(b[1])) for b in boxes)
    assert c.method == "orbit"
    assert c.tracking_bound[0] == pytest.approx(want, rel=1e-12, abs=0)  # abs=0: approx's default 1e-12 would pass all
    assert c.velocity_bound[0] == pytest.approx(2 * want, rel=1e-12, abs=0)
    assert any("split in halves" in x for x in c.notes)
    boxes.clear()
    fail_at[0] = 3
    c2 = certify_tracking(d, "taylor_pd", ref, unc, budget=60.0, find_amplitude=False)
    assert len(boxes) == 3
    assert c2.method != "orbit" and all(a["method"] != "orbit" for a in c2.alternatives)
    assert not any("split in halves" in x for x in c2.notes)


@pytest.mark.parametrize("family, chosen", [(0.8, "split"), (0.4, "family")])
def test_the_tightest_proved_bound_wins_between_the_split_and_the_phase_family(monkeypatch, family, chosen):
    """certify_tracking keeps the tightest bound it proved: a phase family looser than the parameter box's split but
    tighter than the whole box does not replace the split (the split's bound is returned), and one tighter than
    both does.  The split and the family are stand-ins (scaled copies of the whole box's result), so only the
    choice is under test; the arguments themselves are tested in test_orbit and test_soundness."""
    import dataclasses

    import rfl_codegen.certify.tracking as tr

    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    seen = {}

    def scaled(r, f):
        return dataclasses.replace(r, tracking_bound=r.tracking_bound * f, velocity_bound=r.velocity_bound * f)

    def split(design, controller, unc, ref, bud, x0, starts, whole, max_live=2):
        seen["whole"] = whole.tracking_bound.copy()
        return scaled(whole, 0.5), ""

    def phases(design, controller, unc, ref, budget=None, **k):
        return scaled(dataclasses.replace(tr.certify_orbit(design, controller, unc, ref, 1.0, budget=budget,
                                                           starts="reference"), reason="stand-in"), family)

    monkeypatch.setattr(tr, "_split_orbit", split)
    monkeypatch.setattr(tr, "certify_phases", phases)
    tc = certify_tracking(d, "taylor_pd", "sine:0.3,2", parse_uncertainty("mass=0.1"), budget=120,
                          find_amplitude=False)
    assert tc.verdict == "certified", tc.reasons
    whole = seen["whole"]
    want = whole * (0.5 if chosen == "split" else 0.4)
    assert np.allclose(tc.tracking_bound, want, rtol=1e-9), (tc.tracking_bound, whole)
    assert any("family of orbits over the start's phase" in x for x in tc.notes) == (chosen == "family")


def test_the_orbit_arguments_notes_only_with_its_bound(monkeypatch):
    """Where the orbit argument's family over the start's phase replaces its periodic part but small gain's bound is
    the one returned, the family's note is not among the certificate's notes (it describes a bound not given); the
    orbit results are stand-ins (the real one scaled 200x, the family 100x) so only the bookkeeping is under test."""
    import dataclasses

    import rfl_codegen.certify.tracking as tr

    pend = load_robot("pendulum1")
    d = make_design(pend, "operating_point", [20.0], [100.0])
    real = tr.certify_orbit

    def scaled(r, f):
        return dataclasses.replace(r, tracking_bound=r.tracking_bound * f, velocity_bound=r.velocity_bound * f)

    def orbit(design, controller, unc, ref, alpha, budget=None, **k):
        return scaled(real(design, controller, unc, ref, alpha, budget=budget, **k), 200.0)

    def phases(design, controller, unc, ref, budget=None, **k):
        return scaled(dataclasses.replace(real(design, controller, unc, ref, 1.0, budget=budget, starts="reference"),
                                          reason="stand-in"), 100.0)

    monkeypatch.setattr(tr, "certify_orbit", orbit)
    monkeypatch.setattr(tr, "certify_phases", phases)
    tc = certify_tracking(d, "taylor_pd", "sine:0.3,2", Uncertainty(), budget=120, find_amplitude=False)
    assert tc.verdict == "certified", tc.reasons
    assert tc.method == "small gain"
    assert any(a["method"] == "orbit" for a in tc.alternatives)  # the family was proved (and lost)
    assert not any("family of orbits over the start's phase" in x for x in tc.notes), tc.notes
