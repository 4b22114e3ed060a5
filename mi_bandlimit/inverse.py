"""Inverse rendering of a procedural texture through its smoothed program.

A stripe pattern ``step(1/2, fract(freq (u - 1/2) + phase))`` has a zero derivative w.r.t.
``freq`` and ``phase`` almost everywhere, so a gradient descent on an image loss cannot start
from the plain shader, at any spp. Its smoothed program (the shader convolved with the pixel's
Gaussian footprint; Yang & Barnes 2018, sec. 3) is a smooth function of both, and
``mi.render(scene, params)`` + ``dr.backward`` through the ``footprint`` integrator gives the
derivative of that convolution. Annealing ``sigma_pixel`` from a wide kernel down to the pixel
footprint (coarse to fine) lets the loss see edges that are several pixels off.

* :func:`scene` -- a fronto-parallel plane with the stripes texture (any rule, sigma, spp);
* :func:`target` -- the plain shader, supersampled (what a user would match);
* :func:`fit` -- ``mi.ad.Adam`` on (freq, phase) from a start, optional sigma annealing;
* :func:`basin` -- the largest start offset (in periods) from which each variant converges;
* :func:`backward_cost` -- time of a forward + backward pass relative to the plain render.

``python -m mi_bandlimit.inverse --bench`` prints the backward-pass cost; the example script
``examples/fit_stripes.py`` runs the fits and draws ``docs/inverse_rendering.png``.
See docs/differentiable.md.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

import mi_bandlimit  # noqa: F401  (registers the plugins; picks the libLLVM first)
import drjit as dr
import mitsuba as mi

from . import ops as o
from .interpreter import history_ops

TRUE = {"freq": 6.0, "phase": 0.3}       # the target's parameters
KEYS = {name: f"plane.bsdf.reflectance.{name}" for name in TRUE}
TOLERANCE = 0.02                          # converged: |freq error| / freq and |phase error| < 2%


DUTY = 0.1     # stripe width in periods; a constant, so the tracer sees a square wave


def stripes(u, v, freq=6.0, phase=0.3):
    """Hard stripes, ``DUTY`` of each period wide: ``freq`` periods across the plane,
    ``phase`` (in periods) at its centre."""
    return o.step(1.0 - DUTY, o.fract(freq * (u - 0.5) + phase))


def _ensure_variant() -> None:
    """An AD variant (``llvm_ad_rgb`` unless one is set); the plugins register on the change."""
    if not mi.variant() or "_ad_" not in mi.variant():
        mi.set_variant("llvm_ad_rgb")


def scene(rule: str = "gaussian", sigma: float = 0.5, width: int = 64, height: int = 48,
          spp: int = 1, jitter: bool = False, params: dict | None = None,
          shader=None, uv_scale: float = 1.0):
    """The plane z = 0 (uv = [0, 1]^2 over x, y in [-1, 1], times ``uv_scale``) seen head-on,
    with ``shader`` (a function or a built-in name; default :func:`stripes`, with ``params``
    defaulting to :data:`TRUE`) on it."""
    _ensure_variant()
    from mi_bandlimit.plugins.bandlimited import Shader
    if shader is None:
        shader, params = stripes, params or TRUE
    tex = {"type": "bandlimited", "shader": shader if isinstance(shader, str) else Shader(shader),
           "rule": rule, "sigma_pixel": float(sigma),
           "to_uv": mi.ScalarTransform4f().scale([uv_scale, uv_scale, 1.0]),
           **{k: float(v) for k, v in (params or {}).items()}}
    return mi.load_dict({
        "type": "scene",
        "integrator": {"type": "footprint"},
        "sensor": {
            "type": "perspective", "fov": 60.0, "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 1.0 / math.tan(math.pi / 6)],
                                                       target=[0, 0, 0], up=[0, 1, 0]),
            "sampler": {"type": "stratified", "sample_count": spp, "jitter": jitter},
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "rfilter": {"type": "box"}},
        },
        "plane": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale([1.0, 1.0, 1.0]),
                  "bsdf": {"type": "diffuse", "reflectance": tex}},
    })


def target(width: int = 64, height: int = 48, spp: int = 64) -> mi.TensorXf:
    """The plain shader at the true parameters, ``spp`` jittered samples per pixel (box filter)."""
    img = mi.render(scene("none", 0.0, width, height, spp, jitter=True), spp=spp)
    return mi.TensorXf(np.array(img))


def loss(img, ref):
    """Mean squared pixel error."""
    return dr.mean(dr.square(img - ref), axis=None)


def start_point(offset: float) -> dict[str, float]:
    """Parameters whose stripes are ``offset`` periods off at the centre of the plane (the phase)
    and between offset / 2 and 3 offset / 2 across it (the frequency, + offset)."""
    return {"freq": TRUE["freq"] + offset, "phase": TRUE["phase"] + offset}


def errors(values: dict[str, float]) -> dict[str, float]:
    """Relative frequency error, and phase error in periods (modulo 1: a whole period off
    renders the same image)."""
    d = values["phase"] - TRUE["phase"]
    return {"freq": abs(values["freq"] - TRUE["freq"]) / TRUE["freq"],
            "phase": abs(d - round(d))}


@dataclass
class History:
    """One fit: loss, parameters and their errors per iteration (before each step)."""

    loss: list[float] = field(default_factory=list)
    values: list[dict] = field(default_factory=list)
    sigma: list[float] = field(default_factory=list)

    @property
    def error(self) -> list[float]:
        """max(relative freq error, phase error in periods) per iteration."""
        return [max(errors(v).values()) for v in self.values]

    @property
    def converged(self) -> bool:
        return self.error[-1] < TOLERANCE


def anneal_schedule(steps: int, sigma_start: float = 3.0, sigma_end: float = 0.5,
                    fraction: float = 0.5) -> list[float]:
    """sigma_pixel per step: geometric from ``sigma_start`` to ``sigma_end`` over the first
    ``fraction`` of the steps, then ``sigma_end`` (coarse to fine)."""
    n = max(1, int(fraction * steps))
    return [sigma_end * (sigma_start / sigma_end) ** max(0.0, 1.0 - i / n) for i in range(steps)]


def fit(start: dict[str, float], ref, rule: str = "gaussian", steps: int = 100, lr: float = 0.04,
        sigma: float | Sequence[float] = 0.5, width: int = 64, height: int = 48) -> History:
    """Adam on (freq, phase) from ``start`` against ``ref``; ``sigma`` a constant sigma_pixel
    or one per step (annealing). The learning rate decays to a tenth over the run."""
    sigmas = [float(sigma)] * steps if isinstance(sigma, (int, float)) else list(sigma)
    if len(sigmas) != steps:
        raise ValueError(f"sigma schedule has {len(sigmas)} entries for {steps} steps")
    sc = scene(rule, sigmas[0], width, height, params=start)
    params = mi.traverse(sc)
    sigma_key = "plane.bsdf.reflectance.sigma_pixel"
    opt = mi.ad.Adam(lr=lr)
    for name, key in KEYS.items():
        opt[key] = mi.Float(start[name])
    params.update(opt)
    hist = History()
    for i in range(steps):
        if rule != "none":
            params[sigma_key] = sigmas[i]
            params.update()
        opt.set_learning_rate(lr * 0.1 ** (i / max(steps - 1, 1)))
        img = mi.render(sc, params, spp=1, seed=i)
        value = loss(img, ref)
        dr.backward(value, flags=dr.ADFlag.Default | dr.ADFlag.AllowNoGrad)
        hist.loss.append(float(np.array(value).ravel()[0]))
        hist.values.append({n: float(np.array(opt[k]).ravel()[0]) for n, k in KEYS.items()})
        hist.sigma.append(sigmas[i])
        opt.step()
        params.update(opt)
    hist.values.append({n: float(np.array(opt[k]).ravel()[0]) for n, k in KEYS.items()})
    return hist


VARIANTS = ("plain", "smoothed", "annealed")


def fit_variant(variant: str, start: dict[str, float], ref, steps: int = 100, **kw) -> History:
    """``plain``: the plain shader (rule none); ``smoothed``: gaussian at sigma_pixel 0.5;
    ``annealed``: gaussian with :func:`anneal_schedule`."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    sigma = anneal_schedule(steps) if variant == "annealed" else 0.5
    return fit(start, ref, rule="none" if variant == "plain" else "gaussian", steps=steps,
               sigma=sigma, **kw)


