"""Sums of products of one-phase periodic functions of two phases (the checkerboard), Gaussian.

A *two-phase product region* is a sub-DAG of add / sub / neg / mul (and constants) whose root
expands to h = sum_j c_j f_j(x) g_j(y), with every f_j a node that is a function of one phase
x = a z1 + b (:mod:`.regions`; 1 allowed) and every g_j of a second phase y of another input
node z2. Its operands are the factor nodes (smoothed by their own rules: exact in one phase) and
the two phase arguments. For the Gaussian, with (X, Y) jointly normal, Cov(X, Y) = c (from the
affine gradients, c = g_x . g_y):

    E f(X) g(Y) = E f(X) E g(Y)
                  + sum_{k, l != 0} a_k b_l e^{2 pi i (k mx + l my)}
                    e^{-2 pi^2 (k^2 vx + l^2 vy)} (e^{-4 pi^2 k l c} - 1)

(the joint characteristic function; a_k, b_l the factors' Fourier coefficients, computed on the
host by :func:`.fit.fourier`). The first term is exact for every sigma (the factors' one-phase
rules); the correlation term is truncated at |k|, |l| <= :data:`KMAX` (exact for sigma above
about 0.1 period). Below :data:`S_LOCAL` periods, where factors are piecewise constant, the
covariance is local instead: each factor is locally const + sum_i D_i H(X - p_i) (nearest image
of every jump), and Cov(H(X - p), H(Y - q)) = int_0^rho phi_2(h, k; r) dr with h, k the jumps'
standardised distances (Plackett's identity; 8-node Gauss-Legendre in r, rho clamped to
+-:data:`RHO_MAX`); where every jump but the nearest of each phase lies :data:`NEAR_SIGMAS`
sigma away, only the nearest pair (per packet, :func:`_jump_cov`). E h^2 is the same rule applied
to h^2, whose factor products f_i f_j must be linear combinations of the factors and 1 (true for
0/1 factors such as steps); otherwise, and for regions that read a uniform, the nodes keep their
per-node rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..families.base import Region as FamilyRegion, RegionFamily
from ..ir import Program
from . import fit
from .branch import choose
from .regions import Region, one_phase_region, phase_labels

KMAX = 8                   # correlation terms |k|, |l| <= KMAX
COEF_TOL = 1e-5            # correction terms with |C_kl| below this are dropped
S_LOCAL = 0.1             # local (jump) covariance below this sigma, in periods
RHO_MAX = 0.995
NEAR_SIGMAS = 6.0          # only the nearest jump per phase where the others lie this many sigma away
GL_RHO = np.polynomial.legendre.leggauss(8)
MAX_PRODUCTS = 8           # expansions with more products are not collapsed
LINEAR_OPS = ("add", "sub", "neg", "mul")
TWO_PI2 = 2.0 * math.pi ** 2


@dataclass
class Phase:
    """One phase of a region: x = scale * (value of node ``arg``)."""

    arg: int
    scale: float


@dataclass
class ProductFit:
    """Host data of a region: h = sum coef f g as {(f, g): coef} (None: the factor 1), the
    correction coefficients C_kl (k > 0, l != 0) of h and of h^2."""

    phases: tuple
    terms: dict
    terms_sq: dict
    corr: list
    corr_sq: list
    jumps: list | None = None       # [(p, q, W)] local covariance weights of h (None: Fourier)
    jumps_sq: list | None = None


def _mul(a: dict, b: dict) -> dict | None:
    """Product of two expansions; None where two factors of one phase would multiply."""
    out: dict = {}
    for (fa, ga), ca in a.items():
        for (fb, gb), cb in b.items():
            if (fa is not None and fb is not None) or (ga is not None and gb is not None):
                return None
            key = (fa if fa is not None else fb, ga if ga is not None else gb)
            out[key] = out.get(key, 0.0) + ca * cb
    return out


def _expand(program: Program, i: int, labels: dict, zs: list, memo: dict):
    """{(f, g): coef} with node i = sum coef f g, or None; ``zs`` collects the two phases' z."""
    if i in memo:
        return memo[i]
    n = program.nodes[i]
    lab = labels.get(i)
    out = None
    if lab == "const":
        out = {(None, None): float(n.value)} if n.op == "const" else None
    elif isinstance(lab, tuple):
        if lab[0] not in zs and len(zs) < 2:
            zs.append(lab[0])
        if lab[0] in zs:
            out = {(i, None): 1.0} if zs.index(lab[0]) == 0 else {(None, i): 1.0}
    elif n.op in LINEAR_OPS:
        parts = [_expand(program, a, labels, zs, memo) for a in n.args]
        if all(p is not None for p in parts):
            if n.op == "neg":
                out = {k: -c for k, c in parts[0].items()}
            elif n.op == "mul":
                out = _mul(parts[0], parts[1])
            else:
                sign = 1.0 if n.op == "add" else -1.0
                out = dict(parts[0])
                for k, c in parts[1].items():
                    out[k] = out.get(k, 0.0) + sign * c
    if out is not None and len(out) > MAX_PRODUCTS:
        out = None
    memo[i] = out
    return out


