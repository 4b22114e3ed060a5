"""Where each smoothing rule breaks: small programs against float64 numerical convolution.

For a set of small programs with a hard feature (a jump, a kink, a pole, a high power, a
chirp), the smoothed mean of every rule (``none, dorn, gaussian, box, tent, mc``) is compared
with the program's Gaussian convolution ``(f * G_sigma)(mu) = E[f(mu + sigma Z)]``, Z ~ N(0, 1),
computed in float64 by quadrature, as sigma grows from 0 to far beyond the feature size
(1e-4 .. 1e3, log-spaced). Per (program, rule, sigma) the study measures

* **bias**: the mean over replicas minus the reference, RMS over the program's test points;
* **noise**: the standard deviation over replicas (``mc`` draws its samples from a hash of the
  input: replicas are the same point moved by 1..R float32 ulps, i.e. independent draws);
* **NaN**: the fraction of lanes whose mean or variance is not finite, or whose variance is
  negative.

Errors are divided by the output's scale: 1 for bounded programs (values within [-1, 1]), and
``max(|reference|, 1)`` for unbounded ones (relative where the value is large). A rule *breaks*
where the error passes :data:`TOLERANCE`.

Reference (float64, :func:`convolve`): composite 16-point Gauss-Legendre quadrature over
``mu +- 16 sigma`` (the Gaussian's tail past 16 sigma is 1e-57), cut at the program's jumps and
kinks and into pieces at most ``sigma / 8`` (and ``wiggle / 8``) wide; graded pieces towards
points of infinite slope (``sqrt`` at 0); at a simple pole (``1/x``, ``tan``) the convolution
exists only as a Cauchy principal value, integrated by pairing ``x = p +- t`` in a window
around the pole. Periodic programs at large sigma integrate one period against the wrapped
kernel (images of the kernel, or the wrapped Gaussian's Fourier series
``(1/T)(1 + 2 sum_n exp(-2 pi^2 n^2 sigma^2 / T^2) cos(2 pi n (x - mu) / T))``). ``sin(x^2)``
uses its closed form ``Im E[exp(i X^2)] = Im exp(i mu^2 / (1 - 2 i sigma^2)) / sqrt(1 - 2 i sigma^2)``.
The same quadrature with the box and tent kernels (same standard deviation) gives the
*kernel mismatch* ``|f * K_box - f * G|`` drawn on the charts: the part of a box / tent
rule's error that is the kernel's, not the rule's.

    python -m tuning.stability                     # docs/stability_<name>.png + results/stability/
    python -m tuning.stability --programs step,fract --out /tmp/st
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RULES = ("none", "dorn", "gaussian", "box", "tent", "mc")
#: sigma = 0, then 1e-4 .. 1e3 at 4 points per decade
SIGMAS = (0.0,) + tuple(float(s) for s in np.logspace(-4, 3, 29))
TOLERANCE = 0.05          # a rule "breaks" where its scaled error passes this
REPLICAS = 8              # lanes per (mu, sigma): independent mc draws
MC_SAMPLES = 8
GAUSS_REACH = 16.0        # the Gaussian is integrated over mu +- 16 sigma
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
SQRT3, SQRT6 = math.sqrt(3.0), math.sqrt(6.0)


# ---------------------------------------------------------------------------------------
# the programs
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyProgram:
    """One small program of the study.

    Attributes:
        name: file-name-safe identifier (``docs/stability_<name>.png``).
        title: the formula, for charts and tables.
        shader: the program in :mod:`mi_bandlimit.ops` (one input ``x``).
        f: the same function in float64 numpy (the reference integrand).
        mus: the test points (means), near the feature.
        feature: the feature's length scale (marked on the charts).
        bounded: the output lies in [-1, 1] (errors are absolute); else relative.
        period: the period of ``f`` (periodic programs), or None.
        breaks: jumps and kinks within one period (periodic) or anywhere (else).
        poles: simple poles (principal value), within one period or anywhere.
        steep: points of infinite slope (graded quadrature towards them).
        closed_form: ``(mu, sigma) -> E f(mu + sigma Z)`` when quadrature cannot resolve f.
        wiggle: length scale on which the smooth parts of ``f`` oscillate (quadrature pieces
            are at most wiggle / 8 long); None: piecewise smooth without oscillation.
        near_pole: ``t -> f(pole + t)`` computed without rounding the pole (``tan`` near the
            float64 pi/2 loses ~1e-16 / t); default ``f(pole + t)``.
        note: what the project does at this feature (engine behaviour, no numbers).
    """

    name: str
    title: str
    shader: Callable
    f: Callable[[np.ndarray], np.ndarray]
    mus: tuple[float, ...]
    feature: float
    bounded: bool = True
    period: float | None = None
    breaks: tuple[float, ...] = ()
    poles: tuple[float, ...] = ()
    steep: tuple[float, ...] = ()
    closed_form: Callable[[float, float], float] | None = None
    wiggle: float | None = None
    near_pole: Callable[[np.ndarray], np.ndarray] | None = None
    note: str = ""

    def points(self, lo: float, hi: float, which: str) -> list[float]:
        """The breaks / poles / steep points of ``f`` inside (lo, hi), periodic ones repeated."""
        base = getattr(self, which)
        if not base:
            return []
        if self.period is None:
            return [b for b in base if lo < b < hi]
        T = self.period
        out = []
        k0, k1 = math.floor(lo / T) - 1, math.ceil(hi / T) + 1
        if k1 - k0 > 5_000_000:
            raise ValueError(f"{self.name}: {k1 - k0} periods in ({lo}, {hi}): use the periodic method")
        ks = np.arange(k0, k1 + 1, dtype=np.float64)
        for b in base:
            x = b + ks * T
            out.extend(x[(x > lo) & (x < hi)].tolist())
        return sorted(out)


def _sin_x2_closed(mu: float, sigma: float) -> float:
    """E sin((mu + sigma Z)^2) = Im exp(i mu^2 / (1 - 2 i s^2)) / sqrt(1 - 2 i s^2)."""
    c = 1.0 - 2.0j * sigma * sigma
    return float((np.exp(1j * mu * mu / c) / np.sqrt(c)).imag)


def _programs() -> dict[str, StudyProgram]:
    from mi_bandlimit import ops as o
    pi = math.pi
    progs = [
        StudyProgram("step", "step(0, x)", lambda x: o.step(0.0, x), lambda x: (x >= 0).astype(float),
                     (-0.5, -0.05, -0.005, 0.002, 0.02, 0.2), 0.02, breaks=(0.0,),
                     note="a jump; the Gaussian rule is exact for it (Phi(mu / sigma))."),
        StudyProgram("fract", "fract(x)", lambda x: o.fract(x), lambda x: x - np.floor(x),
                     (0.03, 0.25, 0.5, 0.8, 0.97, 3.3), 1.0, period=1.0, breaks=(0.0,),
                     note="a periodic saw-tooth; its mean is clamped into [0, 1]."),
        StudyProgram("sign_sin", "sign(sin(x))", lambda x: o.sign(o.sin(x)), lambda x: np.sign(np.sin(x)),
                     (0.1, 1.0, 2.0, 3.0, 4.0, 6.0), pi, period=2 * pi, breaks=(0.0, pi),
                     note="a composition: sign of a smoothed sine; rules see only sin's mean and variance."),
        StudyProgram("pow50", "pow(x, 50)", lambda x: o.pow(x, 50.0), lambda x: x ** 50,
                     (0.5, 0.9, 1.0, 1.05), 0.02, bounded=False,
                     note="a high power (the specular exponent); past the engine's saturation of large values "
                          "the mean stops following the convolution."),
        StudyProgram("inv", "1 / x near 0", lambda x: 1.0 / x, lambda x: 1.0 / x,
                     (0.01, 0.05, 0.2, 1.0, -0.1), 0.05, bounded=False, poles=(0.0,),
                     note="a pole: the convolution is a principal value; the engine limits sigma to "
                          "half the distance to the singularity (paper section 4.4)."),
        StudyProgram("sqrt", "sqrt(x) near 0", lambda x: o.sqrt(x), lambda x: np.sqrt(np.maximum(x, 0.0)),
                     (0.001, 0.01, 0.1, 1.0), 0.01, bounded=False, breaks=(0.0,), steep=(0.0,),
                     note="infinite slope at 0 (the plain op is sqrt(max(x, 0))); sigma is limited "
                          "near 0 as for poles."),
        StudyProgram("tan", "tan(x) near pi/2", lambda x: o.tan(x), lambda x: np.tan(x),
                     (pi / 2 - 0.3, pi / 2 - 0.05, pi / 2 - 0.01, pi / 2 + 0.02, 0.3), 0.05, bounded=False,
                     period=pi, poles=(pi / 2,), near_pole=lambda t: -1.0 / np.tan(t),
                     note="periodic poles (principal value); sigma is limited near a pole."),
        StudyProgram("sin_x2", "sin(x^2)", lambda x: o.sin(x * x), lambda x: np.sin(x * x),
                     (0.5, 1.0, 2.0, 3.0, 5.0), 0.3, closed_form=_sin_x2_closed,
                     note="a chirp: the frequency grows with x; sin sees x^2's mean and variance."),
        StudyProgram("nested_fract", "fract(fract(x) * 7)", lambda x: o.fract(o.fract(x) * 7.0),
                     lambda x: (7.0 * (x - np.floor(x))) % 1.0, (0.05, 0.3, 0.5, 0.93, 2.2), 1.0 / 7.0,
                     period=1.0, breaks=tuple(k / 7.0 for k in range(7)),
                     note="a composition of two discontinuous ops; the outer fract sees a "
                          "non-Gaussian input."),
        StudyProgram("select", "select(x > 0, sqrt(x), cos(3x))",
                     lambda x: o.select(x > 0.0, o.sqrt(x), o.cos(3.0 * x)),
                     lambda x: np.where(x > 0, np.sqrt(np.maximum(x, 0.0)), np.cos(3.0 * x)),
                     (-0.5, -0.05, 0.02, 0.3, 1.0), 0.3, bounded=False, breaks=(0.0,), steep=(0.0,),
                     wiggle=2 * pi / 3,
                     note="two branches blended by the smoothed condition; each branch is smoothed "
                          "on its own, over the whole kernel."),
    ]
    return {p.name: p for p in progs}


PROGRAMS: dict[str, StudyProgram] = {}


def programs() -> dict[str, StudyProgram]:
    """The study's programs by name (built lazily: importing mi_bandlimit sets up LLVM)."""
    if not PROGRAMS:
        PROGRAMS.update(_programs())
    return PROGRAMS


