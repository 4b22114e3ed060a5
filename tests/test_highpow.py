"""High powers against numerical convolution (float64 scipy quadrature).

* the core's ``pow`` rule for a large constant exponent, on a Gaussian operand and in the
  specular composite ``pow(max(x, 0), 50)`` (the brief's sweep: mu in [-0.2, 1.2],
  sigma in {0.001, 0.01, 0.05, 0.2});
* the library op ``cospow(x, p) = clamp(x, 0, 1)^p`` used by the shaders' specular terms.

Accuracy is measured as |got - truth| <= rtol |truth| + atol: relative where the value is
visible, absolute (1e-4 of the unit range of a display value) where it is not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from drjit.llvm.ad import Float
from scipy import integrate, special

import mi_bandlimit as mb
from mi_bandlimit import ops as o
from mi_bandlimit.shaders.highpow import cospow

MUS = np.linspace(-0.2, 1.2, 29).astype(np.float32)
SIGMAS = (0.001, 0.01, 0.05, 0.2)


def positive_moment(p: float, mu: float, s: float, hi: float = math.inf) -> float:
    """int_0^hi x^p phi_s(x - mu) dx in float64, split around the integrand's peak."""
    peak = (mu + math.sqrt(mu * mu + 4 * p * s * s)) / 2
    width = 1 / math.sqrt(p / peak ** 2 + 1 / s ** 2)

    def f(x):
        if x <= 0:
            return 0.0
        return math.exp(p * math.log(x) - (x - mu) ** 2 / (2 * s * s)) / (s * math.sqrt(2 * math.pi))
    edges = {0.0, peak + 80 * width + 80 * s}
    edges |= {max(0.0, peak + k * width) for k in (-30, -10, -4, -1, 0, 1, 4, 10, 30)}
    edges = sorted(e for e in edges if e <= hi) + ([hi] if hi < math.inf else [])
    return sum(integrate.quad(f, a, b, epsabs=0, epsrel=1e-13, limit=200)[0]
               for a, b in zip(edges[:-1], edges[1:]) if b > a)


def gaussian_power_moments(mu: float, s: float, n: int) -> list[float]:
    """E[X^k], k = 0..n for X ~ N(mu, s^2), float64 recurrence m_k = mu m_(k-1) + (k-1) s^2 m_(k-2)."""
    m = [1.0, mu]
    for k in range(2, n + 1):
        m.append(mu * m[-1] + (k - 1) * s * s * m[-2])
    return m


def smoothed(fn, sigma: float):
    g = mb.smooth(fn)
    mean, var = g.stats(Float(MUS), sigma=(sigma,))
    return np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64)


def check(got_m, got_v, truth, rtol_m, rtol_s, atol, what):
    """Compare mean and standard deviation against (mean, var) truths; report the worst case."""
    bad = []
    for mu, gm, gv, (tm, tv) in zip(MUS, got_m, got_v, truth):
        ts, gs = math.sqrt(max(tv, 0.0)), math.sqrt(max(gv, 0.0))
        if abs(gm - tm) > rtol_m * abs(tm) + atol:
            bad.append(f"mu={mu:.3f}: mean {gm:.6g} vs {tm:.6g}")
        if abs(gs - ts) > rtol_s * ts + atol * (1.0 + math.sqrt(abs(tm))):
            bad.append(f"mu={mu:.3f}: std {gs:.6g} vs {ts:.6g}")
    assert not bad, f"{what}: " + "; ".join(bad[:6])


# ---- the core's pow ----------------------------------------------------------------------------
@pytest.mark.parametrize("sigma", SIGMAS)
def test_core_pow50_of_a_gaussian(sigma):
    """pow(x, 50) of a Gaussian operand: the core's exact moments (no Hermite cancellation)."""
    got_m, got_v = smoothed(lambda x: o.pow(x, 50), sigma)
    truth = []
    for mu in MUS:
        m = gaussian_power_moments(float(mu), sigma, 100)
        truth.append((m[50], m[100] - m[50] ** 2))
    keep = np.array([abs(t[0]) < 1e9 and t[1] < 1e18 for t in truth])   # the core saturates at 1e9
    check(got_m[keep], got_v[keep], [t for t, k in zip(truth, keep) if k], 1e-4, 5e-2, 1e-6,
          f"pow(x, 50), sigma {sigma}")


@pytest.mark.parametrize("sigma", [*SIGMAS, 0.5])
def test_core_pow50_of_max(sigma):
    """The specular composite pow(max(x, 0), 50) against numerical convolution: one region
    (families.rectified; node by node, max's Gaussian model was off by factors 2-250 at sigma
    0.2 for mu in [0.15, 0.45], e.g. mu 0.2: 0.0013 vs 0.314)."""
    fn = lambda x: o.pow(o.max(x, 0.0), 50)
    assert "region rectified_power" in mb.smooth(fn).explain()
    got_m, got_v = smoothed(fn, sigma)
    truth = []
    for mu in MUS:
        m = positive_moment(50, float(mu), sigma)
        truth.append((m, positive_moment(100, float(mu), sigma) - m * m))
    keep = np.array([abs(t[0]) < 1e9 and t[1] < 1e18 for t in truth])   # the core saturates at 1e9
    # float32 variance E[f^2] - E[f]^2 of a narrow sigma loses digits (docs/shaders.md, "Known defects"): 5% on the std
    check(got_m[keep], got_v[keep], [t for t, k in zip(truth, keep) if k], 1e-3, 5e-2, 1e-4,
          f"pow(max(x, 0), 50), sigma {sigma}")


