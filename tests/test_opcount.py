"""Operation counts: CasADi's algorithm against the emitted C parsed with pycparser, and the lower limit."""

import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.emit import GenOptions, render_package
from rfl_codegen.codegen.opcount import count_c_ops, count_ops, trivial_ops
from rfl_codegen.codegen.opcount_report import opcount_table
from rfl_codegen.control.design import make_design
from rfl_codegen.control.laws import controller_function
from rfl_codegen.control.registry import TAYLOR_CONTROLLERS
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
    pkg = render_package(make_design(robot, **kw), GenOptions(precision=prec))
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
    g = design.gains[name]
    L = g.lin
    mats = [g.Kp, g.Kd, L.A]
    if name in ("u2", "u3", "taylor_pd"):
        mats.append(L.B)
    if name in ("u3", "taylor_pd"):
        mats.append(L.D)
    return needed_products(mats)


@pytest.mark.parametrize("robot", [load_robot("exo4"), load_robot("pendulum1")], ids=lambda r: r.name)
@pytest.mark.parametrize("name", TAYLOR_CONTROLLERS)
def test_taylor_pd_multiplications_meet_the_lower_limit(robot, name):
    design = make_design(robot)
    f = controller_function(design, name)
    assert count_ops(f)["mul"] == structural_coefficients(design, name)
    assert trivial_ops(f) == []


def test_exo4_published_sparse_model_reaches_the_limit():
    """With the paper's own sparse A and B the law needs exactly 36 multiplications, one per coefficient."""
    from rfl_codegen.control.design import Design
    from rfl_codegen.control.gains import design_gains
    from tests.test_gains import published_lin

    e = load_robot("exo4")
    lin = published_lin(e)
    g = design_gains(lin, [120, 80, 60, 80], [3600, 1600, 900, 1600])
    design = Design(e, lin.point.q_l, g.lambda1, g.lambda2, {"taylor_pd": g})
    f = controller_function(design, "taylor_pd")
    expect = needed_products([g.Kp, g.Kd, lin.A, lin.B])
    assert expect == 14 + 8 + 8 + 6  # Kp = A L2 - B has the pattern of A and of B; then Kd, A, B
    assert count_ops(f)["mul"] == expect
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
