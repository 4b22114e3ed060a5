"""The ``bandlimited`` texture: a procedural shader smoothed over the pixel footprint.

Plugin parameters
-----------------

============== =========== ======================= ==============================================
name           type        default                 meaning
============== =========== ======================= ==============================================
shader         string      (required)              a built-in shader name
                                                   (``mi_bandlimit.shaders.NAMES``) or
                                                   ``"package.module:function"``; from Python
                                                   also a :class:`Shader` object wrapping a
                                                   function
rule           string      ``gaussian``            ``none | dorn | gaussian | box | tent | mc |``
                                                   ``dorn2015`` (Dorn et al. as published),
                                                   or the path of a tuned choice file (.json),
                                                   or ``footprint_exact``: the plain shader
                                                   averaged over its inputs' Gaussian (what a
                                                   perfect rule returns; :mod:`.reference`)
reference_samples integer  4096                    samples of ``footprint_exact`` (>= 1)
footprint_order integer    1                       1: the linearised footprint; 2: its mean
                                                   and covariance to second order in the
                                                   pixel offset (a pinhole camera;
                                                   :mod:`.footprint`)
rho            string      ``zero``                correlation rule: ``zero | affine | sampled``
samples        integer     8                       Monte Carlo samples of the ``mc`` rule (2..32)
choices        string      (none)                  path of a tuned per-node choice file;
                                                   overrides ``rule``/``rho``/``samples``
parallax       string      ``none``                ``none | ripples | spheres`` mapping applied
                                                   in front of the shader (smoothed with it)
time           float       0                       the shader's time input ``t`` (exact)
light          vector      normalize(0.3, 0.8, 1)  the light direction input ``light`` (exact)
sigma_pixel    float       0.5                     pixel kernel std-dev, in pixels
to_uv          transform   identity                applied to the surface uv (2D part of the
                                                   4x4: ``<scale>``, ``<translate>``, ``<rotate
                                                   z>``)
<uniform>      float/rgb   shader default          each shader parameter with a default
                                                   (a float or a 3-tuple) is a property of the
                                                   same name
============== =========== ======================= ==============================================

Shader inputs
-------------
A shader's positional parameters name its inputs, taken from the fixed set
``mi_bandlimit.signature.FEATURES`` (only those it asks for are computed):

=========== ====== =================================================================
feature     width  value (world space)
=========== ====== =================================================================
u, v        1      surface uv after ``to_uv``
p           3      hit position
n           3      shading normal, flipped to face the viewer (as the reference does)
view        3      unit vector from the hit point to the viewer
light       3      the ``light`` property (exact)
t           1      the ``time`` property (exact)
dpdu, dpdv  3      surface tangents dp/du, dp/dv after ``to_uv`` (exact)
=========== ====== =================================================================

Footprint
---------
The texture reads the screen-space footprint that the ``footprint`` integrators
store in the interaction (:mod:`.footprint`): ``si.duv_dx, si.duv_dy`` (d uv/dx,
d uv/dy, Mitsuba's meaning) and **``si.dn_du, si.dn_dv`` as dn/dx, dn/dy** (the
screen-space derivatives of the shading normal, *not* Mitsuba's dn/du, dn/dv). It
builds every varying feature's Jacobian J from them (:func:`.footprint.features`)
and evaluates the smoothed program with inputs X ~ N(mean, F F^T), F =
sigma_pixel J (rows: flattened features; columns: screen x and y), the pixel's
Gaussian footprint pushed through the local linearisation: full and correlated,
not diagonal. (Inside the program the correlation of two operands survives only
under the ``affine`` rho rule; ``zero`` treats them as independent.) Without
differentials (the built-in integrators, or deeper bounces of ``footprint_path``),
with ``sigma_pixel = 0`` or with ``rule = none``, the plain shader runs.

Render smoothed images at 1 spp with ``<rfilter type="box"/>`` and a
stratified sampler without jitter (the pixel centre): the smoothing already is
the pixel kernel, a gaussian film filter would blur a second time.

Parameters exposed to ``mi.traverse`` (``time``, ``light``, ``sigma_pixel``
and the shader's uniforms) are opaque Dr.Jit values: editing them re-runs the
same kernel, no recompilation (except switching ``sigma_pixel`` to or from 0,
which switches between the plain and the smoothed program).

The shader's uniforms are *differentiable* parameters (``time``, ``light`` and
``sigma_pixel`` are not): enable gradients on one (``dr.enable_grad(params[key])``)
and ``mi.render(scene, params)`` with the ``footprint`` integrator, then
``dr.backward(loss)``, gives d loss / d uniform. Through a smoothed program that is
the derivative of the convolved shader, nonzero where the plain shader's (of steps,
fracts, selects) is zero almost everywhere.

Example::

    <texture type="bandlimited" name="reflectance">
        <string name="shader" value="bricks"/>
        <string name="rule" value="gaussian"/>
        <string name="parallax" value="ripples"/>
        <float name="time" value="0.3"/>
    </texture>

    # Python: a function of mi_bandlimit.ops, wrapped for load_dict
    {"type": "bandlimited", "shader": Shader(lambda u, v: o.step(0.5, o.fract(u)))}
"""

