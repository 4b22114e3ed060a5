"""sin_quadratic's series skips a harmonic per packet where its bound is below HARMONIC_TOL:
the bound holds for every harmonic, and the skip leaves the moments within it (no timing)."""

from __future__ import annotations

import dataclasses

import drjit as dr
import numpy as np
import pytest
from drjit.llvm.ad import Float

import mi_bandlimit as mb
from mi_bandlimit import shaders
from mi_bandlimit.periodic import quadratic as Q, quadratic_weak as QW
from mi_bandlimit.periodic.quadratic_weak import TWO_PI
from mi_bandlimit.shaders import paper


def _fit_and_lanes(n=4000, seed=0, t=0.5, smax=3.0):
    """The region's fit and footprints around random means on the plane's range, S random."""
    prog = mb.trace(paper.sin_quadratic, shapes=shaders.shapes_for(paper.sin_quadratic))
    ((region, ph),) = Q.find_quadratic(prog)
    qf = Q.build(prog, region)
    rng = np.random.default_rng(seed)
    m = [Float(rng.uniform(-150, 150, n)), Float(rng.uniform(-150, 50, n))]
    a, b, rho = rng.uniform(0.0, smax, n), rng.uniform(0.0, smax, n), rng.uniform(-0.95, 0.95, n)
    S = (Float(a * a), Float(rho * a * b), Float(b * b))
    values = {j: t for j in ph.atoms}           # the time

    def coef(cf):
        total = 0.0
        for atoms, c in cf:
            total = total + c * float(np.prod([values[u] for u in atoms]))
        return total
    return qf, Q.footprint(qf.phase, m, S, coef)


def _spread(fp):
    sg = Q._quad(fp.S, fp.l, fp.g)
    return Q._quad(fp.S, fp.l, fp.l) - sg * sg / dr.maximum(Q._quad(fp.S, fp.g, fp.g), 1e-30)


@pytest.mark.parametrize("smax,share", [(3.0, 0.05), (30.0, 0.0)])
def test_each_harmonic_is_below_its_bound(smax, share):
    """Footprints up to 3 units (the plane's) and 30 (where the curvature's term matters)."""
    qf, fp = _fit_and_lanes(smax=smax)
    P = Q._sa(fp)
    detP, trP = P[0] * P[3] - P[1] * P[2], P[0] + P[3]
    tr2 = P[0] * P[0] + 2.0 * P[1] * P[2] + P[3] * P[3]
    spread = _spread(fp)
    c0 = float(qf.fit.coef[0].real)
    small = 0
    for h in qf.harmonics:
        one = dataclasses.replace(qf, harmonics=[h])
        m1, _ = Q.series_moments(one, fp)
        got = np.abs(np.array(m1, np.float64) - c0)
        bound = np.array(Q._harmonic_bound(h[0], h[2], h[3], h[4], detP, trP, tr2, spread), np.float64)
        assert np.all(got <= bound * 1.001 + 1e-6), (h[0], float(np.max(got - bound)))
        small += int(np.sum(bound < Q.HARMONIC_TOL))
    # the bound is not vacuous: it lets some of the (lane, harmonic) pairs go (9% up to 3 units)
    assert small > share * len(qf.harmonics) * 4000


def test_skipping_moves_the_moments_by_at_most_the_tolerance():
    qf, fp = _fit_and_lanes(seed=1)
    m_all, v_all = (np.array(x, np.float64) for x in Q.series_moments(qf, fp))
    m_skip, v_skip = (np.array(x, np.float64) for x in Q.series_moments(qf, fp, _spread(fp)))
    tol = len(qf.harmonics) * Q.HARMONIC_TOL
    assert np.max(np.abs(m_skip - m_all)) <= tol + 1e-6
    assert np.max(np.abs(v_skip - v_all)) <= 3 * tol + 1e-6


def _float64(fp):
    from drjit.llvm.ad import Float64
    out = Q.Footprint(Float64(fp.p0), tuple(Float64(x) for x in fp.l), fp.A, tuple(Float64(x) for x in fp.S))
    out.theta, out.g, out.beta = Float64(fp.theta), fp.g, fp.beta
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_weak_curvature_form_matches_the_exact_series_where_gated(seed):
    """The first-order form (float64) against the exact series on the lanes of its gate: within
    5e-4 in the mean and the variance; a gate four times wider lets errors above 1e-3 through."""
    qf, fp = _fit_and_lanes(n=20000, seed=seed)
    fp64 = _float64(fp)
    kmax = max(h[0] for h in qf.harmonics)
    exact = [np.array(x, np.float64) for x in Q.series_moments(qf, fp64)]
    weak = [np.array(x, np.float64) for x in QW.weak_moments(qf, fp64)]
    gate = np.array(QW.weak(fp64, kmax, Q.STEP_CAP), bool)
    assert gate.mean() > 0.05                    # not vacuous (10% of these lanes, 58% on the plane)
    for got, want in zip(weak, exact):
        assert np.max(np.abs(got - want)[gate]) <= 5e-4
    wider = QW.WEAK * 4.0
    ok = np.array((TWO_PI * kmax) ** 2 * _tr2(fp64) <= wider ** 2, bool)
    assert np.max(np.abs(weak[0] - exact[0])[ok]) > 1e-3


def _tr2(fp):
    P = Q._sa(fp)
    return P[0] * P[0] + 2.0 * P[1] * P[2] + P[3] * P[3]


def test_moments_take_the_weak_form_on_its_lanes_in_float32():
    """Q.moments (one branch per packet) gives the weak form's values on its gate's lanes and
    the exact series' elsewhere (series lanes only: the local and flat forms excluded)."""
    qf, fp = _fit_and_lanes(n=4000, seed=2)
    kmax = max(h[0] for h in qf.harmonics)
    got = np.array(Q.moments(qf, fp)[0], np.float64)
    gate = np.array(QW.weak(fp, kmax, Q.STEP_CAP), bool)
    small = np.array(Q.phase_moments(fp)[1] < Q.SWITCH ** 2, bool)
    flat = np.array((_spread(fp) >= Q.FLAT ** 2) & (Q.curvature_variance(fp) <= (0.05 * Q.FLAT) ** 2), bool)
    weak = np.array(QW.weak_moments(qf, fp)[0], np.float64)
    series = np.array(Q.series_moments(qf, fp, _spread(fp))[0], np.float64)
    on = gate & ~small & ~flat
    off = ~gate & ~small & ~flat
    assert on.sum() > 50 and off.sum() > 50
    assert np.max(np.abs(got - weak)[on]) <= 1e-6
    assert np.max(np.abs(got - series)[off]) <= 1e-6
