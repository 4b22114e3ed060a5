"""Timing of renders, and what a measurement ran on.

* :class:`InterleavedTimer` -- the project's timing protocol (the tuner, the experiments and
  ``python -m mi_bandlimit compare``): frozen warm renders, interleaved with a reference (no AA)
  render, the median of per-pair ratios; supersampling as the faster of one N-spp render and N
  accumulated 1-spp renders;
* :func:`frozen_render`, :func:`first_render` -- a render through ``dr.freeze``; the first
  (compiling) render with its compile time and kernel op count;
* :func:`time_render`, :func:`time_render_detailed` -- the warm wall time of plain
  ``mi.render`` calls (tracing the Python plugins included), median of several;
* :func:`machine_info`, :func:`machine` -- CPU, cores, OS and versions, for a benchmark's record.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from dataclasses import dataclass

import numpy as np


def _mi():
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("llvm_ad_rgb")
    import mi_bandlimit  # noqa: F401  (registers the plugins)
    from mi_bandlimit import plugins

    plugins.register()
    return mi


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
WARM_PAIRS = 2           # untimed replays first: a frozen function may re-record on its first replays
CLEARLY_SLOWER = 1.5     # supersampling: a protocol this much slower on one pair is not timed further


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
    operation count), ``kernels`` (their IR hashes, in launch order: equal hashes, equal
    programs) and ``first_s`` (wall time)."""
    mi = _mi()
    import drjit as dr

    from .interpreter import history_ops

    dr.set_flag(dr.JitFlag.KernelHistory, True)      # flags are per thread (dask worker threads)
    dr.kernel_history()
    t0 = time.perf_counter()
    img = fn(scene, dr.opaque(mi.UInt32, 0))
    dr.eval(img)
    dr.sync_thread()
    wall = time.perf_counter() - t0
    ks = [k for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]
    compile_s = _history_sum(ks, "codegen_time") + _history_sum(ks, "backend_time")
    ops = history_ops(ks)
    kernels = tuple(str(k.get("hash", "")) for k in ks)
    return np.array(img, dtype=np.float64), {"compile_s": compile_s, "ops": ops, "kernels": kernels,
                                             "first_s": wall}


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
        if renders > 1:
            warm = self._render(scene, fn)
            for _ in range(WARM_PAIRS):     # replays that re-record (a literal turned opaque) stay untimed
                warm()
            once = self.seconds(call, 1)
        else:                               # the reference is warm since __init__
            for _ in range(WARM_PAIRS):
                once = self.seconds(call, 1)
        batch = _batch(once, self.min_sample_s)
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
        it can cost ~40x a 1-spp render); accumulating 1-spp renders costs ~spp x. Where one
        timed pair already puts the one-render protocol over :data:`CLEARLY_SLOWER` times the
        accumulated one, it is not timed further (``one_render_pairs``: the pairs it got)."""
        many = self.relative(scene_1, fn_1, pairs, renders=spp) if spp > 1 else None
        one = None
        if many is not None:
            probe = self.relative(scene_n, fn_n, 1)
            if probe["time"] > CLEARLY_SLOWER * many["time"]:
                one, one_pairs = probe, 1
        if one is None:
            one, one_pairs = self.relative(scene_n, fn_n, pairs), pairs
        many = many or one
        best = min((one, "one render"), (many, "accumulated 1-spp renders"), key=lambda t: t[0]["time"])
        return {**best[0], "how": best[1], "one_render": one["time"], "accumulated": many["time"],
                "one_render_pairs": one_pairs}


__all__ = ["InterleavedTimer", "frozen_render", "first_render", "time_render", "time_render_detailed",
           "RenderTiming", "machine_info", "machine", "TIMING_PAIRS", "MIN_SAMPLE_S"]
