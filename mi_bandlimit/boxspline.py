"""Compact kernels: convolutions of centred boxes (box, tent, any box spline); see
:mod:`mi_bandlimit.kernels`."""

from __future__ import annotations

import math
from typing import Callable, Sequence

import drjit as dr
import numpy as np

from .kernel_base import SQRT_PI, Kernel, Periodic, _erf_antiderivative, _quad_of, _sinc, _sinhc

class BoxSpline(Kernel):
    """W = U_1 + ... + U_n, U_i ~ U[-a_i, a_i] independent (box: n = 1; tent: a_1 = a_2).

    The density is a piecewise polynomial of degree n - 1 between the knots t_i = sum +-a_i;
    k^(n) = prod_i (delta(w + a_i) - delta(w - a_i)) / (2 a_i) = sum_i c_i delta(w - t_i),
    E[cos tW] = prod sinc(a_i t), E[e^(tW)] = prod sinhc(a_i t). ``nodes_per_piece``
    Gauss-Legendre nodes per polynomial piece make the quadrature, exact through degree
    2 nodes_per_piece - n.
    """

    exact_form = "antiderivative"

    def __init__(self, name: str, widths: Sequence[float], nodes_per_piece: int = 8) -> None:
        widths = tuple(float(a) for a in widths)
        var = sum(a * a for a in widths) / 3.0
        if not widths or min(widths) <= 0 or abs(var - 1.0) > 1e-9:
            raise ValueError(f"BoxSpline({name!r}): half-widths must be > 0 with sum a_i^2 / 3 = 1 "
                             f"(unit variance), got {widths} (variance {var:.6g})")
        self.name = name
        self.widths = widths
        self.order = len(widths)
        self.half_width = sum(widths)
        self.reach = self.half_width
        knots: dict[float, list] = {0.0: [0.0, 1.0]}     # rounded position -> [position, c]
        for a in widths:
            nxt: dict[float, list] = {}
            for t, c in knots.values():
                for tt, cc in ((t - a, c / (2 * a)), (t + a, -c / (2 * a))):
                    nxt.setdefault(round(tt, 12), [tt, 0.0])[1] += cc
            knots = {key: v for key, v in nxt.items() if abs(v[1]) > 1e-14}
        self.knots = tuple(sorted((t, c) for t, c in knots.values()))
        edges = [t for t, _ in self.knots]
        self.support = (edges[0], edges[-1])
        self.kinks = tuple(edges[1:-1])
        # monomial coefficients of the density on each piece [edges[l], edges[l+1])
        d = self.order - 1
        pieces = []
        for left, right in zip(edges[:-1], edges[1:]):
            poly = np.zeros(d + 1)
            for t, c in self.knots:
                if t <= left:
                    # c (w - t)^d / d!
                    for m in range(d + 1):
                        poly[m] += c * math.comb(d, m) * (-t) ** (d - m) / math.factorial(d)
            pieces.append((left, right, tuple(float(v) for v in poly)))
        self.pieces = tuple(pieces)
        gx, gw = np.polynomial.legendre.leggauss(nodes_per_piece)
        nodes, weights = [], []
        for left, right, _ in self.pieces:
            x = 0.5 * (left + right) + 0.5 * (right - left) * gx
            nodes += list(x)
            weights += list(0.5 * (right - left) * gw * self.pdf_numpy(x))
        weights = np.asarray(weights)
        self.quad_nodes = tuple(float(v) for v in nodes)
        self.quad_weights = tuple(float(v) for v in weights / weights.sum())

    # ---- moments and transforms ----
    def moment(self, j: int) -> float:
        total = 0.0
        for left, right, poly in self.pieces:
            for m, c in enumerate(poly):
                total += c * (right ** (j + m + 1) - left ** (j + m + 1)) / (j + m + 1)
        return 0.0 if (j % 2 and abs(total) < 1e-12) else total

    def charfn(self, t):
        out = 1.0
        for a in self.widths:
            out = out * _sinc(a * t)
        return out

    def mgf(self, t):
        out = 1.0
        for a in self.widths:
            out = out * _sinhc(a * t)
        return out

    def cdf_moments(self, w, order: int = 2) -> tuple:
        """G_j(w) = sum over pieces of int_left^clip(w) t^(j+m) c_m dt."""
        g = [0.0] * (order + 1)
        for left, right, poly in self.pieces:
            x = dr.clip(w, left, right)
            xp = [1.0, x]
            for _ in range(order + len(poly)):
                xp.append(xp[-1] * x)
            for j in range(order + 1):
                for m, c in enumerate(poly):
                    if c != 0.0:
                        e = j + m + 1
                        g[j] = g[j] + (c / e) * (xp[e] - left ** e)
        return tuple(g)

    def pdf_numpy(self, w):
        w = np.asarray(w, dtype=np.float64)
        out = np.zeros_like(w)
        for left, right, poly in self.pieces:
            inside = (w >= left) & (w < right) if right < self.support[1] else (w >= left) & (w <= right)
            out = np.where(inside, np.polyval(poly[::-1], w), out)
        return out

    # ---- exact forms ----
    def convolve_antiderivative(self, F: Callable, x0, s):
        """E[f(x0 + s W)] = (-1)^n s^-n sum_i c_i F(n, x0 + s t_i), F(n, x) the n-th
        antiderivative of f (Heckbert's repeated integration; supplement eqs. 20-21)."""
        n = self.order
        sign = (-1.0) ** n
        total = None
        for t, c in self.knots:
            term = (sign * c) * F(n, x0 + s * t)
            total = term if total is None else total + term
        return total / dr.power(dr.maximum(s, 1e-30), n)

    def _w_nodes(self, alpha, beta, degree: int):
        """(w, weight) pairs with sum weight g(w) = int_[alpha, beta) g(w) k(w) dw exactly for a
        polynomial g of ``degree``: Gauss-Legendre on each density piece clipped to [alpha, beta)."""
        n = (degree + self.order) // 2 + 1
        gx, gw = np.polynomial.legendre.leggauss(n)
        out = []
        for left, right, poly in self.pieces:
            a = dr.clip(alpha, left, right)
            b = dr.clip(beta, left, right)
            half, mid = 0.5 * (b - a), 0.5 * (a + b)
            for x, wt in zip(gx, gw):
                w = mid + half * float(x)
                dens = 0.0
                for c in reversed(poly):
                    dens = dens * w + c
                out.append((w, (float(wt) * half) * dens))
        return out

    def expect_polynomials(self, polys, mu, s, lo, hi) -> list:
        """Exact: Gauss-Legendre in W on each density piece inside [(lo - mu)/s, (hi - mu)/s)."""
        L = hi - lo
        inv = 1.0 / dr.maximum(s, 1e-30)
        m, sp = (mu - lo) / L, s / L
        out = [0.0] * len(polys)
        top = max(len(q) for q in polys) - 1
        for w, wt in self._w_nodes((lo - mu) * inv, (hi - mu) * inv, top):
            t = m + sp * w
            for i, coeffs in enumerate(polys):
                q = 0.0
                for c in reversed(coeffs):
                    q = q * t + c
                out[i] = out[i] + wt * q
        return out

    def raw_moments(self, mu, s, order: int) -> list:
        """E[X^j] by Gauss-Legendre on the density pieces (exact, every weight positive)."""
        nodes = self._w_nodes(self.support[0], self.support[1], order)
        out = [1.0]
        for j in range(1, order + 1):
            out.append(sum(wt * dr.power(mu + s * w, j) for w, wt in nodes))
        return out

    def expect_erf(self, mu, s, c: float):
        """Antiderivatives of erf at the knots where c h >= 0.3 and erf is not saturated over
        the support (h = half-width s); the kernel quadrature where the differences cancel."""
        cs = dr.maximum(c * s, 1e-30)
        z = c * mu
        closed = self.convolve_antiderivative(lambda n, x: _erf_antiderivative(n, x), z, cs)
        quad = _quad_of(self, lambda x: dr.erf(c * x), mu, s)
        ch = c * self.half_width * s
        return dr.select((ch >= 0.3) & (dr.abs(z) < ch + 6.0), closed, quad)

    def expect_bump(self, mu, s, c: float):
        """Antiderivatives of exp(-c x^2): (sqrt(pi)/2) c^(-n/2) E_(n-1)(sqrt(c) x), E_0 = erf,
        where sqrt(c) h >= 0.3; the kernel quadrature below."""
        r = math.sqrt(c)

        def F(n, x):
            e = dr.erf(x) if n == 1 else _erf_antiderivative(n - 1, x)
            return (SQRT_PI / 2.0) * e
        closed = self.convolve_antiderivative(F, r * mu, dr.maximum(r * s, 1e-30))
        quad = _quad_of(self, lambda x: dr.exp(-c * x * x), mu, s)
        return dr.select(r * self.half_width * s >= 0.3, closed, quad)

    def expect_periodic(self, r, s, h: Periodic):
        return self.convolve_antiderivative(h.antiderivative, r, s)


class BSpline(BoxSpline):
    """n equal boxes: a B-spline on the n + 1 equally spaced knots, whose raw moments are
    complete homogeneous polynomials: E[X^j] = n! j! / (j + n)! h_j(x_0, ..., x_n),
    x_i = mu + s t_i (the divided difference of x^(j+n); h_j(x_0..x_k) = h_j(x_0..x_(k-1))
    + x_k h_(j-1)(x_0..x_k)). Unlike the binomial expansion (coefficients up to 1e39 for
    j = 100) nothing overflows before the moment itself does."""

    def __init__(self, name: str, order: int, nodes_per_piece: int = 8) -> None:
        super().__init__(name, (math.sqrt(3.0 / order),) * order, nodes_per_piece)

    def raw_moments(self, mu, s, order: int) -> list:
        xs = [mu + s * t for t, _ in self.knots]
        h = [1.0]
        p = 1.0
        for _ in range(order):
            p = p * xs[0]
            h.append(p)
        for x in xs[1:]:
            for j in range(1, order + 1):
                h[j] = h[j] + x * h[j - 1]
        n = self.order
        return [h[j] * (math.factorial(n) * math.factorial(j) / math.factorial(j + n))
                for j in range(order + 1)]
