"""The primitive ops: one row each, declared once.

A primitive is plain data (autodidax style): its name, arity, the plain Dr.Jit
function, its partial derivatives (for the affine correlation rule), where it
is singular (for the sigma limit of the paper's section 4.4) and the range of
its values. Every interpretation -- plain evaluation, each smoothing rule,
constant folding -- looks ops up here; nothing else knows how an op computes.

Plain functions work on Dr.Jit arrays and on Python floats (constant folding
uses the same function). They are the *safe* GLSL ops: arguments outside the
domain are clamped into it (``sqrt(max(x, 0))``, ``asin(clamp(x, -1, 1))``,
``log(max(x, tiny))``, division by ``|b| >= tiny``) so that a shader never
produces NaN, and ``exp`` saturates instead of overflowing.

Grammar of a primitive application in the IR (see :mod:`mi_bandlimit.ir`)::

    op(arg_0, ..., arg_{arity-1}; params)

``params`` are static Python constants baked into the node (the exponent of
``pow``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import drjit as dr

TINY = 1e-30          # smallest |denominator| / log argument
EXP_MAX = 80.0        # exp saturates here (e^80 ~ 5.5e34, finite in float32)
PI = math.pi


def _is_int(p: float) -> bool:
    return float(p).is_integer()


def _safe_den(b):
    """b with |b| >= TINY, keeping its sign (0 counts as positive)."""
    return dr.select(dr.abs(b) < TINY, dr.select(b < 0, -TINY, TINY), b)


def _pow(x, p: float):
    if _is_int(p):
        n = int(p)
        if n == 0:
            return x * 0.0 + 1.0
        if n > 0:
            return dr.power(x, n)
        return 1.0 / dr.power(_safe_den(x), -n)
    # fractional powers are defined for x >= 0 only (negative ones for x >= TINY)
    if p < 0:
        return _in_domain(x > TINY, lambda y: dr.power(y, p), x, 1.0, TINY ** p)
    return _in_domain(x > 0, lambda y: dr.power(y, p), x, 1.0, 0.0)


def _in_domain(inside, f, x, safe: float, outside):
    """f(x) where ``inside``, ``outside`` elsewhere, with f never evaluated (nor differentiated)
    off its domain: f(select(inside, x, safe)). Clamping first (f(max(x, 0))) gives the same
    values, but AD then differentiates f at its singularity, 0 * inf = NaN."""
    return dr.select(inside, f(dr.select(inside, x, safe)), outside)


def _sqrt(x):
    return _in_domain(x > 0, dr.sqrt, x, 1.0, 0.0)


def _unit_sign(x):
    """+-1 with the sign of x, of x's type and without its gradient."""
    one = dr.detach(x) * 0.0 + 1.0
    return dr.select(x > 0, one, -one)


def _asin(x):
    # outside: asin(+-1) in x's precision (float32 pi/2 rounds above the float64 one)
    return _in_domain(dr.abs(x) < 1.0, dr.asin, x, 0.0, dr.asin(_unit_sign(x)))


def _acos(x):
    return _in_domain(dr.abs(x) < 1.0, dr.acos, x, 0.0, dr.acos(_unit_sign(x)))


def _pow_deriv(x, p: float):
    return p * _pow(x, p - 1.0) if p != 0 else x * 0.0


def _gauss_pdf(mu, var):
    """Density of N(0, var) at mu; 0 where var == 0 (derivative of a smoothed step)."""
    v = dr.maximum(var, 1e-30)
    return dr.select(var > 0, dr.exp(-0.5 * mu * mu / v) / dr.sqrt(2.0 * PI * v), 0.0)


def _smooth_sign(mu, var):
    """E[sign X] for X ~ N(mu, var): erf(mu / sqrt(2 var)); sign(mu) at var == 0."""
    plain = dr.select(mu > 0, 1.0, dr.select(mu < 0, -1.0, 0.0))
    return dr.select(var > 0, dr.erf(mu * dr.rsqrt(2.0 * dr.maximum(var, 1e-30))), plain)


def _fract_step(x, c, above):
    f = x - dr.floor(x)
    return dr.select(f > c, 1.0, 0.0) if above else dr.select(f < c, 1.0, 0.0)


def _fract_step_deriv(m, v, p):
    """d/dmu of the Gaussian-smoothed square wave: densities at its up and down edges."""
    c, above = p
    mu, var = m[0], v[0]
    r = mu - dr.floor(mu)
    d = 0.0
    for j in (-1.0, 0.0, 1.0):
        # 'above': on over [j + c, j + 1): up edge at j + c, down edge at j + 1
        d = d + _gauss_pdf(r - (j + c), var) - _gauss_pdf(r - (j + 1.0), var)
    return (d if above else -d,)


def _smoothstep(x, lo: float, hi: float):
    t = dr.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _smoothstep_deriv(m, v, p):
    lo, hi = p
    t = dr.clip((m[0] - lo) / (hi - lo), 0.0, 1.0)
    return (6.0 * t * (1.0 - t) / (hi - lo),)


