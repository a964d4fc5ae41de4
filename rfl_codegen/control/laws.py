"""The controllers as CasADi Functions: the Taylor-PD variants and computed torque.

Every controller has the inputs ``q, dq, q_d, dq_d, ddq_d`` (absolute joint
values) and the output ``tau``.  With ``e = q_d - q`` and the reference
measured from the operating point (``q_dr = q_d - q_l``, ``dq_dr = dq_d - dq_l``,
``ddq_dr = ddq_d - ddq_l``):

=================  ==========================================================  =========
name               law                                                         gains of
=================  ==========================================================  =========
``u1``             Kp e + Kd e' + A ddq_dr                                     model (3)
``u2``             u1 + B q_dr                                                 model (4)
``u3``             u2 + D dq_dr                                                model (5)
``taylor_pd``      u3 + B0, eq. (8)                                            model (6)
``computed_torque``  M(q)(ddq_d + L2 e + L1 e') + C(q, dq) dq + G(q) + F dq,     eq. (35)
                   built from the RNEA (never an explicit M)
=================  ==========================================================  =========

(The paper's Table 6 writes u2 = u1 + B(q_r - q_l); with e = q_d - q_r that is
the B q_d term of (8), which is what is implemented.)  Names, terms, models and
the paper's labels per table are in :mod:`rfl_codegen.control.registry`; the
gains in a :class:`~rfl_codegen.control.design.Design`.

By default gains, A, B, D, B0 and the operating point are baked in as
constants, so CasADi folds every exact zero and one.  With
``runtime_params=True`` they become one extra input ``p`` (see
:class:`ParamLayout`) for retuning in the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..model.dynamics import rnea
from ..model.robot import Robot
from .design import Design
from .registry import controller

INPUTS = ("q", "dq", "q_d", "dq_d", "ddq_d")
MATRIX_PARAMS = {"Kp", "Kd", "A", "B", "D", "lambda1", "lambda2"}


@dataclass
class ParamLayout:
    """Offsets of the run-time parameter vector ``p`` (all matrices row-major)."""

    n: int
    fields: list[tuple[str, int, int]] = field(default_factory=list)  # name, offset, size

    @classmethod
    def for_controller(cls, name: str, n: int) -> ParamLayout:
        names = ["Kp", "Kd", "A", "B", "D", "B0", "q_l", "dq_l", "ddq_l"] if controller(name).taylor else [
            "lambda1", "lambda2", "q_l", "dq_l"]
        sizes = {"Kp": n * n, "Kd": n * n, "A": n * n, "B": n * n, "D": n * n, "lambda1": n * n,
                 "lambda2": n * n, "B0": n, "q_l": n, "dq_l": n, "ddq_l": n}
        out, off = [], 0
        for nm in names:
            out.append((nm, off, sizes[nm]))
            off += sizes[nm]
        return cls(n, out)

    @property
    def size(self) -> int:
        return sum(s for _, _, s in self.fields)

    def pack(self, values: dict) -> np.ndarray:
        v = np.zeros(self.size)
        for nm, off, sz in self.fields:
            v[off : off + sz] = np.asarray(values[nm], dtype=float).reshape(-1)  # row-major
        return v

    def unpack_sym(self, p: ca.SX) -> dict:
        out = {}
        for nm, off, sz in self.fields:
            blk = p[off : off + sz]
            out[nm] = ca.reshape(blk, self.n, self.n).T if nm in MATRIX_PARAMS else blk  # row-major
        return out


def _const(a):
    return ca.DM(np.asarray(a, dtype=float))


def controller_function(design: Design, name: str, runtime_params: bool = False, fname: str | None = None,
                        cse: bool = True) -> ca.Function:
    """The CasADi Function of controller ``name`` (see the module table)."""
    spec = controller(name)
    design.require(name)
    robot = design.robot
    n = robot.n
    syms = {k: ca.SX.sym(k, n) for k in INPUTS}
    q, dq, q_d, dq_d, ddq_d = (syms[k] for k in INPUTS)
    ins = [syms[k] for k in INPUTS]
    names = list(INPUTS)
    if runtime_params:
        lay = ParamLayout.for_controller(name, n)
        p = ca.SX.sym("p", lay.size)
        P = lay.unpack_sym(p)
        ins.append(p)
        names.append("p")
    else:
        P = {k: _const(v) for k, v in design.values(name).items()}
    e = q_d - q
    de = dq_d - dq
    if not spec.taylor:  # computed torque, eq. (35)
        v = ddq_d + ca.mtimes(P["lambda2"], e) + ca.mtimes(P["lambda1"], de)
        tau = rnea(robot.chain, q, dq, v) + robot.dynamics.friction_of(dq)
    else:
        tau = ca.mtimes(P["Kp"], e) + ca.mtimes(P["Kd"], de) + ca.mtimes(P["A"], ddq_d - P["ddq_l"])
        if spec.uses("B"):
            tau = tau + ca.mtimes(P["B"], q_d - P["q_l"])
        if spec.uses("D"):
            tau = tau + ca.mtimes(P["D"], dq_d - P["dq_l"])
        if spec.uses("B0"):
            tau = tau + P["B0"]
    opts = {"cse": True} if cse else {}
    # dense outputs: the C API writes every element, structural zeros included
    return ca.Function(fname or name, ins, [ca.densify(tau)], names, ["tau"], opts)


def plant_functions(robot: Robot, prefix: str = "", cse: bool = True) -> dict[str, ca.Function]:
    """Plant functions for software-in-the-loop: tau, forward dynamics, M, C dq, G."""
    d = robot.dynamics
    opts = {"cse": True} if cse else {}
    q, dq, ddq, u = d.q, d.dq, d.ddq, d.u
    def fn(name, ins, out, in_names, out_name):
        # dense outputs: the C API writes every element, structural zeros included
        return ca.Function(prefix + name, ins, [ca.densify(out)], in_names, [out_name], opts)

    return {
        "inverse_dynamics": fn("inverse_dynamics", [q, dq, ddq], d.tau, ["q", "dq", "ddq"], "tau"),
        "forward_dynamics": fn("forward_dynamics", [q, dq, u], d.ddq_fd, ["q", "dq", "tau"], "ddq"),
        # M' so that CasADi's column-major storage is row-major M
        "mass_matrix": fn("mass_matrix", [q], d.M.T, ["q"], "M"),
        "coriolis_torque": fn("coriolis_torque", [q, dq], d.Cdq, ["q", "dq"], "Cdq"),
        "gravity_torque": fn("gravity_torque", [q], d.G, ["q"], "G"),
    }


__all__ = ["INPUTS", "MATRIX_PARAMS", "ParamLayout", "controller_function", "plant_functions"]
