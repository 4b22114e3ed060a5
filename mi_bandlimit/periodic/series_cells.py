"""The Gaussian local form of a periodic fit per lane, from the piece that holds its mean.

Where a lane's window r +- WINDOW s (:mod:`.series`) meets no piece boundary but the two ends
E_L, E_R of the piece j holding r, and lies within the neighbouring pieces j - 1, j + 1
(cyclically), the local moments of :func:`.series._gauss_local` are

    E h = E p_j(X) + int_{-inf}^{E_L} (p_{j-1} - p_j) N(x; r, s^2) dx
                   + int_{E_R}^{inf} (p_{j+1} - p_j) N(x; r, s^2) dx

(every other piece lies beyond the window, as the full form's far boundaries, whose (phi, Phi)
it takes as (0, step): the shares left out are below phi(WINDOW) ~ 2.7e-10 per unit of h).
With u = x - E_L, v = x - E_R and the three polynomials rewritten in them on the host, each term
is a moment sum with one recursion, I_n = m I_{n-1} + (n - 1) s^2 I_{n-2} (m = r - E):

* the full line, mu_0 = 1, mu_1 = m;
* the left tail int_{-inf}^0 u^n N, K_0 = Phi(w_L), K_1 = m K_0 - s phi(w_L);
* the right tail int_0^inf v^n N, J_0 = 1 - Phi(w_R), J_1 = m' J_0 + s phi(w_R)

(the boundary term s c^{n-1} phi(w) of the truncated recursion vanishes at c = 0 for n >= 2).
The cell's coefficients are picked per lane by N - 1 selects, so a SIMD packet whose lanes sit in
different pieces pays for two normal CDFs and one set of sums per lane, where the full form pays
for every boundary and piece that one of its lanes needs (docs/cost.md, "zigzag, round 9").
The caller branches on :func:`simple` (per SIMD packet) between these sums and the full form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import drjit as dr
import numpy as np

from ..kernels import normal_pdf_cdf
from .branch import choose

MAX_CELLS = 8              # pieces per period (each picked value costs N - 1 selects per lane)
FLOAT32_TOL = 2e-6         # largest float32 error of the sums (x max h^2) for a fit to use them


@dataclass(frozen=True)
class Cells:
    """Per piece j of [0, 1): its ends, the window's limits (the neighbours' far ends) and, for h
    and h^2, the coefficients (P in u, D_L in u, D_R in v), padded to one length."""

    starts: tuple
    ends: tuple
    lower: tuple
    upper: tuple
    mean: tuple
    square: tuple


def _shifted(coef, delta: float) -> np.ndarray:
    """The coefficients of p(u + delta) in u (p's monomials ``coef``)."""
    poly = np.polynomial.Polynomial(np.asarray(coef, np.float64))
    return (poly(np.polynomial.Polynomial([delta, 1.0]))).coef


def _tables(pieces) -> tuple:
    """Per piece j: (P_j, D_L, D_R) in u = x - a_j and v = x - b_j (neighbours cyclic)."""
    n = len(pieces)
    out = []
    for j, p in enumerate(pieces):
        left, right = pieces[j - 1], pieces[(j + 1) % n]
        P = _shifted(p.coef, p.a - p.centre)
        DL = _minus(_shifted(left.coef, left.b - left.centre), P)
        DR = _minus(_shifted(right.coef, right.a - right.centre), _shifted(p.coef, p.b - p.centre))
        out.append((P, DL, DR))
    size = max(len(c) for cell in out for c in cell)
    return tuple(tuple(tuple(float(x) for x in _pad(c, np.zeros(size))) for c in cell) for cell in out)


def _pad(c, other) -> np.ndarray:
    """``c`` padded with zeros to at least the length of ``other``."""
    out = np.zeros(max(len(c), len(other)))
    out[:len(c)] = c
    return out


def _minus(a, b) -> np.ndarray:
    """The coefficients of a - b."""
    return _pad(a, b) - _pad(b, a)


def build(pf) -> Cells | None:
    """The cell tables of a periodic fit (:class:`.series.PeriodicFit`), or None where the fit has
    more than :data:`MAX_CELLS` pieces, pieces on quadrature, or sums that lose float32 accuracy."""
    ps = pf.pieces
    if len(ps) > MAX_CELLS or pf.quadrature or len(pf.pieces_sq) != len(ps):
        return None
    n = len(ps)
    width = [p.b - p.a for p in ps]
    cells = Cells(tuple(p.a for p in ps), tuple(p.b for p in ps),
                  tuple(ps[j].a - width[j - 1] for j in range(n)),
                  tuple(ps[j].b + width[(j + 1) % n] for j in range(n)),
                  _tables(ps), _tables(pf.pieces_sq))
    size = max(1.0, max(float(np.max(np.abs(p.cheb))) * len(p.cheb) for p in ps)) ** 2
    return cells if _float32_error(cells) <= FLOAT32_TOL * size else None


def _pick(masks, values, select):
    """values[j] where the lane is in piece j (``masks[i - 1]``: y >= a_i)."""
    out = values[0]
    if all(v == out for v in values):
        return out
    for m, v in zip(masks, values[1:]):
        out = select(m, v, out)
    return out


def _sums(coefs, m_l, m_r, s, ends, select, masks) -> object:
    """sum_n P_n mu_n(m_l) + D_L,n K_n + D_R,n J_n (module docstring) for the lanes' cells."""
    (phi_l, Phi_l), (phi_r, Phi_r) = ends
    cols = [[_pick(masks, [cell[q][n] for cell in coefs], select) for n in range(len(coefs[0][q]))]
            for q in range(3)]
    s2 = s * s
    acc = cols[0][0] + cols[1][0] * Phi_l + cols[2][0] * (1.0 - Phi_r)
    seqs = [(1.0, m_l), (Phi_l, m_l * Phi_l - s * phi_l), (1.0 - Phi_r, m_r * (1.0 - Phi_r) + s * phi_r)]
    means = (m_l, m_l, m_r)
    for q in range(3):
        top = max((n for n, c in enumerate(cols[q]) if not _zero(c)), default=0)
        prev, cur = seqs[q]
        for n in range(1, top + 1):
            if n >= 2:
                prev, cur = cur, means[q] * cur + ((n - 1) * s2) * prev
            if not _zero(cols[q][n]):
                acc = acc + cols[q][n] * cur
    return acc


def _zero(c) -> bool:
    """Whether a picked coefficient is the constant 0 (its terms are left out)."""
    return isinstance(c, float) and c == 0.0


def _cell(c: Cells, r, select, floor) -> tuple:
    """(k0, masks): r's period floor(r) and the masks y >= a_i, y = r - k0, that pick its piece."""
    k0 = floor(r)
    y = r - k0
    return k0, [y >= a for a in c.starts[1:]]


def simple(cells: list, r, s, select, floor, window: float):
    """The lanes where the window r +- ``window`` s lies within the neighbours of r's piece for
    every fit of ``cells``: there :func:`moments` equals the full local form."""
    out = True
    for c in {(c.starts, c.lower, c.upper): c for c in cells}.values():
        k0, masks = _cell(c, r, select, floor)
        ok = (r - window * s > k0 + _pick(masks, c.lower, select)) & \
             (r + window * s < k0 + _pick(masks, c.upper, select))
        out = ok if out is True else out & ok
    return out


def moments(cells: list, r, s, pdf_cdf, select, floor) -> list:
    """[(E h, E h^2) per fit of ``cells``] at mean r in [-1/2, 1/2] and sd s (``pdf_cdf``: (phi, Phi)
    of the standard normal), right on the lanes of :func:`simple`; fits with equal piece ends share
    the two CDFs."""
    shared, out = {}, []
    for c in cells:
        key = (c.starts, c.ends)
        if key not in shared:
            k0, masks = _cell(c, r, select, floor)
            m_l, m_r = r - (k0 + _pick(masks, c.starts, select)), r - (k0 + _pick(masks, c.ends, select))
            inv_s = 1.0 / _at_least(s, 1e-30)
            shared[key] = (masks, m_l, m_r, (pdf_cdf(-m_l * inv_s), pdf_cdf(-m_r * inv_s)))
        masks, m_l, m_r, ends = shared[key]
        out.append((_sums(c.mean, m_l, m_r, s, ends, select, masks),
                    _sums(c.square, m_l, m_r, s, ends, select, masks)))
    return out


def _at_least(x, lo: float):
    """max(x, lo) on NumPy or Dr.Jit arrays."""
    if isinstance(x, np.ndarray):
        return np.maximum(x, x.dtype.type(lo))
    return dr.maximum(x, lo)


_TABLES: dict = {}


def of(pf) -> Cells | None:
    """:func:`build` of ``pf``, once per fit."""
    if id(pf) not in _TABLES:
        _TABLES[id(pf)] = (pf, build(pf))
    return _TABLES[id(pf)][1]


def branch(pfs: list, r, s, full: Callable, window: float, s_max: float) -> tuple:
    """The flat local moments (E h, E h^2 per fit) of ``pfs`` at r, s: :func:`moments` on a SIMD
    packet whose lanes are all :func:`simple` with s < ``s_max``, ``full()`` on the others and
    wherever a fit has no tables (:func:`.branch.choose`)."""
    tables = [of(pf) for pf in pfs]
    if any(t is None for t in tables) or not dr.is_jit_v(r):
        return full()
    return choose(simple(tables, r, s, dr.select, dr.floor, window) & (s < s_max),
                  lambda: tuple(v for m in moments(tables, r, s, normal_pdf_cdf, dr.select, dr.floor) for v in m),
                  full, like=(r, s))


def _float32_error(cells: Cells) -> float:
    """Largest |float32 - float64| of the sums over r in [-1/2, 1/2], s in [1e-4, 0.08]."""
    r = np.linspace(-0.5, 0.5, 81)[:, None]
    s = np.geomspace(1e-4, 0.08, 14)[None, :]
    r, s = np.broadcast_arrays(r, s)
    got = []
    for dtype in (np.float32, np.float64):
        rr, ss = r.astype(dtype), s.astype(dtype)

        def pdf_cdf(w, dtype=dtype):
            w64 = np.asarray(w, np.float64)
            phi = np.exp(-0.5 * w64 * w64) / math.sqrt(2.0 * math.pi)
            Phi = 0.5 * np.vectorize(math.erfc)(-w64 / math.sqrt(2.0))
            return phi.astype(dtype), Phi.astype(dtype)

        def select(m, a, b, dtype=dtype):
            return np.where(m, a, b).astype(dtype)
        with np.errstate(all="ignore"):
            vals = moments([cells], rr, ss, pdf_cdf, select, np.floor)
        got.append([np.asarray(v, np.float64) for v in vals[0]])
    err = max(float(np.max(np.abs(a - b))) for a, b in zip(*got))
    return err if math.isfinite(err) else math.inf
