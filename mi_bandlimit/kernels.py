"""Smoothing kernels of unit standard deviation: each one object owning all its maths.

A node's input X is modelled as ``mu + s W`` with W drawn from the kernel. A rule never asks a
kernel's name: it calls the kernel's methods (moments, characteristic function, partial
moments, raw moments of X, the exact expectations of erf / Gaussian bumps / periodic
functions, quadrature nodes), and each kernel answers with its own exact form:

================ ================================== ================== ==========================
kernel           density of W                       E[W^4]             E[cos(t W)] (char. fn)
================ ================================== ================== ==========================
gaussian         N(0, 1)                            3                  exp(-t^2/2)
box              U[-sqrt3, sqrt3]                   9/5                sinc(sqrt3 t)
tent             triangle on +-sqrt6                12/5               sinc(sqrt6 t / 2)^2
================ ================================== ================== ==========================

Two kinds of kernel (``exact_form``):

* ``"gaussian"`` (:class:`GaussianKernel`): closed forms of Gaussian integrals (erf, the
  attenuated Fourier series of a periodic function, the moment recurrence).
* ``"antiderivative"`` (:class:`BoxSpline`): a convolution of n centred boxes of half-widths
  a_1..a_n (box: n = 1, tent: two equal boxes). Its density is a piecewise polynomial of
  degree n - 1 whose n-th derivative is a sum of deltas, k^(n) = sum_i c_i delta(w - t_i)
  (the *knots*), so for any f with n-th antiderivative F_n (Heckbert 1986; supplement
  eqs. 20-21 are n = 1, 2)::

      E[f(mu + s W)] = (-1)^n s^-n sum_i c_i F_n(mu + s t_i)

  The box of half-width sqrt3 and the tent of half-width sqrt6 have unit variance
  (supplement section 12); in general sum a_i^2 / 3 = 1.

Adding a kernel is one entry here (``register_kernel(BoxSpline("name", widths))`` or a new
subclass) plus its tests; every rule of :mod:`mi_bandlimit.rules` then applies to it. The
float64 ``pdf_numpy``, ``support`` and ``kinks`` serve the numerical-convolution oracle
(:mod:`mi_bandlimit.oracle`).
"""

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

    def expect_polynomial(self, coeffs: Sequence[float], mu, s, lo: float, hi: float):
        """E[q(T) 1{lo <= X < hi}] with T = (X - lo) / (hi - lo) and q(t) = sum_j coeffs[j] t^j."""
        raise NotImplementedError

    def _taylor_polynomial(self, coeffs, mu, s, lo, hi):
        """The same from the partial moments of W: q(m + s' W) = sum_j q^(j)(m) s'^j W^j / j!,
        m = (mu - lo) / L, s' = s / L (stable while s' is small)."""
        L = hi - lo
        m = (mu - lo) / L
        sp = s / L
        inv = 1.0 / dr.maximum(s, 1e-30)     # the bounds in W as every piece rule computes them
        deg = len(coeffs) - 1
        pm = self.partial_moments((lo - mu) * inv, (hi - mu) * inv, deg)
        out, sp_j = 0.0, 1.0
        for j in range(deg + 1):
            # q^(j)(m) / j! = sum_k coeffs[k] C(k, j) m^(k-j), by Horner in m
            cj = 0.0
            for k in range(deg, j - 1, -1):
                cj = cj * m + coeffs[k] * math.comb(k, j)
            out = out + cj * sp_j * pm[j]
            sp_j = sp_j * sp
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


# ---- Gaussian ---------------------------------------------------------------------------------------
def normal_pdf_cdf(w):
    """(phi(w), Phi(w)) of the standard normal from one exp.

    Phi uses Abramowitz & Stegun 7.1.26, erfc(x) = t P(t) exp(-x^2), t = 1/(1 + 0.3275911 x),
    |error| < 1.5e-7, sharing exp(-w^2/2) with phi: about a third of the cost of dr.erf + exp.
    """
    w = dr.clip(w, -40.0, 40.0)
    e = dr.exp(-0.5 * w * w)
    t = 1.0 / (1.0 + (0.3275911 / SQRT2) * dr.abs(w))
    poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027
                                                                        + t * 1.061405429))))
    half_tail = 0.5 * poly * e          # Phi(-|w|)
    return INV_SQRT2PI * e, dr.select(w >= 0.0, 1.0 - half_tail, half_tail)


FOURIER_TERMS = 8   # exp(-2 pi^2 k^2 s^2) < 3e-9 for k > 8 at s >= 1/8
_GL12_X, _GL12_W = np.polynomial.legendre.leggauss(12)


