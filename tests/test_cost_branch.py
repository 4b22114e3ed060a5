"""periodic.branch.choose: a symbolic dr.if_stmt per SIMD packet, identical to a per-lane select
in value, in forward and reverse derivatives, under dr.freeze and for any array sizes; and
``SmoothedProgram.__call__``'s sigma check inside the kernel (no read-back).

No timings here (a loaded CI machine): the packet skip is checked in the kernel's IR (a
``vector.reduce.or`` of the condition guarding each side)."""

from __future__ import annotations

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit.interpreter import kernel_ops
from mi_bandlimit.kernels import KERNELS
from mi_bandlimit.periodic import find_regions, series
from mi_bandlimit.periodic.branch import choose

SIGMAS = np.geomspace(1e-3, 0.6, 16).astype(np.float32)     # straddles the Gaussian switch


def _select(small, local, wide, like=()):
    a, b = local(), wide()
    return tuple(dr.select(small, x, y) for x, y in zip(a, b))


def _step(x):
    return o.select(o.fract(x) < 0.4, 1.0, 0.0)


def _ramp(x):
    return o.select(o.fract(x) < 0.4, o.fract(x), 0.0)


def _fit(fn):
    p = mb.trace(fn)
    (r,) = find_regions(p)
    return series.build(p, r)


def test_choose_runs_one_thunk_for_a_python_bool_and_traces_both_under_a_symbolic_scope():
    calls = []
    assert choose(True, lambda: calls.append("l") or 1.0, lambda: calls.append("w") or 2.0) == 1.0
    assert calls == ["l"]
    scopes = []

    def local():
        scopes.append(dr.flag(dr.JitFlag.SymbolicScope))
        return Float(1.0)

    def wide():
        scopes.append(dr.flag(dr.JitFlag.SymbolicScope))
        return 2.0                                    # a bare number becomes an array
    x = Float(0.1, 0.9)
    out = choose(x < 0.5, local, wide, like=(x,))
    assert scopes == [True, True]
    assert np.allclose(np.array(out), [1.0, 2.0])
    scopes.clear()                                   # inputs not declared: both, selected
    assert np.allclose(np.array(choose(x < 0.5, local, wide)), [1.0, 2.0]) and scopes == [False, False]
    scopes.clear()                                   # derivatives flow: both, selected
    xg = Float(0.1, 0.9)
    dr.enable_grad(xg)
    assert np.allclose(np.array(choose(xg < 0.5, local, wide, like=(xg,))), [1.0, 2.0])
    assert scopes == [False, False]


