"""Periodic regions: detection, the host fit, and the smoothed moments against float64 references."""

from __future__ import annotations

import math

import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import KERNEL_NAMES, Float, expect1, kernel_pdf, kernel_support
from drjit.llvm import Float64
from mi_bandlimit import ops as o
from mi_bandlimit.kernels import KERNELS, BSpline
from mi_bandlimit.periodic import find_regions, series
from mi_bandlimit.periodic.fit import breakpoints


def _fr(x):
    return x - np.floor(x)


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# the table and more: (traced function, numpy function, break points within a period
# in units of the period, period)
TABLE = {
    "triangle": (lambda x: o.abs(o.fract(x) - 0.5), lambda x: np.abs(_fr(x) - 0.5), (0.0, 0.5), 1.0),
    "smoothstep": (lambda x: o.smoothstep(0.3, 0.7, o.fract(x)),
                   lambda x: _smoothstep(0.3, 0.7, _fr(x)), (0.0, 0.3, 0.7), 1.0),
    "sine": (lambda x: o.sin(2 * math.pi * o.fract(x)), lambda x: np.sin(2 * math.pi * x), (0.0,),
             1.0),
    "mod_square": (lambda x: o.mod(3.0 * x + 0.2, 1.5) ** 2,
                   lambda x: (1.5 * _fr((3.0 * x + 0.2) / 1.5)) ** 2, (13.0 / 15.0,), 0.5),
    "sine_square_wave": (lambda x: o.step(0.0, o.sin(9.0 * x)), lambda x: (np.sin(9.0 * x) >= 0) * 1.0,
                         (0.0, 0.5), 2 * math.pi / 9.0),
}


def test_regions_of_the_table_functions():
    for name, (f, _, _, _) in TABLE.items():
        p = mb.trace(f)
        (r,) = find_regions(p)
        assert r.root == p.outputs[0], name
        assert p.nodes[r.arg].deps == {"x"}
        assert any(p.nodes[m].op in ("fract", "sin") for m in r.members)


def test_no_region_where_the_node_rules_are_exact_or_a_uniform_is_inside():
    for f in (lambda x: o.fract(x), lambda x: o.step(0.5, o.fract(x)),
              lambda x: 2.0 * o.fract(x / 3.0) + 1.0, lambda x: o.sin(x) + x,
              lambda x: o.exp(o.sin(x)) * o.cos(2.0 * x),
              lambda x, e=0.3: o.smoothstep(e, 0.7, o.fract(x))):
        assert find_regions(mb.trace(f)) == []


def test_a_region_merges_integer_multiples_of_one_phase_only():
    p = mb.trace(lambda x: o.fract(x / 3.0) * o.sin(2 * math.pi * x / 3.0) + o.fract(2.0 * x / 3.0) ** 2)
    (r,) = find_regions(p)
    assert r.root == p.outputs[0] and abs(r.freq - 1.0 / 3.0) < 1e-12
    assert sorted(s for s, _ in r.leaves.values()) == pytest.approx([1.0, 2.0, 2 * math.pi])
    # fract(x) and fract(17 x): one phase is not a multiple of at most 16 of the other
    p = mb.trace(lambda x: o.abs(o.fract(x) - 0.5) * o.abs(o.fract(17.0 * x) - 0.5))
    assert all(r.root != p.outputs[0] for r in find_regions(p))
    # two inputs: two phases
    p = mb.trace(lambda u, v: o.abs(o.fract(u) - 0.5) * o.abs(o.fract(v) - 0.5))
    assert len(find_regions(p)) == 2 and all(r.root != p.outputs[0] for r in find_regions(p))


def test_break_points_are_the_kinks_and_jumps():
    p = mb.trace(TABLE["smoothstep"][0])
    (r,) = find_regions(p)
    assert breakpoints(p, r) == pytest.approx([0.3, 0.7], abs=1e-12)
    p = mb.trace(lambda x: o.abs(o.fract(x) - 0.25) + o.step(0.6, o.fract(2.0 * x)))
    (r,) = find_regions(p)
    assert breakpoints(p, r) == pytest.approx([0.25, 0.3, 0.5, 0.8], abs=1e-12)


