"""Charts of a tuning run (matplotlib, Agg backend, no display needed).

* :func:`time_error_chart` -- the supplement's Figure 7: relative time vs RMS error on log
  axes, with the tuned frontier(s), supersampling at 2..64 spp as a curve, Dorn everywhere,
  adaptive Gaussian everywhere, box everywhere and the plain shader. Also used for the
  short-vs-full (Figure 8) and geometry-transfer (Figure 9) comparisons by passing several
  frontiers.
* :func:`cost_chart` -- error against the kernel's operation count and its compile time.
* :func:`images_figure` -- the paper's Figure 1: images with an error-heatmap inset and
  their error and time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from mi_bandlimit.measure import error_map  # the one per-pixel error metric


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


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
                label="supersampling 2..64 spp")
        for p in ss:
            ax.annotate(str(p["spp"]), (p[key], p["error"]), textcoords="offset points", xytext=(3, 3),
                        fontsize=7, color="grey")
    for name, (m, c, label) in _MARK.items():
        p = baselines.get(name)
        if _ok(p, key):
            ax.plot([p[key]], [p["error"]], m, color=c, ms=7, label=label, mfc="none" if m != "x" else c)


def _plot_front(ax, points: Sequence[dict], key: str, label: str, colour: str, style: str = "-") -> None:
    pts = sorted((p[key], p["error"]) for p in points if _ok(p, key))
    if not pts:
        return
    xs, ys = zip(*pts)
    ax.plot(xs, ys, "o" + style, color=colour, ms=4, lw=1.2, label=label)


def time_error_chart(path: Path, frontiers: dict[str, Sequence[dict]], baselines: dict,
                     title: str = "", key: str = "time", xlabel: str = "render time / plain render time",
                     others: Sequence[dict] = ()) -> Path:
    """Time (or ``key``) vs error, log axes. ``frontiers``: label -> points with ``key`` and
    ``error``; ``baselines``: as written by the tuner (plain, dorn, gaussian, box,
    supersample=[...]); ``others``: every other evaluated program, drawn faintly."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=110)
    o = [p for p in others if _ok(p, key)]
    if o:
        ax.plot([p[key] for p in o], [p["error"] for p in o], ".", color="lightsteelblue", ms=3,
                label="other evaluated programs", zorder=0)
    _plot_baselines(ax, baselines, key)
    for k, (label, pts) in enumerate(frontiers.items()):
        _plot_front(ax, pts, key, label, _FRONT_COLOURS[k % len(_FRONT_COLOURS)], "-" if k == 0 else "--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMS error (clamped, vs ground truth)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def cost_chart(path: Path, frontier: Sequence[dict], records: Sequence[dict], baselines: dict,
               title: str = "") -> Path:
    """Two panels: error vs kernel op count, error vs compile time (every evaluated program,
    frontier highlighted, baselines marked)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    for ax, key, xlabel in ((axes[0], "ops", "kernel operation count"),
                            (axes[1], "compile_s", "compile time (s)")):
        o = [p for p in records if _ok(p, key)]
        if o:
            ax.plot([p[key] for p in o], [p["error"] for p in o], ".", color="lightsteelblue", ms=3,
                    label="evaluated programs")
        f = [p for p in frontier if _ok(p, key)]
        if f:
            ax.plot([p[key] for p in f], [p["error"] for p in f], "o", color="tab:blue", ms=4,
                    label="time-error frontier")
        _plot_baselines(ax, baselines, key)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("RMS error")
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def images_figure(path: Path, truth: np.ndarray, panels: Sequence[tuple[str, np.ndarray, float, float]],
                  title: str = "") -> Path:
    """Ground truth, then each ``(label, image, error, time)`` with an error-heatmap inset
    (lower right quarter) and its error and time in the caption."""
    plt = _plt()
    n = 1 + len(panels)
    h, w = truth.shape[:2]
    fig, axes = plt.subplots(1, n, figsize=(2.6 * n, 2.6 * h / w + 0.7), dpi=110, squeeze=False)
    axes = axes[0]
    maps = [error_map(img, truth) for _, img, _, _ in panels]
    vmax = max([float(m.max()) for m in maps] + [1e-6])

    def show(ax, img):
        im = np.clip(np.asarray(img, float), 0, 1)
        ax.imshow(im if im.ndim == 3 else im, cmap=None if im.ndim == 3 else "gray", vmin=0, vmax=1,
                  interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])

    show(axes[0], truth)
    axes[0].set_title("ground truth", fontsize=8)
    for ax, (label, img, err, t), m in zip(axes[1:], panels, maps):
        show(ax, img)
        inset = ax.inset_axes([0.55, 0.0, 0.45, 0.45])
        inset.imshow(m, cmap="inferno", vmin=0, vmax=vmax, interpolation="nearest")
        inset.set_xticks([])
        inset.set_yticks([])
        for s in inset.spines.values():
            s.set_edgecolor("white")
        ax.set_title(f"{label}\nerror {err:.4f}, time {t:.2f}x", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
