"""Reverse-mode derivatives through the quadratic-phase region (sin_quadratic's rule): finite,
and equal to finite differences of the smoothed mean. The render-time forms (the series'
recurrence in n with steps up to e^80, the weak-curvature recurrences in k) made inf * 0 = NaN
in a reverse pass on a third of the footprints; with derivatives each term has its own exponent
(quadratic.direct_sum) and the weak form is not taken."""

from __future__ import annotations

import drjit as dr
import numpy as np
from drjit.llvm.ad import Float

import mi_bandlimit as mb
from mi_bandlimit import ops as o


def phase(u, v, t=0.3):
    """sin_quadratic's pattern, its rotation a uniform t."""
    a, b, c = 3.0 * o.cos(t) + 0.01, 3.0 * o.sin(t) + 0.01, 3.0 * o.sin(t) * o.cos(t) + 0.01
    y = v + 55.0
    return o.fract(0.2 * o.sin(u + y) + 0.003 * (a * u ** 2 + b * y ** 2 + c * u * y))


def _footprints(seed: int, n: int = 800, lo: float = 1e-3):
    rng = np.random.default_rng(seed)
    sig = np.exp(rng.uniform(np.log(lo), np.log(10.0), (2, n)))     # local, series and flat lanes
    return rng.uniform(0, 200, n), rng.uniform(0, 200, n), sig[0], sig[1]


def test_reverse_pass_is_finite():
    sp = mb.smooth(phase)
    assert "region quadratic" in sp.explain()
    mu, mv, su, sv = _footprints(0)
    u, t = Float(mu), Float(0.3)
    dr.enable_grad(u, t)
    m = sp(u, Float(mv), sigma=(Float(su), Float(sv)), uniforms={"t": t})
    assert not np.isnan(np.array(m)).any()
    dr.backward(dr.sum(m))
    gu, gt = np.array(dr.grad(u)), float(dr.grad(t)[0])
    assert np.isfinite(gu).all() and np.isfinite(gt)


def test_derivatives_match_finite_differences():
    """Footprints wide enough (the phase's sd >= 0.2 period) that the differences' steps move
    the phase by at most 0.01 period: lane by lane in t (forward mode) and in the u mean."""
    sp = mb.smooth(phase)
    mu, mv, su, sv = _footprints(1, lo=0.05)
    sig = (Float(su), Float(sv))

    def mean(du=0.0, t=0.3):
        return np.array(sp(Float(mu + du), Float(mv), sigma=sig, uniforms={"t": t}), dtype=np.float64)
    t = Float(0.3)
    dr.enable_grad(t)
    m = sp(Float(mu), Float(mv), sigma=sig, uniforms={"t": t})
    dr.forward(t)
    gt = np.array(dr.grad(m), dtype=np.float64)
    h = 1e-4
    fdt = (mean(t=0.3 + h) - mean(t=0.3 - h)) / (2 * h)
    ok = np.abs(gt - fdt) <= 0.03 * np.abs(fdt) + 0.05
    assert ok.mean() > 0.98, ok.mean()
    u = Float(mu)
    dr.enable_grad(u)
    m = sp(u, Float(mv), sigma=sig)
    dr.backward(dr.sum(m))
    gu = np.array(dr.grad(u), dtype=np.float64)
    hu = 1e-3
    fdu = (mean(du=hu) - mean(du=-hu)) / (2 * hu)
    ok = np.abs(gu - fdu) <= 0.03 * np.abs(fdu) + 0.01
    assert ok.mean() > 0.98, ok.mean()
