"""The quadratic phase's sum over the Bessel order n for one harmonic, and a per-packet skip of
its parts (the term n = 0, the side n > 0, the side n < 0) where they are negligible on every lane.

Term (k, n) of :mod:`.quadratic`'s double series, w = 2 pi k, v = w l + n g, is c_k J_n(w beta)
times det(I - 2i w S A)^(-1/2) exp(-v^T (I - 2i w S A)^(-1) S v / 2) times a unit phase. With M =
S^(1/2) A S^(1/2), Re (I - 2i w M)^(-1) = (I + 4 w^2 M^2)^(-1) >= I / (1 + 4 w^2 tr((S A)^2)) and
|det|^(-1/2) <= 1, so the term is at most

    |c_k J_n| exp(-Q(n) / (2 D)),   Q(n) = v^T S v = w^2 Var(l.y | g.y) + s_gg (n - n*)^2,

D = 1 + 4 w^2 tr((S A)^2), n* = -w s_lg / s_gg (s_xy = x^T S y), Q(0) = w^2 s_ll. Over one
side, n = +-1..nmax, Q is smallest at n* clamped to the side's range, so the side sums below
max(|c_k|, |c2_k|) sum_{n >= 1} |J_n| exp(-Q_min / (2 D)) (the mean's and the second moment's
share: 2 Re c z). :func:`parts_needed` is where a part's bound is at least
:data:`PART_TOL` (no exponential: Q against 2 D log(top / tol)); a harmonic none of whose parts
is needed moves the moments by less than :data:`HARMONIC_TOL` (:mod:`.quadratic` skips the
harmonic, or both sides with their set-up, in a packet where no lane needs them)."""

from __future__ import annotations

import math

import drjit as dr


HARMONIC_TOL = 1e-5  # a packet skips a harmonic whose terms sum below this on every lane
PART_TOL = HARMONIC_TOL / 3.0      # each of its three parts (n = 0, n > 0, n < 0)


def cmul(a: tuple, b: tuple) -> tuple:
    """(a0 + i a1) (b0 + i b1), two fused multiply-adds."""
    return dr.fma(a[0], b[0], -(a[1] * b[1])), dr.fma(a[0], b[1], a[1] * b[0])


def parts_needed(k: int, nmax: int, Js: tuple, ck: complex, c2k: complex, sll, spread, slope,
                 sgg, den=1.0) -> tuple:
    """(n = 0 needed, n > 0 side needed, n < 0 side needed) per lane by the bound of the module
    docstring (False where no lane can need it): ``sll`` = l^T S l, ``spread`` = Var(l.y | g.y),
    ``slope`` = s_lg / s_gg, ``sgg`` = g^T S g, ``den`` = D."""
    w = 2.0 * math.pi * k
    c = 2.0 * max(abs(ck), abs(c2k))

    def below(top: float, q):
        return False if top < PART_TOL else q < 2.0 * math.log(top / PART_TOL) * den
    out = [below(c * abs(Js[nmax]), (w * w) * sll)]
    top = c * sum(abs(j) for j in Js[nmax + 1:])
    base = (w * w) * dr.maximum(spread, 0.0)
    for sign in (1, -1):
        if nmax == 0:
            out.append(False)
            continue
        nstar = -sign * w * slope
        gap = nstar - dr.clip(nstar, 1.0, float(nmax))
        out.append(below(top, base + sgg * gap * gap))
    return tuple(out)


def any_of(masks: tuple):
    """The lanes where one of ``masks`` holds (False where each is False)."""
    out = False
    for m in masks:
        if m is not False:
            out = m if out is False else out | m
    return out


def bessel_sum(f0: tuple, steps: tuple, q: tuple | None, Js: tuple, nmax: int) -> tuple:
    """sum_{|n| <= nmax} J_n f_n, f_0 = ``f0``, f_{+-n} = f_{+-(n-1)} s_{+-}, the steps ``steps`` =
    (s_+, s_-) each multiplied by ``q`` after use (the exponent quadratic in n); the two sides
    advance in turn over n (two independent chains side by side, which the compiled kernel
    overlaps; docs/cost.md, sin_quadratic round 9)."""
    acc = (Js[nmax] * f0[0], Js[nmax] * f0[1])
    fs, st = [f0, f0], list(steps)
    for n in range(1, nmax + 1):
        for i, sign in enumerate((1, -1)):
            fs[i] = cmul(fs[i], st[i])
            jn = Js[nmax + sign * n]
            acc = (dr.fma(jn, fs[i][0], acc[0]), dr.fma(jn, fs[i][1], acc[1]))
        if n < nmax:
            st = [cmul(x, q) for x in st]
    return acc
