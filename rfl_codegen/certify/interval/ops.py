"""Vectorised interval operations with outward rounding (the kernels of :mod:`.interval`).

Every function takes interval operands as pairs of numpy arrays (or numpy
float64 scalars) ``lo, hi`` of the same broadcastable shape, one entry per box,
and returns the pair ``(lo, hi)`` of an interval that contains every exact
(real) result.  Conventions:

* Endpoints are IEEE doubles; ``lo`` may be ``-inf`` and ``hi`` may be
  ``+inf`` (unbounded).  ``lo`` is never ``+inf`` and ``hi`` never ``-inf``
  after rounding (``nextafter(inf, -inf)`` is the largest double).
* **Poison.** An interval whose both endpoints are NaN means "not enclosed":
  a possible domain error (division by an interval containing zero, ``sqrt``
  or ``log`` of negative numbers, ``tan`` across a pole, ...).  Every kernel
  propagates NaN; kernels whose logic uses comparisons re-inject it
  explicitly (``_keep_nan``), so a NaN never turns into a finite enclosure.
* **Rounding.** +, -, *, / and sqrt are correctly rounded in IEEE 754, so one
  ``nextafter`` step outward of the round-to-nearest result is a rigorous
  bound.  The libm functions (sin, cos, exp, log, pow, ...) are not correctly
  rounded; their results are widened by :data:`LIBM_ULPS` ulps (relative) plus
  the same number of subnormal quanta, then one more ``nextafter`` step (see
  docs/interval.md for the error figures this covers).
"""

from __future__ import annotations

import math

import numpy as np

_INF = np.inf
NAN = np.nan

#: Outward widening, in ulps of the result, applied to every libm result.  glibc
#: documents at most 1-2 ulps on x86_64/aarch64 for the functions used here
#: (sin, cos, tan, exp, log, pow, atan, atan2, asin, acos, sinh, cosh, tanh,
#: log1p, expm1, erf, hypot: "Errors in Math Functions", glibc manual), and the
#: AVX-512 SVML loops numpy may dispatch to are documented at <= 4 ulps; 8 is
#: twice the larger figure.
LIBM_ULPS = 8
_K = LIBM_ULPS * 2.0**-52
_T = LIBM_ULPS * 2.0**-1074

#: A rigorous enclosure of pi (math.pi is the double just below pi).
PI_LO = math.pi
PI_HI = math.nextafter(math.pi, math.inf)
HALF_PI_LO = PI_LO / 2.0  # exact halvings
HALF_PI_HI = PI_HI / 2.0
#: Arguments of sin/cos/tan beyond this magnitude get the trivial enclosure.
TRIG_MAX_ARG = 2.0**30


def down(x):
    """One ulp toward -inf (rigorous after a correctly rounded operation)."""
    return np.nextafter(x, -_INF)


def up(x):
    """One ulp toward +inf."""
    return np.nextafter(x, _INF)


def mag(lo, hi):
    """The magnitude of [lo, hi], max |x| over it, exactly (no rounding: |.| and max are exact); NaN where an end
    is NaN, so a poisoned (not enclosed) interval stays poisoned."""
    return np.maximum(np.abs(lo), np.abs(hi))


def down_libm(x):
    """Widen a libm result downward by LIBM_ULPS ulps (+ subnormal quanta) and one more step."""
    return np.nextafter(np.minimum(x * (1.0 - _K), x * (1.0 + _K)) - _T, -_INF)


def up_libm(x):
    """Widen a libm result upward by LIBM_ULPS ulps (+ subnormal quanta) and one more step."""
    return np.nextafter(np.maximum(x * (1.0 - _K), x * (1.0 + _K)) + _T, _INF)


def _keep_nan(lo, hi, *operands):
    """Set the result to NaN (poison) wherever any operand endpoint is NaN."""
    bad = None
    for x in operands:
        m = np.isnan(x)
        bad = m if bad is None else (bad | m)
    if bad is None or not np.any(bad):
        return lo, hi
    return np.where(bad, NAN, lo), np.where(bad, NAN, hi)


