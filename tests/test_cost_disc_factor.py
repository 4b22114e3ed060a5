"""The disc-factor region's cheap per-packet forms (periodic/disc_factor.py, docs/cost.md): a disc
clear of the footprint (P = 1 or 0 in closed form) and the chord's moment form (small kappa)
against the full chord quadrature, and their branches in the traced kernel."""

from __future__ import annotations

import drjit as dr
import numpy as np

import mi_bandlimit as mb
from conftest import Float
from mi_bandlimit import ops as o
from mi_bandlimit.periodic import disc_factor as DF
from mi_bandlimit.shaders.paper import CELL, _circle_cell


def _red(u, v):
    rho, r0 = _circle_cell(u, v)
    i, j = o.floor(u / CELL), o.floor(v / CELL)
    inside = 0.5 - 0.5 * o.sign(rho - r0 * (0.8 + 0.1 * o.sin(i + j) + 0.1 * o.cos(i - j)))
    return inside * (0.6 + 0.4 * o.sin(u / 10.0)) + inside * (0.5 + 0.5 * o.cos(v / 10.0))


def _factor():
    sp = mb.smooth(_red, rule="gaussian")
    return next(r.data for r in sp.plan.regions.values() if isinstance(r.data, DF.SinusoidFactor))


def _lanes(n=4096, seed=3):
    """Means anywhere in a few cells; round to elongated, correlated footprints of 0.001-0.1 cell."""
    rng = np.random.default_rng(seed)
    mx, my = rng.uniform(-2.0, 2.0, n), rng.uniform(-2.0, 2.0, n)
    s = 10.0 ** rng.uniform(-3.0, -1.0, n)
    ratio, rho = rng.uniform(0.2, 1.0, n), rng.uniform(-0.9, 0.9, n)
    vx, vy = s * s, (ratio * s) ** 2
    return [Float(x.astype(np.float32)) for x in (mx, my, vx, vy, rho * np.sqrt(vx * vy))]


def _both(factor, lanes):
    """(branch forms, full chord form) of disc_sinusoids at ``lanes``; the full form is what the
    unrolled AD path takes (``_group_cell(..., branch=False)``)."""
    fast = DF.disc_sinusoids(factor.disc, factor.group, (1, 2), *lanes, Float)
    saved = DF._group_cell
    DF._group_cell = lambda fit, group, orders, branch=False: saved(fit, group, orders, False)
    try:
        full = DF.disc_sinusoids(factor.disc, factor.group, (1, 2), *lanes, Float)
    finally:
        DF._group_cell = saved
    return [np.array(x, dtype=np.float64) for x in fast], [np.array(x, dtype=np.float64) for x in full]


def test_the_cheap_forms_match_the_full_chord_quadrature():
    factor = _factor()
    lanes = _lanes()
    fast, full = _both(factor, lanes)
    vx, vy = (np.array(x, dtype=np.float64) for x in lanes[2:4])
    small = 2.0 * max(abs(a) for _, _, a, _ in factor.group) * np.sqrt(np.maximum(vx, vy)) <= DF.SMALL_KAPPA
    assert small.mean() > 0.3 and (~small).mean() > 0.1          # both forms are exercised
    # P: the clear form's P(Z crosses the edge) <= 1.5e-8; J_1, J_2: the dropped kappa^4 terms
    # (<= 1.5e-5, 2.4e-4 of M0) and the full form's own 3-node remainder (~1e-4)
    tolerances = [1e-6] + [1e-4, 1e-4, 1e-3, 1e-3] * len(factor.group)
    for a, b, tol in zip(fast, full, tolerances):
        assert np.max(np.abs(a - b)) < tol, (np.max(np.abs(a - b)), tol)


def test_a_disc_clear_of_the_footprint_is_its_closed_form():
    """Means at a disc's centre with footprints far below its radius: P = 1 and J_n the
    sinusoid's characteristic function; means at a cell's corner: 0."""
    factor = _factor()
    n = 64
    s = np.linspace(1e-3, 0.02, n)
    v = Float((s * s).astype(np.float32))
    for where, inside in ((0.5, True), (0.02, False)):
        m = Float(np.full(n, 3.0 + where, dtype=np.float32))
        p, *js = (np.array(x, dtype=np.float64) for x in
                  DF.disc_sinusoids(factor.disc, factor.group, (1,), m, m, v, v, 0.0 * v, Float))
        assert np.allclose(p, 1.0 if inside else 0.0, atol=1e-6)
        for k, (_, axis, alpha, gamma) in enumerate(factor.group):
            theta = alpha * (3.0 + where) + gamma
            j1 = np.exp(1j * theta - 0.5 * alpha ** 2 * s * s) if inside else 0.0 * s
            assert np.allclose(js[2 * k] + 1j * js[2 * k + 1], j1, atol=2e-6)


def test_the_branches_are_in_the_kernel_only_off_the_ad_path():
    """The cheap forms are two more branches per cell (the op count holds every side); under AD
    (the unrolled cells) the cells take the full chord form alone."""
    factor = _factor()
    seen = []
    saved = DF._group_cell

    def spy(fit, group, orders, branch=False):
        seen.append(branch)
        return saved(fit, group, orders, branch)

    def ops(lanes, force_full=False) -> int:
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        dr.kernel_history()
        DF._group_cell = (lambda fit, group, orders, branch=False: saved(fit, group, orders, False)) \
            if force_full else spy
        try:
            dr.eval(DF.disc_sinusoids(factor.disc, factor.group, (1,), *lanes, Float))
        finally:
            DF._group_cell = saved
        return sum(k.get("operation_count", 0) for k in dr.kernel_history()
                   if k.get("type") == dr.KernelType.JIT)

    assert ops(_lanes(64)) > ops(_lanes(64), force_full=True)
    lanes = _lanes(64)
    dr.enable_grad(lanes[0])
    DF._group_cell = spy
    try:                                # traced only: the unrolled AD cells compile slowly
        DF.disc_sinusoids(factor.disc, factor.group, (1,), *lanes, Float)
    finally:
        DF._group_cell = saved
    assert seen == [True, False]
