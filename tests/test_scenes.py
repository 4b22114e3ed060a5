"""The bundled scenes (scenes/*.xml) and their meshes.

Every scene file loads and renders; the cameras are the reference's (rays compared
with its formulas); the meshes carry the paper's uv; on every geometry a smoothed
1-spp render is closer to a supersampled ground truth than the plain 1-spp render.
"""

from __future__ import annotations

import glob
import importlib.util
import math
import os
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SCENES = os.path.join(ROOT, "scenes")
sys.path.insert(0, HERE)

mi.set_variant("llvm_ad_rgb")
import mi_bandlimit  # noqa: E402,F401
from mi_bandlimit import measure  # noqa: E402
from mi_bandlimit import plugins  # noqa: E402

plugins.register()

W, H = 48, 32           # the scenes' 3:2 aspect
GEOMETRIES = ["plane", "sphere", "saddle", "hyperboloid", "eyelevel"]
SCENE_FILES = sorted(glob.glob(os.path.join(SCENES, "*.xml")))
TEST_SHADER = "_plugin_shaders:stripes"


def _params_for(path: str, **extra) -> dict:
    text = open(path).read()
    p = {"width": str(W), "height": str(H), **{k: str(v) for k, v in extra.items()}}
    for name in ("shader", "sphere_shader"):
        if f'name="{name}"' in text:
            p[name] = TEST_SHADER
    return p


def test_there_are_scenes_for_every_geometry():
    names = {os.path.splitext(os.path.basename(f))[0] for f in SCENE_FILES}
    assert set(GEOMETRIES) <= names


@pytest.mark.parametrize("path", SCENE_FILES, ids=lambda p: os.path.basename(p))
def test_scene_loads_and_renders(path):
    scene = measure.load_scene(path, _params_for(path))
    img = measure.render(scene)
    assert img.shape[:2] == (H, W)
    assert np.isfinite(img).all()
    assert img.max() > 0.05, "nothing visible"


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_scene_defaults_are_the_smoothed_protocol(geometry):
    """Box filter, 1 spp at the pixel centre (stratified, no jitter), 480 x 320, gaussian rule."""
    scene = measure.load_scene(os.path.join(SCENES, f"{geometry}.xml"), {"shader": TEST_SHADER})
    sensor = scene.sensors()[0]
    assert tuple(sensor.film().size()) == (480, 320)
    assert "BoxFilter" in str(sensor.film().rfilter())
    sampler = str(sensor.sampler())
    assert "Stratified" in sampler and "jitter = 0" in sampler
    assert sensor.sampler().sample_count() == 1
    small = {"shader": TEST_SHADER, "width": str(W), "height": str(H)}
    default = measure.render(measure.load_scene(os.path.join(SCENES, f"{geometry}.xml"), small))
    smooth = measure.render(measure.load_scene(os.path.join(SCENES, f"{geometry}.xml"),
                                               {**small, "rule": "gaussian"}))
    plain = measure.render(measure.load_scene(os.path.join(SCENES, f"{geometry}.xml"),
                                              {**small, "rule": "none"}))
    np.testing.assert_array_equal(default, smooth)
    assert np.abs(default - plain).max() > 0.1
    gt = measure.load_scene(os.path.join(SCENES, f"{geometry}.xml"),
                            {"shader": TEST_SHADER, **measure.GROUND_TRUTH, "spp": "16"})
    gs = gt.sensors()[0]
    assert "GaussianFilter[stddev=0.50" in str(gs.film().rfilter())
    assert "jitter = 1" in str(gs.sampler())


def _reference_ray(geometry, x, y):
    """The reference implementation's camera ray for pixel coordinates (x, y) of 480 x 320."""
    if geometry == "plane":
        d = np.array([-(x - 240.0), -240.0, -(y + 1.0)])
        return np.array([0.0, 0.0, 50.0]), d / np.linalg.norm(d)
    if geometry == "sphere":
        a = math.pi / 6
        rx, ry, rz = x - 240.0, y - 160.0, -240.0
        d = np.array([rx, math.cos(a) * ry - math.sin(a) * rz, math.sin(a) * ry + math.cos(a) * rz])
        return np.array([0.0, -300.0 * math.tan(a), 300.0]), d / np.linalg.norm(d)
    th, a = math.pi / 4, math.pi / 3                       # saddle
    rx, ry, rz = x - 240.0, y - 320.0 / 3, -240.0
    ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(a), math.sin(a)
    d = np.array([ct * rx + sa * st * ry + ca * st * rz, ca * ry - sa * rz,
                  -st * rx + sa * ct * ry + ca * ct * rz])
    return np.array([600 * st, -600 * math.tan(a), 600 * ct]), d / np.linalg.norm(d)


