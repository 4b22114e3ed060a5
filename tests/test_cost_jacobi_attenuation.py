"""The Jacobi-Anger series' attenuations by recurrences (periodic/jacobi_attenuation.py): equal
to one exponential per term where its range condition holds (float64 and float32, strongly
correlated X and Y included), wrong where it does not, and the series unchanged (no timing)."""

from __future__ import annotations

from types import SimpleNamespace

import drjit as dr
import numpy as np
import pytest
from drjit.llvm.ad import Float, Float64

import mi_bandlimit as mb
from mi_bandlimit.periodic import jacobi, jacobi_attenuation as JA
from conftest import kernel_ir
from test_jacobi_phase import _colour, _groups

TERMS = [(k, n) for k in range(1, 11) for n in range(-6, 7) if (k + n) % 3]     # gaps, as fits have


def _fit(terms=TERMS, g=1.0):
    phase = SimpleNamespace(xs=(0,), y=1, g=g)
    return SimpleNamespace(phase=phase, kmax=max(k for k, _ in terms),
                           terms=[(k, n, 0.0, 0.0, 0.0, 0.0) for k, n in terms])


def _lanes(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    sx = np.exp(rng.uniform(np.log(0.01), np.log(3.0), n))
    sy = np.exp(rng.uniform(np.log(0.01), np.log(6.0), n))
    rho = np.where(rng.uniform(size=n) < 0.5, rng.uniform(-0.999, 0.999, n), rng.choice([-1, 1], n) * 0.9999)
    return sx * sx, sy * sy, rho * sx * sy


def _direct(k, n, vx, vy, cxy, g=1.0):
    P, Q, R = (2 * np.pi) ** 2 * vx, 4 * np.pi * g * cxy, g * g * vy
    return np.exp(-0.5 * (k * k * P + k * n * Q + n * n * R))


@pytest.mark.parametrize("F", [Float64, Float])
def test_table_equals_one_exponential_per_term_in_range(F):
    """Against float64: within 1e-10 in float64; in float32 within twice the error of one float32
    exponential of the term's float32 exponent (what the series computes without the table)
    plus 5e-6 (the rounding of e^{-R/2} taken n^2 times)."""
    vx, vy, cxy = _lanes()
    jf = _fit()
    tab = JA.table([jf], F(vx), F(vy), F(cxy))
    ok = np.array(JA.in_range([jf], F(vx), F(vy), F(cxy)), bool)
    assert 0.2 < ok.mean() < 0.9
    base = (jf.phase.xs, jf.phase.y, jf.phase.g)
    assert {(base, "att", k, n) for k, n in TERMS} <= set(tab)      # rows filled through the gaps
    P, Q, R = JA._pqr(1.0, F(vx), F(vy), F(cxy))
    for k, n in TERMS:
        want = _direct(k, n, vx, vy, cxy)
        got = np.array(tab[(base, "att", k, n)], np.float64)
        one = np.array(dr.exp(-0.5 * (k * k * P + (k * n) * Q + (n * n) * R)), np.float64)
        tol = 1e-10 if F is Float64 else 2.0 * np.max(np.abs(one - want)[ok]) + 5e-6
        assert np.max(np.abs(got - want)[ok]) <= tol, (k, n)


def test_out_of_range_the_recurrence_loses_the_ridge():
    """X and Y nearly collinear and wide: a(k, 0) underflows while a(k, n) near n = -k Q / 2R
    is of order one, which is why :func:`in_range` sends such lanes to one exponential per term."""
    vx, vy = np.array([0.25]), np.array([(2 * np.pi * 0.5) ** 2])
    cxy = -0.99999 * np.sqrt(vx * vy)                # ridge at n = k
    jf = _fit([(10, 10)])
    tab = JA.table([jf], Float(vx), Float(vy), Float(cxy))             # float32
    assert _direct(10, 10, vx, vy, cxy)[0] > 0.1
    got = float(np.array(tab[(jf.phase.xs, jf.phase.y, jf.phase.g), "att", 10, 10])[0])
    assert not abs(got - _direct(10, 10, vx, vy, cxy)[0]) <= 0.1        # 0, or NaN (0 times inf)
    assert not bool(np.array(JA.in_range([jf], Float(vx), Float(vy), Float(cxy)))[0])


def test_zigzag_group_moments_unchanged_by_the_recurrence(monkeypatch):
    """The colour group's series (both regions) with and without the recurrences, float32."""
    sp = mb.smooth(_colour)
    jfs = [jf for _, jf in _groups(sp)[0]]
    vx, vy, cxy = _lanes(seed=1)
    rng = np.random.default_rng(2)
    mx, my = Float(rng.uniform(0, 12, vx.size)), Float(rng.uniform(0, 7, vx.size))
    args = (mx, my, Float(np.maximum(vx, 0.05)), Float(vy), Float(cxy))
    now = jacobi.group_moments(jfs, [0.0, 0.0], *args)
    monkeypatch.setattr(JA, "CAP", -1.0)             # every lane one exponential per term
    before = jacobi.group_moments(jfs, [0.0, 0.0], *args)
    for a, b in zip(now, before):
        for x, y in zip(a, b):
            assert np.max(np.abs(np.array(x, np.float64) - np.array(y, np.float64))) <= 2e-6


def _sized(terms=TERMS):
    """The test fit with coefficients of the size of zigzag's (|c_k J_n| ~ 0.3 / k)."""
    jf = _fit(terms)
    jf.terms = [(k, n, 0.3 / k, 0.1 / k, 0.2 / k, -0.05) for k, n, *_ in jf.terms]
    return jf


@pytest.mark.parametrize("F", [Float64, Float])
def test_rows_equal_one_exponential_per_term_on_every_lane(F):
    """:func:`rows` on every lane (in range or not): against float64 within the rows' bound
    (ROW_TOL over a left-out row's coefficients) in float64; in float32 within twice the error of
    one float32 exponential per term plus 5e-6, as the table."""
    vx, vy, cxy = _lanes(n=8000, seed=3)
    jf = _sized()
    tab = JA.rows([jf], F(vx), F(vy), F(cxy))
    base = (jf.phase.xs, jf.phase.y, jf.phase.g)
    P, Q, R = JA._pqr(1.0, F(vx), F(vy), F(cxy))
    row_size = {k: sum(np.hypot(a, b) for kk, _, a, b, _, _ in jf.terms if kk == k) for k, _ in TERMS}
    for k, n in TERMS:
        want = _direct(k, n, vx, vy, cxy)
        got = np.array(tab[(base, "att", k, n)], np.float64)
        one = np.array(dr.exp(-0.5 * (k * k * P + (k * n) * Q + (n * n) * R)), np.float64)
        bound = JA.ROW_TOL / row_size[k] * 1.01
        tol = bound if F is Float64 else 2.0 * np.max(np.abs(one - want)) + 5e-6 + bound
        assert np.max(np.abs(got - want)) <= tol, (k, n)


def test_a_left_out_row_is_below_its_bound_and_the_bound_leaves_rows_out():
    """Where :func:`row_negligible` holds, the row's terms (float64) sum below ROW_TOL; on
    collinear wide lanes it holds for some rows and not others (the ridge is not small)."""
    vx, vy, cxy = _lanes(n=8000, seed=4)
    jf = _sized()
    P, Q, R = JA._pqr(1.0, Float(vx), Float(vy), Float(cxy))
    spans = JA._row_spans([jf])
    left_out = 0
    for k, (lo, hi, size) in spans.items():
        neg = np.array(JA.row_negligible(k, size, P, Q, R), bool)
        total = sum(np.hypot(a, b) * _direct(k, n, vx, vy, cxy) for kk, n, a, b, _, _ in jf.terms if kk == k)
        assert np.all(total[neg] < JA.ROW_TOL)
        left_out += neg.sum()
    assert 0.1 * len(spans) * vx.size < left_out < 0.9 * len(spans) * vx.size


def test_rows_keep_the_ridge_that_the_table_loses():
    """The case of :func:`test_out_of_range_the_recurrence_loses_the_ridge`: a(10, 10) of order one
    where a(10, 0) underflows; the rows give it within float32 rounding of one exponential."""
    vx, vy = np.array([0.25]), np.array([(2 * np.pi * 0.5) ** 2])
    cxy = -0.99999 * np.sqrt(vx * vy)
    jf = _sized([(10, n) for n in range(0, 11)])
    tab = JA.rows([jf], Float(vx), Float(vy), Float(cxy))
    got = float(np.array(tab[(jf.phase.xs, jf.phase.y, jf.phase.g), "att", 10, 10])[0])
    want = _direct(10, 10, vx, vy, cxy)[0]
    assert want > 0.1 and abs(got - want) <= 1e-4 * want


def test_each_row_is_a_branch():
    """Each row of :func:`rows` sits behind packet-wide reductions (left out / recurrence / one
    exponential per term) in the kernel's IR: two per row."""
    vx, vy, cxy = _lanes(n=64, seed=5)
    jf = _sized()
    args = [Float(x) for x in (vx, vy, cxy)]
    dr.eval(*args)
    ir = kernel_ir(lambda: list(JA.rows([jf], *args).values()))
    if not ir:
        pytest.skip("this Dr.Jit build records no kernel IR")
    assert ir.count("vector.reduce.or") >= 2 * len(JA._row_spans([jf]))
