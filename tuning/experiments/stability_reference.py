"""The stability study's programs and their float64 reference convolutions.

Each :class:`StudyProgram` is a small program with a hard feature (a jump, a kink, a pole,
a high power, a chirp), written twice: in :mod:`mi_bandlimit.ops` (what the rules smooth)
and in float64 numpy (the reference integrand). :func:`convolve` computes its convolution
``(f * K_sigma)(mu) = E[f(mu + sigma W)]`` with the Gaussian, box or tent kernel of standard
deviation sigma:

composite 16-point Gauss-Legendre quadrature over ``mu +- 16 sigma`` (the Gaussian's tail past
16 sigma is 1e-57), cut at the program's jumps and kinks and into pieces at most ``sigma / 8``
(and ``wiggle / 8``) wide; graded pieces towards points of infinite slope (``sqrt`` at 0); at
a simple pole (``1/x``, ``tan``) the convolution exists only as a Cauchy principal value,
integrated by pairing ``x = p +- t`` in a window around the pole. Periodic programs at large
sigma integrate one period against the wrapped kernel (images of the kernel, or the wrapped
Gaussian's Fourier series
``(1/T)(1 + 2 sum_n exp(-2 pi^2 n^2 sigma^2 / T^2) cos(2 pi n (x - mu) / T))``). ``sin(x^2)``
uses its closed form ``Im E[exp(i X^2)] = Im exp(i mu^2 / (1 - 2 i sigma^2)) / sqrt(1 - 2 i sigma^2)``.

The study itself (rules against these references) is :mod:`.stability`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from mi_bandlimit.kernels import get_kernel
from mi_bandlimit.oracle import density_breaks, scaled_pdf

GAUSS_REACH = 16.0        # the Gaussian is integrated over mu +- 16 sigma
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)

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
kernel_pdf = scaled_pdf          # density of sigma W at y (float64), from the one oracle
_kinks = density_breaks          # where that density jumps or has a kink


def _reach(kernel: str) -> float:
    """How far (in sigma) the kernel reaches: its support, or GAUSS_REACH for the Gaussian."""
    k = get_kernel(kernel)
    return GAUSS_REACH if math.isinf(k.half_width) else k.support[1]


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
