"""The interval kernels of certify/interval/ops.py called directly, against independent oracles.

mutmut left many mutants of ops.py alive because the public evaluator turns a kernel's poison (NaN) and even a
missing endpoint (None, stored as NaN) into [-inf, inf], which every containment test accepts.  So here each
kernel is checked on its own, for the four properties its docstring promises:

* containment: numpy's value at random points of random boxes, the endpoints and the critical points
  (extrema) lies in the enclosure; for the correctly rounded operations the exact rational value
  (``fractions.Fraction``) lies strictly inside;
* tightness: the enclosure is finite and exceeds the exact range (the hull of the values at the endpoints and
  the critical points) by the libm allowance only, and stays within the function's range (exp >= 0,
  |tanh| <= 1, ...);
* the domain: a box that leaves it is poison (NaN at both ends), a box that only touches its edge is not;
* poison in, poison out.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.special

from rfl_codegen.certify.interval import ops as iv

ALLOW = 2 * iv.LIBM_ULPS + 4  # spacings of the widening of one libm result (LIBM_ULPS relative, a step), and some
TINY = 64 * 2.0**-1074
PI2 = math.pi / 2


def _boxes(rng, dom, N=300):
    """N random boxes in ``dom``: wide, narrow and point boxes."""
    lo, hi = dom
    a, b = rng.uniform(lo, hi, N), rng.uniform(lo, hi, N)
    al, ah = np.minimum(a, b), np.maximum(a, b)
    k = N // 3
    ah[:k] = np.minimum(al[:k] + 10.0 ** rng.uniform(-10, -1, k) * (hi - lo), hi)
    ah[-20:] = al[-20:]
    return al, ah


def _poisoned(pair):
    lo, hi = (np.asarray(v, dtype=float) for v in pair)
    return bool(np.all(np.isnan(lo)) and np.all(np.isnan(hi)))


def _crit_halfpi(al, ah, residues):
    """Multiples m pi / 2 (m mod 4 in ``residues``) inside [al, ah], per box: list of arrays."""
    out = []
    for a, b in zip(al, ah):
        ms = np.arange(math.ceil(a / PI2) - 1, math.floor(b / PI2) + 2)
        xs = ms * PI2
        out.append(xs[(xs >= a) & (xs <= b) & np.isin(np.mod(ms, 4), residues)])
    return out


# name, kernel, numpy function, domain of the random boxes, critical points (extrema inside a box) or None
UNARY = [
    ("sqrt", iv.sqrt, np.sqrt, (0.0, 50.0), None),
    ("exp", iv.exp, np.exp, (-30.0, 30.0), None),
    ("expm1", iv.expm1, np.expm1, (-30.0, 30.0), None),
    ("log", iv.log, np.log, (1e-3, 50.0), None),
    ("log1p", iv.log1p, np.log1p, (-0.999, 50.0), None),
    ("atan", iv.atan, np.arctan, (-50.0, 50.0), None),
    ("tanh", iv.tanh, np.tanh, (-6.0, 6.0), None),
    ("sinh", iv.sinh, np.sinh, (-20.0, 20.0), None),
    ("erf", iv.erf, scipy.special.erf, (-4.0, 4.0), None),
    ("asin", iv.asin, np.arcsin, (-1.0, 1.0), None),
    ("acos", iv.acos, np.arccos, (-1.0, 1.0), None),
    ("cosh", iv.cosh, np.cosh, (-20.0, 20.0), lambda al, ah: [np.array([0.0]) if a <= 0 <= b else np.array([])
                                                               for a, b in zip(al, ah)]),
    ("sq", iv.sq, np.square, (-5.0, 5.0), lambda al, ah: [np.array([0.0]) if a <= 0 <= b else np.array([])
                                                          for a, b in zip(al, ah)]),
    ("fabs", iv.fabs, np.abs, (-5.0, 5.0), lambda al, ah: [np.array([0.0]) if a <= 0 <= b else np.array([])
                                                           for a, b in zip(al, ah)]),
    ("sin", iv.sin, np.sin, (-10.0, 10.0), lambda al, ah: _crit_halfpi(al, ah, (1, 3))),
    ("cos", iv.cos, np.cos, (-10.0, 10.0), lambda al, ah: _crit_halfpi(al, ah, (0, 2))),
    ("tan", iv.tan, np.tan, (-1.5, 1.5), None),
    ("tan-next-branch", iv.tan, np.tan, (math.pi - 1.5, math.pi + 1.5), None),
    ("neg", iv.neg, np.negative, (-5.0, 5.0), None),
    ("twice", iv.twice, lambda x: 2.0 * x, (-5.0, 5.0), None),
]


@pytest.mark.parametrize("name,kernel,f,dom,crit", UNARY, ids=[u[0] for u in UNARY])
def test_a_unary_kernel_contains_its_range_and_no_more(name, kernel, f, dom, crit, rng):
    al, ah = _boxes(rng, dom)
    with np.errstate(all="ignore"):
        el, eh = kernel(al, ah)
        t = rng.random((48, al.size))
        pts = np.clip(np.vstack([al, ah, al + t * (ah - al)]), al, ah)
        vals = f(pts)
        ends = np.vstack([f(al), f(ah)])
    assert np.all(np.isfinite(el)) and np.all(np.isfinite(eh)), f"{name}: a box inside the domain not enclosed"
    assert np.all(vals >= el), f"unsound: {name} of a point below its box's enclosure"
    assert np.all(vals <= eh), f"unsound: {name} of a point above its box's enclosure"
    rmin, rmax = ends.min(axis=0), ends.max(axis=0)
    if crit is not None:
        for k, xs in enumerate(crit(al, ah)):
            if xs.size:
                v = f(xs)
                assert np.all(v >= el[k]) and np.all(v <= eh[k]), f"unsound: {name} at an extremum of box {k}"
                rmin[k], rmax[k] = min(rmin[k], v.min()), max(rmax[k], v.max())
    slack = ALLOW * np.spacing(np.maximum(np.abs(rmin), np.abs(rmax))) + TINY
    assert np.all(el >= rmin - slack), f"{name}: the enclosure's lower end is needlessly low"
    assert np.all(eh <= rmax + slack), f"{name}: the enclosure's upper end is needlessly high"


RANGE_ENDS = [  # kernel, box at an extreme of the argument, the range's end the enclosure must respect
    ("exp", iv.exp, (-800.0, -700.0), 0.0, None),
    ("expm1", iv.expm1, (-800.0, -700.0), -1.0, None),
    ("tanh", iv.tanh, (20.0, 30.0), None, 1.0),
    ("tanh-", iv.tanh, (-30.0, -20.0), -1.0, None),
    ("erf", iv.erf, (10.0, 20.0), None, 1.0),
    ("erf-", iv.erf, (-20.0, -10.0), -1.0, None),
    ("atan", iv.atan, (1e300, np.inf), None, iv.HALF_PI_HI),
    ("atan-", iv.atan, (-np.inf, -1e300), -iv.HALF_PI_HI, None),
    ("asin", iv.asin, (1.0, 1.0), None, iv.HALF_PI_HI),
    ("asin-", iv.asin, (-1.0, -1.0), -iv.HALF_PI_HI, None),
    ("acos", iv.acos, (-1.0, -1.0), None, iv.PI_HI),
    ("acos0", iv.acos, (1.0, 1.0), 0.0, None),
    ("cosh", iv.cosh, (0.0, 0.0), 1.0, None),
    ("sqrt", iv.sqrt, (0.0, 0.0), 0.0, None),
    ("sq", iv.sq, (-1e-200, 1e-200), 0.0, None),
    ("acosh", iv.acosh, (1.0, 1.0), 0.0, None),
    # next to an extremum, not on it: the libm value rounds to +-1 and its widening would leave [-1, 1]
    ("sin", iv.sin, (PI2 - 1e-9, PI2 - 1e-9), None, 1.0),
    ("cos", iv.cos, (math.pi - 1e-9, math.pi - 1e-9), -1.0, None),
]


@pytest.mark.parametrize("name,kernel,box,lo_min,hi_max", RANGE_ENDS, ids=[r[0] for r in RANGE_ENDS])
def test_an_enclosure_stays_within_the_functions_range(name, kernel, box, lo_min, hi_max):
    """Where the widened libm value would step over the end of the range (exp(-800) = 0, tanh(30) = 1), the
    enclosure is clamped to it: exp is never negative, |tanh| never above 1."""
    lo, hi = kernel(np.array([box[0]]), np.array([box[1]]))
    assert np.isfinite(lo[0]) or lo[0] == -np.inf
    if lo_min is not None:
        assert lo[0] >= lo_min, f"{name}: lower end {lo[0]!r} below the range's {lo_min!r}"
        assert lo[0] - lo_min < 1e-15  # and at it
    if hi_max is not None:
        assert hi[0] <= hi_max, f"{name}: upper end {hi[0]!r} above the range's {hi_max!r}"
        assert hi_max - hi[0] < 1e-15


# ---------------------------------------------------------------- domains


POISON = [  # boxes that leave the kernel's domain: not enclosed
    ("sqrt", iv.sqrt, (-1.0, 1.0)), ("sqrt-neg", iv.sqrt, (-2.0, -1.0)),
    ("log", iv.log, (-1.0, 1.0)), ("log1p", iv.log1p, (-1.5, 0.0)), ("log1p-far", iv.log1p, (-3.0, -2.5)),
    ("asin-low", iv.asin, (-1.5, 0.0)), ("asin-high", iv.asin, (0.0, 1.5)), ("asin-far", iv.asin, (1.5, 2.0)),
    ("asin-over", iv.asin, (0.5, 2.5)), ("asin-under", iv.asin, (-2.5, -0.5)),
    ("acos-low", iv.acos, (-1.5, 0.0)), ("acos-high", iv.acos, (0.0, 1.5)), ("acos-far", iv.acos, (1.5, 2.0)),
    ("acos-over", iv.acos, (0.5, 2.5)), ("acos-under", iv.acos, (-2.5, -0.5)),
    ("tan-pole", iv.tan, (1.5, 1.6)), ("tan-pole-3", iv.tan, (-1.6, -1.5)), ("tan-pole-3b", iv.tan, (4.6, 4.8)),
    ("tan-wide", iv.tan, (0.0, 3.2)), ("tan-huge", iv.tan, (2.0**31, 2.0**31 + 0.5)),
    ("acosh", iv.acosh, (0.5, 2.0)),
]


@pytest.mark.parametrize("name,kernel,box", POISON, ids=[p[0] for p in POISON])
def test_a_box_leaving_the_domain_is_poison(name, kernel, box):
    with np.errstate(all="ignore"):
        got = kernel(np.array([box[0]]), np.array([box[1]]))
    assert _poisoned(got), f"{name} on {box}: {got} is not poison (a domain error would pass silently)"


EDGES = [  # boxes reaching the edge of the domain from inside: enclosed (the value at the edge is finite or +-inf)
    ("sqrt", iv.sqrt, (0.0, 4.0), (0.0, 2.0)), ("sqrt-small", iv.sqrt, (0.25, 0.5), (0.5, math.sqrt(0.5))),
    ("log", iv.log, (0.0, 1.0), (-np.inf, 0.0)), ("log-small", iv.log, (0.5, 0.75), (math.log(0.5), math.log(0.75))),
    ("log1p", iv.log1p, (-1.0, 0.0), (-np.inf, 0.0)),
    ("log1p-in", iv.log1p, (-0.5, 0.5), (math.log1p(-0.5), math.log1p(0.5))),
    ("log1p-small", iv.log1p, (-0.9, -0.5), (math.log1p(-0.9), math.log1p(-0.5))),
    ("asin", iv.asin, (-1.0, 1.0), (-PI2, PI2)), ("asin-part", iv.asin, (0.0, 0.5), (0.0, math.asin(0.5))),
    ("asin-top", iv.asin, (0.5, 1.0), (math.asin(0.5), PI2)),
    ("asin-bottom", iv.asin, (-1.0, -0.5), (-PI2, -math.asin(0.5))),
    ("acos", iv.acos, (-1.0, 1.0), (0.0, math.pi)), ("acos-part", iv.acos, (0.0, 0.5), (math.acos(0.5), PI2)),
    ("acos-top", iv.acos, (0.5, 1.0), (0.0, math.acos(0.5))),
    ("acos-bottom", iv.acos, (-1.0, -0.5), (math.acos(-0.5), math.pi)),
    ("tan", iv.tan, (-1.5, 1.5), (math.tan(-1.5), math.tan(1.5))),
    ("tan-3", iv.tan, (-1.5707, -1.0), (math.tan(-1.5707), math.tan(-1.0))),
]


@pytest.mark.parametrize("name,kernel,box,rng_", EDGES, ids=[e[0] for e in EDGES])
def test_a_box_touching_the_domains_edge_is_enclosed_tightly(name, kernel, box, rng_):
    with np.errstate(divide="ignore"):
        lo, hi = kernel(np.array([box[0]]), np.array([box[1]]))
    assert not np.isnan(lo[0]) and not np.isnan(hi[0]), f"{name} on {box}: refused inside the domain"
    a, b = rng_
    assert lo[0] <= a and b <= hi[0], f"unsound: {name} on {box}: [{lo[0]}, {hi[0]}] excludes [{a}, {b}]"
    tol = lambda v: 1e-13 * max(1.0, abs(v)) if np.isfinite(v) else 0.0  # noqa: E731
    assert lo[0] >= a - tol(a) and hi[0] <= b + tol(b), f"{name} on {box}: [{lo[0]}, {hi[0]}] wider than [{a}, {b}]"


KERNELS_1 = [iv.sqrt, iv.exp, iv.expm1, iv.log, iv.log1p, iv.atan, iv.tanh, iv.sinh, iv.asinh, iv.erf, iv.asin,
             iv.acos, iv.atanh, iv.acosh, iv.cosh, iv.sq, iv.sin, iv.cos, iv.tan]
KERNELS_2 = [iv.add, iv.sub, iv.mul, iv.div, iv.hypot, iv.atan2, iv.pow_, iv.lt, iv.le, iv.eq, iv.ne, iv.and_,
             iv.or_]


@pytest.mark.parametrize("kernel", KERNELS_1 + KERNELS_2, ids=[k.__name__ for k in KERNELS_1 + KERNELS_2])
def test_poison_in_is_poison_out(kernel):
    """An operand that is poison (NaN at both ends) makes the result poison, beside a box that is not."""
    nan = np.array([np.nan, 0.5])
    ok_lo, ok_hi = np.array([0.5, 0.25]), np.array([0.75, 0.5])
    if kernel is iv.acosh:
        ok_lo, ok_hi = ok_lo + 1.0, ok_hi + 1.0
        nan = np.array([np.nan, 1.5])
    with np.errstate(all="ignore"):
        if kernel in KERNELS_1:
            outs = [kernel(nan, nan)]
        else:
            outs = [kernel(nan, nan, ok_lo, ok_hi), kernel(ok_lo, ok_hi, nan, nan)]
    for lo, hi in outs:
        assert np.isnan(lo[0]) and np.isnan(hi[0]), f"{kernel.__name__}: poison in, an enclosure out"
        assert not np.isnan(lo[1]) and not np.isnan(hi[1])


# ---------------------------------------------------------------- the correctly rounded operations, exactly


def _F(x):
    return Fraction(float(x))


def test_constant_operands_contain_the_exact_rational_result(rng):
    """mul_const, div_const, add_const, sub_const, rsub_const and inv against Fraction arithmetic: the exact
    value lies in the enclosure, for constants of either sign; c = 0 gives exactly 0 even on unbounded boxes."""
    a = rng.uniform(-3, 3, 40)
    b = a + rng.uniform(0, 2, 40)
    b[:5] = a[:5]
    for c in (1.0, -1.0, 0.3, -0.3, 7.0, -1e-3, 2.5):
        for k, (fn, exact) in enumerate([
            (lambda lo, hi, c=c: iv.mul_const(lo, hi, c), lambda x, c=c: x * _F(c)),
            (lambda lo, hi, c=c: iv.div_const(lo, hi, c), lambda x, c=c: x / _F(c)),
            (lambda lo, hi, c=c: iv.add_const(lo, hi, c), lambda x, c=c: x + _F(c)),
            (lambda lo, hi, c=c: iv.sub_const(lo, hi, c), lambda x, c=c: x - _F(c)),
            (lambda lo, hi, c=c: iv.rsub_const(c, lo, hi), lambda x, c=c: _F(c) - x),
        ]):
            lo, hi = fn(a, b)
            for i in range(a.size):
                v1, v2 = exact(_F(a[i])), exact(_F(b[i]))
                assert _F(lo[i]) <= min(v1, v2) and max(v1, v2) <= _F(hi[i]), ("unsound", k, c, a[i], b[i])
                assert _F(hi[i]) - _F(lo[i]) <= abs(v2 - v1) + Fraction(1, 2**40) * (1 + abs(v1) + abs(v2))
    with np.errstate(invalid="ignore"):  # inf * 0 on the way
        lo, hi = iv.mul_const(np.array([-np.inf, -2.0, 3.0]), np.array([np.inf, 5.0, 3.0]), 0.0)
    assert np.array_equal(lo, [0.0, 0.0, 0.0]) and np.array_equal(hi, [0.0, 0.0, 0.0])
    lo, hi = iv.mul_const(np.array([np.nan, 1.0]), np.array([np.nan, 2.0]), 0.0)
    assert np.isnan(lo[0]) and np.isnan(hi[0]) and lo[1] == 0.0 and hi[1] == 0.0
    lo, hi = iv.inv(np.array([0.5, -4.0, 3.0]), np.array([2.0, -0.25, 3.0]))
    for i, (x1, x2) in enumerate([(0.5, 2.0), (-4.0, -0.25), (3.0, 3.0)]):
        v = sorted([1 / _F(x1), 1 / _F(x2)])
        assert _F(lo[i]) <= v[0] and v[1] <= _F(hi[i]) and _F(hi[i]) - _F(lo[i]) <= v[1] - v[0] + Fraction(1, 2**48)
    assert _F(lo[2]) < Fraction(1, 3) < _F(hi[2])  # 1/3 is not a double: strictly inside


def test_division_contains_the_exact_quotients_and_refuses_a_denominator_reaching_zero(rng):
    al = rng.uniform(-3, 3, 30)
    ah = al + rng.uniform(0, 2, 30)
    bl = rng.uniform(0.2, 3, 30) * np.where(rng.random(30) < 0.5, 1, -1)
    bh = bl + rng.uniform(0, 0.1, 30)
    bh = np.where((bl < 0) & (bh >= 0), -1e-3, bh)
    lo, hi = iv.div(al, ah, bl, bh)
    for i in range(30):
        q = [_F(x) / _F(y) for x in (al[i], ah[i]) for y in (bl[i], bh[i])]
        assert _F(lo[i]) <= min(q) and max(q) <= _F(hi[i]), "unsound: a quotient outside"
        assert _F(hi[i]) - _F(lo[i]) <= max(q) - min(q) + Fraction(1, 2**40) * (1 + abs(max(q)) + abs(min(q)))
    # a denominator reaching 0 from either side, or across: poison, whatever the numerator
    for b in ((0.0, 1.0), (-1.0, 0.0), (-1.0, 1.0), (0.0, 0.0)):
        for a in ((1.0, 2.0), (0.0, 1.0), (-2.0, -1.0)):
            with np.errstate(all="ignore"):
                got = iv.div(np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]))
            assert _poisoned(got), f"a / b with b in {b}: {got} is not poison"


# ---------------------------------------------------------------- powers


@pytest.mark.parametrize("c", [0.0, 1.0, 2.0])
def test_small_constant_powers_are_exact_where_they_can_be(c, rng):
    """x**0 = 1 exactly (even on unbounded boxes), x**1 = x, x**2 encloses the square's range (0 inside)."""
    al = np.array([-2.0, 0.5, -3.0, -np.inf, 1.5])
    ah = np.array([1.0, 2.0, -1.0, np.inf, 1.5])
    lo, hi = iv.pow_const(al, ah, c)
    lo, hi = np.broadcast_to(lo, al.shape), np.broadcast_to(hi, al.shape)
    if c == 0.0:
        assert np.array_equal(lo, np.ones(5)) and np.array_equal(hi, np.ones(5))
    elif c == 1.0:
        assert np.array_equal(lo, al) and np.array_equal(hi, ah)
    else:
        want_lo = np.array([0.0, 0.25, 1.0, 0.0, 2.25])
        want_hi = np.array([4.0, 4.0, 9.0, np.inf, 2.25])
        assert np.all(lo <= want_lo) and np.all(hi >= want_hi)
        assert np.all(lo >= np.where(want_lo > 0, want_lo * (1 - 1e-15), 0.0))
        assert np.all(hi <= want_hi * (1 + 1e-15))
    got = iv.pow_const(np.array([np.nan]), np.array([np.nan]), c)
    assert _poisoned(got)


