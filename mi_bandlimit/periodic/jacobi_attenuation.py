"""The Jacobi-Anger series' attenuations by recurrences (four exponentials instead of one per term).

Term (k, n) of :func:`.jacobi.series_moments` is attenuated by

    a(k, n) = exp(-(k^2 P + k n Q + n^2 R) / 2),  P = (2 pi)^2 vX, Q = 4 pi g cXY, R = g^2 vY

(the variance of 2 pi k X + n g Y). With e_P = e^{-P/2}, e_Q = e^{-Q/2}, e_R = e^{-R/2}:
a(k, 0) = e_P^(k^2) (each k times e_P^(2k + 1)), and along n
a(k, n +- 1) = a(k, n) e_Q^(+-k) e_R^(2 |n| + 1), the step times e_R^2 after each use.

Each a(k, n) <= 1 (a variance), and along n it rises to its ridge and falls after it, so the
products stay within float32 where a(k, 0) does: :func:`in_range` is the per-lane condition,
K^2 P / 2 and K |Q| / 2 at most :data:`CAP` (K the largest k). Elsewhere a(k, 0) would underflow
while a(k, n) near the ridge is not small (X and Y strongly correlated), and :func:`rows` gives
the attenuations row by row (the caller's choice, :func:`.branch.choose`): each row k is

* left out (zeros) where it is negligible: a(k, n) <= A_k = e^{-k^2 P_perp / 2} for every n, with
  P_perp = P - Q^2 / 4R = (2 pi)^2 Var(X | Y) (the row's ridge), and A_k times the row's summed
  coefficients below :data:`ROW_TOL`;
* by the recurrence along n where k^2 P / 2 <= CAP, its first steps a(k, +-1) / a(k, 0) by their
  own exponentials (<= e^CAP, since a(k, +-1) <= 1): three exponentials for the row;
* one exponential per term elsewhere;

one :func:`.branch.choose` each, per SIMD packet (docs/cost.md, "zigzag, round 9")."""

from __future__ import annotations

import drjit as dr

import math

from ..kernels import TWO_PI
from .branch import choose

CAP = 80.0            # largest exponent magnitude of a recurrence's start (float32: e^-87)
ROW_TOL = 1e-7        # a row whose terms sum below this (bound) is left out by :func:`rows`


def _pqr(g: float, vx, vy, cxy) -> tuple:
    return TWO_PI ** 2 * vx, 2.0 * TWO_PI * g * cxy, g ** 2 * vy


def in_range(jfs: list, vx, vy, cxy):
    """Lanes where :func:`table` holds: K^2 P / 2 <= CAP and K |Q| / 2 <= CAP."""
    kmax = max(jf.kmax for jf in jfs)
    P, Q, _ = _pqr(jfs[0].phase.g, vx, vy, cxy)
    return (0.5 * kmax * kmax * P <= CAP) & (0.5 * kmax * dr.abs(Q) <= CAP)


def _row_spans(jfs: list) -> dict:
    """k -> (lowest n, highest n, sum over n of the largest |c_k J_n| of h or h^2 among ``jfs``)."""
    rows: dict = {}
    for jf in jfs:
        for k, n, A, B, A2, B2 in jf.terms:
            lo, hi, size = rows.get(k, (n, n, {}))
            size[n] = max(size.get(n, 0.0), math.hypot(A, B), math.hypot(A2, B2))
            rows[k] = (min(lo, n), max(hi, n), size)
    return {k: (lo, hi, sum(size.values())) for k, (lo, hi, size) in rows.items()}


def row_negligible(k: int, size: float, P, Q, R):
    """Lanes where row k's terms sum below :data:`ROW_TOL`: A_k ``size`` < ROW_TOL, A_k =
    e^{-k^2 P_perp / 2} the row's ridge (P_perp taken 1e-6 P low against float32's cancellation)."""
    p_perp = P - Q * Q / dr.maximum(4.0 * R, 1e-30) - 1e-6 * P
    return (0.5 * k * k) * p_perp > math.log(max(size, 1e-30) / ROW_TOL)


def rows(jfs: list, vx, vy, cxy) -> dict:
    """The attenuations of :func:`table` (the same keys) row by row, for any lane (module
    docstring): each row negligible, by the recurrence from its own first steps, or one
    exponential per term."""
    ph = jfs[0].phase
    base = (ph.xs, ph.y, ph.g)
    P, Q, R = _pqr(ph.g, vx, vy, cxy)
    e_r2 = dr.exp(-R)
    out = {}
    like = (vx, vy, cxy)
    for k, (lo, hi, size) in sorted(_row_spans(jfs).items()):
        ns = list(range(lo, hi + 1))

        def zeros(ns=ns):
            return tuple(0.0 * vx for _ in ns)

        def by_steps(k=k, lo=lo, hi=hi):
            a0 = dr.exp((-0.5 * k * k) * P)
            vals = {0: a0}
            for sign, top in ((1, hi), (-1, -lo)):
                a, step = a0, dr.exp(-0.5 * ((sign * k) * Q + R))
                for n in range(1, top + 1):
                    a = a * step
                    vals[sign * n] = a
                    step = step * e_r2
            return tuple(vals[n] for n in range(lo, hi + 1))

        def per_term(k=k, ns=ns):
            return tuple(dr.exp(-0.5 * (k * k * P + (k * n) * Q + (n * n) * R)) for n in ns)

        vals = choose(row_negligible(k, size, P, Q, R), zeros,
                      lambda by_steps=by_steps, per_term=per_term, k=k: choose(
                          (0.5 * k * k) * P <= CAP, by_steps, per_term, like=like), like=like)
        out.update({(base, "att", k, n): v for n, v in zip(ns, vals)})
    return out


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
