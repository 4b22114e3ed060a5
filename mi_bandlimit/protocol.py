"""The paper's protocol benchmark: every method on the seven paper shaders, one table.

    python -m mi_bandlimit.protocol [--shaders a,b] [--scene plane] [--parallax none]
        [--width 480 --height 320] [--gt-spp 1024] [--reference-samples 4096] [--tuned DIR]
        [--methods none,gaussian,box,dorn,dorn2015] [--write BENCHMARKS.md]

Protocol (Yang & Barnes 2018, sec. 7; docs/protocol.md): plane.xml, parallax none, 480x320;
``--parallax ripples|spheres`` renders each shader through that parallax mapping
(:func:`mi_bandlimit.shaders.parallax.compose`, the composition the tuner's
``Problem(parallax=...)`` renders: the ``bandlimited`` texture's ``parallax`` parameter);
ground truth the plain shader at 1024 jittered samples per pixel with the gaussian film
filter (cached, :func:`mi_bandlimit.measure.ground_truth`); no AA = 1 spp at the pixel
centre, box filter; smoothed = the same film set-up with a rule; supersampling = jittered
N spp, gaussian filter, timed as the faster of one N-spp render and N accumulated 1-spp
renders. Every time is a warm frozen render interleaved with no AA, as a ratio
(:class:`mi_bandlimit.timing.InterleavedTimer`).

Per shader: one row per method (no AA, all-``none`` through the smoothed path, all-gaussian,
all-box, all-dorn, dorn2015, optionally the tuned program of ``--tuned``), the supersampling
curve, the equal-error speed-up over supersampling (:func:`equal_error_speedup`) and the
error split into rule and footprint error (:func:`error_split`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from typing import Sequence

import numpy as np

from .protocol_report import AT_SS16, TARGETS, accuracy_lines, report, shader_table, summary_lines  # noqa: F401  (re-exported)

SS_SPP = (1, 2, 4, 8, 16, 32, 64)
RULE_METHODS = ("none", "gaussian", "box", "dorn", "dorn2015")   # all nodes one rule
TUNED_MAX_TIME = 2.0


# ---- equal-error speed-up ---------------------------------------------------------------------
def equal_error_time(error: float, curve: Sequence[tuple[float, float]]) -> tuple[float, str]:
    """Supersampling's time at ``error``: log-log interpolation of its measured curve.

    ``curve``: (error, time) per sample count, in increasing sample count. Between the
    first two consecutive points whose errors bracket ``error`` the time is
    exp(lerp(log t)) at log ``error``. No extrapolation: an error below the whole curve
    (better than its largest sample count) gets the last point's time and the mark
    ``">="`` (supersampling needs at least that); an error above its first point gets the
    first point's time and ``"<="``. Returns (time, mark), mark ``""`` when interpolated.
    """
    pts = [(float(e), float(t)) for e, t in curve]
    if not pts:
        raise ValueError("equal_error_time: the supersampling curve is empty")
    if any(not (e > 0 and t > 0) for e, t in pts) or not error > 0:
        raise ValueError(f"equal_error_time: errors and times must be > 0, got error {error} "
                         f"and curve {pts}")
    if error >= pts[0][0]:
        return pts[0][1], "<="
    for (e0, t0), (e1, t1) in zip(pts, pts[1:]):
        if e1 <= error <= e0:
            if e0 == e1:
                return t1, ""
            w = (math.log(error) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + w * (math.log(t1) - math.log(t0))), ""
    return pts[-1][1], ">="


def equal_error_speedup(error: float, time: float,
                        curve: Sequence[tuple[float, float]]) -> tuple[float, str]:
    """(supersampling's time at ``error`` / ``time``, mark): the mark of
    :func:`equal_error_time` (``">="`` a lower bound, ``"<="`` an upper bound)."""
    if not time > 0:
        raise ValueError(f"equal_error_speedup: time must be > 0, got {time}")
    t, mark = equal_error_time(error, curve)
    return t / time, mark


# ---- error split --------------------------------------------------------------------------------
def error_split(smoothed, footprint_exact, ground_truth) -> dict:
    """Rule error = RMS(smoothed - footprint-exact), footprint error = RMS(footprint-exact -
    ground truth) (the two causes of a smoothed render's error; plugins/reference.py)."""
    from .measure import rms_error

    return {"rule_error": rms_error(smoothed, footprint_exact),
            "footprint_error": rms_error(footprint_exact, ground_truth)}


def footprint_reference(scene_path: str, params: dict, samples: int) -> dict:
    """The footprint-exact image at ``samples`` samples and its Monte Carlo noise level.

    ``params`` are the smoothed protocol's scene parameters. Noise: the N/4-sample image is
    the first quarter of the same sequence, so with independent samples of per-sample
    variance s^2, RMS(img_N - img_{N/4})^2 = 3 s^2 / N and the N-sample image's noise is
    RMS / sqrt(3) (a randomised quasi-random sequence does at least as well: an upper bound).
    Returns ``{"image", "samples", "noise"}`` (noise NaN for fewer than 4 samples).
    """
    from mi_bandlimit.plugins.reference import footprint_reference as render_reference

    from .measure import rms_error

    img = render_reference(scene_path, samples, **params)
    noise = float("nan")
    if samples >= 4:
        quarter = render_reference(scene_path, samples // 4, **params)
        noise = rms_error(img, quarter) / math.sqrt(3.0)
    return {"image": img, "samples": samples, "noise": noise}


# ---- measurement ----------------------------------------------------------------------------------
def _all_none_file(folder: str) -> str:
    """A choice file with every node ``none``: the plain ops through the smoothed path."""
    path = os.path.join(folder, "all-none.json")
    with open(path, "w") as f:
        json.dump({"default": "none"}, f)
    return path


def tuned_choice(folder: str, shader: str, parallax: str = "none") -> dict | None:
    """The best program at <= 2x time of a tuning run for ``shader`` (through parallax mapping
    ``parallax``) under ``folder``: ``folder/frontier.json`` if it was tuned for ``shader``, else
    ``folder/<shader>*/frontier.json`` (or under ``folder/runs``: an experiment's run folder).
    Returns ``{"path", "time", "error"}`` or None."""
    from mi_bandlimit.tuning.checkpoint import read_json
    from mi_bandlimit.tuning.run import pick_at

    candidates = [os.path.join(folder, "frontier.json")]
    for base in (folder, os.path.join(folder, "runs")):
        if os.path.isdir(base):
            candidates += [os.path.join(base, d, "frontier.json") for d in sorted(os.listdir(base))
                           if d == shader or d.startswith(shader + "-")]
    for path in candidates:
        try:
            data = read_json(path)           # frontier.json or the compact runs' frontier.json.gz
        except FileNotFoundError:
            continue
        cfg = data.get("config", {})
        if cfg.get("shader") != shader or cfg.get("parallax", "none") != parallax:
            continue
        p = pick_at(data.get("frontier", []), TUNED_MAX_TIME)
        if p is not None and p.get("time", math.inf) <= TUNED_MAX_TIME:
            choice = os.path.join(os.path.dirname(path), p["choices_file"])
            if os.path.isfile(choice):       # a compact run keeps only the picked programs' files
                return {"path": choice, "time": p["time"], "error": p["error"]}
    return None


def one_sample(jittered: bool = False) -> dict:
    """Scene parameters of the 1-spp methods: :data:`mi_bandlimit.measure.NO_AA` (the pixel
    centre, box filter), or with ``jittered`` one jittered sample in every dimension. In a scene
    that samples its lighting (lit.xml) the centre puts every light sample at the centre of its
    stratum too: the 1-spp lighting is then one deterministic biased estimate (the same image
    at every seed), which dominates the error and is not a texture's; jittered, it is noise."""
    from .measure import NO_AA

    return {**NO_AA, "jitter": "true"} if jittered else dict(NO_AA)


def method_rows(shader: str, none_file: str, tuned: str | None = None,
                rules: Sequence[str] = RULE_METHODS, jittered: bool = False) -> list[tuple[str, dict]]:
    """(label, scene parameters) of every 1-spp method (no AA, all-``rule`` for ``rules``), no AA
    first; ``jittered``: see :func:`one_sample`."""
    base = one_sample(jittered)
    rows = [("no AA", dict(base))]
    for rule in rules:
        rows.append((f"all-{rule}", {**base, "rule": none_file if rule == "none" else rule}))
    if tuned:
        rows.append(("tuned", {**base, "rule": os.path.abspath(tuned)}))
    return rows


def measure_shader(scene_path: str, shader: str, base: dict, args, none_file: str, bar=None) -> dict:
    """Every method, the supersampling curve, speed-ups and error split of one shader."""
    from . import measure, timing

    params = {**base, "shader": shader}
    gt = measure.ground_truth(scene_path, params, spp=args.gt_spp,
                              cache_dir=False if args.no_cache else args.cache)
    _tick(bar, f"{shader}: ground truth")
    jittered = getattr(args, "jittered", False)
    timer = timing.InterleavedTimer(measure.load_scene(scene_path, {**params, **one_sample(jittered), "spp": "1"}))
    tuned = tuned_choice(args.tuned, shader, params.get("parallax", "none")) if args.tuned else None
    rows = []
    for label, extra in method_rows(shader, none_file, tuned and tuned["path"], args.methods, jittered):
        scene = measure.load_scene(scene_path, {**params, **extra, "spp": "1"})
        fn = timing.frozen_render(1)
        img, info = timing.first_render(scene, fn)
        t = timer.relative(scene, fn, pairs=args.repeats)
        rows.append({"method": label, "error": measure.rms_error(img, gt), "time": t["time"],
                     "ms": t["ms"], "ops": info["ops"], "image": img})
        _tick(bar, f"{shader}: {label}")
    ss = []
    scene_1 = measure.load_scene(scene_path, {**params, **measure.SUPERSAMPLING, "spp": "1"})
    for n in args.ss:
        scene_n = measure.load_scene(scene_path, {**params, **measure.SUPERSAMPLING, "spp": str(n)})
        fn_1 = timing.frozen_render(1)
        if int(scene_n.sensors()[0].sampler().sample_count()) == n:
            fn_n = timing.frozen_render(n)
            img, info = timing.first_render(scene_n, fn_n)
            t = timer.supersampling(scene_n, fn_n, n, scene_1, fn_1, pairs=args.repeats)
        else:      # the stratified sampler takes square counts only: n jittered 1-spp renders
            img, info = accumulated_render(scene_1, fn_1, n)
            t = {**timer.relative(scene_1, fn_1, pairs=args.repeats, renders=n),
                 "how": "accumulated 1-spp renders"}
        ss.append({"spp": n, "error": measure.rms_error(img, gt), "time": t["time"], "how": t["how"],
                   "ops": info["ops"]})
        _tick(bar, f"{shader}: SS {n}")
    curve = [(s["error"], s["time"]) for s in ss]
    plain = rows[0]
    for r in rows:
        r["rel_error"] = r["error"] / plain["error"] if plain["error"] > 0 else float("nan")
        if r["method"] in ("all-gaussian", "tuned") and curve and r["error"] > 0:
            r["speedup"], r["speedup_mark"] = equal_error_speedup(r["error"], r["time"], curve)
    split = None
    if args.reference_samples:
        ref = footprint_reference(scene_path, {**params, **one_sample(jittered), "spp": "1"},
                                  args.reference_samples)
        gauss = next(r for r in rows if r["method"] == "all-gaussian")
        split = {**error_split(gauss["image"], ref["image"], gt), "noise": ref["noise"],
                 "samples": ref["samples"]}
        _tick(bar, f"{shader}: footprint-exact reference")
    for r in rows:
        r.pop("image")
    return {"shader": shader, "parallax": params.get("parallax", "none"), "rows": rows, "ss": ss, "split": split,
            "tuned": tuned and {k: tuned[k] for k in ("path", "time", "error")}}


def accumulated_render(scene, fn, renders: int) -> tuple[np.ndarray, dict]:
    """The mean of ``renders`` 1-spp renders through ``fn`` (seeds 0, 1, ...): an
    ``renders``-sample image for a count the scene's sampler cannot take in one render;
    the info of the first (compiling) render (:func:`mi_bandlimit.timing.first_render`)."""
    import drjit as dr
    import mitsuba as mi

    from .timing import first_render

    acc, info = first_render(scene, fn)
    for seed in range(1, renders):
        acc = acc + np.array(fn(scene, dr.opaque(mi.UInt32, seed)), dtype=np.float64)
    return acc / renders, info


def _tick(bar, text: str) -> None:
    if bar is not None:
        bar.set_description(text)
        bar.update(1)


# ---- report -------------------------------------------------------------------------------------
def _spp_list(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"error: --ss expects comma-separated sample counts, got {text!r}") from None
    if not values or any(v < 1 for v in values) or values != sorted(set(values)):
        raise SystemExit(f"error: --ss expects increasing sample counts >= 1, got {text!r}")
    return values


def _method_list(text: str) -> tuple[str, ...]:
    methods = tuple(m for m in text.split(",") if m.strip())
    if "gaussian" not in methods or any(m not in RULE_METHODS for m in methods):
        raise SystemExit(f"error: --methods takes rules among {', '.join(RULE_METHODS)}, gaussian included, got {text!r}")
    return tuple(m for m in RULE_METHODS if m in methods)


def parser() -> argparse.ArgumentParser:
    from mi_bandlimit.plugins.reference import DEFAULT_SAMPLES

    from .shaders import PAPER_NAMES, PARALLAX

    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit.protocol", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shaders", default=",".join(PAPER_NAMES),
                    help="comma-separated shaders: built-in names or package.module:function (default: the paper's seven)")
    ap.add_argument("--scene", default="plane", help="a bundled scene name or a scene file (plane)")
    ap.add_argument("--parallax", default="none", choices=PARALLAX,
                    help="parallax mapping each shader is seen through (none)")
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=320)
    ap.add_argument("--gt-spp", type=int, default=1024, help="ground-truth samples per pixel (1024)")
    ap.add_argument("--reference-samples", type=int, default=DEFAULT_SAMPLES,
                    help=f"footprint-exact reference samples for the error split ({DEFAULT_SAMPLES}; 0 = off)")
    ap.add_argument("--ss", default=",".join(map(str, SS_SPP)), help="supersampling curve (1,...,64)")
    ap.add_argument("--methods", default=",".join(RULE_METHODS),
                    help="the all-<rule> rows besides no AA (none,gaussian,box,dorn,dorn2015)")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved timing pairs per method (5)")
    ap.add_argument("--jittered", action="store_true",
                    help="1-spp methods take a jittered sample instead of the pixel centre (a scene that "
                         "samples its lighting, such as lit.xml: at the centre its light samples are all alike)")
    ap.add_argument("--tuned", metavar="DIR", help="tuning output(s) with frontier.json: adds a 'tuned' row")
    ap.add_argument("--write", metavar="FILE.md", help="append the tables to this markdown file")
    ap.add_argument("--json", help="also write the results as JSON")
    ap.add_argument("--cache", help="ground-truth cache folder (default ./.cache/ground_truth)")
    ap.add_argument("--no-cache", action="store_true", help="do not read or write the ground-truth cache")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--report", metavar="FILE.json",
                    help="measure nothing: print (and --write) the tables of an earlier --json output")
    return ap


