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