def _tan_pole_distance(x, p=None):
    # poles at pi/2 + k pi: distance = pi/2 - |x - pi * round(x / pi)|
    return PI / 2 - dr.abs(x - PI * dr.round(x / PI))


@dataclass(frozen=True)
class Primitive:
    """One primitive op.

    Attributes:
        name: the op's name in the IR and in rule tables.
        arity: number of array arguments.
        plain: ``plain(*args, *params)``, the ordinary (aliased) op.
        deriv: ``deriv(means, vars, params) -> tuple of partials``, evaluated at
            the operands' means; discontinuous ops use the derivative of their
            Gaussian-smoothed version (a density) so the affine rule sees them.
        singular: ``distance(mu, *params)`` from the mean of operand
            ``singular_arg`` to the nearest point where the op is undefined, or
            None. Sigma is limited to half of it (section 4.4).
        bounds: (lo, hi) range of the op's values, None where unbounded.
        correlated: binary op whose rules take a correlation (rho rule).
        doc: one line for listings.
        costly_plain: the plain op is costly (a loop over noise impulses): where a rule's
            mean is not the plain op, the interpreter's sigma-0 and NaN guards evaluate the
            plain op in a branch that only SIMD packets with such lanes run.
    """

    name: str
    arity: int
    plain: Callable[..., Any]
    deriv: Callable[..., tuple]
    singular: Callable[..., Any] | None = None
    bounds: tuple[float, float] | None = None
    correlated: bool = False
    singular_arg: int = 0
    doc: str = ""
    params: tuple[str, ...] = field(default_factory=tuple)
    costly_plain: bool = False


def _p(name, arity, plain, deriv, **kw) -> Primitive:
    return Primitive(name, arity, plain, deriv, **kw)


