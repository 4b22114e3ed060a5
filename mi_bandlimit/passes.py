"""Passes: from a traced program and its rule choices to an evaluation plan.

    trace(fn) -> Program --regions--> --demand--> --ranges--> --variance--> --guards--> Plan
                 Plan --interpreter--> Dr.Jit code

A pass is a function ``Plan -> Plan`` named in :data:`PASSES`; each may be run
and printed alone (``str(plan)``). A :class:`Plan` is the program plus what
the passes found:

* ``regions`` (root -> Region): sub-DAGs that one rule family smooths as a
  whole (:meth:`mi_bandlimit.families.Family.regions`);
* ``evaluated``: the live nodes the interpreter evaluates, in topological
  order (the members of a region that nothing outside it reads are left out);
* ``ranges`` (node -> interval): bounds of the plain value and of the mean
  each node passes on (:mod:`mi_bandlimit.ranges`);
* ``var_live``: the nodes whose variance some consumer's rule (or the caller,
  at the outputs) reads; the others' variance code is not emitted;
* ``guards`` (node -> :class:`Guards`): the interpreter's guards that the
  ranges and the rule cannot prove unnecessary.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

from .families import Region, families, family
from .ir import Program
from .primitives import LINEAR, get as primitive
from .ranges import ANY, interval, within

BIG = 1e9            # the interpreter saturates |mean| <= BIG and var <= BIG^2
LIMIT = 1e36         # a plain value within +-LIMIT is finite in float32 (max 3.4e38)


@dataclass(frozen=True)
class Guards:
    """Which of the interpreter's guards one node needs (True: emitted).

    clip_plain: saturate the plain op's value at +-BIG; bounds: clamp the mean into the
    op's range; nan_mean: a NaN mean becomes the plain value; clip_mean: saturate the mean;
    zero_mean / zero_var: where every operand's variance is 0, the plain value / 0;
    var: saturate a NaN or too large variance; linear: an exact linear rule (only the
    saturation of mean and variance).
    """

    clip_plain: bool = True
    bounds: bool = True
    nan_mean: bool = True
    clip_mean: bool = True
    zero_mean: bool = True
    zero_var: bool = True
    var: bool = True
    linear: bool = False

    def names(self) -> str:
        on = [k for k, v in self.__dict__.items() if v]
        return ",".join(on) or "-"


@dataclass(frozen=True)
class Plan:
    """A program, its per-node choices and what the passes derived from them."""

    program: Program
    choices: dict                                  # node index -> Choice
    regions: dict = field(default_factory=dict)   # root index -> Region
    evaluated: tuple[int, ...] = ()
    ranges: dict = field(default_factory=dict)     # node index -> (lo, hi) of its mean
    clipped: frozenset = frozenset()               # nodes whose plain value is saturated
    var_live: frozenset = frozenset()
    guards: dict = field(default_factory=dict)     # node index -> Guards
    log: tuple[str, ...] = ()
    output_var: bool = True                        # the caller reads the outputs' variances

    def family_of(self, i: int):
        """The rule family of node ``i`` (None for a leaf or an exact node)."""
        c = self.choices.get(i)
        return None if c is None else family(c.rule)

    def plain_mean(self, i: int) -> bool:
        """Whether node ``i``'s mean is its plain op at the operands' means."""
        if i in self.regions:
            return False
        fam = self.family_of(i)
        n = self.program.nodes[i]
        return fam is None or fam.plain_mean(n.op, n.params)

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


def ranges(plan: Plan) -> Plan:
    """Interval of every evaluated node's mean, and which plain values must be saturated.

    Inputs enter saturated at +-BIG. A node whose mean is its plain op saturates it only
    where its interval may leave +-LIMIT (float32 overflow ahead) or, at an output, +-BIG;
    any other node saturates a plain value that may leave +-BIG (its guards fall back to it).
    The mean's interval is the plain image (the node may be exact at run time) joined with
    the op's range or +-BIG after the guards."""
    prog = plan.program
    out: dict[int, tuple[float, float]] = {}
    clipped = set()
    outputs = set(prog.outputs)
    for i in plan.evaluated:
        n = prog.nodes[i]
        if n.op == "const":
            out[i] = (n.value, n.value)
        elif n.op == "input":
            out[i] = (-BIG, BIG)
        elif n.is_leaf:
            out[i] = ANY
        else:
            plain = interval(n.op, [out.get(a, ANY) for a in n.args], n.params) \
                if i not in plan.regions else _region_interval(plan, i, out)
            if not n.deps:
                out[i] = plain
                continue
            by_plain = plan.plain_mean(i)
            if by_plain:
                clip = not within(plain, -LIMIT, LIMIT) or (i in outputs and not within(plain, -BIG, BIG))
            else:
                clip = not within(plain, -BIG, BIG)
            if clip:
                clipped.add(i)
                plain = (min(max(plain[0], -BIG), BIG), max(min(plain[1], BIG), -BIG))
            if by_plain:
                out[i] = plain
            else:
                b = primitive(n.op).bounds or (-BIG, BIG)
                out[i] = (min(plain[0], b[0]), max(plain[1], b[1]))
    return replace(plan, ranges=out, clipped=frozenset(clipped))


