"""Parallax mappings (docs/shaders.md, "Geometries and parallax mappings") and :func:`compose`.

A mapping is a height field h(u, v[, t]) over the texture with its partials. It

1. perturbs the normal: n' = normalize(N - dh/du T - dh/dv B), (T, B, N) the orthonormal
   tangent frame built from ``dpdu``, ``dpdv`` and the shading normal ``n`` by Gram-Schmidt;
2. shifts the texture coordinates along the tangent-space view direction, parallax mapping
   with offset limiting (Welsh 2004; Szirmay-Kalos & Umenhoffer 2006, section 5.1):
   (u', v') = (u, v) + h (V.T, V.B). Heights are in texture units (uv units are taken as
   tangent-plane lengths, exact for the plane where u, v = world x, y).

The shifted (u', v') and n' then feed the shader.

* ``ripples``: h = (1/3) sin(3 r - 15 t), r = |(u, v)|;
  dh/du = cos(3 r - 15 t) u / r, dh/dv alike (animated through t).
* ``spheres``: a grid of bumps h = sqrt(max(1 - fu^2 - fv^2, 1e-5)), fu = 2 fract(u/2) - 1;
  dh/du = -fu / h inside a bump, 0 outside. (The reference used h^-0.5 where the derivative
  of the square root gives h^-1: fixed.)
"""

from __future__ import annotations

import functools
import inspect
from typing import Callable

from .. import ops as o

PARALLAX = ("none", "ripples", "spheres")

# the features a mapping reads (besides those the shader reads)
MAPPING_FEATURES = {
    "none": (),
    "ripples": ("u", "v", "n", "view", "dpdu", "dpdv", "t"),
    "spheres": ("u", "v", "n", "view", "dpdu", "dpdv"),
}


def ripples_height(u, v, t):
    """(h, dh/du, dh/dv) of h = (1/3) sin(3 r - 15 t), r = |(u, v)| (+1e-12 under the root,
    so that u / r stays finite at the centre also in plain Dr.Jit)."""
    r = o.sqrt(u ** 2 + v ** 2 + 1e-12)
    theta = 3.0 * r - 15.0 * t
    h = o.sin(theta) * (1.0 / 3.0)
    c = o.cos(theta)
    return h, c * (u / r), c * (v / r)


def spheres_height(u, v):
    """(h, dh/du, dh/dv) of the bump grid h = sqrt(max(1 - fu^2 - fv^2, 1e-5)), fu = 2 fract(u/2) - 1."""
    fu = 2.0 * o.fract(u * 0.5) - 1.0
    fv = 2.0 * o.fract(v * 0.5) - 1.0
    h2 = 1.0 - fu ** 2 - fv ** 2
    h = o.sqrt(o.max(h2, 1e-5))
    inside = o.greater(h2, 0.0)
    return h, o.select(inside, -fu / h, 0.0), o.select(inside, -fv / h, 0.0)


def normalize(a) -> o.Vec3:
    """a / |a| with |a| = sqrt(a_x^2 + a_y^2 + a_z^2) written with ``** 2`` (see paper.py)."""
    inv = 1.0 / o.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
    return o.vec3(a[0] * inv, a[1] * inv, a[2] * inv)


def tangent_frame(n, dpdu, dpdv):
    """Orthonormal (T, B, N): T = dpdu minus its normal part, B = dpdv minus its N and T parts."""
    N = n
    dn = o.dot(dpdu, N)
    T = normalize(o.Vec3(dpdu[0] - dn * N[0], dpdu[1] - dn * N[1], dpdu[2] - dn * N[2]))
    bn = o.dot(dpdv, N)
    bt = o.dot(dpdv, T)
    B = normalize(o.Vec3(*[dpdv[i] - bn * N[i] - bt * T[i] for i in range(3)]))
    return T, B, N


def apply_mapping(kind: str, u, v, n, view, dpdu, dpdv, t=0.0):
    """(u', v', n') of parallax mapping ``kind`` (see the module docstring)."""
    if kind == "ripples":
        h, hu, hv = ripples_height(u, v, t)
    elif kind == "spheres":
        h, hu, hv = spheres_height(u, v)
    else:
        raise ValueError(f"unknown parallax mapping {kind!r}; allowed: {', '.join(PARALLAX)}")
    T, B, N = tangent_frame(n, dpdu, dpdv)
    n2 = normalize(o.Vec3(*[N[i] - hu * T[i] - hv * B[i] for i in range(3)]))
    u2 = u + h * o.dot(view, T)
    v2 = v + h * o.dot(view, B)
    return u2, v2, n2


def _positional(sig: inspect.Signature) -> list[str]:
    return [p.name for p in sig.parameters.values() if p.default is inspect.Parameter.empty]


def compose(fn: Callable, parallax: str) -> Callable:
    """Shader ``fn`` seen through parallax mapping ``parallax`` (one of :data:`PARALLAX`).

    Returns ``fn`` itself for ``"none"``; otherwise a new shader whose signature lists the
    features ``fn`` reads plus those the mapping reads (u, v, n, view, dpdu, dpdv and, for
    ripples, t) in the canonical feature order, then ``fn``'s uniforms with their defaults.
    It computes (u', v', n') with :func:`apply_mapping` and calls ``fn`` with them.
    """
    from . import FEATURES, features_of
    if parallax not in PARALLAX:
        raise ValueError(f"unknown parallax mapping {parallax!r}; allowed: {', '.join(PARALLAX)}")
    if parallax == "none":
        return fn
    inner = inspect.signature(fn)
    inner_feats = features_of(fn)
    need = set(inner_feats) | set(MAPPING_FEATURES[parallax])
    feats = [f for f in FEATURES if f in need]
    uniforms = [p for p in inner.parameters.values() if p.default is not inspect.Parameter.empty]
    params = [inspect.Parameter(f, inspect.Parameter.POSITIONAL_OR_KEYWORD) for f in feats]
    params += [p.replace(kind=inspect.Parameter.POSITIONAL_OR_KEYWORD) for p in uniforms]
    sig = inspect.Signature(params)
    inner_order = _positional(inner)
    uniform_names = [p.name for p in uniforms]

    @functools.wraps(fn)
    def shader(*args, **kwargs):
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        a = bound.arguments
        u2, v2, n2 = apply_mapping(parallax, a["u"], a["v"], a["n"], a["view"], a["dpdu"], a["dpdv"],
                                   a.get("t", 0.0))
        mapped = dict(a)
        mapped.update(u=u2, v=v2, n=n2)
        return fn(*[mapped[name] for name in inner_order], *[a[name] for name in uniform_names])

    shader.__signature__ = sig
    shader.__name__ = f"{fn.__name__}_{parallax}"
    shader.__qualname__ = shader.__name__
    shader.__doc__ = (f"{fn.__name__} through the {parallax!r} parallax mapping "
                      f"(mi_bandlimit.shaders.parallax).\n\n" + (fn.__doc__ or ""))
    shader.__wrapped_shader__ = fn
    shader.parallax = parallax
    del shader.__wrapped__          # inspect.signature must see the new signature, not fn's
    return shader

