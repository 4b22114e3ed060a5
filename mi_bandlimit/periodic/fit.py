"""Host-side analysis of a periodic region h(x), period 1: break points, piecewise polynomials,
Fourier coefficients and periodic antiderivatives (float64, once when the program is built).

* Break points: for each member op that is piecewise (step, sign, abs, clamp, min/max, floor,
  fract, the square wave) or singular (sqrt, log, div, fractional pow, tan), the x in [0, 1)
  where its operand crosses the op's threshold: sign changes (or floor changes) on a grid of
  :data:`GRID` points, refined by bisection to float64 precision.
* Between break points h is smooth: each piece is interpolated at Chebyshev points with the
  lowest degree <= :data:`MAX_DEGREE` whose error is below :data:`FIT_TOL` on a check grid,
  halving the piece where none is; coefficients are monomials in t = x - centre.
* c_k = int_0^1 h(x) exp(-2 pi i k x) dx by Gauss-Legendre on every piece (exact up to
  float64 for smooth pieces), the same for h^2.
* Q(y) = int_0^y h, Q2(y) = int_0^y Q: piecewise polynomials of the fit (box / tent route,
  supplement eqs. 17-21: F_p and F_p2 of the periodic-function formulas).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as npoly

from .. import primitives as P
from ..ir import Program
from .regions import Region

GRID = 4096
MAX_DEGREE = 12
FIT_TOL = 2e-7
MIN_WIDTH = 1.0 / 8192
MAX_PIECES = 128
HALVE_DEGREE = 6            # pieces wider than 1/2 that need a higher degree are halved
FOURIER_TOL = 1e-7
_GL32 = np.polynomial.legendre.leggauss(32)


class FitError(ValueError):
    """The region's function could not be fitted by few enough polynomial pieces."""


def evaluator(program: Program, region: Region):
    """h(x) on a float64 numpy array x: the region's members evaluated by their plain ops."""
    from drjit.llvm import Float64

    def values(x: np.ndarray) -> dict:
        xs = Float64(np.asarray(x, dtype=np.float64))
        vals: dict = {}
        for m in region.members:
            n = program.nodes[m]
            if m in region.leaves:
                slope, offset = region.leaves[m]
                args = [xs * slope + offset]
            else:
                args = [vals[a] if a in vals else program.nodes[a].value for a in n.args]
            vals[m] = P.get(n.op).plain(*args, *n.params)
        return vals

    def h(x: np.ndarray) -> np.ndarray:
        v = values(x)[region.root]
        return np.asarray(v, dtype=np.float64) * np.ones(len(x))

    return h, values


def _sign0(a, p):
    return np.sign(a[0])


# op -> (operand values, params) -> a piecewise-constant "event" whose changes are the op's
# jumps, kinks or singularities (roots of the operand at the op's thresholds)
EVENTS = {
    "heaviside": _sign0, "sign": _sign0, "abs": _sign0, "sqrt": _sign0, "log": _sign0,
    "pow": lambda a, p: (np.zeros_like(a[0]) if float(p[0]).is_integer() and p[0] >= 0
                         else np.sign(a[0])),
    "div": lambda a, p: np.sign(a[1]),
    "tan": lambda a, p: np.floor(a[0] / math.pi + 0.5),
    "clamp": lambda a, p: np.sign(a[0] - p[0]) + 3.0 * np.sign(a[0] - p[1]),
    "smoothstep": lambda a, p: np.sign(a[0] - p[0]) + 3.0 * np.sign(a[0] - p[1]),
    "min": lambda a, p: np.sign(a[0] - a[1]),
    "max": lambda a, p: np.sign(a[0] - a[1]),
    "floor": lambda a, p: np.floor(a[0]),
    "fract": lambda a, p: np.floor(a[0]),
    "fract_step": lambda a, p: np.floor(a[0]) + 0.5 * np.floor(a[0] - p[0]),
    "select": lambda a, p: np.sign(a[0] - 0.5),
    "asin": lambda a, p: np.sign(a[0] - 1.0) + 3.0 * np.sign(a[0] + 1.0),   # argument clamped
    "acos": lambda a, p: np.sign(a[0] - 1.0) + 3.0 * np.sign(a[0] + 1.0),
    "atan2": lambda a, p: np.sign(a[0]) * (a[1] < 0.0),                     # the branch cut
}