def check_shaders(shaders: Sequence[str]) -> None:
    """SystemExit unless every entry is a built-in shader or an importable
    ``package.module:function`` (:func:`mi_bandlimit.shaders.resolve`; e.g. a test shader)."""
    from .shaders import NAMES, resolve

    bad = []
    for s in shaders:
        try:
            resolve(s)
        except ValueError as e:
            bad.append(f"{s} ({e})" if ":" in s else s)
    if bad or not shaders:
        raise SystemExit(f"error: unknown shader(s) {bad}; allowed: {', '.join(NAMES)} or an "
                         "importable 'package.module:function'")


def scene_parameters(scene_path: str, parallax: str, width: int, height: int) -> dict:
    """The ``$`` parameters every render of the protocol passes to ``scene_path``.

    ``parallax`` is passed only to a scene that reads ``$parallax`` (plane, sphere, ...;
    Mitsuba rejects unused parameters, and ``lit.xml`` has no mapping); asking for a mapping
    other than ``none`` on such a scene is an error.
    """
    reads_parallax = "$parallax" in open(scene_path, encoding="utf-8").read()
    if not reads_parallax and parallax != "none":
        raise SystemExit(f"error: --parallax {parallax} needs a scene with a $parallax parameter; "
                         f"{os.path.basename(scene_path)} has none (use --parallax none)")
    base = {"parallax": parallax} if reads_parallax else {}
    return {**base, "width": str(width), "height": str(height)}


