"""The rule-family interface: registry, node rules, sub-DAG (region) rules, a kernel added later."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import families as FAM
from mi_bandlimit import kernels as K
from mi_bandlimit import ops as o
from mi_bandlimit import rules as R
from mi_bandlimit.families import Family, Region
from mi_bandlimit.periodic.family import node_rules_only

from conftest import Float  # noqa: E402


def test_rule_lists_come_from_the_registry():
    names = [f.name for f in FAM.families()]
    assert mb.RULES == R.RULES == FAM.rule_names()
    assert mb.ALL_RULES == R.ALL_RULES == FAM.rule_names(tunable_only=False)
    assert set(mb.RULES) <= set(mb.ALL_RULES)
    assert set(FAM.rule_names()) <= set(names)
    assert set(K.KERNELS) <= set(FAM.kernel_names()) and set(FAM.kernel_names()) <= set(names)
    for r in FAM.rule_names(tunable_only=False):
        assert FAM.family(r).name == r
    with pytest.raises(ValueError, match="unknown rule 'nope'.*allowed: none"):
        FAM.family("nope")


class _SinOfFract(Family):
    """Toy region rule: sin(2 pi fract(x)) = sin(2 pi x), smoothed as a whole (Gaussian)."""

    name = "test_sin_fract"
    selectable = False
    evaluated: list = []

    def has_rule(self, op):
        return False

    def regions(self, program, choices):
        out = []
        for i in program.live:
            n = program.nodes[i]
            if n.op != "sin":
                continue
            m = program.nodes[n.args[0]]
            if m.op != "mul" or program.nodes[m.args[0]].op != "const":
                continue
            f = program.nodes[m.args[1]]
            if f.op == "fract" and program.nodes[m.args[0]].value == 2 * math.pi:
                r = FAM.region_of(program, self.name, i, {n.args[0], m.args[1]})
                assert r == Region(self.name, i, frozenset({i, n.args[0], m.args[1]}), (f.args[0],))
                out.append(r)
        return out

    def region(self, ctx, region, operands, choice):
        (x,) = operands
        type(self).evaluated.append((region.root, choice.rule))
        damp = dr.exp(-2.0 * math.pi ** 2 * x.var)
        mean = damp * dr.sin(2 * math.pi * x.mean)
        var = 0.5 * (1.0 - dr.exp(-8.0 * math.pi ** 2 * x.var) * dr.cos(4 * math.pi * x.mean)) - mean * mean
        return mean, var


@pytest.fixture
def region_family():
    fam = FAM.register_family(_SinOfFract())
    _SinOfFract.evaluated = []
    yield fam
    FAM.unregister_family(fam.name)


def test_a_region_rule_replaces_its_sub_dag(region_family):
    def f(x):
        return o.sin(2 * math.pi * o.fract(x)) + x
    sp = mb.smooth(f, rule="gaussian")
    assert "test_sin_fract" not in mb.RULES            # not selectable: only its regions act
    (root, region), = sp.plan.regions.items()
    p = sp.program
    assert p.nodes[root].op == "sin" and region.boundary == (p.inputs.index("x"),)
    inner = region.members - {root}
    assert {p.nodes[i].op for i in inner} == {"mul", "fract"}
    assert not inner & set(sp.plan.evaluated)          # the members are not evaluated
    x, s = np.array([0.1, 0.37, 0.8]), 0.15
    m, _ = sp.stats(Float(x), sigma=s)
    want = np.exp(-2 * math.pi ** 2 * s * s) * np.sin(2 * math.pi * x) + x
    assert np.allclose(np.array(m), want, atol=1e-5)
    assert _SinOfFract.evaluated == [(root, "gaussian")]
    # without the region (and without the periodic regions, which are exact here too), the
    # node-by-node rules smooth fract's jump differently
    FAM.unregister_family(region_family.name)
    with node_rules_only():
        m2, _ = mb.smooth(f, rule="gaussian").stats(Float(x), sigma=s)
    assert not np.allclose(np.array(m2), want, atol=1e-3)


def test_a_member_read_outside_its_region_is_still_evaluated(region_family):
    def f(x):
        y = o.fract(x)
        return o.sin(2 * math.pi * y) + y
    sp = mb.smooth(f, rule="gaussian")
    (root, region), = sp.plan.regions.items()
    fract = next(i for i in region.members if sp.program.nodes[i].op == "fract")
    assert fract in sp.plan.evaluated and root in sp.plan.evaluated
    m, _ = sp.stats(Float([0.3]), sigma=0.0)
    assert abs(float(np.array(m)[0]) - (math.sin(2 * math.pi * 0.3) + 0.3)) < 1e-5


def test_a_kernel_added_later_is_a_rule_at_once():
    name = "gaussian_copy"
    K.register_kernel(K.GaussianKernel(name=name))
    try:
        assert name in mb.RULES and FAM.has_rule("sin", name) and FAM.has_rule("floor", name)
        assert name in mb.choices_for("sin")[0]
        x = Float([0.2, 1.3])
        a = mb.smooth(lambda x: o.sin(x), rule=name)(x, sigma=0.4)
        b = mb.smooth(lambda x: o.sin(x), rule="gaussian")(x, sigma=0.4)
        assert np.allclose(np.array(a), np.array(b)) and not np.allclose(np.array(a), np.sin([0.2, 1.3]))
    finally:
        del K.KERNELS[name]
    assert name not in mb.RULES


def test_a_kernel_without_an_ops_exact_form_lacks_that_rule():
    """floor's table entry has one rule per exact form: a kernel of another form has none."""
    name = "other_form"
    kernel = K.GaussianKernel(name=name)
    kernel.exact_form = "other"
    K.register_kernel(kernel)
    try:
        assert FAM.has_rule("sin", name) and not FAM.has_rule("floor", name)
        assert ("floor", name) in mb.missing_rules() and ("sin", name) not in mb.missing_rules()
    finally:
        del K.KERNELS[name]


