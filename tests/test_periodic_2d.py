"""Tiled discs of two phases (circles, color_circles): detection and the Gaussian moments against
a float64 reference (conditional on u exactly: the disc's chord in v; u by the midpoint rule)."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest
from scipy.special import ndtr

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit import shaders
from mi_bandlimit.periodic.disc2d import find_discs
from mi_bandlimit.periodic.family import node_rules_only
from mi_bandlimit.shaders.paper import CELL, _circle_cell

R0 = 25.0 / 3.0


def circle_cell(u, v):
    rho, r0 = _circle_cell(u, v)
    return 0.5 - 0.5 * o.sign(rho - r0)


def _color_radius(i, j):
    return R0 * (0.8 + 0.1 * np.sin(i + j) + 0.1 * np.cos(i - j))


def color_cell(u, v):
    rho, r0 = _circle_cell(u, v)
    i, j = o.floor(u / CELL), o.floor(v / CELL)
    return 0.5 - 0.5 * o.sign(rho - r0 * (0.8 + 0.1 * o.sin(i + j) + 0.1 * o.cos(i - j)))


def _reference(radius, mu, mv, F, n=20001):
    """E h (h = 1 inside a disc of centre (10, 10) + 20 (i, j), radius radius(i, j)) for
    (u, v) = (mu, mv) + F W: u = mu + a W1, v | W1 ~ N(mv + b W1, d^2)."""
    return _reference_weighted(radius, mu, mv, F, np.ones_like, n)[0]


def _evaluate(sp, mu, mv, F):
    z = 0.0 * mu
    out = sp.evaluate([Float(mu), Float(mv)], [[Float(F[0][0] + z), Float(F[0][1] + z)],
                                                 [Float(F[1][0] + z), Float(F[1][1] + z)]])
    return np.array(out[0][0], dtype=np.float64), np.array(out[0][1], dtype=np.float64)


CASES = [("circle", circle_cell, lambda i, j: R0 + 0.0 * i), ("color", color_cell, _color_radius)]


# (F / sigma, largest sigma in cells where the rule is within 1e-3): isotropic, anisotropic,
# correlated; strongly correlated and elongated (minor axis 0.14 sigma) only while the local
# form's cells hold the footprint (docs/periodic.md, tiled discs)
SHAPES = [([[1.0, 0.0], [0.0, 1.0]], 9.0), ([[1.0, 0.0], [0.0, 0.3]], 9.0),
          ([[1.0, 0.0], [0.6, 0.8]], 9.0), ([[0.5, 0.0], [-0.9, 0.3]], 0.3)]


@pytest.mark.parametrize("name,fn,radius", CASES, ids=[c[0] for c in CASES])
def test_disc_moments_match_the_float64_reference(name, fn, radius):
    sp = mb.smooth(fn, rule="gaussian")
    assert [r.family for r in sp.plan.regions.values()] == ["disc2d"]
    rng = np.random.default_rng(3)
    # color: the wide form averages the coverage over the cells' radii (exact for one radius)
    cells = (0.005, 0.02, 0.05, 0.1, 0.15) if name == "color" else (0.005, 0.02, 0.05, 0.1, 0.15,
                                                                    0.3, 1.0, 3.0)
    for s_cells in cells:
        s = s_cells * CELL
        for shape, upto in SHAPES:
            if s_cells > upto:
                continue
            F = (np.asarray(shape) * s).tolist()
            # near a disc's edge (where the rule matters most) and anywhere
            ang = rng.uniform(0, 2 * math.pi, 4)
            mu = np.concatenate([10.0 + R0 * np.cos(ang) + rng.uniform(-2, 2, 4) * s,
                                 rng.uniform(-40.0, 40.0, 3)])
            mv = np.concatenate([30.0 + R0 * np.sin(ang) + rng.uniform(-2, 2, 4) * s,
                                 rng.uniform(-40.0, 40.0, 3)])
            m, v = _evaluate(sp, mu, mv, F)
            for k in range(len(mu)):
                e1 = _reference(radius, mu[k], mv[k], F)
                assert abs(m[k] - e1) < 1e-3, (s_cells, F, mu[k], mv[k], m[k], e1)
                assert abs(v[k] - e1 * (1.0 - e1)) < 2e-3, (s_cells, F, v[k], e1)


def test_sigma_zero_is_the_plain_value_and_gradients_are_finite():
    sp = mb.smooth(color_cell, rule="gaussian")
    rng = np.random.default_rng(5)
    mu, mv = rng.uniform(-60.0, 60.0, 64), rng.uniform(-60.0, 60.0, 64)
    m, v = _evaluate(sp, mu, mv, [[0.0, 0.0], [0.0, 0.0]])
    rho = np.hypot(np.mod(mu, CELL) - 10.0, np.mod(mv, CELL) - 10.0)
    plain = (rho < _color_radius(np.floor(mu / CELL), np.floor(mv / CELL))) * 1.0
    assert np.array_equal(m, plain) and np.all(v == 0.0)
    u, w = Float(mu), Float(mv)
    dr.enable_grad(u, w)
    s = Float(0.5 + 0.0 * mu)
    out = sp.evaluate([u, w], [[s, 0.0], [0.0, s]])
    dr.backward(dr.sum(out[0][0]))
    gu, gv = np.array(dr.grad(u)), np.array(dr.grad(w))
    assert np.all(np.isfinite(gu)) and np.all(np.isfinite(gv)) and np.any(gu != 0.0)


@pytest.mark.parametrize("name", ["circles", "color_circles"])
def test_the_region_is_found_on_the_paper_shaders(name):
    fn = shaders.get(name)
    sp = mb.smooth(fn, shapes=shaders.shapes_for(fn))
    assert "region disc2d" in sp.explain()
    boxed = mb.smooth(fn, rule="box", shapes=shaders.shapes_for(fn))
    assert not any(r.family == "disc2d" for r in boxed.plan.regions.values())


def test_not_a_disc_is_not_claimed():
    for fn in (lambda u, v: o.sign(o.sqrt(o.fract(u) ** 2 + o.fract(v) ** 2) - 0.3),   # crosses the cell
               lambda u, v: o.sign(o.sqrt((o.fract(u) - 0.5) ** 2 + (o.fract(u) - 0.5) ** 2) - 0.3),
               lambda u, v, e=0.3: o.sign(o.sqrt((o.fract(u) - 0.5) ** 2 + (o.fract(v) - 0.5) ** 2) - e)):
        sp = mb.smooth(fn, rule="gaussian")
        assert not any(r.family == "disc2d" for r in sp.plan.regions.values())
    p = mb.trace(lambda u, v: o.sign(o.sqrt((o.fract(u) - 0.5) ** 2 + (o.fract(v) - 0.5) ** 2) - 0.3))
    assert len(find_discs(p)) == 1


def test_the_disc_rule_beats_the_node_rules_near_an_edge():
    with node_rules_only():
        per_node = mb.smooth(circle_cell, rule="gaussian")
    sp = mb.smooth(circle_cell, rule="gaussian")
    s = 0.05 * CELL
    F = [[s, 0.0], [0.0, s]]
    mu, mv = np.array([10.0 + R0, 10.0, 12.0]), np.array([10.0, 10.0 - R0, 12.0])
    ref = np.array([_reference(CASES[0][2], a, b, F) for a, b in zip(mu, mv)])
    err_after = np.max(np.abs(_evaluate(sp, mu, mv, F)[0] - ref))
    err_before = np.max(np.abs(_evaluate(per_node, mu, mv, F)[0] - ref))
    assert err_after < 1e-3 < 0.01 < err_before


def test_the_cell_loop_matches_the_unrolled_cells_under_ad():
    """Without derivatives the nine cells run as one symbolic loop with a per-packet gate; with
    them, unrolled with a select: the same values (local form, small and elongated footprints)."""
    sp = mb.smooth(color_cell, rule="gaussian")
    rng = np.random.default_rng(11)
    mu, mv = rng.uniform(-60.0, 60.0, 256), rng.uniform(-60.0, 60.0, 256)
    for F in ([[0.4, 0.0], [0.0, 0.4]], [[0.3, 0.0], [0.0, 6.0]], [[1.0, 0.0], [1.4, 0.8]]):
        plain = _evaluate(sp, mu, mv, F)[0]
        u, w = Float(mu), Float(mv)
        dr.enable_grad(u, w)
        z = 0.0 * mu
        out = sp.evaluate([u, w], [[Float(F[0][0] + z), Float(F[0][1] + z)],
                                   [Float(F[1][0] + z), Float(F[1][1] + z)]])
        traced = np.array(dr.detach(out[0][0]), dtype=np.float64)
        assert np.max(np.abs(plain - traced)) < 1e-6, F
        assert np.any((plain > 1e-3) & (plain < 1.0 - 1e-3))


def _elongated(major: float, minor: float, angle: float) -> list:
    """F (phase units times CELL) of a footprint with these principal sigmas (cells), the major
    axis at ``angle`` radians from u: the plane seen at a grazing angle (docs/periodic.md)."""
    c, s = math.cos(angle), math.sin(angle)
    return (CELL * np.array([[major * c, -minor * s], [major * s, minor * c]])).tolist()


# (major, minor) in cells, angles: the plane's grazing footprints (minor below the series'
# 0.08 cell, major up to several cells; along v, diagonal with correlation -0.998, and between)
ELONGATED = [(major, minor) for major in (0.3, 0.7, 1.5, 3.0) for minor in (0.005, 0.03, 0.07)]
ANGLES = (0.5 * math.pi, -0.25 * math.pi, 0.25 * math.pi + 0.02, 0.3, 0.5 * math.pi - 0.02, 0.05)
# either side of the local / wide switch (minor axis 0.08 cell) and below the local form's
# 4-cell major axis: one radius only (color's wide form is the cell-averaged coverage)
SWITCH = [(1.0, 0.079), (1.0, 0.081), (3.9, 0.05)]


@pytest.mark.parametrize("name,fn,radius", CASES, ids=[c[0] for c in CASES])
def test_elongated_correlated_footprints_match_the_float64_reference(name, fn, radius):
    sp = mb.smooth(fn, rule="gaussian")
    rng = np.random.default_rng(7)
    for major, minor in ELONGATED + (SWITCH if name == "circle" else []):
        for angle in ANGLES:
            F = _elongated(major, minor, angle)
            ang = rng.uniform(0, 2 * math.pi, 3)
            mu = np.concatenate([10.0 + R0 * np.cos(ang), rng.uniform(-40.0, 40.0, 3)])
            mv = np.concatenate([30.0 + R0 * np.sin(ang), rng.uniform(-40.0, 40.0, 3)])
            m, v = _evaluate(sp, mu, mv, F)
            for k in range(len(mu)):
                e1 = _reference(radius, mu[k], mv[k], F)
                assert abs(m[k] - e1) < 1e-3, (major, minor, angle, mu[k], mv[k], m[k], e1)
                assert abs(v[k] - e1 * (1.0 - e1)) < 2e-3, (major, minor, angle, v[k], e1)


# --- a disc times a sinusoid of the same phases (color_circles' colour factors) ---

def _red(u):
    return 0.6 + 0.4 * np.sin(u / 10.0)


def _reference_weighted(radius, mu, mv, F, g, n=20001):
    """(E[h g(u)], E[h g(u)^2]) (h: the discs of :func:`_reference`): u by the midpoint rule,
    the disc's chord in v exact given u."""
    cov = np.asarray(F) @ np.asarray(F).T
    a = math.sqrt(max(cov[0, 0], 0.0))
    b = cov[0, 1] / a if a > 0 else 0.0
    d = math.sqrt(max(cov[1, 1] - b * b, 0.0))
    w = -9.0 + 18.0 * (np.arange(n) + 0.5) / n
    pw = np.exp(-0.5 * w * w)
    pw /= pw.sum()
    u, vm = mu + a * w, mv + b * w
    i = np.floor(u / CELL)
    inside = np.zeros_like(u)
    jc = np.floor(mv / CELL)
    span = int(math.ceil(9.0 * (abs(b) + d) / CELL)) + 1
    for j in np.arange(jc - span, jc + span + 1):
        r = radius(i, j)
        half = np.sqrt(np.maximum(r * r - (u - CELL * i - 10.0) ** 2, 0.0))
        lo, hi = CELL * j + 10.0 - half, CELL * j + 10.0 + half
        inside += np.where(half > 0, ndtr((hi - vm) / d) - ndtr((lo - vm) / d), 0.0) if d > 0 else \
            (vm > lo) & (vm < hi)
    gu = g(u)
    return float(np.sum(pw * inside * gu)), float(np.sum(pw * inside * gu * gu))


