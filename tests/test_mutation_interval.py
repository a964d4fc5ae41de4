"""The interval engine's binary operations with a constant operand (certify/interval/function.py ``_specialise``):
mutmut left alive a constant-operand shortcut applied to every binary operation (fmin(x, c) evaluated as x / c),
because no test gave fmin, fmax, atan2 or hypot a constant.  Each against numpy at sampled points of the boxes."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rfl_codegen.certify.interval.function import IntervalFunction

CASES = [
    ("fmin", lambda x: ca.fmin(x, 0.5), lambda x: np.minimum(x, 0.5)),
    ("fmax", lambda x: ca.fmax(x, 2.0), lambda x: np.maximum(x, 2.0)),
    ("fmin-left", lambda x: ca.fmin(0.5, x), lambda x: np.minimum(0.5, x)),
    ("atan2", lambda x: ca.atan2(x, 2.0), lambda x: np.arctan2(x, 2.0)),
    ("atan2-left", lambda x: ca.atan2(2.0, x + 3.0), lambda x: np.arctan2(2.0, x + 3.0)),
    ("hypot", lambda x: ca.hypot(x, 3.0), lambda x: np.hypot(x, 3.0)),
    ("div", lambda x: x / 4.0, lambda x: x / 4.0),
    ("rdiv", lambda x: 4.0 / (x + 3.0), lambda x: 4.0 / (x + 3.0)),
    ("rsub", lambda x: 1.5 - x, lambda x: 1.5 - x),
]


@pytest.mark.parametrize("name,sym,num", CASES, ids=[c[0] for c in CASES])
def test_a_binary_operation_with_a_constant_operand_holds_every_sampled_value(name, sym, num):
    x = ca.SX.sym("x")
    F = IntervalFunction(ca.Function(name.replace("-", "_"), [x], [sym(x)]))
    rng = np.random.default_rng(7)
    lo = rng.uniform(-2.0, 2.0, (1, 40))
    hi = lo + rng.uniform(0.0, 1.5, (1, 40))
    el, eh = F.eval(lo, hi)
    pts = lo + np.linspace(0.0, 1.0, 201)[:, None] * (hi - lo)  # (201, 40)
    vals = num(pts)
    assert np.all(np.isfinite(el)) and np.all(np.isfinite(eh))
    assert np.all(vals >= el) and np.all(vals <= eh), f"unsound: {name} with a constant operand excludes a value"
    # and not vacuous: within the range's width plus a little of it
    width = vals.max(axis=0) - vals.min(axis=0)
    assert np.all(eh[0] - el[0] <= 1.01 * width + 1e-9), (name, eh[0] - el[0], width)
