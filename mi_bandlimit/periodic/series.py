"""Smoothed moments of a periodic function h (period 1) of X = mu + sigma W, W a unit kernel.

E[h(X)] and E[h(X)^2] (var = E[h^2] - E[h]^2, clamped at 0), exact up to float32 rounding for
every sigma >= 0, from the host-side fit of :mod:`.fit`:

* Gaussian, sigma >= :data:`S0_GAUSS`: the Fourier series
  E h(X) = sum_k c_k exp(2 pi i k mu) exp(-2 pi^2 k^2 sigma^2), truncated where the tail is below
  1e-7 (at most about 12 terms at the switch); the same from h^2's coefficients.
* Gaussian, sigma < S0: in the local frame r = mu - round(mu) the phase wraps at most once
  within 6 sigma, so E h = sum over the pieces of the fit and the wraps k = -1, 0 of
  int poly(x - k) N(x; r, sigma^2) dx, each an exact truncated-Gaussian moment sum
  (I_n = m I_{n-1} + (n-1) s^2 I_{n-2} - s [t^{n-1} phi]); not the composed per-op rules. Where
  that recursion loses float32 accuracy (narrow pieces of high degree; checked when the fit is
  built), Gauss-Legendre on the piece within r +- 6.5 sigma, split at r, instead.
* Box / tent, window within two wraps (half-width <= 1/2): Gauss-Legendre with d + 1 nodes per
  piece and kernel half, exact for the piecewise polynomial (and its square).
* Box / tent, wider windows: the periodic-function formulas of the supplement (eqs. 17-21,
  Heckbert's repeated integration): box E h = [n C0 + Q(fract U) - Q(fract L)] / 2a,
  tent E h = [R(r + b) - 2 R(r) + R(r - b)] / b^2 with R(n + y) = C0 (n x - n(n-1)/2) - n C1 +
  Q2(y) the second antiderivative.

The Fourier route is used for the Gaussian only: the box and tent characteristic functions decay
as 1/(k sigma), so a jump's series would need thousands of terms for 1e-4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..ir import Program
from ..kernels import INV_SQRT2PI, SQRT3, SQRT6, Kernel, normal_pdf_cdf
from . import fit
from .regions import Region

S0_GAUSS = 0.08            # Gaussian: local moments below, Fourier series above
WINDOW = 6.5               # Gaussian local quadrature: the window r +- 6.5 sigma
GL_BASE = 10               # ... with 10 + degree Gauss-Legendre nodes per piece and half window
RECURSION_TOL = 2e-6       # moment recursion kept where float32 stays this close (x max h^2)
HALF_WIDTH_MAX = 0.5       # box / tent: local quadrature while the window is within two wraps
TWO_PI = 2.0 * math.pi
KERNEL_NAMES = ("gaussian", "box", "tent")     # the kernels these formulas are written for


@dataclass
class PeriodicFit:
    """Everything the smoothed region needs, computed once on the host."""

    pieces: list
    pieces_sq: list
    coef: np.ndarray          # Fourier c_k of h, truncated
    coef_sq: np.ndarray       # of h^2
    Q: tuple                  # (pieces of Q, pieces of Q2, C0, C1) for h
    Q_sq: tuple               # the same for h^2
    quadrature: frozenset = frozenset()   # pieces whose Gaussian moments use quadrature


def build(program: Program, region: Region) -> PeriodicFit:
    """Fit region ``region`` of ``program`` (raises fit.FitError if it has too many pieces)."""
    h, _ = fit.evaluator(program, region)
    edges = [0.0, *fit.breakpoints(program, region), 1.0]
    ps = fit.pieces(h, edges, lambda a, b: fit.breakpoints(program, region, a, b))
    sq = fit.square(ps)
    gauss = lambda t: np.exp(-0.5 * t * t)         # noqa: E731
    c = fit.fourier(h, edges, 40)
    c2 = fit.fourier(lambda x: h(x) ** 2, edges, 40)
    c = c[:fit.truncation(c, S0_GAUSS, gauss) + 1]
    c2 = c2[:fit.truncation(c2, S0_GAUSS, gauss) + 1]
    pf = PeriodicFit(ps, sq, c, c2, fit.antiderivatives(ps), fit.antiderivatives(sq))
    size = max(1.0, max(float(np.max(np.abs(p.cheb))) * len(p.cheb) for p in ps)) ** 2
    pf.quadrature = frozenset(j for j in range(len(ps))
                              if _recursion_error(pf, j) > RECURSION_TOL * size)
    return pf


# ---- Gaussian ---------------------------------------------------------------------------------
def _fourier(c: np.ndarray, r, s):
    """sum_k c_k exp(2 pi i k r) exp(-2 pi^2 k^2 s^2) (real h), by rotation and q^(k^2) recurrences."""
    out = float(c[0].real)
    if len(c) == 1:
        return out + 0.0 * r
    s1, c1 = dr.sincos(TWO_PI * r)
    q = dr.exp(-2.0 * math.pi ** 2 * dr.minimum(s * s, 10.0))
    q2 = q * q
    att, step = q, q2 * q
    sn, cs = s1, c1
    for k in range(1, len(c)):
        re, im = 2.0 * float(c[k].real), -2.0 * float(c[k].imag)
        out = out + att * (re * cs + im * sn)
        if k < len(c) - 1:
            sn, cs = sn * c1 + cs * s1, cs * c1 - sn * s1
            att, step = att * step, step * q2
    return out


def _piece_moments(p, q, m, s, ends):
    """(int p(t) N(t; m, s^2), int q(t) N) over the piece's t-range [lo, hi] (t = x - centre).

    ``ends`` = (phi, Phi) at both ends in standard units. Truncated-Gaussian moments by the
    recursion I_n = m I_{n-1} + (n-1) s^2 I_{n-2} - s (hi^{n-1} phi(b) - lo^{n-1} phi(a));
    plain arithmetic only (runs on Dr.Jit arrays and on numpy arrays for the build-time check).
    """
    (pa, Pa), (pb, Pb) = ends
    lo, hi = p.a - p.centre, p.b - p.centre
    I_prev, I = 0.0, Pb - Pa
    acc1, acc2 = p.coef[0] * I, q.coef[0] * I
    for n in range(1, len(q.coef)):
        I_next = m * I - s * (hi ** (n - 1) * pb - lo ** (n - 1) * pa)
        if n >= 2:
            I_next = I_next + (n - 1) * s * s * I_prev
        I_prev, I = I, I_next
        if n < len(p.coef) and p.coef[n] != 0.0:
            acc1 = acc1 + p.coef[n] * I
        if q.coef[n] != 0.0:
            acc2 = acc2 + q.coef[n] * I
    return acc1, acc2


def _recursion_error(pf: PeriodicFit, j: int) -> float:
    """Largest float32 error of piece j's moment recursion over r in [-1/2, 1/2], sigma < S0."""
    erf = np.vectorize(math.erf)
    p, q = pf.pieces[j], pf.pieces_sq[j]
    r = np.linspace(-0.5, 0.5, 41)[:, None]
    s = np.geomspace(1e-4, S0_GAUSS, 14)[None, :]
    err = 0.0
    for k in (-1.0, 0.0):
        out = []
        with np.errstate(all="ignore"):       # float32 overflow: that piece takes quadrature
            for dtype in (np.float32, np.float64):
                rr, ss = r.astype(dtype), s.astype(dtype)
                ends = []
                for x in (k + p.a, k + p.b):
                    z = ((x - r) / s)
                    ends.append(((np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)).astype(dtype),
                                 (0.5 + 0.5 * erf(z / math.sqrt(2.0))).astype(dtype)))
                out.append(_piece_moments(p, q, (rr - dtype(k + p.centre)).astype(dtype), ss, ends))
        for a, b in zip(*out):
            d = np.abs(np.asarray(a, np.float64) - b)
            err = max(err, float(np.max(d)) if np.all(np.isfinite(d)) else math.inf)
    return err


