"""Every op x every kernel rule against float64 numerical convolution.

For each primitive of :data:`mi_bandlimit.primitives.PRIMITIVES` and each kernel (gaussian, box,
tent), the smoothed mean and second moment (var + mean^2) of a one-op shader are compared, over a
grid of (mu, sigma) evaluated as one Dr.Jit array, with the convolution of the op's plain
function with that kernel (``conftest.expect1`` / ``expect2``: composite Gauss-Legendre in
float64, split at the op's jumps and kinks).

Errors are measured relative to the *value scale* of the point: ``scale = max(rms, floor)``
where rms = sqrt(E[f^2]) of the reference and ``floor`` is the op's natural magnitude (1 for
bounded ops and ops of O(1) inputs, ~0 for powers and exponentials, which are checked relative
to their own size). Mean error / scale and variance error / scale^2 must stay under:

* exact rules: ``EXACT`` (float32 precision; variances are E[f^2] - E[f]^2 and lose a few bits;
  the "variance" error is the larger of the variance's and the second moment's, var + mean^2);
* rules listed in ``rules.APPROXIMATE``: the per-case tolerance written next to the case
  (measured, with a margin of about 2x; the reason is the APPROXIMATE entry).

Ops with a singularity (log, sqrt, tan, asin, acos, negative / fractional pow, division) have
sigma limited to ``0.5 d sqrt3 / reach`` (d: distance to the singularity, reach: the kernel
quadrature's reach; section 4.4): they are compared with the convolution at the *limited*
sigma; the Gaussian reference is cut at 0.9 d (where the full convolution does not exist).

Run ``MB_REPORT=1 pytest tests/test_rules.py`` (or ``-v``) for the table of measured errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import drjit as dr
import numpy as np
import pytest

import mi_bandlimit as mb
from mi_bandlimit import ops as o
from mi_bandlimit import primitives as P
from mi_bandlimit.kernels import KERNELS
from mi_bandlimit.rules import APPROXIMATE
from mi_bandlimit.rules import periodic as PER
from mi_bandlimit.smooth import BIG

from conftest import (KERNEL_NAMES, Float, expect1, expect2, grid, record,  # noqa: E402
                      stats)

EXACT = (1e-5, 3e-5)          # (mean, variance) relative to the value scale
SIGMAS = (0.01, 0.07, 0.2, 0.5, 1.0, 2.0)
MUS = tuple(np.linspace(-2.7, 2.9, 9))


def _ints(mu: float, s: float) -> list[float]:
    """Integers within the reach of any kernel around mu (the jumps of floor and fract)."""
    r = 17.0 * s + 2.0
    return [float(i) for i in range(int(math.floor(mu - r)), int(math.ceil(mu + r)) + 1)]


def _ints_and(c: float):
    """The jumps of a square wave [fract(x) > c]: the integers and the integers + c."""
    return lambda mu, s: sorted(_ints(mu, s) + [i + c for i in _ints(mu, s)])


def _zero(mu: float, s: float) -> list[float]:
    return [0.0]


@dataclass(frozen=True)
class Unary:
    """A one-input shader ``shader(x)`` with its float64 oracle ``f``.

    ``dist``: distance from x to the op's singularity (numpy), or None; ``tol``: per-kernel
    (mean, var) tolerance of an approximate rule, None for exact rules.
    """

    id: str
    op: str
    shader: Callable
    f: Callable
    mus: tuple = MUS
    sigmas: tuple = SIGMAS
    breaks: Callable | None = None
    floor: float = 1.0
    dist: Callable | None = None
    tol: dict | None = None


def _cpow(p):
    return lambda x: o.pow(x, p)


def _npow(p):
    if float(p).is_integer() and p < 0:
        return lambda x: np.where(np.abs(x) < 1e-30, 1e-30, x) ** p
    if not float(p).is_integer():
        return lambda x: np.maximum(x, 1e-30 if p < 0 else 0.0) ** p
    return lambda x: x ** int(p)


def _tan_dist(x):
    return math.pi / 2 - np.abs(x - math.pi * np.round(x / math.pi))


POS = (0.05, 0.3, 1.0, 2.5, 7.0, -0.5)            # log / sqrt / fractional powers (-0.5: sigma -> 0)
UNIT = (-0.95, -0.5, 0.0, 0.4, 0.8, 1.2)          # asin / acos (1.2: outside, sigma -> 0)
FRACT_SIGMAS = (0.01, 0.1, 0.12, 0.13, 0.2, 0.26, 0.3, 0.6, 1.5, 3.0)   # both sides of the 1/8 switch
FRACT_MUS = (-3.3, 0.0, 0.1, 0.5, 0.93, 7.25, 1000.3)


SMOOTHSTEP_MUS = tuple(np.linspace(-0.5, 1.5, 11))
SMOOTHSTEP_SIGMAS = (0.0, 0.001, 0.02, 0.05, 0.1, 0.12, 0.13, 0.2, 0.3, 0.6, 1.0, 2.0, 3.0)


def _np_smoothstep(lo, hi):
    def f(x):
        t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
        return t * t * (3.0 - 2.0 * t)
    return f


def _approx(g, b=None, t=None):
    """Per-kernel (mean, var) tolerances; box and tent default to the Gaussian's."""
    return {"gaussian": g, "box": b or g, "tent": t or b or g}


