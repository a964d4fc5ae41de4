"""Operation-count tables: every controller, computed torque three ways, plant functions."""

from __future__ import annotations

import casadi as ca

from ..control.design import Design
from ..control.laws import controller_function, plant_functions
from .opcount import count_ops


def computed_torque_explicit(design, cse: bool = True) -> ca.Function:
    """Computed torque (35) from explicit M(q), C(q, dq) dq and G(q) (for comparison with the RNEA form)."""
    robot = design.robot
    d = robot.dynamics
    n = robot.n
    q_d, dq_d, ddq_d = (ca.SX.sym(k, n) for k in ("q_d", "dq_d", "ddq_d"))
    e, de = q_d - d.q, dq_d - d.dq
    v = ddq_d + ca.mtimes(ca.DM(design.lambda2), e) + ca.mtimes(ca.DM(design.lambda1), de)
    tau = ca.mtimes(d.M, v) + d.Cdq + d.G + d.friction
    return ca.Function("computed_torque_explicit", [d.q, d.dq, q_d, dq_d, ddq_d], [ca.densify(tau)],
                       {"cse": True} if cse else {})


def opcount_table(design: Design) -> list[dict]:
    """Operation counts of every controller of ``design``, computed torque three ways, and the plant functions."""
    rows = []
    for c in design.controllers:
        rows.append({"function": c, **count_ops(controller_function(design, c))})
    if "computed_torque" in design.controllers:
        rows += _computed_torque_rows(design)
    for name, f in plant_functions(design.robot).items():
        rows.append({"function": name, **count_ops(f)})
    return rows


def _computed_torque_rows(design: Design) -> list[dict]:
    rows = []
    rows.append({"function": "computed_torque (RNEA, no cse)",
                 **count_ops(controller_function(design, "computed_torque", cse=False))})
    rows.append({"function": "computed_torque (explicit M, C dq, G, cse)", **count_ops(computed_torque_explicit(design))})
    rows.append({"function": "computed_torque (explicit M, C dq, G, no cse)",
                 **count_ops(computed_torque_explicit(design, cse=False))})
    return rows


__all__ = ["computed_torque_explicit", "opcount_table"]