# ---------------------------------------------------------------------------------------
# float64 reference convolution
# ---------------------------------------------------------------------------------------
def kernel_pdf(kernel: str, y: np.ndarray, sigma: float) -> np.ndarray:
    """Density of ``sigma W`` at ``y``: W ~ N(0, 1), U[-sqrt3, sqrt3] or the tent of
    half-width sqrt6 (all of variance 1)."""
    if kernel == "gaussian":
        return np.exp(-0.5 * (y / sigma) ** 2) / (sigma * math.sqrt(2.0 * math.pi))
    if kernel == "box":
        return np.where(np.abs(y) <= SQRT3 * sigma, 1.0 / (2.0 * SQRT3 * sigma), 0.0)
    if kernel == "tent":
        h = SQRT6 * sigma
        return np.maximum(1.0 - np.abs(y) / h, 0.0) / h
    raise ValueError(f"unknown kernel {kernel!r}; allowed: gaussian, box, tent")


def _reach(kernel: str) -> float:
    return {"gaussian": GAUSS_REACH, "box": SQRT3, "tent": SQRT6}[kernel]


def _kinks(kernel: str, mu: float, sigma: float) -> list[float]:
    """Where the kernel density itself has a kink or a jump."""
    if kernel == "gaussian":
        return []
    h = _reach(kernel) * sigma
    return [mu - h, mu + h] + ([mu] if kernel == "tent" else [])


