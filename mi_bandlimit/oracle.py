"""Float64 numerical convolution: the reference every smoothing rule is checked against.

E[f(X)] and E[f(X)^2] for X = mu + s W, W a unit-variance kernel of
:mod:`mi_bandlimit.kernels`, by composite Gauss-Legendre quadrature in float64: the kernel's
support is cut at the kernel's own kinks and at the function's break points (jumps and kinks,
passed by the caller), and every piece is at most 1/4 wide both in kernel units and in x, so
each piece is smooth and 16 nodes integrate it to float64 precision. The Gaussian is cut at
+-16 sigma (tail mass 1e-57; x^100 still peaks inside).
"""

from __future__ import annotations

import math
from typing import Callable, Iterable, Sequence

import numpy as np

from .kernels import Kernel, get_kernel

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


def kernel_pdf(kernel: str | Kernel, w: np.ndarray) -> np.ndarray:
    """Density of the unit-variance kernel variable W (float64)."""
    return get_kernel(kernel).pdf_numpy(np.asarray(w, dtype=np.float64))


def kernel_support(kernel: str | Kernel) -> tuple[float, float]:
    """Support of W (the Gaussian cut at 16)."""
    return tuple(get_kernel(kernel).support)


def _nodes(lo: float, hi: float, cuts: Iterable[float], max_len: float):
    """Gauss-Legendre nodes and weights on [lo, hi], split at ``cuts`` and into pieces <= max_len."""
    edges = sorted({lo, hi, *[c for c in cuts if lo < c < hi]})
    xs, ws = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        n = max(1, int(math.ceil((b - a) / max_len)))
        e = np.linspace(a, b, n + 1)
        mid = 0.5 * (e[1:] + e[:-1])[:, None]
        half = 0.5 * (e[1:] - e[:-1])[:, None]
        xs.append((mid + half * _GL_X[None, :]).ravel())
        ws.append((half * _GL_W[None, :]).ravel())
    return np.concatenate(xs), np.concatenate(ws)


def kernel_nodes(kernel: str | Kernel, mu: float, s: float, breaks: Sequence[float] = (),
                 trunc: float | None = None, x_len: float = 0.25, w_len: float = 0.25):
    """Nodes w and weights (density included) of the float64 rule for X = mu + s W."""
    k = get_kernel(kernel)
    lo, hi = k.support
    if trunc is not None:
        lo, hi = max(lo, -trunc), min(hi, trunc)
    cuts = list(k.kinks)
    if s > 0:
        cuts += [(b - mu) / s for b in breaks]
        max_len = min(w_len, x_len / s)
    else:
        max_len = w_len
    w, wt = _nodes(lo, hi, cuts, max_len)
    wt = wt * k.pdf_numpy(w)
    return w, wt / wt.sum() if trunc is not None else wt


def expect1(f: Callable[[np.ndarray], np.ndarray], mu: float, s: float, kernel: str | Kernel,
            breaks: Sequence[float] = (), trunc: float | None = None) -> tuple[float, float]:
    """(E[f(X)], E[f(X)^2]) for X = mu + s W, W the unit-variance ``kernel`` variable (float64).

    ``breaks``: x where f jumps or has a kink; ``trunc``: cut W at +-trunc and renormalise (for
    a Gaussian near a singularity, where the full convolution does not exist).
    """
    if s == 0:
        v = float(f(np.array([mu]))[0])
        return v, v * v
    w, wt = kernel_nodes(kernel, mu, s, breaks, trunc)
    fx = f(mu + s * w)
    return float(np.sum(wt * fx)), float(np.sum(wt * fx * fx))


def expect2(f: Callable[[np.ndarray, np.ndarray], np.ndarray], mu1: float, s1: float, mu2: float,
            s2: float, kernel: str | Kernel, breaks2: Callable[[float], Sequence[float]] | None = None,
            breaks1: Sequence[float] = ()) -> tuple[float, float]:
    """(E f, E f^2) for independent X1 = mu1 + s1 W1, X2 = mu2 + s2 W2 (float64, nested quadrature).

    ``breaks1``: break points of f in x1; ``breaks2(x1)``: break points in x2 for a given x1
    (None: f is smooth in x2, and the product rule is evaluated in one go). A kernel of
    unbounded support is cut at +-9 (Gaussian tail 2e-19) and the pieces are 1/2 wide: 16 nodes
    still integrate them exactly.
    """
    trunc = 9.0 if math.isinf(get_kernel(kernel).half_width) else None
    w1, wt1 = kernel_nodes(kernel, mu1, s1, breaks1, trunc, x_len=0.5, w_len=0.5)
    x1 = mu1 + s1 * w1
    if breaks2 is None:
        w2, wt2 = kernel_nodes(kernel, mu2, s2, (), trunc, x_len=0.5, w_len=0.5)
        fx = f(x1[:, None], (mu2 + s2 * w2)[None, :])
        wt = wt1[:, None] * wt2[None, :]
        return float(np.sum(wt * fx)), float(np.sum(wt * fx * fx))
    m = sq = 0.0
    for a, p in zip(x1, wt1):
        w2, wt2 = kernel_nodes(kernel, mu2, s2, list(breaks2(a)), trunc, x_len=0.5, w_len=0.5)
        fx = f(np.full_like(w2, a), mu2 + s2 * w2)
        m += p * np.sum(wt2 * fx)
        sq += p * np.sum(wt2 * fx * fx)
    return float(m), float(sq)


def scaled_pdf(kernel: str | Kernel, y: np.ndarray, sigma: float) -> np.ndarray:
    """Density of ``sigma W`` at ``y`` (float64)."""
    return kernel_pdf(kernel, np.asarray(y, dtype=np.float64) / sigma) / sigma


def density_breaks(kernel: str | Kernel, mu: float, sigma: float) -> list[float]:
    """Where the density of X = mu + sigma W jumps or has a kink (its finite support ends and
    the kernel's kinks); empty for the Gaussian."""
    k = get_kernel(kernel)
    ends = [] if math.isinf(k.half_width) else list(k.support)
    return [mu + sigma * t for t in sorted(ends + list(k.kinks))]
