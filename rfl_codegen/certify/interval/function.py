"""Rigorous interval upper bounds for CasADi SX expressions.

Three layers:

* :class:`IntervalFunction` walks the algorithm of an SX ``ca.Function`` once
  (``instruction_id`` / ``instruction_input`` / ``instruction_output`` /
  ``instruction_constant``) into a compact program and evaluates it in
  interval arithmetic with outward rounding on many boxes at once: the
  operands are numpy rows, one column per box (kernels in
  :mod:`.ops`).
* :class:`CentredForm` encloses ``g = W f`` (``W`` optional) on a box ``X`` by
  the natural extension intersected with the mean-value form
  ``g(X) in G([c, c]) + J(X) (X - c)``, ``J`` CasADi's exact Jacobian of ``g``
  evaluated in intervals and ``c`` the box centre (itself evaluated as a point
  interval, so the rounding of ``g(c)`` is accounted for).
* :func:`~.interval_bb.bound_max_abs` (in :mod:`.interval_bb`) runs
  branch-and-bound bisection on a box and returns rigorous upper bounds on
  ``max |g_k|`` (and on ``max ||g||_2``), beside lower bounds that are
  themselves rigorous (the smallest ``|g_k|`` over the interval enclosure of
  ``g`` at points actually evaluated: Sobol points, vertices, box centres and
  local maximisers).

The bounds hold for the function as the CasADi graph computes it in exact
real arithmetic with its constants as stored doubles; the input box is the
set of reals ``lo <= x <= hi`` for the given doubles.  Any operation the
evaluator does not know raises :class:`UnsupportedOperationError`, naming it.
A possible domain error (division by an interval containing zero, ``sqrt`` or
``log`` of a negative number, ``tan`` across a pole) makes the enclosure
``[-inf, inf]`` and the bound reports that it cannot be certified.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from . import cbackend
from . import ops as iv

__all__ = [
    "UnsupportedOperationError",
    "IntervalFunction",
    "CentredForm",
    "TaylorForm2",
    "interval_eval",
]


class UnsupportedOperationError(ValueError):
    """The expression graph contains an operation the interval evaluator does not implement.

    Attributes
    ----------
    op : str
        CasADi's name of the operation, e.g. ``"OP_FMOD"``.
    """

    def __init__(self, op: str, function: str = ""):
        self.op = op
        where = f" in CasADi Function {function!r}" if function else ""
        super().__init__(f"interval evaluation: unsupported operation {op}{where}; no enclosure is computed "
                         "rather than a possibly wrong one")


OP_NAMES = {getattr(ca, k): k for k in dir(ca) if k.startswith("OP_")}

_UNARY = {
    "OP_NEG": iv.neg, "OP_SQ": iv.sq, "OP_TWICE": iv.twice, "OP_SQRT": iv.sqrt, "OP_SIN": iv.sin,
    "OP_COS": iv.cos, "OP_TAN": iv.tan, "OP_EXP": iv.exp, "OP_LOG": iv.log, "OP_FABS": iv.fabs,
    "OP_SIGN": iv.sign, "OP_INV": iv.inv, "OP_ATAN": iv.atan, "OP_ASIN": iv.asin, "OP_ACOS": iv.acos,
    "OP_TANH": iv.tanh, "OP_SINH": iv.sinh, "OP_COSH": iv.cosh, "OP_ASINH": iv.asinh, "OP_ACOSH": iv.acosh,
    "OP_ATANH": iv.atanh, "OP_EXPM1": iv.expm1, "OP_LOG1P": iv.log1p, "OP_ERF": iv.erf,
    "OP_FLOOR": iv.floor, "OP_CEIL": iv.ceil, "OP_NOT": iv.not_, "OP_ASSIGN": iv.assign,
}
_BINARY = {
    "OP_ADD": iv.add, "OP_SUB": iv.sub, "OP_MUL": iv.mul, "OP_DIV": iv.div, "OP_POW": iv.pow_,
    "OP_FMIN": iv.fmin, "OP_FMAX": iv.fmax, "OP_ATAN2": iv.atan2, "OP_HYPOT": iv.hypot,
    "OP_LT": iv.lt, "OP_LE": iv.le, "OP_EQ": iv.eq, "OP_NE": iv.ne, "OP_AND": iv.and_, "OP_OR": iv.or_,
    "OP_IF_ELSE_ZERO": iv.if_else_zero,
}
#: Operations after which CasADi's derivative is not a valid mean-value slope (kinks, jumps, branch cuts).
NONSMOOTH = frozenset({
    "OP_FABS", "OP_SIGN", "OP_FMIN", "OP_FMAX", "OP_FLOOR", "OP_CEIL", "OP_LT", "OP_LE", "OP_EQ",
    "OP_NE", "OP_NOT", "OP_AND", "OP_OR", "OP_IF_ELSE_ZERO", "OP_ATAN2",
})
#: Every operation the evaluator implements (besides OP_INPUT, OP_OUTPUT, OP_CONST, OP_CONSTPOW).
SUPPORTED = frozenset(_UNARY) | frozenset(_BINARY) | {"OP_INPUT", "OP_OUTPUT", "OP_CONST", "OP_CONSTPOW"}

_INPUT, _OUTPUT, _CONST = 0, 1, 2


def _as_sx_function(f: ca.Function) -> ca.Function:
    if not isinstance(f, ca.Function):
        raise TypeError(f"expected a casadi.Function, got {type(f).__name__}")
    if f.is_a("SXFunction"):
        return f
    try:
        return f.expand()
    except Exception as exc:  # noqa: BLE001 - CasADi raises RuntimeError with its own text
        raise TypeError(f"interval evaluation needs an SX Function (expand() of {f.name()!r} failed: {exc})") from None


def flatten(f: ca.Function, weights=None) -> tuple[ca.SX, ca.SX]:
    """The inputs of ``f`` as one dense column ``z`` and its outputs as one dense column (times ``weights``).

    Inputs are stacked in order, each column-major; outputs likewise, each
    densified (structural zeros become exact zeros).
    """
    f = _as_sx_function(f)
    ins = [f.sx_in(i) for i in range(f.n_in())]
    for i, x in enumerate(ins):
        if not x.is_dense():
            raise ValueError(f"interval evaluation: input {f.name_in(i)!r} of {f.name()!r} is sparse; use dense inputs")
    z = ca.vertcat(*[ca.vec(x) for x in ins]) if ins else ca.SX(0, 1)
    outs = f.call(ins)
    y = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
    if weights is not None:
        W = np.atleast_2d(np.asarray(weights, dtype=float))
        if W.shape[1] != y.shape[0] or not np.all(np.isfinite(W)):
            raise ValueError(f"weights must be a finite matrix with {y.shape[0]} columns, got shape {W.shape}")
        y = ca.mtimes(ca.DM(W), y)
    return z, y


class IntervalFunction:
    """A CasADi SX Function compiled for vectorised interval evaluation.

    Parameters
    ----------
    f : casadi.Function
        An SX Function (an MX Function is ``expand()``-ed).  Its inputs, each
        dense, are stacked into one vector of ``n_in`` entries (column-major);
        its outputs, densified, into one vector of ``n_out`` entries.
    cse : bool
        Apply CasADi's common-subexpression elimination first (exact; fewer
        instructions).

    Attributes
    ----------
    n_in, n_out : int
    ops : dict
        Operation name -> count, in the compiled program.
    smooth : bool
        False when the graph has an operation (``fabs``, ``sign``, ``fmin``,
        comparisons, ``if_else``, ``atan2`` ...) after which a derivative is not
        a valid mean-value slope.

    Raises
    ------
    UnsupportedOperationError
        When the algorithm contains an operation without an interval kernel.
    """

    def __init__(self, f: ca.Function, cse: bool = True):
        f = _as_sx_function(f)
        z, y = flatten(f)
        f = ca.Function(f.name(), [z], [ca.cse(y) if cse else y])
        self.name = f.name()
        self._compile(f)

    def _compile(self, f: ca.Function) -> None:
        offs_in = np.cumsum([0] + [f.nnz_in(i) for i in range(f.n_in())])
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"interval evaluation: input {i} of {f.name()!r} is sparse; use dense inputs")
        # output nonzero -> dense, stacked position
        pos_out, off = [], 0
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            rows, cols = sp.get_triplet()
            pos_out.append(off + np.asarray(cols, dtype=int) * sp.size1() + np.asarray(rows, dtype=int))
            off += sp.numel()
        self.n_in, self.n_out = int(offs_in[-1]), int(off)
        prog, consts, ops = [], {}, {}
        for k in range(f.n_instructions()):
            name = OP_NAMES.get(f.instruction_id(k), f"OP_{f.instruction_id(k)}")
            ops[name] = ops.get(name, 0) + 1
            i_in, i_out = f.instruction_input(k), f.instruction_output(k)
            if name == "OP_INPUT":
                prog.append((_INPUT, i_out[0], int(offs_in[i_in[0]] + i_in[1]), 0, None))
                consts.pop(i_out[0], None)
            elif name == "OP_OUTPUT":
                prog.append((_OUTPUT, int(pos_out[i_out[0]][i_out[1]]), i_in[0], 0, None))
            elif name == "OP_CONST":
                c = float(f.instruction_constant(k))
                if not math.isfinite(c):
                    raise ValueError(f"interval evaluation: non-finite constant {c} in {f.name()!r}")
                prog.append((_CONST, i_out[0], 0, 0, np.float64(c)))
                consts[i_out[0]] = c
            elif name in ("OP_CONSTPOW", "OP_POW") and i_in[1] in consts:
                prog.append((_kernel_const(iv.pow_const), i_out[0], i_in[0], 0, consts[i_in[1]]))
                consts.pop(i_out[0], None)
            elif name == "OP_CONSTPOW":
                prog.append((_binary(iv.pow_), i_out[0], i_in[0], i_in[1], None))
                consts.pop(i_out[0], None)
            elif name in _BINARY:
                a, b = i_in[0], i_in[1]
                kern = _specialise(name, a, b, consts)
                if kern is None:
                    prog.append((_binary(_BINARY[name]), i_out[0], a, b, None))
                else:
                    prog.append((kern[0], i_out[0], kern[1], 0, kern[2]))
                consts.pop(i_out[0], None)
            elif name in _UNARY:
                prog.append((_unary(_UNARY[name]), i_out[0], i_in[0], 0, None))
                consts.pop(i_out[0], None)
            else:
                raise UnsupportedOperationError(name, f.name())
        self.ops = ops
        self.smooth = not (NONSMOOTH & set(ops))
        self.n_work = int(f.sz_w())
        self._prog = prog
        self._segs = None  # the program in C and numpy segments, cut on the first evaluation with the C kernels

    def eval_raw(self, lo, hi):
        """Interval evaluation on ``N`` boxes; poisoned (not enclosed) entries are NaN.

        Parameters
        ----------
        lo, hi : ndarray, shape (n_in, N) or (n_in,) for one box

        Returns
        -------
        lo, hi : ndarray, shape (n_out, N)
        """
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        if lo.ndim <= 1 and hi.ndim <= 1:  # one box
            lo, hi = lo.reshape(-1, 1), hi.reshape(-1, 1)
        if lo.shape != hi.shape or lo.shape[0] != self.n_in:
            raise ValueError(f"expected lo, hi of shape ({self.n_in}, N), got {lo.shape} and {hi.shape}")
        N = lo.shape[1]
        run_c = cbackend.library()
        if run_c is not None:
            return self._eval_c(run_c, lo, hi)
        L = [None] * max(self.n_work, 1)
        H = [None] * max(self.n_work, 1)
        out_lo = np.zeros((self.n_out, N))
        out_hi = np.zeros((self.n_out, N))
        with np.errstate(all="ignore"):
            for fn, o, a, b, c in self._prog:
                if fn is _INPUT:
                    L[o], H[o] = lo[a], hi[a]
                elif fn is _CONST:
                    L[o] = H[o] = c
                elif fn is _OUTPUT:
                    out_lo[o], out_hi[o] = L[a], H[a]
                else:
                    L[o], H[o] = fn(L[a], H[a], L[b], H[b], c)
        return out_lo, out_hi

    @property
    def _segments(self) -> list:
        if self._segs is None:
            self._segs = _segments(self._prog)
        return self._segs

    def _eval_c(self, run_c, lo, hi, max_bytes: int = 1 << 28):
        """:meth:`eval_raw` with the C kernels for the segments they cover (the same values: cbackend), in batches
        of boxes that keep the work registers under ``max_bytes``."""
        N = lo.shape[1]
        W = max(self.n_work, 1)
        out_lo, out_hi = np.zeros((self.n_out, N)), np.zeros((self.n_out, N))
        step = max(1, min(N, max_bytes // (16 * W)))
        for j0 in range(0, N, step):
            cols = slice(j0, min(N, j0 + step))
            il, ih = np.ascontiguousarray(lo[:, cols]), np.ascontiguousarray(hi[:, cols])
            m = il.shape[1]
            L, H = np.zeros((W, m)), np.zeros((W, m))
            ol, oh = np.zeros((self.n_out, m)), np.zeros((self.n_out, m))
            with np.errstate(all="ignore"):
                for seg in self._segments:
                    if seg[0] == "c":
                        _, op, o, a, b, c = seg
                        run_c(op.size, op, o, a, b, c, L, H, m, il, ih, ol, oh)
                        continue
                    for fn, o, a, b, c in seg[1]:
                        rl, rh = fn(L[a], H[a], L[b], H[b], c)
                        L[o], H[o] = rl, rh
            out_lo[:, cols], out_hi[:, cols] = ol, oh
        return out_lo, out_hi

    def eval(self, lo, hi):
        """Interval enclosure on ``N`` boxes: ``lo, hi`` of shape (n_out, N); not enclosed -> [-inf, inf].

        Parameters
        ----------
        lo, hi : array_like, shape (n_in, N) or (n_in,)

        Returns
        -------
        lo, hi : ndarray, shape (n_out, N)
        """
        ol, oh = self.eval_raw(lo, hi)
        bad = np.isnan(ol) | np.isnan(oh)
        ol[bad], oh[bad] = -np.inf, np.inf
        return ol, oh

    __call__ = eval

    def __repr__(self) -> str:
        return f"IntervalFunction({self.name!r}, n_in={self.n_in}, n_out={self.n_out}, instructions={len(self._prog)})"


def _unary(kernel):
    def run(al, ah, _bl, _bh, _c):
        return kernel(al, ah)

    run.__name__ = kernel.__name__
    run.kernel = kernel
    return run


def _binary(kernel):
    def run(al, ah, bl, bh, _c):
        return kernel(al, ah, bl, bh)

    run.__name__ = kernel.__name__
    run.kernel = kernel
    return run


def _kernel_const(kernel):
    def run(al, ah, _bl, _bh, c):
        return kernel(al, ah, c)

    run.__name__ = kernel.__name__
    run.kernel = kernel
    return run


def _rconst(kernel):
    def run(bl, bh, _x, _y, c):
        return kernel(c, bl, bh)

    run.__name__ = kernel.__name__
    run.kernel = kernel
    return run


#: the numpy kernels the C backend implements, bit for bit (cbackend, _kernels.c)
_C_KERNELS = {iv.add: "add", iv.sub: "sub", iv.mul: "mul", iv.div: "div", iv.neg: "neg", iv.sq: "sq",
              iv.twice: "twice", iv.mul_const: "mul_const", iv.add_const: "add_const", iv.sub_const: "sub_const",
              iv.rsub_const: "rsub_const", iv.div_const: "div_const", iv.inv: "inv", iv.assign: "assign",
              iv.sqrt: "sqrt"}


def _c_opcode(fn) -> int | None:
    if fn is _INPUT:
        return cbackend.OPCODES["INPUT"]
    if fn is _OUTPUT:
        return cbackend.OPCODES["OUTPUT"]
    if fn is _CONST:
        return cbackend.OPCODES["CONST"]
    name = _C_KERNELS.get(getattr(fn, "kernel", None))
    return None if name is None else cbackend.OPCODES[name]


def _segments(prog) -> list:
    """The program cut into maximal runs of instructions the C kernels implement, ("c", op, o, a, b, c) with
    int32 / float64 arrays, and the rest, ("py", instructions)."""
    out: list = []
    for ins in prog:
        code = _c_opcode(ins[0])
        kind = "py" if code is None else "c"
        if not out or out[-1][0] != kind:
            out.append([kind, []])
        out[-1][1].append(ins if code is None else (code, ins[1], ins[2], ins[3],
                                                   0.0 if ins[4] is None else float(ins[4])))
    segs = []
    for kind, items in out:
        if kind == "py":
            segs.append(("py", items))
        else:
            cols = list(zip(*items))
            segs.append(("c", *(np.ascontiguousarray(cols[k], dtype=np.int32) for k in range(4)),
                         np.ascontiguousarray(cols[4], dtype=np.float64)))
    return segs


def _specialise(name, a, b, consts):
    """(kernel, operand register, constant) for a binary op with one constant operand, else None."""
    ca_, cb = consts.get(a), consts.get(b)
    if (ca_ is None) == (cb is None):
        return None
    if name == "OP_MUL":
        return (_kernel_const(iv.mul_const), b, ca_) if cb is None else (_kernel_const(iv.mul_const), a, cb)
    if name == "OP_ADD":
        return (_kernel_const(iv.add_const), b, ca_) if cb is None else (_kernel_const(iv.add_const), a, cb)
    if name == "OP_SUB":
        return (_kernel_const(iv.sub_const), a, cb) if ca_ is None else (_rconst(iv.rsub_const), b, ca_)
    if name == "OP_DIV" and cb is not None and cb != 0.0:
        return (_kernel_const(iv.div_const), a, cb)
    return None


def interval_eval(f: ca.Function, lo, hi):
    """Enclose the stacked outputs of ``f`` over boxes ``[lo, hi]`` (shape (n_in, N)); see IntervalFunction."""
    return IntervalFunction(f).eval(lo, hi)


# ---------------------------------------------------------------- centred form


class CentredForm:
    """Enclosure of ``g(z) = W f(z)`` on boxes: natural extension intersected with the mean-value form.

    Parameters
    ----------
    f : casadi.Function
        SX Function; its inputs stacked are ``z`` (``n_in`` entries), its
        outputs stacked and densified are ``f`` (see :func:`flatten`).
    weights : array_like, optional
        A (p, n_out) matrix ``W``; the enclosed function is ``W f`` (W's
        entries exact as given).  Default: the identity.
    wrt : array_like of int, optional
        The inputs that may vary over a box (indices into ``z``): the
        Jacobian of the mean-value form is taken with respect to those only,
        and every box given to :meth:`enclose` must be degenerate (lo == hi)
        in the others (checked).  Default: all inputs.

    Notes
    -----
    For each box ``X`` with centre ``c`` (a double inside ``X``),
    ``g(x) = g(c) + J(xi)(x - c)`` for some ``xi`` in ``X`` per component (mean
    value theorem, ``g`` smooth), so ``g(X) in G([c, c]) + J(X) (X - c)``.
    The form is used only when the graph is smooth (:attr:`smooth`);
    otherwise the natural extension alone, which is always valid.
    """

    def __init__(self, f: ca.Function, weights=None, wrt=None):
        z, y = flatten(f, weights)
        self.n_in, self.n_out = int(z.shape[0]), int(y.shape[0])
        self.wrt, self.fixed = varying_inputs(self.n_in, wrt)
        self.values = IntervalFunction(ca.Function("g", [z], [y]))
        self.smooth = self.values.smooth
        if self.smooth and self.wrt.size:
            J = ca.densify(ca.jacobian(y, z[self.wrt.tolist()]))
            self.both = IntervalFunction(ca.Function("g_jac", [z], [ca.vertcat(y, ca.vec(J))]))
        else:
            self.both = None
        self.numeric = ca.Function("g_num", [z], [y])

    def natural(self, lo, hi):
        """Natural interval extension: ``lo, hi`` of shape (p, N), NaN where not enclosed."""
        return self.values.eval_raw(lo, hi)

    def enclose(self, lo, hi):
        """Enclose ``g`` on boxes ``[lo, hi]`` (shape (n_in, N)).

        Returns
        -------
        lo, hi : ndarray, shape (p, N)
            The enclosure; NaN where it could not be enclosed.
        c_lo, c_hi : ndarray, shape (p, N)
            Enclosure of ``g`` at the box centres (rigorous point values).
        jmag : ndarray, shape (p, n_in, N) or None
            ``|J(X)|`` entrywise magnitude (NaN where not enclosed), for bisection;
            zero in the inputs outside ``wrt``.
        c : ndarray, shape (n_in, N)
            The centres.
        """
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        N, p = lo.shape[1], self.n_out
        require_degenerate(lo, hi, self.fixed, "CentredForm.enclose")
        c = np.clip(lo + 0.5 * (hi - lo), lo, hi)
        if self.both is None:
            both_lo, both_hi = self.values.eval_raw(np.hstack([lo, c]), np.hstack([hi, c]))
            return both_lo[:, :N], both_hi[:, :N], both_lo[:, N:], both_hi[:, N:], None, c
        bl, bh = self.both.eval_raw(np.hstack([lo, c]), np.hstack([hi, c]))
        nat_lo, nat_hi = bl[:p, :N], bh[:p, :N]
        c_lo, c_hi = bl[:p, N:], bh[:p, N:]
        # J (over the inputs wrt) is stored column-major: entry (i, j) at p + j * p + i
        w = self.wrt
        nw = w.size
        J_lo = bl[p:, :N].reshape(nw, p, N).transpose(1, 0, 2)
        J_hi = bh[p:, :N].reshape(nw, p, N).transpose(1, 0, 2)
        with np.errstate(all="ignore"):
            # X - c over the inputs wrt, shape (nw, N); the others are exactly c (checked above)
            d_lo, d_hi = iv.down(lo[w] - c[w]), iv.up(hi[w] - c[w])
            t_lo, t_hi = iv.mul(J_lo, J_hi, d_lo[None], d_hi[None])  # (p, nw, N)
            s_lo, s_hi = c_lo, c_hi
            for j in range(nw):
                s_lo, s_hi = iv.add(s_lo, s_hi, t_lo[:, j], t_hi[:, j])
            bad = np.isnan(s_lo) | np.isnan(s_hi)
            lo_out = np.where(np.isnan(nat_lo), np.nan, np.where(bad, nat_lo, np.maximum(nat_lo, s_lo)))
            hi_out = np.where(np.isnan(nat_hi), np.nan, np.where(bad, nat_hi, np.minimum(nat_hi, s_hi)))
            jm = iv.mag(J_lo, J_hi)
        if nw == self.n_in:
            jmag = jm
        else:
            jmag = np.zeros((p, self.n_in, N))
            jmag[:, w] = jm
        return lo_out, hi_out, c_lo, c_hi, jmag, c


def varying_inputs(n_in: int, wrt=None) -> tuple[np.ndarray, np.ndarray]:
    """(wrt, fixed): the sorted indices of the inputs a box may vary in, and the rest (default: all vary)."""
    if wrt is None:
        return np.arange(n_in), np.zeros(0, dtype=int)
    w = np.unique(np.asarray(wrt, dtype=int))
    if w.size and (w[0] < 0 or w[-1] >= n_in):
        raise ValueError(f"wrt: input indices must lie in [0, {n_in}), got {w.tolist()}")
    return w, np.setdiff1d(np.arange(n_in), w)


def require_degenerate(lo, hi, fixed, where: str) -> None:
    """A mean-value form taken over some inputs only is valid where the others do not vary: refuse a box that
    is not a point in an input outside ``wrt`` (never a silently wrong enclosure)."""
    if fixed.size and not np.array_equal(lo[fixed], hi[fixed]):
        bad = fixed[np.flatnonzero(np.any(lo[fixed] != hi[fixed], axis=1))]
        raise ValueError(f"{where}: the boxes vary in inputs {bad.tolist()[:8]}, outside those the Jacobian is "
                         "taken with respect to")


# ---------------------------------------------------------------- second-order Taylor form


class TaylorForm2:
    """Enclosure of ``g(z)`` on boxes by a second-order Taylor form in some inputs and the mean-value form in others.

    With ``second`` = u, ``first`` = v (the other inputs fixed: every box must be a point in them, checked) and c the
    box centre, per output component

        g(u, v) = g(u, c_v) + [g(u, v) - g(u, c_v)]
                in g(c) + J_u(c) (u - c_u) + 1/2 (u - c_u)^T H_uu(X_u x {c_v}) (u - c_u)   (Taylor, Lagrange remainder)
                   + J_v(X) (v - c_v)                                                  (mean value over the box)

    with g(c) and J_u(c) evaluated at the point (in intervals, so their rounding is accounted for) and H_uu, J_v
    over the box; the result is intersected with the natural extension.  Where a function's first-order terms cancel
    identically (d of the orbit argument along a family of orbits: its dependence on the parameters is second order
    at every time), J_u(c) is near zero and the form keeps the cancellation across the box, which the mean-value form
    (J_u over the whole box) loses.  Used only for smooth graphs; otherwise the natural extension.
    """

    def __init__(self, f: ca.Function, second, first=()):
        z, y = flatten(f)
        self.n_in, self.n_out = int(z.shape[0]), int(y.shape[0])
        u = np.unique(np.asarray(second, dtype=int))
        v = np.unique(np.asarray(first, dtype=int))
        if np.intersect1d(u, v).size:
            raise ValueError("TaylorForm2: an input cannot be in both 'second' and 'first'")
        self.u, self.v = u, v
        self.wrt, self.fixed = varying_inputs(self.n_in, np.concatenate([u, v]))
        self.values = IntervalFunction(ca.Function("g", [z], [y]))
        self.smooth = self.values.smooth
        self.numeric = ca.Function("g_num", [z], [y])
        if not self.smooth:
            self.first_fn = self.hess_fn = None
            return
        zu, zv = z[u.tolist()], z[v.tolist()]
        Ju = ca.densify(ca.jacobian(y, zu))
        Jv = ca.densify(ca.jacobian(y, zv)) if v.size else ca.SX(self.n_out, 0)
        self.first_fn = IntervalFunction(ca.Function("g_jac", [z], [ca.vertcat(y, ca.vec(Ju), ca.vec(Jv))]))
        # the Hessian in u of each component, the upper triangle (i <= j) only: rows (component, pair)
        iu, ju = np.triu_indices(u.size)
        self._pairs = (iu, ju)
        H = [ca.densify(ca.hessian(y[k], zu)[0]) for k in range(self.n_out)]
        self.hess_fn = IntervalFunction(ca.Function("g_hess", [z], [ca.vertcat(*[
            ca.vertcat(*[H[k][int(a), int(b)] for a, b in zip(iu, ju)]) for k in range(self.n_out)])]))

    def enclose(self, lo, hi):
        """(lo, hi) of shape (p, N): the enclosure on boxes [lo, hi] (n_in, N); NaN where it could not be enclosed."""
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        require_degenerate(lo, hi, self.fixed, "TaylorForm2.enclose")
        N, p = lo.shape[1], self.n_out
        c = np.clip(lo + 0.5 * (hi - lo), lo, hi)
        if self.first_fn is None:
            nat = self.values.eval_raw(lo, hi)
            return nat[0], nat[1]
        u, v = self.u, self.v
        nu, nv = u.size, v.size
        bl, bh = self.first_fn.eval_raw(np.hstack([lo, c]), np.hstack([hi, c]))
        nat_lo, nat_hi = bl[:p, :N], bh[:p, :N]
        g_lo, g_hi = bl[:p, N:], bh[:p, N:]
        Ju_lo = bl[p:p + p * nu, N:].reshape(nu, p, N)  # column-major (p, nu): block j is column j
        Ju_hi = bh[p:p + p * nu, N:].reshape(nu, p, N)
        Jv_lo = bl[p + p * nu:, :N].reshape(nv, p, N)
        Jv_hi = bh[p + p * nu:, :N].reshape(nv, p, N)
        # the Hessian over X_u x {c_v}
        xl, xh = c.copy(), c.copy()
        xl[u], xh[u] = lo[u], hi[u]
        hl, hh = self.hess_fn.eval_raw(xl, xh)
        npair = self._pairs[0].size
        hl, hh = hl.reshape(p, npair, N), hh.reshape(p, npair, N)
        with np.errstate(all="ignore"):
            du_lo, du_hi = iv.down(lo[u] - c[u]), iv.up(hi[u] - c[u])  # (nu, N)
            s_lo, s_hi = g_lo, g_hi
            for j in range(nu):
                tl, th = iv.mul(Ju_lo[j], Ju_hi[j], du_lo[j][None], du_hi[j][None])
                s_lo, s_hi = iv.add(s_lo, s_hi, tl, th)
            iu, ju = self._pairs
            for k in range(npair):
                a, b = iu[k], ju[k]
                if a == b:  # (u_a - c_a)^2 in [0, r^2], times 1/2
                    r2 = iv.up(np.maximum(du_lo[a] ** 2, du_hi[a] ** 2))
                    ql, qh = np.zeros(N), iv.up(0.5 * r2)
                else:  # both orders of the pair: (u_a - c_a)(u_b - c_b), the factor 1/2 taken twice
                    ql, qh = iv.mul(du_lo[a], du_hi[a], du_lo[b], du_hi[b])
                tl, th = iv.mul(hl[:, k], hh[:, k], ql[None], qh[None])
                s_lo, s_hi = iv.add(s_lo, s_hi, tl, th)
            if nv:
                dv_lo, dv_hi = iv.down(lo[v] - c[v]), iv.up(hi[v] - c[v])
                for j in range(nv):
                    tl, th = iv.mul(Jv_lo[j], Jv_hi[j], dv_lo[j][None], dv_hi[j][None])
                    s_lo, s_hi = iv.add(s_lo, s_hi, tl, th)
            bad = np.isnan(s_lo) | np.isnan(s_hi)
            lo_out = np.where(np.isnan(nat_lo), np.nan, np.where(bad, nat_lo, np.maximum(nat_lo, s_lo)))
            hi_out = np.where(np.isnan(nat_hi), np.nan, np.where(bad, nat_hi, np.minimum(nat_hi, s_hi)))
        return lo_out, hi_out
