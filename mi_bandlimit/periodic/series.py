"""Smoothed moments of a periodic function h (period 1) of X = mu + sigma W, W a unit kernel.

E[h(X)] and E[h(X)^2] (var = E[h^2] - E[h]^2, clamped at 0), exact up to float32 rounding for
every sigma >= 0, from the host-side fit of :mod:`.fit`. The maths is chosen by the kernel's
``exact_form`` (never its name), so a kernel added with ``register_kernel`` gets it too:

* Above a switch sigma, every kernel's own ``expect_periodic`` on the fitted h as a
  :class:`~mi_bandlimit.kernels.Periodic`:

  - exact form ``gaussian`` (switch :data:`S0_GAUSS`): the Fourier series
    E h(X) = sum_k c_k exp(2 pi i k mu) exp(-2 pi^2 k^2 sigma^2), truncated where the tail is
    below 1e-7 (at most about 12 terms at the switch); the same from h^2's coefficients.
  - exact form ``antiderivative`` (box splines of order n <= 2: box, tent, trapezoid, ...;
    switch: half-width of the support = :data:`HALF_WIDTH_MAX`): Heckbert's repeated
    integration at the kernel's knots, E h = (-1)^n sigma^-n sum_i c_i F_n(mu + sigma t_i)
    (supplement eqs. 17-21), with the periodic antiderivatives F_1(n + y) = n C0 + Q(y),
    F_2(n + y) = C0 (n x - n(n-1)/2) - n C1 + Q2(y).

* Below the switch, local moments in the frame r = mu - round(mu), over the fit pieces and
  the wraps k = -1, 0:

  - ``gaussian``: int poly(x - k) N(x; r, sigma^2) dx, each an exact truncated-Gaussian moment
    sum (I_n = m I_{n-1} + (n-1) s^2 I_{n-2} - s [t^{n-1} phi]); not the composed per-op
    rules. Where that recursion loses float32 accuracy (narrow pieces of high degree; checked
    when the fit is built), Gauss-Legendre on the piece within r +- 6.5 sigma, split at r.
    A SIMD packet whose lanes all lie 6.5 sigma from a piece boundary takes (phi, Phi) =
    (0, step) there instead of its normal CDF (:func:`boundary`; docs/cost.md).
  - ``antiderivative``: Gauss-Legendre on each fit piece clipped to each polynomial piece of
    the kernel's density, exact for the piecewise polynomial (and its square).

The Fourier route is used for the Gaussian only: the box splines' characteristic functions
decay as 1/(k sigma)^n, so a jump's series would need thousands of terms for 1e-4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..ir import Program
from ..kernels import INV_SQRT2PI, TWO_PI, Kernel, Periodic, normal_pdf_cdf
from . import fit, series_cells
from .branch import choose
from .regions import Region

S0_GAUSS = 0.08            # Gaussian: local moments below, Fourier series above
WINDOW = 6.5               # Gaussian local quadrature: the window r +- 6.5 sigma
GL_BASE = 10               # ... with 10 + degree Gauss-Legendre nodes per piece and half window
SLOPE_SIGMA_MIN = 1e-6     # the local slope's sigma floor: a jump at the mean gives phi(0) / 1e-6
RECURSION_TOL = 2e-6       # moment recursion kept where float32 stays this close (x max h^2)
HALF_WIDTH_MAX = 0.5       # box splines: local quadrature while the window is within two wraps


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
    h: Periodic | None = None             # h and h^2 for the kernels' expect_periodic
    h_sq: Periodic | None = None


def build(program: Program, region: Region) -> PeriodicFit:
    """Fit region ``region`` of ``program`` (raises fit.FitError if it has too many pieces)."""
    h, _ = fit.evaluator(program, region)
    edges = [0.0, *fit.breakpoints(program, region), 1.0]
    return build_function(h, edges, lambda a, b: fit.breakpoints(program, region, a, b))


def build_function(h, edges: list[float], find_breaks=None) -> PeriodicFit:
    """The fit of a periodic h (period 1, numpy in and out) with break points ``edges``
    (0 and 1 included); ``find_breaks(a, b)`` as in :func:`.fit.pieces`."""
    ps = fit.pieces(h, edges, find_breaks)
    sq = fit.square(ps)
    gauss = lambda t: np.exp(-0.5 * t * t)         # noqa: E731
    c = fit.fourier(h, edges, 40)
    c2 = fit.fourier(lambda x: h(x) ** 2, edges, 40)
    c = c[:fit.truncation(c, S0_GAUSS, gauss) + 1]
    c2 = c2[:fit.truncation(c2, S0_GAUSS, gauss) + 1]
    pf = PeriodicFit(ps, sq, c, c2, fit.antiderivatives(ps), fit.antiderivatives(sq))
    pf.h, pf.h_sq = _periodic(pf.coef, pf.Q), _periodic(pf.coef_sq, pf.Q_sq)
    size = max(1.0, max(float(np.max(np.abs(p.cheb))) * len(p.cheb) for p in ps)) ** 2
    pf.quadrature = frozenset(j for j in range(len(ps))
                              if _recursion_error(pf, j) > RECURSION_TOL * size)
    return pf


# ---- Gaussian ---------------------------------------------------------------------------------
def _piece_moments(p, q, m, s, ends, inv_s=None, order: int = 1):
    """(int p(t) N(t; m, s^2), int q(t) N) over the piece's t-range [lo, hi] (t = x - centre).

    ``ends`` = (phi, Phi) at both ends in standard units. Truncated-Gaussian moments by the
    recursion I_n = m I_{n-1} + (n-1) s^2 I_{n-2} - s (hi^{n-1} phi(b) - lo^{n-1} phi(a));
    plain arithmetic only (runs on Dr.Jit arrays and on numpy arrays for the build-time check).
    With ``inv_s`` (1 / s) also d/dm int p N = int p' N - (p(hi) phi(b) - p(lo) phi(a)) / s
    (d/dm N = -d/dt N, by parts): sum_n n p_n I_{n-1} and the ends' host values of p; with
    ``order`` n > 1 also int p^(k) N for k = 2..n (the inner parts of the higher derivatives;
    their ends' terms are summed per boundary by :func:`_boundary_terms`).
    """
    (pa, Pa), (pb, Pb) = ends
    lo, hi = p.a - p.centre, p.b - p.centre
    I_prev, I = 0.0, Pb - Pa
    acc1, acc2 = p.coef[0] * I, q.coef[0] * I
    slope = 0.0
    Is = [I]                                              # I_0, I_1, ... (for order > 1)
    for n in range(1, len(q.coef)):
        if inv_s is not None and n < len(p.coef) and p.coef[n] != 0.0:
            slope = slope + (n * p.coef[n]) * I          # I = I_{n-1} here
        I_next = m * I - s * (hi ** (n - 1) * pb - lo ** (n - 1) * pa)
        if n >= 2:
            I_next = I_next + (n - 1) * s * s * I_prev
        I_prev, I = I, I_next
        Is.append(I)
        if n < len(p.coef) and p.coef[n] != 0.0:
            acc1 = acc1 + p.coef[n] * I
        if q.coef[n] != 0.0:
            acc2 = acc2 + q.coef[n] * I
    if inv_s is None:
        return acc1, acc2
    p_lo, p_hi = _poly_at(p.coef, lo), _poly_at(p.coef, hi)
    out = [acc1, acc2, slope - (p_hi * pb - p_lo * pa) * inv_s]
    if order < 2:
        return tuple(out)
    derivs = _derivatives(p.coef, order)
    for n in range(2, order + 1):
        out.append(sum((c * Is[k] for k, c in enumerate(derivs[n]) if c != 0.0), 0.0))
    return tuple(out)


def _poly_at(coef, t: float) -> float:
    """sum_n coef[n] t^n on the host."""
    return float(sum(c * t ** n for n, c in enumerate(coef)))


def _derivatives(coef, order: int) -> list:
    """The coefficients of p, p', ..., p^(order) (host)."""
    out = [list(coef)]
    for _ in range(order):
        out.append([k * c for k, c in enumerate(out[-1])][1:])
    return out


def _boundary_terms(jumps: dict, order: int, ends) -> list:
    """The ends' terms of d^n/dm^n int p N, n = 2..``order``, summed over the pieces by parts n
    times (d^k/dm^k phi(w) / s = He_k(w) phi(w) / s^{k+1}, w = (x - r) / s):
    -sum_x sum_{j<n} J_j(x) He_{n-1-j}(w) phi(w) / s^{n-j}, J_j(x) = p^(j)(x-) - p^(j)(x+) the jump of
    h's j-th derivative at the boundary x (host sums: a continuous h has no j = 0 terms, a
    linear one no j >= 2). ``jumps``: (x, j) -> J_j(x); ``ends(x, k)``: He_k(w) phi(w) / s^{k+1}."""
    out = [0.0] * (order - 1)
    for (x, j), jump in sorted(jumps.items()):
        if abs(jump) < 1e-12:
            continue
        for n in range(max(2, j + 1), order + 1):
            out[n - 2] = out[n - 2] - jump * ends(x, n - 1 - j)
    return out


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


def _quadrature(p, m, lo_u, hi_u, windows, n_gl: int, order: int = 0, inv_s=None):
    """(int h p, int h^2 p) over the piece within each window (wa, wb, density): offsets u from
    the mean r, ``density(u)`` the kernel's density there; Gauss-Legendre with ``n_gl`` nodes
    (with ``order`` n >= 1 also int h u p, the Gaussian's E[h (X - r)], and for k = 2..n
    int h He_k(u / s) p, ``inv_s`` = 1 / s: in standard units, no cancellation in float32).

    ``lo_u``, ``hi_u``: the piece relative to r; ``m`` = r - (k + centre)."""
    xi, wi = np.polynomial.legendre.leggauss(n_gl)
    m1, m2 = 0.0, 0.0
    mk = [0.0] * order
    for wa, wb, density in windows:
        L = dr.maximum(lo_u, wa)
        U = dr.minimum(hi_u, wb)
        half_len = 0.5 * dr.maximum(U - L, 0.0)
        mid = 0.5 * (L + U)
        for x_i, w_i in zip(xi, wi):
            u = mid + half_len * float(x_i)
            wt = float(w_i) * half_len * density(u)
            hv = _clenshaw(p.cheb, (u + m) * (1.0 / p.half))
            m1, m2 = m1 + wt * hv, m2 + wt * hv * hv
            if order:
                mk[0] = mk[0] + wt * hv * u
            if order > 1:
                z = u * inv_s
                he_prev, he = z, z * z - 1.0
                for k in range(2, order + 1):
                    mk[k - 1] = mk[k - 1] + wt * hv * he
                    he, he_prev = z * he - k * he_prev, he     # He_{k+1} = z He_k - k He_{k-1}
    return (m1, m2, *mk)


MAX_DERIVATIVES = 4        # derivatives of the smoothed mean in the mean (the local forms')


def _piece_quadrature(p, m, s, lo_u, hi_u, order: int = 0):
    """Gaussian moments of one piece by quadrature within r +- WINDOW s, split at r (with
    ``order`` n >= 1 also the piece's shares of d^k E h / d r^k = E[h He_k(W)] / s^k, k = 1..n,
    Stein's identity; the first as E[h (X - r)] / s^2)."""
    inv_s = 1.0 / s

    def density(u):
        z = u * inv_s
        return inv_s * (INV_SQRT2PI * dr.exp(-0.5 * z * z))
    out = _quadrature(p, m, lo_u, hi_u, ((-WINDOW * s, 0.0, density), (0.0, WINDOW * s, density)),
                      GL_BASE + len(p.coef) - 1, order, inv_s)
    if not order:
        return out
    inv_floor = 1.0 / dr.maximum(s, SLOPE_SIGMA_MIN)
    return (*out[:2], out[2] * inv_floor * inv_floor,
            *(x * inv_floor ** k for k, x in enumerate(out[3:], start=2)))


def boundary(w) -> tuple:
    """(phi(w), Phi(w)) of a piece boundary w sigmas from the mean; a SIMD packet whose lanes
    all lie beyond :data:`WINDOW` takes (0, [w > 0]) (|error| < phi(6.5) = 2.7e-10,
    :func:`.branch.choose`)."""
    return choose(dr.abs(w) < WINDOW, lambda: normal_pdf_cdf(w),
                  lambda: (0.0 * w, dr.select(w > 0.0, 1.0, 0.0)), like=(w,))


def _gauss_local(pf: PeriodicFit, kernel: Kernel, r, s, slope: int = 0, cache: dict | None = None):
    """(E h, E h^2) over the pieces and the wraps k = -1, 0 (sigma < S0, r in [-1/2, 1/2]);
    with ``slope`` n >= 1 also d^k E h / d r^k, k = 1..n (sigma held).
    ``cache``: the boundaries' (phi, Phi), kept for other fits at the same r and s
    (:func:`group_moments`)."""
    inv = 1.0 / dr.maximum(s, 1e-30)
    inv_slope = 1.0 / dr.maximum(s, SLOPE_SIGMA_MIN) if slope else None
    cache = {} if cache is None else cache

    def at(x: float):                       # (phi, Phi) at the boundary x, shared by two pieces
        key = round(x, 12)
        if key not in cache:
            cache[key] = boundary((x - r) * inv)
        return cache[key]

    def ends(x: float, k: int):             # He_k(w) phi(w) / s^{k+1} at the boundary x
        key = (round(x, 12), "he", k)
        if key not in cache:
            w = (x - r) * inv_slope
            he = (1.0, w, w * w - 1.0, w * (w * w - 3.0))[k]
            cache[key] = he * at(x)[0] * inv_slope ** (k + 1)
        return cache[key]

    acc = [0.0] * (2 + int(slope))       # E h, E h^2[, derivatives]
    jumps: dict = {}                      # (boundary, j) -> jump of h^(j) there (host)
    sq = dr.maximum(s, 1e-30)
    for k in (-1.0, 0.0):
        for j, (p, q) in enumerate(zip(pf.pieces, pf.pieces_sq)):
            m = r - (k + p.centre)
            if j in pf.quadrature:
                a = _piece_quadrature(p, m, sq, (k + p.a) - r, (k + p.b) - r, slope)
            else:
                higher = (int(slope),) if slope >= 2 else ()        # the derivatives 2..n
                a = _near_piece(p, q, m, s, (k + p.a - r) * inv, (k + p.b - r) * inv,
                                (at(k + p.a), at(k + p.b)), inv_slope, *higher)
                for jd, d in enumerate(_derivatives(p.coef, int(slope) - 1)):   # h, ..., h^(n-1)
                    for x, t, sign in ((k + p.a, p.a - p.centre, -1.0), (k + p.b, p.b - p.centre, 1.0)):
                        key = (round(x, 12), jd)
                        jumps[key] = jumps.get(key, 0.0) + sign * _poly_at(d, t)
            acc = [x + y for x, y in zip(acc, a)]
    if slope >= 2:
        bounds = {round(k + x, 12): k + x for k in (-1.0, 0.0) for p in pf.pieces for x in (p.a, p.b)}
        terms = _boundary_terms({(bounds[x], j): v for (x, j), v in jumps.items()}, int(slope),
                                ends)
        acc[3:] = [x + y for x, y in zip(acc[3:], terms)]
    return tuple(acc)


def _near_piece(p, q, m, s, lo, hi, ends, inv_slope, order: int = 1):
    """:func:`_piece_moments` where the piece [lo, hi] (sigmas from the mean) meets the window
    +- :data:`WINDOW` on some lane of a SIMD packet; zeros elsewhere (each end's (phi, Phi) is
    then (0, step) on the same side: the recursion gives 0 to rounding). A constant piece is
    never branched (one difference of two CDFs)."""
    run = lambda: _piece_moments(p, q, m, s, ends, inv_slope, order)        # noqa: E731
    if len(q.coef) <= 1 or not dr.is_jit_v(lo):
        return run()
    width = 2 + max(order, 1) if inv_slope is not None else 2
    return choose((hi > -WINDOW) & (lo < WINDOW), run, lambda: (0.0 * lo,) * width,
                  like=(lo, hi, m, s, *ends[0], *ends[1]))


def _fourier_slope(r, s, h: Periodic, order: int = 1):
    """d/dr of :meth:`GaussianKernel.expect_periodic` (the same recurrences, so Dr.Jit merges
    them with the mean's): sum_k q^(k^2) 2 pi k (b_k cos 2 pi k r - a_k sin 2 pi k r); with
    ``order`` n > 1 the tuple of d^j/dr^j, j = 1..n: each harmonic times (2 pi k)^j, turned by
    j quarter turns (a cos + b sin -> b cos - a sin -> -(a cos + b sin) -> ...)."""
    s1, c1 = dr.sincos(TWO_PI * r)
    q = dr.exp(-2.0 * math.pi ** 2 * dr.minimum(s * s, 10.0))
    q2 = q * q
    att, step = q, q2 * q
    sn, cs = s1, c1
    out = [0.0] * order
    for kk, (a, b) in enumerate(h.fourier, start=1):
        out[0] = out[0] + att * ((TWO_PI * kk) * (b * cs - a * sn))
        if order > 1:
            turns = (b * cs - a * sn, a * cs + b * sn)          # odd, even orders (signs below)
            for j in range(2, order + 1):
                sign = 1.0 if j % 4 in (0, 1) else -1.0
                out[j - 1] = out[j - 1] + att * ((sign * (TWO_PI * kk) ** j) * turns[j % 2 == 0])
        if kk < len(h.fourier):
            sn, cs = sn * c1 + cs * s1, cs * c1 - sn * s1
            att, step = att * step, step * q2
    return tuple(out) if order > 1 else out[0]


def _clenshaw(cheb, tau):
    """sum_n cheb[n] T_n(tau) (Clenshaw's recurrence)."""
    if len(cheb) == 1:
        return float(cheb[0]) + 0.0 * tau
    b1, b2 = 0.0, 0.0
    two_tau = 2.0 * tau
    for c in reversed(cheb[1:]):
        b1, b2 = two_tau * b1 - b2 + float(c), b1
    return tau * b1 - b2 + float(cheb[0])


# ---- box splines (box, tent, ...) --------------------------------------------------------------
def _compact_local(pf: PeriodicFit, kernel: Kernel, r, s):
    """(E h, E h^2) for a box-spline window r + s [support] within [-1, 1): Gauss-Legendre on
    every fit piece clipped to every density piece of the kernel, with d + ceil(n / 2) nodes for
    a piece of degree d and a kernel of order n (exact for h^2 times the degree n - 1 density)."""
    s = dr.maximum(s, 1e-15)
    inv_s = 1.0 / s
    windows = []
    for left, right, poly in kernel.pieces:
        # density of s W at offset u: sum_m poly[m] (u / s)^m / s
        scaled, scale = [], inv_s
        for c in poly:
            scaled.append(float(c) * scale)
            scale = scale * inv_s

        def density(u, scaled=scaled):
            out = scaled[-1]
            for c in reversed(scaled[:-1]):
                out = out * u + c
            return out
        windows.append((left * s, right * s, density))
    extra = (kernel.order + 1) // 2
    m1 = m2 = 0.0
    for k in (-1.0, 0.0):
        for p in pf.pieces:
            a1, a2 = _quadrature(p, r - (k + p.centre), (k + p.a) - r, (k + p.b) - r, windows,
                                 len(p.coef) - 1 + extra)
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


def _periodic(coef: np.ndarray, Qs: tuple) -> Periodic:
    """The fitted h (or h^2) as a :class:`Periodic`: its Fourier series and its antiderivatives
    on the real line (supplement eqs. 18-19), with n = floor(x), y = x - n:
    F_1(x) = n C0 + Q(y), F_2(x) = C0 (n x - n (n - 1) / 2) - n C1 + Q2(y)."""
    Q, Q2, C0, C1 = Qs

    def antiderivative(order: int, x):
        n = dr.floor(x)
        if order == 1:
            return n * C0 + _piecewise(Q, x - n)
        if order == 2:
            return C0 * (n * x - 0.5 * n * (n - 1.0)) - n * C1 + _piecewise(Q2, x - n)
        raise ValueError(f"periodic fit: antiderivatives of order 1 and 2 only, got {order}")
    fourier = tuple((2.0 * float(c.real), -2.0 * float(c.imag)) for c in coef[1:])
    return Periodic(float(coef[0].real), fourier, antiderivative)


# ---- the rule ---------------------------------------------------------------------------------
def _gauss_switch(kernel: Kernel) -> float:
    return S0_GAUSS


def _compact_switch(kernel: Kernel) -> float:
    return HALF_WIDTH_MAX / kernel.half_width


# exact form -> (local moments for sigma below the switch, the switch sigma); above the switch
# every form takes its kernel's own expect_periodic (Fourier series / repeated antiderivatives)
LOCAL = {"gaussian": (_gauss_local, _gauss_switch), "antiderivative": (_compact_local, _compact_switch)}
MAX_ANTIDERIVATIVE_ORDER = 2      # the fit carries the antiderivatives Q and Q2 of h


def supports(kernel: Kernel) -> bool:
    """Whether periodic regions have exact maths for ``kernel`` (by its exact form: Gaussian, or
    a box spline of order <= 2, whose repeated-integration formula needs F_1 or F_2 only)."""
    form = getattr(kernel, "exact_form", None)
    if form == "antiderivative":
        return getattr(kernel, "order", math.inf) <= MAX_ANTIDERIVATIVE_ORDER
    return form in LOCAL


def moments(pf: PeriodicFit, kernel: Kernel, mean, var, plain=None, slope: bool = False,
            derivatives: int = 0):
    """(E h(X), Var h(X)) for X = mean + sqrt(var) W, W ~ ``kernel``.

    ``plain``: h(mean), returned where var == 0 (without it, a jump at the mean gives the
    average of its two sides there). ``slope`` (Gaussian only): also d E h / d mean at fixed
    var, analytic in both forms (the pieces' truncated moments of h'; the Fourier series'
    2 pi i k c_k), in place of a difference of two evaluations. ``derivatives`` n (at most
    :data:`MAX_DERIVATIVES`; n = 1 is ``slope``): d^k E h / d mean^k, k = 1..n, at fixed var
    (the pieces' h^(k) and ends' terms; (2 pi i k)^n c_k); with V held, d/dV = 1/2 d^2/d mean^2
    (the heat equation) gives the variance's derivatives from them."""
    out = group_moments([pf], kernel, mean, var, slope, derivatives)[0]
    if plain is None:
        return out
    exact = var <= 0.0
    return (dr.select(exact, plain, out[0]), dr.select(exact, 0.0, out[1]), *out[2:])


def group_moments(pfs: list, kernel: Kernel, mean, var, slope: bool = False,
                  derivatives: int = 0, cells: bool = False) -> list[tuple]:
    """[:func:`moments` of each fit] at one (mean, var) (a colour's channels of one phase) in one
    branch: the local pieces' boundary (phi, Phi) are computed once for the fits that share
    them, and Dr.Jit merges the Fourier forms' rotations (a branch is a barrier to that);
    per fit (mean, var[, derivatives 1..n in the mean]); ``cells``: :mod:`.series_cells` first."""
    if not supports(kernel):
        raise ValueError(
            f"periodic regions need a kernel of exact form 'gaussian' or a box spline of order "
            f"<= {MAX_ANTIDERIVATIVE_ORDER} (exact form 'antiderivative'); got "
            f"{getattr(kernel, 'name', kernel)!r} (exact form "
            f"{getattr(kernel, 'exact_form', None)!r}, order {getattr(kernel, 'order', None)!r})")
    order = max(int(derivatives), int(bool(slope)))
    if not 0 <= order <= MAX_DERIVATIVES:
        raise ValueError(f"periodic regions: derivatives of the smoothed mean of order 0 to "
                         f"{MAX_DERIVATIVES}, got {derivatives!r}")
    if order and kernel.exact_form != "gaussian":
        raise ValueError(f"periodic regions: slopes of the smoothed mean for the Gaussian kernel only, "
                         f"got {getattr(kernel, 'name', kernel)!r} (exact form {kernel.exact_form!r})")
    local, switch = LOCAL[kernel.exact_form]
    s_switch = switch(kernel)
    s = dr.sqrt(dr.maximum(var, 0.0))
    r = mean - dr.round(mean)
    s_wide = dr.maximum(s, s_switch)

    def near():
        s_local, cache = dr.minimum(s, s_switch), {}
        if kernel.exact_form == "gaussian":
            return tuple(v for pf in pfs for v in _gauss_local(pf, kernel, r, s_local, order, cache))
        return tuple(v for pf in pfs for v in local(pf, kernel, r, s_local))

    def wide():
        out = []
        for pf in pfs:
            out += [kernel.expect_periodic(r, s_wide, pf.h), kernel.expect_periodic(r, s_wide, pf.h_sq)]
            if order == 1:
                out.append(_fourier_slope(r, s_wide, pf.h))
            elif order > 1:
                out += [*_fourier_slope(r, s_wide, pf.h, order)]
        return tuple(out)
    either = lambda: choose(s < s_switch, near, wide, like=(r, s))     # noqa: E731
    use_cells = cells and not order and kernel.exact_form == "gaussian"     # their lanes have s < s_switch
    flat = series_cells.branch(pfs, r, s, either, WINDOW, s_switch) if use_cells else either()
    w = 2 + order
    out = []
    for j in range(len(pfs)):
        m1, m2, *d = flat[w * j:w * j + w]
        out.append((m1, dr.maximum(m2 - m1 * m1, 0.0), *d))
    return out
