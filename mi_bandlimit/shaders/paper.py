"""The seven shaders of the paper's test suite (docs/shaders.md, "Shaders").

Each is an ordinary function of :mod:`mi_bandlimit.ops`: called with Dr.Jit
values it is the plain (aliased) shader, traced it is the program that
:func:`mi_bandlimit.smooth` band-limits. Features (see
:data:`mi_bandlimit.shaders.FEATURES`): ``u, v`` texture coordinates in the
paper's units (on the plane: world x, y), ``n`` the unit shading normal,
``light`` the unit light direction (exact), ``view`` the unit direction to the
viewer, ``t`` the time. Parameters with defaults are uniforms.

Lighting (``lighting.py``): LN = max(L.N, 0); spec(p) = [LN > 0] max(R.V, 0)^p,
R = 2 LN N - L.

Squares are written ``x ** 2`` (the ``pow`` op), never ``x * x``: a product of a
value with itself is two correlated operands, which the default ``rho="zero"``
rule would treat as independent.

Reference defects not reproduced (docs/shaders.md, "Known defects"):

* comparisons and selects are the smoothed ops of the core (``==`` in the
  reference's bricks is never smoothed; here the row test is a Heaviside);
* ``select`` is the core's mixture rule, so a NaN in an unused branch never leaks;
* the specular power is the fused :func:`~mi_bandlimit.shaders.highpow.cospow`
  (clamp(R.V, 0, 1)^p, equal to max(R.V, 0)^p for unit vectors), not a degree-50
  Hermite polynomial of a Gaussian that escapes [0, 1].
"""

from __future__ import annotations

from typing import Any

from .. import ops as o
from ._util import add, col, mixc, out, scale, selectc
from .lighting import diffuse, specular
from .noise import gabor

CELL = 20.0


def checkerboard(u, v, n, light, view) -> Any:
    """Grey checkerboard of 20-unit squares with a specular highlight.

    s = H(fract(u/20) - 1/2), t = H(fract(v/20) - 1/2);
    out = LN (s t + (1 - s)(1 - t)) + spec(50).
    """
    s = o.heaviside(o.fract(u / CELL) - 0.5)
    t = o.heaviside(o.fract(v / CELL) - 0.5)
    LN = diffuse(light, n)
    return LN * (s * t + (1.0 - s) * (1.0 - t)) + specular(light, n, view, 50.0, LN)


def _circle_cell(u, v):
    gap = 5.0 / 3.0
    r0 = 25.0 / 3.0
    xm = o.fract(u / CELL) * CELL - gap
    ym = o.fract(v / CELL) * CELL - gap
    rho = o.sqrt((xm - r0) ** 2 + (ym - r0) ** 2)
    return rho, r0


def circles(u, v, n, light) -> Any:
    """Grey tiled discs: cell 20, gap 5/3, radius r0 = 25/3, diffuse only.

    xm = fract(u/20) 20 - gap (ym alike); rho = |(xm, ym) - (r0, r0)|;
    out = LN (1/2 - 1/2 sign(rho - r0)).
    """
    rho, r0 = _circle_cell(u, v)
    return diffuse(light, n) * (0.5 - 0.5 * o.sign(rho - r0))


def color_circles(u, v, n, light, view) -> Any:
    """Coloured discs whose radius varies per cell.

    Radius r0 (0.8 + 0.1 sin(i + j) + 0.1 cos(i - j)), i = floor(u/20), j = floor(v/20);
    inside: (0.6 + 0.4 sin(u/10), 0, 0.5 + 0.5 cos(v/10)); out = LN colour + spec(25).
    """
    rho, r0 = _circle_cell(u, v)
    i = o.floor(u / CELL)
    j = o.floor(v / CELL)
    radius = r0 * (0.8 + 0.1 * o.sin(i + j) + 0.1 * o.cos(i - j))
    inside = 0.5 - 0.5 * o.sign(rho - radius)
    LN = diffuse(light, n)
    k = LN * inside
    sp = specular(light, n, view, 25.0, LN)
    return out((k * (0.6 + 0.4 * o.sin(u / 10.0)) + sp, sp, k * (0.5 + 0.5 * o.cos(v / 10.0)) + sp))


