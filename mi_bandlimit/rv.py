"""The value every smoothing rule passes around: a random variable (mean, variance)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass
class RV:
    """A node's value as a random variable.

    ``mean`` and ``var`` are Dr.Jit arrays (or Python floats). ``var`` is the
    Python float ``0.0`` for an *exact* value (one that depends on no varying
    input): no variance code is generated for it.
    """

    mean: Any
    var: Any = 0.0

    @property
    def exact(self) -> bool:
        return isinstance(self.var, (int, float)) and self.var == 0.0


def is_zero(x: Any) -> bool:
    """Whether ``x`` is the Python number 0 (an exact zero: no code to emit)."""
    return isinstance(x, (int, float)) and x == 0.0


def std(var: Any) -> Any:
    """Standard deviation sqrt(max(var, 0)) of a Dr.Jit variance."""
    import drjit as dr
    return dr.sqrt(dr.maximum(var, 0.0))
