"""Value ranges: interval analysis of the plain values over a program's DAG.

An interval (lo, hi) bounds a node's plain value for every input; inputs and
uniforms are unbounded (finite, any value: uniforms change without a
recompile), constants are a point. :data:`INTERVALS` (op -> (operand
intervals, params) -> interval) gives the image of an op; an op not in it is
bounded by its primitive's ``bounds`` or unbounded. The passes use the
intervals to drop the interpreter's guards where they cannot act.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from . import primitives as P

Interval = tuple[float, float]
INF = math.inf
ANY: Interval = (-INF, INF)


def _mul(a: Interval, b: Interval) -> Interval:
    if a == (0.0, 0.0) or b == (0.0, 0.0):
        return (0.0, 0.0)
    prods = []
    for x in a:
        for y in b:
            p = x * y
            prods.append(0.0 if math.isnan(p) else p)    # 0 * inf: a zero factor
    return (min(prods), max(prods))


def _monotone(f: Callable[[float], float]) -> Callable:
    def image(args: Sequence[Interval], params: tuple) -> Interval:
        lo, hi = args[0]
        return (f(lo), f(hi))
    return image


def _safe(f: Callable[[float], float], lo_clip: float, hi_clip: float) -> Callable[[float], float]:
    return lambda x: f(min(max(x, lo_clip), hi_clip))


def _div(args, params) -> Interval:
    a, (blo, bhi) = args
    if blo > 0 or bhi < 0:          # the denominator keeps its sign: 1/b is bounded
        return _mul(a, (1.0 / bhi, 1.0 / blo))
    return ANY


def _pow(args, params) -> Interval:
    (lo, hi), p = args[0], params[0]
    if p == 0:
        return (1.0, 1.0)
    if float(p).is_integer() and p > 0:
        n = int(p)
        a, b = _pow_f(lo, n), _pow_f(hi, n)
        if n % 2 == 1:
            return (a, b)
        return (0.0 if lo <= 0 <= hi else min(a, b), max(a, b))
    if p > 0:                       # fractional powers clamp x at 0
        return (max(lo, 0.0) ** p, max(hi, 0.0) ** p if hi < INF else INF)
    if not float(p).is_integer():   # negative fractional: x >= TINY
        return (0.0, INF)
    return ANY


def _pow_f(x: float, n: int) -> float:
    try:
        return x ** n
    except OverflowError:
        return INF if x > 0 or n % 2 == 0 else -INF


def _abs(args, params) -> Interval:
    lo, hi = args[0]
    if lo >= 0:
        return (lo, hi)
    if hi <= 0:
        return (-hi, -lo)
    return (0.0, max(-lo, hi))


def _clamp(args, params) -> Interval:
    (lo, hi), (a, b) = args[0], params
    return (min(max(lo, a), b), max(min(hi, b), a))


def _exp(x: float) -> float:
    return math.exp(min(x, P.EXP_MAX)) if x > -INF else 0.0


def _log(x: float) -> float:
    return math.log(max(x, P.TINY)) if x < INF else INF


INTERVALS: dict[str, Callable[[Sequence[Interval], tuple], Interval]] = {
    "neg": lambda a, p: (-a[0][1], -a[0][0]),
    "add": lambda a, p: (a[0][0] + a[1][0], a[0][1] + a[1][1]),
    "sub": lambda a, p: (a[0][0] - a[1][1], a[0][1] - a[1][0]),
    "mul": lambda a, p: _mul(a[0], a[1]),
    "div": _div,
    "pow": _pow,
    "exp": _monotone(_exp),
    "log": _monotone(_log),
    "sqrt": _monotone(lambda x: math.sqrt(max(x, 0.0)) if x < INF else INF),
    "sinh": _monotone(_safe(math.sinh, -P.EXP_MAX, P.EXP_MAX)),
    "abs": _abs,
    "floor": _monotone(lambda x: math.floor(x) if math.isfinite(x) else x),
    "clamp": _clamp,
    "min": lambda a, p: (min(a[0][0], a[1][0]), min(a[0][1], a[1][1])),
    "max": lambda a, p: (max(a[0][0], a[1][0]), max(a[0][1], a[1][1])),
    "select": lambda a, p: (min(a[1][0], a[2][0]), max(a[1][1], a[2][1])),
}


def interval(op: str, args: Sequence[Interval], params: tuple = ()) -> Interval:
    """The interval of ``op``'s plain value for operands in ``args``."""
    prim = P.get(op)
    rule = INTERVALS.get(op)
    out = rule(args, params) if rule is not None else ANY
    lo, hi = out
    if math.isnan(lo) or math.isnan(hi):
        lo, hi = ANY
    if prim.bounds is not None:
        lo, hi = max(lo, prim.bounds[0]), min(hi, prim.bounds[1])
    return (lo, hi)


def within(iv: Interval, lo: float, hi: float) -> bool:
    """Whether the interval lies in [lo, hi]."""
    return lo <= iv[0] and iv[1] <= hi