def test_each_side_is_skipped_by_a_packet_whose_lanes_do_not_need_it():
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        x = dr.arange(Float, 64) * 0.01
        dr.eval(x)
        dr.kernel_history()
        y = choose(x < 0.3, lambda: dr.exp(dr.sin(x)), lambda: dr.cos(x) * 2.0, like=(x,))
        dr.eval(y)
        irs = [k.get("ir", "") for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
        ir = "\n".join(x.getvalue() if hasattr(x, "getvalue") else str(x) for x in irs)
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    if "reduce.or" not in ir and "br i1" not in ir:
        pytest.skip("this Dr.Jit build records no kernel IR")
    assert ir.count("reduce.or") >= 2 and "br i1" in ir


@pytest.mark.parametrize("fn", [_step, _ramp])
def test_moments_equal_the_per_lane_select_at_mixed_sigmas(fn, monkeypatch):
    pf = _fit(fn)
    rng = np.random.default_rng(3)
    mu = Float(rng.uniform(-2.0, 2.0, SIGMAS.size).astype(np.float32))
    var = Float(SIGMAS * SIGMAS)
    m, v = series.moments(pf, KERNELS["gaussian"], mu, var)
    monkeypatch.setattr(series, "choose", _select)
    m_ref, v_ref = series.moments(pf, KERNELS["gaussian"], mu, var)
    assert np.allclose(np.array(m), np.array(m_ref), atol=1e-6)
    assert np.allclose(np.array(v), np.array(v_ref), atol=1e-6)


def _grad(mode: str, choose_fn, monkeypatch):
    monkeypatch.setattr(series, "choose", choose_fn)
    pf = _fit(_ramp)
    mu = Float(np.linspace(-0.7, 0.8, SIGMAS.size).astype(np.float32))
    s = Float(SIGMAS)
    if mode == "reverse":
        dr.enable_grad(mu, s)
        m, v = series.moments(pf, KERNELS["gaussian"], mu * 1.0, s * s)
        dr.backward(m + v)
        return np.array(dr.grad(mu)), np.array(dr.grad(s))
    t = Float(np.zeros(SIGMAS.size, np.float32))     # one direction: d mu = 1, d sigma = sigma / 2
    dr.enable_grad(t)
    m, v = series.moments(pf, KERNELS["gaussian"], mu + t, dr.square(s * (1.0 + 0.5 * t)))
    dr.forward(t, dr.ADFlag.ClearNone)       # m is interior (v reads it): keep its gradient
    return np.array(dr.grad(m)), np.array(dr.grad(v))


@pytest.mark.parametrize("mode", ["forward", "reverse"])
def test_derivatives_through_the_branch_match_the_select(mode, monkeypatch):
    got = _grad(mode, choose, monkeypatch)
    ref = _grad(mode, _select, monkeypatch)
    for a, b in zip(got, ref):
        assert np.all(np.isfinite(a)) and np.abs(a).max() > 0
        assert np.allclose(a, b, rtol=1e-4, atol=1e-4)


def test_frozen_function_replays_the_branch_with_new_sigmas():
    pf = _fit(_step)

    @dr.freeze
    def frozen(mu, var):
        return series.moments(pf, KERNELS["gaussian"], mu, var)
    for scale in (1.0, 0.5, 2.0):
        mu = Float(np.linspace(-1.0, 1.0, SIGMAS.size).astype(np.float32))
        var = Float((SIGMAS * scale) ** 2)
        m, v = frozen(mu, var)
        m_ref, v_ref = series.moments(pf, KERNELS["gaussian"], Float(np.array(mu)), Float(np.array(var)))
        assert np.allclose(np.array(m), np.array(m_ref), atol=1e-6)
        assert np.allclose(np.array(v), np.array(v_ref), atol=1e-6)


@pytest.mark.parametrize("n_mu,n_var", [(1, 1), (1, 16), (16, 1), (16, 16)])
def test_any_sizes_of_means_and_sigmas(n_mu, n_var):
    pf = _fit(_step)
    mu_np = np.linspace(-0.3, 0.6, n_mu).astype(np.float32)
    var_np = (SIGMAS[:n_var] if n_var > 1 else np.float32([0.2])) ** 2
    m, v = series.moments(pf, KERNELS["gaussian"], Float(mu_np), Float(var_np))
    n = max(n_mu, n_var)
    assert dr.width(m) == n and dr.width(v) == n
    for k in range(n):
        mk, vk = series.moments(pf, KERNELS["gaussian"], Float(mu_np[min(k, n_mu - 1)]),
                                Float(var_np[min(k, n_var - 1)]))
        assert abs(m[k] - mk[0]) < 1e-6 and abs(v[k] - vk[0]) < 1e-6


def test_numpy_masks_select_per_lane():
    small = np.array([True, False])
    out = choose(small, lambda: np.array([1.0, 1.0]), lambda: np.array([2.0, 2.0]))
    assert list(np.asarray(out)) == [1.0, 2.0]


def test_call_checks_long_sigma_arrays_in_the_kernel_without_a_read_back():
    """A sigma array longer than HOST_CHECK_LANES (or unevaluated) is not read back: the
    check is in the kernel, one kernel in all, and a bad lane's result is NaN."""
    from mi_bandlimit.inputs import HOST_CHECK_LANES
    g = mb.smooth(lambda x, y: o.sin(x) * y)
    n = 4 * HOST_CHECK_LANES
    x = dr.linspace(Float, 0.0, 1.0, n)
    s = np.full(n, 0.1, np.float32)
    s[7], s[9] = -0.1, np.nan
    sig = Float(s)
    dr.eval(x, sig)
    out, ops = kernel_ops(lambda: g(x, x, sigma=(sig, 0.1)), lambda r: (r,))
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()
        y = g(x, x, sigma=(sig, 0.1))
        launched_before_eval = len(dr.kernel_history())
        dr.eval(y)
        kernels = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    assert launched_before_eval == 0 and len(kernels) == 1
    out = np.array(out)
    assert np.isnan(out[7]) and np.isnan(out[9])
    good = np.delete(out, [7, 9])
    assert np.all(np.isfinite(good))
    ref = np.array(g(x, x, sigma=(Float(np.full(n, 0.1, np.float32)), 0.1)))
    assert np.allclose(good, np.delete(ref, [7, 9]))
    with pytest.raises(ValueError, match=r"sigma of input 'x' has negative or NaN entries"):
        g(x[:4], x[:4], sigma=(Float(s[6:10]), 0.1))


def test_costly_plain_op_is_traced_only_inside_the_guard_branch(monkeypatch):
    """Gabor noise's plain op (a loop over impulses) is what the sigma-0 and NaN guards return;
    under a kernel rule it is traced only inside their branch, and the result is still the
    plain value exactly at sigma 0 and the rule's elsewhere."""
    from mi_bandlimit import primitives as P
    from mi_bandlimit.shaders import noise

    prim = P.get("gabor")
    assert prim.costly_plain
    scopes = []
    plain = prim.plain

    def recording(*a):
        scopes.append(dr.flag(dr.JitFlag.SymbolicScope))
        return plain(*a)
    import dataclasses
    monkeypatch.setitem(P.PRIMITIVES, "gabor", dataclasses.replace(prim, plain=recording))
    g = mb.smooth(lambda u, v: noise.gabor(u, v))
    u = Float(np.linspace(0.0, 40.0, 32).astype(np.float32))
    s = np.full(32, 2.0, np.float32)
    s[::4] = 0.0
    mean = np.array(g(u, u * 0.7, sigma=(Float(s), Float(s))))
    assert scopes and all(scopes)
    want_plain = np.array(plain(u, u * 0.7, *g.program.nodes[g.program.outputs[0]].params))
    assert np.array_equal(mean[::4], want_plain[::4])
    wide = np.array(g(u, u * 0.7, sigma=(Float(np.full(32, 2.0, np.float32)),) * 2))
    keep = s > 0
    assert np.allclose(mean[keep], wide[keep], atol=1e-6) and not np.allclose(mean[keep], want_plain[keep])


@pytest.mark.parametrize("op", ["fract", "floor", "fract_step"])
def test_periodic_op_rules_branch_like_the_per_lane_select(op, monkeypatch):
    """fract, floor and fract_step pick their window (sigma < 1/8) or periodic form per packet:
    the same values as evaluating both and selecting per lane, on sigmas on both sides."""
    from mi_bandlimit.rules import periodic as rp

    fns = {"fract": lambda x: o.fract(x), "floor": lambda x: o.floor(x),
           "fract_step": lambda x: o.select(o.fract(x) < 0.3, 1.0, 0.0)}
    g = mb.smooth(fns[op])
    assert op in {n.op for n in g.program.nodes}
    mu = Float(np.linspace(-1.3, 2.1, SIGMAS.size).astype(np.float32))
    got = g.stats(mu, sigma=(Float(SIGMAS),))
    monkeypatch.setattr(rp, "choose", _select)
    ref = mb.smooth(fns[op]).stats(mu, sigma=(Float(SIGMAS),))
    for a, b in zip(got, ref):
        assert np.allclose(np.array(a), np.array(b), atol=1e-6)
