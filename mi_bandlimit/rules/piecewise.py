"""Piecewise polynomials, exact under every kernel through its partial moments.

With X = mu + s W and P_j(alpha, beta) = int_alpha^beta w^j k(w) dw the kernel's partial
moments (``Kernel.partial_moments``), a polynomial piece c0 + c1 x + c2 x^2 on [lo, hi)
contributes c0 P_0 + c1 (mu P_0 + s P_1) + c2 (mu^2 P_0 + 2 mu s P_1 + s^2 P_2): heaviside,
sign, abs, clamp (three pieces) and min / max with a constant operand (two pieces).

smoothstep(lo, hi; x) = S((x - lo) / (hi - lo)) with S(t) = 3 t^2 - 2 t^3 on [0, 1], 0 below
and 1 above: E = P(X >= hi) + E[S(T) 1{0 <= T < 1}], and E[S^2] the same with S^2 =
9 t^4 - 12 t^5 + 4 t^6, the middle pieces by ``Kernel.expect_polynomials`` (exact for the
compact kernels; for the Gaussian exact partial moments up to degree 6 while
s < 0.2 (hi - lo), Gauss-Legendre against the smooth density above).
"""

from __future__ import annotations

import drjit as dr

from ..kernels import Kernel
from .base import std, unary, unary_mv, var_from_square


def piece(k: Kernel, mu, s, lo, hi, c0=0.0, c1=0.0, c2=0.0):
    """E[(c0 + c1 X + c2 X^2) 1{lo <= X < hi}] for X = mu + s W; lo/hi None mean -inf/+inf."""
    inv = 1.0 / dr.maximum(s, 1e-30)
    alpha = None if lo is None else (lo - mu) * inv
    beta = None if hi is None else (hi - mu) * inv
    p, m1, m2 = k.partial_moments(alpha, beta)
    out = 0.0
    if not (isinstance(c0, float) and c0 == 0.0):
        out = out + c0 * p
    if not (isinstance(c1, float) and c1 == 0.0):
        out = out + c1 * (mu * p + s * m1)
    if not (isinstance(c2, float) and c2 == 0.0):
        out = out + c2 * (mu * mu * p + 2.0 * mu * s * m1 + s * s * m2)
    return out


def _heaviside(k, mu, var, params):
    """H: E = P(X > 0); H^2 = H."""
    m = piece(k, mu, std(var), 0.0, None, c0=1.0)
    return m, m


def _sign(k, mu, var, params):
    """sign: E = P(X > 0) - P(X < 0); sign^2 = 1."""
    p = piece(k, mu, std(var), 0.0, None, c0=1.0)
    return 2.0 * p - 1.0, 1.0


def _abs(k, mu, var, params):
    """|x|: E over the two linear pieces; |x|^2 = x^2 -> mu^2 + s^2."""
    s = std(var)
    m = piece(k, mu, s, 0.0, None, c1=1.0) - piece(k, mu, s, None, 0.0, c1=1.0)
    return m, mu * mu + var


def _clamp(k, mu, var, params):
    """clamp(x, lo, hi): three pieces lo | x | hi, each exact through partial moments."""
    lo, hi = params
    s = std(var)
    m = (piece(k, mu, s, None, lo, c0=lo) + piece(k, mu, s, lo, hi, c1=1.0)
         + piece(k, mu, s, hi, None, c0=hi))
    sq = (piece(k, mu, s, None, lo, c0=lo * lo) + piece(k, mu, s, lo, hi, c2=1.0)
          + piece(k, mu, s, hi, None, c0=hi * hi))
    m = dr.clip(m, lo, hi)
    return m, dr.minimum(dr.maximum(sq - m * m, 0.0), (0.5 * (hi - lo)) ** 2)


def minmax_with_constant(which: str, k: Kernel, x, c):
    """(mean, var) of max(X, c) or min(X, c) for a constant c: two exact pieces."""
    s = std(x.var)
    if which == "max":
        m = piece(k, x.mean, s, None, c, c0=c) + piece(k, x.mean, s, c, None, c1=1.0)
        sq = piece(k, x.mean, s, None, c, c0=c * c) + piece(k, x.mean, s, c, None, c2=1.0)
    else:
        m = piece(k, x.mean, s, None, c, c1=1.0) + piece(k, x.mean, s, c, None, c0=c)
        sq = piece(k, x.mean, s, None, c, c2=1.0) + piece(k, x.mean, s, c, None, c0=c * c)
    return var_from_square(m, sq)


SMOOTHSTEP = (0.0, 0.0, 3.0, -2.0)                         # 3 t^2 - 2 t^3
SMOOTHSTEP_SQUARE = (0.0, 0.0, 0.0, 0.0, 9.0, -12.0, 4.0)   # its square


def _smoothstep(k: Kernel, mu, var, params):
    """smoothstep(lo, hi; x): P(X >= hi) plus the cubic (its square: the sextic) on [lo, hi)."""
    lo, hi = params
    s = std(var)
    inv = 1.0 / dr.maximum(s, 1e-30)
    upper = k.partial_moments((hi - mu) * inv, None, 0)[0]
    middle, middle_sq = k.expect_polynomials((SMOOTHSTEP, SMOOTHSTEP_SQUARE), mu, s, lo, hi)
    mean, square = upper + middle, upper + middle_sq
    mean = dr.clip(mean, 0.0, 1.0)
    return mean, dr.clip(square - mean * mean, 0.0, 0.25)


HEAVISIDE, SIGN, ABS = unary(_heaviside), unary(_sign), unary(_abs)
CLAMP, SMOOTHSTEP_RULE = unary_mv(_clamp), unary_mv(_smoothstep)
