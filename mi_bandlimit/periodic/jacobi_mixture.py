"""The local form of a sinusoidally perturbed phase as a Gaussian mixture over the sinusoid's input.

A perturbed phase x = X + b sin(g Y + d) + c (:mod:`.jacobi`) with (X, Y) jointly Gaussian is
not Gaussian once g sd(Y) is large: sin of a wide Y is arcsine-like. The single local form
(x as one Gaussian of its exact mean and variance) then misses the shape of x's distribution
(zigzag's rule error on the plane, a band in the middle distance where the footprint is long
along v and narrow along u). Split Y exactly as Y = mY + sY (s T + tau E), s^2 + tau^2 = 1,
T and E independent standard normals; given T = t, (X, Y) is still jointly Gaussian:

    Y | t ~ N(mY + sY s t, tau^2 vY),   X | t: mean mX + beta sY s t, beta = cXY / vY,
    Var X | t = vX - beta cXY + beta^2 tau^2 vY,   Cov(X, Y | t) = beta tau^2 vY,

and sin is nearly linear over the narrower Y | t (spread tau sY). So
E h = sum_j w_j E[h | t_j] over :data:`NODES`-point Gauss-Hermite nodes t_j (probabilists'),
each E[h | t_j] the single local form, and E h^2 likewise (the variance from the mixture's
second moment). The mean's slopes in mX, mY are the weighted sums of the nodes' slopes.

Where g^2 vY < :data:`GATE`^2 the single form is already accurate (sin locally linear) and
runs alone (:func:`.branch.choose`, per SIMD packet).

Measured (plane.xml, 480x320, zigzag, rule error against a 16384-sample footprint-exact
reference whose noise is 4e-4; docs/periodic.md): single form 0.0052; 4 nodes, tau 0.55:
0.0015; 5 nodes, tau 0.45: 0.0013; 6 nodes, tau 0.4: 0.0011; 12 nodes, tau 0.25: 0.0008.
"""

from __future__ import annotations

import math
from typing import Callable

import drjit as dr
import numpy as np

from .branch import choose

NODES = 4          # Gauss-Hermite nodes over T
TAU = 0.55         # the share of Y's sd left inside each node (s = sqrt(1 - tau^2) across them)
GATE = 0.15        # g sd(Y) (radians) below which the single local form runs alone

_T, _W = np.polynomial.hermite_e.hermegauss(NODES)
_W = _W / _W.sum()


def _mixture(local: Callable, jfs: list, mx, my, vx, vy, cxy, c, slopes: bool, angle=None) -> tuple:
    """Flat (mean, var[, d mean / d mX, d mean / d mY]) per region of the mixture over the
    nodes of T."""
    s = math.sqrt(1.0 - TAU * TAU)
    vy_safe = dr.maximum(vy, 1e-30)
    sy = dr.sqrt(vy_safe)
    beta = cxy / vy_safe
    v_perp = dr.maximum(vx - beta * cxy, 0.0)
    vy_t = vy * (TAU * TAU)
    cxy_t = beta * vy_t
    vx_t = v_perp + beta * cxy_t
    acc = None                          # per region: E h, E h^2[, derivatives]
    for t, wt, trig in zip(_T, _W, _node_trig(jfs[0].phase, my, vy_t, sy * s, angle)):
        shift = sy * (s * float(t))
        node = local(jfs, mx + beta * shift, my + shift, vx_t, vy_t, cxy_t, c, slopes, trig=trig)
        w = len(node) // len(jfs)
        acc = [0.0] * len(node) if acc is None else acc
        for j in range(len(jfs)):
            mean, var, *d = node[w * j:w * j + w]
            parts = (mean, var + mean * mean, *d)
            for q, v in enumerate(parts):
                acc[w * j + q] = acc[w * j + q] + float(wt) * v
    out = []
    for j in range(len(jfs)):
        m1, m2, *d = acc[w * j:w * j + w]
        out += [m1, dr.maximum(m2 - m1 * m1, 0.0), *d]
    return tuple(out)


def _node_trig(ph, my, vy_t, spread, angle=None) -> list:
    """Per node t_j: (e^{-g^2 vY_t / 2}, sin, cos of g (mY + t_j spread) + d), the angles by
    addition from sin, cos of g mY + d (``angle``, where the caller has them) and of g t_j spread
    (the nodes are symmetric: one sincos per pair), the exponential shared (every node has the
    variance vY_t)."""
    e1 = dr.exp(-0.5 * ph.g ** 2 * vy_t)
    s0, c0 = angle if angle is not None else dr.sincos(ph.g * my + ph.d)
    turns: dict = {}
    out = []
    for t in _T:
        key = round(abs(float(t)), 12)
        if key not in turns:
            turns[key] = dr.sincos((ph.g * key) * spread)
        sd, cd = turns[key]
        sd = sd if t >= 0 else -sd
        out.append((e1, s0 * cd + c0 * sd, c0 * cd - s0 * sd))
    return out


def group_local(local: Callable, jfs: list, cs: list, keys: list, mx, my, vx, vy, cxy,
                slopes: bool = False, angles: dict | None = None) -> tuple:
    """The local form of regions of one phase (one g; :func:`.jacobi.group_moments`), flat:
    per region (mean, var[, slopes]); ``local(jfs, mx, my, vx, vy, cxy, c, slopes)`` is the
    single-Gaussian local form of regions with one phase (the same b, d and c), flat, its
    keyword ``trig`` the node's (e^{-g^2 vY / 2}, sin, cos of g mY + d); regions with equal
    ``keys`` share it. ``angles``: d -> (sin, cos) of g mY + d, computed by the caller."""
    angles = {} if angles is None else angles
    g = jfs[0].phase.g
    groups: dict = {}
    for j, key in enumerate(keys):
        groups.setdefault(key, []).append(j)

    def run(form):
        out = [None] * len(jfs)
        for idx in groups.values():
            flat = form([jfs[j] for j in idx], cs[idx[0]])
            w = len(flat) // len(idx)
            for q, j in enumerate(idx):
                out[j] = flat[w * q:w * q + w]
        return tuple(v for part in out for v in part)

    def single(sub, c):
        angle = angles.get(sub[0].phase.d)
        trig = None if angle is None else (dr.exp(-0.5 * g * g * vy), *angle)
        return local(sub, mx, my, vx, vy, cxy, c, slopes, trig=trig)

    def one():
        return run(single)

    def mixture():
        return run(lambda sub, c: _mixture(local, sub, mx, my, vx, vy, cxy, c, slopes, angles.get(sub[0].phase.d)))
    like = tuple(x for x in (mx, my, vx, vy, cxy, *cs) if dr.is_array_v(x))
    return choose((g * g) * vy < GATE * GATE, one, mixture, like=like)


__all__ = ["NODES", "TAU", "GATE", "group_local"]