def _two_phase(expansion) -> bool:
    return expansion is not None and any(f is not None and g is not None for f, g in expansion)


def find_products(program: Program) -> list[tuple[int, tuple, dict, list]]:
    """(root, phase regions per factor, expansion, members) of every two-phase product region."""
    labels, leaves = phase_labels(program)
    consumers = program.consumers()
    found, exps = [], {}
    for i in program.live:
        if isinstance(labels.get(i), tuple) or program.nodes[i].op not in LINEAR_OPS:
            continue
        zs: list = []
        e = _expand(program, i, labels, zs, {})
        exps[i] = (e, tuple(zs)) if _two_phase(e) else None
    outputs = set(program.outputs)
    for i, ez in exps.items():
        if ez is None:
            continue
        if i not in outputs and all(exps.get(c) is not None and exps[c][1] == ez[1]
                                    for c in consumers[i]):
            continue
        members, stack = set(), [i]
        while stack:
            j = stack.pop()
            if j in members or isinstance(labels.get(j), tuple) or labels.get(j) == "const":
                continue
            members.add(j)
            stack.extend(program.nodes[j].args)
        regions = {f: one_phase_region(program, f, labels, leaves)
                   for pair in ez[0] for f in pair if f is not None}
        found.append((i, regions, ez[0], sorted(members)))
    return found


def _grid_values(program: Program, region: Region, x: np.ndarray) -> np.ndarray:
    h, _ = fit.evaluator(program, region)
    return h(x)


def _reduce_square(terms: dict, regions: dict, program: Program) -> dict | None:
    """h^2 as {(f, g): coef}, each factor product f_i f_j rewritten as a combination of the
    factors of its phase and 1 (least squares on a grid; None if that is not exact)."""
    x = (np.arange(4096) + 0.5) / 4096.0
    vals = {f: _grid_values(program, r, x) for f, r in regions.items()}

    def combine(a, b, side):
        if a is None or b is None:
            return {a if a is not None else b: 1.0}
        same = [f for f in vals if f is not None and _side(f, terms) == side]
        basis = np.stack([np.ones_like(x)] + [vals[f] for f in same], axis=1)
        target = vals[a] * vals[b]
        w, *_ = np.linalg.lstsq(basis, target, rcond=None)
        if np.max(np.abs(basis @ w - target)) > 1e-9:
            return None
        out = {None: float(w[0])} if abs(w[0]) > 1e-12 else {}
        out.update({f: float(c) for f, c in zip(same, w[1:]) if abs(c) > 1e-12})
        return out

    sq: dict = {}
    items = list(terms.items())
    for fi, gi in [(a, b) for a in items for b in items]:
        (f1, g1), c1 = fi
        (f2, g2), c2 = gi
        fx, gy = combine(f1, f2, 0), combine(g1, g2, 1)
        if fx is None or gy is None:
            return None
        for f, cf in fx.items():
            for g, cg in gy.items():
                sq[(f, g)] = sq.get((f, g), 0.0) + c1 * c2 * cf * cg
    return {k: c for k, c in sq.items() if abs(c) > 1e-12}


def _side(f: int, terms: dict) -> int:
    return 0 if any(a == f for a, _ in terms) else 1


def correction(terms: dict, coefs: dict) -> list:
    """[(k, l, C_kl)] for k = 1..KMAX, l = +-1..KMAX: C_kl = sum coef a_k b_l (both factors)."""
    out = []
    for k in range(1, KMAX + 1):
        for l in [*range(-KMAX, 0), *range(1, KMAX + 1)]:
            c = 0j
            for (f, g), w in terms.items():
                if f is None or g is None:
                    continue
                b = coefs[g][abs(l)]
                c += w * coefs[f][k] * (b if l > 0 else np.conj(b))
            if abs(c) > COEF_TOL:
                out.append((k, l, complex(c)))
    return out


