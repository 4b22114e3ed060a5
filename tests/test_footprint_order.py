"""The second-order footprint (``footprint_order = 2``, :func:`.footprint.gaussian_footprint`).

Its second derivatives H = g tau^T + tau g^T against second differences of the hit uv over
pixel offsets (flat geometries, where they are exact); its moments against Gauss-Hermite
quadrature of the projective map it models; the property and the camera axis.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
mi.set_variant("llvm_ad_rgb")
import mi_bandlimit  # noqa: E402,F401
from mi_bandlimit import scenes  # noqa: E402
from mi_bandlimit.plugins import footprint as FP  # noqa: E402
from mi_bandlimit.plugins.integrators import camera_axis  # noqa: E402

import _plugin_shaders as S  # noqa: E402
from test_plugins import plane_scene, render  # noqa: E402

W, H = 48, 32


def _hit(scene, x, y):
    pos = mi.Point2f(mi.Float(x / W), mi.Float(y / H))
    ray, _ = scene.sensors()[0].sample_ray_differential(mi.Float(0.0), mi.Float(0.5), pos,
                                                        mi.Point2f(0.5, 0.5))
    return FP.camera_hit(scene, ray, mi.Bool(True), ["u", "v"])


@pytest.mark.parametrize("geometry", ["plane", "eyelevel"])
def test_second_derivatives_match_finite_differences(geometry):
    scene = mi.load_file(scenes.path(geometry), shader="_plugin_shaders:stripes", width=str(W),
                         height=str(H))
    axis = camera_axis(scene.sensors()[0], scene)
    gx, gy = np.meshgrid(np.arange(1, W, 3) + 0.5, np.arange(2, H, 2) + 0.5)
    px, py = gx.ravel(), gy.ravel()
    si = _hit(scene, px, py)
    tx, ty = (np.array(t, dtype=np.float64) for t in FP.depth_rate(si, axis))
    h = 0.5

    def uv(dx, dy):
        return np.array(_hit(scene, px + dx, py + dy).uv, dtype=np.float64)

    c = uv(0, 0)
    fd = {"xx": (uv(h, 0) - 2 * c + uv(-h, 0)) / h ** 2, "yy": (uv(0, h) - 2 * c + uv(0, -h)) / h ** 2,
          "xy": (uv(h, h) - uv(h, -h) - uv(-h, h) + uv(-h, -h)) / (4 * h * h)}
    ok = np.array(si.is_valid())
    assert ok.sum() > 100
    checked = 0
    for i, (gxi, gyi) in enumerate([(si.duv_dx.x, si.duv_dy.x), (si.duv_dx.y, si.duv_dy.y)]):
        gxi, gyi = np.array(gxi, dtype=np.float64), np.array(gyi, dtype=np.float64)
        want = {"xx": 2 * gxi * tx, "yy": 2 * gyi * ty, "xy": gxi * ty + gyi * tx}
        size = sum(np.abs(fd[k][i]) for k in fd)
        if np.median(size[ok]) < 1e-6:
            continue
        err = sum(np.abs(want[k] - fd[k][i]) for k in fd)
        rel = err[ok] / (size[ok] + 1e-2 * np.median(size[ok]))
        assert np.median(rel) < 0.05, (geometry, "uv"[i], np.median(rel))
        assert np.percentile(rel, 80) < 0.1, (geometry, "uv"[i], np.percentile(rel, 80))
        checked += 1
    assert checked == 2


def _gauss_hermite_moments(g, tau, s, n=80):
    """Mean and covariance of g o / (1 - tau . o), o ~ N(0, s^2 I), by tensor Gauss-Hermite."""
    x, w = np.polynomial.hermite_e.hermegauss(n)
    w = w / w.sum()
    ox, oy = np.meshgrid(x * s, x * s, indexing="ij")
    ww = np.outer(w, w)
    vals = [(gi[0] * ox + gi[1] * oy) / (1 - tau[0] * ox - tau[1] * oy) for gi in g]
    mean = np.array([(ww * v).sum() for v in vals])
    cov = np.array([[(ww * (a - ma) * (b - mb)).sum() for b, mb in zip(vals, mean)]
                    for a, ma in zip(vals, mean)])
    return mean, cov


def test_second_order_moments_are_those_of_the_projective_map():
    g = np.array([[1.3, -0.4], [0.2, 0.9]])            # two features' gradients
    tau = np.array([0.05, -0.12])
    s = 0.5
    values = {"u": [mi.Float(0.0)], "v": [mi.Float(0.0)]}
    jac = {"u": [(mi.Float(g[0, 0]), mi.Float(g[0, 1]))], "v": [(mi.Float(g[1, 0]), mi.Float(g[1, 1]))]}
    means, rows = FP.gaussian_footprint(values, jac, s, (mi.Float(tau[0]), mi.Float(tau[1])))
    mean = np.array([means[f][0][0] for f in "uv"])
    factor = np.array([[r[0] for r in rows[f][0]] for f in "uv"], dtype=np.float64)
    cov = factor @ factor.T
    want_mean, want_cov = _gauss_hermite_moments(g, tau, s)
    first = s * s * g @ g.T                            # the linearised footprint's covariance
    # the mean is right to O(s^4 |tau|^3 |g|): 3 s^2 |tau|^2 (1.3 %) of the shift; the first-order
    # mean (no shift) is off by all of it
    assert np.abs(mean - want_mean).max() < 0.02 * np.abs(want_mean).max()
    assert np.abs(cov - want_cov).max() < 0.1 * np.abs(first - want_cov).max()
    m1, r1 = FP.gaussian_footprint(values, jac, s)
    assert [m1[f][0] for f in "uv"] == [values[f][0] for f in "uv"] and len(r1["u"][0]) == 2


def test_camera_axis_and_property():
    scene = mi.load_file(scenes.path("eyelevel"), shader="_plugin_shaders:stripes", width=str(W),
                         height=str(H))
    a = math.radians(20.0)
    axis = np.array(camera_axis(0, scene), dtype=np.float64).ravel()
    np.testing.assert_allclose(axis, [0.0, -math.cos(a), -math.sin(a)], atol=1e-6)
    assert camera_axis(5, scene) is None
    first = render(plane_scene(S.wave, rule="gaussian", rho="affine"))
    second = render(plane_scene(S.wave, rule="gaussian", rho="affine", footprint_order=2))
    assert 1e-4 < np.abs(first - second).max() < 0.05          # a small correction
    with pytest.raises(Exception, match="footprint_order.*allowed: 1, 2"):
        plane_scene(S.wave, footprint_order=3)
