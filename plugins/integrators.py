"""Integrators that give textures their pixel footprint: ``footprint`` and ``footprint_path``.

Mitsuba's built-in integrators never fill ``si.duv_dx`` / ``si.duv_dy`` (the
path tracer turns the camera's ray differential into a plain ray), so a
band-limited texture would see no footprint. These two intersect the camera's
``RayDifferential3f`` themselves (:func:`.footprint.camera_hit`, seeded with the
ray differentials, which ``mi.render`` scales to 1/sqrt(spp) of a pixel) and
store the screen-space footprint in the interaction: ``si.duv_dx, si.duv_dy`` are
d uv/dx, d uv/dy as in Mitsuba, but **``si.dn_du, si.dn_dv`` hold dn/dx, dn/dy**
(screen-space derivatives of the shading normal, not Mitsuba's dn/du, dn/dv; see
:mod:`.footprint`). They compute only the partials that the smoothed programs of
the scene's ``bandlimited`` textures read (the union of their features): none for
textures that run their plain shader, no normal derivatives unless a shader reads ``n``.

``footprint``
    A primary-hit integrator: the BSDF's diffuse reflectance (for ``diffuse``,
    its ``reflectance`` texture) at the camera hit, ``background`` for misses.
    No lights are needed: the paper's shaders light themselves. This is how
    the paper's images are rendered and measured.

    ============ ========= ======= ==================================================
    name         type      default meaning
    ============ ========= ======= ==================================================
    background   rgb/float 0       value of pixels whose ray misses every shape
    ============ ========= ======= ==================================================

``footprint_path``
    The same footprint at the camera hit, then an ordinary unidirectional path
    tracer (emitter sampling + BSDF sampling, multiple importance sampling
    with the power heuristic, Russian roulette), so a band-limited texture
    works in a normally lit scene. Deeper bounces carry no differentials: the
    texture runs its plain shader there.

    ============= ======= ======= =================================================
    name          type    default meaning
    ============= ======= ======= =================================================
    max_depth     integer -1      longest path (-1: unbounded; 1: emitters only)
    rr_depth      integer 5       depth from which Russian roulette starts
    hide_emitters boolean false   hide directly visible emitters
    ============= ======= ======= =================================================

Differentiable rendering
    ``footprint`` is differentiable: ``mi.render(scene, params)`` followed by
    ``dr.backward(loss)`` (or ``dr.forward``) gives the gradient w.r.t. the
    parameters exposed by ``mi.traverse`` as differentiable (a ``bandlimited``
    texture's shader uniforms). Its image depends on them only through the texture
    lookup at the camera hit, so it differentiates its own render under AD (exact:
    no sampled path). ``footprint_path`` is not differentiable: its render_forward /
    render_backward raise NotImplementedError saying so.

Example::

    <integrator type="footprint"/>
    <integrator type="footprint_path"><integer name="max_depth" value="6"/></integrator>

Render smoothed textures at 1 spp with ``<rfilter type="box"/>`` (see
``BandlimitedTexture``).
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi

from . import bandlimited
from .footprint import camera_hit
from .properties import PluginError, Reader

VARIANT = mi.variant()   # the variant these classes were built for


def _uses_bandlimited(shape) -> bool:
    keys = list(mi.traverse(shape).keys())
    prefixes = {k[: -len("sigma_pixel")] for k in keys if k.endswith("sigma_pixel")}
    return any(p + "time" in keys and p + "light" in keys for p in prefixes)


def check_scene(scene: mi.Scene) -> None:
    """Raise PluginError for a mesh without uv that carries a bandlimited texture.

    A mesh without texture coordinates gets per-triangle uv from Mitsuba:
    useless for texturing, and its footprint is meaningless.
    """
    for shape in scene.shapes():
        if shape.is_mesh() and not shape.has_vertex_texcoords() and _uses_bandlimited(shape):
            name = shape.id() or type(shape).__name__
            raise PluginError(f"shape {name!r} is a mesh without uv (vertex texture coordinates), but "
                              "its BSDF has a bandlimited texture, which needs uv: export the mesh with "
                              "texture coordinates (PLY 's, t' / 'u, v', OBJ 'vt'), e.g. as "
                              "scenes/make_meshes.py does")


def _check_once(integrator, scene: mi.Scene) -> None:
    """Run :func:`check_scene` once per scene and integrator (at the first sample() call), and
    scope the texture calls of this render to the scene's own bandlimited textures
    (:class:`~.bandlimited._RenderScope`)."""
    key = (id(scene), len(scene.shapes()))
    if getattr(integrator, "_checked", None) != key:
        check_scene(scene)
        integrator._checked = key
        integrator._textures = bandlimited.scene_textures(scene)
    bandlimited.SCOPE.textures = frozenset(id(t) for t in integrator._textures)
    second_order = any(t.footprint_order == 2 for t in integrator._textures)
    bandlimited.SCOPE.camera_axis = (camera_axis(getattr(integrator, "_sensor", 0), scene)
                                     if second_order else None)
    # read per render: a traverse() edit (sigma_pixel to 0) changes what a texture smooths
    integrator._features = bandlimited.footprint_features(integrator._textures)


def camera_axis(sensor, scene: mi.Scene):
    """The unit optical axis (a Vector3f) of a pinhole ``sensor`` (a Sensor or an index into
    the scene's), for the second-order footprint; None for any other camera model. Stays
    on the device (no read-back), so a frozen render can record it."""
    if not isinstance(sensor, mi.Sensor):
        sensors = scene.sensors()
        if not isinstance(sensor, int) or not 0 <= sensor < len(sensors):
            return None
        sensor = sensors[sensor]
    if sensor.class_name() != "PerspectiveCamera":
        return None
    return dr.normalize(sensor.world_transform() @ mi.Vector3f(0.0, 0.0, 1.0))


def _render_remembering_sensor(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
    """``SamplingIntegrator.render``, remembering the sensor (for :func:`camera_axis`)."""
    self._sensor = sensor
    return mi.SamplingIntegrator.render(self, scene, sensor, seed, spp, develop, evaluate)


class _scoped:
    """``with _scoped(integrator, scene):`` checks the scene once and scopes texture calls to it."""

    def __init__(self, integrator, scene) -> None:
        self.integrator, self.scene = integrator, scene

    def __enter__(self):
        _check_once(self.integrator, self.scene)

    def __exit__(self, *exc):
        bandlimited.SCOPE.textures = None
        bandlimited.SCOPE.camera_axis = None
        return False


class FootprintIntegrator(mi.SamplingIntegrator):
    __doc__ = __doc__
    render = _render_remembering_sensor

    # ---- differentiable rendering: mi.render(scene, params) + dr.backward / dr.forward -------------
    # The image depends on the scene parameters only through the camera hit's texture lookup
    # (no sampled path): differentiating the whole 1-spp render under AD is exact, and cheap.
    # mi.render's custom op calls these two (the convention of mi.ad.common.ADIntegrator).
    def _render_with_ad(self, scene, sensor, seed, spp):
        self._sensor = sensor
        with dr.resume_grad():
            return mi.SamplingIntegrator.render(self, scene, sensor, seed, spp, True, False)

    def render_forward(self, scene, params, sensor=0, seed=0, spp=0):
        """Forward-mode derivative of the image w.r.t. the parameters whose gradients are set."""
        with dr.resume_grad():
            image = self._render_with_ad(scene, sensor, seed, spp)
            dr.forward_to(image)
            return dr.grad(image)

    def render_backward(self, scene, params, grad_in, sensor=0, seed=0, spp=0) -> None:
        """Reverse mode: accumulate ``grad_in`` (d loss / d image) into the parameters' gradients."""
        with dr.resume_grad():
            image = self._render_with_ad(scene, sensor, seed, spp)
            dr.set_grad(image, grad_in)
            dr.enqueue(dr.ADMode.Backward, image)
            dr.traverse(dr.ADMode.Backward)

    def __init__(self, props: mi.Properties) -> None:
        mi.SamplingIntegrator.__init__(self, props)
        r = Reader(props, "footprint integrator")
        bg = r.vector3("background", (0.0, 0.0, 0.0))
        if mi.is_rgb:
            self.background = mi.Spectrum(*bg)
        else:   # mono: its luminance; spectral: a flat spectrum of that luminance
            self.background = mi.Spectrum(0.212671 * bg[0] + 0.715160 * bg[1] + 0.072169 * bg[2])
        r.reject_unknown(["background", "samples_per_pass", "timeout", "hide_emitters"])

    def sample(self, scene, sampler, ray, medium=None, active=True):
        """Diffuse reflectance at the camera hit (with uv partials), background for misses."""
        with _scoped(self, scene):
            return self._sample(scene, ray, active)

    def _sample(self, scene, ray, active):
        active = mi.Bool(active)
        si = camera_hit(scene, ray, active, self._features)
        valid = active & si.is_valid()
        bsdf = si.bsdf(ray)
        value = bsdf.eval_diffuse_reflectance(si, valid)
        result = dr.select(valid, mi.Spectrum(value), mi.Spectrum(self.background))
        return result, valid, []

    def aov_names(self):
        return []

    def to_string(self) -> str:
        return "FootprintIntegrator[]"


_NOT_DIFFERENTIABLE = ("the footprint_path integrator has no differentiable render path (its "
                       "light transport would need Mitsuba's path-replay integrators); render "
                       "gradients of a bandlimited texture with the 'footprint' integrator")


def _mis_weight(pdf_a, pdf_b):
    """Power heuristic pdf_a^2 / (pdf_a^2 + pdf_b^2), 0 where undefined."""
    a2 = dr.square(pdf_a)
    w = a2 / (a2 + dr.square(pdf_b))
    return dr.select(dr.isfinite(w), w, 0.0)


class FootprintPathIntegrator(mi.SamplingIntegrator):
    """Path tracer whose camera vertex has a texture footprint (see the module docstring)."""

    render = _render_remembering_sensor

    def render_forward(self, scene, params, sensor=0, seed=0, spp=0):
        raise NotImplementedError(_NOT_DIFFERENTIABLE)

    def render_backward(self, scene, params, grad_in, sensor=0, seed=0, spp=0):
        raise NotImplementedError(_NOT_DIFFERENTIABLE)

    def __init__(self, props: mi.Properties) -> None:
        mi.SamplingIntegrator.__init__(self, props)
        r = Reader(props, "footprint_path integrator")
        max_depth = r.integer("max_depth", -1)
        if max_depth < -1:
            raise r.error("max_depth", max_depth, "must be -1 (unbounded) or >= 0")
        self.max_depth = 0xFFFFFFFF if max_depth == -1 else max_depth
        self.rr_depth = r.integer("rr_depth", 5)
        if self.rr_depth <= 0:
            raise r.error("rr_depth", self.rr_depth, "must be > 0")
        self.hide_emitters_ = False
        if r.has("hide_emitters"):
            if r.kind("hide_emitters") != "Bool":
                raise r._wrong_type("hide_emitters", "a boolean")
            self.hide_emitters_ = bool(props.get("hide_emitters"))
        r.reject_unknown(["max_depth", "rr_depth", "hide_emitters", "samples_per_pass", "timeout"])

    def _vertex(self, scene, sampler, ray, si, L, beta, eta, depth, si_prev, pdf_prev, delta_prev, active):
        """One path vertex: emission (MIS), emitter sampling, BSDF sampling, roulette."""
        ctx = mi.BSDFContext()
        bsdf = si.bsdf(ray)
        # emission at si, weighted against the emitter sampling of the previous vertex
        ds = mi.DirectionSample3f(scene, si=si, ref=si_prev)
        em_pdf = scene.pdf_emitter_direction(si_prev, ds, ~delta_prev)
        mis = _mis_weight(pdf_prev, em_pdf)
        emit_active = active
        if self.hide_emitters_:
            emit_active = active & (depth > 0)
        L = L + dr.select(emit_active, beta * mis * ds.emitter.eval(si, emit_active), 0.0)

        active_next = active & (depth + 1 < self.max_depth) & si.is_valid()
        # emitter sampling
        active_em = active_next & mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
        ds, em_weight = scene.sample_emitter_direction(si, sampler.next_2d(), True, active_em)
        active_em &= ds.pdf != 0.0
        wo = si.to_local(ds.d)
        bsdf_val, bsdf_pdf = bsdf.eval_pdf(ctx, si, wo, active_em)
        mis_em = dr.select(ds.delta, 1.0, _mis_weight(ds.pdf, bsdf_pdf))
        L = L + dr.select(active_em, beta * mis_em * bsdf_val * em_weight, 0.0)
        # BSDF sampling
        bs, bsdf_weight = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), active_next)
        ray = si.spawn_ray(si.to_world(bs.wo))
        beta = beta * bsdf_weight
        eta = eta * bs.eta
        si_prev = mi.Interaction3f(si)
        pdf_prev = bs.pdf
        delta_prev = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
        depth = dr.select(active, depth + 1, depth)
        # Russian roulette
        beta_max = dr.max(mi.unpolarized_spectrum(beta))
        active_next &= beta_max != 0.0
        rr_prob = dr.minimum(beta_max * dr.square(eta), 0.95)
        rr_active = depth >= self.rr_depth
        beta = dr.select(rr_active, beta * dr.rcp(rr_prob), beta)
        rr_continue = sampler.next_1d() < rr_prob
        active_next &= ~rr_active | rr_continue
        return ray, L, beta, eta, depth, si_prev, pdf_prev, delta_prev, active_next

    def sample(self, scene, sampler, ray_, medium=None, active=True):
        """Radiance along the camera ray; the first vertex sees the texture footprint."""
        with _scoped(self, scene):
            return self._sample(scene, sampler, ray_, active)

    def _sample(self, scene, sampler, ray_, active):
        active = mi.Bool(active)
        L = mi.Spectrum(0.0)
        beta = mi.Spectrum(1.0)
        eta = mi.Float(1.0)
        depth = mi.UInt32(0)
        si_prev = dr.zeros(mi.Interaction3f)
        pdf_prev = mi.Float(1.0)
        delta_prev = mi.Bool(True)
        si = camera_hit(scene, ray_, active, self._features)
        valid = active & si.is_valid()
        ray = mi.Ray3f(ray_)
        if self.max_depth == 0:
            return L, valid, []
        ray, L, beta, eta, depth, si_prev, pdf_prev, delta_prev, active = self._vertex(
            scene, sampler, ray, si, L, beta, eta, depth, si_prev, pdf_prev, delta_prev, active)

        def body(sampler, ray, L, beta, eta, depth, si_prev, pdf_prev, delta_prev, active):
            si = scene.ray_intersect(ray, mi.RayFlags.All, False, active)
            out = self._vertex(scene, sampler, ray, si, L, beta, eta, depth, si_prev, pdf_prev,
                               delta_prev, active)
            return (sampler,) + out

        state = dr.while_loop(
            state=(sampler, ray, L, beta, eta, depth, si_prev, pdf_prev, delta_prev, active),
            cond=lambda sampler, ray, L, beta, eta, depth, si_prev, pdf_prev, delta_prev, active: active,
            body=body,
            labels=("sampler", "ray", "L", "beta", "eta", "depth", "si_prev", "pdf_prev",
                    "delta_prev", "active"),
            label="footprint_path")
        L = state[2]
        return L, valid, []

    def aov_names(self):
        return []

    def to_string(self) -> str:
        return (f"FootprintPathIntegrator[max_depth={self.max_depth}, rr_depth={self.rr_depth}, "
                f"hide_emitters={self.hide_emitters_}]")


def register() -> None:
    """Register ``footprint`` and ``footprint_path`` for the active variant."""
    # bind the classes now: a later reload (another variant) rebinds the module's names
    fp, fpp = FootprintIntegrator, FootprintPathIntegrator
    mi.register_integrator("footprint", lambda props: fp(props))
    mi.register_integrator("footprint_path", lambda props: fpp(props))


__all__ = ["FootprintIntegrator", "FootprintPathIntegrator", "check_scene", "register",
           "PluginError"]
