"""The Mitsuba plugins: texture ``bandlimited``, integrators ``footprint`` and ``footprint_path``.

Real Mitsuba renders of small images (llvm_ad_rgb). The footprint is checked
against finite differences of the features between rays through nearby film
positions; the smoothed texture against the closed-form Gaussian convolution
of a sinusoid (which needs the full, correlated footprint covariance).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
import drjit as dr  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SCENES = os.path.join(ROOT, "scenes")
sys.path.insert(0, HERE)

mi.set_variant("llvm_ad_rgb")
import mi_bandlimit as mb  # noqa: E402
from mi_bandlimit import plugins  # noqa: E402

plugins.register()
from mi_bandlimit.plugins import bandlimited as B  # noqa: E402
from mi_bandlimit.plugins import footprint as FP  # noqa: E402
from mi_bandlimit.plugins.properties import user_message  # noqa: E402

import _plugin_shaders as S  # noqa: E402

W, H = 48, 32
IDENTITY = ((1.0, 0.0), (0.0, 1.0))


def plane_sensor(w=W, h=H, spp=1, rfilter="box", jitter=False):
    """The paper's plane camera (as in scenes/plane.xml)."""
    return {"type": "perspective", "fov": 90, "fov_axis": "x", "principal_point_offset_y": 0.503125,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 50], target=[0, -1, 50], up=[0, 0, 1]),
            "sampler": {"type": "stratified", "sample_count": spp, "jitter": jitter},
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": rfilter},
                     "pixel_format": "rgb"}}


def texture(shader, **props):
    return {"type": "bandlimited", "shader": B.Shader(shader) if callable(shader) else shader, **props}


def plane_scene(shader, integrator="footprint", sensor=None, **tex):
    return mi.load_dict({
        "type": "scene", "integrator": {"type": integrator}, "sensor": sensor or plane_sensor(),
        "surface": {"type": "ply", "filename": os.path.join(SCENES, "meshes", "plane.ply"),
                    "bsdf": {"type": "diffuse", "reflectance": texture(shader, **tex)}}})


def render(scene, spp=None, seed=0):
    img = mi.render(scene, spp=spp or 0, seed=seed) if spp else mi.render(scene, seed=seed)
    return np.array(img, dtype=np.float64)


# ---- registration -------------------------------------------------------------------------------
def test_register_is_idempotent_and_plugins_load():
    assert plugins.register() is True
    assert plugins.register() is True
    tex = mi.load_dict(texture(S.stripes))
    assert "BandlimitedTexture" in str(tex)
    assert "Footprint" in str(mi.load_dict({"type": "footprint"}))
    assert "FootprintPath" in str(mi.load_dict({"type": "footprint_path", "max_depth": 4}))


