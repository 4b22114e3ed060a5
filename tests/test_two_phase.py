"""Two-phase product regions (the checkerboard): detection and the Gaussian moments against a
float64 reference (outer quadrature over one standard normal, the other conditional exactly)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtr

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit.periodic.family import node_rules_only
from mi_bandlimit.periodic.two_phase import find_products

# h = sum_j c_j f_j(u) g_j(v), every factor a step H(fract(u) - e) or its complement 1 - H:
# (coefficient, (threshold, complement) of the u factor or None, the same for v)
CHECKER = [(1.0, (0.5, False), (0.5, False)), (1.0, (0.5, True), (0.5, True))]
MIXED = [(0.5, (0.3, False), None), (1.0, (0.3, False), (0.7, False)), (-0.25, None, (0.7, False)),
         (0.4, (0.3, True), (0.7, True))]


def _traced(spec):
    def fn(u, v):
        out = 0.0
        for c, fu, fv in spec:
            t = c
            for f, x in ((fu, u), (fv, v)):
                if f is not None:
                    s = o.heaviside(o.fract(x) - f[0])
                    t = t * ((1.0 - s) if f[1] else s)
            out = out + t
        return out
    return fn


def _step_mean(e: float, comp: bool, m, d):
    """E H(fract(Y) - e), Y ~ N(m, d^2) (d > 0), or its complement."""
    n = np.arange(math.floor(np.min(m) - 10 * d) - 1, math.ceil(np.max(m) + 10 * d) + 1)[:, None]
    p = np.sum(ndtr((n + 1 - m) / d) - ndtr((n + e - m) / d), axis=0)
    return 1.0 - p if comp else p


def _step(e: float, comp: bool, x):
    s = ((x - np.floor(x)) >= e) * 1.0
    return 1.0 - s if comp else s


def _reference(spec, mx, my, F, n=40001):
    """E h and E h^2 with (u, v) = (mx, my) + F W: X = mx + a W1, Y | W1 ~ N(my + b W1, d^2)
    (F made lower triangular); the W1 integral by the midpoint rule on [-9, 9]."""
    cov = np.asarray(F) @ np.asarray(F).T
    a = math.sqrt(cov[0, 0])
    b = cov[0, 1] / a
    d = math.sqrt(max(cov[1, 1] - b * b, 1e-300))
    w = -9.0 + 18.0 * (np.arange(n) + 0.5) / n
    pw = np.exp(-0.5 * w * w)
    pw /= pw.sum()
    x, ym = mx + a * w, my + b * w
    # h = sum_j c_j f_j(x) g_j(y); E[h | W1] and E[h^2 | W1] (g's are 0/1: g_i g_j by thresholds)
    def g_mean(fv_list):
        if not fv_list:
            return 1.0
        lo = max([e for e, c in fv_list if not c], default=0.0)
        hi = min([e for e, c in fv_list if c], default=1.0)
        if hi <= lo:
            return 0.0
        return _step_mean(lo, False, ym, d) - _step_mean(hi, False, ym, d)
    def term(spec_j):
        c, fu, fv = spec_j
        return c * (_step(*fu, x) if fu else 1.0), [fv] if fv else []
    terms = [term(t) for t in spec]
    e1 = sum(cf * g_mean(gv) for cf, gv in terms)
    e2 = sum(ci * cj * g_mean(gi + gj) for ci, gi in terms for cj, gj in terms)
    return float(np.sum(pw * e1)), float(np.sum(pw * e2))


def _evaluate(sp, mx, my, F):
    out = sp.evaluate([Float(mx), Float(my)],
                      [[Float(F[0][0] + 0 * mx), Float(F[0][1] + 0 * mx)],
                       [Float(F[1][0] + 0 * mx), Float(F[1][1] + 0 * mx)]])
    return np.array(out[0][0]), np.array(out[0][1])


def test_products_of_two_phases_are_regions_and_other_functions_are_not():
    p = mb.trace(_traced(CHECKER))
    ((root, regions, terms, members),) = find_products(p)
    assert root == p.outputs[0] and len(terms) == 2 and len(regions) == 4
    p = mb.trace(_traced(MIXED))
    (found,) = find_products(p)
    assert found[0] == p.outputs[0]
    # not products of one-phase factors: a disc (sqrt of both phases), one phase only, a uniform
    for fn in (lambda u, v: o.sqrt(o.fract(u) ** 2 + o.fract(v) ** 2),
               lambda u, v: o.step(0.5, o.fract(u)) * o.step(0.2, o.fract(u / 2.0)) + v,
               lambda u, v, e=0.5: o.step(e, o.fract(u)) * o.step(0.5, o.fract(v))):
        assert find_products(mb.trace(fn)) == []
    sp = mb.smooth(_traced(CHECKER))
    assert any(r.family == "two_phase" for r in sp.plan.regions.values())
    sp = mb.smooth(_traced(CHECKER), rule="box")
    assert not any(r.family == "two_phase" for r in sp.plan.regions.values())


@pytest.mark.parametrize("spec", [CHECKER, MIXED], ids=["checker", "mixed"])
@pytest.mark.parametrize("rho", [0.0, 0.5, -0.9, 0.9])
def test_gaussian_moments_match_the_float64_reference(spec, rho):
    rng = np.random.default_rng(int(rho * 10) + 17)
    sp = mb.smooth(_traced(spec), rule="gaussian")
    for s in (0.01, 0.03, 0.1, 0.3, 1.0, 2.0):
        F = [[s, 0.0], [s * rho, s * math.sqrt(1.0 - rho * rho)]]
        # near a corner of the cells (where the correlation matters most) and anywhere
        mx = np.concatenate([rng.uniform(-2 * s, 2 * s, 4) + 0.3, rng.uniform(0.0, 1.0, 3)])
        my = np.concatenate([rng.uniform(-2 * s, 2 * s, 4) + 0.7, rng.uniform(0.0, 1.0, 3)])
        m, v = _evaluate(sp, mx, my, F)
        for i in range(len(mx)):
            e1, e2 = _reference(spec, mx[i], my[i], F)
            assert abs(m[i] - e1) < 2e-3, (s, rho, mx[i], my[i], m[i], e1)
            assert abs(v[i] - max(e2 - e1 * e1, 0.0)) < 4e-3, (s, rho, v[i], e2 - e1 * e1)


def test_the_correlation_is_what_the_node_rules_missed():
    """At rho = 0.9 the per-node rules are off by far more than the two-phase rule."""
    with node_rules_only():
        per_node = mb.smooth(_traced(CHECKER), rule="gaussian")
    sp = mb.smooth(_traced(CHECKER), rule="gaussian")
    F = [[0.1, 0.0], [0.09, 0.1 * math.sqrt(0.19)]]
    mx, my = np.array([0.52, 0.48]), np.array([0.5, 0.45])
    ref = np.array([_reference(CHECKER, a, b, F)[0] for a, b in zip(mx, my)])
    err_after = np.max(np.abs(_evaluate(sp, mx, my, F)[0] - ref))
    err_before = np.max(np.abs(_evaluate(per_node, mx, my, F)[0] - ref))
    assert err_after < 2e-3 < 0.05 < err_before
