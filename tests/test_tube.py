"""The shared protocol of the certificate (rfl_codegen/certify/tube.py, result.py): budgets, verdicts, start sets,
the amplitude bisection, and the driver's choice between arguments."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.certify import Starts, Verdict, certify_tracking
from rfl_codegen.certify.tube import Budget, BudgetSpent, bisect_amplitude
from rfl_codegen.control.design import make_design
from rfl_codegen.errors import DesignError


def test_budget_counts_time_and_work():
    b = Budget(10.0, work=3)
    b.charge()
    b.charge()
    assert not b.spent and b.left() > 9.0
    with pytest.raises(BudgetSpent):
        b.charge(2)
    t = Budget(0.0)
    time.sleep(0.01)
    assert t.spent and t.left() == 0.0
    with pytest.raises(BudgetSpent):
        t.check()
    sub = Budget(100.0).sub(0.25)
    assert 24.0 < sub.seconds < 25.1


def test_bisection_finds_the_threshold_and_reports_a_spent_budget():
    thr = 0.3141
    s = bisect_amplitude(lambda a: a <= thr, Budget(60.0), steps=12)
    assert s.amplitude <= thr < s.amplitude + 2 ** -12 and s.steps == 12 and not s.budget_spent
    assert "0.314" in s.reason(True)
    calls = []

    def slow(a):
        calls.append(a)
        raise BudgetSpent("spent")

    s = bisect_amplitude(slow, Budget(60.0))
    assert s.amplitude == 0.0 and s.budget_spent and len(calls) == 1
    assert "budget ended the bisection" in s.reason(True)


def test_verdict_and_starts_are_typed_and_round_trip():
    assert Verdict("budget spent") is Verdict.BUDGET_SPENT and Verdict.CERTIFIED == "certified"
    for st in (Starts("reference"), Starts("reference_t0"), Starts("box", (0.1, 0.2), (0.0, 0.3))):
        assert Starts.from_dict(st.as_dict()) == st
    assert "any time" in Starts("reference").describe()
    assert "only" in Starts("reference_t0").describe()
    with pytest.raises(ValueError):
        Starts("phase 3")


@pytest.fixture(scope="module")
def pendulum():
    return make_design(load_robot("pendulum1"))


def test_a_spent_budget_is_its_own_verdict(pendulum):
    tc = certify_tracking(pendulum, "taylor_pd", "sine:0.6,2", budget=1e-6)
    assert tc.verdict is Verdict.BUDGET_SPENT and not tc.certified
    assert tc.tracking_bound is None and tc.certified_region() is None
    assert any("budget" in r for r in tc.reasons), tc.reasons
    assert tc.as_dict()["verdict"] == "budget spent"


def test_start_set_options_are_checked(pendulum):
    with pytest.raises(DesignError):
        certify_tracking(pendulum, "taylor_pd", "setpoint", starts="phase 3")
    with pytest.raises(DesignError):  # a box start is given by e0/de0, and only by them
        certify_tracking(pendulum, "taylor_pd", "setpoint", starts="box")


def test_the_tightest_valid_bound_is_reported(pendulum):
    """Both arguments hold on the pendulum's sine from t = 0; the reported bound is the tighter one, the
    other is kept with its own bound, and both contain the simulated error from that start."""
    from rfl_codegen.control.laws import controller_function
    from rfl_codegen.sim.references import make_reference
    from rfl_codegen.sim.sensors import preset
    from rfl_codegen.sim.simulate import SimConfig, reference_grid, simulate

    tc = certify_tracking(pendulum, "taylor_pd", "sine:0.6,2", starts="reference_t0", budget=300,
                          find_amplitude=False)
    assert tc.certified, tc.reasons
    assert tc.starts.kind == "reference_t0"
    assert tc.alternatives, "both arguments were expected to hold here"
    other = np.asarray(tc.alternatives[0]["tracking_bound"])
    assert np.sum(tc.tracking_bound / np.minimum(tc.tracking_bound, other)) <= np.sum(
        other / np.minimum(tc.tracking_bound, other))
    robot = pendulum.robot
    cfg = SimConfig(t_end=6.0, sensors=preset("ideal"), saturate=False)
    ref = make_reference("sine:0.6,2", reference_grid(cfg), 1, robot.name, q_l=pendulum.lin.point.q_l)
    cfg.q0, cfg.dq0 = ref.q_d[0].copy(), ref.dq_d[0].copy()
    worst = np.max(np.abs(simulate(robot, controller_function(pendulum, "taylor_pd"), ref, cfg).e), axis=0)
    assert np.all(worst <= tc.tracking_bound) and np.all(worst <= other)
    assert worst[0] > 0.3 * tc.tracking_bound[0]  # not vacuous
