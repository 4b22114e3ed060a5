"""The parallax mappings' shifted coordinates u' = u + h V.T (periodic/shifted.py): their
Gaussian moments, and the texture read through them, against float64 quadrature over the
pixel's Gaussian."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit import shaders
from mi_bandlimit.interpreter import Interpreter
from mi_bandlimit.periodic.shifted import find_shifted
from mi_bandlimit.shaders.parallax import apply_mapping
from parallax_support import VIEW, footprint_grid, height_np
from parallax_support import evaluate as _evaluate
from parallax_support import footprint as _footprint
from parallax_support import inputs as _inputs
from parallax_support import smooth as _smooth
from parallax_support import without_perturbed as _without_perturbed

CELL = 20.0
SIGMAS = (0.05, 0.2, 0.5, 1.0, 2.0, 4.0)


def _checker(u, v):
    s = o.heaviside(o.fract(u / CELL) - 0.5)
    t = o.heaviside(o.fract(v / CELL) - 0.5)
    return s * t + (1.0 - s) * (1.0 - t)


def _texture_fn(kind: str):
    def fn(u, v, n, view, dpdu, dpdv):
        u2, v2, _ = apply_mapping(kind, u, v, n, view, dpdu, dpdv)
        return _checker(u2, v2)
    return fn


def _plain_np(kind: str, what: str, u, v):
    """u' - u, (u' - u) (u - mu) (for Cov(u', u) - Var u), or the checker of (u', v')."""
    h = height_np(kind, u, v)
    u2, v2 = u + h * VIEW[0], v + h * VIEW[1]
    if what == "shift":
        return u2 - u
    if what == "texture":
        s = (u2 / CELL - np.floor(u2 / CELL)) > 0.5
        t = (v2 / CELL - np.floor(v2 / CELL)) > 0.5
        return (s == t).astype(float)
    raise ValueError(what)


def _reference(kind, what, mu, mv, F, n=1201):
    """E f, Var f of f(u, v) over the footprint F: midpoint rule on [-7, 7]^2 (float64; 1201^2
    points resolve a sigma-0.05 footprint's steps to ~1e-3)."""
    u, v, p = footprint_grid(mu, mv, F, n)
    f = _plain_np(kind, what, u, v)
    m = float(np.sum(p * f))
    return m, float(np.sum(p * f * f)) - m * m


def _means(kind: str):
    """Means on and off the checker's edges (u = 10 k, v = 10 k), away from the ripples' centre."""
    rng = np.random.default_rng(1)
    edge = lambda: 10.0 * np.round(rng.uniform(-5, 5, 6)) + rng.uniform(-1, 1, 6)  # noqa: E731
    free = lambda: rng.uniform(-50, 50, 6)  # noqa: E731
    mu, mv = np.concatenate([free(), edge()]), np.concatenate([edge(), free()])
    if kind == "ripples":
        mu = np.where(np.hypot(mu, mv) < 5.0, mu + 20.0, mu)
    return mu, mv


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
@pytest.mark.parametrize("shader", sorted(shaders.PAPER_NAMES))
def test_two_shifted_coordinates_in_every_parallax_shader_and_none_elsewhere(kind, shader):
    fn = shaders.get(shader)
    assert find_shifted(mb.trace(fn, shapes=shaders.shapes_for(fn))) == []
    mapped = shaders.compose(fn, kind)
    prog = mb.trace(mapped, shapes=shaders.shapes_for(mapped))
    found = find_shifted(prog)
    assert len(found) == 2, f"{shader} + {kind}: {len(found)} shifted coordinates"
    for q in found:
        assert prog.nodes[q.base].op == "input" and prog.nodes[q.base].name in ("u", "v")
        assert len(q.height.phases) == (1 if kind == "ripples" else 2)


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
def test_shifted_moments_against_quadrature(kind):
    """E u', Var u' and Cov(u', u) as the texture's rules see them (the region's mean, variance
    and gradient): the height's quadrature over the phases' Gaussian (16-point grid / 34-point
    lattice) and the statistical linearisation's split of Var h into a part correlated with
    the phases and an independent one. Per-node (the slope at the mean) for comparison."""
    mu, mv = _means(kind)
    fn = _texture_fn(kind)
    sp = _smooth(fn)
    with _without_perturbed():
        per_node = _smooth(fn)
    prog = sp.program
    (qu, _) = sorted(find_shifted(prog), key=lambda q: prog.nodes[q.base].name)
    # measured: ripples <= 2e-3 (the 16-point grid where it turns to its wide form, s_theta ~
    # P / 4); bumps <= 0.051 (the 34-point lattice on a footprint stretched over several
    # bumps, rho 0.7; 0.0033 elsewhere: E h of the rim's square root on the lattice)
    tol = 3e-3 if kind == "ripples" else 0.06
    worst = {}
    for s in SIGMAS:
        for rho in (0.0, 0.7):
            F = _footprint(s, rho)
            ref = np.array([[_reference(kind, "shift", a, b, F, n=401)[0],
                             _reference(kind, "shift", a, b, F, n=401)[1]] for a, b in zip(mu, mv)])
            # Cov(u', u) - Var u = Cov(h V.T, u): E[(u' - u) (u - mu)] by the same quadrature
            cov = np.array([_cov_shift_u(kind, a, b, F) for a, b in zip(mu, mv)])
            for label, smoothed in (("region", sp), ("per-node", per_node)):
                interp = Interpreter(smoothed, *_inputs(smoothed, mu, mv, F), None)
                interp.run()
                r = interp.rv[qu.root]
                g, gu = interp.grad(qu.root), interp.grad(qu.base)
                mean = np.array(r.mean) - mu
                var_shift = np.array(r.var) - s * s
                cov_gu = np.array(sum(x * y for x, y in zip(g, gu))) - s * s
                err = max(np.max(np.abs(mean - ref[:, 0])), np.max(np.abs(cov_gu - cov)),
                          np.max(np.abs(var_shift - (ref[:, 1] + 2 * cov))))
                worst[label] = max(worst.get(label, 0.0), err)
                if label == "region":
                    assert err <= tol, (s, rho, err)
    assert worst["region"] < 0.2 * worst["per-node"], worst


def _cov_shift_u(kind, mu, mv, F, n=401):
    """Cov(u' - u, u) by the midpoint rule of :func:`_reference`."""
    u, v, p = footprint_grid(mu, mv, F, n)
    return float(np.sum(p * _plain_np(kind, "shift", u, v) * (u - mu)))


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
def test_texture_of_the_shifted_coordinates_against_quadrature(kind):
    """The checker read through u', v' (the two-phase rule on the region's moments) against
    float64 quadrature. What is left is the texture's own nonlinearity in the shift within the
    footprint (measured RMS over the means: ripples <= 0.016, bumps <= 0.044, the bumps'
    worst at sigma 0.05 where the checker's edges lie on the bumps' rims, h ~ sqrt of the
    distance); per-node for comparison where the footprint covers one ripple or bump or more."""
    mu, mv = _means(kind)
    fn = _texture_fn(kind)
    sp = _smooth(fn)
    with _without_perturbed():
        per_node = _smooth(fn)
    tol = 0.02 if kind == "ripples" else 0.05
    for s in SIGMAS:
        for rho in (0.0, 0.7):
            F = _footprint(s, rho)
            ref = np.array([_reference(kind, "texture", a, b, F, n=801) for a, b in zip(mu, mv)])
            m, v = _evaluate(sp, mu, mv, F)
            m0, _ = _evaluate(per_node, mu, mv, F)
            rms, rms0 = np.sqrt(np.mean((m - ref[:, 0]) ** 2)), np.sqrt(np.mean((m0 - ref[:, 0]) ** 2))
            assert rms <= tol, (s, rho, rms)
            assert np.max(np.abs(v - ref[:, 1])) <= 3 * tol, (s, rho)
            if s >= 1.0:
                assert rms <= 0.5 * rms0, (s, rho, rms, rms0)


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
def test_sigma_zero_is_the_plain_texture(kind):
    mu, mv = _means(kind)
    m, v = _evaluate(_smooth(_texture_fn(kind)), mu, mv, _footprint(0.0, 0.0))
    np.testing.assert_allclose(m, _plain_np(kind, "texture", mu, mv), atol=1e-6)
    np.testing.assert_allclose(v, 0.0, atol=1e-6)


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
def test_gradients_through_the_shifted_coordinates_are_finite(kind):
    """d E[texture] / d(mean u) and / d sigma by reverse-mode AD: finite, and not all zero."""
    mu, mv = _means(kind)
    sp = _smooth(_texture_fn(kind))
    for s in (0.0, 0.05, 0.5, 4.0):
        means, rows = _inputs(sp, mu, mv, _footprint(s, 0.3))
        iu = sp.program.inputs.index("u")
        dr.enable_grad(means[iu])
        sigma = Float(s + 0 * mu)
        dr.enable_grad(sigma)
        rows[iu] = [sigma, Float(0 * mu)]
        (mean, var), = sp.evaluate(means, rows)
        dr.backward(dr.sum(mean) + dr.sum(var))
        for x in (means[iu], sigma):
            g = np.array(dr.grad(x))
            assert np.all(np.isfinite(g)), (s, g)
        assert s == 0.0 or np.any(np.array(dr.grad(means[iu])) != 0.0)


def test_grid_weights_and_slopes_match_the_wrapped_gaussian():
    """The 1-D grid's weights, Stein slopes and sin / cos leaves (host constants, one exp and
    recurrences) against the wrapped-Gaussian density (its images summed in float64) and its
    derivative at the grid's points, for sigmas from 0 (every point at the mean) through the
    local form to the wide Fourier form."""
    from mi_bandlimit.periodic.perturbed import POINTS_1D, WIDE_1D, _grid_1d
    period = 2.0 * math.pi
    sig = np.array([0.0, 1e-6, 0.01, 0.3, 0.7, 1.5, 3.0, 9.0])
    m = np.linspace(-40.0, 250.0, sig.size)
    pts, w, slopes = _grid_1d(0, Float(m), Float(sig * sig), period)
    span = np.where(sig < WIDE_1D * period, 8.0 * sig, period)
    d = span[None, :] * ((np.arange(POINTS_1D)[:, None] + 0.5) / POINTS_1D - 0.5)
    v = np.maximum(sig * sig, 1e-30)[None, :]
    images = [c * period for c in range(-40, 41)]
    dens = sum(np.exp(-(d + c) ** 2 / (2 * v)) for c in images)
    slope = sum((d + c) / v * np.exp(-(d + c) ** 2 / (2 * v)) for c in images)
    ref_w, ref_s = dens / dens.sum(0), slope / dens.sum(0)
    got_w = np.array([np.array(x) for x in w])
    got_s = np.array([np.array(x[0]) for x in slopes])
    np.testing.assert_allclose(got_w.sum(0), 1.0, atol=1e-6)
    np.testing.assert_allclose(got_w[:, 1:], ref_w[:, 1:], atol=2e-6)   # lane 0: all points at m
    np.testing.assert_allclose(got_s[:, 0], 0.0)
    scale = np.maximum(np.abs(ref_s).max(axis=0), 1e-12)     # slopes ~ 1 / sigma: per lane
    np.testing.assert_allclose(got_s[:, 1:] / scale[1:], ref_s[:, 1:] / scale[1:], atol=2e-5)
    z = m[None, :] + d
    for key, f in (("cos", np.cos), ("sin", np.sin)):
        got = np.array([np.array(p[(key, 0)]) for p in pts])
        np.testing.assert_allclose(got, f(z), atol=2e-5)
    np.testing.assert_allclose(np.array([np.array(p[0]) for p in pts]), z, rtol=1e-6, atol=1e-5)


def test_points_cost_few_ops_per_lane():
    """The lane-independent parts of the points are host constants (docs/parallax.md, "Cost"):
    kernel op counts of the 1-D grid's weights, slopes and leaves (1522 before) and of the
    lattice's (2910 before, with a 34-point trivial integrand) stay well below the old forms."""
    from mi_bandlimit.interpreter import kernel_ops
    from mi_bandlimit.periodic.perturbed import _grid_1d, _lattice_2d
    m, var = Float([0.3, 40.0]), Float([0.01, 9.0])
    dr.eval(m, var)

    def grid():
        pts, w, slopes = _grid_1d(0, m, var, 2.0 * math.pi)
        return [sum(wk * p[("sin", 0)] for wk, p in zip(w, pts)),
                sum(s[0] * p[("cos", 0)] for s, p in zip(slopes, pts))]

    class Ctx:
        Float = Float

    a, b, c = Float([0.01, 3.0]), Float([0.001, 0.2]), Float([0.02, 2.0])
    dr.eval(a, b, c)

    def lattice():
        pts, w, slopes = _lattice_2d(Ctx(), (0, 1), [m, m], [[a, b], [b, c]], 1.0)
        return [sum(wk * p[0] * p[1] for wk, p in zip(w, pts)),
                sum(s[0] * p[0] + s[1] * p[1] for s, p in zip(slopes, pts))]

    assert kernel_ops(grid)[1] <= 900
    assert kernel_ops(lattice)[1] <= 2600
