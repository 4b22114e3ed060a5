"""The smoothing table: for each op, its smoothed mean and variance under each kernel.

``TABLE[op][kernel_name]`` is a function ``(kernel, args, cov, params) -> (mean, var)``
where ``args`` are the operands as :class:`~mi_bandlimit.rv.RV` (mean, var),
``cov`` the covariance of the first two operands (from the node's rho rule) and
``params`` the node's static parameters. Rules only run where some operand
varies; the engine (:mod:`mi_bandlimit.smooth`) returns the plain op where
sigma is 0, limits sigma near singularities (section 4.4) and keeps results
finite and within the op's range.

Notation: X = mu + sigma W with W a unit-variance kernel variable (gaussian,
box or tent, :mod:`mi_bandlimit.kernels`); f-hat = E[f(X)], (f^2)-hat = E[f(X)^2];
var = (f^2)-hat - f-hat^2 unless a more stable form is given.

Formulas (derived here; the supplement's Table 3 is damaged, see PAPER.md):

- x^n, integer n >= 0: E[(mu + sW)^n] = sum_k C(n, 2k) E[W^2k] mu^(n-2k) s^2k. For the Gaussian
  this is the generalised Hermite polynomial He_n^[-s^2](mu) (supplement eq. 12); box x^4 is
  x^4 + 6 x^2 s^2 + (9/5) s^4 (corrected). Large n use the moment recurrence (Gaussian) or the
  complete homogeneous polynomials of mu -+ half-width (compact kernels, ``_compact_raw_moments``)
  so no coefficient overflows float32.
- sin, cos: E[sin(mu + sW)] = sin(mu) phi(s), phi the kernel's characteristic function
  (exp(-s^2/2), sinc(sqrt3 s), sinc(sqrt6 s/2)^2); sin^2 = 1/2 - cos(2x)/2.
- exp, sinh, cosh: E[e^(mu + sW)] = e^mu M(s), M the kernel's moment generating function.
- H (heaviside), sign, abs, min/max with an exact operand: piecewise polynomials, exact through
  the kernel's partial moments.
- fract, floor: exact piecewise sum over the 5 unit intervals around mu for sigma < 1/4; above,
  the Fourier series fract(x) = 1/2 - sum sin(2 pi k x)/(pi k) (Gaussian, 4 terms suffice) or the
  periodic-function formulas of supplement eqs. 17-21 (box: first antiderivative, tent: second).
- min/max of two varying operands: Clark (1961), exact for jointly Gaussian operands.
- mul: E = mu_a mu_b + c; V = mu_a^2 v_b + mu_b^2 v_a + 2 mu_a mu_b c + v_a v_b + c^2.
- div: a * (1/b) with cov(a, 1/b) ~ -c / mu_b^2; 1/b by quadrature with sigma limited.
- select(c, a, b), c a 0/1 value: a mixture with weight p = E[c]:
  E = p mu_a + (1-p) mu_b, E[f^2] = p (v_a + mu_a^2) + (1-p)(v_b + mu_b^2).
- tan, asin, acos, log, sqrt, fractional/negative powers, atan2: no closed form under these
  kernels; kernel quadrature (8-point Gauss-Hermite / Gauss-Legendre, 3x3 for atan2), exact for
  polynomials of degree 15 (3x3: 5), with sigma limited near singularities.
- atan, tanh (sigmoids, where quadrature fails once sigma exceeds the transition width):
  f ~ sum a_i erf(k_i x), f^2 ~ L^2 (1 - sum b_i exp(-c_i x^2)), smoothed in closed form
  (Gaussian: E erf(kX) = erf(k mu / sqrt(1 + 2 k^2 s^2)), E exp(-cX^2) =
  exp(-c mu^2 / (1 + 2 c s^2)) / sqrt(1 + 2 c s^2); box / tent: antiderivatives of erf), plus
  the kernel quadrature of the small remainder (:func:`sigmoid_mean_square`).
- floor above sigma 1/4: Gaussian Var = s^2 + Var fract - 2 Cov(X, fract X) with the Fourier
  (Stein) covariance; box / tent: E[floor(Y)^2] from the antiderivatives of floor^2 in the local
  frame Y = X - floor(mu) (:func:`_floor_sq_antiderivatives`).
"""

from __future__ import annotations

import functools
import math

import drjit as dr
import numpy as np

from .. import primitives as P
from ..kernels import Kernel, normal_pdf_cdf

TWO_PI = 2.0 * math.pi


def std(var):
    return dr.sqrt(dr.maximum(var, 0.0))


def _var_from_square(mean, square):
    """(mean, E[f^2] - mean^2 clamped at 0); an overflowed E[f^2] stays +inf (the engine
    saturates it at 1e18) instead of turning into inf - inf = NaN and then 0."""
    return mean, dr.select(dr.isinf(square), square, dr.maximum(square - mean * mean, 0.0))


def unary(mean_square):
    """Wrap ``(kernel, mu, var, params) -> (mean, square)`` as a table rule."""
    def rule(k: Kernel, args, cov, params):
        x = args[0]
        return _var_from_square(*mean_square(k, x.mean, x.var, params))
    rule.__doc__ = mean_square.__doc__
    return rule


def unary_mv(mean_var):
    """Wrap ``(kernel, mu, var, params) -> (mean, var)`` as a table rule."""
    def rule(k: Kernel, args, cov, params):
        return mean_var(k, args[0].mean, args[0].var, params)
    rule.__doc__ = mean_var.__doc__
    return rule


