"""Regions of one perturbed phase at integer multiples (periodic/jacobi_product.py ``one_phase``):
zigzag's m = H(sin a) (phase a / 2 pi) refitted onto its colour product's a / 4 pi, both in one
group (one branch, one local form); against float64 Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit.periodic import jacobi


def _colour(x, y, w):
    """zigzag's colour channels R (= G) and B: w m (1 - 0.7 k) and w m, m and k of a = x + 0.8 sin y."""
    a = x + 0.8 * o.sin(y)
    m = o.heaviside(o.sin(a))
    r = (w * m) * (1.0 - 0.7 * (0.5 + 0.5 * o.cos(a * 0.5)))
    return r, r, w * m


def _colour_np(x, y, w):
    a = x + 0.8 * np.sin(y)
    m = (np.sin(a) > 0).astype(float)
    return np.stack([w * m * (1.0 - 0.7 * (0.5 + 0.5 * np.cos(a / 2))), w * m], 1)


def _groups(sp):
    return [r.data[2][0] for r in sp.plan.regions.values() if isinstance(r.data, tuple)]


def test_multiples_of_one_phase_share_one_group():
    sp = mb.smooth(_colour)
    groups = _groups(sp)
    assert len(groups) == 2 and groups[0] == groups[1] and len(groups[0]) == 2
    (_, a), (_, b) = groups[0]
    assert a.phase == b.phase and a.switch == b.switch


def test_one_group_costs_less(monkeypatch):
    merged = mb.smooth(_colour).kernel_ops()
    monkeypatch.setattr(jacobi, "_BUILDS", {})
    monkeypatch.setattr(jacobi, "one_phase", lambda program, entries: [e[:4] for e in entries])
    alone = mb.smooth(_colour)
    first, second = _groups(alone)
    assert len(first) == len(second) == 1 and first != second      # each region its own group
    assert merged < 0.9 * alone.kernel_ops()


@pytest.mark.parametrize("s", [0.05, 0.3, 0.8, 2.0])     # a's sd: local form (mixture) to series
def test_refitted_regions_match_monte_carlo(s):
    sp = mb.smooth(_colour)
    rng = np.random.default_rng(5)
    n = 8
    mx, my, mw = rng.uniform(0, 12, n), rng.uniform(0, 7, n), rng.uniform(0.5, 1.0, n)
    rho, z = 0.6, np.zeros(n)
    fac = [[Float(s + z), Float(z), Float(z)], [Float(rho * s + z), Float(0.8 * s + z), Float(z)],
           [Float(z), Float(z), Float(0.1 + z)]]
    out = sp.evaluate([Float(mx), Float(my), Float(mw)], fac)
    mean = np.stack([np.asarray(out[0][0], float), np.asarray(out[2][0], float)], 1)
    for i in range(n):
        w1, w2, w3 = rng.standard_normal((3, 200000))
        ref = _colour_np(mx[i] + s * w1, my[i] + s * (rho * w1 + 0.8 * w2), mw[i] + 0.1 * w3).mean(0)
        assert np.max(np.abs(mean[i] - ref)) < 6e-3, (s, i, mean[i], ref)


def test_a_region_left_to_other_rules_is_not_merged():
    """With the product's root on another rule, m keeps its own phase and switch (the merge is
    redone for the regions the choices leave to this family)."""
    merged = mb.smooth(_colour)
    product = next(r.root for r in merged.plan.regions.values() if r.data[1] is not None)
    alone = mb.smooth(_colour, rule={f"n{product}": "dorn"})
    (group,) = _groups(alone)
    (_, jf), = group
    assert jf.switch == 0.08 and abs(jf.phase.b - 0.8 / (2 * np.pi)) < 1e-9
