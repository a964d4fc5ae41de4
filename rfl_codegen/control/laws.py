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

Two exact forms of the Taylor-PD family (:data:`FORMS`).  ``direct`` is (8)
as written.  When the gains come from Lambdas (``Design.source ==
"lambdas"``), Kp = A Lambda2 - B_m and Kd = A Lambda1 - D_m with B_m, D_m the
B, D of the variant's own model, which are zero exactly where the law leaves
the term out (models (3), (4) have D = 0, model (3) B = 0).  Then, with
e = q_d - q, q_dr = q_d - q_l:

    Kp e + B_m q_dr = A Lambda2 e + B_m (q_dr - e) = A Lambda2 e + B_m (q - q_l)
    Kd e' + D_m dq_dr = A Lambda1 e' + D_m (dq - dq_l)

so that (8) is ``factored``:

    u = A (ddq_dr + Lambda1 e' + Lambda2 e) + B (q - q_l) + D (dq - dq_l) + B0

with B, D, B0 present only where the variant uses them (the registry's
``uses``).  It needs nnz(A) + nnz(B) + nnz(D) multiplications plus those
of Lambda1 e' and Lambda2 e (n each for diagonal Lambdas; entries of +-1
are free), against nnz(Kp) + nnz(Kd) + nnz(A) + nnz(B) + nnz(D).
:func:`law_form` picks the form: factored for a Lambdas design with
constants, direct for given gains; with run-time parameters the layout
decides (``param_form``: ``direct`` = Kp, Kd, A, B, D, B0, ...;
``factored`` = A, B, D, B0, Lambda1, Lambda2, ...).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import DesignError
from ..model.regroup import rnea_cheapest
from ..model.robot import Robot
from .design import Design
from .registry import controller

INPUTS = ("q", "dq", "q_d", "dq_d", "ddq_d")
MATRIX_PARAMS = {"Kp", "Kd", "A", "B", "D", "lambda1", "lambda2"}
FORMS = ("factored", "direct")
_LAYOUTS = {
    "direct": ["Kp", "Kd", "A", "B", "D", "B0", "q_l", "dq_l", "ddq_l"],
    "factored": ["A", "B", "D", "B0", "lambda1", "lambda2", "q_l", "dq_l", "ddq_l"],
}
#: how far Kp, Kd may be from A Lambda2 - B, A Lambda1 - D (relative to their largest entry) and
#: still count as designed from the Lambdas: rounding only (Ackermann's n = 1 path included)
FACTOR_RTOL = 1e-10


@dataclass
class ParamLayout:
    """Offsets of the run-time parameter vector ``p`` (all matrices row-major)."""

    n: int
    fields: list[tuple[str, int, int]] = field(default_factory=list)  # name, offset, size

    @classmethod
    def for_controller(cls, name: str, n: int, form: str = "direct") -> ParamLayout:
        """The layout of controller ``name``; ``form`` (:data:`FORMS`) picks the Taylor-PD parameter set."""
        if form not in FORMS:
            raise DesignError(f"--param-form: must be one of {', '.join(FORMS)}, got {form!r}")
        names = _LAYOUTS[form] if controller(name).taylor else ["lambda1", "lambda2", "q_l", "dq_l"]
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


def factorable(design: Design, name: str) -> bool:
    """True if the gains of Taylor-PD variant ``name`` are Kp = A Lambda2 - B, Kd = A Lambda1 - D
    on its own model, with B, D zero where the law leaves them out (see the module docstring)."""
    spec = controller(name)
    if not spec.taylor or design.source != "lambdas" or design.lambda1 is None or design.lambda2 is None:
        return False
    g = design.gains[name]
    L = g.lin
    if (not spec.uses("B") and np.any(L.B != 0)) or (not spec.uses("D") and np.any(L.D != 0)):
        return False
    for K, F in ((g.Kp, L.A @ design.lambda2 - L.B), (g.Kd, L.A @ design.lambda1 - L.D)):
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(F))):
            return False  # e.g. Ackermann overflowed: emit what the design holds, refused downstream
        if not np.max(np.abs(K - F), initial=0.0) <= FACTOR_RTOL * max(np.max(np.abs(K), initial=0.0), 1e-300):
            return False
    return True


