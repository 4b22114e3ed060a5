"""fract, floor and the square wave fract_step: exact window sums or periodic-function forms.

Below sigma :data:`SMALL_SIGMA` = 1/8 only the unit boundaries next to mu lie within 8 sigma:
exact sums over the pieces through the kernel's partial moments. Above, each op is a
period-1 function h (:class:`~mi_bandlimit.kernels.Periodic`: its Fourier series and its
antiderivatives, supplement eqs. 17-19) smoothed by ``Kernel.expect_periodic``: the Gaussian
attenuates the series by exp(-2 pi^2 k^2 s^2), an antiderivative kernel takes the divided
differences of the antiderivatives (eqs. 20-21). The two forms are picked per SIMD packet
(:func:`mi_bandlimit.periodic.branch.choose`). floor's variance above 1/8 is the one
kernel-specific piece (:data:`FLOOR_VAR`): the Gaussian's Stein covariance, or the
antiderivatives of floor^2 in the local frame.

Series used: fract(x) = 1/2 - sum sin(2 pi k x) / (pi k);
fract(x)^2 = 1/3 + sum [cos(2 pi k x) / (pi k)^2 - sin(2 pi k x) / (pi k)];
[fract(x) > c] = (1 - c) + sum [a_k cos 2 pi k x + b_k sin 2 pi k x],
a_k = -sin(2 pi k c) / (pi k), b_k = (cos(2 pi k c) - 1) / (pi k).
"""

from __future__ import annotations

import functools
import math

import drjit as dr

from ..kernels import FOURIER_TERMS, Kernel, Periodic
from ..periodic.branch import choose
from .base import std, unary_mv, var_from_square

TWO_PI = 2.0 * math.pi
SMALL_SIGMA = 0.125


def periodic_antiderivatives(fp, fp_T, fp2, fp2_T):
    """F(n, x), n = 1, 2: the antiderivatives of a period-1 function from those of one period
    (fp, fp2 on [0, 1), fp_T = fp(1), fp2_T = fp2(1); supplement eqs. 18-19, T = 1)."""
    def F(n, x):
        q = dr.floor(x)
        if n == 1:
            return q * fp_T + fp(x - q)
        if n == 2:
            return fp_T * (q * (q - 1.0) / 2.0 + (x - q) * q) + fp2_T * q + fp2(x - q)
        raise NotImplementedError(f"periodic antiderivative of order {n}: only 1 and 2 exist")
    return F


def _series(coeff, terms: int = FOURIER_TERMS):
    return tuple(coeff(k) for k in range(1, terms + 1))


FRACT = Periodic(0.5, _series(lambda k: (0.0, -1.0 / (math.pi * k))),
                 periodic_antiderivatives(lambda x: x * x / 2.0, 0.5, lambda x: x * x * x / 6.0, 1.0 / 6.0))
FRACT_SQUARE = Periodic(1.0 / 3.0, _series(lambda k: (1.0 / (math.pi * k) ** 2, -1.0 / (math.pi * k))),
                        periodic_antiderivatives(lambda x: x * x * x / 3.0, 1.0 / 3.0,
                                                 lambda x: x * x * x * x / 12.0, 1.0 / 12.0))
COS_SUM = Periodic(0.0, _series(lambda k: (1.0, 0.0)), None)   # sum_k cos(2 pi k x) (Gaussian only)


@functools.lru_cache(maxsize=None)
def square_wave(c: float) -> Periodic:
    """[fract(x) > c]: F_p(x) = max(x - c, 0), F_p2(x) = max(x - c, 0)^2 / 2 on one period."""
    return Periodic(1.0 - c, _series(lambda k: (-math.sin(TWO_PI * k * c) / (math.pi * k),
                                                (math.cos(TWO_PI * k * c) - 1.0) / (math.pi * k))),
                    periodic_antiderivatives(lambda x: dr.maximum(x - c, 0.0), 1.0 - c,
                                             lambda x: 0.5 * dr.maximum(x - c, 0.0) ** 2,
                                             0.5 * (1.0 - c) ** 2))