def color_red(u, v):
    return color_cell(u, v) * (0.6 + 0.4 * o.sin(u / 10.0))


def color_blue(u, v):
    return color_cell(u, v) * (0.5 + 0.5 * o.cos(v / 10.0))


def _blue(v):
    return 0.5 + 0.5 * np.cos(v / 10.0)


# footprints (cells): round, elongated along u, along v, correlated; the local form's range
FACTOR_SHAPES = ([(s, s, 0.0) for s in (0.005, 0.02, 0.05, 0.1, 0.15)]
                 + [(major, minor, angle) for major in (0.05, 0.2, 0.5, 1.0, 2.0)
                    for minor in (0.005, 0.03, 0.07) for angle in (0.0, 0.5 * math.pi, 0.7, -0.25 * math.pi)])


@pytest.mark.parametrize("channel", ["red", "blue"])
def test_disc_times_a_sinusoid_matches_the_float64_reference(channel):
    """E[disc(u, v) g] with g = 0.6 + 0.4 sin(u / 10) (red) or 0.5 + 0.5 cos(v / 10) (blue): the
    disc and g are functions of the same phases (the per-node product takes them independent)."""
    fn = color_red if channel == "red" else color_blue
    sp = mb.smooth(fn, rule="gaussian")
    rng = np.random.default_rng(13)
    for major, minor, angle in FACTOR_SHAPES:
        F = _elongated(major, minor, angle)
        ang = rng.uniform(0, 2 * math.pi, 3)
        mu = np.concatenate([10.0 + R0 * np.cos(ang) + rng.uniform(-2, 2, 3) * major * CELL,
                             rng.uniform(-40.0, 40.0, 2)])
        mv = np.concatenate([30.0 + R0 * np.sin(ang) + rng.uniform(-2, 2, 3) * major * CELL,
                             rng.uniform(-40.0, 40.0, 2)])
        m, v = _evaluate(sp, mu, mv, F)
        for k in range(len(mu)):
            if channel == "red":
                e1, e2 = _reference_weighted(_color_radius, mu[k], mv[k], F, _red)
            else:       # g of v: the reference conditions on v (the discs are symmetric in u, v)
                e1, e2 = _reference_weighted(_color_radius, mv[k], mu[k], [F[1], F[0]], _blue)
            assert abs(m[k] - e1) < 1e-3, (major, minor, angle, mu[k], mv[k], m[k], e1)
            assert abs(v[k] - (e2 - e1 * e1)) < 2e-3, (major, minor, angle, v[k], e2 - e1 * e1)


