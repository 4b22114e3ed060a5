"""The rule-family interface: registry, node rules, sub-DAG (region) rules, a kernel added later."""

from __future__ import annotations

import math
from dataclasses import replace

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import families as FAM
from mi_bandlimit import kernels as K
from mi_bandlimit import ops as o
from mi_bandlimit import rules as R
from mi_bandlimit.families import Family, Region

from conftest import Float  # noqa: E402


def test_rule_lists_come_from_the_registry():
    names = [f.name for f in FAM.families()]
    assert mb.RULES == R.RULES == FAM.rule_names()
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
                out.append(Region(self.name, i, frozenset({i, n.args[0], m.args[1]}), (f.args[0],)))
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
    periodic = FAM.family("periodic")
    FAM.unregister_family("periodic")
    try:
        m2, _ = mb.smooth(f, rule="gaussian").stats(Float(x), sigma=s)
    finally:
        FAM.register_family(periodic)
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
    K.KERNELS[name] = replace(K.KERNELS["gaussian"], name=name)
    R.TABLE["sin"][name] = R.TABLE["sin"]["gaussian"]
    try:
        assert name in mb.RULES and FAM.has_rule("sin", name) and not FAM.has_rule("fract", name)
        assert name in mb.choices_for("sin")[0]
        x = Float([0.2, 1.3])
        a = mb.smooth(lambda x: o.sin(x), rule=name)(x, sigma=0.4)
        b = mb.smooth(lambda x: o.sin(x), rule="gaussian")(x, sigma=0.4)
        assert np.allclose(np.array(a), np.array(b)) and not np.allclose(np.array(a), np.sin([0.2, 1.3]))
    finally:
        del R.TABLE["sin"][name]
        del K.KERNELS[name]
    assert name not in mb.RULES
