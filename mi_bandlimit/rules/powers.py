"""x^p: exact moments for integer p >= 0, kernel quadrature otherwise.

E[(mu + sW)^n] = sum_k C(n, 2k) E[W^2k] mu^(n-2k) s^2k (for the Gaussian the generalised
Hermite polynomial He_n^[-s^2](mu), supplement eq. 12; box x^4 is x^4 + 6 x^2 s^2 + (9/5) s^4).
Up to n = :data:`EXPAND_MAX` this expansion (and the matching one of the variance); above, the
kernel's raw moments E[X^j] (``Kernel.raw_moments``: the Gaussian moment recurrence, the
complete homogeneous polynomials of a B-spline's knots, Gauss-Legendre on a box spline's
pieces), so no coefficient overflows float32.
"""

from __future__ import annotations

import functools
import math

import drjit as dr

from .. import primitives as P
from ..kernels import Kernel
from .base import std, unary_mv, var_from_square
from .quadrature import quad

EXPAND_MAX = 8


@functools.lru_cache(maxsize=None)
def _power_mean_coeffs(k: Kernel, n: int) -> tuple[float, ...]:
    return tuple(math.comb(n, 2 * j) * k.even_moment(j) for j in range(n // 2 + 1))


@functools.lru_cache(maxsize=None)
def _power_var_coeffs(k: Kernel, n: int) -> tuple[float, ...]:
    """c_d = sum_{i+j=d} C(n,i) C(n,j) (M_d - M_i M_j), the coefficient of mu^(2n-d) s^d in Var."""
    def M(i):
        return 0.0 if i % 2 else k.even_moment(i // 2)
    out = []
    for d in range(0, 2 * n + 1):
        c = 0.0
        for i in range(max(0, d - n), min(n, d) + 1):
            j = d - i
            c += math.comb(n, i) * math.comb(n, j) * (M(d) - M(i) * M(j))
        out.append(c)
    return tuple(out)


def _poly(coeffs, mu, var, n):
    """sum_j coeffs[j] mu^(n - 2j) var^j: the even-moment expansion of E[(mu + sW)^n]."""
    out = 0.0
    for j, c in enumerate(coeffs):
        if c == 0.0:
            continue
        e = n - 2 * j
        term = c * (dr.power(mu, e) if e > 0 else 1.0)
        if j > 0:
            term = term * dr.power(var, j)
        out = out + term
    return out


def int_power(k: Kernel, mu, var, n: int):
    """(mean, var) of X^n for an integer n >= 0."""
    if n == 0:
        return 1.0, 0.0
    if n <= EXPAND_MAX:
        mean = _poly(_power_mean_coeffs(k, n), mu, var, n)
        vc = _power_var_coeffs(k, n)
        # sum over odd d vanishes (odd moments are 0); d = 2j: mu^(2n-2j) var^j
        v = 0.0
        for j in range(1, n + 1):
            c = vc[2 * j]
            if c != 0.0:
                e = 2 * n - 2 * j
                v = v + c * (dr.power(mu, e) if e > 0 else 1.0) * dr.power(var, j)
        return mean, dr.maximum(v, 0.0)
    m = k.raw_moments(mu, std(var), 2 * n)
    return var_from_square(m[n], m[2 * n])


def _pow(k: Kernel, mu, var, params):
    """x^p: exact moments for integer p >= 0 (Hermite for the Gaussian), quadrature otherwise."""
    p = params[0]
    if float(p).is_integer() and p >= 0:
        return int_power(k, mu, var, int(p))
    return var_from_square(*quad(k, lambda x: P.get("pow").plain(x, p), mu, var))


POW = unary_mv(_pow)
