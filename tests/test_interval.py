"""The interval engine: enclosures contain point values, outward rounding, trig extrema, poison, B&B bounds."""

import json
import math
from fractions import Fraction

import casadi as ca
import numpy as np
import pytest

import rfl_codegen as rfl
from rfl_codegen.certify.interval import ops as iv
from rfl_codegen.certify.interval.bb import MaxAbsBound, bound_max_abs
from rfl_codegen.certify.interval.function import (
    CentredForm,
    IntervalFunction,
    TaylorForm2,
    UnsupportedOperationError,
    flatten,
    interval_eval,
)
from rfl_codegen.control.linearize import linearize
from rfl_codegen.model.random import random_spec
from rfl_codegen.model.robot import Robot


def fn1(expr_of):
    x = ca.SX.sym("x")
    return ca.Function("f", [x], [expr_of(x)])


def fn2(expr_of):
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    return ca.Function("f", [x, y], [expr_of(x, y)])


def point(F, *xs):
    v = np.array(xs, dtype=float)
    lo, hi = F.eval(v, v)
    return lo[0, 0], hi[0, 0]


def assert_contains(F, f, lo, hi, rng, k=200):
    """Every sampled point value (CasADi, double) lies in the enclosure of its box; boxes are columns."""
    el, eh = F.eval(lo, hi)
    g = ca.Function("g", list(flatten(f)[:1]), list(flatten(f)[1:]))
    for b in range(lo.shape[1]):
        pts = lo[:, b : b + 1] + rng.random((lo.shape[0], k)) * (hi - lo)[:, b : b + 1]
        pts = np.hstack([pts, lo[:, b : b + 1], hi[:, b : b + 1]])
        vals = np.array(g.map(pts.shape[1])(pts))
        ok = np.isfinite(vals)
        assert np.all((vals >= el[:, b : b + 1]) | ~ok), ("unsound: a sampled value below the enclosure", b,
                                                           vals.min(axis=1), el[:, b])
        assert np.all((vals <= eh[:, b : b + 1]) | ~ok), ("unsound: a sampled value above the enclosure", b,
                                                           vals.max(axis=1), eh[:, b])


# ---------------------------------------------------------------- outward rounding


def test_sum_of_point_intervals_strictly_contains_float_and_exact_sum():
    F = IntervalFunction(fn2(lambda x, y: x + y))
    lo, hi = point(F, 0.1, 0.2)
    s = 0.1 + 0.2
    assert lo < s < hi
    exact = Fraction(0.1) + Fraction(0.2)
    assert Fraction(lo) < exact < Fraction(hi)
    assert Fraction(s) != exact  # the float sum is rounded, so the rounding is really exercised


@pytest.mark.parametrize("build", [lambda x, y: x / y, lambda x, y: x * (1 / y), lambda x, y: x / 3.0])
def test_one_third_contains_fraction(build):
    F = IntervalFunction(fn2(build))
    lo, hi = point(F, 1.0, 3.0)
    assert Fraction(lo) < Fraction(1, 3) < Fraction(hi)
    assert hi - lo < 1e-15


def test_product_and_difference_contain_exact_rationals(rng):
    F = IntervalFunction(fn2(lambda x, y: x * y - y / x))
    for _ in range(200):
        a, b = rng.uniform(-10, 10, 2)
        lo, hi = point(F, a, b)
        exact = Fraction(a) * Fraction(b) - Fraction(b) / Fraction(a)
        assert Fraction(lo) <= exact <= Fraction(hi)


def test_libm_widening_covers_several_ulps():
    x = np.array([0.3, 1.0, 700.0])
    e = np.exp(x)
    assert np.all(iv.down_libm(e) <= e - 7 * np.spacing(e))
    assert np.all(iv.up_libm(e) >= e + 7 * np.spacing(e))
    assert iv.up_libm(np.inf) == np.inf and iv.down_libm(np.inf) == np.finfo(float).max


# ---------------------------------------------------------------- trigonometry