# ---- dorn2015: Dorn et al. 2015 as published ---------------------------------------------------------
def _gauss_expect(f, mu, s, n=200001):
    """E f(mu + s Z), Z ~ N(0, 1), by a fine midpoint sum over +-10 s (float64)."""
    z = np.linspace(-10, 10, n)
    w = np.exp(-0.5 * z * z)
    return float(np.sum(w * f(mu + s * z)) / np.sum(w))


def test_dorn2015_is_a_gene_of_the_tuner():
    """Dorn et al.'s published rules are one of the tuner's per-node choices (Yang & Barnes 2018,
    sec. 5), and the all-dorn2015 program is one of the initial individuals."""
    from tuning.space import INITIAL_RULES
    assert "dorn2015" in mb.RULES and "dorn2015" in mb.choices_for("fract")[0]
    assert "dorn2015" in mb.choices_for("add")[0] and "dorn2015" in INITIAL_RULES


def test_dorn2015_steps_the_band_limited_fract():
    from math import erf, sqrt

    def f(u):
        return o.step(0.5, o.fract(u))
    assert "fract_step" in {mb.trace(f).nodes[i].op for i in mb.trace(f).live}
    mu, s = np.array([0.25, 0.62, 0.9]), 0.2
    got, var = (np.array(a) for a in mb.smooth(f, rule="dorn2015").stats(Float(mu), sigma=s))
    fract_bl = [_gauss_expect(lambda x: x - np.floor(x), m, s) for m in mu]
    want = [0.5 * (1 + erf((fb - 0.5) / (s * sqrt(2)))) for fb in fract_bl]
    np.testing.assert_allclose(got, want, atol=1e-4)          # float32 fract, amplified by 1/s
    np.testing.assert_allclose(var, s * s, rtol=1e-5)       # Dorn: the step passes fract's std on
    # dorn smooths the same program as one exact square wave: a different, exact mean
    exact = [_gauss_expect(lambda x: (x - np.floor(x) > 0.5) * 1.0, m, s) for m in mu]
    dorn = np.array(mb.smooth(f, rule="dorn")(Float(mu), sigma=s))
    np.testing.assert_allclose(dorn, exact, atol=1e-4)
    assert np.max(np.abs(dorn - got)) > 1e-2


def test_dorn2015_hand_computed_small_program():
    def f(u):
        return 2.0 * o.sin(u) + o.exp(u)
    mu, s = np.array([0.3, -1.2]), 0.4
    got, var = (np.array(a) for a in mb.smooth(f, rule="dorn2015").stats(Float(mu), sigma=s))
    # sin has a band-limited primitive, exp has none (plain at the mean); std-devs 2 s + s
    np.testing.assert_allclose(got, 2 * np.exp(-s * s / 2) * np.sin(mu) + np.exp(mu), rtol=1e-5)
    np.testing.assert_allclose(var, (3 * s) ** 2, rtol=1e-5)
    dorn = np.array(mb.smooth(f, rule="dorn")(Float(mu), sigma=s))
    np.testing.assert_allclose(dorn, 2 * np.exp(-s * s / 2) * np.sin(mu) + np.exp(mu + s * s / 2), rtol=1e-5)


