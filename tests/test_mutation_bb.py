"""Branch and bound of max |g_k| over a box (certify/interval/bb.py) on functions whose maxima are known in
closed form: the upper bound is never below the true maximum (also when a budget stops the search, and for a
component whose boxes are retired early while another still needs bisection), the lower bound is attained at
its argmax and never above the maximum, the norm's bounds likewise, and the result's fields say what happened."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from rfl_codegen.certify.interval.bb import bound_max_abs


def _fn(expr_of, n=2):
    z = ca.SX.sym("z", n)
    return ca.Function("g", [z], [expr_of(z)])


# g(z), box, the exact max |g_k| per component, the exact max ||g||_2
KNOWN = [
    # sin(x) y on [0, 2] x [-1, 0.5]: |g| <= 1 at (pi/2, -1); x^2 - y: 5 at (2, -1)
    ("sin-poly", lambda z: ca.vertcat(ca.sin(z[0]) * z[1], z[0] ** 2 - z[1]), [0.0, -1.0], [2.0, 0.5],
     [1.0, 5.0], None),
    # a bump inside the box, off the vertices: exp(-(x - 0.3)^2 - (y + 0.2)^2) has max 1 at (0.3, -0.2)
    ("bump", lambda z: ca.exp(-(z[0] - 0.3) ** 2 - (z[1] + 0.2) ** 2), [-1.0, -1.0], [1.0, 1.0], [1.0], None),
    # (cos x, sin x) on [0, 3]: norm exactly 1 everywhere, components' max 1 (at 0 and pi/2)
    ("circle", lambda z: ca.vertcat(ca.cos(z[0]), ca.sin(z[0])), [0.0], [3.0], [1.0, 1.0], 1.0),
    # the same circle of radius 1/4: a norm (and components) below 1
    ("small-circle", lambda z: 0.25 * ca.vertcat(ca.cos(z[0]), ca.sin(z[0])), [0.0], [3.0], [0.25, 0.25], 0.25),
    # x y on [-1, 2] x [-3, 1]: max |x y| = 6 at the vertex (2, -3); (x, y): norm max sqrt(13) at (2, -3)
    ("product", lambda z: ca.vertcat(z[0] * z[1], z[0], z[1]), [-1.0, -3.0], [2.0, 1.0], [6.0, 2.0, 3.0],
     math.sqrt(4 + 9 + 36)),
]


@pytest.mark.parametrize("name,expr,lo,hi,gmax,nmax", KNOWN, ids=[k[0] for k in KNOWN])
def test_bounds_bracket_the_exact_maxima(name, expr, lo, hi, gmax, nmax):
    n = len(lo)
    f = _fn(expr, n)
    res = bound_max_abs(f, lo, hi, norm=nmax is not None, rtol=1e-3)
    assert res.certified and res.converged and res.stopped_by == "tolerance" and res.reason == ""
    gmax = np.array(gmax)
    assert np.all(res.upper >= gmax * (1 - 1e-15)), f"unsound: {name}: upper {res.upper} below the maximum {gmax}"
    assert np.all(res.lower <= gmax * (1 + 1e-12)), f"{name}: lower {res.lower} above the maximum {gmax}"
    assert np.all(res.upper <= (1 + 1e-3) * res.lower * (1 + 1e-12)), "converged, yet outside the tolerance"
    # the lower bound is a value actually taken, at its argmax, inside the box
    for k in range(gmax.size):
        a = res.argmax[k]
        assert np.all(a >= lo) and np.all(a <= hi)
        assert abs(float(np.array(f(a)).reshape(-1)[k])) >= res.lower[k] * (1 - 1e-12)
    assert np.array_equal(res.gap, res.upper - res.lower)
    if nmax is not None:
        assert res.norm_upper >= nmax * (1 - 1e-15) and res.norm_lower <= nmax * (1 + 1e-12)
        assert res.norm_upper <= (1 + 1e-3) * res.norm_lower * (1 + 1e-12)
        a = res.norm_argmax
        assert np.linalg.norm(np.array(f(a)).reshape(-1)) >= res.norm_lower * (1 - 1e-12)
        d = res.as_dict()
        assert d["norm"]["upper"] == res.norm_upper and d["norm"]["lower"] == res.norm_lower
        assert len(d["norm"]["argmax"]) == n
    else:
        assert res.norm_upper is None and "norm" not in res.as_dict()


def test_vertices_alone_give_the_lower_bound_of_a_bilinear_function():
    """No samples and no local search: the vertices (2^2 here) are evaluated and hold the maximum 6 of |x y|."""
    f = _fn(lambda z: z[0] * z[1])
    res = bound_max_abs(f, [-1.0, -3.0], [2.0, 1.0], samples=0, local_search=False, vertices=True, rtol=1e-6)
    assert 6.0 * (1 - 1e-15) <= res.lower[0] <= 6.0 and np.array_equal(res.argmax[0], [2.0, -3.0])
    assert 6.0 <= res.upper[0] <= 6.0 * (1 + 1e-6) * (1 + 1e-12)
    # without the vertices the centre (0.5, -1) and the box centres of the search find it too, eventually
    res = bound_max_abs(f, [-1.0, -3.0], [2.0, 1.0], samples=0, local_search=False, vertices=False, rtol=1e-3)
    assert res.converged and 6.0 <= res.upper[0] and res.lower[0] <= 6.0


def test_a_budget_stop_keeps_upper_bounds_above_the_maximum():
    """max_boxes and max_seconds stop the search; the upper bounds are then those of a cover of the box (the
    boxes not divided and the ones retired), still above the exact maxima, and the fields say so."""
    f = _fn(lambda z: ca.vertcat(ca.sin(5 * z[0]) * ca.cos(3 * z[1]), z[0] * z[1] ** 2))
    lo, hi = [-1.0, -1.0], [1.0, 1.0]
    exact = np.array([1.0, 1.0])  # sin(5x) cos(3y): 1 at (pi/10, 0); x y^2: 1 at (1, +-1)
    res = bound_max_abs(f, lo, hi, rtol=1e-9, max_boxes=41, samples=16, local_search=False)
    assert res.stopped_by == "max_boxes" and not res.converged and res.certified
    assert res.boxes <= 41 + 2 and res.active > 0
    assert np.all(res.upper >= exact), f"unsound after a budget stop: {res.upper}"
    res = bound_max_abs(f, lo, hi, rtol=1e-9, max_seconds=0.0, samples=16, local_search=False)
    assert res.stopped_by == "max_seconds" and not res.converged and np.all(res.upper >= exact)
    # the same scaled by 1/10: bounds below 1 are not "converged" either when the tolerance is not met
    res = bound_max_abs(_fn(lambda z: 0.1 * ca.sin(5 * z[0]) * ca.cos(3 * z[1])), lo, hi, rtol=1e-9, max_boxes=41,
                        samples=16, local_search=False)
    assert not res.converged and res.stopped_by == "max_boxes" and res.upper[0] >= 0.1
    assert res.upper[0] > (1 + 1e-9) * res.lower[0]


def test_a_component_retired_early_keeps_its_bound():
    """Component 0 (x, linear: its mean-value form is exact, max 2 at x = 2) meets the tolerance on the root box;
    component 1, sin(x) cos(x) = sin(2x) / 2 (max 1/2 at x = +-pi/4, +-3 pi/4, overestimated by the interval
    forms), needs bisections.  The boxes it no longer needs, those near x = 2 among them, are retired, and
    component 0's bound must still cover its maximum there."""
    f = _fn(lambda z: ca.vertcat(z[0], ca.sin(z[0]) * ca.cos(z[0]) + 0 * z[1]))
    res = bound_max_abs(f, [-2.0, -1.0], [2.0, 1.0], rtol=1e-4, samples=16, local_search=False)
    assert res.converged and res.boxes > 9 and res.active < res.boxes
    assert res.upper[0] >= 2.0 and res.upper[1] >= 0.5, f"unsound: {res.upper}"
    assert res.upper[1] <= 0.5 * (1 + 1e-4) * (1 + 1e-12) and res.lower[1] <= 0.5


