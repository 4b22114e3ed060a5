"""Periodic regions whose phase is perturbed by a sinusoid (zigzag, fire), Gaussian.

A one-phase region h(x) (period 1, :mod:`.regions`) whose phase argument is
x = X + b sin(g Y + d) + c, X = sum_i a_i X_i and Y varying nodes (jointly Gaussian: means,
variances, covariances from the affine gradients), c constants plus uniform terms, is smoothed
without the Gaussian model of x (sin of a wide Y is arcsine-like, not Gaussian). With
h = sum_k c_k e^{2 pi i k x} and Jacobi-Anger, e^{i z sin t} = sum_n J_n(z) e^{i n t}:

    E h = sum_k c_k e^{2 pi i k c} sum_n J_n(2 pi k b) E exp(i (2 pi k X + n (g Y + d)))

and E exp(i (u X + v Y)) = exp(i (u mX + v mY) - (u^2 vX + 2 u v cXY + v^2 vY) / 2) (the joint
characteristic function). The (k, n) terms are chosen on the host: J_n and c_k are constants
(b, g, d and the a_i are constants of the program; a phase whose coefficients read a uniform is
not recognised), dropped where |c_k J_n| e^{-2 pi^2 k^2 S^2} is below :data:`TERM_TOL`,
S (periods) the smallest spread of X on the series branch: the first of :data:`SWITCHES`
whose series needs at most :data:`TERM_BUDGET` terms (else the region is left to the
others). Below it, the moment-matched local form: x as a Gaussian of its exact mean and
variance (E sin, Var sin and Cov(X, sin) in closed form, Stein's lemma), smoothed by
:func:`.series.moments` (exact for a Gaussian x; accurate while sin is locally linear over Y's
spread). The two are selected by :func:`.branch.choose`. E h^2 is the same series with h^2's coefficients. (With X and Y
strongly correlated the attenuation bound does not hold; measured, the series stays within
about 0.01 there; docs/fire.md.)

Products w f(z) g(z) of two functions of one phase z times a node w independent of z's inputs
(zigzag's colour, m (1 - 0.7 k)) are one more such region, and a region whose phase is an
integer multiple of another's is refitted onto the slower one (:mod:`.jacobi_product`).

Regions of one phase are evaluated together (:func:`group_moments`, one branch); where a select
reads them (:mod:`.select_mix`) they also give the slopes and second derivatives of their means
in mX and mY, and their phases for the select's beat series (:mod:`.select_beat`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import drjit as dr
import numpy as np

from ..families.base import Region as FamilyRegion, RegionFamily
from ..ir import Program
from ..kernels import KERNELS
from . import jacobi_attenuation, jacobi_mixture, series
from .branch import choose
from .family import _fit
from .jacobi_product import build_product, find_products, one_phase
from .regions import affine_of, find_regions, phase_labels
from .select_beat import beat_pairs
from .select_beat_runs import angle as term_angle
from .select_mix import ORDER, SelectMix, combine, find_selects, hessian, mixture

SWITCHES = (0.08, 0.1, 0.12, 0.15)   # spread of X (periods) below which the local form runs:
TERM_BUDGET = 80         # the smallest whose series needs at most this many terms
TERM_TOL = 1e-4          # (k, n) terms below this bound (at the switch) are dropped
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Perturbed:
    """x = X + b sin(g Y + d) + c + sum_j w_j U_j, X = sum_i a_i X_i (``xs``: (X_i, a_i)),
    U_j uniform-only nodes."""

    xs: tuple[tuple[int, float], ...]
    y: int
    b: float
    g: float
    d: float
    c: float
    uniform_terms: tuple[tuple[int, float], ...]


def _linear(program: Program, i: int, w: float, acc: dict) -> float:
    """Add node i times w to ``acc`` (node -> weight) through add/sub/neg and constant scalings;
    returns the constant part."""
    n = program.nodes[i]
    if n.op == "const":
        return w * n.value
    alpha, beta, base = affine_of(program, i)
    if base != i:
        return w * beta + _linear(program, base, w * alpha, acc)
    if n.op in ("add", "sub"):
        sign = 1.0 if n.op == "add" else -1.0
        return _linear(program, n.args[0], w, acc) + _linear(program, n.args[1], sign * w, acc)
    acc[i] = acc.get(i, 0.0) + w
    return 0.0


def perturbed(program: Program, arg: int, scale: float) -> Perturbed | None:
    """x = scale * (node ``arg``) as a sinusoidally perturbed phase, or None."""
    acc: dict = {}
    c = _linear(program, arg, scale, acc)
    uniform, trig, plain = [], [], []
    for j, w in acc.items():
        n = program.nodes[j]
        if not n.deps:
            uniform.append((j, w))
        elif n.op in ("sin", "cos"):
            trig.append((j, w))
        else:
            plain.append((j, w))
    if len(trig) != 1 or not plain:
        return None
    (s, b), = trig
    g, d, y = affine_of(program, program.nodes[s].args[0])
    if g == 0.0 or not program.nodes[y].deps:
        return None
    if program.nodes[s].op == "cos":
        d += 0.5 * math.pi                # cos t = sin(t + pi / 2)
    return Perturbed(tuple(plain), y, b, g, d, c, tuple(uniform))


@dataclass
class JacobiFit:
    """Host data: the phase, the periodic fit (local form) and the series terms
    (k, n, A, B, A2, B2): Re c_k J_n -> A cos - B sin, for h (A, B) and h^2 (A2, B2)."""

    phase: Perturbed
    fit: series.PeriodicFit
    terms: list
    kmax: int
    nmax: int
    switch: float


def bessel_j(ns: np.ndarray, z: float) -> np.ndarray:
    """J_n(z) for integers n: (1 / 2 pi) int_0^{2 pi} cos(n t - z sin t) dt by the trapezoid
    rule, exact to rounding for more than |n| + |z| + 30 points (periodic analytic integrand)."""
    m = 2 * (int(np.max(np.abs(ns))) + int(abs(z))) + 64
    t = TWO_PI * np.arange(m) / m
    return np.cos(np.outer(ns, t) - z * np.sin(t)[None, :]).mean(axis=1)


def _terms(coef: np.ndarray, coef_sq: np.ndarray, b: float, switch: float) -> list:
    K = max(len(coef), len(coef_sq)) - 1
    c = np.zeros(K + 1, complex)
    c2 = np.zeros(K + 1, complex)
    c[:len(coef)], c2[:len(coef_sq)] = coef, coef_sq
    out = []
    for k in range(1, K + 1):
        z = TWO_PI * k * b
        nmax = int(abs(z)) + 40
        ns = np.arange(-nmax, nmax + 1)
        J = bessel_j(ns, z)
        damp = math.exp(-2.0 * math.pi ** 2 * k * k * switch ** 2)
        for n, j in zip(ns, J):
            if max(abs(c[k]), abs(c2[k])) * abs(j) * damp < TERM_TOL:
                continue
            out.append((k, int(n), *(float(v) for v in (2.0 * j * c[k].real, 2.0 * j * c[k].imag,
                                                         2.0 * j * c2[k].real, 2.0 * j * c2[k].imag))))
    return out


def build(program: Program, region) -> JacobiFit | None:
    """The host fit of a perturbed-phase region (None: not one, or too many terms)."""
    ph = perturbed(program, region.arg, region.scale)
    return None if ph is None else _with_terms(ph, _fit(program, region))


def _with_terms(ph: Perturbed, pf) -> JacobiFit | None:
    if pf is None:
        return None
    for switch in SWITCHES:
        terms = _terms(pf.coef, pf.coef_sq, ph.b, switch)
        if len(terms) <= TERM_BUDGET:
            kmax = max((t[0] for t in terms), default=0)
            nmax = max((abs(t[1]) for t in terms), default=0)
            return JacobiFit(ph, pf, terms, kmax, nmax, switch)
    return None


def _rotations(theta, top: int) -> list:
    """[(cos j theta, sin j theta)] for j = 0..top by repeated rotation."""
    s1, c1 = dr.sincos(theta)
    out = [(1.0, 0.0)]
    cs, sn = c1, s1
    for _ in range(top):
        out.append((cs, sn))
        cs, sn = cs * c1 - sn * s1, sn * c1 + cs * s1
    return out


def series_moments(jf: JacobiFit, mx, my, vx, vy, cxy, c, shared: dict | None = None,
                   slopes: int = 0):
    """(E h, E h^2) by the Jacobi-Anger double series (module docstring); with ``slopes``
    also (d E h / d mX, d E h / d mY): each term's angle 2 pi k mX + n (g mY + d) differentiated;
    with ``slopes`` = 2 also the second derivatives (d^2 / d mX^2, d mX d mY, d mY^2): each term
    times -(2 pi k)^2, -(2 pi k) (n g), -(n g)^2.

    ``shared``: a dict kept across the regions of one evaluation; regions of one phase (a
    colour's channels; phases that differ by a constant) then share the rotation tables and
    the per-term attenuations instead of emitting them again."""
    ph = jf.phase
    shared = {} if shared is None else shared
    base = (ph.xs, ph.y, ph.g)

    def once(key, make):
        if key not in shared:
            shared[key] = make()
        return shared[key]
    tx, ty = rotation_tables(jf, mx, my, c, shared)
    P = TWO_PI ** 2 * vx
    Q = 2.0 * TWO_PI * ph.g * cxy
    R = ph.g ** 2 * vy
    m1 = float(jf.fit.coef[0].real)
    m2 = float(jf.fit.coef_sq[0].real)
    dx = dy = dxx = dxy = dyy = 0.0
    for k, n, A, B, A2, B2 in jf.terms:
        cos_t, sin_t = once((base, "t", ph.c, ph.uniform_terms, ph.d, k, n),
                            lambda k=k, n=n: term_angle(tx, ty, k, n))
        att = once((base, "att", k, n),
                   lambda k=k, n=n: dr.exp(-0.5 * (k * k * P + (k * n) * Q + (n * n) * R)))
        term = att * (A * cos_t - B * sin_t)
        m1 = m1 + term
        m2 = m2 + att * (A2 * cos_t - B2 * sin_t)
        if slopes:
            d_angle = att * (A * sin_t + B * cos_t)     # - d term / d angle
            dx, dy = dx - (TWO_PI * k) * d_angle, dy - (n * ph.g) * d_angle
        if slopes >= 2:                                 # d^2 term / d angle^2 = -term
            kx, ny = TWO_PI * k, n * ph.g
            dxx, dxy, dyy = dxx - (kx * kx) * term, dxy - (kx * ny) * term, dyy - (ny * ny) * term
    return (m1, m2, dx, dy, dxx, dxy, dyy)[:outputs(slopes)]


def rotation_tables(jf: JacobiFit, mx, my, c, shared: dict) -> tuple[list, list]:
    """The rotations (cos, sin) of j 2 pi (c + mx) and of j (g my + d), kept in ``shared``
    for the other regions of the same phase."""
    ph = jf.phase
    base = (ph.xs, ph.y, ph.g)
    kx, ky = (base, "x", ph.c, ph.uniform_terms, jf.kmax), (base, "y", ph.d, jf.nmax)
    if kx not in shared:
        shared[kx] = _rotations(TWO_PI * (c + mx), jf.kmax)
    if ky not in shared:
        shared[ky] = _rotations(ph.g * my + ph.d, jf.nmax)
    return shared[kx], shared[ky]


def local_moments(jfs: list, mx, my, vx, vy, cxy, c, slopes: int = 0, trig=None) -> tuple:
    """Flat (mean, var[, d / d mX, d / d mY[, d^2 / d mX^2, d mX d mY, d mY^2]]) per region of
    ``jfs`` (one phase: the same b, g, d and c), each h of the Gaussian with x's exact mean M and
    variance V (one :func:`.series.group_moments` for all). The slopes: dF/dM analytic (V held),
    dM/dmX = 1, dM/dmY = b g e^{-g^2 vY / 2} cos(g mY + d) (V's own slope left out). With
    ``slopes`` = 2 the derivatives of the smoothed mean itself, V's dependence on mY kept
    (F_V = F2 / 2 by the heat equation; F1..F4 the derivatives in M of
    :func:`.series.group_moments`): f_Y = F1 M_y + F2 V_y / 2, f_XX = F2,
    f_XY = F2 M_y + F3 V_y / 2, f_YY = F2 M_y^2 + F1 M_yy + F3 M_y V_y + F2 V_yy / 2
    + F4 V_y^2 / 4, M_yy = -b g^2 e^{-g^2 vY / 2} sin(g mY + d). ``trig``: (e^{-g^2 vY / 2},
    sin, cos of g mY + d) where the caller has them."""
    ph = jfs[0].phase
    e1, st, ct = trig if trig is not None else (dr.exp(-0.5 * ph.g ** 2 * vy), *dr.sincos(ph.g * my + ph.d))
    es = e1 * st
    var_s = 0.5 * (1.0 - e1 ** 4 * (ct * ct - st * st)) - es * es
    cov = ph.g * cxy * e1 * ct
    mean = mx + ph.b * es + c
    var = dr.maximum(vx + ph.b ** 2 * dr.maximum(var_s, 0.0) + 2.0 * ph.b * cov, 0.0)
    outs = series.group_moments([jf.fit for jf in jfs], KERNELS["gaussian"], mean, var,
                                slopes >= 1, 4 if slopes >= 2 else 0, cells=True)
    if not slopes:
        return tuple(v for o in outs for v in o)
    dm_dy = (ph.b * ph.g) * e1 * ct
    if slopes < 2:
        return tuple(v for m1, v, d in outs for v in (m1, v, d, d * dm_dy))
    dm_dyy = -(ph.b * ph.g ** 2) * es
    spread = e1 ** 4 - e1 * e1                  # d var_s / d mY = g sin 2t (e1^4 - e1^2)
    dv_dy = (ph.b ** 2 * ph.g) * (2.0 * st * ct) * spread - (2.0 * ph.b * ph.g ** 2) * cxy * es
    dv_dyy = ((2.0 * ph.b ** 2 * ph.g ** 2) * (ct * ct - st * st) * spread
              - (2.0 * ph.b * ph.g ** 3) * cxy * e1 * ct)
    out = []
    for m1, v, f1, f2, f3, f4 in outs:
        f_yy = (f2 * dm_dy * dm_dy + f1 * dm_dyy + f3 * dm_dy * dv_dy + 0.5 * f2 * dv_dyy
                + 0.25 * f4 * dv_dy * dv_dy)
        out += [m1, v, f1, f1 * dm_dy + 0.5 * f2 * dv_dy, f2, f2 * dm_dy + 0.5 * f3 * dv_dy, f_yy]
    return tuple(out)


def outputs(slopes: int) -> int:
    """Values per region: mean, var; 2 slopes (``slopes`` >= 1); 3 second derivatives (2)."""
    return (2, 4, 7)[min(int(slopes), 2)]


def moments(jf: JacobiFit, mx, my, vx, vy, cxy, c=0.0, shared: dict | None = None):
    """(E h(x), Var h(x)) for x = X + b sin(g Y + d) + c, (X, Y) jointly Gaussian
    (``shared``: see :func:`series_moments`)."""
    return group_moments([jf], [c], mx, my, vx, vy, cxy, shared)[0]


def group_moments(jfs: list, cs: list, mx, my, vx, vy, cxy, shared: dict | None = None,
                  slopes: int = 0) -> list:
    """[(E h_j, Var h_j)] of regions of one phase (the same X, Y, g and switch; constants c_j
    apart: a colour's channels, s1 and s2 = s1 + 1.5) in one :func:`.branch.choose`, so that
    the series branch emits the per-term attenuations and rotations once for all of them
    (with ``slopes``: (E h_j, Var h_j, d E h_j / d mX, d E h_j / d mY); with ``slopes`` = 2 also
    d^2 E h_j / d mX^2, d mX d mY, d mY^2)."""
    small = vx < jfs[0].switch ** 2
    keys = [(jf.phase.b, jf.phase.d, jf.phase.c, c if isinstance(c, (int, float)) else id(c))
            for jf, c in zip(jfs, cs)]          # equal keys: one phase, one local form
    cs = [c + jf.phase.c for jf, c in zip(jfs, cs)]
    shared = {} if shared is None else shared
    angles = {}                                 # d -> (sin, cos) of g mY + d, for the local forms
    for jf, c in zip(jfs, cs):
        ty = rotation_tables(jf, mx, my, c, shared)[1]  # outside the branch: shared by the phase's regions
        if len(ty) > 1:
            angles[jf.phase.d] = (ty[1][1], ty[1][0])

    def local():        # a Gaussian mixture over Y where sin is not linear over its spread
        return jacobi_mixture.group_local(local_moments, jfs, cs, keys, mx, my, vx, vy, cxy, slopes, angles)

    def series_form(recurrent: bool):
        # a copy: what the series makes inside this branch stays in it (a symbolic branch's
        # variables cannot be read by another branch)
        inner, out = dict(shared), []
        attenuations = jacobi_attenuation.table if recurrent else jacobi_attenuation.rows
        inner.update(attenuations(jfs, vx, vy, cxy))
        for jf, c in zip(jfs, cs):
            m1, m2, *d = series_moments(jf, mx, my, vx, vy, cxy, c, inner, slopes)
            out += [m1, dr.maximum(m2 - m1 * m1, 0.0), *d]
        return tuple(out)

    def wide():         # the attenuations by recurrences where they stay in float32's range
        return choose(jacobi_attenuation.in_range(jfs, vx, vy, cxy), lambda: series_form(True),
                      lambda: series_form(False), like=(mx, my, vx, vy, cxy, *cs))
    flat = choose(small, local, wide, like=(mx, my, vx, vy, cxy, *cs))
    w = outputs(slopes)
    return [flat[w * j:w * j + w] for j in range(len(jfs))]


def covariance(ctx, i: int, j: int, vi, vj):
    """Cov of nodes i and j: the correlation of their affine gradients, scaled to their own
    variances (0 where a gradient is unknown)."""
    gi, gj = ctx.grad(i), ctx.grad(j)
    if gi is None or gj is None:
        return 0.0
    dot, ni, nj = 0.0, 0.0, 0.0
    for a, b in zip(gi, gj):
        dot, ni, nj = dot + a * b, ni + a * a, nj + b * b
    rho = dr.clip(dot * dr.rsqrt(dr.maximum(ni * nj, 1e-30)), -1.0, 1.0)
    return rho * dr.sqrt(dr.maximum(vi * vj, 0.0))


class JacobiFamily(RegionFamily):
    """Region-only family for the Gaussian rule: periodic regions of a perturbed phase."""

    name = "jacobi"
    order = 199.0            # before the plain periodic family: it takes these regions

    def regions(self, program: Program, choices: dict) -> list[FamilyRegion]:
        def gauss(ms) -> bool:
            return all(getattr(choices.get(m), "rule", None) == "gaussian" for m in ms)
        ones, products = [], []         # (root, members, jf, scalar)
        for r in find_regions(program):
            if not gauss(r.members):
                continue
            jf = _cached(program, ("one", r.root), lambda: build(program, r))
            if jf is not None:
                ones.append((r, jf))
        for root, scalar, factors in find_products(program):
            members = {root, *program.nodes[root].args, *factors[0].members, *factors[1].members}
            members -= {scalar}
            if not gauss(members):
                continue
            jf = _cached(program, ("product", root), lambda: build_product(program, factors))
            if jf is not None:
                products.append((root, members, jf, scalar))
        taken = (tuple(r.root for r, _ in ones), tuple(p[0] for p in products))     # by the choices
        entries = _cached(program, ("one phase", taken), lambda: one_phase(
            program, [(r.root, r.members, jf, None, r) for r, jf in ones] + [(*p, None) for p in products]))
        selects = find_selects(program, choices, {r.root for r, _ in ones})
        selects = _with_beats(program, selects, {root: jf for root, _, jf, scalar in entries if scalar is None})
        read = {j for sm in selects for j in (sm.cond, sm.a, sm.b)}     # their slopes are read
        groups: dict = {}
        for root, _, jf, _ in entries:
            groups.setdefault(_group_key(jf), []).append((root, jf))
        out = []
        for root, members, jf, scalar in entries:
            group = tuple(groups[_group_key(jf)])
            slopes = ORDER if any(r in read for r, _ in group) else 0
            out.append(self._region(root, members, jf, scalar, (group, slopes)))
        return out + [FamilyRegion(self.name, sm.root, frozenset({sm.root}), (sm.cond, sm.a, sm.b), sm)
                      for sm in selects]

    def _region(self, root: int, members, jf: JacobiFit, scalar: int | None,
                group: tuple = ((), 0)) -> FamilyRegion:
        ph = jf.phase
        extra = [scalar] if scalar is not None else []
        boundary = tuple(dict.fromkeys([j for j, _ in ph.xs] + [ph.y] + extra))
        return FamilyRegion(self.name, root, frozenset(members), boundary, (jf, scalar, group))

    def region(self, ctx, region: FamilyRegion, operands, choice):
        slopes = ctx.shared("jacobi_slopes")     # node -> G (select_mix)
        hessians = ctx.shared("jacobi_hessians")     # node -> F^T E[Hess] F (select_mix)
        phases = ctx.shared("jacobi_phases")     # node -> its phase moments (select_beat)
        if isinstance(region.data, SelectMix):
            return mixture(ctx, region.data, operands, slopes, hessians, phases)
        jf, scalar, (group, want_slopes) = region.data
        ph = jf.phase
        rv = dict(zip(region.boundary, operands))
        Y = rv[ph.y]

        def cov(i, j):
            return rv[i].var if i == j else covariance(ctx, i, j, rv[i].var, rv[j].var)
        mx = sum(w * rv[j].mean for j, w in ph.xs)
        vx = sum(wi * wj * cov(i, j) for i, wi in ph.xs for j, wj in ph.xs)
        cxy = sum(w * cov(j, ph.y) for j, w in ph.xs)
        shared = ctx.shared("jacobi_tables")    # lives as long as ctx
        done = ctx.shared("jacobi_groups")     # the group's regions at once
        key = tuple(root for root, _ in group)
        if key not in done:
            parts: dict = {}             # one array per distinct set of uniform terms
            cs = [parts.setdefault(g.phase.uniform_terms, _uniform_part(ctx, g.phase)) for _, g in group]
            done[key] = dict(zip(key, group_moments([g for _, g in group], cs, mx, Y.mean, vx,
                                                    Y.var, cxy, shared, want_slopes)))
            if want_slopes and scalar is None:      # the group's phases, for select_beat
                grad_x = combine([(w, ctx.grad(j)) for j, w in ph.xs])
                for (r, g), c in zip(group, cs):
                    tables = rotation_tables(g, mx, Y.mean, c + g.phase.c, shared)
                    phases[r] = (g, *tables, grad_x, ctx.grad(ph.y))
        mean, var, *d = done[key][region.root]
        if d and scalar is None:        # G = dEh/dmX F^T grad X + dEh/dmY F^T grad Y
            grad_x = combine([(w, ctx.grad(j)) for j, w in ph.xs])
            slopes[region.root] = combine([(d[0], grad_x), (d[1], ctx.grad(ph.y))])
            if len(d) == 5:
                hessians[region.root] = hessian(grad_x, ctx.grad(ph.y), *d[2:])
        if scalar is None:
            return mean, var
        w = rv[scalar]          # independent of the phase: E[w q] = E w E q
        sq = (var + mean * mean) * (w.var + w.mean * w.mean)
        mean = mean * w.mean
        return mean, dr.maximum(sq - mean * mean, 0.0)


def _with_beats(program: Program, selects: list, fits: dict) -> list:
    """The selects with their condition's beat group (:mod:`.select_beat`): the selects of one
    condition whose regions are all one-phase regions of this family, each with its pairs."""
    beats: dict = {}
    for sm in selects:
        if {sm.cond, sm.a, sm.b} <= set(fits):
            pairs = _cached(program, ("beat", sm.root), lambda sm=sm: beat_pairs(
                program, fits[sm.cond], fits[sm.a], fits[sm.b]))
            if pairs is not None:
                beats.setdefault((sm.cond, pairs.inputs), []).append((sm.root, sm.cond, sm.a, sm.b, pairs))
    group = {m[0]: tuple(ms) for ms in beats.values() for m in ms}
    return [replace(sm, beat=group[sm.root]) if sm.root in group else sm for sm in selects]


def _uniform_part(ctx, ph: Perturbed):
    """sum_j w_j U_j, the phase's uniform terms at their values."""
    return sum(w * ctx.plain(j) for j, w in ph.uniform_terms)


def _group_key(jf: JacobiFit) -> tuple:
    """Regions with equal keys share X, Y, g and the switch: one :func:`group_moments`."""
    return (jf.phase.xs, jf.phase.y, jf.phase.g, jf.switch)


_BUILDS: dict = {}


def _cached(program: Program, key: tuple, make):
    """``make()`` once per program structure and region (the fits name nodes by index)."""
    key = (program.fingerprint(), *key)
    if key not in _BUILDS:
        _BUILDS[key] = make()
    return _BUILDS[key]
