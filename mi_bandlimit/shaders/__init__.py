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
import inspect
from typing import Callable

from . import highpow, noise  # noqa: F401  (registers the library ops)
from .paper import PAPER_SHADERS
from .parallax import PARALLAX, apply_mapping, compose
from .textures import TEXTURES

FEATURES: dict[str, int] = {
    "u": 1, "v": 1, "p": 3, "n": 3, "view": 3, "light": 3, "t": 1, "dpdu": 3, "dpdv": 3,
}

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

    Raises:
        ValueError: unknown name, a module that does not import, or a missing / non-callable
            attribute; the message lists what is allowed.
    """
    if callable(spec):
        return spec
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"shader must be a name or 'package.module:function', got {spec!r}")
    if ":" not in spec:
        return get(spec)
    mod_name, _, attr = spec.partition(":")
    if not mod_name or not attr:
        raise ValueError(f"shader {spec!r}: expected 'package.module:function'")
    try:
        mod = importlib.import_module(mod_name)
    except Exception as e:      # ImportError, or an error raised while importing it
        raise ValueError(f"shader {spec!r}: module {mod_name!r} does not import ({e}); give a "
                         f"built-in shader ({', '.join(NAMES)}) or an importable "
                         "'package.module:function'") from None
    fn = mod
    for part in attr.split("."):
        fn = getattr(fn, part, None)
        if fn is None:
            raise ValueError(f"shader {spec!r}: module {mod_name!r} has no attribute {attr!r}")
    if not callable(fn):
        raise ValueError(f"shader {spec!r}: {attr!r} is a {type(fn).__name__}, not a function")
    return fn


def features_of(fn: Callable) -> list[str]:
    """The feature parameters of shader ``fn`` in signature order; ValueError for unknown ones."""
    feats = []
    for p in inspect.signature(fn).parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            raise ValueError(f"shader {getattr(fn, '__name__', fn)!r}: *args / **kwargs are not "
                             "allowed; name each feature")
        if p.default is inspect.Parameter.empty:
            if p.name not in FEATURES:
                raise ValueError(f"shader {getattr(fn, '__name__', fn)!r}: unknown feature "
                                 f"{p.name!r}; features are {', '.join(FEATURES)} (parameters "
                                 "with a default are uniforms)")
            feats.append(p.name)
    return feats


def shapes_for(fn: Callable) -> dict[str, int]:
    """``shapes=`` for :func:`mi_bandlimit.trace` / :func:`mi_bandlimit.smooth`: the 3-vector features."""
    return {f: 3 for f in features_of(fn) if FEATURES[f] == 3}


__all__ = ["NAMES", "PAPER_NAMES", "TEXTURE_NAMES", "FEATURES", "PARALLAX", "get", "resolve",
           "compose", "apply_mapping", "features_of", "shapes_for"]
