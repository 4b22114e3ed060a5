"""The chord quadrature of the tiled discs' local form (:mod:`.disc2d`): P(Z in the unit disc)
for a Gaussian Z, exact along the whitened normal of the boundary nearest the mean, Gauss-Legendre
(or Gauss-Hermite) along the tangent; the w1 integrand may be another function of the chord
(:mod:`.disc_factor` weights it by a sinusoid). The method: :mod:`.disc2d`'s docstring.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

from ..kernels import normal_pdf_cdf
from .branch import branches, choose

W_RANGE = 4.5               # the tangential standard normal is integrated over [-4.5, 4.5]
CONDITIONAL_FLOOR = 1e-6    # Var(Y | X) >= this times Var(Y): axis ratios up to ~700 stay exact
CLEAR_SIGMAS = 6.0          # a disc's edge this many sigmas from the mean: P = 1 or 0 (1.5e-8)

HERMITE_NODES = 6
HERMITE_CHORD = 6.0         # Gauss-Hermite where the chord's ends are beyond +-6 in w1
FEW_HERMITE_NODES = 5       # the chord mass alone, where the whitened disc is nearly flat ...
FLAT_CURVATURE = 0.04       # ... its sharpest curvature major / sqrt(minor) (Sigma's eigenvalues, unit disc)
FAR_SIDE = 8.0              # a chord end this many sigmas out: its Phi is 0 or 1 (6e-16)
NARROW_BB = 4.0             # |L n|^2 >= this: every chord is at most 2 / |L n| = 1 sigma long in w2
SIGMOID_K = 4.0             # the short chords' Legendre map: w1 = u / sqrt(1 - u^2 / K) (:func:`_clipped`)
# the short chords' Legendre nodes: (|L n|^2 at least, nodes), the first tier a lane meets
# (float64 against 400 nodes at the 480x320 protocol's short chords: docs/cost.md, circles, round 9)
LEGENDRE_TIERS = ((NARROW_BB, 7), (0.1, 7), (0.0, 10))


def _hermite_nodes(n: int) -> list:
    """Probabilists' Gauss-Hermite: sum wt f(x) = E f(W), W standard normal; (x, wt)."""
    x, w = np.polynomial.hermite_e.hermegauss(n)
    return [(float(a), float(b) / math.sqrt(2.0 * math.pi)) for a, b in zip(x, w)]


_HERMITE = _hermite_nodes(HERMITE_NODES)
_FEW_HERMITE = _hermite_nodes(FEW_HERMITE_NODES)


def _sine_nodes(n: int) -> list:
    """Gauss-Legendre in s on [-1, 1] through t = sin(pi s / 2) (a chord's square-root ends
    become smooth): (t, weight dt/ds)."""
    s, w = np.polynomial.legendre.leggauss(n)
    return [(math.sin(0.5 * math.pi * a), 0.5 * math.pi * b * math.cos(0.5 * math.pi * a))
            for a, b in zip(s.tolist(), w.tolist())]


_TIER_NODES = {n: _sine_nodes(n) for _, n in LEGENDRE_TIERS}


def eigen_spread(vx, vy, cxy) -> tuple:
    """(half_trace, spread): Sigma = [[vx, cxy], [cxy, vy]] has eigenvalues half_trace +- spread,
    half_trace = (vx + vy) / 2, spread = sqrt((vx - vy)^2 / 4 + cxy^2)."""
    return 0.5 * (vx + vy), dr.sqrt(dr.maximum(0.25 * (vx - vy) ** 2 + cxy * cxy, 0.0))