SIGMAS = (0.0, 1e-3, 0.01, 0.05, 0.079, 0.081, 0.15, 0.3, 0.6, 1.0, 3.0, 10.0)


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("name", list(TABLE))
def test_table_functions_within_1e4_of_quadrature_for_every_sigma(name, kernel):
    f, fnp, bb, period = TABLE[name]
    sp = mb.smooth(f, rule=kernel)
    assert len(sp.plan.regions) == 1
    mus = np.linspace(0.0, 1.0, 21)
    M, S = np.meshgrid(mus, SIGMAS, indexing="ij")
    M, S = M.ravel(), S.ravel()
    m, v = sp.stats(Float(M), sigma=Float(S))
    m, v = np.array(m), np.array(v)
    for i, (mu, s) in enumerate(zip(M, S)):
        reach = 16.0 * s + 2.0
        br = [k * period + b * period for k in range(int((mu - reach) / period) - 1,
                                                     int((mu + reach) / period) + 2) for b in bb]
        e1, e2 = expect1(fnp, float(mu), float(s), kernel, breaks=br if s > 0 else ())
        assert abs(m[i] - e1) < 1e-4, (mu, s, m[i], e1)
        assert abs(v[i] - (e2 - e1 * e1)) < 1e-4, (mu, s, v[i], e2 - e1 * e1)


# ---- a random family of <= 10-op functions of fract(a x + b) ---------------------------------
def _unary(t, k: int, c: float, d: float):
    """Library call number k (0..11) on the term t, with constants c, d."""
    return [lambda: o.abs(t - c), lambda: o.smoothstep(c, min(c + d, 0.99), t),
            lambda: o.clamp(t, c - d, c), lambda: t ** 2, lambda: t ** 3,
            lambda: o.sin(2 * math.pi * (1 + k % 3) * t), lambda: o.exp(t),
            lambda: o.step(c, t), lambda: o.fract(float(1 + int(10 * d) % 4) * t),
            lambda: o.min(t, c), lambda: o.max(t, c), lambda: o.cos(3.0 * t)][k]()


def _random_function(rng):
    """A random shader of one input x: 3..8 library calls after the phase fract(a x + b)."""
    a = float(rng.choice([1.0, 2.0, -1.0, 0.5, 3.0]))
    b = float(rng.uniform(-1, 1))
    steps = [(int(rng.integers(0, 14)), float(np.round(rng.uniform(0.1, 0.9), 3)),
              float(np.round(rng.uniform(0.05, 0.4), 3))) for _ in range(int(rng.integers(3, 9)))]

    def f(x):
        terms = [o.fract(a * x + b)]
        for j, (k, c, d) in enumerate(steps):
            if k >= 12:      # combine two earlier terms
                t1, t2 = terms[-1], terms[(j * 7) % len(terms)]
                terms.append(t1 * t2 if k % 2 else t1 + 0.5 * t2)
            else:
                terms.append(_unary(terms[-1], k, c, d))
        return terms[-1]
    return f


def _dense_reference(f, mu, s, kernel, n=60001):
    """E f and E f^2 by the midpoint rule on the kernel's support (float64, f's plain ops)."""
    lo, hi = kernel_support(kernel)
    if kernel == "gaussian":
        lo, hi = -9.0, 9.0
    w = lo + (hi - lo) * (np.arange(n) + 0.5) / n
    fx = np.array(f(Float64(mu + s * w)), dtype=np.float64)
    wt = kernel_pdf(kernel, w) * (hi - lo) / n
    wt = wt / wt.sum()
    return float(np.sum(wt * fx)), float(np.sum(wt * fx * fx))


@pytest.mark.parametrize("seed", range(12))
def test_random_functions_of_one_phase_within_1e3(seed):
    rng = np.random.default_rng(seed)
    f = _random_function(rng)
    kernel = KERNEL_NAMES[seed % 3]
    sp = mb.smooth(f, rule=kernel)
    mus = np.linspace(0.0, 1.0, 9)
    sigmas = (0.003, 0.03, 0.1, 0.3, 1.0, 4.0)
    M, S = np.meshgrid(mus, sigmas, indexing="ij")
    M, S = M.ravel(), S.ravel()
    m, v = sp.stats(Float(M), sigma=Float(S))
    m, v = np.array(m), np.array(v)
    for i, (mu, s) in enumerate(zip(M, S)):
        e1, e2 = _dense_reference(f, float(mu), float(s), kernel)
        assert abs(m[i] - e1) < 1e-3, (seed, mu, s, m[i], e1, str(sp.program))
        assert abs(v[i] - (e2 - e1 * e1)) < 1e-3, (seed, mu, s, v[i], e2 - e1 * e1)


def test_random_functions_are_collapsed():
    collapsed = 0
    for seed in range(12):
        f = _random_function(np.random.default_rng(seed))
        sp = mb.smooth(f)
        collapsed += sp.program.outputs[0] in sp.plan.regions
    assert collapsed >= 8


