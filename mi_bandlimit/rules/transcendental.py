"""sin, cos, exp, sinh, cosh through the kernel's transforms; tanh and atan (sigmoids).

- sin, cos: E[sin(mu + sW)] = sin(mu) phi(s), phi the kernel's characteristic function;
  sin^2 = 1/2 - cos(2x)/2.
- exp, sinh, cosh: E[e^(mu + sW)] = e^mu M(s), M the kernel's moment generating function.
- atan, tanh, where quadrature fails once sigma exceeds the transition width:
  f ~ sum a_i erf(k_i x), f^2 ~ L^2 (1 - sum b_i exp(-c_i x^2)), each term smoothed exactly
  by the kernel (``Kernel.expect_erf`` / ``expect_bump``), plus the kernel quadrature of the
  small remainder (:func:`sigmoid_mean_square`).
- tanh under an antiderivative kernel of order 1 or 2 (box, tent), exactly: int tanh = log cosh
  (the box's mean), int log cosh = sign(x) (x^2/2 - |x| ln 2 + Li2(-e^(-2|x|))/2 + pi^2/24) (the
  tent's), int sech^2 = tanh and int int sech^2 = log cosh (E[tanh^2] = 1 - E[sech^2]); the
  erf-mixture rule where the differences cancel (half-width below :data:`TANH_EXACT_WIDTH`).
  atan's mean the same way (int atan = x atan x - ln(1 + x^2)/2, and its antiderivative);
  atan^2 has no elementary antiderivative and keeps the erf-mixture rule.
"""

from __future__ import annotations

import math

import drjit as dr

from .. import primitives as P
from ..kernels import Kernel
from .base import std, unary


def _sin(k, mu, var, params):
    """sin: sin(mu) phi(s); sin^2 = 1/2 - cos(2 mu) phi(2 s) / 2, cos 2mu = 1 - 2 sin^2 mu."""
    c, c2 = k.charfn_1_2(std(var))
    sn = dr.sin(mu)
    return sn * c, 0.5 - 0.5 * (1.0 - 2.0 * sn * sn) * c2


def _cos(k, mu, var, params):
    """cos: cos(mu) phi(s); cos^2 = 1/2 + cos(2 mu) phi(2 s) / 2, cos 2mu = 2 cos^2 mu - 1."""
    c, c2 = k.charfn_1_2(std(var))
    cs = dr.cos(mu)
    return cs * c, 0.5 + 0.5 * (2.0 * cs * cs - 1.0) * c2


def _exp(k, mu, var, params):
    """exp: e^mu M(s); exp^2: e^(2 mu) M(2 s) (the mean's exponent saturates at 80 like the
    plain op, the square's at 160: it overflows to inf and the variance saturates)."""
    s = std(var)
    m = dr.exp(dr.minimum(mu + dr.log(k.mgf(s)), P.EXP_MAX))
    sq = dr.exp(dr.minimum(2.0 * mu + dr.log(k.mgf(2.0 * s)), 2.0 * P.EXP_MAX))
    return m, sq


def _sinh(k, mu, var, params):
    """sinh: M(s) sinh(mu); sinh^2 = (M(2s) cosh(2 mu) - 1) / 2."""
    s = std(var)
    x = dr.clip(mu, -P.EXP_MAX / 2, P.EXP_MAX / 2)
    return k.mgf(s) * dr.sinh(x), 0.5 * (k.mgf(2.0 * s) * dr.cosh(2.0 * x) - 1.0)


def _cosh(k, mu, var, params):
    """cosh: M(s) cosh(mu); cosh^2 = (M(2s) cosh(2 mu) + 1) / 2."""
    s = std(var)
    x = dr.clip(mu, -P.EXP_MAX / 2, P.EXP_MAX / 2)
    return k.mgf(s) * dr.cosh(x), 0.5 * (k.mgf(2.0 * s) * dr.cosh(2.0 * x) + 1.0)


SIN, COS, EXP, SINH, COSH = (unary(f) for f in (_sin, _cos, _exp, _sinh, _cosh))