def _boundary_normal(ax, ay, vx, vy, cxy):
    """nu, the normal of the unit circle's boundary nearest the mean a in sigmas, of two: the
    radial a / |a| or Sigma's major axis e, whichever supporting line nu . z = +-1 is fewer
    sigmas from a, |1 - |nu . a|| / sqrt(nu^T Sigma nu). Radial is the nearest for an isotropic
    Sigma; for a thin footprint inside or beside the disc, the sides its major axis crosses."""
    r = dr.sqrt(ax * ax + ay * ay)
    flat = r < 1e-12
    inv_r = 1.0 / dr.maximum(r, 1e-30)
    r1, r2 = dr.select(flat, 1.0, ax * inv_r), dr.select(flat, 0.0, ay * inv_r)
    half_trace, spread = eigen_spread(vx, vy, cxy)
    major = half_trace + spread
    e1 = dr.select(vx >= vy, major - vy, cxy)       # (Sigma - major I) e = 0
    e2 = dr.select(vx >= vy, cxy, major - vx)
    inv_e = dr.rsqrt(dr.maximum(e1 * e1 + e2 * e2, 1e-30))
    e1, e2 = e1 * inv_e, e2 * inv_e
    radial_var = r1 * r1 * vx + 2.0 * r1 * r2 * cxy + r2 * r2 * vy
    along = 1.0 - dr.abs(e1 * ax + e2 * ay)
    use_major = (spread > 1e-3 * major) & (along * along * radial_var < (1.0 - r) ** 2 * major)
    return dr.select(use_major, e1, r1), dr.select(use_major, e2, r2)


def clear_of_edge(ax, ay, vx, vy, cxy):
    """(inside, outside): the unit disc's edge lies more than :data:`CLEAR_SIGMAS` sigmas of
    Sigma's major axis from the mean a (then P(Z crosses it) <= e^{-CLEAR_SIGMAS^2 / 2})."""
    half_trace, spread = eigen_spread(vx, vy, cxy)
    reach = CLEAR_SIGMAS * dr.sqrt(half_trace + spread)
    r = dr.sqrt(ax * ax + ay * ay)
    return 1.0 - r > reach, r - 1.0 > reach


def _disc_line(ax, ay, vx, vy, cxy):
    """The whitened frame of P(Z in the unit disc), Z ~ N((ax, ay), [[vx, cxy], [cxy, vy]]):
    (line, lo, hi, d), the w1 chord [lo, hi] meeting the disc where d > 0 (module docstring)."""
    l11 = dr.sqrt(vx)
    l21 = cxy / l11
    l22 = dr.sqrt(dr.maximum(vy - l21 * l21, CONDITIONAL_FLOOR * vy))
    nu1, nu2 = _boundary_normal(ax, ay, vx, vy, cxy)
    n1, n2 = l11 * nu1 + l21 * nu2, l22 * nu2       # L^T nu
    norm = dr.sqrt(n1 * n1 + n2 * n2)
    tiny = norm < 1e-12
    inv = 1.0 / dr.maximum(norm, 1e-30)
    n1, n2 = dr.select(tiny, 1.0, n1 * inv), dr.select(tiny, 0.0, n2 * inv)
    t1, t2 = -n2, n1
    A1, A2 = l11 * t1, l21 * t1 + l22 * t2          # L t
    B1, B2 = l11 * n1, l21 * n1 + l22 * n2          # L n
    bb = B1 * B1 + B2 * B2
    inv_bb = 1.0 / bb
    # the w1 where the line meets the disc: c2 w1^2 + 2 c1 w1 + c0 >= 0, c2 = -det(L)^2
    ba, bA, aA, AA = B1 * ax + B2 * ay, B1 * A1 + B2 * A2, ax * A1 + ay * A2, A1 * A1 + A2 * A2
    det2 = dr.maximum(bb * AA - bA * bA, 1e-30)
    c1 = ba * bA - bb * aA
    c0 = ba * ba - bb * (ax * ax + ay * ay - 1.0)
    d = c1 * c1 + det2 * c0
    sq = dr.sqrt(dr.maximum(d, 0.0))
    return (ax, ay, A1, A2, B1, B2, bb, inv_bb), (c1 - sq) / det2, (c1 + sq) / det2, d