def test_register_before_a_variant_is_set():
    """import mi_bandlimit first, set the variant later: the variant callback registers."""
    code = ("import mi_bandlimit, mitsuba as mi; mi.set_variant('llvm_ad_rgb'); "
            "print(mi.load_dict({'type': 'footprint'}))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "FootprintIntegrator" in out.stdout


# ---- the footprint --------------------------------------------------------------------------------
def _scene_for(geometry):
    if geometry == "sphere-analytic":
        sensor = mi.load_file(os.path.join(SCENES, "sphere.xml"), shader="_plugin_shaders:stripes",
                              width=str(W), height=str(H)).sensors()[0]
        return mi.load_dict({"type": "scene", "sensor": sensor,
                             "s": {"type": "sphere", "radius": 175.0}})
    return mi.load_file(os.path.join(SCENES, f"{geometry}.xml"), shader="_plugin_shaders:stripes",
                        width=str(W), height=str(H))


def _features_at(scene, px, py, jacobian):
    sensor = scene.sensors()[0]
    pos = mi.Point2f(mi.Float(px / W), mi.Float(py / H))
    ray, _ = sensor.sample_ray_differential(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
    si = FP.camera_hit(scene, ray, mi.Bool(True))
    vals, jac = FP.features(si, ["u", "v", "p", "n", "view"], IDENTITY, (0.0, 0.0),
                            mi.Float(0.0), mi.Vector3f(0, 0, 1), with_jacobian=jacobian)
    return vals, jac, np.array(si.is_valid())


@pytest.mark.parametrize("geometry", ["plane", "sphere-analytic", "sphere", "saddle", "hyperboloid"])
def test_footprint_matches_finite_differences(geometry):
    """J (AD through the intersection, chain rule in the texture) vs central differences at h=0.05 px."""
    scene = _scene_for(geometry)
    gx, gy = np.meshgrid(np.arange(1, W, 5) + 0.5, np.arange(1, H, 4) + 0.5)
    px, py = gx.ravel(), gy.ravel()
    h = 0.05
    vals, jac, ok = _features_at(scene, px, py, True)
    shifted = {}
    for key, (dx, dy) in {"xp": (h, 0), "xm": (-h, 0), "yp": (0, h), "ym": (0, -h)}.items():
        v, _, valid = _features_at(scene, px + dx, py + dy, False)
        shifted[key] = v
        ok &= valid
    assert ok.sum() >= 20, f"too few pixels hit the {geometry}"
    checked = 0
    for name in ("u", "v", "p", "n", "view"):
        for c in range(len(vals[name])):
            fdx = (np.array(shifted["xp"][name][c]) - np.array(shifted["xm"][name][c]))[ok] / (2 * h)
            fdy = (np.array(shifted["yp"][name][c]) - np.array(shifted["ym"][name][c]))[ok] / (2 * h)
            if jac[name] is None:           # no Jacobian: an exact input (a constant normal)
                jx = jy = np.zeros(int(ok.sum()))
            else:
                jx, jy = np.array(jac[name][c][0])[ok], np.array(jac[name][c][1])[ok]
            size = np.abs(fdx) + np.abs(fdy)
            if np.median(size) < 1e-7:      # a constant component (the plane's normal)
                assert np.max(np.abs(jx) + np.abs(jy)) < 1e-5, f"{name}[{c}] should not vary"
                continue
            rel = (np.abs(jx - fdx) + np.abs(jy - fdy)) / (size + 1e-3 * np.median(size))
            assert np.median(rel) < 0.02, f"{geometry} {name}[{c}]: median relative error {np.median(rel):.3f}"
            assert np.percentile(rel, 80) < 0.05, f"{geometry} {name}[{c}]: 80th pct {np.percentile(rel, 80):.3f}"
            checked += 1
    assert checked >= 7


def _uv_jacobian_fd(scene, px, py, h=0.05):
    sensor = scene.sensors()[0]

    def uv(x, y):
        pos = mi.Point2f(mi.Float(x / W), mi.Float(y / H))
        ray, _ = sensor.sample_ray_differential(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
        si = scene.ray_intersect(ray)
        return np.array(si.uv, dtype=np.float64)

    centre = uv(px, py)
    jx = (uv(px + h, py) - uv(px - h, py)) / (2 * h)
    jy = (uv(px, py + h) - uv(px, py - h)) / (2 * h)
    return centre, jx, jy


def test_smoothed_wave_is_the_gaussian_convolution_with_full_covariance():
    """0.5 + 0.5 sin(K.uv) under N(uv, s^2 J J^T): the texture gives the closed form, and the
    u-v correlation matters (a diagonal covariance would be clearly worse). The correlation of
    K0 u and K1 v reaches their sum through the affine rho rule (rho="zero" drops it)."""
    scene = plane_scene(S.wave, rule="gaussian", rho="affine")
    img = render(scene)[..., 0]
    gx, gy = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    px, py = gx.ravel(), gy.ravel()
    uv, jx, jy = _uv_jacobian_fd(scene, px, py)
    k = np.array(S.K)[:, None]
    s = 0.5
    full = s * s * ((k * jx).sum(0) ** 2 + (k * jy).sum(0) ** 2)
    diag = s * s * (k[0] ** 2 * (jx[0] ** 2 + jy[0] ** 2) + k[1] ** 2 * (jx[1] ** 2 + jy[1] ** 2))
    phase = np.sin((k * uv).sum(0))
    want_full = 0.5 + 0.5 * phase * np.exp(-0.5 * full)
    want_diag = 0.5 + 0.5 * phase * np.exp(-0.5 * diag)
    got = img.ravel()
    rows = py > H / 3                       # away from the horizon rows (fully attenuated anyway)
    err_full = np.sqrt(np.mean((got - want_full)[rows] ** 2))
    err_diag = np.sqrt(np.mean((got - want_diag)[rows] ** 2))
    assert err_full < 5e-3, err_full
    assert err_diag > 4 * err_full, (err_full, err_diag)
    # and it differs from the plain shader
    plain = 0.5 + 0.5 * phase
    assert np.sqrt(np.mean((got - plain)[rows] ** 2)) > 10 * err_full


def test_smoothed_render_beats_plain_render_against_supersampling():
    gt = np.zeros((H, W, 3))
    ss = plane_scene(S.stripes, rule="none", sensor=plane_sensor(spp=64, rfilter="gaussian", jitter=True))
    for i in range(4):
        gt += render(ss, seed=i) / 4
    plain = render(plane_scene(S.stripes, rule="none"))
    smooth = render(plane_scene(S.stripes, rule="gaussian"))
    e_plain = np.sqrt(np.mean((np.clip(plain, 0, 1) - gt) ** 2))
    e_smooth = np.sqrt(np.mean((np.clip(smooth, 0, 1) - gt) ** 2))
    assert e_smooth < 0.25 * e_plain, (e_plain, e_smooth)


# ---- sigma 0 ----------------------------------------------------------------------------------------
def test_sigma_zero_reproduces_the_plain_shader():
    plain = render(plane_scene(S.lit, rule="none"))
    zero = render(plane_scene(S.lit, rule="gaussian", sigma_pixel=0.0))
    assert np.array_equal(plain, zero)
    smooth_scene = plane_scene(S.lit, rule="gaussian")
    smooth = render(smooth_scene)
    assert np.abs(smooth - plain).max() > 0.1
    params = mi.traverse(smooth_scene)
    params["surface.bsdf.reflectance.sigma_pixel"] = 0.0
    params.update()
    assert np.array_equal(render(smooth_scene), plain)


def test_zero_footprint_through_the_smoothed_program_is_plain():
    """The smoothed program itself, fed the features with F = 0, returns the plain values."""
    scene = plane_scene(S.lit, rule="gaussian")
    gx, gy = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    names = ["u", "v", "n", "view", "light"]
    vals, jac, ok = _features_at(scene, gx.ravel(), gy.ravel(), True)
    light = [mi.Float(x) for x in B.DEFAULT_LIGHT]
    vals["light"] = light
    g = mb.smooth(S.lit, rule="gaussian", shapes={"n": 3, "view": 3, "light": 3})
    means, zero = [], []
    for name in g.program.inputs:
        feat, _, comp = name.partition(".")
        means.append(vals[feat]["xyz".index(comp) if comp else 0])
        zero.append([mi.Float(0.0), mi.Float(0.0)])
    out = [np.array(m) for m, _ in g.evaluate(means, zero)]
    plain = S.lit(vals["u"][0], vals["v"][0], mi.Vector3f(*vals["n"]), mi.Vector3f(*vals["view"]),
                  mi.Vector3f(*light))
    for c in range(3):
        np.testing.assert_allclose(out[c][ok], np.array(plain[c])[ok], rtol=0, atol=1e-6)


# ---- parameters --------------------------------------------------------------------------------------
def _kernel_launches():
    return [h for h in dr.kernel_history() if "cache_hit" in h]


@pytest.mark.parametrize("rule", ["none", "gaussian"])
def test_traverse_edits_change_the_image_without_recompiling(rule):
    scene = plane_scene(S.bands, rule=rule, time=0.0, freq=0.05)
    params = mi.traverse(scene)
    for key in ("time", "freq", "offset", "light", "sigma_pixel"):
        assert f"surface.bsdf.reflectance.{key}" in params
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        first = render(scene)
        dr.kernel_history()
        images = []
        for key, value in (("time", 0.3), ("freq", 0.07), ("offset", 0.25)):
            params[f"surface.bsdf.reflectance.{key}"] = value
            params.update()
            images.append(render(scene))
            launches = _kernel_launches()
            assert launches, "no kernel was launched"
            assert all(h["cache_hit"] for h in launches), f"editing {key} recompiled a kernel"
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    previous = first
    for img in images:
        assert np.abs(img - previous).max() > 0.5       # stripes moved
        previous = img


def test_shader_uniforms_and_light_are_properties():
    base = render(plane_scene(S.tinted))
    red = render(plane_scene(S.tinted, tint=mi.ScalarColor3f(1.0, 0.0, 0.0)))
    assert np.abs(red[..., 1]).max() < 1e-6 and red[..., 0].max() > 0.5
    assert np.abs(base[..., 1] - 0.5 * base[..., 0]).max() < 1e-5
    lit_a = render(plane_scene(S.lit, rule="none"))
    lit_b = render(plane_scene(S.lit, rule="none", light=mi.ScalarVector3f(-1.0, 0.2, 0.3)))
    assert np.abs(lit_a - lit_b).max() > 0.1


def test_to_uv_transform():
    tr = mi.ScalarTransform4f().translate([3.0, -1.0, 0.0]).scale([2.0, 3.0, 1.0])
    for rule in ("none", "gaussian"):
        a = render(plane_scene(S.stripes, rule=rule, to_uv=tr))
        b = render(plane_scene(S.uv_scaled, rule=rule))
        np.testing.assert_allclose(a, b, atol=2e-3 if rule == "gaussian" else 0.0)


def test_shader_as_module_function_string_and_as_object():
    a = render(plane_scene("_plugin_shaders:stripes", rule="gaussian"))
    b = render(plane_scene(S.stripes, rule="gaussian"))
    np.testing.assert_array_equal(a, b)


def test_texture_interface():
    tex = mi.load_dict(texture(S.tinted, rule="gaussian"))
    scene = plane_scene(S.tinted)
    sensor = scene.sensors()[0]
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, mi.Point2f(0.3, 0.7), mi.Point2f(0.5, 0.5))
    si = FP.camera_hit(scene, ray, True)
    c3 = np.array(tex.eval_3(si)).ravel()
    c = np.array(tex.eval(si)).ravel()
    c1 = float(np.array(tex.eval_1(si)).ravel()[0])
    np.testing.assert_allclose(c, c3)
    assert abs(c1 - (0.212671 * c3[0] + 0.715160 * c3[1] + 0.072169 * c3[2])) < 1e-5
    assert tex.is_spatially_varying()
    # mean / max of the plain shader's luminance over the uv patch [0, 64)^2 (pixel centres)
    u = np.arange(64) + 0.5
    stripe = (np.mod(u * 0.05, 1.0) >= 0.5).astype(np.float64)
    lum = stripe * (0.212671 * 1.0 + 0.715160 * 0.5 + 0.072169 * 0.25)
    assert tex.mean() == pytest.approx(lum.mean(), rel=1e-5)
    assert tex.max() == pytest.approx(lum.max(), rel=1e-5)
    assert "tinted" in str(tex) and "gaussian" in str(tex)


def test_texture_mean_of_a_shader_without_finite_values_is_an_error():
    tex = mi.load_dict(texture(lambda u, v: (u + 1.0) / (u - u)))     # 1/0 everywhere
    with pytest.raises(B.PluginError, match="no finite value"):
        tex.mean()


def _ad_partials(scene, ray):
    """d uv/dx, d uv/dy and dn/dx, dn/dy by forward-mode AD through the intersection (a reference)."""
    pi = scene.ray_intersect_preliminary(ray, True, True)
    out = []
    for do, dd in ((ray.o_x - ray.o, ray.d_x - ray.d), (ray.o_y - ray.o, ray.d_y - ray.d)):
        with dr.resume_grad():
            o, d = mi.Point3f(dr.detach(ray.o)), mi.Vector3f(dr.detach(ray.d))
            dr.enable_grad(o, d)
            dr.set_grad(o, do)
            dr.set_grad(d, dd)
            si = pi.compute_surface_interaction(mi.Ray3f(o, d, ray.maxt, ray.time, ray.wavelengths),
                                                mi.RayFlags.All, True)
            dr.forward_to(si.uv, si.sh_frame.n)
            out.append((np.array(dr.grad(si.uv)), np.array(dr.grad(si.sh_frame.n))))
    return out


@pytest.mark.parametrize("geometry", ["plane", "sphere-analytic", "sphere", "saddle"])
def test_closed_form_footprint_is_the_derivative(geometry):
    """The tangent-plane uv partials and the normal's partials equal the forward-mode AD
    derivative of the intersection, seeded with the same ray differentials."""
    scene = _scene_for(geometry)
    sensor = scene.sensors()[0]
    gx, gy = np.meshgrid(np.arange(1, W, 3) + 0.5, np.arange(1, H, 3) + 0.5)
    pos = mi.Point2f(mi.Float(gx.ravel() / W), mi.Float(gy.ravel() / H))
    ray, _ = sensor.sample_ray_differential(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
    si = FP.camera_hit(scene, ray, mi.Bool(True))
    ok = np.array(si.is_valid())
    assert ok.sum() >= 20
    (duv_x, dn_x), (duv_y, dn_y) = _ad_partials(scene, ray)
    got = {"duv_dx": si.duv_dx, "duv_dy": si.duv_dy, "dn_dx": si.dn_du, "dn_dy": si.dn_dv}
    want = {"duv_dx": duv_x, "duv_dy": duv_y, "dn_dx": dn_x, "dn_dy": dn_y}
    for key in got:
        # a constant normal's partials are literal zeros (width 1): broadcast to the lanes
        g, w = np.broadcast_to(np.array(got[key]), want[key].shape)[:, ok], want[key][:, ok]
        scale = np.abs(want["duv_dx" if key.startswith("duv") else "dn_dx"][:, ok]).max() + 1e-12
        assert np.abs(g - w).max() <= 1e-3 * scale + 1e-9, f"{geometry} {key}: {np.abs(g - w).max()}"


def _kernel_ops(fn) -> int:
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        dr.eval(fn())
        return sum(k.get("operation_count", 0) for k in dr.kernel_history()
                   if k.get("type") == dr.KernelType.JIT)
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)


def test_an_unread_footprint_costs_no_kernel_operation():
    """camera_hit has no side effect: partials nobody reads vanish from the kernel (what an
    all-`none` program that reads no variance relies on); read, they do cost operations."""
    scene = _scene_for("sphere")
    sensor = scene.sensors()[0]

    def hit(features, read):
        pos = mi.Point2f(dr.linspace(mi.Float, 0.1, 0.9, 64), mi.Float(0.5))
        ray, _ = sensor.sample_ray_differential(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
        si = FP.camera_hit(scene, ray, mi.Bool(True), features)
        return si.uv.x + (si.duv_dx.x + si.dn_du.x if read else 0.0)

    bare = _kernel_ops(lambda: hit((), False))
    assert _kernel_ops(lambda: hit(("u", "v", "n"), False)) == bare
    assert _kernel_ops(lambda: hit(("u", "v", "n"), True)) > bare


def test_footprint_models_only_the_features_the_programs_read():
    """The integrator asks the scene's textures which features' footprint they read, and
    computes only those partials: no normal partials for a shader of u, v; none at all for
    a texture that runs its plain shader."""
    uv_only = plane_scene(S.stripes, rule="gaussian")
    reads_n = plane_scene(S.lit, rule="gaussian")
    plain = plane_scene(S.stripes, rule="none")
    render(uv_only)
    render(reads_n)
    render(plain)
    assert uv_only.integrator()._features == {"u", "v"}
    assert reads_n.integrator()._features == {"u", "v", "n", "view"}
    assert plain.integrator()._features == frozenset()
    sensor = uv_only.sensors()[0]
    ray, _ = sensor.sample_ray_differential(0.0, 0.5, mi.Point2f(0.3, 0.7), mi.Point2f(0.5, 0.5))
    si = FP.camera_hit(uv_only, ray, True, ("u", "v"))
    assert FP.has_footprint(si)
    assert FP._is_literal_zero(si.dn_du.x) and FP._is_literal_zero(si.dn_dv.z)
    assert not FP.has_footprint(FP.camera_hit(uv_only, ray, True, ()))


def test_every_feature_is_supplied():
    img = render(plane_scene(S.everything, rule="gaussian", time=0.2))
    assert np.isfinite(img).all() and img.max() > 0.1


def test_choice_file(tmp_path):
    prog = mb.trace(S.stripes)
    nodes = {c.id: {"rule": "box"} for c in prog.approximable()}
    path = tmp_path / "stripes.json"
    import json

    path.write_text(json.dumps({"default": {"rule": "none"}, "nodes": nodes}))
    via_rule = render(plane_scene(S.stripes, rule=str(path)))
    via_choices = render(plane_scene(S.stripes, choices=str(path)))
    box = render(plane_scene(S.stripes, rule="box"))
    np.testing.assert_array_equal(via_rule, via_choices)
    np.testing.assert_allclose(via_rule, box, atol=1e-6)


# ---- footprint_path ---------------------------------------------------------------------------------
def _lit_scene(integrator, rule="none"):
    return mi.load_dict({
        "type": "scene", "integrator": integrator,
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": mi.ScalarTransform4f().look_at([0, -6, 3], [0, 0, 0.5], [0, 0, 1]),
                   "sampler": {"type": "independent", "sample_count": 64},
                   "film": {"type": "hdrfilm", "width": 24, "height": 16, "rfilter": {"type": "box"},
                            "pixel_format": "rgb"}},
        "sun": {"type": "directional", "direction": [0.3, 0.5, -1.0], "irradiance": 2.0},
        "sky": {"type": "constant", "radiance": 0.4},
        "ball": {"type": "sphere", "center": [0, 0, 1], "radius": 1.0,
                 "bsdf": {"type": "diffuse", "reflectance": texture(S.stripes, rule=rule,
                                                                  to_uv=mi.ScalarTransform4f().scale([100, 50, 1]))}},
        "ground": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([5, 5, 1]),
                   "bsdf": {"type": "diffuse", "reflectance": 0.5}}})


def test_footprint_path_agrees_with_mitsubas_path_tracer():
    ours = render(_lit_scene({"type": "footprint_path", "max_depth": 4}))
    ref = render(_lit_scene({"type": "path", "max_depth": 4}))
    assert np.isfinite(ours).all()
    assert abs(ours.mean() - ref.mean()) < 0.03 * ref.mean(), (ours.mean(), ref.mean())
    # per-pixel agreement up to Monte Carlo noise
    assert np.sqrt(np.mean((ours - ref) ** 2)) < 0.25 * ref.mean()
    smooth = render(_lit_scene({"type": "footprint_path", "max_depth": 4}, rule="gaussian"))
    assert np.isfinite(smooth).all() and abs(smooth.mean() - ref.mean()) < 0.05 * ref.mean()


def test_footprint_background_and_misses():
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "footprint", "background": mi.ScalarColor3f(0.2, 0.3, 0.4)},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at([0, 0, 5], [0, 0, 0], [0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 16, "height": 16, "pixel_format": "rgb"}},
        "s": {"type": "sphere", "radius": 0.5, "bsdf": {"type": "diffuse", "reflectance": texture(S.stripes)}}})
    img = render(scene)
    np.testing.assert_allclose(img[0, 0], [0.2, 0.3, 0.4], atol=1e-6)


