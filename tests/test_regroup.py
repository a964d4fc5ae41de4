"""Base inertial parameters (model/regroup.py): the same tau from fewer parameters, and a cheaper computed torque."""

import casadi as ca
import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.opcount import count_ops, trivial_ops
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.model.dynamics import rnea
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.regroup import NAMES, cheapest_model, regroup, rnea_base, rnea_cheapest, standard_parameters
from rfl_codegen.model.robot import Robot

from .test_urdf import erd_path, need_module

CHAINS = ([("dh", n, s) for n in (1, 2, 3, 6, 9) for s in (0, 1)] + [("mdh", n, s) for n in (1, 3, 6, 7) for s in (0, 2)]
          + [("mixed", n, s) for n in (2, 4, 7) for s in (0, 3)])


def random_robot(kind, n, seed):
    kinds = {"dh": ("dh",), "mdh": ("mdh",), "mixed": ("dh", "mdh", "placement")}[kind]
    return Robot(random_spec(n, seed, kinds=kinds, prismatic=kind == "mixed", name=f"{kind}{n}_{seed}"))


def robots():
    out = [(name, load_robot(name)) for name in ("pendulum1", "exo4", "puma560")]
    out += [(f"{k}{n}_s{s}", random_robot(k, n, s)) for k, n, s in CHAINS]
    return out


ROBOTS = robots()


def tau_functions(chain, n):
    q, dq, ddq = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq"))
    orig = ca.Function("orig", [q, dq, ddq], [rnea(chain, q, dq, ddq)])
    base = ca.Function("base", [q, dq, ddq], [rnea_base(regroup(chain), q, dq, ddq)])
    return orig, base


def rel_max(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))


def assert_same_tau(chain, n, rng, k=25):
    orig, base = tau_functions(chain, n)
    for _ in range(k):
        q, dq, ddq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-5, 5, n)
        assert rel_max(np.array(orig(q, dq, ddq)), np.array(base(q, dq, ddq))) < 1e-9


@pytest.mark.parametrize("name,robot", ROBOTS, ids=[r[0] for r in ROBOTS])
def test_regrouped_tau_equals_the_original(name, robot, rng):
    assert_same_tau(robot.chain, robot.n, rng)
    std, base = standard_parameters(robot.chain), regroup(robot.chain)
    assert base.count_nonzero() < std.count_nonzero()  # not the fallback to the standard parameters


@pytest.mark.parametrize("rel,tip", [("ur_description/urdf/ur5_robot.urdf", None),
                                     ("panda_description/urdf/panda.urdf", "panda_hand")])
def test_regrouped_urdf_arms_against_pinocchio(rel, tip, rng):
    need_module("pinocchio")
    import pinocchio as pin

    path = erd_path(rel)
    r = load_robot(str(path), tip=tip)
    assert_same_tau(r.chain, r.n, rng)
    model = pin.buildModelFromUrdf(str(path))
    lock = [model.getJointId(model.names[i]) for i in range(1, model.njoints) if model.names[i] not in r.joint_names]
    if lock:
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    data = model.createData()
    _, base = tau_functions(r.chain, r.n)
    for _ in range(10):
        q, dq, ddq = rng.uniform(-2.5, 2.5, (3, r.n))
        qp = np.concatenate([[q[i - 1]] if model.joints[i].nq == 1 else [np.cos(q[i - 1]), np.sin(q[i - 1])]
                             for i in range(1, model.njoints)])
        assert rel_max(pin.rnea(model, data, qp, dq, ddq), np.array(base(q, dq, ddq)).ravel()) < 1e-9


def test_puma560_base_parameters():
    """Khalil's regrouping: every mass, MZ and YY moves to the parent; of link 1 only ZZ acts
    (gravity along axis 1); the regrouped values are the textbook combinations."""
    r = load_robot("puma560")
    base, std = regroup(r.chain), standard_parameters(r.chain)
    vec = [dict(zip(NAMES, p.vector())) for p in base.links]
    assert {k for k, v in vec[0].items() if v != 0} == {"zz"}
    assert all(v["m"] == 0 and v["mz"] == 0 and v["yy"] == 0 for v in vec)
    s = [dict(zip(NAMES, p.vector())) for p in std.links]
    # link 6 -> 5 through Rx(-90 deg) (z6 = y5): MY5 = MZ6 + MY5 (zero of its own)
    assert vec[4]["my"] == pytest.approx(s[5]["mz"] + s[4]["my"], rel=1e-14)
    # ZZR1 = ZZ1 + YY2 + everything above that turns about axis 1 (checked by tau, here its sign)
    assert vec[0]["zz"] > s[0]["zz"]
    assert base.count_nonzero() == 21 and std.count_nonzero() == 35


def original_computed_torque(design):
    """Eq. (35) on the original parameters, as the law was emitted before regrouping."""
    robot, n = design.robot, design.robot.n
    q, dq, q_d, dq_d, ddq_d = (ca.SX.sym(k, n) for k in ("q", "dq", "q_d", "dq_d", "ddq_d"))
    v = ddq_d + ca.mtimes(ca.DM(design.lambda2), q_d - q) + ca.mtimes(ca.DM(design.lambda1), dq_d - dq)
    tau = rnea(robot.chain, q, dq, v) + robot.dynamics.friction_of(dq)
    return ca.Function("ct_orig", [q, dq, q_d, dq_d, ddq_d], [ca.densify(tau)], {"cse": True})


