"""One place where a rule picks between a local (small-sigma) and a wide (large-sigma) form.

Every two-regime rule (the periodic regions' exact local pieces against their Fourier series,
the two-phase local covariance against its double series) calls :func:`choose` with the lanes'
condition and two thunks. Today both thunks are evaluated and the result is a ``dr.select``
per lane, so the cost is the sum of the two forms; the cost work replaces the body (e.g. by a
symbolic ``dr.if_stmt``, where a SIMD packet whose lanes agree runs one form) without touching
the rules.
"""

from __future__ import annotations

from typing import Callable, TypeVar

import drjit as dr

T = TypeVar("T")


def choose(small, local: Callable[[], T], wide: Callable[[], T]) -> T:
    """``local()`` where ``small`` holds, ``wide()`` elsewhere, lane by lane.

    Both thunks return the same structure (an array or a tuple of arrays); ``small`` is a
    Dr.Jit mask or a Python bool (then only one thunk runs)."""
    if isinstance(small, bool):
        return local() if small else wide()
    a, b = local(), wide()
    if isinstance(a, tuple):
        return tuple(dr.select(small, x, y) for x, y in zip(a, b))
    return dr.select(small, a, b)
