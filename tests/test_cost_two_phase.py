"""The two-phase region's local covariance from the nearest jump of each phase alone, against
the sum over every pair of jumps, where the other jumps lie NEAR_SIGMAS sigma away."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import Float
from mi_bandlimit.periodic import two_phase

CHECKER = [(0.0, 0.0, 2.0), (0.0, 0.5, -2.0), (0.5, 0.0, -2.0), (0.5, 0.5, 2.0)]
UNEVEN = [(0.1, 0.2, 0.7), (0.1, 0.5, -1.3), (0.4, 0.2, 0.25), (0.7, 0.5, 1.1), (0.4, 0.5, -0.6)]


def _lanes(jumps, scale: float, n: int = 4000, seed: int = 1):
    """Random means, correlations and sigmas up to ``scale`` times the nearest form's limit."""
    rng = np.random.default_rng(seed)
    gx = two_phase._nearest_gap(sorted({p for p, _, _ in jumps}))
    gy = two_phase._nearest_gap(sorted({q for _, q, _ in jumps}))
    lim = 1.0 / (2.0 * two_phase.NEAR_SIGMAS)
    f = lambda a: Float(np.asarray(a, np.float32))   # noqa: E731
    mx, my = f(rng.uniform(-0.5, 0.5, n)), f(rng.uniform(-0.5, 0.5, n))
    sx = f(scale * gx * lim * rng.uniform(0.01, 1.0, n))
    sy = f(scale * gy * lim * rng.uniform(0.01, 1.0, n))
    rho = f(rng.uniform(-two_phase.RHO_MAX, two_phase.RHO_MAX, n))
    return mx, my, sx, sy, rho


@pytest.mark.parametrize("jumps", [CHECKER, UNEVEN], ids=["checker", "uneven"])
def test_nearest_jumps_match_every_pair(jumps):
    lanes = _lanes(jumps, 0.999)
    near = np.array(two_phase._nearest_cov(jumps, *lanes), np.float64)
    every = np.array(two_phase._local_cov(jumps, *lanes), np.float64)
    assert np.max(np.abs(every)) > 0.05                 # the lanes do carry covariance
    assert np.max(np.abs(near - every)) <= 1e-6


@pytest.mark.parametrize("jumps", [CHECKER, UNEVEN], ids=["checker", "uneven"])
def test_jump_cov_picks_per_lane(jumps):
    """Inside the nearest form's regime and beyond it (up to the local form's S_LOCAL), the
    branch agrees with every pair; beyond it the nearest form alone would not."""
    lanes = _lanes(jumps, 2.5, seed=2)
    got = np.array(two_phase._jump_cov(jumps, *lanes), np.float64)
    every = np.array(two_phase._local_cov(jumps, *lanes), np.float64)
    near = np.array(two_phase._nearest_cov(jumps, *lanes), np.float64)
    assert np.max(np.abs(got - every)) <= 1e-6
    assert np.max(np.abs(near - every)) > 1e-4


def test_one_jump_near_is_decided_per_lane():
    """A mean on a checker jump with sigma above the gap-based limit (1/24) still has only that
    jump within 6 sigma; at the midpoint between two jumps both are within 6 sigma of 0.25."""
    m = Float(np.array([0.0, 0.0, 0.25, 0.25], np.float32))
    s = Float(np.array([0.06, 0.09, 0.03, 0.05], np.float32))
    got = np.array(two_phase._one_jump_near([0.0, 0.5], m, s))
    assert got.tolist() == [True, False, True, False]


def test_a_far_nearest_pair_skips_its_integral():
    """Lanes whose nearest pair has a jump 6 sigma away get exactly 0 (no Plackett integral),
    in a branch of their own (each side guarded by a reduction over the packet's lanes)."""
    import drjit as dr

    mx = Float(np.array([0.25, 0.25, 0.001, 0.0], np.float32))     # 0.25: 6.25 sigma from both jumps
    my = Float(np.array([0.0, 0.3, 0.001, 0.0], np.float32))
    s = Float(np.full(4, 0.04, np.float32))
    rho = Float(np.full(4, 0.5, np.float32))
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.eval(mx, my, s, rho)
        dr.kernel_history()
        got = two_phase._nearest_cov(CHECKER, mx, my, s, s, rho)
        dr.eval(got)
        irs = [k.get("ir", "") for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
        ir = "\n".join(x.getvalue() if hasattr(x, "getvalue") else str(x) for x in irs)
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    got = np.array(got)
    every = np.array(two_phase._local_cov(CHECKER, mx, my, s, s, rho))
    assert got[0] == 0.0 and got[1] == 0.0 and abs(got[3]) > 0.05
    assert np.max(np.abs(got - every)) <= 1e-6
    if "reduce.or" in ir:
        assert ir.count("reduce.or") >= 2
