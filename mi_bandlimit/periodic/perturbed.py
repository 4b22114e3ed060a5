"""Perturbed-normal regions: the sub-programs of a parallax (bump) mapping, by quadrature.

A parallax mapping (mi_bandlimit.shaders.parallax; Welsh 2004) perturbs the normal with the
partials of a height field that is periodic in one or two phases: the ripples'
h = sin(theta) / 3, theta = 3 |(u, v)| - 15 t, or the bumps' h = sqrt(max(1 - fu^2 - fv^2,
1e-5)), fu = 2 fract(u / 2) - 1. The lighting of the perturbed normal (max(L.n', 0), the
pow-50 highlight) is a non-smooth function of those phases; composed node by node after the
phase, the Gaussian model of every intermediate breaks (Yang & Barnes 2018, supplement,
periodic functions), at small sigma as much as at large.

Detection (:func:`find_perturbed`): a *phase leaf* is ``sin(z)``, ``cos(z)`` (period 2 pi) or
``fract(z)`` (period 1) of a *smooth* varying node z (one with no rough op, :data:`ROUGH_OPS`,
among its ancestors). A *member* is a varying node that reads a phase leaf or a member, and
otherwise only smooth nodes (the *slow* operands: the view direction, the tangent frame,
u / r), constants and uniforms; a node that reads a slow operand and feeds a periodic op
outside the leaves (the shifted coordinates u' = u + h V.T, which the texture reads) is not
a member (:mod:`.shifted` smooths those). A region's root is a member read outside the
members; its members are the root's member ancestors, of one or two phases. Only regions connected to the tangent frame (a member
reading ``dpdu`` / ``dpdv``, or sharing members with such a region) are reported: the
perturbed-normal sub-programs, and the height they share with it.

The smoothed moments: the slow operands at their means, the phases z ~ N(m, C) with C from
their affine gradients (the linearised footprint, exact for an affine phase),
E f = sum_k w_k f(z_k), E f^2 alike (var = E f^2 - (E f)^2):

* one phase of period P: N points d_k = span (k + 1/2 - N/2) / N, weights the wrapped
  Gaussian density at d_k, normalised: locally (s < P/10, span 8 s) the density alone (its
  images lie below e^-18), widely (span P) its Fourier series 1 + 2 sum_{j<=7}
  e^{-2 pi^2 j^2 s^2/P^2} cos(2 pi j d / P) (:func:`mi_bandlimit.periodic.branch.choose`);
* two phases: a rank-1 (Fibonacci) lattice of :data:`LATTICE` points shifted per lane by a
  hash of the input means; locally, through Box-Muller and the Cholesky factor of C (radii at
  the lattice's midpoints, angles shifted per lane: randomised in angle, equal weights); widely
  (the smallest variance of C along any direction >= (0.4 P)^2), on one period cell with
  weights the wrapped Gaussian's Fourier series to the first harmonics,
  1 + 2 sum e^{-2 pi^2 k.C k / P^2} cos(2 pi k.d / P), k in {(1, 0), (0, 1), (1, 1), (1, -1)}
  (the next ones are below 1e-5).

Points and member values are shared by the regions of one phase set within an evaluation, and
with the shifted texture coordinates (:mod:`.shifted`), which also read the weights' slopes
(-grad p at each point: E[grad f] = sum_k D_k f(z_k), Stein's identity). What does not depend
on the lane (the local grid's weights, the wide forms' cosines at the fixed points) is computed
on the host; per lane the 1-D grid takes one exp and one sincos, the lattice four exp and two
sincos: docs/parallax.md has the op counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import drjit as dr

from .. import primitives as P
from ..families.base import RegionFamily, region_of
from ..hashing import INV_2_24, lowbias32
from ..ir import Program
from .branch import choose

ROUGH_OPS = frozenset({"fract", "fract_step", "floor", "sin", "cos", "tan", "sign", "heaviside",
                       "abs", "min", "max", "clamp", "select", "smoothstep"})
PERIODIC_OPS = frozenset({"fract", "fract_step", "floor", "sin", "cos", "tan"})
PHASE_PERIOD = {"sin": 2.0 * math.pi, "cos": 2.0 * math.pi, "fract": 1.0}
LINEAR_OPS = frozenset({"add", "sub", "mul", "neg", "div"})
TANGENT_INPUTS = ("dpdu", "dpdv")
POINTS_1D = 16                  # one phase: grid points
WIDE_1D = 0.1                   # one phase: the wide form from s = WIDE_1D P
HARMONICS_1D = 7                # one phase: the wide density's harmonics
LATTICE = (34, 21)              # two phases: Fibonacci lattice (points, generator)


@dataclass(frozen=True)
class Perturbed:
    """One region: ``root`` = f(phases), ``members`` in topological order, ``phases`` the
    phase nodes z, ``period`` their common period (None: no common period)."""

    root: int
    members: tuple[int, ...]
    phases: tuple[int, ...]
    period: float | None
    steps: tuple = ()           # (node, op, args, params) of the members, in order


def _smooth_nodes(program: Program) -> set[int]:
    rough = set()
    for i in program.live:
        n = program.nodes[i]
        if not n.is_leaf and (n.op in ROUGH_OPS or any(a in rough for a in n.args)):
            rough.add(i)
    return {i for i in program.live if program.nodes[i].deps and i not in rough}


def classify(program: Program) -> tuple[set, set, set]:
    """(smooth nodes, phase leaves, members) of ``program`` (module docstring)."""
    nodes, live = program.nodes, program.live
    smooth = _smooth_nodes(program)
    leaves = {i for i in live if nodes[i].op in PHASE_PERIOD and nodes[i].args[0] in smooth}
    feeds = set()                     # ancestors of a periodic op that is not a phase leaf
    for i in reversed(live):
        n = nodes[i]
        if i in feeds or (n.op in PERIODIC_OPS and i not in leaves):
            feeds.update(n.args)
    members: set[int] = set(leaves)
    for i in live:
        n = nodes[i]
        if n.is_leaf or not n.deps or i in leaves:
            continue
        varying = [a for a in n.args if nodes[a].deps]
        if not any(a in members for a in varying) or not all(a in members or a in smooth for a in varying):
            continue
        if i in feeds and any(a in smooth for a in varying):
            continue
        members.add(i)
    return smooth, leaves, members


def member_ancestors(program: Program, root: int, members: set, leaves: set) -> set:
    """``root`` and its member ancestors, down to the phase leaves."""
    return program.ancestors(root, members.__contains__, leaves)


def region_data(program: Program, root: int, anc: set, leaves: set) -> Perturbed | None:
    """The Perturbed of ``root`` over its member ancestors ``anc`` (None: not one or two phases)."""
    nodes = program.nodes
    mine = anc & leaves
    phases = tuple(sorted({nodes[j].args[0] for j in mine}))
    if not 1 <= len(phases) <= 2:
        return None
    period = _period([PHASE_PERIOD[nodes[j].op] for j in mine])
    return Perturbed(root, tuple(sorted(anc)), phases, period,
                     tuple((j, nodes[j].op, nodes[j].args, nodes[j].params) for j in sorted(anc)))


def reads_tangent(program: Program, nodes_: set) -> bool:
    """Whether one of ``nodes_`` reads the tangent frame (``dpdu`` / ``dpdv``)."""
    return any(d.split(".")[0] in TANGENT_INPUTS for j in nodes_ for d in program.nodes[j].deps)


def find_perturbed(program: Program) -> list[Perturbed]:
    """The perturbed-normal regions of ``program`` (module docstring)."""
    nodes, live = program.nodes, program.live
    _, leaves, members = classify(program)
    consumers = program.consumers()
    roots = [i for i in live if i in members and i not in leaves and (
        i in program.outputs or any(c not in members for c in consumers.get(i, ())))]
    found = {}
    for r in roots:
        anc = member_ancestors(program, r, members, leaves)
        nonlinear = [j for j in anc - leaves if nodes[j].op not in LINEAR_OPS]
        q = region_data(program, r, anc, leaves)
        if q is None or (len(anc & leaves) == 1 and not nonlinear):
            continue
        found[r] = q
    tangent = set()
    for q in found.values():
        if reads_tangent(program, set(q.members)):
            tangent |= set(q.members) - leaves
    return [q for q in found.values() if set(q.members) & tangent]


def _period(periods: list[float]) -> float | None:
    """The common period of the leaves (the largest, if every other divides it)."""
    p = max(periods)
    ok = all(abs(p / q - round(p / q)) < 1e-9 for q in periods)
    return p if ok else None


class PerturbedFamily(RegionFamily):
    """Region-only family of ``rule="gaussian"``: every member must have chosen it."""

    name = "perturbed"
    order = 90.0            # before the two-phase and periodic regions inside the same nodes

    def regions(self, program: Program, choices: dict) -> list:
        from .shifted import find_shifted
        out = []
        for q in [*find_perturbed(program), *find_shifted(program)]:
            if any(getattr(choices.get(m), "rule", None) != "gaussian"
                   for m in q.members if program.nodes[m].deps):
                continue
            out.append(region_of(program, self.name, q.root, q.members, q))
        return out

    def region(self, ctx, region, operands, choice):
        from .shifted import Shifted, shifted_moments
        q = region.data
        args = dict(zip(region.boundary, operands))
        cache = ctx.shared("perturbed")
        if isinstance(q, Shifted):          # the shifted texture coordinates (.shifted)
            return shifted_moments(ctx, q, args, cache)
        key = q.phases
        if key not in cache:
            cache[key] = ({}, points_of(ctx, q, args))
        values, (points, weights, _) = cache[key]
        mean, second = 0.0, 0.0
        for k, (z, w) in enumerate(zip(points, weights)):
            f = value_at(ctx, q, args, values, k, z)
            mean, second = mean + w * f, second + w * f * f
        return mean, dr.maximum(second - mean * mean, 0.0)


def value_at(ctx, q: Perturbed, args: dict, values: dict, k: int, z: dict):
    """The root's plain value at quadrature point ``k`` (phases ``z``, slow operands at means)."""
    for j, op, operands, params in q.steps:
        if (j, k) in values:
            continue
        ops = []
        for a in operands:
            if (op, a) in z:                # sin / cos of the phase, precomputed
                ops = None
                break
            if a in z and op in PHASE_PERIOD:
                ops.append(z[a])
            elif (a, k) in values:
                ops.append(values[(a, k)])
            elif a in args:
                ops.append(args[a].mean)
            else:
                ops.append(ctx.plain(a))
        values[(j, k)] = z[(op, operands[0])] if ops is None else P.get(op).plain(*ops, *params)
    return values[(q.root, k)]