POW_POISON = [  # (c, box): x ** c undefined somewhere in the box
    (-1.0, (0.0, 1.0)), (-1.0, (-1.0, 0.0)), (-2.0, (-1.0, 1.0)), (-3.0, (0.0, 2.0)), (-2.0, (-2.0, 0.0)),
    (0.5, (-1.0, 1.0)), (2.5, (-0.5, 0.5)), (-0.5, (0.0, 1.0)), (-1.5, (-1.0, 2.0)),
]


@pytest.mark.parametrize("c,box", POW_POISON)
def test_a_constant_power_outside_its_domain_is_poison(c, box):
    with np.errstate(all="ignore"):
        got = iv.pow_const(np.array([box[0]]), np.array([box[1]]), c)
    assert _poisoned(got), f"x**{c} on {box}: {got} is not poison"


POW_OK = [(-1.0, (0.5, 2.0)), (-2.0, (-2.0, -0.5)), (-3.0, (-2.0, -0.5)), (0.5, (0.0, 4.0)), (2.5, (0.0, 1.0)),
          (3.0, (-2.0, 1.0)), (4.0, (-2.0, 1.0)), (-0.5, (0.25, 4.0)), (1.5, (0.25, 2.0)), (107.0, (-1.0, -0.5)),
          (1000.0, (-1.0, 0.5)), (0.5, (0.25, 0.5))]