UNARY: list[Unary] = [
    Unary("neg", "neg", lambda x: -x, lambda x: -x),
    Unary("sin", "sin", o.sin, np.sin),
    Unary("cos", "cos", o.cos, np.cos),
    Unary("exp", "exp", o.exp, lambda x: np.exp(np.minimum(x, 80.0)), floor=1e-15),
    Unary("sinh", "sinh", o.sinh, lambda x: np.sinh(np.clip(x, -80, 80)), floor=1e-15),
    Unary("cosh", "cosh", o.cosh, lambda x: np.cosh(np.clip(x, -80, 80)), floor=1e-15),
    Unary("abs", "abs", o.abs, np.abs, breaks=_zero),
    Unary("sign", "sign", o.sign, np.sign, breaks=_zero),
    Unary("heaviside", "heaviside", o.heaviside, lambda x: (x > 0).astype(float), breaks=_zero),
    Unary("fract", "fract", o.fract, lambda x: x - np.floor(x), FRACT_MUS, FRACT_SIGMAS, _ints),
    Unary("floor", "floor", o.floor, np.floor, FRACT_MUS, FRACT_SIGMAS, _ints),
    # H(a fract(x) + b) is traced as the square wave fract_step (rewrites._heaviside_of_pattern)
    Unary("step(.3,fract)", "fract_step", lambda x: o.step(0.3, o.fract(x)),
          lambda x: ((x - np.floor(x)) >= 0.3).astype(float), FRACT_MUS, FRACT_SIGMAS, _ints_and(0.3)),
    Unary("H(fract-.8)", "fract_step", lambda x: o.heaviside(2.0 * o.fract(x) - 1.6),
          lambda x: ((x - np.floor(x)) > 0.8).astype(float), FRACT_MUS, FRACT_SIGMAS, _ints_and(0.8)),
    Unary("clamp", "clamp", lambda x: o.clamp(x, -0.3, 0.8), lambda x: np.clip(x, -0.3, 0.8),
          breaks=lambda m, s: [-0.3, 0.8]),
    Unary("smoothstep", "smoothstep", lambda x: o.smoothstep(0.3, 0.7, x), _np_smoothstep(0.3, 0.7),
          SMOOTHSTEP_MUS, SMOOTHSTEP_SIGMAS, breaks=lambda m, s: [0.3, 0.7]),
    Unary("smoothstep(-1,2)", "smoothstep", lambda x: o.smoothstep(-1.0, 2.0, x),
          _np_smoothstep(-1.0, 2.0), (-2.5, -1.0, 0.0, 0.7, 2.0, 3.5), SMOOTHSTEP_SIGMAS,
          breaks=lambda m, s: [-1.0, 2.0]),
    # ---- quadrature rules (APPROXIMATE) -----------------------------------------------------------
    Unary("tanh", "tanh", o.tanh, np.tanh, tol=_approx((1e-3, 3e-3), (5e-4, 2e-3))),
    Unary("atan", "atan", o.atan, np.arctan, tol=_approx((5e-3, 2e-2), (2e-3, 7e-3))),
    Unary("log", "log", o.log, lambda x: np.log(np.maximum(x, 1e-30)), POS,
          dist=lambda x: np.maximum(x, 0.0), tol=_approx((4e-5, 2e-4))),
    Unary("sqrt", "sqrt", o.sqrt, lambda x: np.sqrt(np.maximum(x, 0.0)), POS,
          dist=lambda x: np.maximum(x, 0.0), tol=_approx((1e-5, 2e-5), (2e-6, 5e-6))),
    Unary("tan", "tan", o.tan, np.tan, (-1.2, -0.5, 0.0, 0.4, 1.3, 2.0, math.pi / 2 - 1e-3),
          dist=_tan_dist, tol=_approx((5e-4, 1e-2))),
    Unary("asin", "asin", o.asin, lambda x: np.arcsin(np.clip(x, -1, 1)), UNIT,
          dist=lambda x: np.maximum(1 - np.abs(x), 0.0), tol=_approx((6e-6, 5e-5), (2e-6, 1.5e-5))),
    Unary("acos", "acos", o.acos, lambda x: np.arccos(np.clip(x, -1, 1)), UNIT,
          dist=lambda x: np.maximum(1 - np.abs(x), 0.0), tol=_approx((5e-6, 2.5e-5), (2e-6, 6e-6))),
    # ---- binary ops with one constant operand -------------------------------------------------------
    Unary("add(x,c)", "add", lambda x: x + 0.7, lambda x: x + np.float32(0.7)),
    Unary("sub(c,x)", "sub", lambda x: 0.7 - x, lambda x: np.float32(0.7) - x),
    Unary("mul(x,c)", "mul", lambda x: x * 1.3, lambda x: x * np.float32(1.3)),
    Unary("div(x,c)", "div", lambda x: x / 1.3, lambda x: x / np.float32(1.3)),
    Unary("min(x,c)", "min", lambda x: o.min(x, 0.7), lambda x: np.minimum(x, 0.7),
          breaks=lambda m, s: [0.7]),
    Unary("min(c,x)", "min", lambda x: o.min(0.7, x), lambda x: np.minimum(x, 0.7),
          breaks=lambda m, s: [0.7]),
    Unary("max(x,c)", "max", lambda x: o.max(x, -0.4), lambda x: np.maximum(x, -0.4),
          breaks=lambda m, s: [-0.4]),
    Unary("select(1,x,c)", "select", lambda x: o.select(1.0, x, 0.3), lambda x: x),
    Unary("select(0,c,x)", "select", lambda x: o.select(0.0, 0.3, x), lambda x: x),
    Unary("div(c,x)", "div", lambda x: 0.8 / x, lambda x: 0.8 / np.where(np.abs(x) < 1e-30, 1e-30, x),
          (-2.0, -0.7, 0.3, 1.0, 3.0, 0.0), dist=np.abs, tol=_approx((3e-4, 5e-3))),
    Unary("atan2(x,c)", "atan2", lambda x: o.atan2(x, 0.7), lambda x: np.arctan2(x, 0.7),
          tol=_approx((7e-3, 3e-2), (4e-3, 1.5e-2))),
    Unary("atan2(x,-c)", "atan2", lambda x: o.atan2(x, -0.7), lambda x: np.arctan2(x, -0.7),
          breaks=_zero, tol=_approx((3e-3, 2e-2), (2e-3, 1e-2))),
    Unary("atan2(c,x)", "atan2", lambda x: o.atan2(0.7, x), lambda x: np.arctan2(0.7, x),
          tol=_approx((6e-3, 2e-2), (3e-3, 8e-3))),
]

