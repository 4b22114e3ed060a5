"""The wide form of the tiled discs (:mod:`.disc2d`): the 2-D Fourier series of the disc
indicator smoothed by the Gaussian's characteristic function.

Per cell the ellipse of centre (cx, cy) and radii (rx, ry) (phase units) has the coefficients
c_kl = pi rx ry 2 J1(2 pi q) / (2 pi q) e^{-2 pi i (k cx + l cy)}, q = |(k rx, l ry)| (averaged
over the cells' radii where r varies: the coverage averaged over cells), so for (X, Y) ~ N(m, Sigma)

    E h = sum_kl c_kl e^{2 pi i (k mx + l my)} e^{-2 pi^2 (k, l) Sigma (k, l)^T},

truncated where |c_kl| e^{-2 pi^2 S_WIDE^2 (k^2 + l^2)} < :data:`COEF_TOL` (|k|, |l| <= :data:`KMAX`):
accurate where Sigma's minor axis is at least :data:`S_WIDE` cells.
"""

from __future__ import annotations

import math

import drjit as dr
import numpy as np

S_WIDE = 0.08               # cells: the series is truncated for this sigma
COEF_TOL = 2e-5
KMAX = 12


def _bessel_j1(x: np.ndarray) -> np.ndarray:
    """Bessel J1(x) = (1 / pi) int_0^pi cos(t - x sin t) dt (Bessel's integral; the midpoint rule
    on this even, 2 pi-periodic integrand converges geometrically; 256 nodes: |x| <= ~200)."""
    t = (np.arange(256) + 0.5) * (math.pi / 256)
    x = np.asarray(x, dtype=np.float64)
    return np.mean(np.cos(t - x[..., None] * np.sin(t)), axis=-1)


_J1_STEP = 1e-3
_J1_TABLE: list = []


def _j1(x: np.ndarray) -> np.ndarray:
    """J1 by linear interpolation in a table of :func:`_bessel_j1` (step 1e-3: error < 1e-7)."""
    top = float(np.max(x)) if np.size(x) else 0.0
    if not _J1_TABLE or _J1_TABLE[0][-1] < top:
        grid = np.arange(0.0, max(top, 64.0) + 2 * _J1_STEP, _J1_STEP)
        _J1_TABLE[:] = [grid, np.concatenate([_bessel_j1(c) for c in np.array_split(grid, 64)])]
    return np.interp(x, *_J1_TABLE)


def series_terms(scale: tuple, radii: np.ndarray) -> list:
    """[(k, l, A_kl)]: E[disc indicator] = sum A_kl cos(2 pi (k (mx - cx) + l (my - cy))) ...,
    one of each +-(k, l) pair (l > 0, or l = 0 and k >= 0), the factor 2 included; the radii
    ``radii / scale`` per axis (phase units), averaged over the cells given."""
    rx, ry = radii / scale[0], radii / scale[1]
    out = []
    for k in range(-KMAX, KMAX + 1):
        for l in range(0, KMAX + 1):
            if l == 0 and k < 0:
                continue
            q = 2.0 * math.pi * np.hypot(k * rx, l * ry)
            jinc = np.where(q > 1e-12, 2.0 * _j1(np.maximum(q, 1e-12)) / np.maximum(q, 1e-12), 1.0)
            c = float(np.mean(math.pi * rx * ry * jinc)) * (1.0 if k == l == 0 else 2.0)
            if abs(c) * math.exp(-2.0 * math.pi ** 2 * S_WIDE ** 2 * (k * k + l * l)) > COEF_TOL:
                out.append((k, l, c))
    return out


def _rotations(dx, dy) -> dict:
    """(cos, sin) of 2 pi k d per axis and k <= KMAX, by rotation from one sincos per axis."""
    sx, cx = dr.sincos(2.0 * math.pi * dx)
    sy, cy = dr.sincos(2.0 * math.pi * dy)
    rot = {}
    for axis, s1, c1 in (("x", sx, cx), ("y", sy, cy)):     # e^{2 pi i k d} by rotation
        sn, cs = 0.0, 1.0
        for k in range(KMAX + 1):
            rot[(axis, k)] = (cs, sn)
            sn, cs = sn * c1 + cs * s1, cs * c1 - sn * s1
    return rot


def _phase(rot: dict, k: int, l: int):
    """(cos, sin) of 2 pi (k dx + l dy)."""
    ckx, skx = rot[("x", abs(k))]
    skx = skx if k >= 0 else -skx
    cly, sly = rot[("y", l)]
    return ckx * cly - skx * sly, skx * cly + ckx * sly


def series_probability(centre: tuple, terms: list, mx, my, vx, vy, cxy):
    """E[disc indicator] for (X, Y) ~ N((mx, my), [[vx, cxy], [cxy, vy]]) by the series
    ``terms`` of :func:`series_terms` (module docstring), the discs' centre ``centre``."""
    rot = _rotations(mx - centre[0], my - centre[1])
    out = 0.0
    for k, l, c in terms:
        out = out + c * _phase(rot, k, l)[0] * dr.exp(-2.0 * math.pi ** 2 * (k * k * vx + l * l * vy
                                                                             + 2.0 * k * l * cxy))
    return out


def series_sinusoid(centre: tuple, terms: list, axis: int, alpha: float, gamma: float, orders: tuple,
                    mx, my, vx, vy, cxy) -> list:
    """[Re J_n, Im J_n per n of ``orders``], J_n = E[disc indicator e^{i n theta}], theta =
    alpha X_axis + gamma: each term A cos(u) e^{i n theta} = A (e^{i (n theta + u)} +
    e^{i (n theta - u)}) / 2, u = 2 pi (k (X - cx) + l (Y - cy)), and E e^{i w.Z} =
    e^{i w.m - w^T Sigma w / 2} (the frequency w shifted by n alpha along the axis)."""
    rot = _rotations(mx - centre[0], my - centre[1])
    theta = alpha * (mx if axis == 0 else my) + gamma
    out = []
    for n in orders:
        shift = n * alpha
        re, im = 0.0, 0.0
        for k, l, c in terms:
            cu, su = _phase(rot, k, l)
            wk, wl = 2.0 * math.pi * k, 2.0 * math.pi * l
            amp = []
            for sign in (1.0, -1.0):            # w = +-(2 pi k, 2 pi l) + shift e_axis
                w1 = sign * wk + (shift if axis == 0 else 0.0)
                w2 = sign * wl + (shift if axis == 1 else 0.0)
                amp.append(dr.exp(-0.5 * (w1 * w1 * vx + w2 * w2 * vy + 2.0 * w1 * w2 * cxy)))
            re = re + (0.5 * c) * cu * (amp[0] + amp[1])
            im = im + (0.5 * c) * su * (amp[0] - amp[1])
        st, ct = dr.sincos(n * theta)        # e^{i n theta(m)} (re + i im)
        out += [re * ct - im * st, re * st + im * ct]
    return out