@pytest.mark.parametrize("c,box", POW_OK)
def test_a_constant_power_inside_its_domain_is_finite_contained_and_tight(c, box):
    lo, hi = (float(v[0]) for v in iv.pow_const(np.array([box[0]]), np.array([box[1]]), c))
    xs = np.r_[np.linspace(box[0], box[1], 1001), [0.0] if box[0] <= 0 <= box[1] else []]
    vals = np.power(xs, c)
    vmin, vmax = float(vals.min()), float(vals.max())
    assert np.isfinite(lo) and np.isfinite(hi), f"x**{c} on {box} refused"
    assert lo <= vmin and vmax <= hi, f"unsound: x**{c} on {box}"
    tol = 1e-12 * max(1.0, abs(vmin), abs(vmax))
    assert lo >= vmin - tol and hi <= vmax + tol, f"x**{c} on {box}: [{lo}, {hi}] wider than [{vmin}, {vmax}]"


POW_VAR = [  # x box, y box, whether x ** y is defined on it
    ((0.5, 2.0), (-1.0, 2.0), True), ((1.5, 3.0), (0.5, 1.5), True), ((0.2, 0.8), (-2.0, -1.0), True),
    ((0.0, 2.0), (0.5, 1.5), True), ((2.0, 2.0), (3.0, 3.0), True), ((0.3, 0.6), (0.5, 0.75), True),
    ((0.0, 2.0), (0.0, 1.0), False), ((0.0, 2.0), (-1.0, 1.0), False), ((-1.0, 2.0), (1.0, 2.0), False),
    ((-2.0, -1.0), (2.0, 2.0), False),
]


