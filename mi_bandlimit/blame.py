"""Which nodes are to blame for a smoothed program's rule error.

The rule error of a smoothed render is RMS(smoothed - footprint-exact) (docs/protocol.md):
what a perfect rule would return is, per lookup, the plain program averaged over the
Gaussian of its inputs, X ~ N(m, F F^T). The same holds for every intermediate value: node i's
*exact* smoothed mean is E[v_i(X)], v_i the plain sub-program that computes it. This module
compares, node by node, the mean the chosen rules propagate with that exact mean (Monte Carlo
over ``samples`` points of the inputs' Gaussian, the same lookups for every node), so the
first node whose mean goes wrong -- although its operands' means are right -- is named:

    error_i      = RMS over lookups of (mean_i - E[v_i]) / spread_i  (the Monte Carlo
                   estimate's own variance, noise_i^2, subtracted from its square)
    introduced_i = error_i - max over operands j of error_j     (clipped at 0)

``spread_i`` is the RMS over lookups and samples of v_i about its average, so errors of nodes of
any scale compare. A node with a large ``introduced`` error is where a rule (or the Gaussian
model of its operands, e.g. a smooth function of fract's output) loses accuracy; regions are
judged at their root. The diagnosis is statistical: its Monte Carlo noise is about
the footprint's spread of v_i / sqrt(samples) per lookup, reported (relative) as ``noise``;
leaves (inputs, constants) are not listed.

    python -m mi_bandlimit blame scenes/plane.xml -D shader=circles
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Sequence

import drjit as dr
import numpy as np

from .hashing import lowbias32
from .interpreter import Interpreter

DEFAULT_SAMPLES = 256


@dataclass(frozen=True)
class NodeBlame:
    """One evaluated node's share of the rule error (module docstring)."""

    node: int
    op: str
    rule: str
    error: float          # RMS (mean - exact mean) / spread over the lookups, MC noise removed
    introduced: float     # error minus the largest operand error, >= 0
    spread: float         # RMS of the plain value about its average (lookups x samples)
    noise: float          # Monte Carlo standard error of ``error``'s reference, relative

    def line(self) -> str:
        return (f"n{self.node:<5} {self.op:<14} {self.rule:<18} {self.error:9.4f} {self.introduced:11.4f} "
                f"{self.spread:10.4g} {self.noise:8.4f}")


def _as_numpy(x, width: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64) if dr.is_array_v(x) else np.full(width, float(x))
    return np.broadcast_to(a, (width,)) if a.size == 1 else a


def _normal(seed, j: int, Float):
    """A standard normal per lane from a hashed seed (Box-Muller)."""
    a = lowbias32(seed ^ (((2 * j + 1) * 0x9E3779B9) & 0xFFFFFFFF))
    b = lowbias32(a ^ 0x68E31DA4)
    u1 = Float(a >> 8) * (1.0 / 16777216.0)
    u2 = Float(b >> 8) * (1.0 / 16777216.0)
    return dr.sqrt(-2.0 * dr.log(dr.maximum(1.0 - u1, 1e-7))) * dr.cos(2.0 * math.pi * u2)


