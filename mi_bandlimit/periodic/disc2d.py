"""Tiled discs: an indicator of a disc (or axis-aligned ellipse) in each cell of two periodic
phases, smoothed exactly for the Gaussian (the paper's circles and color_circles).

A *disc region* is a sub-DAG whose root is ``alpha + beta step(g)`` (step: ``sign`` or
``heaviside``, through affine ops) with ``g = sqrt(x1^2 + y1^2) - r`` (either order),
x1 = ax fract(X) + bx and y1 = ay fract(Y) + by affine in the fract of two phase nodes X, Y
(the region's operands), and r a constant or a function of floor(X), floor(Y) alone (a per-cell
radius). In phase units the cell (i, j) holds the ellipse of centre (i + cx, j + cy) and radii
r(i, j) / |ax|, r(i, j) / |ay| (cx = -bx / ax); it must lie inside its cell, so
h = v_out + (v_in - v_out) sum_ij 1[Z in disc_ij] and, for (X, Y) ~ N(m, Sigma),

    E h = v_out + (v_in - v_out) sum_ij P_ij,   E h^2 = v_out^2 + (v_in^2 - v_out^2) sum_ij P_ij.

* Local (Sigma's minor axis below :data:`S_MINOR` cells while its major axis is below
  :data:`S_STRIP`, or, for a per-cell radius, its major axis below :data:`S_LOCAL`; Sigma's
  eigenvalues, not its axes, pick the form: the elongated, correlated footprints of grazing
  views are local): the cells of a strip along the axis p of larger variance (the other s):
  rows whose disc band meets m_p +- G sigma_p, in each the columns whose band meets the
  conditional mean of s given p over the row (slope Cov / Var p) +- G conditional sigmas
  (G = :data:`GATE_SIGMAS`; a cell outside holds P <= Phi(-G)); a symbolic loop with a per-lane
  trip count. Per disc, in coordinates where it is the unit disc, Z = m + L W (L the Cholesky
  factor, W standard normal); W = w1 t + w2 n with n along L^T nu, nu the normal of the
  boundary nearest the mean in sigmas (the radial direction, or where Sigma's major axis
  crosses the boundary first: the sides a thin footprint runs through), t orthogonal. Given w1
  the disc is an interval in w2 (a quadratic's roots), so
  P = int phi(w1) [Phi(w2+) - Phi(w2-)] dw1, exact in w2. Where the chord (the w1 with an
  interval) reaches past +-:data:`.disc_chord.HERMITE_CHORD` both ways the integrand is smooth over the
  density's mass: :data:`.disc_chord.HERMITE_NODES`-node Gauss-Hermite. Elsewhere w1 runs over the chord
  clipped to +-:data:`.disc_chord.W_RANGE`, by 7 or 10 nodes of Gauss-Legendre in s
  (:data:`.disc_chord.LEGENDRE_TIERS`, by |L n|^2) with u = mid + half sin(pi s / 2) in the
  algebraic sigmoid u = w1 / sqrt(1 + w1^2 / 4) (the chord's square-root ends become smooth and
  the density's bump is spread over the nodes), divided by the same quadrature of phi alone and
  multiplied by phi's exact mass there (the density's own quadrature error cancels).
  Per packet (off the AD path) cheaper forms of the same integral where a per-lane bound
  allows (:func:`_cell_probability`, :func:`.disc_chord._disc_probability`; docs/cost.md).
* Wide: the 2-D Fourier series of the disc indicator smoothed by the characteristic function
  (:mod:`.disc_series`; where r varies, the coverage averaged over the cells).

The two are joined by :func:`.branch.choose`. Regions that read a uniform keep the per-node rules.
A disc times a sinusoid of its phases (color_circles' colour factors): :mod:`.disc_factor`
(regions of this family too: one family's regions may overlap).
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr
import numpy as np

from .. import primitives as P
from ..families.base import Region, RegionFamily, region_of
from ..ir import Program
from .branch import branches, choose
from .disc_chord import CONDITIONAL_FLOOR, _disc_probability, clear_of_edge, eigen_spread
from .disc_series import S_WIDE, series_probability, series_terms
from .regions import affine_of

S_LOCAL = 0.2               # cells: local form where Sigma's major axis is below this ...
S_MINOR = S_WIDE            # ... or its minor axis is below the series' truncation sigma (0.08)
S_STRIP = 4.0               # cells: the local form only while Sigma's major axis is below this
GATE_SIGMAS = 5.0           # the local form's cells: those within this many sigmas of the mean
NEAR_ROWS, NEAR_COLUMNS = 2, 1   # where derivatives flow: rows / columns either side of the mean
SIGMA_FLOOR = 1e-6          # cells: keeps the Cholesky factor invertible at sigma 0
CELL_SAMPLE = 128           # cells per axis sampled for a per-cell radius (range and average)


STEP_OPS = ("sign", "heaviside")


@dataclass
class DiscFit:
    """Host data of a disc region (phase units; see the module docstring)."""

    phases: tuple           # (X node, Y node)
    centre: tuple           # (cx, cy)
    scale: tuple            # (|ax|, |ay|): radii = r / scale
    radius: object          # float, or the node of a per-cell radius
    radius_max: float       # the largest radius (of the cells sampled)
    members: tuple          # topological order
    rows: tuple             # the radius' members: (node, op, params, ("n", node) | ("c", value))
    root: int
    v_in: float
    v_out: float
    terms: list             # [(k, l, A_kl)], the cosine series about the centre (l >= 0 half)


def _arg(program: Program, i: int) -> int:
    return program.nodes[i].args[0]


def _phase_of(program: Program, i: int):
    """(a, b, X) with node i = a fract(X) + b, or None."""
    a, b, base = affine_of(program, i)
    if a == 0.0 or program.nodes[base].op != "fract":
        return None
    return a, b, _arg(program, base)


def _square_base(program: Program, i: int):
    n = program.nodes[i]
    if n.op == "pow" and n.params == (2.0,):
        return n.args[0]
    if n.op == "mul" and n.args[0] == n.args[1]:
        return n.args[0]
    return None


def _varying_nodes(program: Program, top: int, stop: set) -> set | None:
    """Op nodes under ``top`` down to the ``stop`` nodes (excluded); None if a member reads a
    varying leaf (an input or a uniform) other than through ``stop``."""
    seen, stack = set(), [top]
    while stack:
        i = stack.pop()
        if i in seen or i in stop:
            continue
        n = program.nodes[i]
        if n.op == "const":
            continue
        if n.is_leaf:
            return None
        seen.add(i)
        stack.extend(n.args)
    return seen


def _radius(program: Program, r: int, phases: tuple) -> set | None:
    """Members of a per-cell radius: a function of floor(X), floor(Y) and constants only."""
    floors = {i for i in program.live if program.nodes[i].op == "floor"
              and _arg(program, i) in phases}
    members = _varying_nodes(program, r, set(phases))
    if members is None or any(program.nodes[m].op != "floor" and
                              any(a in phases for a in program.nodes[m].args) for m in members):
        return None
    return members if members & floors or not members else None


def _match(program: Program, step: int):
    """(phases, centre, scale, radius node or value, members) of ``step(sqrt(..) - r)``."""
    a = _arg(program, step)
    n = program.nodes[a]
    if n.op != "sub":
        return None
    for s, r in (n.args, n.args[::-1]):
        if program.nodes[s].op != "sqrt" or program.nodes[_arg(program, s)].op != "add":
            continue
        bases = [_square_base(program, t) for t in program.nodes[_arg(program, s)].args]
        if None in bases:
            continue
        ph = [_phase_of(program, b) for b in bases]
        if None in ph or ph[0][2] == ph[1][2]:
            continue
        phases = (ph[0][2], ph[1][2])
        members = _varying_nodes(program, step, set(phases))
        if members is None:
            continue
        radius: object
        if program.nodes[r].op == "const":
            radius = float(program.nodes[r].value)
        else:
            if _radius(program, r, phases) is None:
                continue
            radius = r
        centre = tuple(-b / a_ for a_, b, _ in ph)
        scale = tuple(abs(a_) for a_, _, _ in ph)
        return phases, centre, scale, radius, members
    return None


def _rows(program: Program, members) -> tuple:
    return tuple((m, program.nodes[m].op, program.nodes[m].params,
                  tuple(("c", program.nodes[a].value) if program.nodes[a].op == "const"
                        else ("n", a) for a in program.nodes[m].args)) for m in members)


def _evaluate(rows: tuple, phases: tuple, x, y, Float) -> dict:
    """Values of the members (their plain ops, ``rows`` of :func:`_rows`) at X = x, Y = y."""
    vals = {phases[0]: Float(x), phases[1]: Float(y)}
    for m, op, params, args in rows:
        vals[m] = P.get(op).plain(*[vals[a] if kind == "n" else a for kind, a in args], *params)
    return vals


def build(program: Program, step: int, root: int, members: set) -> DiscFit | None:
    """The host fit of the disc region rooted at ``root`` (None where it is not one)."""
    m = _match(program, step)
    if m is None:
        return None
    phases, centre, scale, radius, under = m
    members = tuple(sorted(set(members) | under))
    rows = _rows(program, members if isinstance(radius, float)
                 else sorted(_radius(program, radius, phases)))
    from drjit.llvm import Float64
    if isinstance(radius, float):
        radii = np.array([radius])
    else:
        ij = np.arange(CELL_SAMPLE) - CELL_SAMPLE // 2 + 0.5
        gx, gy = np.meshgrid(ij, ij)
        vals = _evaluate(rows, phases, gx.ravel(), gy.ravel(), Float64)
        radii = np.asarray(vals[radius], dtype=np.float64)
    if not np.all(np.isfinite(radii)) or np.min(radii) <= 0.0:
        return None
    for c, s in zip(centre, scale):
        if c - np.max(radii) / s <= 0.0 or c + np.max(radii) / s >= 1.0:
            return None         # a disc crossing its cell's edge: not handled
    probe = _evaluate(_rows(program, members), phases, [0.5 * 1e-3, centre[0]], [0.5 * 1e-3, centre[1]],
                      Float64)
    v_out, v_in = (float(v) for v in np.asarray(probe[root], dtype=np.float64))
    return DiscFit(phases, centre, scale, radius, float(np.max(radii)), members, rows, root, v_in, v_out,
                   series_terms(scale, radii))


def find_discs(program: Program) -> list[tuple[int, int, set]]:
    """(step node, root, members) of every disc region: the root is the largest node that is an
    affine function of the step (``0.5 - 0.5 sign(..)``); members: every op node between the
    root and the two phases."""
    consumers = program.consumers()
    out = []
    outputs = set(program.outputs)
    for s in program.live:
        m = _match(program, s) if program.nodes[s].op in STEP_OPS else None
        if m is None:
            continue
        affine = {i for i in program.live if affine_of(program, i)[2] == s
                  and affine_of(program, i)[0] != 0.0}
        for root in sorted(affine):
            members = _varying_nodes(program, root, set(m[0]))
            if members is not None and (root in outputs or
                                        not all(c in affine for c in consumers[root])):
                out.append((s, root, members))
    return out


def cell_radii(fit: DiscFit, i, j, Float):
    """(rx, ry): the radii of the disc of cell (i, j), phase units."""
    if isinstance(fit.radius, float):
        r = fit.radius
    else:
        r = _evaluate(fit.rows, fit.phases, i + 0.5, j + 0.5, Float)[fit.radius]
    return r / fit.scale[0], r / fit.scale[1]


def _cell_probability(fit: DiscFit, i, j, dx, dy, vx, vy, cxy, Float):
    """P(Z in the disc of cell (i, j)), (dx, dy) the mean less the disc's centre. Per packet
    (off the AD path) a disc whose edge is clear of the footprint
    (:func:`.disc_chord.clear_of_edge`) gives 1 or 0 without its chord quadrature."""
    rx, ry = cell_radii(fit, i, j, Float)
    unit = (dx / rx, dy / ry, vx / (rx * rx), vy / (ry * ry), cxy / (rx * ry))
    if not branches(*unit):
        return _disc_probability(*unit)
    inside, outside = clear_of_edge(*unit)
    return choose(~(inside | outside), lambda: _disc_probability(*unit),      # (a NaN lane: the first)
                  lambda: dr.select(inside, 1.0, 0.0), like=unit)


def _strip(fit: DiscFit, mx, my, vx, vy, cxy, near: bool = False):
    """The cells whose disc can hold mass, as rows along the axis of larger variance (the
    *primary* axis p, the other s): rows j whose disc band j + c_p +- b_p meets m_p +- G s_p
    (G = :data:`GATE_SIGMAS`), and in row j the columns i whose band c_s + i +- b_s meets the
    conditional mean m_s + beta (y - m_p) over the row's band, +- G tau (beta = Cov / v_p,
    tau^2 = v_s - Cov^2 / v_p: the law of s given p). Returns (first row, last row, columns(j),
    cell(i, j) -> (cell x, cell y)); b: the box half-width at the largest radius. ``near``: at
    most :data:`NEAR_ROWS` rows either side of the mean's and, per row, :data:`NEAR_COLUMNS`
    either side of the conditional mean's (the unrolled form)."""
    swap = vx > vy                                      # x is the primary axis
    mp, ms = dr.select(swap, mx, my), dr.select(swap, my, mx)
    vp, vs = dr.select(swap, vx, vy), dr.select(swap, vy, vx)
    (cx, cy), (sx, sy) = fit.centre, fit.scale
    cp, cs = dr.select(swap, cx, cy), dr.select(swap, cy, cx)
    bp = dr.select(swap, fit.radius_max / sx, fit.radius_max / sy)
    bs = dr.select(swap, fit.radius_max / sy, fit.radius_max / sx)
    beta = cxy / vp
    reach_p = GATE_SIGMAS * dr.sqrt(vp)
    reach_s = GATE_SIGMAS * dr.sqrt(dr.maximum(vs - cxy * beta, 0.0))

    def columns(j):
        ya = dr.maximum(j + cp - bp, mp - reach_p) - mp
        yb = dr.minimum(j + cp + bp, mp + reach_p) - mp
        xa, xb = ms + beta * ya, ms + beta * yb
        first = dr.ceil(dr.minimum(xa, xb) - reach_s - cs - bs)
        last = dr.floor(dr.maximum(xa, xb) + reach_s - cs + bs)
        if near:
            centre = dr.round(ms + beta * (j + cp - mp) - cs)
            first = dr.maximum(first, centre - NEAR_COLUMNS)
            last = dr.minimum(last, centre + NEAR_COLUMNS)
        return first, last

    def cell(i, j):
        return dr.select(swap, j, i), dr.select(swap, i, j)

    first, last = dr.ceil(mp - reach_p - cp - bp), dr.floor(mp + reach_p - cp + bp)
    if near:
        centre = dr.round(mp - cp)
        first, last = dr.maximum(first, centre - NEAR_ROWS), dr.minimum(last, centre + NEAR_ROWS)
    return first, last, columns, cell