def _scene_path(name: str) -> str:
    if os.path.isfile(name):
        return name
    from mi_bandlimit import scenes

    try:
        return scenes.path(name)
    except (ValueError, FileNotFoundError, KeyError):
        raise SystemExit(f"error: --scene {name!r} is neither a file nor a bundled scene "
                         f"({', '.join(scenes.names())})") from None


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    if args.report:
        with open(args.report) as f:
            saved = json.load(f)
        text = report(saved["results"])
        print(text)
        if args.write:
            record(args.write, text, parser().parse_args(saved["argv"]), saved["argv"])
            print(f"recorded in {args.write}")
        return 0
    shaders = [s for s in args.shaders.split(",") if s]
    check_shaders(shaders)
    for name in ("width", "height", "gt_spp", "repeats"):
        if getattr(args, name) < 1:
            raise SystemExit(f"error: --{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.reference_samples < 0:
        raise SystemExit(f"error: --reference-samples must be >= 0, got {args.reference_samples}")
    if args.tuned and not os.path.isdir(args.tuned):
        raise SystemExit(f"error: --tuned {args.tuned!r} is not a folder")
    args.ss = _spp_list(args.ss)
    args.methods = _method_list(args.methods)
    scene_path = _scene_path(args.scene)
    from .timing import _mi

    _mi()
    base = scene_parameters(scene_path, args.parallax, args.width, args.height)
    per_shader = 1 + 1 + len(args.methods) + bool(args.tuned) + len(args.ss) + bool(args.reference_samples)
    from tqdm import tqdm

    results = []
    with tempfile.TemporaryDirectory() as tmp, \
            tqdm(total=per_shader * len(shaders), disable=args.no_progress, unit="render") as bar:
        none_file = _all_none_file(tmp)
        for shader in shaders:
            results.append(measure_shader(scene_path, shader, base, args, none_file, bar))
    text = report(results)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"argv": argv, "parallax": args.parallax, "results": results}, f, indent=1)
    if args.write:
        record(args.write, text, args, argv)
        print(f"recorded in {args.write}")
    ok = all(np.isfinite(r["error"]) for res in results for r in res["rows"])
    return 0 if ok else 1