def node_errors(sp: Any, means: Sequence, factor: Sequence, uniforms: dict | None = None,
                samples: int = DEFAULT_SAMPLES, seed: int = 0) -> list[NodeBlame]:
    """Per evaluated node of ``sp`` (a :class:`SmoothedProgram`), its error against the exact
    smoothed mean at the lookups (``means``, ``factor`` as :meth:`SmoothedProgram.evaluate`
    takes them: Dr.Jit arrays of one width), most introduced error first."""
    if samples < 16:
        raise ValueError(f"node_errors: samples must be >= 16, got {samples}")
    prog = sp.program
    interp = Interpreter(sp, means, factor, uniforms)
    interp.run()
    nodes = [i for i in interp.plan.evaluated if i in interp.rv]
    Float = interp.Float
    width = max([dr.width(m) for m in means if dr.is_array_v(m)]
                + [dr.width(v) for r in factor if r for v in r if dr.is_array_v(v)] + [1])
    k = max((len(r) for r in factor if r is not None), default=0)
    UInt32 = dr.uint32_array_t(Float)
    lane = dr.arange(UInt32, width)
    total = {i: np.zeros(width) for i in nodes}
    square = {i: np.zeros(width) for i in nodes}
    for s in range(samples):
        base = lowbias32(lane * 0x85EBCA6B ^ lowbias32(UInt32((s + 7919 * seed) & 0xFFFFFFFF)))
        z = [_normal(base, j, Float) for j in range(k)]
        x = [m if r is None else m + sum(c * zj for c, zj in zip(r, z)) for m, r in zip(means, factor)]
        vals = prog.plain_values(x, interp.uniforms)
        arrays = [vals[i] for i in nodes if dr.is_array_v(vals[i])]
        if arrays:
            dr.eval(*arrays)
        for i in nodes:
            v = _as_numpy(vals[i], width)
            total[i] += v
            square[i] += v * v
    out: list[NodeBlame] = []
    err: dict[int, float] = {}
    for i in nodes:
        exact = total[i] / samples
        second = square[i] / samples
        spread = math.sqrt(max(float(np.mean(second)) - float(np.mean(exact)) ** 2, 0.0))
        mine = _as_numpy(interp.rv[i].mean, width)
        scale = spread if spread > 1e-12 else 1.0
        noise = math.sqrt(max(float(np.mean(second - exact ** 2)), 0.0) / samples) / scale
        # the Monte Carlo reference's own variance adds in quadrature: remove it (unbiased)
        raw = float(np.mean((mine - exact) ** 2)) / scale ** 2
        err[i] = math.sqrt(max(raw - noise ** 2, 0.0))
        if prog.nodes[i].is_leaf:
            continue
        ops = [a for a in prog.nodes[i].args if a in err]
        plan = interp.plan
        rule = (f"{plan.regions[i].family} region" if i in plan.regions
                else sp.choices[i].rule if i in sp.choices else "exact")
        out.append(NodeBlame(i, prog.nodes[i].op, str(rule), err[i],
                             max(err[i] - max((err[a] for a in ops), default=0.0), 0.0), spread, noise))
    return sorted(out, key=lambda b: -b.introduced)


def scene_blame(scene_or_path, points: int = 4096, samples: int = DEFAULT_SAMPLES, seed: int = 0,
                **params) -> dict[str, list[NodeBlame]]:
    """:func:`node_errors` of every smoothed ``bandlimited`` texture of a scene, at the lookups
    of ``points`` camera rays through random pixels (the scene's own footprints)."""
    from . import measure

    if isinstance(scene_or_path, (str, os.PathLike)):
        scene = measure.load_scene(scene_or_path, params)
    elif params:
        raise ValueError(f"scene_blame: parameters {sorted(params)} need a scene file, not a loaded scene")
    else:
        scene = scene_or_path
    from .plugins.bandlimited import scene_textures
    from .plugins.footprint import FEATURES, random_camera_hits

    textures = [t for t in scene_textures(scene) if t._smoothed is not None]
    if not textures:
        raise ValueError("scene_blame: the scene has no smoothed bandlimited texture "
                         "(rule 'none' everywhere, or no bandlimited texture)")
    out = {}
    for t in textures:
        si = random_camera_hits(scene, points, seed, t.footprint_features or FEATURES)
        means, factor, uniforms = t.footprint_inputs(si)
        out[t.to_string()] = node_errors(t._smoothed, means, factor, uniforms, samples, seed)
    return out


def format_table(rows: Sequence[NodeBlame], top: int = 15) -> str:
    """The ``top`` nodes by introduced error as a text table."""
    head = f"{'node':<6} {'op':<14} {'rule':<18} {'error':>9} {'introduced':>11} {'spread':>10} {'noise':>8}"
    return "\n".join([head] + [r.line() for r in list(rows)[:top]])


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mi_bandlimit blame SCENE [-D k=v] [--points N] [--samples N] [--top N]``."""
    import argparse
    import sys

    from .cli import UsageError, _common, _setup, format_error

    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit blame",
                                 description="Per node of each smoothed texture: its mean's error against "
                                             "the exact smoothed mean at the scene's lookups (mi_bandlimit.blame).")
    _common(ap)
    ap.add_argument("--points", type=int, default=4096, help="camera rays through random pixels (4096)")
    ap.add_argument("--samples", type=int, default=DEFAULT_SAMPLES, help=f"Monte Carlo samples per lookup ({DEFAULT_SAMPLES})")
    ap.add_argument("--top", type=int, default=15, help="nodes listed per texture (15)")
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if args.points < 1:
            raise UsageError(f"--points must be >= 1, got {args.points}")
        params = _setup(args)
        res = scene_blame(args.scene, args.points, args.samples, **params)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (ValueError, RuntimeError) as e:
        print(f"error: {format_error(e)}", file=sys.stderr)
        return 1
    for name, rows in res.items():
        print(name.splitlines()[0])
        print(format_table(rows, args.top))
    return 0


__all__ = ["main", "NodeBlame", "node_errors", "scene_blame", "format_table", "DEFAULT_SAMPLES"]
