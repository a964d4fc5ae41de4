"""The sweep's certificates (rfl_codegen.sim.sweep_certs): computed beside the runs, cached by what they
depend on."""

import dataclasses

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.control.design import make_design
from rfl_codegen.sim import sweep as sw
from rfl_codegen.sim import sweep_certs as sc


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RFL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("RFL_NO_CACHE", raising=False)
    return tmp_path / "cache"


def _spec(design, **kw):
    base = dict(robot=design.robot.name, joints=list(design.robot.joint_names), controllers=["taylor_pd"],
                uncertainty={"mass": 0.05, "payload": 0.0, "viscous": 0.0}, samples=4, seed=0, method="sobol",
                reference="setpoint:0.5", sensors="ideal", t_end=1.0, dt=1e-4, Ts=1e-4, window=None, saturate=True)
    base.update(kw)
    return sw.SweepSpec(**base)


def test_the_key_follows_what_the_certificate_depends_on():
    d = make_design(load_robot("pendulum1"))
    s = _spec(d)
    k = sc.cache_key(d, s, "taylor_pd", 10.0)
    # the same certificate: other samples, seed, sensors, duration
    for same in (dict(samples=99, seed=3), dict(sensors="pendulum"), dict(t_end=5.0)):
        assert sc.cache_key(d, _spec(d, **same), "taylor_pd", 10.0) == k
    # another certificate: reference, box, controller, budget, operating point, the robot's model
    others = [sc.cache_key(d, _spec(d, reference="setpoint:0.6"), "taylor_pd", 10.0),
              sc.cache_key(d, _spec(d, uncertainty={"mass": 0.1, "payload": 0.0, "viscous": 0.0}), "taylor_pd", 10.0),
              # the extra viscous friction is a parameter of the certificate (issue 20 item 3)
              sc.cache_key(d, _spec(d, uncertainty={"mass": 0.05, "payload": 0.0, "viscous": 0.1}), "taylor_pd", 10.0),
              sc.cache_key(d, s, "computed_torque", 10.0), sc.cache_key(d, s, "taylor_pd", 20.0),
              sc.cache_key(make_design(d.robot, [0.2]), s, "taylor_pd", 10.0)]
    r2 = load_robot("pendulum1")
    j = r2.spec.joints[0]
    from rfl_codegen.model.robot import Robot

    heavier = Robot(dataclasses.replace(r2.spec, joints=(dataclasses.replace(j, mass=j.mass * 1.01),)))
    others.append(sc.cache_key(make_design(heavier), s, "taylor_pd", 10.0))
    assert len({k, *others}) == len(others) + 1


def test_concurrent_equals_in_process_and_a_repeat_reads_the_cache(cache, monkeypatch):
    d = make_design(load_robot("pendulum1"))
    s = _spec(d, sensors="pendulum")
    direct = sw.certificate_bounds(d, s, budget=20.0)["taylor_pd"]
    assert direct["verdict"] == "certified" and direct["bound"][0] > 0
    p = sc.start(d, s, 20.0)
    assert set(p.procs) == {"taylor_pd"}  # running in its own process
    got = p.result()["taylor_pd"]
    p.close()
    assert got["verdict"] == direct["verdict"] and got["notes"] == direct["notes"]
    np.testing.assert_allclose(got["bound"], direct["bound"], rtol=1e-12)
    assert any("pendulum sensor chain" in n for n in got["notes"])
    # a repeat (another sensor chain, another seed: the same certificate) computes nothing
    monkeypatch.setattr(sc, "_one", lambda *a: pytest.fail("recomputed a cached certificate"))
    again = sc.start(d, _spec(d, seed=5), 20.0)
    assert again.cached == ["taylor_pd"] and not again.procs
    rep = again.result()["taylor_pd"]
    assert rep["bound"] == got["bound"] and not any("pendulum sensor chain" in n for n in rep["notes"])
    # an entry that is not exactly right is ignored
    key = sc.cache_key(d, s, "taylor_pd", 20.0)
    path = cache / "certificates" / f"{key}.json"
    path.write_text(path.read_text().replace(key, "0" * 64))
    assert sc.load(key) is None


def test_budget_spent_is_not_cached(cache, monkeypatch):
    d = make_design(load_robot("pendulum1"))
    s = _spec(d)
    monkeypatch.setattr(sc, "_one", lambda *a: {"verdict": "budget spent", "bound": None, "reasons": ["x"],
                                               "notes": []})
    sc.start(d, s, 1.0, concurrent=False).result()
    assert sc.load(sc.cache_key(d, s, "taylor_pd", 1.0)) is None


def test_a_concurrent_budget_spent_counts_cpu_time_and_is_cached_for_this_host(cache, monkeypatch):
    """Beside the runs the certificate's budget is CPU time (a wall-clock one would end sooner the busier the runs
    keep the cores), so its "budget spent" depends on this host's speed only: stored under a key with the host,
    and a repeat computes nothing; in this process (wall clock) it is still not stored."""
    import os

    d = make_design(load_robot("pendulum1"))
    s = _spec(d)

    def spent(*a):
        return {"verdict": "budget spent", "bound": None, "reasons": [f"clock {os.environ.get('RFL_BUDGET_CLOCK')}"],
                "notes": []}

    monkeypatch.setattr(sc, "_one", spent)
    monkeypatch.delenv("RFL_BUDGET_CLOCK", raising=False)
    p = sc.start(d, s, 1.0)
    assert set(p.procs) == {"taylor_pd"}
    got = p.result()["taylor_pd"]
    p.close()
    assert got["reasons"] == ["clock cpu"] and "RFL_BUDGET_CLOCK" not in os.environ  # only the child's clock
    key = sc.cache_key(d, s, "taylor_pd", 1.0)
    assert sc.load(key) is None and sc.load(sc.budget_key(key))["reasons"] == ["clock cpu"]
    monkeypatch.setattr(sc, "_one", lambda *a: pytest.fail("recomputed a cached certificate"))
    again = sc.start(d, s, 1.0)
    assert again.cached == ["taylor_pd"] and not again.procs and again.result()["taylor_pd"]["verdict"] == "budget spent"
    # computed in this process (no fork, or a Dask campaign: the wall clock) a stored CPU-clock entry is not used
    monkeypatch.setattr(sc, "_one", spent)
    assert sc.start(d, s, 1.0, concurrent=False).cached == []