def all_kernels(rule) -> dict:
    return {"gaussian": rule, "box": rule, "tent": rule}


# ---- quadrature -----------------------------------------------------------------------------
def _quad(k: Kernel, f, mu, var):
    """E[f(X)], E[f(X)^2] by the kernel's 8-point (tent: 10-point) quadrature."""
    s = std(var)
    mean = 0.0
    square = 0.0
    for w, wt in zip(k.quad_nodes, k.quad_weights):
        fx = f(mu + s * w)
        mean = mean + wt * fx
        square = square + wt * fx * fx
    return mean, square


@functools.lru_cache(maxsize=None)
def _three_point(k: Kernel):
    """Symmetric 3-point rule matching the kernel's moments up to order 5: nodes 0, +-sqrt(m4)."""
    m4 = k.even_moment(2)
    x = math.sqrt(m4)
    w1 = 1.0 / (2.0 * m4)
    return ((-x, w1), (0.0, 1.0 - 2.0 * w1), (x, w1))


def _quad2(k: Kernel, f, a, b, cov):
    """E[f(A, B)] and E[f^2] for correlated (A, B) by a 3x3 product rule."""
    sa, sb = std(a.var), std(b.var)
    rho = dr.clip(cov / dr.maximum(sa * sb, 1e-30), -1.0, 1.0)
    rho_c = dr.sqrt(dr.maximum(1.0 - rho * rho, 0.0))
    mean = 0.0
    square = 0.0
    for w1, p1 in _three_point(k):
        for w2, p2 in _three_point(k):
            fx = f(a.mean + sa * w1, b.mean + sb * (rho * w1 + rho_c * w2))
            mean = mean + p1 * p2 * fx
            square = square + p1 * p2 * fx * fx
    return mean, square


def quadrature(op: str):
    """A rule that smooths ``op``'s plain function by kernel quadrature."""
    prim = P.get(op)

    def mean_square(k, mu, var, params):
        return _quad(k, lambda x: prim.plain(x, *params), mu, var)
    mean_square.__doc__ = f"{op}: kernel quadrature (no closed form)"
    return unary(mean_square)


# ---- sigmoids: an erf mixture smoothed in closed form plus a quadrature of the remainder -----------
SQRT_PI = math.sqrt(math.pi)


def _erf_e1(z):
    """int erf = z erf z + exp(-z^2) / sqrt(pi)."""
    return z * dr.erf(z) + dr.exp(-dr.minimum(z * z, 200.0)) / SQRT_PI


def _erf_e2(z):
    """int int erf = (z^2 / 2 + 1/4) erf z + z exp(-z^2) / (2 sqrt(pi))."""
    return (0.5 * z * z + 0.25) * dr.erf(z) + z * dr.exp(-dr.minimum(z * z, 200.0)) / (2.0 * SQRT_PI)


def _expect_erf(k: Kernel, mu, s, c: float):
    """E[erf(c X)], X = mu + s W. Gaussian: erf(c mu / sqrt(1 + 2 c^2 s^2)). Box / tent: the
    first / second antiderivative of erf at mu +- half-width (eqs. 20-21), where that does not
    cancel (c h >= 0.3 and erf not saturated over the support); the kernel quadrature elsewhere."""
    if k.name == "gaussian":
        return dr.erf(c * mu * dr.rsqrt(1.0 + 2.0 * c * c * s * s))
    h = k.half_width * s
    ch = dr.maximum(c * h, 1e-30)
    z = c * mu
    if k.name == "box":
        closed = (_erf_e1(z + ch) - _erf_e1(z - ch)) / (2.0 * ch)
    else:
        closed = (_erf_e2(z + ch) - 2.0 * _erf_e2(z) + _erf_e2(z - ch)) / (ch * ch)
    quad, _ = _quad(k, lambda x: dr.erf(c * x), mu, s * s)
    return dr.select((ch >= 0.3) & (dr.abs(z) < ch + 6.0), closed, quad)


def _expect_bump(k: Kernel, mu, s, c: float):
    """E[exp(-c X^2)]. Gaussian: exp(-c mu^2 / (1 + 2 c s^2)) / sqrt(1 + 2 c s^2). Box / tent:
    antiderivatives sqrt(pi) / (2 sqrt c) erf(sqrt(c) x) and sqrt(pi) / (2 c) E1(sqrt(c) x)
    where sqrt(c) h >= 0.3; the kernel quadrature below."""
    if k.name == "gaussian":
        d = 1.0 + 2.0 * c * s * s
        return dr.exp(-c * mu * mu / d) * dr.rsqrt(d)
    r = math.sqrt(c)
    h = dr.maximum(k.half_width * s, 1e-30)
    if k.name == "box":
        closed = SQRT_PI / (2.0 * r) * (dr.erf(r * (mu + h)) - dr.erf(r * (mu - h))) / (2.0 * h)
    else:
        def g2(x):
            return SQRT_PI / (2.0 * c) * _erf_e1(r * x)
        closed = (g2(mu + h) - 2.0 * g2(mu) + g2(mu - h)) / (h * h)
    quad, _ = _quad(k, lambda x: dr.exp(-c * x * x), mu, s * s)
    return dr.select(r * h >= 0.3, closed, quad)