def _poison_where(mask, lo, hi):
    if not np.any(mask):
        return lo, hi
    return np.where(mask, NAN, lo), np.where(mask, NAN, hi)


# ---------------------------------------------------------------- arithmetic


def add(al, ah, bl, bh):
    return down(al + bl), up(ah + bh)


def sub(al, ah, bl, bh):
    return down(al - bh), up(ah - bl)


def mul(al, ah, bl, bh):
    # fmin/fmax skip the NaN of an endpoint product 0 * inf, whose extended value is 0;
    # a poisoned operand makes all four products NaN, which survives.
    p1, p2, p3, p4 = al * bl, al * bh, ah * bl, ah * bh
    lo = np.fmin(np.fmin(p1, p2), np.fmin(p3, p4))
    hi = np.fmax(np.fmax(p1, p2), np.fmax(p3, p4))
    return down(lo), up(hi)


def mul_const(al, ah, c):
    """[a] * c for a double constant c (exact as stored)."""
    if c >= 0:
        lo, hi = al * c, ah * c
    else:
        lo, hi = ah * c, al * c
    if c == 0:  # 0 * inf would be NaN; 0 * [a] = 0 for a finite-or-unbounded interval
        return _keep_nan(np.zeros_like(lo), np.zeros_like(hi), al, ah)
    return down(lo), up(hi)


def add_const(al, ah, c):
    return down(al + c), up(ah + c)


def sub_const(al, ah, c):  # a - c
    return down(al - c), up(ah - c)


def rsub_const(c, bl, bh):  # c - b
    return down(c - bh), up(c - bl)


def div(al, ah, bl, bh):
    """a / b; a denominator interval containing zero poisons the result."""
    q1, q2, q3, q4 = al / bl, al / bh, ah / bl, ah / bh
    lo = np.fmin(np.fmin(q1, q2), np.fmin(q3, q4))
    hi = np.fmax(np.fmax(q1, q2), np.fmax(q3, q4))
    lo, hi = _poison_where((bl <= 0) & (bh >= 0), down(lo), up(hi))
    return _keep_nan(lo, hi, al, bl)


def div_const(al, ah, c):  # a / c, c a nonzero constant
    if c > 0:
        return down(al / c), up(ah / c)
    return down(ah / c), up(al / c)


def inv(al, ah):
    one = np.float64(1.0)
    return div(one, one, al, ah)


def neg(al, ah):
    return -ah, -al


def twice(al, ah):
    return down(2.0 * al), up(2.0 * ah)


def sq(al, ah):
    l2, h2 = al * al, ah * ah
    lo = np.where(al >= 0, l2, np.where(ah <= 0, h2, 0.0))
    hi = np.maximum(l2, h2)
    lo, hi = _keep_nan(np.maximum(down(lo), 0.0), up(hi), al, ah)
    return lo, hi


def fabs(al, ah):
    return np.maximum(np.maximum(al, -ah), 0.0), np.maximum(-al, ah)


def sign(al, ah):
    return np.sign(al), np.sign(ah)


def fmin(al, ah, bl, bh):
    return np.minimum(al, bl), np.minimum(ah, bh)


def fmax(al, ah, bl, bh):
    return np.maximum(al, bl), np.maximum(ah, bh)


def floor(al, ah):
    return np.floor(al), np.floor(ah)


def ceil(al, ah):
    return np.ceil(al), np.ceil(ah)


def assign(al, ah):
    return al, ah


# ---------------------------------------------------------------- monotone libm functions


def _increasing(fn, al, ah, lo_min=None, hi_max=None):
    lo, hi = down_libm(fn(al)), up_libm(fn(ah))
    if lo_min is not None:
        lo = np.maximum(lo, lo_min)
    if hi_max is not None:
        hi = np.minimum(hi, hi_max)
    return lo, hi


def sqrt(al, ah):
    lo, hi = np.maximum(down(np.sqrt(np.maximum(al, 0.0))), 0.0), up(np.sqrt(np.maximum(ah, 0.0)))
    return _keep_nan(*_poison_where(al < 0, lo, hi), al, ah)