def test_weights_are_applied_exactly():
    """g = W f with W = [[1, -1], [2, 0.5]] on f = (x, y), x, y in [0, 1]: max |x - y| = 1, max |2x + y/2| = 2.5,
    both linear, so the bounds are exact to rounding."""
    f = _fn(lambda z: ca.vertcat(z[0], z[1]))
    res = bound_max_abs(f, [0.0, 0.0], [1.0, 1.0], weights=[[1.0, -1.0], [2.0, 0.5]], rtol=1e-9)
    assert res.upper[0] >= 1.0 and res.upper[1] >= 2.5
    assert res.upper[0] <= 1.0 + 1e-12 and res.upper[1] <= 2.5 + 1e-12
    assert res.lower[0] >= 1.0 - 1e-12 and res.lower[1] >= 2.5 - 1e-12


def test_degenerate_boxes():
    """A point box: the bound is the value's enclosure, converged at once; a box with a fixed input: only the free
    one is bisected and the maximum found."""
    f = _fn(lambda z: ca.sin(z[0]) + z[1])
    res = bound_max_abs(f, [0.5, 0.25], [0.5, 0.25], rtol=1e-9)
    v = math.sin(0.5) + 0.25
    assert res.lower[0] <= v <= res.upper[0] and res.upper[0] - res.lower[0] <= 1e-14
    # with no tolerance at all the rounding of the point's enclosure cannot be closed: it stops on "point boxes"
    res = bound_max_abs(f, [0.5, 0.25], [0.5, 0.25], rtol=0.0, atol=0.0, max_boxes=1000)
    assert res.stopped_by == "point boxes" and not res.converged and res.boxes == 1
    assert res.lower[0] <= v <= res.upper[0]
    res = bound_max_abs(f, [-2.0, 0.25], [2.0, 0.25], rtol=1e-6)
    assert res.converged and res.upper[0] >= 1.25 and res.lower[0] <= 1.25
    assert np.all(res.argmax[0][1] == 0.25)