def sigmoid_mean_square(op: str, limit: float, odd: tuple, even: tuple):
    """Rule for a sigmoid f (f -> +-limit): f ~ sum a_i erf(k_i x) and
    f^2 ~ limit^2 (1 - sum b_i exp(-c_i x^2)), both smoothed exactly (:func:`_expect_erf`,
    :func:`_expect_bump`); the kernel quadrature only sees the small, smooth remainders. Plain
    quadrature of a sigmoid fails once sigma exceeds its transition width (errors 0.1-0.25 at
    sigma ~ 3-30); the coefficients are least-squares fits of the remainders on [0, 1e4]."""
    prim = P.get(op)
    a, kk = odd
    b, cc = even
    L2 = limit * limit

    def base(x):
        return sum(ai * dr.erf(ki * x) for ai, ki in zip(a, kk))

    def base2(x):
        return L2 * (1.0 - sum(bi * dr.exp(-ci * x * x) for bi, ci in zip(b, cc)))

    def mean_square(k, mu, var, params):
        s = std(var)
        mean = sum(ai * _expect_erf(k, mu, s, ki) for ai, ki in zip(a, kk))
        square = L2 * (1.0 - sum(bi * _expect_bump(k, mu, s, ci) for bi, ci in zip(b, cc)))
        # remainders f - base, f^2 - base2 by the kernel's quadrature (one pass over the nodes)
        for w, wt in zip(k.quad_nodes, k.quad_weights):
            x = mu + s * w
            fx = prim.plain(x)
            mean = mean + wt * (fx - base(x))
            square = square + wt * (fx * fx - base2(x))
        return mean, square
    mean_square.__doc__ = f"{op}: erf-mixture sigmoid rule (see sigmoid_mean_square())"
    return mean_square


# tanh: 2 + 2 terms (max error vs convolution 6e-4 / 1.4e-3 over sigma up to 1e3, all kernels);
# atan: 3 + 3 terms (4e-3 / 2e-2; its 1/x tails are the hard part)
TANH_FIT = ((0.4498482929177611, 0.54991926943841), (0.6222349098639369, 1.0948729565910693))
TANH2_FIT = ((0.5879229919148861, 0.40999685193258306), (1.331504909661512, 0.44309967730808286))
ATAN_FIT = ((0.6073049646921573, 0.6287443073601053, 0.29605666962540167),
            (1.000935642185334, 0.3634458529593302, 0.09273618454518215))
ATAN2_FIT = ((0.3823767849084115, 0.3736431790078508, 0.2354866309472398),
             (0.7395218186078277, 0.10065147081688278, 0.006491083994049928))
TANH_MEAN_SQUARE = sigmoid_mean_square("tanh", 1.0, TANH_FIT, TANH2_FIT)
ATAN_MEAN_SQUARE = sigmoid_mean_square("atan", math.pi / 2, ATAN_FIT, ATAN2_FIT)


# ---- piecewise polynomials through partial moments ------------------------------------------------
def _piece(k: Kernel, mu, s, lo, hi, c0=0.0, c1=0.0, c2=0.0):
    """E[(c0 + c1 X + c2 X^2) 1{lo <= X < hi}] for X = mu + s W; lo/hi None mean -inf/+inf."""
    inv = 1.0 / dr.maximum(s, 1e-30)
    alpha = None if lo is None else (lo - mu) * inv
    beta = None if hi is None else (hi - mu) * inv
    p, m1, m2 = k.partial_moments(alpha, beta)
    out = 0.0
    if not (isinstance(c0, float) and c0 == 0.0):
        out = out + c0 * p
    if not (isinstance(c1, float) and c1 == 0.0):
        out = out + c1 * (mu * p + s * m1)
    if not (isinstance(c2, float) and c2 == 0.0):
        out = out + c2 * (mu * mu * p + 2.0 * mu * s * m1 + s * s * m2)
    return out


def _heaviside(k, mu, var, params):
    """H: E = P(X > 0); H^2 = H."""
    m = _piece(k, mu, std(var), 0.0, None, c0=1.0)
    return m, m


def _sign(k, mu, var, params):
    """sign: E = P(X > 0) - P(X < 0); sign^2 = 1."""
    p = _piece(k, mu, std(var), 0.0, None, c0=1.0)
    return 2.0 * p - 1.0, 1.0


def _abs(k, mu, var, params):
    """|x|: E over the two linear pieces; |x|^2 = x^2 -> mu^2 + s^2."""
    s = std(var)
    m = _piece(k, mu, s, 0.0, None, c1=1.0) - _piece(k, mu, s, None, 0.0, c1=1.0)
    return m, mu * mu + var


