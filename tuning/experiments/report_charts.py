"""The charts of docs/RESULTS.md: errors per configuration, speed-up and error ratios, transfer.

Drawn with :mod:`mi_bandlimit.figures` (the project's one matplotlib set-up).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from mi_bandlimit.figures import pyplot, save

from .report_tables import _num


def errors_chart(rows: Sequence[dict], path: Path) -> Path | None:
    """Grouped bars per configuration: no AA, both Dorns, best <= 1x / 2x / 4x, SS at 2x (log y)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    plt = pyplot()
    series = [("no AA", lambda r: r.get("no_aa_error"), "black"),
              ("dorn2015 everywhere", lambda r: (r.get("dorn2015") or {}).get("error"), "darkred"),
              ("dorn everywhere", lambda r: (r.get("dorn") or {}).get("error"), "tab:red"),
              ("tuned, <= 1x time", lambda r: (r.get("best_1x") or {}).get("error"), "lightsteelblue"),
              ("tuned, <= 2x time", lambda r: (r.get("best_2x") or {}).get("error"), "tab:blue"),
              ("tuned, <= 4x time", lambda r: (r.get("best_4x") or {}).get("error"), "navy"),
              ("supersampling at 2x time", lambda r: r.get("ss_error_at_2x"), "grey")]
    n = len(ok)
    w = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.75 * n + 2.5), 4.2), dpi=100)
    x = np.arange(n)
    for k, (label, get, colour) in enumerate(series):
        vals = [get(r) for r in ok]
        ys = [v if _num(v) and v > 0 else np.nan for v in vals]
        ax.bar(x + (k - len(series) / 2 + 0.5) * w, ys, w, label=label, color=colour)
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels([r["name"] for r in ok], rotation=35, ha="right", fontsize=7)
    ax.set_ylabel("RMS error vs ground truth")
    ax.set_title("error per configuration (missing bar: no program within that time)", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    ax.grid(True, axis="y", which="both", alpha=0.25)
    fig.tight_layout()
    return save(fig, path)


def ratios_chart(rows: Sequence[dict], path: Path) -> Path | None:
    """Two panels: equal-error speed-up vs supersampling; equal-time error ratio vs Dorn."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(max(8.0, 0.9 * len(ok) + 4), 3.8), dpi=100)
    names = [r["name"] for r in ok]
    x = np.arange(len(ok))
    sp = [(r.get("equal_error") or {}).get("speedup") for r in ok]
    ex = [(r.get("equal_error") or {}).get("mark") == ">=" for r in ok]
    et = [(r.get("equal_time") or {}).get("ratio") for r in ok]
    axes[0].bar(x, [v if _num(v) else np.nan for v in sp],
                color=["tab:cyan" if e else "tab:blue" for e in ex])
    axes[0].axhline(1.0, color="grey", lw=0.8)
    axes[0].set_yscale("log")
    axes[0].set_title("equal-error speed-up vs supersampling\n(SS time at the tuned <= 2x error / tuned time;\n"
                      "light bars: lower bounds, better than 64 spp)", fontsize=8)
    axes[1].bar(x, [v if _num(v) else np.nan for v in et], color="tab:red")
    axes[1].axhline(1.0, color="grey", lw=0.8)
    axes[1].set_title("equal-time error ratio\n(tuned error / Dorn's error, at Dorn's time;\n< 1: the tuned "
                      "program is better)", fontsize=8)
    for ax in axes:
        ax.set_xticks(x)
        ax.set_xticklabels(names, rotation=35, ha="right", fontsize=7)
        ax.grid(True, axis="y", which="both", alpha=0.25)
    fig.tight_layout()
    return save(fig, path)


def transfer_chart(trows: Sequence[dict], path: Path) -> Path | None:
    ok = [t for t in trows if t.get("status") == "ok"]
    if not ok:
        return None
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(6.0, 0.8 * len(ok) + 2.5), 3.8), dpi=100)
    x = np.arange(len(ok))
    for k, (key, label, colour) in enumerate((("transferred", "transferred", "tab:orange"),
                                              ("direct", "tuned on the target", "tab:blue"))):
        ys = [((t.get(key) or {}).get("2x") or {}).get("error") for t in ok]
        ax.bar(x + (k - 0.5) * 0.38, [v if _num(v) else np.nan for v in ys], 0.38, label=label, color=colour)
    ax.set_xticks(x)
    ax.set_xticklabels([f"{t['shader']}\n{t['from']}->{t['to']}" for t in ok], fontsize=7, rotation=30, ha="right")
    ax.set_ylabel("best error at <= 2x time")
    ax.set_title("geometry transfer (supplement Fig. 9)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, axis="y", alpha=0.25)
    fig.tight_layout()
    return save(fig, path)


#: the baselines each configuration's chart marks, with their style
_CONFIG_MARKS = (("plain", "ks", "no AA"), ("dorn2015", "r^", "dorn2015"), ("dorn", "rv", "dorn"),
                 ("gaussian", "gD", "all-gaussian"))


def config_charts(rows: Sequence[dict], docs: Path, prefix: str = "results_chart") -> list[Path]:
    """One time-error chart per configuration (supplement Fig. 7), a figure per shader: the
    re-timed tuned frontier, the supersampling curve 1..64 spp and the uniform baselines, drawn
    from each configuration's frontier.json (``docs/<prefix>_<shader>.png``)."""
    from .. import checkpoint
    ok = [r for r in rows if r.get("status") == "ok" and r.get("_folder")]
    shaders = list(dict.fromkeys(r["config"]["shader"] for r in ok))
    plt = pyplot()
    out = []
    for s in shaders:
        mine = [r for r in ok if r["config"]["shader"] == s]
        cols = min(3, len(mine))
        nrows = -(-len(mine) // cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 2.9 * nrows), dpi=72, squeeze=False)
        for ax in axes.ravel():
            ax.axis("off")
        for ax, r in zip(axes.ravel(), mine):
            try:
                res = checkpoint.read_json(Path(r["_folder"]) / "frontier.json")
            except (OSError, ValueError):
                continue
            ax.axis("on")
            _config_panel(ax, r, res)
        axes.ravel()[0].legend(fontsize=6, loc="best")
        fig.suptitle(f"{s}: error vs time / plain", fontsize=9)
        fig.tight_layout()
        out.append(save(fig, Path(docs) / f"{prefix}_{s}.png"))
    return out


def _config_panel(ax, row: dict, res: dict) -> None:
    b = res.get("baselines") or {}
    ss = sorted((p for p in [{"spp": 1, **(b.get("plain") or {})}] + list(b.get("supersample") or [])
                 if _num(p.get("time")) and _num(p.get("error")) and p["error"] > 0), key=lambda p: p["spp"])
    if ss:
        ax.plot([p["time"] for p in ss], [p["error"] for p in ss], "o--", color="grey", ms=3, lw=0.8,
                label="supersampling 1..64 spp")
    front = sorted((p["time"], p["error"]) for p in res.get("frontier", [])
                   if _num(p.get("time")) and _num(p.get("error")) and p["error"] > 0)
    if front:
        ax.plot(*zip(*front), "o-", color="tab:blue", ms=3, lw=1.0, label="tuned frontier")
    for name, style, label in _CONFIG_MARKS:
        p = b.get(name) or {}
        if _num(p.get("time")) and _num(p.get("error")) and p["error"] > 0:
            ax.plot([p["time"]], [p["error"]], style, ms=5, mfc="none", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_title(f"{row['config']['geometry']}, parallax {row['config']['parallax']}", fontsize=8)
    ax.tick_params(labelsize=6)
    ax.grid(True, which="both", alpha=0.2)
