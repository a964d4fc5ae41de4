"""Operation-count tables: every controller, computed torque three ways, plant functions."""

from __future__ import annotations

import casadi as ca

from ..control.laws import CONTROLLERS, controller_function, make_design, plant_functions
from ..model.robot import Robot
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


def opcount_table(robot: Robot, design=None) -> list[dict]:
    design = design or make_design(robot)
    rows = []
    for c in CONTROLLERS:
        rows.append({"function": c, **count_ops(controller_function(design, c))})
    rows.append({"function": "computed_torque (RNEA, no cse)",
                 **count_ops(controller_function(design, "computed_torque", cse=False))})
    rows.append({"function": "computed_torque (explicit M, C dq, G, cse)", **count_ops(computed_torque_explicit(design))})
    rows.append({"function": "computed_torque (explicit M, C dq, G, no cse)",
                 **count_ops(computed_torque_explicit(design, cse=False))})
    for name, f in plant_functions(robot).items():
        rows.append({"function": name, **count_ops(f)})
    return rows
