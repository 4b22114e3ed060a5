"""A select of one phase between functions of another (periodic/select_phase.py; bricks'
vertical mortar): detection and the Gaussian mean / variance against Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float, without_family
from mi_bandlimit import ops as o, shaders
from mi_bandlimit.periodic.select_phase import SelectPhaseFamily


def _mortar(x, y):
    odd = o.heaviside(o.fract(y / 10.0) - 0.5)
    x_in = o.select(odd, o.fract(x / 20.0), o.fract(x / 20.0 + 0.5)) * 20.0
    return o.less_equal(x_in, 0.5)


def _mortar_np(x, y):
    odd = np.mod(y / 10.0, 1.0) > 0.5
    x_in = np.where(odd, np.mod(x / 20.0, 1.0), np.mod(x / 20.0 + 0.5, 1.0)) * 20.0
    return (x_in <= 0.5).astype(float)


def _evaluate(mx, my, sx, sy, rho, family: bool):
    with without_family(SelectPhaseFamily.name, off=not family):
        sp = mb.smooth(_mortar)
    z = 0.0 * mx
    fac = [[Float(sx + z), Float(z)], [Float(rho * sy + z), Float(np.sqrt(1 - rho * rho) * sy + z)]]
    (mean, var), = sp.evaluate([Float(mx), Float(my)], fac)
    return sp, np.asarray(mean, np.float64), np.asarray(var, np.float64)


def test_found_on_bricks():
    fn = shaders.get("bricks")
    sp = mb.smooth(fn, shapes=shaders.shapes_for(fn))
    # the colour's three select trees read the vertical mortar's phases, not its select
    assert [r.family for r in sp.plan.regions.values()] == ["select_tree"] * 3 + ["select_phase"]


@pytest.mark.parametrize("sx,sy,rho", [(0.3, 0.6, 0.8), (0.1, 0.5, 0.95), (3.0, 3.0, 0.5), (0.3, 0.3, 0.0)])
def test_moments_match_monte_carlo_across_row_boundaries(sx, sy, rho):
    """Means near the row boundaries (v = 5 mod 10) and the mortar: within 5e-3 of Monte Carlo
    (2e5 samples, noise <= 1.1e-3) in mean and variance; the per-node select rule, which takes
    the row parity independent of the mortar, is off by more than 0.05 where rho >= 0.8."""
    rng = np.random.default_rng(1)
    n = 40
    mx = rng.uniform(-1, 1, n) + 20 * rng.integers(0, 3, n) + rng.choice([0.0, 10.0], n)
    my = rng.uniform(-1.5, 1.5, n) + 5 + 10 * rng.integers(0, 3, n)
    sp, mean, var = _evaluate(mx, my, sx, sy, rho, True)
    assert [r.family for r in sp.plan.regions.values()] == ["select_phase"]
    w1, w2 = rng.standard_normal((2, 200000))
    vals = [_mortar_np(mx[i] + sx * w1, my[i] + sy * (rho * w1 + np.sqrt(1 - rho * rho) * w2)) for i in range(n)]
    ref, ref_var = np.array([v.mean() for v in vals]), np.array([v.var() for v in vals])
    assert np.max(np.abs(mean - ref)) < 5e-3 and np.max(np.abs(var - ref_var)) < 5e-3
    if rho >= 0.8:
        _, before, _ = _evaluate(mx, my, sx, sy, rho, False)
        assert np.max(np.abs(before - ref)) > 0.05


def test_a_condition_with_more_than_two_values_is_not_collapsed():
    def fn(x, y):
        return o.select(o.fract(y / 10.0), o.fract(x / 20.0), o.fract(x / 20.0 + 0.5))
    assert not mb.smooth(fn).plan.regions