def exp(al, ah):
    return _increasing(np.exp, al, ah, lo_min=0.0)


def expm1(al, ah):
    return _increasing(np.expm1, al, ah, lo_min=-1.0)


def log(al, ah):
    lo, hi = _increasing(np.log, np.maximum(al, 0.0), np.maximum(ah, 0.0))
    return _keep_nan(*_poison_where(al < 0, lo, hi), al, ah)


def log1p(al, ah):
    lo, hi = _increasing(np.log1p, np.maximum(al, -1.0), np.maximum(ah, -1.0))
    return _keep_nan(*_poison_where(al < -1, lo, hi), al, ah)


def atan(al, ah):
    return _increasing(np.arctan, al, ah, -HALF_PI_HI, HALF_PI_HI)


def tanh(al, ah):
    return _increasing(np.tanh, al, ah, -1.0, 1.0)


def sinh(al, ah):
    return _increasing(np.sinh, al, ah)


def asinh(al, ah):
    return _increasing(np.arcsinh, al, ah)


def erf(al, ah):
    import scipy.special

    return _increasing(scipy.special.erf, al, ah, -1.0, 1.0)


def asin(al, ah):
    lo, hi = _increasing(np.arcsin, np.clip(al, -1.0, 1.0), np.clip(ah, -1.0, 1.0), -HALF_PI_HI, HALF_PI_HI)
    return _keep_nan(*_poison_where((al < -1) | (ah > 1), lo, hi), al, ah)


def acos(al, ah):
    lo, hi = down_libm(np.arccos(np.clip(ah, -1.0, 1.0))), up_libm(np.arccos(np.clip(al, -1.0, 1.0)))
    lo, hi = np.maximum(lo, 0.0), np.minimum(hi, PI_HI)
    return _keep_nan(*_poison_where((al < -1) | (ah > 1), lo, hi), al, ah)


def atanh(al, ah):
    lo, hi = _increasing(np.arctanh, np.clip(al, -1.0, 1.0), np.clip(ah, -1.0, 1.0))
    return _keep_nan(*_poison_where((al <= -1) | (ah >= 1), lo, hi), al, ah)


def acosh(al, ah):
    lo, hi = _increasing(np.arccosh, np.maximum(al, 1.0), np.maximum(ah, 1.0), lo_min=0.0)
    return _keep_nan(*_poison_where(al < 1, lo, hi), al, ah)


def _mig_mag(al, ah):
    """Smallest and largest |x| over [al, ah]."""
    mig = np.where(al > 0, al, np.where(ah < 0, -ah, 0.0))
    mag = np.maximum(-al, ah)
    return mig, mag


def cosh(al, ah):
    mig, mag = _mig_mag(al, ah)
    lo, hi = np.maximum(down_libm(np.cosh(mig)), 1.0), up_libm(np.cosh(mag))
    return _keep_nan(lo, hi, al, ah)


def hypot(al, ah, bl, bh):
    ma, Ma = _mig_mag(al, ah)
    mb, Mb = _mig_mag(bl, bh)
    lo, hi = np.maximum(down_libm(np.hypot(ma, mb)), 0.0), up_libm(np.hypot(Ma, Mb))
    return _keep_nan(lo, hi, al, bl)


# ---------------------------------------------------------------- trigonometry


def _may_contain_multiple(al, ah, residue):
    """Whether some m * pi / 2 with m = residue (mod 4) may lie in [al, ah] (rigorous: never a false 'no').

    Valid for ah - al < 2 pi and |al|, |ah| <= TRIG_MAX_ARG; candidates m are
    tested against an outward-rounded enclosure of m * pi / 2 built from
    [HALF_PI_LO, HALF_PI_HI].  ``residue`` is an int or a tuple of ints.
    """
    residues = (residue,) if isinstance(residue, int) else tuple(residue)
    m0 = np.floor(al * (2.0 / math.pi)) - 2.0
    out = np.zeros(np.broadcast(al, ah).shape, dtype=bool)
    for j in range(9):
        m = m0 + j
        a, b = m * HALF_PI_LO, m * HALF_PI_HI
        elo, ehi = down(np.minimum(a, b)), up(np.maximum(a, b))
        hit = (ehi >= al) & (elo <= ah)
        r = np.mod(m, 4.0)
        sel = np.zeros_like(hit)
        for res in residues:
            sel |= r == res
        out |= hit & sel
    return out


