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


def _parts(qf, fp, h):
    """quadratic_sum.parts_needed for harmonic ``h`` on the footprints ``fp`` (as series_moments
    calls it: D = 1 + 4 w^2 tr((SA)^2))."""
    from mi_bandlimit.periodic import quadratic_sum as QS
    k, nmax, Js, ck, c2k = h
    P = Q._sa(fp)
    tr2 = P[0] * P[0] + 2.0 * P[1] * P[2] + P[3] * P[3]
    sgg = Q._quad(fp.S, fp.g, fp.g)
    slope = Q._quad(fp.S, fp.l, fp.g) / dr.maximum(sgg, 1e-30)
    den = 1.0 + 4.0 * (TWO_PI * k) ** 2 * tr2
    return QS.parts_needed(k, nmax, Js, ck, c2k, Q._quad(fp.S, fp.l, fp.l), _spread(fp), slope, sgg, den)


def _lanes(mask, n):
    return np.full(n, mask) if isinstance(mask, bool) else np.array(mask, bool)


@pytest.mark.parametrize("smax,share", [(3.0, 0.1), (30.0, 0.02)])
def test_each_harmonic_is_below_its_bound(smax, share):
    """Footprints up to 3 units (the plane's) and 30 (where the curvature's term matters): a
    harmonic none of whose parts (n = 0, n > 0, n < 0) is needed moves the mean and the second
    moment by less than HARMONIC_TOL."""
    qf, fp = _fit_and_lanes(smax=smax)
    c0, c2 = float(qf.fit.coef[0].real), float(qf.fit.coef_sq[0].real)
    small = 0
    for h in qf.harmonics:
        one = dataclasses.replace(qf, harmonics=[h])
        m1, v1 = (np.array(x, np.float64) for x in Q.series_moments(one, fp))
        got = np.maximum(np.abs(m1 - c0), np.abs(v1 + m1 * m1 - c2))
        free = ~np.logical_or.reduce([_lanes(m, 4000) for m in _parts(qf, fp, h)])
        assert np.all(got[free] <= Q.HARMONIC_TOL + 1e-6), (h[0], float(np.max(got[free])))
        small += int(np.sum(free))
    # the bound is not vacuous: it lets some of the (lane, harmonic) pairs go (19% up to 3 units, 4% up to 30)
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


def _term_magnitudes(fp, k, ns):
    """|J_n(2 pi k beta)| |det(I - 2i w S A)|^(-1/2) |exp(-v^T (I - 2i w S A)^(-1) S v / 2)| per lane
    and n (v = w l + n g): the exact series' terms, float64 NumPy."""
    from mi_bandlimit.periodic.jacobi import bessel_j
    w = TWO_PI * k
    S = np.array([np.array(x, np.float64) for x in fp.S])
    A = [float(np.array(a).ravel()[0]) for a in fp.A]
    l = np.array([np.array(x, np.float64) for x in fp.l])
    g = np.array(fp.g, np.float64)
    Sm = np.stack([np.stack([S[0], S[1]], -1), np.stack([S[1], S[2]], -1)], -2)          # lanes x 2 x 2
    Am = np.array([[A[0], A[1]], [A[1], A[2]]])
    J = np.abs(bessel_j(np.asarray(ns), w * fp.beta))
    v = w * l.T[:, None, :] + np.asarray(ns)[None, :, None] * g[None, None, :]            # lanes x n x 2
    M = np.eye(2)[None] - 2j * w * (Sm @ Am)
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    inv = np.stack([np.stack([M[:, 1, 1], -M[:, 0, 1]], -1), np.stack([-M[:, 1, 0], M[:, 0, 0]], -1)], -2) / det[:, None, None]
    q = np.einsum("lni,lij,ljk,lnk->ln", v, inv, Sm, v)
    return J[None, :] * np.abs(det)[:, None] ** -0.5 * np.exp(-0.5 * q.real)


def test_a_part_that_no_lane_needs_sums_below_its_tolerance():
    """parts_needed against every term of the part (n = 0, each side) of the exact series in
    float64: a part marked not needed sums below PART_TOL, and the bound is not vacuous
    (measured: 51% of the (lane, part) pairs are let go at footprints to 3 units)."""
    from mi_bandlimit.periodic import quadratic_sum as QS
    qf, fp = _fit_and_lanes(n=4000, seed=3)
    fp64 = _float64(fp)
    skipped = pairs = 0
    for h in qf.harmonics:
        k, nmax = h[0], h[1]
        for sign, mask in zip((0, 1, -1), _parts(qf, fp64, h)):
            ns = sign * np.arange(1, nmax + 1) if sign else np.array([0])
            if not len(ns):
                continue
            total = 2.0 * max(abs(h[3]), abs(h[4])) * _term_magnitudes(fp64, k, ns).sum(1)
            far = ~_lanes(mask, 4000)
            assert np.all(total[far] < QS.PART_TOL), (k, sign, float(total[far].max()))
            skipped += int(far.sum())
            pairs += 4000
    assert skipped > 0.4 * pairs


def test_recurrences_in_k_match_the_polynomial_with_one_transcendental_per_coefficient(monkeypatch):
    """rotations / magnitudes (the first-order form's factors in k) against cos, sin, exp of the
    polynomial itself: float64 within 1e-13, float32 within 2e-5 (measured 1.5e-14, 5.9e-6); one sincos per
    nonzero coefficient (the differences' starts by powers, not one sincos each)."""
    from drjit.llvm.ad import Float64
    rng = np.random.default_rng(5)
    calls = []
    real_rotation = QW._rotation
    monkeypatch.setattr(QW, "_rotation", lambda x: calls.append(1) or real_rotation(x))
    for kind in (Float64, Float):
        c1, c3 = rng.uniform(-3, 3, 1000), rng.uniform(-0.02, 0.02, 1000)
        m2 = rng.uniform(-2, 0, 1000)
        calls.clear()
        rot = QW.rotations([0.0, kind(c1), 0.0, kind(c3)], 5)
        assert len(calls) == 2
        mag = QW.magnitudes([0.0, 0.0, kind(m2)], 5)
        tol = 1e-13 if kind is Float64 else 2e-5
        for k in range(1, 6):
            phase = c1 * k + c3 * k ** 3
            assert np.max(np.abs(np.array(rot[k - 1][0], np.float64) - np.cos(phase))) <= tol
            assert np.max(np.abs(np.array(rot[k - 1][1], np.float64) - np.sin(phase))) <= tol
            want = np.exp(m2 * k * k)
            assert np.max(np.abs(np.array(mag[k - 1], np.float64) / want - 1.0)) <= tol
