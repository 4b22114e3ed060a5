"""Two nested selects with one constant branch (bricks' mortar over brick colour), Gaussian.

bricks' colour is ``select(mh, K, select(mv, K, X))``: the mortar colour K where the horizontal
mortar ``mh`` (a 0/1 function of fract(v / 5)) or the vertical one ``mv`` (a select-phase
region, ``select(odd_row(v), A(u), B(u))`` with the row parity a function of fract(v / 10))
holds, else the brick colour X (Gabor noise). The per-node select rules take mh independent of
mv, but both read v's phase (fract(v / 5) = fract(2 v / 10)): the mortar band starts where the
parity flips.

With W = (1 - mh)(1 - mv), the brick indicator (0/1), the tree is K + W (X - K), so with X
independent of the phases (as the per-node rules take it)

    E = K + E W (E X - K),        E[.^2] = K^2 + E W (E X^2 - K^2).

Expanding mv = sum_t w_t f_t(y) g_t(x) (:mod:`.select_phase`), W = sum c_j phi_j(y) g_j(x) with
phi in {1 - mh, (1 - mh) odd_row}: functions of one phase y of v (the smaller fundamental),
fitted on the host like a one-phase region (:func:`.series.build_function`) and smoothed by
:func:`.series.moments`; E W is the two-phase product rule of :mod:`.two_phase` (local jump
covariance / joint characteristic function) over those factors. W^2 = W (checked on a grid).
"""

from __future__ import annotations

import drjit as dr
import numpy as np

from ..families.base import Region as FamilyRegion, RegionFamily
from ..ir import Program
from ..kernels import KERNELS
from . import fit, series
from .regions import affine_of, merge_labels, one_phase_region, phase_labels
from .select_phase import find_selects, on_phase
from .two_phase import KMAX, Phase, ProductFit, correction, expect, jump_pairs, jumps_of, phase_moments

GRID = 512


def _fixed(program: Program, i: int):
    """("const", value) or ("uniform", name) for a constant or uniform node, else None."""
    n = program.nodes[i]
    if n.op == "const":
        return ("const", float(n.value))
    return ("uniform", n.name) if n.op == "uniform" else None


def _edges(program: Program, regions) -> list[float]:
    pts = sorted({p for r in regions for p in fit.breakpoints(program, r)})
    return [0.0, *pts, 1.0]


class TreeFit:
    """Host data of one tree: the factor fits phi (one phase of v) and W's product fit."""

    def __init__(self, phis: dict, pf: ProductFit, u_factors: tuple) -> None:
        self.phis, self.pf, self.u_factors = phis, pf, u_factors


_FITS: dict = {}


def find_trees(program: Program) -> list[tuple]:
    """(root, inner select, mh, mv, K (a constant or uniform), X, TreeFit) of every such tree;
    once per program structure (a plan made inside a recorded call must not run the host fit)."""
    key = program.fingerprint()
    if key not in _FITS:
        _FITS[key] = _find_trees(program)
    return _FITS[key]


def _find_trees(program: Program) -> list:
    labels, leaves = phase_labels(program)
    selects = {root: (regions, terms) for root, regions, terms in find_selects(program)}
    out = []
    for i in program.live:
        n = program.nodes[i]
        if n.op != "select":
            continue
        mh, k1, inner = n.args
        if program.nodes[inner].op != "select" or not isinstance(labels.get(mh), tuple):
            continue
        c2, k2, x = program.nodes[inner].args
        K = _fixed(program, k1)
        alpha, beta, mv = affine_of(program, c2)          # c2 = alpha mv + beta
        if K is None or _fixed(program, k2) != K or mv not in selects:
            continue
        regions, terms = selects[mv]
        c2_terms = {k: alpha * w for k, w in terms.items()}
        c2_terms[(None, None)] = c2_terms.get((None, None), 0.0) + beta
        tf = _tree_fit(program, labels, leaves, mh, regions, c2_terms)
        if tf is not None:
            out.append((i, inner, mh, mv, K, x, tf))
    return out


