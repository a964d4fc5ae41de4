"""Interval linear algebra (certify/interval/linalg.py): enclosures contain the true solutions and eigenvalues of
ill-conditioned SPD interval families, regularity and definiteness tests refuse singular and indefinite ones."""

import numpy as np
import pytest

from rfl_codegen.certify.interval.linalg import isolve, isolve_affine, ispd, isym_eig


def spd_parts(rng, n, P, cond):
    """P PSD parts of rank-deficient shape summing to an SPD matrix of condition ~cond (a wrist-like spread)."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    scale = np.diag(np.logspace(0, -np.log10(cond) / 2, n))  # diagonal scaling, as links of very different size
    parts = []
    for _ in range(P):
        G = rng.normal(size=(n, max(1, n - 1)))
        parts.append(scale @ Q @ (G @ G.T + 0.05 * np.eye(n)) @ Q.T @ scale)
    return np.array(parts)


@pytest.mark.parametrize("seed", range(4))
def test_affine_solve_encloses_every_plant_of_an_ill_conditioned_family(seed):
    rng = np.random.default_rng(seed)
    n, P, K, p = 5, 4, 3, 2
    parts = spd_parts(rng, n, P, 1e5)
    pm = np.ones(P)
    delta = np.full(P, 0.1)
    M0 = np.einsum("j,jab->ab", pm, parts)
    assert np.linalg.cond(M0) > 1e3
    B0 = rng.normal(size=(n, p))
    Bj = rng.normal(size=(P, n, p)) * 0.3
    w = 1e-9 * np.abs(M0)  # a small interval around every entry (the configuration box)
    stack = lambda a: np.broadcast_to(a, (K,) + a.shape).copy()  # noqa: E731
    res = isolve_affine(stack(M0 - w), stack(M0 + w), stack(B0), stack(B0), stack(parts), stack(parts),
                        stack(Bj), stack(Bj), delta=delta)
    assert np.all(res.ok) and np.all(res.gamma < 1)
    sols = []
    for i in range(400):
        d = delta * ((2 * rng.integers(0, 2, P) - 1) if i % 2 else rng.uniform(-1, 1, P))  # vertices, interior
        M = M0 + np.einsum("j,jab->ab", d, parts) + rng.uniform(-1, 1, (n, n)) * w
        b = B0 + np.einsum("j,jab->ab", d, Bj)
        x = np.linalg.solve(M, b)
        sols.append(x)
        assert np.all(res.lo[0] <= x) and np.all(x <= res.hi[0]), "unsound: a plant's solution is outside"
    sols = np.array(sols)
    # tight: the enclosure's width is within a small factor of the sampled hull's (the componentwise bound with
    # the parameters as generators; an interval [M] loses the correlation and is orders of magnitude wider)
    hull = sols.max(axis=0) - sols.min(axis=0)
    width = res.hi[0] - res.lo[0]
    assert np.all(width <= 3.0 * hull + 1e-12), np.max(width / hull)


def test_the_h_matrix_test_is_invariant_under_diagonal_scaling():
    """A matrix with wrist entries 1e-5 of the shoulder's: the row-norm test fails, the H-matrix test does not."""
    rng = np.random.default_rng(3)
    n = 4
    A = np.eye(n) + 0.2 * rng.uniform(-1, 1, (n, n))
    D = np.diag(10.0 ** -np.arange(0, 2 * n, 2))
    M = D @ A @ D
    rad = 1e-3 * np.abs(M)
    b = rng.normal(size=(1, n, 1))
    lo, hi, gamma = isolve((M - rad)[None], (M + rad)[None], b, b)
    assert np.isfinite(lo).all() and gamma[0] < 1
    for _ in range(300):
        x = np.linalg.solve(M + rng.uniform(-1, 1, (n, n)) * rad, b[0])
        assert np.all(lo[0] <= x) and np.all(x <= hi[0])


def test_singular_families_are_refused():
    n = 3
    # an interval matrix containing a singular one
    A = np.array([[1.0, 1.0, 0.0], [1.0, 1.0 + 1e-3, 0.0], [0.0, 0.0, 1.0]])
    lo, hi, gamma = isolve((A - 1e-2)[None], (A + 1e-2)[None], np.ones((1, n, 1)), np.ones((1, n, 1)))
    assert np.all(np.isnan(lo)) and not gamma[0] < 1
    # an affine family through a singular matrix: M0 = I, M1 = -I, |d| <= 1 reaches 0
    eye = np.eye(n)[None]
    res = isolve_affine(eye, eye, np.ones((1, n, 1)), np.ones((1, n, 1)), -eye[:, None], -eye[:, None],
                        np.zeros((1, 1, n, 1)), np.zeros((1, 1, n, 1)), delta=[1.0])
    assert not res.ok[0] and np.all(np.isnan(res.lo))
    # just inside: |d| <= 0.9 is regular, and x = 1 / (1 - d) is enclosed
    res = isolve_affine(eye, eye, np.ones((1, n, 1)), np.ones((1, n, 1)), -eye[:, None], -eye[:, None],
                        np.zeros((1, 1, n, 1)), np.zeros((1, 1, n, 1)), delta=[0.9])
    assert res.ok[0]
    assert np.all(res.lo <= 1 / 1.9) and np.all(res.hi >= 1 / 0.1)