def test_sin_cos_extrema():
    S, C = IntervalFunction(fn1(ca.sin)), IntervalFunction(fn1(ca.cos))
    assert S.eval(1.0, 2.0)[1][0, 0] == 1.0  # pi/2 inside
    assert S.eval(4.0, 5.0)[0][0, 0] == -1.0  # 3 pi / 2 inside
    assert S.eval(-8.0, -7.0)[0][0, 0] == -1.0  # -5 pi / 2 inside
    lo, hi = S.eval(1.6, 3.0)  # decreasing, no extremum
    assert math.sin(3.0) - 1e-15 < lo[0, 0] <= math.sin(3.0) and math.sin(1.6) <= hi[0, 0] < 1.0
    assert C.eval(-0.1, 0.1)[1][0, 0] == 1.0 and C.eval(-0.1, 0.1)[0][0, 0] < math.cos(0.1)
    assert C.eval(3.0, 3.3)[0][0, 0] == -1.0
    assert C.eval(2 * math.pi - 0.01, 2 * math.pi + 0.01)[1][0, 0] == 1.0
    assert C.eval(0.1, 3.0)[1][0, 0] < 1.0 and C.eval(0.1, 3.0)[0][0, 0] > -1.0
    for lo_, hi_ in [(0.0, 7.0), (-100.0, 100.0), (1e12, 1e12 + 1.0)]:
        assert S.eval(lo_, hi_)[0][0, 0] == -1.0 and S.eval(lo_, hi_)[1][0, 0] == 1.0


def test_sin_near_half_pi_uses_an_enclosure_of_pi():
    S = IntervalFunction(fn1(ca.sin))
    h = math.pi / 2  # the double just below pi/2: sin is still increasing there
    lo, hi = S.eval(h, h)
    assert lo[0, 0] < 1.0 <= hi[0, 0]
    lo, hi = S.eval(h, math.nextafter(h, 2.0))  # the true pi/2 is in here
    assert hi[0, 0] == 1.0


def test_trig_on_tiny_intervals_is_tight_and_contains(rng):
    for F, f in [(IntervalFunction(fn1(ca.sin)), np.sin), (IntervalFunction(fn1(ca.cos)), np.cos),
                 (IntervalFunction(fn1(ca.tan)), np.tan)]:
        a = rng.uniform(-20, 20, 500)
        b = a + rng.uniform(0, 1e-12, 500)
        lo, hi = F.eval(a[None], b[None])
        for x in (a, b, 0.5 * (a + b)):
            v = f(x)
            ok = np.isfinite(lo[0])
            assert np.all((lo[0] <= v) & (v <= hi[0]) | ~ok)
        assert np.median(hi[0] - lo[0]) < 1e-11


def test_tan_across_a_pole_is_not_enclosed():
    T = IntervalFunction(fn1(ca.tan))
    lo, hi = T.eval(1.5, 1.6)
    assert lo[0, 0] == -np.inf and hi[0, 0] == np.inf
    lo, hi = T.eval(-1.5, 1.5)
    assert np.isfinite(lo[0, 0]) and np.isfinite(hi[0, 0])


# ---------------------------------------------------------------- every operation