# ---- bad input ------------------------------------------------------------------------------------
def _load_error(**tex) -> str:
    with pytest.raises(Exception) as info:
        plane_scene(**tex)
    msg = user_message(info.value)
    assert msg is not None, f"no readable message in: {info.value}"
    return msg


@pytest.mark.parametrize("props, expect", [
    ({"shader": "no_such_shader"}, ["'shader'", "no_such_shader"]),
    ({"shader": "_plugin_shaders:nope"}, ["has no function 'nope'", "stripes"]),
    ({"shader": "no_such_module_xyz:f"}, ["could not be imported", "no_such_module_xyz"]),
    ({"shader": "_plugin_shaders:stripes", "rule": "gauss"}, ["'rule'", "gauss", "gaussian, box"]),
    ({"shader": "_plugin_shaders:stripes", "rho": "affin"}, ["'rho'", "zero, affine, sampled"]),
    ({"shader": "_plugin_shaders:stripes", "parallax": "waves"}, ["'parallax'", "ripples"]),
    ({"shader": "_plugin_shaders:stripes", "samples": 7}, ["'samples'", "2, 4, 8"]),
    ({"shader": "_plugin_shaders:stripes", "time": "noon"}, ["'time' must be a float", "string"]),
    ({"shader": "_plugin_shaders:stripes", "sigma_pixel": -1.0}, ["'sigma_pixel'", ">= 0"]),
    ({"shader": "_plugin_shaders:stripes", "shadr": "x"}, ["unknown property 'shadr'", "shader"]),
    ({"shader": "_plugin_shaders:bad_feature"}, ["input 'w'", "u, v, p, n, view"]),
    ({"shader": "_plugin_shaders:branchy"}, ["branched on a traced value"]),
    ({"shader": "_plugin_shaders:stripes", "rule": "missing.json"}, ["'rule'", "does not exist"]),
    ({"shader": "_plugin_shaders:bands", "freq": "fast"}, ["'freq' must be a float"]),
])
def test_bad_input_gives_a_clear_error(props, expect):
    shader = props.pop("shader")
    msg = _load_error(shader=shader, **props)
    for part in expect:
        assert part in msg, f"{part!r} not in {msg!r}"
    assert "Traceback" not in msg