def _local(fit: DiscFit, mx, my, vx, vy, cxy, Float, cell=None, width: int = 1):
    """Sum of the disc probabilities of the cells of :func:`_strip` (those within
    :data:`GATE_SIGMAS` sigmas of the mean: the rest add P <= Phi(-GATE_SIGMAS) each), one cell
    per step of a symbolic loop whose trip count is per lane (a packet runs its longest lane);
    a step whose lanes all lie past their row's last column is skipped (choose). Where
    derivatives flow, the cells of the ``near`` strip unrolled (a footprint reaching further
    than about two cells loses the rest). ``cell``: another per-cell sum of the signature of
    :func:`_cell_probability` returning ``width`` values (a tuple), summed alike."""
    inputs = (mx, my, vx, vy, cxy)
    cell = cell or _cell_probability
    zero = 0.0 if width == 1 else (0.0,) * width
    unrolled = not branches(*inputs)
    j_first, j_last, columns, cell_of = _strip(fit, mx, my, vx, vy, cxy, near=unrolled)

    def step(j, i, i_last, *total):
        inside = i <= i_last
        cx, cy = cell_of(i, j)
        args = (cx, cy, mx - cx - fit.centre[0], my - cy - fit.centre[1], vx, vy, cxy)
        value = choose(inside, lambda: cell(fit, *args, Float), lambda: zero, like=args)
        total = tuple(t + v for t, v in zip(total, value if width > 1 else (value,)))
        next_row = ~inside | (i + 1.0 > i_last)
        first, last = columns(j + 1.0)
        return (dr.select(next_row, j + 1.0, j), dr.select(next_row, first, i + 1.0),
                dr.select(next_row, last, i_last), *total)

    start = (j_first, *columns(j_first), *[dr.zeros(type(j_first), dr.width(j_first))] * width)
    if unrolled:                                       # AD, NumPy
        total = start[3:]
        for row in range(2 * NEAR_ROWS + 1):
            j = j_first + row
            first, last = columns(j)
            for col in range(2 * NEAR_COLUMNS + 1):
                total = step(j, first + col, dr.select(j <= j_last, last, first - 1.0), *total)[3:]
    else:   # one symbolic loop over the strip's cells: the kernel holds one cell's code
        total = dr.while_loop(start, lambda j, *_: j <= j_last, step, label="disc cells")[3:]
    return total if width > 1 else total[0]