def _fract_step(k, mu, var, params):
    """Square wave w(x) = [fract(x) > c] (or its complement [fract(x) < c]); w^2 = w, var = m (1 - m).

    sigma < 1/8: exact window sum over its edges within 8 sigma, in the local frame
    Y = r + s W: P(c-1 <= Y < 0) + P(c <= Y < 1) + P(Y >= 1 + c).
    Above, Gaussian: Fourier series w = (1 - c) + sum [a_k cos 2 pi k x + b_k sin 2 pi k x],
    a_k = -sin(2 pi k c) / (pi k), b_k = (cos(2 pi k c) - 1) / (pi k), attenuated by
    exp(-2 pi^2 k^2 s^2); box / tent: the periodic-function formulas (eqs. 17-21) with
    F_p(x) = max(x - c, 0), F_p2(x) = max(x - c, 0)^2 / 2.
    """
    c, above = params
    c = min(max(float(c), 0.0), 1.0)
    s = std(var)
    sw = dr.minimum(s, SMALL_SIGMA)
    r = mu - dr.floor(mu)
    inv = 1.0 / dr.maximum(sw, 1e-30)

    def G(x):
        return k.cdf_moments((x - r) * inv)[0]
    win = (G(0.0) - G(c - 1.0)) + (G(1.0) - G(c)) + (1.0 - G(1.0 + c))
    sl = dr.maximum(s, SMALL_SIGMA)
    if k.name == "gaussian":
        s1, c1 = dr.sincos(TWO_PI * r)
        q = dr.exp(-2.0 * math.pi ** 2 * dr.minimum(sl * sl, 10.0))
        q2 = q * q
        att, step = q, q2 * q
        sn, cs = s1, c1
        large = 1.0 - c
        for kk in range(1, FOURIER_TERMS + 1):
            ak = -math.sin(TWO_PI * kk * c) / (math.pi * kk)
            bk = (math.cos(TWO_PI * kk * c) - 1.0) / (math.pi * kk)
            large = large + att * (ak * cs + bk * sn)
            if kk < FOURIER_TERMS:
                sn, cs = sn * c1 + cs * s1, cs * c1 - sn * s1
                att, step = att * step, step * q2
    else:
        F, F2 = _periodic(lambda x: dr.maximum(x - c, 0.0), 1.0 - c,
                          lambda x: 0.5 * dr.maximum(x - c, 0.0) ** 2, 0.5 * (1.0 - c) ** 2)
        large = _compact_periodic(k, r, sl, F, F2)
    m = dr.clip(dr.select(s < SMALL_SIGMA, win, large), 0.0, 1.0)
    if not above:
        m = 1.0 - m
    return m, m * (1.0 - m)


def _clamp(k, mu, var, params):
    """clamp(x, lo, hi): three pieces lo | x | hi, each exact through partial moments."""
    lo, hi = params
    s = std(var)
    m = (_piece(k, mu, s, None, lo, c0=lo) + _piece(k, mu, s, lo, hi, c1=1.0)
         + _piece(k, mu, s, hi, None, c0=hi))
    sq = (_piece(k, mu, s, None, lo, c0=lo * lo) + _piece(k, mu, s, lo, hi, c2=1.0)
          + _piece(k, mu, s, hi, None, c0=hi * hi))
    m = dr.clip(m, lo, hi)
    return m, dr.minimum(dr.maximum(sq - m * m, 0.0), (0.5 * (hi - lo)) ** 2)


def _window_fract_floor(k, mu, s):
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


FOURIER_TERMS = 8   # exp(-2 pi^2 k^2 s^2) < 3e-9 for k > 8 at s >= 1/8


def _fourier_fract(mu, s, terms: int = FOURIER_TERMS):
    """Gaussian smoothing of fract, fract^2 and Cov(X, fract X) by Fourier series.

    fract(x) = 1/2 - sum sin(2 pi k x) / (pi k);
    fract(x)^2 = 1/3 + sum [cos(2 pi k x) / (pi k)^2 - sin(2 pi k x) / (pi k)];
    each harmonic is attenuated by q^(k^2), q = exp(-2 pi^2 s^2), and by Stein's lemma
    Cov(X, fract X) = -2 s^2 sum cos(2 pi k mu) q^(k^2). The harmonics come from one
    sincos by angle addition and the attenuations by q^((k+1)^2) = q^(k^2) q^(2k+1).
    """
    r = mu - dr.floor(mu)
    s1, c1 = dr.sincos(TWO_PI * r)
    q = dr.exp(-2.0 * math.pi ** 2 * dr.minimum(s * s, 10.0))
    q2 = q * q
    att, step = q, q2 * q
    sn, cs = s1, c1
    e1, e2, ccos = 0.5, 1.0 / 3.0, 0.0
    for kk in range(1, terms + 1):
        a_sn = att * sn
        e1 = e1 - a_sn * (1.0 / (math.pi * kk))
        e2 = e2 + att * cs * (1.0 / (math.pi * kk) ** 2) - a_sn * (1.0 / (math.pi * kk))
        ccos = ccos + att * cs
        if kk < terms:
            sn, cs = sn * c1 + cs * s1, cs * c1 - sn * s1
            att, step = att * step, step * q2
    return e1, e2, -2.0 * s * s * ccos


def _periodic(fp, fp_T, fp2, fp2_T):
    """First and second antiderivatives of a period-1 function (supplement eqs. 18-19, T = 1)."""
    def F(x):
        q = dr.floor(x)
        return q * fp_T + fp(x - q)

    def F2(x):
        q = dr.floor(x)
        return fp_T * (q * (q - 1.0) / 2.0 + (x - q) * q) + fp2_T * q + fp2(x - q)
    return F, F2


_FRACT_F, _FRACT_F2 = _periodic(lambda x: x * x / 2.0, 0.5, lambda x: x * x * x / 6.0, 1.0 / 6.0)
_FRACT2_F, _FRACT2_F2 = _periodic(lambda x: x * x * x / 3.0, 1.0 / 3.0,
                                  lambda x: x * x * x * x / 12.0, 1.0 / 12.0)


