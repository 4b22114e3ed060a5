"""select(c, a, b) whose condition and branches read the same inputs (fire), Gaussian.

The select rule of :mod:`mi_bandlimit.rules.binary` is the mixture p E a + (1 - p) E b,
p = E c, exact only for c independent of a and b. Written as c a + (1 - c) b = b + c (a - b),

    E[select(c, a, b)] = E b + E c E[a - b] + Cov(c, a - b),

and for jointly Gaussian inputs z the first term of Cov's Hermite expansion (Stein's lemma,
exact when a - b is affine in z) is Cov(c, a - b) ~ E[grad c]^T Sigma E[grad (a - b)]
= G_c . (G_a - G_b), G = F^T E[grad f] with F the footprint factor (Sigma = F F^T). E[grad f]
of a perturbed-phase region is the slope of its smoothed mean in the means of its phase's
inputs (:mod:`.jacobi`), chained through their affine gradients; a branch that is no such
region uses its own affine gradient. The second term (:data:`ORDER` 2) is
1/2 <H_c, H_a - H_b> (Frobenius), H = F^T E[Hess f] F: the Hessian of a region's smoothed mean
in (mX, mY) chained through the same gradients, H = f_XX gX gX^T + f_XY (gX gY^T + gY gX^T)
+ f_YY gY gY^T (the phase inputs' own curvature left out); zero for a branch that is no such
region. Cov is kept within the Cauchy-Schwarz bound sqrt(p (1 - p)) (sd a + sd b). Measured
on fire in float64 Monte Carlo (docs/fire.md): the first-order term removes about three
quarters of the mixture's error at footprints of 0.1-0.3 of the condition's period over 2 pi,
40 % at 1, little beyond; the second order, through the smoothing core, 0.0127 -> 0.0073 RMS
at sd(u) 0.3 and 0.0336 -> 0.0253 at 0.6 on fire's colour. Where the footprint is wide along an
input both phases read, :mod:`.select_beat` replaces both terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from ..ir import Program
from ..kernels import KERNELS
from ..rules import kernel_rule
from .select_beat import with_beat

ORDER = 2       # terms of Cov's Hermite expansion: 1 (G_c . G_D) or 2 (+ 1/2 <H_c, H_D>)


@dataclass(frozen=True)
class SelectMix:
    """select node ``root`` = select(cond, a, b), cond the root of a perturbed-phase region."""

    root: int
    cond: int
    a: int
    b: int
    beat: tuple = ()        # (root, c, a, b, .select_beat.BeatPairs) of the selects with this
                            # condition: the covariance's cross-series (empty: none)


def find_selects(program: Program, choices: dict, phase_roots: set) -> list[SelectMix]:
    """The live select nodes with the Gaussian rule whose condition is one of ``phase_roots``
    and whose branches both vary."""
    out = []
    for i in program.live:
        n = program.nodes[i]
        if n.op != "select" or getattr(choices.get(i), "rule", None) != "gaussian":
            continue
        c, a, b = n.args
        if c in phase_roots and program.nodes[a].deps and program.nodes[b].deps:
            out.append(SelectMix(i, c, a, b))
    return out


def combine(parts) -> list | None:
    """sum_j w_j g_j of affine gradients (lists over the factor's columns; None: zero)."""
    out = None
    for w, g in parts:
        if g is None:
            continue
        term = [w * x for x in g]
        out = term if out is None else [x + y for x, y in zip(out, term)]
    return out


def hessian(gx, gy, fxx, fxy, fyy) -> list | None:
    """F^T E[Hess f] F = f_XX gX gX^T + f_XY (gX gY^T + gY gX^T) + f_YY gY gY^T (rows over the
    factor's columns) from f's second derivatives in its phase's means and their affine
    gradients gX, gY (None: zero)."""
    if gx is None and gy is None:
        return None
    n = len(gx if gx is not None else gy)
    zero = [0.0] * n
    gx, gy = gx if gx is not None else zero, gy if gy is not None else zero
    return [[fxx * gx[i] * gx[j] + fxy * (gx[i] * gy[j] + gy[i] * gx[j]) + fyy * gy[i] * gy[j]
             for j in range(n)] for i in range(n)]


def frobenius(h, parts):
    """<h, sum_j w_j h_j> (Frobenius) of symmetric matrices (None: zero)."""
    out = 0.0
    for w, hj in parts:
        if h is None or hj is None:
            continue
        n = len(h)
        out = out + w * sum((1.0 if i == j else 2.0) * h[i][j] * hj[i][j]
                            for i in range(n) for j in range(i, n))
    return out


def mixture(ctx, sm: SelectMix, operands, slopes: dict, hessians: dict | None = None,
            phases: dict | None = None):
    """(mean, var) of select(c, a, b) with Cov(c, a - b) to :data:`ORDER` (module docstring);
    ``slopes``, ``hessians``: node -> G, H of the regions evaluated so far; with ``sm.beat``
    and ``phases`` (their phase moments) the cross-series of :mod:`.select_beat` where the
    footprint is wide along the inputs both phases read."""
    c, a, b = operands
    mean, var = kernel_rule("select", "gaussian")(KERNELS["gaussian"], [c, a, b], 0.0, ())
    g_c = slopes.get(sm.cond)
    g_d = combine([(1.0, slopes.get(sm.a, ctx.grad(sm.a))), (-1.0, slopes.get(sm.b, ctx.grad(sm.b)))])
    if g_c is None or g_d is None:
        return mean, var
    cov = sum(x * y for x, y in zip(g_c, g_d))
    if hessians and sm.cond in hessians:
        h = hessians.get
        cov = cov + 0.5 * frobenius(h(sm.cond), [(1.0, h(sm.a)), (-1.0, h(sm.b))])
    if sm.beat and phases:
        cov = with_beat(ctx, sm.beat, sm.root, phases, cov)
    p = dr.clip(c.mean, 0.0, 1.0)
    bound = dr.sqrt(p * (1.0 - p)) * (dr.sqrt(dr.maximum(a.var, 0.0)) + dr.sqrt(dr.maximum(b.var, 0.0)))
    cov = dr.clip(cov, -bound, bound)
    square = var + mean * mean          # the mixture's second moment, kept
    mean = mean + cov
    return mean, dr.maximum(square - mean * mean, 0.0)