def build(program: Program, regions: dict, terms: dict) -> ProductFit | None:
    """The host fit of one product region (None where it cannot be made exact in form)."""
    phases = []
    for side in (0, 1):
        ph = {(r.arg, r.scale) for f, r in regions.items() if _side(f, terms) == side}
        if len(ph) != 1:
            return None           # factors of one z on different phases: not handled
        phases.append(Phase(*ph.pop()))
    coefs = {}
    for f, r in regions.items():
        h, _ = fit.evaluator(program, r)
        try:
            edges = [0.0, *fit.breakpoints(program, r), 1.0]
        except fit.FitError:
            return None
        coefs[f] = fit.fourier(h, edges, KMAX)
    sq = _reduce_square(terms, regions, program)
    if sq is None:
        return None
    pf = ProductFit(tuple(phases), terms, sq, correction(terms, coefs), correction(sq, coefs))
    steps = {f: _jumps(program, r) for f, r in regions.items()}
    if all(j is not None for j in steps.values()):
        pf.jumps, pf.jumps_sq = jump_pairs(terms, steps), jump_pairs(sq, steps)
    return pf


def _jumps(program: Program, region: Region) -> dict | None:
    """{p: D} jumps of a piecewise-constant factor within a period; None if it is not one."""
    h, _ = fit.evaluator(program, region)
    try:
        edges = [0.0, *fit.breakpoints(program, region), 1.0]
    except fit.FitError:
        return None
    return jumps_of(h, edges)


def jumps_of(h, edges: list[float]) -> dict | None:
    """{p: D} jumps of h (period 1, numpy in and out) at its break points ``edges`` (0 and 1
    included); None unless h is constant between them."""
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a > 1e-9:
            v = h(np.linspace(a, b, 66)[1:-1])
            if np.ptp(v) > 1e-12:
                return None
    out: dict = {}
    for p in sorted({e % 1.0 for e in edges}):
        d = float(h(np.array([p + 1e-9]))[0] - h(np.array([p - 1e-9 + (1.0 if p < 1e-9 else 0.0)]))[0])
        if abs(d) > 1e-12:
            out[round(p, 12)] = d
    return out


def jump_pairs(terms: dict, steps: dict) -> list:
    """[(p, q, W)]: W = sum_j coef_j D^f_j(p) D^g_j(q) over the products of two factors."""
    acc: dict = {}
    for (f, g), w in terms.items():
        if f is None or g is None:
            continue
        for p, dp in steps[f].items():
            for q, dq in steps[g].items():
                acc[(p, q)] = acc.get((p, q), 0.0) + w * dp * dq
    return [(p, q, w) for (p, q), w in acc.items() if abs(w) > 1e-12]


def _standardised(jumps: list, mx, my, sx, sy) -> dict:
    """{("x", p) or ("y", q): nearest-image distance (p - mx) / sx (clipped to +-40)}."""
    std = {}
    for p, q, _ in jumps:
        for key, m, s in ((("x", p), mx, sx), (("y", q), my, sy)):
            if key not in std:
                d = key[1] - m
                std[key] = dr.clip((d - dr.round(d)) / s, -40.0, 40.0)
    return std


def _plackett(h, k, rho):
    """int_0^rho phi_2(h, k; r) dr (8-node Gauss-Legendre in r)."""
    acc = 0.0
    hk, h2k2 = h * k, h * h + k * k
    for t, w in zip(*GL_RHO):
        r = rho * (0.5 * (float(t) + 1.0))
        acc = acc + (0.5 * float(w)) * dr.rsqrt(1.0 - r * r) * dr.exp(-(h2k2 - 2.0 * r * hk) * (0.5 / (1.0 - r * r)))
    return acc * rho * (1.0 / (2.0 * math.pi))


def _local_cov(jumps: list, mx, my, sx, sy, rho):
    """sum W int_0^rho phi_2(h, k; r) dr, h = (p - mx) / sx, k = (q - my) / sy (nearest images)."""
    std = _standardised(jumps, mx, my, sx, sy)
    out = 0.0
    for p, q, wt in jumps:
        out = out + wt * _plackett(std[("x", p)], std[("y", q)], rho)
    return out


def _nearest_gap(positions: list) -> float:
    """The smallest distance between two of ``positions`` on the unit circle (1 for one)."""
    ps = sorted(positions)
    return min([b - a for a, b in zip(ps, ps[1:])] + [1.0 - ps[-1] + ps[0]])