# ---- cost: a node pays for what it smooths ---------------------------------------------------------
def _mixed(u, v):
    r = o.sqrt(u * u + v * v)
    return o.step(0.5, o.fract(u + 0.3 * o.sin(v))) * o.pow(0.5 + 0.5 * o.cos(3.0 * r), 4) + o.abs(o.sin(u - v))


def _plain_ops(fn) -> int:
    from mi_bandlimit.interpreter import kernel_ops
    u, v = Float([0.3, 0.31]), Float([0.3, 0.31])
    dr.eval(u, v)
    return kernel_ops(lambda: [fn(u, v)])[1]


def test_switching_nodes_to_none_lowers_the_op_count_each_time():
    """From the outputs back, each node switched from gaussian to none emits fewer Dr.Jit ops
    (a linear node's gaussian rule is already its plain op: no more); all-none is the plain
    shader's kernel but for the +-BIG saturation of the inputs and of the nodes that may overflow."""
    from mi_bandlimit.passes import LINEAR
    prog = mb.trace(_mixed)
    nodes = prog.approximable()
    rules: dict = {}
    before = mb.smooth(_mixed, rule="gaussian").kernel_ops()
    fell = 0
    for c in reversed(nodes):
        rules[c.id] = "none"
        now = mb.smooth(_mixed, rule=dict(rules), default="gaussian").kernel_ops()
        assert now <= before, f"switching {c.id} ({c.op}) to none raised the op count {before} -> {now}"
        if c.op not in LINEAR:
            assert now < before, f"switching {c.id} ({c.op}) to none did not lower the op count ({now})"
            fell += 1
        before = now
    assert fell >= 8
    saturated = len(mb.smooth(_mixed, rule="none").plan.clipped) + len(prog.inputs)
    assert before <= _plain_ops(_mixed) + 3 * saturated


def test_explain_lists_rule_variance_and_cost():
    sp = mb.smooth(_mixed, rule={"n3": "none"}, default="gaussian")
    text = sp.explain()
    row = next(line for line in text.splitlines() if line.strip().startswith("n3 "))
    assert " none " in row and row.split()[3] in ("yes", "no") and int(row.split()[4]) > 0
    assert "variance:" in text and "guards:" in text and "total (fused):" in text
    # the cost column is what one node emits: a gaussian sqrt costs more than a none square
    costs = {line.split()[0]: int(line.split()[4]) for line in text.splitlines()
             if line.strip().startswith("n") and len(line.split()) > 4 and line.split()[4].isdigit()}
    sqrt = next(f"n{i}" for i in sp.plan.evaluated if sp.program.nodes[i].op == "sqrt")
    assert costs[sqrt] > costs["n3"]


def test_variance_only_where_read():
    sp = mb.smooth(_mixed, rule="none")
    assert not sp.mean_plan.var_live                         # nobody reads a variance
    assert set(sp.program.outputs) <= sp.plan.var_live       # stats() reads the outputs'
    g = mb.smooth(_mixed, rule={"n3": "gaussian"}, default="none")
    # the gaussian n3 reads its operand's variance; no one reads n3's (its consumer is none)
    assert set(g.program.nodes[3].args) <= g.mean_plan.var_live and 3 not in g.mean_plan.var_live
    m1, _ = g.stats(Float([0.3, 1.7]), Float([0.2, 0.9]), sigma=(0.05, 0.1))
    m2 = g(Float([0.3, 1.7]), Float([0.2, 0.9]), sigma=(0.05, 0.1))
    np.testing.assert_array_equal(np.array(m1), np.array(m2))


def test_node_costs_name_where_the_ops_go():
    from mi_bandlimit import bench
    sp = mb.smooth(bench.checker, rule="gaussian")
    rows = {f"n{i}": (op, rule, ops) for i, op, rule, _, ops in sp.node_costs()}
    region = next(n for n, (_, rule, _) in rows.items() if rule == "two_phase")
    # the two-phase region is the largest part, and the summary names it first with its share
    assert rows[region][2] == max(ops for _, _, ops in rows.values())
    text = bench.costly_nodes(sp)
    assert text.startswith(f"{region} add/two_phase ") and text.count("%") >= 2
    assert bench.costly_nodes(sp, share=1.01) == ""          # no node is more than all of them
