"""Calibration of the ``sampled`` rho rule (supplement eq. 14).

For every given input point (one per lane: e.g. the features of a texture's
lookups) ``samples`` perturbations x = mu + F z, z ~ N(0, I), are run through
the plain program; per point the sample correlation of a node's two operands
is computed, and the node's constant rho is their mean over the points whose
operands vary.
"""

from __future__ import annotations

import math
from typing import Sequence

import drjit as dr
import numpy as np

from .inputs import float_type
from .ir import Program


def sampled_rhos(program: Program, targets: Sequence[int], means: Sequence, factor: Sequence,
                 uniforms: dict | None = None, samples: int = 16, seed: int = 12345) -> dict[int, float]:
    """{node index: rho} for the binary nodes ``targets`` at the input points ``means``."""
    if not targets:
        return {}
    if samples < 2:
        raise ValueError(f"calibrate needs at least 2 samples per point, got {samples}")
    k = max((len(r) for r in factor if r is not None), default=0)
    Float = float_type(means, factor)
    width = max([dr.width(m) for m in means if dr.is_array_v(m)] + [1])
    rng = np.random.default_rng(seed)
    vals: dict[int, list] = {i: [] for i in targets}
    for _ in range(samples):
        z = [Float(rng.standard_normal(width).astype(np.float32)) for _ in range(k)]
        x = [m if row is None else m + sum(r * zj for r, zj in zip(row, z))
             for m, row in zip(means, factor)]
        nodes = program.plain_values(x, uniforms)
        for i in targets:
            a, b = program.nodes[i].args[:2]
            va = np.array(nodes[a], dtype=np.float64).ravel() * np.ones(width)
            vb = np.array(nodes[b], dtype=np.float64).ravel() * np.ones(width)
            vals[i].append((va, vb))
    out = {}
    for i in targets:
        A = np.stack([v[0] for v in vals[i]])
        B = np.stack([v[1] for v in vals[i]])
        A = A - A.mean(0)
        B = B - B.mean(0)
        den = np.sqrt((A * A).sum(0) * (B * B).sum(0))
        ok = den > 1e-20
        rho = float(np.mean((A * B).sum(0)[ok] / den[ok])) if ok.any() else 0.0
        out[i] = rho if math.isfinite(rho) else 0.0
    return out
