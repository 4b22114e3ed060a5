"""GLSL-like ops that work on plain Dr.Jit values and on traced values.

Write a shader as an ordinary function of these ops::

    from mi_bandlimit import ops as o

    def stripes(u, v):
        return o.step(0.5, o.fract(u + 0.3 * o.sin(v)))

Called with Dr.Jit arrays it runs as plain Dr.Jit (the aliased shader); under
:func:`mi_bandlimit.trace` it records a program that :func:`mi_bandlimit.smooth`
turns into its band-limited version.

Primitives (one smoothing rule each per kernel) are declared in
:mod:`mi_bandlimit.primitives`; the composites below (``ceil``, ``mod``,
``mix``, ``step``, the comparisons, the vector ops; ``clamp`` and ``smoothstep`` with varying
bounds) are written in terms of them, so they are smoothed through their parts.
"""

from __future__ import annotations

import sys
from typing import Any

from . import primitives as P
from .ir import TraceError, Tracer

pi = P.PI


def _tracing_builder(args):
    for a in args:
        if isinstance(a, Tracer):
            return a.builder
    return None


def _lift(builder, x) -> int:
    if isinstance(x, Tracer):
        if x.builder is not builder:
            raise TraceError("values from two different traces were mixed")
        return x.id
    if isinstance(x, bool):
        return builder.const(1.0 if x else 0.0)
    if isinstance(x, (int, float)):
        return builder.const(float(x))
    if isinstance(x, Vec3):
        raise TraceError("a 3-vector was used where a scalar is expected (use o.dot, x.x, ...)")
    raise TraceError(
        f"cannot use a {type(x).__name__} inside a traced shader; only numbers and traced "
        "values (use mi_bandlimit.ops functions, and pass varying data as shader inputs)")


def apply(op: str, args: tuple, params: tuple = ()) -> Any:
    """Apply primitive ``op``: record a node when tracing, else run the plain Dr.Jit op."""
    builder = _tracing_builder(args)
    if builder is None:
        return P.get(op).plain(*args, *params)
    return Tracer(builder, builder.apply(op, [_lift(builder, a) for a in args], params))


# ---- 3-vectors ----------------------------------------------------------------------------
class Vec3:
    """A 3-vector of scalars (traced or plain); colours and directions in shaders."""

    __slots__ = ("x", "y", "z")

    def __init__(self, x, y, z) -> None:
        self.x, self.y, self.z = x, y, z

    def __iter__(self):
        return iter((self.x, self.y, self.z))

    def __getitem__(self, i):
        return (self.x, self.y, self.z)[i]

    def __len__(self) -> int:
        return 3

    def _map2(self, o, f):
        if _is_vec(o):
            return Vec3(f(self.x, o[0]), f(self.y, o[1]), f(self.z, o[2]))
        return Vec3(f(self.x, o), f(self.y, o), f(self.z, o))

    def __add__(self, o): return self._map2(o, lambda a, b: a + b)
    def __radd__(self, o): return self._map2(o, lambda a, b: b + a)
    def __sub__(self, o): return self._map2(o, lambda a, b: a - b)
    def __rsub__(self, o): return self._map2(o, lambda a, b: b - a)
    def __mul__(self, o): return self._map2(o, lambda a, b: a * b)
    def __rmul__(self, o): return self._map2(o, lambda a, b: b * a)
    def __truediv__(self, o): return self._map2(o, lambda a, b: a / b)
    def __neg__(self): return Vec3(-self.x, -self.y, -self.z)

    def __repr__(self) -> str:
        return f"Vec3({self.x!r}, {self.y!r}, {self.z!r})"


def _is_vec(v) -> bool:
    if isinstance(v, Vec3):
        return True
    try:
        import drjit as dr
        return dr.is_array_v(v) and dr.size_v(v) == 3
    except Exception:
        return isinstance(v, (tuple, list)) and len(v) == 3


def vec3(x, y=None, z=None):
    """A 3-vector; ``vec3(s)`` repeats a scalar. Plain Dr.Jit inputs give a Dr.Jit Array3f."""
    if y is None and z is None:
        y = z = x
    comps = (x, y, z)
    if any(isinstance(c, Tracer) for c in comps):
        return Vec3(*comps)
    for c in comps:
        mod = sys.modules.get(type(c).__module__)
        if mod is not None and hasattr(mod, "Array3f") and hasattr(c, "__len__"):
            return mod.Array3f(*comps)
    return Vec3(*comps)


