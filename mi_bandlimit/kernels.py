"""Smoothing kernels of unit standard deviation: Gaussian, box and tent.

A node's input X is modelled as ``mu + sigma * W`` with W drawn from the kernel.
Everything a rule needs to know about a kernel is here, so one formula in the
rule table serves all three:

================ ======================= ================================ =======================
kernel           density of W            E[W^(2k)]                        E[cos(t W)] (char. fn)
================ ======================= ================================ =======================
gaussian         N(0, 1)                 (2k-1)!!                         exp(-t^2/2)
box              U[-sqrt3, sqrt3]        3^k / (2k+1)                     sinc(sqrt3 t)
tent             triangle on +-sqrt6     6^k * 2 / ((2k+1)(2k+2))         sinc(sqrt6 t / 2)^2
================ ======================= ================================ =======================

The box of half-width sqrt3 sigma and the tent of half-width sqrt6 sigma have
standard deviation sigma (supplement section 12). The moment generating
function is the characteristic function at imaginary t (sinc -> sinhc).

``partial_moments(alpha, beta)`` returns the integrals of W^j times the density
over [alpha, beta) for j = 0, 1, 2: with them any piecewise polynomial of
degree <= 2 (step, sign, abs, fract, floor, min/max with a constant) is
smoothed exactly under every kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import drjit as dr
import numpy as np

SQRT3 = math.sqrt(3.0)
SQRT6 = math.sqrt(6.0)
SQRT2 = math.sqrt(2.0)
INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)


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


@dataclass(frozen=True)
class Kernel:
    """A unit-variance smoothing kernel (see the module docstring)."""

    name: str
    half_width: float            # support half-width in sigma units (inf: unbounded)
    reach: float                 # how far (in sigma) its quadrature / support reaches
    even_moment: Callable[[int], float]
    charfn: Callable             # E[cos(t W)] for a Dr.Jit t >= 0
    mgf: Callable                # E[exp(t W)] for a Dr.Jit t
    cdf_moments: Callable        # G_j(w) = int_{-inf}^{w} t^j k(t) dt, j = 0, 1, 2
    quad_nodes: tuple[float, ...]
    quad_weights: tuple[float, ...]

    def partial_moments(self, alpha, beta):
        """Integrals over [alpha, beta) of W^j k(W), j = 0, 1, 2 (alpha/beta may be +-inf as None)."""
        ga = self.cdf_moments(alpha) if alpha is not None else (0.0, 0.0, 0.0)
        if beta is None:
            gb = (1.0, 0.0, 1.0)
        else:
            gb = self.cdf_moments(beta)
        return tuple(b - a for a, b in zip(ga, gb))

    def __repr__(self) -> str:
        return f"Kernel({self.name})"


# ---- Gaussian ---------------------------------------------------------------------------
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


def _gauss_cdf_moments(w):
    # G0 = Phi(w), G1 = -phi(w), G2 = Phi(w) - w phi(w)
    w = dr.clip(w, -40.0, 40.0)
    phi, Phi = normal_pdf_cdf(w)
    return Phi, -phi, Phi - w * phi


_gh_x, _gh_w = np.polynomial.hermite_e.hermegauss(8)
_gh_w = _gh_w / _gh_w.sum()

GAUSSIAN = Kernel(
    name="gaussian",
    half_width=math.inf,
    reach=float(np.max(_gh_x)),
    even_moment=lambda k: _double_factorial(2 * k - 1),
    charfn=lambda t: dr.exp(-0.5 * dr.minimum(t * t, 200.0)),
    mgf=lambda t: dr.exp(dr.minimum(0.5 * t * t, 80.0)),
    cdf_moments=_gauss_cdf_moments,
    quad_nodes=tuple(float(x) for x in _gh_x),
    quad_weights=tuple(float(w) for w in _gh_w),
)


# ---- box: U[-sqrt3, sqrt3], density 1 / (2 sqrt3) ------------------------------------------
def _box_cdf_moments(w):
    w = dr.clip(w, -SQRT3, SQRT3)
    d = 1.0 / (2.0 * SQRT3)
    return ((w + SQRT3) * d,
            (w * w - 3.0) * 0.5 * d,
            (w * w * w + 3.0 * SQRT3) / 3.0 * d)


_gl_x, _gl_w = np.polynomial.legendre.leggauss(8)
BOX = Kernel(
    name="box",
    half_width=SQRT3,
    reach=SQRT3,
    even_moment=lambda k: 3.0 ** k / (2 * k + 1),
    charfn=lambda t: _sinc(SQRT3 * t),
    mgf=lambda t: _sinhc(SQRT3 * t),
    cdf_moments=_box_cdf_moments,
    quad_nodes=tuple(float(x) * SQRT3 for x in _gl_x),
    quad_weights=tuple(float(w) / 2.0 for w in _gl_w),
)


# ---- tent: density (1 - |w| / sqrt6) / sqrt6 on [-sqrt6, sqrt6] ----------------------------------
def _tent_cdf_moments(w):
    c = SQRT6
    w = dr.clip(w, -c, c)
    a = dr.abs(w)
    # one-sided integrals from 0 to |w| of t^j (1 - t/c)/c
    i0 = (a - a * a / (2 * c)) / c
    i1 = (a * a / 2 - a ** 3 / (3 * c)) / c
    i2 = (a ** 3 / 3 - a ** 4 / (4 * c)) / c
    s = dr.sign(w)
    half2 = (c * c / 3 - c * c / 4)   # int_0^c t^2 (1-t/c)/c dt = c^2/12
    return 0.5 + s * i0, -(c / 6.0) + i1, half2 + s * i2


# tent quadrature: Gauss-Legendre on [0, 1] weighted by (1 - t), mirrored
_tx, _tw = np.polynomial.legendre.leggauss(5)
_tx = (_tx + 1) / 2
_tw = _tw / 2 * (1 - _tx)
_tent_nodes = np.concatenate([-_tx[::-1], _tx]) * SQRT6
_tent_w = np.concatenate([_tw[::-1], _tw])
_tent_w = _tent_w / _tent_w.sum()

TENT = Kernel(
    name="tent",
    half_width=SQRT6,
    reach=SQRT6,
    even_moment=lambda k: 6.0 ** k * 2.0 / ((2 * k + 1) * (2 * k + 2)),
    charfn=lambda t: _sinc(SQRT6 * t / 2) ** 2,
    mgf=lambda t: _sinhc(SQRT6 * t / 2) ** 2,
    cdf_moments=_tent_cdf_moments,
    quad_nodes=tuple(float(x) for x in _tent_nodes),
    quad_weights=tuple(float(w) for w in _tent_w),
)

KERNELS: dict[str, Kernel] = {k.name: k for k in (GAUSSIAN, BOX, TENT)}
