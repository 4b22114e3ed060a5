"""Passes: from a traced program and its rule choices to an evaluation plan.

    trace(fn) -> Program --regions--> --demand--> Plan --interpreter--> Dr.Jit code

A pass is a function ``Plan -> Plan`` named in :data:`PASSES`; each may be run
and printed alone (``str(plan)``). A :class:`Plan` is the program plus what
the passes found:

* ``regions`` (root -> Region): sub-DAGs that one rule family smooths as a
  whole (:meth:`mi_bandlimit.families.Family.regions`);
* ``evaluated``: the live nodes the interpreter evaluates, in topological
  order (the members of a region that nothing outside it reads are left out).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

from .families import Region, families
from .ir import Program


@dataclass(frozen=True)
class Plan:
    """A program, its per-node choices and what the passes derived from them."""

    program: Program
    choices: dict                                  # node index -> Choice
    regions: dict = field(default_factory=dict)   # root index -> Region
    evaluated: tuple[int, ...] = ()
    log: tuple[str, ...] = ()

    def reads(self, i: int) -> tuple[int, ...]:
        """The nodes that evaluating node ``i`` reads (a region root: its boundary)."""
        r = self.regions.get(i)
        return r.boundary if r is not None else self.program.nodes[i].args

    def __str__(self) -> str:
        lines = [f"plan {self.program.name}: {len(self.evaluated)} of {len(self.program.live)} "
                 f"live nodes evaluated, {len(self.regions)} region(s)"]
        lines += [f"  {entry}" for entry in self.log]
        return "\n".join(lines)


def find_regions(plan: Plan) -> Plan:
    """Ask every family for its regions; keep those that overlap no earlier one of another
    family (regions of one family may share members: each gives its own root)."""
    taken: dict[int, str] = {}
    regions: dict[int, Region] = {}
    log = []
    for fam in families():
        for r in fam.regions(plan.program, plan.choices):
            if r.root not in r.members or r.root in regions or any(
                    taken.get(m, r.family) != r.family for m in r.members):
                continue
            regions[r.root] = r
            taken.update((m, r.family) for m in r.members)
            log.append(f"region {r.family} at n{r.root}: members "
                       f"{', '.join(f'n{m}' for m in sorted(r.members))}; "
                       f"operands {', '.join(f'n{b}' for b in r.boundary)}")
    return replace(plan, regions=regions, log=plan.log + tuple(log))


def demand(plan: Plan) -> Plan:
    """The nodes the outputs need, reading a region root's boundary instead of its args."""
    needed = set(plan.program.outputs)
    for i in reversed(plan.program.live):
        if i in needed:
            needed.update(plan.reads(i))
    evaluated = tuple(i for i in plan.program.live if i in needed)
    skipped = len(plan.program.live) - len(evaluated)
    return replace(plan, evaluated=evaluated,
                   log=plan.log + (f"demand: {skipped} region member(s) not evaluated",))


PASSES: list[tuple[str, Callable[[Plan], Plan]]] = [
    ("regions", find_regions),
    ("demand", demand),
]


def make_plan(program: Program, choices: dict) -> Plan:
    """Run every pass of :data:`PASSES` in order."""
    plan = Plan(program, choices)
    for _, p in PASSES:
        plan = p(plan)
    return plan
