"""The kernel interface (:class:`Kernel`) and what kernels share; see :mod:`mi_bandlimit.kernels`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import drjit as dr
import numpy as np

SQRT3 = math.sqrt(3.0)
SQRT6 = math.sqrt(6.0)
SQRT2 = math.sqrt(2.0)
SQRT_PI = math.sqrt(math.pi)
INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)
TWO_PI = 2.0 * math.pi


def _sinc(x):
    """sin(x)/x, 1 at 0 (series below |x| < 1e-3 to avoid 0/0)."""
    small = dr.abs(x) < 1e-3
    xs = dr.select(small, 1.0, x)
    return dr.select(small, 1.0 - x * x / 6.0, dr.sin(xs) / xs)


def _sinhc(x):
    """sinh(x)/x, 1 at 0, saturating for large x."""
    x = dr.minimum(dr.abs(x), 80.0)
    small = x < 1e-3
    xs = dr.select(small, 1.0, x)
    return dr.select(small, 1.0 + x * x / 6.0, dr.sinh(xs) / xs)


def _double_factorial(n: int) -> float:
    return float(np.prod(np.arange(n, 0, -2, dtype=np.float64))) if n > 0 else 1.0


# ---- repeated integrals of erf (for the antiderivative kernels) ------------------------------------
def _erf_antiderivative(n: int, z):
    """E_n(z), the n-th antiderivative of erf: E_1 = z erf z + e^(-z^2)/sqrt(pi),
    E_2 = (z^2/2 + 1/4) erf z + z e^(-z^2) / (2 sqrt(pi))."""
    g = dr.exp(-dr.minimum(z * z, 200.0)) / SQRT_PI
    if n == 1:
        return z * dr.erf(z) + g
    if n == 2:
        return (0.5 * z * z + 0.25) * dr.erf(z) + 0.5 * z * g
    raise NotImplementedError(f"erf antiderivative of order {n}: only 1 and 2 are implemented")


@dataclass(frozen=True)
class Periodic:
    """A period-1 function h in the two forms the kernels smooth exactly.

    ``fourier``: h = mean + sum_k a_k cos(2 pi k x) + b_k sin(2 pi k x), k = 1.. (Gaussian);
    ``antiderivative(n, x)``: the n-th antiderivative of h on the real line (supplement
    eqs. 18-19), for n = 1, 2 (antiderivative kernels of that order).
    """

    mean: float
    fourier: tuple[tuple[float, float], ...]
    antiderivative: Callable


class Kernel:
    """A unit-variance smoothing kernel (see the module docstring)."""

    name: str
    exact_form: str
    half_width: float            # support half-width in sigma units (inf: unbounded)
    reach: float                 # how far (in sigma) its quadrature / support reaches
    quad_nodes: tuple[float, ...]
    quad_weights: tuple[float, ...]

    # ---- scalar moments of W ----
    def moment(self, j: int) -> float:
        """E[W^j] (float64)."""
        raise NotImplementedError

    def even_moment(self, k: int) -> float:
        """E[W^(2k)]."""
        return self.moment(2 * k)

    # ---- transforms ----
    def charfn(self, t):
        """E[cos(t W)] for a Dr.Jit t >= 0."""
        raise NotImplementedError

    def charfn_1_2(self, s):
        """(phi(s), phi(2 s))."""
        return self.charfn(s), self.charfn(2.0 * s)

    def mgf(self, t):
        """E[exp(t W)]."""
        raise NotImplementedError

    # ---- partial moments ----
    def cdf_moments(self, w, order: int = 2) -> tuple:
        """G_j(w) = int_-inf^w t^j k(t) dt, j = 0..order."""
        raise NotImplementedError

    def partial_moments(self, alpha, beta, order: int = 2) -> tuple:
        """Integrals over [alpha, beta) of W^j k(W), j = 0..order (None: -inf / +inf)."""
        ga = self.cdf_moments(alpha, order) if alpha is not None else (0.0,) * (order + 1)
        gb = (self.cdf_moments(beta, order) if beta is not None
              else tuple(self.moment(j) for j in range(order + 1)))
        return tuple(b - a for a, b in zip(ga, gb))

    def expect_polynomials(self, polys: Sequence[Sequence[float]], mu, s, lo: float, hi: float) -> list:
        """[E[q(T) 1{lo <= X < hi}] for each q], T = (X - lo) / (hi - lo), q(t) = sum_j q[j] t^j
        (one pass for several polynomials: the kernel's pieces are evaluated once)."""
        raise NotImplementedError

    def _taylor_polynomials(self, polys, mu, s, lo, hi) -> list:
        """The same from the partial moments of W: q(m + s' W) = sum_j q^(j)(m) s'^j W^j / j!,
        m = (mu - lo) / L, s' = s / L (stable while s' is small)."""
        L = hi - lo
        m = (mu - lo) / L
        sp = s / L
        inv = 1.0 / dr.maximum(s, 1e-30)     # the bounds in W as every piece rule computes them
        top = max(len(q) for q in polys) - 1
        pm = self.partial_moments((lo - mu) * inv, (hi - mu) * inv, top)
        sp_pow = [1.0]
        for _ in range(top):
            sp_pow.append(sp_pow[-1] * sp)
        out = []
        for coeffs in polys:
            deg = len(coeffs) - 1
            total = 0.0
            for j in range(deg + 1):
                # q^(j)(m) / j! = sum_k coeffs[k] C(k, j) m^(k-j), by Horner in m
                cj = 0.0
                for k in range(deg, j - 1, -1):
                    cj = cj * m + coeffs[k] * math.comb(k, j)
                total = total + cj * sp_pow[j] * pm[j]
            out.append(total)
        return out

    def raw_moments(self, mu, s, order: int) -> list:
        """E[X^j], j = 0..order, X = mu + s W."""
        raise NotImplementedError

    # ---- exact expectations of special functions ----
    def expect_erf(self, mu, s, c: float):
        """E[erf(c X)]."""
        raise NotImplementedError

    def expect_bump(self, mu, s, c: float):
        """E[exp(-c X^2)]."""
        raise NotImplementedError

    def expect_periodic(self, r, s, h: Periodic):
        """E[h(Y)], Y = r + s W, for a period-1 function h (r in [0, 1))."""
        raise NotImplementedError

    # ---- float64 density for the oracles ----
    def pdf_numpy(self, w: np.ndarray) -> np.ndarray:
        """Density of W (float64)."""
        raise NotImplementedError

    support: tuple[float, float]     # (lo, hi) of W (the Gaussian cut where its tail is 1e-57)
    kinks: tuple[float, ...]         # where the density is not smooth

    def __repr__(self) -> str:
        return f"Kernel({self.name})"


def _quad_of(kernel: Kernel, f, mu, s):
    mean = 0.0
    for w, wt in zip(kernel.quad_nodes, kernel.quad_weights):
        mean = mean + wt * f(mu + s * w)
    return mean
