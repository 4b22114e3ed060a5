"""The gallery of docs/RESULTS.md: each configuration's chosen program (the tuned frontier's best
at <= 2x time), rendered again from its choice file at the run's image size and shown as a
thumbnail (a block average), one row per shader.

Rendering needs Mitsuba and the scenes only, not the run's caches: a results folder copied to
another machine makes the same gallery.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from mi_bandlimit.figures import pyplot, save

THUMB_WIDTH = 160


def render_chosen(row: dict, settings: dict) -> np.ndarray | None:
    """The chosen program of a summary row rendered at 1 spp (the smoothed protocol), or None
    when the row has no choice file."""
    choice = (row.get("chosen") or {}).get("choices_file")
    if not choice or not (Path(row["_folder"]) / choice).exists():
        return None
    import mitsuba as mi
    if mi.variant() is None:
        mi.set_variant("llvm_ad_rgb")
    import mi_bandlimit  # noqa: F401  (registers the plugins)
    mi_bandlimit.plugins.register()
    from mi_bandlimit import scenes
    c = row["config"]
    params = {"shader": c["shader"], "parallax": c["parallax"], "width": settings.get("width", 480),
              "height": settings.get("height", 320), "rule": str((Path(row["_folder"]) / choice).resolve())}
    scene = mi.load_file(str(scenes.path(c["geometry"])), **{k: str(v) for k, v in params.items()})
    return np.array(mi.render(scene, spp=1), dtype=np.float64)


def thumbnail(img: np.ndarray, width: int = THUMB_WIDTH) -> np.ndarray:
    """``img`` block-averaged down to at most ``width`` pixels wide."""
    k = max(1, int(np.ceil(img.shape[1] / width)))
    h, w = (img.shape[0] // k) * k, (img.shape[1] // k) * k
    return img[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def gallery(rows: Sequence[dict], settings: dict, path: Path) -> Path | None:
    """docs/results_gallery.png: a thumbnail of each configuration's chosen program."""
    ok = [r for r in rows if r.get("status") == "ok" and r.get("_folder")]
    tiles = []
    for r in ok:
        img = render_chosen(r, r.get("settings") or settings)
        if img is not None:
            tiles.append((r, thumbnail(np.clip(img, 0.0, 1.0))))
    if not tiles:
        return None
    shaders = list(dict.fromkeys(r["config"]["shader"] for r, _ in tiles))
    cols = max(sum(r["config"]["shader"] == s for r, _ in tiles) for s in shaders)
    plt = pyplot()
    h, w = tiles[0][1].shape[:2]
    fig, axes = plt.subplots(len(shaders), cols, figsize=(1.9 * cols, 1.9 * h / w * len(shaders) + 0.5 * len(shaders)),
                             dpi=90, squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, s in enumerate(shaders):
        for j, (r, t) in enumerate([x for x in tiles if x[0]["config"]["shader"] == s]):
            ch = r["chosen"]
            axes[i, j].imshow(t if t.shape[-1] == 3 else t[..., 0], vmin=0, vmax=1, cmap=None if t.shape[-1] == 3 else "gray")
            axes[i, j].set_title(f"{s}\n{r['config']['geometry']}, {r['config']['parallax']}: "
                                 f"{ch['error']:.3f} @ {ch['time']:.2f}x", fontsize=6)
    fig.tight_layout()
    return save(fig, path)


def rules_line(row: dict) -> str:
    """The chosen program's rules, as counts of approximable nodes (``gaussian 12, none 3``)."""
    rules = (row.get("chosen") or {}).get("rules") or {}
    return ", ".join(f"{k} {v}" for k, v in sorted(rules.items(), key=lambda kv: (-kv[1], kv[0]))) or "-"


__all__ = ["gallery", "render_chosen", "rules_line", "thumbnail"]
