"""Typed reading of Mitsuba plugin properties, with error messages that name the property.

Every reader takes the plugin's ``mi.Properties``, a property name and a
default, checks the XML/dict type (``<string>``, ``<float>``, ...) and raises
:class:`PluginError` naming the plugin, the property, the value and what is
allowed. Mitsuba turns an exception raised in a plugin constructor into a
``RuntimeError`` whose text ends with ours; :func:`user_message` recovers it
(the command line prints only that).
"""

from __future__ import annotations

import math
import re
from typing import Any, Sequence

import mitsuba as mi


class PluginError(ValueError):
    """Bad input to one of the mi_bandlimit plugins (a typo in a scene, a wrong type...)."""


_TYPE_WORDS = {
    "String": "a string", "Float": "a float", "Integer": "an integer", "Bool": "a boolean",
    "Color": "an rgb colour", "Vector": "a vector", "Transform": "a transform",
    "Object": "an object", "Spectrum": "a spectrum", "Reference": "a reference",
    "ResolvedReference": "a reference", "Any": "a Python value",
}


class Reader:
    """Reads the properties of one plugin instance; ``where`` names it in messages."""

    def __init__(self, props: mi.Properties, plugin: str) -> None:
        self.props = props
        self.plugin = plugin
        ident = props.id()
        self.where = f"{plugin} {ident!r}" if ident else plugin

    # ---- helpers -----------------------------------------------------------------------------
    def error(self, name: str, value: Any, allowed: str) -> PluginError:
        """A PluginError for property ``name``: ``<plugin>: property 'name' = value: allowed``."""
        shown = value if isinstance(value, str) else _short(value)
        return PluginError(f"{self.where}: property {name!r} = {shown!r}: {allowed}")

    def has(self, name: str) -> bool:
        return name in self.props

    def kind(self, name: str) -> str:
        return str(self.props.type(name)).rsplit(".", 1)[-1]

    def _wrong_type(self, name: str, expected: str) -> PluginError:
        kind = self.kind(name)
        value = self.props.get(name)
        return PluginError(f"{self.where}: property {name!r} must be {expected}, got "
                           f"{_TYPE_WORDS.get(kind, kind)} ({_short(value)})")

    # ---- typed readers ----------------------------------------------------------------------------
    def string(self, name: str, default: str | None = None, choices: Sequence[str] | None = None) -> str | None:
        """A ``<string>`` property; with ``choices``, one of them."""
        if not self.has(name):
            return default
        if self.kind(name) != "String":
            raise self._wrong_type(name, "a string")
        value = self.props.get(name)
        if choices is not None and value not in choices:
            raise self.error(name, value, f"allowed: {', '.join(choices)}")
        return value

    def float(self, name: str, default: float, minimum: float | None = None) -> float:
        """A ``<float>`` (or ``<integer>``) property, finite, optionally >= minimum."""
        if not self.has(name):
            return float(default)
        if self.kind(name) not in ("Float", "Integer"):
            raise self._wrong_type(name, "a float")
        value = float(self.props.get(name))
        if not math.isfinite(value):
            raise self.error(name, value, "must be finite")
        if minimum is not None and value < minimum:
            raise self.error(name, value, f"must be >= {minimum}")
        return value

    def integer(self, name: str, default: int, allowed: Sequence[int] | None = None) -> int:
        """An ``<integer>`` property; with ``allowed``, one of those values."""
        if not self.has(name):
            return int(default)
        kind = self.kind(name)
        value = self.props.get(name)
        if kind == "Float" and float(value).is_integer():
            value = int(value)
        elif kind != "Integer":
            raise self._wrong_type(name, "an integer")
        if allowed is not None and value not in allowed:
            raise self.error(name, value, f"allowed: {', '.join(map(str, allowed))}")
        return int(value)

    def vector3(self, name: str, default: Sequence[float]) -> tuple[float, float, float]:
        """A ``<vector>``, ``<point>`` or ``<rgb>`` property (a ``<float>`` is repeated)."""
        if not self.has(name):
            return tuple(float(x) for x in default)
        kind = self.kind(name)
        value = self.props.get(name)
        if kind in ("Float", "Integer"):
            out = (float(value),) * 3
        elif kind in ("Vector", "Color"):
            out = tuple(float(value[i]) for i in range(3))
        else:
            raise self._wrong_type(name, "a vector (<vector x=.. y=.. z=..>) or an rgb value")
        if not all(math.isfinite(x) for x in out):
            raise self.error(name, out, "components must be finite")
        return out

    def transform_uv(self, name: str) -> tuple[tuple[tuple[float, float], tuple[float, float]], tuple[float, float]]:
        """A ``<transform>`` applied to uv: (A, b) with uv' = A uv + b (2D part of the 4x4)."""
        if not self.has(name):
            return ((1.0, 0.0), (0.0, 1.0)), (0.0, 0.0)
        if self.kind(name) != "Transform":
            raise self._wrong_type(name, "a transform (<transform name=\"to_uv\"> <scale .../> </transform>)")
        m = self.props.get(name).matrix
        A = ((float(m[0][0]), float(m[0][1])), (float(m[1][0]), float(m[1][1])))
        b = (float(m[0][3]), float(m[1][3]))
        det = A[0][0] * A[1][1] - A[0][1] * A[1][0]
        if not abs(det) > 1e-30:
            raise self.error(name, A, "the 2D part of the uv transform is singular")
        return A, b

    def reject_unknown(self, allowed: Sequence[str]) -> None:
        """Raise for properties nobody read (typos), listing the allowed names."""
        unknown = [n for n in self.props.unqueried() if n not in allowed]
        if unknown:
            names = ", ".join(repr(n) for n in unknown)
            raise PluginError(f"{self.where}: unknown property {names}; allowed: {', '.join(allowed)}")
        for n in self.props.unqueried():
            self.props.mark_queried(n)


def _short(value: Any, n: int = 60) -> str:
    text = repr(value) if not isinstance(value, str) else value
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


_ERROR_LINE = re.compile(r"^(?:mi_bandlimit\.plugins\.properties\.)?PluginError: (.*)$", re.M)


def user_message(exc: BaseException) -> str | None:
    """Our PluginError text inside a Mitsuba error (None when there is none).

    Mitsuba reports a plugin constructor's exception as text in a RuntimeError;
    an error raised while rendering is the RuntimeError's ``__cause__``.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, PluginError):
            return str(exc)
        found = _ERROR_LINE.findall(str(exc))
        if found:
            return found[-1].strip()
        exc = exc.__cause__ or exc.__context__
    return None
