"""One place where a rule picks between a local (small-sigma) and a wide (large-sigma) form.

Every two-regime rule (the periodic regions' exact local pieces against their Fourier series,
the two-phase local covariance against its double series) calls :func:`choose` with the lanes'
condition and two thunks. On Dr.Jit arrays the choice is a symbolic ``dr.if_stmt``: both forms
are traced into the kernel (the op count holds both), but at run time a SIMD packet (LLVM) or
warp (CUDA) whose lanes all take one side skips the other one (the LLVM backend guards each
side with a ``vector.reduce.or`` of its lanes). Each ``dr.if_stmt`` is also a barrier to
Dr.Jit's common-subexpression merging, so code after it does not share with code before
it: docs/cost.md has the measurements.
"""

from __future__ import annotations

from typing import Callable, Sequence, TypeVar

import drjit as dr
import numpy as np

T = TypeVar("T")


def _as_arrays(value, like):
    """``value`` with bare Python numbers turned into arrays of the float type that goes with
    the mask type ``like`` (``dr.if_stmt`` needs both sides to return the same array types)."""
    if isinstance(value, tuple):
        return tuple(_as_arrays(v, like) for v in value)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return dr.float32_array_t(like)(value)
    return value


def _both(small, local, wide, pick):
    """Both forms, picked per lane by ``pick(mask, a, b)``."""
    a, b = local(), wide()
    if isinstance(a, tuple):
        return tuple(pick(small, x, y) for x, y in zip(a, b))
    return pick(small, a, b)


def branches(*arrays) -> bool:
    """Whether :func:`choose` over these inputs takes a per-packet branch: all Dr.Jit arrays and
    none carrying derivatives (elsewhere both forms run, so a cheap form is only more code)."""
    return all(dr.is_jit_v(x) for x in arrays) and not any(dr.grad_enabled(x) for x in arrays)


def choose(small, local: Callable[[], T], wide: Callable[[], T], like: Sequence = ()) -> T:
    """``local()`` where ``small`` holds, ``wide()`` elsewhere, lane by lane.

    Both thunks return the same structure (an array or a tuple of arrays; a bare Python number
    becomes an array). ``small`` is a Dr.Jit mask (then a symbolic ``dr.if_stmt``, which
    ``dr.freeze`` records and replays), a Python bool (only one thunk runs) or another array
    type such as NumPy's (both run, selected per lane). ``like``: the Dr.Jit arrays the thunks
    read; without them both forms run and a select picks, as where derivatives flow.
    The mask is broadcast to their width (a width-1 sigma with many means: ``dr.if_stmt``
    needs a condition as wide as what its sides return), a NaN lane counting as small; where
    one of them carries derivatives, both forms run and a select picks (``dr.if_stmt`` tracks
    derivatives only of the inputs passed to it, and the thunks read theirs from their
    closure: a render's reverse pass through a captured uniform gets no gradient)."""
    if isinstance(small, bool):
        return local() if small else wide()
    if not dr.is_jit_v(small):
        return _both(small, local, wide, dr.select if dr.is_array_v(small) else np.where)
    arrays = [x for x in like if dr.is_jit_v(x)]
    if not arrays or any(dr.grad_enabled(x) for x in arrays):
        return _both(small, local, wide, dr.select)      # undeclared inputs, derivatives: see above
    for x in arrays:
        small = small | (x != x)
    mask = type(small)
    return dr.if_stmt((), small, lambda: _as_arrays(local(), mask), lambda: _as_arrays(wide(), mask),
                      label="choose")