def phase_moments(ctx, q: Perturbed, args: dict):
    """Means, and the covariance of the phases from their affine gradients (operand variances
    where a gradient is missing, uncorrelated)."""
    means = [args[p].mean for p in q.phases]
    grads = [ctx.grad(p) for p in q.phases]
    if all(g is not None for g in grads):
        cov = [[sum(a * b for a, b in zip(gi, gj)) for gj in grads] for gi in grads]
    else:
        cov = [[args[p].var if i == j else 0.0 for j, p in enumerate(q.phases)]
               for i, p in enumerate(q.phases)]
    return means, cov


def points_of(ctx, q: Perturbed, args: dict):
    """(points, weights, slopes) of the phases' Gaussian: E f = sum_k w_k f(z_k) and
    E[grad_z f] = sum_k D_k f(z_k) (Stein's identity, -grad p at z_k), D_k one per phase."""
    means, cov = phase_moments(ctx, q, args)
    if len(q.phases) == 1:
        return _grid_1d(q.phases[0], means[0], cov[0][0], q.period)
    return _lattice_2d(ctx, q.phases, means, cov, q.period)


def _rotations(c0, s0, cd, sd, n: int) -> list:
    """(cos, sin) of a0 + k d, k < n, from those of a0 and d (angle addition: 4 transcendental
    ops per lane for all n points; float32 error ~ n ulp)."""
    out = []
    for _ in range(n):
        out.append((c0, s0))
        c0, s0 = c0 * cd - s0 * sd, s0 * cd + c0 * sd
    return out


