"""Unlit textures users expect from a renderer: checker, grid, rings (wood), marble.

These return an albedo (no lighting terms) in texture units: one checker square,
grid cell or noise cell per unit of (u, v), as Mitsuba's own textures do. Scale
them with the texture's ``to_uv`` transform (or the uniforms below).
"""

from __future__ import annotations

import math
from typing import Any

from .. import ops as o
from ._util import col, mixc, out
from .noise import fbm


def checker(u, v, color0=(0.4, 0.4, 0.4), color1=(0.2, 0.2, 0.2)) -> Any:
    """Drop-in for Mitsuba's ``checkerboard`` texture (same properties color0, color1).

    Mitsuba's eval(): with mu = fract(u) > 1/2, mv = fract(v) > 1/2, the colour is color0
    where mu == mv and color1 elsewhere (its eval_1 swaps them; eval is followed). Here
    mu = H(fract(u) - 1/2), mv alike, eq = mu mv + (1 - mu)(1 - mv), out = mix(color1, color0, eq).
    """
    mu = o.heaviside(o.fract(u) - 0.5)
    mv = o.heaviside(o.fract(v) - 0.5)
    eq = mu * mv + (1.0 - mu) * (1.0 - mv)
    return out(mixc(col(color1), col(color0), eq))


def grid(u, v, spacing=1.0, width=0.05, color0=(0.85, 0.85, 0.8), color1=(0.1, 0.1, 0.15)) -> Any:
    """Lines of width ``width`` centred on multiples of ``spacing`` in u and v.

    lu = H(width - spacing fract(u / spacing + width / (2 spacing))) (lv alike);
    lines = lu + lv - lu lv; out = mix(color0 (background), color1 (lines), lines).
    """
    half = 0.5 * width / spacing
    lu = o.heaviside(width - spacing * o.fract(u / spacing + half))
    lv = o.heaviside(width - spacing * o.fract(v / spacing + half))
    lines = lu + lv - lu * lv
    return out(mixc(col(color0), col(color1), lines))


def rings(u, v, cx=0.0, cy=0.0, frequency=6.0, turbulence=0.08, grain=3.0,
          early=(0.86, 0.62, 0.38), late=(0.45, 0.24, 0.09)) -> Any:
    """Wood: concentric growth rings around (cx, cy) perturbed by turbulence.

    r = |(u, v) - (cx, cy)| + turbulence fbm(grain u, grain v) (4 octaves of value noise);
    w = fract(frequency r); out = mix(early, late, smoothstep(0.2, 1, w)) -- light early wood
    darkening to the late wood, then the sharp edge of the next ring.
    """
    du = u - cx
    dv = v - cy
    r = o.sqrt(du ** 2 + dv ** 2) + turbulence * fbm(grain * u, grain * v, octaves=4)
    w = o.fract(frequency * r)
    return out(mixc(col(early), col(late), o.smoothstep(0.2, 1.0, w)))


def marble(u, v, scale=3.0, veins=2.0, turbulence=2.5, base=(0.92, 0.9, 0.86),
           vein=(0.25, 0.27, 0.32)) -> Any:
    """Marble: veins where a turbulent sine crosses zero.

    f = fbm(scale u, scale v) (5 octaves); s = |sin(pi veins (u + v) + turbulence f)|;
    out = mix(vein, base, s^(1/2)) computed as mix(vein, base, sqrt(s)). The fBm octaves are
    ``vnoise`` ops whose smoothing rule fades each octave as the footprint covers its cells.
    """
    f = fbm(scale * u, scale * v, octaves=5)
    s = o.abs(o.sin(math.pi * veins * (u + v) + turbulence * f))
    return out(mixc(col(vein), col(base), o.sqrt(s)))


TEXTURES = {f.__name__: f for f in (checker, grid, rings, marble)}