OPS = [
    ("add", lambda x, y: x + y, (-5, 5), (-5, 5)),
    ("sub", lambda x, y: x - y, (-5, 5), (-5, 5)),
    ("mul", lambda x, y: x * y, (-5, 5), (-5, 5)),
    ("div", lambda x, y: x / y, (-5, 5), (0.5, 5)),
    ("neg", lambda x, y: -x, (-5, 5), (0, 1)),
    ("sq", lambda x, y: x**2, (-5, 5), (0, 1)),
    ("twice", lambda x, y: 2 * x, (-5, 5), (0, 1)),
    ("sqrt", lambda x, y: ca.sqrt(x), (0, 5), (0, 1)),
    ("sin", lambda x, y: ca.sin(x), (-10, 10), (0, 1)),
    ("cos", lambda x, y: ca.cos(x), (-10, 10), (0, 1)),
    ("tan", lambda x, y: ca.tan(x), (-1.5, 1.5), (0, 1)),
    ("exp", lambda x, y: ca.exp(x), (-5, 5), (0, 1)),
    ("log", lambda x, y: ca.log(x), (0.01, 5), (0, 1)),
    ("pow", lambda x, y: x**y, (0.1, 3), (-2, 2)),
    ("constpow", lambda x, y: ca.constpow(x, 2.5), (0, 3), (0, 1)),
    ("intpow3", lambda x, y: ca.constpow(x, 3), (-3, 3), (0, 1)),
    ("intpow-2", lambda x, y: ca.constpow(x, -2), (0.2, 3), (0, 1)),
    ("pow-odd-neg", lambda x, y: ca.constpow(x, -3), (-3, -0.2), (0, 1)),
    ("fabs", lambda x, y: ca.fabs(x), (-5, 5), (0, 1)),
    ("sign", lambda x, y: ca.sign(x), (-5, 5), (0, 1)),
    ("inv", lambda x, y: 1 / x, (0.2, 5), (0, 1)),
    ("fmin", lambda x, y: ca.fmin(x, y), (-5, 5), (-5, 5)),
    ("fmax", lambda x, y: ca.fmax(x, y), (-5, 5), (-5, 5)),
    ("atan2", lambda x, y: ca.atan2(x, y), (-5, 5), (-5, 5)),
    ("if_else", lambda x, y: ca.if_else(x > y, x * y, ca.sin(x)), (-5, 5), (-5, 5)),
    ("logic", lambda x, y: ca.logic_and(x <= y, ca.logic_or(x == 1, x != y)) + ca.logic_not(x), (-2, 2), (-2, 2)),
    ("atan", lambda x, y: ca.atan(x), (-5, 5), (0, 1)),
    ("asin_acos", lambda x, y: ca.asin(x) + ca.acos(y), (-1, 1), (-1, 1)),
    ("hyperbolic", lambda x, y: ca.tanh(x) + ca.sinh(y) + ca.cosh(x), (-3, 3), (-3, 3)),
    ("floor_ceil", lambda x, y: ca.floor(x) + ca.ceil(y), (-3, 3), (-3, 3)),
    ("expm1_log1p", lambda x, y: ca.expm1(x) + ca.log1p(y), (-3, 3), (-0.5, 3)),
    ("hypot", lambda x, y: ca.hypot(x, y), (-3, 3), (-3, 3)),
    ("erf", lambda x, y: ca.erf(x), (-3, 3), (0, 1)),
    ("mix", lambda x, y: ca.sin(x * y) * ca.cos(x - y) / (2 + ca.sin(y)) - ca.exp(-x**2) * y, (-3, 3), (-3, 3)),
]


@pytest.mark.parametrize("name,build,dx,dy", OPS, ids=[o[0] for o in OPS])
def test_every_operation_encloses_point_values(name, build, dx, dy, rng):
    f = fn2(build)
    F = IntervalFunction(f)
    N = 60
    a = rng.uniform(*dx, (2, N))
    b = rng.uniform(*dy, (2, N))
    lo = np.vstack([a.min(0), b.min(0)])
    hi = np.vstack([a.max(0), b.max(0)])
    hi[:, :10] = lo[:, :10]  # some point boxes
    assert_contains(F, f, lo, hi, rng)


def test_multiple_inputs_and_matrix_outputs(rng):
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 3)
    f = ca.Function("f", [q, dq], [ca.vertcat(ca.sin(q[0]) * dq[1], q[1] ** 2), ca.SX(ca.Sparsity.diag(2)) * dq[2]])
    F = IntervalFunction(f)
    assert (F.n_in, F.n_out) == (5, 6)
    lo = rng.uniform(-1, 0, (5, 20))
    hi = lo + rng.uniform(0, 1, (5, 20))
    assert_contains(F, f, lo, hi, rng)
    el, eh = F.eval(lo, hi)
    assert np.all(el[[3, 4]] == 0) and np.all(eh[[3, 4]] == 0)  # structural zeros of the 2x2 diagonal


# ---------------------------------------------------------------- poison and unsupported operations


def test_division_by_an_interval_containing_zero_is_flagged():
    f = fn1(lambda x: 1 / (x - 0.5) + 1)
    lo, hi = interval_eval(f, 0.0, 1.0)
    assert lo[0, 0] == -np.inf and hi[0, 0] == np.inf
    res = bound_max_abs(f, [0.0], [1.0], max_boxes=200, max_seconds=5)
    assert not res.certified and res.upper[0] == np.inf and "division" in res.reason
    assert np.isfinite(res.lower[0])