# integer powers 2..8 (closed-form expansions) and 25, 50 (recurrences): exact under every kernel.
# |mu| + 3 sigma stays below 1.4 so that x^50's variance stays inside the saturation bound 1e18.
for _n in (2, 3, 4, 5, 6, 7, 8, 25, 50):
    UNARY.append(Unary(f"pow{_n}", "pow", _cpow(_n), _npow(_n), tuple(np.linspace(-1.2, 1.2, 7)),
                       (0.001, 0.01, 0.05, 0.1, 0.2) if _n > 8 else (0.01, 0.05, 0.2, 0.5),
                       floor=1e-15))
# fractional and negative powers: quadrature with sigma limited near the singularity
UNARY += [
    Unary("pow0.5", "pow", _cpow(0.5), _npow(0.5), POS, dist=lambda x: np.maximum(x, 0.0),
          tol=_approx((1e-5, 2e-5), (2e-6, 5e-6))),
    Unary("pow1.5", "pow", _cpow(1.5), _npow(1.5), POS, dist=lambda x: np.maximum(x, 0.0),
          tol=_approx((1.5e-5, 6e-5), (3e-6, 1e-5))),
    Unary("pow-0.5", "pow", _cpow(-0.5), _npow(-0.5), POS, dist=lambda x: np.maximum(x, 0.0),
          tol=_approx((6e-5, 4e-4))),
    Unary("pow-1", "pow", _cpow(-1.0), _npow(-1.0), (-2.0, -0.7, 0.3, 1.0, 3.0, 0.0), dist=np.abs,
          tol=_approx((3e-4, 5e-3))),
    Unary("pow-2", "pow", _cpow(-2.0), _npow(-2.0), (-2.0, -0.7, 0.3, 1.0, 3.0, 0.0), dist=np.abs,
          tol=_approx((3e-3, 0.15), (3e-3, 0.1))),
]