def test_module_that_fails_to_import(tmp_path, monkeypatch):
    (tmp_path / "broken_shaders_mod.py").write_text("raise RuntimeError('boom at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    msg = _load_error(shader="broken_shaders_mod:f")
    assert "could not be imported" in msg and "boom at import" in msg


def test_mesh_without_uv(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    path = tmp_path / "nouv.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(trimesh.creation.box()))
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "footprint"},
        "sensor": {"type": "perspective",
                   "to_world": mi.ScalarTransform4f().look_at([3, 3, 3], [0, 0, 0], [0, 0, 1]),
                   "film": {"type": "hdrfilm", "width": 8, "height": 8}},
        "box": {"type": "ply", "filename": str(path),
                "bsdf": {"type": "diffuse", "reflectance": texture(S.stripes)}}})
    with pytest.raises(Exception) as info:
        mi.render(scene)
    msg = user_message(info.value)
    assert msg and "'box'" in msg and "without uv" in msg


# ---- differentiable rendering ---------------------------------------------------------------------
def _offset_loss_setup(rule):
    scene = mi.load_file(os.path.join(SCENES, "plane.xml"), shader="_plugin_shaders:bands", rule=rule,
                         width=str(W), height=str(H))
    params = mi.traverse(scene)
    key = "surface.bsdf.reflectance.offset"
    assert params.flags(key) & int(mi.ParamFlags.NonDifferentiable) == 0
    assert params.flags("surface.bsdf.reflectance.sigma_pixel") & int(mi.ParamFlags.NonDifferentiable)
    target = mi.TensorXf(np.array(mi.render(scene)))        # offset 0
    params[key] = 0.1
    params.update()
    return scene, params, key, target


