"""The C kernels of the interval evaluator (certify/interval/_kernels.c) against the numpy kernels of ops.py.

The C backend claims the same enclosures bit for bit, so every comparison here is exact: equal doubles (signed
zeros included) and NaN in the same places, on random operands of every scale and on the special values the
kernels branch on (0, -0, +-inf, NaN, subnormals, the largest doubles, intervals straddling zero).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rfl_codegen.certify.interval import cbackend
from rfl_codegen.certify.interval.function import IntervalFunction

SPECIAL = np.array([0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1.0, -1.0, 3.0, -7.5,
                    1.7976931348623157e308, -1.7976931348623157e308, np.inf, -np.inf, np.nan])


def _boxes(k: int, seed: int = 0):
    """(k, N) lo, hi: every ordered pair of special values per operand, then random boxes of many scales."""
    rng = np.random.default_rng(seed)
    pairs = [(a, b) for a in SPECIAL for b in SPECIAL if not (a > b)]
    sl, sh = np.array(pairs).T
    cols = []
    for i in range(k):  # the special pairs in every combination across operands (for k = 2: all pairs of pairs)
        idx = np.arange(sl.size ** k) // (sl.size ** i) % sl.size
        cols.append((sl[idx], sh[idx]))
    lo_s, hi_s = np.array([c[0] for c in cols]), np.array([c[1] for c in cols])
    n = 4000
    c = rng.normal(size=(k, n)) * 10.0 ** rng.integers(-300, 300, size=(k, n))
    with np.errstate(over="ignore"):
        r = np.abs(rng.normal(size=(k, n))) * rng.choice([0.0, 1e-12, 1e-3, 1.0, 1e10], size=(k, n)) * np.abs(c)
    r[:, : n // 4] = np.abs(rng.normal(size=(k, n // 4)))  # boxes around moderate values, many across zero
    c[:, : n // 4] = rng.normal(size=(k, n // 4))
    lo, hi = np.hstack([lo_s, c - r]), np.hstack([hi_s, c + r])
    return lo, hi


def _both(f: ca.Function, lo, hi, monkeypatch):
    """The evaluation with the C kernels and with numpy alone."""
    g = IntervalFunction(f)
    cbackend.reset()
    assert cbackend.library() is not None, f"the C backend did not load: {cbackend.why_not}"
    assert any(s[0] == "c" for s in g._segments)
    c_lo, c_hi = g.eval_raw(lo, hi)
    monkeypatch.setenv("RFL_INTERVAL_BACKEND", "python")
    cbackend.reset()
    assert cbackend.library() is None and "python" in cbackend.why_not
    p_lo, p_hi = g.eval_raw(lo, hi)
    monkeypatch.delenv("RFL_INTERVAL_BACKEND")
    cbackend.reset()
    return (c_lo, c_hi), (p_lo, p_hi)


def _identical(a, b) -> None:
    for x, y in zip(a, b):
        nan = np.isnan(x)
        np.testing.assert_array_equal(nan, np.isnan(y))
        # bit patterns: -0.0 and 0.0 differ, as would a result one ulp apart
        np.testing.assert_array_equal(x[~nan].view(np.int64), y[~nan].view(np.int64))


x, y = ca.SX.sym("x"), ca.SX.sym("y")
BINARY = {"add": x + y, "sub": x - y, "mul": x * y, "div": x / y}
UNARY = {"neg": -x, "sq": x ** 2, "twice": 2 * x, "inv": 1 / x, "sqrt": ca.sqrt(x),
         "mul_const": 2.5 * x, "mul_neg_const": x * -3.0, "mul_zero": 0.0 * x, "add_const": x + 0.1,
         "sub_const": x - 0.1, "rsub_const": 0.1 - x, "div_const": x / 3.0, "div_neg_const": x / -7.0}


@pytest.mark.parametrize("name", sorted(BINARY))
def test_binary_kernels_equal_numpy(name, monkeypatch):
    lo, hi = _boxes(2)
    c, p = _both(ca.Function(name, [x, y], [BINARY[name]]), lo, hi, monkeypatch)
    _identical(c, p)


@pytest.mark.parametrize("name", sorted(UNARY))
def test_unary_kernels_equal_numpy(name, monkeypatch):
    lo, hi = _boxes(1, seed=1)
    f = ca.Function(name, [x], [UNARY[name]])
    ops = IntervalFunction(f).ops
    assert not (set(ops) - {"OP_INPUT", "OP_OUTPUT", "OP_CONST", "OP_NEG", "OP_SQ", "OP_TWICE", "OP_INV",
                            "OP_SQRT", "OP_MUL", "OP_ADD", "OP_SUB", "OP_DIV"}), ops
    c, p = _both(f, lo, hi, monkeypatch)
    _identical(c, p)


def test_kernels_enclose_the_exact_values():
    """Independent of numpy: the C results contain the exact real result (rationals, for the four operations
    on random finite doubles) and move outward by one ulp."""
    from fractions import Fraction

    rng = np.random.default_rng(3)
    a = rng.normal(size=300) * 10.0 ** rng.integers(-20, 20, 300)
    b = rng.normal(size=300) * 10.0 ** rng.integers(-20, 20, 300)
    cbackend.reset()
    for name, op in (("add", lambda u, v: u + v), ("sub", lambda u, v: u - v), ("mul", lambda u, v: u * v),
                     ("div", lambda u, v: u / v)):
        lo, hi = IntervalFunction(ca.Function(name, [x, y], [BINARY[name]])).eval_raw(np.vstack([a, b]),
                                                                                     np.vstack([a, b]))
        for i in range(a.size):
            exact = op(Fraction(a[i]), Fraction(b[i]))
            assert Fraction(lo[0, i]) <= exact <= Fraction(hi[0, i]), (name, a[i], b[i])
            assert np.nextafter(lo[0, i], np.inf) >= float(exact) >= np.nextafter(hi[0, i], -np.inf) or \
                lo[0, i] == 0.0 or hi[0, i] == 0.0


def test_a_robot_program_is_the_same_either_way(monkeypatch):
    """A rigid-body program (sin, cos in numpy between C segments): the inertia of a 3-link arm and its Jacobian."""
    from rfl_codegen import load_robot

    rob = load_robot("puma560")
    q = ca.SX.sym("q", rob.n)
    M = rob.dynamics.f_M(q) if hasattr(rob.dynamics, "f_M") else rob.dynamics.mass_matrix(q)
    f = ca.Function("M", [q], [ca.vertcat(ca.vec(M), ca.vec(ca.jacobian(ca.vec(M), q)))])
    rng = np.random.default_rng(5)
    c = rng.uniform(-3, 3, size=(rob.n, 300))
    r = rng.uniform(0, 0.3, size=(rob.n, 300)) * rng.choice([0, 1], size=(rob.n, 300))
    (cl, ch), (pl, ph) = _both(f, c - r, c + r, monkeypatch)
    g = IntervalFunction(f)
    assert any(s[0] == "py" for s in g._segments), "expected sin/cos run by numpy between the C segments"
    _identical((cl, ch), (pl, ph))
    # and in batches that keep the registers small
    cbackend.reset()
    bl, bh = g._eval_c(cbackend.library(), c - r, c + r, max_bytes=16 * max(g.n_work, 1) * 7)
    _identical((bl, bh), (cl, ch))


def test_without_a_compiler_numpy_runs_it(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("PATH", str(tmp_path))
    cbackend.reset()
    try:
        assert cbackend.library() is None
        assert "no C compiler" in cbackend.why_not
        g = IntervalFunction(ca.Function("f", [x, y], [x * y + 1]))
        lo, hi = g.eval(np.array([[1.0], [2.0]]), np.array([[1.5], [3.0]]))
        assert lo[0, 0] <= 3.0 and hi[0, 0] >= 5.5
    finally:
        monkeypatch.undo()
        cbackend.reset()
