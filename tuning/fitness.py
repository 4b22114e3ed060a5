"""Render-based fitness: how wrong and how slow one choice of per-node rules is.

For a :class:`Problem` (shader, geometry, parallax mapping, image size), a candidate
choice dict (:meth:`.space.SearchSpace.to_choices`) is rendered through the ``bandlimited``
texture in the bundled scene of the geometry (``mi_bandlimit.scenes.path(geometry)``) at 1 spp
(pixel centre, box film filter, the ``footprint`` integrator), and scored as the paper does:

* ``error`` = RMS over pixels and channels of ``clamp01(candidate) - clamp01(truth)``; the
  ground truth is the plain shader at ``gt_spp`` Gaussian-jittered samples per pixel
  (gaussian film filter, stddev 0.5 px), rendered once and cached on disk;
* ``time`` = the candidate's warm 1-spp render time / the plain shader's warm 1-spp render
  time, measured interleaved (plain, candidate, plain, candidate, ...) in the same process on
  frozen renders and taken as the median of the per-pair ratios
  (:class:`mi_bandlimit.timing.InterleavedTimer`: each timing sample lasts at least 30 ms,
  batching renders of small images). The search times each candidate with ``repeats`` pairs;
  every reported time (baselines, the re-timed frontier, transfers) uses
  ``max(repeats, TIMING_PAIRS)`` pairs (:meth:`RenderFitness.retime`). Supersampling at N spp
  is timed the same way as the faster of one N-spp render and N accumulated 1-spp renders.
  ``time_measure="ops"`` instead uses the kernel's operation count / the plain shader's
  (deterministic; for tests and reproducible runs);
* recorded too: ``compile_s`` (Dr.Jit codegen + LLVM backend time of the first render,
  from ``dr.kernel_history()``; 0 when the kernel came from Dr.Jit's cache), ``ops`` (the
  operation count of the render's kernels) and ``ops_ratio`` (/ the plain render's),
  ``render_ms`` and ``plain_ms``, and ``time_source``: ``measured`` (interleaved pairs),
  ``memo`` (a program whose kernels hash equal to one timed before with at least as many
  pairs: equal kernels, equal time), ``model`` (the search's :class:`.costmodel.TimingPolicy`
  found it clearly off the frontier and gave the cost model's time) or ``ops``.

The object is picklable (only the problem travels) and builds its scenes lazily in the
process that evaluates, so it works unchanged in a dask worker: each worker times its own
candidates against its own plain renders.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import threading
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from mi_bandlimit import scenes
from mi_bandlimit.timing import TIMING_PAIRS, InterleavedTimer, first_render, frozen_render

from .costmodel import TimingPolicy
from .paths import RESULTS
from .run import UsageError

SCENES = Path(scenes.FOLDER)
VARIANT = "llvm_ad_rgb"
GT_VERSION = 1            # bump when the ground-truth protocol changes (invalidates the cache)
GT_PASS_SPP = 64          # ground truth is rendered in passes of this many samples


#: The tuning geometries, each a bundled scene (:mod:`mi_bandlimit.scenes`) rendered with the ``footprint``
#: integrator: the paper's plane, sphere and saddle (what the paper calls "hyperboloid", docs/protocol.md), and a
#: true hyperboloid of one sheet (not in the paper's grid). Other scenes there (``lit``: path traced) are not
#: tuning targets.
GEOMETRIES = ("plane", "sphere", "saddle", "hyperboloid")


def geometries() -> tuple[str, ...]:
    """The tuning geometries whose scene file exists."""
    return tuple(g for g in GEOMETRIES if (SCENES / f"{g}.xml").exists())


def _shader_lists() -> tuple[tuple[str, ...], tuple[str, ...]]:
    from mi_bandlimit import shaders
    return tuple(shaders.NAMES), tuple(shaders.PARALLAX)


class ProblemError(UsageError):
    """A tuning problem that cannot be set up; the message lists what is allowed."""


@dataclass(frozen=True)
class Problem:
    """One tuning configuration (what the checkpoint's ``config`` identifies).

    Attributes:
        shader: a built-in shader (``mi_bandlimit.shaders.NAMES``).
        geometry: a bundled scene (:data:`GEOMETRIES`: plane, sphere, saddle, hyperboloid).
        parallax: ``none | ripples | spheres``.
        width, height: image size (the paper's protocol is 480 x 320; the default is a
            quarter of its pixels, to tune in minutes on 2 cores).
        time: the shader's time input (animated shaders and ripples).
        gt_spp: ground-truth samples per pixel.
        repeats: interleaved (plain, candidate) timing pairs per candidate.
        time_measure: ``render`` (relative warm render time) or ``ops`` (relative op count).
    """

    shader: str
    geometry: str = "plane"
    parallax: str = "none"
    width: int = 240
    height: int = 160
    time: float = 0.0
    gt_spp: int = 1024
    repeats: int = 3
    time_measure: str = "render"

    def check(self) -> "Problem":
        names, parallax = _shader_lists()
        if self.shader not in names:
            raise ProblemError(f"unknown shader {self.shader!r}; allowed: {', '.join(names)}")
        geos = geometries()
        if not geos:
            raise ProblemError(f"no tuning scene in the bundled scenes ({SCENES}): the installed "
                               "package is incomplete; reinstall mi_bandlimit")
        if self.geometry not in geos:
            raise ProblemError(f"unknown geometry {self.geometry!r}; allowed: {', '.join(geos)}")
        if self.parallax not in parallax:
            raise ProblemError(f"unknown parallax {self.parallax!r}; allowed: {', '.join(parallax)}")
        for k in ("width", "height"):
            v = getattr(self, k)
            if not isinstance(v, int) or not 4 <= v <= 4096:
                raise ProblemError(f"{k} must be an integer in 4..4096, got {v!r}")
        if not isinstance(self.gt_spp, int) or self.gt_spp < 16:
            raise ProblemError(f"gt_spp (ground-truth samples per pixel) must be >= 16, got {self.gt_spp!r}")
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ProblemError(f"repeats must be a positive integer, got {self.repeats!r}")
        if self.time_measure not in ("render", "ops"):
            raise ProblemError(f"time_measure must be 'render' or 'ops', got {self.time_measure!r}")
        if not math.isfinite(self.time):
            raise ProblemError(f"time must be finite, got {self.time!r}")
        return self

    def config(self) -> dict:
        """The identifying fields (``repeats`` only changes noise, so it is left out)."""
        d = asdict(self)
        d.pop("repeats")
        return d

    @classmethod
    def from_config(cls, cfg: dict) -> "Problem":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in cfg.items() if k in names})

    def key(self) -> str:
        """Hash of what the ground truth depends on."""
        d = {k: getattr(self, k) for k in ("shader", "geometry", "parallax", "width", "height", "time", "gt_spp")}
        d["v"] = GT_VERSION
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


# the paper's error metric lives in one place: mi_bandlimit.measure.rms_error
from mi_bandlimit.measure import rms_error  # noqa: E402


class _State:
    """Per-process rendering state of one problem (scenes, plain render, ground truth)."""

    def __init__(self, problem: Problem, cache: Path) -> None:
        import mitsuba as mi
        if mi.variant() != VARIANT:
            mi.set_variant(VARIANT)
        import drjit as dr
        import mi_bandlimit  # noqa: F401  (registers the plugins for the variant)
        mi_bandlimit.plugins.register()
        self.mi, self.dr = mi, dr
        self.problem = problem
        self.calibrated: dict = {}   # calibrate_scene() of the last scene load()ed
        self.hits: dict = {}         # calibrate_scene()'s camera hits, shared by the candidates
        self.cache = cache
        self.lock = threading.Lock()
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        self.plain_scene = self.load(rule="none")
        self.timer = InterleavedTimer(self.plain_scene)
        self.plain_render = self.timer.reference_fn
        self.plain_img = self.timer.reference_image
        self.plain_ops = max(1, self.timer.reference_info["ops"])
        self.plain_compile_s = self.timer.reference_info["compile_s"]
        self._supersampling: dict[int, tuple] = {}
        self.timed: dict[tuple, dict] = {}    # kernel hashes -> the timing of that program
        self._truth: np.ndarray | None = None

    # scenes ------------------------------------------------------------------------------
    def load(self, independent: bool = False, **params: Any):
        """The problem's scene with ``params``; ``independent``: swap the scene's stratified
        sampler for an independent one (any spp; stratified rounds to squares: 8 -> 9)."""
        p = self.problem
        args = {"shader": p.shader, "parallax": p.parallax, "width": p.width, "height": p.height,
                "time": p.time, **params}
        path = Path(scenes.path(p.geometry))
        try:
            if independent:
                xml = path.read_text()
                xml2 = re.sub(r'<sampler type="stratified">(.*?)</sampler>',
                              lambda m: '<sampler type="independent">' + re.sub(
                                  r'<boolean name="jitter"[^>]*/>', "", m.group(1)) + "</sampler>",
                              xml, flags=re.S)
                if xml2 == xml:
                    raise RuntimeError(f"{path} has no <sampler type=\"stratified\"> to replace")
                args.pop("jitter", None)
                resolver = self.mi.file_resolver()
                if str(SCENES) not in [str(x) for x in resolver]:
                    resolver.prepend(str(SCENES))
                return self.mi.load_string(xml2, **{k: str(v) for k, v in args.items()})
            scene = self.mi.load_file(str(path), **{k: str(v) for k, v in args.items()})
            # 'sampled' rho genes: estimate their constants from this scene's footprints (eq. 14)
            from mi_bandlimit.plugins.bandlimited import calibrate_scene
            self.calibrated = calibrate_scene(scene, hits=self.hits)   # camera rays traced once
            return scene
        except Exception as e:
            from mi_bandlimit.plugins import user_message
            msg = user_message(e)
            if msg:
                raise RuntimeError(msg) from None
            raise

    # ground truth ------------------------------------------------------------------------
    def truth(self) -> np.ndarray:
        if self._truth is None:
            path = self.cache / f"truth-{self.problem.key()}.npy"
            if path.exists():
                self._truth = np.load(path)
            else:
                self._truth = self.render_gt()
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(path.name + f".{os.getpid()}.tmp.npy")
                np.save(tmp, self._truth)
                os.replace(tmp, path)
        return self._truth

    def render_gt(self) -> np.ndarray:
        """The plain shader at gt_spp jittered samples (gaussian filter), in passes."""
        spp = self.problem.gt_spp
        passes = max(1, math.ceil(spp / GT_PASS_SPP))
        per = math.ceil(spp / passes)
        scene = self.load(rule="none", rfilter="gaussian", jitter="true", spp=per)
        acc = None
        for k in range(passes):
            img = np.array(self.mi.render(scene, spp=per, seed=1000 + k), dtype=np.float64)
            acc = img if acc is None else acc + img
        return acc / passes

    def supersample(self, spp: int):
        """Plain shader, ``spp`` independent samples per pixel, gaussian film filter: the scene
        and its frozen render (built once per spp)."""
        if spp not in self._supersampling:
            scene = self.load(independent=True, rule="none", rfilter="gaussian", spp=spp)
            self._supersampling[spp] = (scene, frozen_render(spp))
        return self._supersampling[spp]


class RenderFitness:
    """Render-based fitness of a :class:`Problem`; ``fitness(choices) -> dict``.

    Args:
        problem: the tuning configuration (checked here: unknown shader, geometry or
            parallax raise :class:`ProblemError` naming what is allowed).
        cache: folder for the ground truth and the candidates' choice files
            (default ``results/.cache``, :mod:`.paths`).
    """

    _states: dict[tuple, _State] = {}
    _states_lock = threading.Lock()

    def __init__(self, problem: Problem, cache: str | os.PathLike | None = None) -> None:
        self.problem = problem.check()
        self.cache = Path(cache) if cache else RESULTS / ".cache"

    def __getstate__(self) -> dict:
        return {"problem": self.problem, "cache": str(self.cache)}

    def __setstate__(self, d: dict) -> None:
        self.problem, self.cache = d["problem"], Path(d["cache"])

    def _st(self) -> _State:
        key = (self.problem, str(self.cache))
        with RenderFitness._states_lock:
            st = RenderFitness._states.get(key)
            if st is None:
                st = RenderFitness._states[key] = _State(self.problem, self.cache)
        return st

    # Fitness interface ---------------------------------------------------------------------
    def config(self) -> dict:
        return self.problem.config()

    def program(self):
        """The traced program the ``bandlimited`` texture smooths (shader + parallax), read
        from a texture instance so that node ids are the texture's."""
        st = self._st()
        tex = st.mi.load_dict({"type": "bandlimited", "shader": self.problem.shader,
                               "parallax": self.problem.parallax, "rule": "gaussian"})
        return tex.program.program

    def truth(self) -> np.ndarray:
        st = self._st()
        with st.lock:
            return st.truth()

    def choice_file(self, choices: dict) -> Path:
        """The choice dict as a JSON file in the cache (named by its content)."""
        text = json.dumps(choices, sort_keys=True)
        path = self.cache / "choices" / f"{hashlib.sha1(text.encode()).hexdigest()[:20]}.json"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + f".{os.getpid()}.{threading.get_ident()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        return path

    def _measure(self, st: _State, scene, fn, pairs: int, spp: int = 1,
                 policy: TimingPolicy | None = None) -> dict:
        """Render once (compile time, op count, error), then time it against the plain render
        with ``pairs`` interleaved pairs (supersampling: :meth:`InterleavedTimer.supersampling`),
        unless equal kernels were timed before (``memo``) or ``policy`` gives a model time."""
        img, info = first_render(scene, fn)
        if not np.all(np.isfinite(img)):
            bad = int(np.sum(~np.isfinite(img)))
            raise FloatingPointError(f"the render has {bad} non-finite pixel values")
        err = rms_error(img, st.truth())
        out = {"error": err, "compile_s": info["compile_s"], "ops": info["ops"],
               "ops_ratio": info["ops"] / st.plain_ops}
        if self.problem.time_measure == "ops":
            out.update(time=spp * out["ops_ratio"], time_source="ops")   # supersampling: spp samples per pixel
            return out
        if spp > 1:
            r = st.timer.supersampling(scene, fn, spp, *st.supersample(1), pairs=pairs)
            out.update(how=r["how"], one_render=r["one_render"], accumulated=r["accumulated"])
        else:
            key = info["kernels"]
            memo = st.timed.get(key) if key else None
            if memo is not None and memo["pairs"] >= pairs:
                out.update(memo, time_source="memo")
                return out
            predicted = policy.predicted_time(out["ops_ratio"], err) if policy is not None else None
            if predicted is not None:
                out.update(time=predicted, time_source="model")
                return out
            r = st.timer.relative(scene, fn, pairs=pairs)
        out.update(time=r["time"], render_ms=r["ms"], plain_ms=r["reference_ms"], pairs=pairs,
                   time_source="measured")
        if spp == 1 and info["kernels"]:
            st.timed[info["kernels"]] = {k: out[k] for k in ("time", "render_ms", "plain_ms", "pairs")}
        return out

    def _render(self, choices: dict, pairs: int, policy: TimingPolicy | None = None) -> dict:
        st = self._st()
        with st.lock:
            st.truth()
            scene = st.load(rule=self.choice_file(choices))
            calibrated = st.calibrated
            out = self._measure(st, scene, frozen_render(1), pairs, policy=policy)
            if calibrated:
                out["rho_values"] = {k: v for r in calibrated.values() for k, v in r.items()}
            return out

    #: the search may pass a :class:`.costmodel.TimingPolicy` as a second argument
    takes_timing_policy = True

    def __call__(self, choices: dict, policy: TimingPolicy | None = None) -> dict:
        """Render the program with ``choices``; {"time", "error", "compile_s", "ops", ...}, the
        time from ``problem.repeats`` interleaved pairs (the search's measure), from an equal
        program timed before, or from ``policy``'s cost model where it finds the candidate
        clearly off the frontier."""
        return self._render(choices, self.problem.repeats, policy)

    def retime(self, choices: dict) -> dict:
        """As :meth:`__call__`, timed with ``max(repeats, TIMING_PAIRS)`` interleaved pairs: the
        time reported for a frontier program, a uniform baseline or a transferred program."""
        return self._render(choices, self.report_pairs)

    @property
    def report_pairs(self) -> int:
        return max(self.problem.repeats, TIMING_PAIRS)

    def baseline(self, name: str, spp: int = 1) -> dict:
        """``plain`` (the shader without antialiasing) or ``supersample`` at ``spp``."""
        st = self._st()
        with st.lock:
            st.truth()
            if name == "plain":
                out = self._measure(st, st.plain_scene, st.plain_render, self.report_pairs)
                # plain / plain is 1 by definition; the measured ratio shows the timing noise
                out.update(compile_s=st.plain_compile_s, time=1.0, time_measured=out["time"])
                return out
            if name == "supersample":
                scene, fn = st.supersample(spp)
                out = self._measure(st, scene, fn, self.report_pairs, spp)
                out["spp"] = spp
                return out
        raise ValueError(f"unknown baseline {name!r}; allowed: plain, supersample")

    def error_split(self, choices: dict, samples: int) -> dict:
        """The two causes of the error of the program with ``choices`` (docs/protocol.md): rule
        error = RMS(smoothed - footprint-exact), footprint error = RMS(footprint-exact - ground
        truth), the footprint-exact image at ``samples`` samples (plugins/reference.py) and its
        Monte Carlo noise, RMS(img_N - img_N/4) / sqrt(3)."""
        from mi_bandlimit.plugins.reference import check_samples, footprint_reference
        samples = check_samples(samples)
        st = self._st()
        with st.lock:
            truth = st.truth()
            smoothed = np.array(st.mi.render(st.load(rule=self.choice_file(choices)), spp=1), dtype=np.float64)
            scene = st.load(rule="none")
            ref = np.asarray(footprint_reference(scene, samples), dtype=np.float64)
            quarter = np.asarray(footprint_reference(scene, max(1, samples // 4)), dtype=np.float64)
        return {"rule_error": rms_error(smoothed, ref), "footprint_error": rms_error(ref, truth),
                "error": rms_error(smoothed, truth), "noise": rms_error(ref, quarter) / math.sqrt(3.0),
                "samples": samples}

    def image(self, spec: dict) -> np.ndarray:
        """An image for images.png: {"plain": 1}, {"choices": dict} or {"spp": n}."""
        st = self._st()
        with st.lock:
            if "choices" in spec:
                scene = st.load(rule=self.choice_file(spec["choices"]))
                img = st.mi.render(scene, spp=1)
            elif "spp" in spec:
                scene, fn = st.supersample(int(spec["spp"]))
                img = fn(scene, st.mi.UInt32(0))
            else:
                return st.plain_img
            return np.array(img, dtype=np.float64)
