"""Rule ``mc``: Monte Carlo estimate from N Gaussian samples of the operands.

For N draws x_s = mu + sigma z_s (the second operand correlated by rho:
z_1 = rho z_0 + sqrt(1 - rho^2) z_1'), mean = sum f(x_s) / N and
var = (sum f(x_s)^2 - N mean^2) / (N - 1): the Monte Carlo rule of Yang & Barnes 2018.
"""

from __future__ import annotations

import drjit as dr

from .. import primitives as P
from ..kernels import KERNELS
from ..rules import kernel_rule
from ..rv import is_zero, std
from .base import Family, Site

MC_SAMPLES = (2, 4, 8, 16, 32)


class MonteCarloFamily(Family):
    """Sampled mean and variance; the sample count is the node's ``Choice.samples``."""

    name = "mc"
    order = 3.0
    reach = 3.0          # the sec. 4.4 sigma limit as for a Gaussian kernel reaching 3 sigma

    def has_rule(self, op: str) -> bool:
        return op in P.PRIMITIVES

    def node(self, site: Site):
        args, n, ctx = site.args, site.choice.samples, site.ctx
        if site.prim.name in P.LINEAR and sum(not a.exact for a in args) == 1:
            # affine in its one varying operand: the moments are exact, and sampling them would
            # only add noise (and could leave the range of the value it scales, e.g. mod's fract)
            return kernel_rule(site.node.op, "gaussian")(KERNELS["gaussian"], args, site.cov,
                                                         site.node.params)
        sds = [std(a.var) for a in args]
        rho = site.rho
        if rho is None and len(args) == 2 and not is_zero(site.cov):
            rho = dr.clip(site.cov / dr.maximum(sds[0] * sds[1], 1e-30), -1.0, 1.0)
        elif rho is not None and len(args) == 2 and not is_zero(site.cov):
            rho = dr.select(sds[0] * sds[1] > 1e-30, rho, 0.0)     # an operand without spread
        else:
            rho = 0.0
        total = 0.0
        total2 = 0.0
        for s in range(n):
            z = [ctx.normal(site.index, s, j) for j in range(len(args))]
            xs = []
            for j, a in enumerate(args):
                if a.exact:
                    xs.append(a.mean)
                    continue
                zj = z[j]
                if j == 1 and not is_zero(rho):
                    zj = rho * z[0] + dr.sqrt(dr.maximum(1.0 - rho * rho, 0.0)) * z[1]
                xs.append(a.mean + sds[j] * zj)
            f = site.prim.plain(*xs, *site.node.params)
            total = total + f
            total2 = total2 + f * f
        mean = total / n
        var = dr.maximum((total2 - n * mean * mean) / (n - 1), 0.0)
        return mean, var
