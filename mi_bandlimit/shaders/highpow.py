"""``cospow(x, p) = clamp(x, 0, 1)^p``: a cosine to a large power, with a rule that stays accurate.

The specular terms ``max(R.V, 0)^25`` and ``^50`` are the hard case of
Yang & Barnes 2018 (sec. 6). Expanded as Hermite polynomials the moments of degree 50 (and 100
for the variance) cancel catastrophically in float32; and smoothing ``max``
then ``pow`` one after the other models the rectified value as a Gaussian,
whose tail beyond 1 makes E[X^50] explode (a footprint over a rippled normal
gives values of 1e9 instead of at most 1). R and V are unit vectors, so
R.V <= 1 and ``clamp(R.V, 0, 1)^p`` *is* the specular term for every input a
shader can produce; as one op it keeps the bound under smoothing.

Rule (Gaussian): the exact expectation

    E[clamp(X, 0, 1)^p] = int_0^1 x^p phi_s(x - mu) dx + P(X > 1),     X ~ N(mu, s^2)

with the integral by 16-point Gauss-Legendre on a window around the peak of
the integrand (an adaptive quadrature in the spirit of Liu & Pierce 1994):
with h(x) = p log x - (x - mu)^2 / (2 s^2), the peak is
x* = (mu + sqrt(mu^2 + 4 p s^2)) / 2, clipped to c = min(x*, 1); the window
[c - 6 tau, c + 6 tau_r] (clipped to [0, 1]) uses the curvature widths
tau = (p / c^2 + 1 / s^2)^(-1/2), tau_r = (p + 1 / s^2)^(-1/2) and, at the
boundary c = 1, the slope h'(1) (window at most 36 / h'(1)). h is log-concave,
so the integrand outside the window is below e^-18 of its peak. Everything is
evaluated relative to h(c) in log space: no term overflows or cancels. The
variance is E[f^2] - E[f]^2 with f^2 = clamp(x, 0, 1)^(2p) by the same rule.
Measured against scipy quadrature for p in {25, 50, 100},
s in [1e-4, 0.5], mu in [-0.5, 1.5]: relative error below 1e-5 in float64
(tests/test_highpow.py checks the float32 Dr.Jit version).

Antiderivative kernels (box, tent, any box spline of half-width h = half_width s): for
p h >= 1 exact by repeated integration (Heckbert 1986) of the clamped power's n-th
antiderivative at the kernel's knots; for narrower kernels, where those differences lose
their digits in float32, by 8-point Gauss-Legendre on the kernel's polynomial pieces split
at the kink x = 1, with the variance summed as w (f - mean)^2 over the same nodes.

Registered with :func:`mi_bandlimit.register_op` (one rule per kernel form, ``by_form``;
``none``, ``dorn`` and ``mc`` come with every op).
"""

from __future__ import annotations

import math
from typing import Any

import drjit as dr
import numpy as np

from .. import ops as o
from .. import primitives as P
from ..rules import register_op
from ..rules.base import by_form

_X, _W = np.polynomial.legendre.leggauss(16)
NODES = tuple(float(x) for x in _X)
WEIGHTS = tuple(float(w) for w in _W)
WINDOW = 6.0
INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _check_p(p: float) -> float:
    p = float(p)
    if not (math.isfinite(p) and p >= 1.0):
        raise ValueError(f"cospow: the exponent must be a constant >= 1, got {p}")
    return p


def _plain(x, p):
    p = _check_p(p)
    if isinstance(x, (int, float)):
        return min(max(float(x), 0.0), 1.0) ** p
    xc = dr.clip(x, 0.0, 1.0)
    return dr.power(xc, int(p)) if p.is_integer() else dr.power(xc, p)


def _deriv(means, vars_, params):
    p = _check_p(params[0])
    x = means[0]
    inside = (x > 0.0) & (x < 1.0) if dr.is_array_v(x) else 0.0 < x < 1.0
    d = p * _plain(x, p - 1.0) if p > 1.0 else 1.0
    return (dr.select(inside, d, 0.0) if dr.is_array_v(x) else (d if inside else 0.0),)