@pytest.mark.parametrize("geometry", ["plane", "sphere", "saddle"])
def test_camera_is_the_references(geometry):
    scene = measure.load_scene(os.path.join(SCENES, f"{geometry}.xml"), _params_for(
        os.path.join(SCENES, f"{geometry}.xml")))
    sensor = scene.sensors()[0]
    for fx, fy in [(0.001, 0.002), (0.999, 0.002), (0.003, 0.997), (0.5, 1 / 3), (0.27, 0.61)]:
        ray, _ = sensor.sample_ray_differential(0.0, 0.5, mi.Point2f(fx, fy), mi.Point2f(0.5, 0.5))
        o, d = _reference_ray(geometry, fx * 480, fy * 320)
        np.testing.assert_allclose(np.array(ray.d).ravel(), d, atol=2e-4)
        # Mitsuba starts the ray on the near plane: the reference origin lies on the ray's line
        off = np.array(ray.o).ravel() - o
        assert np.linalg.norm(np.cross(off, d)) < 1e-2 and np.linalg.norm(off) < 1.0


def test_eyelevel_camera_and_ground():
    """1.7 above z = 0, the optical axis 20 degrees below the horizon, 60 degrees across, uv = xy."""
    scene = measure.load_scene(os.path.join(SCENES, "eyelevel.xml"), {"shader": TEST_SHADER})
    sensor = scene.sensors()[0]

    def ray(fx, fy):
        r, _ = sensor.sample_ray_differential(0.0, 0.5, mi.Point2f(fx, fy), mi.Point2f(0.5, 0.5))
        return r

    centre = ray(0.5, 0.5)
    d = np.array(centre.d).ravel()
    assert math.degrees(math.asin(-d[2])) == pytest.approx(20.0, abs=1e-3)
    assert abs(d[0]) < 1e-6 and d[1] < 0
    left, right = (np.array(ray(f, 0.5).d).ravel() for f in (0.0, 1.0))
    assert math.degrees(math.acos(np.dot(left, right))) == pytest.approx(60.0, abs=1e-3)
    o = np.array(centre.o).ravel()
    assert o[2] - np.dot(o - [0, 0, 1.7], d) * d[2] == pytest.approx(1.7, abs=1e-4)  # the eye
    top, bottom = ray(0.5, 0.0), ray(0.5, 1.0)
    assert np.array(top.d).ravel()[2] > 0 > np.array(bottom.d).ravel()[2]     # horizon in view
    si = scene.ray_intersect(bottom)
    p, uv = np.array(si.p).ravel(), np.array(si.uv).ravel()
    assert abs(p[2]) < 1e-4 and np.allclose(uv, p[:2], atol=1e-3)


def _mesh_arrays(name):
    shape = mi.load_dict({"type": "ply", "filename": os.path.join(SCENES, "meshes", f"{name}.ply")})
    p = mi.traverse(shape)
    v = np.array(p["vertex_positions"], dtype=np.float64).reshape(-1, 3)
    n = np.array(p["vertex_normals"], dtype=np.float64).reshape(-1, 3)
    uv = np.array(p["vertex_texcoords"], dtype=np.float64).reshape(-1, 2)
    return v, n, uv


def test_meshes_carry_the_papers_uv():
    v, n, uv = _mesh_arrays("plane")
    np.testing.assert_allclose(uv, v[:, :2], rtol=1e-6, atol=1e-3)
    assert np.allclose(v[:, 2], 0) and np.allclose(n, [0, 0, 1])

    v, n, uv = _mesh_arrays("sphere")
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 175.0, rtol=1e-5)
    np.testing.assert_allclose(n, v / 175.0, atol=1e-5)
    inner = (np.abs(n[:, 1]) < 0.999) & (np.abs(np.abs(uv[:, 0]) - 320) > 1e-3)   # not poles / seam
    np.testing.assert_allclose(uv[inner, 0], np.arctan2(n[inner, 0], n[inner, 2]) * 320 / math.pi, atol=2e-3)
    np.testing.assert_allclose(uv[:, 1], np.arccos(np.clip(n[:, 1], -1, 1)) * 320 / math.pi, atol=0.05)

    v, n, uv = _mesh_arrays("saddle")
    np.testing.assert_allclose(v[:, 1], (v[:, 2] ** 2 - v[:, 0] ** 2) / 900.0, rtol=1e-5, atol=1e-2)
    np.testing.assert_allclose(uv, v[:, [0, 2]] / 10.0, rtol=1e-6, atol=1e-4)
    assert np.abs(v[:, [0, 2]]).max() >= 25000         # reaches to the horizon

    v, n, uv = _mesh_arrays("hyperboloid")
    np.testing.assert_allclose(v[:, 0] ** 2 + v[:, 2] ** 2 - v[:, 1] ** 2, 100.0 ** 2, rtol=1e-4)
    np.testing.assert_allclose(uv[:, 1], v[:, 1] / 100.0 * 320 / math.pi, atol=1e-3)


