"""Two-operand rules: add, sub, neg, mul, div, min, max, select, atan2.

- add / sub: exact for any joint distribution given the covariance c.
- mul: E = mu_a mu_b + c; V = mu_a^2 v_b + mu_b^2 v_a + 2 mu_a mu_b c + v_a v_b + c^2
  (exact for jointly Gaussian operands).
- div: a * (1/b) with Cov(a, 1/b) ~ -c / mu_b^2 (delta method); 1/b by quadrature with sigma
  limited (sec. 4.4).
- min / max: one constant operand, two exact pieces under every kernel; two varying ones,
  Clark (1961), exact for jointly Gaussian operands.
- select(c, a, b), c a 0/1 value: a mixture with weight p = E[c]:
  E = p mu_a + (1-p) mu_b, E[f^2] = p (v_a + mu_a^2) + (1-p)(v_b + mu_b^2).
- atan2: one constant operand, the atan rule plus exact step terms; two, 3 x 3 quadrature.
"""

from __future__ import annotations

import math

import drjit as dr

from .. import primitives as P
from ..kernels import Kernel, normal_pdf_cdf
from .base import std, var_from_square
from .piecewise import minmax_with_constant, piece
from .quadrature import quad, quad2
from .transcendental import ATAN_MEAN_SQUARE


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
    return var_from_square(*quad(k, lambda x: 1.0 / P._safe_den(x), mu, var))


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
    def rule(k: Kernel, args, cov, params):
        a, b = args
        if a.exact or b.exact:
            x, c = (b, a.mean) if a.exact else (a, b.mean)
            return minmax_with_constant(which, k, x, c)
        emax, emax2, emin, emin2 = _clark(a, b, cov)
        return var_from_square(emax, emax2) if which == "max" else var_from_square(emin, emin2)
    rule.__doc__ = f"{which}: exact pieces with a constant operand, else Clark's moments"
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
        return var_from_square(m_phi, sq_phi)
    p_pos = piece(k, y.mean, std(y.var), 0.0, None, c0=1.0)
    mz, vz = y.mean / ac, y.var / (ac * ac)
    sz = std(vz)
    abs_z = piece(k, mz, sz, 0.0, None, c1=1.0) - piece(k, mz, sz, None, 0.0, c1=1.0)
    abs_phi = abs_z - quad(k, lambda t: dr.abs(t) - dr.atan(dr.abs(t)), mz, vz)[0]
    m_neg = math.pi * (2.0 * p_pos - 1.0) - m_phi
    sq_neg = math.pi * math.pi - 2.0 * math.pi * abs_phi + sq_phi
    m_zero = 0.5 * math.pi * (2.0 * p_pos - 1.0)
    sq_zero = 0.25 * math.pi * math.pi
    pos, zero = c > 1e-20, dr.abs(c) <= 1e-20
    mean = dr.select(pos, m_phi, dr.select(zero, m_zero, m_neg))
    square = dr.select(pos, sq_phi, dr.select(zero, sq_zero, sq_neg))
    return var_from_square(mean, square)


def _atan2_exact_y(k, c, x):
    """atan2(c, X) for a constant c != 0: theta = sign(c) pi / 2 - atan(X / c) (smooth in X), so
    E = sign(c) pi / 2 - E phi, E theta^2 = pi^2 / 4 - sign(c) pi E phi + E phi^2;
    c = 0: theta = pi H(-X)."""
    sc = dr.select(c < 0, -1.0, 1.0)
    ac = dr.maximum(dr.abs(c), 1e-20)
    m_phi, sq_phi = _atan_scaled(k, x.mean, x.var, sc * ac)
    p_neg = piece(k, x.mean, std(x.var), None, 0.0, c0=1.0)
    zero = dr.abs(c) <= 1e-20
    mean = dr.select(zero, math.pi * p_neg, sc * (0.5 * math.pi) - m_phi)
    square = dr.select(zero, math.pi * math.pi * p_neg,
                       0.25 * math.pi * math.pi - sc * math.pi * m_phi + sq_phi)
    return var_from_square(mean, square)


def _atan2(k, args, cov, params):
    """atan2(y, x): with one constant operand, reduced to the atan rule and exact step terms;
    two varying operands: 3x3 kernel quadrature over the correlated pair."""
    y, x = args
    if x.exact and not y.exact:
        return _atan2_exact_x(k, y, x.mean)
    if y.exact and not x.exact:
        return _atan2_exact_y(k, y.mean, x)
    return var_from_square(*quad2(k, dr.atan2, y, x, cov))


ADD, SUB, NEG, MUL, DIV, SELECT, ATAN2 = _add, _sub, _neg, _mul, _div, _select, _atan2
MIN, MAX = _minmax("min"), _minmax("max")