@pytest.mark.parametrize("xb,yb,defined", POW_VAR)
def test_a_variable_power_is_the_hull_of_its_corners_or_poison(xb, yb, defined):
    """x ** y for x > 0 is monotone in each argument, so its range over a box is the hull of the four corners;
    x = 0 is allowed only with y > 0; anything else is poison."""
    with np.errstate(all="ignore"):
        lo, hi = (float(v[0]) for v in iv.pow_(*(np.array([v]) for v in (*xb, *yb))))
    if not defined:
        assert math.isnan(lo) and math.isnan(hi), f"x**y on {xb} x {yb}: [{lo}, {hi}] is not poison"
        return
    gx, gy = np.meshgrid(np.linspace(*xb, 41), np.linspace(*yb, 41))
    vals = np.power(gx, gy)
    corners = [x**y for x in xb for y in yb]
    assert lo <= vals.min() and vals.max() <= hi, f"unsound: x**y on {xb} x {yb}"
    tol = 1e-12 * max(1.0, max(abs(v) for v in corners))
    assert lo >= min(corners) - tol and hi <= max(corners) + tol, (lo, hi, corners)


# ---------------------------------------------------------------- atan2


ATAN2 = [  # y box, x box
    ((-1.0, 1.0), (0.5, 1.0)), ((0.5, 1.0), (-1.0, -0.5)), ((-1.0, -0.5), (-1.0, -0.5)), ((0.2, 0.3), (-2.0, 2.0)),
    ((-1.0, 0.0), (-2.0, -1.0)), ((0.0, 1.0), (-2.0, -1.0)), ((-1.0, 1.0), (-2.0, -1.0)), ((-1.0, 1.0), (0.0, 1.0)),
    ((0.0, 0.0), (1.0, 2.0)), ((-2.0, -1.0), (-0.5, 0.5)),
]