def _events(program: Program, region: Region, vals: dict, x) -> list[np.ndarray]:
    """The :data:`EVENTS` of every piecewise / singular member on the points x."""
    ev = []
    for m in region.members:
        n = program.nodes[m]
        rule = EVENTS.get(n.op)
        if rule is None:
            continue
        if m in region.leaves:
            slope, offset = region.leaves[m]
            a = [np.asarray(x, dtype=np.float64) * slope + offset]
        else:
            a = [np.asarray(vals[j], dtype=np.float64) * np.ones(len(x)) if j in vals
                 else np.full(len(x), program.nodes[j].value) for j in n.args]
        ev.append(rule(a, n.params))
    return ev


def breakpoints(program: Program, region: Region, x_lo: float = 0.0,
                x_hi: float = 1.0) -> list[float]:
    """Sorted x in (x_lo, x_hi) where a member op of the region jumps, has a kink or is singular
    (events changing between the GRID + 1 points of [x_lo, x_hi]: two changes in one cell are missed,
    which :func:`pieces` catches by searching a piece that fits badly again, on a finer grid)."""
    _, values = evaluator(program, region)
    x = np.linspace(x_lo, x_hi, GRID + 1)
    ev = _events(program, region, values(x), x)
    out = []
    for k, e in enumerate(ev):
        idx = np.nonzero(e[1:] != e[:-1])[0]
        if len(idx) == 0:
            continue
        lo, hi = x[idx].copy(), x[idx + 1].copy()
        e_lo = e[idx]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            em = _events(program, region, values(mid), mid)[k]
            same = em == e_lo
            lo = np.where(same, mid, lo)
            hi = np.where(same, hi, mid)
        out.extend(0.5 * (lo + hi))
    pts = sorted(p for p in out if x_lo + 1e-12 < p < x_hi - 1e-12)
    merged: list[float] = []
    for p in pts:
        if not merged or p - merged[-1] > 1e-7:     # one break found by two events
            merged.append(p)
    return [float(p) for p in merged]


@dataclass(frozen=True)
class Piece:
    """h on [a, b): sum_n coef[n] t^n, t = x - centre (monomials) = sum_n cheb[n] T_n(t / half)."""

    a: float
    b: float
    centre: float
    coef: tuple[float, ...]
    cheb: tuple[float, ...] = ()

    @property
    def half(self) -> float:
        return 0.5 * (self.b - self.a)


def _cheb_fit(h, a: float, b: float) -> tuple | None:
    """(monomials in x - centre, Chebyshev coefficients in (x - centre) / half) of the
    lowest-degree Chebyshev interpolant within FIT_TOL of h on [a, b], or None."""
    c = 0.5 * (a + b)
    half = 0.5 * (b - a)
    check = c + half * np.cos(np.linspace(0.02, math.pi - 0.02, 97))
    hc = h(check)
    scale = max(1.0, float(np.max(np.abs(hc))))
    for deg in range(MAX_DEGREE + 1):
        k = np.arange(deg + 1)
        xi = np.cos((2 * k + 1) * math.pi / (2 * deg + 2))
        ys = h(c + half * xi)
        cheb = np.polynomial.chebyshev.chebfit(xi, ys, deg)
        mono = np.polynomial.chebyshev.cheb2poly(cheb)
        mono = mono / half ** np.arange(deg + 1)     # in t = x - c instead of (x - c) / half
        if np.max(np.abs(npoly.polyval(check - c, mono) - hc)) <= FIT_TOL * scale:
            return _clean(mono, half), _clean(cheb, 1.0)
    return None