@pytest.mark.parametrize("seed", range(3))
def test_eigenvalue_bounds_contain_sampled_eigenvalues(seed):
    rng = np.random.default_rng(10 + seed)
    n = 6
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    Ac = Q @ np.diag(np.logspace(0, -5, n)) @ Q.T
    Ac = 0.5 * (Ac + Ac.T)
    R = 1e-8 * rng.random((n, n))
    R = 0.5 * (R + R.T)
    lo, hi = isym_eig((Ac - R)[None], (Ac + R)[None])
    assert np.all(lo <= hi)
    for _ in range(200):
        F = rng.uniform(-1, 1, (n, n)) * R
        lam = np.linalg.eigvalsh(Ac + 0.5 * (F + F.T))
        assert np.all(lo[0] <= lam) and np.all(lam <= hi[0])
    # and they are tight: within ||R||_inf (plus rounding) of the midpoint's eigenvalues
    ex = np.linalg.eigvalsh(Ac)
    assert np.all(hi[0] - lo[0] <= 2 * np.abs(R).sum(axis=1).max() + 1e-12)
    assert np.all(lo[0] <= ex) and np.all(ex <= hi[0])


def test_positive_definiteness_of_ill_conditioned_boxes_and_refusal_of_indefinite_ones():
    rng = np.random.default_rng(5)
    n = 6
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = Q @ np.diag(np.logspace(0, -5, n)) @ Q.T
    M = 0.5 * (M + M.T)
    r = 1e-7 * np.abs(M)
    ok, lamS, lamM = ispd((M - r)[None], (M + r)[None])
    assert ok[0] and 0 < lamM[0] <= np.linalg.eigvalsh(M)[0]
    # its plain eigenvalue bound cannot show it (the radius exceeds the smallest eigenvalue's margin)
    r2 = 1e-5 * np.ones((n, n))
    lo, _ = isym_eig((M - r2)[None], (M + r2)[None])
    assert lo[0, 0] < 0
    # a box containing an indefinite matrix is refused
    S = np.diag([1.0, 1.0, 1e-4])
    ok, _, _ = ispd((S - 2e-4)[None], (S + 2e-4)[None])
    assert not ok[0]
    lam = np.linalg.eigvalsh(S + np.diag([0, 0, -2e-4]))
    assert lam[0] < 0  # the refused box does hold an indefinite matrix


# ------------------------------------------------------------------ the inertia solve of the closed loop


@pytest.mark.parametrize("seed,friction,unc", [(4, False, "mass=0.2,payload=0.3"), (6, True, "mass=0.1")])
def test_closed_loop_solve_contains_every_plant_over_a_box(seed, friction, unc):
    """ClosedLoop.solve (q, dq and the parameters as generators; with Coulomb friction rho - h entrywise) contains
    M^-1 [A_hat - M, rho - h] of plants at vertices and random points of the parameter box, over a box of q, dq."""
    from rfl_codegen.certify.closed_loop import ClosedLoop
    from rfl_codegen.control.design import make_design
    from rfl_codegen.model.random import random_spec
    from rfl_codegen.model.robot import Robot
    from rfl_codegen.model.uncertain import parse_uncertainty

    robot = Robot(random_spec(3, seed=seed, prismatic=False, friction=friction))
    n = 3
    d = make_design(robot, np.zeros(n), omega=[10.0, 12.0, 15.0])
    loop = ClosedLoop(d, "taylor_pd", parse_uncertainty(unc))
    assert not loop.M_depends[0]  # the first joint's position never enters M (fixed base), read from the graph
    rng = np.random.default_rng(seed)
    plo, phi = loop.par_box
    for _ in range(3):
        q0, dq0 = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
        wq, wdq = rng.uniform(0.005, 0.05, n), rng.uniform(0.01, 0.2, n)
        xl, xh = loop.solve((q0 - wq)[:, None], (q0 + wq)[:, None], (dq0 - wdq)[:, None], (dq0 + wdq)[:, None])
        assert np.isfinite(xl).all(), "not enclosed on a small box of a random chain"
        for i in range(60):
            s = rng.random(plo.size)
            p = plo + ((s < 0.5) if i % 2 else s) * (phi - plo)
            sq = (2 * rng.integers(0, 2, n) - 1) if i % 3 == 0 else rng.uniform(-1, 1, n)
            q, dq = q0 + sq * wq, dq0 + rng.uniform(-1, 1, n) * wdq
            M = np.array(loop.f_M.numeric(np.concatenate([q, p]))).reshape(n, n).T
            D = np.array(loop.f_D.numeric(np.concatenate([q, p]))).reshape(n, n).T
            r = np.array(loop.f_r.numeric(np.concatenate([q, dq, p]))).ravel()
            X = np.linalg.solve(M, np.column_stack([D, r]))
            assert np.all(xl[0] <= X) and np.all(X <= xh[0]), "unsound: a plant's M^-1 [A_hat - M, rho - h] is outside"
    st = loop.stats
    assert st.boxes >= 3 and st.regular == st.boxes and st.positive_definite == st.boxes
