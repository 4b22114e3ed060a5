"""Shared set-up of the parallax tests (test_parallax_rule.py, test_parallax_shift.py): the fixed
light and view, the mappings' height fields in float64, the pixel's Gaussian quadrature, and the
smoothed programs' inputs for a footprint."""

from __future__ import annotations

import math

import numpy as np

import mi_bandlimit as mb
from conftest import Float, without_family
from mi_bandlimit import shaders
from mi_bandlimit.periodic.perturbed import PerturbedFamily

LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
VIEW = np.array([0.2, 0.6, 0.77]) / np.linalg.norm([0.2, 0.6, 0.77])
FIXED = {"n": (0.0, 0.0, 1.0), "dpdu": (1.0, 0.0, 0.0), "dpdv": (0.0, 1.0, 0.0),
         "light": tuple(LIGHT), "view": tuple(VIEW)}


def _bump_phases(u, v):
    """The bumps' cell coordinates in [-1, 1): 2 fract(u / 2) - 1, 2 fract(v / 2) - 1."""
    return 2.0 * (u / 2 - np.floor(u / 2)) - 1.0, 2.0 * (v / 2 - np.floor(v / 2)) - 1.0


def height_np(kind: str, u, v):
    """The mapping's height h(u, v) (shaders/parallax.py), float64: ripples sin(3 r) / 3, bumps
    sqrt(max(1 - fu^2 - fv^2, 1e-5))."""
    if kind == "ripples":
        return np.sin(3.0 * np.sqrt(u * u + v * v + 1e-12)) / 3.0
    fu, fv = _bump_phases(u, v)
    return np.sqrt(np.maximum(1.0 - fu * fu - fv * fv, 1e-5))


def height_slopes_np(kind: str, u, v):
    """dh/du, dh/dv of :func:`height_np` (0 outside the bumps, where h is clamped)."""
    if kind == "ripples":
        r = np.sqrt(u * u + v * v + 1e-12)
        c = np.cos(3.0 * r)
        return c * u / r, c * v / r
    fu, fv = _bump_phases(u, v)
    h2 = 1.0 - fu * fu - fv * fv
    h = np.sqrt(np.maximum(h2, 1e-5))
    return np.where(h2 > 0, -fu / h, 0.0), np.where(h2 > 0, -fv / h, 0.0)


def footprint_grid(mu, mv, F, n: int):
    """(u, v, p): the midpoint rule on [-7, 7]^2 for (u, v) = (mu, mv) + F W, W ~ N(0, I_2), and
    its weights p (summing to 1), so that E f = sum(p f(u, v)) in float64."""
    w = -7.0 + 14.0 * (np.arange(n) + 0.5) / n
    pw = np.exp(-0.5 * w * w)
    pw /= pw.sum()
    w1, w2 = w[:, None], w[None, :]
    return (mu + F[0][0] * w1 + F[0][1] * w2, mv + F[1][0] * w1 + F[1][1] * w2,
            pw[:, None] * pw[None, :])


def footprint(s: float, rho: float):
    """The factor F of u, v with standard deviations s and 1.5 s, correlation rho."""
    return [[s, 0.0], [rho * s * 1.5, math.sqrt(1.0 - rho * rho) * s * 1.5]]


def inputs(sp, mu, mv, F):
    """The program's input means and factor rows: u, v of the footprint F, the rest FIXED."""
    means, rows = [], []
    for name in sp.program.inputs:
        base, _, comp = name.partition(".")
        if base in ("u", "v"):
            means.append(Float(mu if base == "u" else mv))
            row = F[0] if base == "u" else F[1]
            rows.append([Float(row[0] + 0 * np.asarray(mu)), Float(row[1] + 0 * np.asarray(mu))])
        else:
            means.append(Float(FIXED[base]["xyz".index(comp)] + 0 * np.asarray(mu)))
            rows.append(None)
    return means, rows


def evaluate(sp, mu, mv, F):
    """(mean, variance) of the one-channel program ``sp`` at the footprint, as numpy arrays."""
    (mean, var), = sp.evaluate(*inputs(sp, mu, mv, F))
    return np.array(mean), np.array(var)


def without_perturbed():
    """The perturbed-normal family unregistered: the per-node rules, for comparison."""
    return without_family(PerturbedFamily.name)


def smooth(fn):
    return mb.smooth(fn, rule="gaussian", shapes=shaders.shapes_for(fn))
