"""Smoothing rules: which rule exists for which op.

Rules per node (PAPER.md):

========== ==================================================================
none       the plain op at the mean; variance passed on by Dorn's rule
dorn       Dorn et al. 2015, improved variant: Gaussian-smoothed mean,
           standard deviations propagated (:data:`DORN_STD`)
gaussian   adaptive Gaussian: mean f-hat, variance (f^2)-hat - f-hat^2
box        the same with U[-sqrt3 s, sqrt3 s]
tent       the same with a tent of half-width sqrt6 s
mc         N Gaussian samples of the operands (N in MC_SAMPLES)
========== ==================================================================

The kernel rules live in one table, :data:`table.TABLE` (op -> kernel
-> rule). ``dorn`` needs the op's Gaussian mean; ``none`` and ``mc`` need only
the plain op, so every op has them.
"""

from __future__ import annotations

from typing import Callable

import drjit as dr

from .. import primitives as P
from .base import is_kernel_generic, std
from .table import APPROXIMATE, TABLE

RULES = ("none", "dorn", "gaussian", "box", "tent", "mc")
KERNEL_RULES = ("gaussian", "box", "tent")
RHOS = ("zero", "affine", "sampled")
MC_SAMPLES = (2, 4, 8, 16, 32)


def _dorn_mean_std(ms, ss):
    """Mean of the std-devs of the operands that vary (a constant operand has none to average)."""
    varying = [x for x in ss if not (isinstance(x, (int, float)) and x == 0.0)]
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
    return _dorn_mean_std(means, stds)


def kernel_rule(op: str, rule: str):
    """The table rule of ``op`` under kernel ``rule``, or None."""
    return TABLE.get(op, {}).get(rule)


def has_rule(op: str, rule: str) -> bool:
    """Whether ``op`` can be smoothed with ``rule``."""
    if rule in ("none", "mc"):
        return op in P.PRIMITIVES
    if rule == "dorn":
        return kernel_rule(op, "gaussian") is not None
    return kernel_rule(op, rule) is not None


def choices_for(op: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(rules, rho rules) that a node of ``op`` may take."""
    prim = P.get(op)
    rules = tuple(r for r in RULES if has_rule(op, r))
    rhos = RHOS if prim.correlated else ("zero",)
    return rules, rhos


def missing_rules() -> list[tuple[str, str]]:
    """Every (op, rule) pair that has no rule: smoothing such a node raises at smooth() time."""
    return [(op, r) for op in sorted(P.PRIMITIVES) for r in RULES if not has_rule(op, r)]


def register_op(prim: P.Primitive, rules: dict[str, Callable],
                approximate: dict[str, str] | str | None = None) -> P.Primitive:
    """Declare a new primitive with its kernel rules, without touching the core.

    ``rules`` maps kernel names ('gaussian', 'box', 'tent') to functions
    ``(kernel, args: list[RV], cov, params) -> (mean, var)``; 'none', 'dorn'
    (when a 'gaussian' rule is given) and 'mc' come for free. ``approximate``
    says which rules are not exact convolutions (a note, recorded in
    :data:`APPROXIMATE` under the op's name).
    """
    unknown = set() if is_kernel_generic(rules) else set(rules) - set(KERNEL_RULES)
    if unknown:
        raise ValueError(f"register_op({prim.name!r}): unknown kernel(s) {sorted(unknown)}; "
                         f"allowed: {', '.join(KERNEL_RULES)}")
    if prim.name in P.PRIMITIVES and P.PRIMITIVES[prim.name] is not prim:
        if TABLE.get(prim.name) == dict(rules):
            return P.PRIMITIVES[prim.name]
    P.PRIMITIVES[prim.name] = prim
    TABLE[prim.name] = rules if is_kernel_generic(rules) else dict(rules)
    if approximate:
        APPROXIMATE[prim.name] = (approximate if isinstance(approximate, str)
                                  else "; ".join(f"{k}: {v}" for k, v in approximate.items()))
    return prim


__all__ = ["RULES", "KERNEL_RULES", "RHOS", "MC_SAMPLES", "TABLE", "APPROXIMATE", "DORN_STD",
           "dorn_std", "kernel_rule", "has_rule", "choices_for", "missing_rules", "register_op",
           "std"]