@pytest.mark.parametrize("build", [lambda x: ca.sin(ca.sqrt(x)), lambda x: ca.fmin(ca.log(x), 3.0),
                                   lambda x: ca.if_else(x > 5, 1.0, ca.sqrt(x)), lambda x: ca.cos(1 / x)])
def test_nan_never_passes_silently(build):
    lo, hi = interval_eval(fn1(build), -1.0, 1.0)
    assert lo[0, 0] == -np.inf and hi[0, 0] == np.inf


def test_untaken_branch_domain_error_is_dropped_like_casadi():
    f = fn1(lambda x: ca.if_else(x < 0, 1.0, ca.sqrt(x)))
    lo, hi = interval_eval(f, -2.0, -1.0)
    assert lo[0, 0] <= 1.0 <= hi[0, 0] and hi[0, 0] - lo[0, 0] < 1e-15


def test_unsupported_operation_raises_named_error():
    with pytest.raises(UnsupportedOperationError, match="OP_FMOD") as exc:
        IntervalFunction(fn1(lambda x: ca.fmod(x, 2.0)))
    assert exc.value.op == "OP_FMOD"


# ---------------------------------------------------------------- robots


RANDOM = [(2, 1), (3, 4), (4, 7)]


@pytest.mark.parametrize("n,seed", RANDOM)
def test_random_robot_remainder_and_forward_dynamics_enclosures(n, seed):
    rng = np.random.default_rng(seed)
    robot = Robot(random_spec(n, seed))
    lin = linearize(robot, rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n))
    for f in (lin.remainder, robot.dynamics.f_fd):
        form = CentredForm(f)
        c = rng.uniform(-1, 1, (3 * n, 8))
        r = rng.uniform(0, 1, (3 * n, 8)) ** 2 * np.array([0.5] * n + [1.0] * n + [5.0] * n)[:, None]
        lo, hi = c - r, c + r
        el, eh, *_ = form.enclose(lo, hi)
        nl, nh = form.natural(lo, hi)
        # the centred form is an intersection: never worse than the natural extension
        fin = np.isfinite(nl) & np.isfinite(el)
        assert np.all(el[fin] >= nl[fin]) and np.all(eh[fin] <= nh[fin])
        for b in range(lo.shape[1]):
            pts = lo[:, b : b + 1] + rng.random((3 * n, 300)) * (hi - lo)[:, b : b + 1]
            vals = np.array(form.numeric.map(300)(pts))
            ok = ~np.isnan(el[:, b])
            assert np.all(vals[ok] >= el[ok, b : b + 1]) and np.all(vals[ok] <= eh[ok, b : b + 1]), (
                f"unsound: the centred form of {f.name()} excludes a sampled value on box {b}")


@pytest.mark.parametrize("n,seed", RANDOM)
def test_random_robot_upper_bound_above_sampled_max(n, seed):
    rng = np.random.default_rng(100 + seed)
    robot = Robot(random_spec(n, seed))
    lin = linearize(robot, rng.uniform(-1, 1, n))
    c = np.concatenate([lin.point.q_l, lin.point.dq_l, lin.point.ddq_l])
    r = np.concatenate([rng.uniform(0.05, 0.5, n), rng.uniform(0.1, 1, n), rng.uniform(0.5, 5, n)])
    W = np.linalg.inv(lin.A)
    res = bound_max_abs(lin.remainder, c - r, c + r, weights=W, norm=True, rtol=0.2, max_seconds=3)
    pts = c[:, None] + rng.uniform(-1, 1, (3 * n, 20000)) * r[:, None]
    g = W @ np.array(lin.remainder.map(pts.shape[1])(pts[:n], pts[n : 2 * n], pts[2 * n :]))
    assert res.certified
    assert np.all(res.upper >= np.abs(g).max(axis=1)), "unsound: the certified upper bound is below a sampled value"
    assert res.norm_upper >= np.sqrt((g**2).sum(axis=0)).max(), "unsound: the norm bound is below a sampled norm"
    assert np.all(res.upper >= res.lower) and res.norm_upper >= res.norm_lower
    # the lower bound is attained (up to rounding) at its argmax
    for k in range(n):
        a = res.argmax[k]
        v = (W @ np.array(lin.remainder(a[:n], a[n : 2 * n], a[2 * n :])).reshape(-1))[k]
        assert abs(v) >= res.lower[k] * (1 - 1e-12)


