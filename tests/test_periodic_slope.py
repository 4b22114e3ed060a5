"""The analytic slope d E h / d mean of a smoothed periodic region (periodic/series.py
``moments(..., slope=True)``): against float64 quadrature of Stein's lemma,
d/dm E h(m + s W) = E[h(m + s W) W] / s, in the local pieces' form and the Fourier form."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import Float
from mi_bandlimit.interpreter import kernel_ops
from mi_bandlimit.kernels import KERNELS
from mi_bandlimit.periodic import series
from mi_bandlimit.shaders.paper import FIRE_PALETTE

PAL = np.array(FIRE_PALETTE, float)
GAUSS = KERNELS["gaussian"]


def _palette_green(x):
    m = np.mod(6.0 * x, 6.0)
    i = np.floor(m).astype(int)
    f = m - i
    return PAL[i % 6, 1] * (1 - f) + PAL[(i + 1) % 6, 1] * f


CASES = {      # name: (h, break points); the last one's pieces take the Gauss-Legendre form
    "palette": (_palette_green, [k / 6 for k in range(7)]),
    "square wave": (lambda x: (np.mod(x, 1.0) < 0.3).astype(float), [0.0, 0.3, 1.0]),
    "sin^3": (lambda x: np.sin(2 * np.pi * x) ** 3, [0.0, 1.0]),
}


def _slope_reference(h, mu, s, n=50001):
    w = np.linspace(-8.0, 8.0, n)
    p = np.exp(-0.5 * w * w)
    p /= p.sum()
    return np.array([np.sum(h(m + s * w) * w * p) / s for m in mu])


@pytest.mark.parametrize("name", sorted(CASES))
def test_slope_matches_quadrature(name):
    h, edges = CASES[name]
    pf = series.build_function(h, edges)
    if name == "sin^3":
        assert pf.quadrature         # the quadrature pieces' slope is exercised
    mu = np.linspace(-0.5, 1.5, 41)
    for s in (0.01, 0.03, 0.07, 0.09, 0.2, 0.5):    # local form below 0.08, Fourier above
        mean, var, slope = series.moments(pf, GAUSS, Float(mu), Float(np.full_like(mu, s * s)), slope=True)
        ref = _slope_reference(h, mu, s)
        scale = max(1.0, float(np.max(np.abs(ref))))
        assert np.max(np.abs(np.asarray(slope, float) - ref)) < 2e-4 * scale, (name, s)
        plain = series.moments(pf, GAUSS, Float(mu), Float(np.full_like(mu, s * s)))
        assert np.array_equal(np.asarray(mean), np.asarray(plain[0]))      # the mean is unchanged


def test_slope_at_zero_sigma_is_finite():
    h, edges = CASES["square wave"]
    pf = series.build_function(h, edges)
    mu = np.array([0.1, 0.3, 0.5, 0.0])           # inside, on the jumps
    _, _, slope = series.moments(pf, GAUSS, Float(mu), Float(np.zeros(4)), slope=True)
    slope = np.asarray(slope, float)
    assert np.all(np.isfinite(slope)) and abs(slope[0]) < 1e-6 and abs(slope[2]) < 1e-6
    assert slope[1] < -1e4 and slope[3] > 1e4     # a jump at the mean: a (clamped) delta


def test_slope_costs_less_than_a_second_evaluation():
    """One evaluation with the slope against the mean alone: well under the two evaluations
    a difference quotient takes (op counts of the fused kernel)."""
    pf = series.build_function(*CASES["palette"])
    mu, var = Float(np.linspace(0, 1, 16)), Float(np.linspace(0, 0.04, 16))

    def ops(slope):
        return kernel_ops(lambda: series.moments(pf, GAUSS, mu + 0.0, var + 0.0, slope=slope))[1]
    assert ops(True) < 1.5 * ops(False)


def test_slope_is_for_the_gaussian_only():
    pf = series.build_function(*CASES["square wave"])
    with pytest.raises(ValueError, match="Gaussian kernel only"):
        series.moments(pf, KERNELS["box"], Float([0.2]), Float([0.01]), slope=True)


def _derivative_reference(h, mu, s, order, n=50001):
    """d^n/dm^n E h(m + s W) = E[h(m + s W) He_n(W)] / s^n (Stein's identity, n times)."""
    w = np.linspace(-8.0, 8.0, n)
    p = np.exp(-0.5 * w * w)
    p /= p.sum()
    he = np.polynomial.hermite_e.hermeval(w, [0.0] * order + [1.0])
    return np.array([np.sum(h(m + s * w) * he * p) / s ** order for m in mu])


@pytest.mark.parametrize("top", [2, 4])
@pytest.mark.parametrize("name", sorted(CASES))
def test_higher_derivatives_match_quadrature(name, top):
    """``derivatives=top``: d^k E h / d mean^k, k = 2..top, in both forms (the pieces' h^(k) and the
    ends' He_j phi terms; quadrature pieces' E[h He_k]; the Fourier series' (2 pi i k)^n c_k);
    the mean and the slope unchanged."""
    h, edges = CASES[name]
    pf = series.build_function(h, edges)
    mu = np.linspace(-0.5, 1.5, 41) + 0.0137    # off the jumps: there the reference's grid decides
    for s in (0.01, 0.03, 0.07, 0.09, 0.2, 0.5):
        var = Float(np.full_like(mu, s * s))
        mean, _, slope, *higher = series.moments(pf, GAUSS, Float(mu), var, derivatives=top)
        assert len(higher) == top - 1
        for order, got in enumerate(higher, start=2):
            ref = _derivative_reference(h, mu, s, order)
            scale = max(1.0, float(np.max(np.abs(ref))))
            assert np.max(np.abs(np.asarray(got, float) - ref)) < 1e-3 * scale, (name, s, order)
        plain = series.moments(pf, GAUSS, Float(mu), var, slope=True)
        assert np.array_equal(np.asarray(mean), np.asarray(plain[0]))
        assert np.array_equal(np.asarray(slope), np.asarray(plain[2]))


def test_derivative_order_is_checked():
    pf = series.build_function(*CASES["square wave"])
    with pytest.raises(ValueError, match="order 0 to 4"):
        series.moments(pf, GAUSS, Float([0.2]), Float([0.01]), derivatives=5)
