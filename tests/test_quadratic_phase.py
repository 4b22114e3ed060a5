"""Periodic functions of a quadratic phase (mi_bandlimit/periodic/quadratic.py): the closed
form of a Gaussian quadratic form's characteristic function, the smoothed moments against
float64 2-D quadrature, sigma 0, uniforms without a recompile and gradients w.r.t. a uniform."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit.periodic import quadratic

GRID = 1601                        # midpoint rule per whitened axis on [-8.5, 8.5]


def _coefficients(t: float) -> tuple[float, float, float]:
    return 3.0 * math.cos(t) + 0.01, 3.0 * math.sin(t) + 0.01, 3.0 * math.sin(t) * math.cos(t) + 0.01


def _tilted(u, v, t=0.5):
    """A quadratic phase alone (t a uniform): fract(0.003 (a x^2 + b y^2 + c x y) + 0.1 x)."""
    a = 3.0 * o.cos(t) + 0.01
    b = 3.0 * o.sin(t) + 0.01
    c = 3.0 * o.sin(t) * o.cos(t) + 0.01
    y = v + 55.0
    return o.fract(0.003 * (a * u ** 2 + b * y ** 2 + c * u * y) + 0.1 * u)


def _wavy(u, v, t=0.5):
    """sin_quadratic's w: fract(0.2 sin(x + y) + 0.003 (a x^2 + b y^2 + c x y)), y = v + 55."""
    a = 3.0 * o.cos(t) + 0.01
    b = 3.0 * o.sin(t) + 0.01
    c = 3.0 * o.sin(t) * o.cos(t) + 0.01
    y = v + 55.0
    return o.fract(0.2 * o.sin(u + y) + 0.003 * (a * u ** 2 + b * y ** 2 + c * u * y))


def _phase_np(name: str, x, y, t: float):
    a, b, c = _coefficients(t)
    q = 0.003 * (a * x * x + b * y * y + c * x * y)
    return q + 0.1 * x if name == "tilted" else q + 0.2 * np.sin(x + y)


def _reference(name: str, mu: float, mv: float, S: np.ndarray, t: float) -> tuple[float, float]:
    """(E h, Var h) by the midpoint rule on a whitened GRID x GRID grid (float64)."""
    z = np.linspace(-8.5, 8.5, GRID + 1)
    z = 0.5 * (z[1:] + z[:-1])
    w = np.exp(-0.5 * z * z)
    w /= w.sum()
    L = np.linalg.cholesky(S) if S[1, 1] * S[0, 0] - S[0, 1] ** 2 > 1e-300 else None
    m1 = m2 = 0.0
    for zi, wi in zip(z, w):          # one row at a time: x = m + L (zi, z)
        if L is None:                 # rank 1: x = m + sqrt(S00) (zi, rho...)
            sd0 = math.sqrt(S[0, 0])
            x = mu + sd0 * zi + 0.0 * z
            y = mv + 55.0 + (S[0, 1] / sd0 if sd0 else 0.0) * zi + 0.0 * z
        else:
            x = mu + L[0, 0] * zi + 0.0 * z
            y = mv + 55.0 + L[1, 0] * zi + L[1, 1] * z
        h = np.mod(_phase_np(name, x, y, t), 1.0)
        m1 += wi * np.dot(w, h)
        m2 += wi * np.dot(w, h * h)
    return m1, m2 - m1 * m1


def _smoothed(sp, mu, mv, su, sv, rho, t=None):
    n = len(mu)
    fac = [[Float(su), Float(np.zeros(n))],
           [Float(rho * sv), Float(np.sqrt(1.0 - rho * rho) * sv)]]
    uniforms = None if t is None else {"t": t}
    (mean, var), = sp.evaluate([Float(mu), Float(mv)], fac, uniforms)
    return np.asarray(mean, np.float64), np.asarray(var, np.float64)


def _phi_closed(A, b, m, S):
    """E exp(i (x^T A x + b^T x)), x ~ N(m, S) (the module docstring's closed form)."""
    M = np.eye(len(m)) - 2j * S @ A
    l = b + 2.0 * A @ m
    return np.linalg.det(M) ** -0.5 * np.exp(1j * (m @ A @ m + b @ m) - 0.5 * l @ np.linalg.solve(M, S) @ l)


