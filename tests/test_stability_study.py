"""The stability study's functions (tuning/stability.py): its float64 reference convolution
against closed forms, its kernels, and its measures on synthetic and real rule outputs."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.special import dawsn, ndtr

import mi_bandlimit  # noqa: F401  (sets up LLVM before drjit)
from mi_bandlimit.tuning.experiments import stability as S
from mi_bandlimit.tuning.experiments import stability_reference as SR

P = SR.programs()
SIGMAS = (1e-4, 1e-3, 0.01, 0.1, 0.3, 1.0, 3.0, 10.0, 100.0, 1000.0)


def test_step_reference_is_the_normal_cdf():
    for s in SIGMAS:
        for mu in (-0.3, -0.005, 0.002, 0.02, 1.0):
            assert SR.convolve(P["step"], mu, s) == pytest.approx(ndtr(mu / s), abs=1e-12)
    assert SR.convolve(P["step"], 0.3, 0.0) == 1.0 and SR.convolve(P["step"], -0.3, 0.0) == 0.0


def test_fract_reference_matches_its_fourier_series():
    """E fract(X) = 1/2 - sum_n sin(2 pi n mu) / (pi n) exp(-2 pi^2 n^2 s^2); covers the direct
    quadrature (small sigma) and the wrapped-kernel path (sigma > a period)."""
    n = np.arange(1, 20000)
    for s in SIGMAS[1:]:
        for mu in (0.03, 0.5, 0.97, 3.3):
            exact = 0.5 - np.sum(np.sin(2 * np.pi * n * mu) / (np.pi * n) * np.exp(-2 * np.pi ** 2 * n ** 2 * s ** 2))
            assert SR.convolve(P["fract"], mu, s) == pytest.approx(exact, abs=1e-10), (mu, s)


def test_inverse_reference_is_the_principal_value():
    """PV E[1/X] = sqrt(2)/s D(mu / (sqrt(2) s)), D Dawson's function."""
    for s in SIGMAS:
        for mu in (0.01, 0.2, -0.1):
            exact = math.sqrt(2) / s * dawsn(mu / (math.sqrt(2) * s))
            got = SR.convolve(P["inv"], mu, s)
            assert abs(got - exact) <= 1e-7 * max(abs(exact), 1.0), (mu, s, got, exact)


def test_tan_reference_is_the_principal_value():
    """PV E tan(X) = 2 sum_k (-1)^(k-1) sin(2 k mu) exp(-2 k^2 s^2)."""
    for s in (0.02, 0.1, 0.3, 1.0, 10.0):
        k = np.arange(1, int(8 / s) + 10)
        for mu in (math.pi / 2 - 0.01, 0.3, math.pi / 2 + 0.02):
            exact = 2 * np.sum((-1.0) ** (k - 1) * np.sin(2 * k * mu) * np.exp(-2 * k * k * s * s))
            got = SR.convolve(P["tan"], mu, s)
            assert abs(got - exact) <= 1e-7 * max(abs(exact), 1.0), (mu, s, got, exact)


def test_pow50_reference_matches_the_gaussian_moments():
    for s in SIGMAS:
        for mu in (0.9, 1.0):
            exact = sum(math.comb(50, 2 * k) * mu ** (50 - 2 * k) * s ** (2 * k) * math.prod(range(1, 2 * k, 2))
                        for k in range(26))
            assert SR.convolve(P["pow50"], mu, s) == pytest.approx(exact, rel=1e-10)


def test_sin_x2_closed_form_matches_quadrature():
    for mu in (0.5, 2.0):
        for s in (0.01, 0.1, 0.5, 2.0):
            quad = dataclasses.replace(P["sin_x2"], closed_form=None, wiggle=0.5 / (1 + 4 * mu + 8 * s))
            assert SR.convolve(quad, mu, s) == pytest.approx(SR._sin_x2_closed(mu, s), abs=1e-10)


@pytest.mark.parametrize("kernel", ["box", "tent"])
def test_compact_kernels_give_their_own_cdf(kernel):
    """step convolved with box / tent: the kernel's CDF at mu / sigma (unit variance)."""
    def cdf(w):
        if kernel == "box":
            return float(np.clip((w + math.sqrt(3.0)) / (2 * math.sqrt(3.0)), 0, 1))
        h = math.sqrt(6.0)
        w = float(np.clip(w, -h, h))
        return 0.5 + w / h - math.copysign(w * w, w) / (2 * h * h)
    for s in (0.001, 0.1, 1.0, 100.0):
        for mu in (-0.05, 0.002, 0.02, 0.3):
            assert SR.convolve(P["step"], mu, s, kernel) == pytest.approx(cdf(mu / s), abs=1e-12)
    # periodic path: far wider than a period, box and tent average fract to 1/2
    assert SR.convolve(P["fract"], 0.3, 500.0, kernel) == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize("kernel,sigma", [("gaussian", 0.3), ("gaussian", 2.5), ("box", 0.7), ("tent", 3.0)])
def test_wrapped_kernel_is_a_density_on_one_period(kernel, sigma):
    T = 1.7
    y = np.linspace(-T / 2, T / 2, 20001)
    w = SR.wrapped_pdf(kernel, y, sigma, T)
    assert np.all(w >= 0)
    assert np.trapezoid(w, y) == pytest.approx(1.0, abs=1e-4)


def test_wrapped_gaussian_series_equals_its_images():
    """Just above sigma = T the Fourier branch takes over from the image sum: both must agree."""
    T, s = 1.0, 1.0001
    y = np.linspace(-0.5, 0.5, 101)
    images = sum(SR.kernel_pdf("gaussian", y + k * T, s) for k in range(-40, 41))
    np.testing.assert_allclose(SR.wrapped_pdf("gaussian", y, s, T), images, rtol=1e-12)