from __future__ import annotations

import math
import os
import threading
import weakref
from typing import Any, Callable

import drjit as dr
import mitsuba as mi

import mi_bandlimit as mb
from mi_bandlimit import shaders as library
from mi_bandlimit.signature import features_of, name_of, uniforms_of

from .footprint import (EXACT_FEATURES, FEATURES, FOOTPRINT_ORDERS, VECTOR_FEATURES, camera_hit, random_camera_hits,
                        depth_rate, features, gaussian_footprint, has_footprint)
from .output import as_channels as _as_channels, luminance as _luminance, patch_stats as _patch_stats
from .properties import PluginError, Reader
from .reference import DEFAULT_SAMPLES, RULE as FOOTPRINT_EXACT, check_samples, footprint_exact

VARIANT = mi.variant()   # the variant these classes were built for

PROPERTIES = ("shader", "rule", "rho", "samples", "choices", "parallax", "time", "light",
              "sigma_pixel", "to_uv", "reference_samples", "footprint_order")
DEFAULT_FOOTPRINT_ORDER = 1
_n = math.sqrt(0.3 ** 2 + 0.8 ** 2 + 1.0)
DEFAULT_LIGHT = (0.3 / _n, 0.8 / _n, 1.0 / _n)
# Mitsuba instantiates plugins on several threads; tracing a shader is Python code: one at a time
_TRACE_LOCK = threading.RLock()
_INSTANCES: "weakref.WeakSet" = weakref.WeakSet()   # live textures, for calibrate_scene()


class _RenderScope(threading.local):
    """The bandlimited textures of the scene being rendered (set by the footprint integrators).

    Mitsuba traces a texture call as a virtual call over *every live instance* of
    the class, other scenes' included: without a scope, each render would trace
    (and compile into its kernel) the smoothed programs of all loaded scenes,
    which costs time, changes the kernel with whatever else is alive, and fails
    on another scene's uncalibrated program. Within a scope, a texture of
    another scene returns 0 without tracing its program.
    """

    textures: frozenset | None = None
    camera_axis = None      # a pinhole camera's optical axis, a Vector3f (second-order footprint)


SCOPE = _RenderScope()


def scene_textures(scene: mi.Scene) -> list:
    """The live bandlimited textures that belong to ``scene`` (found through mi.traverse)."""
    values = [v for _, v in mi.traverse(scene).items()]   # kept alive while ids are compared
    in_scene = {id(v) for v in values}
    return [t for t in list(_INSTANCES) if id(t.sigma_pixel) in in_scene]


