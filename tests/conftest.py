"""Shared fixtures and the float64 reference convolutions of the smoothing-core tests.

The reference (``expect1`` / ``expect2``) is the package's float64 oracle,
:mod:`mi_bandlimit.oracle`: numerical convolution of an op's plain function with a
unit-variance kernel, by composite Gauss-Legendre quadrature cut at the kernel's kinks and the
function's break points.
"""

from __future__ import annotations

import contextlib
import os
from typing import Sequence

import numpy as np
import pytest

import mi_bandlimit as mb  # first: it picks the libLLVM before drjit is imported
from drjit.llvm.ad import Array3f, Float  # noqa: E402,F401  (re-exported for the tests)
from mi_bandlimit.oracle import expect1, expect2, kernel_pdf, kernel_support  # noqa: E402,F401

KERNEL_NAMES = ("gaussian", "box", "tent")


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


@contextlib.contextmanager
def without_family(name: str, off: bool = True):
    """The rule family ``name`` unregistered inside the block (when ``off``), restored after: the
    rules a program gets without it, for comparison."""
    from mi_bandlimit.families import family, register_family, unregister_family
    fam = family(name) if off else None
    if fam is not None:
        unregister_family(name)
    try:
        yield
    finally:
        if fam is not None:
            register_family(fam)


def kernel_ir(make) -> str:
    """The LLVM IR of the Dr.Jit kernels that evaluate ``make()`` (an array or a sequence of
    arrays), '' where this Dr.Jit build records none."""
    import drjit as dr
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        out = make()
        dr.eval(*(out if isinstance(out, (list, tuple)) else [out]))
        irs = [k.get("ir", "") for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    return "\n".join(x.getvalue() if hasattr(x, "getvalue") else str(x) for x in irs)
