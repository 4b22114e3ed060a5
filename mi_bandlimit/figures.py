"""Every figure the project draws: matplotlib set-up, image grids, time-vs-error charts.

Used by ``python -m mi_bandlimit compare`` and ``gallery``, the tuner (``chart.png``,
``images.png``) and the experiments' report. matplotlib is imported only when a figure is
drawn, with the Agg backend (no display needed).

* :func:`pyplot` -- ``matplotlib.pyplot`` on the Agg backend;
* :func:`show_image`, :func:`write_png`, :func:`save` -- one image on an axis, one image as
  a PNG file, a figure to a file (its folder created);
* :func:`image_grid` -- ground truth and each method (top row) over their per-pixel error
  heat maps (bottom row, one colour scale), caption under each (the paper's Fig. 1);
* :func:`time_error_chart` -- relative time vs RMS error on log axes: tuned frontier(s),
  supersampling as a curve, the uniform programs and no AA (supplement Fig. 7, 8 and 9);
* :func:`cost_chart` -- error against kernel op count and against compile time;
* :func:`montage` -- existing PNGs side by side in one figure.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .measure import error_map


def pyplot():
    """``matplotlib.pyplot`` with the Agg backend (figures are only written to files)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _display(img: Any) -> np.ndarray:
    """Display values: NaN -> 0, clamped to [0, 1], one channel squeezed (the paper shows and
    measures clamped values, no sRGB curve)."""
    a = np.clip(np.nan_to_num(np.asarray(img, dtype=np.float64)), 0.0, 1.0)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    return a


def show_image(ax, img: Any) -> None:
    """Draw an (H, W[, C]) image on ``ax`` as display values, without ticks."""
    a = _display(img)
    ax.imshow(a, cmap="gray" if a.ndim == 2 else None, vmin=0.0, vmax=1.0, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])


