"""Rule ``dorn``: Dorn et al. 2015's standard-deviation propagation, improved variant.

The mean is the op's exact Gaussian-smoothed value (the ``gaussian`` kernel
rule, square-wave primitive included); the variance is Dorn's propagated
standard deviation squared (:data:`DORN_STD`). Rule ``none`` and ``dorn2015``
propagate the same std-devs (the "Dorn et al." rule of Yang & Barnes 2018).
"""

from __future__ import annotations

from typing import Callable

import drjit as dr

from .. import primitives as P
from ..kernels import KERNELS
from ..rules import kernel_rule
from ..rv import std
from .base import Family, Site


def _mean_of_varying(stds):
    """Mean of the std-devs of the operands that vary (a constant operand has none to average)."""
    varying = [x for x in stds if not (isinstance(x, (int, float)) and x == 0.0)]
    return sum(varying) / len(varying) if varying else 0.0


# Dorn et al. standard-deviation propagation, op -> (means, stds) -> std.
# "std-devs add for + and -, multiply for *, divide for /" read as first-order
# propagation (so that a constant factor scales sigma); other ops pass on the
# mean of their operands' std-devs.
DORN_STD: dict[str, Callable] = {
    "add": lambda m, s: s[0] + s[1],
    "sub": lambda m, s: s[0] + s[1],
    "neg": lambda m, s: s[0],
    "mul": lambda m, s: dr.abs(m[0]) * s[1] + dr.abs(m[1]) * s[0] + s[0] * s[1],
    "div": lambda m, s: (s[0] + dr.abs(m[0]) * s[1] / dr.maximum(dr.abs(m[1]), P.TINY))
    / dr.maximum(dr.abs(m[1]), P.TINY),
    "select": lambda m, s: 0.5 * (s[1] + s[2]),
}


def dorn_std(op: str, means, stds):
    """Dorn's propagated std-dev of ``op`` given its operands' means and std-devs."""
    rule = DORN_STD.get(op)
    if rule is not None:
        return rule(means, stds)
    if len(stds) == 1:
        return stds[0]
    return _mean_of_varying(stds)


def dorn_var(site: Site):
    """Dorn's propagated variance of the site's node."""
    s = dorn_std(site.node.op, [a.mean for a in site.args], [std(a.var) for a in site.args])
    return s * s


class DornFamily(Family):
    """Gaussian-smoothed mean, Dorn's propagated variance."""

    name = "dorn"
    order = 1.0
    var_exact_at_zero = True
    exact_linear = True        # the Gaussian means of neg/add/sub/mul are exact, Dorn's var finite

    @property
    def reach(self) -> float:
        return KERNELS["gaussian"].reach

    def has_rule(self, op: str) -> bool:
        return kernel_rule(op, "gaussian") is not None

    def node(self, site: Site):
        mean, _ = kernel_rule(site.node.op, "gaussian")(KERNELS["gaussian"], site.args, site.cov,
                                                        site.node.params)
        return mean, dorn_var(site) if site.need_var else None