def _nearest_cov(jumps: list, mx, my, sx, sy, rho):
    """:func:`_local_cov` from the nearest jump of each phase alone, for lanes where every other
    one (at least half the smallest gap away) lies NEAR_SIGMAS sigma away: the integrand is at
    most exp(-max(h^2, k^2) / 2) (the quadratic form's minimum over the other variable), so each
    pair left out adds below |W| rho e^-18 / (2 pi) ~ 2.4e-9 |W|. One Plackett integral instead
    of one per pair, and none per packet where the nearest pair is that far too."""
    std = _standardised(jumps, mx, my, sx, sy)
    ps, qs = list(dict.fromkeys(p for p, _, _ in jumps)), list(dict.fromkeys(q for _, q, _ in jumps))
    weights = {(p, q): w for p, q, w in jumps}

    def nearest(axis, positions):
        best = std[(axis, positions[0])]
        index = dr.zeros(dr.uint32_array_t(type(best)), dr.width(best))
        for i, p in enumerate(positions[1:], 1):
            closer = dr.abs(std[(axis, p)]) < dr.abs(best)
            best, index = dr.select(closer, std[(axis, p)], best), dr.select(closer, i, index)
        return best, index
    h, ix = nearest("x", ps)
    k, iy = nearest("y", qs)
    w = 0.0
    for i, p in enumerate(ps):
        for j, q in enumerate(qs):
            if weights.get((p, q), 0.0) != 0.0:
                w = dr.select((ix == i) & (iy == j), weights[(p, q)], w)
    # the nearest pair itself is as negligible where one of its jumps lies NEAR_SIGMAS away
    # (most lanes: inside a cell, away from the other phase's edges): no integral per packet
    far = dr.maximum(dr.abs(h), dr.abs(k)) >= NEAR_SIGMAS
    return choose(far, lambda: dr.zeros(type(h), dr.width(h)), lambda: w * _plackett(h, k, rho),
                  like=(h, k, rho, w))


def _one_jump_near(positions, m, s):
    """Per lane: at most one image of the jumps at ``positions`` lies within NEAR_SIGMAS s of
    the mean m (each jump's nearest image at t = |d - round(d)| and the next at 1 - t)."""
    reach = NEAR_SIGMAS * s
    count = 0
    for p in positions:
        d = p - m
        t = dr.abs(d - dr.round(d))
        count = count + dr.select(t < reach, 1, 0) + dr.select(1.0 - t < reach, 1, 0)
    return count <= 1


def _jump_cov(jumps: list, mx, my, sx, sy, rho):
    """The local covariance: :func:`_nearest_cov` per packet where it holds (per lane, at most
    one jump of each phase within NEAR_SIGMAS sigma), else every pair."""
    ps, qs = {p for p, _, _ in jumps}, {q for _, q, _ in jumps}
    if len(ps) * len(qs) == 1:
        return _local_cov(jumps, mx, my, sx, sy, rho)
    near = _one_jump_near(ps, mx, sx) & _one_jump_near(qs, my, sy)
    return choose(near, lambda: _nearest_cov(jumps, mx, my, sx, sy, rho),
                  lambda: _local_cov(jumps, mx, my, sx, sy, rho), like=(mx, my, sx, sy, rho))


def expect(terms: dict, corr: list, jumps, means: dict, mx, my, vx, vy, cxy):
    """E sum coef f(X) g(Y): products of the factors' means plus the correlation terms."""
    out = 0.0
    for (f, g), w in terms.items():
        t = w
        if f is not None:
            t = t * means[f]
        if g is not None:
            t = t * means[g]
        out = out + t
    if jumps is None:
        return out + _fourier_cov(corr, mx, my, vx, vy, cxy)
    sx, sy = dr.sqrt(dr.maximum(vx, 0.0)), dr.sqrt(dr.maximum(vy, 0.0))
    rho = dr.clip(cxy / dr.maximum(sx * sy, 1e-30), -RHO_MAX, RHO_MAX)
    return out + choose(dr.maximum(sx, sy) < S_LOCAL,
                        lambda: _jump_cov(jumps, mx, my, dr.maximum(sx, 1e-20), dr.maximum(sy, 1e-20), rho),
                        lambda: _fourier_cov(corr, mx, my, vx, vy, cxy), like=(mx, my, vx, vy, cxy))