def _grid_1d(phase: int, m, var, period: float | None):
    """N points around m and their wrapped-Gaussian weights (module docstring), built with one
    exp and one sincos per lane. Locally (s < P/10) the points are d_k = s t_k, t_k fixed over
    +-4, so the weights e^{-t_k^2/2} / sum and the slopes t_k / s of them are host constants
    (the images at +-P are below e^-18 there). Widely the points are the period's fixed grid
    and the density's Fourier series 1 + 2 sum_{j<=7} e_j cos(j w d_k) (e_j = e_1^{j^2}, its
    truncation below 4e-6 at s = P/10) has host-constant cosines and sum 16 (the grid sums every
    harmonic below 16 to 0). cos, sin of the phase at the points: one sincos of m + d_0, then
    the angle-addition recurrence by the step h (cos h, sin h by their Taylor series, h <= P/16)."""
    n = POINTS_1D
    s = dr.sqrt(dr.maximum(var, 0.0))
    t = [8.0 * ((k + 0.5) / n - 0.5) for k in range(n)]
    gauss = [math.exp(-0.5 * x * x) for x in t]
    w_local = [g / sum(gauss) for g in gauss]
    inv_s = dr.select(s > 0.0, 1.0 / dr.maximum(s, 1e-30), 0.0)

    def local():            # -p'(d) / sum p = (d / var) w = t_k w_k / s
        return tuple(w_local) + tuple(x * wk * inv_s for x, wk in zip(t, w_local))

    if period is None:
        small, step, first = True, 8.0 / n * s, t[0] * s
    else:
        small = s < WIDE_1D * period
        step = dr.select(small, 8.0 / n * s, period / n)
        first = dr.select(small, t[0] * s, period * (0.5 / n - 0.5))
        om = 2.0 * math.pi / period
        d_wide = [period * ((k + 0.5) / n - 0.5) for k in range(n)]
        js = range(1, HARMONICS_1D + 1)
        cos_jd = [[math.cos(j * om * d) for d in d_wide] for j in js]
        sin_jd = [[math.sin(j * om * d) for d in d_wide] for j in js]

    def wide():             # p = 1 + 2 sum e_j cos(j w d), -p' = 2 sum e_j j w sin(j w d)
        e1 = dr.exp(-2.0 * math.pi ** 2 * var / period ** 2)
        e1_sq, damp, e, odd = e1 * e1, [], e1, e1 * e1 * e1      # e_{j+1} = e_j e_1^{2j+1}
        for _ in js:
            damp.append(e)
            e, odd = e * odd, odd * e1_sq
        dens = [(1.0 + 2.0 * sum(dj * c[k] for dj, c in zip(damp, cos_jd))) / n for k in range(n)]
        slope = [2.0 * om / n * sum(j * dj * sn[k] for j, dj, sn in zip(js, damp, sin_jd))
                 for k in range(n)]
        return tuple(dens) + tuple(slope)

    res = choose(small, local, wide, like=(m, var))
    w, slope = res[:n], res[n:]
    d = [first + k * step for k in range(n)]
    sz, cz = dr.sincos(m + first)
    trig = _rotations(cz, sz, *_cos_sin_small(step), n)
    points = [{phase: m + x, ("cos", phase): c, ("sin", phase): sn} for x, (c, sn) in zip(d, trig)]
    return points, list(w), [(sk,) for sk in slope]