def bricks(u, v, n, light, view, brick_light=(0.49, 0.02, 0.11), brick_dark=(0.7, 0.02, 0.05),
           mortar=(0.7, 0.7, 0.7)) -> Any:
    """Staggered 20 x 5 bricks, mortar 0.5 wide, brick colour blended by Gabor noise.

    noise = 1/2 + 1/2 gabor(u, v) (K = 1, a = 0.05, F0 = 0.05, omega0 = 0, 64 impulses,
    period 256; analytic filtered mean); brick = light noise + dark (1 - noise); every other
    row (fract(v/10) > 1/2) is shifted by half a brick; mortar where the position inside the
    brick is below 0.5 in u or v. out = LN colour + spec(25).
    Defect fixed: the row test is a smoothed Heaviside, not an unsmoothed ``==``.
    """
    w, h, m = 20.0, 5.0, 0.5
    noise = 0.5 + 0.5 * gabor(u, v)
    brick = mixc(col(brick_dark), col(brick_light), noise)
    odd_row = o.heaviside(o.fract(v / (2.0 * h)) - 0.5)
    x_in = o.select(odd_row, o.fract(u / w), o.fract(u / w + 0.5)) * w
    y_in = o.fract(v / h) * h
    in_mortar_h = o.less_equal(y_in, m)
    in_mortar_v = o.less_equal(x_in, m)
    c = selectc(in_mortar_h, col(mortar), selectc(in_mortar_v, col(mortar), brick))
    LN = diffuse(light, n)
    return out(add(scale(c, LN), specular(light, n, view, 25.0, LN)))


FIRE_PALETTE = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 0.27, 0.0), (1.0, 0.65, 0.0),
                (1.0, 1.0, 0.0), (1.0, 1.0, 1.0))


def _palette(s):
    """Palette colour at s: entry k = floor(s mod 6) blended linearly into entry k+1 by fract(s)."""
    ncol = len(FIRE_PALETTE)
    s_mod = o.mod(s, float(ncol))
    f = o.fract(s)
    c = mixc(FIRE_PALETTE[0], FIRE_PALETTE[1], f)
    for k in range(1, ncol):
        nxt = FIRE_PALETTE[(k + 1) % ncol]
        c = selectc(o.greater_equal(s_mod, float(k)), mixc(FIRE_PALETTE[k], nxt, f), c)
    return c


def fire(u, v, n, light, view, t) -> Any:
    """Animated flames: bands of a 6-colour palette moving up the surface with time t.

    x = u, y = v + 55; s1 = 2 sin(0.005 x^2 + t) + y + 5 t, s2 = s1 + 1.5; palette black, red,
    (1, .27, 0), (1, .65, 0), yellow, white indexed by s mod 6, blended by fract(s); s1 where
    sin(x + 0.8 sin y) > 0, else s2. out = LN colour + spec(25).
    """
    x = u
    y = v + 55.0
    s1 = 2.0 * o.sin(0.005 * x ** 2 + t) + y + 5.0 * t
    s2 = s1 + 1.5
    pick = o.greater(o.sin(x + 0.8 * o.sin(y)), 0.0)
    c = selectc(pick, _palette(s1), _palette(s2))
    LN = diffuse(light, n)
    return out(add(scale(c, LN), specular(light, n, view, 25.0, LN)))


def sin_quadratic(u, v, n, light, view, t) -> Any:
    """Animated blend of white and blue by the fractional part of a rotating quadratic.

    a = 3 cos t + .01, b = 3 sin t + .01, c = 3 sin t cos t + .01, x = u, y = v + 55;
    w = fract(0.2 sin(x + y) + 0.003 (a x^2 + b y^2 + c x y)); colour = w white + (1 - w) blue;
    out = LN colour + spec(25).
    """
    a = 3.0 * o.cos(t) + 0.01
    b = 3.0 * o.sin(t) + 0.01
    c = 3.0 * o.sin(t) * o.cos(t) + 0.01
    x = u
    y = v + 55.0
    w = o.fract(0.2 * o.sin(x + y) + 0.003 * (a * x ** 2 + b * y ** 2 + c * x * y))
    LN = diffuse(light, n)
    sp = specular(light, n, view, 25.0, LN)
    # white w + blue (1 - w) = (w, w, 1)
    return out((LN * w + sp, LN * w + sp, LN + sp))


def zigzag(u, v, n, light, view) -> Any:
    """White / blue zigzag stripes with ambient light.

    a = u + 0.8 sin v; m = H(sin a); diffuse = m (c1 + (c2 - c1)(1/2 + 1/2 cos(a/2))),
    c1 = (1, 1, 1), c2 = (.3, .3, 1); out = 0.8 LN diffuse + max(R.V, 0)^50 + 0.1
    (the reference's specular term has no [LN > 0] factor; kept so).
    """
    a = u + 0.8 * o.sin(v)
    m = o.heaviside(o.sin(a))
    k = 0.5 + 0.5 * o.cos(a * 0.5)
    c1, c2 = (1.0, 1.0, 1.0), (0.3, 0.3, 1.0)
    LN = diffuse(light, n)
    sp = specular(light, n, view, 50.0, LN, gated=False)
    base = 0.8 * LN * m
    return out(tuple(base * (c1[i] + (c2[i] - c1[i]) * k) + sp + 0.1 for i in range(3)))


PAPER_SHADERS = {f.__name__: f for f in (checkerboard, circles, color_circles, bricks, fire,
                                          sin_quadratic, zigzag)}