def clamped_moment(mu, var, p: float):
    """E[clamp(X, 0, 1)^p] for X ~ N(mu, var) (see the module docstring)."""
    s = dr.maximum(dr.sqrt(dr.maximum(var, 0.0)), 1e-12)
    s2 = s * s
    root = dr.sqrt(mu * mu + 4.0 * p * s2)
    xs = dr.select(mu >= 0.0, 0.5 * (mu + root), 2.0 * p * s2 / dr.maximum(root - mu, 1e-30))
    c = dr.clip(xs, 1e-30, 1.0)
    tau = dr.rsqrt(p / (c * c) + 1.0 / s2)
    tau_r = dr.rsqrt(p + 1.0 / s2)
    slope = p / c - (c - mu) / s2                    # h'(c) >= 0 (0 at an interior peak)
    left = dr.minimum(WINDOW * tau, WINDOW * WINDOW / dr.maximum(slope, 1e-30))
    a = dr.maximum(c - left, 0.0)
    b = dr.minimum(c + WINDOW * tau_r, 1.0)
    half = 0.5 * (b - a)
    mid_c = 0.5 * (a + b) - c
    total = 0.0
    for x_k, w_k in zip(NODES, WEIGHTS):
        y = mid_c + half * x_k                      # x - c
        x = c + y
        # h(x) - h(c) = p log(x / c) - y (y + 2 (c - mu)) / (2 s^2)
        dh = p * dr.log(dr.maximum(x, 1e-30) / c) - y * (y + 2.0 * (c - mu)) / (2.0 * s2)
        total = total + w_k * dr.exp(dr.minimum(dh, 0.0))
    hc = p * dr.log(c) - (c - mu) * (c - mu) / (2.0 * s2)
    integral = dr.exp(dr.minimum(hc + dr.log(dr.maximum(half * total * INV_SQRT2PI / s, 1e-38)), 0.0))
    integral = dr.select(half * total > 0.0, integral, 0.0)
    tail = 0.5 - 0.5 * dr.erf((1.0 - mu) / (s * math.sqrt(2.0)))
    return dr.clip(integral + tail, 0.0, 1.0)


SERIES_TERMS = 6      # r^0 .. r^6 of the moment series
NEGLIGIBLE = 1e-8     # the constant 0 where the window's top t has t^p <= NEGLIGIBLE
SERIES_Z = 0.5        # the series where 2 p s <= SERIES_Z mu (and mu + WINDOW s < 1)


def _series_coefs(q: float) -> list[float]:
    """c_j = binom(q, 2j) (2j - 1)!! = q (q - 1) ... (q - 2j + 1) / (2^j j!), j = 0..SERIES_TERMS."""
    out, c = [1.0], 1.0
    for j in range(1, SERIES_TERMS + 1):
        c = c * (q - 2 * j + 2) * (q - 2 * j + 1) / (2.0 * j)
        out.append(c)
    return out


def _horner(coefs: list[float], r):
    out = coefs[-1]
    for c in reversed(coefs[:-1]):
        out = out * r + c
    return out


def series_moments(mu, var, p: float):
    """(E X^p, Var X^p) for X ~ N(mu, s^2) with the window mu +- WINDOW s inside (0, 1), where
    clamp(x, 0, 1)^p = x^p: E X^q = mu^q sum_j c_j(q) r^j, r = s^2 / mu^2 (the Gaussian's
    moments E Z^2j = (2j - 1)!!). The variance mu^2p sum_j (c_j(2p) - sum_(a+b=j) c_a c_b) r^j
    has its cancellation done in float64 on the coefficients (its r^1 coefficient is p^2: the
    delta method). For 2 p s <= SERIES_Z mu every omitted term is below
    (SERIES_Z / 2)^(2J+2) / (2^(J+1) (J+1)!) ~ 1e-8 of the leading one (J = SERIES_TERMS)."""
    cp, c2p = _series_coefs(p), _series_coefs(2.0 * p)
    d = [c2p[j] - sum(cp[a] * cp[j - a] for a in range(j + 1)) for j in range(SERIES_TERMS + 1)]
    m = dr.maximum(mu, 1e-30)
    r = var / (m * m)
    mp = dr.power(m, int(p)) if float(p).is_integer() else dr.power(m, p)
    return mp * _horner(cp, r), dr.maximum(mp * mp * _horner(d, r), 0.0)


def _gaussian(kernel, args, cov, params):
    """clamp(X, 0, 1)^p under the Gaussian. Per SIMD packet (:func:`mi_bandlimit.periodic.branch.choose`):
    where the window mu +- WINDOW s lies above 1, the constant 1; where its top t = mu + WINDOW s
    has t^p <= NEGLIGIBLE (t <= 0 included), the constant 0 (the mean is below t^p + P(Z > WINDOW)
    ~ 1.1e-8, which also bounds E f^2: the dim side of a highlight, where 2 p s > SERIES_Z mu
    would otherwise send tiny sigmas to the quadrature); variance 0 for both;
    where it lies inside (0, 1) and 2 p s <= SERIES_Z mu, :func:`series_moments`; elsewhere
    windowed Gauss-Legendre for p and 2p."""
    from ..periodic.branch import choose

    p = _check_p(params[0])
    x = args[0]
    s = dr.sqrt(dr.maximum(x.var, 0.0))
    below = x.mean + WINDOW * s <= NEGLIGIBLE ** (1.0 / p)
    above = x.mean - WINDOW * s >= 1.0
    inside = (x.mean + WINDOW * s < 1.0) & (2.0 * p * s <= SERIES_Z * x.mean)

    def easy():
        mean, var = series_moments(x.mean, x.var, p)
        flat = below | above
        return dr.select(below, 0.0, dr.select(above, 1.0, mean)), dr.select(flat, 0.0, var)

    def quadrature():
        mean = clamped_moment(x.mean, x.var, p)
        square = clamped_moment(x.mean, x.var, 2.0 * p)
        return mean, dr.maximum(square - mean * mean, 0.0)
    return choose(below | above | inside, easy, quadrature, like=(x.mean, x.var))