def _is_local(fit: DiscFit, vx, vy, cxy):
    """Where the local form is used (Sigma's eigenvalues; :func:`probability`)."""
    half_trace, spread = eigen_spread(vx, vy, cxy)
    # Sigma's eigenvalues: local where the minor axis is too short for the truncated series
    # while the strip of cells is short (major axis below S_STRIP: past it the series, off by
    # up to ~1e-2 for a minor axis ~0.02 cell) or, for a per-cell radius (whose series averages
    # the cells), where the major axis is short
    major = half_trace + spread
    small = (half_trace - spread < S_MINOR * S_MINOR) & (major < S_STRIP * S_STRIP)
    if not isinstance(fit.radius, float):
        small = small | (major < S_LOCAL * S_LOCAL)
    return small


def floored(vx, vy, cxy):
    """Sigma with the variances floored at SIGMA_FLOOR^2 and |cxy| below sqrt(vx vy)."""
    floor2 = SIGMA_FLOOR ** 2
    vx, vy = dr.maximum(vx, floor2), dr.maximum(vy, floor2)
    lim = dr.sqrt(vx * vy) * (1.0 - CONDITIONAL_FLOOR)
    return vx, vy, dr.clip(cxy, -lim, lim)


def probability(fit: DiscFit, mx, my, vx, vy, cxy, Float):
    """sum_ij P(Z in disc_ij) for (X, Y) ~ N((mx, my), Sigma), phase units."""
    vx, vy, cxy = floored(vx, vy, cxy)
    return choose(_is_local(fit, vx, vy, cxy), lambda: _local(fit, mx, my, vx, vy, cxy, Float),
                  lambda: series_probability(fit.centre, fit.terms, mx, my, vx, vy, cxy),
                  like=(mx, my, vx, vy, cxy))


