"""A shader's output as texture channels, and the plain shader's statistics on a uv patch.

Module-level functions that read the active Mitsuba variant when called (used by
:mod:`.bandlimited` and :mod:`.reference`).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .properties import PluginError


def as_channels(out, where: str) -> list:
    """A shader result (scalar, 3-vector, Vec3, tuple) as a list of 1 or 3 Floats."""
    if isinstance(out, (int, float)):
        return [mi.Float(out)]
    try:
        n = len(out)
    except TypeError:
        return [out]
    if dr.is_array_v(out) and dr.depth_v(out) == 1:
        return [out]
    if n == 3:
        return [mi.Float(out[i]) if isinstance(out[i], (int, float)) else out[i] for i in range(3)]
    if n == 1:
        return [out[0]]
    raise PluginError(f"{where}: the shader returned {n} values; return a scalar or a colour (o.vec3)")


def luminance(chans: list):
    if len(chans) == 1:
        return chans[0]
    return 0.212671 * chans[0] + 0.715160 * chans[1] + 0.072169 * chans[2]


def patch_stats(tex) -> tuple[float, float]:
    """(mean, max) of the plain shader's luminance over a 64 x 64 grid of uv in [0, 64)^2,
    on a flat patch (n = view = z, tangents x and y). Raises PluginError when the shader
    gives no finite value there."""
    import numpy as np
    n = 64
    g = dr.meshgrid(dr.arange(mi.Float, n) + 0.5, dr.arange(mi.Float, n) + 0.5)
    z, one = dr.zeros(mi.Float, n * n), dr.full(mi.Float, 1.0, n * n)
    vals = {"u": g[0], "v": g[1], "p": mi.Vector3f(g[0], g[1], z), "n": mi.Vector3f(z, z, one),
            "view": mi.Vector3f(z, z, one), "light": tex.light, "t": tex.time,
            "dpdu": mi.Vector3f(one, z, z), "dpdv": mi.Vector3f(z, one, z)}
    out = tex._fn(**{f: vals[f] for f in tex.features}, **tex.uniforms)
    lum = luminance(as_channels(out, tex._where))
    arr = np.asarray(lum, dtype=np.float64).ravel()
    arr = arr[np.isfinite(arr)]
    if not arr.size:
        raise PluginError(f"{tex._where}: mean()/max(): shader {tex.shader_name!r} gives no finite "
                          "value on the uv patch [0, 64)^2")
    return float(arr.mean()), float(arr.max())


__all__ = ["as_channels", "luminance", "patch_stats"]
