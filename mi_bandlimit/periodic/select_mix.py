"""select(c, a, b) whose condition and branches read the same inputs (fire), Gaussian.

The select rule of :mod:`mi_bandlimit.rules.binary` is the mixture p E a + (1 - p) E b,
p = E c, exact only for c independent of a and b. Written as c a + (1 - c) b = b + c (a - b),

    E[select(c, a, b)] = E b + E c E[a - b] + Cov(c, a - b),

and for jointly Gaussian inputs z the first term of Cov's Hermite expansion (Stein's lemma,
exact when a - b is affine in z) is Cov(c, a - b) ~ E[grad c]^T Sigma E[grad (a - b)]
= G_c . (G_a - G_b), G = F^T E[grad f] with F the footprint factor (Sigma = F F^T). E[grad f]
of a perturbed-phase region is the slope of its smoothed mean in the means of its phase's
inputs (:mod:`.jacobi`), chained through their affine gradients; a branch that is no such
region uses its own affine gradient. Cov is kept within the Cauchy-Schwarz bound
sqrt(p (1 - p)) (sd a + sd b). Measured on fire in float64 Monte Carlo (docs/fire.md): the
first-order term removes about three quarters of the mixture's error at footprints of 0.1-0.3
of the condition's period over 2 pi, 40 % at 1, little beyond.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from ..ir import Program
from ..kernels import KERNELS
from ..rules import kernel_rule


@dataclass(frozen=True)
class SelectMix:
    """select node ``root`` = select(cond, a, b), cond the root of a perturbed-phase region."""

    root: int
    cond: int
    a: int
    b: int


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


def mixture(ctx, sm: SelectMix, operands, slopes: dict):
    """(mean, var) of select(c, a, b) with the first-order Cov(c, a - b) (module docstring);
    ``slopes``: node -> G of the regions evaluated so far."""
    c, a, b = operands
    mean, var = kernel_rule("select", "gaussian")(KERNELS["gaussian"], [c, a, b], 0.0, ())
    g_c = slopes.get(sm.cond)
    g_d = combine([(1.0, slopes.get(sm.a, ctx.grad(sm.a))), (-1.0, slopes.get(sm.b, ctx.grad(sm.b)))])
    if g_c is None or g_d is None:
        return mean, var
    cov = sum(x * y for x, y in zip(g_c, g_d))
    p = dr.clip(c.mean, 0.0, 1.0)
    bound = dr.sqrt(p * (1.0 - p)) * (dr.sqrt(dr.maximum(a.var, 0.0)) + dr.sqrt(dr.maximum(b.var, 0.0)))
    cov = dr.clip(cov, -bound, bound)
    square = var + mean * mean          # the mixture's second moment, kept
    mean = mean + cov
    return mean, dr.maximum(square - mean * mean, 0.0)