def _limited_sigma(case: Unary, mu: np.ndarray, s: np.ndarray, kernel: str) -> np.ndarray:
    """Section 4.4: sigma <= 0.5 d sqrt3 / reach (reach: how far the kernel's rule looks)."""
    if case.dist is None:
        return s
    d = case.dist(mu)
    return np.minimum(s, 0.5 * d * math.sqrt(3.0) / KERNELS[kernel].reach)


def _errors(got_m, got_v, ref_m, ref_sq, floor):
    """Errors relative to the value scale; the reference saturated like the engine's outputs
    (|mean| <= 1e9, var <= 1e18: smooth.BIG) so that x^50 may leave the float32 range."""
    ref_v = np.minimum(ref_sq - ref_m * ref_m, BIG * BIG)
    ref_m = np.clip(ref_m, -BIG, BIG)
    ref_sq = ref_v + ref_m * ref_m
    scale = np.maximum(np.sqrt(np.maximum(ref_sq, 0.0)), floor)
    # second-moment error: the variance's, and that of var + mean^2 (what a rule computes)
    got_sq = np.minimum(got_v, BIG * BIG) + got_m * got_m
    err_v = np.maximum(np.abs(got_v - ref_v), np.abs(got_sq - ref_sq)) / (scale * scale)
    return np.abs(got_m - ref_m) / scale, err_v


def _check(key, err_m, err_v, tol, where):
    i, j = int(np.argmax(err_m)), int(np.argmax(err_v))
    record(key, float(err_m[i]), float(err_v[j]))
    assert err_m[i] <= tol[0], f"{key}: mean error {err_m[i]:.3g} > {tol[0]:g} at {where(i)}"
    assert err_v[j] <= tol[1], f"{key}: variance error {err_v[j]:.3g} > {tol[1]:g} at {where(j)}"


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("case", UNARY, ids=lambda c: c.id)
def test_unary_against_convolution(case: Unary, kernel: str):
    mu, s = grid(case.mus, case.sigmas)
    got_m, got_v = stats(case.shader, kernel, [mu], [s])
    s_eff = _limited_sigma(case, mu, s, kernel)
    ref = np.empty((len(mu), 2))
    for i in range(len(mu)):
        trunc = None
        if case.dist is not None and kernel == "gaussian" and s_eff[i] > 0:
            trunc = 0.9 * float(case.dist(mu[i])) / s_eff[i]
        breaks = case.breaks(mu[i], s_eff[i]) if case.breaks else ()
        ref[i] = expect1(case.f, mu[i], s_eff[i], kernel, breaks, trunc)
    em, ev = _errors(got_m, got_v, ref[:, 0], ref[:, 1], case.floor)
    tol = EXACT if case.tol is None else case.tol[kernel]
    _check(f"{case.id} [{kernel}]", em, ev, tol,
           lambda i: f"mu={mu[i]:.6g} sigma={s[i]:.3g} (limited {s_eff[i]:.3g}): got "
                     f"({got_m[i]:.7g}, {got_v[i]:.7g}), want ({ref[i, 0]:.7g}, "
                     f"{ref[i, 1] - ref[i, 0] ** 2:.7g})")


def test_the_reference_quadrature_itself():
    """The float64 oracle against closed forms: E sin(mu + sW) = sin(mu) phi(s) with phi the
    kernel's characteristic function; P(X > 0) for the three kernels; E[x y] = mu1 mu2."""
    from math import erf, sin, sqrt
    phis = {"gaussian": lambda t: math.exp(-t * t / 2), "box": lambda t: math.sin(sqrt(3) * t) / (sqrt(3) * t),
            "tent": lambda t: (math.sin(sqrt(6) * t / 2) / (sqrt(6) * t / 2)) ** 2}
    cdf = {"gaussian": lambda z: 0.5 * (1 + erf(z / sqrt(2))),
           "box": lambda z: min(max((z + sqrt(3)) / (2 * sqrt(3)), 0.0), 1.0),
           "tent": lambda z: (lambda a: 0.5 + math.copysign(a / sqrt(6) - a * a / 12, z))(
               min(abs(z), sqrt(6)))}
    for k in KERNEL_NAMES:
        for mu, s in [(0.3, 0.05), (-1.2, 0.7), (2.0, 3.0), (0.1, 25.0)]:
            m, sq = expect1(np.sin, mu, s, k)
            assert abs(m - sin(mu) * phis[k](s)) < 1e-13
            assert abs(sq - (0.5 - 0.5 * math.cos(2 * mu) * phis[k](2 * s))) < 1e-13
            p, _ = expect1(lambda x: (x > 0).astype(float), mu, s, k, [0.0])
            assert abs(p - (1 - cdf[k](-mu / s))) < 1e-13
        m, sq = expect2(lambda x, y: x * y, 0.4, 0.3, -1.1, 0.2, k)
        assert abs(m - 0.4 * -1.1) < 1e-13 and abs(sq - (0.4 ** 2 + 0.09) * (1.21 + 0.04)) < 1e-12


