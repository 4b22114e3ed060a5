"""Small colour helpers that behave the same on traced values, Dr.Jit arrays and tuples."""

from __future__ import annotations

from typing import Any

from .. import ops as o


def col(c) -> o.Vec3:
    """A colour (tuple, Vec3 or Dr.Jit Array3f) as a Vec3 of its three channels."""
    return o.Vec3(c[0], c[1], c[2])


def out(c) -> Any:
    """The shader's return value: o.vec3 of the channels (a Dr.Jit Array3f in plain mode)."""
    return o.vec3(c[0], c[1], c[2])


def mixc(a, b, t) -> o.Vec3:
    """a + (b - a) t per channel (t a scalar)."""
    return o.Vec3(*[a[i] + (b[i] - a[i]) * t for i in range(3)])


def scale(c, s) -> o.Vec3:
    """c * s per channel."""
    return o.Vec3(c[0] * s, c[1] * s, c[2] * s)


def add(c, s) -> o.Vec3:
    """c + s per channel (s a scalar)."""
    return o.Vec3(c[0] + s, c[1] + s, c[2] + s)


def selectc(cond, a, b) -> o.Vec3:
    """cond ? a : b per channel, cond a 0/1 value (a comparison)."""
    return o.Vec3(*[o.select(cond, a[i], b[i]) for i in range(3)])
