"""The rule-family interface and its registry.

A *rule family* (``none``, ``dorn``, one per kernel, ``mc``, ...) decides the
(mean, variance) of the nodes that choose it. The interpreter has no
per-family code: it asks the chosen family of every node, or of every region.

Grammar::

    family  := Family(name, order, tunable, selectable, reach, exact_linear)
               has_rule(op) -> bool              -- may a node of op choose it?
               node(site)   -> (mean, var)       -- one node (Site below)
               regions(program, choices) -> [Region]     -- optional: a pass
               region(ctx, region, operands, choice) -> (mean, var[, grad])
               plain_mean(op, params) -> bool    -- mean = plain op? (reads no variance)
    site    := Site(index, node, prim, args: [RV], cov, rho, plain, choice, ctx, need_var)
    region  := Region(family, root, members, boundary, data)
               | region_of(program, family, root, members)   -- boundary derived

*Node rules.* ``site.args`` are the operands' RVs after the sigma limit of
Yang & Barnes 2018, sec. 4.4 (applied where ``reach`` is not None: sigma <=
half the distance to the singularity, in units of the kernel's reach).
``site.cov`` is Cov(arg0, arg1) of a correlated binary op (0.0 otherwise) and
``site.rho`` their correlation where the rho rule gives it directly (None:
derive it from cov and the variances if needed). ``site.ctx`` is the running
interpreter (:class:`Context`): affine gradients, Monte Carlo normals, the
Float type. ``site.need_var`` is False where no consumer reads the node's
variance (the ``variance`` pass): a rule may then return None for it, and an
operand's var may be None where the rule's mean does not read it (a family
whose ``plain_mean`` is True).

*Sub-DAG rules.* A family may cover several nodes with one rule (e.g. every
node between a phase x and an output that depends on the inputs only through
``fract(x)``). Its ``regions(program, choices)`` is run as a pass over the
program before evaluation (``choices``: node index -> Choice) and returns
regions (overlapping only regions of the same family): ``root`` (the node whose value the rule gives),
``members`` (the nodes the rule replaces, root included) and ``boundary`` (the
varying nodes outside the region that the members read: the rule's operands,
one or more; constants and uniforms the members read need not be listed). At evaluation the interpreter gives ``region(ctx, region, operands,
choice)`` the boundary nodes' RVs (``ctx.grad(j)`` gives their affine
gradients g = F^T grad for covariances; ``ctx.uniforms`` the uniforms) and
the root's Choice; members that nothing outside the region reads are not
evaluated at all. The root's result gets the same guards as a node rule's. A region
rule may return (mean, var, grad): ``grad`` then replaces the root's affine gradient
(by default the op partials at the members' plain values), e.g. a statistically
linearised one, E[df/dz] instead of df/dz at the mean.

Families are registered once, in :mod:`mi_bandlimit.families`; a kernel in
:data:`mi_bandlimit.kernels.KERNELS` is a family by that name, looked up when
asked for, so a kernel registered later is a rule at once. Every list of rule
names (:func:`rule_names`) is derived from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, Sequence

from ..rv import RV

if TYPE_CHECKING:      # pragma: no cover
    from ..ir import Node, Program
    from ..primitives import Primitive


class Context(Protocol):
    """What a rule may ask of the running interpreter."""

    Float: type
    uniforms: dict

    def grad(self, i: int) -> list | None:
        """Affine gradient g = F^T grad of node i w.r.t. the inputs (None: exact)."""

    def normal(self, i: int, sample: int, operand: int) -> Any:
        """A standard normal per lane, reproducible for (node, sample, operand)."""

    def plain(self, i: int) -> Any:
        """The plain (aliased) value of node i at the inputs' means."""

    def shared(self, name: str) -> dict:
        """A dict kept for this evaluation under ``name``, for what several regions of a family read."""


@dataclass
class Site:
    """One node being smoothed: what a node rule receives."""

    index: int
    node: "Node"
    prim: "Primitive"
    args: list[RV]
    cov: Any
    rho: Any
    plain: Any
    choice: Any
    ctx: Context
    need_var: bool = True