# ---- two varying inputs -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Binary:
    """A shader of two independent varying inputs ``shader(x, y)`` with oracle ``f``."""

    id: str
    op: str
    shader: Callable
    f: Callable
    breaks2: Callable | None = None
    floor: float = 1.0
    tol: dict | None = None
    mus: tuple = ((-1.1, -0.6), (0.3, 0.9), (1.7, -0.6), (0.3, 0.25), (-1.1, 0.9))
    sigmas: tuple = ((0.05, 0.1), (0.3, 0.2), (1.0, 0.7))


BINARY: list[Binary] = [
    Binary("add(x,y)", "add", lambda x, y: x + y, lambda x, y: x + y),
    Binary("sub(x,y)", "sub", lambda x, y: x - y, lambda x, y: x - y),
    Binary("mul(x,y)", "mul", lambda x, y: x * y, lambda x, y: x * y),
    Binary("min(x,y)", "min", lambda x, y: o.min(x, y), np.minimum, breaks2=lambda x1: (x1,),
           tol={"gaussian": EXACT, "box": (3e-2, 7e-2), "tent": (1.5e-2, 2.5e-2)}),
    Binary("max(x,y)", "max", lambda x, y: o.max(x, y), np.maximum, breaks2=lambda x1: (x1,),
           tol={"gaussian": EXACT, "box": (3e-2, 7e-2), "tent": (1.5e-2, 2.5e-2)}),
    # the divisor stays 10 sigma from 0, where the Gaussian convolution of 1/y would not exist
    Binary("div(x,y)", "div", lambda x, y: x / (y + 8.0), lambda x, y: x / (y + 8.0),
           tol=_approx((1e-5, 3e-5))),
    Binary("atan2(x,y)", "atan2", lambda x, y: o.atan2(x, y + 2.0),
           lambda x, y: np.arctan2(x, y + 2.0), tol=_approx((4e-2, 1e-1), (2e-2, 7e-2))),
]


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("case", BINARY, ids=lambda c: c.id)
def test_binary_against_convolution(case: Binary, kernel: str):
    pts = [(m1, s1, m2, s2) for (m1, m2) in case.mus for (s1, s2) in case.sigmas]
    m1, s1, m2, s2 = (np.array([p[i] for p in pts], dtype=np.float32).astype(np.float64)
                      for i in range(4))
    got_m, got_v = stats(case.shader, kernel, [m1, m2], [s1, s2])
    ref = np.array([expect2(case.f, m1[i], s1[i], m2[i], s2[i], kernel, case.breaks2)
                    for i in range(len(pts))])
    em, ev = _errors(got_m, got_v, ref[:, 0], ref[:, 1], case.floor)
    tol = EXACT if case.tol is None else case.tol[kernel]
    _check(f"{case.id} [{kernel}]", em, ev, tol,
           lambda i: f"mu=({m1[i]:.3g}, {m2[i]:.3g}) sigma=({s1[i]:.3g}, {s2[i]:.3g}): got "
                     f"({got_m[i]:.7g}, {got_v[i]:.7g}), want ({ref[i, 0]:.7g}, "
                     f"{ref[i, 1] - ref[i, 0] ** 2:.7g})")