def test_characteristic_function_of_a_quadratic_form_matches_quadrature():
    """The closed form (principal root of the determinant) against a 2-D trapezoid rule on
    +-9 sd, including indefinite A with eigenvalues of S^(1/2) A S^(1/2) up to ~10 (the
    root's branch: the determinant's argument beyond +-pi/2)."""
    rng = np.random.default_rng(1)
    z = np.linspace(-9.0, 9.0, 1601)
    wz = np.exp(-0.5 * z * z)
    wz /= wz.sum()
    Z = np.stack(np.meshgrid(z, z, indexing="ij"))
    largest = 0.0
    for _ in range(6):
        A = rng.normal(size=(2, 2))
        A = A + A.T
        b, m = rng.normal(size=2), rng.normal(size=2)
        R = rng.normal(size=(2, 2)) * 0.7
        S = R @ R.T + 0.01 * np.eye(2)
        L = np.linalg.cholesky(S)
        largest = max(largest, float(np.max(np.abs(np.linalg.eigvalsh(L.T @ A @ L)))))
        X = m[:, None, None] + np.einsum("ij,jab->iab", L, Z)
        q = np.einsum("iab,ij,jab->ab", X, A, X) + np.einsum("i,iab->ab", b, X)
        ref = np.sum(np.outer(wz, wz) * np.exp(1j * q))
        assert abs(_phi_closed(A, b, m, S) - ref) < 1e-8
    assert largest > 5.0


def test_the_region_is_found_on_sin_quadratic_and_nowhere_else_in_the_paper_shaders():
    from mi_bandlimit import shaders
    from mi_bandlimit.shaders import paper
    found = {}
    for name, fn in paper.PAPER_SHADERS.items():
        prog = mb.trace(fn, shapes=shaders.shapes_for(fn))
        found[name] = [prog.nodes[r.root].op for r, _ in quadratic.find_quadratic(prog)]
    assert found.pop("sin_quadratic") == ["fract"]
    assert all(not v for v in found.values()), found
    sp = mb.smooth(paper.sin_quadratic, shapes=shaders.shapes_for(paper.sin_quadratic))
    assert [r.family for r in sp.plan.regions.values()] == ["quadratic"]


def test_affine_phases_and_higher_degrees_are_left_to_the_other_rules():
    for fn in (lambda u, v: o.fract(0.3 * u + 0.2 * v),                 # affine
               lambda u, v: o.fract(0.01 * u ** 3 + v),                 # cubic
               lambda u, v: o.fract(0.01 * u * v * v),                  # cubic monomial
               lambda u, v: o.fract(0.01 * u * u + 0.2 * o.sin(u * v))):  # sin of a quadratic
        prog = mb.trace(fn)
        assert quadratic.find_quadratic(prog) == []


CASES = [  # (mu, mv, sd of u, sd of v): near the camera, off-centre, far away (u = 200)
    (30.0, -80.0, (0.0, 0.01, 0.05, 0.1, 0.3, 1.0, 3.0)),
    (200.0, -300.0, (0.001, 0.01, 0.05, 0.1, 0.3, 3.0, 30.0)),
    (-40.0, -20.0, (0.002, 0.02, 0.2, 2.0)),
]


# Measured residuals above 1e-3 (bound 5e-3): at rho 0.9 the footprint nearly cancels the
# phase's gradient, and what is left is skewed by the curvature (local form: a Gaussian p,
# measured 0.0023) or arcsine-like from the sinusoid (series cut, measured 0.0035).
RESIDUAL = {("tilted", 0.9, 30.0, 0.1), ("wavy", 0.9, 30.0, 0.3)}


@pytest.mark.parametrize("name", ["tilted", "wavy"])
@pytest.mark.parametrize("rho", [0.0, 0.9])
def test_moments_match_2d_quadrature(name, rho):
    """Within 1e-3 of float64 2-D quadrature from sigma 0 to many periods (footprints away
    from the phase's stationary point), 5e-3 in the cases of :data:`RESIDUAL`."""
    sp = mb.smooth(_tilted if name == "tilted" else _wavy)
    assert [r.family for r in sp.plan.regions.values()] == ["quadratic"]
    for mu, mv, sds in CASES:
        s = np.array(sds)
        mean, var = _smoothed(sp, mu + 0 * s, mv + 0 * s, s, 2.0 * s, rho)
        for i, sd in enumerate(sds):
            S = np.array([[sd * sd, rho * 2 * sd * sd], [rho * 2 * sd * sd, 4 * sd * sd]])
            e1, v1 = _reference(name, mu, mv, S, 0.5)
            tol = 5e-3 if (name, rho, mu, sd) in RESIDUAL else 1e-3
            assert abs(mean[i] - e1) < tol, (mu, mv, sd, mean[i], e1)
            assert abs(var[i] - v1) < tol, (mu, mv, sd, var[i], v1)


