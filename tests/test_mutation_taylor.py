"""The second-order Taylor form's Lagrange remainder (benchmarks/mutation.py, edit ``taylor-hessian-at-centre``):
the Hessian must be enclosed over the box, not taken at its centre.  A function whose Hessian changes across the
box (a cubic) against its exact range, known in closed form."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from rfl_codegen.certify.interval.function import TaylorForm2


def _g(x, y):
    return x ** 3 - 3 * x + y ** 3 - 3 * y


@pytest.mark.parametrize("width", [0.25, 1.0, 2.0])
def test_taylor_form_contains_the_exact_range_of_a_cubic(width):
    """g(u, w) = u^3 - 3u + w^3 - 3w on boxes [a, a + width] x [b, b + width] with a, b >= 1, where g increases in
    both: its range is exactly [g(a, b), g(a + width, b + width)].  The natural extension overestimates it by 6 r per
    variable (r the half-width: the dependency of u^3 and -3u), the correct Taylor form by 2 r^3; a Taylor form with
    the Hessian 6u at the centre only falls r^3 short of the far corner's value."""
    u, w = ca.SX.sym("u"), ca.SX.sym("w")
    f = ca.Function("g", [ca.vertcat(u, w)], [_g(u, w)])
    F = TaylorForm2(f, second=[0, 1])
    lo = np.vstack([np.linspace(1.0, 3.0, 9), np.linspace(1.0, 2.0, 9)])
    hi = lo + width
    el, eh = F.enclose(lo, hi)
    top, bottom = _g(hi[0], hi[1]), _g(lo[0], lo[1])
    assert np.all(np.isfinite(el)) and np.all(np.isfinite(eh))
    assert np.all(eh[0] >= top), f"unsound: the Taylor form's upper end {eh[0]} is below g at the far corner {top}"
    assert np.all(el[0] <= bottom), f"unsound: the Taylor form's lower end {el[0]} is above g at the near corner"
    # the form does the work here (the natural extension it is intersected with is wider), so this tests the form
    nl, nh = F.values.eval(lo, hi)
    r = 0.5 * width
    assert np.all(nh[0] >= top + 12 * r * 0.999) and np.all(eh[0] < nh[0])
    assert np.all(eh[0] <= top + 4 * r ** 3 * 1.001 + 1e-9), (eh[0] - top, 4 * r ** 3)


def test_taylor_form_of_a_non_smooth_function_is_its_natural_extension_and_contains_it():
    """|u - w| + u^2 has no Hessian at u = w: the form falls back to the natural extension (never a Taylor form of
    a kink); both ends of it must still hold every sampled value and the exact range, known in closed form."""
    u, w = ca.SX.sym("u"), ca.SX.sym("w")
    f = ca.Function("g", [ca.vertcat(u, w)], [ca.fabs(u - w) + u ** 2])
    F = TaylorForm2(f, second=[0, 1])
    assert not F.smooth
    rng = np.random.default_rng(3)
    lo = rng.uniform(-1.0, 1.0, (2, 20))
    hi = lo + rng.uniform(0.05, 1.0, (2, 20))
    el, eh = F.enclose(lo, hi)
    nl, nh = F.values.eval(lo, hi)
    assert np.array_equal(el, nl) and np.array_equal(eh, nh)
    pts = lo[:, None, :] + rng.random((2, 300, 20)) * (hi - lo)[:, None, :]
    corners = np.stack([np.where(rng.random((2, 20)) < 0.5, lo, hi) for _ in range(8)], axis=1)
    pts = np.concatenate([pts, corners], axis=1)
    vals = np.abs(pts[0] - pts[1]) + pts[0] ** 2  # (K, 20), computed here
    assert np.all(vals >= el[0][None]), "unsound: the lower end is above a sampled value"
    assert np.all(vals <= eh[0][None]), "unsound: the upper end is below a sampled value"
    assert np.all(el[0] < eh[0])


def test_centred_form_of_a_discontinuous_function_is_its_natural_extension_and_contains_it():
    """floor(3u) + sign(w) u + w^2: its derivative (zero at almost every point) says nothing across the jumps, so a
    mean-value form of it would be unsound; the form must keep to the natural extension, which holds every sampled
    value, and its centre values must hold g at the centres."""
    from rfl_codegen.certify.interval.function import CentredForm

    u, w = ca.SX.sym("u"), ca.SX.sym("w")
    f = ca.Function("g", [ca.vertcat(u, w)], [ca.floor(3 * u) + ca.sign(w) * u + w ** 2])
    F = CentredForm(f)
    assert not F.smooth
    rng = np.random.default_rng(4)
    lo = rng.uniform(-1.0, 1.0, (2, 20))
    hi = lo + rng.uniform(0.3, 1.0, (2, 20))
    el, eh, cl, ch, _, c = F.enclose(lo, hi)
    pts = lo[:, None, :] + rng.random((2, 300, 20)) * (hi - lo)[:, None, :]
    vals = np.floor(3 * pts[0]) + np.sign(pts[1]) * pts[0] + pts[1] ** 2  # (K, 20), computed here
    assert np.all(vals >= el[0][None]) and np.all(vals <= eh[0][None]), "unsound: a sampled value outside"
    gc = np.floor(3 * c[0]) + np.sign(c[1]) * c[0] + c[1] ** 2
    assert np.all(np.all(np.vstack([lo, c]) <= np.vstack([c, hi]), axis=0))
    assert np.all(cl[0] <= gc) and np.all(gc <= ch[0]), "unsound: the centre enclosure misses g at the centre"