def footprint_features(textures) -> frozenset:
    """The features whose footprint (Jacobian) any of ``textures`` reads at this render."""
    return frozenset().union(*[t.footprint_features for t in textures])


class Shader(mi.Object):
    """A Python shader function wrapped so that ``mi.load_dict`` accepts it.

    Mitsuba's dictionary parser refuses plain Python callables, so pass
    ``{"type": "bandlimited", "shader": Shader(fn)}``.
    """

    def __init__(self, fn: Callable) -> None:
        super().__init__()
        if not callable(fn):
            raise PluginError(f"Shader() needs a shader function, got {type(fn).__name__}")
        self.fn = fn

    def to_string(self) -> str:
        return f"Shader[{getattr(self.fn, '__name__', 'shader')}]"


def _shader_from(spec: Any, where: str) -> Callable:
    """A shader function from a :class:`Shader`, a callable, a built-in name or "module:function"."""
    if isinstance(spec, Shader) or callable(getattr(spec, "fn", None)):   # a Shader of any variant
        return spec.fn
    try:
        return library.resolve(spec)
    except ValueError as e:
        raise PluginError(f"{where}: property 'shader' = {spec!r}: {e}") from None


def _signature(fn: Callable, where: str) -> tuple[list[str], dict[str, Any]]:
    """(features, uniform defaults) of a shader; its uniforms must not shadow a texture property."""
    try:
        feats, uniforms = features_of(fn), uniforms_of(fn)
    except ValueError as e:
        raise PluginError(f"{where}: {e}") from None
    clash = [u for u in uniforms if u in PROPERTIES]
    if clash:
        raise PluginError(f"{where}: shader {name_of(fn)!r} has a constant named {clash[0]!r}, "
                          f"which is a property of the texture ({', '.join(PROPERTIES)}); rename it")
    return feats, uniforms