def _disc_probability(ax, ay, vx, vy, cxy, integrand=None):
    """P(Z in the unit disc), Z ~ N((ax, ay), [[vx, cxy], [cxy, vy]]): exact along the whitened
    normal L^T nu (:func:`_boundary_normal`), Gauss-Legendre along the tangent (module docstring).
    ``integrand(line, w1)``: what is integrated over w1 instead of the chord mass (a tuple).
    The short chords take :func:`_tiered`'s node counts (on every path: the AD path selects per
    lane what a packet branches on). For the chord mass alone, per packet (off the AD path), a
    long chord takes
    :data:`FEW_HERMITE_NODES` nodes where the whitened disc's sharpest curvature (the unit
    disc's through L^-1: major / sqrt(minor), Sigma's eigenvalues) is at most
    :data:`FLAT_CURVATURE` (float64, against 600-node Gauss-Legendre: at most 7e-7, 8 nodes
    5e-9), and :func:`_hermite_mass`'s one-sided form where it holds."""
    line, lo, hi, d = _disc_line(ax, ay, vx, vy, cxy)
    long_chord = (d > 0.0) & (lo < -HERMITE_CHORD) & (hi > HERMITE_CHORD)
    a, b = dr.maximum(lo, -W_RANGE), dr.minimum(hi, W_RANGE)
    if integrand is None:                         # the chord mass alone
        def legendre():
            return _tiered(line, a, b, d)
        if branches(*line):                       # per packet: fewer nodes where the whitened disc is nearly flat
            half_trace, spread = eigen_spread(vx, vy, cxy)
            flat = (half_trace + spread) ** 2 <= FLAT_CURVATURE ** 2 * (half_trace - spread)

            def hermite():
                return choose(flat, lambda: _hermite_mass(line, _FEW_HERMITE),
                              lambda: _hermite_mass(line, _HERMITE), like=line)
        else:
            def hermite():
                return _hermite(line, _chord_mass)
    else:
        def hermite():
            return _hermite(line, integrand)

        def legendre():
            return _tiered(line, a, b, d, integrand)
    return choose(long_chord, hermite, legendre, like=line + (lo, hi, d))


def _tiered(line, a, b, d, integrand=None, tier: int = 0):
    """The w1 integral over [a, b] by :func:`_clipped` (K = :data:`SIGMOID_K`) with the node
    count of the first of :data:`LEGENDRE_TIERS` whose |L n|^2 bound the lane meets (the
    footprint long against the disc along the exact axis n: the integrand is smoother); the chord
    mass (``integrand`` None) by the narrow-chord series where |L n|^2 >= :data:`NARROW_BB`,
    another integrand by the tiers below it (docs/cost.md, "circles, round 9"). Per packet a
    branch; where derivatives flow, every tier and a select."""
    tiers = [t for t in LEGENDRE_TIERS if integrand is None or t[0] < NARROW_BB]
    bound, nodes = tiers[tier]
    mass = integrand or (_narrow_mass if bound >= NARROW_BB else _chord_mass)

    def this():
        return _clipped(line, a, b, d, mass, _TIER_NODES.get(nodes) or _sine_nodes(nodes), SIGMOID_K)
    if tier == len(tiers) - 1:
        return this()
    return choose(line[6] >= bound, this, lambda: _tiered(line, a, b, d, integrand, tier + 1),
                  like=line + (a, b, d))


def _axpy(total, weight, value):
    """total + weight value, for an array or a tuple of arrays (a number: as many zeros)."""
    if isinstance(value, tuple):
        totals = total if isinstance(total, tuple) else (total,) * len(value)
        return tuple(t + weight * v for t, v in zip(totals, value))
    return total + weight * value


def chord(line, w):
    """(q1, q2, w2-, w2+): the point q = a + w A at w1 = w and the disc's interval in w2."""
    ax, ay, A1, A2, B1, B2, bb, inv_bb = line
    q1, q2 = ax + w * A1, ay + w * A2
    bq = B1 * q1 + B2 * q2
    disc = bq * bq - bb * (q1 * q1 + q2 * q2 - 1.0)
    root = dr.sqrt(dr.maximum(disc, 0.0))
    return q1, q2, (-root - bq) * inv_bb, (root - bq) * inv_bb


def _chord_mass(line, w):
    """P(w2 in the disc's interval | w1 = w) = Phi(w2+) - Phi(w2-) (module docstring)."""
    _, _, lo, hi = chord(line, w)
    _, hi_p = normal_pdf_cdf(hi)
    _, lo_p = normal_pdf_cdf(lo)
    return hi_p - lo_p


