"""The one reading of a shader's signature (mi_bandlimit.signature), shared by the tracer,
the shader library and the Mitsuba texture."""

from __future__ import annotations

import pytest

import mi_bandlimit as mb
from mi_bandlimit import shaders
from mi_bandlimit.signature import FEATURES, features_of, parameters, shapes_for, uniforms_of


def shader(u, n, view, scale=2.0, tint=(1, 0.5, 0.25), mode="fast", flag=True):
    return u * scale


def test_parameters_classify_inputs_uniforms_and_python_defaults():
    kinds = [(p.name, p.kind, p.default) for p in parameters(shader)]
    assert kinds == [("u", "input", None), ("n", "input", None), ("view", "input", None),
                     ("scale", "uniform", 2.0), ("tint", "uniform", (1.0, 0.5, 0.25)),
                     ("mode", "python", "fast"), ("flag", "python", True)]
    assert features_of(shader) == ["u", "n", "view"]
    assert uniforms_of(shader) == {"scale": 2.0, "tint": (1.0, 0.5, 0.25)}
    assert shapes_for(shader) == {"n": 3, "view": 3}


def test_the_tracer_and_the_library_read_the_same_signature():
    prog = mb.trace(shader, shapes=shapes_for(shader))
    assert prog.inputs == ["u", "n.x", "n.y", "n.z", "view.x", "view.y", "view.z"]
    assert prog.uniforms == {"scale": 2.0, "tint.x": 1.0, "tint.y": 0.5, "tint.z": 0.25}
    assert shaders.FEATURES is FEATURES and shaders.features_of is features_of


def test_bad_signatures_are_refused_with_what_is_allowed():
    with pytest.raises(ValueError, match=r"\*args / \*\*kwargs"):
        parameters(lambda u, *rest: u)
    with pytest.raises(mb.TraceError, match=r"\*args / \*\*kwargs"):
        mb.trace(lambda u, **kw: u)
    with pytest.raises(ValueError, match="asks for input 'w': unknown feature 'w'; features are u, v, p"):
        features_of(lambda u, w: u)