def pieces(h, edges: list[float], find_breaks=None) -> list[Piece]:
    """Polynomial pieces of h between consecutive edges (halving pieces that fit badly, and
    wide pieces of high degree). ``find_breaks(a, b)``: break points inside a narrow piece that
    fits badly (a finer search), split at before it is halved."""
    out: list[Piece] = []
    todo = list(zip(edges[:-1], edges[1:]))
    searched: set = set()
    while todo:
        a, b = todo.pop(0)
        fitted = _cheb_fit(h, a, b)
        if fitted is not None and len(fitted[0]) > HALVE_DEGREE and b - a > 0.5:
            fitted = None                  # high degree on a wide piece: halve (conditioning)
        if fitted is None:
            inner = []
            if find_breaks is not None and b - a < 1.0 / 64 and (a, b) not in searched:
                searched.add((a, b))
                inner = [t for t in find_breaks(a, b) if a + 1e-9 < t < b - 1e-9]
            if inner:
                e = [a, *inner, b]
                todo[:0] = list(zip(e[:-1], e[1:]))
                searched.update(zip(e[:-1], e[1:]))
                continue
            if b - a < 2 * MIN_WIDTH:
                raise FitError(f"no polynomial of degree <= {MAX_DEGREE} fits h on [{a:.4g}, {b:.4g})")
            m = 0.5 * (a + b)
            todo[:0] = [(a, m), (m, b)]
            continue
        prev = out[-1] if out else None
        if (prev is not None and len(prev.coef) == 1 and len(fitted[0]) == 1
                and abs(prev.coef[0] - fitted[0][0]) <= FIT_TOL and prev.b == a):
            out[-1] = Piece(prev.a, float(b), 0.5 * (prev.a + float(b)), prev.coef, prev.cheb)
            continue                       # one constant across a break that h does not see
        out.append(Piece(float(a), float(b), float(0.5 * (a + b)), *fitted))
        if len(out) > MAX_PIECES:
            raise FitError(f"h needs more than {MAX_PIECES} polynomial pieces")
    return out


def _halves(a: float, b: float):
    """Pieces at most 1/2 wide (keeps the monomials in x - centre well conditioned)."""
    n = max(1, int(math.ceil((b - a) / 0.5 - 1e-12)))
    e = np.linspace(a, b, n + 1)
    return list(zip(e[:-1], e[1:]))


def fourier(h, edges: list[float], kmax: int) -> np.ndarray:
    """c_k = int_0^1 h(x) exp(-2 pi i k x) dx, k = 0..kmax (complex), by Gauss-Legendre per piece."""
    xs, ws = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        for lo, hi in _halves(a, b):
            xs.append(0.5 * (lo + hi) + 0.5 * (hi - lo) * _GL32[0])
            ws.append(0.5 * (hi - lo) * _GL32[1])
    x, w = np.concatenate(xs), np.concatenate(ws)
    fx = h(x) * w
    k = np.arange(kmax + 1)
    return np.exp(-2j * math.pi * k[:, None] * x[None, :]) @ fx


def truncation(c: np.ndarray, s0: float, charfn) -> int:
    """Smallest K with sum_{k > K} 2 |c_k| |charfn(2 pi k s0)| below FOURIER_TOL."""
    k = np.arange(len(c))
    terms = 2.0 * np.abs(c) * np.abs(charfn(2 * math.pi * k * s0))
    tail = np.cumsum(terms[::-1])[::-1]            # tail[k] = sum_{j >= k}
    for K in range(len(c) - 1):
        if tail[K + 1] < FOURIER_TOL:
            return K
    return len(c) - 1


def square(ps: list[Piece]) -> list[Piece]:
    """The pieces of h^2."""
    cheb = np.polynomial.chebyshev
    return [Piece(p.a, p.b, p.centre, _clean(npoly.polymul(p.coef, p.coef), p.half),
                  _clean(cheb.chebmul(p.cheb, p.cheb), 1.0)) for p in ps]


def _clean(coef, half: float) -> tuple[float, ...]:
    """Python floats, with terms below 1e-13 of the largest term on the piece set to 0."""
    c = np.asarray(coef, dtype=np.float64)
    size = np.abs(c) * half ** np.arange(len(c))
    c = np.where(size < 1e-13 * max(float(size.max()), 1e-300), 0.0, c)
    return tuple(float(v) for v in c)


def antiderivatives(ps: list[Piece]) -> tuple[list[Piece], list[Piece], float, float]:
    """(Q, Q2, C0, C1): Q(y) = int_0^y h, Q2(y) = int_0^y Q as pieces; C0 = Q(1), C1 = int_0^1 t h."""
    C = np.polynomial.chebyshev

    def integrate(src: list[Piece]) -> list[Piece]:
        out, acc = [], 0.0
        for p in src:                     # in tau = (x - centre) / half: dx = half dtau
            q = C.chebint(p.cheb, lbnd=-1.0, k=acc, scl=p.half)
            out.append(Piece(p.a, p.b, p.centre, (), tuple(float(v) for v in q)))
            acc = float(C.chebval(1.0, q))
        return out
    Q = integrate(ps)
    Q2 = integrate(Q)
    C0 = float(C.chebval(1.0, Q[-1].cheb))
    return Q, Q2, C0, C0 - float(C.chebval(1.0, Q2[-1].cheb))
