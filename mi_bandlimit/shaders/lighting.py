"""The lighting terms of the paper's shaders (docs/shaders.md, "Shaders").

    LN      = max(dot(L, N), 0)
    R       = 2 LN N - L
    spec(p) = [LN > 0] max(dot(R, V), 0)^p

``L`` is the (exact) light direction, ``N`` the unit shading normal and ``V`` the
unit direction to the viewer. The power is :func:`~mi_bandlimit.shaders.highpow.cospow`
(clamp(x, 0, 1)^p, identical to max(x, 0)^p here since R and V are unit vectors),
whose smoothing rule stays accurate and bounded for the exponents 25 and 50.
"""

from __future__ import annotations

from typing import Any

from .. import ops as o
from .highpow import cospow


def diffuse(light, n) -> Any:
    """LN = max(dot(L, N), 0)."""
    return o.max(o.dot(light, n), 0.0)


def reflected(light, n, LN) -> Any:
    """R = 2 LN N - L (the light reflected about the normal, with the clamped LN of the paper)."""
    return o.vec3(2.0 * LN * n[0] - light[0], 2.0 * LN * n[1] - light[1], 2.0 * LN * n[2] - light[2])


def specular(light, n, view, power: float, LN=None, gated: bool = True) -> Any:
    """spec(p) = [LN > 0] max(dot(R, V), 0)^p; ``gated=False`` drops the [LN > 0] factor."""
    if LN is None:
        LN = diffuse(light, n)
    # R.V = (2 LN N - L).V = 2 LN (N.V) - L.V: the same value in fewer (correlated) products
    s = cospow(2.0 * LN * o.dot(n, view) - o.dot(light, view), power)
    return o.greater(LN, 0.0) * s if gated else s