class BandlimitedTexture(mi.Texture):
    __doc__ = __doc__

    def __init__(self, props: mi.Properties) -> None:
        mi.Texture.__init__(self, props)
        _INSTANCES.add(self)
        r = Reader(props, "bandlimited texture")
        self._where = r.where
        if not mi.is_rgb and not mi.is_monochromatic:
            raise PluginError(f"{r.where}: variant {mi.variant()!r} is spectral; the bandlimited "
                              "texture supports the *_rgb and *_mono variants")

        # --- the shader --------------------------------------------------------------------
        if not r.has("shader"):
            raise PluginError(f"{r.where}: property 'shader' is required: a built-in name "
                              f"({', '.join(library.NAMES)}) or 'package.module:function'")
        kind = r.kind("shader")
        if kind not in ("String", "Object", "Any"):
            raise r._wrong_type("shader", "a string (shader name or 'package.module:function')")
        spec = props.get("shader")
        base_fn = _shader_from(spec, r.where)
        self.shader_name = spec if isinstance(spec, str) else name_of(base_fn)
        self.parallax = r.string("parallax", "none", library.PARALLAX)
        fn = library.compose(base_fn, self.parallax)
        self._fn = fn
        self.features, uniform_defaults = _signature(fn, r.where)

        # --- rules ------------------------------------------------------------------------------
        rule = r.string("rule", "gaussian")
        choices, choices_prop = r.string("choices", None), "choices"
        if choices is not None and not choices.strip():
            choices = None
        ref_samples = r.integer("reference_samples", DEFAULT_SAMPLES)
        try:
            ref_samples = check_samples(ref_samples)
        except ValueError:
            raise r.error("reference_samples", ref_samples, "must be an integer >= 1") from None
        self.reference_samples = None          # footprint_exact's sample count, when it runs
        if rule == FOOTPRINT_EXACT:
            self.reference_samples, rule = ref_samples, "none"
        elif rule.endswith(".json"):
            choices, rule, choices_prop = rule, "gaussian", "rule"
        elif rule not in mb.ALL_RULES:
            raise r.error("rule", rule, f"allowed: {', '.join(mb.ALL_RULES)}, {FOOTPRINT_EXACT}, "
                          "or a choice file (.json)")
        self.rule = rule
        self.rho = r.string("rho", "zero", mb.RHOS)
        self.samples = r.integer("samples", 8, tuple(mb.MC_SAMPLES))
        self.choices_path = _resolve_path(choices, r, choices_prop) if choices is not None else None

        # --- exact inputs and parameters ----------------------------------------------------------
        self.time = dr.opaque(mi.Float, r.float("time", 0.0))
        light = r.vector3("light", DEFAULT_LIGHT)
        ln = math.sqrt(sum(x * x for x in light))
        if not ln > 0:
            raise r.error("light", light, "the light direction must not be zero")
        self.light = dr.opaque(mi.Vector3f, [x / ln for x in light])
        sigma = r.float("sigma_pixel", 0.5, minimum=0.0)
        self.sigma_pixel = dr.opaque(mi.Float, sigma)
        self._sigma_zero = sigma == 0.0
        (self._A, self._b) = r.transform_uv("to_uv")
        self.footprint_order = r.integer("footprint_order", DEFAULT_FOOTPRINT_ORDER, FOOTPRINT_ORDERS)

        # --- shader uniforms -------------------------------------------------------------------------
        self.uniforms: dict[str, Any] = {}
        for name, default in uniform_defaults.items():
            if isinstance(default, tuple):
                self.uniforms[name] = dr.opaque(mi.Vector3f, list(r.vector3(name, default)))
            else:
                self.uniforms[name] = dr.opaque(mi.Float, r.float(name, default))
        r.reject_unknown(list(PROPERTIES) + list(self.uniforms))

        # --- the smoothed program (traced once; also validates the shader for rule=none) ----------
        self._smoothed = None
        shapes = {f: 3 for f in self.features if f in VECTOR_FEATURES}
        try:
            with _TRACE_LOCK:
                if self.rule != "none" or self.choices_path is not None:
                    self._smoothed = mb.smooth(fn, rule=self.rule, rho=self.rho, samples=self.samples,
                                               shapes=shapes, choices=self.choices_path)
                    self._traced = self._smoothed.program
                else:
                    self._traced = mb.trace(fn, shapes=shapes)
        except (ValueError, TypeError, FileNotFoundError) as e:
            raise PluginError(f"{r.where}: shader {self.shader_name!r} with rule={self.rule!r}"
                              + (f", choices={self.choices_path!r}" if self.choices_path else "")
                              + f": {e}") from None
        self._stats: tuple[float, float] | None = None

    # ---- Texture interface ----------------------------------------------------------------------
    def eval(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True):
        """The (smoothed) shader colour at ``si`` (Color3f; luminance in mono variants)."""
        chans = self._channels(si, active)
        if mi.is_monochromatic:
            return mi.UnpolarizedSpectrum(_luminance(chans))
        return mi.Color3f(*chans) if len(chans) == 3 else mi.Color3f(chans[0])

    def eval_1(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True):
        """A scalar: the shader's value, or the luminance of its colour."""
        return _luminance(self._channels(si, active))

    def eval_3(self, si: mi.SurfaceInteraction3f, active: mi.Bool = True):
        """An RGB triple (a scalar shader is repeated)."""
        chans = self._channels(si, active)
        return mi.Color3f(*chans) if len(chans) == 3 else mi.Color3f(chans[0])

    def mean(self) -> float:
        """Mean of the plain shader over a 64 x 64 uv patch (an estimate; procedural)."""
        return self._patch_stats()[0]

    def max(self) -> float:
        """Maximum of the plain shader over the same uv patch (an estimate)."""
        return self._patch_stats()[1]

    def is_spatially_varying(self) -> bool:
        return True

    def traverse(self, callback) -> None:
        callback.put("time", self.time, mi.ParamFlags.NonDifferentiable)
        callback.put("light", self.light, mi.ParamFlags.NonDifferentiable)
        callback.put("sigma_pixel", self.sigma_pixel, mi.ParamFlags.NonDifferentiable)
        for name, value in self.uniforms.items():
            callback.put(name, value, mi.ParamFlags.Differentiable)

    def parameters_changed(self, keys: list[str] | None = None) -> None:
        dr.make_opaque(self.time, self.light, self.sigma_pixel, *self.uniforms.values())
        try:
            self._sigma_zero = float(self.sigma_pixel[0]) == 0.0
        except Exception:
            self._sigma_zero = False
        self._stats = None

    def to_string(self) -> str:
        nodes = len(self._smoothed.program) if self._smoothed is not None else 0
        rule = FOOTPRINT_EXACT if self.reference_samples is not None else self.rule
        return (f"BandlimitedTexture[shader={self.shader_name!r}, parallax={self.parallax!r}, "
                f"rule={rule!r}, rho={self.rho!r}, choices={self.choices_path!r}, "
                f"footprint_order={self.footprint_order}, "
                f"inputs={self.features}, program_nodes={nodes}]")

    # ---- internals ------------------------------------------------------------------------------
    @property
    def program(self):
        """The smoothed program (a SmoothedProgram), or None when the plain shader runs."""
        return self._smoothed

    @property
    def footprint_features(self) -> frozenset:
        """The varying features whose footprint this texture reads now (none for the plain shader)."""
        if (self._smoothed is None and self.reference_samples is None) or self._sigma_zero:
            return frozenset()
        return frozenset(name.partition(".")[0] for name in self._traced.inputs) - EXACT_FEATURES

    def reference_mode(self, samples: int | None) -> tuple:
        """Run ``footprint_exact`` with ``samples`` (None: the texture's own rule) from the next
        render on; returns the previous setting, as the argument tuple that restores it."""
        old = (self.reference_samples,)
        self.reference_samples = None if samples is None else check_samples(samples)
        return old

    @property
    def shader(self) -> Callable:
        """The shader function (with the parallax mapping in front, if any)."""
        return self._fn

    def _channels(self, si: mi.SurfaceInteraction3f, active) -> list:
        if SCOPE.textures is not None and id(self) not in SCOPE.textures:
            return [dr.zeros(mi.Float, dr.width(si.uv.x))] * 3   # another scene's texture: not traced
        reference = self.reference_samples is not None
        smooth = ((self._smoothed is not None or reference) and not self._sigma_zero
                  and has_footprint(si))
        axis = SCOPE.camera_axis if smooth and self.footprint_order == 2 else None
        tau = depth_rate(si, axis) if axis is not None else None
        values, jac = features(si, self.features, self._A, self._b, self.time, self.light,
                               with_jacobian=smooth)
        if smooth:
            means, rows = gaussian_footprint(values, jac, self.sigma_pixel, tau)
        if smooth and reference:
            return footprint_exact(self._fn, means, rows, self.reference_samples, self.uniforms,
                                   VECTOR_FEATURES, lambda out: _as_channels(out, self._where))
        if not smooth:
            kwargs = {}
            for f in self.features:
                v = values[f]
                kwargs[f] = mi.Vector3f(*v) if f in VECTOR_FEATURES else v[0]
            kwargs.update(self.uniforms)
            return _as_channels(self._fn(**kwargs), self._where)
        means, factor, uniforms = self._program_inputs(means, rows)
        out = self._smoothed.evaluate(means, factor, uniforms, want_var=False)   # the texture reads means
        return [m for m, _ in out]

    def _program_inputs(self, values: dict, rows: dict):
        """(means, factor, uniforms) of the smoothed program from the features' Gaussian
        (:func:`.footprint.gaussian_footprint`: per feature its means and factor rows)."""
        prog = self._smoothed.program
        means, factor = [], []
        for name in prog.inputs:
            feat, _, comp = name.partition(".")
            i = "xyz".index(comp) if comp else 0
            means.append(values[feat][i])
            r = rows.get(feat)
            factor.append(None if r is None else list(r[i]))
        uniforms = {}
        for name, value in self.uniforms.items():
            if isinstance(value, mi.Vector3f):
                for i, c in enumerate("xyz"):
                    uniforms[f"{name}.{c}"] = value[i]
            else:
                uniforms[name] = value
        return means, factor, uniforms

    def calibrate(self, si: mi.SurfaceInteraction3f, samples: int = 16) -> dict:
        """Estimate the constant rho of the program's ``sampled`` nodes from lookups ``si``.

        ``si`` holds valid surface interactions with uv partials (e.g. camera hits from
        :func:`mi_bandlimit.plugins.footprint.camera_hit`); each lookup's features and
        footprint are one point of the scene's input distribution (supplement eq. 14,
        :meth:`SmoothedProgram.calibrate_flat`). Returns {node id: rho}.
        """
        if self._smoothed is None:
            return {}
        return self._smoothed.calibrate_flat(*self.footprint_inputs(si), samples)

    def footprint_inputs(self, si: mi.SurfaceInteraction3f) -> tuple[list, list, dict]:
        """(means, factor, uniforms) of the smoothed program at lookups ``si`` (valid
        interactions with uv partials): what :meth:`SmoothedProgram.evaluate` takes."""
        values, jac = features(si, self.features, self._A, self._b, self.time, self.light,
                               with_jacobian=True)
        return self._program_inputs(*gaussian_footprint(values, jac, self.sigma_pixel))

    def _patch_stats(self) -> tuple[float, float]:
        if self._stats is None:
            self._stats = _patch_stats(self)
        return self._stats


