"""The footprint-exact reference (``rule="footprint_exact"``, :func:`footprint_reference`).

The plain shader averaged over the Gaussian of the program's inputs: where a rule is exact
(sinusoids) the smoothed render equals it within the Monte Carlo noise; where it is not
(steps composed by products) they differ; and on a sinusoid it matches the closed-form
convolution with the full footprint covariance.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
mi.set_variant("llvm_ad_rgb")
import mi_bandlimit  # noqa: E402,F401
from mi_bandlimit import measure, scenes  # noqa: E402
from mi_bandlimit.plugins import reference as R  # noqa: E402
from mi_bandlimit.plugins.properties import PluginError  # noqa: E402

import _plugin_shaders as S  # noqa: E402
from test_plugins import H, W, _uv_jacobian_fd, plane_scene, render  # noqa: E402

N = 4096


def _ref(shader, **tex):
    return render(plane_scene(shader, rule="footprint_exact", reference_samples=N, **tex))


def test_exact_rule_matches_the_reference_within_noise():
    smoothed = render(plane_scene(S.two_waves, rule="gaussian"))
    ref = _ref(S.two_waves)
    plain = render(plane_scene(S.two_waves, rule="none"))
    # the shader's std under a pixel is at most 0.25 sqrt(2): N samples leave 0.35 / 64 at worst
    noise = 0.25 * np.sqrt(2.0) / np.sqrt(N)
    assert np.sqrt(np.mean((smoothed - ref) ** 2)) < noise / 4
    assert np.max(np.abs(smoothed - ref)) < 3 * noise      # the largest of 1536 pixels' noise
    assert np.sqrt(np.mean((plain - ref) ** 2)) > 20 * noise      # there is something to smooth


def test_reference_is_the_closed_form_convolution_with_full_covariance():
    """0.5 + 0.5 sin(K.uv) under N(uv, s^2 J J^T): the reference needs no rule at all."""
    scene = plane_scene(S.wave, rule="footprint_exact", reference_samples=N)
    got = render(scene)[..., 0].ravel()
    gx, gy = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    uv, jx, jy = _uv_jacobian_fd(scene, gx.ravel(), gy.ravel())
    k = np.array(S.K)[:, None]
    var = 0.25 * ((k * jx).sum(0) ** 2 + (k * jy).sum(0) ** 2)
    want = 0.5 + 0.5 * np.sin((k * uv).sum(0)) * np.exp(-0.5 * var)
    rows = gy.ravel() > H / 3       # away from the horizon, where float uv differences are coarse
    assert np.sqrt(np.mean((got - want)[rows] ** 2)) < 3e-3     # the finite-difference J limits it


def test_inexact_rule_differs_from_the_reference():
    # the per-node rules (the checker's two-phase region smooths it exactly for the Gaussian)
    from mi_bandlimit.periodic.family import node_rules_only
    with node_rules_only():
        smoothed = render(plane_scene(S.checker, rule="gaussian"))
    ref = _ref(S.checker)
    assert np.sqrt(np.mean((smoothed - ref) ** 2)) > 0.01


def test_reference_is_deterministic_and_sample_count_changes_little():
    a, b = _ref(S.checker), _ref(S.checker)
    assert np.array_equal(a, b)
    coarse = render(plane_scene(S.checker, rule="footprint_exact", reference_samples=256))
    assert 0 < np.sqrt(np.mean((coarse - a) ** 2)) < 0.5 / np.sqrt(256)   # a 0/1 shader: std <= 0.5


def test_footprint_reference_of_a_file_and_of_a_loaded_scene():
    params = {"shader": "_plugin_shaders:checker", "width": W, "height": H}
    from_file = R.footprint_reference(scenes.path("plane"), samples=N, **params)
    assert from_file.shape == (H, W, 3)
    scene = measure.load_scene(scenes.path("plane"), params)
    smoothed = measure.render(scene)
    assert np.allclose(R.footprint_reference(scene, samples=N), from_file, atol=1e-6)
    assert np.array_equal(measure.render(scene), smoothed)             # the rule is restored
    with pytest.raises(ValueError, match="need a scene file"):
        R.footprint_reference(scene, shader="circles")
    with pytest.raises(ValueError, match=">= 1"):
        R.footprint_reference(scene, samples=0)


def test_bad_reference_samples_is_a_clear_error():
    with pytest.raises(Exception, match="reference_samples.*>= 1") as e:
        plane_scene(S.checker, rule="footprint_exact", reference_samples=0)
    assert isinstance(e.value, (PluginError, RuntimeError))
    with pytest.raises(Exception, match="footprint_exact"):
        plane_scene(S.checker, rule="gauss")


def test_footprint_error_of_a_grazing_sinusoid_is_below_16_spp_supersampling(tmp_path):
    """On the plane (grazing towards the horizon) the linearised footprint is not what limits
    a sinusoid: footprint-exact is closer to the ground truth than 16-spp supersampling."""
    path = scenes.path("plane")
    params = {"shader": "_plugin_shaders:wave", "width": W, "height": H}
    gt = measure.ground_truth(path, params, spp=256, cache_dir=tmp_path)
    ss16 = measure.render(measure.load_scene(path, {**params, **measure.SUPERSAMPLING, "spp": 16}), seed=3)
    ref = R.footprint_reference(path, samples=N, **params)
    assert measure.rms_error(ref, gt) < 0.5 * measure.rms_error(ss16, gt)