def window_fract_floor(k: Kernel, mu, s):
    """Exact E[fract], E[fract^2], E[floor Y], Var[floor] for sigma < 1/8.

    In the local frame Y = r + s W (m = floor mu, r in [0, 1)) only the unit
    boundaries 0 and 1 lie within 8 sigma, so Y falls in A = (-inf, 0) (floor -1),
    B = [0, 1) (floor 0) or C = [1, inf) (floor 1). With P, M1 the kernel's partial
    moments of A and C (E[W] = 0, E[W^2] = 1):
    E[fract] = r + P_A - P_C, E[fract^2] = r^2 + s^2 + P_A + P_C - 2 r (P_C - P_A)
    - 2 s (M1_C - M1_A), E[floor Y] = P_C - P_A, E[floor^2 Y] = P_A + P_C.
    Two kernel CDF evaluations instead of one per piece.
    """
    m = dr.floor(mu)
    r = mu - m
    inv = 1.0 / dr.maximum(s, 1e-30)
    pa, m1a, _ = k.cdf_moments(-r * inv)
    g0, g1, _ = k.cdf_moments((1.0 - r) * inv)
    pc, m1c = 1.0 - g0, -g1
    e1 = r + pa - pc
    e2 = r * r + s * s + pa + pc - 2.0 * r * (pc - pa) - 2.0 * s * (m1c - m1a)
    f1 = pc - pa
    return m, e1, e2, f1, dr.maximum(pa + pc - f1 * f1, 0.0)


NEAR_SIGMAS = 6.0     # fract_step: the nearest edge alone where the others lie this many sigma away


def square_wave_nearest_edge(k: Kernel, r, inv, c: float):
    """E[fract(Y) > c], Y = r + s W (r in [0, 1], inv = 1 / s), from the edge nearest to r alone:
    the up edge at c (0 left of it, 1 right: P(Y > c) = 1 - G((c - r) / s)) or the down edge
    at 0 or 1 (1 left, 0 right: P(Y < edge) = G((edge - r) / s)). Where every other edge lies
    NEAR_SIGMAS sigma away (:func:`nearest_edge_holds`), each one left out changes the mean by
    at most the kernel's tail mass beyond NEAR_SIGMAS (Gaussian: Phi(-6) ~ 1e-9): one CDF
    instead of five."""
    d_up = c - r
    d_down = dr.select(r < 0.5, -r, 1.0 - r)
    up = dr.abs(d_up) < dr.abs(d_down)
    g = k.cdf_moments(dr.select(up, d_up, d_down) * inv, 0)[0]
    return dr.select(up, 1.0 - g, g)


def nearest_edge_holds(r, s, c: float):
    """Whether at most one edge of [fract(Y) > c] (of c - 1, 0, c, 1, 1 + c: those of the
    window sum) lies within NEAR_SIGMAS s of r (r in [0, 1])."""
    reach = NEAR_SIGMAS * s
    count = 0
    for edge in (c - 1.0, 0.0, c, 1.0, 1.0 + c):
        count = count + dr.select(dr.abs(edge - r) < reach, 1, 0)
    return count <= 1


def _fract_step(k: Kernel, mu, var, params):
    """Square wave w(x) = [fract(x) > c] (or its complement [fract(x) < c]); w^2 = w, var = m (1 - m).

    sigma < 1/8: exact window sum over its edges within 8 sigma, in the local frame
    Y = r + s W: P(c-1 <= Y < 0) + P(c <= Y < 1) + P(Y >= 1 + c), per packet from the nearest
    edge alone where that holds (:func:`square_wave_nearest_edge`). Above: the periodic form.
    """
    c, above = params
    c = min(max(float(c), 0.0), 1.0)
    s = std(var)
    sw = dr.minimum(s, SMALL_SIGMA)
    r = mu - dr.floor(mu)
    inv = 1.0 / dr.maximum(sw, 1e-30)

    def G(x):
        return k.cdf_moments((x - r) * inv, 0)[0]

    def every_edge():
        return (G(0.0) - G(c - 1.0)) + (G(1.0) - G(c)) + (1.0 - G(1.0 + c))

    def window():
        if not 0.0 < c < 1.0:
            return every_edge()
        return choose(nearest_edge_holds(r, s, c), lambda: square_wave_nearest_edge(k, r, inv, c), every_edge, like=(r, inv))
    m = choose(s < SMALL_SIGMA, window,
               lambda: k.expect_periodic(r, dr.maximum(s, SMALL_SIGMA), square_wave(c)), like=(r, s))
    m = dr.clip(m, 0.0, 1.0)
    if not above:
        m = 1.0 - m
    return m, m * (1.0 - m)


