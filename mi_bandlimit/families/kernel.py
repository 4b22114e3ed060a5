"""Kernel rules: one family per kernel of :data:`mi_bandlimit.kernels.KERNELS`.

Mean f-hat = E[f(mu + sigma W)] and variance (f^2)-hat - f-hat^2 with W drawn
from the kernel (Yang & Barnes 2018; supplement section 12 for box and
tent), from the op table :data:`mi_bandlimit.rules.table.TABLE`.
"""

from __future__ import annotations

from ..kernels import KERNELS
from ..rules import kernel_rule
from .base import Family, Site


class KernelFamily(Family):
    """The rule of kernel ``name`` (created on lookup, see :func:`.base.family`)."""

    exact_linear = True

    def __init__(self, name: str, order: float) -> None:
        self.name = name
        self.order = order

    @classmethod
    def of(cls, name: str, position: int) -> "KernelFamily":
        return cls(name, 2.0 + position / 1000.0)

    @property
    def reach(self) -> float:
        return KERNELS[self.name].reach

    def has_rule(self, op: str) -> bool:
        return kernel_rule(op, self.name) is not None

    def node(self, site: Site):
        rule = kernel_rule(site.node.op, self.name)
        return rule(KERNELS[self.name], site.args, site.cov, site.node.params)
