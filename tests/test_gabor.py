"""The noise ops' smoothing rules (Gabor noise and the lattice value noise) against numerical
convolution of their plain functions with the 2-D footprint Gaussian.

Reference: E[f(X)] and E[f(X)^2] for X ~ N(mu, S) by a 48 x 48 Gauss-Hermite product rule
through the Cholesky factor of S (float64 sums of the op's float32 plain values). The noise is
smooth on the scale of its kernel, so the product rule resolves it for every footprint here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from drjit.llvm.ad import Float

import mi_bandlimit as mb
from mi_bandlimit.kernels import GAUSSIAN
from mi_bandlimit.rv import RV
from mi_bandlimit.shaders import noise

N_POINTS = 200
_X, _W = np.polynomial.hermite_e.hermegauss(48)
_W = _W / _W.sum()

# (op, params, length unit): footprints are given in units of the op's feature size
OPS = {
    "gabor": (noise.GABOR, noise.GABOR_DEFAULTS, 1.0),          # kernel std-dev ~8, period ~20
    "vnoise": (noise.VNOISE, noise.VNOISE_DEFAULTS, 1.0 / 20.0),  # cells of 1
}
# footprint std-dev ranges (in the unit above) and the mean tolerance (noise is ~[-1, 1])
RANGES = {"small": (0.3, 2e-3), "medium": (3.0, 2e-3), "large": (15.0, 2e-2)}


def footprints(seed: int, smax: float, unit: float):
    rng = np.random.default_rng(seed)
    mu = rng.uniform(-200, 200, (2, N_POINTS)) * unit
    s1 = rng.uniform(0.05, 1.0, N_POINTS) * smax * unit
    s2 = rng.uniform(0.05, 1.0, N_POINTS) * smax * unit
    rho = rng.uniform(-0.8, 0.8, N_POINTS)
    mu = mu.astype(np.float32).astype(np.float64)
    return mu, s1, s2, rho


def reference(prim, params, mu, s1, s2, rho):
    """(E f, Var f) by the 48 x 48 Gauss-Hermite rule through the Cholesky factor."""
    X, Y = np.meshgrid(_X, _X, indexing="ij")
    X, Y, W = X.ravel(), Y.ravel(), np.outer(_W, _W).ravel()
    U = mu[0][:, None] + s1[:, None] * X[None]
    V = mu[1][:, None] + (rho * s2)[:, None] * X[None] + (s2 * np.sqrt(1 - rho * rho))[:, None] * Y[None]
    f = np.array(prim.plain(Float(U.ravel().astype(np.float32)), Float(V.ravel().astype(np.float32)),
                            *params), dtype=np.float64).reshape(len(s1), -1)
    m = f @ W
    return m, (f * f) @ W - m * m


def rule_stats(name, params, mu, s1, s2, rho):
    rule = mb.rules.kernel_rule(name, "gaussian")
    m, v = rule(GAUSSIAN, [RV(Float(mu[0]), Float(s1 * s1)), RV(Float(mu[1]), Float(s2 * s2))],
                Float(rho * s1 * s2), params)
    return np.array(m, dtype=np.float64), np.array(v, dtype=np.float64)


@pytest.mark.parametrize("size", RANGES)
@pytest.mark.parametrize("name", OPS)
def test_filtered_mean_matches_convolution(name, size):
    prim, params, unit = OPS[name]
    smax, tol = RANGES[size]
    mu, s1, s2, rho = footprints(1, smax, unit)
    m, _ = rule_stats(name, params, mu, s1, s2, rho)
    ref_m, _ = reference(prim, params, mu, s1, s2, rho)
    err = np.abs(m - ref_m)
    assert err.max() < tol, f"{name} {size}: max mean error {err.max():.3g} (tolerance {tol})"
    # the mean is not trivially small: the test would notice a rule that returned 0
    assert np.std(ref_m) > 10 * tol or size == "large"


@pytest.mark.parametrize("name", OPS)
def test_variance_matches_convolution(name):
    prim, params, unit = OPS[name]
    # small footprints: the delta-method term makes it exact to first order, point by point
    mu, s1, s2, rho = footprints(2, 0.3, unit)
    _, v = rule_stats(name, params, mu, s1, s2, rho)
    _, ref_v = reference(prim, params, mu, s1, s2, rho)
    rel = np.abs(v - ref_v) / (ref_v + 1e-8)
    assert np.median(rel) < 0.02 and np.percentile(rel, 90) < 0.1, (
        f"{name} small footprints: variance errors median {np.median(rel):.3g}, "
        f"90th percentile {np.percentile(rel, 90):.3g}")
    # medium and large footprints: right on average and correlated point by point
    for smax, min_corr in ((3.0, 0.9), (15.0, 0.5)):
        mu, s1, s2, rho = footprints(3, smax, unit)
        _, v = rule_stats(name, params, mu, s1, s2, rho)
        _, ref_v = reference(prim, params, mu, s1, s2, rho)
        ratio = v.sum() / ref_v.sum()
        corr = np.corrcoef(v, ref_v)[0, 1]
        assert 0.85 < ratio < 1.15 and corr > min_corr, (
            f"{name} footprints up to {smax}: variance sum ratio {ratio:.3f}, correlation {corr:.3f}")


@pytest.mark.parametrize("name", OPS)
def test_limits_of_tiny_and_huge_footprints(name):
    prim, params, unit = OPS[name]
    mu, _, _, _ = footprints(4, 1.0, unit)
    plain = np.array(prim.plain(Float(mu[0]), Float(mu[1]), *params), dtype=np.float64)
    tiny = np.full(N_POINTS, 1e-3 * unit)
    m, v = rule_stats(name, params, mu, tiny, tiny, np.zeros(N_POINTS))
    assert np.abs(m - plain).max() < 1e-3 and v.max() < 1e-4
    # huge footprints: the mean fades to 0 and the variance rises to the noise's own variance,
    # estimated here from the plain noise at 100000 random points
    rng = np.random.default_rng(9)
    xy = rng.uniform(-5000, 5000, (2, 100000)) * unit
    noise_var = float(np.var(np.array(prim.plain(Float(xy[0]), Float(xy[1]), *params))))
    for s, fade in ((200.0, 0.2), (5000.0, 0.01)):
        huge = np.full(N_POINTS, s * unit)
        m, v = rule_stats(name, params, mu, huge, huge, np.zeros(N_POINTS))
        assert np.abs(m).max() < fade * math.sqrt(noise_var), f"footprint {s}: mean {np.abs(m).max()}"
        assert abs(v.mean() / noise_var - 1.0) < 0.1, f"footprint {s}: {v.mean():.4f} vs {noise_var:.4f}"


@pytest.mark.parametrize("name", OPS)
def test_smooth_passes_the_uv_covariance_to_the_rule(name):
    """Through mb.smooth with rho='affine' the rule sees the exact u-v covariance of cov=."""
    prim, params, unit = OPS[name]
    mu, s1, s2, rho = footprints(5, 3.0, unit)
    fn = noise.gabor if name == "gabor" else noise.vnoise
    g = mb.smooth(lambda u, v: fn(u, v), rho="affine")
    c11, c22, c12 = Float(s1 * s1), Float(s2 * s2), Float(rho * s1 * s2)
    m, v = g.stats(Float(mu[0]), Float(mu[1]), cov=((c11, c12), (c12, c22)))
    ref_m, _ = reference(prim, params, mu, s1, s2, rho)
    assert np.abs(np.array(m) - ref_m).max() < 2e-3
    # without the correlation the answer differs where |rho| is large (so the test can tell)
    m0 = np.array(g(Float(mu[0]), Float(mu[1]), sigma=(Float(s1), Float(s2))))
    assert np.abs(m0 - ref_m).max() > 2e-3


def test_registered_rules_and_choices():
    for name in OPS:
        rules, rhos = mb.choices_for(name)
        assert rules == ("none", "dorn", "gaussian", "box", "tent", "mc", "dorn2015"), rules
        assert "affine" in rhos
        assert not [m for m in mb.missing_rules() if m[0] == name]
    mu, s1, s2, rho = footprints(6, 3.0, 1.0)
    for rule in ("dorn", "mc", "none", "box", "tent"):
        g = mb.smooth(lambda u, v: noise.gabor(u, v), rule=rule)
        m, v = g.stats(Float(mu[0]), Float(mu[1]), sigma=(Float(s1), Float(s2)))
        assert np.all(np.isfinite(np.array(m))) and np.all(np.array(v) >= 0), rule


@pytest.mark.parametrize("name", OPS)
def test_partials_match_finite_differences(name):
    prim, params, unit = OPS[name]
    mu, _, _, _ = footprints(7, 1.0, unit)
    h = 1e-2 * unit
    du, dv = prim.deriv([Float(mu[0]), Float(mu[1])], [0.0, 0.0], params)
    f = lambda a, b: np.array(prim.plain(Float(a), Float(b), *params), dtype=np.float64)  # noqa: E731
    fd_u = (f(mu[0] + h, mu[1]) - f(mu[0] - h, mu[1])) / (2 * h)
    fd_v = (f(mu[0], mu[1] + h) - f(mu[0], mu[1] - h)) / (2 * h)
    scale = np.abs(fd_u).max() + np.abs(fd_v).max()
    # the plain op's cut at its outermost cells makes a few finite differences jump
    for d, fd in ((du, fd_u), (dv, fd_v)):
        bad = np.abs(np.array(d) - fd) > 1e-3 * scale
        assert bad.mean() <= 0.02, f"{bad.sum()} of {bad.size} partials differ"


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="period must be a power of two"):
        noise.gabor_layout((1.0, 0.05, 0.05, 0.0, 64.0, 100.0, 0.0))
    with pytest.raises(ValueError, match="bandwidth a must be > 0"):
        noise.gabor_layout((1.0, 0.0, 0.05, 0.0, 64.0, 256.0, 0.0))
    with pytest.raises(ValueError, match="octaves must be >= 1"):
        noise.fbm(Float(0.0), Float(0.0), octaves=0)


def test_the_unrolled_impulse_sum_equals_the_loop():
    """Inputs that carry derivatives take the unrolled impulse sum (a render's reverse pass through
    the loop lost them): same values, smoothed and plain, and the sum is unrolled only then."""
    import drjit as dr
    from mi_bandlimit.interpreter import kernel_ops
    prim, params, unit = OPS["vnoise"]
    mu, s1, s2, rho = footprints(3, 3.0, unit)
    looped = rule_stats("vnoise", params, mu, s1, s2, rho)
    u, v = Float(mu[0]), Float(mu[1])
    dr.enable_grad(u, v)
    rule = mb.rules.kernel_rule("vnoise", "gaussian")
    m, var = rule(GAUSSIAN, [RV(u, Float(s1 * s1)), RV(v, Float(s2 * s2))], Float(rho * s1 * s2), params)
    assert np.allclose(np.array(m), looped[0], atol=1e-6) and np.allclose(np.array(var), looped[1], atol=1e-6)
    plain = np.array(prim.plain(Float(mu[0]), Float(mu[1]), *params))
    assert np.allclose(np.array(prim.plain(u, v, *params)), plain, atol=1e-6)
    dr.backward(dr.sum(m))
    assert np.abs(np.array(dr.grad(u))).max() > 0
    _, ops_loop = kernel_ops(lambda: [prim.plain(Float(mu[0]), Float(mu[1]), *params)])
    _, ops_unrolled = kernel_ops(lambda: [dr.detach(prim.plain(u, v, *params))])
    assert ops_unrolled > 3 * ops_loop