def _gl(edges: np.ndarray, max_len: float) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on consecutive [edges[i], edges[i+1]], each piece split
    into parts at most ``max_len`` long."""
    a, b = edges[:-1], edges[1:]
    keep = b > a
    a, b = a[keep], b[keep]
    n = np.maximum(1, np.ceil((b - a) / max_len)).astype(np.int64)
    if n.sum() > 20_000_000:
        raise ValueError(f"quadrature needs {int(n.sum())} pieces; refusing (raise max_len)")
    starts = np.repeat(a, n)
    width = np.repeat((b - a) / n, n)
    offs = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    lo = starts + offs * width
    mid = (lo + 0.5 * width)[:, None]
    half = (0.5 * width)[:, None]
    return (mid + half * _GL_X[None, :]).ravel(), (half * _GL_W[None, :]).ravel()


def _graded(p: float, lo: float, hi: float, delta: float, levels: int = 40) -> list[float]:
    """Cuts at p +- delta * 2^j (j = 0..) inside (lo, hi), and towards p: p +- delta 2^-j."""
    cuts = []
    for j in range(-levels, 64):
        d = delta * 2.0 ** j
        if d > max(hi - p, p - lo):
            break
        cuts += [p - d, p + d]
    return [c for c in cuts if lo < c < hi]


def _integrate(f: Callable, weight: Callable, lo: float, hi: float, cuts: Sequence[float],
               poles: Sequence[float], steep: Sequence[float], max_len: float,
               near_pole: Callable | None = None) -> float:
    """int_lo^hi f(x) weight(x) dx (principal value at ``poles``), float64 quadrature.
    ``near_pole(t)``: f(pole + t) (default f(pole + t) computed directly)."""
    cuts = sorted({lo, hi, *[c for c in cuts if lo < c < hi]})
    total = 0.0
    special = sorted(set(poles) | set(steep))
    windows = []
    for p in poles:
        if not lo < p < hi:
            continue
        others = [c for c in cuts + special if c != p]
        d = 0.5 * min(abs(c - p) for c in others)
        d = min(d, max_len)
        windows.append((p, d))
        # the window [p - d, p + d]: pair x = p + t and p - t (simple pole: the 1/t parts cancel)
        t_edges = np.array([0.0] + [d * 2.0 ** -j for j in range(26, -1, -1)])
        t, wt = _gl(t_edges[1:], max_len)   # [d 2^-26, d]: below, the paired integrand is bounded
        fp, fm = (near_pole(t), near_pole(-t)) if near_pole is not None else (f(p + t), f(p - t))
        total += float(np.sum(wt * (fp * weight(p + t) + fm * weight(p - t))))
    extra = []
    for p, d in windows:
        extra += _graded(p, lo, hi, d, levels=0)
    for s in steep:
        if lo <= s <= hi:
            extra += _graded(s, lo, hi, max_len, levels=48)
    edges = sorted(set(cuts + extra + [e for p, d in windows for e in (p - d, p + d)]))
    edges = np.array(edges)
    # drop the pole windows from the ordinary pieces
    x, w = _gl(edges, max_len)
    for p, d in windows:
        inside = (x > p - d) & (x < p + d)
        w = np.where(inside, 0.0, w)
    fx = f(x)
    fx = np.where(w == 0.0, 0.0, fx)
    return total + float(np.sum(w * fx * weight(x)))


def convolve(prog: StudyProgram, mu: float, sigma: float, kernel: str = "gaussian",
             power: int = 1) -> float:
    """``E[f(mu + sigma W)^power]`` in float64, W the unit-variance ``kernel`` variable
    (the principal value at poles); see the module docstring for the method."""
    if sigma < 0 or not math.isfinite(sigma):
        raise ValueError(f"sigma must be finite and >= 0, got {sigma}")
    f = prog.f if power == 1 else (lambda x: prog.f(x) ** power)
    if sigma == 0.0:
        return float(f(np.array([mu], dtype=np.float64))[0])
    if prog.closed_form is not None and kernel == "gaussian" and power == 1:
        return prog.closed_form(mu, sigma)
    max_len = sigma / 8.0 if prog.wiggle is None else min(sigma / 8.0, prog.wiggle / 8.0)
    reach = _reach(kernel) * sigma
    if prog.period is not None and 2.0 * reach > 4.0 * prog.period:
        return _convolve_periodic(prog, f, mu, sigma, kernel, max_len, power)
    lo, hi = mu - reach, mu + reach
    cuts = prog.points(lo, hi, "breaks") + _kinks(kernel, mu, sigma)
    poles = prog.points(lo, hi, "poles")
    steep = prog.points(lo, hi, "steep")
    with np.errstate(all="ignore"):
        return _integrate(f, lambda x: kernel_pdf(kernel, x - mu, sigma), lo, hi, cuts, poles, steep,
                          max_len, _near(prog, power))


def wrapped_pdf(kernel: str, y: np.ndarray, sigma: float, T: float) -> np.ndarray:
    """The kernel density wrapped onto one period: ``sum_k k_sigma(y + k T)``.

    Gaussian with sigma > T: its Fourier series (converges in a few terms); else the images.
    Box / tent with more than 4000 images: the uniform density 1/T (their deviation from it is
    a fraction ~T/sigma of 1/T, at sigma > 1000 T)."""
    y = np.asarray(y, dtype=np.float64)
    if kernel == "gaussian" and sigma > T:
        n_max = int(math.ceil(T * math.sqrt(20.0) / (math.pi * sigma))) + 1
        acc = np.ones_like(y)
        for n in range(1, n_max + 1):
            acc = acc + 2.0 * math.exp(-2.0 * (math.pi * n * sigma / T) ** 2) * np.cos(2.0 * math.pi * n * y / T)
        return acc / T
    K = int(math.ceil(_reach(kernel) * sigma / T)) + 1
    if K > 4000:
        return np.full_like(y, 1.0 / T)
    acc = np.zeros_like(y)
    for k in range(-K, K + 1):
        acc = acc + kernel_pdf(kernel, y + k * T, sigma)
    return acc


def _convolve_periodic(prog, f, mu, sigma, kernel, max_len, power=1):
    """One period [a, a + T) against the wrapped kernel (sigma much wider than the period)."""
    T = prog.period
    a = math.floor((mu - 0.5 * T) / T) * T
    lo, hi = a, a + T
    cuts = prog.points(lo - 1e-12, hi + 1e-12, "breaks")
    if kernel != "gaussian":
        h = _reach(kernel) * sigma
        kinks = [mu - h, mu + h] + ([mu] if kernel == "tent" else [])
        K = int(math.ceil(h / T)) + 1
        if K <= 4000:
            cuts += [((k - a) % T) + a for k in kinks]
    poles = prog.points(lo, hi, "poles")
    steep = prog.points(lo, hi, "steep")
    ml = min(max_len, T / 64.0)
    with np.errstate(all="ignore"):
        return _integrate(f, lambda x: wrapped_pdf(kernel, x - mu, sigma, T), lo, hi, cuts, poles, steep,
                          ml, _near(prog, power))


def _near(prog: StudyProgram, power: int):
    if prog.near_pole is None:
        return None
    return prog.near_pole if power == 1 else (lambda t: prog.near_pole(t) ** power)


def reference_table(prog: StudyProgram, mus: Sequence[float], sigmas: Sequence[float],
                    kernel: str = "gaussian") -> np.ndarray:
    """``convolve`` on the (mu, sigma) grid: shape (len(mus), len(sigmas))."""
    return np.array([[convolve(prog, float(m), float(s), kernel) for s in sigmas] for m in mus])


# ---------------------------------------------------------------------------------------
# the rules
# ---------------------------------------------------------------------------------------
def replicas(mu: np.ndarray, n: int) -> np.ndarray:
    """``n`` float32 copies of each mu moved by 0..n-1 ulps (independent mc seeds), shape (len(mu), n)."""
    mu = np.asarray(mu, dtype=np.float32)
    out = np.empty((len(mu), n), dtype=np.float32)
    cur = mu.copy()
    for r in range(n):
        out[:, r] = cur
        cur = np.nextafter(cur, np.float32(np.inf))
    return out


@dataclass
class RuleResult:
    """Per (mu, sigma, replica) mean and variance of one rule (float64 arrays)."""

    rule: str
    mean: np.ndarray            # (n_mu, n_sigma, R)
    var: np.ndarray
    error: str | None = None    # the rule could not be built (e.g. an op without it)


def evaluate_rule(prog: StudyProgram, rule: str, mus: Sequence[float], sigmas: Sequence[float],
                  reps: int = REPLICAS, samples: int = MC_SAMPLES) -> RuleResult:
    """The smoothed program's (mean, var) for every (mu, sigma, replica), one Dr.Jit evaluation."""
    import mi_bandlimit as mb
    from drjit.llvm.ad import Float
    M = replicas(np.asarray(mus, dtype=np.float64), reps)                 # (n_mu, R)
    n_mu, n_s = len(mus), len(sigmas)
    mu_l = np.broadcast_to(M[:, None, :], (n_mu, n_s, reps)).ravel()
    s_l = np.broadcast_to(np.asarray(sigmas, dtype=np.float32)[None, :, None], (n_mu, n_s, reps)).ravel()
    try:
        g = mb.smooth(prog.shader, rule=rule, samples=samples)
    except ValueError as e:
        nan = np.full((n_mu, n_s, reps), np.nan)
        return RuleResult(rule, nan, nan, error=str(e))
    mean, var = g.stats(Float(mu_l), sigma=Float(s_l))
    shape = (n_mu, n_s, reps)
    return RuleResult(rule, np.array(mean, dtype=np.float64).reshape(shape),
                      np.array(var, dtype=np.float64).reshape(shape))