def _narrow_mass(line, w):
    """The chord mass Phi(m + a) - Phi(m - a) (m, a the chord's midpoint and half-length in w2)
    by its series 2 a phi(m) sum_k He_2k(m) a^2k / (2k + 1)!, to He_6: for a <= 1/2 the first
    term left out is below 1e-6 (Cramer's bound |He_n phi| <= 0.44 sqrt(n!)); one exp for two CDFs."""
    _, _, lo, hi = chord(line, w)
    m, a = dr.clip(0.5 * (hi + lo), -40.0, 40.0), 0.5 * (hi - lo)
    m2, a2 = m * m, a * a
    he2 = m2 - 1.0
    he4 = m2 * he2 - 3.0 * he2 - 2.0 * m2          # m He3 - 3 He2, He3 = m^3 - 3 m
    he6 = (m2 - 5.0) * he4 - 4.0 * m2 * (m2 - 3.0)  # m He5 - 5 He4, He5 = m He4 - 4 He3
    series = 1.0 + a2 * (he2 / 6.0 + a2 * (he4 / 120.0 + a2 * he6 / 5040.0))
    return (2.0 / math.sqrt(2.0 * math.pi)) * a * dr.exp(-0.5 * m2) * series


def _hermite(line, integrand=_chord_mass):
    """The w1 integral by :data:`HERMITE_NODES`-node Gauss-Hermite where the chord holds all
    the nodes (a footprint small against the disc: the chord mass is smooth there)."""
    out = 0.0
    for x, wt in _HERMITE:
        out = _axpy(out, wt, integrand(line, x))
    return out


def _hermite_mass(line, nodes: list):
    """The chord mass's w1 integral by Gauss-Hermite over ``nodes``; per packet, where every
    node's chord has one end :data:`FAR_SIDE` sigmas out (the far side of a disc large against
    the footprint, or a footprint deep inside), one normal CDF per node: Phi(w2+) or Phi(-w2-)."""
    ends = [chord(line, x)[2:] for x, _ in nodes]
    lo_far, hi_far = True, True
    for lo, hi in ends:
        lo_far, hi_far = lo_far & (lo < -FAR_SIDE), hi_far & (hi > FAR_SIDE)

    def one_side():
        return sum(wt * normal_pdf_cdf(dr.select(lo_far, hi, -lo))[1] for (lo, hi), (_, wt) in zip(ends, nodes))

    def both_sides():
        return sum(wt * (normal_pdf_cdf(hi)[1] - normal_pdf_cdf(lo)[1]) for (lo, hi), (_, wt) in zip(ends, nodes))
    return choose(lo_far | hi_far, one_side, both_sides, like=tuple(e for end in ends for e in end))


def _clipped(line, lo, hi, d, integrand, nodes: list, sigmoid: float):
    """The w1 integral over the chord [lo, hi] (clipped to +-W_RANGE) by Gauss-Legendre in s over
    the sine map u = mid + half sin(pi s / 2) (``nodes``: :func:`_sine_nodes`) between the ends'
    u = w1 / sqrt(1 + w1^2 / K), K = ``sigmoid`` (w1 = u q, q = (1 - u^2 / K)^(-1/2),
    dw1 / du = q^3: an algebraic sigmoid near Phi, which spreads the density's bump of a wide
    chord over the nodes; the chord's square-root ends become smooth), over the same quadrature
    of phi alone times phi's exact mass on [lo, hi] (the density's own quadrature error cancels)."""
    meets = (d > 0.0) & (hi > lo)
    ua, ub = lo * dr.rsqrt(1.0 + lo * lo / sigmoid), hi * dr.rsqrt(1.0 + hi * hi / sigmoid)
    mid, half = 0.5 * (ub + ua), dr.maximum(0.5 * (ub - ua), 0.0)
    out, mass = 0.0, 0.0
    for t, wt in nodes:
        u = mid + half * t
        q = dr.rsqrt(1.0 - u * u / sigmoid)
        w = u * q
        dens = wt * q * q * q * dr.exp(-0.5 * w * w)
        out, mass = _axpy(out, dens, integrand(line, w)), mass + dens
    _, p_hi = normal_pdf_cdf(hi)
    _, p_lo = normal_pdf_cdf(lo)
    if isinstance(out, tuple):
        scale = (p_hi - p_lo) / dr.maximum(mass, 1e-30)
        return tuple(dr.select(meets, x * scale, 0.0) for x in out)
    return dr.select(meets, out / dr.maximum(mass, 1e-30) * (p_hi - p_lo), 0.0)
