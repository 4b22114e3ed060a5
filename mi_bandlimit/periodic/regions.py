"""Detection of periodic sub-programs: sub-DAGs that are a function of one periodic phase.

A *phase leaf* is a node ``fract(a)``, ``fract_step(a; ...)`` (period 1 in ``a``) or
``sin(a)`` / ``cos(a)`` (period 2 pi) whose operand is an affine function of one node z,
``a = alpha z + beta`` (constant scalings and shifts only; ``mod(a, c)`` traces to
``c fract(a / c)``). Its *frequency* in z is ``alpha`` (fract) or ``alpha / 2 pi`` (trig): the
leaf is periodic in z with period 1 / frequency. A node all of whose varying operands are phase
leaves or such nodes, of the same z with frequencies that are integer multiples (at most
:data:`MAX_MULTIPLE`) of one fundamental, is a function h(x) of period 1 of the *boundary*
variable ``x = f z + c`` (f the fundamental).

A :class:`Region` is a maximal such sub-DAG: its root is a node of that kind some consumer of
which (or the program's output list) is not. Members depend on constants only besides the
phase: a node that depends on a uniform ends a region (the region's coefficients are computed
on the host when the program is built). Regions that the per-node rules already smooth exactly
(one phase leaf, or affine functions of one phase leaf) are not reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..ir import Program
from ..rewrites import _affine_of

MAX_MULTIPLE = 16           # no fract of a multiple above 16 of the fundamental inside a region
PHASE_OPS = ("fract", "fract_step", "sin", "cos")
AFFINE_OPS = ("add", "sub", "mul", "neg", "div")


@dataclass(frozen=True)
class Leaf:
    """A phase leaf: node ``node`` = op(alpha z + beta), frequency ``freq`` in z."""

    node: int
    alpha: float
    beta: float
    freq: float


@dataclass(frozen=True)
class Region:
    """A periodic sub-DAG: ``root`` = h(x), x = (value of node ``arg``) * ``scale``.

    ``members`` are the region's op nodes in topological order (the leaves among them);
    ``leaves`` map each leaf to its operand as a function of x: ``a = slope x + offset``.
    """

    root: int
    z: int
    freq: float
    arg: int
    scale: float
    members: tuple[int, ...]
    leaves: dict


def affine_of(program: Program, i: int) -> tuple[float, float, int]:
    """(alpha, beta, base) with node i = alpha * base + beta through constant scalings/shifts
    (the tracer's own analysis, :func:`mi_bandlimit.rewrites._affine_of`, on the program's nodes)."""
    return _affine_of(program, i)


def _leaf(program: Program, i: int) -> Leaf | None:
    n = program.nodes[i]
    if n.op not in PHASE_OPS or not n.deps:
        return None
    alpha, beta, z = affine_of(program, n.args[0])
    if alpha == 0.0:
        return None
    freq = alpha if n.op in ("fract", "fract_step") else alpha / (2.0 * math.pi)
    return Leaf(i, alpha, beta, freq)


def is_multiple(big: float, small: float) -> bool:
    r = big / small
    return abs(r) <= MAX_MULTIPLE + 1e-9 and abs(r - round(r)) < 1e-9 * max(1.0, abs(r))


def merge_labels(a, b):
    """Combine two phase labels (z, fundamental, largest frequency); None if incompatible."""
    if a is None or b is None or a[0] != b[0]:
        return None
    lo = a[1] if abs(a[1]) <= abs(b[1]) else b[1]
    hi = a[2] if abs(a[2]) >= abs(b[2]) else b[2]
    if not (is_multiple(a[1], lo) and is_multiple(b[1], lo) and is_multiple(hi, lo)):
        return None
    return (a[0], abs(lo), abs(hi))


def phase_labels(program: Program) -> tuple[dict, dict]:
    """Per live node: 'const' (constants only), a phase label (z, fundamental, max) or None."""
    labels: dict[int, object] = {}
    leaves: dict[int, Leaf] = {}
    for i in program.live:
        n = program.nodes[i]
        if n.op == "const":
            labels[i] = "const"
            continue
        if n.is_leaf:
            labels[i] = None
            continue
        leaf = _leaf(program, i)
        if leaf is not None:
            z = affine_of(program, n.args[0])[2]
            if not isinstance(labels.get(z), tuple):      # else: a function of a phase already
                leaves[i] = leaf
                labels[i] = (z, abs(leaf.freq), abs(leaf.freq))
                continue
        lab: object = "const"
        for a in n.args:
            la = labels.get(a)
            if la == "const":
                continue
            if not isinstance(la, tuple):
                lab = None
            else:
                lab = la if lab == "const" else merge_labels(lab, la)
            if lab is None:
                break
        # constants only were folded by the tracer: reaching here without a phase means a uniform
        labels[i] = lab if isinstance(lab, tuple) else None
    return labels, leaves


PIECEWISE_OPS = frozenset({"heaviside", "sign", "abs", "clamp", "min", "max", "floor", "fract",
                           "fract_step", "select", "smoothstep"})


def _worth_collapsing(program: Program, members: list[int], leaves: dict, trig_only: bool) -> bool:
    """False where the per-node rules are already exact (one phase leaf and affine ops after
    it) and, unless ``trig_only``, for smooth functions of sin / cos (no fract leaf and no
    piecewise op: there the per-node rules' error already shrinks like sigma^4)."""
    if not trig_only and all(program.nodes[m].op in ("sin", "cos") for m in members if m in leaves) \
            and not any(program.nodes[m].op in PIECEWISE_OPS for m in members):
        return False
    if sum(1 for m in members if m in leaves) > 1:
        return True
    return any(program.nodes[m].op not in AFFINE_OPS for m in members if m not in leaves)


def region_members(program: Program, root: int, labels: dict, leaves: dict) -> list[int]:
    """Op nodes of the region under ``root``: nodes with a phase label of z, down to the leaves."""
    z = labels[root][0]
    def labelled_z(a: int) -> bool:
        return isinstance(labels.get(a), tuple) and labels[a][0] == z
    return sorted(program.ancestors(root, labelled_z, leaves))


def one_phase_region(program: Program, node: int, labels: dict, leaves: dict) -> Region:
    """The one-phase Region of ``node`` (labelled a function of one phase by :func:`phase_labels`):
    its members down to the leaves, the boundary x = scale * (operand of a leaf of the
    fundamental) = fund z + c, and each leaf's operand as slope x + offset."""
    z, fund, _ = labels[node]
    members = region_members(program, node, labels, leaves)
    base = next(leaves[m] for m in members if m in leaves and abs(leaves[m].freq) == fund)
    scale = fund / base.alpha
    c = base.beta * scale
    operands = {m: (leaves[m].alpha / fund, leaves[m].beta - leaves[m].alpha * c / fund)
                for m in members if m in leaves}
    return Region(node, z, fund, program.nodes[base.node].args[0], scale, tuple(members), operands)


def find_regions(program: Program, trig_only: bool = False) -> list[Region]:
    """The maximal periodic sub-DAGs of ``program`` worth collapsing (see the module docstring).

    ``trig_only``: also smooth functions of sin / cos alone (off by default)."""
    labels, leaves = phase_labels(program)
    consumers = program.consumers()
    outputs = set(program.outputs)
    regions = []
    for i in program.live:
        lab = labels[i]
        if not isinstance(lab, tuple):
            continue
        if i not in outputs and all(isinstance(labels[c], tuple) and labels[c][0] == lab[0]
                                    for c in consumers[i]):
            continue            # not a root: every consumer is a function of the same phase
        region = one_phase_region(program, i, labels, leaves)
        if _worth_collapsing(program, list(region.members), leaves, trig_only):
            regions.append(region)
    return regions
