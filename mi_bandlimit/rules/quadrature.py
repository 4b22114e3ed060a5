"""Kernel quadrature: the rule of ops without a closed form (tan, asin, acos, log, sqrt, ...).

E[f(X)] ~ sum_i w_i f(mu + s w_i) over the kernel's own nodes (``Kernel.quad_nodes``):
Gauss-Hermite (8 points, exact through degree 15) for the Gaussian, Gauss-Legendre on each
polynomial piece of a compact kernel (box: 8 points, exact through degree 15; tent: 5 per
piece, exact through degree 9). Two correlated operands: a 3 x 3 product of the symmetric
3-point rule matching the kernel's moments up to order 5.
"""

from __future__ import annotations

import functools
import math

import drjit as dr

from .. import primitives as P
from ..kernels import Kernel
from .base import std, unary


def quad(k: Kernel, f, mu, var):
    """E[f(X)], E[f(X)^2] by the kernel's quadrature."""
    s = std(var)
    mean = 0.0
    square = 0.0
    for w, wt in zip(k.quad_nodes, k.quad_weights):
        fx = f(mu + s * w)
        mean = mean + wt * fx
        square = square + wt * fx * fx
    return mean, square


@functools.lru_cache(maxsize=None)
def three_point(k: Kernel):
    """Symmetric 3-point rule matching the kernel's moments up to order 5: nodes 0, +-sqrt(m4)."""
    m4 = k.even_moment(2)
    x = math.sqrt(m4)
    w1 = 1.0 / (2.0 * m4)
    return ((-x, w1), (0.0, 1.0 - 2.0 * w1), (x, w1))


def quad2(k: Kernel, f, a, b, cov):
    """E[f(A, B)] and E[f^2] for correlated (A, B) by a 3x3 product rule."""
    sa, sb = std(a.var), std(b.var)
    rho = dr.clip(cov / dr.maximum(sa * sb, 1e-30), -1.0, 1.0)
    rho_c = dr.sqrt(dr.maximum(1.0 - rho * rho, 0.0))
    mean = 0.0
    square = 0.0
    for w1, p1 in three_point(k):
        for w2, p2 in three_point(k):
            fx = f(a.mean + sa * w1, b.mean + sb * (rho * w1 + rho_c * w2))
            mean = mean + p1 * p2 * fx
            square = square + p1 * p2 * fx * fx
    return mean, square


def quadrature(op: str):
    """A rule that smooths ``op``'s plain function by kernel quadrature."""
    prim = P.get(op)

    def mean_square(k, mu, var, params):
        return quad(k, lambda x: prim.plain(x, *params), mu, var)
    mean_square.__doc__ = f"{op}: kernel quadrature (no closed form)"
    return unary(mean_square)