def _quadrature(p, m, lo_u, hi_u, windows, n_gl: int, density):
    """(int h p, int h^2 p) over the piece within each window [wa, wb] (offsets from the mean r):
    Gauss-Legendre with ``n_gl`` nodes; ``density(u)`` the kernel's density at offset u.

    ``lo_u``, ``hi_u``: the piece relative to r; ``m`` = r - (k + centre)."""
    xi, wi = np.polynomial.legendre.leggauss(n_gl)
    m1 = m2 = 0.0
    for wa, wb in windows:
        L = dr.maximum(lo_u, wa)
        U = dr.minimum(hi_u, wb)
        half_len = 0.5 * dr.maximum(U - L, 0.0)
        mid = 0.5 * (L + U)
        for x_i, w_i in zip(xi, wi):
            u = mid + half_len * float(x_i)
            wt = float(w_i) * half_len * density(u)
            hv = _clenshaw(p.cheb, (u + m) * (1.0 / p.half))
            m1, m2 = m1 + wt * hv, m2 + wt * hv * hv
    return m1, m2


def _piece_quadrature(p, m, s, lo_u, hi_u):
    """Gaussian moments of one piece by quadrature within r +- WINDOW s, split at r."""
    inv_s = 1.0 / s

    def density(u):
        z = u * inv_s
        return inv_s * (INV_SQRT2PI * dr.exp(-0.5 * z * z))
    return _quadrature(p, m, lo_u, hi_u, ((-WINDOW * s, 0.0), (0.0, WINDOW * s)),
                       GL_BASE + len(p.coef) - 1, density)


def _gauss_local(pf: PeriodicFit, r, s):
    """(E h, E h^2) over the pieces and the wraps k = -1, 0 (sigma < S0, r in [-1/2, 1/2])."""
    inv = 1.0 / dr.maximum(s, 1e-30)
    cache: dict = {}

    def at(x: float):                       # (phi, Phi) at the boundary x, shared by two pieces
        key = round(x, 12)
        if key not in cache:
            cache[key] = normal_pdf_cdf((x - r) * inv)
        return cache[key]

    m1 = m2 = 0.0
    sq = dr.maximum(s, 1e-30)
    for k in (-1.0, 0.0):
        for j, (p, q) in enumerate(zip(pf.pieces, pf.pieces_sq)):
            m = r - (k + p.centre)
            if j in pf.quadrature:
                a1, a2 = _piece_quadrature(p, m, sq, (k + p.a) - r, (k + p.b) - r)
            else:
                a1, a2 = _piece_moments(p, q, m, s, (at(k + p.a), at(k + p.b)))
            m1, m2 = m1 + a1, m2 + a2
    return m1, m2