def test_input_boxes_are_checked():
    f = _fn(lambda z: z[0] + z[1])
    with pytest.raises(ValueError, match="expected 2 lower and upper values"):
        bound_max_abs(f, [0.0], [1.0])
    with pytest.raises(ValueError, match="expected 2 lower and upper values"):
        bound_max_abs(f, [0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        bound_max_abs(f, [0.0, -np.inf], [1.0, 1.0])
    with pytest.raises(ValueError, match="lo > hi at index 1"):
        bound_max_abs(f, [0.0, 2.0], [1.0, 1.0])
    # one array per input of a multi-input Function
    x, y = ca.SX.sym("x"), ca.SX.sym("y", 2)
    g = ca.Function("g", [x, y], [x * y[0] - y[1]])
    res = bound_max_abs(g, [[0.0], [0.0, 0.0]], [[1.0], [1.0, 2.0]], rtol=1e-6)
    assert res.upper[0] >= 2.0 and res.lower[0] <= 2.0  # |x y0 - y1| max 2 at y1 = 2, x y0 = 0


def test_a_domain_error_is_not_certified_and_the_ratio_is_defined():
    """0.5 sqrt(x) on x in [-1, 1]: undefined for x < 0, so not certified; the points where it is undefined give
    no lower bound (the lower bound stays at most the maximum 1/2 where it is defined), and the component that is
    0 everywhere keeps a lower bound 0 and an argmax inside the box."""
    f = _fn(lambda z: ca.vertcat(0.5 * ca.sqrt(z[0]), 0 * z[1]))
    res = bound_max_abs(f, [-1.0, 0.0], [1.0, 1.0], max_boxes=50, max_seconds=5)
    assert not res.certified and res.upper[0] == np.inf and "domain error" in res.reason
    assert res.lower[0] <= 0.5 and res.lower[1] == 0.0
    assert np.all(res.argmax >= [-1.0, 0.0]) and np.all(res.argmax <= [1.0, 1.0])
    assert res.ratio[1] == 1.0  # 0 / 0: the bound is exact
    assert "NOT certified" in repr(res)


def test_the_record_holds_every_field_under_its_documented_key():
    """as_dict (the JSON record of the CLI and reports): the documented keys, each holding the attribute's value."""
    f = _fn(lambda z: ca.vertcat(z[0] * z[1], z[0]))
    res = bound_max_abs(f, [-1.0, -3.0], [2.0, 1.0], norm=True, rtol=1e-3, atol=1e-9)
    d = res.as_dict()
    assert set(d) == {"upper", "lower", "gap", "ratio", "argmax", "boxes", "active_boxes", "converged", "stopped_by",
                      "certified", "reason", "seconds", "rtol", "atol", "method", "norm"}
    assert d["upper"] == list(res.upper) and d["lower"] == list(res.lower) and d["gap"] == list(res.gap)
    assert d["ratio"] == list(res.ratio) and d["argmax"] == [list(a) for a in res.argmax]
    assert (d["boxes"], d["active_boxes"], d["converged"], d["stopped_by"]) == (res.boxes, res.active, res.converged,
                                                                               res.stopped_by)
    assert (d["certified"], d["reason"], d["seconds"]) == (res.certified, res.reason, res.seconds)
    assert (d["rtol"], d["atol"], d["method"]) == (1e-3, 1e-9, res.method) and "branch-and-bound" in d["method"]
    assert set(d["norm"]) == {"upper", "lower", "argmax"} and d["norm"]["argmax"] == list(res.norm_argmax)
