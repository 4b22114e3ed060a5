"""Noise ops with their own smoothing rules: Gabor noise and a lattice (value) noise.

Both are *sparse convolution noise* (Lewis 1989): a sum of kernels placed at
random impulses of a lattice of cells, each with a random weight,

    N(x) = norm * sum_i w_i g(x - x_i),        g(d) = K exp(-alpha |d|^2 / 2) cos(w . d)

with w_i uniform in [-1, 1]. Gabor noise (Lagae, Lefebvre, Drettakis & Dutre
2009) uses ``alpha = 2 pi a^2`` and the carrier ``w = 2 pi F0 (cos omega0,
sin omega0)``, impulses jittered in their cells at Lagae's density (``impulses``
per disc of the radius where the envelope is 5%); the lattice noise puts one
Gaussian bump (``w = 0``, std-dev 0.45 cells) on every lattice point, a smooth
"value noise" whose octaves (``vnoise(2^k u, 2^k v)``) sum to fBm. The plain
op sums the impulses whose envelope exceeds 5e-3 (Gabor; 5e-5 for the lattice).

Because every kernel is a Gaussian times a cosine, its convolution with the
footprint Gaussian N(0, S) (S the 2x2 covariance of (u, v)) has a closed form
(Lagae et al. 2009 filter their noise the same way; derived here by completing
the square, and checked against quadrature in tests/test_gabor.py)::

    D = I + alpha S,   m = mean displacement to the impulse
    E[g(m + Y)] = K det(D)^(-1/2) exp(-alpha m^T D^-1 m / 2 - w^T D^-1 S w / 2) cos(w^T D^-1 m)

and g^2 = K^2 exp(-alpha |d|^2) (1 + cos(2 w . d)) / 2 is two such kernels
(``alpha -> 2 alpha``, carriers ``0`` and ``2 w``). The rule (summing one more
ring of cells than the plain op, for the impulses a wide footprint reaches) returns

    mean = norm sum_i w_i E[g_i]                                   (exact)
    var  = G^T S G + sum_i w_i^2 (Var[g_i] - grad(E g_i)^T S grad(E g_i))

with G = norm sum_i w_i grad(E g_i) the gradient of the filtered mean. The
first term is the delta-method variance, exact to first order in S for this
realisation of the noise; the sum is the independent-impulse variance (the
cross terms between impulses have expectation 0 over the independent weights)
minus its own first-order part, so it only adds what the linearisation misses
and takes over for wide footprints. As the footprint grows the mean fades to 0
and the variance rises to the noise's own: octaves fade out exactly as
convolution says, with no hand-tuned frequency clamp. A cell all of whose filtered
kernels stay below the plain op's cut (5e-3, Gabor) on every lane of a SIMD packet is
skipped, hashes included; each term of its impulses is at most about that
(:func:`_far_cells`).

The ops are added to the smoothing core with :func:`mi_bandlimit.register_op`
only: this module is the worked example of a user-defined op with its own rule.
One rule serves every kernel (``every_kernel``): the Gaussian formula above with the
footprint of the kernel's covariance (moment-matched: a box or tent filter of a
Gaussian-envelope kernel has no closed form, and the two differ only at fourth order in the
footprint, where the noise has already faded); ``none``, ``dorn`` and ``mc`` come with every op.

Parameters (static, baked into the IR node): ``gabor``:
``(K, a, F0, omega0, impulses_per_kernel, period, seed)``; ``vnoise``:
``(period, seed)``. ``period`` must be a power of two.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any, Callable

import drjit as dr

from .. import ops as o
from .. import primitives as P
from ..periodic.branch import choose
from ..rules import register_op
from ..rules.base import every_kernel
from ._hash import INV_2_24, lowbias32

# --- the paper's bricks noise: K=1, a=0.05, F0=0.05, omega0=0, 64 impulses, period 256 ---
GABOR_DEFAULTS = (1.0, 0.05, 0.05, 0.0, 64.0, 256.0, 0.0)
VNOISE_DEFAULTS = (256.0, 0.0)
VNOISE_WIDTH = 0.45        # std-dev of each lattice bump, in cells


@dataclass(frozen=True)
class Layout:
    """Where a noise's kernels sit and what each looks like (derived from the op's params).

    Attributes:
        cell: lattice cell size in input units.
        offsets: cells searched per axis, relative to b = floor(x / cell + centre).
        centre: 0.5 anchors the search at the nearest lattice corner (jittered impulses:
            offsets -3..2 sum every impulse closer than 2.5 cells), 0 at the cell's own
            corner (lattice points: offsets -1..2 sum every point closer than 2 cells).
        per_cell: impulses per cell.
        jitter: impulses uniform in their cell (Gabor) or on the lattice point (vnoise).
        alpha: envelope exp(-alpha |d|^2 / 2).
        wx, wy: carrier angular frequency (0 for vnoise).
        K: kernel amplitude.
        norm: output scale, 1 / (3 sigma_N) for Gabor (so N is mostly in [-1, 1]).
        period: cells repeat with this period (power of two).
        salt: seed mixed into every cell hash.
        rule_ring: cells the smoothing rule sums beyond ``offsets`` on every side.
        rule_skip: the rule skips a cell where every filtered kernel in it stays below this
            on every lane of a SIMD packet (0: never).
    """

    cell: float
    offsets: tuple[int, ...]
    centre: float
    per_cell: int
    jitter: bool
    alpha: float
    wx: float
    wy: float
    K: float
    norm: float
    period: int
    salt: int
    rule_ring: int = 0
    rule_skip: float = 0.0

    def widened(self) -> "Layout":
        """The layout the smoothing rule sums over: ``rule_ring`` more cells on every side, so
        that impulses a wide footprint reaches are included."""
        if self.rule_ring == 0:
            return self
        k = self.rule_ring
        offs = tuple(range(self.offsets[0] - k, self.offsets[-1] + k + 1))
        return dataclasses.replace(self, offsets=offs, rule_ring=0)


def _check_period(period: float, op: str) -> int:
    p = int(period)
    if p != period or p < 1 or p & (p - 1):
        raise ValueError(f"{op}: period must be a power of two (e.g. 256), got {period!r}")
    return p


GABOR_CUTOFF = 5e-3      # the Gabor envelope is cut where it falls below this
GABOR_REACH = 3          # 6 x 6 cells around the nearest corner
RULE_RING = 1            # the rule sums one more ring of cells (wide footprints reach them)


@functools.lru_cache(maxsize=64)
def gabor_layout(params: tuple) -> Layout:
    """Layout of Gabor noise: the density of Lagae et al. 2009 (``impulses`` per disc of the
    kernel radius r = sqrt(-ln 0.05 / pi) / a), in cells sized so that the 6 x 6 cells around
    the nearest corner hold every impulse whose envelope exceeds 5e-3 (radius R =
    sqrt(2 ln 200 / alpha), cell = R / 2.5). Fixed count per cell (stratified Poisson)."""
    K, a, F0, omega0, impulses, period, seed = (float(x) for x in params)
    if not a > 0:
        raise ValueError(f"gabor: bandwidth a must be > 0, got {a}")
    if not impulses >= 1:
        raise ValueError(f"gabor: impulses must be >= 1, got {impulses}")
    r = math.sqrt(-math.log(0.05) / math.pi) / a
    density = impulses / (math.pi * r * r)
    alpha = 2.0 * math.pi * a * a
    R = math.sqrt(-2.0 * math.log(GABOR_CUTOFF) / alpha)
    cell = R / (GABOR_REACH - 0.5)
    per_cell = max(1, int(round(density * cell * cell)))
    wx = 2.0 * math.pi * F0 * math.cos(omega0)
    wy = 2.0 * math.pi * F0 * math.sin(omega0)
    # noise variance: density E[w^2] int g^2 = (n / c^2) (1/3) K^2 pi / (2 alpha) (1 + e^(-|w|^2 / alpha))
    var = per_cell / (cell * cell) / 3.0 * K * K * math.pi / (2.0 * alpha) * (
        1.0 + math.exp(-(wx * wx + wy * wy) / alpha))
    return Layout(cell=cell, offsets=tuple(range(-GABOR_REACH, GABOR_REACH)), centre=0.5,
                  per_cell=per_cell, jitter=True, alpha=alpha, wx=wx, wy=wy, K=K,
                  norm=1.0 / (3.0 * math.sqrt(var)), period=_check_period(period, "gabor"),
                  salt=int(seed) & 0xFFFF, rule_ring=RULE_RING, rule_skip=GABOR_CUTOFF)


@functools.lru_cache(maxsize=64)
def vnoise_layout(params: tuple) -> Layout:
    """Lattice noise: one bump of std-dev 0.45 cells per integer lattice point; the 4 x 4 points
    around the cell (every bump above exp(-2^2 / (2 0.45^2)) = 5e-5)."""
    period, seed = (float(x) for x in params)
    alpha = 1.0 / (VNOISE_WIDTH * VNOISE_WIDTH)
    var = 1.0 / 3.0 * math.pi / (2.0 * alpha) * 2.0      # density 1, w = 0
    return Layout(cell=1.0, offsets=(-1, 0, 1, 2), centre=0.0, per_cell=1, jitter=False,
                  alpha=alpha, wx=0.0, wy=0.0, K=1.0, norm=1.0 / (2.0 * math.sqrt(var)),
                  period=_check_period(period, "vnoise"), salt=(int(seed) & 0xFFFF) + 0x5EED0000,
                  rule_ring=RULE_RING)


# ---- impulse enumeration ---------------------------------------------------------------------------
def _types(*xs):
    for x in xs:
        if dr.is_array_v(x):
            Float = dr.float32_array_t(type(x))
            return Float, dr.uint32_array_t(Float), dr.int32_array_t(Float)
    return None


GOLDEN = 0x9E3779B9
UNROLL_WITH_GRADIENTS = 64   # impulses: a sum this short is unrolled where its inputs carry derivatives


def _impulse_sum(L: Layout, u, v, contrib: Callable, n_out: int, far: Callable | None = None,
                  like: tuple = ()):
    """sum over every impulse i near (u, v) of ``contrib(dx, dy, w)`` (a tuple of n_out values).

    (dx, dy) = x - x_i in input units, w the impulse's weight in [-1, 1]. One symbolic Dr.Jit
    loop over the neighbourhood cells x impulses (the kernel stays small whatever the count);
    impulse j of cell c draws its numbers from lowbias32 of (hash(c) + j * golden ratio).
    ``far(gx, gy)``: lanes where every impulse of a cell whose box lies (gx, gy) away (per axis,
    input units) adds nothing worth computing; a SIMD packet all of whose lanes hold it skips
    the impulse, hashes included (``like``: the arrays ``contrib`` reads besides its arguments,
    see :func:`mi_bandlimit.periodic.branch.choose`).
    """
    Float, UInt32, Int32 = _types(u, v)
    cu, cv = u / L.cell, v / L.cell
    fu_, fv_ = dr.floor(cu + L.centre), dr.floor(cv + L.centre)   # the search anchor b
    iu, iv = Int32(fu_), Int32(fv_)
    fu, fv = cu - fu_, cv - fv_
    mask = L.period - 1
    n_off = len(L.offsets)
    off0 = L.offsets[0]
    total = n_off * n_off * L.per_cell
    per = L.per_cell

    def cond(k, *acc):
        return k < total

    def body(k, *acc):
        cell = k // per
        j = k - cell * per
        ci = cell % n_off
        cj = cell // n_off
        di = Int32(ci) + off0
        dj = Int32(cj) + off0
        ox, oy = fu - Float(di), fv - Float(dj)

        def impulse():
            seed = lowbias32(UInt32((iu + di) & mask) + UInt32((iv + dj) & mask) * L.period + L.salt)
            s = lowbias32(seed + j * GOLDEN)
            dx, dy = ox, oy
            if L.jitter:
                sx = lowbias32(s ^ 0x68E31DA4)
                sy = lowbias32(s ^ 0xB5297A4D)
                dx = dx - Float(sx >> 8) * INV_2_24
                dy = dy - Float(sy >> 8) * INV_2_24
            w = Float(s >> 8) * (2.0 * INV_2_24) - 1.0
            return tuple(contrib(dx * L.cell, dy * L.cell, w))

        def zeros():
            return tuple(dr.zeros(Float, dr.width(ox)) for _ in range(n_out))

        if far is None:
            c = impulse()
        else:
            # the impulse lies in [o - 1, o] (jittered) or at o, in cells, per axis
            gx, gy = ((dr.maximum(dr.maximum(o - 1.0, -o), 0.0) if L.jitter else dr.abs(o)) * L.cell
                      for o in (ox, oy))
            c = choose(~far(gx, gy), impulse, zeros, like=(ox, oy, iu, iv, *like))
        return (k + 1, *[a + b for a, b in zip(acc, c)])

    zero = dr.zeros(Float, dr.width(fu))
    if total <= UNROLL_WITH_GRADIENTS and (dr.grad_enabled(u) or dr.grad_enabled(v)):
        state = (UInt32(0), *([zero] * n_out))
        for _ in range(total):
            state = body(*state)
        return state[1:]
    state = dr.while_loop(state=(dr.zeros(UInt32, dr.width(fu)), *([zero] * n_out)),
                          cond=cond, body=body, label=f"noise_{L.salt:x}",
                          max_iterations=-1)   # a sum: reverse-mode AD may replay it
    return state[1:]


def _as_arrays(u, v):
    t = _types(u, v)
    if t is None:       # constant folding: two Python floats
        from drjit.llvm import Float
        return Float(float(u)), Float(float(v)), True
    Float = t[0]
    return (u if dr.is_array_v(u) else Float(u)), (v if dr.is_array_v(v) else Float(v)), False


def _scalar_out(x, scalar: bool):
    return float(x[0]) if scalar else x


def _noise_plain(layout_of):
    def plain(u, v, *params):
        L = layout_of(params)
        u, v, scalar = _as_arrays(u, v)
        carrier = L.wx != 0.0 or L.wy != 0.0

        def contrib(dx, dy, w):
            env = dr.exp(-0.5 * L.alpha * (dx * dx + dy * dy))
            if carrier:
                env = env * dr.cos(L.wx * dx + L.wy * dy)
            return (w * env,)
        (total,) = _impulse_sum(L, u, v, contrib, 1)
        return _scalar_out(total * (L.K * L.norm), scalar)
    return plain


class _Filter:
    """The footprint-dependent constants of the closed form, shared by all impulses."""

    def __init__(self, alpha: float, wx: float, wy: float, s11, s12, s22) -> None:
        d11 = 1.0 + alpha * s11
        d12 = alpha * s12
        d22 = 1.0 + alpha * s22
        det = dr.maximum(d11 * d22 - d12 * d12, 1e-12)
        inv = 1.0 / det
        self.i11, self.i12, self.i22 = d22 * inv, -d12 * inv, d11 * inv      # D^-1
        self.alpha = alpha
        self.cx = self.i11 * wx + self.i12 * wy                               # D^-1 w
        self.cy = self.i12 * wx + self.i22 * wy
        # w^T D^-1 S w with S w = (s11 wx + s12 wy, s12 wx + s22 wy)
        swx = s11 * wx + s12 * wy
        swy = s12 * wx + s22 * wy
        quad = self.cx * swx + self.cy * swy
        self.peak = dr.rsqrt(det)                     # the envelope's amplitude before the carrier's
        self.amp = self.peak * dr.exp(-0.5 * quad)
        self.carrier = wx != 0.0 or wy != 0.0

    def envelope(self, dx, dy):
        q = self.i11 * dx * dx + 2.0 * self.i12 * dx * dy + self.i22 * dy * dy
        return dr.exp(-0.5 * self.alpha * q)

    def mean(self, dx, dy):
        """E[exp(-alpha |d|^2/2) cos(w . d)] over d ~ N((dx, dy), S)."""
        e = self.amp * self.envelope(dx, dy)
        if self.carrier:
            e = e * dr.cos(self.cx * dx + self.cy * dy)
        return e

    def mean_grad(self, dx, dy):
        """The filtered kernel and its gradient in m: e [cos(c.m) (-alpha D^-1 m) - sin(c.m) c]."""
        e = self.amp * self.envelope(dx, dy)
        ax = -self.alpha * (self.i11 * dx + self.i12 * dy)
        ay = -self.alpha * (self.i12 * dx + self.i22 * dy)
        if not self.carrier:
            return e, e * ax, e * ay
        ph = self.cx * dx + self.cy * dy
        c, s = dr.cos(ph), dr.sin(ph)
        ec, es = e * c, e * s
        return ec, ec * ax - es * self.cx, ec * ay - es * self.cy


def _noise_rule(layout_of):
    """Gaussian rule: exact filtered mean; variance from the filtered gradient plus the
    independent-impulse correction (see the module docstring)."""
    def rule(kernel, args, cov, params):
        L = layout_of(params).widened()
        u, v, _ = _as_arrays(args[0].mean, args[1].mean)
        s11, s12, s22 = args[0].var, cov, args[1].var
        f1 = _Filter(L.alpha, L.wx, L.wy, s11, s12, s22)
        # g^2 = (1 + cos(2 w.d)) exp(-alpha |d|^2) / 2: kernels with 2 alpha and carriers 0 and 2w
        f2 = _Filter(2.0 * L.alpha, 2.0 * L.wx, 2.0 * L.wy, s11, s12, s22)
        f20 = _Filter(2.0 * L.alpha, 0.0, 0.0, s11, s12, s22)

        def contrib(dx, dy, w):
            m, gx, gy = f1.mean_grad(dx, dy)
            sq = 0.5 * (f20.mean(dx, dy) + f2.mean(dx, dy)) if f1.carrier else f20.mean(dx, dy)
            w2 = w * w
            lin = gx * gx * s11 + 2.0 * gx * gy * s12 + gy * gy * s22      # grad^T S grad
            return w * m, w * gx, w * gy, w2 * dr.maximum(sq - m * m, 0.0), w2 * lin

        mean, gx, gy, diag, diag_lin = _impulse_sum(L, u, v, contrib, 5, _far_cells(L, f1, s11, s12, s22),
                                                    like=(s11, s12, s22))
        delta = gx * gx * s11 + 2.0 * gx * gy * s12 + gy * gy * s22
        var = dr.maximum(delta + diag - diag_lin, 0.0) * (L.K * L.K)
        var = var + (1.0 - _inside_fraction(L, s11, s22)) * _stationary_variance(L, s11, s12, s22)
        return mean * (L.K * L.norm), var * (L.norm * L.norm)
    return rule


def _far_cells(L: Layout, f1: _Filter, s11, s12, s22) -> Callable | None:
    """``far(gx, gy)`` of :func:`_impulse_sum` for the rule (None where ``L.rule_skip`` is 0): a
    kernel at m adds at most p exp(-alpha q / 2) <= L.rule_skip to the mean, p = det(D)^(-1/2),
    where q = m^T D^-1 m >= |m|^2 / lambda_max(D) exceeds 2 ln(p / rule_skip) / alpha; its squared
    kernel (at most det(I + 2 alpha S)^(-1/2) exp(-alpha m^T (I / 2 + alpha S)^-1 m / 2), and
    I / 2 + alpha S <= D) and its gradient are as small."""
    if L.rule_skip <= 0.0:
        return None
    half, diff = 0.5 * (s11 + s22), 0.5 * (s11 - s22)
    lam = 1.0 + L.alpha * (half + dr.sqrt(diff * diff + s12 * s12))        # lambda_max(D)
    reach = (2.0 / L.alpha) * dr.maximum(dr.log(f1.peak * (1.0 / L.rule_skip)), 0.0) * lam
    return lambda gx, gy: gx * gx + gy * gy > reach


def _stationary_variance(L: Layout, s11, s12, s22):
    """Expected Var_X N(X) over the impulses (before ``norm``): lambda E[w^2] (int g^2 - int gbar^2).

    gbar = g * G_S. By Parseval, with M = I / alpha + S, c = |w|^2 / alpha, b = w / alpha:
    int gbar^2 = K^2 pi / (2 alpha^2 sqrt(det M)) (exp(b^T M^-1 b - c) + exp(-c)); at S = 0
    it is int g^2 = K^2 pi / (2 alpha) (1 + exp(-c)).
    """
    a = L.alpha
    c = (L.wx * L.wx + L.wy * L.wy) / a
    m11, m12, m22 = 1.0 / a + s11, s12, 1.0 / a + s22
    det = dr.maximum(m11 * m22 - m12 * m12, 1e-30)
    # b^T M^-1 b with b = w / alpha
    q = (m22 * L.wx * L.wx - 2.0 * m12 * L.wx * L.wy + m11 * L.wy * L.wy) / (det * a * a)
    full = math.pi / (2.0 * a) * (1.0 + math.exp(-c))
    filtered = math.pi / (2.0 * a * a) * dr.rsqrt(det) * (dr.exp(q - c) + math.exp(-c))
    density = L.per_cell / (L.cell * L.cell) / 3.0          # lambda E[w^2], w ~ U[-1, 1]
    return density * (L.K * L.K) * dr.maximum(full - filtered, 0.0)


def _inside_fraction(L: Layout, s11, s22):
    """Share of the variance the summed cells hold: the impulses' contributions spread like
    N(0, S + I / (2 alpha)) around the lookup, and the summed cells (a lattice point owns the
    unit cell around it) reach at least ``half`` from it in u and in v."""
    shift = 0.0 if L.jitter else -0.5
    lo, hi = L.offsets[0] + shift, L.offsets[-1] + 1 + shift
    half = min(-lo - L.centre, hi - (1.0 - L.centre)) * L.cell
    spread = 1.0 / (2.0 * L.alpha)
    fx = dr.erf(half * dr.rsqrt(2.0 * (s11 + spread)))
    fy = dr.erf(half * dr.rsqrt(2.0 * (s22 + spread)))
    return fx * fy


def _noise_deriv(layout_of):
    """Partials of the filtered noise (footprint diag(vars)) with respect to u and v."""
    def deriv(means, vars_, params):
        L = layout_of(params)
        u, v, scalar = _as_arrays(means[0], means[1])
        f = _Filter(L.alpha, L.wx, L.wy, vars_[0], 0.0, vars_[1])

        def contrib(dx, dy, w):
            _, gx, gy = f.mean_grad(dx, dy)
            return w * gx, w * gy
        gu, gv = _impulse_sum(L, u, v, contrib, 2)
        scale = L.K * L.norm
        return _scalar_out(gu * scale, scalar), _scalar_out(gv * scale, scalar)
    return deriv


GABOR = P.Primitive(
    "gabor", 2, _noise_plain(gabor_layout), _noise_deriv(gabor_layout), correlated=True, costly_plain=True,
    params=("K", "a", "F0", "omega0", "impulses", "period", "seed"),
    doc="Gabor noise of (u, v) (Lagae et al. 2009), about [-1, 1]; analytic filtered mean")
VNOISE = P.Primitive(
    "vnoise", 2, _noise_plain(vnoise_layout), _noise_deriv(vnoise_layout), correlated=True, costly_plain=True,
    params=("period", "seed"),
    doc="lattice Gaussian-bump value noise of (u, v), period-1 cells, about [-1, 1]")

# every kernel: the Gaussian closed form at the same covariance (moment-matched, see the docstring)
_GABOR_RULE, _VNOISE_RULE = _noise_rule(gabor_layout), _noise_rule(vnoise_layout)
_MOMENT_MATCHED = "kernels other than the Gaussian: the Gaussian formula at the same covariance"
register_op(GABOR, rules=every_kernel(_GABOR_RULE),
            approximate=f"gaussian: variance exact to first order in the footprint; {_MOMENT_MATCHED}")
register_op(VNOISE, rules=every_kernel(_VNOISE_RULE), approximate=_MOMENT_MATCHED)


# ---- shader-side wrappers --------------------------------------------------------------------------
def gabor(u, v, K: float = 1.0, a: float = 0.05, F0: float = 0.05, omega0: float = 0.0,
          impulses: float = 64.0, period: float = 256.0, seed: float = 0.0) -> Any:
    """Gabor noise N(u, v), mostly in [-1, 1] (Lagae et al. 2009; defaults: the paper's bricks).

    Kernel K exp(-pi a^2 |d|^2) cos(2 pi F0 (d_x cos omega0 + d_y sin omega0)), ``impulses`` per
    kernel disc, cells repeating with ``period``. Smoothed by its analytic filtered mean.
    """
    return o.apply("gabor", (u, v), (float(K), float(a), float(F0), float(omega0), float(impulses),
                                     float(period), float(seed)))


def vnoise(u, v, period: float = 256.0, seed: float = 0.0) -> Any:
    """Lattice value noise of (u, v) with unit cells, mostly in [-1, 1]; smooth (C-infinity)."""
    return o.apply("vnoise", (u, v), (float(period), float(seed)))


def fbm(u, v, octaves: int = 4, lacunarity: float = 2.0, gain: float = 0.5, seed: float = 0.0):
    """Fractal sum sum_k gain^k vnoise(lacunarity^k (u, v)) / sum_k gain^k.

    Each octave is its own ``vnoise`` node, so under smoothing every octave fades out on its own
    once the footprint covers its cells.
    """
    if octaves < 1:
        raise ValueError(f"fbm: octaves must be >= 1, got {octaves}")
    total = 0.0
    amp = 1.0
    norm = 0.0
    f = 1.0
    for k in range(int(octaves)):
        total = total + amp * vnoise(u * f, v * f, seed=seed + 17.0 * k)
        norm += amp
        amp *= gain
        f *= lacunarity
    return total * (1.0 / norm)