def test_mesh_script_matches_the_shipped_meshes(tmp_path):
    spec = importlib.util.spec_from_file_location("make_meshes", os.path.join(SCENES, "make_meshes.py"))
    mm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mm)
    assert mm.main(["--out", str(tmp_path), "plane", "hyperboloid"]) == 0
    for name in ("plane", "hyperboloid"):
        new = (tmp_path / f"{name}.ply").read_bytes()
        old = open(os.path.join(SCENES, "meshes", f"{name}.ply"), "rb").read()
        assert new == old, f"scenes/meshes/{name}.ply is stale: run scenes/make_meshes.py"
    assert mm.main(["--out", str(tmp_path), "torus"]) == 2


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_smoothed_is_closer_to_ground_truth_than_plain(geometry, tmp_path):
    path = os.path.join(SCENES, f"{geometry}.xml")
    base = _params_for(path)
    gt = measure.ground_truth(path, base, spp=256, cache_dir=tmp_path)
    plain = measure.render(measure.load_scene(path, {**base, **measure.NO_AA}))
    smooth = measure.render(measure.load_scene(path, {**base, "rule": "gaussian"}))
    e_plain, e_smooth = measure.rms_error(plain, gt), measure.rms_error(smooth, gt)
    assert e_plain > 0.02, f"the plain render of the {geometry} is not aliased enough to test"
    assert e_smooth < 0.6 * e_plain, (geometry, e_plain, e_smooth)
    # the cache returns the same image
    again = measure.ground_truth(path, base, spp=256, cache_dir=tmp_path)
    np.testing.assert_array_equal(gt, again)
    assert len(list(tmp_path.glob("gt-*.npy"))) == 1


_shaders = importlib.util.find_spec("mi_bandlimit.shaders")


@pytest.mark.skipif(_shaders is None, reason="mi_bandlimit.shaders is not available")
def test_builtin_shaders_and_parallax_load_and_render():
    """The paper's 7 shaders and the 3 parallax mappings through the bundled plane scene."""
    from mi_bandlimit import shaders

    path = os.path.join(SCENES, "plane.xml")
    configs = [(name, "none") for name in shaders.PAPER_NAMES] + \
              [("checkerboard", p) for p in shaders.PARALLAX if p != "none"]
    for name, parallax in configs:
        scene = measure.load_scene(path, {"shader": name, "parallax": parallax, "width": "24",
                                          "height": "16", "time": "0.3"})
        img = measure.render(scene)
        assert np.isfinite(img).all(), (name, parallax)
        assert img.max() > 0.01, (name, parallax)


# ---- measure.py ----------------------------------------------------------------------------------
def test_rms_error_clamps_and_checks_shapes():
    a = np.array([[[2.0, 0.5, -1.0]]])
    b = np.array([[[1.0, 0.0, 0.0]]])
    assert measure.rms_error(a, b) == pytest.approx(np.sqrt(0.25 / 3))      # only 0.5 vs 0 counts
    assert measure.rms_error(np.full((4, 5), np.nan), np.zeros((4, 5))) == 0.0
    m = measure.error_map(np.ones((2, 3, 3)), np.zeros((2, 3, 3)))
    assert m.shape == (2, 3) and np.allclose(m, 1.0)
    with pytest.raises(ValueError, match="differ in size"):
        measure.rms_error(np.zeros((2, 3)), np.zeros((3, 2)))


def test_time_render_and_ground_truth_key():
    path = os.path.join(SCENES, "plane.xml")
    scene = measure.load_scene(path, _params_for(path))
    median, compile_s = measure.time_render(scene, spp=1, repeats=2)
    assert 0 < median < 10 and compile_s >= 0
    with pytest.raises(ValueError):
        measure.time_render(scene, spp=1, repeats=0)
    k1 = measure.ground_truth_key(path, _params_for(path), 64, 64)
    assert k1 == measure.ground_truth_key(path, _params_for(path), 64, 64)
    assert k1 != measure.ground_truth_key(path, _params_for(path, time=0.5), 64, 64)
    assert k1 != measure.ground_truth_key(path, _params_for(path), 128, 64)
    with pytest.raises(FileNotFoundError):
        measure.ground_truth(os.path.join(SCENES, "missing.xml"), {}, spp=4)