def record(path: str, text: str, args, argv: list[str]) -> None:
    """Append the report as a section of ``path`` with machine, date and the command."""
    import datetime as _dt

    from .bench import write
    from .timing import machine

    now = _dt.datetime.now(_dt.timezone.utc)
    head = (f"Measured {now:%Y-%m-%d %H:%M} UTC on {machine()}; {os.path.basename(args.scene)}, parallax "
            f"{getattr(args, 'parallax', 'none')}, {args.width}x{args.height}; ground truth {args.gt_spp} jittered spp, gaussian filter; "
            f"{'1-spp methods jittered (--jittered); ' if getattr(args, 'jittered', False) else ''}"
            f"frozen warm renders, median of {args.repeats} interleaved (no AA, method) pairs; "
            "supersampling: the faster of one N-spp render and N 1-spp renders; equal-error speed-up: "
            "log-log interpolation of the supersampling curve, '>=' a lower bound (better than its "
            "largest count), '<=' an upper bound (worse than its smallest).\n"
            f"Command: `python -m mi_bandlimit.protocol {' '.join(argv)}`\n\n")
    mapping = "" if getattr(args, "parallax", "none") == "none" else f", parallax {args.parallax}"
    write(path, f"Protocol benchmark {now:%Y-%m-%d %H:%M} ({args.width}x{args.height}{mapping})", head + text)


__all__ = ["equal_error_time", "equal_error_speedup", "error_split", "footprint_reference",
           "measure_shader", "check_shaders", "scene_parameters", "tuned_choice", "report", "summary_lines", "main", "SS_SPP"]

if __name__ == "__main__":
    sys.exit(main())
