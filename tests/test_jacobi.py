"""Periodic regions of a sinusoidally perturbed phase (zigzag, fire): detection and the
Gaussian moments against a float64 reference (outer quadrature over Y, inner X | Y by
:func:`mi_bandlimit.oracle.expect1`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o, oracle, shaders

TWO_PI = 2.0 * math.pi
OUTER = np.polynomial.legendre.leggauss(48)


def _square(p):
    return o.heaviside(o.sin(TWO_PI * p))


def _ramp(p):
    return o.smoothstep(0.2, 0.6, o.fract(p))


def _square_np(p):
    return (np.sin(TWO_PI * p) > 0.0).astype(float)


def _ramp_np(p):
    t = np.clip((np.mod(p, 1.0) - 0.2) / 0.4, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


H = {"square": (_square, _square_np, (0.0, 0.5)), "ramp": (_ramp, _ramp_np, (0.0, 0.2, 0.6))}


def _fn(h, alpha, beta):
    def fn(x, y):
        return h(alpha * x + beta * o.sin(y))
    return fn


def _reference(h_np, breaks, alpha, beta, mx, my, sx, sy, rho):
    """(E h, E h^2) of h(alpha X + beta sin Y): Y by Gauss-Legendre on +-9 sd in 8 panels,
    X | Y Gaussian by the oracle with h's break points."""
    m = sq = 0.0
    for lo in np.linspace(-9.0, 9.0, 9)[:-1]:
        w = lo + (OUTER[0] + 1.0) * 1.125
        wt = OUTER[1] * 1.125 * np.exp(-0.5 * w * w) / math.sqrt(2 * math.pi)
        for wi, ti in zip(w, wt):
            y = my + sy * wi
            mu = alpha * (mx + rho * sx * wi) + beta * math.sin(y)
            s = abs(alpha) * sx * math.sqrt(1.0 - rho * rho)
            lo_p, hi_p = mu - 17 * s, mu + 17 * s
            bps = [k + b for k in range(math.floor(lo_p) - 1, math.ceil(hi_p) + 2) for b in breaks]
            e1, e2 = oracle.expect1(h_np, mu, s, "gaussian", [b for b in bps if lo_p < b < hi_p])
            m += ti * e1
            sq += ti * e2
    return m, sq


def _smoothed(fn, mx, my, sx, sy, rho):
    sp = mb.smooth(fn)
    n = len(mx)
    fac = [[Float(sx), Float(np.zeros(n))],
           [Float(rho * sy), Float(np.sqrt(1.0 - rho * rho) * sy)]]
    (mean, var), = sp.evaluate([Float(mx), Float(my)], fac)
    return sp, np.asarray(mean, np.float64), np.asarray(var, np.float64)


@pytest.mark.parametrize("name,alpha,beta", [("square", 1.0 / TWO_PI, 0.8 / TWO_PI),
                                             ("square", 0.5, 0.3), ("ramp", 1.0, 0.25)])
@pytest.mark.parametrize("rho", [0.0, -0.8])
def test_moments_match_quadrature(name, alpha, beta, rho):
    """Within 1e-3 where the forms are exact: the local form while Y's spread keeps sin
    linear, the series above its switch (<= 0.15 period of alpha X; Y's sd is 2 pi times
    that, in radians)."""
    h, h_np, breaks = H[name]
    fn = _fn(h, alpha, beta)
    rng = np.random.default_rng(7)
    for s in (0.002, 0.15, 0.3, 1.0, 3.0):           # sd of alpha X in periods
        mx, my = rng.uniform(0, 3, 3), rng.uniform(0, 7, 3)
        sx, sy = s / alpha + 0 * mx, s * TWO_PI + 0 * my
        sp, mean, var = _smoothed(fn, mx, my, sx, sy, rho)
        assert [r.family for r in sp.plan.regions.values()] == ["jacobi"]
        for i in range(len(mx)):
            e1, e2 = _reference(h_np, breaks, alpha, beta, mx[i], my[i], sx[i], sy[i], rho)
            assert abs(mean[i] - e1) < 1e-3, (s, i, mean[i], e1)
            assert abs(var[i] - (e2 - e1 * e1)) < 1e-3, (s, i, var[i], e2 - e1 * e1)