# ---------------------------------------------------------------------------------------
# measures
# ---------------------------------------------------------------------------------------
def scale(prog: StudyProgram, ref: np.ndarray) -> np.ndarray:
    """The error's denominator: 1 (bounded programs) or max(|reference|, 1)."""
    ref = np.asarray(ref, dtype=np.float64)
    return np.ones_like(ref) if prog.bounded else np.maximum(np.abs(ref), 1.0)


def measure(prog: StudyProgram, res: RuleResult, ref: np.ndarray) -> dict:
    """Bias, noise, total error (scaled, RMS over the test points) and NaN fraction per sigma.

    ``ref``: (n_mu, n_sigma) reference means. Non-finite lanes count in ``nan`` and are left
    out of bias and noise (a sigma where every lane is NaN has bias = noise = NaN)."""
    m, v = res.mean, res.var
    bad = ~np.isfinite(m) | ~np.isfinite(v) | (v < 0)
    nan_frac = bad.mean(axis=(0, 2))
    mm = np.where(bad, np.nan, m)
    with np.errstate(invalid="ignore"):
        centre = np.nanmean(mm, axis=2) if not bad.all() else np.full(ref.shape, np.nan)
        spread = np.nanstd(mm, axis=2, ddof=1) if mm.shape[2] > 1 else np.zeros(ref.shape)
    sc = scale(prog, ref)
    b = (centre - ref) / sc
    nz = spread / sc

    def rms(a):
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(a)
            cnt = ok.sum(axis=0)
            s = np.where(ok, a * a, 0.0).sum(axis=0)
            return np.where(cnt > 0, np.sqrt(s / np.maximum(cnt, 1)), np.nan)

    bias, noise = rms(b), rms(nz)
    total = np.sqrt(bias ** 2 + noise ** 2)
    worst = np.nanmax(np.sqrt(b ** 2 + nz ** 2), axis=0) if np.isfinite(b).any() else np.full(len(bias), np.nan)
    return {"bias": bias, "noise": noise, "error": total, "max_error": worst, "nan": nan_frac,
            "centre": centre}