def test_disc_times_a_sinusoid_wide_form_matches_the_float64_reference():
    """The wide form (the disc's series, each frequency shifted by the sinusoid's): one radius
    (a per-cell radius' series is the coverage averaged over the cells), footprints past the
    local form's."""
    sp = mb.smooth(lambda u, v: circle_cell(u, v) * (0.6 + 0.4 * o.sin(u / 10.0)), rule="gaussian")
    rng = np.random.default_rng(17)
    for major, minor, angle in [(0.3, 0.3, 0.0), (1.0, 1.0, 0.0), (3.0, 3.0, 0.0), (0.5, 0.1, 0.4),
                                (2.0, 0.2, -0.25 * math.pi), (6.0, 0.5, 0.5 * math.pi)]:
        F = _elongated(major, minor, angle)
        mu, mv = rng.uniform(-40.0, 40.0, 4), rng.uniform(-40.0, 40.0, 4)
        m, v = _evaluate(sp, mu, mv, F)
        for k in range(len(mu)):
            e1, e2 = _reference_weighted(CASES[0][2], mu[k], mv[k], F, _red)
            assert abs(m[k] - e1) < 1e-3, (major, minor, angle, mu[k], mv[k], m[k], e1)
            assert abs(v[k] - (e2 - e1 * e1)) < 2e-3, (major, minor, angle, v[k], e2 - e1 * e1)


def test_the_colour_factors_of_color_circles_are_disc_regions():
    fn = shaders.get("color_circles")
    sp = mb.smooth(fn, shapes=shaders.shapes_for(fn))
    roots = {sp.program.nodes[r.root].op for r in sp.plan.regions.values() if r.family == "disc2d"}
    assert len([r for r in sp.plan.regions.values() if r.family == "disc2d"]) == 3 and "mul" in roots