def _trig(fn, al, ah, res_max, res_min):
    with np.errstate(invalid="ignore"):
        fa, fb = fn(al), fn(ah)
    lo = np.maximum(np.minimum(down_libm(fa), down_libm(fb)), -1.0)
    hi = np.minimum(np.maximum(up_libm(fa), up_libm(fb)), 1.0)
    wide = ~((ah - al) < 2.0 * PI_LO) | ~(np.abs(al) <= TRIG_MAX_ARG) | ~(np.abs(ah) <= TRIG_MAX_ARG)
    has_max = wide | _may_contain_multiple(al, ah, res_max)
    has_min = wide | _may_contain_multiple(al, ah, res_min)
    lo = np.where(has_min, -1.0, lo)
    hi = np.where(has_max, 1.0, hi)
    return _keep_nan(lo, hi, al, ah)


def sin(al, ah):
    """sin over [al, ah]: maxima at pi/2 + 2k pi (m = 1 mod 4), minima at m = 3 mod 4."""
    return _trig(np.sin, al, ah, 1, 3)


def cos(al, ah):
    """cos over [al, ah]: maxima at 2k pi (m = 0 mod 4), minima at m = 2 mod 4."""
    return _trig(np.cos, al, ah, 0, 2)


def tan(al, ah):
    """tan: increasing between poles at odd multiples of pi/2; a possible pole poisons."""
    with np.errstate(invalid="ignore"):
        lo, hi = down_libm(np.tan(al)), up_libm(np.tan(ah))
    bad = ~((ah - al) < PI_LO) | ~(np.abs(al) <= TRIG_MAX_ARG) | ~(np.abs(ah) <= TRIG_MAX_ARG)
    bad = bad | _may_contain_multiple(al, ah, (1, 3))
    return _keep_nan(*_poison_where(bad, lo, hi), al, ah)


def atan2(yl, yh, xl, xh):
    """atan2(y, x): the hull of the corner values where the box misses the cut x <= 0, y = 0.

    On such a box atan2 is continuous and the angle of a convex set seen from
    the origin is extremal at its vertices.  A box touching the cut (or the
    origin) gets [-pi, pi], which holds everywhere (atan2(0, 0) = 0 in C).
    """
    c = [np.arctan2(y, x) for y in (yl, yh) for x in (xl, xh)]
    lo = np.minimum(np.minimum(down_libm(c[0]), down_libm(c[1])), np.minimum(down_libm(c[2]), down_libm(c[3])))
    hi = np.maximum(np.maximum(up_libm(c[0]), up_libm(c[1])), np.maximum(up_libm(c[2]), up_libm(c[3])))
    cut = (xl <= 0) & (yl <= 0) & (yh >= 0)
    lo = np.maximum(np.where(cut, -PI_HI, lo), -PI_HI)
    hi = np.minimum(np.where(cut, PI_HI, hi), PI_HI)
    return _keep_nan(lo, hi, yl, xl)


# ---------------------------------------------------------------- powers