@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_select_of_independent_condition(kernel: str):
    """select(H(z), x, y) with z, x, y independent: a mixture with weight P(z > 0), exactly."""
    pts = [(mz, sz, 0.4, 0.3, -1.2, 0.5) for mz in (-0.5, 0.0, 0.2, 1.5) for sz in (0.01, 0.3, 2.0)]
    cols = [np.array(c, dtype=np.float32).astype(np.float64) for c in zip(*pts)]
    mz, sz, mx, sx, my, sy = cols
    got_m, got_v = stats(lambda z, x, y: o.select(o.heaviside(z), x, y), kernel, [mz, mx, my],
                         [sz, sx, sy])
    ref_m, ref_sq = [], []
    for i in range(len(mz)):
        p, _ = expect1(lambda t: (t > 0).astype(float), mz[i], sz[i], kernel, [0.0])
        ex, ex2 = expect1(lambda t: t, mx[i], sx[i], kernel)
        ey, ey2 = expect1(lambda t: t, my[i], sy[i], kernel)
        ref_m.append(p * ex + (1 - p) * ey)
        ref_sq.append(p * ex2 + (1 - p) * ey2)
    em, ev = _errors(got_m, got_v, np.array(ref_m), np.array(ref_sq), 1.0)
    _check(f"select(H(z),x,y) [{kernel}]", em, ev, EXACT, lambda i: f"point {pts[i]}")


# the core's own primitives (other modules, e.g. the noise shaders, register more ops at import)
CORE_OPS = frozenset(p.name for p in P._PRIMS)


def test_every_primitive_is_covered():
    covered = {c.op for c in UNARY} | {c.op for c in BINARY} | {"select"}
    missing = sorted(CORE_OPS - covered)
    assert not missing, f"primitives without a convolution test: {missing}"


def test_approximate_cases_are_documented():
    """A looser tolerance is only allowed for a rule rules.APPROXIMATE lists."""
    for c in list(UNARY) + list(BINARY):
        if c.tol is not None:
            assert c.op in APPROXIMATE, f"case {c.id}: op {c.op!r} has a loose tolerance " \
                                           "but is not listed in rules.APPROXIMATE"


# ---- the fract / floor switch at sigma = 1/8 and the periodic formulas (eqs. 17-21) -------------
@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("shader", [o.fract, o.floor], ids=["fract", "floor"])
def test_fract_floor_continuous_across_the_switch(kernel, shader):
    """Below and above sigma = 1/8 two different formulas run; they must meet."""
    mu = np.linspace(-2.0, 2.0, 41)
    lo_m, lo_v = stats(shader, kernel, [mu], [np.full_like(mu, PER.SMALL_SIGMA * (1 - 1e-6))])
    hi_m, hi_v = stats(shader, kernel, [mu], [np.full_like(mu, PER.SMALL_SIGMA * (1 + 1e-6))])
    assert np.max(np.abs(lo_m - hi_m)) < 1e-5
    assert np.max(np.abs(lo_v - hi_v)) < 1e-5


@pytest.mark.parametrize("kernel", ["box", "tent"])
def test_periodic_antiderivative_formula(kernel):
    """Eqs. 17-21 for a generic period-1 function f(x) = sin(2 pi x):
    F_p = (1 - cos 2 pi x) / (2 pi), F_p2 = x / (2 pi) - sin(2 pi x) / (4 pi^2); the box / tent
    convolution must equal sin(2 pi mu) times the kernel's characteristic function at 2 pi s."""
    w = 2 * math.pi
    F = PER.periodic_antiderivatives(lambda x: (1 - dr.cos(w * x)) / w, 0.0,
                                     lambda x: x / w - dr.sin(w * x) / (w * w), 1.0 / w)
    mu, s = grid(np.linspace(-2.3, 3.1, 13), (0.05, 0.2, 0.7, 1.6, 4.0))
    r = Float(mu - np.floor(mu))
    got = np.array(KERNELS[kernel].convolve_antiderivative(F, r, Float(s)))
    ref = np.array([expect1(lambda x: np.sin(w * x), mu[i], s[i], kernel)[0] for i in range(len(mu))])
    err = np.max(np.abs(got - ref))
    record(f"periodic sin(2 pi x) [{kernel}]", float(err), 0.0)
    assert err < 2e-5


# ---- rule coverage --------------------------------------------------------------------------------
def test_missing_rules_is_the_expected_list():
    assert [m for m in mb.missing_rules() if m[0] in CORE_OPS] == []


@pytest.fixture
def dummy_op():
    """A user op 'dummy_sq' (x^2) registered with only a Gaussian rule; removed afterwards."""
    from mi_bandlimit.rules import TABLE

    def gauss(k, args, cov, params):
        x = args[0]
        return x.mean * x.mean + x.var, 4 * x.mean * x.mean * x.var + 2 * x.var * x.var

    prim = P.Primitive("dummy_sq", 1, lambda x: x * x, lambda m, v, p: (2.0 * m[0],), doc="x^2")
    mb.register_op(prim, {"gaussian": gauss})
    yield prim
    P.PRIMITIVES.pop("dummy_sq", None)
    TABLE.pop("dummy_sq", None)


