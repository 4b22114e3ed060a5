"""Rule ``none``: the plain op at the operands' means, Dorn's variance passed on.

Yang & Barnes 2018: a node left unsmoothed still propagates a
standard deviation (Dorn et al.'s rule, :mod:`.dorn`) to its consumers.
"""

from __future__ import annotations

from .. import primitives as P
from .base import Family, Site
from .dorn import dorn_var


class NoneFamily(Family):
    """Mean = plain op; var = Dorn's propagated variance."""

    name = "none"
    order = 0.0
    var_exact_at_zero = True

    def plain_mean(self, op: str, params: tuple) -> bool:
        return True

    def has_rule(self, op: str) -> bool:
        return op in P.PRIMITIVES

    def node(self, site: Site):
        return site.plain, dorn_var(site) if site.need_var else None
