"""The shifted texture coordinates of a parallax mapping, statistically linearised.

A parallax mapping (mi_bandlimit.shaders.parallax; Welsh 2004) shifts the texture coordinates
along the view: u' = A + B h(z), A = u and B = V.T slow (smooth) nodes, h the height field, a
function of the mapping's phases z (:mod:`.perturbed`: the ripples' sin(3 r - 15 t), the bumps'
fract(u / 2), fract(v / 2)). The texture then reads u' through its own periodic rules, which
see u' as a Gaussian: its mean, variance and affine gradient (the correlations between u', v'
and the rest of the shader come from the gradients).

The per-node rules linearise h at the phases' mean: grad u' = g_A + B h'(m) G_z. Over a pixel
that covers several ripples or bumps that slope is meaningless (it swings with m, and the
variance it implies is up to (B |G_z|)^2 where the real shift varies by at most B (max h -
min h)). Here u' is the best linear predictor of the shift in the phases plus an uncorrelated
remainder (statistical linearisation; Stein's identity Cov(h(z), z) = C E[grad h]):

    E u'    = m_A + m_B E h
    grad u' = g_A + m_B E[grad_z h] G_z + E h g_B
    var u'  = |grad u'|^2 + m_B^2 (Var h - |E[grad_z h] G_z|^2) + var_B Var h
              (+ the part of var_A that its gradient does not carry)

with E h, E h^2 and E[grad_z h] from the phases' quadrature points of :mod:`.perturbed`
(the wrapped Gaussian's weights w_k and their slopes -grad p(z_k)), shared with the regions
of the perturbed normal. For an affine phase and a smooth h this is exact to first order at
small sigma (E[grad h] -> grad h(m)); widely, E[grad h] -> 0 and the shift is an independent
blur of variance m_B^2 Var h.
"""

from __future__ import annotations

from dataclasses import dataclass

import drjit as dr

from ..ir import Program
from .perturbed import (Perturbed, classify, member_ancestors, points_of, reads_tangent,
                        region_data, value_at)


@dataclass(frozen=True)
class Shifted:
    """One shifted coordinate: ``root`` = ``base`` + ``sign`` * ``scale`` * h, h = ``height``'s
    root (a function of its phases); ``members`` the nodes the rule replaces."""

    root: int
    base: int
    scale: int
    sign: float
    height: Perturbed
    members: tuple[int, ...]


def find_shifted(program: Program) -> list[Shifted]:
    """The shifted coordinates A +- B h of ``program`` (module docstring): A and B smooth, h a
    function of one or two phases, B reading the tangent frame."""
    nodes = program.nodes
    smooth, leaves, members = classify(program)
    out = []
    for i in program.live:
        n = nodes[i]
        if n.op not in ("add", "sub") or i in members:
            continue
        orders = ((0, 1), (1, 0)) if n.op == "add" else ((0, 1),)
        for ia, isf in orders:
            base, shift = n.args[ia], n.args[isf]
            if base not in smooth or shift in members or nodes[shift].op != "mul":
                continue
            x, y = nodes[shift].args
            h, scale = (x, y) if x in members else (y, x)
            if h not in members or not (scale in smooth or not nodes[scale].deps):
                continue
            if not reads_tangent(program, {scale}):
                continue
            height = region_data(program, h, member_ancestors(program, h, members, leaves), leaves)
            if height is None:
                continue
            sign = 1.0 if n.op == "add" else -1.0
            out.append(Shifted(i, base, scale, sign, height,
                               tuple(sorted({i, shift, *height.members}))))
            break
    return out


def _operand(ctx, args: dict, j: int):
    """(mean, var, affine gradient) of a slow operand (a constant or uniform: exact)."""
    if j in args:
        return args[j].mean, args[j].var, ctx.grad(j)
    return ctx.plain(j), 0.0, None


def _norm2(g) -> object:
    return sum(x * x for x in g)


def shifted_moments(ctx, q: Shifted, args: dict, cache: dict) -> tuple:
    """(mean, var, grad) of the shifted coordinate (module docstring); ``cache`` the phases'
    points and member values shared with the perturbed-normal regions of one evaluation."""
    h = q.height
    if h.phases not in cache:
        cache[h.phases] = ({}, points_of(ctx, h, args))
    values, (points, weights, slopes) = cache[h.phases]
    hs = [value_at(ctx, h, args, values, k, z) for k, z in enumerate(points)]
    eh = sum(w * f for w, f in zip(weights, hs))
    var_h = dr.maximum(sum(w * f * f for w, f in zip(weights, hs)) - eh * eh, 0.0)
    ma, va, ga = _operand(ctx, args, q.base)
    mb, vb, gb = _operand(ctx, args, q.scale)
    mean = ma + q.sign * mb * eh
    gz = [ctx.grad(p) for p in h.phases]
    if any(g is None for g in gz):          # no gradients: the shift independent of A
        return mean, va + mb * mb * var_h + vb * (var_h + eh * eh)
    beta = [sum(s[j] * f for s, f in zip(slopes, hs)) for j in range(len(h.phases))]
    lin = [sum(bj * g[c] for bj, g in zip(beta, gz)) for c in range(len(gz[0]))]
    grad = [q.sign * mb * x for x in lin]
    if gb is not None:
        grad = [x + q.sign * eh * y for x, y in zip(grad, gb)]
    rest_a = va
    if ga is not None:
        grad = [x + y for x, y in zip(grad, ga)]
        rest_a = dr.maximum(va - _norm2(ga), 0.0)
    rest_h = dr.maximum(var_h - _norm2(lin), 0.0)
    var = _norm2(grad) + mb * mb * rest_h + vb * var_h + rest_a
    return mean, var, grad
