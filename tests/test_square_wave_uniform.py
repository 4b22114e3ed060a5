"""H(a fract(y) + b) with a uniform threshold (the library grid's line width): the tracer writes
the square wave as floor(y) - floor(y - c) (rewrites._square_wave_of_exact), so it stays exact
without host constants, a changed uniform needs no new trace, and gradients reach it."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest
from drjit.llvm.ad import Float

import mi_bandlimit as mb
from mi_bandlimit import ops as o


def lines(u, width=0.05, spacing=1.0):
    """1 on lines of ``width`` centred on multiples of ``spacing`` (the grid texture's lu)."""
    return o.heaviside(width - spacing * o.fract(u / spacing + 0.5 * width / spacing))


def scaled_wave(u, a=2.0, b=-0.6):
    """H(a fract(u) + b) for a uniform slope of either sign (or zero: H(b))."""
    return o.heaviside(a * o.fract(u) + b)


def below_reference(m, s, c):
    """float64 P(fract(Y) < c), Y ~ N(m, s^2): sum over periods of normal CDF differences."""
    c = min(max(c, 0.0), 1.0)
    if s == 0.0:
        return float(m - math.floor(m) < c)
    ks = np.arange(math.floor(m - 12 * s) - 1, math.ceil(m + 12 * s) + 2)
    cdf = lambda x: 0.5 * (1.0 + np.vectorize(math.erf)(x / (s * math.sqrt(2.0))))
    return float(np.sum(cdf(ks + c - m) - cdf(ks - m)))


MEANS = np.linspace(-1.3, 2.7, 23)


def test_traced_as_two_floors_with_the_plain_values_kept():
    prog = mb.trace(lines)
    ops = [n.op for n in prog.nodes]
    assert "floor" in ops and "fract_step" not in ops and set(prog.uniforms) == {"width", "spacing"}
    rng = np.random.default_rng(1)
    x = rng.uniform(-5, 5, 4000)
    for a, b in ((2.0, -0.6), (-3.0, 1.2), (0.0, 0.4), (0.0, -0.4), (1.0, 0.3)):
        sp = mb.smooth(scaled_wave, rule="none")
        got = np.array(sp(Float(x), sigma=0.0, uniforms={"a": a, "b": b}))
        want = (a * (x - np.floor(x)) + b > 0).astype(float)
        assert np.mean(got != want) < 1e-3, (a, b)          # float rounding at the jumps only


@pytest.mark.parametrize("width,spacing", [(0.05, 1.0), (0.3, 2.0), (1.5, 2.5)])
def test_gaussian_mean_is_exact_for_any_uniform_threshold(width, spacing):
    sp = mb.smooth(lines, rule="gaussian")
    c = width / spacing
    for s in (0.0, 0.003, 0.03, 0.2, 0.9, 4.0):
        got = np.array(sp(Float(MEANS), sigma=s, uniforms={"width": width, "spacing": spacing}))
        y = MEANS / spacing + 0.5 * c
        want = np.array([below_reference(m, s / spacing, c) for m in y])
        assert np.abs(got - want).max() < 2e-5, (s, np.abs(got - want).max())


def test_a_uniform_slope_of_either_sign():
    sp = mb.smooth(scaled_wave, rule="gaussian")
    for a, b in ((2.0, -0.6), (-3.0, 1.2), (0.0, 0.4)):
        got = np.array(sp(Float(MEANS), sigma=0.07, uniforms={"a": a, "b": b}))
        if a == 0.0:
            want = np.full(MEANS.shape, float(b > 0))
        else:
            below = np.array([below_reference(m, 0.07, -b / a) for m in MEANS])
            want = 1.0 - below if a > 0 else below
        assert np.abs(got - want).max() < 2e-5, (a, b)


@pytest.mark.parametrize("rule", ["gaussian", "box", "tent"])
def test_every_exact_kernel_agrees_with_the_constant_square_wave(rule):
    """With constants the tracer makes fract_step; with uniforms two floors: both exact."""
    const = mb.smooth(lambda u: lines(u, 0.3, 2.0), rule=rule)
    unif = mb.smooth(lines, rule=rule)
    for s in (0.01, 0.1, 0.5, 2.0):
        a = np.array(const(Float(MEANS), sigma=s))
        b = np.array(unif(Float(MEANS), sigma=s, uniforms={"width": 0.3, "spacing": 2.0}))
        assert np.abs(a - b).max() < 2e-5, (rule, s)


def test_gradient_reaches_the_threshold():
    sp = mb.smooth(lines, rule="gaussian")
    width = Float(0.3)
    dr.enable_grad(width)
    y = sp(Float(MEANS), sigma=0.1, uniforms={"width": width, "spacing": 2.0})
    dr.backward(dr.sum(y))
    grad = float(dr.grad(width)[0])
    h = 1e-4

    def total(w):
        return sum(below_reference(m / 2.0 + 0.25 * w, 0.05, w / 2.0) for m in MEANS)
    fd = (total(0.3 + h) - total(0.3 - h)) / (2 * h)
    assert abs(fd) > 1.0 and abs(grad - fd) < 2e-3 * abs(fd)