def test_moments_give_the_plain_value_at_sigma_0_and_reject_other_kernels():
    p = mb.trace(TABLE["smoothstep"][0])
    (r,) = find_regions(p)
    pf = series.build(p, r)
    x = np.array([0.0, 0.3, 0.5, 0.999])
    plain = Float(_smoothstep(0.3, 0.7, _fr(x)))
    m, v = series.moments(pf, KERNELS["gaussian"], Float(x), Float(np.zeros(4)), plain)
    assert np.allclose(np.array(m), np.array(plain)) and not np.any(np.array(v))

    class Odd:
        name = "odd"
    with pytest.raises(ValueError, match="got 'odd' \\(exact form None"):
        series.moments(pf, Odd(), Float(x), Float(x))
    cubic = BSpline("cubic", 3)      # a box spline of order 3: its F_3 is not fitted
    assert not series.supports(cubic)
    with pytest.raises(ValueError, match="order <= 2.*got 'cubic'"):
        series.moments(pf, cubic, Float(x), Float(x))


def test_three_channels_of_one_palette_share_their_members():
    from mi_bandlimit.shaders.paper import _palette

    def f(s):
        return o.vec3(*_palette(s))
    sp = mb.smooth(f)
    roots = set(sp.plan.regions)
    assert roots == set(sp.program.outputs)
    shared = set.intersection(*[set(r.members) for r in sp.plan.regions.values()])
    assert any(sp.program.nodes[m].op == "fract" for m in shared)
    mus = np.linspace(0.0, 6.0, 13)
    for s in (0.02, 0.2, 2.0):
        m, _ = sp.stats(Float(mus), sigma=s)
        for c in range(3):
            ref = [_dense_reference(lambda x: f(x)[c], float(mu), s, "gaussian")[0] for mu in mus]
            assert np.max(np.abs(np.array(m[c]) - ref)) < 1e-3, (s, c)


def test_gradients_reach_the_input_mean():
    import drjit as dr
    sp = mb.smooth(TABLE["smoothstep"][0])
    x = np.array([0.13, 0.31, 0.52, 0.71, 0.9])
    for s in (0.01, 0.05, 0.2):
        mu = Float(x)
        dr.enable_grad(mu)
        m, _ = sp.stats(mu, sigma=s)
        dr.backward(dr.sum(m))
        eps = 1e-3
        fd = (np.array(sp(Float(x + eps), sigma=s)) - np.array(sp(Float(x - eps), sigma=s))) / (2 * eps)
        assert np.allclose(np.array(dr.grad(mu)), fd, atol=2e-2 * max(1.0, np.max(np.abs(fd)))), s


def test_clamped_and_branch_cut_ops_have_break_points():
    p = mb.trace(lambda x: o.asin(1.5 * o.sin(2 * math.pi * o.fract(x))))
    (r,) = find_regions(p)
    want = sorted(t for t in (math.asin(1 / 1.5) / (2 * math.pi),
                              0.5 - math.asin(1 / 1.5) / (2 * math.pi),
                              0.5 + math.asin(1 / 1.5) / (2 * math.pi),
                              1.0 - math.asin(1 / 1.5) / (2 * math.pi)))
    assert breakpoints(p, r) == pytest.approx(want, abs=1e-9)
    p = mb.trace(lambda x: o.atan2(o.sin(2 * math.pi * o.fract(x)), o.cos(2 * math.pi * o.fract(x))))
    (r,) = find_regions(p)
    # the jump of the branch cut at 1/2 (extra edges where h is smooth cost a piece, no accuracy)
    assert min(abs(b - 0.5) for b in breakpoints(p, r)) < 1e-9


def _kernel_ops(sp, n: int = 997) -> int:
    """Dr.Jit operations of one evaluation (means and variances) of a one-input program."""
    import drjit as dr
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()
    out = sp.evaluate([Float(np.linspace(0.0, 40.0, n))], [[Float(np.full(n, 0.3))]])
    dr.eval(*[m for m, _ in out], *[v for _, v in out])
    dr.sync_thread()
    return sum(k.get("operation_count", 0) for k in dr.kernel_history()
               if k.get("type") == dr.KernelType.JIT)


@pytest.mark.parametrize("name", ["triangle", "smoothstep", "sine"])
def test_a_region_costs_at_most_three_times_the_node_rules(name):
    from mi_bandlimit.periodic.family import node_rules_only
    f = TABLE[name][0]
    sp = mb.smooth(f)
    assert sp.plan.regions
    with node_rules_only():
        per_node = mb.smooth(f)
    assert _kernel_ops(sp) <= 3 * _kernel_ops(per_node)