def intervals(sigmas: Sequence[float], flags: Sequence[bool]) -> list[tuple[float, float]]:
    """Maximal runs of consecutive True flags as (first sigma, last sigma)."""
    out, start = [], None
    prev = None
    for s, f in zip(sigmas, flags):
        if f and start is None:
            start = s
        if not f and start is not None:
            out.append((start, prev))
            start = None
        prev = s
    if start is not None:
        out.append((start, prev))
    return out


def breakdown(prog: StudyProgram, sigmas: Sequence[float], m: dict, tol: float = TOLERANCE) -> dict:
    """Where a rule breaks: sigma intervals with error > tol or NaN, the worst point, the
    dominant failure (``nan | bias | noise``) and the error at the smallest and largest sigma."""
    err, bias, noise, nan = (np.asarray(m[k]) for k in ("error", "bias", "noise", "nan"))
    broken = (nan > 0) | ~np.isfinite(err) | (err > tol)
    iv = intervals(sigmas, broken.tolist())
    finite = np.isfinite(err)
    k = int(np.nanargmax(np.where(finite, err, -1.0))) if finite.any() else 0
    if nan.any():
        kind = "nan"
    elif not broken.any():
        kind = "ok"
    else:
        sel = broken & finite
        kind = "noise" if np.nanmean(noise[sel] ** 2) > np.nanmean(bias[sel] ** 2) else "bias"
    pos = [i for i, s in enumerate(sigmas) if s > 0]
    return {"broken": iv, "kind": kind, "max_error": float(err[k]) if finite.any() else None,
            "max_at": float(sigmas[k]), "nan_sigmas": [float(s) for s, n in zip(sigmas, nan) if n > 0],
            "error_sigma0": float(err[0]) if finite[0] else None,
            "error_small": float(err[pos[0]]) if pos and finite[pos[0]] else None,
            "error_large": float(err[-1]) if finite[-1] else None,
            "feature": prog.feature}