@dataclass(frozen=True)
class Region:
    """A sub-DAG that one rule of ``family`` smooths (see the module docstring)."""

    family: str
    root: int
    members: frozenset
    boundary: tuple[int, ...]
    data: Any = None


def region_of(program: "Program", family: str, root: int, members, data: Any = None) -> Region:
    """The Region of ``members`` (root included) with its boundary derived: the varying nodes
    outside the members that they read, in the order first read."""
    members = frozenset(members) | {root}
    boundary: list[int] = []
    for j in sorted(members):
        for a in program.nodes[j].args:
            if a not in members and a not in boundary and program.nodes[a].deps:
                boundary.append(a)
    return Region(family, root, members, tuple(boundary), data)


class Family:
    """Base class of a rule family; subclasses override :meth:`has_rule` and :meth:`node`.

    Attributes:
        name: the rule's name in choices and choice files.
        order: position in :func:`rule_names` (ascending).
        tunable: part of the tuner's genome (:func:`choices_for`).
        selectable: a node may choose it by name (False: only its regions act).
        reach: kernel reach in sigma for the sec. 4.4 sigma limit; None: no limit.
        exact_linear: its rules for neg/add/sub/mul are exact at sigma 0 and NaN-free,
            so those nodes need no NaN and sigma-0 guards.
        var_exact_at_zero: its variance is exactly 0 where every operand's is (no sigma-0
            select for the variance).
    """

    name: str = ""
    order: float = 100.0
    tunable: bool = True
    selectable: bool = True
    reach: float | None = None
    exact_linear: bool = False
    var_exact_at_zero: bool = False

    def has_rule(self, op: str) -> bool:
        raise NotImplementedError

    def plain_mean(self, op: str, params: tuple) -> bool:
        """Whether its mean of ``op`` is the plain op at the operands' means (reads no variance)."""
        return False

    def node(self, site: Site) -> tuple[Any, Any]:
        raise NotImplementedError(f"rule family {self.name!r} has no node rule")

    def regions(self, program: "Program", choices: dict) -> list[Region]:
        return []

    def region(self, ctx: Context, region: Region, operands: Sequence[RV], choice: Any) -> tuple[Any, Any]:
        raise NotImplementedError(f"rule family {self.name!r} has no region rule")

    def __repr__(self) -> str:
        return f"<rule family {self.name}>"


class RegionFamily(Family):
    """A family that acts only through its regions: no node rule, never chosen by name and not
    a gene of the tuner (a region applies where its members chose the rule it serves)."""

    tunable = False
    selectable = False

    def has_rule(self, op: str) -> bool:
        return False


_FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    """Register ``family`` under its name (once; a second family by that name is an error)."""
    if not family.name:
        raise ValueError("a rule family needs a name")
    old = _FAMILIES.get(family.name)
    if old is not None and type(old) is not type(family):
        raise ValueError(f"rule family {family.name!r} is already registered ({old!r})")
    _FAMILIES[family.name] = family
    return family


def unregister_family(name: str) -> None:
    """Remove a registered family (a kernel family goes with its kernel)."""
    _FAMILIES.pop(name, None)


def _kernel_families() -> dict[str, Family]:
    from ..kernels import KERNELS
    from .kernel import KernelFamily
    return {name: KernelFamily.of(name, i) for i, name in enumerate(KERNELS) if name not in _FAMILIES}


def families() -> list[Family]:
    """Every family, registered and per kernel, in :attr:`Family.order`."""
    every = {**_FAMILIES, **_kernel_families()}
    return sorted(every.values(), key=lambda f: f.order)


def family(name: str) -> Family:
    """The family called ``name``; a ValueError listing the rules otherwise."""
    f = _FAMILIES.get(name) or _kernel_families().get(name)
    if f is None:
        raise ValueError(f"unknown rule {name!r}; allowed: {', '.join(rule_names(tunable_only=False))}")
    return f


def rule_names(tunable_only: bool = True) -> tuple[str, ...]:
    """Names of the selectable rules (only the tuner's, by default) in order."""
    return tuple(f.name for f in families() if f.selectable and (f.tunable or not tunable_only))