def test_budget_stop_keeps_a_valid_bound():
    robot = rfl.load_robot("exo4")
    lin = linearize(robot, "operating_point")
    c = np.concatenate([lin.point.q_l, lin.point.dq_l, lin.point.ddq_l])
    r = np.array([0.5] * 4 + [1.0] * 4 + [5.0] * 4)
    res = bound_max_abs(lin.remainder, c - r, c + r, rtol=1e-3, max_boxes=300)
    assert res.stopped_by == "max_boxes" and not res.converged and res.certified
    full = bound_max_abs(lin.remainder, c - r, c + r, rtol=0.5)
    assert full.converged and np.all(res.upper >= full.lower) and np.all(full.upper <= res.upper * 1.0001)
    assert np.all(full.upper <= 1.5 * full.lower * (1 + 1e-12))


@pytest.mark.parametrize("r", [0.1, 0.5, 1.0, 2.0])
def test_pendulum_exact_remainder_bounded_tightly(r):
    robot = rfl.load_robot("pendulum1")
    lin = linearize(robot, "operating_point")
    f = lin.remainder
    for q in (-0.7, 0.3, 1.9):  # eps_f is exactly 2.6 (q - sin q), whatever dq and ddq
        assert float(f(q, 0.4, -3.0)) == pytest.approx(2.6 * (q - math.sin(q)), rel=1e-12, abs=1e-15)
    exact = 2.6 * (r - math.sin(r))
    res = bound_max_abs(f, [-r, -1.0, -5.0], [r, 1.0, 5.0], rtol=1e-7, max_seconds=20)
    assert res.converged and res.certified
    assert exact * (1 - 1e-12) <= res.upper[0] <= exact * (1 + 1e-6)
    assert res.lower[0] <= exact * (1 + 1e-12)


def test_result_as_dict_and_repr():
    f = fn2(lambda x, y: ca.vertcat(ca.sin(x) * y, x - y))
    res = bound_max_abs(f, [-1, -1], [1, 2], norm=True, rtol=0.01)
    assert isinstance(res, MaxAbsBound)
    d = json.loads(json.dumps(res.as_dict()))
    assert set(d) >= {"upper", "lower", "gap", "boxes", "converged", "stopped_by", "certified", "norm"}
    assert d["upper"][1] >= 3.0 and d["lower"][1] <= 3.0 + 1e-12
    assert "MaxAbsBound(upper" in repr(res) and len(repr(res)) < 300
    with pytest.raises(AttributeError):
        res.boxes = 0  # frozen


POW_CASES = [(c, box) for c in (3, 4, 5, -1, -2, -3, 0.5, 2.5, -0.5, -1.5)
             for box in ((0.3, 2.0), (-2.0, -0.3), (-1.5, 2.0), (0.0, 1.7), (1.25, 1.25))
             if (float(c).is_integer() or box[0] >= 0) and not (c < 0 and box[0] <= 0 <= box[1])]


@pytest.mark.parametrize("c,box", POW_CASES)
def test_constant_power_is_contained_and_tight(c, box):
    """x ** c (integer and fractional, positive and negative c) over boxes on each side of 0, across it and at a
    point (ops.pow_const itself: CasADi may rewrite x ** 3 as x * x ** 2, which is wider across 0): the enclosure
    contains the exact range (the grid includes the endpoints and 0) and exceeds it by a few ulps only, so an
    enclosure that is too narrow (unsound) or needlessly wide fails."""
    lo, hi = box
    el, eh = (float(np.asarray(v).reshape(-1)[0]) for v in iv.pow_const(np.array([lo]), np.array([hi]), c))
    xs = np.unique(np.r_[np.linspace(lo, hi, 2001), [0.0] if lo <= 0.0 <= hi else []])
    with np.errstate(divide="ignore"):
        vals = np.power(xs, float(c))
    vmin, vmax = float(vals.min()), float(vals.max())
    assert el <= vmin and vmax <= eh, f"unsound: x**{c} on {box}: [{el}, {eh}] excludes [{vmin}, {vmax}]"
    tol = 1e-12 * max(1.0, abs(vmin), abs(vmax))
    assert el >= vmin - tol and eh <= vmax + tol, f"x**{c} on {box}: [{el}, {eh}] is wider than [{vmin}, {vmax}]"