def _fmt(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "NaN"
    if x == 0:
        return "0"
    return f"{x:.2g}" if (1e-3 <= abs(x) < 1e4) else f"{x:.1e}"


def describe(prog: StudyProgram, rule: str, b: dict, tol: float = TOLERANCE) -> str:
    """One sentence: where the rule breaks on this program (measured)."""
    if b.get("unavailable"):
        return f"{rule}: not available ({b['unavailable']})"
    feat = prog.feature
    if b["kind"] == "ok":
        return (f"{rule}: within {tol:g} for every sigma (worst {_fmt(b['max_error'])} at sigma "
                f"{_fmt(b['max_at'])} = {_fmt(b['max_at'] / feat)} x feature)")
    parts = []
    for lo, hi in b["broken"]:
        if lo == hi:
            parts.append(f"sigma {_fmt(lo)} ({_fmt(lo / feat)} x feature)")
        else:
            parts.append(f"sigma {_fmt(lo)}..{_fmt(hi)} ({_fmt(lo / feat)}..{_fmt(hi / feat)} x feature)")
    what = {"nan": "NaN or negative variance", "bias": "bias", "noise": "noise"}[b["kind"]]
    s = (f"{rule}: breaks ({what}) at {', '.join(parts)}; worst {_fmt(b['max_error'])} at sigma "
         f"{_fmt(b['max_at'])}; at the largest sigma {_fmt(b['error_large'])}")
    if b["nan_sigmas"]:
        s += f"; non-finite output at {len(b['nan_sigmas'])} sigma(s) from {_fmt(min(b['nan_sigmas']))}"
    return s


# ---------------------------------------------------------------------------------------
# the study
# ---------------------------------------------------------------------------------------
@dataclass
class ProgramStudy:
    """Everything measured on one program."""

    program: StudyProgram
    sigmas: tuple[float, ...]
    reference: np.ndarray                       # (n_mu, n_sigma)
    mismatch: dict[str, np.ndarray] = field(default_factory=dict)   # box / tent vs Gaussian
    results: dict[str, RuleResult] = field(default_factory=dict)
    measures: dict[str, dict] = field(default_factory=dict)
    breakdowns: dict[str, dict] = field(default_factory=dict)
    seconds: float = 0.0

    def to_json(self) -> dict:
        p = self.program
        def arr(a):
            return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, dtype=float).ravel()]
        return {"name": p.name, "title": p.title, "feature": p.feature, "bounded": p.bounded,
                "mus": list(p.mus), "sigmas": list(self.sigmas), "note": p.note,
                "reference": [arr(r) for r in self.reference],
                "mismatch": {k: arr(v) for k, v in self.mismatch.items()},
                "rules": {r: {**{k: arr(v) for k, v in m.items() if k != "centre"},
                              "breakdown": self.breakdowns[r],
                              "sentence": describe(p, r, self.breakdowns[r])}
                          for r, m in self.measures.items()},
                "seconds": self.seconds}


