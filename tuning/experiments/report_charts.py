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
    """Grouped bars per configuration: no AA, Dorn, best <= 1x / 2x / 4x, SS at 2x (log y)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    plt = pyplot()
    series = [("no AA", lambda r: r.get("no_aa_error"), "black"),
              ("Dorn everywhere", lambda r: (r.get("dorn") or {}).get("error"), "tab:red"),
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
    ex = [(r.get("equal_error") or {}).get("extrapolated") for r in ok]
    et = [(r.get("equal_time") or {}).get("ratio") for r in ok]
    axes[0].bar(x, [v if _num(v) else np.nan for v in sp],
                color=["tab:cyan" if e else "tab:blue" for e in ex])
    axes[0].axhline(1.0, color="grey", lw=0.8)
    axes[0].set_yscale("log")
    axes[0].set_title("equal-error speed-up vs supersampling\n(SS time at the tuned <= 2x error / tuned time;\n"
                      "light bars: extrapolated past 64 spp)", fontsize=8)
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
