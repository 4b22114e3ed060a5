"""The footprint of a constant normal: no normal partials, ``n`` an exact program input.

On a mesh whose shading normal does not vary (the paper's plane: every vertex normal
(0, 0, 1); a mesh with face normals) dn/dx = 0, so the integrator computes no normal
partials and the texture gives ``n`` no Jacobian: the smoothed program emits no variance
code for it (docs/cost.md). Checked by kernel op counts and by the image, never by time.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
import drjit as dr  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
mi.set_variant("llvm_ad_rgb")
from mi_bandlimit import plugins  # noqa: E402

plugins.register()
from mi_bandlimit.plugins import footprint as FP  # noqa: E402

import _plugin_shaders as S  # noqa: E402
from test_plugins import SCENES, plane_scene  # noqa: E402


def _mesh(name, **props):
    return mi.load_dict({"type": "ply", "filename": os.path.join(SCENES, "meshes", f"{name}.ply"), **props})


def test_constant_normal_of_meshes():
    assert FP.constant_normal(_mesh("plane"))                      # every vertex normal (0, 0, 1)
    assert FP.constant_normal(_mesh("sphere", face_normals=True))  # flat triangles: dN/dUV = 0
    assert not FP.constant_normal(_mesh("sphere"))
    assert not FP.constant_normal(_mesh("saddle"))
    assert not FP.constant_normal(mi.load_dict({"type": "sphere"}))   # analytic: not inspected


def _hit(scene):
    sensor = scene.sensors()[0]
    pos = mi.Point2f(dr.linspace(mi.Float, 0.1, 0.9, 16), mi.Float(0.7))
    ray, _ = sensor.sample_ray_differential(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
    return FP.camera_hit(scene, ray, mi.Bool(True), ("u", "v", "n", "view"))


def test_a_constant_normal_has_no_jacobian():
    plane = plane_scene(S.lit, rule="gaussian")
    si = _hit(plane)
    assert FP._is_literal_zero(si.dn_du.x) and FP._is_literal_zero(si.dn_dv.y)
    _, jac = FP.features(si, ["u", "v", "n", "view"], light=mi.Vector3f(0, 0, 1))
    assert jac["n"] is None and jac["view"] is not None and jac["u"] is not None
    sphere = mi.load_file(os.path.join(SCENES, "sphere.xml"), shader="_plugin_shaders:lit", width="48",
                          height="32")
    _, jac = FP.features(_hit(sphere), ["u", "v", "n", "view"], light=mi.Vector3f(0, 0, 1))
    assert jac["n"] is not None


def _render_ops(scene) -> tuple[np.ndarray, int]:
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    img = mi.render(scene, spp=1)
    dr.eval(img)
    ops = sum(k.get("operation_count", 0) for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT)
    return np.array(img), ops


def test_a_constant_normal_costs_no_variance_code(monkeypatch):
    """The lit shader on the plane: fewer kernel ops than with the normal's partials
    computed (the check switched off), and the same image."""
    cut, cut_ops = _render_ops(plane_scene(S.lit, rule="gaussian"))
    monkeypatch.setattr(FP, "constant_normal", lambda shape: False)
    full, full_ops = _render_ops(plane_scene(S.lit, rule="gaussian"))
    assert cut_ops < full_ops
    np.testing.assert_allclose(cut, full, atol=1e-6)