# ---------------------------------------------------------------- mean-value form over some inputs only


def _mixed_function():
    z = ca.SX.sym("z", 5)
    y = ca.vertcat(ca.sin(z[0]) * z[1] * z[3] + z[4] ** 2, ca.cos(z[2] * z[0]) * z[1] + z[3] * z[4])
    return ca.Function("g", [z], [y])


def test_centred_form_over_the_varying_inputs_only_is_sound_and_as_tight(rng):
    """CentredForm(wrt=...) on boxes that are points in the other inputs: every sampled value inside, the same
    enclosure as the full form up to rounding (the mean-value theorem needs the Jacobian only where the box varies),
    and a box that varies outside wrt is refused, never enclosed wrongly."""
    f = _mixed_function()
    full, part = CentredForm(f), CentredForm(f, wrt=[0, 3, 4])
    assert part.both.n_out == 2 + 2 * 3  # the values and a 2 x 3 Jacobian
    lo = rng.uniform(-1, 1, (5, 40))
    hi = lo + rng.uniform(0, 0.2, (5, 40))
    lo[[1, 2]] = hi[[1, 2]]  # fixed in z1, z2
    fl, fh = full.enclose(lo, hi)[:2]
    pl, ph, _, _, jm, _ = part.enclose(lo, hi)
    pts = lo[:, None, :] + rng.random((5, 300, 40)) * (hi - lo)[:, None, :]
    vals = np.array(f.map(300 * 40)(pts.reshape(5, -1))).reshape(2, 300, 40)
    assert np.all(vals >= pl[:, None, :]) and np.all(vals <= ph[:, None, :]), "unsound enclosure over wrt"
    assert np.allclose(pl, fl, rtol=0, atol=1e-12) and np.allclose(ph, fh, rtol=0, atol=1e-12)
    assert jm.shape == (2, 5, 40) and np.all(jm[:, [1, 2]] == 0.0) and np.all(jm[:, 0] > 0.0)
    hi[2, 7] += 1e-9  # the box now varies in z2, which the Jacobian does not cover
    with pytest.raises(ValueError, match=r"vary in inputs \[2\]"):
        part.enclose(lo, hi)
    with pytest.raises(ValueError, match="wrt"):
        CentredForm(f, wrt=[0, 5])


def test_orbit_data_enclosure_over_the_varying_inputs_equals_the_full_one(rng):
    """enclose_data over wrt gives the full mean-value form's values on the rows that vary (the other rows have
    delta = 0, so they add nothing), and refuses a box that varies elsewhere."""
    from rfl_codegen.certify.orbit import enclose_data

    f = _mixed_function()
    z = ca.SX.sym("z", 5)
    y = f(z)
    wrt = [0, 3, 4]
    F_full = IntervalFunction(ca.Function("a", [z], [ca.vertcat(y, ca.vec(ca.jacobian(y, z)))]))
    F_part = IntervalFunction(ca.Function("b", [z], [ca.vertcat(y, ca.vec(ca.jacobian(y, z[wrt])))]))
    lo = rng.uniform(-1, 1, (5, 30))
    hi = lo + rng.uniform(0, 0.1, (5, 30))
    lo[[1, 2]] = hi[[1, 2]]
    a, b = enclose_data(F_full, 2, lo, hi), enclose_data(F_part, 2, lo, hi, wrt)
    assert b.Jm.shape == (2, 3, 30) and b.delta.shape == (3, 30)
    assert np.allclose(a.dc, b.dc, atol=1e-14) and np.allclose(a.radius(), b.radius(), atol=1e-14)
    assert np.allclose(a.Jm[:, wrt], b.Jm, atol=1e-14) and np.array_equal(a.delta[wrt], b.delta)
    hi[1, 3] += 1e-6
    with pytest.raises(ValueError, match="vary in inputs"):
        enclose_data(F_part, 2, lo, hi, wrt)