def test_rectified_powers_of_every_form_are_one_region():
    """max(x, 0) or max(0, x) or clamp(x, 0, 1) under a constant power >= 1; not below 1, not
    for a nonzero floor, and only where both nodes chose the Gaussian rule."""
    for fn in (lambda x: o.pow(o.max(0.0, x), 25), lambda x: o.pow(o.clamp(x, 0.0, 1.0), 50)):
        assert "region rectified_power" in mb.smooth(fn).explain()
    for fn in (lambda x: o.pow(o.max(x, 0.0), 0.5), lambda x: o.pow(o.max(x, 0.1), 50)):
        assert "rectified_power" not in mb.smooth(fn).explain()
    assert "rectified_power" not in mb.smooth(lambda x: o.pow(o.max(x, 0.0), 50), rule="box").explain()
    got_m, got_v = smoothed(lambda x: o.pow(o.clamp(x, 0.0, 1.0), 50), 0.2)
    want_m, want_v = smoothed(lambda x: cospow(x, 50), 0.2)
    assert np.allclose(got_m, want_m, rtol=1e-6, atol=1e-9) and np.allclose(got_v, want_v, rtol=1e-5, atol=1e-9)


# ---- the library's cospow ------------------------------------------------------------------------
@pytest.mark.parametrize("p", [25, 50, 100])
@pytest.mark.parametrize("sigma", [*SIGMAS, 0.5])
def test_cospow_matches_convolution(p, sigma):
    got_m, got_v = smoothed(lambda x: cospow(x, p), sigma)
    truth = []
    for mu in MUS:
        mu = float(mu)
        tail = 0.5 * special.erfc((1.0 - mu) / (sigma * math.sqrt(2.0)))
        m = positive_moment(p, mu, sigma, hi=1.0) + tail
        m2 = positive_moment(2 * p, mu, sigma, hi=1.0) + tail
        truth.append((m, m2 - m * m))
    # std: float32 cancellation in E[f^2] - E[f]^2 leaves ~sqrt(eps) = 2.4e-4 absolute
    check(got_m, got_v, truth, 1e-3, 2e-2, 3e-4, f"cospow(x, {p}), sigma {sigma}")


SQRT3, SQRT6 = math.sqrt(3.0), math.sqrt(6.0)


def compact_moments(kernel: str, p: float, mu: float, s: float) -> tuple[float, float]:
    """(E f, Var f) of f = clamp(x, 0, 1)^p under the box U[-sqrt3 s, sqrt3 s] or the tent of
    half-width sqrt6 s, by scipy quadrature split at the kinks (float64)."""
    h = (SQRT3 if kernel == "box" else SQRT6) * s

    def dens(x):
        return 1 / (2 * h) if kernel == "box" else max(1 - abs(x - mu) / h, 0.0) / h
    a, b = mu - h, mu + h
    pts = [q for q in (0.0, 1.0, mu) if a < q < b] or None
    f = lambda x: min(max(x, 0.0), 1.0) ** p  # noqa: E731
    m = integrate.quad(lambda x: f(x) * dens(x), a, b, points=pts, epsabs=0, epsrel=1e-12, limit=400)[0]
    m2 = integrate.quad(lambda x: f(x) ** 2 * dens(x), a, b, points=pts, epsabs=0, epsrel=1e-12,
                        limit=400)[0]
    return m, m2 - m * m


@pytest.mark.parametrize("kernel", ["box", "tent"])
@pytest.mark.parametrize("p", [25, 50])
@pytest.mark.parametrize("sigma", [*SIGMAS, 0.5])
def test_cospow_compact_kernels_match_convolution(kernel, p, sigma):
    g = mb.smooth(lambda x: cospow(x, p), rule=kernel)
    mean, var = g.stats(Float(MUS), sigma=(sigma,))
    truth = [compact_moments(kernel, p, float(mu), sigma) for mu in MUS]
    check(np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64), truth, 1e-3, 2e-2,
          3e-4, f"cospow(x, {p}) {kernel}, sigma {sigma}")


def test_cospow_stays_bounded_where_the_composite_explodes():
    """A wide footprint over R.V: cospow's mean stays in [0, 1]; pow(max(x, 0), 50) does not."""
    mus = Float(np.linspace(0.3, 0.95, 14).astype(np.float32))
    bounded = np.array(mb.smooth(lambda x: cospow(x, 50))(mus, sigma=(0.3,)))
    composite = np.array(mb.smooth(lambda x: o.pow(o.max(x, 0.0), 50))(mus, sigma=(0.3,)))
    assert np.all((bounded >= 0) & (bounded <= 1))
    assert composite.max() > 1e3


def test_cospow_plain_and_errors():
    x = np.linspace(-0.5, 1.5, 41).astype(np.float32)
    got = np.array(cospow(Float(x), 25))
    assert np.allclose(got, np.clip(x, 0, 1).astype(np.float64) ** 25, rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match="exponent must be a constant >= 1"):
        cospow(Float(x), 0.5)