def _antiderivative(n: int, x, p: float):
    """F_n(x), the n-th antiderivative (from -inf) of f = clamp(t, 0, 1)^p:
    F_n = clamp(x, 0, 1)^(p+n) / prod_(i<=n) (p+i) + sum_(m=1..n) (x-1)_+^m / (m! prod_(i<=n-m) (p+i))."""
    xc = dr.clip(x, 0.0, 1.0)
    over = dr.maximum(x - 1.0, 0.0)
    rising = [1.0]
    for i in range(1, n + 1):
        rising.append(rising[-1] * (p + i))
    out = dr.power(xc, p + n) / rising[n]
    over_m = 1.0
    for m in range(1, n + 1):
        over_m = over_m * over
        out = out + over_m / (math.factorial(m) * rising[n - m])
    return out


def _compact_moment(kernel, mu, var, p: float):
    """E[clamp(X, 0, 1)^p] under an antiderivative kernel of order n: the divided differences of
    F_n at its knots (Heckbert's repeated integration; box: (F_1(mu + a) - F_1(mu - a)) / 2a).
    For large p the antiderivatives carry 1/(p+1)...(p+n), so the differences keep their digits
    in float32 down to s ~ 1e-3 (below that the engine's plain value takes over)."""
    s = dr.sqrt(dr.maximum(var, 0.0))
    return kernel.convolve_antiderivative(lambda n, x: _antiderivative(n, x, p), mu,
                                          dr.maximum(s, 1e-12))


NARROW = 1.0     # p * half-width below which the compact kernels use panel quadrature
_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)


def _compact_panels(kernel, mu, var, p: float):
    """(E f, Var f) for a narrow compact kernel by 8-point Gauss-Legendre on each polynomial
    piece of its density (``kernel.pieces``), each split at the kink x = 1; the variance is
    sum w (f - mean)^2 over the same nodes, so nothing cancels. Exact to float32 where p h < 1
    (x^p ~ exp(p y / x) on a piece)."""
    s = dr.maximum(dr.sqrt(dr.maximum(var, 0.0)), 1e-12)
    nodes = []
    for left, right, poly in kernel.pieces:
        a, b = mu + s * left, mu + s * right
        c = dr.clip(1.0, a, b)
        for x0, x1 in ((a, c), (c, b)):
            half, mid = 0.5 * (x1 - x0), 0.5 * (x0 + x1)
            for t, w in zip(_GL8_X, _GL8_W):
                x = mid + half * float(t)
                u = (x - mu) / s
                dens = 0.0
                for coef in reversed(poly):
                    dens = dens * u + coef
                nodes.append((float(w) * half * dens / s, _plain(x, p)))
    mean = 0.0
    for w, f in nodes:
        mean = mean + w * f
    var = 0.0
    for w, f in nodes:
        var = var + w * (f - mean) * (f - mean)
    return mean, var


def _compact(kernel, args, cov, params):
    """clamp(X, 0, 1)^p under an antiderivative kernel: exact antiderivatives for wide kernels
    (p h >= 1), panel quadrature for narrow ones, where E[f^2] - E[f]^2 would cancel in float32."""
    p = _check_p(params[0])
    x = args[0]
    mean = dr.clip(_compact_moment(kernel, x.mean, x.var, p), 0.0, 1.0)
    square = dr.clip(_compact_moment(kernel, x.mean, x.var, 2.0 * p), 0.0, 1.0)
    var = dr.maximum(square - mean * mean, 0.0)
    mean_n, var_n = _compact_panels(kernel, x.mean, x.var, p)
    h = kernel.half_width * dr.sqrt(dr.maximum(x.var, 0.0))
    narrow = p * h < NARROW
    mean, var = dr.select(narrow, mean_n, mean), dr.select(narrow, var_n, var)
    # a support entirely above 1 or below 0 sees a constant: exact 1 or 0, no rounding noise
    above, below = x.mean - h >= 1.0, x.mean + h <= 0.0
    mean = dr.select(above, 1.0, dr.select(below, 0.0, mean))
    return mean, dr.select(above | below, 0.0, var)


COSPOW = P.Primitive("cospow", 1, _plain, _deriv, params=("exponent",), bounds=(0.0, 1.0),
                     doc="clamp(x, 0, 1)^p for a constant p >= 1 (specular highlights)")
register_op(COSPOW, rules=by_form(gaussian=_gaussian, antiderivative=_compact))


def cospow(x, p: float) -> Any:
    """clamp(x, 0, 1)^p for a constant p >= 1, smoothed accurately for large p (module doc)."""
    return o.apply("cospow", (x,), (_check_p(p),))
