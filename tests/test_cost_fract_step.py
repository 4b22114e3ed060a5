"""The square wave fract_step's window form from the nearest edge alone (one CDF instead of
five) where the other edges lie NEAR_SIGMAS sigma away: against the sum over every edge, at
means on and next to the edges, and as a branch of its own in the kernel (no timings)."""

from __future__ import annotations

import drjit as dr
import numpy as np
import pytest

from conftest import Float
from mi_bandlimit.kernels import KERNELS
from mi_bandlimit.rules import periodic as RP

GAUSS = KERNELS["gaussian"]


def _every_edge(mu, s, c):
    """P(c-1 <= Y < 0) + P(c <= Y < 1) + P(Y >= 1 + c) in the local frame (the window sum)."""
    r = mu - dr.floor(mu)
    inv = 1.0 / s
    G = lambda x: GAUSS.cdf_moments((x - r) * inv, 0)[0]   # noqa: E731
    return (G(0.0) - G(c - 1.0)) + (G(1.0) - G(c)) + (1.0 - G(1.0 + c))


def _lanes(c, n=6000, seed=4):
    rng = np.random.default_rng(seed)
    lim = min(c, 1.0 - c) / (2.0 * RP.NEAR_SIGMAS)     # the nearest form holds for every mean
    mu = rng.uniform(-3.0, 3.0, n)
    k = rng.integers(-3, 3, n)
    edges = np.concatenate([k[: n // 4] + c, k[n // 4: n // 2] + 0.0])          # on an edge
    mu[: n // 2] = edges + rng.choice([0.0, 1e-7, -1e-7, -1e-9], n // 2)        # and next to it
    s = lim * rng.uniform(0.001, 0.999, n)
    return Float(mu.astype(np.float32)), Float(s.astype(np.float32))


@pytest.mark.parametrize("c", [0.5, 0.3, 0.85])
def test_nearest_edge_matches_every_edge(c):
    mu, s = _lanes(c)
    r = mu - dr.floor(mu)
    near = np.array(RP.square_wave_nearest_edge(GAUSS, r, 1.0 / s, c), np.float64)
    every = np.array(_every_edge(mu, s, c), np.float64)
    assert np.ptp(every) > 0.9                              # lanes on both sides and on the edges
    assert np.max(np.abs(near - every)) <= 1e-6


@pytest.mark.parametrize("c", [0.5, 0.3])
def test_rule_equals_the_per_lane_select_at_every_sigma(c, monkeypatch):
    rng = np.random.default_rng(5)
    mu = Float(rng.uniform(-3.0, 3.0, 4000).astype(np.float32))
    s = Float(np.exp(rng.uniform(np.log(1e-4), np.log(0.6), 4000)).astype(np.float32))
    m, v = RP._fract_step(GAUSS, mu, s * s, (c, True))
    branch = RP.choose
    monkeypatch.setattr(RP, "choose", lambda small, a, b, like=(): branch(small, a, b))  # both, selected
    m_ref, v_ref = RP._fract_step(GAUSS, mu, s * s, (c, True))
    np.testing.assert_allclose(np.array(m), np.array(m_ref), atol=1e-6)
    np.testing.assert_allclose(np.array(v), np.array(v_ref), atol=1e-6)
    every = np.array(_every_edge(mu, dr.minimum(s, RP.SMALL_SIGMA), c))
    small = np.array(s) < RP.SMALL_SIGMA
    assert np.max(np.abs(np.array(m) - every)[small]) <= 1e-6


def test_the_nearest_edge_is_a_branch_of_its_own():
    """Two nested branches (the window against the Fourier form, the nearest edge against every
    edge): each side guarded by a reduction over the packet's lanes."""
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        mu = dr.arange(Float, 64) * 0.013
        var = dr.arange(Float, 64) * 1e-4
        dr.eval(mu, var)
        dr.kernel_history()
        m, _ = RP._fract_step(GAUSS, mu, var, (0.5, True))
        dr.eval(m)
        irs = [k.get("ir", "") for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
        ir = "\n".join(x.getvalue() if hasattr(x, "getvalue") else str(x) for x in irs)
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    if "reduce.or" not in ir:
        pytest.skip("this Dr.Jit build records no kernel IR")
    assert ir.count("reduce.or") >= 4
