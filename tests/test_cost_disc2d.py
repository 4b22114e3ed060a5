"""The tiled discs' cheap per-packet forms for the chord mass (periodic/disc2d.py,
periodic/disc_chord.py, docs/cost.md): a disc clear of the footprint (P = 1 or 0), fewer
Gauss-Hermite nodes where the whitened disc is flat, one normal CDF per node where every node's
chord has an end far out; against a float64 reference and against the full chord form."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
from drjit.llvm import Float64
from scipy.special import ndtr

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit.periodic import disc2d
from mi_bandlimit.periodic import disc_chord as DC
from test_periodic_2d import circle_cell


def _unit_lanes(n: int, seed: int, top: float = 0.05):
    """Unit-disc frame: means near the edge (within 1-6 major sigmas) and anywhere; footprints of
    major sigma 1e-3..``top``, axis ratios 0.003-1, any tilt."""
    rng = np.random.default_rng(seed)
    major = 10.0 ** rng.uniform(-3.0, math.log10(top), n)
    ratio = 10.0 ** rng.uniform(-2.5, 0.0, n)
    angle = rng.uniform(0.0, math.pi, n)
    l1, l2 = major ** 2, (major * ratio) ** 2
    c, s = np.cos(angle), np.sin(angle)
    vx, vy, cxy = l1 * c * c + l2 * s * s, l1 * s * s + l2 * c * c, (l1 - l2) * c * s
    r = np.where(rng.uniform(size=n) < 0.8, 1.0 + rng.normal(0.0, 1.0, n) * major * rng.choice([1, 3, 6], n),
                 rng.uniform(0.0, 2.0, n))
    theta = rng.uniform(0.0, 2.0 * math.pi, n)
    return r * np.cos(theta), r * np.sin(theta), vx, vy, cxy


def _float64_reference(line, lo, hi):
    """P by 600-node Gauss-Legendre in s over the whole chord, w1 = mid + half sin(pi s / 2),
    the exact density, Phi from scipy (float64)."""
    s, w = np.polynomial.legendre.leggauss(600)
    lo, hi = (np.clip(np.asarray(x, dtype=np.float64), -9.0, 9.0) for x in (lo, hi))
    mid, half = 0.5 * (hi + lo), np.maximum(0.5 * (hi - lo), 0.0)
    total = 0.0
    for sk, wk in zip(s.tolist(), w.tolist()):
        t, dt = math.sin(0.5 * math.pi * sk), 0.5 * math.pi * wk * math.cos(0.5 * math.pi * sk)
        x = mid + half * t
        _, _, w_lo, w_hi = DC.chord(line, Float64(x))
        dens = np.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi)
        total = total + dt * half * dens * (ndtr(np.asarray(w_hi)) - ndtr(np.asarray(w_lo)))
    return total


def test_few_hermite_nodes_where_the_whitened_disc_is_flat():
    ax, ay, vx, vy, cxy = _unit_lanes(20000, seed=5)
    vx_, vy_, cxy_ = disc2d.floored(Float64(vx), Float64(vy), Float64(cxy))
    line, lo, hi, d = DC._disc_line(Float64(ax), Float64(ay), vx_, vy_, cxy_)
    ref = _float64_reference(line, lo, hi)
    long = (np.asarray(d) > 0) & (np.asarray(lo) < -DC.HERMITE_CHORD) & (np.asarray(hi) > DC.HERMITE_CHORD)
    vx_, vy_, cxy_ = (np.asarray(x, dtype=np.float64) for x in (vx_, vy_, cxy_))
    half, spread = 0.5 * (vx_ + vy_), np.sqrt(0.25 * (vx_ - vy_) ** 2 + cxy_ ** 2)
    flat = (half + spread) ** 2 <= DC.FLAT_CURVATURE ** 2 * (half - spread)
    few = np.asarray(DC._hermite_mass(line, DC._FEW_HERMITE), dtype=np.float64)
    full = np.asarray(DC._hermite_mass(line, DC._HERMITE), dtype=np.float64)
    assert (flat & long).mean() > 0.2 and (~flat & long).mean() > 0.2
    assert np.max(np.abs(few - ref)[flat & long]) < 2e-6          # measured 7e-7 (docs/cost.md)
    assert np.max(np.abs(full - ref)[flat & long]) < 2e-6
    assert np.max(np.abs(few - ref)[~flat & long]) > 5e-6          # the bound is what holds it


def test_the_one_sided_form_is_the_two_sided_one():
    ax, ay, vx, vy, cxy = _unit_lanes(4096, seed=8, top=0.5)
    line, _, _, _ = DC._disc_line(*(Float64(x) for x in (ax, ay, vx, vy, cxy)))
    ends = [DC.chord(line, x)[2:] for x, _ in DC._HERMITE]
    far = np.logical_and.reduce([np.asarray(lo) < -DC.FAR_SIDE for lo, _ in ends]) | \
        np.logical_and.reduce([np.asarray(hi) > DC.FAR_SIDE for _, hi in ends])
    both = sum(wt * (ndtr(np.asarray(hi)) - ndtr(np.asarray(lo))) for (lo, hi), (_, wt) in zip(ends, DC._HERMITE))
    got = np.asarray(DC._hermite_mass(line, DC._HERMITE), dtype=np.float64)
    assert 0.2 < far.mean() < 0.95
    assert np.max(np.abs(got - both)) < 1e-6


def _fit():
    sp = mb.smooth(circle_cell, rule="gaussian")
    return next(r.data for r in sp.plan.regions.values() if isinstance(r.data, disc2d.DiscFit))


def _cell_lanes(n: int = 4096, seed: int = 2, grazing: bool = False):
    """Phase units: means anywhere in a few cells, footprints 0.001-0.3 cell, elongated, correlated
    (``grazing``: 0.5-3 cells long, 0.005-0.03 of that wide, the local form's long strips)."""
    rng = np.random.default_rng(seed)
    mx, my = rng.uniform(-2.0, 2.0, n), rng.uniform(-2.0, 2.0, n)
    s = 10.0 ** rng.uniform(*((math.log10(0.5), math.log10(3.0)) if grazing else (-3.0, math.log10(0.3))), n)
    ratio = rng.uniform(0.005, 0.03, n) if grazing else rng.uniform(0.05, 1.0, n)
    rho = rng.uniform(-0.95, 0.95, n)
    vx, vy = s * s, (ratio * s) ** 2
    return [Float(x.astype(np.float32)) for x in (mx, my, vx, vy, rho * np.sqrt(vx * vy))]


def test_the_cheap_forms_match_the_full_chord_form_in_the_kernel():
    """float32, traced as the render traces them (one kernel, per-packet branches), against the
    same lanes with every cheap form switched off (no disc clear, every chord two-sided with the
    8-node rule)."""
    fit = _fit()
    lanes = [Float(np.concatenate([np.asarray(a), np.asarray(b)]))
             for a, b in zip(_cell_lanes(), _cell_lanes(1024, seed=4, grazing=True))]
    fast = np.asarray(disc2d.probability(fit, *lanes, Float), dtype=np.float64)
    saved = disc2d.clear_of_edge, DC.branches, DC._narrow_mass
    narrow = []
    DC._narrow_mass = lambda line, w: narrow.append(1) or saved[2](line, w)
    disc2d.clear_of_edge = lambda *a: (a[0] != a[0], a[0] != a[0])       # never clear
    try:
        dr.eval(disc2d.probability(fit, *lanes, Float))
        assert narrow                                                    # the series is traced
        DC.branches = lambda *a: False
        full = np.asarray(disc2d.probability(fit, *lanes, Float), dtype=np.float64)
    finally:
        disc2d.clear_of_edge, DC.branches, DC._narrow_mass = saved
    assert 0.05 < np.mean(full > 1.0 - 1e-6) and 0.05 < np.mean(full < 1e-6)   # clear lanes exist
    # float32: the chord ends' rounding (w2 ~ 1 / sigma) differs between node sets: 7.1e-6 at
    # most measured; against a float64 reference both have RMS 1.1e-5, largest 2.9e-4 (not these forms)
    assert np.max(np.abs(fast - full)) < 2e-5
    assert np.sqrt(np.mean((fast - full) ** 2)) < 1e-6


def test_the_cheap_forms_are_traced_only_off_the_ad_path():
    fit, lanes = _fit(), _cell_lanes(64)
    calls = []
    saved = DC._hermite_mass

    def spy(line, nodes):
        calls.append(len(nodes))
        return saved(line, nodes)

    DC._hermite_mass = spy
    try:
        dr.eval(disc2d.probability(fit, *lanes, Float))
        assert sorted(set(calls)) == [DC.FEW_HERMITE_NODES, DC.HERMITE_NODES]
        calls.clear()
        dr.enable_grad(lanes[0])
        disc2d.probability(fit, *lanes, Float)       # traced only: the unrolled AD cells compile slowly
        assert calls == []
    finally:
        DC._hermite_mass = saved


def test_the_narrow_chord_series_is_the_chord_mass():
    """Where |L n|^2 >= NARROW_BB every chord is at most 1 sigma long in w2, and the series (to
    He_6) is the difference of the two normal CDFs within 1e-6 (float64)."""
    ax, ay, vx, vy, cxy = _unit_lanes(20000, seed=11, top=5.0)
    line, lo, hi, _ = DC._disc_line(*(Float64(x) for x in (ax, ay, vx, vy, cxy)))
    narrow = np.asarray(line[6]) >= DC.NARROW_BB
    assert 0.1 < narrow.mean() < 0.9
    worst, widest = 0.0, 0.0
    for w in np.linspace(-4.5, 4.5, 37).tolist():
        _, _, w_lo, w_hi = DC.chord(line, w)
        w_lo, w_hi = np.asarray(w_lo), np.asarray(w_hi)
        exact = ndtr(w_hi) - ndtr(w_lo)
        got = np.asarray(DC._narrow_mass(line, w), dtype=np.float64)
        worst = max(worst, float(np.max(np.abs(got - exact)[narrow])))
        widest = max(widest, float(np.max((w_hi - w_lo)[narrow])))
    assert widest <= 1.0 + 1e-9 and worst < 1e-6


def test_the_legendre_tiers_against_float64():
    """The short chords' Gauss-Legendre side (7 nodes, 10 where |L n|^2 < 0.1, the sigmoid map)
    within its measured error of a 600-node float64 reference, per tier; two nodes fewer is off
    by more (docs/cost.md, circles, round 9: measured 2.7e-4 / 3.0e-3 / 1.3e-3 at most)."""
    ax, ay, vx, vy, cxy = _unit_lanes(20000, seed=21, top=5.0)
    vx_, vy_, cxy_ = disc2d.floored(Float64(vx), Float64(vy), Float64(cxy))
    line, lo, hi, d = DC._disc_line(Float64(ax), Float64(ay), vx_, vy_, cxy_)
    lo_, hi_, d_ = (np.asarray(x) for x in (lo, hi, d))
    short = (d_ > 0) & ~((lo_ < -DC.HERMITE_CHORD) & (hi_ > DC.HERMITE_CHORD)) & \
        (hi_ > -DC.W_RANGE) & (lo_ < DC.W_RANGE)
    ref = _float64_reference(line, lo, hi)
    a, b = dr.maximum(lo, -DC.W_RANGE), dr.minimum(hi, DC.W_RANGE)
    bb = np.asarray(line[6])
    tiers = [short & (bb >= 4.0), short & (bb >= 0.1) & (bb < 4.0), short & (bb < 0.1)]
    assert all(t.sum() > 300 for t in tiers)
    err = np.abs(np.asarray(DC._tiered(line, a, b, d), dtype=np.float64) - ref)
    for tier, bound in zip(tiers, (6e-4, 5e-3, 2.5e-3)):
        assert np.max(err[tier]) < bound
    assert np.sqrt(np.mean(err[short] ** 2)) < 3e-4
    saved = DC.LEGENDRE_TIERS
    DC.LEGENDRE_TIERS = tuple((bound, nodes - 2) for bound, nodes in saved)
    try:
        fewer = np.abs(np.asarray(DC._tiered(line, a, b, d), dtype=np.float64) - ref)
    finally:
        DC.LEGENDRE_TIERS = saved
    assert np.max(fewer[tiers[0]]) > 6e-4 and np.max(fewer[tiers[2]]) > 2.5e-3


def test_the_legendre_tiers_are_traced_on_both_paths():
    """The render's packets branch between the tiers; the AD path computes them all and selects
    per lane (the same rule: the cell loop and the unrolled cells agree, test_periodic_2d)."""
    fit, lanes = _fit(), _cell_lanes(64)
    calls = []
    saved = DC._clipped

    def spy(line, lo, hi, d, integrand, nodes, sigmoid):
        calls.append((len(nodes), integrand.__name__))
        return saved(line, lo, hi, d, integrand, nodes, sigmoid)

    DC._clipped = spy
    try:
        dr.eval(disc2d.probability(fit, *lanes, Float))
        want = sorted({(n, "_narrow_mass" if bound >= DC.NARROW_BB else "_chord_mass")
                       for bound, n in DC.LEGENDRE_TIERS})
        assert sorted(set(calls)) == want and {n for n, _ in want} == {7, 10}
        calls.clear()
        dr.enable_grad(lanes[0])
        disc2d.probability(fit, *lanes, Float)
        assert sorted(set(calls)) == want
    finally:
        DC._clipped = saved
