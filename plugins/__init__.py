"""Mitsuba 3 plugins of mi_bandlimit (import name ``mi_bandlimit.plugins``).

* texture ``bandlimited`` (:class:`~.bandlimited.BandlimitedTexture`): a procedural
  shader smoothed over each lookup's pixel footprint;
* integrators ``footprint`` (primary hit, the paper's protocol) and
  ``footprint_path`` (footprint at the camera hit, then path tracing)
  (:mod:`.integrators`), which store the footprint the texture needs;
* :mod:`.footprint`: the footprint itself (features, values, screen-space Jacobians).

Plugins are registered per Mitsuba variant. ``import mi_bandlimit`` calls
:func:`register`, which registers them for the active variant (if one is set)
and installs a Mitsuba variant callback, so a later ``mi.set_variant(...)``
registers them for the new variant too::

    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    import mi_bandlimit
    scene = mi.load_file("scenes/plane.xml", shader="bricks")
"""

from __future__ import annotations

_registered: set[str] = set()
_callback_installed = False


def _on_variant_change(old: str | None, new: str | None) -> None:
    if new:
        _register_variant(new)


def _register_variant(variant: str) -> bool:
    if variant in _registered:
        return True
    import mitsuba as mi

    if mi.variant() != variant or variant.startswith("scalar"):
        # plugins are vectorised Dr.Jit code: JIT variants only (llvm_*, cuda_*)
        return False
    import importlib

    from . import bandlimited, footprint, integrators

    # the plugin classes derive from the variant's mi.Texture / mi.SamplingIntegrator:
    # re-create them for a new variant (as Mitsuba does for its own Python plugins), in
    # import order (integrators -> bandlimited -> footprint)
    if footprint.VARIANT != variant:
        footprint = importlib.reload(footprint)
    if bandlimited.VARIANT != variant:
        bandlimited = importlib.reload(bandlimited)
    if integrators.VARIANT != variant:
        integrators = importlib.reload(integrators)
    bandlimited.register()
    integrators.register()
    _registered.add(variant)
    return True


def register() -> bool:
    """Register ``bandlimited``, ``footprint`` and ``footprint_path`` for the active variant.

    Safe to call at any time: without Mitsuba, or before a variant is set, it
    only arranges for registration at the next ``mi.set_variant``. Returns
    whether the plugins are registered for the active variant now.
    """
    global _callback_installed
    try:
        import mitsuba as mi
    except ImportError:
        return False
    if not _callback_installed:
        try:
            import mitsuba.detail

            mitsuba.detail.add_variant_callback(_on_variant_change)
            _callback_installed = True
        except (ImportError, AttributeError):
            pass
    variant = mi.variant()
    if not variant:
        return False
    return _register_variant(variant)


def __getattr__(name: str):
    # lazy access to the plugin classes (they need an active variant)
    if name in ("BandlimitedTexture", "Shader", "FEATURES"):
        from . import bandlimited
        return getattr(bandlimited, name)
    if name in ("FootprintIntegrator", "FootprintPathIntegrator"):
        from . import integrators
        return getattr(integrators, name)
    if name in ("PluginError", "user_message"):
        from . import properties
        return getattr(properties, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["register", "BandlimitedTexture", "Shader", "FEATURES", "FootprintIntegrator",
           "FootprintPathIntegrator", "PluginError", "user_message"]
