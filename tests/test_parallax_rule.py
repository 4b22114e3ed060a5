"""Perturbed-normal regions (the parallax mappings' lighting): detection, and the Gaussian
moments against float64 quadrature of the plain function over the pixel's Gaussian."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import shaders
from mi_bandlimit.periodic.perturbed import find_perturbed
from mi_bandlimit.shaders.lighting import diffuse, specular
from mi_bandlimit.shaders.parallax import apply_mapping
from parallax_support import (LIGHT, VIEW, footprint_grid, height_slopes_np)
from parallax_support import evaluate as _evaluate
from parallax_support import footprint as _footprint
from parallax_support import inputs as _inputs
from parallax_support import smooth as _smooth
from parallax_support import without_perturbed as _without_perturbed

def _lit(kind: str, highlight: bool):
    def fn(u, v, n, light, view, dpdu, dpdv):
        _, _, n2 = apply_mapping(kind, u, v, n, view, dpdu, dpdv)
        return specular(light, n2, view, 50.0) if highlight else diffuse(light, n2)
    return fn


def _normal_np(kind: str, u, v):
    """n' on the plane (T, B, N the axes), float64: normalize(-dh/du, -dh/dv, 1)."""
    hu, hv = height_slopes_np(kind, u, v)
    inv = 1.0 / np.sqrt(hu * hu + hv * hv + 1.0)
    return -hu * inv, -hv * inv, inv


def _lit_np(kind: str, highlight: bool, u, v):
    nx, ny, nz = _normal_np(kind, u, v)
    ln = np.maximum(LIGHT[0] * nx + LIGHT[1] * ny + LIGHT[2] * nz, 0.0)
    if not highlight:
        return ln
    nv = nx * VIEW[0] + ny * VIEW[1] + nz * VIEW[2]
    rv = 2.0 * ln * nv - float(LIGHT @ VIEW)
    return (ln > 0) * np.maximum(rv, 0.0) ** 50


def _reference(kind, highlight, mu, mv, F, n=801):
    """E f, E f^2 of f(u, v) over the footprint F (midpoint rule on [-7, 7]^2)."""
    u, v, p = footprint_grid(mu, mv, F, n)
    f = _lit_np(kind, highlight, u, v)
    return float(np.sum(p * f)), float(np.sum(p * f * f))


MEANS = {"ripples": (np.array([30.0, -12.0, 25.1, 3.3]), np.array([40.0, 35.3, -20.7, -44.0])),
         "spheres": (np.array([0.3, 1.1, -2.7, 5.95]), np.array([0.2, -0.9, 3.4, 6.5]))}


@lru_cache(maxsize=None)
def _programs(kind: str, highlight: bool):
    fn = _lit(kind, highlight)
    with _without_perturbed():
        per_node = _smooth(fn)
    return _smooth(fn), per_node


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
@pytest.mark.parametrize("shader", sorted(shaders.PAPER_NAMES))
def test_found_in_every_parallax_shader_and_nowhere_else(kind, shader):
    fn = shaders.get(shader)
    assert find_perturbed(mb.trace(fn, shapes=shaders.shapes_for(fn))) == []
    mapped = shaders.compose(fn, kind)
    prog = mb.trace(mapped, shapes=shaders.shapes_for(mapped))
    regions = find_perturbed(prog)
    assert regions, f"{shader} + {kind}: no perturbed-normal region"
    for r in regions:
        assert len(r.phases) == (1 if kind == "ripples" else 2)
        # the shifted coordinates stay outside: no member reads u' = u + h V.T's texture phase
        ops = {prog.nodes[m].op for m in r.members}
        assert "fract" not in ops or kind == "spheres"
        assert "floor" not in ops and "fract_step" not in ops


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
@pytest.mark.parametrize("highlight", [False, True])
def test_lighting_moments_against_quadrature(kind, highlight):
    """E f and Var f of the perturbed normal's diffuse term (or the pow-50 highlight) against
    float64 quadrature over the pixel's Gaussian; the per-node rules for comparison."""
    sp, per_node = _programs(kind, highlight)
    mu, mv = MEANS[kind]
    # one phase: a 16-point grid with wrapped-Gaussian weights; two: a 34-point lattice
    tol = 4e-3 if kind == "ripples" else 0.04
    for s in (0.02, 0.3, 3.0):
        for rho in (0.0, 0.7):
            F = _footprint(s, rho)
            ref = np.array([_reference(kind, highlight, a, b, F) for a, b in zip(mu, mv)])
            ref_var = ref[:, 1] - ref[:, 0] ** 2
            m, v = _evaluate(sp, mu, mv, F)
            m0, _ = _evaluate(per_node, mu, mv, F)
            err, err0 = np.max(np.abs(m - ref[:, 0])), np.max(np.abs(m0 - ref[:, 0]))
            assert err <= tol, (s, rho, err)
            assert np.max(np.abs(v - ref_var)) <= tol, (s, rho)
            if err0 > 0.01:
                assert err < 0.5 * err0, (s, rho, err, err0)


@pytest.mark.parametrize("kind", ["ripples", "spheres"])
def test_sigma_zero_is_the_plain_function(kind):
    sp, _ = _programs(kind, False)
    mu, mv = MEANS[kind]
    m, v = _evaluate(sp, mu, mv, _footprint(0.0, 0.0))
    np.testing.assert_allclose(m, _lit_np(kind, False, mu, mv), atol=2e-5)
    np.testing.assert_allclose(v, 0.0, atol=1e-6)
