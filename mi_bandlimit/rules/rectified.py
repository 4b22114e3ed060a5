"""Gaussian moments of a rectified power, max(X, 0)^p or clamp(X, 0, 1)^p, that stay accurate
for large p (the specular highlight, Yang & Barnes 2018, sec. 6).

Expanded as Hermite polynomials the moments of degree 50 (and 100 for the variance) cancel
catastrophically in float32, and smoothing ``max`` (or ``clamp``) and then ``pow`` one after the
other models the rectified value as a Gaussian, whose tail makes E[X^p] explode. The exact
expectation, X ~ N(mu, s^2),

    E[max(X, 0)^p] = int_0^inf x^p phi_s(x - mu) dx,
    E[clamp(X, 0, 1)^p] = int_0^1 x^p phi_s(x - mu) dx + P(X > 1),

is computed by :func:`power_moment`: 16-point Gauss-Legendre on a window around the peak of the
integrand (adaptive quadrature in the spirit of Liu & Pierce 1994). With
h(x) = p log x - (x - mu)^2 / (2 s^2) the peak is x* = (mu + sqrt(mu^2 + 4 p s^2)) / 2 (clipped
to c = min(x*, 1) for the clamp); h is concave with h'' = -p / x^2 - 1 / s^2, so a window of
WINDOW curvature widths tau = (-h'')^(-1/2) on either side holds all but e^-18 of the mass:
left of c the width at c, right of it the width at the window's far end (two fixed-point steps;
for the clamp, at 1, and the slope h'(1) bounds a peak pushed against 1). Everything is relative
to h(c) in log space: no term overflows or cancels. Where the window mu +- WINDOW s lies inside
(0, 1) (clamp) or (0, inf) (max) with 2 p s <= SERIES_Z mu, :func:`series_moments` gives mean and
variance from the moments of the Gaussian, its cancellation done in float64 on the coefficients.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

_X, _W = np.polynomial.legendre.leggauss(16)
NODES = tuple(float(x) for x in _X)
WEIGHTS = tuple(float(w) for w in _W)
WINDOW = 6.0
INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)
SERIES_TERMS = 6      # r^0 .. r^6 of the moment series
NEGLIGIBLE = 1e-8     # the constant 0 where the window's top t has t^p <= NEGLIGIBLE
SERIES_Z = 0.5        # the series where 2 p s <= SERIES_Z mu (and the window inside the domain)


def power_moment(mu, var, p: float, clamp: bool = True):
    """E[clamp(X, 0, 1)^p] (``clamp``) or E[max(X, 0)^p] for X ~ N(mu, var), p >= 1 (module doc)."""
    s = dr.maximum(dr.sqrt(dr.maximum(var, 0.0)), 1e-12)
    s2 = s * s
    root = dr.sqrt(mu * mu + 4.0 * p * s2)
    xs = dr.select(mu >= 0.0, 0.5 * (mu + root), 2.0 * p * s2 / dr.maximum(root - mu, 1e-30))
    c = dr.clip(xs, 1e-30, 1.0) if clamp else dr.maximum(xs, 1e-30)
    tau = dr.rsqrt(p / (c * c) + 1.0 / s2)
    if clamp:
        tau_r = dr.rsqrt(p + 1.0 / s2)
        slope = p / c - (c - mu) / s2                # h'(c) >= 0 (0 at an interior peak)
        left = dr.minimum(WINDOW * tau, WINDOW * WINDOW / dr.maximum(slope, 1e-30))
        b = dr.minimum(c + WINDOW * tau_r, 1.0)
    else:
        tau_r = tau
        for _ in range(2):                           # the width at the window's far end
            far = c + WINDOW * tau_r
            tau_r = dr.rsqrt(p / (far * far) + 1.0 / s2)
        left = WINDOW * tau
        b = c + WINDOW * tau_r
    a = dr.maximum(c - left, 0.0)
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
    log_integral = hc + dr.log(dr.maximum(half * total * INV_SQRT2PI / s, 1e-38))
    if not clamp:
        return dr.select(half * total > 0.0, dr.exp(log_integral), 0.0)
    integral = dr.select(half * total > 0.0, dr.exp(dr.minimum(log_integral, 0.0)), 0.0)
    tail = 0.5 - 0.5 * dr.erf((1.0 - mu) / (s * math.sqrt(2.0)))
    return dr.clip(integral + tail, 0.0, 1.0)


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
    """(E X^p, Var X^p) for X ~ N(mu, s^2) with the window mu +- WINDOW s inside the power's
    domain, where the rectified power is x^p: E X^q = mu^q sum_j c_j(q) r^j, r = s^2 / mu^2 (the
    Gaussian's moments E Z^2j = (2j - 1)!!). The variance mu^2p sum_j (c_j(2p) - sum_(a+b=j) c_a c_b) r^j
    has its cancellation done in float64 on the coefficients (its r^1 coefficient is p^2: the
    delta method). For 2 p s <= SERIES_Z mu every omitted term is below
    (SERIES_Z / 2)^(2J+2) / (2^(J+1) (J+1)!) ~ 1e-8 of the leading one (J = SERIES_TERMS)."""
    cp, c2p = _series_coefs(p), _series_coefs(2.0 * p)
    d = [c2p[j] - sum(cp[a] * cp[j - a] for a in range(j + 1)) for j in range(SERIES_TERMS + 1)]
    m = dr.maximum(mu, 1e-30)
    r = var / (m * m)
    mp = dr.power(m, int(p)) if float(p).is_integer() else dr.power(m, p)
    return mp * _horner(cp, r), dr.maximum(mp * mp * _horner(d, r), 0.0)


def gaussian_power(mean, var, p: float, clamp: bool = True):
    """(E f, Var f) of f = clamp(X, 0, 1)^p (``clamp``) or max(X, 0)^p, X ~ N(mean, var), one form
    per SIMD packet (:func:`mi_bandlimit.periodic.branch.choose`): where the window mean +- WINDOW s
    lies above 1 (clamp), the constant 1; where its top t = mean + WINDOW s has t^p <= NEGLIGIBLE
    (t <= 0 included), the constant 0 (the mean is below t^p + P(Z > WINDOW) ~ 1.1e-8, which also
    bounds E f^2); variance 0 for both; where it lies inside the domain and 2 p s <= SERIES_Z mean,
    :func:`series_moments`; elsewhere :func:`power_moment` for p and 2p."""
    from ..periodic.branch import choose

    s = dr.sqrt(dr.maximum(var, 0.0))
    below = mean + WINDOW * s <= NEGLIGIBLE ** (1.0 / p)
    if clamp:
        above = mean - WINDOW * s >= 1.0
        flat, fits = below | above, mean + WINDOW * s < 1.0
    else:                                            # max(X, 0)^p has no constant above
        flat, fits = below, mean - WINDOW * s > 0.0
    inside = fits & (2.0 * p * s <= SERIES_Z * mean)

    def easy():
        m, v = series_moments(mean, var, p)
        if clamp:
            m = dr.select(above, 1.0, m)
        return dr.select(below, 0.0, m), dr.select(flat, 0.0, v)

    def quadrature():
        m = power_moment(mean, var, p, clamp)
        square = power_moment(mean, var, 2.0 * p, clamp)
        return m, dr.maximum(square - m * m, 0.0)
    return choose(flat | inside, easy, quadrature, like=(mean, var))


__all__ = ["power_moment", "series_moments", "gaussian_power", "NODES", "WEIGHTS", "WINDOW",
           "SERIES_TERMS", "SERIES_Z", "NEGLIGIBLE"]
