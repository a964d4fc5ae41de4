"""The inverse hyperbolic kernels of the interval engine: asinh, acosh, atanh (certify/interval/ops.py).

For each: containment (random points of random boxes, and the endpoints, lie in the enclosure: numpy's double
value and the x87 extended-precision value, 11 more bits, as an independent reference), tightness (the
functions are increasing, so the enclosure is the image of the endpoints widened by the libm allowance:
LIBM_ULPS ulps and a step, no more), and the domain: atanh is defined on (-1, 1) and acosh on [1, inf); a box
that leaves the domain, or touches atanh's poles at +-1 where the value is infinite, is poison (NaN at both
ends, "not enclosed"), which the public evaluator turns into [-inf, inf] (docs/interval.md, item 5).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rfl_codegen.certify.interval import ops as iv
from rfl_codegen.certify.interval.bb import bound_max_abs
from rfl_codegen.certify.interval.function import IntervalFunction, interval_eval

LD = np.longdouble
EXTENDED = np.finfo(LD).nmant >= 63  # x87 80-bit on x86_64 Linux

# name, kernel, numpy function, domain of random boxes (inside the function's domain)
FUNCS = [
    ("asinh", iv.asinh, np.arcsinh, (-50.0, 50.0)),
    ("acosh", iv.acosh, np.arccosh, (1.0, 60.0)),
    ("atanh", iv.atanh, np.arctanh, (np.nextafter(-1.0, 0.0), np.nextafter(1.0, 0.0))),
]
IDS = [f[0] for f in FUNCS]

# the widening of one libm result: LIBM_ULPS ulps relative (at most 2 * LIBM_ULPS spacings), LIBM_ULPS subnormal
# quanta and one nextafter step; a few spacings more than that is "tight", twice the allowance is not
ALLOW = 2 * iv.LIBM_ULPS + 2


def _boxes(rng, dom, N=400):
    """N random boxes in ``dom``: wide ones, narrow ones near random centres, and point boxes."""
    lo, hi = dom
    a, b = rng.uniform(lo, hi, N), rng.uniform(lo, hi, N)
    al, ah = np.minimum(a, b), np.maximum(a, b)
    k = N // 3
    w = 10.0 ** rng.uniform(-12, -2, k)
    ah[:k] = np.minimum(al[:k] + w * (hi - lo), hi)  # narrow
    ah[-20:] = al[-20:]  # points
    return al, ah


@pytest.mark.parametrize("name,kernel,f,dom", FUNCS, ids=IDS)
def test_contains_numpy_and_extended_values_at_random_points_of_random_boxes(name, kernel, f, dom, rng):
    al, ah = _boxes(rng, dom)
    el, eh = kernel(al, ah)
    assert np.all(np.isfinite(el)) and np.all(np.isfinite(eh)), f"{name}: a box inside the domain not enclosed"
    assert np.all(el <= eh)
    t = rng.random((64, al.size))
    pts = np.vstack([al, ah, al + t * (ah - al)])
    pts = np.clip(pts, al, ah)  # rounding of al + t (ah - al) stays in the box
    vals = f(pts)
    assert np.all(vals >= el), f"unsound: {name} of a point below its box's enclosure"
    assert np.all(vals <= eh), f"unsound: {name} of a point above its box's enclosure"
    if EXTENDED:  # a reference 2^11 times more precise than double, computed independently of numpy's double loop
        ext = f(pts.astype(LD))
        assert np.all(ext >= el.astype(LD)) and np.all(ext <= eh.astype(LD)), (
            f"unsound: {name} in extended precision outside the enclosure")


@pytest.mark.parametrize("name,kernel,f,dom", FUNCS, ids=IDS)
def test_enclosure_is_the_image_of_the_endpoints_within_a_few_ulps(name, kernel, f, dom, rng):
    """Increasing: [f(al) - a few ulps, f(ah) + a few ulps], below the allowance of twice LIBM_ULPS plus steps
    (a kernel that widens twice as much, or encloses from the wrong endpoint, fails)."""
    al, ah = _boxes(rng, dom)
    el, eh = kernel(al, ah)
    fl, fh = f(al), f(ah)
    tol_l = ALLOW * np.spacing(np.abs(fl)) + (iv.LIBM_ULPS + 2) * 2.0**-1074
    tol_h = ALLOW * np.spacing(np.abs(fh)) + (iv.LIBM_ULPS + 2) * 2.0**-1074
    assert np.all(el <= fl) and np.all(fl - el <= tol_l), (name, np.max((fl - el) / np.spacing(np.abs(fl))))
    assert np.all(eh >= fh) and np.all(eh - fh <= tol_h), (name, np.max((eh - fh) / np.spacing(np.abs(fh))))
    # strictly outward wherever the value is not at the range's end (acosh(1) = 0 is clamped to exactly 0)
    inner = fl != 0.0
    assert np.all(el[inner] < fl[inner]) and np.all(eh > fh)


def test_tight_and_outward_at_special_points():
    """Known values: asinh(0) = atanh(0) = acosh(1) = 0 (the enclosure straddles or, for acosh, starts at 0),
    asinh(-x) encloses -asinh(x), and the huge and infinite ends."""
    z = np.float64(0.0)
    for k in (iv.asinh, iv.atanh):
        lo, hi = k(z, z)
        assert lo < 0.0 < hi and -lo < 1e-300 and hi < 1e-300
    lo, hi = iv.acosh(np.float64(1.0), np.float64(1.0))
    assert lo == 0.0 and 0.0 < hi < 1e-300  # clamped at the range's end, never below it
    x = np.array([1e-300, 1e-8, 0.5, 3.0, 1e8, 1e300])
    pl, ph = iv.asinh(x, x)
    nl, nh = iv.asinh(-x, -x)
    assert np.array_equal(nl, -ph) and np.array_equal(nh, -pl)  # odd, rounded outward the same on both sides
    big = np.float64(1e308)
    assert iv.asinh(big, big)[0] <= np.arcsinh(big) <= iv.asinh(big, big)[1] < 710.5
    assert iv.acosh(big, big)[0] <= np.arccosh(big) <= iv.acosh(big, big)[1] < 710.5
    lo, hi = iv.asinh(np.float64(-np.inf), np.float64(np.inf))
    assert lo == -np.inf and hi == np.inf
    lo, hi = iv.acosh(np.float64(2.0), np.float64(np.inf))
    assert lo <= np.arccosh(2.0) and hi == np.inf
    # atanh next to its poles: finite, large, and containing the value
    near = np.nextafter(1.0, 0.0)
    lo, hi = iv.atanh(np.float64(0.0), np.float64(near))
    assert np.isfinite(hi) and np.arctanh(near) <= hi < 19.1 and lo < 0.0
    lo, hi = iv.atanh(np.float64(-near), np.float64(-0.5))
    assert np.isfinite(lo) and -19.1 < lo <= np.arctanh(-near)


def _poisoned(pair):
    lo, hi = (np.asarray(v) for v in pair)
    return np.all(np.isnan(lo)) and np.all(np.isnan(hi))


@pytest.mark.parametrize("al,ah", [
    (-1.0, 0.5), (0.5, 1.0), (-1.0, 1.0), (-2.0, -1.5), (1.5, 2.0), (-np.inf, 0.0), (0.0, np.inf), (-3.0, 3.0),
    (np.nan, 0.5), (0.0, np.nan),
])
def test_atanh_outside_or_at_its_poles_is_poison(al, ah):
    with np.errstate(all="ignore"):  # as the evaluator runs the kernels (numpy warns of arctanh(+-1))
        got = iv.atanh(np.float64(al), np.float64(ah))
    assert _poisoned(got), (al, ah, got)


@pytest.mark.parametrize("al,ah", [(0.5, 2.0), (np.nextafter(1.0, 0.0), 5.0), (-3.0, -2.0), (-np.inf, np.inf),
                                   (np.nan, 2.0), (2.0, np.nan)])
def test_acosh_below_one_is_poison(al, ah):
    with np.errstate(all="ignore"):
        got = iv.acosh(np.float64(al), np.float64(ah))
    assert _poisoned(got), (al, ah, got)


def test_domain_edges_inside_are_enclosed_and_poison_is_per_box():
    """The last doubles inside the domain are enclosed, one step out is poison, and poison stays in its own
    entry of a vector of boxes."""
    inside = np.nextafter(1.0, 0.0)
    al = np.array([-inside, -0.5, -1.0, 0.2])
    ah = np.array([inside, 1.0, -0.9, 0.3])
    with np.errstate(all="ignore"):
        lo, hi = iv.atanh(al, ah)
    assert np.isfinite(lo[[0, 3]]).all() and np.isfinite(hi[[0, 3]]).all()
    assert np.isnan(lo[[1, 2]]).all() and np.isnan(hi[[1, 2]]).all()
    al = np.array([1.0, np.nextafter(1.0, 0.0), 2.0, 0.0])
    ah = np.array([1.0, 3.0, 4.0, 0.5])
    lo, hi = iv.acosh(al, ah)
    assert lo[0] == 0.0 and np.isfinite(hi[0]) and lo[2] <= np.arccosh(2.0) and hi[2] >= np.arccosh(4.0)
    assert np.isnan(lo[[1, 3]]).all() and np.isnan(hi[[1, 3]]).all()
    # asinh is defined everywhere: never poison on a finite or infinite box
    lo, hi = iv.asinh(np.array([-1e300, -np.inf, 0.0]), np.array([1e300, 5.0, np.inf]))
    assert not np.isnan(lo).any() and not np.isnan(hi).any()


def test_through_casadi_functions_contained_and_domain_errors_flagged(rng):
    """ca.asinh/acosh/atanh compiled by IntervalFunction (OP_ASINH, OP_ACOSH, OP_ATANH) reach these kernels:
    point values of a composite lie in the enclosure; out of the domain the public result is [-inf, inf] and
    bound_max_abs is not certified."""
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [x, y], [ca.vertcat(ca.asinh(3 * x) * y, ca.acosh(1.5 + x**2 + y**2), ca.atanh(0.9 * x))])
    F = IntervalFunction(f)
    N = 50
    a, b = rng.uniform(-1, 1, (2, N)), rng.uniform(-1, 1, (2, N))
    lo, hi = np.vstack([a.min(0), b.min(0)]), np.vstack([a.max(0), b.max(0)])
    el, eh = F.eval(lo, hi)
    assert np.all(np.isfinite(el)) and np.all(np.isfinite(eh))
    g = f.map(200)
    for k in range(N):
        pts = lo[:, k:k + 1] + rng.random((2, 200)) * (hi - lo)[:, k:k + 1]
        vals = np.array(g(pts[0:1], pts[1:2]))
        assert np.all(vals >= el[:, k:k + 1]) and np.all(vals <= eh[:, k:k + 1]), f"unsound at box {k}"
    # each function on its own, a box that leaves its domain
    for build, box in [(ca.atanh, (0.5, 1.5)), (ca.acosh, (0.0, 2.0))]:
        h = ca.Function("h", [x], [build(x) + 1])
        lo1, hi1 = interval_eval(h, box[0], box[1])
        assert lo1[0, 0] == -np.inf and hi1[0, 0] == np.inf, (build, lo1, hi1)
        res = bound_max_abs(h, [box[0]], [box[1]], max_boxes=50, max_seconds=5)
        assert not res.certified and res.upper[0] == np.inf
    # and asinh over a wide box: finite, contained, and the exact image of the ends (increasing)
    h = ca.Function("h", [x], [ca.asinh(x)])
    lo1, hi1 = interval_eval(h, -1e6, 2.0)
    assert lo1[0, 0] <= np.arcsinh(-1e6) < lo1[0, 0] + 1e-12 and hi1[0, 0] - 1e-14 < np.arcsinh(2.0) <= hi1[0, 0]