# ---- sigmoids: an erf mixture smoothed in closed form plus a quadrature of the remainder ---------
def sigmoid_mean_square(op: str, limit: float, odd: tuple, even: tuple):
    """Rule for a sigmoid f (f -> +-limit): f ~ sum a_i erf(k_i x) and
    f^2 ~ limit^2 (1 - sum b_i exp(-c_i x^2)), both smoothed exactly by the kernel; the kernel
    quadrature only sees the small, smooth remainders. Plain quadrature of a sigmoid fails once
    sigma exceeds its transition width (errors 0.1-0.25 at sigma ~ 3-30); the coefficients are
    least-squares fits of the remainders on [0, 1e4]."""
    prim = P.get(op)
    a, kk = odd
    b, cc = even
    L2 = limit * limit

    def base(x):
        return sum(ai * dr.erf(ki * x) for ai, ki in zip(a, kk))

    def base2(x):
        return L2 * (1.0 - sum(bi * dr.exp(-ci * x * x) for bi, ci in zip(b, cc)))

    def mean_square(k: Kernel, mu, var, params):
        s = std(var)
        mean = sum(ai * k.expect_erf(mu, s, ki) for ai, ki in zip(a, kk))
        square = L2 * (1.0 - sum(bi * k.expect_bump(mu, s, ci) for bi, ci in zip(b, cc)))
        # remainders f - base, f^2 - base2 by the kernel's quadrature (one pass over the nodes)
        for w, wt in zip(k.quad_nodes, k.quad_weights):
            x = mu + s * w
            fx = prim.plain(x)
            mean = mean + wt * (fx - base(x))
            square = square + wt * (fx * fx - base2(x))
        return mean, square
    mean_square.__doc__ = f"{op}: erf-mixture sigmoid rule (see sigmoid_mean_square())"
    return mean_square


# tanh: 2 + 2 terms (max error vs convolution 6e-4 / 1.4e-3 over sigma up to 1e3, all kernels);
# atan: 3 + 3 terms (4e-3 / 2e-2; its 1/x tails are the hard part)
TANH_FIT = ((0.4498482929177611, 0.54991926943841), (0.6222349098639369, 1.0948729565910693))
TANH2_FIT = ((0.5879229919148861, 0.40999685193258306), (1.331504909661512, 0.44309967730808286))
ATAN_FIT = ((0.6073049646921573, 0.6287443073601053, 0.29605666962540167),
            (1.000935642185334, 0.3634458529593302, 0.09273618454518215))
ATAN2_FIT = ((0.3823767849084115, 0.3736431790078508, 0.2354866309472398),
             (0.7395218186078277, 0.10065147081688278, 0.006491083994049928))
TANH_MEAN_SQUARE = sigmoid_mean_square("tanh", 1.0, TANH_FIT, TANH2_FIT)
ATAN_MEAN_SQUARE = sigmoid_mean_square("atan", math.pi / 2, ATAN_FIT, ATAN2_FIT)

TANH_EXACT_WIDTH = 0.3     # kernel half-width (x units) from which the antiderivative forms run
LOG2 = math.log(2.0)


def _log_cosh(x):
    """log cosh x = |x| + log(1 + e^(-2|x|)) - log 2 (no overflow)."""
    a = dr.abs(x)
    return a + dr.log(1.0 + dr.exp(-2.0 * a)) - LOG2


def _li2_neg(u):
    """Li2(-u) for 0 <= u <= 1: Landen's Li2(-u) = -Li2(z) - ln(1+u)^2 / 2, z = u / (1 + u), and
    Li2(z) = sum_n B_n w^(n+1) / (n+1)! with w = -ln(1 - z) = ln(1 + u) <= ln 2 (error < 1e-10)."""
    w = dr.log(1.0 + u)
    w2 = w * w
    li = w * (1.0 + w * (-0.25 + w * (1.0 / 36.0 + w2 * (-1.0 / 3600.0 + w2 * (
        1.0 / 211680.0 - w2 / 10886400.0)))))
    return -li - 0.5 * w2


def _tanh_second_antiderivative(x, sigma):
    """F2(x) - sigma x^2 / 2 for F2(x) = int_0^x log cosh = sign(x) G(|x|),
    G(a) = a^2/2 - a ln 2 + Li2(-e^(-2a)) / 2 + pi^2 / 24. Subtracting the quadratic of the side
    sigma = sign(mu) (whose smoothing is the constant sigma) keeps the values O(|x|), so the
    second differences keep their digits."""
    a = dr.abs(x)
    sg = dr.select(x < 0.0, -1.0, 1.0)
    rest = -a * LOG2 + 0.5 * _li2_neg(dr.exp(-2.0 * a)) + math.pi ** 2 / 24.0
    return 0.5 * x * x * (sg - sigma) + sg * rest