def test_registered_op_missing_rules_are_listed_and_raise(dummy_op):
    assert [m for m in mb.missing_rules() if m[0] == "dummy_sq"] == [("dummy_sq", "box"),
                                                                     ("dummy_sq", "tent")]

    def shader(x):
        return o.apply("dummy_sq", (o.sin(x),))

    m, v = mb.smooth(shader, rule="gaussian").stats(Float(0.3), sigma=0.1)   # the rule it has
    assert np.isfinite(np.array(m)).all() and float(np.array(v)[0]) > 0
    mb.smooth(shader, rule="dorn")                                        # comes for free
    for rule in ("box", "tent"):
        with pytest.raises(ValueError, match=rf"dummy_sq.*{rule}"):
            mb.smooth(shader, rule=rule)
    nid = [c.id for c in mb.trace(shader).approximable() if c.op == "dummy_sq"][0]
    with pytest.raises(ValueError, match=r"dummy_sq.*box"):
        mb.smooth(shader, rule={nid: "box"}, default="gaussian")


# ---- none, dorn, mc ---------------------------------------------------------------------------------
SINGLE_OPS = {
    "sin": o.sin, "exp": o.exp, "fract": o.fract, "heaviside": o.heaviside, "abs": o.abs,
    "pow3": lambda x: o.pow(x, 3), "log": o.log, "atan": o.atan, "max": lambda x: o.max(x, 0.2),
}


@pytest.mark.parametrize("name", list(SINGLE_OPS))
def test_none_is_the_plain_op_at_the_mean(name):
    fn = SINGLE_OPS[name]
    mu, s = grid(np.linspace(0.05, 2.9, 11), (0.01, 0.3, 2.0))
    got_m, _ = stats(fn, "none", [mu], [s])
    plain = np.array(fn(Float(mu.astype(np.float32))), dtype=np.float64)
    np.testing.assert_array_equal(got_m, plain)


# float64 versions of SINGLE_OPS and where they jump or kink ("int": at every integer)
SINGLE_OPS_NP = {
    "sin": (np.sin, ()), "exp": (np.exp, ()), "fract": (lambda x: x - np.floor(x), "int"),
    "heaviside": (lambda x: (x > 0) * 1.0, (0.0,)), "abs": (np.abs, (0.0,)),
    "pow3": (lambda x: x ** 3, ()), "atan": (np.arctan, ()), "max": (lambda x: np.maximum(x, 0.2), (0.2,)),
}


@pytest.mark.parametrize("name", list(SINGLE_OPS_NP))    # log: the sigma limit near 0 (no convolution)
def test_dorn_mean_is_the_gaussian_convolution(name):
    fn = SINGLE_OPS[name]
    mu, s = grid(np.linspace(0.05, 2.9, 11), (0.01, 0.3, 2.0))
    dm, dv = stats(fn, "dorn", [mu], [s])
    f, breaks = SINGLE_OPS_NP[name]
    want = np.array([expect1(f, m, sg, "gaussian", trunc=9.0, breaks=breaks if breaks != "int" else
                             range(int(np.floor(m - 12 * sg)) - 1, int(np.ceil(m + 12 * sg)) + 2))[0]
                     for m, sg in zip(mu, s)])
    # 5e-3: the atan rule is a fitted erf mixture (2.8e-3 off); the others are within 1e-6
    tol = 5e-3 if name == "atan" else 1e-5
    assert np.max(np.abs(dm - want) / np.maximum(1.0, np.abs(want))) < tol
    # Dorn passes a unary op's input std-dev on (capped at half the range of a bounded op)
    if name not in ("log", "max"):
        prim = P.get(mb.trace(fn).nodes[-1].op)
        want = s.astype(np.float32) ** 2
        if prim.bounds is not None:
            want = np.minimum(want, (0.5 * (prim.bounds[1] - prim.bounds[0])) ** 2)
        np.testing.assert_allclose(dv, want, rtol=1e-5)