def pow_const(al, ah, c):
    """x ** c for a double constant c (CasADi's pow: real x ** integer c for any x, else x >= 0)."""
    c = float(c)
    if c == 0.0:
        one = np.ones(np.broadcast(al, ah).shape)
        return _keep_nan(one, one.copy(), al, ah)
    if c == 1.0:
        return al, ah
    if c == 2.0:
        return sq(al, ah)
    if c == int(c) and abs(c) < 2.0**53:
        n = int(c)
        mig, mag = _mig_mag(al, ah)
        with np.errstate(all="ignore"):
            if n > 0 and n % 2 == 0:
                lo, hi = np.maximum(down_libm(np.power(mig, c)), 0.0), up_libm(np.power(mag, c))
            elif n > 0:
                lo, hi = down_libm(np.power(al, c)), up_libm(np.power(ah, c))
            elif n % 2 == 0:  # even negative: decreasing in |x|
                lo, hi = np.maximum(down_libm(np.power(mag, c)), 0.0), up_libm(np.power(mig, c))
            else:  # odd negative: decreasing on each side of 0
                lo, hi = down_libm(np.power(ah, c)), up_libm(np.power(al, c))
        if n < 0:
            lo, hi = _poison_where((al <= 0) & (ah >= 0), lo, hi)
        return _keep_nan(lo, hi, al, ah)
    with np.errstate(all="ignore"):
        pl, ph = np.power(np.maximum(al, 0.0), c), np.power(np.maximum(ah, 0.0), c)
    if c > 0:
        lo, hi = np.maximum(down_libm(pl), 0.0), up_libm(ph)
        bad = al < 0
    else:
        lo, hi = np.maximum(down_libm(ph), 0.0), up_libm(pl)
        bad = al <= 0
    return _keep_nan(*_poison_where(bad, lo, hi), al, ah)


def pow_(al, ah, bl, bh):
    """x ** y for a non-constant exponent: needs x > 0 (or x >= 0 with y > 0); corners otherwise poison."""
    with np.errstate(all="ignore"):
        xl, xh = np.maximum(al, 0.0), np.maximum(ah, 0.0)
        c = [np.power(x, y) for x in (xl, xh) for y in (bl, bh)]
    lo = np.maximum(np.minimum(np.minimum(down_libm(c[0]), down_libm(c[1])),
                               np.minimum(down_libm(c[2]), down_libm(c[3]))), 0.0)
    hi = np.maximum(np.maximum(up_libm(c[0]), up_libm(c[1])), np.maximum(up_libm(c[2]), up_libm(c[3])))
    ok = (al > 0) | ((al >= 0) & (bl > 0))
    return _keep_nan(*_poison_where(~ok, lo, hi), al, bl, ah, bh)


# ---------------------------------------------------------------- logic (CasADi returns 0.0 / 1.0)


def _bool(true, false, *operands):
    """[0, 1] enclosure of a predicate that is surely true where ``true`` and surely false where ``false``."""
    lo = np.where(true, 1.0, 0.0)
    hi = np.where(false, 0.0, 1.0)
    return _keep_nan(lo, hi, *operands)


def _nonzero(al, ah):
    return (al > 0) | (ah < 0)


def _zero(al, ah):
    return (al == 0) & (ah == 0)


def lt(al, ah, bl, bh):
    return _bool(ah < bl, al >= bh, al, bl)


def le(al, ah, bl, bh):
    return _bool(ah <= bl, al > bh, al, bl)


def eq(al, ah, bl, bh):
    return _bool((al == ah) & (bl == bh) & (al == bl), (ah < bl) | (al > bh), al, bl)


def ne(al, ah, bl, bh):
    return _bool((ah < bl) | (al > bh), (al == ah) & (bl == bh) & (al == bl), al, bl)


def not_(al, ah):
    return _bool(_zero(al, ah), _nonzero(al, ah), al)


def and_(al, ah, bl, bh):
    return _bool(_nonzero(al, ah) & _nonzero(bl, bh), _zero(al, ah) | _zero(bl, bh), al, bl)


def or_(al, ah, bl, bh):
    return _bool(_nonzero(al, ah) | _nonzero(bl, bh), _zero(al, ah) & _zero(bl, bh), al, bl)


def if_else_zero(cl, ch, xl, xh):
    """c ? x : 0.  An unselected (surely zero condition) branch's poison is dropped, as in CasADi."""
    nz, z = _nonzero(cl, ch), _zero(cl, ch)
    lo = np.where(nz, xl, np.where(z, 0.0, np.minimum(xl, 0.0)))
    hi = np.where(nz, xh, np.where(z, 0.0, np.maximum(xh, 0.0)))
    return _keep_nan(lo, hi, cl)
