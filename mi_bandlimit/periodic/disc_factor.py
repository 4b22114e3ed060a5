"""Tiled discs times a sinusoid of the same phases (color_circles' colour factors).

A *disc-factor region* is ``D g`` or ``(F D) g`` (a ``mul``, either order) with D the root of a
disc region (:mod:`.disc2d`), g = c0 + c1 sin(theta), theta = alpha X_a + gamma affine in one of
the disc's phases X_a (a sin or cos of an affine function of the phase's own base: sin(u / 10)
against the phase u / 20), and F a factor that shares no input with the phases (independent of
them: E[F D g] = E F E[D g], as the per-node product takes it). The per-node product takes D and g
independent; they are not (the same phases). With 1 = the disc indicator,
D = v_out + (v_in - v_out) 1 and J_n = E[1 e^{i n theta}]:

    E[D g] = v_out E g + (v_in - v_out) (c0 P + c1 Im J_1),
    E[D g^2] = v_out^2 E g^2 + (v_in^2 - v_out^2) (c0^2 P + 2 c0 c1 Im J_1 + c1^2 (P - Re J_2) / 2),

E g, E g^2 from the Gaussian's characteristic function (E e^{i theta} = e^{i theta(m) - alpha^2 v / 2}).

* Local: the disc rule's cells and chord quadrature (:func:`.disc2d._local`), the w1 nodes
  weighted by I_n(w1) = int_chord phi(w2) e^{i n alpha xi} dw2 instead of the chord mass (xi the
  position in the cell along X_a, affine in w2: xi = p + beta w2): with the chord's exact
  moments M0, M1, M2 (mean wbar, variance s2) and kappa = n alpha beta,

      I_n = M0 e^{i n alpha xi(wbar)} (1 - kappa^2 s2 / 2 + R),   R = E[e^{i t} - 1 - i t + t^2 / 2],

  t = kappa (w2 - wbar), R by :data:`CHORD_NODES`-node Gauss-Legendre on the chord (clipped to
  +-W_RANGE) weighted by phi, over the same quadrature of phi (exact to second order; R is
  O(kappa^3) and the chord spans at most 2 n alpha r in xi: float64 error of I_1 below 1.2e-4 over
  chords up to 2 rad).
  Per SIMD packet (off the AD path) two cheaper forms of a cell: a disc whose edge lies more
  than :data:`.disc_chord.CLEAR_SIGMAS` major-axis sigmas from the mean gives P = 1 and
  I_n = e^{i n alpha d - n^2 alpha^2 v / 2} (inside) or 0; where kappa <= :data:`SMALL_KAPPA`
  (bounded by n |alpha| sigma_a), R is its leading term -i kappa^3 mu3 / 6, mu3 the chord's
  third central moment from the same phi's (no nodes). docs/cost.md has the measurements.
* Wide: the disc's Fourier series (:mod:`.disc_series`) times e^{i n theta}: each term's
  frequency shifted by n alpha along X_a (:func:`.disc_series.series_sinusoid`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..ir import Program
from ..kernels import normal_pdf_cdf
from .branch import branches, choose
from .disc2d import DiscFit, _is_local, _local, _varying_nodes, cell_radii, floored
from .disc_chord import W_RANGE, _disc_probability, chord, clear_of_edge
from .disc_series import series_probability, series_sinusoid
from .regions import affine_of

CHORD_NODES = 3
MAX_CHORD_PHASE = 1.25      # alpha r (radians): the sinusoid turns at most this from a disc's centre
SMALL_KAPPA = 0.21          # the chord's moment form (no nodes) where kappa is at most this
_CHORD_X, _CHORD_W = (x.tolist() for x in np.polynomial.legendre.leggauss(CHORD_NODES))
SINUSOIDS = {"sin": 0.0, "cos": 0.5 * math.pi}      # cos t = sin(t + pi / 2)


@dataclass
class SinusoidFactor:
    """Host data of a disc-factor region (module docstring)."""

    disc: DiscFit
    axis: int               # theta = alpha X_axis + gamma
    alpha: float
    gamma: float
    c0: float
    c1: float
    factor: int | None      # F's node, or None
    root: int
    group: tuple = ()       # (root, axis, alpha, gamma) of every factor of this disc: one loop
    index: int = 0          # this factor's place in ``group``


def _sinusoid(program: Program, g: int, fit: DiscFit):
    """(axis, alpha, gamma, c0, c1, sin node) with g = c0 + c1 sin(alpha X_axis + gamma), or None."""
    c1, c0, s = affine_of(program, g)
    n = program.nodes[s]
    if c1 == 0.0 or n.op not in SINUSOIDS:
        return None
    a_t, b_t, base = affine_of(program, n.args[0])
    for axis, phase in enumerate(fit.phases):
        a_x, b_x, base_x = affine_of(program, phase)
        if base == base_x and a_t != 0.0 and a_x != 0.0:
            alpha = a_t / a_x
            rho = fit.radius_max / fit.scale[axis]
            if abs(alpha) * rho > MAX_CHORD_PHASE:
                return None
            return axis, alpha, b_t - alpha * b_x + SINUSOIDS[n.op], c0, c1, s
    return None


def find_factors(program: Program, discs: list) -> list[tuple[SinusoidFactor, set]]:
    """(factor, members) of every disc-factor region over the disc regions ``discs``
    ((fit, members) pairs)."""
    consumers = program.consumers()
    out = []
    for fit, members in discs:
        phase_inputs = program.nodes[fit.phases[0]].deps | program.nodes[fit.phases[1]].deps
        products, found = [(fit.root, None)], []
        for c in consumers.get(fit.root, ()):
            n = program.nodes[c]
            if n.op == "mul" and n.args[0] != n.args[1]:
                f = n.args[1] if n.args[0] == fit.root else n.args[0]
                if not program.nodes[f].deps & phase_inputs:
                    products.append((c, f))
        for a, f in products:
            for r in consumers.get(a, ()):
                n = program.nodes[r]
                if n.op != "mul" or n.args[0] == n.args[1]:
                    continue
                g = n.args[1] if n.args[0] == a else n.args[0]
                sin = _sinusoid(program, g, fit)
                under = None if sin is None else _varying_nodes(program, g, {program.nodes[sin[5]].args[0]})
                if under is None:
                    continue
                more = {r, a} | under
                found.append((SinusoidFactor(fit, *sin[:5], f, r), set(members) | more))
        group = tuple((f.root, f.axis, f.alpha, f.gamma) for f, _ in found)
        for k, (f, m) in enumerate(found):
            f.group, f.index = group, k
        out += found
    return out


_COS = [(-1.0) ** k / math.factorial(2 * k) for k in range(8)]
_SIN = [(-1.0) ** k / math.factorial(2 * k + 1) for k in range(8)]


def _remainders(t):
    """(Re, Im) of e^{i t} - 1 - i t + t^2 / 2 and of e^{2 i t} - 1 - 2 i t + 2 t^2, by Taylor
    series to t^11 (|t| <= 2.5 on a chord: error below 1.2e-4 of R, far less of I_n)."""
    u = t * t
    re, im = _COS[5], _SIN[5]
    for k in range(4, 1, -1):
        re, im = re * u + _COS[k], im * u + _SIN[k]
    re, im = re * (u * u), (im * u + _SIN[1]) * (u * t)        # from t^4 and t^3 on
    ct, st = 1.0 - 0.5 * u + re, t + im
    return (re, im), (2.0 * (t - st) * (t + st), 2.0 * (st * ct - t))


def _small_sincos(x):
    """(sin x, cos x) by Taylor series to x^11, x^10 (|x| <= 1.25: the first terms left out,
    x^13 / 13! and x^12 / 12!, are below 2.9e-9 and 3.0e-8, under float32's rounding)."""
    u = x * x
    c, s = _COS[5], _SIN[5]
    for k in range(4, -1, -1):
        c, s = c * u + _COS[k], s * u + _SIN[k]
    return s * x, c


def _chord_integrand(specs: list, orders: tuple, remainder: bool = True):
    """w1 -> (M0, then per (alpha, axis, r_axis) of ``specs`` and n of ``orders``: Re I_n, Im I_n)
    (module docstring), xi = r_axis q_axis; the chord's moments and nodes shared. Without
    ``remainder`` (the moment form, for a small kappa), R is its leading term -i kappa^3 mu3 / 6
    (mu3 the chord's third central moment, exact from the same phi's: no nodes)."""
    def integrand(line, w):
        B = line[4], line[5]
        q1, q2, lo, hi = chord(line, w)
        f_hi, p_hi = normal_pdf_cdf(hi)
        f_lo, p_lo = normal_pdf_cdf(lo)
        m0 = p_hi - p_lo
        inv_m0 = 1.0 / dr.maximum(m0, 1e-30)
        lo_f, hi_f = dr.maximum(lo, -60.0), dr.minimum(hi, 60.0)     # phi w = 0 past |w| ~ 40
        wbar = dr.clip((f_lo - f_hi) * inv_m0, lo_f, hi_f)            # the chord's moments
        s2_raw = 1.0 + (lo_f * f_lo - hi_f * f_hi) * inv_m0 - wbar * wbar
        s2 = dr.clip(s2_raw, 0.0, dr.minimum(1.0, 0.25 * (hi_f - lo_f) ** 2))
        if remainder:
            a, b = dr.maximum(lo, -W_RANGE), dr.minimum(hi, W_RANGE)
            mid, half = 0.5 * (a + b), 0.5 * dr.maximum(b - a, 0.0)
            nodes = [(mid + half * x - wbar, wt * dr.exp(-0.5 * (mid + half * x) ** 2))
                     for x, wt in zip(_CHORD_X, _CHORD_W)]
            inv_mass = 1.0 / dr.maximum(sum(d for _, d in nodes), 1e-30)
        else:       # mu3 = E w^3 - 3 wbar E w^2 + 2 wbar^3, E w^3 = 2 wbar + [w^2 phi] / M0
            e3 = 2.0 * wbar + (lo_f * lo_f * f_lo - hi_f * hi_f * f_hi) * inv_m0
            top = dr.minimum(1.0, 0.125 * (hi_f - lo_f) ** 3)
            mu3 = dr.clip(e3 - wbar * (3.0 * s2_raw + wbar * wbar), -top, top)
        out = [m0]
        for alpha, axis, r_axis in specs:
            kappa = alpha * r_axis * B[axis]
            centre = alpha * r_axis * ((q1, q2)[axis] + wbar * B[axis])
            sums = {n: [0.0, 0.0] for n in orders}
            for dw, dens in (nodes if remainder else ()):
                rem = _remainders(kappa * dw)
                for n in orders:
                    sums[n] = [sums[n][0] + dens * rem[n - 1][0], sums[n][1] + dens * rem[n - 1][1]]
            s1, c1 = _small_sincos(centre)     # |centre| <= alpha r: xi(wbar) lies in the disc
            for n in orders:
                sc, cc = (s1, c1) if n == 1 else (2.0 * s1 * c1, 1.0 - 2.0 * s1 * s1)
                k2 = n * n * kappa * kappa
                if remainder:
                    a_re = m0 * (1.0 - 0.5 * k2 * s2 + sums[n][0] * inv_mass)
                    a_im = m0 * sums[n][1] * inv_mass
                else:
                    a_re = m0 * (1.0 - 0.5 * k2 * s2)
                    a_im = m0 * ((-1.0 / 6.0) * n * kappa * k2 * mu3)
                out += [a_re * cc - a_im * sc, a_re * sc + a_im * cc]
        return tuple(out)
    return integrand


def small_kappa(group: tuple, orders: tuple, vx, vy):
    """Where the moment form holds for every factor of ``group``: kappa = n alpha dxi/dw2 is at
    most n |alpha| sigma_axis (|dxi/dw2| <= sigma_axis), so kappa <= :data:`SMALL_KAPPA`
    bounds the dropped terms of R by kappa^4 mu4 / 24 <= kappa^4 / 8 of M0 (2.4e-4 at 0.21)."""
    top = 0.0
    for _, axis, alpha, _ in group:
        top = dr.maximum(top, abs(alpha) * dr.sqrt((vx, vy)[axis]))
    return max(orders) * top <= SMALL_KAPPA


def _group_cell(fit: DiscFit, group: tuple, orders: tuple, branch: bool = False):
    """The per-cell (P, then per factor of ``group`` and n of ``orders``: Re J_n, Im J_n) of
    cell (i, j), for :func:`.disc2d._local`. ``branch`` (one branch per packet, off the AD
    path): a disc whose edge is clear of the footprint (:func:`.disc_chord.clear_of_edge`) gives P = 1 and
    I_n = e^{i n alpha d - n^2 alpha^2 v / 2} (d, v the mean's offset from the disc's centre and
    the variance along the factor's axis), or 0; elsewhere the moment form of
    :func:`_chord_integrand` where :func:`small_kappa` holds."""
    def cell(_, i, j, dx, dy, vx, vy, cxy, Float):
        rx, ry = cell_radii(fit, i, j, Float)
        specs = [(alpha, axis, (rx, ry)[axis]) for _, axis, alpha, _ in group]
        ax, ay, sx, sy, sxy = dx / rx, dy / ry, vx / (rx * rx), vy / (ry * ry), cxy / (rx * ry)
        like = (dx, dy, vx, vy, cxy, rx, ry)

        def chords(remainder: bool):
            return lambda: _disc_probability(ax, ay, sx, sy, sxy, _chord_integrand(specs, orders, remainder))

        def clear():                    # the disc holds the footprint (P = 1) or misses it (0)
            out = [dr.select(inside, 1.0, 0.0)]
            for _, axis, alpha, _ in group:
                d, v = (dx, dy)[axis], (vx, vy)[axis]
                for n in orders:
                    s, c = dr.sincos(n * alpha * d)
                    e = dr.select(inside, dr.exp(-0.5 * (n * alpha) ** 2 * v), 0.0)
                    out += [e * c, e * s]
            return tuple(out)
        if branch:
            inside, outside = clear_of_edge(ax, ay, sx, sy, sxy)
            small = small_kappa(group, orders, vx, vy)
            p, *js = choose(~(inside | outside),     # (a NaN lane takes the first thunk)
                            lambda: choose(small, chords(False), chords(True), like=like), clear, like=like)
        else:
            p, *js = chords(True)()
        out, k = [p], 0
        for _, axis, alpha, gamma in group:
            psi = alpha * ((i, j)[axis] + fit.centre[axis]) + gamma
            for n in orders:                   # e^{i n psi} I_n: the cell's centre phase
                s, c = dr.sincos(n * psi)
                re, im = js[k], js[k + 1]
                out += [re * c - im * s, re * s + im * c]
                k += 2
        return tuple(out)
    return cell


def disc_sinusoids(fit: DiscFit, group: tuple, orders: tuple, mx, my, vx, vy, cxy, Float):
    """(P, then per factor of ``group`` and n of ``orders``: Re J_n, Im J_n) for
    (X, Y) ~ N((mx, my), Sigma), phase units: one cell loop for every factor of the disc."""
    vx, vy, cxy = floored(vx, vy, cxy)
    width = 1 + 2 * len(orders) * len(group)
    inputs = (mx, my, vx, vy, cxy)          # a branch per packet only off the unrolled (AD) path
    branch = branches(*inputs)

    def wide():
        out = [series_probability(fit.centre, fit.terms, mx, my, vx, vy, cxy)]
        for _, axis, alpha, gamma in group:
            out += series_sinusoid(fit.centre, fit.terms, axis, alpha, gamma, orders, mx, my, vx, vy, cxy)
        return tuple(out)
    return choose(_is_local(fit, vx, vy, cxy),
                  lambda: _local(fit, mx, my, vx, vy, cxy, Float, cell=_group_cell(fit, group, orders, branch),
                                 width=width),
                  wide, like=(mx, my, vx, vy, cxy))


def group_moments(factor: SinusoidFactor, x, y, cxy, Float, need_var: bool, cache: dict):
    """(P, Re J_1, Im J_1, Re J_2, Im J_2) of ``factor`` (J_2 None without ``need_var``), from one
    loop for its whole group, kept in ``cache`` (per evaluation) for the others."""
    orders = (1, 2) if need_var else (1,)
    key = (id(factor.disc), factor.group, orders)
    if key not in cache:
        cache[key] = disc_sinusoids(factor.disc, factor.group, orders, x.mean, y.mean, x.var, y.var,
                                    cxy, Float)
    res = cache[key]
    k = 1 + 2 * len(orders) * factor.index
    j = res[k:k + 2 * len(orders)]
    return (res[0], *j) if need_var else (res[0], *j, None, None)


def factor_moments(factor: SinusoidFactor, x, y, f, cxy, Float, need_var: bool = True,
                   cache: dict | None = None):
    """(mean, variance) of the region's root (module docstring); x, y the phases' RVs, f F's
    (None: no factor); the variance None without ``need_var``."""
    fit = factor.disc
    p, _, j1i, j2r, _ = group_moments(factor, x, y, cxy, Float, need_var, {} if cache is None else cache)
    a = (x, y)[factor.axis]
    theta = factor.alpha * a.mean + factor.gamma
    c0, c1 = factor.c0, factor.c1
    damp = dr.exp(-0.5 * factor.alpha ** 2 * a.var)
    m1 = fit.v_out * (c0 + c1 * damp * dr.sin(theta)) + (fit.v_in - fit.v_out) * (c0 * p + c1 * j1i)
    if not need_var:
        return (m1 if f is None else f.mean * m1), None
    e_sin = damp * dr.sin(theta)
    e_cos2 = (damp * damp) ** 2 * dr.cos(2.0 * theta)         # e^{-2 alpha^2 v} cos 2 theta
    e_g2 = c0 * c0 + 2.0 * c0 * c1 * e_sin + 0.5 * c1 * c1 * (1.0 - e_cos2)
    in_g2 = c0 * c0 * p + 2.0 * c0 * c1 * j1i + 0.5 * c1 * c1 * (p - j2r)
    m2 = fit.v_out ** 2 * e_g2 + (fit.v_in ** 2 - fit.v_out ** 2) * in_g2
    if f is not None:
        m1, m2 = f.mean * m1, (f.var + f.mean * f.mean) * m2
    return m1, dr.maximum(m2 - m1 * m1, 0.0)
