"""Two nested selects with one constant branch (periodic/select_tree.py; bricks' mortar over the
brick colour): detection and the Gaussian mean / variance against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float, without_family
from mi_bandlimit import ops as o, shaders
from mi_bandlimit.periodic.select_tree import SelectTreeFamily

K = 0.7


def _tree(x, y, z):
    odd = o.heaviside(o.fract(y / 10.0) - 0.5)
    x_in = o.select(odd, o.fract(x / 20.0), o.fract(x / 20.0 + 0.5)) * 20.0
    y_in = o.fract(y / 5.0) * 5.0
    return o.select(o.less_equal(y_in, 0.5), K, o.select(o.less_equal(x_in, 0.5), K, 0.2 + 0.1 * z))


def _tree_np(x, y, z):
    odd = np.mod(y / 10.0, 1.0) > 0.5
    x_in = np.where(odd, np.mod(x / 20.0, 1.0), np.mod(x / 20.0 + 0.5, 1.0)) * 20.0
    y_in = np.mod(y / 5.0, 1.0) * 5.0
    return np.where(y_in <= 0.5, K, np.where(x_in <= 0.5, K, 0.2 + 0.1 * z))


def _evaluate(mx, my, sx, sy, rho, sz, family: bool):
    with without_family(SelectTreeFamily.name, off=not family):
        sp = mb.smooth(_tree)
    z = 0.0 * mx
    fac = [[Float(sx + z), Float(z), Float(z)],
           [Float(rho * sy + z), Float(np.sqrt(1 - rho * rho) * sy + z), Float(z)],
           [Float(z), Float(z), Float(sz + z)]]
    (mean, var), = sp.evaluate([Float(mx), Float(my), Float(0.5 + z)], fac)
    return sp, np.asarray(mean, np.float64), np.asarray(var, np.float64)


def test_found_on_bricks_once_per_channel():
    fn = shaders.get("bricks")
    sp = mb.smooth(fn, shapes=shaders.shapes_for(fn))
    assert [r.family for r in sp.plan.regions.values()].count("select_tree") == 3


def _errors(sx, sy, rho):
    """Largest |mean - MC|, |var - MC| of the region and of the per-node selects, at means next
    to the horizontal mortar band (v = 0 mod 5, where the row parity flips) and the vertical
    mortar (2e5 Monte Carlo samples, noise <= 1e-3)."""
    rng = np.random.default_rng(2)
    n = 40
    mx = rng.uniform(-1.5, 1.5, n) + 20 * rng.integers(0, 3, n) + rng.choice([0.0, 10.0], n)
    my = rng.uniform(-1.5, 2.0, n) + 5 * rng.integers(0, 4, n)
    sz = 0.5
    sp, mean, var = _evaluate(mx, my, sx, sy, rho, sz, True)
    assert "select_tree" in [r.family for r in sp.plan.regions.values()]
    w1, w2, w3 = rng.standard_normal((3, 200000))
    vals = [_tree_np(mx[i] + sx * w1, my[i] + sy * (rho * w1 + np.sqrt(1 - rho * rho) * w2), 0.5 + sz * w3)
            for i in range(n)]
    ref, ref_var = np.array([v.mean() for v in vals]), np.array([v.var() for v in vals])
    _, before, before_var = _evaluate(mx, my, sx, sy, rho, sz, False)
    return (np.max(np.abs(mean - ref)), np.max(np.abs(var - ref_var)),
            np.max(np.abs(before - ref)), np.max(np.abs(before_var - ref_var)))


@pytest.mark.parametrize("sx,sy,rho", [(0.3, 0.6, 0.8), (0.1, 0.5, 0.95), (0.2, 1.0, 0.0), (3.0, 3.0, 0.5)])
def test_moments_match_monte_carlo_at_the_mortar_band(sx, sy, rho):
    """Within 5e-3 of Monte Carlo in mean and variance; the per-node selects, which take the
    band independent of the vertical mortar (the parity), are off by more than 0.02 in the mean
    for footprints below a period."""
    mean_err, var_err, before_err, _ = _errors(sx, sy, rho)
    assert mean_err < 5e-3 and var_err < 5e-3
    if sx < 1.0:
        assert before_err > 0.02


def test_a_thin_u_footprint_with_a_wide_v_one_is_no_worse_than_the_selects():
    """sd(v) 0.2 row periods takes the two-phase Fourier form, whose |k| <= 8 truncation
    misses the 0.025-period mortar at sd(u) 0.025 period: 0.019 against the per-node 0.028
    (a known limit, docs/periodic.md)."""
    mean_err, var_err, before_err, before_var_err = _errors(0.5, 2.0, -0.7)
    assert mean_err < 0.8 * before_err and var_err < before_var_err