def _compact_periodic(k: Kernel, r, s, F, F2):
    """Box (eq. 20, corrected) or tent (eq. 21) convolution via antiderivatives, at r in [0, 1)."""
    if k.name == "box":
        a = k.half_width * s
        return (F(r + a) - F(r - a)) / (2.0 * a)
    b = k.half_width * s
    return (F2(r + b) - 2.0 * F2(r) + F2(r - b)) / (b * b)


def _fract_large(k, mu, s):
    if k.name == "gaussian":
        return _fourier_fract(mu, s)[:2]
    r = mu - dr.floor(mu)
    return (_compact_periodic(k, r, s, _FRACT_F, _FRACT_F2),
            _compact_periodic(k, r, s, _FRACT2_F, _FRACT2_F2))


SMALL_SIGMA = 0.125


def _fract(k, mu, var, params):
    """fract: exact window sum below sigma 1/8, Fourier / periodic antiderivatives above."""
    s = std(var)
    _, w1, w2, _, _ = _window_fract_floor(k, mu, dr.minimum(s, SMALL_SIGMA))
    l1, l2 = _fract_large(k, mu, dr.maximum(s, SMALL_SIGMA))
    small = s < SMALL_SIGMA
    e1 = dr.select(small, w1, l1)
    e2 = dr.select(small, w2, l2)
    return _var_from_square(dr.clip(e1, 0.0, 1.0), e2)


def _floor_sq_antiderivatives(y):
    """G(y) = int_0^y floor(u)^2 du and G2(y) = int_0^y G, for any real y (q = floor y, t = y - q).

    G = S(q) + q^2 t with S(q) = sum_{i<q} i^2 = (q-1) q (2q-1)/6 (valid for negative q as a
    signed sum); G2 = sum_{i<q} (S(i) + i^2/2) + S(q) t + q^2 t^2/2, where
    sum_{i<q} S(i) = (2 A3 - 3 A2 + A1)/6 with A1 = q(q-1)/2, A2 = S(q), A3 = A1^2.
    """
    q = dr.floor(y)
    t = y - q
    a1 = q * (q - 1.0) * 0.5
    a2 = (q - 1.0) * q * (2.0 * q - 1.0) / 6.0
    G = a2 + q * q * t
    G2 = (2.0 * a1 * a1 - 3.0 * a2 + a1) / 6.0 + 0.5 * a2 + a2 * t + 0.5 * q * q * t * t
    return G, G2


def _floor_sq_compact(k: Kernel, r, s):
    """E[floor(Y)^2], Y = r + s W, by Heckbert's repeated integration (box: G, tent: G2)."""
    if k.name == "box":
        a = k.half_width * s
        return (_floor_sq_antiderivatives(r + a)[0] - _floor_sq_antiderivatives(r - a)[0]) / (2.0 * a)
    b = k.half_width * s
    return (_floor_sq_antiderivatives(r + b)[1] - 2.0 * _floor_sq_antiderivatives(r)[1]
            + _floor_sq_antiderivatives(r - b)[1]) / (b * b)


def _floor(k, mu, var, params):
    """floor = x - fract: the window's exact moments below sigma 1/8. Above, in the local frame
    Y = X - m (m = floor mu, floor X = m + floor Y, Var floor X = Var floor Y):
    Gaussian: Var = s^2 + Var[fract] - 2 Cov(X, fract X) with the exact Fourier covariance
    Cov = -2 s^2 sum cos(2 pi k mu) exp(-2 pi^2 k^2 s^2) (Stein's lemma);
    box / tent: E[floor(Y)^2] from the antiderivatives of floor^2 (eqs. 20-21) and
    E[floor Y] = r - E[fract Y]."""
    s = std(var)
    m, _, _, f1, fvar = _window_fract_floor(k, mu, dr.minimum(s, SMALL_SIGMA))
    sl = dr.maximum(s, SMALL_SIGMA)
    if k.name == "gaussian":
        l1, l2, cov = _fourier_fract(mu, sl)
        large_var = dr.maximum(sl * sl + (l2 - l1 * l1) - 2.0 * cov, 0.0)
    else:
        l1, l2 = _fract_large(k, mu, sl)
        r = mu - dr.floor(mu)
        e_floor = r - l1
        large_var = dr.maximum(_floor_sq_compact(k, r, sl) - e_floor * e_floor, 0.0)
    small = s < SMALL_SIGMA
    mean = dr.select(small, m + f1, mu - l1)
    return mean, dr.select(small, fvar, large_var)


