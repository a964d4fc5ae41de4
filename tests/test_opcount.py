"""Operation counts: CasADi's algorithm against the emitted C parsed with pycparser, and the lower limit."""

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.emit import GenOptions, render_package
from rfl_codegen.codegen.opcount import count_c_ops, count_ops, trivial_ops
from rfl_codegen.codegen.opcount_report import opcount_table
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function, law_form
from rfl_codegen.control.registry import REGISTRY, TAYLOR_CONTROLLERS
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot

KINDS = ("add", "mul", "div", "trig", "sqrt")


def cases():
    out = [("pendulum1", load_robot("pendulum1"), {}), ("exo4", load_robot("exo4"), {})]
    r = Robot(random_spec(5, 11))
    out.append(("random5", r, {"omega": [5.0] * 5, "at": [0.1] * 5}))
    return out


@pytest.mark.parametrize("prec", ["double", "float"])
@pytest.mark.parametrize("label,robot,kw", cases(), ids=[c[0] for c in cases()])
def test_c_source_counts_equal_casadi_counts(label, robot, kw, prec):
    pkg = render_package(make_design(robot, **kw), GenOptions(precision=prec, functions=("all",)))  # render only
    src = pkg.files[f"rfl_{pkg.c_name}_casadi.c"].decode()
    for k, (name, f) in enumerate(pkg.functions.items()):
        a = count_ops(f)
        c = count_c_ops(src, f"casadi_f{k}")
        assert {x: a[x] for x in KINDS} == {x: c[x] for x in KINDS}, (name, a, c)
        assert pkg.manifest["functions"][name]["ops"] == a


def needed_products(mats):
    """The fewest multiplications a constant linear law sum_M M x_M needs: one per distinct
    non-zero, non-unit coefficient in each column (equal coefficients of the same input
    are one product, which CSE shares)."""
    return sum(len({float(v) for v in M[:, j] if v != 0 and abs(v) != 1}) for M in mats for j in range(M.shape[1]))


def structural_coefficients(design, name):
    """The limit of eq. (8) as written: Kp e + Kd e' + A ddq_dr + B q_dr + D dq_dr."""
    g = design.gains[name]
    L = g.lin
    mats = [g.Kp, g.Kd, L.A]
    if REGISTRY[name].uses("B"):
        mats.append(L.B)
    if REGISTRY[name].uses("D"):
        mats.append(L.D)
    return needed_products(mats)


def factored_coefficients(design, name):
    """The limit of the factored law A (ddq_dr + L1 e' + L2 e) + B q_r + D dq_r + B0: the products of
    L1 e' and L2 e, then one product per distinct coefficient of A on v, of B on q_r, of D on dq_r."""
    L = design.gains[name].lin
    mats = [design.lambda1, design.lambda2, L.A]
    if REGISTRY[name].uses("B"):
        mats.append(L.B)
    if REGISTRY[name].uses("D"):
        mats.append(L.D)
    return needed_products(mats)


def limit_cases():
    out = [(rn, load_robot(rn), {}) for rn in ("pendulum1", "exo4", "puma560")]
    for n, seed in ((3, 1), (5, 11), (7, 4)):
        out.append((f"random{n}s{seed}", Robot(random_spec(n, seed)),
                    {"omega": list(np.linspace(4.0, 9.0, n)), "at": [0.1] * n}))
    return out


@pytest.mark.parametrize("label,robot,kw", limit_cases(), ids=[c[0] for c in limit_cases()])
@pytest.mark.parametrize("name", TAYLOR_CONTROLLERS)
def test_taylor_pd_multiplications_meet_the_factored_limit(label, robot, kw, name):
    design = make_design(robot, **kw)
    assert law_form(design, name) == "factored"
    f = controller_function(design, name)
    assert count_ops(f)["mul"] == factored_coefficients(design, name)
    assert trivial_ops(f) == []
    # the direct form of eq. (8) still meets its own limit, and is never cheaper
    fd = controller_function(design, name, law="direct")
    assert count_ops(fd)["mul"] == structural_coefficients(design, name)
    assert trivial_ops(fd) == []
    assert count_ops(f)["mul"] <= count_ops(fd)["mul"]
    assert count_ops(f)["add"] <= count_ops(fd)["add"]


