"""The tuner's search space: one gene ``(rule, rho, samples)`` per approximable node.

Genome: one gene per approximable node of the traced program, in ``program.approximable()``
order (each an :class:`mi_bandlimit.ir.NodeChoices`: node id, op, the rules and rho rules it
allows); ``samples`` only matters for the Monte Carlo rule and ``rho`` not for the rules of
:data:`RHO_FREE_RULES`, and both are canonicalised where they do not matter, so equal programs
are equal genomes. :meth:`SearchSpace.to_choices` turns a genome into the
choice dict :func:`mi_bandlimit.smooth` accepts.
"""

from __future__ import annotations

import random
from typing import Any, Sequence

from mi_bandlimit.ir import NodeChoices
from mi_bandlimit.rules import MC_SAMPLES

Gene = tuple[str, str, int]
Genome = tuple[Gene, ...]

#: Rules of the all-same initial individuals, in order (mc is added once per sample count).
INITIAL_RULES = ("none", "gaussian", "dorn", "dorn2015", "box", "tent")
#: Per node, the rule used when a node does not allow the one asked for.
FALLBACK = ("gaussian", "box", "tent", "dorn", "mc", "none")
DEFAULT_SAMPLES = MC_SAMPLES
CANONICAL_SAMPLES = 8
#: Rules whose emitted code never reads the operands' covariance: ``none`` is the plain op with
#: Dorn et al.'s standard deviation (Yang & Barnes 2018, sec. 4.1), so its rho gene is "zero".
RHO_FREE_RULES = ("none",)


# ---------------------------------------------------------------------------------------
# the search space
# ---------------------------------------------------------------------------------------
#: What one approximable node allows: the program's own record of it.
GeneSpec = NodeChoices