# ---------------------------------------------------------------- second-order Taylor form


@pytest.mark.parametrize("second,first", [([0, 3, 4], []), ([0, 3], [4]), ([3], [0, 4]), ([], [0, 3, 4])])
def test_taylor_form_contains_every_sampled_value(second, first, rng):
    """TaylorForm2 over any split of the varying inputs into second- and first-order ones: every value sampled in a
    box (and at its corners) lies in the enclosure, boxes of several sizes, and it is never wider than the natural
    extension it is intersected with."""
    f = _mixed_function()
    F = TaylorForm2(f, second=second, first=first)
    for width in (0.02, 0.3, 1.5):
        lo = rng.uniform(-1, 1, (5, 30))
        hi = lo + rng.uniform(0, width, (5, 30))
        lo[[1, 2]] = hi[[1, 2]]
        el, eh = F.enclose(lo, hi)
        nl, nh = F.values.eval(lo, hi)
        assert np.all(el >= nl) and np.all(eh <= nh)
        pts = lo[:, None, :] + rng.random((5, 400, 30)) * (hi - lo)[:, None, :]
        corners = np.stack([np.where(rng.random((5, 30)) < 0.5, lo, hi) for _ in range(16)], axis=1)
        pts = np.concatenate([pts, corners], axis=1)
        vals = np.array(f.map(pts.shape[1] * 30)(pts.reshape(5, -1))).reshape(2, pts.shape[1], 30)
        assert np.all(vals >= el[:, None, :]) and np.all(vals <= eh[:, None, :]), f"unsound at width {width}"


def test_taylor_form_keeps_a_cancellation_the_mean_value_form_loses(rng):
    """g(t, p) = w(t, p) - w(t, p0) - w_p(t, p0)(p - p0): zero to first order in p at every t, as d is along a
    family of orbits.  Over slabs in t and a box in p, the mean-value form (Jacobian over the whole box) is many
    times the true range; the second-order form is within a small factor of it."""
    t, p = ca.SX.sym("t"), ca.SX.sym("p")
    p0 = 1.0

    def w(t_, p_):
        return ca.sin(3 * t_) * p_ ** 2 + ca.cos(t_) * ca.exp(0.3 * p_) + t_ * p_

    g = w(t, p) - w(t, p0) - ca.substitute(ca.jacobian(w(t, p), p), p, p0) * (p - p0)
    f = ca.Function("g", [ca.vertcat(t, p)], [g])
    lo = np.vstack([np.linspace(0, 2, 40), np.full(40, p0 - 0.2)])
    hi = np.vstack([np.linspace(0, 2, 40) + 0.05, np.full(40, p0 + 0.2)])
    mv_lo, mv_hi = CentredForm(f).enclose(lo, hi)[:2]
    tf_lo, tf_hi = TaylorForm2(f, second=[0, 1]).enclose(lo, hi)
    grid = lo[:, None, :] + np.stack(np.meshgrid(np.linspace(0, 1, 21), np.linspace(0, 1, 21)), 0).reshape(2, -1)[
        :, :, None] * (hi - lo)[:, None, :]
    vals = np.array(f.map(grid.shape[1] * 40)(grid.reshape(2, -1))).reshape(grid.shape[1], 40)
    true = np.max(np.abs(vals), axis=0)
    mv = np.maximum(np.abs(mv_lo), np.abs(mv_hi))[0]
    tf = np.maximum(np.abs(tf_lo), np.abs(tf_hi))[0]
    assert np.all(tf >= true) and np.all(mv >= true)
    assert np.median(tf / true) < 1.6 and np.median(mv / true) > 4.0, (np.median(tf / true), np.median(mv / true))


def test_taylor_form_refuses_boxes_outside_its_inputs_and_overlaps():
    f = _mixed_function()
    F = TaylorForm2(f, second=[0], first=[3, 4])
    lo = np.zeros((5, 2))
    hi = np.full((5, 2), 0.1)
    with pytest.raises(ValueError, match="vary in inputs"):
        F.enclose(lo, hi)  # z1, z2 vary
    with pytest.raises(ValueError, match="both"):
        TaylorForm2(f, second=[0, 3], first=[3])
