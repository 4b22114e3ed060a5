"""The Gabor rule's skip of far cells: what it leaves out is below its bound, and it leaves out
a good share of the summed cells for small footprints (no timing: counts and values)."""

from __future__ import annotations

import dataclasses

import drjit as dr
import numpy as np
from drjit.llvm.ad import Float

from mi_bandlimit.kernels import GAUSSIAN
from mi_bandlimit.rv import RV
from mi_bandlimit.shaders import noise

PARAMS = noise.GABOR_DEFAULTS
LAYOUT = noise.gabor_layout(PARAMS).widened()


def _footprints(seed: int, n: int = 2000, smax: float = 20.0):
    rng = np.random.default_rng(seed)
    s1, s2 = rng.uniform(0.0, smax, n) ** 2, rng.uniform(0.0, smax, n) ** 2
    rho = rng.uniform(-0.95, 0.95, n)
    return s1, rho * np.sqrt(s1 * s2), s2


def test_a_far_kernel_adds_less_than_the_skip_bound():
    """At displacements just past the reach, every term the rule sums per impulse is below the bound."""
    s11, s12, s22 = (Float(x) for x in _footprints(0))
    L = LAYOUT
    far = noise._far_cells(L, noise._Filter(L.alpha, L.wx, L.wy, s11, s12, s22), s11, s12, s22)
    rng = np.random.default_rng(1)
    angle = Float(rng.uniform(0, 2 * np.pi, dr.width(s11)))
    lo, hi = Float(0.0), Float(400.0)          # bisect |m| to the reach along a random direction
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        f = far(mid * dr.cos(angle), mid * dr.sin(angle))
        lo, hi = dr.select(f, lo, mid), dr.select(f, mid, hi)
    r = hi * 1.0001
    dx, dy = r * dr.cos(angle), r * dr.sin(angle)
    assert np.all(np.array(far(dx, dy)))
    f1 = noise._Filter(L.alpha, L.wx, L.wy, s11, s12, s22)
    f2 = noise._Filter(2 * L.alpha, 2 * L.wx, 2 * L.wy, s11, s12, s22)
    f20 = noise._Filter(2 * L.alpha, 0.0, 0.0, s11, s12, s22)
    m, gx, gy = (np.abs(np.array(x)) for x in f1.mean_grad(dx, dy))
    bound = L.rule_skip
    assert m.max() <= bound * 1.001
    assert np.array(f20.mean(dx, dy)).max() <= bound * 1.001
    assert np.abs(np.array(f2.mean(dx, dy))).max() <= bound * 1.001
    assert np.hypot(gx, gy).max() <= 2.0 * bound       # |alpha D^-1 m| + |D^-1 w| < 2 here
    # the bound is not loose: near the reach the mean's envelope comes within 10x of it somewhere
    assert (np.array(f1.peak * f1.envelope(dx, dy))).max() > bound / 10


def _rule(layout):
    return noise._noise_rule(lambda params: layout)


def test_skipping_changes_the_rule_by_less_than_its_bound():
    """Lookups along a row (a render's packets), footprints small to large: the rule with the skip
    against the rule summing every cell."""
    xs = np.linspace(-60.0, 60.0, 4096)
    full = dataclasses.replace(LAYOUT, rule_skip=0.0)
    for s in (0.05, 1.0, 5.0, 20.0):
        args = [RV(Float(xs), Float(np.full_like(xs, s * s))),
                RV(Float(0.3 * xs + 7.0), Float(np.full_like(xs, 4 * s * s)))]
        cov = Float(np.full_like(xs, 0.5 * s * 2 * s))
        m_skip, v_skip = (np.array(x, np.float64) for x in _rule(LAYOUT)(GAUSSIAN, args, cov, PARAMS))
        m_full, v_full = (np.array(x, np.float64) for x in _rule(full)(GAUSSIAN, args, cov, PARAMS))
        assert np.std(m_full) > 1e-3 or s == 20.0
        # at most ~96 impulses of far cells, each below rule_skip (times K norm) in the mean
        scale = LAYOUT.K * LAYOUT.norm * LAYOUT.rule_skip
        assert np.abs(m_skip - m_full).max() < 20 * scale, s
        assert np.abs(v_skip - v_full).max() < 1e-4 + 1e-3 * v_full.max(), s


def test_small_footprints_skip_most_of_the_outer_cells():
    """Per lane, the cells the rule still evaluates (counted by a contribution of 1 per impulse)."""
    xs = np.linspace(-60.0, 60.0, 1024)
    L = LAYOUT
    total = len(L.offsets) ** 2 * L.per_cell
    for s, most in ((0.05, 0.75), (1.0, 0.8)):
        s11 = Float(np.full_like(xs, s * s))
        f1 = noise._Filter(L.alpha, L.wx, L.wy, s11, 0.0, s11)
        far = noise._far_cells(L, f1, s11, 0.0, s11)
        ones = lambda dx, dy, w: (dr.ones(Float, dr.width(dx)),)
        (count,) = noise._impulse_sum(L, Float(xs), Float(0.5 * xs), ones, 1, far)
        count = np.array(count)
        assert count.min() > 0 and count.max() <= total
        assert count.mean() < most * total, (s, count.mean() / total)