def _tanh_mean_exact(k: Kernel, mu, s):
    """E tanh X from its n-th antiderivative: log cosh (n = 1); n = 2 as above."""
    if k.order == 1:
        return k.convolve_antiderivative(lambda n, x: _log_cosh(x), mu, s)
    side = dr.select(mu < 0.0, -1.0, 1.0)
    return side + k.convolve_antiderivative(lambda n, x: _tanh_second_antiderivative(x, side), mu, s)


# orders with closed-form antiderivatives: tanh (mean), sech^2 = 1 - tanh^2 (n -> F(x))
_TANH_ORDERS = (1, 2)
_SECH2_ANTIDERIVATIVES = {1: dr.tanh, 2: _log_cosh}


def _tanh_antiderivative(k: Kernel, mu, var, params):
    """tanh under an antiderivative kernel of order 1 or 2: E tanh from log cosh (order 1) or
    its antiderivative (dilogarithm, order 2), E tanh^2 = 1 - E sech^2 from tanh / log cosh,
    where the half-width is at least TANH_EXACT_WIDTH (x units); the erf-mixture rule elsewhere
    (and for higher orders)."""
    s = std(var)
    fit_m, fit_sq = TANH_MEAN_SQUARE(k, mu, var, params)
    wide = k.half_width * s >= TANH_EXACT_WIDTH
    mean, square = fit_m, fit_sq
    if k.order in _TANH_ORDERS:
        mean = dr.select(wide, _tanh_mean_exact(k, mu, s), fit_m)
    G = _SECH2_ANTIDERIVATIVES.get(k.order)
    if G is not None:
        exact_sq = 1.0 - k.convolve_antiderivative(lambda n, x: G(x), mu, s)
        square = dr.select(wide, exact_sq, fit_sq)
    return mean, square


def _atan_antiderivative(n: int, x, side):
    """n-th antiderivative of atan, less the quadratic side (pi/4) x^2 for n = 2 (side = sign mu;
    its smoothing is the constant side pi/2): F1 = x atan x - ln(1 + x^2)/2,
    F2 = (x^2 - 1) atan(x)/2 + x/2 - x ln(1 + x^2)/2, with atan x - sign(x) pi/2 = -atan(1/x)
    so that nothing of size x^2 cancels."""
    l1 = dr.log(1.0 + x * x)
    at = dr.atan(x)
    if n == 1:
        return x * at - 0.5 * l1
    sg = dr.select(x < 0.0, -1.0, 1.0)
    off = -dr.atan(1.0 / x) + (sg - side) * (0.5 * math.pi)      # atan x - side pi/2
    return 0.5 * x * x * off - 0.5 * at + 0.5 * x - 0.5 * x * l1


def _atan_antiderivative_rule(k: Kernel, mu, var, params):
    """atan under an antiderivative kernel of order 1 or 2: the mean exact from the
    antiderivatives where the half-width is at least TANH_EXACT_WIDTH; E atan^2 (whose
    antiderivative is not elementary) and narrower kernels by the erf-mixture rule."""
    fit_m, fit_sq = ATAN_MEAN_SQUARE(k, mu, var, params)
    if k.order not in (1, 2):
        return fit_m, fit_sq
    s = std(var)
    side = dr.select(mu < 0.0, -1.0, 1.0)
    exact = k.convolve_antiderivative(lambda n, x: _atan_antiderivative(n, x, side), mu, s)
    if k.order == 2:
        exact = exact + side * (0.5 * math.pi)
    return dr.select(k.half_width * s >= TANH_EXACT_WIDTH, exact, fit_m), fit_sq


TANH = {"gaussian": unary(TANH_MEAN_SQUARE), "antiderivative": unary(_tanh_antiderivative)}
ATAN = {"gaussian": unary(ATAN_MEAN_SQUARE), "antiderivative": unary(_atan_antiderivative_rule)}