def save(fig, path: str | os.PathLike, dpi: float | None = None) -> Path:
    """Write ``fig`` to ``path`` (its folder created) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def write_png(path: str | os.PathLike, img: Any) -> None:
    """One image as an 8-bit PNG of its display values."""
    a = _display(img)
    pyplot().imsave(os.fspath(path), a, cmap="gray" if a.ndim == 2 else None, vmin=0.0, vmax=1.0)


def image_grid(path: str | os.PathLike, truth: Any, panels: Sequence[tuple[str, Any]],
               title: str = "") -> Path:
    """Ground truth and each ``(caption, image)`` on top; below each image its per-pixel error
    against ``truth`` (:func:`mi_bandlimit.measure.error_map`), all heat maps on one scale (the
    99th percentile of the largest) with a colour bar under the ground truth."""
    plt = pyplot()
    truth = np.asarray(truth)
    n = len(panels) + 1
    h, w = truth.shape[:2]
    fig_w = min(3.2 * n, 26.0)
    fig, axes = plt.subplots(2, n, figsize=(fig_w, fig_w / n * 2 * h / w + 0.9), squeeze=False)
    maps = [error_map(img, truth) for _, img in panels]
    vmax = max([float(np.percentile(m, 99)) for m in maps] + [1e-3])
    show_image(axes[0, 0], truth)
    axes[0, 0].set_title("ground truth", fontsize=9)
    axes[1, 0].axis("off")
    im = None
    for j, ((caption, img), m) in enumerate(zip(panels, maps), start=1):
        show_image(axes[0, j], img)
        axes[0, j].set_title(caption, fontsize=8)
        im = axes[1, j].imshow(m, cmap="inferno", vmin=0, vmax=vmax, interpolation="nearest")
        axes[1, j].set_xticks([])
        axes[1, j].set_yticks([])
    if im is not None:
        cax = axes[1, 0].inset_axes([0.45, 0.05, 0.1, 0.9])
        fig.colorbar(im, cax=cax, label="|error| (RMS over channels)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save(fig, path, dpi=100)


# ---- time-error charts ----------------------------------------------------------------------
_MARK = {"plain": ("x", "black", "no antialiasing"), "dorn": ("s", "tab:red", "Dorn et al. everywhere"),
         "gaussian": ("D", "tab:green", "adaptive Gaussian everywhere"),
         "box": ("^", "tab:purple", "box everywhere")}
_FRONT_COLOURS = ("tab:blue", "tab:orange", "tab:cyan", "tab:olive", "tab:pink")


def _ok(p: dict | None, key: str) -> bool:
    return bool(p) and p.get("status", "ok") == "ok" and p.get(key) is not None and p.get("error") is not None \
        and np.isfinite(p[key]) and np.isfinite(p["error"]) and p[key] > 0 and p["error"] > 0


def _plot_baselines(ax, baselines: dict, key: str) -> None:
    ss = [p for p in baselines.get("supersample", []) if _ok(p, key)]
    if ss:
        ss = sorted(ss, key=lambda p: p["spp"])
        ax.plot([p[key] for p in ss], [p["error"] for p in ss], "o--", color="grey", ms=4,
                label=f"supersampling {ss[0]['spp']}..{ss[-1]['spp']} spp")
        for p in ss:
            ax.annotate(str(p["spp"]), (p[key], p["error"]), textcoords="offset points", xytext=(3, 3),
                        fontsize=7, color="grey")
    for name, (m, c, label) in _MARK.items():
        p = baselines.get(name)
        if _ok(p, key):
            ax.plot([p[key]], [p["error"]], m, color=c, ms=7, label=label, mfc="none" if m != "x" else c)


def time_error_chart(path: str | os.PathLike, frontiers: dict[str, Sequence[dict]], baselines: dict,
                     title: str = "", key: str = "time", xlabel: str = "render time / plain render time",
                     others: Sequence[dict] = ()) -> Path:
    """Time (or ``key``) vs error, log axes. ``frontiers``: label -> points with ``key`` and
    ``error``; ``baselines``: as the tuner writes them (plain, dorn, gaussian, box,
    supersample=[...]); ``others``: every other evaluated program, drawn faintly."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=110)
    o = [p for p in others if _ok(p, key)]
    if o:
        ax.plot([p[key] for p in o], [p["error"] for p in o], ".", color="lightsteelblue", ms=3,
                label="other evaluated programs", zorder=0)
    _plot_baselines(ax, baselines, key)
    for k, (label, pts) in enumerate(frontiers.items()):
        xy = sorted((p[key], p["error"]) for p in pts if _ok(p, key))
        if xy:
            xs, ys = zip(*xy)
            ax.plot(xs, ys, "o" + ("-" if k == 0 else "--"), color=_FRONT_COLOURS[k % len(_FRONT_COLOURS)],
                    ms=4, lw=1.2, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMS error (clamped, vs ground truth)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return save(fig, path)


def cost_chart(path: str | os.PathLike, frontier: Sequence[dict], records: Sequence[dict], baselines: dict,
               title: str = "") -> Path:
    """Two panels: error vs kernel op count, error vs compile time (every evaluated program,
    frontier highlighted, baselines marked)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    for ax, key, xlabel in ((axes[0], "ops", "kernel operation count"),
                            (axes[1], "compile_s", "compile time (s)")):
        for pts, style, colour, label in ((records, ".", "lightsteelblue", "evaluated programs"),
                                          (frontier, "o", "tab:blue", "time-error frontier")):
            sel = [p for p in pts if _ok(p, key)]
            if sel:
                ax.plot([p[key] for p in sel], [p["error"] for p in sel], style, color=colour,
                        ms=3 if style == "." else 4, label=label)
        _plot_baselines(ax, baselines, key)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("RMS error")
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save(fig, path)


def montage(pngs: Sequence[tuple[str, Path]], path: str | os.PathLike, columns: int = 2,
            width: float = 5.5) -> Path | None:
    """Existing PNGs ``(label, file)`` side by side in one figure (None if none exists)."""
    pngs = [(lab, p) for lab, p in pngs if Path(p).exists()]
    if not pngs:
        return None
    import matplotlib.image as mpimg
    plt = pyplot()
    imgs = [(lab, mpimg.imread(str(p))) for lab, p in pngs]
    cols = min(columns, len(imgs))
    rows = math.ceil(len(imgs) / cols)
    aspect = max(im.shape[0] / im.shape[1] for _, im in imgs)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, width * aspect * rows + 0.3 * rows), dpi=100,
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (lab, im) in zip(axes.ravel(), imgs):
        ax.imshow(im)
        ax.set_title(lab, fontsize=8)
    fig.tight_layout()
    return save(fig, path)


__all__ = ["pyplot", "show_image", "save", "write_png", "image_grid", "time_error_chart", "cost_chart",
           "montage"]