def test_puma560_computed_torque_needs_fewer_multiplications():
    d = make_design(load_robot("puma560"))
    before, after = count_ops(original_computed_torque(d)), count_ops(controller_function(d, "computed_torque"))
    assert before["mul"] == 223  # measured before this change (docs/performance.md)
    assert after["mul"] < before["mul"] and after["add"] < before["add"]
    assert after["mul"] <= 185  # measured with the regrouping and the axisymmetric tip
    # sin and cos of q2..q5 once each: q1 never acts, and the last link (ZZ only after regrouping)
    # is computed in the frame before its joint's rotation
    assert after["trig"] == 8
    assert trivial_ops(controller_function(d, "computed_torque")) == []


@pytest.mark.parametrize("name", ["pendulum1", "exo4", "puma560"])
def test_computed_torque_equals_the_original_law(name, rng):
    d = make_design(load_robot(name))
    new, old = controller_function(d, "computed_torque"), original_computed_torque(d)
    assert count_ops(new)["mul"] <= count_ops(old)["mul"]  # never worse: the cheaper parameters are used
    n = d.robot.n
    for _ in range(20):
        args = [rng.uniform(-2, 2, n) for _ in range(5)]
        assert rel_max(np.array(old(*args)), np.array(new(*args))) < 1e-9


def test_cheapest_model_keeps_the_cheaper_parameters():
    """exo4's links have isotropic inertias about their centres of mass, which the original RNEA
    exploits (w x I w = 0): its regrouped RNEA is not cheaper and the original one is kept."""
    e = load_robot("exo4")
    assert cheapest_model(e.chain) is None
    p = load_robot("puma560")
    assert cheapest_model(p.chain) is cheapest_model(p.chain) is not None  # cached per chain
    n = p.n
    q, dq, ddq = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq"))
    f = ca.Function("f", [q, dq, ddq], [rnea_cheapest(p.chain, q, dq, ddq)], {"cse": True})
    g = ca.Function("g", [q, dq, ddq], [rnea(p.chain, q, dq, ddq)], {"cse": True})
    assert count_ops(f)["mul"] < count_ops(g)["mul"]


def test_axisymmetric_tip_needs_no_sine_of_its_joint(rng):
    """A tip link symmetric about its own axis is computed before its joint's rotation: the same tau,
    and neither sin(q_n) nor cos(q_n) in the algorithm."""
    from rfl_codegen.model.regroup import axisymmetric
    from rfl_codegen.model.spec import spec_from_dict

    def joint(i, dh, com, inertia):
        return {"name": f"j{i}", "type": "revolute", "dh": dh, "mass": 1.5, "com": com, "inertia": inertia}

    joints = [joint(1, {"d": 0.3, "a": 0.1, "alpha": 1.5707963267948966}, [0.05, -0.02, 0.01],
                    {"ixx": 0.02, "iyy": 0.03, "izz": 0.025, "ixy": 0.001}),
              joint(2, {"d": 0.0, "a": 0.4, "alpha": 0.0}, [-0.2, 0.01, 0.03], {"ixx": 0.01, "iyy": 0.05, "izz": 0.05}),
              joint(3, {"d": 0.0, "a": 0.0, "alpha": 0.0}, [0.0, 0.0, 0.07], {"ixx": 0.004, "iyy": 0.004, "izz": 0.001})]
    doc = {"schema": 1, "name": "tip", "gravity": [0.0, 0.0, -9.81], "joints": joints}
    r = Robot(spec_from_dict(doc, "<tip>", "0" * 64))
    base = regroup(r.chain)
    assert axisymmetric(base.frames[-1], base.links[-1])
    assert_same_tau(r.chain, r.n, rng)
    q, dq, ddq = (ca.SX.sym(s, 3) for s in ("q", "dq", "ddq"))
    tau = rnea_base(base, q, dq, ddq)
    assert not ca.depends_on(tau, q[2])  # the tip's angle does not act (dq, ddq of the tip do)
    assert ca.depends_on(tau, dq[2]) and ca.depends_on(tau, ddq[2])


def test_regrouped_parameters_are_a_base_set():
    """The non-zero regrouped parameters act independently (no combination of them is idle), and the
    regressor of the PUMA 560 has rank 36, the count of its base parameters (Khalil and Dombre)."""
    from rfl_codegen.model import regroup as rg

    for name, rank in (("puma560", 36), ("exo4", None)):
        r = load_robot(name)
        base = regroup(r.chain)
        W = rg._columns(base, rg._states(r.n, 20, 5))
        tol = 1e-9 * np.abs(W).max()
        nz = np.concatenate([p.vector() for p in base.links]) != 0
        assert np.linalg.matrix_rank(W[:, nz], tol=tol) == nz.sum()
        if rank is not None:
            assert np.linalg.matrix_rank(W, tol=tol) == rank