def basin(ref, offsets: Sequence[float], steps: int = 100, variants=("smoothed", "annealed"),
          **kw) -> dict[str, dict]:
    """Per variant: the final error from each start offset (periods) and ``reach``, the
    largest offset up to which every start converges (0 when the smallest does not)."""
    out = {}
    for name in variants:
        final = {off: fit_variant(name, start_point(off), ref, steps, **kw).error[-1]
                 for off in sorted(offsets)}
        reach = 0.0
        for off, err in final.items():
            if err >= TOLERANCE:
                break
            reach = off
        out[name] = {"final_error": final, "reach": reach}
    return out


def _jit_ops() -> tuple[int, int]:
    """(kernels, operations) launched since the last call (Dr.Jit's kernel history)."""
    ks = [k for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]
    return len(ks), history_ops(ks)


def _done(*values) -> float:
    """Evaluate ``values``, wait for the kernels, return the clock."""
    dr.eval(*values)
    dr.sync_thread()
    return time.perf_counter()


def _track(params, on: bool) -> None:
    """Enable (or disable) gradients on the fitted uniforms."""
    for key in KEYS.values():
        (dr.enable_grad if on else dr.disable_grad)(params[key])
    params.update()


def backward_cost(width: int = 320, height: int = 240, repeats: int = 7) -> dict[str, float]:
    """Median warm times (s) of the smoothed render alone, and of render + loss + dr.backward
    with gradients on (freq, phase), interleaved pairs; ``ratio`` = the second over the first.
    ``ops_ratio``: the same ratio of Dr.Jit operation counts (the launched kernels' sizes,
    noise-free), with ``render_ops`` / ``render_backward_ops`` and their kernel counts."""
    sc = scene("gaussian", 0.5, width, height, params=start_point(0.1))
    ref = mi.TensorXf(np.zeros((height, width, 3), dtype=np.float32))
    params = mi.traverse(sc)
    plain, grad = [], []
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        for r in range(repeats + 1):
            dr.kernel_history()
            t0 = time.perf_counter()
            t1 = _done(mi.render(sc, params, spp=1, seed=r))
            ops_render = _jit_ops()
            _track(params, True)
            dr.backward(loss(mi.render(sc, params, spp=1, seed=r), ref))
            t2 = _done(*[dr.grad(params[k]) for k in KEYS.values()])
            ops_grad = _jit_ops()
            _track(params, False)
            if r:                                   # the first pair compiles
                plain.append(t1 - t0)
                grad.append(t2 - t1)
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    p, g = float(np.median(plain)), float(np.median(grad))
    return {"render_s": p, "render_backward_s": g, "ratio": g / p, "width": width, "height": height,
            "render_kernels": ops_render[0], "render_ops": ops_render[1],
            "render_backward_kernels": ops_grad[0], "render_backward_ops": ops_grad[1],
            "ops_ratio": ops_grad[1] / max(ops_render[1], 1)}


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit.inverse", description=__doc__.split("\n")[0])
    ap.add_argument("--bench", action="store_true", help="print the cost of a backward pass")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    a = ap.parse_args(argv)
    if a.bench:
        c = backward_cost(a.width, a.height)
        print(f"stripes on a plane, {c['width']}x{c['height']}, 1 spp, rule gaussian: render "
              f"{c['render_s'] * 1e3:.1f} ms, render + loss + backward {c['render_backward_s'] * 1e3:.1f} ms, "
              f"ratio {c['ratio']:.2f} (medians of interleaved pairs; a shared machine is noisy); "
              f"Dr.Jit ops {c['render_ops']} in {c['render_kernels']} kernel(s) vs "
              f"{c['render_backward_ops']} in {c['render_backward_kernels']}: ratio {c['ops_ratio']:.2f}")
    else:
        ap.print_help()


if __name__ == "__main__":
    main()
