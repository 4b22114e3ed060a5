"""Fire's select on a correlated condition (periodic/select_mix.py) and the regions of one
phase evaluated together (periodic/jacobi.py group_moments): against float64 Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit.shaders._util import selectc
from mi_bandlimit.shaders.paper import FIRE_PALETTE, _palette

PAL = np.array(FIRE_PALETTE, float)


def _palette_np(s):
    m = np.mod(s, 6.0)
    i = np.floor(m).astype(int)
    f = m - i
    return PAL[i] * (1 - f)[..., None] + PAL[(i + 1) % 6] * f[..., None]


def _phase(u, v):
    return 2.0 * o.sin(0.005 * u ** 2 + 0.3) + v + 56.5


def _fire_colour(u, v):
    """Fire's colour: both palettes and the condition read v, the palettes' phase also u."""
    s = _phase(u, v)
    return selectc(o.greater(o.sin(u + 0.8 * o.sin(v + 55.0)), 0.0), _palette(s), _palette(s + 1.5))


def _fire_colour_np(u, v):
    s = 2.0 * np.sin(0.005 * u ** 2 + 0.3) + v + 56.5
    pick = np.sin(u + 0.8 * np.sin(v + 55.0)) > 0.0
    return np.where(pick[:, None], _palette_np(s), _palette_np(s + 1.5))


def _rms_against_mc(sp, su, sv=0.2, n=200, samples=8000):
    rng = np.random.default_rng(11)
    mu, mv, z = rng.uniform(50, 150, n), rng.uniform(0, 6, n), np.zeros(n)
    out = sp.evaluate([Float(mu), Float(mv)], [[Float(su + z), Float(z)], [Float(z), Float(sv + z)]])
    mean = np.stack([np.asarray(c[0], float) for c in out], 1)
    err = []
    for i in range(n):
        w = rng.standard_normal((2, samples))
        err.append(mean[i] - _fire_colour_np(mu[i] + su * w[0], mv[i] + sv * w[1]).mean(0))
    return float(np.sqrt(np.mean(np.square(err))))


def test_fire_select_takes_the_correlation():
    """The mixture p E a + (1 - p) E b alone gives 0.034 and 0.092 RMS here (sd(u) 0.3 and 1, 200
    footprints; Monte Carlo noise ~0.004); with Cov(c, a - b) 0.016 and 0.072."""
    sp = mb.smooth(_fire_colour)
    selects = [r for r in sp.plan.regions.values() if r.members == frozenset({r.root})]
    assert len(selects) == 3 and all(sp.program.nodes[r.root].op == "select" for r in selects)
    assert _rms_against_mc(sp, 0.3) < 0.024
    assert _rms_against_mc(sp, 1.0) < 0.082


def test_second_order_covariance_lowers_the_error(monkeypatch):
    """1/2 <H_c, H_a - H_b> on top of G_c . G_D (select_mix.ORDER 2 against 1; the same footprints
    and samples): 0.0127 -> 0.0073 RMS at sd(u) 0.3, 0.0336 -> 0.0253 at 0.6 when measured."""
    from mi_bandlimit.periodic import jacobi
    rms = {}
    for order in (1, 2):
        monkeypatch.setattr(jacobi, "ORDER", order)
        sp = mb.smooth(_fire_colour)
        rms[order] = [_rms_against_mc(sp, su) for su in (0.3, 0.6)]
    assert rms[2][0] < 0.7 * rms[1][0] and rms[2][1] < 0.85 * rms[1][1], rms


def test_channels_of_one_phase_share_the_series():
    """A colour's three channels in one branch: well under three times one channel's ops."""
    one = mb.smooth(lambda u, v: _palette(_phase(u, v))[1])
    three = mb.smooth(lambda u, v: _palette(_phase(u, v)))
    assert [r.family for r in three.plan.regions.values()] == ["jacobi"] * 3
    assert three.kernel_ops() < 2.4 * one.kernel_ops()


def test_channels_of_one_phase_share_the_local_form():
    """The channels' local forms (one x, one mean and variance) as one: the pieces' boundary
    CDFs once for the three (op counts: 1.3x one channel's; 2.2x each in its own branch)."""
    one = mb.smooth(lambda u, v: _palette(_phase(u, v))[1])
    three = mb.smooth(lambda u, v: _palette(_phase(u, v)))
    assert three.kernel_ops() < 1.6 * one.kernel_ops()


def test_grouped_channels_equal_each_channel_alone():
    from mi_bandlimit.periodic import jacobi
    sp = mb.smooth(lambda u, v: _palette(_phase(u, v)))
    jfs = [r.data[0] for r in sp.plan.regions.values()]
    rng = np.random.default_rng(2)
    mx, my = Float(rng.uniform(0, 3, 64)), Float(rng.uniform(0, 7, 64))
    for sx in (0.01, 0.3):              # local form and series
        vx, vy, cxy = Float(sx * sx + 0 * mx), Float(4 * sx * sx + 0 * mx), Float(0.5 * sx * sx + 0 * mx)
        grouped = jacobi.group_moments(jfs, [0.1] * 3, mx, my, vx, vy, cxy, {})
        for jf, (m, v) in zip(jfs, grouped):
            m1, v1 = jacobi.moments(jf, mx, my, vx, vy, cxy, 0.1)
            assert np.allclose(np.asarray(m), np.asarray(m1), atol=1e-6)
            assert np.allclose(np.asarray(v), np.asarray(v1), atol=1e-6)


@pytest.mark.parametrize("su,sv,e", [(0.01, 0.2, 0.1), (0.3, 0.2, 0.05), (1.0, 0.2, 0.05), (1.0, 0.9, 0.05)])
def test_group_derivatives_match_differences_of_the_mean(su, sv, e):
    """``slopes=2``: the derivatives of a phase group's smoothed mean in (mX, mY), first and
    second, against central differences of the same mean (float32, steps of e sd), in
    standard units: the local form alone (su 0.01), its Gaussian mixture over Y (su 0.3, 1;
    V's dependence on mY by the heat equation) and the series (sv 0.9)."""
    from mi_bandlimit.periodic import jacobi
    sp = mb.smooth(lambda u, v: _palette(_phase(u, v)))
    jfs = [r.data[0] for r in sp.plan.regions.values()]
    ph = jfs[0].phase
    rng = np.random.default_rng(4)
    n = 32
    uu = rng.uniform(50, 150, n)
    # X = v / 6, Y = u^2 (g = 0.005), Y's mean within one period of g Y: float32 steps stay exact
    mx, my = rng.uniform(0, 1, n), np.mod(uu * uu, 2.0 * np.pi / ph.g)
    sx, sy = np.full(n, sv / 6.0), 2.0 * uu * su
    vx, vy, cxy = Float(sx * sx), Float(sy * sy), Float(0.3 * sx * sy)
    small = (sv / 6.0) < jfs[0].switch

    def mean(dx, dy):
        out = jacobi.group_moments(jfs, [0.0] * 3, Float(mx + dx * sx), Float(my + dy * sy), vx, vy, cxy, {})
        return np.stack([np.asarray(m, np.float64) for m, _ in out])
    got = jacobi.group_moments(jfs, [0.0] * 3, Float(mx), Float(my), vx, vy, cxy, {}, slopes=2)
    got = [np.stack([np.asarray(o[q], np.float64) for o in got]) for q in range(7)]
    m0 = mean(0, 0)
    fd = {2: (mean(e, 0) - mean(-e, 0)) / (2 * e), 3: (mean(0, e) - mean(0, -e)) / (2 * e),
          4: (mean(e, 0) - 2 * m0 + mean(-e, 0)) / e ** 2,
          5: (mean(e, e) - mean(e, -e) - mean(-e, e) + mean(-e, -e)) / (4 * e * e),
          6: (mean(0, e) - 2 * m0 + mean(0, -e)) / e ** 2}
    units = {2: sx, 3: sy, 4: sx * sx, 5: sx * sy, 6: sy * sy}
    assert small == (su != 1.0 or sv != 0.9)
    for q, ref in fd.items():
        scaled = got[q] * units[q]
        scale = max(0.05, float(np.max(np.abs(ref))))
        assert np.max(np.abs(scaled - ref)) < 0.03 * scale, (q, float(np.max(np.abs(scaled - ref))), scale)
