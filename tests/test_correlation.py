"""Correlated operands: the rho rules zero, affine (supplement eqs. 15-16 with a full input
covariance) and sampled (eq. 14), and correlated inputs given as cov= or as a factor F (F F^T)."""

from __future__ import annotations

import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import ops as o

from conftest import Float, stats  # noqa: E402

MU = np.linspace(-1.5, 1.5, 13)


def _sv(fn, rho, mus, sigma=None, cov=None, rule="gaussian", **kw):
    g = mb.smooth(fn, rule=rule, rho=rho, **kw)
    ms = [Float(np.asarray(m, dtype=np.float32)) for m in mus]
    m, v = g.stats(*ms, sigma=sigma, cov=cov)
    return np.array(m, dtype=np.float64), np.array(v, dtype=np.float64)


def _a1(x):
    return o.sin(x) * 2.0 + o.fract(x)


def _a2(x):          # the same value built from other nodes: correlation 1, no shared node
    return o.fract(x) + 2.0 * o.sin(x)


@pytest.mark.parametrize("rule", ["gaussian", "box", "tent"])
def test_a_plus_a_and_a_minus_a(rule):
    """a1 = a2 in value but not in the DAG: the affine rho sees rho = 1 from the gradients:
    Var(a1 + a2) = (s1 + s2)^2 = 4 Var a, Var(a1 - a2) = 0; rho zero gives s1^2 + s2^2."""
    assert mb.trace(lambda x: _a1(x) + _a2(x)).nodes[-1].op == "add"
    for rho in ("zero", "affine"):
        m1, v1 = _sv(_a1, rho, [MU], sigma=0.3, rule=rule)
        m2, v2 = _sv(_a2, rho, [MU], sigma=0.3, rule=rule)
        np.testing.assert_allclose(v1, v2, rtol=1e-6)
        assert np.all(v1 > 1e-3)
        ms, vs = _sv(lambda x: _a1(x) + _a2(x), rho, [MU], sigma=0.3, rule=rule)
        md, vd = _sv(lambda x: _a1(x) - _a2(x), rho, [MU], sigma=0.3, rule=rule)
        np.testing.assert_allclose(ms, m1 + m2, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(md, 0.0, atol=1e-6)
        if rho == "affine":
            np.testing.assert_allclose(vs, 4 * v1, rtol=1e-5)
            np.testing.assert_allclose(vd, 0.0, atol=1e-6 * np.max(v1))
        else:
            np.testing.assert_allclose(vs, v1 + v2, rtol=1e-5)
            np.testing.assert_allclose(vd, v1 + v2, rtol=1e-5)
        # the very same node twice is rewritten (2 a, 0): exact under any rho
        _, vss = _sv(lambda x: _a1(x) + _a1(x), rho, [MU], sigma=0.3, rule=rule)
        md, vdd = _sv(lambda x: _a1(x) - _a1(x), rho, [MU], sigma=0.3, rule=rule)
        np.testing.assert_allclose(vss, 4 * v1, rtol=1e-5)
        assert np.all(vdd == 0.0) and np.all(md == 0.0)


def test_dorn_adds_std_devs_whatever_the_correlation():
    _, v1 = _sv(_a1, "affine", [MU], sigma=0.3, rule="dorn")
    for fn in (lambda x: _a1(x) + _a2(x), lambda x: _a1(x) - _a2(x)):
        _, v = _sv(fn, "affine", [MU], sigma=0.3, rule="dorn")
        np.testing.assert_allclose(v, 4 * v1, rtol=1e-5)


@pytest.mark.parametrize("suv", [-0.05, 0.0, 0.03, 0.0599])
def test_correlated_inputs_sum_difference_product(suv):
    suu, svv = 0.04, 0.09
    cov = ((suu, suv), (suv, svv))
    mu, mv = MU, np.linspace(0.7, -0.9, len(MU))
    m, v = _sv(lambda u, w: u + w, "affine", [mu, mv], cov=cov)
    np.testing.assert_allclose(m, mu.astype(np.float32) + mv.astype(np.float32), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(v, suu + svv + 2 * suv, rtol=1e-5)
    _, v = _sv(lambda u, w: u - w, "affine", [mu, mv], cov=cov)
    np.testing.assert_allclose(v, suu + svv - 2 * suv, rtol=1e-5)
    # u * w of jointly Gaussian inputs: E = mu mv + suv, Var = mu^2 svv + mv^2 suu + 2 mu mv suv
    # + suu svv + suv^2 (Isserlis): exact under the Gaussian rule with the affine rho
    m, v = _sv(lambda u, w: u * w, "affine", [mu, mv], cov=cov)
    mu32, mv32 = mu.astype(np.float32).astype(float), mv.astype(np.float32).astype(float)
    np.testing.assert_allclose(m, mu32 * mv32 + suv, rtol=1e-5, atol=1e-6)
    want = mu32 ** 2 * svv + mv32 ** 2 * suu + 2 * mu32 * mv32 * suv + suu * svv + suv ** 2
    np.testing.assert_allclose(v, want, rtol=1e-5, atol=1e-7)
    # two raw inputs: their covariance is known exactly, so even rho = zero uses it
    m, v = _sv(lambda u, w: u + w, "zero", [mu, mv], cov=cov)
    np.testing.assert_allclose(v, suu + svv + 2 * suv, rtol=1e-5)
    m, v = _sv(lambda u, w: u * w, "zero", [mu, mv], cov=cov)
    np.testing.assert_allclose(m, mu32 * mv32 + suv, rtol=1e-5, atol=1e-6)
    # derived operands: rho = zero ignores their correlation, affine recovers it
    m, v = _sv(lambda u, w: (2.0 * u) + (3.0 * w), "zero", [mu, mv], cov=cov)
    np.testing.assert_allclose(v, 4 * suu + 9 * svv, rtol=1e-5)
    m, v = _sv(lambda u, w: (2.0 * u) + (3.0 * w), "affine", [mu, mv], cov=cov)
    np.testing.assert_allclose(v, 4 * suu + 9 * svv + 12 * suv, rtol=1e-5)


@pytest.mark.parametrize("c", [3.0, -3.0])
def test_scaled_copies_are_fully_correlated(c):
    """(2u) (c u) = 2c u^2: E = 2c (mu^2 + s^2), Var = 4c^2 (4 mu^2 s^2 + 2 s^4) for Gaussian u."""
    s = 0.4
    m, v = _sv(lambda u: (2.0 * u) * (c * u), "affine", [MU], sigma=s)
    mu = MU.astype(np.float32).astype(float)
    np.testing.assert_allclose(m, 2 * c * (mu ** 2 + s ** 2), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v, 4 * c * c * (4 * mu ** 2 * s ** 2 + 2 * s ** 4), rtol=1e-5)
    # and a sum of a value and its negative cancels exactly
    m, v = _sv(lambda u: (2.0 * u) + (-2.0 * u) + o.sin(u), "affine", [MU], sigma=s)
    ms, vs = _sv(o.sin, "zero", [MU], sigma=s)
    np.testing.assert_allclose(v, vs, rtol=1e-5)
    np.testing.assert_allclose(m, ms, rtol=1e-5, atol=1e-6)


def test_partial_correlation_from_two_inputs():
    """a = u + w, b = u - w: rho = (su^2 - sw^2) / (su^2 + sw^2) and a * b = u^2 - w^2 exactly."""
    su, sw = 0.3, 0.5
    mu, mw = MU, np.linspace(1.0, -0.4, len(MU))
    m, v = _sv(lambda u, w: (u + w) * (u - w), "affine", [mu, mw], sigma=(su, sw))
    mu32, mw32 = mu.astype(np.float32).astype(float), mw.astype(np.float32).astype(float)
    np.testing.assert_allclose(m, mu32 ** 2 - mw32 ** 2 + su ** 2 - sw ** 2, rtol=1e-5, atol=1e-6)
    want = 4 * mu32 ** 2 * su ** 2 + 2 * su ** 4 + 4 * mw32 ** 2 * sw ** 2 + 2 * sw ** 4
    np.testing.assert_allclose(v, want, rtol=1e-5)


def test_factor_input_covariance_matches_cov():
    """evaluate(means, factor=F) (the texture's sigma_pixel J) is the input covariance F F^T."""
    rng = np.random.default_rng(3)
    n = 40
    J = rng.normal(size=(2, 2, n)) * 0.2                  # rows: inputs u, v; columns: d/dx, d/dy
    mu = [rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)]
    shader = lambda u, v: o.sin(3.0 * u) * v + o.fract(u + v)   # noqa: E731
    g = mb.smooth(shader, rho="affine")
    F = [[Float(J[i, j].astype(np.float32)) for j in range(2)] for i in range(2)]
    out = g.evaluate([Float(m.astype(np.float32)) for m in mu], factor=F)
    C = np.einsum("ikn,jkn->ijn", J.astype(np.float32).astype(float),
                  J.astype(np.float32).astype(float))
    cov = tuple(tuple(Float(C[i, j].astype(np.float32)) for j in range(2)) for i in range(2))
    m, v = g.stats(*[Float(x.astype(np.float32)) for x in mu], cov=cov)
    np.testing.assert_allclose(np.array(out[0][0]), np.array(m), rtol=2e-5, atol=2e-6)
    np.testing.assert_allclose(np.array(out[0][1]), np.array(v), rtol=2e-4, atol=2e-6)
    # u + v under the factor: var = sum over columns of (F_u + F_v)^2
    out = mb.smooth(lambda u, v: u + v, rho="affine").evaluate(
        [Float(x.astype(np.float32)) for x in mu], factor=F)
    np.testing.assert_allclose(np.array(out[0][1]), C[0, 0] + C[1, 1] + 2 * C[0, 1], rtol=1e-5,
                               atol=1e-8)


def test_affine_makes_a_correlated_composition_fourth_order():
    """sin(x^2 + x): x^2 and x are correlated; ignoring it (zero) leaves an O(sigma^2) error."""
    from conftest import expect1
    sig = np.geomspace(0.02, 0.1, 5)
    mu = np.full_like(sig, 0.7)
    ref = np.array([expect1(lambda x: np.sin(x * x + x), 0.7, np.float32(s), "gaussian")[0]
                    for s in sig])
    errs = {}
    for rho in ("zero", "affine"):
        m, _ = stats(mb.smooth(lambda x: o.sin(x * x + x), rho=rho), None, [mu], [sig])
        errs[rho] = np.abs(m - ref)
    slope_zero = np.polyfit(np.log(sig), np.log(errs["zero"]), 1)[0]
    assert 1.7 < slope_zero < 2.3
    assert np.all(errs["affine"] * 10 < errs["zero"])


# ---- sampled rho (eq. 14) -----------------------------------------------------------------------
def test_sampled_rho_needs_calibration_and_estimates_rho():
    g = mb.smooth(lambda u: u * 1.5 + u, rho="sampled")
    out = f"n{g.program.outputs[0]}"                     # the add of 1.5 u and u
    x = Float(np.linspace(-1, 1, 64).astype(np.float32))
    with pytest.raises(RuntimeError, match=r"rho='sampled'.*not calibrated.*calibrate"):
        g.stats(x, sigma=0.2)
    rhos = g.calibrate(x, sigma=0.2, samples=16)
    assert abs(rhos[out] - 1.0) < 1e-5, rhos
    m, v = g.stats(x, sigma=0.2)
    np.testing.assert_allclose(np.array(v), (2.5 * 0.2) ** 2, rtol=1e-5)

    # 2u and -3u: rho = -1; independent inputs: rho ~ 0 (sampling noise ~ 1/sqrt(32))
    def neg(u):
        return u * 2.0 + u * -3.0 + o.sin(u)
    p = mb.trace(neg)
    first = [f"n{i}" for i in p.live if p.nodes[i].op == "add"
             and all(p.nodes[a].op == "mul" for a in p.nodes[i].args)]
    rhos = mb.smooth(neg, rho="sampled").calibrate(x, sigma=0.2)
    assert len(first) == 1 and abs(rhos[first[0]] + 1.0) < 1e-5, rhos
    g = mb.smooth(lambda u, w: u + w, rho="sampled")
    r = g.calibrate(x, x * 0.5, sigma=(0.2, 0.1), samples=32)["n2"]
    assert abs(r) < 0.1, r


def test_sampled_rho_is_saved_in_the_choice_file(tmp_path):
    g = mb.smooth(lambda u: o.sin(u) + o.cos(u), rho="sampled")
    x = Float(np.linspace(0.1, 0.6, 32).astype(np.float32))
    rhos = g.calibrate(x, sigma=0.1)
    assert -1.0 <= rhos["n3"] <= -0.9          # sin and cos fall against each other on (0.1, 0.6)
    path = tmp_path / "c.json"
    g.save(path)
    g2 = mb.smooth(lambda u: o.sin(u) + o.cos(u), choices=str(path))
    np.testing.assert_array_equal(np.array(g2.stats(x, sigma=0.1)[1]), np.array(g.stats(x, sigma=0.1)[1]))


def test_mc_samples_operands_with_their_correlation():
    x = np.linspace(-1, 1, 200) + 0.001
    diff = mb.trace(lambda u: _a1(u) - _a2(u))
    out = f"n{diff.outputs[0]}"
    g = mb.smooth(lambda u: _a1(u) - _a2(u), rule={out: "mc"}, default="gaussian",
                  rho="affine", samples=16)
    m, v = stats(g, None, [x], [0.3])
    # the affine rho is 1 to float32 rounding: sqrt(1 - rho^2) ~ 5e-4 of independent noise
    np.testing.assert_allclose(m, 0.0, atol=5e-4)
    np.testing.assert_allclose(v, 0.0, atol=1e-6)       # vs Var(a1) ~ 1: 1e-6 of it
    g = mb.smooth(lambda u: _a1(u) + _a2(u), rule={out: "mc"}, default="gaussian",
                  rho="affine", samples=32)
    m, v = stats(g, None, [x], [0.3])
    _, vs = stats(mb.smooth(_a1, rho="affine"), None, [x], [0.3])
    ratio = float(np.mean(v / (4 * vs)))
    assert 0.9 < ratio < 1.1, ratio