def _covariance(ctx, phases: tuple, vx, vy):
    """Cov(X, Y): the correlation of the affine gradients times the operands' own deviations."""
    gx, gy = ctx.grad(phases[0]), ctx.grad(phases[1])
    if gx is None or gy is None:
        return 0.0
    dot, nx, ny = 0.0, 0.0, 0.0
    for a, b in zip(gx, gy):
        dot, nx, ny = dot + a * b, nx + a * a, ny + b * b
    return dot * dr.rsqrt(dr.maximum(nx * ny, 1e-30)) * dr.sqrt(dr.maximum(vx * vy, 0.0))


class DiscFamily(RegionFamily):
    """Region-only family for the Gaussian rule: tiled discs of two phases."""

    name = "disc2d"
    order = 198.0           # before the one-phase (and perturbed-phase) regions, which would take its squares

    def regions(self, program: Program, choices: dict) -> list[Region]:
        from .disc_factor import find_factors
        out, discs = [], []
        for step, root, members in find_discs(program):
            fit = _cached_build(program, step, root, members)
            if fit is None or any(getattr(choices.get(m), "rule", None) != "gaussian"
                                  for m in fit.members):
                continue
            out.append(Region(self.name, root, frozenset(fit.members), fit.phases, fit))
            discs.append((fit, fit.members))
        for factor, members in find_factors(program, discs):     # disc times a sinusoid
            if all(getattr(choices.get(m), "rule", None) == "gaussian" for m in members):
                out.append(region_of(program, self.name, factor.root, members, factor))
        return out

    def region(self, ctx, region: Region, operands, choice):
        fit = region.data
        if not isinstance(fit, DiscFit):                          # a disc times a sinusoid
            from .disc_factor import factor_moments
            rv = dict(zip(region.boundary, operands))
            ax, ay = (rv[p] for p in fit.disc.phases)
            var_live = getattr(getattr(ctx, "plan", None), "var_live", None)
            need_var = var_live is None or any(g[0] in var_live for g in fit.group)
            cache = ctx.shared("disc_sinusoids")  # a loop per disc
            return factor_moments(fit, ax, ay, rv.get(fit.factor),
                                  _covariance(ctx, fit.disc.phases, ax.var, ay.var), ctx.Float,
                                  need_var, cache)
        ax, ay = operands
        p = probability(fit, ax.mean, ay.mean, ax.var, ay.var,
                        _covariance(ctx, fit.phases, ax.var, ay.var), ctx.Float)
        m1 = fit.v_out + (fit.v_in - fit.v_out) * p
        m2 = fit.v_out ** 2 + (fit.v_in ** 2 - fit.v_out ** 2) * p
        return m1, dr.maximum(m2 - m1 * m1, 0.0)


_BUILDS: dict = {}


def _cached_build(program: Program, step: int, root: int, members: set):
    """:func:`build` once per distinct sub-DAG (keyed by its nodes, ops and constants)."""
    nodes = sorted(members)
    key = (tuple(nodes), step, root,
           tuple((program.nodes[m].op, program.nodes[m].params,
                  tuple((a, program.nodes[a].value if program.nodes[a].op == "const" else None)
                        for a in program.nodes[m].args)) for m in nodes))
    if key not in _BUILDS:
        _BUILDS[key] = build(program, step, root, members)
    return _BUILDS[key]