def test_bad_inputs_are_refused_with_what_is_allowed():
    with pytest.raises(ValueError, match="sigma must be finite and >= 0"):
        SR.convolve(P["step"], 0.0, -1.0)
    with pytest.raises(ValueError, match="allowed: gaussian, box, tent"):
        SR.kernel_pdf("cauchy", np.zeros(1), 1.0)
    with pytest.raises(ValueError, match="allowed: step, fract"):
        S.run(["nope"])


def test_replicas_are_consecutive_float32_values():
    r = S.replicas(np.array([0.25, -3.0, 100.0]), 5)
    assert r.shape == (3, 5) and r.dtype == np.float32
    assert np.all(np.diff(r, axis=1) > 0)
    np.testing.assert_array_equal(r[:, 1], np.nextafter(r[:, 0], np.float32(np.inf)))


def test_measure_separates_bias_noise_and_nan():
    prog = P["step"]
    rng = np.random.default_rng(1)
    n_mu, n_s, R = 4, 3, 4000
    ref = rng.uniform(0, 1, (n_mu, n_s))
    mean = ref[..., None] + 0.1 + 0.2 * rng.standard_normal((n_mu, n_s, R))
    var = np.ones_like(mean)
    mean[0, 2, :10] = np.nan                                   # NaN lanes at the last sigma
    var[1, 2, :30] = -1.0                                      # negative variance counts too
    m = S.measure(prog, S.RuleResult("x", mean, var), ref)
    np.testing.assert_allclose(m["bias"], 0.1, atol=0.01)
    np.testing.assert_allclose(m["noise"], 0.2, atol=0.01)
    np.testing.assert_allclose(m["error"], math.hypot(0.1, 0.2), atol=0.01)
    assert m["nan"][0] == 0 and m["nan"][1] == 0
    assert m["nan"][2] == pytest.approx(40 / (n_mu * R))
    # unbounded programs are relative to max(|ref|, 1)
    big = np.full((1, 1), 1000.0)
    mu = np.full((1, 1, 3), 1100.0)
    m = S.measure(P["pow50"], S.RuleResult("x", mu, np.ones_like(mu)), big)
    assert m["bias"][0] == pytest.approx(0.1)


def test_intervals_and_breakdown():
    s = [0.0, 0.1, 1.0, 10.0, 100.0]
    assert S.intervals(s, [False, True, True, False, True]) == [(0.1, 1.0), (100.0, 100.0)]
    assert S.intervals(s, [False] * 5) == []
    m = {"error": np.array([0.0, 0.01, 0.3, 0.2, 0.01]), "bias": np.array([0.0, 0.01, 0.3, 0.2, 0.01]),
         "noise": np.zeros(5), "nan": np.zeros(5)}
    b = S.breakdown(P["step"], s, m)
    assert b["kind"] == "bias" and b["broken"] == [(1.0, 10.0)] and b["max_at"] == 1.0
    m["noise"] = np.array([0.0, 0.0, 0.5, 0.5, 0.0])
    m["error"] = np.hypot(m["bias"], m["noise"])
    assert S.breakdown(P["step"], s, m)["kind"] == "noise"
    m["nan"] = np.array([0, 0, 0, 0, 0.5])
    b = S.breakdown(P["step"], s, m)
    assert b["kind"] == "nan" and b["nan_sigmas"] == [100.0]
    assert "NaN" in S.describe(P["step"], "gaussian", b)


def test_rules_on_step_gaussian_exact_none_breaks_mc_is_noisy():
    """The Gaussian rule is exact for a jump (Phi(mu / sigma)); the plain op breaks once sigma
    reaches the distance to the jump; mc's error is noise."""
    prog = P["step"]
    sig = (0.0, 1e-3, 0.01, 0.1, 1.0, 10.0)
    mus = np.asarray(prog.mus, dtype=np.float32).astype(np.float64)
    ref = SR.reference_table(prog, mus, sig)
    out = {}
    for rule in ("gaussian", "none", "mc"):
        res = S.evaluate_rule(prog, rule, mus, sig, reps=6)
        out[rule] = S.measure(prog, res, ref)
    assert np.nanmax(out["gaussian"]["error"]) < 1e-5
    assert out["none"]["error"][0] < 1e-6 and out["none"]["error"][-1] > 0.2
    assert np.all(out["mc"]["noise"][1:] > 0.01) and out["mc"]["noise"][0] == 0
    assert all(np.all(m["nan"] == 0) for m in out.values())


def test_run_writes_the_chart_and_the_summary(tmp_path):
    data = S.run(["sign_sin"], docs=tmp_path / "docs", out=tmp_path / "out", sigmas=(0.0, 0.01, 1.0, 100.0),
                 reps=3, progress=False)
    assert (tmp_path / "docs" / "stability_sign_sin.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "out" / "stability.json").read_text())
    d = saved["programs"][0]
    assert d["name"] == "sign_sin" and set(d["rules"]) == set(S.RULES)
    assert len(d["rules"]["gaussian"]["error"]) == 4
    # the summary's words come from the measurements: a rule said to be "within" has no broken sigma
    for r, info in d["rules"].items():
        assert info["sentence"].startswith(r + ":")
        assert ("within" in info["sentence"]) == (info["breakdown"]["kind"] == "ok")
    md = S.summary_markdown(data["programs"], image_prefix="")
    assert "stability_sign_sin.png" in md and "sign(sin(x))" in md
    assert S.table_markdown(data["programs"]).count("\n") == 2
