"""Error and timing measurements of renders (Yang & Barnes 2018, section 7; docs/protocol.md).

* :func:`rms_error` -- RMS over pixels and channels of clamp01(img) - clamp01(ref);
* :func:`error_map` -- its per-pixel version (for heat maps);
* :func:`time_render` -- warm render time (median of several) and compile time
  (:mod:`mi_bandlimit.timing`, with the interleaved protocol the tuner and ``compare`` use);
* :func:`ground_truth` -- the unsmoothed shader, gaussian pixel filter (stddev 0.5 px),
  ~1000 jittered samples per pixel, cached on disk;
* :func:`load_scene`, :func:`render` -- a scene file with ``$`` parameters, rendered
  in passes (a many-spp render as one wavefront would not fit in memory).

The protocols, as scene parameters of the bundled scenes (``scenes/*.xml``):

=============== ============================================================
protocol        parameters
=============== ============================================================
smoothed        ``rule=gaussian|dorn|...``, box filter, 1 spp at the centre
                (the scenes' defaults)
no AA           ``rule=none``, box filter, 1 spp at the centre
supersampling   ``rule=none rfilter=gaussian jitter=true spp=N``
ground truth    supersampling with N = 1024 (:data:`GROUND_TRUTH`)
=============== ============================================================

Used by ``python -m mi_bandlimit compare`` and by the tuner.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import time
from typing import Mapping

import numpy as np

# the timing functions were first written here; ``measure.time_render`` stays public
from .timing import RenderTiming, _mi, time_render, time_render_detailed  # noqa: F401

GROUND_TRUTH = {"rule": "none", "rfilter": "gaussian", "jitter": "true"}
SUPERSAMPLING = GROUND_TRUTH
NO_AA = {"rule": "none", "rfilter": "box", "jitter": "false"}
DEFAULT_GT_SPP = 1024
DEFAULT_PASS_SPP = 64


# ---- error -----------------------------------------------------------------------------------
def _as_image(x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3:
        raise ValueError(f"expected an image of shape (H, W[, C]), got shape {a.shape}")
    return a


def error_map(img, ref) -> np.ndarray:
    """Per-pixel RMS over channels of clamp01(img) - clamp01(ref), shape (H, W)."""
    a, b = _as_image(img), _as_image(ref)
    if a.shape[:2] != b.shape[:2]:
        raise ValueError(f"image {a.shape[:2]} and reference {b.shape[:2]} differ in size")
    if a.shape[2] != b.shape[2]:
        a, b = np.broadcast_arrays(a, b)
    d = np.clip(np.nan_to_num(a, nan=0.0), 0.0, 1.0) - np.clip(np.nan_to_num(b, nan=0.0), 0.0, 1.0)
    return np.sqrt(np.mean(d * d, axis=2))


def rms_error(img, ref) -> float:
    """RMS over pixels and channels of clamp01(img) - clamp01(ref) (the paper's L2 error).

    NaNs count as 0. Both arrays are (H, W) or (H, W, C).
    """
    m = error_map(img, ref)
    return float(np.sqrt(np.mean(m * m)))


# ---- scenes ------------------------------------------------------------------------------------
def _params(params: Mapping | None) -> dict[str, str]:
    out = {}
    for k, v in (params or {}).items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        out[str(k)] = str(v)
    return out


def load_scene(path: str | os.PathLike, params: Mapping | None = None):
    """``mi.load_file(path, **params)`` with values as strings (booleans as true/false)."""
    mi = _mi()
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"scene file {path!r} does not exist")
    return mi.load_file(path, **_params(params))


def render(scene, spp: int | None = None, seed: int = 0, pass_spp: int = DEFAULT_PASS_SPP) -> np.ndarray:
    """Render to a float32 (H, W, C) array, in passes of ``pass_spp`` samples (averaged).

    ``spp=None`` uses the scene's sampler count. Each pass uses its own seed.
    """
    mi = _mi()
    import drjit as dr

    sensor = scene.sensors()[0]
    total = int(spp) if spp else int(sensor.sampler().sample_count())
    if total <= pass_spp:
        img = mi.render(scene, spp=total, seed=seed)
        dr.eval(img)
        return np.array(img, dtype=np.float32)
    n = math.ceil(total / pass_spp)
    acc = None
    for i in range(n):
        img = mi.render(scene, spp=pass_spp, seed=seed * 100003 + i)
        a = np.array(img, dtype=np.float64)
        acc = a if acc is None else acc + a
    return (acc / n).astype(np.float32)


# ---- ground truth --------------------------------------------------------------------------------
_FILENAME = re.compile(r'name\s*=\s*"filename"\s+value\s*=\s*"([^"$]+)"')


def _file_digest(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _source_files(shader: str | None) -> list[str]:
    """Source files whose change changes a ground truth: plugins and shader code."""
    import importlib.util

    here = os.path.dirname(os.path.abspath(__file__))
    files = []
    plugins = os.path.join(os.path.dirname(here), "plugins")
    for folder in (plugins, os.path.join(here, "plugins"), os.path.join(here, "shaders")):
        if os.path.isdir(folder):
            files += [os.path.join(folder, f) for f in sorted(os.listdir(folder)) if f.endswith(".py")]
    files += [os.path.join(here, f) for f in ("ops.py", "primitives.py")]
    if shader and ":" in shader:
        try:
            spec = importlib.util.find_spec(shader.split(":", 1)[0])
            if spec is not None and spec.origin and os.path.isfile(spec.origin):
                files.append(spec.origin)
        except (ImportError, ValueError):
            pass
    seen, out = set(), []
    for f in files:
        real = os.path.realpath(f)
        if os.path.isfile(real) and real not in seen:
            seen.add(real)
            out.append(real)
    return out


def _shader_param(scene_text: str, params: Mapping[str, str]) -> str | None:
    if "shader" in params:
        return params["shader"]
    m = re.search(r'<default\s+name="shader"\s+value="([^"]*)"', scene_text)
    return m.group(1) if m else None


def ground_truth_key(scene_path: str, params: Mapping | None, spp: int, pass_spp: int) -> str:
    """Cache key: scene text, referenced meshes, parameters, spp, versions and shader sources."""
    import drjit as dr
    import mitsuba as mi

    scene_path = os.fspath(scene_path)
    with open(scene_path, "rb") as f:
        text = f.read()
    p = {**_params(params), **GROUND_TRUTH}
    h = hashlib.sha256()
    h.update(text)
    base = os.path.dirname(os.path.abspath(scene_path))
    for name in _FILENAME.findall(text.decode("utf-8", "replace")):
        full = name if os.path.isabs(name) else os.path.join(base, name)
        if os.path.isfile(full):
            h.update(_file_digest(full).encode())
    for f in _source_files(_shader_param(text.decode("utf-8", "replace"), p)):
        h.update(_file_digest(f).encode())
    h.update(json.dumps({"params": sorted(p.items()), "spp": spp, "pass_spp": pass_spp,
                         "mitsuba": mi.__version__, "drjit": dr.__version__,
                         "variant": mi.variant()}).encode())
    return h.hexdigest()[:20]


def default_cache_dir() -> str:
    """``$MI_BANDLIMIT_CACHE`` or ``./.cache/ground_truth``."""
    return os.environ.get("MI_BANDLIMIT_CACHE") or os.path.join(os.getcwd(), ".cache", "ground_truth")


def ground_truth(scene_path: str | os.PathLike, params: Mapping | None = None,
                 spp: int = DEFAULT_GT_SPP, cache_dir: str | os.PathLike | None = None,
                 pass_spp: int = DEFAULT_PASS_SPP, verbose: bool = False) -> np.ndarray:
    """The reference image of a scene: plain shader, gaussian filter, ``spp`` jittered samples.

    ``params`` are the scene's ``$`` parameters (e.g. shader, parallax, width);
    the ground-truth protocol (:data:`GROUND_TRUTH`: ``rule=none``,
    ``rfilter=gaussian``, ``jitter=true``) overrides them. The image is cached
    in ``cache_dir`` (default :func:`default_cache_dir`) as ``gt-<key>.npy``;
    the key hashes everything that changes the image (:func:`ground_truth_key`).
    ``cache_dir=False`` disables the cache.
    """
    scene_path = os.fspath(scene_path)
    if not os.path.isfile(scene_path):
        raise FileNotFoundError(f"scene file {scene_path!r} does not exist")
    if spp < 1:
        raise ValueError(f"ground-truth spp must be >= 1, got {spp}")
    _mi()
    path = None
    if cache_dir is not False:
        cache_dir = os.fspath(cache_dir) if cache_dir else default_cache_dir()
        key = ground_truth_key(scene_path, params, spp, pass_spp)
        path = os.path.join(cache_dir, f"gt-{key}.npy")
        if os.path.isfile(path):
            try:
                return np.load(path)
            except (OSError, ValueError):
                pass          # a broken cache file: render again
    p = {**_params(params), **GROUND_TRUTH, "spp": str(min(spp, pass_spp))}
    scene = load_scene(scene_path, p)
    t0 = time.perf_counter()
    img = render(scene, spp=spp, seed=0, pass_spp=pass_spp)
    if verbose:
        print(f"ground truth: {spp} spp in {time.perf_counter() - t0:.1f} s")
    if path is not None:
        os.makedirs(cache_dir, exist_ok=True)
        tmp = path + f".{os.getpid()}.tmp.npy"
        np.save(tmp, img)
        os.replace(tmp, path)
        with open(path[:-4] + ".json", "w") as f:
            json.dump({"scene": os.path.abspath(scene_path), "params": _params(params), "spp": spp,
                       "pass_spp": pass_spp}, f, indent=1)
    return img


__all__ = ["rms_error", "error_map", "time_render", "time_render_detailed", "RenderTiming",
           "ground_truth", "ground_truth_key", "default_cache_dir", "load_scene", "render",
           "GROUND_TRUTH", "SUPERSAMPLING", "NO_AA", "DEFAULT_GT_SPP"]