def law_form(design: Design, name: str, runtime_params: bool = False, param_form: str = "direct") -> str:
    """The form controller ``name`` is emitted in: ``"factored"`` or ``"direct"`` (see the module docstring).

    Computed torque has one form (reported as ``"direct"``).  Constants: factored when
    :func:`factorable`, else direct.  Run-time parameters: ``param_form``; factored needs a
    design whose gains come from the Lambdas.
    """
    if param_form not in FORMS:
        raise DesignError(f"--param-form: must be one of {', '.join(FORMS)}, got {param_form!r}")
    if not controller(name).taylor:
        return "direct"
    if runtime_params:
        if param_form == "factored" and not factorable(design, name):
            raise DesignError(f"--param-form factored: the gains of {name} do not come from Lambda1, Lambda2 "
                              f"(design source {design.source!r}); use --param-form direct")
        return param_form
    return "factored" if factorable(design, name) else "direct"


def _model_terms(tau, P, spec, q, dq):
    """tau + B (q - q_l) + D (dq - dq_l) + B0, with the terms the variant's model uses (eq. 6)."""
    if spec.uses("B"):
        tau = tau + ca.mtimes(P["B"], q - P["q_l"])
    if spec.uses("D"):
        tau = tau + ca.mtimes(P["D"], dq - P["dq_l"])
    if spec.uses("B0"):
        tau = tau + P["B0"]
    return tau


def controller_function(design: Design, name: str, runtime_params: bool = False, fname: str | None = None,
                        cse: bool = True, param_form: str = "direct", law: str | None = None) -> ca.Function:
    """The CasADi Function of controller ``name`` (see the module table).

    ``param_form`` is the run-time parameter layout (with ``runtime_params``); ``law`` forces
    the form of the expression (``"direct"``: eq. (8) as written, the cross-check's reference;
    default :func:`law_form`).
    """
    spec = controller(name)
    design.require(name)
    robot = design.robot
    n = robot.n
    form = law_form(design, name, runtime_params, param_form)
    law = law or form
    if law not in FORMS:
        raise DesignError(f"law form must be one of {', '.join(FORMS)}, got {law!r}")
    if spec.taylor and law == "factored" and form != "factored":
        raise DesignError(f"{name}: the factored law needs gains from Lambda1, Lambda2 (and, with run-time "
                          "parameters, --param-form factored)")
    syms = {k: ca.SX.sym(k, n) for k in INPUTS}
    q, dq, q_d, dq_d, ddq_d = (syms[k] for k in INPUTS)
    ins = [syms[k] for k in INPUTS]
    names = list(INPUTS)
    if runtime_params:
        lay = ParamLayout.for_controller(name, n, form)
        p = ca.SX.sym("p", lay.size)
        P = lay.unpack_sym(p)
        ins.append(p)
        names.append("p")
    else:
        P = {k: _const(v) for k, v in design.values(name).items() if v is not None}
    e = q_d - q
    de = dq_d - dq
    if not spec.taylor:  # computed torque, eq. (35)
        v = ddq_d + ca.mtimes(P["lambda2"], e) + ca.mtimes(P["lambda1"], de)
        # the RNEA from the base (regrouped) inertial parameters when that is cheaper: model/regroup.py
        tau = rnea_cheapest(robot.chain, q, dq, v) + robot.dynamics.friction_of(dq)
    elif law == "factored":
        v = ddq_d - P["ddq_l"] + ca.mtimes(P["lambda1"], de) + ca.mtimes(P["lambda2"], e)
        tau = _model_terms(ca.mtimes(P["A"], v), P, spec, q, dq)
    else:
        if "Kp" not in P:  # the factored parameter set, evaluated as eq. (8)
            B = P["B"] if spec.uses("B") else ca.DM.zeros(n, n)
            D = P["D"] if spec.uses("D") else ca.DM.zeros(n, n)
            P = {**P, "Kp": ca.mtimes(P["A"], P["lambda2"]) - B, "Kd": ca.mtimes(P["A"], P["lambda1"]) - D}
        tau = _model_terms(ca.mtimes(P["Kp"], e) + ca.mtimes(P["Kd"], de) + ca.mtimes(P["A"], ddq_d - P["ddq_l"]),
                           P, spec, q_d, dq_d)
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


__all__ = ["FACTOR_RTOL", "FORMS", "INPUTS", "MATRIX_PARAMS", "ParamLayout", "controller_function", "factorable",
           "law_form", "plant_functions"]
