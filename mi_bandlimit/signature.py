"""A shader's signature: which parameters are varying inputs, which are uniforms.

One reading of ``inspect.signature`` shared by the tracer (:func:`mi_bandlimit.trace`),
the shader library (:func:`mi_bandlimit.shaders.features_of`) and the Mitsuba texture:

* a positional parameter **without** a default is a varying input (for the texture: a
  *feature*, named from :data:`FEATURES`);
* a parameter whose default is a number or a 3-sequence of numbers is a **uniform**
  (an exact shader constant, editable at run time);
* any other default (a string, a flag) is passed through as a Python value;
* ``*args`` / ``**kwargs`` are refused: every input needs a name.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Callable

# The features a texture can supply to a shader: name -> width (1 scalar, 3 a vector).
FEATURES: dict[str, int] = {
    "u": 1, "v": 1, "p": 3, "n": 3, "view": 3, "light": 3, "t": 1, "dpdu": 3, "dpdv": 3,
}
# Features that are exact at a lookup (texture properties, surface tangents): no footprint.
EXACT_FEATURES = frozenset({"light", "t", "dpdu", "dpdv"})


@dataclass(frozen=True)
class Parameter:
    """One shader parameter. ``kind``: 'input', 'uniform' or 'python' (a passed-through default)."""

    name: str
    kind: str
    default: Any = None     # uniform: a float or a 3-tuple of floats; python: the default itself


def name_of(fn: Callable) -> str:
    """A shader's name for messages (its __name__, else its type's)."""
    return getattr(fn, "__name__", type(fn).__name__)


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def parameters(fn: Callable) -> list[Parameter]:
    """The parameters of shader ``fn`` in signature order.

    Raises:
        ValueError: the signature cannot be read, or has ``*args`` / ``**kwargs``.
    """
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError) as e:
        raise ValueError(f"shader {name_of(fn)!r}: cannot read its parameters ({e})") from None
    out = []
    for name, p in sig.parameters.items():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            raise ValueError(f"shader {name_of(fn)!r}: *args / **kwargs are not allowed; "
                             "name each input")
        d = p.default
        if d is inspect.Parameter.empty:
            out.append(Parameter(name, "input"))
        elif _number(d):
            out.append(Parameter(name, "uniform", float(d)))
        elif isinstance(d, (tuple, list)) and len(d) == 3 and all(_number(x) for x in d):
            out.append(Parameter(name, "uniform", tuple(float(x) for x in d)))
        else:
            out.append(Parameter(name, "python", d))
    return out


def features_of(fn: Callable) -> list[str]:
    """The feature parameters of shader ``fn`` in signature order.

    Raises:
        ValueError: a feature not in :data:`FEATURES` (the message lists them), or ``*args``.
    """
    feats = []
    for p in parameters(fn):
        if p.kind != "input":
            continue
        if p.name not in FEATURES:
            raise ValueError(f"shader {name_of(fn)!r} asks for input {p.name!r}: unknown feature "
                             f"{p.name!r}; features are {', '.join(FEATURES)} (give constants a "
                             "default value to make them uniforms)")
        feats.append(p.name)
    return feats


def uniforms_of(fn: Callable) -> dict[str, Any]:
    """{name: default} of the uniforms of shader ``fn`` (floats or 3-tuples of floats)."""
    return {p.name: p.default for p in parameters(fn) if p.kind == "uniform"}


def shapes_for(fn: Callable) -> dict[str, int]:
    """``shapes=`` for :func:`mi_bandlimit.trace` / :func:`mi_bandlimit.smooth`: the 3-vector features."""
    return {f: 3 for f in features_of(fn) if FEATURES[f] == 3}


__all__ = ["FEATURES", "EXACT_FEATURES", "Parameter", "parameters", "features_of", "uniforms_of",
           "shapes_for", "name_of"]
