"""Smoothing a traced program: ``smooth()`` and :class:`SmoothedProgram`.

``smooth(fn, rule=...)`` traces ``fn`` once and returns a SmoothedProgram:
one rule choice per node (:mod:`mi_bandlimit.choices`), a plan made by the
passes (:mod:`mi_bandlimit.passes`), evaluated by the interpreter
(:mod:`mi_bandlimit.interpreter`) as Dr.Jit operations. Inputs are Gaussian
with covariance Sigma = F F^T (:mod:`mi_bandlimit.inputs`); ``sampled`` rho
rules are calibrated by :mod:`mi_bandlimit.calibration`.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict
from typing import Any, Callable, Sequence

import drjit as dr

from .calibration import sampled_rhos
from .choices import Choice, parse_choices
from .families import choices_for, has_rule
from .inputs import normalise, pack
from .interpreter import BIG, Interpreter
from .ir import Program, trace
from .passes import Plan, make_plan

_Interpreter = Interpreter      # the name tests and tools used before the split

__all__ = ["smooth", "SmoothedProgram", "Choice", "BIG"]


def smooth(fn: Callable | Program, rule: str | dict = "gaussian", default: str = "gaussian",
           rho: str | dict = "zero", samples: int | dict = 8, shapes: dict[str, int] | None = None,
           choices: dict | str | os.PathLike | None = None) -> "SmoothedProgram":
    """Trace ``fn`` and return its smoothed version.

    Args:
        fn: a shader function of ``mi_bandlimit.ops`` (or a traced Program).
        rule: one rule for every node (``mi_bandlimit.RULES``, e.g. ``none | dorn |
            gaussian | box | tent | mc``), a dict ``{node_id: rule}``, or a path to a
            choice file.
        default: the rule of nodes a dict does not name.
        rho: correlation rule for binary ops (``zero | affine | sampled``), or a dict.
        samples: Monte Carlo sample count (2..32), or a dict.
        shapes: widths of vector inputs, e.g. ``{"n": 3}``.
        choices: a choice file (path or dict): ``{"default": {...}, "nodes": {id: {...}}}``.

    Raises:
        ValueError: an unknown rule, rho or node id, an op without the chosen rule, or a
            choice file tuned for a different program.
    """
    program = trace(fn, shapes=shapes)
    base, per_node, rho_values = parse_choices(program, rule, default, rho, samples, choices)
    return SmoothedProgram(program, base, per_node, rho_values)


class SmoothedProgram:
    """A program with one rule per node; call it to get the band-limited shader."""

    def __init__(self, program: Program, default: Choice, per_node: dict[str, Choice],
                 rho_values: dict[str, float] | None = None) -> None:
        self.program = program
        self.default = default
        approx = {c.id: c for c in program.approximable()}
        unknown = set(per_node) - set(approx)
        if unknown:
            raise ValueError(f"unknown node id(s) {sorted(unknown)} for shader {program.name!r}; "
                             f"approximable nodes: {', '.join(approx) or 'none'}")
        self.choices: dict[int, Choice] = {}
        for nid, info in approx.items():
            c = per_node.get(nid, default).validate(f" at node {nid}")
            if not has_rule(info.op, c.rule):
                rules, _ = choices_for(info.op)
                raise ValueError(f"op {info.op!r} (node {nid}) has no {c.rule!r} rule; "
                                 f"it has: {', '.join(rules)}")
            if c.rho not in info.rhos:
                c = Choice(c.rule, "zero", c.samples)
            self.choices[int(nid[1:])] = c
        self.rho_values = {int(k[1:]): v for k, v in (rho_values or {}).items()}
        self.plan: Plan = make_plan(program, self.choices)
        self._mean_plan: Plan | None = None

    # ---- public API -----------------------------------------------------------------------------
    @property
    def inputs(self) -> list[str]:
        return self.program.inputs

    def choice_dict(self) -> dict:
        """The rule choices as a choice-file dict (what ``smooth(choices=...)`` takes)."""
        nodes = {}
        for i, c in self.choices.items():
            d = asdict(c)
            if i in self.rho_values:
                d["rho_value"] = self.rho_values[i]
            nodes[f"n{i}"] = d
        return {"shader": self.program.name, "fingerprint": self.program.fingerprint(),
                "default": asdict(self.default), "nodes": nodes}

    def save(self, path: str | os.PathLike) -> None:
        """Write the choice file (with the program's fingerprint)."""
        with open(path, "w") as f:
            json.dump(self.choice_dict(), f, indent=1)

    def __call__(self, *means, sigma=None, cov=None, uniforms=None):
        """The smoothed shader's mean for inputs ``means`` with per-input ``sigma`` or ``cov``.

        A negative or NaN sigma raises a ValueError where it is known without a kernel (a
        number, a short evaluated array: :func:`mi_bandlimit.inputs.check_sigma`); in a longer
        or unevaluated Dr.Jit array it makes those lanes' results NaN, checked in the same
        kernel (no read-back, no sync). :meth:`evaluate` checks nothing.
        """
        flat, factor, ok = normalise(self.program, means, sigma, cov)
        out = [m for m, _ in self.evaluate(flat, factor, uniforms, want_var=False)]
        return pack(_nan_where_bad(out, ok))

    def stats(self, *means, sigma=None, cov=None, uniforms=None):
        """(mean, variance) of the shader's output (3-vectors for a colour shader); sigmas are
        checked as in :meth:`__call__`."""
        flat, factor, ok = normalise(self.program, means, sigma, cov)
        out = self.evaluate(flat, factor, uniforms)
        return pack(_nan_where_bad([m for m, _ in out], ok)), pack(_nan_where_bad([v for _, v in out], ok))

    def evaluate(self, means: Sequence, factor: Sequence | None = None,
                 uniforms: dict | None = None, want_var: bool = True) -> list[tuple[Any, Any]]:
        """(mean, var) per output channel.

        Args:
            means: one value per flattened input (``program.inputs``).
            factor: per input a row of k values (or None: exact) with Sigma = F F^T.
            uniforms: shader constants by name (defaults from the signature).
            want_var: False: the caller reads only the means; the variances no rule reads
                are not computed (the returned var is then 0.0 where nobody needs it).
        """
        return Interpreter(self, means, factor, uniforms, None if want_var else self.mean_plan).run()

    @property
    def mean_plan(self) -> Plan:
        """The plan for a caller that reads only the output means."""
        if self._mean_plan is None:
            self._mean_plan = make_plan(self.program, self.choices, output_var=False)
        return self._mean_plan

    def node_costs(self, sigma: float = 0.1) -> list[tuple[int, str, str, bool, int]]:
        """Per evaluated op node of the mean plan: ``(node, op, rule or region family, variance
        read, ops)``, the ops being the Dr.Jit kernel operation count of the node alone (its mean,
        and its variance where read), measured by evaluating the program node by node on two
        lanes with every input's sigma = ``sigma``."""
        from drjit.llvm.ad import Float
        n = len(self.program.inputs)
        means = [Float([0.3 + 0.1 * k, 0.7 + 0.1 * k]) for k in range(n)]
        factor = [[Float([sigma, sigma]) if j == k else 0.0 for j in range(n)] for k in range(n)]
        costs: dict[int, int] = {}
        plan = self.mean_plan
        Interpreter(self, means, factor, None, plan).run(costs)
        rows = []
        for i in plan.evaluated:
            node = self.program.nodes[i]
            if node.is_leaf or not node.deps:
                continue
            rule = plan.regions[i].family if i in plan.regions else self.choices[i].rule
            rows.append((i, node.op, rule, i in plan.var_live, costs.get(i, 0)))
        return rows

    def explain(self, sigma: float = 0.1) -> str:
        """Per node: op, rule, whether its variance is read, the guards emitted and its cost
        (for a caller that reads the output means, as a texture does): :meth:`node_costs`;
        the total is one fused evaluation's count."""
        plan = self.mean_plan
        lines = [str(plan), f"  {'node':6s} {'op':12s} {'rule':9s} {'var':4s} {'ops':>5s}  guards"]
        for i, op, rule, live, ops in self.node_costs(sigma):
            g = plan.guards.get(i)
            lines.append(f"  n{i:<5d} {op:12s} {rule:9s} {'yes' if live else 'no':4s} "
                         f"{ops:5d}  {g.names() if g else '-'}")
        lines.append(f"  total (fused): {self.kernel_ops(sigma)} ops")
        return "\n".join(lines)

    def kernel_ops(self, sigma: float = 0.1, width: int = 2) -> int:
        """Dr.Jit kernel operation count of the program's output means (one fused evaluation)."""
        from drjit.llvm.ad import Float
        from .interpreter import kernel_ops
        n = len(self.program.inputs)
        means = [Float([0.3 + 0.1 * k + 0.01 * j for j in range(width)]) for k in range(n)]
        for m in means:
            dr.eval(m)
        factor = [[Float([sigma] * width) if j == k else 0.0 for j in range(n)] for k in range(n)]
        for row in factor:
            dr.eval(*[x for x in row if dr.is_array_v(x)])

        return kernel_ops(lambda: [m for m, _ in self.evaluate(means, factor, want_var=False)])[1]

    def needs_calibration(self) -> list[str]:
        """Ids of the ``sampled``-rho nodes that have no calibrated rho yet."""
        return [f"n{i}" for i, c in self.choices.items() if c.rho == "sampled" and i not in self.rho_values]

    def calibrate(self, *means, sigma=None, cov=None, uniforms=None, samples: int = 16) -> dict:
        """Estimate the constant rho of every ``sampled`` node (supplement eq. 14).

        ``means`` (with ``sigma`` or ``cov``) are input points drawn from the scene:
        see :meth:`calibrate_flat`.
        """
        flat, factor, _ = normalise(self.program, means, sigma, cov)
        return self.calibrate_flat(flat, factor, uniforms, samples)

    def calibrate_flat(self, means: Sequence, factor: Sequence, uniforms: dict | None = None,
                       samples: int = 16, seed: int = 12345) -> dict:
        """Estimate each ``sampled`` node's rho from points of the scene's input distribution.

        See :func:`mi_bandlimit.calibration.sampled_rhos`. Returns {node id: rho}; the
        values are kept in the program (and written to its choice file by :meth:`save`).
        """
        targets = [i for i, c in self.choices.items() if c.rho == "sampled"]
        rhos = sampled_rhos(self.program, targets, means, factor, uniforms, samples, seed)
        self.rho_values.update(rhos)
        return {f"n{i}": rhos[i] for i in targets}


def _nan_where_bad(values: list, ok) -> list:
    """``values`` with NaN in the lanes where ``ok`` (a mask, or None: every lane) is False."""
    if ok is None:
        return values
    return [dr.select(ok, v, math.nan) for v in values]