# ---- integer powers ---------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def _power_mean_coeffs(kname: str, n: int) -> tuple[float, ...]:
    from ..kernels import KERNELS
    k = KERNELS[kname]
    return tuple(math.comb(n, 2 * j) * k.even_moment(j) for j in range(n // 2 + 1))


@functools.lru_cache(maxsize=None)
def _power_var_coeffs(kname: str, n: int) -> tuple[float, ...]:
    """c_d = sum_{i+j=d} C(n,i) C(n,j) (M_d - M_i M_j), the coefficient of mu^(2n-d) s^d in Var."""
    from ..kernels import KERNELS
    k = KERNELS[kname]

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


EXPAND_MAX = 8


def _moments_recurrence(mu, var, order):
    """Gaussian raw moments E[X^i], i = 0..order: m_i = mu m_(i-1) + (i-1) var m_(i-2)."""
    m = [1.0, mu]
    for i in range(2, order + 1):
        m.append(mu * m[i - 1] + (i - 1) * var * m[i - 2])
    return m


def _int_power(k, mu, var, n: int):
    if n == 0:
        return 1.0, 0.0
    if n <= EXPAND_MAX:
        mean = _poly(_power_mean_coeffs(k.name, n), mu, var, n)
        vc = _power_var_coeffs(k.name, n)
        # sum over odd d vanishes (odd moments are 0); d = 2j: mu^(2n-2j) var^j
        v = 0.0
        for j in range(1, n + 1):
            c = vc[2 * j]
            if c != 0.0:
                e = 2 * n - 2 * j
                v = v + c * (dr.power(mu, e) if e > 0 else 1.0) * dr.power(var, j)
        return mean, dr.maximum(v, 0.0)
    if k.name == "gaussian":
        m = _moments_recurrence(mu, var, 2 * n)
    else:
        m = _compact_raw_moments(k, mu, std(var), 2 * n)
    return _var_from_square(m[n], m[2 * n])


def _compact_raw_moments(k: Kernel, mu, s, order: int):
    """Raw moments E[X^j], j = 0..order, of X = mu + s W for the box and tent kernels, as
    divided differences of x^(j+1) / (j+1) (box) or x^(j+2) / ((j+1)(j+2)) (tent):

        box  (half-width a): E[X^j] = h_j(mu - a, mu + a) / (j + 1)
        tent (half-width b): E[X^j] = 2 h_j(mu - b, mu, mu + b) / ((j + 1)(j + 2))

    h_j is the complete homogeneous symmetric polynomial (the sum of all monomials of degree j),
    built by h_j(x, y) = y h_(j-1)(x, y) + x^j and h_j(x, y, z) = h_j(x, y) + z h_(j-1)(x, y, z).
    Unlike the binomial expansion (coefficients up to 1e39 for j = 100) nothing overflows
    before the moment itself does.
    """
    h = k.half_width * s
    lo, hi = mu - h, mu + h
    h2 = [1.0]
    lo_pow = 1.0
    for j in range(1, order + 1):
        lo_pow = lo_pow * lo
        h2.append(hi * h2[-1] + lo_pow)
    if k.name == "box":
        return [h2[j] / (j + 1) for j in range(order + 1)]
    h3 = [1.0]
    for j in range(1, order + 1):
        h3.append(h2[j] + mu * h3[-1])
    return [2.0 * h3[j] / ((j + 1) * (j + 2)) for j in range(order + 1)]


def _pow(k, mu, var, params):
    """x^p: exact moments for integer p >= 0 (Hermite for the Gaussian), quadrature otherwise."""
    p = params[0]
    if float(p).is_integer() and p >= 0:
        return _int_power(k, mu, var, int(p))
    return _var_from_square(*_quad(k, lambda x: P.get("pow").plain(x, p), mu, var))


# ---- periodic and exponential ---------------------------------------------------------------------
def _charfn_1_2(k, s):
    """phi(s) and phi(2s); for the Gaussian phi(2s) = phi(s)^4 (one exp)."""
    c = k.charfn(s)
    if k.name == "gaussian":
        c2 = c * c
        return c, c2 * c2
    return c, k.charfn(2.0 * s)


def _sin(k, mu, var, params):
    """sin: sin(mu) phi(s); sin^2 = 1/2 - cos(2 mu) phi(2 s) / 2, cos 2mu = 1 - 2 sin^2 mu."""
    c, c2 = _charfn_1_2(k, std(var))
    sn = dr.sin(mu)
    return sn * c, 0.5 - 0.5 * (1.0 - 2.0 * sn * sn) * c2


def _cos(k, mu, var, params):
    """cos: cos(mu) phi(s); cos^2 = 1/2 + cos(2 mu) phi(2 s) / 2, cos 2mu = 2 cos^2 mu - 1."""
    c, c2 = _charfn_1_2(k, std(var))
    cs = dr.cos(mu)
    return cs * c, 0.5 + 0.5 * (2.0 * cs * cs - 1.0) * c2


def _exp(k, mu, var, params):
    """exp: e^mu M(s); exp^2: e^(2 mu) M(2 s) (the mean's exponent saturates at 80 like the
    plain op, the square's at 160: it overflows to inf and the variance saturates)."""
    s = std(var)
    m = dr.exp(dr.minimum(mu + dr.log(k.mgf(s)), P.EXP_MAX))
    sq = dr.exp(dr.minimum(2.0 * mu + dr.log(k.mgf(2.0 * s)), 2.0 * P.EXP_MAX))
    return m, sq


def _sinh(k, mu, var, params):
    """sinh: M(s) sinh(mu); sinh^2 = (M(2s) cosh(2 mu) - 1) / 2."""
    s = std(var)
    x = dr.clip(mu, -P.EXP_MAX / 2, P.EXP_MAX / 2)
    return k.mgf(s) * dr.sinh(x), 0.5 * (k.mgf(2.0 * s) * dr.cosh(2.0 * x) - 1.0)


def _cosh(k, mu, var, params):
    """cosh: M(s) cosh(mu); cosh^2 = (M(2s) cosh(2 mu) + 1) / 2."""
    s = std(var)
    x = dr.clip(mu, -P.EXP_MAX / 2, P.EXP_MAX / 2)
    return k.mgf(s) * dr.cosh(x), 0.5 * (k.mgf(2.0 * s) * dr.cosh(2.0 * x) + 1.0)


# ---- binary --------------------------------------------------------------------------------------
def _add(k, args, cov, params):
    a, b = args
    return a.mean + b.mean, dr.maximum(a.var + b.var + 2.0 * cov, 0.0)


def _sub(k, args, cov, params):
    a, b = args
    return a.mean - b.mean, dr.maximum(a.var + b.var - 2.0 * cov, 0.0)


def _neg(k, args, cov, params):
    return -args[0].mean, args[0].var


def _mul_moments(ma, va, mb, vb, c):
    mean = ma * mb + c
    var = ma * ma * vb + mb * mb * va + 2.0 * ma * mb * c + va * vb + c * c
    return mean, dr.maximum(var, 0.0)


def _mul(k, args, cov, params):
    a, b = args
    return _mul_moments(a.mean, a.var, b.mean, b.var, cov)


def _recip(k, mu, var):
    return _var_from_square(*_quad(k, lambda x: 1.0 / P._safe_den(x), mu, var))


def _div(k, args, cov, params):
    """a / b = a * (1/b); Cov(a, 1/b) ~ -Cov(a, b) / mu_b^2 (delta method)."""
    a, b = args
    if b.exact:
        inv = 1.0 / P._safe_den(b.mean)
        return a.mean * inv, a.var * inv * inv
    mr, vr = _recip(k, b.mean, b.var)
    c = -cov / P._safe_den(b.mean * b.mean)
    return _mul_moments(a.mean, a.var, mr, vr, c)


def _clark(a, b, cov):
    """Clark (1961): E[max], E[max^2], E[min], E[min^2] of jointly Gaussian (a, b)."""
    theta = std(a.var + b.var - 2.0 * cov)
    inv = 1.0 / dr.maximum(theta, 1e-30)
    alpha = (a.mean - b.mean) * inv
    phi, Phi = normal_pdf_cdf(alpha)
    sa2 = a.mean * a.mean + a.var
    sb2 = b.mean * b.mean + b.var
    emax = a.mean * Phi + b.mean * (1.0 - Phi) + theta * phi
    emax2 = sa2 * Phi + sb2 * (1.0 - Phi) + (a.mean + b.mean) * theta * phi
    emin = a.mean + b.mean - emax
    emin2 = sa2 * (1.0 - Phi) + sb2 * Phi - (a.mean + b.mean) * theta * phi
    return emax, emax2, emin, emin2


def _minmax(which: str):
    def rule(k, args, cov, params):
        a, b = args
        if k.name != "gaussian" and (a.exact or b.exact):
            # exact piecewise rule for a compact kernel with one constant operand c
            x, c = (b, a.mean) if a.exact else (a, b.mean)
            s = std(x.var)
            if which == "max":
                m = _piece(k, x.mean, s, None, c, c0=c) + _piece(k, x.mean, s, c, None, c1=1.0)
                sq = _piece(k, x.mean, s, None, c, c0=c * c) + _piece(k, x.mean, s, c, None, c2=1.0)
            else:
                m = _piece(k, x.mean, s, None, c, c1=1.0) + _piece(k, x.mean, s, c, None, c0=c)
                sq = _piece(k, x.mean, s, None, c, c2=1.0) + _piece(k, x.mean, s, c, None, c0=c * c)
            return _var_from_square(m, sq)
        emax, emax2, emin, emin2 = _clark(a, b, cov)
        return _var_from_square(emax, emax2) if which == "max" else _var_from_square(emin, emin2)
    rule.__doc__ = f"{which}: Clark's moments (exact for Gaussian operands), piecewise for box/tent with a constant"
    return rule


def _select(k, args, cov, params):
    """select(c, a, b) as a mixture with weight p = E[c] (c a 0/1 value)."""
    c, a, b = args
    p = dr.clip(c.mean, 0.0, 1.0)
    mean = p * a.mean + (1.0 - p) * b.mean
    square = p * (a.var + a.mean * a.mean) + (1.0 - p) * (b.var + b.mean * b.mean)
    # no NaN of an unused branch leaks: where p is exactly 0 or 1 take that branch alone
    mean = dr.select(p <= 0.0, b.mean, dr.select(p >= 1.0, a.mean, mean))
    var = dr.maximum(square - mean * mean, 0.0)
    var = dr.select(p <= 0.0, b.var, dr.select(p >= 1.0, a.var, var))
    return mean, var


def _atan_scaled(k, mu, var, c):
    """E[phi], E[phi^2] for phi = atan(Z / c), Z = (mu, var), c a nonzero constant."""
    inv = 1.0 / c
    return ATAN_MEAN_SQUARE(k, mu * inv, var * inv * inv, ())


def _atan2_exact_x(k, y, c):
    """atan2(Y, c) for a constant c, with phi = atan(Y / |c|) and s = sign(Y) (s(0) = 1):
    c > 0: theta = phi; c < 0: theta = pi s - phi, so E = pi (2 P(Y >= 0) - 1) - E phi and
    E theta^2 = pi^2 - 2 pi E|phi| + E phi^2 (E|phi| = E|Z| - E[|Z| - atan|Z|], the
    first exact, the second, C^2 at 0, by quadrature);
    c = 0: theta = (pi / 2) sign(Y)."""
    ac = dr.maximum(dr.abs(c), 1e-20)
    m_phi, sq_phi = _atan_scaled(k, y.mean, y.var, ac)
    if isinstance(c, (int, float)) and c > 1e-20:      # a folded constant: one branch only
        return _var_from_square(m_phi, sq_phi)
    p_pos = _piece(k, y.mean, std(y.var), 0.0, None, c0=1.0)
    # E|phi| = E|Z| - E[|Z| - atan|Z|]: E|Z| exact (partial moments), the remainder is C^2 at 0
    mz, vz = y.mean / ac, y.var / (ac * ac)
    sz = std(vz)
    abs_z = _piece(k, mz, sz, 0.0, None, c1=1.0) - _piece(k, mz, sz, None, 0.0, c1=1.0)
    abs_phi = abs_z - _quad(k, lambda t: dr.abs(t) - dr.atan(dr.abs(t)), mz, vz)[0]
    m_neg = math.pi * (2.0 * p_pos - 1.0) - m_phi
    sq_neg = math.pi * math.pi - 2.0 * math.pi * abs_phi + sq_phi
    m_zero = 0.5 * math.pi * (2.0 * p_pos - 1.0)
    sq_zero = 0.25 * math.pi * math.pi
    pos, zero = c > 1e-20, dr.abs(c) <= 1e-20
    mean = dr.select(pos, m_phi, dr.select(zero, m_zero, m_neg))
    square = dr.select(pos, sq_phi, dr.select(zero, sq_zero, sq_neg))
    return _var_from_square(mean, square)


def _atan2_exact_y(k, c, x):
    """atan2(c, X) for a constant c != 0: theta = sign(c) pi / 2 - atan(X / c) (smooth in X), so
    E = sign(c) pi / 2 - E phi, E theta^2 = pi^2 / 4 - sign(c) pi E phi + E phi^2;
    c = 0: theta = pi H(-X)."""
    sc = dr.select(c < 0, -1.0, 1.0)
    ac = dr.maximum(dr.abs(c), 1e-20)
    m_phi, sq_phi = _atan_scaled(k, x.mean, x.var, sc * ac)
    p_neg = _piece(k, x.mean, std(x.var), None, 0.0, c0=1.0)
    zero = dr.abs(c) <= 1e-20
    mean = dr.select(zero, math.pi * p_neg, sc * (0.5 * math.pi) - m_phi)
    square = dr.select(zero, math.pi * math.pi * p_neg,
                       0.25 * math.pi * math.pi - sc * math.pi * m_phi + sq_phi)
    return _var_from_square(mean, square)


def _atan2(k, args, cov, params):
    """atan2(y, x): with one constant operand, reduced to the atan rule and exact step terms;
    two varying operands: 3x3 kernel quadrature over the correlated pair."""
    y, x = args
    if x.exact and not y.exact:
        return _atan2_exact_x(k, y, x.mean)
    if y.exact and not x.exact:
        return _atan2_exact_y(k, y.mean, x)
    return _var_from_square(*_quad2(k, dr.atan2, y, x, cov))


TABLE: dict[str, dict] = {
    "neg": all_kernels(_neg),
    "add": all_kernels(_add),
    "sub": all_kernels(_sub),
    "mul": all_kernels(_mul),
    "div": all_kernels(_div),
    "pow": all_kernels(unary_mv(_pow)),
    "sin": all_kernels(unary(_sin)),
    "cos": all_kernels(unary(_cos)),
    "tan": all_kernels(quadrature("tan")),
    "asin": all_kernels(quadrature("asin")),
    "acos": all_kernels(quadrature("acos")),
    "atan": all_kernels(unary(ATAN_MEAN_SQUARE)),
    "atan2": all_kernels(_atan2),
    "sinh": all_kernels(unary(_sinh)),
    "cosh": all_kernels(unary(_cosh)),
    "tanh": all_kernels(unary(TANH_MEAN_SQUARE)),
    "exp": all_kernels(unary(_exp)),
    "log": all_kernels(quadrature("log")),
    "sqrt": all_kernels(quadrature("sqrt")),
    "abs": all_kernels(unary(_abs)),
    "sign": all_kernels(unary(_sign)),
    "heaviside": all_kernels(unary(_heaviside)),
    "floor": all_kernels(unary_mv(_floor)),
    "fract": all_kernels(unary_mv(_fract)),
    "clamp": all_kernels(unary_mv(_clamp)),
    "fract_step": all_kernels(unary_mv(_fract_step)),
    "min": all_kernels(_minmax("min")),
    "max": all_kernels(_minmax("max")),
    "select": all_kernels(_select),
}

# Rules marked approximate (not exact convolutions); the tests use looser tolerances for them.
APPROXIMATE: dict[str, str] = {
    "tan": "quadrature", "asin": "quadrature", "acos": "quadrature",
    "atan": "erf-mixture fit + quadrature of the remainder (4e-3 mean, 2e-2 square)",
    "tanh": "erf-mixture fit + quadrature of the remainder (6e-4 mean, 1.4e-3 square)",
    "log": "quadrature", "sqrt": "quadrature",
    "atan2": "one constant operand: the atan rule (+ E|atan|, C^2 remainder by quadrature); two: quadrature 3x3",
    "div": "quadrature of 1/b, delta-method covariance",
    "pow": "quadrature for negative / fractional exponents",
    "min": "Clark: exact for jointly Gaussian operands only",
    "max": "Clark: exact for jointly Gaussian operands only",
    "select": "assumes the condition independent of the branches",
}

_ = np  # numpy is used by the kernels' quadrature set-up
