"""Error and timing measurements of renders (Yang & Barnes 2018, section 7; docs/protocol.md).

* :func:`rms_error` -- RMS over pixels and channels of clamp01(img) - clamp01(ref);
* :func:`error_map` -- its per-pixel version (for heat maps);
* :func:`time_render` -- warm render time (median of several) and compile time;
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
import platform
import re
import statistics
import time
from dataclasses import dataclass
from typing import Mapping

import numpy as np

GROUND_TRUTH = {"rule": "none", "rfilter": "gaussian", "jitter": "true"}
SUPERSAMPLING = GROUND_TRUTH
NO_AA = {"rule": "none", "rfilter": "box", "jitter": "false"}
DEFAULT_GT_SPP = 1024
DEFAULT_PASS_SPP = 64


def _mi():
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("llvm_ad_rgb")
    import mi_bandlimit  # noqa: F401  (registers the plugins)
    from mi_bandlimit import plugins

    plugins.register()
    return mi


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


# ---- machine ------------------------------------------------------------------------------------
def machine_info() -> dict:
    """What a measurement ran on: CPU model, core count, OS, Python, Mitsuba and Dr.Jit."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {"platform": platform.platform(), "system": f"{platform.system()} {platform.release()}",
            "machine": platform.machine(), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version()}
    try:
        import drjit
        import mitsuba
        info.update(drjit=drjit.__version__, mitsuba=mitsuba.__version__)
    except ImportError:  # informational only
        pass
    return info


def machine() -> str:
    """:func:`machine_info` as one line: ``CPU, N cores, OS release``."""
    m = machine_info()
    return f"{m['cpu']}, {m['cores']} cores, {m['system']}"


# ---- timing ------------------------------------------------------------------------------------
@dataclass
class RenderTiming:
    """Timings of one render configuration, in seconds.

    ``median_s``: warm wall time of ``mi.render`` + evaluation (tracing the
    Python plugins into Dr.Jit's IR included, as it runs at every render);
    ``kernel_s``: median execution time of the launched kernels alone;
    ``compile_s``: codegen + backend time of the first (cold) render;
    ``times``: every warm repeat; ``image``: the last warm render.
    """

    median_s: float
    kernel_s: float
    compile_s: float
    times: list[float]
    image: np.ndarray | None = None      # the last warm render, (H, W, C) float32


def _history_sum(history, key) -> float:
    return sum(float(h.get(key, 0.0)) for h in history) / 1000.0


def time_render_detailed(scene, spp: int = 1, repeats: int = 5, seed: int = 0) -> RenderTiming:
    """Cold render once (compile time from the kernel history), then ``repeats`` warm renders."""
    mi = _mi()
    import drjit as dr

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    flag = dr.flag(dr.JitFlag.KernelHistory)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()                         # clear
        img = mi.render(scene, spp=spp, seed=seed)
        dr.eval(img)
        dr.sync_thread()
        hist = dr.kernel_history()
        compile_s = _history_sum(hist, "codegen_time") + _history_sum(hist, "backend_time")
        times, kernels = [], []
        for i in range(repeats):
            dr.kernel_history()
            t0 = time.perf_counter()
            img = mi.render(scene, spp=spp, seed=seed + 1 + i)
            dr.eval(img)
            dr.sync_thread()
            times.append(time.perf_counter() - t0)
            kernels.append(_history_sum(dr.kernel_history(), "execution_time"))
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, flag)
    return RenderTiming(statistics.median(times), statistics.median(kernels), compile_s, times,
                        np.array(img, dtype=np.float32))


def time_render(scene, spp: int = 1, repeats: int = 5) -> tuple[float, float]:
    """(median warm render time, compile time of the cold render), in seconds.

    Warm time: ``mi.render`` + ``dr.eval`` + ``dr.sync_thread`` (mi.render may
    return before its kernel finished), median of ``repeats`` runs; it includes
    the Python tracing of the plugins, which reruns at every render.
    """
    t = time_render_detailed(scene, spp=spp, repeats=repeats)
    return t.median_s, t.compile_s


# ---- frozen, interleaved timing -------------------------------------------------------------------
MIN_SAMPLE_S = 0.03      # each timing sample lasts at least this long (batches of short renders)
TIMING_PAIRS = 5         # interleaved (reference, candidate) pairs behind every reported time
WARM_PAIRS = 2           # untimed pairs first: a frozen function may re-record on its first replays


def frozen_render(spp: int = 1):
    """``mi.render(scene, spp=spp, seed=seed)`` through ``dr.freeze``: a replay launches the
    recorded kernels without re-tracing the Python plugins (what a render costs in use). Call it
    as ``fn(scene, dr.opaque(mi.UInt32, seed))``: an opaque seed is an input, not a new recording."""
    mi = _mi()
    import drjit as dr

    return dr.freeze(lambda scene, seed: mi.render(scene, spp=spp, seed=seed))


