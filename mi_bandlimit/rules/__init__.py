"""Smoothing rules: the kernel rules of each op.

The kernel rules live in one table, :data:`table.TABLE` (op -> kernel
-> rule), split by mathematics (:mod:`.table` lists the modules). The rule families (``none``, ``dorn``, the kernels, ``mc``) and the
lists of rule names live in :mod:`mi_bandlimit.families`; their names
(``RULES``, ``RHOS``, ``MC_SAMPLES``, ``DORN_STD``, ``dorn_std``, ``has_rule``,
``choices_for``, ``missing_rules``, ``register_op``) stay importable from here.
"""

from __future__ import annotations

from .base import is_kernel_generic, std
from .table import APPROXIMATE, TABLE

_FAMILY_NAMES = ("RULES", "ALL_RULES", "KERNEL_RULES", "RHOS", "MC_SAMPLES", "DORN_STD", "dorn_std", "has_rule",
                 "choices_for", "missing_rules", "register_op")


def kernel_rule(op: str, rule: str):
    """The table rule of ``op`` under kernel ``rule``, or None."""
    return TABLE.get(op, {}).get(rule)


def __getattr__(name: str):
    # the family half is read from the registry when asked for (it imports this package)
    if name in _FAMILY_NAMES:
        from .. import families
        return getattr(families, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["TABLE", "APPROXIMATE", "kernel_rule", "is_kernel_generic", "std", *_FAMILY_NAMES]
