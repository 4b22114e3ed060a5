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

import drjit as dr
import numpy as np

from .boxspline import BoxSpline, BSpline
from .kernel_base import (INV_SQRT2PI, SQRT2, SQRT3, SQRT6, TWO_PI, Kernel, Periodic,
                          _double_factorial)

# ---- Gaussian ---------------------------------------------------------------------------------------
def normal_pdf_cdf(w):
    """(phi(w), Phi(w)) of the standard normal from one exp.

    Phi uses Abramowitz & Stegun 7.1.26, erfc(x) = t P(t) exp(-x^2), t = 1/(1 + 0.3275911 x),
    |error| < 1.5e-7, sharing exp(-w^2/2) with phi: about a third of the cost of dr.erf + exp.
    Under AD, d Phi / dw is attached as phi itself (Phi = detach(Phi) + phi (w - detach(w))):
    the approximation's own derivative is off by up to ~1e-5 and is 0 at w = 0 (through |w|),
    where a mean sitting exactly on a step must get phi(0) / sigma.
    """
    w = dr.clip(w, -40.0, 40.0)
    e = dr.exp(-0.5 * w * w)
    t = 1.0 / (1.0 + (0.3275911 / SQRT2) * dr.abs(w))
    poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027
                                                                        + t * 1.061405429))))
    half_tail = 0.5 * poly * e          # Phi(-|w|)
    phi = INV_SQRT2PI * e
    Phi = dr.select(w >= 0.0, 1.0 - half_tail, half_tail)
    if dr.grad_enabled(w):
        Phi = dr.detach(Phi) + dr.detach(phi) * (w - dr.detach(w))
    return phi, Phi


FOURIER_TERMS = 8   # exp(-2 pi^2 k^2 s^2) < 3e-9 for k > 8 at s >= 1/8
_GL10_X, _GL10_W = np.polynomial.legendre.leggauss(10)


class GaussianKernel(Kernel):
    """W ~ N(0, 1): Hermite moments, erf closed forms, attenuated Fourier series."""

    exact_form = "gaussian"
    half_width = math.inf
    support = (-16.0, 16.0)
    kinks = ()
    QUAD_SWITCH = 0.2       # s / (hi - lo) above which expect_polynomials uses Gauss-Legendre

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

    def expect_polynomials(self, polys, mu, s, lo, hi) -> list:
        """Partial moments while s < 0.2 (hi - lo) (above, the Taylor coefficients cancel); there
        the density is smooth on [lo, hi]: 10-point Gauss-Legendre of q(t) phi((x - mu)/s) / s
        (error < 4e-8 from s = 0.2 (hi - lo) on)."""
        taylor = self._taylor_polynomials(polys, mu, s, lo, hi)
        L = hi - lo
        sl = dr.maximum(s, self.QUAD_SWITCH * L)
        dens = []
        for t in _GL10_X:
            z = (lo + L * (0.5 + 0.5 * float(t)) - mu) / sl
            dens.append(dr.exp(-0.5 * z * z))
        small = s < self.QUAD_SWITCH * L
        out = []
        for coeffs, tay in zip(polys, taylor):
            quad = 0.0
            for t, w, d in zip(_GL10_X, _GL10_W, dens):
                q = float(np.polynomial.polynomial.polyval(0.5 + 0.5 * float(t), coeffs))
                quad = quad + (0.5 * float(w) * q) * d
            out.append(dr.select(small, tay, quad * (L * INV_SQRT2PI) / sl))
        return out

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
    """The kernel object for a name (or the kernel itself); a ValueError naming the known ones."""
    if isinstance(kernel, Kernel):
        return kernel
    try:
        return KERNELS[kernel]
    except KeyError:
        raise ValueError(f"unknown kernel {kernel!r}; allowed: {', '.join(KERNELS)}") from None


__all__ = ["Kernel", "Periodic", "GaussianKernel", "BoxSpline", "BSpline", "GAUSSIAN", "BOX", "TENT",
           "KERNELS", "register_kernel", "get_kernel", "normal_pdf_cdf", "FOURIER_TERMS",
           "SQRT3", "SQRT6"]