def first_render(scene, fn) -> tuple[np.ndarray, dict]:
    """Render once through ``fn`` (compiling): the image and ``compile_s`` (Dr.Jit codegen +
    LLVM backend of the launched kernels; 0 when they came from Dr.Jit's cache), ``ops`` (their
    operation count) and ``first_s`` (wall time)."""
    mi = _mi()
    import drjit as dr

    dr.set_flag(dr.JitFlag.KernelHistory, True)      # flags are per thread (dask worker threads)
    dr.kernel_history()
    t0 = time.perf_counter()
    img = fn(scene, dr.opaque(mi.UInt32, 0))
    dr.eval(img)
    dr.sync_thread()
    wall = time.perf_counter() - t0
    ks = [k for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]
    compile_s = _history_sum(ks, "codegen_time") + _history_sum(ks, "backend_time")
    ops = int(sum(k.get("operation_count", 0) for k in ks))
    return np.array(img, dtype=np.float64), {"compile_s": compile_s, "ops": ops, "first_s": wall}


def _batch(seconds: float, min_sample_s: float) -> int:
    """How many back-to-back calls of ``seconds`` each make one timing sample (1..200)."""
    return max(1, min(200, math.ceil(min_sample_s / max(seconds, 1e-6))))


class InterleavedTimer:
    """Warm frozen renders timed against a reference render (the plain shader), interleaved.

    A relative time is the median over ``pairs`` of ``t_candidate / t_reference``, each pair
    timing the reference and then the candidate in this process, so load that others put on a
    shared machine cancels in the ratio (Yang & Barnes 2018, sec. 7, report time relative to the
    plain shader). Each timing sample lasts at least ``min_sample_s``: shorter renders are timed
    as batches of back-to-back renders (a 1 ms render on a loaded 2-core machine measures the OS
    scheduler's wake-up latency, not the kernel). Renders are frozen (:func:`frozen_render`) and
    warmed by one replay before timing.

    Args:
        reference: the reference scene (no AA: 1 spp at the pixel centre, box filter -- the
            smoothed render's own film set-up, so ratios time the texture alone).
        min_sample_s: shortest timing sample, seconds.
    """

    def __init__(self, reference, min_sample_s: float = MIN_SAMPLE_S) -> None:
        self.reference = reference
        self.min_sample_s = float(min_sample_s)
        self.reference_fn = frozen_render(1)
        self.reference_image, self.reference_info = first_render(reference, self.reference_fn)
        self._seed = 0
        self.batch = 1
        self.seconds(self._render(reference, self.reference_fn))
        t = min(self.seconds(self._render(reference, self.reference_fn)) for _ in range(3))
        self.batch = _batch(t, self.min_sample_s)

    def _render(self, scene, fn, renders: int = 1):
        """A call that renders ``renders`` times through ``fn`` (new seeds), summing the images."""
        mi = _mi()
        import drjit as dr

        def call():
            acc = None
            for _ in range(renders):
                self._seed += 1
                img = fn(scene, dr.opaque(mi.UInt32, self._seed))
                acc = img if acc is None else acc + img
                dr.eval(acc)
            dr.sync_thread()
        return call

    def seconds(self, call, batch: int | None = None) -> float:
        """Seconds per ``call()``, over a batch of back-to-back calls."""
        n = batch or self.batch
        t0 = time.perf_counter()
        for _ in range(n):
            call()
        return (time.perf_counter() - t0) / n

    def relative(self, scene, fn, pairs: int = TIMING_PAIRS, renders: int = 1) -> dict:
        """``{"time": median ratio, "ms": median candidate ms, "reference_ms": ..., "ratios"}``
        of ``renders`` renders through ``fn`` against one reference render, warm, interleaved."""
        if pairs < 1:
            raise ValueError(f"pairs must be >= 1, got {pairs}")
        call = self._render(scene, fn, renders)
        ref = self._render(self.reference, self.reference_fn)
        for _ in range(WARM_PAIRS):     # replays that re-record (a literal turned opaque) stay untimed
            ref()
            call()
        batch = _batch(self.seconds(call, 1), self.min_sample_s)
        ratios, ts, ps = [], [], []
        for _ in range(pairs):
            p = self.seconds(ref)
            t = self.seconds(call, batch)
            ratios.append(t / p)
            ts.append(t)
            ps.append(p)
        return {"time": statistics.median(ratios), "ms": 1e3 * statistics.median(ts),
                "reference_ms": 1e3 * statistics.median(ps), "ratios": ratios}

    def supersampling(self, scene_n, fn_n, spp: int, scene_1, fn_1, pairs: int = TIMING_PAIRS) -> dict:
        """Supersampling at ``spp``: the faster of one ``spp``-sample render (``fn_n`` on
        ``scene_n``) and ``spp`` accumulated 1-spp renders (``fn_1`` on ``scene_1``), each timed
        as :meth:`relative`. One many-sample render is one wavefront (memory traffic: at 16 spp
        it can cost ~40x a 1-spp render); accumulating 1-spp renders costs ~spp x."""
        one = self.relative(scene_n, fn_n, pairs)
        many = self.relative(scene_1, fn_1, pairs, renders=spp) if spp > 1 else one
        best = min((one, "one render"), (many, "accumulated 1-spp renders"), key=lambda t: t[0]["time"])
        return {**best[0], "how": best[1], "one_render": one["time"], "accumulated": many["time"]}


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


__all__ = ["machine_info", "machine", "frozen_render", "first_render", "InterleavedTimer", "rms_error", "error_map", "time_render", "time_render_detailed", "RenderTiming",
           "ground_truth", "ground_truth_key", "default_cache_dir", "load_scene", "render",
           "GROUND_TRUTH", "SUPERSAMPLING", "NO_AA", "DEFAULT_GT_SPP"]
