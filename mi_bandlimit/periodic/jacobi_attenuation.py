"""The Jacobi-Anger series' attenuations by recurrences (four exponentials instead of one per term).

Term (k, n) of :func:`.jacobi.series_moments` is attenuated by

    a(k, n) = exp(-(k^2 P + k n Q + n^2 R) / 2),  P = (2 pi)^2 vX, Q = 4 pi g cXY, R = g^2 vY

(the variance of 2 pi k X + n g Y). With e_P = e^{-P/2}, e_Q = e^{-Q/2}, e_R = e^{-R/2}:
a(k, 0) = e_P^(k^2) (each k times e_P^(2k + 1)), and along n
a(k, n +- 1) = a(k, n) e_Q^(+-k) e_R^(2 |n| + 1), the step times e_R^2 after each use.

Each a(k, n) <= 1 (a variance), and along n it rises to its ridge and falls after it, so the
products stay within float32 where a(k, 0) does: :func:`in_range` is the per-lane condition,
K^2 P / 2 and K |Q| / 2 at most :data:`CAP` (K the largest k). Elsewhere a(k, 0) would underflow
while a(k, n) near the ridge is not small (X and Y strongly correlated), and the terms take one
exponential each (the caller's choice, :func:`.branch.choose`)."""

from __future__ import annotations

import drjit as dr

from ..kernels import TWO_PI

CAP = 80.0            # largest exponent magnitude of a recurrence's start (float32: e^-87)


def _pqr(g: float, vx, vy, cxy) -> tuple:
    return TWO_PI ** 2 * vx, 2.0 * TWO_PI * g * cxy, g ** 2 * vy


def in_range(jfs: list, vx, vy, cxy):
    """Lanes where :func:`table` holds: K^2 P / 2 <= CAP and K |Q| / 2 <= CAP."""
    kmax = max(jf.kmax for jf in jfs)
    P, Q, _ = _pqr(jfs[0].phase.g, vx, vy, cxy)
    return (0.5 * kmax * kmax * P <= CAP) & (0.5 * kmax * dr.abs(Q) <= CAP)


def table(jfs: list, vx, vy, cxy) -> dict:
    """{(base, "att", k, n): a(k, n)} for every term of the regions ``jfs`` (one phase; the keys
    of :func:`.jacobi.series_moments`'s shared attenuations)."""
    ph = jfs[0].phase
    base = (ph.xs, ph.y, ph.g)
    rows: dict = {}
    for jf in jfs:
        for k, n, *_ in jf.terms:
            lo, hi = rows.get(k, (0, 0))
            rows[k] = (min(lo, n), max(hi, n))
    P, Q, R = _pqr(ph.g, vx, vy, cxy)
    e_p, e_q, e_qi, e_r = dr.exp(-0.5 * P), dr.exp(-0.5 * Q), dr.exp(0.5 * Q), dr.exp(-0.5 * R)
    e_p2, e_r2 = e_p * e_p, e_r * e_r
    out = {}
    a0, grow, rho, rho_i = 1.0, e_p, 1.0, 1.0
    for k in range(1, max(rows, default=0) + 1):
        a0, grow = a0 * grow, grow * e_p2          # e_P^(k^2)
        rho, rho_i = rho * e_q, rho_i * e_qi       # e_Q^(+-k)
        if k not in rows:
            continue
        lo, hi = rows[k]
        out[(base, "att", k, 0)] = a0
        for sign, first, top in ((1, rho, hi), (-1, rho_i, -lo)):
            a, step = a0, first * e_r
            for n in range(1, top + 1):
                a = a * step
                out[(base, "att", k, sign * n)] = a
                step = step * e_r2
    return out
