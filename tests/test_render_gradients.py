"""Render-level gradients for every built-in shader's scalar uniforms.

On a plane seen head-on (mi_bandlimit.inverse.scene, uv in [0, 4]^2, 48x32, rule gaussian)
d loss / d uniform from
``mi.render(scene, params)`` + ``dr.backward`` must match central differences of the loss,
for every scalar uniform of every built-in shader (mi_bandlimit.shaders.NAMES), so that a
new shader, or a multi-node rule such as a periodic region, is checked through the texture.
"""

from __future__ import annotations

import numpy as np
import pytest

mi = pytest.importorskip("mitsuba")
import drjit as dr  # noqa: E402

mi.set_variant("llvm_ad_rgb")
import mi_bandlimit as mb  # noqa: E402,F401
from mi_bandlimit import inverse as I  # noqa: E402
from mi_bandlimit import shaders as S  # noqa: E402

W, H = 48, 32
# rings.grain and marble.scale scale the *inputs* of the value noise: its impulse sum was a
# dr.while_loop whose reverse pass in a render dropped the gradient (a strict xfail until the sum
# was unrolled where its inputs carry derivatives, noise.UNROLL_WITH_GRADIENTS).


def _scalar_uniforms():
    out = []
    for name in S.NAMES:
        for key, value in mb.trace(S.resolve(name), shapes=_shapes(name)).uniforms.items():
            if "." not in key:
                out.append(pytest.param(name, key, float(value), id=f"{name}.{key}"))
    return out


def _shapes(name: str) -> dict[str, int]:
    import inspect
    from mi_bandlimit.signature import FEATURES
    params = inspect.signature(S.resolve(name)).parameters
    return {k: w for k, w in FEATURES.items() if w == 3 and k in params}


def _loss(img, ref):
    return dr.mean(dr.square(img - ref), axis=None)


@pytest.mark.parametrize("shader,uniform,default", _scalar_uniforms())
def test_loss_gradient_matches_finite_differences(shader, uniform, default):
    scene = I.scene("gaussian", 0.5, W, H, shader=shader, uv_scale=4.0)
    params = mi.traverse(scene)
    key = f"plane.bsdf.reflectance.{uniform}"
    ref = mi.TensorXf(np.array(mi.render(scene)))          # at the default
    x0 = default * 1.05 + 0.02                               # off the target

    def value(x):
        params[key] = x
        params.update()
        with dr.suspend_grad():
            return float(np.array(_loss(mi.render(scene), ref)).ravel()[0])

    h = 1e-3 * max(abs(x0), 0.1)
    fd = (value(x0 + h) - value(x0 - h)) / (2 * h)
    params[key] = x0
    dr.enable_grad(params[key])
    params.update()
    dr.backward(_loss(mi.render(scene, params), ref))
    ad = float(np.array(dr.grad(params[key])).ravel()[0])
    assert np.isfinite(ad) and abs(fd) > 0, (ad, fd)
    assert ad == pytest.approx(fd, rel=0.05), f"{shader}.{uniform}: backward {ad:.6g}, FD {fd:.6g}"
