"""Shared fixtures and the float64 reference convolutions of the smoothing-core tests.

The reference is numerical convolution of an op's plain function with a unit-variance kernel
(gaussian N(0, 1), box U[-sqrt3, sqrt3], tent of half-width sqrt6), computed in float64 by
composite Gauss-Legendre quadrature: the kernel's support is cut at the kernel's own kinks and at
the function's break points (jumps and kinks, passed by the caller), and every piece is at most
1/4 wide both in kernel units and in x, so each piece is smooth and 16 nodes integrate it to
float64 precision. The Gaussian is cut at +-16 sigma (tail mass 1e-57; x^100 still peaks inside).
"""

from __future__ import annotations

import math
import os
from typing import Callable, Iterable, Sequence

import numpy as np
import pytest

import mi_bandlimit as mb  # first: it picks the libLLVM before drjit is imported
from drjit.llvm.ad import Array3f, Float  # noqa: E402,F401  (re-exported for the tests)

SQRT3 = math.sqrt(3.0)
SQRT6 = math.sqrt(6.0)
KERNEL_NAMES = ("gaussian", "box", "tent")

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


def kernel_pdf(kernel: str, w: np.ndarray) -> np.ndarray:
    """Density of the unit-variance kernel variable W."""
    if kernel == "gaussian":
        return np.exp(-0.5 * w * w) / math.sqrt(2.0 * math.pi)
    if kernel == "box":
        return np.where(np.abs(w) <= SQRT3, 1.0 / (2.0 * SQRT3), 0.0)
    if kernel == "tent":
        return np.maximum(1.0 - np.abs(w) / SQRT6, 0.0) / SQRT6
    raise ValueError(kernel)


def kernel_support(kernel: str) -> tuple[float, float]:
    """Support of W (the Gaussian cut at 10)."""
    h = {"gaussian": 16.0, "box": SQRT3, "tent": SQRT6}[kernel]
    return -h, h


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


def _w_nodes(kernel: str, mu: float, s: float, breaks: Sequence[float], trunc: float | None,
             x_len: float = 0.25, w_len: float = 0.25):
    lo, hi = kernel_support(kernel)
    if trunc is not None:
        lo, hi = max(lo, -trunc), min(hi, trunc)
    cuts = [0.0] if kernel == "tent" else []
    if s > 0:
        cuts += [(b - mu) / s for b in breaks]
        max_len = min(w_len, x_len / s)
    else:
        max_len = w_len
    w, wt = _nodes(lo, hi, cuts, max_len)
    wt = wt * kernel_pdf(kernel, w)
    return w, wt / wt.sum() if trunc is not None else wt


def expect1(f: Callable[[np.ndarray], np.ndarray], mu: float, s: float, kernel: str,
            breaks: Sequence[float] = (), trunc: float | None = None) -> tuple[float, float]:
    """(E[f(X)], E[f(X)^2]) for X = mu + s W, W the unit-variance ``kernel`` variable (float64).

    ``breaks``: x where f jumps or has a kink; ``trunc``: cut W at +-trunc and renormalise (for
    a Gaussian near a singularity, where the full convolution does not exist).
    """
    if s == 0:
        v = float(f(np.array([mu]))[0])
        return v, v * v
    w, wt = _w_nodes(kernel, mu, s, breaks, trunc)
    fx = f(mu + s * w)
    return float(np.sum(wt * fx)), float(np.sum(wt * fx * fx))


def expect2(f: Callable[[np.ndarray, np.ndarray], np.ndarray], mu1: float, s1: float, mu2: float,
            s2: float, kernel: str, breaks2: Callable[[float], Sequence[float]] | None = None,
            breaks1: Sequence[float] = ()) -> tuple[float, float]:
    """(E f, E f^2) for independent X1 = mu1 + s1 W1, X2 = mu2 + s2 W2 (float64, nested quadrature).

    ``breaks1``: break points of f in x1; ``breaks2(x1)``: break points in x2 for a given x1
    (None: f is smooth in x2, and the product rule is evaluated in one go). The Gaussian is cut
    at +-9 (tail 2e-19) and the pieces are 1/2 wide: 16 nodes still integrate them exactly.
    """
    trunc = 9.0 if kernel == "gaussian" else None
    w1, wt1 = _w_nodes(kernel, mu1, s1, breaks1, trunc, x_len=0.5, w_len=0.5)
    x1 = mu1 + s1 * w1
    if breaks2 is None:
        w2, wt2 = _w_nodes(kernel, mu2, s2, (), trunc, x_len=0.5, w_len=0.5)
        fx = f(x1[:, None], (mu2 + s2 * w2)[None, :])
        wt = wt1[:, None] * wt2[None, :]
        return float(np.sum(wt * fx)), float(np.sum(wt * fx * fx))
    m = sq = 0.0
    for a, p in zip(x1, wt1):
        w2, wt2 = _w_nodes(kernel, mu2, s2, list(breaks2(a)), trunc, x_len=0.5, w_len=0.5)
        fx = f(np.full_like(w2, a), mu2 + s2 * w2)
        m += p * np.sum(wt2 * fx)
        sq += p * np.sum(wt2 * fx * fx)
    return float(m), float(sq)


def stats(fn, rule, means: Sequence[np.ndarray], sigmas: Sequence[np.ndarray], **kw):
    """Smoothed (mean, var) of ``fn`` as float64 numpy arrays, the whole grid in one evaluation."""
    g = fn if isinstance(fn, mb.SmoothedProgram) else mb.smooth(fn, rule=rule, **kw)
    ms = [Float(np.asarray(m, dtype=np.float32)) for m in means]
    ss = [Float(np.asarray(s, dtype=np.float32)) if np.ndim(s) else float(s) for s in sigmas]
    mean, var = g.stats(*ms, sigma=tuple(ss))
    return np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64)


def grid(mus: Sequence[float], sigmas: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """All (mu, sigma) pairs as two flat float32-representable float64 arrays."""
    m, s = np.meshgrid(np.asarray(mus, dtype=np.float32), np.asarray(sigmas, dtype=np.float32),
                       indexing="ij")
    return m.ravel().astype(np.float64), s.ravel().astype(np.float64)


@pytest.fixture(scope="session")
def Float_t():
    """The Dr.Jit Float type the tests use (LLVM backend, AD-capable)."""
    return Float


# ---- measured errors, printed at the end of the run with ``pytest -v`` or MB_REPORT=1 ----------
MEASURED: dict[str, tuple[float, float]] = {}


def record(key: str, mean_err: float, var_err: float) -> None:
    """Keep the largest (mean, var) error seen under ``key`` for the summary table."""
    old = MEASURED.get(key, (0.0, 0.0))
    MEASURED[key] = (max(old[0], mean_err), max(old[1], var_err))


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not MEASURED or (config.getoption("verbose") <= 0 and not os.environ.get("MB_REPORT")):
        return
    tr = terminalreporter
    tr.section("smoothing rules: max error vs float64 convolution (relative to the value scale)")
    tr.write_line(f"{'case':34s} {'mean':>10s} {'variance':>10s}")
    for key in sorted(MEASURED):
        m, v = MEASURED[key]
        tr.write_line(f"{key:34s} {m:10.2e} {v:10.2e}")