def test_factored_savings_on_the_bundled_arms():
    """nnz(Kp) + nnz(Kd) products saved, less the 2n of the Lambdas: exo4 and the PUMA 560."""
    got = {}
    for rn in ("exo4", "puma560"):
        d = make_design(load_robot(rn))
        got[rn] = (count_ops(controller_function(d, "taylor_pd"))["mul"],
                   count_ops(controller_function(d, "taylor_pd", law="direct"))["mul"])
        g = d.gains["taylor_pd"]
        saved = int(np.count_nonzero(g.Kp) + np.count_nonzero(g.Kd)) - 2 * d.robot.n
        assert got[rn][1] - got[rn][0] == saved, (rn, got[rn], saved)
    # puma560 at its design point (qn with the shoulder 5 deg inside its limit): B and D fill in more than at qn
    assert got == {"exo4": (22, 36), "puma560": (43, 79)}


def test_given_gains_stay_direct():
    from rfl_codegen.control.design import given_design

    e = load_robot("exo4")
    d = make_design(e)
    g = given_design(e, d.gains["taylor_pd"].Kp, d.gains["taylor_pd"].Kd, lambda1=d.lambda1, lambda2=d.lambda2)
    assert law_form(g, "taylor_pd") == "direct"
    assert count_ops(controller_function(g, "taylor_pd"))["mul"] == structural_coefficients(g, "taylor_pd")
    # a Lambdas design edited by hand (gains no longer A L2 - B) falls back to direct
    d.gains["u1"].Kp = d.gains["u1"].Kp * 1.01
    assert law_form(d, "u1") == "direct"
    assert law_form(d, "taylor_pd") == "factored"


def test_exo4_published_sparse_model_reaches_the_limit():
    """With the paper's own sparse A and B, eq. (8) as written needs exactly 36 multiplications, one per
    coefficient; factored, 8 (A) + 6 (B) + 2 x 4 (the Lambdas) = 22."""
    from rfl_codegen.control.design import Design
    from rfl_codegen.control.gains import design_gains
    from tests.test_gains import published_lin

    e = load_robot("exo4")
    lin = published_lin(e)
    g = design_gains(lin, [120, 80, 60, 80], [3600, 1600, 900, 1600])
    design = Design(e, lin.point.q_l, g.lambda1, g.lambda2, {"taylor_pd": g})
    fd = controller_function(design, "taylor_pd", law="direct")
    expect = needed_products([g.Kp, g.Kd, lin.A, lin.B])
    assert expect == 14 + 8 + 8 + 6  # Kp = A L2 - B has the pattern of A and of B; then Kd, A, B
    assert count_ops(fd)["mul"] == expect
    assert trivial_ops(fd) == []
    f = controller_function(design, "taylor_pd")
    assert count_ops(f)["mul"] == needed_products([g.lambda1, g.lambda2, lin.A, lin.B]) == 4 + 4 + 8 + 6
    assert trivial_ops(f) == []


def test_trivial_ops_detects_unfolded_zeros(monkeypatch):
    """Without exact quarter-turn trigonometry the DH twists leave 6e-17 'zeros' and the counts grow."""
    import math

    import casadi as ca

    x = ca.SX.sym("x")
    assert trivial_ops(ca.Function("g", [x], [x * math.cos(math.pi / 2) + x])) != []
    e = load_robot("exo4")
    lean = count_ops(controller_function(make_design(e), "computed_torque"))
    from rfl_codegen.model import chain

    monkeypatch.setattr(chain, "exact_cos_sin", lambda a: (math.cos(a), math.sin(a)))
    e2 = load_robot("exo4")
    f2 = controller_function(make_design(e2), "computed_torque")
    assert trivial_ops(f2) != []
    assert count_ops(f2)["mul"] > lean["mul"]
    assert trivial_ops(controller_function(make_design(e), "computed_torque")) == []


def test_computed_torque_three_ways():
    rows = {r["function"]: r for r in opcount_table(make_design(load_robot("exo4")))}
    rnea = rows["computed_torque"]["mul"]
    explicit = rows["computed_torque (explicit M, C dq, G, cse)"]["mul"]
    assert rnea < explicit
    assert rows["computed_torque (explicit M, C dq, G, no cse)"]["mul"] >= explicit
