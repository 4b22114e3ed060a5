"""The interpreter: one evaluation of a smoothed program as Dr.Jit operations.

It walks the plan's nodes (:mod:`mi_bandlimit.passes`) in topological order
and emits Dr.Jit operations for each: the whole smoothed shader becomes one
Dr.Jit computation (one kernel inside a texture), never a per-pixel Python
loop. Per node it asks the chosen rule family (:mod:`mi_bandlimit.families`)
for (mean, var); around the rule it

* returns the plain op exactly where every operand's variance is 0,
* limits sigma to half the distance to a singularity (Yang & Barnes 2018,
  sec. 4.4),
* gives the rule the operands' covariance from the node's rho rule
  (:mod:`mi_bandlimit.correlation`),
* clamps the mean into the op's range, saturates |mean| <= BIG and
  var <= BIG^2, and replaces a NaN by the plain value, so no rule returns a
  non-finite number for finite input,

but only the guards that the ``guards`` pass could not prove unnecessary, and
only the variances that someone reads (the ``variance`` pass).

Inputs with sigma 0 carry no variance and generate no variance code.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import drjit as dr

from . import primitives as P
from .correlation import covariance
from .families import Site, family
from .hashing import lowbias32
from .inputs import float_type
from .passes import BIG
from .rv import RV, is_zero



class Interpreter:
    """One evaluation of a SmoothedProgram; the :class:`mi_bandlimit.families.Context` of its rules."""

    def __init__(self, sp: Any, means: Sequence, factor: Sequence | None, uniforms: dict | None,
                 plan: Any = None) -> None:
        self.sp = sp
        self.prog = sp.program
        self.plan = plan or sp.plan
        n = len(self.prog.inputs)
        if len(means) != n:
            raise TypeError(f"shader {self.prog.name!r} needs {n} input means "
                            f"({', '.join(self.prog.inputs)}), got {len(means)}")
        factor = list(factor) if factor is not None else [None] * n
        if len(factor) != n:
            raise ValueError(f"factor needs one row per input ({n}), got {len(factor)}")
        self.means = list(means)
        self.factor = factor
        self.k = max((len(r) for r in factor if r is not None), default=0)
        self.Float = float_type(self.means, factor)
        unknown = set(uniforms or {}) - set(self.prog.uniforms)
        if unknown:
            raise ValueError(f"unknown uniform(s) {sorted(unknown)} for shader {self.prog.name!r}; "
                             f"it has: {', '.join(self.prog.uniforms) or 'none'}")
        self.uniforms = {**self.prog.uniforms, **(uniforms or {})}
        self.rv: dict[int, RV] = {}
        self.grads: dict[int, list | None] = {}
        self._plain: dict[int, Any] = {}
        self._seed = None
        self._input_index = {name: k for k, name in enumerate(self.prog.inputs)}
        self._shared: dict[str, dict] = {}

    # ---- the Context of the rules -------------------------------------------------------------
    def row(self, name: str):
        """The factor row (F^T e_input) of program input ``name``; None for an exact input."""
        return self.factor[self._input_index[name]]

    def shared(self, name: str) -> dict:
        """A dict kept for this evaluation under ``name``: what a region family computes once and
        several of its regions read (a phase's rotation tables, one indicator for three channels)."""
        return self._shared.setdefault(name, {})

    def rho_value(self, i: int) -> float:
        """The calibrated rho of a ``sampled`` node."""
        if i not in self.sp.rho_values:
            raise RuntimeError(f"node n{i} uses rho='sampled' but the program is not "
                               "calibrated: call calibrate(...) or give rho_value in the choice file")
        return self.sp.rho_values[i]

    def plain(self, i: int) -> Any:
        """The plain value of node ``i`` at the inputs' means."""
        if i not in self._plain:
            n = self.prog.nodes[i]
            if n.is_leaf:
                self._plain[i] = self.leaf(n).mean
            else:
                self._plain[i] = P.get(n.op).plain(*[self.plain(a) for a in n.args], *n.params)
        return self._plain[i]

    def grad(self, i: int):
        """Affine gradient g = F^T grad of node ``i``, propagated from the op partials (lazily)."""
        if i in self.grads:
            return self.grads[i]
        node = self.prog.nodes[i]
        if node.op == "input":
            g = self.row(node.name)
        elif node.is_leaf or not node.deps:
            g = None
        else:
            args = [self.rv.get(a) or RV(self.plain(a), 0.0) for a in node.args]
            parts = P.get(node.op).deriv([a.mean for a in args], [a.var for a in args], node.params)
            g = None
            for a, d in zip(node.args, parts):
                ga = self.grad(a)
                if ga is None or is_zero(d):
                    continue
                contrib = [d * x for x in ga]
                g = contrib if g is None else [x + y for x, y in zip(g, contrib)]
        self.grads[i] = g
        return g

    def seed(self):
        """Per-lane Monte Carlo seed: a hash of the input means' bits."""
        if self._seed is None:
            UInt32 = dr.uint32_array_t(self.Float)
            s = UInt32(0x9E3779B9)
            for m in self.means:
                if dr.is_array_v(m):
                    s = lowbias32(s ^ dr.reinterpret_array(UInt32, self.Float(m)))
            self._seed = s
        return self._seed

    def normal(self, i: int, sample: int, operand: int):
        """A standard normal per lane (Box-Muller on two hashes), fixed by (node, sample, operand)."""
        UInt32 = dr.uint32_array_t(self.Float)
        base = self.seed() ^ UInt32((i * 7919 + sample * 104729 + operand * 15485863) & 0xFFFFFFFF)
        h1 = lowbias32(base)
        h2 = lowbias32(h1 ^ 0x68E31DA4)
        u1 = (self.Float(h1 >> 8) + 0.5) * (1.0 / 16777216.0)
        u2 = self.Float(h2 >> 8) * (1.0 / 16777216.0)
        return dr.sqrt(-2.0 * dr.log(u1)) * dr.cos(2.0 * math.pi * u2)

    # ---- nodes --------------------------------------------------------------------------------
    def leaf(self, node) -> RV:
        if node.op == "input":      # saturated at +-BIG: the ranges pass starts from there
            row = self.row(node.name)
            var = 0.0 if row is None else sum(x * x for x in row)
            return RV(dr.clip(self.means[self._input_index[node.name]], -BIG, BIG), var)
        if node.op == "uniform":
            return RV(self.uniforms[node.name], 0.0)
        return RV(node.value, 0.0)

    def node(self, i: int) -> RV:
        node = self.prog.nodes[i]
        if node.is_leaf:
            return self.leaf(node)
        if i in self.plan.regions:
            return self.region(i)
        prim = P.get(node.op)
        args = [self.rv[a] for a in node.args]

        def plain_of(args=args):
            v = prim.plain(*[a.mean for a in args], *node.params)
            return dr.clip(v, -BIG, BIG) if i in self.plan.clipped else v   # x^8 at 1e6, 1/0^2
        if all(a.exact for a in args):
            return RV(plain_of(), 0.0)
        choice = self.sp.choices[i]
        fam = family(choice.rule)
        by_plain = self.plan.plain_mean(i)
        # a costly plain op that the rule does not return: only the guards read it (in a branch)
        plain = plain_of() if by_plain or not prim.costly_plain else None
        if prim.singular is not None and fam.reach is not None and not by_plain:
            args = self.limit_sigma(prim, node, args, fam.reach)
        cov, rho = (0.0, None)
        if prim.correlated and not by_plain:
            cov, rho = covariance(self, i, choice, args[0], args[1])
        need_var = i in self.plan.var_live
        mean, var = fam.node(Site(i, node, prim, args, cov, rho, plain, choice, self, need_var))
        return self.finish(i, prim, args, plain, mean, var if need_var else None, plain_of)

    def region(self, i: int) -> RV:
        region = self.plan.regions[i]
        operands = [self.rv[b] for b in region.boundary]
        prim = P.get(self.prog.nodes[i].op)
        plain = self.region_plain(region)
        if i in self.plan.clipped:
            plain = dr.clip(plain, -BIG, BIG)
        if all(a.exact for a in operands):
            return RV(plain, 0.0)
        fam = family(region.family)
        result = fam.region(self, region, operands, self.sp.choices.get(i))
        mean, var = result[0], result[1]
        if len(result) == 3:            # the rule's own affine gradient of the root
            self.grads[i] = result[2]
        return self.finish(i, prim, operands, plain, mean, var if i in self.plan.var_live else None)

    def region_plain(self, region) -> Any:
        """The plain value of a region's root at its operands' means."""
        vals = {b: self.rv[b].mean for b in region.boundary}
        for j in sorted(region.members):
            n = self.prog.nodes[j]
            args = [vals[a] if a in vals else self.rv.get(a, RV(self.plain(a))).mean for a in n.args]
            vals[j] = self.leaf(n).mean if n.is_leaf else P.get(n.op).plain(*args, *n.params)
        return vals[region.root]

    @staticmethod
    def limit_sigma(prim, node, args: list[RV], reach: float) -> list[RV]:
        """Sec. 4.4: sigma of the singular operand <= half its distance to the singularity."""
        j = prim.singular_arg
        a = args[j]
        if a.exact:
            return args
        d = prim.singular(a.mean, *node.params)
        smax = 0.5 * d * (math.sqrt(3.0) / reach)
        args = list(args)
        args[j] = RV(a.mean, dr.minimum(a.var, smax * smax))
        return args

    def finish(self, i: int, prim, args, plain, mean, var, plain_of=None) -> RV:
        """The node's guards (those the passes did not prove unnecessary: ``plan.guards``).

        ``plain`` None: the plain value is costly (``Primitive.costly_plain``); the guards that
        need it (NaN, sigma 0) call ``plain_of()`` in a branch (:func:`periodic.branch.choose`)
        that only SIMD packets with a NaN or sigma-0 lane run."""
        g = self.plan.guards[i]
        F = self.Float
        mean = F(mean) if not dr.is_array_v(mean) else mean
        if var is not None:
            var = F(var) if not dr.is_array_v(var) else var
        if g.linear:
            return RV(dr.clip(mean, -BIG, BIG), None if var is None else dr.minimum(var, BIG * BIG))
        lo_hi = prim.bounds
        if g.bounds:
            mean = dr.clip(mean, lo_hi[0], lo_hi[1])
        if var is not None and lo_hi is not None:
            var = dr.minimum(var, (0.5 * (lo_hi[1] - lo_hi[0])) ** 2)
        if g.clip_mean:
            mean = dr.clip(mean, -BIG, BIG)
        lazy = plain is None
        if g.nan_mean and not lazy:      # (after the clip: where mean is plain, the clip is the plain's clip)
            mean = dr.select(dr.isnan(mean), plain, mean)
        if g.var and var is not None:
            # a NaN variance comes from inf - inf (overflowing squares): saturate it
            top = BIG * BIG if lo_hi is None else min(BIG * BIG, (0.5 * (lo_hi[1] - lo_hi[0])) ** 2)
            var = dr.maximum(var, 0.0) if top < BIG * BIG else dr.clip(var, 0.0, BIG * BIG)
            var = dr.select(dr.isnan(var), top, var)
        zero = None
        if g.zero_mean or (g.zero_var and var is not None):
            for a in args:
                if not a.exact:
                    z = a.var == 0.0
                    zero = z if zero is None else zero & z
            if zero is not None:
                if g.zero_mean and not lazy:
                    mean = dr.select(zero, plain, mean)
                if g.zero_var and var is not None:
                    var = dr.select(zero, 0.0, var)
        if lazy:
            fix = dr.isnan(mean) if g.nan_mean else None
            if g.zero_mean and zero is not None:
                fix = zero if fix is None else fix | zero
            if fix is not None:
                from .periodic.branch import choose
                rule_mean = mean
                mean = choose(fix, lambda: dr.select(fix, plain_of(), rule_mean), lambda: rule_mean,
                              like=(rule_mean, *[a.mean for a in args]))
        return RV(mean, var)

    def run(self, costs: dict | None = None) -> list[tuple[Any, Any]]:
        """(mean, var) per output. ``costs``: fill it with each node's kernel op count, each
        node evaluated alone (its operands already evaluated): for :meth:`SmoothedProgram.explain`."""
        for i in self.plan.evaluated:
            if costs is None:
                self.rv[i] = self.node(i)
            else:
                self.rv[i], costs[i] = kernel_ops(lambda: self.node(i), lambda r: (r.mean, r.var))
        out = []
        for o in self.prog.outputs:
            r = self.rv[o]
            mean = r.mean if dr.is_array_v(r.mean) else self.Float(r.mean)
            out.append((mean, r.var if r.var is not None else 0.0))
        return out


def history_ops(history) -> int:
    """The kernel operation count summed over a Dr.Jit kernel history (``dr.kernel_history()``)."""
    return int(sum(k.get("operation_count", 0) for k in history))


def kernel_ops(fn, values=lambda r: r) -> tuple[Any, int]:
    """(fn()'s result r, the Dr.Jit kernel operation count of evaluating ``values(r)``)."""
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()                     # clear
        r = fn()
        vals = [x for x in values(r) if dr.is_array_v(x)]
        if vals:
            dr.eval(*vals)
        dr.sync_thread()
        ops = history_ops(dr.kernel_history())
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    return r, ops
