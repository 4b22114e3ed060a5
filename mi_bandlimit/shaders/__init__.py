"""The shader library: the paper's seven shaders, everyday textures, parallax mappings.

    from mi_bandlimit import shaders
    fn = shaders.get("bricks")                       # or shaders.resolve("pkg.mod:fn")
    fn = shaders.compose(fn, "ripples")              # through a parallax mapping
    g = mb.smooth(fn, shapes=shaders.shapes_for(fn))

A shader is an ordinary function of :mod:`mi_bandlimit.ops`. Its positional
parameters without defaults are *features*, named from the fixed set
:data:`FEATURES` (the texture supplies only those a signature asks for);
parameters with float or 3-tuple defaults are uniforms.

========= ===== =========================================================
feature   width meaning
========= ===== =========================================================
u, v      1     texture coordinates (paper units: on the plane world x, y)
p         3     world position
n         3     unit shading normal (world)
view      3     unit vector to the viewer (world)
light     3     unit light direction (exact; a texture property)
t         1     time (exact)
dpdu,dpdv 3     world tangents
========= ===== =========================================================

Built-ins (:data:`NAMES`): the paper's ``checkerboard, circles, color_circles,
bricks, fire, sin_quadratic, zigzag`` (:mod:`.paper`) and the unlit textures
``checker, grid, rings, marble`` (:mod:`.textures`). Library ops with their
own smoothing rules, added through :func:`mi_bandlimit.register_op` only:
``gabor`` and ``vnoise`` (:mod:`.noise`), ``cospow`` (:mod:`.highpow`).
"""

from __future__ import annotations

import importlib
from typing import Callable

from ..signature import FEATURES, features_of, shapes_for
from . import highpow, noise  # noqa: F401  (registers the library ops)
from .paper import PAPER_SHADERS
from .parallax import PARALLAX, apply_mapping, compose
from .textures import TEXTURES

_BUILTIN: dict[str, Callable] = {**PAPER_SHADERS, **TEXTURES}
NAMES: tuple[str, ...] = tuple(_BUILTIN)
PAPER_NAMES: tuple[str, ...] = tuple(PAPER_SHADERS)
TEXTURE_NAMES: tuple[str, ...] = tuple(TEXTURES)


def get(name: str) -> Callable:
    """The built-in shader called ``name`` (one of :data:`NAMES`)."""
    try:
        return _BUILTIN[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown shader {name!r}; built-in shaders: {', '.join(NAMES)} "
                         "(or give 'package.module:function')") from None


def resolve(spec: str | Callable) -> Callable:
    """A shader from a built-in name or ``"package.module:function"`` (a callable passes through).

    The one shader resolution of the package (the ``bandlimited`` texture's ``shader``
    property uses it too).

    Raises:
        ValueError: unknown name, a module that does not import, or a missing / non-callable
            attribute; the message lists what is allowed.
    """
    if callable(spec):
        return spec
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"shader must be a built-in shader name or 'package.module:function', "
                         f"got {spec!r}")
    spec = spec.strip()
    if ":" not in spec:
        return get(spec)
    mod_name, _, attr = spec.partition(":")
    if not mod_name or not attr:
        raise ValueError(f"shader {spec!r}: expected 'package.module:function'")
    try:
        mod = importlib.import_module(mod_name)
    except Exception as e:      # ImportError, or an error raised while importing it
        raise ValueError(f"shader {spec!r}: module {mod_name!r} does not import: it could not be "
                         f"imported ({type(e).__name__}: {e}); give a built-in shader "
                         f"({', '.join(NAMES)}) or an importable 'package.module:function'") from None
    fn = mod
    for part in attr.split("."):
        fn = getattr(fn, part, None)
        if fn is None:
            public = sorted(k for k, v in vars(mod).items() if callable(v) and not k.startswith("_"))
            raise ValueError(f"shader {spec!r}: module {mod_name!r} has no attribute {attr!r} "
                             f"(it has no function {attr!r})"
                             + (f"; it has: {', '.join(public[:20])}" if public else ""))
    if not callable(fn):
        raise ValueError(f"shader {spec!r}: {attr!r} is a {type(fn).__name__}, not a function")
    return fn


__all__ = ["NAMES", "PAPER_NAMES", "TEXTURE_NAMES", "FEATURES", "PARALLAX", "get", "resolve",
           "compose", "apply_mapping", "features_of", "shapes_for"]