def _fourier_cov(corr: list, mx, my, vx, vy, cxy):
    """sum C_kl e^{2 pi i (k mx + l my)} e^{-2 pi^2 (k^2 vx + l^2 vy)} (e^{-4 pi^2 k l c} - 1)."""
    out = 0.0
    if not corr:
        return out
    sx, cx = dr.sincos(2.0 * math.pi * mx)
    sy, cy = dr.sincos(2.0 * math.pi * my)
    ks = {}
    for k, l, _ in corr:          # e^{i 2 pi k mx}, e^{i 2 pi l my} by repeated rotation
        ks.setdefault(("x", k), None)
        ks.setdefault(("y", abs(l)), None)
    rot = {}
    for axis, s1, c1 in (("x", sx, cx), ("y", sy, cy)):
        top = max(k for a, k in ks if a == axis)
        sn, cs = s1, c1
        for k in range(1, top + 1):
            rot[(axis, k)] = (cs, sn)
            sn, cs = sn * c1 + cs * s1, cs * c1 - sn * s1
    for k, l, c in corr:
        cxk, sxk = rot[("x", k)]
        cyl, syl = rot[("y", abs(l))]
        syl = syl if l > 0 else -syl
        cos_t = cxk * cyl - sxk * syl            # cos / sin of 2 pi (k mx + l my)
        sin_t = sxk * cyl + cxk * syl
        base = k * k * vx + l * l * vy
        att = dr.exp(-TWO_PI2 * (base + 2.0 * k * l * cxy)) - dr.exp(-TWO_PI2 * base)
        out = out + 2.0 * att * (c.real * cos_t - c.imag * sin_t)
    return out


def phase_moments(ctx, pf: ProductFit, args: dict):
    """(mx, my, vx, vy, cxy) of the two phases of ``pf`` (means reduced to [-1/2, 1/2]) from
    their argument nodes' RVs ``args``; the covariance from the affine gradients, scaled to
    the operands' own variances."""
    (px, py) = pf.phases
    ax, ay = args[px.arg], args[py.arg]
    mx = ax.mean * px.scale
    my = ay.mean * py.scale
    mx, my = mx - dr.round(mx), my - dr.round(my)
    vx, vy = ax.var * px.scale ** 2, ay.var * py.scale ** 2
    gx, gy = ctx.grad(px.arg), ctx.grad(py.arg)
    cxy = 0.0
    if gx is not None and gy is not None:
        dot, nx, ny = 0.0, 0.0, 0.0
        for a, b in zip(gx, gy):
            dot, nx, ny = dot + a * b, nx + a * a, ny + b * b
        rho = dr.clip(dot * dr.rsqrt(dr.maximum(nx * ny, 1e-30)), -1.0, 1.0)
        cxy = rho * dr.sqrt(dr.maximum(vx * vy, 0.0))
    return mx, my, vx, vy, cxy


_BUILDS: dict = {}


def cached_build(program: Program, regions: dict, terms: dict, members: list):
    """:func:`build` once per distinct sub-DAG (plans made later, e.g. inside a recorded
    Mitsuba call, must not run the host fit again)."""
    nodes = sorted(set(members).union(*(r.members for r in regions.values())))
    local = {m: j for j, m in enumerate(nodes)}
    rows = []
    for m in nodes:
        n = program.nodes[m]
        args = tuple(("m", local[a]) if a in local else ("n", a, program.nodes[a].value)
                     for a in n.args)
        rows.append((n.op, n.params, args))
    # absolute indices too: the fit names the factor and phase nodes by index
    key = (tuple(nodes), tuple(rows), tuple(sorted(terms.items(), key=repr)))
    if key not in _BUILDS:
        _BUILDS[key] = build(program, regions, terms)
    return _BUILDS[key]


class TwoPhaseFamily(RegionFamily):
    """Region-only family for the Gaussian rule: sums of products of two phases' functions."""

    name = "two_phase"
    order = 201.0

    def regions(self, program: Program, choices: dict) -> list[FamilyRegion]:
        out = []
        for root, regions, terms, members in find_products(program):
            if any(getattr(choices.get(m), "rule", None) != "gaussian" for m in members):
                continue
            pf = cached_build(program, regions, terms, members)
            if pf is None:
                continue
            factors = tuple(sorted(regions))
            boundary = factors + tuple(dict.fromkeys(p.arg for p in pf.phases))
            out.append(FamilyRegion(self.name, root, frozenset(members), boundary, (pf, factors)))
        return out

    def region(self, ctx, region: FamilyRegion, operands, choice):
        pf, factors = region.data
        means = {f: rv.mean for f, rv in zip(factors, operands)}
        mx, my, vx, vy, cxy = phase_moments(ctx, pf, dict(zip(region.boundary, operands)))
        m1 = expect(pf.terms, pf.corr, pf.jumps, means, mx, my, vx, vy, cxy)
        m2 = expect(pf.terms_sq, pf.corr_sq, pf.jumps_sq, means, mx, my, vx, vy, cxy)
        return m1, dr.maximum(m2 - m1 * m1, 0.0)
