"""Rho rules: the covariance of a binary op's two operands.

====== ====================================================================
zero   independent operands: Cov = 0
affine rho = (g_a . g_b) / (|g_a| |g_b|), g = F^T grad the operands' affine
       gradients w.r.t. the inputs, propagated on the DAG from each op's
       partials (supplement eqs. 15-16, generalised to a full covariance)
sampled a constant rho per node, estimated by calibration (supplement eq. 14)
====== ====================================================================

Two program inputs have their exact covariance (F F^T)_ab whatever the rule.
A rule receives both Cov and, where the rho rule gives it directly, rho: no
rho -> cov -> rho round trip.
"""

from __future__ import annotations

from typing import Any

import drjit as dr

from .rv import RV, std

RHO_SNAP = 1e-6      # |rho| within this of 1: the operands are fully correlated


def covariance(ctx: Any, i: int, choice: Any, a: RV, b: RV) -> tuple[Any, Any]:
    """(Cov(a, b), rho or None) of node ``i``'s first two operands under ``choice.rho``."""
    if a.exact or b.exact:
        return 0.0, None
    node = ctx.prog.nodes[i]
    na, nb = (ctx.prog.nodes[j] for j in node.args[:2])
    if na.op == "input" and nb.op == "input":
        ra, rb = ctx.row(na.name), ctx.row(nb.name)
        return sum(x * y for x, y in zip(ra, rb)), None
    if choice.rho == "zero":
        return 0.0, None
    if choice.rho == "sampled":
        rho = ctx.rho_value(i)
        return rho * (std(a.var) * std(b.var)), rho
    ga, gb = ctx.grad(node.args[0]), ctx.grad(node.args[1])
    if ga is None or gb is None:
        return 0.0, None
    rho = affine_rho(ga, gb)
    return rho * (std(a.var) * std(b.var)), rho


def affine_rho(ga: list, gb: list) -> Any:
    """Correlation of two affine forms g_a . z and g_b . z, z ~ N(0, I)."""
    dot = sum(x * y for x, y in zip(ga, gb))
    na = sum(x * x for x in ga)
    nb = sum(y * y for y in gb)
    rho = dr.clip(dot * dr.rsqrt(dr.maximum(na * nb, 1e-38)), -1.0, 1.0)
    # snap rounding-level deviations from +-1 (fully correlated operands)
    rho = dr.select(dr.abs(rho) > 1.0 - RHO_SNAP, dr.sign(rho), rho)
    return dr.select(na * nb > 1e-38, rho, 0.0)
