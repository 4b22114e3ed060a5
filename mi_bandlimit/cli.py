"""Command line: ``python -m mi_bandlimit <command> [options]``.

Commands are rows of :data:`COMMANDS` (name -> ``"module:function"`` and a
one-line help); each function takes ``argv: list[str]`` and returns an exit
code. A command whose module is not installed is hidden. To add one, add a row
(or call :func:`add_command`).

    python -m mi_bandlimit render scenes/plane.xml -D shader=bricks --out bricks.png
    python -m mi_bandlimit compare scenes/plane.xml -D shader=bricks --width 240 --height 160
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import re
import sys
from typing import Callable, Sequence

COMMANDS: dict[str, tuple[str, str]] = {
    "render": ("mi_bandlimit.cli:render_main", "render a scene file to PNG / EXR / NPY"),
    "compare": ("mi_bandlimit.cli:compare_main",
                "ground truth vs no AA, Dorn, Gaussian and supersampling: error, time, image grid"),
    "gallery": ("mi_bandlimit.gallery:main", "render the built-in shaders (a gallery)"),
    "blame": ("mi_bandlimit.blame:main", "which nodes of a scene's smoothed shader cause its rule error"),
    "protocol": ("mi_bandlimit.protocol:main",
                 "the paper's protocol on its seven shaders: every method, supersampling, speed-ups"),
}


def add_command(name: str, target: str, help: str) -> None:
    """Register a subcommand: ``target`` is ``"module:function"``, function(argv) -> int."""
    COMMANDS[name] = (target, help)


def _available(target: str) -> bool:
    module = target.split(":", 1)[0]
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def _load(target: str) -> Callable[[list[str]], int]:
    module, _, fn = target.partition(":")
    return getattr(importlib.import_module(module), fn or "main")


def _usage() -> str:
    rows = [(n, h) for n, (t, h) in COMMANDS.items() if _available(t)]
    width = max(len(n) for n, _ in rows)
    lines = ["usage: python -m mi_bandlimit <command> [options]", "", "commands:"]
    lines += [f"  {n.ljust(width)}  {h}" for n, h in rows]
    lines += ["", "python -m mi_bandlimit <command> --help  for a command's options"]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``argv[0]`` to its command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    entry = COMMANDS.get(name)
    if entry is None or not _available(entry[0]):
        known = [n for n, (t, _) in COMMANDS.items() if _available(t)]
        print(f"error: unknown command {name!r}; commands: {', '.join(known)}", file=sys.stderr)
        return 2
    return int(_load(entry[0])(rest) or 0)


# ---- shared helpers -------------------------------------------------------------------------------
class UsageError(Exception):
    """Bad command-line input (printed without a traceback)."""


def _define(values: list[str] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in values or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", key):
            raise UsageError(f"-D expects key=value (a scene parameter), got {item!r}")
        out[key] = value
    return out


def _common(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scene", help="scene file (.xml)")
    ap.add_argument("-D", dest="define", action="append", metavar="KEY=VALUE",
                    help="scene parameter ($KEY in the file), e.g. -D shader=bricks; repeatable")
    ap.add_argument("--width", type=int, help="image width (sets -D width=...)")
    ap.add_argument("--height", type=int, help="image height (sets -D height=...)")
    ap.add_argument("--variant", default="llvm_ad_rgb", help="Mitsuba variant (default llvm_ad_rgb)")
    ap.add_argument("--threads", type=int, help="Dr.Jit thread count")


def _setup(args) -> dict[str, str]:
    if not os.path.isfile(args.scene):
        raise UsageError(f"scene file {args.scene!r} does not exist")
    params = _define(args.define)
    for name in ("width", "height"):
        value = getattr(args, name)
        if value is not None:
            if value < 1:
                raise UsageError(f"--{name} must be >= 1, got {value}")
            params[name] = str(value)
    import mitsuba as mi

    try:
        mi.set_variant(args.variant)
    except Exception as e:
        raise UsageError(f"--variant {args.variant!r}: {e}") from None
    import drjit as dr

    import mi_bandlimit  # noqa: F401
    from mi_bandlimit import plugins

    plugins.register()
    if args.threads:
        dr.set_thread_count(args.threads)
    return params


def format_error(exc: BaseException) -> str:
    """A one-paragraph message for a loading/rendering error (no Python traceback)."""
    from mi_bandlimit.plugins.properties import user_message

    text = str(exc)
    ours = user_message(exc)
    where = re.search(r"(?:At|Error while loading) ([^\n]*?\(line \d+, col \d+\))", text)
    if ours:
        return f"{where.group(1)}: {ours}" if where else ours
    text = re.sub(r"\[[\w.]+:\d+\]\s*", "", text)
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    if "Traceback (most recent call last)" in text:
        lines = [lines[0].split("Traceback")[0].strip(), lines[-1].strip()]
    return " ".join(ln for ln in lines if ln)


def _run(fn: Callable[[], int]) -> int:
    try:
        return fn()
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (RuntimeError, ValueError, TypeError, FileNotFoundError, ImportError) as e:
        print(f"error: {format_error(e)}", file=sys.stderr)
        return 1


def write_image(path: str, img, srgb: bool = False) -> None:
    """Write an (H, W, C) float image: .png (clamp01, 8 bit; values are display values as in
    the paper, or sRGB-encoded with ``srgb``), .exr (linear float), .npy (raw)."""
    import numpy as np

    ext = os.path.splitext(path)[1].lower()
    img = np.asarray(img, dtype=np.float32)
    if srgb and ext == ".png":
        a = np.clip(img, 0.0, 1.0)
        img = np.where(a <= 0.0031308, 12.92 * a, 1.055 * np.power(a, 1 / 2.4) - 0.055)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    if ext == ".npy":
        np.save(path, img)
    elif ext == ".exr":
        import mitsuba as mi

        mi.Bitmap(img).write(path)
    elif ext == ".png":
        from .figures import write_png

        write_png(path, img)
    else:
        raise UsageError(f"--out {path!r}: unsupported format {ext or '(none)'}; use .png, .exr or .npy")


# ---- render ---------------------------------------------------------------------------------------
def render_main(argv: list[str]) -> int:
    """``render SCENE.xml [-D key=value] [--spp N] [--out FILE]``."""
    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit render",
                                 description="Render a scene file (its $parameters via -D).")
    _common(ap)
    ap.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="output .png / .exr / .npy (default: <scene name>.png)")
    ap.add_argument("--srgb", action="store_true",
                    help="sRGB-encode a PNG (for lit scenes; the paper's shaders output display values)")
    args = ap.parse_args(argv)

    def run() -> int:
        import time

        params = _setup(args)
        from mi_bandlimit import measure

        if args.spp is not None and args.spp < 1:
            raise UsageError(f"--spp must be >= 1, got {args.spp}")
        out = args.out or os.path.splitext(os.path.basename(args.scene))[0] + ".png"
        if os.path.splitext(out)[1].lower() not in (".png", ".exr", ".npy"):
            raise UsageError(f"--out {out!r}: use .png, .exr or .npy")
        t0 = time.perf_counter()
        scene = measure.load_scene(args.scene, params)
        t1 = time.perf_counter()
        img = measure.render(scene, spp=args.spp, seed=args.seed)
        t2 = time.perf_counter()
        write_image(out, img, srgb=args.srgb)
        h, w = img.shape[:2]
        spp = args.spp or scene.sensors()[0].sampler().sample_count()
        print(f"wrote {out} ({w}x{h}, {spp} spp; load {t1 - t0:.2f} s, render {t2 - t1:.2f} s)")
        return 0

    return _run(run)


# ---- compare --------------------------------------------------------------------------------------
def _spp_list(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--ss expects comma-separated sample counts, got {text!r}") from None
    if any(v < 1 for v in values):
        raise UsageError(f"--ss sample counts must be >= 1, got {text!r}")
    return values


def methods(ss: Sequence[int], choices: str | None = None) -> list[tuple[str, dict[str, str], int]]:
    """The compared configurations: (label, scene parameters, spp)."""
    from .measure import NO_AA, SUPERSAMPLING

    rows = [("no AA", dict(NO_AA), 1),
            ("Dorn", {**NO_AA, "rule": "dorn"}, 1),
            ("Gaussian", {**NO_AA, "rule": "gaussian"}, 1)]
    if choices:
        rows.append(("tuned", {**NO_AA, "rule": os.path.abspath(choices)}, 1))
    for n in ss:
        rows.append((f"SS {n}", dict(SUPERSAMPLING), n))
    return rows


def compare_main(argv: list[str]) -> int:
    """``compare SCENE.xml``: error and warm time of each method against a cached ground truth."""
    ap = argparse.ArgumentParser(
        prog="python -m mi_bandlimit compare",
        description="Render ground truth (cached), no AA, Dorn, adaptive Gaussian and "
                    "supersampling; print RMS error (clamp01) and warm frozen render time, "
                    "interleaved with the no-AA render as the tuner times it (supersampling: "
                    "the faster of one N-spp render and N 1-spp renders); write an image grid "
                    "with per-pixel error heat maps.")
    _common(ap)
    ap.add_argument("--gt-spp", type=int, default=1024, help="ground-truth samples per pixel (1024)")
    ap.add_argument("--ss", default="4,16,64", help="supersampling sample counts (4,16,64)")
    ap.add_argument("--choices", help="a tuned choice file: adds a 'tuned' row")
    ap.add_argument("--repeats", type=int, default=5,
                    help="interleaved timing pairs (no AA, method) per method (5)")
    ap.add_argument("--out", default="compare.png",
                    help="image grid .png (default compare.png); a folder: FOLDER/compare.png "
                         "and FOLDER/compare.json")
    ap.add_argument("--json", help="also write the table as JSON")
    ap.add_argument("--write", metavar="FILE.md",
                    help="record the table in this markdown file (e.g. BENCHMARKS.md) with machine and date")
    ap.add_argument("--cache", help="ground-truth cache folder (default ./.cache/ground_truth)")
    ap.add_argument("--no-cache", action="store_true", help="do not read or write the cache")
    ap.add_argument("--reference-samples", type=int, default=0, metavar="N",
                    help="split each smoothed row's error into rule and footprint error against a "
                         "footprint-exact reference of N samples (0 = off)")
    args = ap.parse_args(argv)

    def run() -> int:
        import time

        import numpy as np

        params = _setup(args)
        from mi_bandlimit import measure, timing

        ss = _spp_list(args.ss)
        out, table = args.out, args.json
        if not out.lower().endswith(".png"):          # a folder
            table = table or os.path.join(out, "compare.json")
            out = os.path.join(out, "compare.png")
        if args.gt_spp < 1 or args.repeats < 1:
            raise UsageError("--gt-spp and --repeats must be >= 1")
        if args.reference_samples < 0:
            raise UsageError(f"--reference-samples must be >= 0 (0 = off), got {args.reference_samples}")
        if args.choices and not os.path.isfile(args.choices):
            raise UsageError(f"--choices {args.choices!r} does not exist")
        for key in ("rule", "rfilter", "jitter", "spp"):
            if key in params:
                print(f"note: -D {key}=... is set by each method and ignored", file=sys.stderr)
                params.pop(key)
        t0 = time.perf_counter()
        gt = measure.ground_truth(args.scene, params, spp=args.gt_spp,
                                  cache_dir=False if args.no_cache else args.cache)
        print(f"ground truth: {args.gt_spp} spp ({time.perf_counter() - t0:.1f} s incl. cache)")
        # the tuner's protocol: frozen warm renders, interleaved with the no-AA render
        base_scene = measure.load_scene(args.scene, {**params, **measure.NO_AA, "spp": "1"})
        timer = timing.InterleavedTimer(base_scene)
        results = []
        for label, extra, spp in methods(ss, args.choices):
            scene = measure.load_scene(args.scene, {**params, **extra, "spp": str(spp)})
            fn = timing.frozen_render(spp)
            img, info = timing.first_render(scene, fn)
            if spp > 1:
                one = measure.load_scene(args.scene, {**params, **extra, "spp": "1"})
                t = timer.supersampling(scene, fn, spp, one, timing.frozen_render(1), pairs=args.repeats)
            else:
                t = timer.relative(scene, fn, pairs=args.repeats)
            actual = int(scene.sensors()[0].sampler().sample_count())
            results.append({"method": label, "spp": actual, "error": measure.rms_error(img, gt),
                            "time_ms": t["ms"], "time": t["time"], "ops": info["ops"],
                            "compile_ms": info["compile_s"] * 1e3, "image": img})
        if args.reference_samples:
            add_error_split(results, args.scene, params, gt, args.reference_samples)
        base = results[0]
        print_table(results, base)
        write_grid(out, gt, results, title=_title(args.scene, params))
        print(f"wrote {out}")
        if table:
            rows = [{k: v for k, v in r.items() if k != "image"} for r in results]
            os.makedirs(os.path.dirname(os.path.abspath(table)), exist_ok=True)
            with open(table, "w") as f:
                json.dump({"scene": args.scene, "params": params, "gt_spp": args.gt_spp,
                           "results": rows}, f, indent=1)
            print(f"wrote {table}")
        if args.write:
            record_table(args.write, _title(args.scene, params), results, base, args, argv)
            print(f"recorded the table in {args.write}")
        return 0 if all(np.isfinite(r["error"]) for r in results) else 1

    return _run(run)


def add_error_split(results: list[dict], scene: str, params: dict[str, str], gt, samples: int) -> None:
    """Add ``rule_error`` and ``footprint_error`` (:func:`mi_bandlimit.protocol.error_split`)
    to each smoothed 1-spp row of ``results``, against one footprint-exact reference."""
    from .measure import NO_AA
    from .protocol import error_split, footprint_reference

    ref = footprint_reference(scene, {**params, **NO_AA, "spp": "1"}, samples)
    print(f"footprint-exact reference: {samples} samples, Monte Carlo noise <= {ref['noise']:.4f}")
    for r in results:
        if r["spp"] == 1 and r["method"] != "no AA":
            r.update(error_split(r["image"], ref["image"], gt))


def _title(scene: str, params: dict[str, str]) -> str:
    extra = ", ".join(f"{k}={v}" for k, v in params.items())
    return os.path.basename(scene) + (f" ({extra})" if extra else "")


def record_table(path: str, title: str, results: list[dict], base: dict, args, argv) -> None:
    """Write the comparison as a markdown section of ``path`` (one section per scene title)."""
    import datetime as _dt

    from .bench import write
    from .timing import machine
    split = any("rule_error" in r for r in results)
    lines = ["| method | spp | RMS error | error / no AA | warm time ms | time / no AA | kernel ops | compile ms |"
             + (" rule error | footprint error |" if split else ""),
             "|---|---|---|---|---|---|---|---|" + ("---|---|" if split else "")]
    for r in results:
        cells = f" {r['rule_error']:.4f} | {r['footprint_error']:.4f} |" if "rule_error" in r else " | |"
        lines.append(f"| {r['method']} | {r['spp']} | {r['error']:.4f} | {r['error'] / base['error']:.2f}x "
                     f"| {r['time_ms']:.2f} | {r['time']:.2f}x | {r['ops']} | {r['compile_ms']:.0f} |"
                     + (cells if split else ""))
    body = (f"Measured {_dt.datetime.now():%Y-%m-%d %H:%M} on {machine()}; ground truth {args.gt_spp} spp; "
            f"frozen warm renders, median of {args.repeats} interleaved (no AA, method) pairs; "
            "supersampling: the faster of one N-spp render and N 1-spp renders.\n"
            f"Command: `python -m mi_bandlimit compare {' '.join(argv)}`\n\n" + "\n".join(lines))
    write(path, f"Render: {title}", body)


def print_table(results: list[dict], base: dict) -> None:
    """The comparison table: error and time, absolute and relative to no AA (time: the median
    of interleaved per-pair ratios)."""
    split = any("rule_error" in r for r in results)
    head = f"{'method':<10} {'spp':>5} {'RMS error':>10} {'vs noAA':>8} {'time ms':>9} {'vs noAA':>8} " \
           f"{'ops':>7} {'compile ms':>10}" + (f" {'rule err':>9} {'fp err':>9}" if split else "")
    print(head)
    print("-" * len(head))
    for r in results:
        e_rel = r["error"] / base["error"] if base["error"] > 0 else float("nan")
        print(f"{r['method']:<10} {r['spp']:>5} {r['error']:>10.4f} {e_rel:>7.2f}x {r['time_ms']:>9.2f} "
              f"{r['time']:>7.2f}x {r['ops']:>7} {r['compile_ms']:>10.0f}"
              + (f" {r['rule_error']:>9.4f} {r['footprint_error']:>9.4f}" if "rule_error" in r else ""))


def write_grid(path: str, gt, results: list[dict], title: str = "") -> None:
    """One PNG: ground truth and each method (top), per-pixel error heat maps (bottom)."""
    from .figures import image_grid

    image_grid(path, gt, [(f"{r['method']}: {r['error']:.4f}\n{r['time']:.2f}x no AA time", r["image"])
                          for r in results], title=title)


if __name__ == "__main__":
    sys.exit(main())