class SearchSpace:
    """The genome layout: one :class:`GeneSpec` per gene plus the subtree of each gene.

    Args:
        genes: the approximable nodes, in genome order (objects with ``id``, ``op``,
            ``rules``, ``rhos``; ``program.approximable()`` gives them).
        subtrees: for gene ``i``, the gene indices of the approximable nodes feeding it
            (itself included). Default: each gene alone.
        samples: the Monte Carlo sample counts (``mi_bandlimit.MC_SAMPLES``).
        exclude_rhos: rho rules left out of the search (the render fitness calibrates
            ``"sampled"`` genes on the scene before rendering; see :mod:`.fitness`).
        mc_budget: the most Monte Carlo samples per gene on average a genome may use
            (``sum of samples over mc genes <= mc_budget * len(genes)``); None: no limit.
            The mc rule costs ~170 kernel ops per sample per node and LLVM's compile time
            grows faster than linearly (bricks, all-mc32: 325k ops, ~100 s to compile), so
            an unbounded search spends its time compiling programs that supersampling beats.
    """

    def __init__(self, genes: Sequence[Any], subtrees: Sequence[Sequence[int]] | None = None,
                 samples: Sequence[int] = DEFAULT_SAMPLES, exclude_rhos: Sequence[str] = (),
                 mc_budget: float | None = None) -> None:
        self.genes = []
        for g in genes:
            rhos = tuple(r for r in g.rhos if r not in exclude_rhos) or ("zero",)
            self.genes.append(GeneSpec(g.id, g.op, tuple(g.rules), rhos))
        if not self.genes:
            raise ValueError("the program has no approximable node: there is nothing to tune")
        for g in self.genes:
            if not g.rules or not g.rhos:
                raise ValueError(f"node {g.id} ({g.op}) allows no rule or no rho rule")
        self.mc_budget = None if mc_budget is None else float(mc_budget)
        self.samples = tuple(int(s) for s in samples)
        if not self.samples:
            raise ValueError("samples must list at least one Monte Carlo sample count")
        n = len(self.genes)
        self.subtrees = [tuple(sorted(set(s))) for s in subtrees] if subtrees else [(i,) for i in range(n)]
        if len(self.subtrees) != n or any(not 0 <= j < n for s in self.subtrees for j in s):
            raise ValueError("subtrees must give one list of gene indices per gene")
        self.fingerprint: str | None = None     # of the program the genes come from (from_program)

    @classmethod
    def from_program(cls, program: Any, samples: Sequence[int] = DEFAULT_SAMPLES,
                     exclude_rhos: Sequence[str] = (), mc_budget: float | None = None) -> "SearchSpace":
        """Genes from ``program.approximable()``; subtrees by walking ``program.nodes[i].args``."""
        genes = list(program.approximable())
        index = {int(g.id[1:]): k for k, g in enumerate(genes)}
        memo: dict[int, frozenset] = {}

        def feeding(i: int) -> frozenset:          # approximable genes in the cone of node i
            if i not in memo:
                acc = set()
                for a in program.nodes[i].args:
                    acc |= feeding(a)
                if i in index:
                    acc.add(index[i])
                memo[i] = frozenset(acc)
            return memo[i]

        subtrees = [sorted(feeding(int(g.id[1:]))) for g in genes]
        space = cls(genes, subtrees, samples, exclude_rhos, mc_budget)
        if hasattr(program, "fingerprint"):
            space.fingerprint = program.fingerprint()
        return space

    def __len__(self) -> int:
        return len(self.genes)

    def describe(self) -> list[list[str]]:
        """``[[id, op], ...]``: identifies the layout in a checkpoint."""
        return [[g.id, g.op] for g in self.genes]

    # genes ------------------------------------------------------------------------------
    def canonical(self, i: int, rule: str, rho: str, samples: int) -> Gene:
        """A valid gene for node ``i`` close to (rule, rho, samples): rule and rho fall back
        to allowed ones; samples is kept only where it matters (the mc rule), rho only where
        the rule reads it (not :data:`RHO_FREE_RULES`)."""
        spec = self.genes[i]
        if rule not in spec.rules:
            rule = next((r for r in FALLBACK if r in spec.rules), spec.rules[0])
        if rho not in spec.rhos or rule in RHO_FREE_RULES:
            rho = "zero" if "zero" in spec.rhos else spec.rhos[0]
        if rule == "mc":
            samples = int(samples) if int(samples) in self.samples else min(
                self.samples, key=lambda s: abs(s - int(samples)))
        else:
            samples = CANONICAL_SAMPLES
        return (rule, rho, samples)

    def uniform(self, rule: str, rho: str = "zero", samples: int = CANONICAL_SAMPLES) -> Genome:
        """The all-same genome: every node takes ``rule`` (or its fallback)."""
        return tuple(self.canonical(i, rule, rho, samples) for i in range(len(self)))

    def random_gene(self, i: int, rng: random.Random) -> Gene:
        spec = self.genes[i]
        return self.canonical(i, rng.choice(spec.rules), rng.choice(spec.rhos), rng.choice(self.samples))

    def mc_work(self, genome: Genome) -> int:
        """Total Monte Carlo samples of a genome (sum over its mc genes)."""
        return sum(g[2] for g in genome if g[0] == "mc")

    def feasible(self, genome: Genome) -> bool:
        """Within the mc budget (always True without one)."""
        return self.mc_budget is None or self.mc_work(genome) <= self.mc_budget * len(self.genes)

    def initial(self) -> list[Genome]:
        """The all-same individuals (duplicates, from fallbacks, and those over the mc budget
        removed), in a fixed order."""
        out: list[Genome] = []
        for r in INITIAL_RULES:
            out.append(self.uniform(r))
        for s in self.samples:
            out.append(self.uniform("mc", "zero", s))
        return [g for g in dict.fromkeys(out) if self.feasible(g)]

    def validate(self, genome: Sequence[Sequence]) -> Genome:
        """Check a genome (from a checkpoint) against the layout; return it as tuples."""
        if len(genome) != len(self):
            raise ValueError(f"genome has {len(genome)} genes, the program has {len(self)} approximable nodes")
        out = []
        for i, gene in enumerate(genome):
            rule, rho, samples = gene
            spec = self.genes[i]
            if rule not in spec.rules or rho not in spec.rhos:
                raise ValueError(f"gene {spec.id} ({spec.op}) = {gene}: allowed rules {spec.rules}, rhos {spec.rhos}")
            out.append(self.canonical(i, rule, rho, samples))
        return tuple(out)

    # choice files -----------------------------------------------------------------------
    def to_choices(self, genome: Genome) -> dict:
        """The choice dict of ``mb.smooth(..., choices=...)`` for a genome.

        The most common gene becomes ``default``; ``nodes`` lists the others by node id::

            {"default": {"rule": "gaussian", "rho": "zero", "samples": 8},
             "nodes": {"n12": {"rule": "dorn", "rho": "affine", "samples": 4}}}
        """
        counts: dict[Gene, int] = {}
        for g in genome:
            counts[g] = counts.get(g, 0) + 1
        default = max(counts, key=lambda g: (counts[g], g == genome[0]))
        nodes = {self.genes[i].id: _gene_dict(g) for i, g in enumerate(genome) if g != default}
        out = {"default": _gene_dict(default), "nodes": nodes}
        if self.fingerprint is not None:
            out["fingerprint"] = self.fingerprint       # choice files are refused for other programs
        return out

    def from_choices(self, choices: dict) -> Genome:
        """Inverse of :meth:`to_choices` (nodes not listed take the default)."""
        d = choices.get("default", {})
        base = (d.get("rule", "gaussian"), d.get("rho", "zero"), int(d.get("samples", CANONICAL_SAMPLES)))
        nodes = choices.get("nodes", {})
        unknown = set(nodes) - {g.id for g in self.genes}
        if unknown:
            raise ValueError(f"choices name nodes {sorted(unknown)} that are not approximable nodes of this program")
        out = []
        for i, spec in enumerate(self.genes):
            n = nodes.get(spec.id)
            gene = base if n is None else (n.get("rule", base[0]), n.get("rho", base[1]),
                                           int(n.get("samples", base[2])))
            out.append(self.canonical(i, *gene))
        return tuple(out)


def _gene_dict(g: Gene) -> dict:
    return {"rule": g[0], "rho": g[1], "samples": int(g[2])}