def dot(a, b):
    """a . b for 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def length(a):
    """|a| = sqrt(a . a)."""
    return sqrt(dot(a, a))


def normalize(a):
    """a / |a|."""
    inv = 1.0 / length(a)
    return vec3(a[0] * inv, a[1] * inv, a[2] * inv)


def cross(a, b):
    """a x b."""
    return vec3(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def reflect(i, n):
    """GLSL reflect: i - 2 (n . i) n."""
    d = 2.0 * dot(n, i)
    return vec3(i[0] - d * n[0], i[1] - d * n[1], i[2] - d * n[2])


# ---- primitives ------------------------------------------------------------------------------
def sin(x): return apply("sin", (x,))
def cos(x): return apply("cos", (x,))
def tan(x): return apply("tan", (x,))
def asin(x): return apply("asin", (x,))
def acos(x): return apply("acos", (x,))
def atan(x): return apply("atan", (x,))
def atan2(y, x): return apply("atan2", (y, x))
def sinh(x): return apply("sinh", (x,))
def cosh(x): return apply("cosh", (x,))
def tanh(x): return apply("tanh", (x,))
def exp(x): return apply("exp", (x,))
def log(x): return apply("log", (x,))
def sqrt(x): return apply("sqrt", (x,))
def abs(x): return apply("abs", (x,))  # noqa: A001 - GLSL name
def sign(x): return apply("sign", (x,))
def floor(x): return apply("floor", (x,))
def fract(x): return apply("fract", (x,))
def heaviside(x): return apply("heaviside", (x,))
def min(a, b): return apply("min", (a, b))  # noqa: A001
def max(a, b): return apply("max", (a, b))  # noqa: A001


def select(c, a, b):
    """c ? a : b. ``c`` is a 0/1 value (a comparison); a Dr.Jit mask also works in plain mode."""
    if not isinstance(c, Tracer) and type(c).__name__ == "Bool":
        import drjit as dr
        return dr.select(c, a, b)
    if _is_vec(a) or _is_vec(b):
        av = a if _is_vec(a) else (a, a, a)
        bv = b if _is_vec(b) else (b, b, b)
        return vec3(*[select(c, av[i], bv[i]) for i in range(3)])
    return apply("select", (c, a, b))


def pow(x, p):  # noqa: A001
    """x ** p. A constant p is a primitive (Hermite/moment rules); a varying p is exp(p log x)."""
    if isinstance(p, Tracer):
        node = p.builder.nodes[p.id]
        if node.op == "const":
            p = node.value
        else:
            return exp(p * log(x))
    if not isinstance(p, (int, float)):
        import drjit as dr
        return dr.power(x, p)
    return apply("pow", (x,), (float(p),))


# ---- composites (smoothed through their parts) ------------------------------------------
def ceil(x):
    """ceil x = -floor(-x)."""
    return -floor(-x)


def mod(a, b):
    """GLSL mod: a - b floor(a / b) = b fract(a / b) (supplement eq. 13)."""
    return b * fract(a / b)


def _constant(x):
    """x as a Python float if it is a number or a traced constant, else None."""
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return float(x)
    if isinstance(x, Tracer):
        node = x.builder.nodes[x.id]
        if node.op == "const":
            return node.value
    return None


def clamp(x, lo, hi):
    """clamp(x, lo, hi): a primitive (exact piecewise rule) for constant bounds, else min(max(x, lo), hi)."""
    clo, chi = _constant(lo), _constant(hi)
    if clo is not None and chi is not None and isinstance(x, Tracer):
        if clo > chi:
            raise ValueError(f"clamp: lo = {clo} is greater than hi = {chi}")
        return apply("clamp", (x,), (clo, chi))
    return min(max(x, lo), hi)


def mix(a, b, t):
    """a + (b - a) t (componentwise for 3-vectors)."""
    if _is_vec(a) or _is_vec(b):
        av = a if _is_vec(a) else (a, a, a)
        bv = b if _is_vec(b) else (b, b, b)
        return vec3(*[av[i] + (bv[i] - av[i]) * t for i in range(3)])
    return a + (b - a) * t


def step(edge, x):
    """GLSL step: 0 for x < edge, else 1  (= 1 - H(edge - x))."""
    return 1.0 - heaviside(edge - x)


def smoothstep(e0, e1, x):
    """GLSL smoothstep: t = clamp((x - e0) / (e1 - e0), 0, 1); t^2 (3 - 2t).

    Constant edges (e0 < e1; e0 >= e1 is rejected: GLSL leaves it undefined): the primitive
    ``smoothstep``, smoothed exactly under every kernel. Varying edges: powers of the one
    clamped node t (``3 t^2 - 2 t^3``), so its moments are exact given t's (mean, var)."""
    c0, c1 = _constant(e0), _constant(e1)
    if c0 is not None and c1 is not None:
        if not c0 < c1:
            raise ValueError(f"smoothstep: the edges must satisfy e0 < e1, got e0 = {c0}, e1 = {c1}")
        return apply("smoothstep", (x,), (c0, c1))
    t = clamp((x - e0) / (e1 - e0), 0.0, 1.0)
    return 3.0 * pow(t, 2) - 2.0 * pow(t, 3)


def less(a, b):
    """a < b as 0/1: H(b - a)."""
    return heaviside(b - a)


def less_equal(a, b):
    """a <= b as 0/1: 1 - H(a - b)."""
    return 1.0 - heaviside(a - b)


def greater(a, b):
    """a > b as 0/1: H(a - b)."""
    return heaviside(a - b)


def greater_equal(a, b):
    """a >= b as 0/1: 1 - H(b - a)."""
    return 1.0 - heaviside(b - a)


__all__ = [
    "pi", "Vec3", "vec3", "dot", "length", "normalize", "cross", "reflect", "sin", "cos", "tan",
    "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log", "sqrt", "pow", "abs",
    "sign", "floor", "ceil", "fract", "mod", "min", "max", "clamp", "mix", "step", "smoothstep",
    "select", "heaviside", "less", "less_equal", "greater", "greater_equal", "apply",
]
