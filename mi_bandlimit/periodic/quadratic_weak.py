"""The quadratic phase's series where the curvature is weak: first order in S A, recurrences in k.

For the term (k, n) of :mod:`.quadratic`'s double series (w = 2 pi k, v = w l + n g, P = S A),
the exact factor det(I - 2i w P)^(-1/2) exp(-v^T (I - 2i w P)^(-1) S v / 2) is, to first order
in P (second order in the determinant's logarithm),

    exp(i w tr P - w^2 tr(P^2)) exp(-v^T S v / 2 - i w v^T S A S v),

the Taylor series -log det(I - Z) / 2 = tr Z / 2 + tr Z^2 / 4 + ... and (I - Z)^(-1) = I + Z + ...
(Z = 2i w P; every neglected term carries (w lambda)^2, lambda the eigenvalues of P, and
|x e^{-x/2}| <= 2 / e bounds the quadratic form's share). Its logarithm is then a polynomial in
k and n: with r = p0 - round(p0), the moments s_xy = x^T S y and a_xy = x^T S A S y,

    C0(k) = -w^2 (tr P^2 + s_ll / 2) + i (w (r + tr P) - w^3 a_ll)          (n^0)
    C1(k) = -w s_lg + i (theta - 2 w^2 a_lg)                                   (n^1)
    C2(k) = -s_gg / 2 - i w a_gg                                               (n^2),

so e^{C0}, e^{+-C1}, e^{C2} at k = 1..K follow from a few exponentials at k = 1 by finite
differences (d multiplications per step for a polynomial of degree d), in place of the exact
form's 3 exp, 3 sincos, divisions and square roots per harmonic; the sum over n is the exact
form's recurrence. :func:`weak` is the per-lane gate: (2 pi K)^2 tr P^2 <= :data:`WEAK`^2
(so 2 pi K |lambda| <= WEAK), and 2 pi K |s_lg| within the step cap (no float32 overflow)."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

from . import quadratic     # the phase's footprint maths (this module is imported from it)
from .quadratic_sum import bessel_sum, cmul

TWO_PI = 2.0 * math.pi
WEAK = 0.05           # largest 2 pi K |lambda(S A)| of the first-order form (K the last harmonic)


def _differences(degree: int) -> np.ndarray:
    """D[j, m] = (Delta^j k^m)(1), the j-th forward difference of k^m at k = 1 (host integers)."""
    ks = np.arange(1, degree + 2, dtype=float)
    D = np.zeros((degree + 1, degree + 1))
    for m in range(degree + 1):
        vals = ks ** m
        for j in range(degree + 1):
            D[j, m] = vals[0]
            vals = np.diff(vals)
    return D


def _power(powers: dict, base, mul, m: int, e: int):
    """base^e by squaring, memoised in ``powers[m, e]`` (an iterative binary ladder)."""
    chain = []
    while e > 1 and (m, e) not in powers:
        chain.append(e)
        e = e // 2 if e % 2 == 0 else e - 1
    if (m, e) not in powers:
        powers[m, e] = base                  # e == 1 here
    for k in reversed(chain):
        prev = k // 2 if k % 2 == 0 else k - 1
        p = powers[m, prev]
        powers[m, k] = mul(p, p) if k % 2 == 0 else mul(p, base)
    return powers[m, chain[0]] if chain else powers[m, e]


def _starts(coefs: list, base, mul, one, known: dict | None = None) -> list:
    """e^{D_j}, D_j the forward differences at k = 1 of P(k) = sum_m coefs[m] k^m, as products
    prod_m base(c_m)^(Delta^j k^m)(1): one ``base`` per nonzero coefficient (``known[m]``: base(c_m)
    already computed), then integer powers (at most 12 for a cubic) by squaring with ``mul`` (a
    coefficient may be 0.0)."""
    D = _differences(len(coefs) - 1)
    known = known or {}
    bases = {m: known[m] if m in known else base(c) for m, c in enumerate(coefs)
             if not (isinstance(c, float) and c == 0.0)}
    # No recursive closure here: a self-referencing function keeps its arrays alive until the
    # cyclic garbage collector frees them, which may happen inside a later frozen render (abort).
    powers: dict = {}
    for m in bases:
        for e in sorted({int(D[j, m]) for j in range(len(coefs)) if D[j, m] != 0.0}):
            _power(powers, bases[m], mul, m, e)
    out = []
    for j in range(len(coefs)):
        value = one
        for m in bases:
            if D[j, m] != 0.0:
                factor = powers[m, int(D[j, m])]
                value = factor if value is one else mul(value, factor)
        out.append(value)
    return out


def _rotation(x) -> tuple:
    s, c = dr.sincos(x)
    return c, s


def rotations(coefs: list, kmax: int, known: dict | None = None) -> list:
    """[(cos, sin) of sum_m coefs[m] k^m for k = 1..kmax] by finite differences: one sincos per
    nonzero coefficient, the differences' starts by powers, then deg multiplications per step
    (each a unit complex number; ``known[m]``: (cos, sin) of coefs[m] already computed)."""
    state = _starts(coefs, _rotation, cmul, (1.0, 0.0), known)
    out = []
    for _ in range(kmax):
        out.append(state[0])
        state = [cmul(a, b) for a, b in zip(state, state[1:])] + state[-1:]
    return out


def magnitudes(coefs: list, kmax: int, base=dr.exp) -> list:
    """[exp(sum_m coefs[m] k^m) for k = 1..kmax] by finite differences (real; one ``base`` =
    exp per nonzero coefficient)."""
    state = _starts(coefs, base, lambda a, b: a * b, 1.0)
    out = []
    for _ in range(kmax):
        out.append(state[0])
        state = [a * b for a, b in zip(state, state[1:])] + state[-1:]
    return out


def weak(fp, kmax: int, step_cap: float):
    """Lanes where the first-order form holds: (2 pi K)^2 tr((S A)^2) <= WEAK^2 and the
    magnitude of e^{+-C1(K)}, e^{2 pi K |s_lg|}, below e^{step_cap}."""
    wk = TWO_PI * kmax
    ok = (wk * wk) * (0.5 * quadratic.curvature_variance(fp)) <= WEAK * WEAK
    if fp.beta:
        ok = ok & (wk * abs(quadratic._quad(fp.S, fp.l, fp.g)) <= step_cap)
    return ok


def weak_moments(qf, fp, sin_parts=None):
    """(E h, Var h) by the first-order form of the module docstring (lanes of :func:`weak`).
    ``sin_parts``: :func:`.quadratic.sinusoid` of ``fp`` where already computed (e^{-s_gg / 2},
    cos theta, sin theta)."""
    P = quadratic._sa(fp)
    (s00, s01, s11) = fp.S
    trP = P[0] + P[3]
    tr2 = 0.5 * quadratic.curvature_variance(fp)
    SAS = (P[0] * s00 + P[1] * s01, P[0] * s01 + P[1] * s11, P[2] * s01 + P[3] * s11)
    l, g = fp.l, fp.g
    r = fp.p0 - dr.round(fp.p0)
    u = TWO_PI
    kmax = max(h[0] for h in qf.harmonics) if qf.harmonics else 0
    # e^{C0(k)}: magnitude e^{-k^2 u^2 (tr2 + s_ll / 2)}, phase k u (r + trP) - k^3 u^3 a_ll
    mag0 = magnitudes([0.0, 0.0, -(u * u) * (tr2 + 0.5 * quadratic._quad(fp.S, l, l))], kmax)
    rot0 = rotations([0.0, u * (r + trP), 0.0, -(u ** 3) * quadratic._quad(SAS, l, l)], kmax)
    nmax_any = any(h[1] for h in qf.harmonics)
    if nmax_any:
        slg, sgg = quadratic._quad(fp.S, l, g), quadratic._quad(fp.S, g, g)
        mag1 = magnitudes([0.0, -u * slg], kmax)          # |e^{C1}|, and its inverse
        inv1 = magnitudes([0.0, -u * slg], kmax, base=lambda x: dr.rcp(dr.exp(x)))
        mag2, known = (dr.exp(-0.5 * sgg), None) if sin_parts is None else (sin_parts[0],
                                                                            {0: sin_parts[1:]})
        rot1 = rotations([fp.theta, 0.0, -2.0 * u * u * quadratic._quad(SAS, l, g)], kmax, known)
        rot2 = rotations([0.0, -u * quadratic._quad(SAS, g, g)], kmax)
    m1 = float(qf.fit.coef[0].real)
    m2 = float(qf.fit.coef_sq[0].real)
    for k, nmax, Js, ck, c2k in qf.harmonics:
        j = k - 1
        f0 = (mag0[j] * rot0[j][0], mag0[j] * rot0[j][1])
        steps, q = (), None
        if nmax:
            r2 = (mag2 * rot2[j][0], mag2 * rot2[j][1])                     # e^{C2}
            q = cmul(r2, r2)
            steps = (cmul(r2, (mag1[j] * rot1[j][0], mag1[j] * rot1[j][1])),   # e^{C1 + C2}
                     cmul(r2, (inv1[j] * rot1[j][0], -inv1[j] * rot1[j][1])))  # e^{-C1 + C2}
        acc = bessel_sum(f0, steps, q, Js, nmax)
        m1 = m1 + 2.0 * (ck.real * acc[0] - ck.imag * acc[1])
        m2 = m2 + 2.0 * (c2k.real * acc[0] - c2k.imag * acc[1])
    return m1, dr.maximum(m2 - m1 * m1, 0.0)
