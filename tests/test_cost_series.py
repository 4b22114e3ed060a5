"""The periodic regions' local form (periodic/series.py) skips, per SIMD packet, the normal CDF
of a piece boundary that lies beyond WINDOW sigmas of every lane: the bound on what it leaves
out, and the local moments against the same form with every boundary's CDF computed."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest

from conftest import Float
from mi_bandlimit.kernels import KERNELS, normal_pdf_cdf
from mi_bandlimit.periodic import series

GAUSS = KERNELS["gaussian"]


def test_a_far_boundary_leaves_out_less_than_its_bound():
    """Beyond WINDOW sigmas phi(w) and Phi(w)'s distance to its step are below 2.7e-10 (float64),
    and ``boundary`` gives exactly (0, step) there and the full (phi, Phi) inside."""
    w64 = np.concatenate([np.linspace(-40.0, 40.0, 8001), [series.WINDOW, -series.WINDOW]])
    phi = np.exp(-0.5 * w64 * w64) / math.sqrt(2.0 * math.pi)
    Phi = 0.5 * np.vectorize(math.erfc)(-w64 / math.sqrt(2.0))
    far = np.abs(w64) >= series.WINDOW
    assert np.max(phi[far]) <= 2.7e-10
    assert np.max(np.abs(Phi - (w64 > 0))[far]) <= 2.7e-10
    w = Float(w64.astype(np.float32))
    got = [np.array(x, np.float64) for x in series.boundary(w)]
    full = [np.array(x, np.float64) for x in normal_pdf_cdf(w)]
    wf = np.array(w, np.float64)
    far32 = np.abs(wf) >= series.WINDOW
    assert np.all(got[0][far32] == 0.0) and np.all(got[1][far32] == (wf[far32] > 0))
    np.testing.assert_array_equal(got[0][~far32], full[0][~far32])
    np.testing.assert_array_equal(got[1][~far32], full[1][~far32])
    Phi32 = 0.5 * np.vectorize(math.erfc)(-wf / math.sqrt(2.0))     # at the float32 lanes
    assert np.max(np.abs(got[1] - Phi32)) <= 3e-7      # A&S 7.1.26 (1.5e-7) and float32 inside, the bound outside


def _zigzag_like():
    """Four pieces, two of degree 6 (1 - 0.7 (1/2 + 1/2 cos 2 pi x) where sin(4 pi x) > 0):
    zigzag's colour product, nine boundaries over the two wraps."""
    def h(x):
        on = np.mod(x, 0.5) < 0.25
        return np.where(on, 1.0 - 0.7 * (0.5 + 0.5 * np.cos(2.0 * np.pi * x)), 0.0)
    return series.build_function(h, [0.0, 0.25, 0.5, 0.75, 1.0])


@pytest.mark.parametrize("slope", [False, True])
def test_local_moments_match_every_boundary(monkeypatch, slope):
    pf = _zigzag_like()
    rng = np.random.default_rng(7)
    n = 20000
    r = rng.uniform(-0.5, 0.5, n)
    r[: n // 4] = rng.choice([-0.5, -0.25, 0.0, 0.25, 0.5], n // 4) + rng.choice([0.0, 1e-6, -1e-6], n // 4)
    s = np.exp(rng.uniform(np.log(1e-5), np.log(series.S0_GAUSS), n))
    rr, ss = Float(r.astype(np.float32)), Float(s.astype(np.float32))
    got = [np.array(x, np.float64) for x in series._gauss_local(pf, GAUSS, rr, ss, slope)]
    monkeypatch.setattr(series, "boundary", normal_pdf_cdf)              # every CDF computed
    ref = [np.array(x, np.float64) for x in series._gauss_local(pf, GAUSS, rr, ss, slope)]
    assert np.ptp(ref[0]) > 0.5                               # lanes in the pieces and on the jumps
    np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-8)
    if slope:       # the slope divides by sigma: compare relative to its size
        np.testing.assert_allclose(got[2], ref[2], rtol=0, atol=1e-8 * (1.0 + np.max(np.abs(ref[2]))))


def test_most_boundaries_are_far_at_small_sigma():
    """What the cut is for: at sigma 0.01 a lane is within WINDOW sigmas of one boundary of the
    nine at most, so a coherent packet computes one or two CDFs."""
    pf = _zigzag_like()
    edges = sorted({round(k + p.a, 12) for k in (-1.0, 0.0) for p in pf.pieces} | {1.0})
    r = np.linspace(-0.5, 0.5, 1001)[:, None]
    near = np.abs(np.array(edges)[None, :] - r) < series.WINDOW * 0.01
    assert len(edges) == 9 and near.sum(axis=1).max() <= 1


def test_the_boundary_is_a_branch_of_its_own():
    """Each boundary's CDF sits behind a packet-wide reduction in the kernel's IR."""
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        w = dr.arange(Float, 64) * 0.3 - 9.0
        dr.eval(w)
        dr.kernel_history()
        phi, Phi = series.boundary(w)
        dr.eval(phi, Phi)
        irs = [k.get("ir", "") for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
        ir = "\n".join(x.getvalue() if hasattr(x, "getvalue") else str(x) for x in irs)
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    if not ir:
        pytest.skip("this Dr.Jit build records no kernel IR")
    assert "reduce.or" in ir


@pytest.mark.parametrize("slope", [False, True])
def test_a_piece_beyond_the_window_is_skipped_without_changing_the_moments(monkeypatch, slope):
    """A packet skips the moment recursion of a non-constant piece that lies beyond WINDOW sigmas
    of all its lanes: the local moments equal those with every piece's recursion run (1e-9), and
    at sigma <= 0.01 most (piece, wrap) pairs lie beyond the window of a lane."""
    pf = _zigzag_like()
    rng = np.random.default_rng(11)
    n = 20000
    r = rng.uniform(-0.5, 0.5, n)
    s = np.exp(rng.uniform(np.log(1e-5), np.log(series.S0_GAUSS), n))
    rr, ss = Float(r.astype(np.float32)), Float(s.astype(np.float32))
    got = [np.array(x, np.float64) for x in series._gauss_local(pf, GAUSS, rr, ss, slope)]
    monkeypatch.setattr(series, "_near_piece",
                        lambda p, q, m, s, lo, hi, ends, inv: series._piece_moments(p, q, m, s, ends, inv))
    ref = [np.array(x, np.float64) for x in series._gauss_local(pf, GAUSS, rr, ss, slope)]
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * (1.0 + np.max(np.abs(b))))
    small = s <= 0.01
    far = 0
    for k in (-1.0, 0.0):
        for p in pf.pieces:
            if len(p.coef) > 1:
                lo, hi = (k + p.a - r) / s, (k + p.b - r) / s
                far += np.sum(~((hi > -series.WINDOW) & (lo < series.WINDOW)) & small)
    assert far > 0.7 * 4 * small.sum()          # 4 non-constant (piece, wrap) pairs per lane
