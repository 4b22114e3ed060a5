"""Periodic functions of a quadratic phase (sin_quadratic), Gaussian.

A one-phase function h (period 1: a :mod:`.regions` region, or one ``fract`` / ``fract_step``
node) of a polynomial of degree <= 2 in at most two varying inputs x, plus optionally a
sinusoid as in :mod:`.jacobi`, p = x^T A x + b^T x + c + beta sin(g^T x + d), x ~ N(m, S) (A,
b, c may read uniforms and exact inputs such as the time, evaluated per call and
differentiable; beta, g, d constants). With h = sum_k c_k e^{2 pi i k p} and Jacobi-Anger,

    E h = sum_k c_k e^{2 pi i k c} sum_n J_n(2 pi k beta) e^{i n d} Phi(2 pi k A, 2 pi k b + n g),

    Phi(A, b) = E e^{i (x^T A x + b^T x)}                       (complete the square)
              = det(I - 2i S A)^(-1/2) exp(i (m^T A m + b^T m) - l^T (I - 2i S A)^(-1) S l / 2),

l = b + 2 A m. In two dimensions the principal root of det(I - 2i S A) = prod_j (1 - 2i
lambda_j) (lambda_j the eigenvalues of S^(1/2) A S^(1/2)) is the product of the factors'
roots (its argument stays within (-pi, pi)), and (I - 2i S A)^(-1) S = (S - 2i det(S) adj(A))
/ det(I - 2i S A) (adj(I - X) = I - adj(X), adj(S A) S = det(S) adj(A)). For one k the
exponent is a quadratic in n: a complex recurrence (a start below float32's range counts as
0, a step's exponent is clamped at +-80). The (k, n) terms are chosen on the host as in
:mod:`.jacobi` (dropped where |c_k J_n| e^{-2 pi^2 k^2 s^2} < :data:`TERM_TOL`, s the switch).

The series runs where Var p (Var q = l^T S l + 2 tr((S A)^2), plus the sinusoid's share) is
at least :data:`SWITCH`^2; below it, the local form: h of a Gaussian of p's exact mean and
variance (Stein's lemma for Cov(q, sin)), :func:`.series.moments` (exact while the footprint
sees p as affine). The cut is exact for a Gaussian p; where the spread comes from the
sinusoid (arcsine-like, J_0 decays like k^-1/2) or the curvature at the phase's stationary
point, the tail decays like a power of k (measured: docs/periodic.md). Where the curvature
is weak over the footprint (2 pi K |lambda(S A)| small), the series is the same sum to first
order in S A, by recurrences in k (:mod:`.quadratic_weak`). E h^2: the same series with h^2's
coefficients."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..families.base import Region as FamilyRegion, RegionFamily
from ..ir import Program
from ..kernels import KERNELS
from ..signature import EXACT_FEATURES
from . import quadratic_weak, series
from .quadratic_sum import HARMONIC_TOL, any_of, bessel_sum, cmul, parts_needed  # noqa: F401
from .branch import choose
from .family import _fit
from .jacobi import _cached, bessel_j, covariance
from .polynomial import expand, is_trig
from .regions import Region, find_regions

SWITCH = 0.06        # spread of the phase (periods) above which the series runs
TERM_TOL = 1e-3      # (k, n) terms below this bound (at the switch) are dropped
MAX_BASES = 2         # varying inputs of the phase
TWO_PI = 2.0 * math.pi
STEP_CAP = 80.0       # largest exponent of one recurrence step (float32 range)
FLAT = 0.6            # gradient spread (periods) above which h is averaged over its period

Coef = tuple          # ((atom nodes...), constant) pairs: sum const * prod atoms


@dataclass(frozen=True)
class QuadraticPhase:
    """p = sum over ``terms`` coef * monomial + beta sin(g . x + d), x = ``bases`` (inputs).

    ``terms``: (monomial, coef), monomial a tuple of base positions (0, 1 or 2 of them),
    coef a :data:`Coef`; ``trig``: (beta, (g_0, g_1), d) or None; ``nodes``: the varying
    nodes of the expansion (the region's members below the periodic function); ``atoms``:
    the varying nodes the coefficients read (inputs of
    :data:`mi_bandlimit.signature.EXACT_FEATURES` only, such as the time: no footprint)."""

    bases: tuple[int, ...]
    terms: tuple
    trig: tuple | None
    nodes: frozenset
    atoms: tuple[int, ...] = ()


def quadratic_phase(program: Program, arg: int, scale: float) -> QuadraticPhase | None:
    """p = scale * (node ``arg``) as a :class:`QuadraticPhase` with a genuine x^2 / xy term
    (None otherwise: affine phases are the other families'). The bases are the first one or
    two of the inputs that ``arg`` reads (largest sets first) that give such an expansion."""
    inputs = {program.nodes[j].name: j for j in program.live
              if program.nodes[j].is_leaf and program.nodes[j].deps}
    read = [inputs[d] for d in sorted(program.nodes[arg].deps) if d in inputs]
    for size in range(min(MAX_BASES, len(read)), 0, -1):
        for chosen in itertools.combinations(read, size):
            ph = _phase_of(program, arg, scale, chosen)
            if ph is not None:
                return ph
    return None


def _phase_of(program: Program, arg: int, scale: float, chosen: tuple) -> QuadraticPhase | None:
    names = frozenset(d for j in chosen for d in program.nodes[j].deps)
    memo: dict = {}
    nodes: set = set()
    poly = expand(program, arg, names, memo, nodes)
    if poly is None:
        return None
    poly = {k: {u: scale * c for u, c in v.items() if c != 0.0} for k, v in poly.items()}
    poly = {k: v for k, v in poly.items() if v}
    trig = [k for k in poly if is_trig(k)]
    if len(trig) > 1 or not any(len(k) == 2 and not is_trig(k) for k in poly):
        return None
    if trig and set(poly[trig[0]]) != {()}:
        return None          # the sinusoid's amplitude reads an atom (host Bessel terms)
    bases = tuple(chosen)
    pos = {b: j for j, b in enumerate(bases)}
    trig_data = None
    if trig:
        sn = program.nodes[trig[0][1]]
        affine = memo[sn.args[0]]
        d = affine.get((), {}).get((), 0.0) + (0.5 * math.pi if sn.op == "cos" else 0.0)
        g = tuple(affine.get((b,), {}).get((), 0.0) for b in bases)
        trig_data = (poly[trig[0]][()], g, d)
    terms = tuple((tuple(pos[b] for b in k), tuple(sorted(v.items())))
                  for k, v in sorted(poly.items(), key=str) if not is_trig(k))
    atoms = sorted({u for _, cf in terms for us, _ in cf for u in us if program.nodes[u].deps})
    if any(d.split(".")[0] not in EXACT_FEATURES for u in atoms for d in program.nodes[u].deps):
        return None          # a coefficient that reads a footprint input: not a constant
    return QuadraticPhase(bases, terms, trig_data, frozenset(nodes), tuple(atoms))


@dataclass
class QuadraticFit:
    """Host data: the phase, h's periodic fit (local form) and per harmonic k the series
    terms (k, nmax, J_n for n = -nmax..nmax, c_k, c2_k)."""

    phase: QuadraticPhase
    fit: series.PeriodicFit
    harmonics: list


def _harmonics(pf: series.PeriodicFit, beta: float, switch: float) -> list:
    K = max(len(pf.coef), len(pf.coef_sq)) - 1
    c = np.zeros(K + 1, complex)
    c2 = np.zeros(K + 1, complex)
    c[:len(pf.coef)], c2[:len(pf.coef_sq)] = pf.coef, pf.coef_sq
    out = []
    for k in range(1, K + 1):
        z = TWO_PI * k * beta
        top = int(abs(z)) + 40 if beta else 0
        ns = np.arange(-top, top + 1)
        J = bessel_j(ns, z)
        damp = math.exp(-2.0 * math.pi ** 2 * k * k * switch ** 2)
        keep = np.abs(J) * max(abs(c[k]), abs(c2[k])) * damp >= TERM_TOL
        if not keep.any():
            continue
        nmax = int(np.max(np.abs(ns[keep])))
        Js = tuple(float(j) for j in J[top - nmax: top + nmax + 1])
        out.append((k, nmax, Js, complex(c[k]), complex(c2[k])))
    return out


def build(program: Program, region: Region) -> QuadraticFit | None:
    """The host fit of a quadratic-phase region (None: not one)."""
    ph = quadratic_phase(program, region.arg, region.scale)
    if ph is None:
        return None
    pf = _fit(program, region)
    if pf is None:
        return None
    return QuadraticFit(ph, pf, _harmonics(pf, ph.trig[0] if ph.trig else 0.0, SWITCH))


# ---- evaluation ---------------------------------------------------------------------------------
@dataclass
class Footprint:
    """The phase at one lane set: quadratic part q = y^T A y + l^T y + p0 around the mean
    (y = x - m), its moments against S, and the sinusoid's (theta = g . m + d, reduced)."""

    p0: object
    l: tuple
    A: tuple               # (A00, A01, A11)
    S: tuple               # (S00, S01, S11)
    theta: object = 0.0
    g: tuple = (0.0, 0.0)
    beta: float = 0.0


def _quad(M: tuple, x: tuple, y: tuple):
    """x^T M y for a symmetric 2 x 2 M = (M00, M01, M11)."""
    return M[0] * x[0] * y[0] + M[1] * (x[0] * y[1] + x[1] * y[0]) + M[2] * x[1] * y[1]


def footprint(ph: QuadraticPhase, m: list, S: tuple, coef) -> Footprint:
    """Expand the phase around the mean ``m`` (``coef(c)`` evaluates a :data:`Coef`)."""
    m = list(m) + [0.0] * (2 - len(m))
    A = [0.0, 0.0, 0.0]
    b = [0.0, 0.0]
    c = 0.0
    for mono, cf in ph.terms:
        v = coef(cf)
        if len(mono) == 0:
            c = c + v
        elif len(mono) == 1:
            b[mono[0]] = b[mono[0]] + v
        elif mono[0] == mono[1]:
            A[2 * mono[0]] = A[2 * mono[0]] + v
        else:
            A[1] = A[1] + 0.5 * v
    A = tuple(A)
    Am = (A[0] * m[0] + A[1] * m[1], A[1] * m[0] + A[2] * m[1])
    p0 = Am[0] * m[0] + Am[1] * m[1] + b[0] * m[0] + b[1] * m[1] + c
    l = (b[0] + 2.0 * Am[0], b[1] + 2.0 * Am[1])
    fp = Footprint(p0, l, A, S)
    if ph.trig is not None:
        beta, g, d = ph.trig
        g = tuple(g) + (0.0,) * (2 - len(g))
        theta = g[0] * m[0] + g[1] * m[1] + d
        fp.theta, fp.g, fp.beta = theta - TWO_PI * dr.round(theta * (1.0 / TWO_PI)), g, beta
    return fp


def _sa(fp: Footprint) -> tuple:
    """P = S A (2 x 2, row-major)."""
    (s00, s01, s11), (a00, a01, a11) = fp.S, fp.A
    return (s00 * a00 + s01 * a01, s00 * a01 + s01 * a11,
            s01 * a00 + s11 * a01, s01 * a01 + s11 * a11)


def curvature_variance(fp: Footprint):
    """Var(y^T A y) = 2 tr((S A)^2), periods^2."""
    P = _sa(fp)
    return 2.0 * (P[0] * P[0] + 2.0 * P[1] * P[2] + P[3] * P[3])


def quadratic_variance(fp: Footprint):
    """Var q = l^T S l + 2 tr((S A)^2), periods^2."""
    return _quad(fp.S, fp.l, fp.l) + curvature_variance(fp)


def sinusoid(fp: Footprint) -> tuple:
    """(E e^{i g.y} = e^{-g^T S g / 2}, cos theta, sin theta): the sinusoid's footprint factors,
    shared by the phase's moments and the first-order series (one exp, one sincos per lane)."""
    Sg = (fp.S[0] * fp.g[0] + fp.S[1] * fp.g[1], fp.S[1] * fp.g[0] + fp.S[2] * fp.g[1])
    st, ct = dr.sincos(fp.theta)
    return dr.exp(-0.5 * (Sg[0] * fp.g[0] + Sg[1] * fp.g[1])), ct, st


def phase_moments(fp: Footprint, sin_parts: tuple | None = None) -> tuple:
    """(E p, Var p): the quadratic part's exact moments plus the sinusoid's (Stein's lemma for
    Cov(q, sin theta)); ``sin_parts``: :func:`sinusoid` of ``fp`` where already computed."""
    P = _sa(fp)
    mean = fp.p0 + (P[0] + P[3])
    var = quadratic_variance(fp)
    if fp.beta:
        Sg = (fp.S[0] * fp.g[0] + fp.S[1] * fp.g[1], fp.S[1] * fp.g[0] + fp.S[2] * fp.g[1])
        e1, ct, st = sinusoid(fp) if sin_parts is None else sin_parts
        es = e1 * st
        var_s = 0.5 * (1.0 - e1 ** 4 * (ct * ct - st * st)) - es * es
        # Stein: Cov(l.y + y^T A y, sin theta) = (l^T S g) E cos - (Sg)^T A (Sg) E sin
        cov = (fp.l[0] * Sg[0] + fp.l[1] * Sg[1]) * e1 * ct - _quad(fp.A, Sg, Sg) * es
        mean = mean + fp.beta * es
        var = var + fp.beta ** 2 * dr.maximum(var_s, 0.0) + 2.0 * fp.beta * cov
    return mean, dr.maximum(var, 0.0)


def local_moments(qf: QuadraticFit, fp: Footprint, phase: tuple | None = None):
    """(E h, Var h) of h of the Gaussian with p's exact mean and variance."""
    mean, var = phase_moments(fp) if phase is None else phase
    return series.moments(qf.fit, KERNELS["gaussian"], mean, var)


def _cexp(re, im) -> tuple:
    s, c = dr.sincos(im)
    return dr.exp(re) * c, dr.exp(re) * s


def series_moments(qf: QuadraticFit, fp: Footprint, spread=None):
    """(E h, Var h) by the double series of the module docstring. With ``spread`` = Var(l.y | g.y),
    a packet skips harmonic k, or a side (n > 0, n < 0) of its sum over n with the side's set-up,
    where its terms are negligible on every lane (:func:`.quadratic_sum.parts_needed`: below
    :data:`.quadratic_sum.HARMONIC_TOL` for the harmonic)."""
    (s00, s01, s11), (a00, a01, a11) = fp.S, fp.A
    P = _sa(fp)
    trP = P[0] + P[3]
    dS = s00 * s11 - s01 * s01
    detP = dS * (a00 * a11 - a01 * a01)
    adjA = (a11, -a01, a00)
    l, g = fp.l, fp.g
    sig = (_quad(fp.S, l, l), _quad(fp.S, l, g), _quad(fp.S, g, g))
    alp = (_quad(adjA, l, l), _quad(adjA, l, g), _quad(adjA, g, g))
    r = fp.p0 - dr.round(fp.p0)
    m1 = float(qf.fit.coef[0].real)
    m2 = float(qf.fit.coef_sq[0].real)
    tr2 = P[0] * P[0] + 2.0 * P[1] * P[2] + P[3] * P[3]
    slope = sig[1] / dr.maximum(sig[2], 1e-30)
    # with derivatives, every (k, n) term from its own exponent: the recurrence's clamped
    # steps (up to e^80) times terms that underflow make inf * 0 = NaN in the reverse pass
    direct = carries_derivatives(fp)

    def harmonic(k, nmax, Js, ck, c2k, parts=None):
        w = TWO_PI * k
        t = 2.0 * w
        X, Y = 1.0 - t * t * detP, -t * trP
        n2 = X * X + Y * Y
        inv = 1.0 / n2
        wr, wi = X * inv, -Y * inv                    # 1 / det
        mod = dr.sqrt(n2)
        sre = dr.sqrt(dr.maximum(0.5 * (mod + X), 1e-30))
        pk = (sre / mod, -(0.5 * Y / sre) / mod)      # det^(-1/2), principal root
        tD = t * dS
        u = (w * w * sig[0], 2.0 * w * sig[1], sig[2])
        v = (w * w * alp[0], 2.0 * w * alp[1], alp[2])
        a = [-0.5 * (u[j] * wr + tD * v[j] * wi) for j in range(3)]
        b = [-0.5 * (u[j] * wi - tD * v[j] * wr) for j in range(3)]
        b[0] = b[0] + w * r
        b[1] = b[1] + fp.theta

        def _finish(acc):
            z = cmul(pk, acc)
            return 2.0 * (ck.real * z[0] - ck.imag * z[1]), 2.0 * (c2k.real * z[0] - c2k.imag * z[1])
        if direct:
            return _finish(direct_sum(a, b, Js, nmax))
        f0 = _cexp(a[0], b[0])

        def with_sides():
            # steps e^{T(n +- 1) - T(n)}: e^{a2 +- a1} e^{i (b2 +- b1)}, each times q = e^{2 (a2 + i b2)}
            s1, c1 = dr.sincos(b[1])
            r2 = _cexp(a[2], b[2])
            e1 = dr.exp(dr.clip(a[1], -STEP_CAP, STEP_CAP))
            q = cmul(r2, r2)
            steps = tuple(cmul(r2, (e * c1, sign * e * s1)) for sign, e in ((1, e1), (-1, 1.0 / e1)))
            return bessel_sum(f0, steps, q, Js, nmax)
        centre = lambda: (Js[nmax] * f0[0], Js[nmax] * f0[1])      # noqa: E731  (n = 0 alone)
        if not nmax:
            return _finish(centre())
        either = True if parts is None else any_of(parts[1:])
        if either is False:
            return _finish(centre())
        return _finish(choose(either, with_sides, centre, like=(*a, *b, *f0)))

    for k, nmax, Js, ck, c2k in qf.harmonics:
        if spread is None:
            d1, d2 = harmonic(k, nmax, Js, ck, c2k)
        else:
            den = 1.0 + 4.0 * (TWO_PI * k) ** 2 * tr2
            parts = parts_needed(k, nmax, Js, ck, c2k, sig[0], spread, slope, sig[2], den)
            want = any_of(parts)
            if want is False:
                continue
            d1, d2 = choose(want, lambda: harmonic(k, nmax, Js, ck, c2k, parts),
                            lambda: (0.0 * r, 0.0 * r),
                            like=(spread, r, trP, detP, dS, tr2, fp.theta, *sig, *alp))
        m1, m2 = m1 + d1, m2 + d2
    return m1, dr.maximum(m2 - m1 * m1, 0.0)


def carries_derivatives(fp: Footprint) -> bool:
    """Whether any of the footprint's arrays is attached to the AD graph (a render's or a
    caller's derivatives: the forms that suit a reverse pass are taken)."""
    return any(dr.grad_enabled(x) for x in (*fp.S, *fp.l, *fp.g, *fp.A, fp.p0, fp.theta))


def direct_sum(a: list, b: list, Js: tuple, nmax: int) -> tuple:
    """sum_{|n| <= nmax} J_n e^{T(n)}, T(n) = (a0 + a1 n + a2 n^2) + i (b0 + b1 n + b2 n^2), each
    term from its own exponent (real part at most :data:`STEP_CAP`): no recurrence, so no
    huge intermediate factor reaches a reverse pass."""
    acc = (0.0, 0.0)
    for n in range(-nmax, nmax + 1):
        re = dr.minimum(a[0] + n * a[1] + (n * n) * a[2], STEP_CAP)
        f = _cexp(re, b[0] + n * b[1] + (n * n) * b[2])
        acc = (dr.fma(Js[nmax + n], f[0], acc[0]), dr.fma(Js[nmax + n], f[1], acc[1]))
    return acc


def moments(qf: QuadraticFit, fp: Footprint, like: tuple = ()):
    """(E h(p), Var h(p)): the local form below :data:`SWITCH`, the series above (its
    first-order form where :func:`.quadratic_weak.weak` holds); h's mean and variance over a
    period where the gradient's spread given the sinusoid's argument exceeds :data:`FLAT`
    periods with little curvature (every term below about e^{-2 pi^2 FLAT^2} |c_k|, 1e-4)."""
    sin_parts = sinusoid(fp) if fp.beta else None
    phase = phase_moments(fp, sin_parts)
    small = phase[1] < SWITCH ** 2
    # every (k, n) term: |2 pi k l + n g|_S^2 >= (2 pi k)^2 Var(l.y | g.y), whatever n
    spread = _quad(fp.S, fp.l, fp.l)
    if fp.beta:
        sg = _quad(fp.S, fp.l, fp.g)
        spread = spread - sg * sg / dr.maximum(_quad(fp.S, fp.g, fp.g), 1e-30)
    flat = (spread >= FLAT ** 2) & (curvature_variance(fp) <= (0.05 * FLAT) ** 2)
    c0, c2 = float(qf.fit.coef[0].real), float(qf.fit.coef_sq[0].real)
    like = (*like, *phase)
    kmax = max((h[0] for h in qf.harmonics), default=0)
    weak = quadratic_weak.weak(fp, kmax, STEP_CAP)

    def series_form():
        if carries_derivatives(fp):     # the weak form's recurrences in k overflow a reverse pass
            return series_moments(qf, fp, spread)
        return choose(weak, lambda: quadratic_weak.weak_moments(qf, fp, sin_parts),
                      lambda: series_moments(qf, fp, spread), like=like)
    return choose(small, lambda: tuple(local_moments(qf, fp, phase)),
                  lambda: choose(flat, lambda: (c0, max(c2 - c0 * c0, 0.0)), series_form, like=like),
                  like=like)


# ---- the family ---------------------------------------------------------------------------------
LEAF_OPS = ("fract", "fract_step")     # one node alone: the piecewise periodic ops (a lone sin
                                      # or cos of a quadratic stays with the per-node rules)


def _leaf_region(program: Program, i: int) -> Region | None:
    """One ``fract`` / ``fract_step`` node as a region h(x) of its own operand x."""
    n = program.nodes[i]
    if n.op not in LEAF_OPS or not n.deps:
        return None
    return Region(i, n.args[0], 1.0, n.args[0], 1.0, (i,), {i: (1.0, 0.0)})


def find_quadratic(program: Program) -> list[tuple[Region, QuadraticPhase]]:
    """Periodic regions and single periodic nodes whose phase is a :class:`QuadraticPhase`."""
    out, seen = [], set()
    candidates = find_regions(program)
    covered = {m for r in candidates for m in r.members}
    candidates += [r for i in program.live if i not in covered
                   for r in [_leaf_region(program, i)] if r is not None]
    for r in candidates:
        ph = quadratic_phase(program, r.arg, r.scale)
        if ph is not None and r.root not in seen:
            seen.add(r.root)
            out.append((r, ph))
    return out


class QuadraticFamily(RegionFamily):
    """Region-only family for the Gaussian rule: periodic functions of a quadratic phase."""

    name = "quadratic"
    order = 198.5            # after the tiled discs (198), before jacobi (199) and the plain periodic family

    def regions(self, program: Program, choices: dict) -> list[FamilyRegion]:
        out = []
        for r, ph in find_quadratic(program):
            members = set(r.members) | ph.nodes
            if not all(getattr(choices.get(m), "rule", None) == "gaussian" for m in members):
                continue
            qf = _cached(program, ("quadratic", r.root), lambda: build(program, r))
            if qf is not None:
                out.append(FamilyRegion(self.name, r.root, frozenset(members),
                                        ph.bases + ph.atoms, qf))
        return out

    def region(self, ctx, region: FamilyRegion, operands, choice):
        qf: QuadraticFit = region.data
        ph = qf.phase
        rv = list(operands)[:len(ph.bases)]
        values = {j: x.mean for j, x in zip(ph.atoms, list(operands)[len(ph.bases):])}
        m = [x.mean for x in rv]
        v = [x.var for x in rv]
        if len(rv) == 1:
            S = (v[0], 0.0, 0.0)
        else:
            S = (v[0], covariance(ctx, ph.bases[0], ph.bases[1], v[0], v[1]), v[1])

        def coef(cf):
            total = 0.0
            for us, c in cf:
                term = c
                for u in us:
                    if u not in values:
                        values[u] = ctx.plain(u)
                    term = term * values[u]
                total = total + term
            return total
        fp = footprint(ph, m, S, coef)
        like = (*m, *S, *values.values())
        return moments(qf, fp, like)