def _loss(img, target):
    return dr.mean(dr.square(img - target), axis=None)


def _loss_value(scene, params, key, target, x):
    params[key] = x
    params.update()
    with dr.suspend_grad():
        return float(np.array(_loss(mi.render(scene), target)).ravel()[0])


def test_image_loss_gradient_wrt_a_shader_uniform_matches_finite_differences():
    """mi.render(scene, params) + dr.backward (and dr.forward) through the footprint integrator
    and the smoothed program: d loss / d offset equals central differences of the loss."""
    scene, params, key, target = _offset_loss_setup("gaussian")
    h = 1e-3
    fd = (_loss_value(scene, params, key, target, 0.1 + h)
          - _loss_value(scene, params, key, target, 0.1 - h)) / (2 * h)
    params[key] = 0.1
    params.update()
    dr.enable_grad(params[key])
    params.update()
    dr.backward(_loss(mi.render(scene, params), target))
    backward = float(np.array(dr.grad(params[key])).ravel()[0])
    params[key] = 0.1
    params.update()
    dr.enable_grad(params[key])
    params.update()
    dr.set_grad(params[key], 1.0)
    loss = _loss(mi.render(scene, params), target)
    dr.forward_to(loss)
    forward = float(np.array(dr.grad(loss)).ravel()[0])
    assert abs(fd) > 1e-2, fd
    assert backward == pytest.approx(fd, rel=0.03), (backward, fd)
    assert forward == pytest.approx(fd, rel=0.03), (forward, fd)


def test_plain_shader_gradient_is_zero_where_the_smoothed_one_is_not():
    scene, params, key, target = _offset_loss_setup("none")
    dr.enable_grad(params[key])
    params.update()
    dr.backward(_loss(mi.render(scene, params), target))
    assert float(np.array(dr.grad(params[key])).ravel()[0]) == 0.0


def test_footprint_path_is_not_differentiable_and_says_so():
    scene = mi.load_file(os.path.join(SCENES, "plane.xml"), shader="_plugin_shaders:bands",
                         integrator="footprint_path", width="8", height="8")
    params = mi.traverse(scene)
    key = "surface.bsdf.reflectance.offset"
    dr.enable_grad(params[key])
    params.update()
    with pytest.raises(Exception, match="footprint_path integrator has no differentiable render path"):
        dr.backward(dr.mean(mi.render(scene, params), axis=None))
