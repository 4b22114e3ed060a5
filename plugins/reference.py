"""The footprint-exact reference: what a perfect smoothing rule would return at each pixel.

A smoothed program receives, per lookup, its inputs' Gaussian ``N(m, F F^T)`` with
``F = sigma_pixel * J`` (J the features' screen-space Jacobian, :mod:`.footprint`). A
perfect rule returns the *plain* shader's expectation under that Gaussian, the image
of ``z ~ N(0, I_k)`` under ``m + F z`` (k = 2 columns for the linearised footprint, 3 for
the second-order one, :func:`.footprint.gaussian_footprint`)::

    E[f] ~ 1/N sum_n f(m + F z_n),   z_n = Box-Muller pairs of frac(s + n alpha)

with the additive recurrence ``alpha_j = g^-(j+1)`` in 2 ceil(k/2) dimensions (g the
root of g^(d+1) = g + 1; M. Roberts, "The unreasonable effectiveness of quasirandom
sequences", 2018) shifted by a per-pixel
random ``s`` hashed from the pixel's input means (deterministic, as the ``mc`` rule).
A randomly shifted sequence is unbiased; its error falls faster than 1/sqrt(N) on
smooth integrands. The sum runs in a Dr.Jit loop inside the texture lookup, so the
memory is that of a 1-spp render whatever N.

The error of a smoothed render splits in two: rule error = RMS(smoothed - footprint-exact),
footprint error = RMS(footprint-exact - ground truth).

Use it as ``<string name="rule" value="footprint_exact"/>`` (with ``<integer
name="reference_samples" value="4096"/>``) on a ``bandlimited`` texture, or
:func:`footprint_reference` on a scene.
"""

from __future__ import annotations

import os
from typing import Callable

import drjit as dr
import mitsuba as mi
import numpy as np

from mi_bandlimit.shaders._hash import INV_2_24, lowbias32

RULE = "footprint_exact"
DEFAULT_SAMPLES = 4096


def recurrence(dim: int) -> tuple[float, ...]:
    """Roberts' additive recurrence in ``dim`` dimensions: g^-1 .. g^-dim, g^(dim+1) = g + 1."""
    g = 2.0
    for _ in range(64):                       # fixed point of g = (1 + g)^(1/(dim+1))
        g = (1.0 + g) ** (1.0 / (dim + 1))
    return tuple(g ** -(j + 1) for j in range(dim))


def check_samples(samples: int) -> int:
    """``samples`` as an int >= 1, else ValueError saying what is allowed."""
    if isinstance(samples, bool) or int(samples) != samples or samples < 1:
        raise ValueError(f"reference samples must be an integer >= 1, got {samples!r}")
    return int(samples)


def _pixel_seed(values: dict, varying: list):
    """A per-lane UInt32 seed hashed from the bits of the varying features' values."""
    s = mi.UInt32(0x9E3779B9)
    for f in varying:
        for c in values[f]:
            s = lowbias32(s ^ dr.reinterpret_array(mi.UInt32, mi.Float(c)))
    return s


def footprint_exact(fn: Callable, means: dict, rows: dict, samples: int, uniforms: dict,
                    vector_features: frozenset, as_channels: Callable) -> list:
    """Per lane, the mean of the plain shader ``fn`` over ``samples`` points of N(m, F F^T).

    ``means``/``rows`` are :func:`.footprint.gaussian_footprint`'s output (per feature
    its component means and factor rows; None for an exact input), ``as_channels`` turns
    a shader result into a list of Floats. Returns the mean channels (module docstring).
    """
    samples = check_samples(samples)
    varying = [f for f in means if rows.get(f) is not None]
    k = max((len(r[0]) for r in rows.values() if r is not None), default=2)
    alpha = recurrence(2 * ((k + 1) // 2))
    h = _pixel_seed(means, varying) ^ 0x68E31DA4
    shift = []
    for _ in alpha:
        h = lowbias32(h)
        shift.append(mi.Float(h >> 8) * INV_2_24)

    def shade(z):
        kwargs = {}
        for f, v in means.items():
            r = rows.get(f)
            comps = v if r is None else [c + sum(a * b for a, b in zip(row, z)) for c, row in zip(v, r)]
            kwargs[f] = mi.Vector3f(*comps) if f in vector_features else comps[0]
        return as_channels(fn(**kwargs, **uniforms))

    width = dr.width(h)
    n_chan = len(shade([mi.Float(0.0)] * k))
    zero = [dr.zeros(mi.Float, width) for _ in range(n_chan)]

    def body(n, *acc):
        nf = mi.Float(n)
        z = []
        for j in range(0, len(alpha), 2):
            u1, u2 = dr.fma(nf, alpha[j], shift[j]), dr.fma(nf, alpha[j + 1], shift[j + 1])
            u1, u2 = u1 - dr.floor(u1), u2 - dr.floor(u2)
            r = dr.sqrt(-2.0 * dr.log(dr.maximum(1.0 - u1, INV_2_24)))
            s, c = dr.sincos(2.0 * dr.pi * u2)
            z += [r * c, r * s]
        chans = shade(z[:k])
        return (n + 1, *[a + x for a, x in zip(acc, chans)])

    state = dr.while_loop(state=(mi.UInt32(0), *zero), cond=lambda n, *acc: n < samples,
                          body=body, label="footprint_exact")
    return [a * (1.0 / samples) for a in state[1:]]


def footprint_reference(scene_or_path, samples: int = DEFAULT_SAMPLES, **params) -> np.ndarray:
    """The footprint-exact image (float32 H x W x C) of a scene (module docstring).

    ``scene_or_path``: a loaded ``mi.Scene`` or a scene file; ``params`` are its ``$``
    parameters (for a path). Every ``bandlimited`` texture of the scene returns, at each
    lookup with a footprint, the plain shader averaged over ``samples`` points of its
    inputs' Gaussian; the scene is rendered at its sampler's spp (1 at the pixel centre in
    the smoothed protocol of the bundled scenes; a lit scene's path tracing needs more, and
    each sample's footprint is then 1/sqrt(spp) of a pixel, as in the smoothed render). A
    loaded scene's textures are switched back afterwards.
    """
    samples = check_samples(samples)
    from mi_bandlimit import measure

    if isinstance(scene_or_path, (str, os.PathLike)):
        scene = measure.load_scene(scene_or_path, {**params, "rule": RULE})
    elif params:
        raise ValueError(f"footprint_reference: parameters {sorted(params)} need a scene file, "
                         "not a loaded scene")
    else:
        scene = scene_or_path
    from .bandlimited import scene_textures

    textures = scene_textures(scene)
    if not textures:
        raise ValueError("footprint_reference: the scene has no bandlimited texture")
    saved = [t.reference_mode(samples) for t in textures]
    try:
        img = measure.render(scene, seed=0)
    finally:
        for t, old in zip(textures, saved):
            t.reference_mode(*old)
    return np.array(img, dtype=np.float32)


__all__ = ["RULE", "DEFAULT_SAMPLES", "recurrence", "check_samples", "footprint_exact", "footprint_reference"]
