"""``python -m mi_bandlimit gallery``: every built-in shader on the plane, plain vs smoothed.

For each shader of :data:`mi_bandlimit.shaders.NAMES` (or ``--shaders``) it renders,
on the bundled scene ``plane`` (:func:`mi_bandlimit.scenes.path`):

* the plain shader at 1 spp (pixel centre, box filter: the "no AA" protocol),
* the all-gaussian smoothed shader at 1 spp (the scene's default protocol),
* the ground truth: the plain shader with ``--spp`` jittered samples (default 1000)
  and the gaussian pixel filter (:func:`mi_bandlimit.measure.ground_truth`, cached),

and writes one PNG (default ``docs/gallery.png``) with the RMS error against the
ground truth under each 1-spp tile (:func:`mi_bandlimit.measure.rms_error`: RMS
over pixels and channels of the clamped values, the paper's measure). Pixel values
are shown as display values (clamped to [0, 1], no sRGB curve), as the paper measures.

The unlit textures (checker, grid, rings, marble) are in texture units (one tile
per unit); the gallery scales them to the paper's 20-unit tiles with a ``to_uv``
scale of 1/20 on a copy of the scene (:func:`scaled_scene`).

    python -m mi_bandlimit gallery                          # 240 x 160, 1000 spp
    python -m mi_bandlimit gallery --spp 64 --width 96 --height 64 --out /tmp/g.png
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from typing import Sequence


DEFAULT_OUT = os.path.join("docs", "gallery.png")
TEXTURE_UV_SCALE = 0.05


def scaled_scene(scene_path: str, scale: float, out_dir: str) -> str:
    """A copy of ``scene_path`` whose ``bandlimited`` texture gets ``to_uv = scale(scale)``.

    Relative file names in the scene (meshes) are made absolute so the copy loads from
    ``out_dir``. Returns the path of the copy (stable for the same inputs, so ground
    truths cached for it are found again).
    """
    with open(scene_path) as f:
        text = f.read()
    base = os.path.dirname(os.path.abspath(scene_path))

    def absolute(m: re.Match) -> str:
        value = m.group(2)
        if not os.path.isabs(value):
            value = os.path.join(base, value)
        return f'{m.group(1)}"{value}"'
    text = re.sub(r'(<string\s+name="filename"\s+value=)"([^"]+)"', absolute, text)
    tag = re.search(r'<texture\s+type="bandlimited"[^>]*>', text)
    if tag is None:
        raise ValueError(f"scene {scene_path!r} has no bandlimited texture to scale")
    if 'name="to_uv"' in text[tag.end():]:
        raise ValueError(f"scene {scene_path!r} already sets to_uv; cannot rescale it")
    insert = f'\n                <transform name="to_uv"><scale x="{scale!r}" y="{scale!r}"/></transform>'
    text = text[:tag.end()] + insert + text[tag.end():]
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(scene_path))[0]
    out = os.path.join(out_dir, f"{stem}_uv{scale:g}.xml")
    if not os.path.isfile(out) or open(out).read() != text:
        with open(out, "w") as f:
            f.write(text)
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit gallery",
                                 description="Render every built-in shader on the plane: plain and "
                                             "smoothed at 1 spp next to the ground truth.")
    ap.add_argument("--spp", type=int, default=1000, help="ground-truth samples per pixel (1000)")
    ap.add_argument("--width", type=int, default=240, help="image width in pixels (240)")
    ap.add_argument("--height", type=int, default=160, help="image height in pixels (160)")
    ap.add_argument("--out", default=DEFAULT_OUT, help=f"output PNG ({DEFAULT_OUT})")
    ap.add_argument("--shaders", default=None,
                    help="comma-separated shader names (default: all built-ins)")
    ap.add_argument("--parallax", default="none", help="none | ripples | spheres (none)")
    ap.add_argument("--scene", default=None, help="scene file (default: the bundled plane scene)")
    ap.add_argument("--time", type=float, default=0.0, help="the shaders' time input t (0)")
    ap.add_argument("--cache", default=None,
                    help="ground-truth cache folder (default: $MI_BANDLIMIT_CACHE or ./.cache/ground_truth)")
    ap.add_argument("--columns", type=int, default=2, help="shaders per row of the sheet (2)")
    return ap


def _check(args, names_allowed: Sequence[str], parallax_allowed: Sequence[str]) -> list[str]:
    if args.spp < 1:
        raise ValueError(f"--spp must be >= 1, got {args.spp}")
    if args.width < 8 or args.height < 8:
        raise ValueError(f"--width/--height must be >= 8, got {args.width} x {args.height}")
    if args.columns < 1:
        raise ValueError(f"--columns must be >= 1, got {args.columns}")
    if args.parallax not in parallax_allowed:
        raise ValueError(f"--parallax {args.parallax!r}: allowed: {', '.join(parallax_allowed)}")
    names = list(names_allowed) if not args.shaders else [s.strip() for s in args.shaders.split(",")
                                                          if s.strip()]
    unknown = [n for n in names if n not in names_allowed]
    if unknown or not names:
        raise ValueError(f"--shaders: unknown shader(s) {', '.join(unknown) or '(none given)'}; "
                         f"built-in shaders: {', '.join(names_allowed)}")
    return names


def render_one(scene: str, name: str, params: dict, spp: int, cache) -> dict:
    """Ground truth, plain 1 spp and smoothed 1 spp of one shader, with their RMS errors."""
    from . import measure
    base = {"shader": name, **params}
    t0 = time.perf_counter()
    gt = measure.ground_truth(scene, base, spp=spp, cache_dir=cache)
    t1 = time.perf_counter()
    plain = measure.render(measure.load_scene(scene, {**base, **measure.NO_AA}))
    smooth = measure.render(measure.load_scene(scene, {**base, "rule": "gaussian"}))
    t2 = time.perf_counter()
    return {"name": name, "gt": gt, "plain": plain, "smooth": smooth,
            "err_plain": measure.rms_error(plain, gt), "err_smooth": measure.rms_error(smooth, gt),
            "time_gt": t1 - t0, "time_1spp": t2 - t1}


def write_sheet(path: str, results: list[dict], spp: int, parallax: str, columns: int = 2) -> None:
    """The contact sheet: per shader [plain | smoothed | ground truth], RMS under the 1-spp tiles."""
    from .figures import pyplot, save, show_image

    plt = pyplot()
    h, w = results[0]["gt"].shape[:2]
    columns = max(1, min(columns, len(results)))
    rows = (len(results) + columns - 1) // columns
    tile_w = 2.2
    tile_h = tile_w * h / w + 0.45
    fig, axes = plt.subplots(rows, 3 * columns, figsize=(3 * columns * tile_w, rows * tile_h + 0.5),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for k, r in enumerate(results):
        row, col = divmod(k, columns)
        tiles = ((r["plain"], f"plain 1 spp\nRMS {r['err_plain']:.4f}"),
                 (r["smooth"], f"smoothed 1 spp\nRMS {r['err_smooth']:.4f}"),
                 (r["gt"], f"ground truth\n{spp} spp"))
        for j, (img, label) in enumerate(tiles):
            ax = axes[row, 3 * col + j]
            ax.axis("on")
            show_image(ax, img)
            ax.set_xlabel(label, fontsize=7)
            if j == 0:
                ax.set_title(r["name"], fontsize=9, loc="left", fontweight="bold")
    title = "mi_bandlimit gallery: plane" + ("" if parallax == "none" else f" + {parallax}")
    fig.suptitle(title + " (all-gaussian smoothing vs no antialiasing, RMS against ground truth)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    save(fig, path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m mi_bandlimit gallery``; returns the exit code."""
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    from . import shaders
    try:
        names = _check(args, shaders.NAMES, shaders.PARALLAX)
    except ValueError as e:
        print(f"gallery: {e}", file=sys.stderr)
        return 2
    from .scenes import path as scene_path
    scene = args.scene or scene_path("plane")
    if not os.path.isfile(scene):
        print(f"gallery: scene file {scene!r} does not exist (give --scene)", file=sys.stderr)
        return 2
    from . import measure
    cache = args.cache or measure.default_cache_dir()
    unlit_scene = None
    params = {"width": args.width, "height": args.height, "parallax": args.parallax,
              "time": args.time}
    results = []
    for name in names:
        target = scene
        if name in shaders.TEXTURE_NAMES:
            if unlit_scene is None:
                unlit_scene = scaled_scene(scene, TEXTURE_UV_SCALE, os.path.join(cache, "scenes"))
            target = unlit_scene
        r = render_one(target, name, params, args.spp, cache)
        print(f"{name:14s} plain {r['err_plain']:.4f}  smoothed {r['err_smooth']:.4f}  "
              f"(ratio {r['err_smooth'] / max(r['err_plain'], 1e-12):.2f}; ground truth "
              f"{r['time_gt']:.1f} s)", flush=True)
        results.append(r)
    write_sheet(args.out, results, args.spp, args.parallax, args.columns)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":     # pragma: no cover
    raise SystemExit(main())
