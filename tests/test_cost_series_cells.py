"""The Gaussian local form per lane from its own piece (periodic/series_cells.py): equal to the full
local form where the window meets only the lane's own piece ends, wrong elsewhere (which is why
the caller branches), the group's moments unchanged with it, and its branch in the kernel."""

from __future__ import annotations

import math

import drjit as dr
import numpy as np
import pytest

from conftest import Float, kernel_ir
from mi_bandlimit.kernels import KERNELS, normal_pdf_cdf
from mi_bandlimit.periodic import series, series_cells
from test_cost_series import _zigzag_like

GAUSS = KERNELS["gaussian"]


def _mask():
    """zigzag's m refitted on the slow phase: H(sin 4 pi x), four constant pieces."""
    return series.build_function(lambda x: (np.mod(x, 0.5) < 0.25) * 1.0, [0.0, 0.25, 0.5, 0.75, 1.0])


def _lanes(n=20000, seed=7):
    rng = np.random.default_rng(seed)
    r = rng.uniform(-0.5, 0.5, n)
    r[: n // 4] = rng.choice([-0.5, -0.25, 0.0, 0.25, 0.5], n // 4) + rng.choice([0.0, 1e-6, -1e-6], n // 4)
    s = np.exp(rng.uniform(np.log(1e-5), np.log(series.S0_GAUSS), n))
    return r, s


def _exact(pf, r, s):
    """float64 (E h, E h^2): every piece over the wraps -2..1 by its truncated-moment recursion."""
    erf = np.vectorize(math.erf)
    out = []
    for pieces in (pf.pieces, pf.pieces_sq):
        acc = np.zeros_like(r)
        for k in (-2.0, -1.0, 0.0, 1.0):
            for p in pieces:
                ends = []
                for x in (k + p.a, k + p.b):
                    z = (x - r) / s
                    ends.append((np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi), 0.5 + 0.5 * erf(z / math.sqrt(2))))
                acc = acc + series._piece_moments(p, p, r - (k + p.centre), s, ends)[0]
        out.append(acc)
    return out


@pytest.mark.parametrize("make", [_zigzag_like, _mask])
def test_the_cells_equal_the_exact_local_moments_where_simple(make):
    """On the lanes of ``simple`` (float32): E h and E h^2 within 1e-6 of float64 (a quarter of the
    lanes on or next to a jump); on the other lanes the per-cell sums miss a piece (> 1e-4)."""
    pf = make()
    cells = series_cells.build(pf)
    assert cells is not None
    r, s = _lanes()
    rr, ss = Float(r.astype(np.float32)), Float(s.astype(np.float32))
    ok = np.array(series_cells.simple([cells], rr, ss, dr.select, dr.floor, series.WINDOW), bool)
    got = [np.array(v, np.float64) for v in series_cells.moments([cells], rr, ss, normal_pdf_cdf, dr.select,
                                                                 dr.floor)[0]]
    want = _exact(pf, np.array(rr, np.float64), np.array(ss, np.float64))
    assert 0.5 < ok.mean() < 0.99
    for g, w in zip(got, want):
        assert np.max(np.abs(g - w)[ok]) <= 1e-6
    assert max(np.max(np.abs(g - w)[~ok]) for g, w in zip(got, want)) > 1e-4


def test_simple_is_the_window_within_the_neighbours():
    """``simple`` against its definition in float64: r +- WINDOW s inside (a_{j-1}, b_{j+1}) of the
    piece j holding r (cyclically)."""
    pf = _zigzag_like()
    cells = series_cells.build(pf)
    r, s = _lanes(seed=8)
    rr, ss = Float(r.astype(np.float32)), Float(s.astype(np.float32))
    got = np.array(series_cells.simple([cells], rr, ss, dr.select, dr.floor, series.WINDOW), bool)
    r32, s32 = np.array(rr, np.float64), np.array(ss, np.float64)
    j = np.floor((r32 - np.floor(r32)) * 4.0)
    lo = np.floor(r32) + j / 4.0
    want = (r32 - series.WINDOW * s32 > lo - 0.25) & (r32 + series.WINDOW * s32 < lo + 0.5)
    edge = ((np.abs(r32 - series.WINDOW * s32 - (lo - 0.25)) < 1e-6)
            | (np.abs(r32 + series.WINDOW * s32 - (lo + 0.5)) < 1e-6))
    assert np.array_equal(got[~edge], want[~edge])


def test_group_moments_with_cells_equal_the_full_form():
    """series.group_moments with ``cells`` (the per-packet branch to the cells) against without,
    both fits of zigzag's group, lanes on both sides of the switch: within 1e-6."""
    pfs = [_mask(), _zigzag_like()]
    rng = np.random.default_rng(9)
    n = 20000
    mean = Float(rng.uniform(-3.0, 3.0, n).astype(np.float32))
    var = Float((np.exp(rng.uniform(np.log(1e-5), np.log(0.12), n)) ** 2).astype(np.float32))
    with_cells = series.group_moments(pfs, GAUSS, mean, var, cells=True)
    without = series.group_moments(pfs, GAUSS, mean, var)
    for a, b in zip(with_cells, without):
        for x, y in zip(a, b):
            assert np.max(np.abs(np.array(x, np.float64) - np.array(y, np.float64))) <= 1e-6


def test_a_fit_the_cells_cannot_take():
    """No tables for a fit with more than MAX_CELLS pieces or with pieces on quadrature."""
    edges = list(np.linspace(0.0, 1.0, series_cells.MAX_CELLS + 2))
    many = series.build_function(lambda x: np.floor(np.mod(x, 1.0) * (len(edges) - 1)) % 2, edges)
    assert len(many.pieces) > series_cells.MAX_CELLS and series_cells.build(many) is None
    pf = _zigzag_like()
    pf.quadrature = frozenset({0})
    assert series_cells.build(pf) is None


def test_the_cells_are_a_branch_of_their_own():
    """With ``cells`` the local form adds a packet-wide reduction (the branch to the cells) to the
    kernel's IR."""
    pfs = [_mask(), _zigzag_like()]
    mean = dr.arange(Float, 64) * 0.013 - 0.4
    var = dr.arange(Float, 64) * 1e-5 + 1e-6
    dr.eval(mean, var)
    counts = [kernel_ir(lambda cells=cells: [v for o in series.group_moments(pfs, GAUSS, mean, var, cells=cells)
                                             for v in o]).count("reduce.or") for cells in (False, True)]
    if not counts[0]:
        pytest.skip("this Dr.Jit build records no kernel IR")
    assert counts[1] > counts[0]