def _zigzag_colour(x, y, w):
    a = x + 0.8 * o.sin(y)
    return (w * o.heaviside(o.sin(a))) * (1.0 - 0.7 * (0.5 + 0.5 * o.cos(a * 0.5)))


def test_product_of_one_phase_functions_times_an_independent_factor():
    """w m(a) (1 - 0.7 k(a)) (zigzag's colour): one region (m k is periodic in a, period 4 pi),
    E = E w E[m (1 - 0.7 k)], against Monte Carlo of 4e5 samples (noise < 1e-3), a wide footprint."""
    sp = mb.smooth(_zigzag_colour)
    assert sorted(r.family for r in sp.plan.regions.values()) == ["jacobi", "jacobi"]
    rng = np.random.default_rng(3)
    mx, my, mw = rng.uniform(0, 12, 6), rng.uniform(0, 7, 6), rng.uniform(0.5, 1.0, 6)
    s, rho, z = 2.0, 0.6, np.zeros(6)
    fac = [[Float(s + z), Float(z), Float(z)], [Float(rho * s + z), Float(0.8 * s + z), Float(z)],
           [Float(z), Float(z), Float(0.1 + z)]]
    (mean, _), = sp.evaluate([Float(mx), Float(my), Float(mw)], fac)
    for i in range(6):
        w1, w2, w3 = rng.standard_normal((3, 400000))
        x, y = mx[i] + s * w1, my[i] + s * (rho * w1 + 0.8 * w2)
        a = x + 0.8 * np.sin(y)
        v = (mw[i] + 0.1 * w3) * (np.sin(a) > 0) * (1.0 - 0.7 * (0.5 + 0.5 * np.cos(a / 2)))
        assert abs(float(mean[i]) - v.mean()) < 2e-3


def test_regions_found_on_zigzag_and_fire():
    for name, want in (("zigzag", 2), ("fire", 10)):     # fire: 7 phase regions, 3 selects
        fn = shaders.get(name)
        sp = mb.smooth(fn, shapes=shaders.shapes_for(fn))
        text = sp.explain()
        assert sum(1 for line in text.splitlines() if line.strip().startswith("region jacobi")) == want


def test_sigma_zero_gives_the_plain_value():
    fn = _fn(_square, 1.0 / TWO_PI, 0.8 / TWO_PI)
    mx, my = np.linspace(0.05, 6.0, 9), np.linspace(0.3, 5.0, 9)
    _, mean, var = _smoothed(fn, mx, my, 0.0 * mx, 0.0 * my, 0.0)
    plain = _square_np(mx / TWO_PI + 0.8 / TWO_PI * np.sin(my))
    assert np.allclose(mean, plain, atol=1e-6) and np.allclose(var, 0.0, atol=1e-6)


def test_gradients_are_finite():
    import drjit as dr
    sp = mb.smooth(_fn(_ramp, 1.0, 0.25))
    for s in (0.0, 0.05, 0.3, 2.0):
        mx, my = Float(np.linspace(0, 1, 7)), Float(np.linspace(0, 6, 7))
        dr.enable_grad(mx, my)
        z = Float(np.zeros(7))
        (mean, _), = sp.evaluate([mx, my], [[Float(s + 0 * np.zeros(7)), z], [z, Float(s + z)]])
        dr.backward(dr.sum(mean))
        for g in (dr.grad(mx), dr.grad(my)):
            assert np.all(np.isfinite(np.asarray(g)))


def test_bessel_j_matches_scipy():
    from scipy.special import jv
    from mi_bandlimit.periodic.jacobi import bessel_j
    ns = np.arange(-60, 61)
    for z in (0.0, 0.3, 2.09, 17.0, -25.1):
        assert np.max(np.abs(bessel_j(ns, z) - jv(ns, z))) < 1e-13