def _tree_fit(program, labels, leaves, mh, regions, terms) -> TreeFit | None:
    """The fit of W = (1 - mh)(1 - c2), c2 = sum ``terms`` (f, g) (f on the phase of the
    select-phase condition, g on its branches' phase), or None where mh is not a 0/1 function
    of the condition's phase, or W is not 0/1."""
    cond = next(f for f, _ in terms if f is not None)
    lab = merge_labels(labels[mh], labels[cond])
    if lab is None:
        return None
    like = one_phase_region(program, mh if labels[mh][1] == lab[1] else cond, labels, leaves)
    r_mh, r_cond = (on_phase(program, j, labels, leaves, like, multiples=True) for j in (mh, cond))
    if r_mh is None or r_cond is None:
        return None
    h_mh, h_cond = fit.evaluator(program, r_mh)[0], fit.evaluator(program, r_cond)[0]
    grid = (np.arange(GRID) + 0.5) / GRID
    if not np.all(np.isin(h_mh(grid), (0.0, 1.0))):
        return None
    edges = _edges(program, (r_mh, r_cond))
    funcs = {"phi0": lambda y: 1.0 - h_mh(y), "phi1": lambda y: (1.0 - h_mh(y)) * h_cond(y)}

    def breaks(a, b):
        return sorted({p for r in (r_mh, r_cond) for p in fit.breakpoints(program, r, a, b)})
    try:
        phis = {f: series.build_function(h, edges, breaks) for f, h in funcs.items()}
    except fit.FitError:
        return None
    w_terms: dict = {}                     # W = phi0 - sum_t w_t phi(f_t) g_t
    w_terms[("phi0", None)] = 1.0
    for (f, g), w in terms.items():
        key = ("phi1" if f is not None else "phi0", g)
        w_terms[key] = w_terms.get(key, 0.0) - w
    w_terms = {k: c for k, c in w_terms.items() if abs(c) > 1e-12}
    u_factors = tuple(sorted({g for _, g in w_terms if g is not None}))
    if not u_factors:
        return None
    u_regions = {g: regions[g] for g in u_factors}
    hu = {g: fit.evaluator(program, r)[0] for g, r in u_regions.items()}
    yv = {f: h(grid) for f, h in funcs.items()}
    xv = {g: h(grid) for g, h in hu.items()}
    W = sum(c * np.outer(yv[f], xv[g] if g is not None else np.ones(GRID)) for (f, g), c in w_terms.items())
    if not np.all(np.isin(np.round(W, 12), (0.0, 1.0))):
        return None
    coefs, steps = {}, {}
    for f, h in funcs.items():
        coefs[f], steps[f] = fit.fourier(h, edges, KMAX), jumps_of(h, edges)
    for g, r in u_regions.items():
        try:
            e = [0.0, *fit.breakpoints(program, r), 1.0]
        except fit.FitError:
            return None
        coefs[g], steps[g] = fit.fourier(hu[g], e, KMAX), jumps_of(hu[g], e)
    phases = (Phase(like.arg, like.scale), Phase(u_regions[u_factors[0]].arg, u_regions[u_factors[0]].scale))
    if any((r.arg, r.scale) != (phases[1].arg, phases[1].scale) for r in u_regions.values()):
        return None
    corr = correction(w_terms, coefs)
    pf = ProductFit(phases, w_terms, w_terms, corr, corr)
    if all(s is not None for s in steps.values()):
        pf.jumps = pf.jumps_sq = jump_pairs(w_terms, steps)
    return TreeFit(phis, pf, u_factors)


class SelectTreeFamily(RegionFamily):
    """Region-only family for the Gaussian rule: ``select(mh, K, select(mv, K, X))`` with mh a
    0/1 function of one phase and mv a select-phase region on the same phase (see above)."""

    name = "select_tree"
    order = 201.25            # before the select-phase region (it would take mv alone)

    def regions(self, program: Program, choices: dict) -> list[FamilyRegion]:
        out = []
        for root, inner, mh, mv, K, x, tf in find_trees(program):
            if any(getattr(choices.get(m), "rule", None) != "gaussian" for m in (root, inner, mh, mv)):
                continue
            boundary = (x, *tf.u_factors, *dict.fromkeys(p.arg for p in tf.pf.phases))
            out.append(FamilyRegion(self.name, root, frozenset({root, inner}), boundary, (tf, K, (mh, mv))))
        return out

    def region(self, ctx, region: FamilyRegion, operands, choice):
        tf, K, key = region.data
        args = dict(zip(region.boundary, operands))
        done = ctx.shared("select_trees")     # W is shared by the channels
        if key not in done:
            pf = tf.pf
            mx, my, vx, vy, cxy = phase_moments(ctx, pf, args)
            ay = args[pf.phases[0].arg]
            s = pf.phases[0].scale
            gauss = KERNELS["gaussian"]
            means = {f: series.moments(phi, gauss, ay.mean * s, ay.var * (s * s))[0]
                     for f, phi in tf.phis.items()}
            means.update({g: args[g].mean for g in tf.u_factors})
            done[key] = dr.clip(expect(pf.terms, pf.corr, pf.jumps, means, mx, my, vx, vy, cxy), 0.0, 1.0)
        w = done[key]
        K = K[1] if K[0] == "const" else ctx.uniforms[K[1]]
        X = args[region.boundary[0]]
        mean = K + w * (X.mean - K)
        second = K * K + w * (X.var + X.mean * X.mean - K * K)
        return mean, dr.maximum(second - mean * mean, 0.0)


__all__ = ["SelectTreeFamily", "find_trees"]
