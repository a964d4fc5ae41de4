"""Interval linear algebra (certify/interval/linalg.py) on cases with exactly known answers, where mutmut left
mutants alive: batches mixing boxes that are solved with boxes that are refused (non-finite, singular, holding
no symmetric matrix), exactly invertible matrices, eigenvalues known in closed form with a spread of 1e8 (so the
enclosure's rounding terms, not its Weyl radius, decide), indefinite matrices with a single negative eigenvalue,
and the outward-rounded products checked against exact rational arithmetic."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from rfl_codegen.certify.interval.linalg import _mm_up, isolve, isolve_affine, ispd, isym_eig


def _exact_solve_2x2(M, b):
    """M^-1 b in rationals, M (2, 2), b (2,) of doubles."""
    a, bb, c, d = (Fraction(float(v)) for v in M.reshape(-1))
    det = a * d - bb * c
    x0 = (d * Fraction(float(b[0])) - bb * Fraction(float(b[1]))) / det
    x1 = (a * Fraction(float(b[1])) - c * Fraction(float(b[0]))) / det
    return x0, x1


def test_a_batch_solves_its_regular_boxes_and_refuses_the_others():
    """Box 0: regular, box 1: an infinite entry, box 2: an interval matrix through a singular one, box 3: an exactly
    invertible diagonal.  Each regular box holds M^-1 b exactly (rationals); the others are NaN, not ok, gamma inf;
    a refused box does not spoil its neighbours."""
    M = np.array([[[4.0, 1.0], [1.0, 3.0]], [[4.0, 1.0], [1.0, 3.0]], [[1.0, 1.0], [1.0, 1.0 + 1e-3]],
                  [[2.0, 0.0], [0.0, 0.25]]])
    rad = np.array([1e-6, 1e-6, 1e-2, 0.0])[:, None, None] * np.ones((4, 2, 2))
    Mlo, Mhi = M - rad, M + rad
    Mhi[1, 0, 1] = np.inf
    b = np.array([[1.0, -2.0], [1.0, -2.0], [1.0, 1.0], [3.0, -0.5]])[:, :, None]
    res = isolve_affine(Mlo, Mhi, b, b.copy())
    assert res.lo.shape == (4, 2, 1) and res.ok.dtype == bool
    assert list(res.ok) == [True, False, False, True], res.ok
    for k in (1, 2):
        assert np.all(np.isnan(res.lo[k])) and np.all(np.isnan(res.hi[k])) and res.gamma[k] == np.inf
    for k in (0, 3):
        x = _exact_solve_2x2(M[k], b[k, :, 0])
        for i in range(2):
            assert Fraction(float(res.lo[k, i, 0])) <= x[i] <= Fraction(float(res.hi[k, i, 0])), (k, i)
        assert res.gamma[k] < 1
    # the exactly invertible point matrix: E = I - C M is 0 to rounding, the contraction too, the solution to ulps
    assert res.gamma[3] <= 1e-15
    assert np.allclose(res.lo[3, :, 0], [1.5, -2.0], rtol=1e-14, atol=0) and np.allclose(res.hi[3, :, 0], [1.5, -2.0],
                                                                                          rtol=1e-14, atol=0)
    lo, hi, gamma = isolve(Mlo, Mhi, b, b.copy())
    assert np.all(np.isnan(lo[1:3])) and np.all(np.isfinite(lo[[0, 3]])) and np.all(np.isfinite(hi[[0, 3]]))


def test_an_all_non_finite_batch_is_refused_whole():
    K, n, p = 3, 2, 1
    Mlo = np.full((K, n, n), -np.inf)
    Mhi = np.full((K, n, n), np.inf)
    b = np.ones((K, n, p))
    res = isolve_affine(Mlo, Mhi, b, b.copy())
    assert res.lo.shape == (K, n, p) and res.hi.shape == (K, n, p)
    assert np.all(np.isnan(res.lo)) and np.all(np.isnan(res.hi))
    assert res.ok.shape == (K,) and not res.ok.any() and np.all(res.gamma == np.inf)
    # with generators too
    res = isolve_affine(Mlo, Mhi, b, b.copy(), np.zeros((K, 1, n, n)), np.zeros((K, 1, n, n)),
                        np.zeros((K, 1, n, p)), np.zeros((K, 1, n, p)), delta=[0.1])
    assert np.all(np.isnan(res.lo)) and not res.ok.any()


def test_a_family_with_generators_in_a_mixed_batch():
    """M = M0 + d M1, b = b0 + d b1, |d| <= 0.5, per box; box 1's M0 has a NaN.  Box 0 holds every member's
    solution (rationals at d = -0.5, 0, 0.5 and floats between), box 1 is refused."""
    M0 = np.array([[[3.0, 1.0], [1.0, 2.0]], [[3.0, np.nan], [1.0, 2.0]]])
    M1 = np.array([[[1.0, 0.0], [0.0, 0.5]]] * 2)[:, None]
    b0 = np.array([[[1.0], [1.0]]] * 2)
    b1 = np.array([[[0.5], [-0.5]]] * 2)[:, None]
    res = isolve_affine(M0, M0.copy(), b0, b0.copy(), M1, M1.copy(), b1, b1.copy(), delta=[0.5])
    assert list(res.ok) == [True, False]
    assert np.all(np.isnan(res.lo[1])) and np.all(np.isnan(res.hi[1]))
    for d in np.linspace(-0.5, 0.5, 41):
        M = M0[0] + d * M1[0, 0]
        b = b0[0, :, 0] + d * b1[0, 0, :, 0]
        x = np.linalg.solve(M, b)
        assert np.all(res.lo[0, :, 0] <= x + 1e-15 * np.abs(x)) and np.all(x - 1e-15 * np.abs(x) <= res.hi[0, :, 0])
    for d in (-0.5, 0.0, 0.5):
        Fd = Fraction(d)
        Mr = [[Fraction(3) + Fd, Fraction(1)], [Fraction(1), Fraction(2) + Fd / 2]]
        br = [Fraction(1) + Fd / 2, Fraction(1) - Fd / 2]
        det = Mr[0][0] * Mr[1][1] - Mr[0][1] * Mr[1][0]
        x = [(Mr[1][1] * br[0] - Mr[0][1] * br[1]) / det, (Mr[0][0] * br[1] - Mr[1][0] * br[0]) / det]
        for i in range(2):
            assert Fraction(float(res.lo[0, i, 0])) <= x[i] <= Fraction(float(res.hi[0, i, 0])), ("unsound", d, i)


# ------------------------------------------------------------------ eigenvalues


def _two_by_two(l1, l2):
    """[[a, b], [b, a]] with eigenvalues a - b = l1 and a + b = l2, all exact doubles."""
    a, b = 0.5 * (l1 + l2), 0.5 * (l2 - l1)
    assert a - b == l1 and a + b == l2
    return np.array([[a, b], [b, a]])


@pytest.mark.parametrize("l1,l2", [(1.0, 1e8), (-1.0, 1e8), (-1e8, 1.0), (-1e8, -1.0), (3.0, 3.0 + 2.0**-20)])
def test_eigenvalue_bounds_of_a_point_matrix_contain_its_exact_eigenvalues(l1, l2):
    """A point matrix (no Weyl radius): the bounds come from the float eigendecomposition and its verification
    alone, and must contain the exact eigenvalues, also the small one beside one 1e8 times larger."""
    A = _two_by_two(l1, l2)
    lo, hi = isym_eig(A[None], A[None])
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)), "a point symmetric matrix not enclosed"
    for i, lam in enumerate(sorted((l1, l2))):
        assert lo[0, i] <= lam <= hi[0, i], f"unsound: eigenvalue {lam} outside [{lo[0, i]}, {hi[0, i]}]"
        assert hi[0, i] - lo[0, i] <= 1e-12 * max(abs(l1), abs(l2))


def test_eigenvalue_bounds_of_a_reflected_diagonal_contain_its_exact_eigenvalues():
    """A = H diag(lam) H with the Householder reflection H = I - 2 v v' / n, v = (1, ..., 1), n = 32 (entries
    15/16 and -1/16: orthogonal and symmetric), computed exactly in doubles (checked in integers): its eigenvalues
    are lam exactly, integers of both signs with two at +-1e8.  The float eigenvectors are not exact, and at
    +-1e8 the term for ||V'V - I|| (theta's range in Ostrowski's theorem, which divides a negative bound and a
    positive one differently) is what holds the extreme eigenvalues."""
    n = 32
    H = np.eye(n) - 2.0 / n
    lam = np.sort(np.r_[-1e8, np.arange(-15.0, 15.0), 1e8])
    A = (H * lam) @ H
    Hi = 16 * np.eye(n, dtype=np.int64) - 1  # 16 H, in integers
    assert np.array_equal(A * 256.0, (Hi * lam.astype(np.int64)) @ Hi)  # exact: 256 A in integer arithmetic
    for sign in (1.0, -1.0):
        lo, hi = isym_eig(sign * A[None], sign * A[None])
        want = np.sort(sign * lam)
        assert np.all(lo[0] <= want), f"unsound: an eigenvalue below its bound, {(lo[0] - want).max()}"
        assert np.all(want <= hi[0]), f"unsound: an eigenvalue above its bound, {(want - hi[0]).max()}"
        assert np.all(hi[0] - lo[0] <= 1e-12 * 1e8)


def test_eigenvalue_bounds_in_a_batch_and_of_boxes_holding_no_symmetric_matrix():
    """Box 0: symmetric members [[0, s], [s, 0]], s in [1, 2] only (the off-diagonal intervals [0, 2] and [1, 3]
    meet in [1, 2]): eigenvalues -s and s, bounded tightly; box 1: the off-diagonal intervals do not meet (no
    symmetric member): NaN; box 2: an infinite entry: NaN; box 3: a point diagonal."""
    lo = np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [2.0, 0.0]], [[0.0, -np.inf], [-np.inf, 0.0]],
                   [[2.0, 0.0], [0.0, 5.0]]])
    hi = np.array([[[0.0, 2.0], [3.0, 0.0]], [[0.0, 1.0], [3.0, 0.0]], [[0.0, 1.0], [1.0, 0.0]],
                   [[2.0, 0.0], [0.0, 5.0]]])
    el, eh = isym_eig(lo, hi)
    assert el.shape == (4, 2)
    assert el[0, 0] <= -2.0 and eh[0, 0] >= -1.0 and el[0, 1] <= 1.0 and eh[0, 1] >= 2.0, (el[0], eh[0])
    assert el[0, 0] >= -2.0 - 1e-9 and eh[0, 0] <= -1.0 + 1e-9 and el[0, 1] >= 1.0 - 1e-9 and eh[0, 1] <= 2.0 + 1e-9
    assert np.all(np.isnan(el[1:3])) and np.all(np.isnan(eh[1:3]))
    assert el[3, 0] <= 2.0 <= eh[3, 0] and el[3, 1] <= 5.0 <= eh[3, 1] and eh[3, 0] - el[3, 0] < 1e-12


def test_positive_definiteness_in_a_batch():
    """Box 0: not finite; box 1: SPD (proved, with a valid lower bound on lambda_min); box 2: one negative eigenvalue
    among three (refused); box 3: a box around diag(1, 1, 1e-4) straddling singularity (refused); box 4: the same
    with only the last diagonal entry uncertain, in [-1e-4, 3e-4]: its midpoint is PD, one member's smallest
    eigenvalue is -1e-4 and the others' two larger ones are 1 (refused: the smallest eigenvalue decides)."""
    M = np.array([np.eye(3), [[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]], np.diag([-1.0, 1.0, 2.0]),
                  np.diag([1.0, 1.0, 1e-4]), np.diag([1.0, 1.0, 1e-4])])
    r = np.array([0.0, 1e-3, 1e-6, 2e-4, 0.0])[:, None, None] * np.ones((5, 3, 3))
    r[4, 2, 2] = 2e-4
    Mlo, Mhi = M - r, M + r
    Mlo[0, 1, 2] = -np.inf
    ok, lamS, lamM = ispd(Mlo, Mhi)
    assert list(ok) == [False, True, False, False, False], ok
    assert 0 < lamM[1] <= np.linalg.eigvalsh(M[1] - 1e-3 * np.ones((3, 3)))[0] + 1e-12
    assert np.all(np.isnan(lamM[[0, 2, 3, 4]]))
    assert lamS[4] < 0
    assert np.isnan(lamS[0])


# ------------------------------------------------------------------ outward-rounded products


def test_products_of_nonnegative_matrices_bound_the_exact_product_from_above(rng):
    """_mm_up(A, B) >= A @ B exactly (rationals), for long sums (64 terms), a single term, and products that
    underflow to zero in floating point."""
    for n, m, p, scale in [(6, 64, 5, 1.0), (6, 1, 5, 1.0), (3, 4, 2, 1e-170), (4, 200, 1, 1.0)]:
        A = rng.random((1, n, m)) * scale
        B = rng.random((1, m, p)) * scale
        U = _mm_up(A, B)
        for i in range(n):
            for j in range(p):
                exact = sum(Fraction(float(A[0, i, k])) * Fraction(float(B[0, k, j])) for k in range(m))
                assert Fraction(float(U[0, i, j])) >= exact, ("unsound: below the exact product", n, m, scale, i, j)
        if scale == 1.0:
            assert np.all(U <= (A @ B) * (1 + 1e-12))
