"""Input normalisation: flattened means and the covariance factor F (Sigma = F F^T).

One representation of the inputs' covariance reaches the interpreter: per
flattened input a row of F (None for an exact input). ``sigma=`` gives a
diagonal F, ``cov=`` a full matrix factored per lane by Cholesky, and the
texture passes F itself (``sigma_pixel * J``, J the screen-space Jacobian of
the features).
"""

from __future__ import annotations

import math
import sys
from typing import Any, Sequence

import drjit as dr

from .ir import Program


def flatten_means(program: Program, means: Sequence) -> list:
    """One mean per flattened input (a 3-vector input gives its three components)."""
    if len(means) != len(program.params):
        raise TypeError(f"shader {program.name!r} takes {len(program.params)} input(s) "
                        f"({', '.join(n for n, _ in program.params)}), got {len(means)}")
    flat = []
    for (name, width), m in zip(program.params, means):
        if width == 1:
            flat.append(m)
        else:
            try:
                flat.extend([m[0], m[1], m[2]])
            except Exception:
                raise TypeError(f"input {name!r} is a 3-vector; got {type(m).__name__}") from None
    return flat


def normalise(program: Program, means: Sequence, sigma: Any = None, cov: Any = None) -> tuple[list, list, Any]:
    """(flat means, factor rows, ok) from per-parameter means and ``sigma=`` or ``cov=``.

    ``ok``: None, or the lanes whose Dr.Jit sigma arrays are >= 0 (those :func:`check_sigma`
    left to the kernel); the caller makes the other lanes' results NaN."""
    flat = flatten_means(program, means)
    n = len(flat)
    if sigma is not None and cov is not None:
        raise TypeError("give sigma= or cov=, not both")
    if cov is not None:
        if len(cov) != n or any(len(r) != n for r in cov):
            raise ValueError(f"cov must be {n} x {n} (inputs {', '.join(program.inputs)})")
        return flat, cholesky(cov), None
    if sigma is None:
        return flat, [None] * n, None
    if not isinstance(sigma, (list, tuple)):
        sigma = (sigma,)
    if len(sigma) != len(program.params):
        raise ValueError(f"shader {program.name!r} has {len(program.params)} input(s) "
                         f"({', '.join(nm for nm, _ in program.params)}); got {len(sigma)} sigma(s)")
    sig_flat, ok = [], None
    for (name, width), s in zip(program.params, sigma):
        comps = [s] if width == 1 else (list(s) if isinstance(s, (list, tuple)) else [s] * 3)
        for c in comps:
            if not check_sigma(name, c):
                good = c >= 0                   # False for NaN too
                ok = good if ok is None else ok & good
            sig_flat.append(c)
    factor = []
    for i, s in enumerate(sig_flat):
        if s is None or (isinstance(s, (int, float)) and s == 0):
            factor.append(None)
        else:
            factor.append([s if j == i else 0.0 for j in range(n)])
    return flat, factor, ok


HOST_CHECK_LANES = 64     # an evaluated sigma array this short is read back and checked here


def check_sigma(name: str, s: Any) -> bool:
    """A ValueError for a negative or NaN sigma known here: a Python number, a Dr.Jit literal
    or an evaluated array of at most :data:`HOST_CHECK_LANES` lanes (a read of a few bytes).
    Returns False for a Dr.Jit array left to the kernel (a longer or unevaluated one: reading
    it back would launch a kernel and wait for it on every call)."""
    if s is None:
        return True
    if isinstance(s, (int, float)):
        if not math.isfinite(s) or s < 0:
            raise ValueError(f"sigma of input {name!r} must be finite and >= 0, got {s}")
        return True
    if not dr.is_jit_v(s):
        return True
    state = s.state
    if state == dr.VarState.Literal or (state == dr.VarState.Evaluated and dr.width(s) <= HOST_CHECK_LANES):
        try:
            bad = bool(dr.any(~(s >= 0)))
        except RuntimeError:
            return False    # inside a symbolic computation: no read-back, the kernel checks
        if bad:
            raise ValueError(f"sigma of input {name!r} has negative or NaN entries")
        return True
    return False


def cholesky(cov: Sequence[Sequence]) -> list:
    """Rows of the lower-triangular L with L L^T = cov, per lane; PSD-safe (negative pivots -> 0)."""
    n = len(cov)
    L = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = cov[i][j]
            for kk in range(j):
                s = s - L[i][kk] * L[j][kk]
            if i == j:
                L[i][i] = dr.sqrt(dr.maximum(s, 0.0)) if not isinstance(s, (int, float)) else math.sqrt(max(s, 0.0))
            else:
                d = L[j][j]
                if isinstance(d, (int, float)) and d == 0.0:
                    L[i][j] = 0.0
                else:
                    L[i][j] = dr.select(d > 1e-30, s / dr.maximum(d, 1e-30), 0.0) \
                        if not isinstance(d, (int, float)) else s / d
    return [None if all(isinstance(x, (int, float)) and x == 0.0 for x in row) else row for row in L]


def float_type(means: Sequence, factor: Sequence | None = None) -> type:
    """The Dr.Jit Float type of the inputs (the LLVM AD Float when all are Python numbers)."""
    for x in list(means) + [v for r in (factor or []) if r for v in r]:
        if dr.is_array_v(x):
            return dr.float32_array_t(type(x)) if hasattr(dr, "float32_array_t") else type(x)
    from drjit.llvm.ad import Float
    return Float


def pack(channels: list) -> Any:
    """One output channel as is; three as the channels' Array3f (a tuple for Python numbers)."""
    if len(channels) == 1:
        return channels[0]
    for c in channels:
        if dr.is_array_v(c):
            mod = sys.modules[type(c).__module__]
            return mod.Array3f(*channels)
    return tuple(channels)