def _region_interval(plan: Plan, root: int, known: dict) -> tuple[float, float]:
    prog, r = plan.program, plan.regions[root]
    vals = dict(known)
    for j in sorted(r.members):
        n = prog.nodes[j]
        vals[j] = (n.value, n.value) if n.op == "const" else ANY if n.is_leaf else \
            interval(n.op, [vals.get(a, ANY) for a in n.args], n.params)
    return vals[root]


def variance(plan: Plan) -> Plan:
    """Mark the nodes whose variance is read: at the outputs, by a rule whose mean reads its
    operands' variances, by a node whose own variance is read, and every ancestor of a node
    that needs affine gradients (the op partials read the variances)."""
    prog = plan.program
    live = set(prog.outputs) if plan.output_var else set()
    grads = set()
    for i in reversed(plan.evaluated):
        n = prog.nodes[i]
        if n.is_leaf or not n.deps:
            continue
        reads_var = i in live or not plan.plain_mean(i)
        if reads_var:
            live.update(plan.reads(i))
        c = plan.choices.get(i)
        if i in plan.regions or (c is not None and c.rho == "affine" and not plan.plain_mean(i)):
            grads.update(plan.reads(i))
    seen: set[int] = set()
    stack = list(grads)
    while stack:                         # the gradients' chains read every ancestor's variance
        j = stack.pop()
        if j in seen:
            continue
        seen.add(j)
        live.add(j)
        stack.extend(prog.nodes[j].args)
    live = frozenset(i for i in live if prog.nodes[i].deps)
    n_var = sum(1 for i in plan.evaluated if prog.nodes[i].deps and not prog.nodes[i].is_leaf)
    return replace(plan, var_live=live, log=plan.log + (
        f"variance: {sum(1 for i in live if not prog.nodes[i].is_leaf)} of {n_var} op nodes' "
        "variances read",))


def guards(plan: Plan) -> Plan:
    """Per node the guards that its rule and the operands' ranges do not make unnecessary."""
    prog = plan.program
    out: dict[int, Guards] = {}
    dropped = 0
    for i in plan.evaluated:
        n = prog.nodes[i]
        if n.is_leaf or not n.deps:
            continue
        prim = primitive(n.op)
        fam = family(plan.regions[i].family) if i in plan.regions else plan.family_of(i)
        var_live = i in plan.var_live
        if n.op in LINEAR and fam.exact_linear and i not in plan.regions:
            g = Guards(i in plan.clipped, False, False, True, False, False, var_live, linear=True)
        else:
            by_plain = plan.plain_mean(i)
            bounds = prim.bounds is not None and not by_plain
            inside = bounds and within(prim.bounds, -BIG, BIG)     # the range clamp saturates too
            g = Guards(clip_plain=i in plan.clipped, bounds=bounds,
                       nan_mean=not by_plain, clip_mean=not by_plain and not inside, zero_mean=not by_plain,
                       zero_var=var_live and not fam.var_exact_at_zero, var=var_live)
        dropped += sum(1 for v in Guards().__dict__.values() if v) - sum(1 for v in g.__dict__.values() if v)
        out[i] = g
    return replace(plan, guards=out, log=plan.log + (f"guards: {dropped} guard(s) proved unnecessary",))


PASSES: list[tuple[str, Callable[[Plan], Plan]]] = [
    ("regions", find_regions),
    ("demand", demand),
    ("ranges", ranges),
    ("variance", variance),
    ("guards", guards),
]


def make_plan(program: Program, choices: dict, output_var: bool = True) -> Plan:
    """Run every pass of :data:`PASSES` in order (``output_var``: the caller reads the outputs'
    variances)."""
    plan = Plan(program, choices, output_var=output_var)
    for _, p in PASSES:
        plan = p(plan)
    return plan