_PRIMS = [
    # ----- arithmetic -----------------------------------------------------------------
    _p("neg", 1, lambda a: -a, lambda m, v, p: (-1.0,), doc="-a"),
    _p("add", 2, lambda a, b: a + b, lambda m, v, p: (1.0, 1.0), correlated=True, doc="a + b"),
    _p("sub", 2, lambda a, b: a - b, lambda m, v, p: (1.0, -1.0), correlated=True, doc="a - b"),
    _p("mul", 2, lambda a, b: a * b, lambda m, v, p: (m[1], m[0]), correlated=True, doc="a * b"),
    _p("div", 2, lambda a, b: a / _safe_den(b),
       lambda m, v, p: (1.0 / _safe_den(m[1]), -m[0] / _safe_den(m[1] * m[1])),
       singular=lambda mu_b: dr.abs(mu_b), singular_arg=1, correlated=True,
       doc="a / b (b limited away from 0); the singularity is the divisor's"),
    _p("pow", 1, _pow, lambda m, v, p: (_pow_deriv(m[0], p[0]),),
       singular=lambda x, p: (x * 0.0 + 1e30) if (_is_int(p) and p >= 0) else (
           dr.abs(x) if _is_int(p) else dr.maximum(x, 0.0)),
       params=("exponent",), doc="x ** p for a constant p"),
    # ----- transcendental ---------------------------------------------------------------
    _p("sin", 1, dr.sin, lambda m, v, p: (dr.cos(m[0]),), bounds=(-1.0, 1.0), doc="sin x"),
    _p("cos", 1, dr.cos, lambda m, v, p: (-dr.sin(m[0]),), bounds=(-1.0, 1.0), doc="cos x"),
    _p("tan", 1, dr.tan, lambda m, v, p: (1.0 / _safe_den(dr.cos(m[0]) ** 2),),
       singular=_tan_pole_distance, doc="tan x, poles at pi/2 + k pi"),
    _p("asin", 1, _asin,
       lambda m, v, p: (dr.rsqrt(dr.maximum(1.0 - m[0] * m[0], 1e-12)),),
       singular=lambda x: dr.maximum(1.0 - dr.abs(x), 0.0), bounds=(-PI / 2, PI / 2),
       doc="asin x on [-1, 1] (argument clamped)"),
    _p("acos", 1, _acos,
       lambda m, v, p: (-dr.rsqrt(dr.maximum(1.0 - m[0] * m[0], 1e-12)),),
       singular=lambda x: dr.maximum(1.0 - dr.abs(x), 0.0), bounds=(0.0, PI),
       doc="acos x on [-1, 1] (argument clamped)"),
    _p("atan", 1, dr.atan, lambda m, v, p: (1.0 / (1.0 + m[0] * m[0]),),
       bounds=(-PI / 2, PI / 2), doc="atan x"),
    _p("atan2", 2, dr.atan2,
       lambda m, v, p: (m[1] / dr.maximum(m[0] ** 2 + m[1] ** 2, TINY),
                        -m[0] / dr.maximum(m[0] ** 2 + m[1] ** 2, TINY)),
       bounds=(-PI, PI), correlated=True, doc="atan2(y, x), branch cut on x < 0"),
    _p("sinh", 1, lambda x: dr.sinh(dr.clip(x, -EXP_MAX, EXP_MAX)),
       lambda m, v, p: (dr.cosh(dr.clip(m[0], -EXP_MAX, EXP_MAX)),), doc="sinh x (saturating)"),
    _p("cosh", 1, lambda x: dr.cosh(dr.clip(x, -EXP_MAX, EXP_MAX)),
       lambda m, v, p: (dr.sinh(dr.clip(m[0], -EXP_MAX, EXP_MAX)),), doc="cosh x (saturating)"),
    _p("tanh", 1, dr.tanh, lambda m, v, p: (1.0 - dr.tanh(m[0]) ** 2,), bounds=(-1.0, 1.0),
       doc="tanh x"),
    _p("exp", 1, lambda x: dr.exp(dr.minimum(x, EXP_MAX)),
       lambda m, v, p: (dr.exp(dr.minimum(m[0], EXP_MAX)),), doc="e^x (saturating)"),
    _p("log", 1, lambda x: dr.log(dr.maximum(x, TINY)),
       lambda m, v, p: (1.0 / dr.maximum(m[0], TINY),),
       singular=lambda x: dr.maximum(x, 0.0), doc="log x, argument >= 1e-30"),
    _p("sqrt", 1, _sqrt,
       lambda m, v, p: (0.5 * dr.rsqrt(dr.maximum(m[0], 1e-12)),),
       singular=lambda x: dr.maximum(x, 0.0), doc="sqrt x, argument >= 0"),
    # ----- piecewise ----------------------------------------------------------------------
    _p("abs", 1, dr.abs, lambda m, v, p: (_smooth_sign(m[0], v[0]),), doc="|x|"),
    _p("sign", 1, lambda x: dr.select(x > 0, 1.0, dr.select(x < 0, -1.0, 0.0)),
       lambda m, v, p: (2.0 * _gauss_pdf(m[0], v[0]),), bounds=(-1.0, 1.0), doc="sign x"),
    _p("heaviside", 1, lambda x: dr.select(x > 0, 1.0, 0.0),
       lambda m, v, p: (_gauss_pdf(m[0], v[0]),), bounds=(0.0, 1.0),
       doc="H(x): 1 for x > 0 else 0 (comparisons and step are built on it)"),
    _p("fract_step", 1, _fract_step, _fract_step_deriv, bounds=(0.0, 1.0), params=("c", "above"),
       doc="square wave [fract(x) > c] (above) or [fract(x) < c]: H(a fract(x) + b) after the "
           "tracer's rewrite; smoothed exactly as a periodic function"),
    _p("floor", 1, dr.floor, lambda m, v, p: (0.0,), doc="floor x"),
    _p("fract", 1, lambda x: x - dr.floor(x), lambda m, v, p: (1.0,), bounds=(0.0, 1.0),
       doc="x - floor x"),
    _p("clamp", 1, lambda x, lo, hi: dr.clip(x, lo, hi),
       lambda m, v, p: (dr.select((m[0] > p[0]) & (m[0] < p[1]), 1.0, 0.0),),
       params=("lo", "hi"), doc="clamp(x, lo, hi) for constant bounds"),
    _p("smoothstep", 1, _smoothstep, _smoothstep_deriv, bounds=(0.0, 1.0), params=("lo", "hi"),
       doc="GLSL smoothstep(lo, hi, x) = t^2 (3 - 2t), t = clamp((x - lo) / (hi - lo), 0, 1), "
           "constant edges lo < hi"),
    _p("min", 2, dr.minimum,
       lambda m, v, p: (dr.select(m[0] < m[1], 1.0, 0.0), dr.select(m[0] < m[1], 0.0, 1.0)),
       correlated=True, doc="min(a, b)"),
    _p("max", 2, dr.maximum,
       lambda m, v, p: (dr.select(m[0] > m[1], 1.0, 0.0), dr.select(m[0] > m[1], 0.0, 1.0)),
       correlated=True, doc="max(a, b)"),
    _p("select", 3, lambda c, a, b: dr.select(c > 0.5, a, b),
       lambda m, v, p: (m[1] - m[2], m[0], 1.0 - m[0]),
       doc="c ? a : b, with c a 0/1 value (a comparison)"),
]

PRIMITIVES: dict[str, Primitive] = {p.name: p for p in _PRIMS}

#: Ops linear in each operand (neg, add, sub, mul): with one varying operand their moments are
#: exact, and their rules are exact at sigma 0 and NaN-free.
LINEAR = frozenset({"neg", "add", "sub", "mul"})


def get(name: str) -> Primitive:
    """The primitive called ``name``; a KeyError listing the known ops otherwise."""
    try:
        return PRIMITIVES[name]
    except KeyError:
        raise KeyError(f"unknown op {name!r}; known ops: {', '.join(sorted(PRIMITIVES))}") from None


def register(prim: Primitive) -> Primitive:
    """Add a user-defined primitive (see the Gabor noise op for an example)."""
    if prim.name in PRIMITIVES and PRIMITIVES[prim.name] is not prim:
        raise ValueError(f"op {prim.name!r} is already declared")
    PRIMITIVES[prim.name] = prim
    return prim