def study_program(prog: StudyProgram, sigmas: Sequence[float] = SIGMAS, rules: Sequence[str] = RULES,
                  reps: int = REPLICAS, mismatch: bool = True) -> ProgramStudy:
    """Reference, every rule, measures and breakdowns for one program."""
    t0 = _time.perf_counter()
    mus32 = np.asarray(prog.mus, dtype=np.float32).astype(np.float64)   # what the rules see
    sig32 = np.asarray(sigmas, dtype=np.float32).astype(np.float64)
    ref = reference_table(prog, mus32, sig32)
    st = ProgramStudy(prog, tuple(float(s) for s in sig32), ref)
    if mismatch:
        for k in ("box", "tent"):
            other = reference_table(prog, mus32, sig32, kernel=k)
            d = (other - ref) / scale(prog, ref)
            st.mismatch[k] = np.sqrt(np.mean(d * d, axis=0))
    for r in rules:
        res = evaluate_rule(prog, r, mus32, sig32, reps=reps)
        st.results[r] = res
        if res.error:
            st.measures[r] = {k: np.full(len(sig32), np.nan) for k in ("bias", "noise", "error", "max_error", "nan")}
            st.breakdowns[r] = {"unavailable": res.error, "kind": "unavailable", "broken": [], "nan_sigmas": []}
            continue
        m = measure(prog, res, ref)
        st.measures[r] = m
        st.breakdowns[r] = breakdown(prog, st.sigmas, m)
    st.seconds = _time.perf_counter() - t0
    return st


# ---------------------------------------------------------------------------------------
# charts
# ---------------------------------------------------------------------------------------
COLOURS = {"none": "black", "dorn": "tab:red", "gaussian": "tab:green", "box": "tab:purple",
           "tent": "tab:orange", "mc": "tab:blue"}
FLOOR = 1e-7
NOISE_SHOWN = 1e-4        # noise curves drawn where the noise passes this and a tenth of the error
                          # (float32 ulp effects of the deterministic rules stay hidden)


