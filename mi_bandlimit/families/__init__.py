"""Rule families: how a node (or a sub-DAG) is smoothed; the one registry of rule names.

=========== =================================================================
none        the plain op at the mean; variance passed on by Dorn's rule
dorn        Dorn et al. 2015, improved variant: Gaussian-smoothed mean,
            standard deviations propagated (:data:`DORN_STD`)
dorn2015    Dorn et al. 2015 as published: their band-limited primitives
            only (the baseline of the charts, and a gene of the tuner)
<kernel>    one per kernel of :data:`mi_bandlimit.kernels.KERNELS` (gaussian,
            box, tent): mean f-hat, variance (f^2)-hat - f-hat^2
mc          N Gaussian samples of the operands (N in :data:`MC_SAMPLES`)
=========== =================================================================

The interface (node rules and sub-DAG region rules) is documented in
:mod:`.base`. ``RULES`` (the tuner's rules, in order) is derived from the
registry when read, so a kernel added to KERNELS later is listed too;
``ALL_RULES`` adds any selectable family outside the genome (none today:
``dorn2015``, once only a baseline, is a gene too): every name a node may choose.
"""

from __future__ import annotations

from typing import Callable

from .. import primitives as P
from .base import (Context, Family, Region, Site, families, family, region_of, register_family,
                   rule_names, unregister_family)
from .dorn import DORN_STD, DornFamily, dorn_std
from .dorn2015 import Dorn2015Family
from .kernel import KernelFamily
from .mc import MC_SAMPLES, MonteCarloFamily
from .none import NoneFamily

RHOS = ("zero", "affine", "sampled")

for _f in (NoneFamily(), DornFamily(), Dorn2015Family(), MonteCarloFamily()):
    register_family(_f)

from ..periodic.family import PeriodicFamily  # noqa: E402  (its regions are part of the kernel rules)
from ..periodic.two_phase import TwoPhaseFamily  # noqa: E402  (the Gaussian rule's, of two phases)
from ..periodic.disc2d import DiscFamily  # noqa: E402  (the Gaussian rule's, tiled discs)
from ..periodic.jacobi import JacobiFamily  # noqa: E402  (the Gaussian rule's, a perturbed phase)
from ..periodic.perturbed import PerturbedFamily  # noqa: E402  (the Gaussian rule's, parallax normals)
from ..periodic.quadratic import QuadraticFamily  # noqa: E402  (the Gaussian rule's, a quadratic phase)
from ..periodic.select_phase import SelectPhaseFamily  # noqa: E402  (the Gaussian rule's, a select of two phases)
from ..periodic.select_tree import SelectTreeFamily  # noqa: E402  (the Gaussian rule's, bricks' mortar tree)
from .rectified import RectifiedPowerFamily  # noqa: E402  (the Gaussian rule's, pow(max(x, 0), p))

register_family(PeriodicFamily())
register_family(TwoPhaseFamily())
register_family(DiscFamily())
register_family(JacobiFamily())
register_family(PerturbedFamily())
register_family(QuadraticFamily())
register_family(SelectPhaseFamily())
register_family(SelectTreeFamily())
register_family(RectifiedPowerFamily())


def has_rule(op: str, rule: str) -> bool:
    """Whether ``op`` can be smoothed with ``rule``."""
    return family(rule).has_rule(op)


def choices_for(op: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(rules, rho rules) that a node of ``op`` may take in the tuner's genome."""
    prim = P.get(op)
    rules = tuple(r for r in rule_names() if family(r).has_rule(op))
    rhos = RHOS if prim.correlated else ("zero",)
    return rules, rhos


def missing_rules() -> list[tuple[str, str]]:
    """Every (op, rule) pair that has no rule: smoothing such a node raises at smooth() time."""
    return [(op, r) for op in sorted(P.PRIMITIVES) for r in rule_names(tunable_only=False)
            if not has_rule(op, r)]


def kernel_names() -> tuple[str, ...]:
    """Names of the kernel families (the kernels of :data:`mi_bandlimit.kernels.KERNELS`)."""
    return tuple(f.name for f in families() if isinstance(f, KernelFamily))


def register_op(prim: P.Primitive, rules: dict[str, Callable],
                approximate: dict[str, str] | str | None = None) -> P.Primitive:
    """Declare a new primitive with its kernel rules, without touching the core.

    ``rules`` maps kernel names ('gaussian', 'box', 'tent', ...) to functions
    ``(kernel, args: list[RV], cov, params) -> (mean, var)``; 'none', 'dorn'
    (when a 'gaussian' rule is given) and 'mc' come for free. ``approximate``
    says which rules are not exact convolutions (a note, recorded in
    :data:`mi_bandlimit.rules.APPROXIMATE` under the op's name).
    """
    from ..rules import APPROXIMATE, TABLE, is_kernel_generic
    unknown = set() if is_kernel_generic(rules) else set(rules) - set(kernel_names())
    if unknown:
        raise ValueError(f"register_op({prim.name!r}): unknown kernel(s) {sorted(unknown)}; "
                         f"allowed: {', '.join(kernel_names())}")
    if prim.name in P.PRIMITIVES and P.PRIMITIVES[prim.name] is not prim:
        if TABLE.get(prim.name) == dict(rules):
            return P.PRIMITIVES[prim.name]
    P.PRIMITIVES[prim.name] = prim
    TABLE[prim.name] = rules if is_kernel_generic(rules) else dict(rules)
    if approximate:
        APPROXIMATE[prim.name] = (approximate if isinstance(approximate, str)
                                  else "; ".join(f"{k}: {v}" for k, v in approximate.items()))
    return prim


def __getattr__(name: str):
    if name == "RULES":
        return rule_names()
    if name == "ALL_RULES":
        return rule_names(tunable_only=False)
    if name == "KERNEL_RULES":
        return kernel_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["Family", "Region", "region_of", "Site", "Context", "register_family", "unregister_family", "family", "families",
           "rule_names", "kernel_names", "RULES", "ALL_RULES", "KERNEL_RULES", "RHOS", "MC_SAMPLES",
           "DORN_STD", "dorn_std", "has_rule", "choices_for", "missing_rules", "register_op"]
