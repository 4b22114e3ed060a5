"""A select between two functions of one phase by a 0/1 function of another (bricks), Gaussian.

bricks' vertical mortar is ``select(odd_row(v), A(u), B(u))``: the row parity (a square wave of
fract(v / 10)) picks one of two mortar indicators of fract(u / 20) shifted by half a brick. The
per-node select rule takes the condition independent of its branches,
E = p E A + (1 - p) E B; across a row boundary, where the footprint is tilted (u and v
correlated, the plane's sides), it is not (``blame``: the select introduced the largest
relative error of bricks' nodes, 0.048 of its spread; docs/periodic.md).

With a condition c(x) whose values are 0 and 1 only, select(c, a, b) = b + c a - c b: a sum of
products of one-phase functions of two phases, smoothed by :mod:`.two_phase` (its joint
characteristic function / local jump covariance). A *select-phase region* is one such select
node: c a function of one phase (:mod:`.regions`), a and b functions of one other phase (or
constants), c two-valued on a 4096-point grid of its period.
"""

from __future__ import annotations

import numpy as np

from ..families.base import Region as FamilyRegion
from ..ir import Program
from . import fit
from .regions import Region, affine_of, is_multiple, one_phase_region, phase_labels, region_members
from .two_phase import TwoPhaseFamily, cached_build


def _two_valued(program: Program, region) -> bool:
    """The one-phase function ``region`` takes only the values 0 and 1 (grid of its period)."""
    h, _ = fit.evaluator(program, region)
    v = h((np.arange(4096) + 0.5) / 4096.0)
    return bool(np.all((v == 0.0) | (v == 1.0)))


def on_phase(program: Program, node: int, labels: dict, leaves: dict, like: Region,
             multiples: bool = False) -> Region | None:
    """The one-phase Region of ``node`` on the phase x of ``like`` (same z and fundamental;
    ``fract(u / 20 + 0.5)`` on the phase of ``fract(u / 20)``; with ``multiples`` a fundamental
    that is an integer multiple of ``like``'s too: fract(v / 5) on the phase of fract(v / 10)),
    or None."""
    z, fund, _ = labels[node]
    if z != like.z or not (is_multiple(fund, like.freq) if multiples else fund == like.freq):
        return None
    alpha, beta, base = affine_of(program, like.arg)
    if base != z:
        return None
    f = like.freq
    shift = like.scale * beta                 # x = f z + shift
    members = region_members(program, node, labels, leaves)
    operands = {m: (leaves[m].alpha / f, leaves[m].beta - leaves[m].alpha * shift / f)
                for m in members if m in leaves}
    return Region(node, z, f, like.arg, like.scale, tuple(members), operands)


_FOUND: dict = {}


def find_selects(program: Program) -> list[tuple[int, dict, dict]]:
    """(select node, factor regions, expansion {(f, g): coef}) of every select-phase region;
    once per program structure (a plan made inside a recorded call must not run the host fit)."""
    key = program.fingerprint()
    if key not in _FOUND:
        _FOUND[key] = _find_selects(program)
    return _FOUND[key]


def _find_selects(program: Program) -> list[tuple[int, dict, dict]]:
    labels, leaves = phase_labels(program)
    out = []
    for i in program.live:
        n = program.nodes[i]
        if n.op != "select" or isinstance(labels.get(i), tuple):
            continue
        c, a, b = n.args
        lc = labels.get(c)
        branches = [j for j in (a, b) if labels.get(j) != "const"]
        if not isinstance(lc, tuple) or not branches:
            continue
        lb = [labels.get(j) for j in branches]
        if not all(isinstance(x, tuple) for x in lb) or len({x[0] for x in lb}) != 1 or lb[0][0] == lc[0]:
            continue
        first = one_phase_region(program, branches[0], labels, leaves)
        regions = {c: one_phase_region(program, c, labels, leaves), branches[0]: first}
        for j in branches[1:]:
            regions[j] = on_phase(program, j, labels, leaves, first)
        if any(r is None for r in regions.values()):
            continue
        if not _two_valued(program, regions[c]):
            continue
        terms: dict = {}
        for j, sign in ((a, 1.0), (b, -1.0)):      # b + c a - c b
            if j in branches:
                terms[(c, j)] = terms.get((c, j), 0.0) + sign
            else:
                terms[(c, None)] = terms.get((c, None), 0.0) + sign * float(program.nodes[j].value)
        if b in branches:
            terms[(None, b)] = terms.get((None, b), 0.0) + 1.0
        else:
            terms[(None, None)] = float(program.nodes[b].value)
        out.append((i, regions, {k: w for k, w in terms.items() if w != 0.0}))
    return out


class SelectPhaseFamily(TwoPhaseFamily):
    """Region-only family for the Gaussian rule: selects of one phase between functions of another
    (evaluated as :class:`.two_phase.TwoPhaseFamily` regions)."""

    name = "select_phase"
    order = 201.5

    def regions(self, program: Program, choices: dict) -> list[FamilyRegion]:
        out = []
        for root, regions, terms in find_selects(program):
            if getattr(choices.get(root), "rule", None) != "gaussian":
                continue
            pf = cached_build(program, regions, terms, [root])
            if pf is None:
                continue
            factors = tuple(sorted(regions))
            boundary = factors + tuple(dict.fromkeys(p.arg for p in pf.phases))
            out.append(FamilyRegion(self.name, root, frozenset({root}), boundary, (pf, factors)))
        return out


__all__ = ["SelectPhaseFamily", "find_selects"]