def test_better_than_the_node_rules_where_the_sinusoid_bends():
    """Mid-distance footprints of sin_quadratic's phase: the per-node Gaussian rules (no
    correlations, a Gaussian phase) against this family, both against quadrature."""
    from mi_bandlimit.periodic.family import node_rules_only
    from conftest import without_family
    with without_family("quadratic"), node_rules_only():
        nodes = mb.smooth(_wavy)
    exact = mb.smooth(_wavy)
    mu, mv = np.array([0.3, 8.0, -20.0, 60.0]), np.array([-50.0, -120.0, -200.0, -150.0])
    s = np.array([1.0, 0.5, 0.4, 0.2])
    ref = np.array([_reference("wavy", mu[i], mv[i], np.diag([s[i] ** 2, 4 * s[i] ** 2]), 0.5)[0]
                    for i in range(len(mu))])
    err_nodes = np.abs(_smoothed(nodes, mu, mv, s, 2 * s, 0.0)[0] - ref)
    err_exact = np.abs(_smoothed(exact, mu, mv, s, 2 * s, 0.0)[0] - ref)
    assert err_exact.max() < 0.01, err_exact
    assert err_exact.max() < 0.3 * err_nodes.max(), (err_exact, err_nodes)


def test_sigma_zero_is_the_plain_value():
    sp = mb.smooth(_wavy)
    mu = np.array([0.3, 12.0, -70.0, 200.0])
    mv = np.array([-50.0, -90.0, -130.0, -300.0])
    mean, var = _smoothed(sp, mu, mv, 0 * mu, 0 * mu, 0.0)
    plain = np.mod(_phase_np("wavy", mu, mv + 55.0, 0.5), 1.0)
    assert np.all(np.abs(mean - plain) < 2e-4), (mean, plain)
    assert np.all(var < 1e-4)


def test_a_new_uniform_value_reuses_the_kernel_and_matches_quadrature():
    """The same input arrays (a numpy conversion's alignment is part of a kernel's key) with
    t = 0.5, then 0.7: one kernel, both values right."""
    sp = mb.smooth(_tilted)
    mu, mv, s = np.array([30.0, 200.0]), np.array([-80.0, -300.0]), np.array([0.3, 0.05])
    means = [Float(mu), Float(mv)]
    fac = [[Float(s), Float(np.zeros(2))], [Float(1.8 * s), Float(np.sqrt(1.0 - 0.81) * 2 * s)]]
    dr.eval(*means, *fac[0], *fac[1])
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        out = []
        for t in (0.5, 0.7):
            dr.kernel_history()
            (mean, _), = sp.evaluate(means, fac, {"t": dr.opaque(Float, t)})
            mean = np.asarray(mean, np.float64)
            launches = [h for h in dr.kernel_history() if "cache_hit" in h]
            out.append((t, mean, launches))
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    assert out[1][2] and all(h["cache_hit"] for h in out[1][2]), "a new t recompiled the kernel"
    for t, mean, _ in out:
        for i in range(2):
            S = np.array([[s[i] ** 2, 1.8 * s[i] ** 2], [1.8 * s[i] ** 2, 4 * s[i] ** 2]])
            assert abs(mean[i] - _reference("tilted", mu[i], mv[i], S, t)[0]) < 1e-3, (t, i)


@pytest.mark.parametrize("sd", [0.02, 0.3])
def test_gradient_wrt_a_uniform_matches_finite_differences(sd):
    """d E h / d t through the coefficients a, b, c (local form at 0.02, the series at 0.3)."""
    sp = mb.smooth(_tilted)
    mu, mv = np.array([30.0, 12.0]), np.array([-80.0, -60.0])
    s = np.array([sd, sd])
    t0, h = 0.5, 2e-4
    t = Float(t0)
    dr.enable_grad(t)
    fac = [[Float(s), Float(np.zeros(2))], [Float(0.5 * s), Float(np.sqrt(0.75) * s)]]
    (mean, _), = sp.evaluate([Float(mu), Float(mv)], fac, {"t": t})
    dr.backward(dr.sum(mean))
    g0 = float(dr.grad(t)[0])
    up = _smoothed_at(sp, mu, mv, fac, t0 + h).sum()
    down = _smoothed_at(sp, mu, mv, fac, t0 - h).sum()
    fd = (up - down) / (2 * h)
    assert abs(g0 - fd) < 0.02 * abs(fd) + 2e-3, (g0, fd)


def _smoothed_at(sp, mu, mv, fac, t):
    (mean, _), = sp.evaluate([Float(mu), Float(mv)], [[Float(np.asarray(x)) for x in row] for row in fac],
                             {"t": Float(t)})
    return np.asarray(mean, np.float64)