def chart(st: ProgramStudy, path: Path, tol: float = TOLERANCE) -> Path:
    """Two panels: left, the smoothed value at one test point (reference and every rule) vs
    sigma; right, the scaled error (solid: total; dotted: noise; red X: NaN) vs sigma, with the
    box / tent kernel mismatch, the tolerance and the feature size. sigma = 0 is drawn at the
    left edge (a broken axis)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    prog = st.program
    s = np.asarray(st.sigmas)
    pos = s > 0
    s0 = s[pos].min() / 10.0
    xs = np.where(pos, s, s0)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 5.0), dpi=100)
    i = 1 if len(prog.mus) > 2 else 0       # a test point near the feature
    mu = float(np.float32(prog.mus[i]))
    ax0.plot(xs, st.reference[i], "-", color="grey", lw=5, alpha=0.45, label="reference (float64 convolution)")
    for r, res in st.results.items():
        if res.error:
            continue
        ax0.plot(xs, np.nanmean(res.mean[i], axis=1), "-", color=COLOURS[r], lw=1.2, marker=".", ms=3,
                 label=r)
    ax0.set_xscale("log")
    if not prog.bounded:
        ax0.set_yscale("symlog", linthresh=1.0)
    ax0.set_xlabel("sigma (leftmost point: sigma = 0)")
    ax0.set_ylabel("smoothed mean (mean of the replicas)")
    ax0.set_title(f"{prog.title} at mu = {mu:.4g}", fontsize=9)
    handles = {}
    top = 1.0
    for r, m in st.measures.items():
        if st.results[r].error:
            continue
        e = np.maximum(np.asarray(m["error"], dtype=float), FLOOR)
        ax1.plot(xs, e, "-", color=COLOURS[r], lw=1.4, marker="o", ms=3)
        top = max(top, float(np.nanmax(e)) if np.isfinite(e).any() else 0.0)
        nz = np.nan_to_num(np.asarray(m["noise"], dtype=float), nan=0.0)
        err = np.nan_to_num(np.asarray(m["error"], dtype=float), nan=0.0)
        if np.any((nz > NOISE_SHOWN) & (nz > 0.1 * err)):
            h, = ax1.plot(xs, np.maximum(nz, FLOOR), ":", color=COLOURS[r], lw=1.6)
            handles[f"{r}: noise part"] = h
        bad = np.asarray(m["nan"]) > 0
        if bad.any():
            h, = ax1.plot(xs[bad], np.full(bad.sum(), 2.0 * max(top, 1.0)), "X", color=COLOURS[r], mec="red", ms=9)
            handles[f"{r}: NaN / negative variance"] = h
    for k, ls in (("box", "--"), ("tent", "-.")):
        if k in st.mismatch:
            h, = ax1.plot(xs, np.maximum(st.mismatch[k], FLOOR), ls, color="grey", lw=1)
            handles[f"{k} kernel vs Gaussian (mismatch)"] = h
    ax1.axhline(tol, color="0.4", lw=0.9, ls=":")
    ax1.text(xs[-1], tol * 1.2, f"tolerance {tol:g}", fontsize=7, color="0.3", ha="right")
    for ax in (ax0, ax1):
        ax.axvline(prog.feature, color="tan", lw=1, ls="--")
        ax.axvspan(s0 / 3, s0 * 3, color="0.93", zorder=0)
        ax.grid(True, which="major", alpha=0.25)
    ax1.text(prog.feature * 1.15, FLOOR * 2, "feature size", fontsize=7, color="tan", rotation=90, va="bottom")
    ax1.set_xscale("log")
    ax1.set_yscale("log")
    ax1.set_ylim(FLOOR / 2, min(1e12, max(10.0, 4.0 * top)))
    ax1.set_xlabel("sigma (leftmost point: sigma = 0)")
    ax1.set_ylabel("error: RMS over test points, " + ("absolute" if prog.bounded else "/ max(|ref|, 1)"))
    ax1.set_title(f"{prog.title}: error vs the float64 Gaussian convolution", fontsize=9)
    h0, l0 = ax0.get_legend_handles_labels()
    fig.legend(h0 + list(handles.values()), l0 + list(handles), loc="lower center", ncol=5, fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, 0.035))
    fig.text(0.5, 0.005, "solid: error (bias and noise); dotted: its noise part; X: non-finite output; "
             "grey: how far the box / tent kernels' own convolution is from the Gaussian's",
             ha="center", fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------------------
def summary_markdown(studies: Sequence[ProgramStudy] | Sequence[dict], tol: float = TOLERANCE,
                     image_prefix: str = "") -> str:
    """The text summary: per program, where each rule breaks (from the measurements)."""
    lines = []
    for st in studies:
        d = st if isinstance(st, dict) else st.to_json()
        lines.append(f"### `{d['title']}` (feature size {d['feature']:g})\n")
        if image_prefix is not None:
            lines.append(f"![{d['name']}]({image_prefix}stability_{d['name']}.png)\n")
        lines.append(f"{d['note']}\n")
        for r in RULES:
            if r in d["rules"]:
                lines.append(f"- {d['rules'][r]['sentence']}")
        lines.append("")
    return "\n".join(lines)


def table_markdown(studies: Sequence[dict], tol: float = TOLERANCE) -> str:
    """Rules x programs: the first sigma (in feature units) where the error passes tol, or ok."""
    head = "| program | " + " | ".join(RULES) + " |"
    lines = [head, "|---|" + "---|" * len(RULES)]
    for d in studies:
        cells = []
        for r in RULES:
            b = d["rules"].get(r, {}).get("breakdown", {})
            if b.get("unavailable"):
                cells.append("n/a")
            elif b.get("kind") == "ok":
                cells.append("ok")
            else:
                lo = b["broken"][0][0] if b["broken"] else None
                tag = {"nan": "NaN", "bias": "bias", "noise": "noise"}.get(b.get("kind"), "?")
                cells.append(f"{tag} from {_fmt(lo / d['feature'])}x" if lo else f"{tag} at sigma 0")
        lines.append(f"| `{d['title']}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run(names: Sequence[str] | None = None, docs: Path = ROOT / "docs",
        out: Path = ROOT / "results" / "stability", sigmas: Sequence[float] = SIGMAS,
        reps: int = REPLICAS, progress: bool = True) -> dict:
    """Run the study on ``names`` (default all), write ``docs/stability_<name>.png`` and
    ``out/stability.json`` + ``out/summary.md``; returns the JSON content."""
    progs = programs()
    names = list(names or progs)
    unknown = [n for n in names if n not in progs]
    if unknown:
        raise ValueError(f"unknown stability program(s) {unknown}; allowed: {', '.join(progs)}")
    docs, out = Path(docs), Path(out)
    studies = []
    for k, n in enumerate(names):
        st = study_program(progs[n], sigmas, reps=reps)
        chart(st, docs / f"stability_{n}.png")
        studies.append(st.to_json())
        if progress:
            print(f"[stability {k + 1}/{len(names)}] {n}: {st.seconds:.1f} s", file=sys.stderr, flush=True)
    import platform
    data = {"format": "mi_bandlimit-stability", "version": 1, "date": _dt.datetime.now().isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {platform.processor() or platform.system()}",
            "tolerance": TOLERANCE, "replicas": reps, "mc_samples": MC_SAMPLES,
            "command": "python -m tuning.stability" + (f" --programs {','.join(names)}" if names != list(progs) else ""),
            "programs": studies}
    out.mkdir(parents=True, exist_ok=True)
    from .checkpoint import write_json
    write_json(out / "stability.json", data)
    (out / "summary.md").write_text(table_markdown(studies) + "\n\n" + summary_markdown(studies, image_prefix=None))
    return data


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tuning.stability", description=__doc__.split("\n\n")[0])
    ap.add_argument("--programs", default=None, help="comma-separated subset of: " + ", ".join(
        ("step", "fract", "sign_sin", "pow50", "inv", "sqrt", "tan", "sin_x2", "nested_fract", "select")))
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="folder of the charts (default docs/)")
    ap.add_argument("--out", default=str(ROOT / "results" / "stability"), help="folder of stability.json")
    ap.add_argument("--replicas", type=int, default=REPLICAS)
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.programs.split(",")] if args.programs else None
    try:
        data = run(names, Path(args.docs), Path(args.out), reps=args.replicas)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(table_markdown(data["programs"]))
    print(f"wrote {args.out}/stability.json and {args.docs}/stability_*.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
