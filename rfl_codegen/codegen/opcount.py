"""Operation counts: from a CasADi SX algorithm, and independently from emitted C.

Kinds: ``add`` (add/sub), ``mul``, ``div``, ``trig`` (sin/cos/tan and
inverses), ``sqrt``, ``other`` (negation, fabs, sign, exp, ...).  CasADi's
special opcodes map to what the emitted C does: ``SQ`` (``casadi_sq(x)``,
``x*x``) and ``TWICE`` (``2.*x``) are multiplications.  ``flops`` is
add + mul + div + trig + sqrt.
"""

from __future__ import annotations

import re
from collections import Counter

import casadi as ca

KINDS = ("add", "mul", "div", "trig", "sqrt", "other")

_OP_KIND = {
    ca.OP_ADD: "add",
    ca.OP_SUB: "add",
    ca.OP_MUL: "mul",
    ca.OP_SQ: "mul",
    ca.OP_TWICE: "mul",
    ca.OP_DIV: "div",
    ca.OP_INV: "div",
    ca.OP_SIN: "trig",
    ca.OP_COS: "trig",
    ca.OP_TAN: "trig",
    ca.OP_ASIN: "trig",
    ca.OP_ACOS: "trig",
    ca.OP_ATAN: "trig",
    ca.OP_ATAN2: "trig",
    ca.OP_SQRT: "sqrt",
}
_NOT_OPS = {ca.OP_CONST, ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_PARAMETER, ca.OP_ASSIGN}


def count_ops(function: ca.Function) -> dict[str, int]:
    """Count the arithmetic of an SX Function's algorithm by kind.

    Parameters
    ----------
    function : casadi.Function
        An SX Function (MX Functions are expanded first).

    Returns
    -------
    dict
        Counts for each of ``KINDS`` plus ``flops`` and ``instructions``.
    """
    f = function
    if not f.is_a("SXFunction"):
        f = f.expand()
    c = Counter({k: 0 for k in KINDS})
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        if op in _NOT_OPS:
            continue
        c[_OP_KIND.get(op, "other")] += 1
    out = dict(c)
    out["flops"] = sum(out[k] for k in ("add", "mul", "div", "trig", "sqrt"))
    out["instructions"] = int(f.n_instructions())
    return out


# ------------------------------------------------------------------ from C

_C_CALL_KIND = {
    "casadi_sq": "mul",
    "sin": "trig", "cos": "trig", "tan": "trig", "asin": "trig", "acos": "trig", "atan": "trig", "atan2": "trig",
    "sinf": "trig", "cosf": "trig", "tanf": "trig", "asinf": "trig", "acosf": "trig", "atanf": "trig",
    "atan2f": "trig", "sqrt": "sqrt", "sqrtf": "sqrt",
}
_FUNC_RE = re.compile(r"^static int (casadi_f\d+)\(const casadi_real\*\* arg.*?^\}", re.S | re.M)


def casadi_bodies(source: str) -> dict[str, str]:
    """The algorithm functions ``casadi_fN`` of a CasADi-generated C file."""
    return {m.group(1): m.group(0) for m in _FUNC_RE.finditer(source)}


def count_c_ops(source: str, function: str | None = None) -> dict[str, int]:
    """Count arithmetic in emitted C by parsing it with pycparser (independent of CasADi).

    Counts binary ``+ - * /``, unary minus and calls to maths functions inside
    the CasADi algorithm function(s) ``casadi_fN`` (all of them, or just
    ``function``).
    """
    from pycparser import c_ast, c_parser

    bodies = casadi_bodies(source)
    if function is not None:
        bodies = {function: bodies[function]}
    c = Counter({k: 0 for k in KINDS})

    class V(c_ast.NodeVisitor):
        def visit_BinaryOp(self, node):
            if node.op in ("+", "-"):
                c["add"] += 1
            elif node.op == "*":
                c["mul"] += 1
            elif node.op == "/":
                c["div"] += 1
            elif node.op in ("<", ">", "<=", ">=", "==", "!=", "&&", "||"):
                if not _is_guard(node):
                    c["other"] += 1
            self.generic_visit(node)

        def visit_UnaryOp(self, node):
            if node.op == "-" and not isinstance(node.expr, c_ast.Constant):
                c["other"] += 1
            elif node.op == "!":
                c["other"] += 1
            self.generic_visit(node)

        def visit_FuncCall(self, node):
            name = node.name.name if isinstance(node.name, c_ast.ID) else ""
            c[_C_CALL_KIND.get(name, "other")] += 1
            self.generic_visit(node)

    def _is_guard(node):
        # "if (res[0]!=0)" and "arg[0]? ..." are pointer guards, not arithmetic
        return node.op == "!=" and isinstance(node.right, c_ast.Constant) and isinstance(node.left, c_ast.ArrayRef)

    parser = c_parser.CParser()
    for body in bodies.values():
        text = "typedef double casadi_real; typedef int casadi_int;\n" + body
        ast = parser.parse(text)
        V().visit(ast)
    out = dict(c)
    out["flops"] = sum(out[k] for k in ("add", "mul", "div", "trig", "sqrt"))
    return out


def _near(v: float, target: float) -> bool:
    return abs(v - target) <= 1e-12 * max(1.0, abs(target))


def trivial_ops(function: ca.Function) -> list[str]:
    """Instructions that multiply by 0 or +-1 or add 0 (a constant operand), which lean code never has.

    Constants within 1e-12 of 0 or +-1 count too: they are what ``np.cos(np.pi / 2) = 6e-17``
    leaves behind when exact zeros were not folded."""
    f = function if function.is_a("SXFunction") else function.expand()
    const: dict[int, float] = {}
    bad = []
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        outs = f.instruction_output(k)
        if op == ca.OP_CONST:
            const[outs[0]] = float(f.instruction_constant(k))
            continue
        ins = f.instruction_input(k)
        if op in (ca.OP_MUL, ca.OP_ADD, ca.OP_SUB):
            vals = [const.get(i) for i in ins[:2]]
            if op == ca.OP_MUL and any(v is not None and (_near(v, 0) or _near(abs(v), 1)) for v in vals):
                bad.append(f"instruction {k}: multiplication by {vals}")
            if op in (ca.OP_ADD, ca.OP_SUB) and any(v is not None and _near(v, 0) for v in vals):
                bad.append(f"instruction {k}: addition of 0")
        if outs:
            for o in outs:
                const.pop(o, None)
    return bad


__all__ = ["KINDS", "casadi_bodies", "count_c_ops", "count_ops", "trivial_ops"]