class GaussianKernel(Kernel):
    """W ~ N(0, 1): Hermite moments, erf closed forms, attenuated Fourier series."""

    exact_form = "gaussian"
    half_width = math.inf
    support = (-16.0, 16.0)
    kinks = ()
    QUAD_SWITCH = 0.2       # s / (hi - lo) above which expect_polynomial uses Gauss-Legendre

    def __init__(self, name: str = "gaussian", nodes: int = 8) -> None:
        x, w = np.polynomial.hermite_e.hermegauss(nodes)
        self.name = name
        self.reach = float(np.max(x))
        self.quad_nodes = tuple(float(v) for v in x)
        self.quad_weights = tuple(float(v) for v in w / w.sum())

    def moment(self, j: int) -> float:
        return 0.0 if j % 2 else _double_factorial(j - 1)

    def charfn(self, t):
        return dr.exp(-0.5 * dr.minimum(t * t, 200.0))

    def charfn_1_2(self, s):
        """phi(2 s) = phi(s)^4: one exp."""
        c = self.charfn(s)
        c2 = c * c
        return c, c2 * c2

    def mgf(self, t):
        return dr.exp(dr.minimum(0.5 * t * t, 80.0))

    def cdf_moments(self, w, order: int = 2) -> tuple:
        """G_0 = Phi, G_1 = -phi, G_j = -w^(j-1) phi + (j - 1) G_(j-2)."""
        w = dr.clip(w, -40.0, 40.0)
        phi, Phi = normal_pdf_cdf(w)
        g = [Phi, -phi]
        wp = 1.0
        for j in range(2, order + 1):
            wp = wp * w
            g.append(-wp * phi + (j - 1) * g[j - 2])
        return tuple(g[:order + 1])

    def expect_polynomial(self, coeffs, mu, s, lo, hi):
        """Partial moments while s < 0.2 (hi - lo) (above, the Taylor coefficients cancel); there
        the density is smooth on [lo, hi]: 12-point Gauss-Legendre of q(t) phi((x - mu)/s) / s
        (error < 1e-9 from s = 0.2 (hi - lo) on)."""
        taylor = self._taylor_polynomial(coeffs, mu, s, lo, hi)
        L = hi - lo
        sl = dr.maximum(s, self.QUAD_SWITCH * L)
        quad = 0.0
        for t, w in zip(_GL12_X, _GL12_W):
            tt = 0.5 + 0.5 * float(t)
            q = 0.0
            for c in reversed(coeffs):
                q = q * tt + c
            z = (lo + L * tt - mu) / sl
            quad = quad + (0.5 * float(w) * q) * dr.exp(-0.5 * z * z)
        quad = quad * (L * INV_SQRT2PI) / sl
        return dr.select(s < self.QUAD_SWITCH * L, taylor, quad)

    def raw_moments(self, mu, s, order: int) -> list:
        """m_i = mu m_(i-1) + (i - 1) s^2 m_(i-2)."""
        var = s * s
        m = [1.0, mu]
        for i in range(2, order + 1):
            m.append(mu * m[i - 1] + (i - 1) * var * m[i - 2])
        return m[:order + 1]

    def expect_erf(self, mu, s, c: float):
        """erf(c mu / sqrt(1 + 2 c^2 s^2))."""
        return dr.erf(c * mu * dr.rsqrt(1.0 + 2.0 * c * c * s * s))

    def expect_bump(self, mu, s, c: float):
        """exp(-c mu^2 / (1 + 2 c s^2)) / sqrt(1 + 2 c s^2)."""
        d = 1.0 + 2.0 * c * s * s
        return dr.exp(-c * mu * mu / d) * dr.rsqrt(d)

    def expect_periodic(self, r, s, h: Periodic):
        """mean + sum_k q^(k^2) (a_k cos 2 pi k r + b_k sin 2 pi k r), q = exp(-2 pi^2 s^2): the
        harmonics by angle addition from one sincos, q^((k+1)^2) = q^(k^2) q^(2k+1)."""
        s1, c1 = dr.sincos(TWO_PI * r)
        q = dr.exp(-2.0 * math.pi ** 2 * dr.minimum(s * s, 10.0))
        q2 = q * q
        att, step = q, q2 * q
        sn, cs = s1, c1
        out = h.mean
        for kk, (a, b) in enumerate(h.fourier, start=1):
            out = out + att * (a * cs + b * sn)
            if kk < len(h.fourier):
                sn, cs = sn * c1 + cs * s1, cs * c1 - sn * s1
                att, step = att * step, step * q2
        return out

    def pdf_numpy(self, w):
        return np.exp(-0.5 * w * w) / math.sqrt(2.0 * math.pi)


# ---- compact kernels: convolutions of centred boxes ----------------------------------------------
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
        total = 0.0
        for t, c in self.knots:
            total = total + c * F(n, x0 + s * t)
        return total * ((-1.0) ** n) / dr.power(dr.maximum(s, 1e-30), n)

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

    def expect_polynomial(self, coeffs, mu, s, lo, hi):
        """Exact: Gauss-Legendre in W on each density piece inside [(lo - mu)/s, (hi - mu)/s)."""
        L = hi - lo
        inv = 1.0 / dr.maximum(s, 1e-30)
        m, sp = (mu - lo) / L, s / L
        out = 0.0
        for w, wt in self._w_nodes((lo - mu) * inv, (hi - mu) * inv, len(coeffs) - 1):
            t = m + sp * w
            q = 0.0
            for c in reversed(coeffs):
                q = q * t + c
            out = out + wt * q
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


GAUSSIAN = GaussianKernel()
BOX = BSpline("box", 1, nodes_per_piece=8)
TENT = BSpline("tent", 2, nodes_per_piece=5)

KERNELS: dict[str, Kernel] = {k.name: k for k in (GAUSSIAN, BOX, TENT)}


def register_kernel(kernel: Kernel) -> Kernel:
    """Add a kernel: every rule of :mod:`mi_bandlimit.rules` applies to it under its name
    (``rules.kernel_rule(op, kernel.name)``). Unregister with ``KERNELS.pop(name)``."""
    if not isinstance(kernel, Kernel):
        raise TypeError(f"register_kernel: expected a Kernel, got {type(kernel).__name__}")
    if kernel.name in KERNELS and KERNELS[kernel.name] is not kernel:
        raise ValueError(f"kernel {kernel.name!r} is already registered "
                         f"(known: {', '.join(KERNELS)})")
    KERNELS[kernel.name] = kernel
    return kernel


def get_kernel(kernel: str | Kernel) -> Kernel:
    """The kernel object for a name (or the kernel itself)."""
    if isinstance(kernel, Kernel):
        return kernel
    try:
        return KERNELS[kernel]
    except KeyError:
        raise KeyError(f"unknown kernel {kernel!r}; known: {', '.join(KERNELS)}") from None