@pytest.mark.parametrize("yb,xb", ATAN2)
def test_atan2_contains_every_angle_and_is_the_corners_hull_off_the_cut(yb, xb):
    """atan2 over a box: numpy's values on a grid (with y just below and above 0 where the box meets the cut
    x < 0, y = 0, whose two sides are -pi and pi) lie in the enclosure; a box missing the cut gets the hull of
    its corners, one touching it [-pi, pi]."""
    ys = np.r_[np.linspace(*yb, 41), [v for v in (-1e-12, 0.0, 1e-12) if yb[0] <= v <= yb[1]]]
    gy, gx = np.meshgrid(ys, np.linspace(*xb, 41))
    vals = np.arctan2(gy, gx)
    lo, hi = (float(v[0]) for v in iv.atan2(*(np.array([v]) for v in (*yb, *xb))))
    assert lo <= vals.min() and vals.max() <= hi, f"unsound: atan2 on y {yb}, x {xb}: [{lo}, {hi}] excludes " \
        f"[{vals.min()}, {vals.max()}]"
    assert -iv.PI_HI <= lo and hi <= iv.PI_HI
    cut = xb[0] <= 0 and yb[0] <= 0 <= yb[1]
    if not cut:
        corners = [math.atan2(y, x) for y in yb for x in xb]
        assert lo >= min(corners) - 1e-14 and hi <= max(corners) + 1e-14, (lo, hi, corners)


