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
  moment of order 2n (compact kernels) so no coefficient overflows float32.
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
- tan, asin, acos, atan, tanh, log, sqrt, fractional/negative powers, atan2: no closed form
  under these kernels; kernel quadrature (8-point Gauss-Hermite / Gauss-Legendre, 3x3 for atan2),
  exact for polynomials of degree 15 (3x3: 5), with sigma limited near singularities.
"""

from __future__ import annotations

import functools
import math

import drjit as dr
import numpy as np

from .. import primitives as P
from ..kernels import GAUSSIAN, Kernel

TWO_PI = 2.0 * math.pi


def std(var):
    return dr.sqrt(dr.maximum(var, 0.0))


def _var_from_square(mean, square):
    return mean, dr.maximum(square - mean * mean, 0.0)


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


def _window_fract_floor(k, mu, s):
    """Exact E[fract], E[fract^2], E[floor - m], Var[floor] over 5 unit pieces around mu = m + r."""
    m = dr.floor(mu)
    r = mu - m
    e1 = e2 = f1 = f2 = 0.0
    for j in range(-2, 3):
        # on [j, j+1) in the local frame Y = r + sW: fract = Y - j, floor = j
        c = r - j
        inv = 1.0 / dr.maximum(s, 1e-30)
        p, m1, m2 = k.partial_moments((j - r) * inv, (j + 1 - r) * inv)
        e1 = e1 + c * p + s * m1
        e2 = e2 + c * c * p + 2.0 * c * s * m1 + s * s * m2
        if j != 0:
            f1 = f1 + j * p
            f2 = f2 + (j * j) * p
    return m, e1, e2, f1, dr.maximum(f2 - f1 * f1, 0.0)


def _fourier_fract(mu, s, charfn, terms: int = 4):
    """Fourier smoothing of fract and fract^2 (any symmetric kernel with char. fn ``charfn``).

    fract(x) = 1/2 - sum sin(2 pi k x) / (pi k);
    fract(x)^2 = 1/3 + sum [cos(2 pi k x) / (pi k)^2 - sin(2 pi k x) / (pi k)].
    """
    r = mu - dr.floor(mu)
    e1 = 0.5
    e2 = 1.0 / 3.0
    for kk in range(1, terms + 1):
        att = charfn(TWO_PI * kk * s)
        sn = dr.sin(TWO_PI * kk * r)
        cs = dr.cos(TWO_PI * kk * r)
        e1 = e1 - att * sn / (math.pi * kk)
        e2 = e2 + att * (cs / (math.pi * kk) ** 2 - sn / (math.pi * kk))
    return e1, e2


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
        return _fourier_fract(mu, s, k.charfn)
    r = mu - dr.floor(mu)
    return (_compact_periodic(k, r, s, _FRACT_F, _FRACT_F2),
            _compact_periodic(k, r, s, _FRACT2_F, _FRACT2_F2))


SMALL_SIGMA = 0.25


def _fract(k, mu, var, params):
    """fract: exact window sum below sigma 1/4, Fourier / periodic antiderivatives above."""
    s = std(var)
    _, w1, w2, _, _ = _window_fract_floor(k, mu, dr.minimum(s, SMALL_SIGMA))
    l1, l2 = _fract_large(k, mu, dr.maximum(s, SMALL_SIGMA))
    small = s < SMALL_SIGMA
    e1 = dr.select(small, w1, l1)
    e2 = dr.select(small, w2, l2)
    return _var_from_square(dr.clip(e1, 0.0, 1.0), e2)


def _floor(k, mu, var, params):
    """floor = x - fract: the window's exact variance below sigma 1/4; above,
    Var = s^2 + Var[fract] - 2 Cov(X, fract X) with the Gaussian Fourier covariance
    Cov = -2 s^2 sum cos(2 pi k mu) exp(-2 pi^2 k^2 s^2) (an approximation for box/tent)."""
    s = std(var)
    m, _, _, f1, fvar = _window_fract_floor(k, mu, dr.minimum(s, SMALL_SIGMA))
    sl = dr.maximum(s, SMALL_SIGMA)
    l1, l2 = _fract_large(k, mu, sl)
    cov = 0.0
    for kk in range(1, 5):
        cov = cov - 2.0 * sl * sl * dr.cos(TWO_PI * kk * mu) * GAUSSIAN.charfn(TWO_PI * kk * sl)
    large_var = dr.maximum(sl * sl + (l2 - l1 * l1) - 2.0 * cov, 0.0)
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


def _poly(coeffs, mu, s2, n, step):
    """sum_j coeffs[j] mu^(n - step j) (s2)^j (positive powers built by repeated multiplication)."""
    out = 0.0
    for j, c in enumerate(coeffs):
        if c == 0.0:
            continue
        e = n - step * j
        term = c * (dr.power(mu, e) if e > 0 else 1.0)
        if j > 0:
            term = term * dr.power(s2, j) if step == 2 else term * dr.power(s2, j)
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
        mean = _poly(_power_mean_coeffs(k.name, n), mu, var, n, 2)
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
        return m[n], dr.maximum(m[2 * n] - m[n] * m[n], 0.0)
    mean = _poly(_power_mean_coeffs(k.name, n), mu, var, n, 2)
    square = _poly(_power_mean_coeffs(k.name, 2 * n), mu, var, 2 * n, 2)
    return mean, dr.maximum(square - mean * mean, 0.0)


def _pow(k, mu, var, params):
    """x^p: exact moments for integer p >= 0 (Hermite for the Gaussian), quadrature otherwise."""
    p = params[0]
    if float(p).is_integer() and p >= 0:
        return _int_power(k, mu, var, int(p))
    return _var_from_square(*_quad(k, lambda x: P.get("pow").plain(x, p), mu, var))


# ---- periodic and exponential ---------------------------------------------------------------------
def _sin(k, mu, var, params):
    """sin: sin(mu) phi(s); sin^2 = 1/2 - cos(2 mu) phi(2 s) / 2."""
    s = std(var)
    return dr.sin(mu) * k.charfn(s), 0.5 - 0.5 * dr.cos(2.0 * mu) * k.charfn(2.0 * s)


def _cos(k, mu, var, params):
    """cos: cos(mu) phi(s); cos^2 = 1/2 + cos(2 mu) phi(2 s) / 2."""
    s = std(var)
    return dr.cos(mu) * k.charfn(s), 0.5 + 0.5 * dr.cos(2.0 * mu) * k.charfn(2.0 * s)


def _exp(k, mu, var, params):
    """exp: e^mu M(s); exp^2: e^(2 mu) M(2 s) (exponents saturate at 80)."""
    s = std(var)
    m = dr.exp(dr.minimum(mu + dr.log(k.mgf(s)), P.EXP_MAX))
    sq = dr.exp(dr.minimum(2.0 * mu + dr.log(k.mgf(2.0 * s)), P.EXP_MAX))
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
    phi = dr.exp(-0.5 * dr.minimum(alpha * alpha, 200.0)) * 0.3989422804014327
    Phi = 0.5 * (1.0 + dr.erf(alpha * 0.7071067811865476))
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


def _atan2(k, args, cov, params):
    """atan2(y, x): 3x3 kernel quadrature over the correlated pair."""
    y, x = args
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
    "atan": all_kernels(quadrature("atan")),
    "atan2": all_kernels(_atan2),
    "sinh": all_kernels(unary(_sinh)),
    "cosh": all_kernels(unary(_cosh)),
    "tanh": all_kernels(quadrature("tanh")),
    "exp": all_kernels(unary(_exp)),
    "log": all_kernels(quadrature("log")),
    "sqrt": all_kernels(quadrature("sqrt")),
    "abs": all_kernels(unary(_abs)),
    "sign": all_kernels(unary(_sign)),
    "heaviside": all_kernels(unary(_heaviside)),
    "floor": all_kernels(unary_mv(_floor)),
    "fract": all_kernels(unary_mv(_fract)),
    "min": all_kernels(_minmax("min")),
    "max": all_kernels(_minmax("max")),
    "select": all_kernels(_select),
}

# Rules marked approximate (not exact convolutions); the tests use looser tolerances for them.
APPROXIMATE: dict[str, str] = {
    "tan": "quadrature", "asin": "quadrature", "acos": "quadrature", "atan": "quadrature",
    "tanh": "quadrature", "log": "quadrature", "sqrt": "quadrature", "atan2": "quadrature 3x3",
    "div": "quadrature of 1/b, delta-method covariance",
    "pow": "quadrature for negative / fractional exponents",
    "floor": "variance above sigma 1/4 uses the Gaussian covariance for box/tent",
    "min": "Clark: exact for jointly Gaussian operands only",
    "max": "Clark: exact for jointly Gaussian operands only",
    "select": "assumes the condition independent of the branches",
}

_ = np  # numpy is used by the kernels' quadrature set-up
