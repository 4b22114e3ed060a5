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

by windowed Gauss-Legendre in log space around the integrand's peak, or the Gaussian's moment
series where the window lies inside (0, 1): :mod:`mi_bandlimit.rules.rectified`, which also
smooths ``pow(max(x, 0), p)`` as one region. Measured against scipy quadrature for p in
{25, 50, 100}, s in [1e-4, 0.5], mu in [-0.5, 1.5]: relative error below 1e-5 in float64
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
from ..rules.rectified import (NEGLIGIBLE, SERIES_Z, WINDOW, gaussian_power,  # noqa: F401  (the tests read them here)
                              power_moment, series_moments)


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
    """E[clamp(X, 0, 1)^p] for X ~ N(mu, var) (:func:`mi_bandlimit.rules.rectified.power_moment`)."""
    return power_moment(mu, var, p, clamp=True)


def _gaussian(kernel, args, cov, params):
    """clamp(X, 0, 1)^p under the Gaussian: :func:`mi_bandlimit.rules.rectified.gaussian_power`
    (the constant 0 or 1, the moment series or the windowed quadrature, per SIMD packet)."""
    x = args[0]
    return gaussian_power(x.mean, x.var, _check_p(params[0]), clamp=True)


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