@pytest.mark.parametrize("yb,xb,y,x", [((-1.0, 1.0), (0.0, 1.0), 0.0, -0.0), ((0.0, 1.0), (-2.0, -1.0), -0.0, -1.5),
                                       ((-1.0, 0.0), (-2.0, -1.0), 0.0, -1.5)])
def test_atan2_holds_the_values_of_signed_zeros(yb, xb, y, x):
    """-0.0 == 0.0, so a box reaching 0 holds both zeros, and C's atan2 (IEEE 754) tells them apart:
    atan2(+0, -0) = pi, atan2(-0, x < 0) = -pi, atan2(+0, x < 0) = pi.  Such a box touches the cut, and gets
    [-pi, pi]."""
    assert yb[0] <= y <= yb[1] and xb[0] <= x <= xb[1]
    v = math.atan2(y, x)
    assert abs(v) == math.pi
    lo, hi = (float(w[0]) for w in iv.atan2(*(np.array([w]) for w in (*yb, *xb))))
    assert lo <= v <= hi, f"unsound: atan2({y!r}, {x!r}) = {v} outside [{lo}, {hi}] on y {yb}, x {xb}"


# ---------------------------------------------------------------- logic


def _witnesses(al, ah):
    """Points of [al, ah] at which every predicate here takes each of its values on the box: the ends, the middle
    and 0 (the only point where a test of zero changes)."""
    w = {al, ah, 0.5 * (al + ah)}
    if al <= 0.0 <= ah:
        w.add(0.0)
    return w