def test_dorn_and_none_variance_propagation():
    """Dorn et al.: std-devs add for + and -, first-order product rule for * (Yang & Barnes 2018, the Dorn row of the rule table)."""
    mx, sx, my, sy = 0.7, 0.2, -1.3, 0.05
    for rule in ("dorn", "none"):
        for fn, want in [(lambda x, y: x + y, sx + sy), (lambda x, y: x - y, sx + sy),
                         (lambda x, y: x * y, abs(mx) * sy + abs(my) * sx + sx * sy)]:
            _, v = stats(fn, rule, [np.array([mx]), np.array([my])], [sx, sy])
            np.testing.assert_allclose(v, [want * want], rtol=1e-5)


MC_CASES = {
    "sin": (o.sin, np.sin, ()),
    "exp": (o.exp, np.exp, ()),
    "fract": (o.fract, lambda x: x - np.floor(x), None),
}


@pytest.mark.parametrize("name", list(MC_CASES))
def test_mc_32_samples_within_standard_errors(name):
    fn, f, brk = MC_CASES[name]
    mu = np.linspace(-1.0, 1.0, 101) + 0.013            # distinct means: independent seeds
    s = np.full_like(mu, 0.4)
    g = mb.smooth(fn, rule="mc", samples=32)
    got_m, got_v = stats(g, None, [mu], [s])
    ref = np.array([expect1(f, mu[i], s[i], "gaussian", _ints(mu[i], s[i]) if brk is None else ())
                    for i in range(len(mu))])
    ref_v = ref[:, 1] - ref[:, 0] ** 2
    z = (got_m - ref[:, 0]) / np.sqrt(ref_v / 32)
    assert np.max(np.abs(z)) < 5.0, f"{name}: an mc mean is {np.max(np.abs(z)):.2f} standard errors off"
    rms = float(np.sqrt(np.mean(z * z)))
    assert 0.7 < rms < 1.35, f"{name}: rms z-score {rms:.2f}: the samples are not N(mu, sigma^2)"
    ratio = float(np.mean(got_v / ref_v))
    assert 0.85 < ratio < 1.15, f"{name}: mc sample variance / true variance = {ratio:.3f}"


def test_mc_is_deterministic():
    def shader(x, y):
        return o.sin(x * y) + o.fract(x)
    mu = [np.linspace(0, 1, 50), np.linspace(-1, 2, 50)]
    est = {}
    for n in (2, 8):
        g = mb.smooth(shader, rule="mc", samples=n)
        a = stats(g, None, mu, [0.3, 0.2])
        b = stats(g, None, mu, [0.3, 0.2])
        c = stats(mb.smooth(shader, rule="mc", samples=n), None, mu, [0.3, 0.2])
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[0], c[0])
        est[n] = a[0]
    # the sample count is part of the choice: a different count is a different estimate
    assert np.max(np.abs(est[2] - est[8])) > 1e-4


# ---- smoothstep: a primitive for constant edges -----------------------------------------------------
def test_smoothstep_constant_edges_trace_to_one_primitive():
    prog = mb.trace(lambda x: o.smoothstep(0.3, 0.7, x))
    ops = [prog.nodes[i].op for i in prog.live if not prog.nodes[i].is_leaf]
    assert ops == ["smoothstep"]
    assert prog.nodes[prog.outputs[0]].params == (0.3, 0.7)


def test_smoothstep_varying_edges_keep_the_decomposition():
    prog = mb.trace(lambda x, e: o.smoothstep(e, e + 0.5, x))
    ops = {prog.nodes[i].op for i in prog.live if not prog.nodes[i].is_leaf}
    assert "smoothstep" not in ops and {"clamp", "pow"} <= ops
    x, e = Float(0.1, 0.4, 0.9), Float(0.2, 0.2, 0.2)
    t = np.clip((np.array(x) - 0.2) / 0.5, 0, 1)
    np.testing.assert_allclose(np.array(o.smoothstep(e, e + 0.5, x)), t * t * (3 - 2 * t), atol=1e-6)


@pytest.mark.parametrize("edges", [(0.7, 0.3), (0.5, 0.5)])
def test_smoothstep_rejects_edges_out_of_order(edges):
    with pytest.raises(ValueError, match=r"smoothstep: the edges must satisfy e0 < e1"):
        mb.trace(lambda x: o.smoothstep(edges[0], edges[1], x))


def test_smoothstep_plain_matches_glsl():
    x = np.linspace(-0.5, 1.5, 41, dtype=np.float32)
    t = np.clip((x.astype(np.float64) - 0.3) / 0.4, 0, 1)
    np.testing.assert_allclose(np.array(o.smoothstep(0.3, 0.7, Float(x))), t * t * (3 - 2 * t), atol=1e-6)
