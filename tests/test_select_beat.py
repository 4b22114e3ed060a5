"""The beat cross-series of fire's select (periodic/select_beat.py): the host's pairs and the
covariance against float64 Monte Carlo where the footprint is wide along v."""

from __future__ import annotations

import math

import mi_bandlimit as mb
from mi_bandlimit.periodic import jacobi, select_beat
from test_jacobi_select import _fire_colour, _rms_against_mc


def _beat_groups(sp):
    return [r.data.beat for r in sp.plan.regions.values() if getattr(r.data, "beat", None)]


def test_fire_pairs_beat_along_v():
    """One beat group of three selects (a colour's channels) over input v; every kept pair's
    frequency along v, n (the condition's sin(v + 55)) +- 2 pi m / 6 (the palettes' v / 6), is
    below CUT, and only a few hundred of the thousands of pairs are kept."""
    sp = mb.smooth(_fire_colour)
    groups = _beat_groups(sp)
    assert len(groups) == 3 and all(g == groups[0] for g in groups) and len(groups[0]) == 3
    for root, cond, a, b, beat in groups[0]:
        assert beat.inputs == ("v",)
        jf_c = next(r.data[0] for r in sp.plan.regions.values() if r.root == cond)
        jf_a = next(r.data[0] for r in sp.plan.regions.values() if r.root == a)
        assert 50 < len(beat.pairs) < 0.2 * len(jf_c.terms) * len(jf_a.terms) * 2
        for t, s, which, sign, _, _ in beat.pairs:
            n, m = jf_c.terms[t][1], jf_a.terms[s][0]
            assert which == 0 and abs(n + sign * 2.0 * math.pi * m / 6.0) < select_beat.CUT


def test_beat_series_where_stein_fails(monkeypatch):
    """Footprints wide along v (sd 2 and 10; the condition's and palettes' periods 2 pi and 6
    beat with period 133): the Stein covariance keeps the mixture's error (0.066, 0.059 RMS
    when measured), the series removes most of it (0.018, 0.007 at CUT 2, PAIR_TOL 4e-3)."""
    rms = {}
    for switch in (1e9, select_beat.SWITCH):
        monkeypatch.setattr(select_beat, "SWITCH", switch)
        jacobi._BUILDS.clear()
        sp = mb.smooth(_fire_colour)
        rms[switch] = [_rms_against_mc(sp, su, sv, n=100) for su, sv in ((0.05, 2.0), (0.3, 10.0))]
    off, on = rms[1e9], rms[select_beat.SWITCH]
    assert all(x < 0.35 * y for x, y in zip(on, off)), rms


def test_beat_series_stays_finite_thousands_of_periods_wide():
    """sd(v) 100-1000 (near the horizon): the pairs' variances from the angles' gradients keep
    the small remainder of a beat's two frequencies in float32 (as Vt + Vs +- 2 Cov they cancel
    numbers of 10^6 and more); the colour stays within Monte Carlo noise (~0.004) of the truth."""
    sp = mb.smooth(_fire_colour)
    for su, sv in ((0.3, 300.0), (0.05, 1000.0), (2.0, 100.0)):
        assert _rms_against_mc(sp, su, sv, n=60) < 0.008, (su, sv)