def _clenshaw(cheb, tau):
    """sum_n cheb[n] T_n(tau) (Clenshaw's recurrence)."""
    if len(cheb) == 1:
        return float(cheb[0]) + 0.0 * tau
    b1, b2 = 0.0, 0.0
    two_tau = 2.0 * tau
    for c in reversed(cheb[1:]):
        b1, b2 = two_tau * b1 - b2 + float(c), b1
    return tau * b1 - b2 + float(cheb[0])


# ---- box / tent -------------------------------------------------------------------------------
def _compact_local(pf: PeriodicFit, kernel: Kernel, r, s):
    """(E h, E h^2) for a box / tent window within [-1, 1): Gauss-Legendre with d + 1 nodes per
    piece and kernel half (exact for the polynomial pieces and their squares)."""
    w = (SQRT3 if kernel.name == "box" else SQRT6) * s
    inv_w = 1.0 / dr.maximum(w, 1e-30)
    if kernel.name == "box":
        windows = ((-w, w),)
        density = lambda u: 0.5 * inv_w                             # noqa: E731
    else:
        windows = ((-w, 0.0), (0.0, w))
        density = lambda u: (w - dr.abs(u)) * inv_w * inv_w         # noqa: E731
    m1 = m2 = 0.0
    for k in (-1.0, 0.0):
        for p in pf.pieces:
            a1, a2 = _quadrature(p, r - (k + p.centre), (k + p.a) - r, (k + p.b) - r, windows,
                                 len(p.coef), density)
            m1, m2 = m1 + a1, m2 + a2
    return m1, m2


def _piecewise(ps: list, y):
    """A piecewise polynomial at y in [0, 1): per coefficient a select over the pieces."""
    out = 0.0
    for j, p in enumerate(ps):
        inside = (y >= p.a) if j > 0 else True
        if j < len(ps) - 1:
            inside = (y < p.b) if j == 0 else inside & (y < p.b)
        val = _clenshaw(p.cheb, (y - p.centre) * (1.0 / p.half))
        out = dr.select(inside, val, out) if not isinstance(inside, bool) else val
    return out


def _box_periodic(Qs: tuple, r, a):
    Q, _, C0, _ = Qs
    L, U = r - a, r + a
    nL, nU = dr.floor(L), dr.floor(U)
    return ((nU - nL) * C0 + _piecewise(Q, U - nU) - _piecewise(Q, L - nL)) / (2.0 * a)


def _tent_periodic(Qs: tuple, r, b):
    _, Q2, C0, C1 = Qs

    def R(x):
        n = dr.floor(x)
        return C0 * (n * x - 0.5 * n * (n - 1.0)) - n * C1 + _piecewise(Q2, x - n)
    return (R(r + b) - 2.0 * R(r) + R(r - b)) / (b * b)


# ---- the rule ---------------------------------------------------------------------------------
def moments(pf: PeriodicFit, kernel: Kernel, mean, var, plain=None):
    """(E h(X), Var h(X)) for X = mean + sqrt(var) W, W ~ ``kernel``.

    ``plain``: h(mean), returned where var == 0 (without it, a jump at the mean gives the
    average of its two sides there)."""
    s = dr.sqrt(dr.maximum(var, 0.0))
    r = mean - dr.round(mean)
    if kernel.name == "gaussian":
        ss = dr.minimum(s, S0_GAUSS)
        l1, l2 = _gauss_local(pf, r, ss)
        sl = dr.maximum(s, S0_GAUSS)
        g1, g2 = _fourier(pf.coef, r, sl), _fourier(pf.coef_sq, r, sl)
        small = s < S0_GAUSS
    elif kernel.name in ("box", "tent"):
        c = SQRT3 if kernel.name == "box" else SQRT6
        smax = HALF_WIDTH_MAX / c
        ss = dr.clip(s, 1e-15, smax)
        l1, l2 = _compact_local(pf, kernel, r, ss)
        w = c * dr.maximum(s, smax)
        per = _box_periodic if kernel.name == "box" else _tent_periodic
        g1, g2 = per(pf.Q, r, w), per(pf.Q_sq, r, w)
        small = s < smax
    else:
        raise ValueError(f"periodic regions are smoothed for the kernels gaussian, box, tent; "
                         f"got {kernel.name!r}")
    m1 = dr.select(small, l1, g1)
    m2 = dr.select(small, l2, g2)
    v = dr.maximum(m2 - m1 * m1, 0.0)
    if plain is None:
        return m1, v
    exact = var <= 0.0
    return dr.select(exact, plain, m1), dr.select(exact, 0.0, v)

