"""cospow's cheap Gaussian forms (the constant outside [0, 1], the moment series inside it)
against float64 quadrature, and the rule picking them per lane where they hold."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest

from conftest import Float
from mi_bandlimit.rv import RV
from mi_bandlimit.shaders import highpow
from test_highpow import positive_moment


def _regime(p: float) -> list[tuple[float, float]]:
    """(mu, s) pairs inside the series' regime: 2 p s <= SERIES_Z mu, mu + WINDOW s < 1."""
    out = []
    for mu in np.linspace(0.05, 0.97, 24):
        for f in (0.0, 0.1, 0.5, 1.0):
            s = f * highpow.SERIES_Z * mu / (2.0 * p)
            if mu + highpow.WINDOW * s < 1.0:
                out.append((float(np.float32(mu)), float(np.float32(s))))
    return out


@pytest.mark.parametrize("p", [25.0, 50.0, 100.0, 37.5])
def test_series_moments_match_quadrature(p):
    pts = _regime(p)
    mu = Float([m for m, _ in pts])
    s = Float([x for _, x in pts])
    mean, var = highpow.series_moments(mu, s * s, p)
    mean, var = np.array(mean, np.float64), np.array(var, np.float64)
    for k, (m, x) in enumerate(pts):
        if x == 0.0:
            assert mean[k] == pytest.approx(m ** p, rel=1e-5) and var[k] == 0.0
            continue
        e1 = positive_moment(p, m, x)
        e2 = positive_moment(2 * p, m, x)
        sd = math.sqrt(max(e2 - e1 * e1, 0.0))
        assert abs(mean[k] - e1) <= 2e-5 * e1 + 1e-30, (p, m, x, mean[k], e1)
        # the variance from the series' own coefficients: no E f^2 - (E f)^2 cancellation
        # (below 1e-37 it underflows float32)
        assert abs(var[k] - sd * sd) <= 2e-3 * sd * sd + 1e-37, (p, m, x, math.sqrt(var[k]), sd)


@pytest.mark.parametrize("p", [25.0, 50.0])
def test_rule_agrees_with_the_quadrature_on_every_lane(p):
    """The rule (cheap forms where they hold, quadrature elsewhere) against the quadrature
    alone, on lanes of every kind: below 0, above 1, series, near the kink at 1."""
    mus, ss = np.meshgrid(np.linspace(-0.3, 1.3, 33), np.geomspace(1e-4, 0.3, 12))
    mu, s = Float(mus.ravel().astype(np.float32)), Float(ss.ravel().astype(np.float32))
    x = RV(mu, s * s)
    got_m, got_v = highpow._gaussian(None, [x], 0.0, (p,))
    ref_m = highpow.clamped_moment(mu, s * s, p)
    ref_v = dr.maximum(highpow.clamped_moment(mu, s * s, 2 * p) - ref_m * ref_m, 0.0)
    gm, gv, rm, rv = (np.array(a, np.float64) for a in (got_m, got_v, ref_m, ref_v))
    assert np.all(np.abs(gm - rm) <= 1e-5 * np.abs(rm) + 1e-7)
    # the quadrature's variance carries float32 cancellation (~sqrt(eps) in std)
    assert np.all(np.abs(np.sqrt(gv) - np.sqrt(rv)) <= 1e-2 * np.sqrt(rv) + 3e-4)
    cheap = (mus.ravel() + 6 * ss.ravel() <= 0) | (mus.ravel() - 6 * ss.ravel() >= 1)
    assert np.all(gm[cheap & (mus.ravel() < 0)] == 0.0) and np.all(gm[cheap & (mus.ravel() > 1)] == 1.0)
    assert np.all(gv[cheap] == 0.0)
