"""The periodic-region rule: part of every kernel rule whose kernel :func:`.series.supports`
(``gaussian``, ``box``, ``tent`` and registered box splines of order <= 2).

Every region found by :func:`.regions.find_regions` whose members all chose the same kernel
rule is smoothed as one function h of its phase (:mod:`.series`), instead of node by node
(where the Gaussian model of ``fract``'s output fails: Yang & Barnes 2018, supplement,
periodic functions). The fit is made once per distinct sub-DAG when the program is built;
regions that need too many polynomial pieces stay with the per-node rules.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

from ..families.base import Region, RegionFamily, family, register_family, unregister_family
from ..ir import Program
from ..kernels import KERNELS
from . import fit, series
from .regions import find_regions


class PeriodicFamily(RegionFamily):
    """Region-only family: not selectable; a region's kernel is its root's chosen rule."""

    name = "periodic"
    order = 200.0           # after any family registered explicitly (those take precedence)

    def regions(self, program: Program, choices: dict) -> list[Region]:
        out = []
        for r in find_regions(program):
            rule = getattr(choices.get(r.root), "rule", None)
            if rule not in KERNELS or not series.supports(KERNELS[rule]) or any(
                    getattr(choices.get(m), "rule", None) != rule for m in r.members):
                continue
            pf = _fit(program, r)
            if pf is None:
                continue
            out.append(Region(self.name, r.root, frozenset(r.members), (r.arg,), (r, pf)))
        return out

    def region(self, ctx, region: Region, operands, choice):
        phase, pf = region.data
        (a,) = operands
        k = phase.scale
        return series.moments(pf, KERNELS[choice.rule], a.mean * k, a.var * (k * k))


def _key(program: Program, r) -> tuple:
    """The region's sub-DAG as a hashable structure (equal keys: the same function h)."""
    local = {m: j for j, m in enumerate(r.members)}
    rows = []
    for m in r.members:
        n = program.nodes[m]
        args = tuple(("m", local[a]) if a in local else ("c", program.nodes[a].value)
                     for a in n.args) if m not in r.leaves else ("leaf", r.leaves[m])
        rows.append((n.op, n.params, args))
    return tuple(rows), local[r.root]


_FITS: dict = {}


def _fit(program: Program, r):
    key = _key(program, r)
    if key not in _FITS:
        try:
            _FITS[key] = series.build(program, r)
        except fit.FitError:
            _FITS[key] = None
    return _FITS[key]



@contextmanager
def node_rules_only() -> Iterator[None]:
    """Within the block, programs smoothed anew use the per-node rules everywhere (no periodic
    regions): for comparisons with the node-by-node smoothing."""
    from .disc2d import DiscFamily
    from .two_phase import TwoPhaseFamily
    fams = [family(PeriodicFamily.name), family(TwoPhaseFamily.name), family(DiscFamily.name)]
    for fam in fams:
        unregister_family(fam.name)
    try:
        yield
    finally:
        for fam in fams:
            register_family(fam)