BOXES = [(0.0, 0.0), (1.0, 1.0), (-1.0, -1.0), (0.0, 1.0), (-1.0, 0.0), (-1.0, 1.0), (1.0, 2.0), (2.0, 3.0),
         (0.5, 1.5), (-2.0, -1.0)]
PREDICATES = [
    ("lt", iv.lt, lambda x, y: x < y), ("le", iv.le, lambda x, y: x <= y), ("eq", iv.eq, lambda x, y: x == y),
    ("ne", iv.ne, lambda x, y: x != y), ("and", iv.and_, lambda x, y: (x != 0) and (y != 0)),
    ("or", iv.or_, lambda x, y: (x != 0) or (y != 0)),
]


@pytest.mark.parametrize("name,kernel,pred", PREDICATES, ids=[p[0] for p in PREDICATES])
def test_a_comparison_encloses_exactly_the_values_it_takes_on_the_box(name, kernel, pred):
    """CasADi's logic returns 0.0 / 1.0; over a pair of boxes the enclosure is exactly the hull of the values
    taken, computed at witnesses: the ends, middles and zeros of each box, and a common point of the two boxes
    where they meet (there x == y)."""
    for a in BOXES:
        for b in BOXES:
            pts = [(x, y) for x in _witnesses(*a) for y in _witnesses(*b)]
            lo_c, hi_c = max(a[0], b[0]), min(a[1], b[1])
            if lo_c <= hi_c:
                pts.append((lo_c, lo_c))
            vals = [float(pred(x, y)) for x, y in pts]
            lo, hi = kernel(np.array([a[0]]), np.array([a[1]]), np.array([b[0]]), np.array([b[1]]))
            assert (float(lo[0]), float(hi[0])) == (min(vals), max(vals)), (name, a, b, lo, hi, vals)


def test_not_and_if_else_zero_enclose_exactly_the_values_they_take():
    for a in BOXES:
        vals = [float(x == 0) for x in _witnesses(*a)]
        lo, hi = iv.not_(np.array([a[0]]), np.array([a[1]]))
        assert (float(lo[0]), float(hi[0])) == (min(vals), max(vals)), ("not", a, lo, hi)
        for x in [(2.0, 3.0), (-3.0, -2.0), (-1.0, 4.0)]:
            vals = [xv if c != 0 else 0.0 for c in _witnesses(*a) for xv in x]
            lo, hi = iv.if_else_zero(np.array([a[0]]), np.array([a[1]]), np.array([x[0]]), np.array([x[1]]))
            assert (float(lo[0]), float(hi[0])) == (min(vals), max(vals)), ("if_else_zero", a, x, lo, hi)
    got = iv.if_else_zero(np.array([np.nan]), np.array([np.nan]), np.array([1.0]), np.array([2.0]))
    assert _poisoned(got)
    got = iv.not_(np.array([np.nan]), np.array([np.nan]))
    assert _poisoned(got)
