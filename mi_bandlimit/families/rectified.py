"""A power of a rectified value, ``pow(max(x, 0), p)`` or ``pow(clamp(x, 0, 1), p)`` with a
constant p >= 1 (the GLSL specular idiom), smoothed as one region for the Gaussian rule.

Node by node, ``max`` (or ``clamp``) gives its output's mean and variance and ``pow`` then
treats that output as a Gaussian: its tail below 0 and above the peak makes E[Y^p] wrong by
orders of magnitude at large sigma (sigma 0.2, p = 50: factors 2-250 for mu in [0.15, 0.45]).
The region reads x's (mean, variance) and returns the exact moments of the rectified power
(:func:`mi_bandlimit.rules.rectified.gaussian_power`). Other kernels keep the per-node rules.
"""

from __future__ import annotations

from ..ir import Program
from ..rules.rectified import gaussian_power
from .base import Region, RegionFamily, region_of


def rectified_powers(program: Program) -> list[tuple[int, int, float, bool]]:
    """(pow node, rectifier node, p, clamp) of every live ``pow(max(x, 0) | max(0, x) |
    clamp(x, 0, 1), p)`` with p >= 1 and x varying."""
    out = []
    for i in program.live:
        n = program.nodes[i]
        if n.op != "pow" or not n.deps or not float(n.params[0]) >= 1.0:
            continue
        r = program.nodes[n.args[0]]
        if r.op == "max":
            consts = [a for a in r.args if program.nodes[a].op == "const"]
            if len(consts) == 1 and program.nodes[consts[0]].value == 0.0:
                out.append((i, n.args[0], float(n.params[0]), False))
        elif r.op == "clamp" and tuple(r.params) == (0.0, 1.0):
            out.append((i, n.args[0], float(n.params[0]), True))
    return out


class RectifiedPowerFamily(RegionFamily):
    """Region-only family for the Gaussian rule: the rectified powers of :func:`rectified_powers`."""

    name = "rectified_power"
    order = 205.0            # after the periodic families: a periodic region that holds one wins

    def regions(self, program: Program, choices: dict) -> list[Region]:
        out = []
        for root, rect, p, clamp in rectified_powers(program):
            if all(getattr(choices.get(m), "rule", None) == "gaussian" for m in (root, rect)):
                out.append(region_of(program, self.name, root, {root, rect}, (p, clamp)))
        return out

    def region(self, ctx, region: Region, operands, choice):
        p, clamp = region.data
        x = list(operands)[0]
        return gaussian_power(x.mean, x.var, p, clamp)


__all__ = ["RectifiedPowerFamily", "rectified_powers"]
