"""The perturbed phase's local form as a Gaussian mixture over Y (periodic/jacobi_mixture.py):
against the float64 reference of tests/test_jacobi.py where X's spread is small and sin is not
linear over Y's (zigzag's middle distance on the plane)."""

from __future__ import annotations

import numpy as np
import pytest

from mi_bandlimit.periodic import jacobi_mixture
from test_jacobi import TWO_PI, H, _fn, _reference, _smoothed


def _errors(name, alpha, beta, sx_periods, sy, rho, seed=11):
    h, h_np, breaks = H[name]
    rng = np.random.default_rng(seed)
    mx, my = rng.uniform(0, 3, 4), rng.uniform(0, 7, 4)
    sx, syy = sx_periods / alpha + 0 * mx, sy + 0 * my
    _, mean, var = _smoothed(_fn(h, alpha, beta), mx, my, sx, syy, rho)
    ref = [_reference(h_np, breaks, alpha, beta, mx[i], my[i], sx[i], syy[i], rho) for i in range(4)]
    return (max(abs(mean[i] - e1) for i, (e1, _) in enumerate(ref)),
            max(abs(var[i] - (e2 - e1 * e1)) for i, (e1, e2) in enumerate(ref)))


@pytest.mark.parametrize("name,alpha,beta,rho", [("square", 1.0 / TWO_PI, 0.8 / TWO_PI, 0.0),
                                                 ("ramp", 1.0, 0.25, 0.6)])
def test_mixture_beats_the_single_gaussian_where_sin_is_curved(name, alpha, beta, rho, monkeypatch):
    """sd(alpha X) 0.05 period, sd(Y) 0.5 rad: the mixture within 6e-3 (mean) and 5e-3 (var);
    the single Gaussian of x's exact moments (gate off) off by more than 5e-3 in the mean and
    by at least 1 / 0.35 times the mixture's."""
    mixed = _errors(name, alpha, beta, 0.05, 0.5, rho)
    monkeypatch.setattr(jacobi_mixture, "GATE", 1e9)
    single = _errors(name, alpha, beta, 0.05, 0.5, rho)
    assert mixed[0] < 6e-3 and mixed[1] < 5e-3, mixed
    assert single[0] > 0.005 and mixed[0] < 0.35 * single[0], (single, mixed)


def test_below_the_gate_the_single_form_runs_alone():
    """g sd(Y) under the gate: the mixture is not evaluated (equal to the gate-off result)."""
    h, _, _ = H["square"]
    fn = _fn(h, 1.0 / TWO_PI, 0.8 / TWO_PI)
    mx, my = np.linspace(0.1, 3.0, 5), np.linspace(0.2, 6.0, 5)
    sy = 0.5 * jacobi_mixture.GATE + 0 * my
    a = _smoothed(fn, mx, my, 0.02 * TWO_PI + 0 * mx, sy, 0.3)[1:]
    old, jacobi_mixture.GATE = jacobi_mixture.GATE, 1e9
    try:
        b = _smoothed(fn, mx, my, 0.02 * TWO_PI + 0 * mx, sy, 0.3)[1:]
    finally:
        jacobi_mixture.GATE = old
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_the_nodes_angles_by_addition_equal_their_own():
    """The nodes' (e^{-g^2 vY_t / 2}, sin, cos of g (mY + t_j spread) + d) from one exponential
    and the angle additions: against float64 within twice the error of each node's own float32
    sincos plus 1e-6 (mY up to 100 rad, spreads up to 3 rad)."""
    from types import SimpleNamespace

    import drjit as dr

    from conftest import Float
    rng = np.random.default_rng(3)
    n = 5000
    my, vy_t, spread = rng.uniform(-100, 100, n), rng.uniform(0, 4, n), rng.uniform(0, 3, n)
    ph = SimpleNamespace(g=1.3, d=0.4)
    nodes = jacobi_mixture._node_trig(ph, Float(my), Float(vy_t), Float(spread))
    assert len(nodes) == jacobi_mixture.NODES
    for t, (e1, s, c) in zip(jacobi_mixture._T, nodes):
        angle = ph.g * (np.array(Float(my), np.float64) + float(t) * np.array(Float(spread), np.float64)) + ph.d
        np.testing.assert_allclose(np.array(e1, np.float64), np.exp(-0.5 * ph.g ** 2 * vy_t), rtol=1e-6)
        own = dr.sincos(ph.g * (Float(my) + float(t) * Float(spread)) + ph.d)
        for got, direct, want in ((s, own[0], np.sin(angle)), (c, own[1], np.cos(angle))):
            err = np.max(np.abs(np.array(direct, np.float64) - want))
            assert np.max(np.abs(np.array(got, np.float64) - want)) <= 2.0 * err + 1e-6


def test_shared_angles_leave_the_group_moments_and_cut_ops(monkeypatch):
    """zigzag's colour group with the shared angles and exponential against every node computing
    its own: moments within 1e-5 (lanes on the mixture; float32 angles), fewer kernel ops."""
    import drjit as dr

    import mi_bandlimit as mb
    from conftest import Float
    from mi_bandlimit.interpreter import kernel_ops
    from mi_bandlimit.periodic import jacobi
    from test_jacobi_phase import _colour, _groups
    jfs = [jf for _, jf in _groups(mb.smooth(_colour))[0]]
    rng = np.random.default_rng(4)
    n = 4000
    sx, sy = np.exp(rng.uniform(np.log(1e-3), np.log(0.03), n)), rng.uniform(0.2, 3.0, n)
    rho = rng.uniform(-0.9, 0.9, n)

    def run():
        mx, my = Float(rng.uniform(0, 12, n)), Float(rng.uniform(0, 7, n))
        args = (mx, my, Float(sx * sx), Float(sy * sy), Float(rho * sx * sy))
        dr.eval(*args)
        return kernel_ops(lambda: jacobi.group_moments(jfs, [0.0, 0.0], *args),
                          lambda out: [v for o in out for v in o])
    state = rng.bit_generator.state
    (now, ops_now) = run()
    rng.bit_generator.state = state
    monkeypatch.setattr(jacobi_mixture, "_node_trig",
                        lambda ph, my, vy_t, spread, angle=None: [None] * len(jacobi_mixture._T))
    monkeypatch.setattr(jacobi_mixture, "group_local", lambda *a, _g=jacobi_mixture.group_local, **k:
                        _g(*a[:10], angles=None))
    (before, ops_before) = run()
    for a, b in zip(now, before):
        for x, y in zip(a, b):
            assert np.max(np.abs(np.array(x, np.float64) - np.array(y, np.float64))) <= 1e-5
    assert ops_now < ops_before