def _resolve_path(path: str, r: Reader, prop: str) -> str:
    """A choice file path, resolved like Mitsuba resolves scene files (scene folder first)."""
    candidates = [path]
    try:
        resolver = mi.file_resolver() if hasattr(mi, "file_resolver") else mi.Thread.thread().file_resolver()
        candidates.insert(0, str(resolver.resolve(path)))
    except Exception:
        pass
    for c in candidates:
        if os.path.isfile(c):
            return c
    raise r.error(prop, path, "the choice file does not exist")


def calibrate_scene(scene: mi.Scene, samples: int = 16, points: int = 4096, seed: int = 0,
                    hits: dict | None = None) -> dict:
    """Calibrate every ``sampled``-rho node of the scene's bandlimited textures (eq. 14).

    Traces ``points`` camera rays through random pixels of the first sensor (with
    their ray differentials, as the ``footprint`` integrator does) and calibrates
    each of the scene's textures whose program needs it on the valid hits. The
    values stay in the texture's program (``texture.program.save(path)`` writes
    them into a choice file as ``rho_value``). Limitation: a
    texture is calibrated on the hits of every shape, so in a scene with several
    textured shapes each sees the others' lookups too. Returns {texture: {node: rho}}.

    ``hits``: a cache (a dict the caller keeps) of the camera hits, for scenes that differ only
    in their textures (the tuner's candidates): the rays are traced once per set of features.
    """
    todo = [t for t in scene_textures(scene)
            if t._smoothed is not None and t._smoothed.needs_calibration()]
    if not todo:
        return {}
    feats = footprint_features(todo) or FEATURES
    key = (tuple(sorted(feats)), points, seed)
    si = hits.get(key) if hits is not None else None
    if si is None:
        try:
            si = random_camera_hits(scene, points, seed, feats)
        except ValueError as e:
            raise PluginError(f"calibrate_scene: {e}") from None
        if hits is not None:
            hits[key] = si
    return {t.to_string(): t.calibrate(si, samples) for t in todo}


def register() -> None:
    """Register ``bandlimited`` for the active variant."""
    cls = BandlimitedTexture      # bound now: a reload for another variant rebinds the name
    mi.register_texture("bandlimited", lambda props: cls(props))