def _fract(k: Kernel, mu, var, params):
    """fract: exact window sum below sigma 1/8, the periodic forms of fract and fract^2 above."""
    s = std(var)
    sl = dr.maximum(s, SMALL_SIGMA)
    r = mu - dr.floor(mu)
    m1, m2 = choose(s < SMALL_SIGMA, lambda: window_fract_floor(k, mu, dr.minimum(s, SMALL_SIGMA))[1:3],
                    lambda: (k.expect_periodic(r, sl, FRACT), k.expect_periodic(r, sl, FRACT_SQUARE)),
                    like=(mu, s))
    return var_from_square(dr.clip(m1, 0.0, 1.0), m2)


def floor_square_antiderivative(n: int, y):
    """G(y) = int_0^y floor(u)^2 du (n = 1) and G2(y) = int_0^y G (n = 2), any real y
    (q = floor y, t = y - q).

    G = S(q) + q^2 t with S(q) = sum_{i<q} i^2 = (q-1) q (2q-1)/6 (valid for negative q as a
    signed sum); G2 = sum_{i<q} (S(i) + i^2/2) + S(q) t + q^2 t^2/2, where
    sum_{i<q} S(i) = (2 A3 - 3 A2 + A1)/6 with A1 = q(q-1)/2, A2 = S(q), A3 = A1^2.
    """
    q = dr.floor(y)
    t = y - q
    a1 = q * (q - 1.0) * 0.5
    a2 = (q - 1.0) * q * (2.0 * q - 1.0) / 6.0
    if n == 1:
        return a2 + q * q * t
    if n == 2:
        return (2.0 * a1 * a1 - 3.0 * a2 + a1) / 6.0 + 0.5 * a2 + a2 * t + 0.5 * q * q * t * t
    raise NotImplementedError(f"antiderivative of floor^2 of order {n}: only 1 and 2 exist")


def _floor_var_gaussian(k: Kernel, r, s):
    """Var = s^2 + Var[fract] - 2 Cov(X, fract X), Cov = -2 s^2 sum cos(2 pi k r) q^(k^2)
    (Stein's lemma on the Fourier series); returns (E fract, Var floor)."""
    l1, l2 = k.expect_periodic(r, s, FRACT), k.expect_periodic(r, s, FRACT_SQUARE)
    cov = -2.0 * s * s * k.expect_periodic(r, s, COS_SUM)
    return l1, dr.maximum(s * s + (l2 - l1 * l1) - 2.0 * cov, 0.0)


def _floor_var_antiderivative(k: Kernel, r, s):
    """E[floor(Y)^2] from the antiderivatives of floor^2 (eqs. 20-21), E[floor Y] = r - E[fract Y];
    returns (E fract, Var floor)."""
    l1 = k.expect_periodic(r, s, FRACT)
    e_floor = r - l1
    sq = k.convolve_antiderivative(floor_square_antiderivative, r, s)
    return l1, dr.maximum(sq - e_floor * e_floor, 0.0)


FLOOR_VAR = {"gaussian": _floor_var_gaussian, "antiderivative": _floor_var_antiderivative}


def _floor_rule(large_var):
    def _floor(k: Kernel, mu, var, params):
        """floor = x - fract: the window's exact moments below sigma 1/8; above, in the local
        frame Y = X - m (m = floor mu, floor X = m + floor Y, Var floor X = Var floor Y), the
        kernel form's variance (:data:`FLOOR_VAR`)."""
        s = std(var)
        sl = dr.maximum(s, SMALL_SIGMA)

        def window():
            m, _, _, f1, fvar = window_fract_floor(k, mu, dr.minimum(s, SMALL_SIGMA))
            return m + f1, fvar

        def wide():
            l1, big_var = large_var(k, mu - dr.floor(mu), sl)
            return mu - l1, big_var
        return choose(s < SMALL_SIGMA, window, wide, like=(mu, s))
    return unary_mv(_floor)


FLOOR = {form: _floor_rule(f) for form, f in FLOOR_VAR.items()}
FRACT_RULE, FRACT_STEP = unary_mv(_fract), unary_mv(_fract_step)
