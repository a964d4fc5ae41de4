"""The linear part's rigorous bounds (certify/linear_bounds.py) against independent oracles: mutmut left alive a
sup_t |e^{A_K t}| whose tail past the horizon uses the wrong eigenvalues of P (or P of A_K - a I, or kappa over
||e^{A_K S}||), a transient computed from uninitialised matrix powers, a decay rate whose overshoot constant is
not sqrt(cond P), Hurwitz checks that accept a pole at 0 (or refuse slow loops), and a reported slowest pole with
the wrong sign.  The oracle: e^{A t} from the eigendecomposition (diagonalisable A) sampled on a dense grid; the
sampled maximum is a lower bound on the true supremum, so every rigorous bound must lie above it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from rfl_codegen.certify.linear_bounds import decay_rate, l1_gain_matrix, sup_transition
from rfl_codegen.errors import DesignError


def _osc(w: float, z: float) -> np.ndarray:
    """e'' = -w^2 e - 2 z w e' in the state [e, e']: lightly damped, |e^{At}|_21 reaches about w."""
    return np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])


def _expm_samples(A: np.ndarray, t: np.ndarray, shift: float = 0.0) -> np.ndarray:
    """e^{(A + shift I) t} for every t, (len(t), n, n), from the eigendecomposition (independent of expm)."""
    lam, V = np.linalg.eig(A)
    Vi = np.linalg.inv(V)
    return np.real(np.einsum("ab,tb,bc->tac", V, np.exp(np.outer(t, lam + shift)), Vi))


def _sampled_sup(A: np.ndarray, t_end: float, k: int = 200001) -> np.ndarray:
    """max over a dense grid of [0, t_end] of |e^{At}| entrywise: a lower bound on sup_t |e^{At}|."""
    out = np.zeros(A.shape)
    for ch in np.array_split(np.linspace(0.0, t_end, k), 20):
        out = np.maximum(out, np.abs(_expm_samples(A, ch)).max(axis=0))
    return out


# a fast lightly damped joint (its velocity answers a position offset with ~w), alone and next to two fast real
# poles (P then has two small eigenvalues and one large one: every choice of two of them but (max, min) differs)
A2 = _osc(100.0, 0.01)
A4 = sla.block_diag(_osc(100.0, 0.01), -2.0, -2.0)
A4c = sla.block_diag(_osc(1.0, 0.7), _osc(3.0, 0.5))
# less stiff ones for the whole loop (A2's steps of ln(1.01) / ||A|| take 50000 blocks to reach the tail)
B2 = _osc(10.0, 0.1)
B4 = sla.block_diag(_osc(10.0, 0.1), -2.0, -2.0)


@pytest.mark.parametrize("A", [B2, B4, A4c], ids=["osc", "osc+poles", "two-joints"])
def test_sup_transition_is_above_the_sampled_sup_and_close_to_it(A):
    slow = -np.max(np.linalg.eigvals(A).real)
    true = _sampled_sup(A, 14.0 / slow)
    U = sup_transition(A)
    assert np.all(U >= true)
    assert np.all(U <= 1.05 * true + 1e-6 * true.max())


@pytest.mark.parametrize("rel", [1e-6, 0.01])
@pytest.mark.parametrize("A", [A2, A4], ids=["osc", "osc+poles"])
def test_sup_transition_tail_alone_bounds_everything_after_the_first_block(A, rel):
    """tail_rel huge: the loop stops after its first block (t < 512 ln(1 + rel) / ||A||, before the joint's velocity
    has answered), and what lies beyond is the tail kappa ||e^{A S}|| alone; it must still bound the supremum
    (|e^{At}|_21 ~ 98 for w = 100) that is reached only later."""
    true = _sampled_sup(A, 14.0)
    assert true[1, 0] > 90.0
    U = sup_transition(A, rel=rel, tail_rel=1e12)
    assert np.all(U >= true)


@pytest.mark.parametrize("w, z, poles", [(100.0, 0.01, ()), (100.0, 0.005, ()), (100.0, 0.01, (-50.0, -50.0)),
                                         (10.0, 0.1, ())])
def test_l1_gain_tail_alone_bounds_the_integral(w, z, poles):
    """The same for the L1 gain: int_0^inf |e^{As}|_21 ds = (1 + q) / (1 - q), q = exp(-sigma pi / omega) (a damped
    sine, summed over its half periods), bounded by the tail kappa ||h(S)|| / a after one short block; with the
    slowest pole at -0.5 (a = 0.25, not 0.5 / slow) and next to fast real poles (P's smallest eigenvalue ~0.01)."""
    A = sla.block_diag(_osc(w, z), *poles) if poles else _osc(w, z)
    sig, om = z * w, w * math.sqrt(1 - z * z)
    q = math.exp(-sig * math.pi / om)
    exact = (1 + q) / (1 - q)
    runs = ((0.01, 1e-7), (0.01, 1e12)) if w < 50 else ((1e-6, 1e12), (0.01, 1e12))
    for rel, tail_rel in runs:
        up, _ = l1_gain_matrix(A, np.eye(A.shape[0]), rel=rel, tail_rel=tail_rel)
        assert up[1, 0] >= exact
    if w < 50:
        up, _ = l1_gain_matrix(A, np.eye(2))
        assert up[1, 0] <= 1.01 * exact


@pytest.mark.parametrize("fn", [sup_transition, lambda A: l1_gain_matrix(A, np.eye(A.shape[0]))],
                         ids=["sup_transition", "l1_gain_matrix"])
def test_a_pole_at_zero_or_beyond_is_refused_and_slow_loops_are_not(fn):
    for A in (np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.5, 1.0], [0.0, -1.0]])):
        assert np.max(np.linalg.eigvals(A).real) >= 0
        with pytest.raises(DesignError):
            fn(A)
    slow = _osc(0.4, 1.0) + np.diag([0.0, 0.0])  # critically damped, both poles at -0.4: Hurwitz, slow
    out = fn(slow)
    out = out[0] if isinstance(out, tuple) else out
    assert np.all(np.isfinite(out)) and out[0, 0] >= 1.0 - 1e-12


@pytest.mark.parametrize("A", [_osc(1.0, 0.7), _osc(3.0, 0.5), A4c, A4], ids=["w1", "w3", "two-joints", "osc+poles"])
@pytest.mark.parametrize("frac", [0.5, 0.9])
def test_decay_rate_envelope_holds_for_every_start(A, frac):
    """||e^{At} x0|| <= overshoot e^{-rate t} ||x0|| for every x0 means sup_t ||e^{(A + rate I) t}||_2 <= overshoot;
    the reported slowest pole is the largest real part of the eigenvalues."""
    d = decay_rate(A, frac=frac)
    top = float(np.max(np.linalg.eigvals(A).real))
    assert d["slowest_pole"] == pytest.approx(top, rel=1e-12)
    assert d["rate"] == pytest.approx(-frac * top, rel=1e-12) and d["fraction_of_slowest"] == frac
    t = np.linspace(0.0, 40.0 / -top, 40001)
    g = np.linalg.norm(_expm_samples(A, t, shift=d["rate"]), 2, axis=(1, 2))
    assert g.max() <= d["overshoot"]
    assert g.max() > 1.0  # the envelope is exercised: the loop is non-normal