def _cos_sin_small(x):
    """(cos x, sin x) for |x| <= pi / 8 by their Taylor series to x^10 / x^11 (error < 1e-11)."""
    x2 = x * x
    c = 1.0 + x2 * (-1 / 2 + x2 * (1 / 24 + x2 * (-1 / 720 + x2 * (1 / 40320 - x2 / 3628800))))
    sn = x * (1.0 + x2 * (-1 / 6 + x2 * (1 / 120 + x2 * (-1 / 5040 + x2 * (1 / 362880 - x2 / 39916800)))))
    return c, sn


def _lattice_2d(ctx, phases, means, cov, period: float | None):
    """Fibonacci-lattice points for N(means, cov) and their weights (module docstring). The
    lattice's shifted angles cos, sin 2 pi (s + c_k) are cos, sin 2 pi s (one sincos per
    shift) against host constants of the fixed lattice c_k, and so are the wide weights'
    harmonics cos, sin 2 pi f.(s + c_k); the wide weights sum to n (the lattice sums each
    harmonic f to 0)."""
    n, g = LATTICE
    a, b, c = cov[0][0], cov[0][1], cov[1][1]
    seed = lowbias32(ctx.seed() ^ 0x2545F491) if hasattr(ctx, "seed") else None
    s1 = 0.0 if seed is None else ctx.Float(seed >> 8) * INV_2_24
    s2 = 0.0 if seed is None else ctx.Float(lowbias32(seed) >> 8) * INV_2_24
    two_pi = 2.0 * math.pi
    cells = [((k + 0.5) / n, (k * g % n) / n) for k in range(n)]      # the unshifted lattice
    sin_2, cos_2 = dr.sincos(two_pi * s2)

    def local():            # slopes C^-1 (z - m) / n = L^-T (x, y) / n
        l11 = dr.sqrt(dr.maximum(a, 0.0))
        l21 = dr.select(l11 > 0.0, b / dr.maximum(l11, 1e-30), 0.0)
        l22 = dr.sqrt(dr.maximum(c - l21 * l21, 0.0))
        i11 = dr.select(l11 > 0.0, 1.0 / dr.maximum(l11, 1e-30), 0.0)
        i22 = dr.select(l22 > 1e-3 * dr.sqrt(a + c), 1.0 / dr.maximum(l22, 1e-30), 0.0)
        out, slope = [], []
        for k, (_, u2) in enumerate(cells):     # radii at the midpoints (k + 1/2) / n, on the host
            r = math.sqrt(-2.0 * math.log(1.0 - (k + 0.5) / n))
            rc, rs = r * math.cos(two_pi * u2), r * math.sin(two_pi * u2)
            x, y = cos_2 * rc - sin_2 * rs, sin_2 * rc + cos_2 * rs
            out += [means[0] + l11 * x, means[1] + l21 * x + l22 * y]
            slope += [(x - l21 * y * i22) * i11 / n, y * i22 / n]
        return tuple(out) + (1.0 / n,) * n + tuple(slope)

    def wide():             # p = 1 + 2 sum e_f cos 2 pi f.u, -grad p = 2 sum e_f (2 pi f / P) sin 2 pi f.u
        freqs = ((1, 0), (0, 1), (1, 1), (1, -1))
        k2 = -2.0 * math.pi ** 2 / period ** 2      # (products of e^a, e^b, e^c would overflow)
        damp = [dr.exp(k2 * (p * p * a + 2 * p * q * b + q * q * c)) for p, q in freqs]
        sin_1, cos_1 = dr.sincos(two_pi * s1)
        cos_s = (cos_1, cos_2, cos_1 * cos_2 - sin_1 * sin_2, cos_1 * cos_2 + sin_1 * sin_2)
        sin_s = (sin_1, sin_2, sin_1 * cos_2 + cos_1 * sin_2, sin_1 * cos_2 - cos_1 * sin_2)
        # cos 2 pi f.(s + c) = A cos 2 pi f.c + B sin 2 pi f.c, and sin alike: per-lane A, B
        wa = [2.0 * e * cf for e, cf in zip(damp, cos_s)]
        wb = [-2.0 * e * sf for e, sf in zip(damp, sin_s)]
        sa = [2.0 * e * sf * (two_pi / period) for e, sf in zip(damp, sin_s)]
        sb = [2.0 * e * cf * (two_pi / period) for e, cf in zip(damp, cos_s)]
        out, w, slope = [], [], []
        for u1, u2 in cells:
            out += [means[0] + period * (s1 + u1), means[1] + period * (s2 + u2)]
            cf = [math.cos(two_pi * (p * u1 + q * u2)) for p, q in freqs]
            sf = [math.sin(two_pi * (p * u1 + q * u2)) for p, q in freqs]
            w.append((1.0 + sum(x * y for x, y in zip(wa, cf)) + sum(x * y for x, y in zip(wb, sf))) / n)
            sines = [x * ck + y * sk for x, y, sk, ck in zip(sa, sb, sf, cf)]   # 2 e (2 pi / P) sin
            slope += [sum(sn * p for sn, (p, _) in zip(sines, freqs) if p) / n,
                      sum(sn * q for sn, (_, q) in zip(sines, freqs) if q) / n]
        return tuple(out) + tuple(w) + tuple(slope)

    if period is None:
        small = True
    else:   # wide: the smallest variance along any direction >= (0.4 P)^2, harmonics <= e^-3.2
        half = 0.5 * (a - c)
        small = 0.5 * (a + c) - dr.sqrt(half * half + b * b) < (0.4 * period) ** 2
    res = choose(small, local, wide, like=(means[0], means[1], a, b, c, s1, s2))
    pts = [{phases[0]: res[2 * k], phases[1]: res[2 * k + 1]} for k in range(n)]
    slopes = [(res[3 * n + 2 * k], res[3 * n + 2 * k + 1]) for k in range(n)]
    return pts, list(res[2 * n:3 * n]), slopes
