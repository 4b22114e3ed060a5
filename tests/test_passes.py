"""The passes one by one, and the interval analysis they rely on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from drjit.llvm import Float64

import mi_bandlimit as mb
from mi_bandlimit import ops as o
from mi_bandlimit import passes as PS
from mi_bandlimit import primitives as P
from mi_bandlimit.periodic.family import node_rules_only
from mi_bandlimit.ranges import ANY, INTERVALS, interval


def _shader(u, v, k=2.0):
    return o.fract(u * 4.0) * o.sin(v * k) + o.heaviside(u - v) + o.exp(u)


def test_each_pass_adds_its_part_of_the_plan():
    sp = mb.smooth(_shader, rule={"n4": "none"}, default="gaussian")
    plan = PS.Plan(sp.program, sp.choices)
    names = [name for name, _ in PS.PASSES]
    assert names == ["regions", "demand", "ranges", "variance", "guards"]
    steps = dict(PS.PASSES)
    plan = steps["regions"](plan)
    assert plan.regions == {} and not plan.evaluated
    plan = steps["demand"](plan)
    assert plan.evaluated == tuple(sp.program.live)
    plan = steps["ranges"](plan)
    prog = sp.program
    by_op = {prog.nodes[i].op: i for i in prog.live}
    assert plan.ranges[by_op["input"]] == (-PS.BIG, PS.BIG)
    assert plan.ranges[by_op["fract"]] == (0.0, 1.0) and plan.ranges[by_op["sin"]] == (-1.0, 1.0)
    assert plan.ranges[by_op["uniform"]] == ANY          # uniforms change without a recompile
    plan = steps["variance"](plan)
    assert set(prog.outputs) <= plan.var_live
    plan = steps["guards"](plan)
    assert set(plan.guards) == {int(c.id[1:]) for c in prog.approximable()}
    assert str(plan).startswith(f"plan {prog.name}:") and "guards:" in str(plan)
    assert plan == sp.plan


def test_guards_follow_the_rule_and_the_ranges():
    sp = mb.smooth(lambda u: o.pow(o.fract(u * 3.0), 8) + o.exp(u * u), rule="none")
    prog, plan = sp.program, sp.mean_plan
    g = {prog.nodes[i].op: plan.guards[i] for i in plan.guards}
    # none: the mean is the plain op: no NaN, range or sigma-0 selects, no variance read
    assert not any(x.nan_mean or x.zero_mean or x.bounds or x.var for x in g.values())
    assert not plan.var_live
    # fract(3u)^8 stays in [0, 1]; u*u (inputs at most +-1e9) and exp(u^2) <= e^80 stay finite,
    # the output exp(u^2) + ... may exceed +-1e9: only it is saturated (and the inputs)
    assert not g["pow"].clip_plain and not g["exp"].clip_plain and g["add"].clip_plain
    assert sp.mean_plan.clipped == {prog.outputs[0]}
    big = mb.smooth(lambda u: o.pow(u, 5) * 1e-9, rule="none")
    # u^5 may reach 1e45 (overflow): saturated at +-1e9, after which 1e-9 u^5 is within +-1
    assert {big.program.nodes[i].op for i in big.plan.clipped} == {"pow"}
    with node_rules_only():      # per node: pow(fract) is one periodic region otherwise
        sg = mb.smooth(lambda u: o.pow(o.fract(u * 3.0), 8), rule="gaussian")
    gg = {sg.program.nodes[i].op: sg.plan.guards[i] for i in sg.plan.guards}
    assert gg["pow"].nan_mean and gg["pow"].zero_mean and gg["fract"].bounds


RNG = np.random.default_rng(7)


def _boxes():
    ends = [-1e6, -37.0, -2.5, -1.0, -0.3, 0.0, 0.2, 1.0, 3.0, 50.0, 1e6]
    for lo in ends:
        for hi in ends:
            if lo <= hi:
                yield (lo, hi)


@pytest.mark.parametrize("op", sorted(set(INTERVALS) | {n for n, p in P.PRIMITIVES.items()
                                                        if p.bounds is not None and p.arity <= 3}))
def test_interval_contains_the_plain_values(op):
    """Every plain value of the op on operands drawn inside the intervals lies in its interval."""
    prim = P.get(op)
    params = {"pow": [(2.0,), (3.0,), (8.0,), (0.5,), (-1.0,), (-1.5,), (0.0,)],
              "clamp": [(-1.0, 1.0), (0.2, 3.0)], "fract_step": [(0.3, 1.0), (0.7, 0.0)]}.get(op, [()])
    if len(prim.params) != len(params[0]):
        pytest.skip(f"{op}: parameters {prim.params}")
    boxes = list(_boxes())
    for p in params:
        for _ in range(60):
            ivs = [boxes[RNG.integers(len(boxes))] for _ in range(prim.arity)]
            if op == "select":
                ivs[0] = (0.0, 1.0)
            xs = [RNG.uniform(lo, hi, 64) if lo < hi else np.full(64, lo) for lo, hi in ivs]
            xs = [np.concatenate([x, [lo, hi]]) for x, (lo, hi) in zip(xs, ivs)]
            vals = np.array(prim.plain(*[Float64(x) for x in xs], *p), dtype=np.float64)
            lo, hi = interval(op, ivs, p)
            ok = (vals >= lo - 1e-9 * max(1.0, abs(lo))) & (vals <= hi + 1e-9 * max(1.0, abs(hi)))
            assert np.all(ok | ~np.isfinite(vals)), (op, p, ivs, (lo, hi), vals[~ok][:3])
            if not math.isfinite(lo) or not math.isfinite(hi):
                continue
            assert np.all(np.isfinite(vals)), (op, p, ivs)
