"""Stability sweep: every op under every rule stays finite for any finite input and any sigma >= 0.

sigma in {0, 1e-30, 1e-6, 1, 1e3, 1e6}; means at and around every singularity (0 for log, sqrt,
1/x, negative / fractional powers, step, sign and abs; pi/2 for tan; +-1 for asin / acos;
integers for fract / floor) and large |mu| (1e4, 1e6). Checked: no NaN / Inf and a
non-negative variance; bounded ops stay in their range (with a variance of at most the square of
half the range); for sigma >> |mu| the periodic ops tend to their average (sin, cos -> 0,
fract -> 1/2) and the other bounded ops to theirs, and nothing exceeds the engine's saturation
(|mean| <= 1e9, var <= 1e18).

Ops are evaluated three at a time as the channels of one colour shader (one kernel each).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import ops as o
from mi_bandlimit.smooth import BIG

from conftest import Float  # noqa: E402

RULES = mb.RULES          # every tuner rule, from the family registry
SIGMAS = (0.0, 1e-30, 1e-6, 1.0, 1e3, 1e6)
_around = [0.0, 1e-7, -1e-7, 1e-3, -1e-3, 0.5, -0.5, 1.0, -1.0, 1.0 + 1e-6, 1.0 - 1e-6,
           -1.0 + 1e-6, -1.0 - 1e-6, 2.0, -2.0, 37.0, math.pi / 2, -math.pi / 2,
           math.pi / 2 + 1e-4, math.pi / 2 - 1e-4, 3 * math.pi / 2, 1e4, -1e4, 1e4 + 0.5, 1e6, -1e6]
MUS = np.array(_around, dtype=np.float32)

# name -> (shader of one input, (lo, hi) range or None, large-sigma average or None)
UNARY = {
    "neg": (lambda x: -x, None, None),
    "sin": (o.sin, (-1.0, 1.0), 0.0),
    "cos": (o.cos, (-1.0, 1.0), 0.0),
    "tan": (o.tan, None, None),
    "asin": (o.asin, (-math.pi / 2, math.pi / 2), None),
    "acos": (o.acos, (0.0, math.pi), None),
    "atan": (o.atan, (-math.pi / 2, math.pi / 2), 0.0),
    "sinh": (o.sinh, None, None),
    "cosh": (o.cosh, None, None),
    "tanh": (o.tanh, (-1.0, 1.0), 0.0),
    "exp": (o.exp, None, None),
    "log": (o.log, None, None),
    "sqrt": (o.sqrt, None, None),
    "abs": (o.abs, None, None),
    "sign": (o.sign, (-1.0, 1.0), 0.0),
    "heaviside": (o.heaviside, (0.0, 1.0), 0.5),
    "floor": (o.floor, None, None),
    "fract": (o.fract, (0.0, 1.0), 0.5),
    "min(x,1/2)": (lambda x: o.min(x, 0.5), None, None),
    "max(x,1/2)": (lambda x: o.max(x, 0.5), None, None),
    "1/x": (lambda x: 1.0 / x, None, None),
    "x/1e-4": (lambda x: x / 1e-4, None, None),
    "atan2(x,-1)": (lambda x: o.atan2(x, -1.0), (-math.pi, math.pi), None),
    "atan2(1,x)": (lambda x: o.atan2(1.0, x), (-math.pi, math.pi), None),
    "select(x>0,x,-x)": (lambda x: o.select(x > 0.0, x, -x), None, None),
    "smoothstep": (lambda x: o.smoothstep(-1.0, 1.0, x), None, None),   # composite: see below
    "mod(x,0.7)": (lambda x: o.mod(x, 0.7), (0.0, 0.7), 0.35),
}
for _p in (0, 2, 3, 8, 25, 50, 0.5, 1.5, -0.5, -1, -2, -3, -1.5):
    UNARY[f"pow{_p}"] = ((lambda p: lambda x: o.pow(x, p))(_p), None, None)

COMPOSITES = {"mod(x,0.7)", "smoothstep", "select(x>0,x,-x)"}

BINARY = {
    "add": lambda x, y: x + y, "sub": lambda x, y: x - y, "mul": lambda x, y: x * y,
    "div": lambda x, y: x / y, "min": o.min, "max": o.max,
    "atan2": o.atan2, "select": lambda x, y: o.select(o.heaviside(x), x, y),
}


def _groups(names, n=3):
    return [names[i:i + n] for i in range(0, len(names), n)]


def _grid():
    m, s = np.meshgrid(MUS, np.array(SIGMAS, dtype=np.float32), indexing="ij")
    return m.ravel(), s.ravel()


def _check_finite(name, rule, mean, var, where):
    bad = ~np.isfinite(mean) | ~np.isfinite(var) | (var < 0)
    if bad.any():
        i = int(np.argmax(bad))
        pytest.fail(f"{name} [{rule}]: mean {mean[i]}, var {var[i]} at {where(i)}")
    assert np.all(np.abs(mean) <= BIG) and np.all(var <= BIG * BIG), f"{name} [{rule}] saturation"


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("names", _groups(list(UNARY)), ids=lambda g: "+".join(g))
def test_unary_ops_stay_finite_and_in_range(names, rule):
    fns = [UNARY[n][0] for n in names] + [lambda x: 0.0] * (3 - len(names))
    g = mb.smooth(lambda x: o.vec3(fns[0](x), fns[1](x), fns[2](x)), rule=rule, samples=4)
    mu, s = _grid()
    mean, var = g.stats(Float(mu), sigma=Float(s))
    for c, name in enumerate(names):
        m, v = np.array(mean[c], dtype=np.float64), np.array(var[c], dtype=np.float64)
        _check_finite(name, rule, m, v, lambda i: f"mu={mu[i]:.9g} sigma={s[i]:.3g}")
        bounds, average = UNARY[name][1], UNARY[name][2]
        if bounds is not None:
            lo, hi = bounds
            tol = 1e-6 * max(1.0, hi - lo)
            assert np.all(m >= lo - tol) and np.all(m <= hi + tol), \
                f"{name} [{rule}]: mean leaves [{lo}, {hi}]: {m.min()}..{m.max()}"
            if name not in COMPOSITES:   # an mc node downstream may sample past a composite's range
                assert np.all(v <= (0.5 * (hi - lo)) ** 2 * (1 + 1e-6)), f"{name} [{rule}]: variance"
        if average is not None and rule in ("dorn", "gaussian", "box", "tent"):
            wide = (s >= 1e6) & (np.abs(mu) <= 100.0)
            dev = np.abs(m[wide] - average)
            assert np.all(dev < 1e-2), \
                f"{name} [{rule}]: at sigma 1e6 the mean should be ~{average}, got {m[wide]}"


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("name", list(BINARY))
def test_binary_ops_stay_finite(name, rule):
    pts = np.array([0.0, 1e-7, -1e-3, 0.5, -1.0, 1.0 + 1e-6, 37.0, 1e4, -1e6], dtype=np.float32)
    sig = np.array([0.0, 1e-30, 1e-6, 1.0, 1e6], dtype=np.float32)
    X, Y, SX, SY = (a.ravel() for a in np.meshgrid(pts, pts, sig, sig, indexing="ij"))
    g = mb.smooth(BINARY[name], rule=rule, samples=4, rho="affine" if rule != "none" else "zero")
    mean, var = g.stats(Float(X), Float(Y), sigma=(Float(SX), Float(SY)))
    m, v = np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64)
    _check_finite(name, rule, m, v, lambda i: f"mu=({X[i]:.9g}, {Y[i]:.9g}) "
                                              f"sigma=({SX[i]:.3g}, {SY[i]:.3g})")
    if name == "atan2":
        assert np.all(np.abs(m) <= math.pi * (1 + 1e-6))
    # correlated inputs (a full covariance) are as safe
    cov = ((Float(SX * SX), Float(0.5 * SX * SY)), (Float(0.5 * SX * SY), Float(SY * SY)))
    mean, var = g.stats(Float(X), Float(Y), cov=cov)
    _check_finite(name + " (cov)", rule, np.array(mean, dtype=np.float64),
                  np.array(var, dtype=np.float64), lambda i: f"mu=({X[i]:.9g}, {Y[i]:.9g})")


@pytest.mark.parametrize("rule", ["gaussian", "box", "tent", "dorn"])
def test_wide_kernels_tend_to_the_average(rule):
    """sigma far above the feature size: the periodic ops' averages, for sigma 1e3 and 1e6 at
    moderate means (|mu| <= 37)."""
    mu = np.array([0.0, 0.25, 0.5, 1.0, -3.0, 37.0, math.pi / 2], dtype=np.float32)
    for sigma in (1e3, 1e6):
        s = np.full_like(mu, sigma)
        shader = lambda x: o.vec3(o.sin(x) + o.cos(3.0 * x), o.fract(x), o.heaviside(o.sin(x)))  # noqa: E731
        mean, var = mb.smooth(shader, rule=rule).stats(Float(mu), sigma=Float(s))
        np.testing.assert_allclose(np.array(mean[0]), 0.0, atol=1e-2)
        np.testing.assert_allclose(np.array(mean[1]), 0.5, atol=1e-2)
        if rule != "dorn":   # Dorn: H(sin x) sees sin's std-dev, capped at 1: not the average
            np.testing.assert_allclose(np.array(mean[2]), 0.5, atol=1e-2)
            # var -> the variance of the op's values over a period: fract ~ U[0, 1): 1/12
            np.testing.assert_allclose(np.array(var[1]), 1.0 / 12.0, rtol=2e-2)


@pytest.mark.parametrize("rule", ["gaussian", "box", "tent"])
def test_clamp_of_a_wide_input_stays_in_range(rule):
    mu = np.array([0.0, 0.5, 1e4, -3.0], dtype=np.float32)
    for sigma in (1e3, 1e6):
        mean, _ = mb.smooth(lambda x: o.vec3(o.clamp(x, 0.0, 1.0), o.smoothstep(0.0, 1.0, x), 0.0),
                            rule=rule).stats(Float(mu), sigma=Float(np.full_like(mu, sigma)))
        for c in (0, 1):
            m = np.array(mean[c])
            assert np.all((m >= -1e-6) & (m <= 1 + 1e-6)), (c, sigma, m)


@pytest.mark.parametrize("rule", ["gaussian", "box", "tent"])
def test_overflow_saturates_instead_of_vanishing(rule):
    """Past float32, the mean saturates at +-1e9 and the variance at 1e18: an overflowed second
    moment must not become inf - inf = NaN -> 0 (a 'certain' value downstream)."""
    cases = [("pow25", lambda x: o.pow(x, 25), (1e4, -1e4, 50.0), (1.0, 1.0, 10.0), (1, -1, 1)),
             ("pow50", lambda x: o.pow(x, 50), (1e4, -1e4, 50.0), (1.0, 1.0, 10.0), (1, 1, 1)),
             ("pow8", lambda x: o.pow(x, 8), (1e4, -1e4, 50.0), (1.0, 1.0, 10.0), (1, 1, 1)),
             ("exp", o.exp, (1e4, 79.0, 50.0), (1.0, 0.01, 10.0), (1, 1, 1))]
    for name, fn, mus, sigmas, signs in cases:
        mean, var = mb.smooth(fn, rule=rule).stats(Float(mus), sigma=Float(sigmas))
        np.testing.assert_allclose(np.array(mean, dtype=np.float64), np.array(signs) * BIG,
                                   rtol=1e-6, err_msg=f"{name} [{rule}] mean")
        np.testing.assert_allclose(np.array(var, dtype=np.float64), BIG * BIG, rtol=1e-6,
                                   err_msg=f"{name} [{rule}] variance")
