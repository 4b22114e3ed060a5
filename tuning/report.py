"""``python -m tuning report``: rebuild docs/RESULTS.md from the measured results.

::

    python -m tuning report                                   # results/ -> docs/RESULTS.md
    python -m tuning report --results results/mini --out docs/RESULTS.md

Reads (each part optional; a missing part is reported with the command that makes it):

* ``results/experiments/`` -- :mod:`tuning.experiments` (``run.json``, ``runs/*/summary.json``,
  ``transfer/*/summary.json``, the tuner's ``chart.png`` / ``images.png``);
* ``results/stability/stability.json`` -- :mod:`tuning.stability` (charts already in docs/);
* ``results/flicker/flicker.json`` -- :mod:`tuning.flicker` (``docs/flicker.png``).

Writes ``docs/RESULTS.md`` and its charts (``docs/results_*.png``). Every number in it is read
from those files: nothing is typed in, except the paper's published numbers and the reference
implementation's (quoted from ``../shared/reference/PAPER.md``, labelled as such).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import statistics
import sys
from pathlib import Path
from typing import Any, Sequence

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"

#: The paper's published numbers (PAPER.md, "Headline figures"): quoted, never measured here.
PAPER_NUMBERS = {
    "bricks-plane-none": {"no_aa": 0.117, "dorn": 0.095, "method": 0.021, "time": 2.0, "ss": 0.072,
                          "source": "paper, arXiv version, Fig. 1"},
    "circles-plane-none": {"no_aa": 0.148, "dorn": 0.063, "method": 0.035, "time": 4.0, "ss": None,
                           "source": "paper's figures via a secondary source (not checked)"},
    "checkerboard-plane-ripples": {"no_aa": 0.194, "dorn": 0.102, "method": 0.071, "time": 2.0, "ss": None,
                                   "source": "paper's figures via a secondary source (not checked)"},
    "sin_quadratic-plane-ripples": {"no_aa": 0.184, "dorn": 0.094, "method": 0.045, "time": 2.0, "ss": None,
                                    "source": "paper's figures via a secondary source (not checked)"},
}
#: The reference implementation measured on a 2-core machine (PAPER.md): error / no-AA error @ time.
REFERENCE_IMPL = {
    "checkerboard-plane-none": {"gaussian": (0.41, 17.0), "dorn": (0.43, 3.1),
                                "ss": {8: (0.42, 9.0), 16: (0.31, 22.0), 32: (0.21, 33.0)}},
    "circles-plane-none": {"gaussian": (0.27, 12.0), "dorn": (0.85, 3.8),
                           "ss": {8: (0.43, 8.0), 16: (0.30, 17.0), 32: (0.21, 34.0)}},
    "bricks-plane-none": {"gaussian": (1.07, 1.4), "dorn": (1.18, 1.2),
                          "ss": {8: (0.42, 9.0), 16: (0.29, 16.0), 32: (0.21, 33.0)}},
}
PAPER_PROTOCOL = {"width": 480, "height": 320, "population": 40, "generations": 20, "gt_spp": 1000,
                  "time_measure": "render"}
PLANAR_CONFIGS = 21
CACHED_S = 0.01           # a compile time below this means the kernel came from Dr.Jit's cache


# ---------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------
def _load(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def load_results(results: Path) -> dict:
    """run.json, the summary rows and the transfer rows of an experiments folder."""
    results = Path(results)
    meta = _load(results / "run.json") or {}
    rows = []
    for p in sorted((results / "runs").glob("*/summary.json")):
        d = _load(p)
        if isinstance(d, dict):
            d["_folder"] = str(p.parent)
            rows.append(d)
    trows = []
    for p in sorted((results / "transfer").glob("*/summary.json")):
        d = _load(p)
        if isinstance(d, dict):
            d["_folder"] = str(p.parent)
            trows.append(d)
    order = {n: i for i, n in enumerate(meta.get("configs", []))}
    rows.sort(key=lambda r: _config_order(r))
    return {"meta": meta, "rows": rows, "transfer": trows, "folder": str(results), "order": order}


def _config_order(r: dict):
    from .experiments import GEOMETRIES, PAPER_SHADERS, PARALLAX
    c = r.get("config", {})
    g, p, s = c.get("geometry"), c.get("parallax"), c.get("shader")
    return (GEOMETRIES.index(g) if g in GEOMETRIES else 99, PARALLAX.index(p) if p in PARALLAX else 99,
            PAPER_SHADERS.index(s) if s in PAPER_SHADERS else 99, s or "")


# ---------------------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------------------
def f4(x: Any) -> str:
    return "-" if not _num(x) else f"{x:.4f}"


def f2(x: Any, unit: str = "") -> str:
    return "-" if not _num(x) else f"{x:.2f}{unit}"


def g2(x: Any, unit: str = "") -> str:
    if not _num(x):
        return "-"
    return (f"{x:.2g}" if abs(x) < 100 else f"{x:.0f}") + unit


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _et(p: dict | None) -> str:
    return "-" if not p else f"{f4(p.get('error'))} @ {f2(p.get('time'), 'x')}"


def protocol_label(settings: dict) -> tuple[str, bool]:
    """A sentence naming how this run differs from the paper's protocol; and whether it is a
    miniature (images under 240 x 160 or a population under 10)."""
    s = settings or {}
    diffs = []
    for k, paper in PAPER_PROTOCOL.items():
        v = s.get(k)
        if v is None:
            continue
        if k == "gt_spp":
            if v < paper:
                diffs.append(f"ground truth {v} spp (paper: {paper})")
        elif v != paper:
            name = {"width": "width", "height": "height", "population": "population",
                    "generations": "generations", "time_measure": "time measure"}[k]
            diffs.append(f"{name} {v} (paper: {paper})")
    mini = (s.get("width", 480) * s.get("height", 320) < 240 * 160) or s.get("population", 40) < 10
    return ("; ".join(diffs) if diffs else "the paper's protocol"), mini


# ---------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------
def summary_table(rows: Sequence[dict]) -> str:
    head = ("| configuration | no AA | Dorn (time) | best <= 1x | best <= 2x | best <= 4x | SS spp for the 2x error "
            "| equal-error speed-up vs SS | ours / Dorn at Dorn's time | chosen program: compile s, ops (plain ops) "
            "| search: evaluations, minutes |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        name = f"`{r.get('name')}`"
        if r.get("status") != "ok":
            lines.append(f"| {name} | failed: {r.get('message', '?')} |" + " |" * 9)
            continue
        ee, et, ch = r.get("equal_error"), r.get("equal_time"), r.get("chosen")
        spp = "-" if not ee else (("~" if ee.get("extrapolated") else "") + f"{ee['ss_spp']:.1f}"
                                  + (" (extrapolated)" if ee.get("extrapolated") else ""))
        sp = "-" if not ee else f"{ee['speedup']:.2f}x"
        eq = "-" if not et or not _num(et.get("ratio")) else f"{et['ratio']:.2f}"
        cs = (ch or {}).get("compile_s")
        cs = "cached" if _num(cs) and cs < CACHED_S else g2(cs, " s")
        c = "-" if not ch else f"{cs}, {ch.get('ops', '-')} ({r.get('plain_ops', '-')})"
        tu = r.get("tuning") or {}
        search = (f"{tu.get('evaluations', '-')}, {tu['elapsed_s'] / 60:.1f}" if _num(tu.get("elapsed_s"))
                  else "-")
        lines.append(f"| {name} | {f4(r.get('no_aa_error'))} | {_et(r.get('dorn'))} | {_et(r.get('best_1x'))} | "
                     f"{_et(r.get('best_2x'))} | {_et(r.get('best_4x'))} | {spp} | {sp} | {eq} | {c} | {search} |")
    return "\n".join(lines)


def timing_table(rows: Sequence[dict]) -> str:
    lines = ["| configuration | Dorn: baseline / in the search | Gaussian: baseline / in the search |", "|---|---|---|"]
    n = 0
    for r in rows:
        tc = r.get("timing_check") or {}
        if not tc:
            continue
        n += 1
        cell = {k: (f"{v['baseline']:.2f}x / {v['search']:.2f}x (ratio {v['ratio']:.2f})" if v else "-")
                for k, v in ((k, tc.get(k)) for k in ("dorn", "gaussian"))}
        lines.append(f"| `{r['name']}` | {cell['dorn']} | {cell['gaussian']} |")
    return "\n".join(lines) if n else ""


def _ratio(a: Any, b: Any) -> float | None:
    return a / b if _num(a) and _num(b) and b != 0 else None


def medians(rows: Sequence[dict]) -> dict:
    """Medians over the given (planar) rows of the headline measures; each entry (median, n)."""
    ok = [r for r in rows if r.get("status") == "ok"]

    def med(vals):
        v = [x for x in vals if _num(x)]
        return (statistics.median(v), len(v)) if v else (None, 0)

    def err(r, k):
        return (r.get(k) or {}).get("error")

    return {
        "no AA error": med(r.get("no_aa_error") for r in ok),
        "Dorn error": med(err(r, "dorn") for r in ok),
        "Dorn time (x plain)": med((r.get("dorn") or {}).get("time") for r in ok),
        "best error at <= 1x": med(err(r, "best_1x") for r in ok),
        "best error at <= 2x": med(err(r, "best_2x") for r in ok),
        "best error at <= 4x": med(err(r, "best_4x") for r in ok),
        "Dorn error / no AA": med(_ratio(err(r, "dorn"), r.get("no_aa_error")) for r in ok),
        "best at <= 2x / no AA": med(_ratio(err(r, "best_2x"), r.get("no_aa_error")) for r in ok),
        "best at <= 4x / no AA": med(_ratio(err(r, "best_4x"), r.get("no_aa_error")) for r in ok),
        "supersampling at 2x time / no AA": med(_ratio(r.get("ss_error_at_2x"), r.get("no_aa_error")) for r in ok),
        "equal-error speed-up vs supersampling": med((r.get("equal_error") or {}).get("speedup") for r in ok),
        "ours / Dorn at Dorn's time": med((r.get("equal_time") or {}).get("ratio") for r in ok),
        "compile time of the chosen program (s)": med((r.get("chosen") or {}).get("compile_s") for r in ok),
        "kernel ops of the chosen program": med((r.get("chosen") or {}).get("ops") for r in ok),
    }


#: how each median is printed (errors with 4 decimals, ratios with 2, counts as integers)
_MEDIAN_FORMAT = {"no AA error": f4, "Dorn error": f4, "best error at <= 1x": f4, "best error at <= 2x": f4,
                  "best error at <= 4x": f4, "kernel ops of the chosen program": lambda v: f"{v:.0f}",
                  "compile time of the chosen program (s)": lambda v: "cached" if v < CACHED_S else g2(v)}


def medians_table(med: dict) -> str:
    lines = ["| measure | median | configurations |", "|---|---|---|"]
    for k, (v, n) in med.items():
        s = "-" if v is None else _MEDIAN_FORMAT.get(k, lambda x: f"{x:.2f}")(v)
        lines.append(f"| {k} | {s} | {n} |")
    return "\n".join(lines)


def paper_table(rows: Sequence[dict]) -> str:
    by = {r["name"]: r for r in rows if r.get("status") == "ok"}
    lines = ["| configuration | numbers from | no AA | Dorn | method (at time) | supersampling at 2x | "
             "method / no AA | Dorn / no AA |", "|" + "---|" * 8]
    for name, p in PAPER_NUMBERS.items():
        t = p["time"]
        ss = "-" if p["ss"] is None else f"{p['ss']:.3f}"
        lines.append(f"| `{name}` | **quoted**: {p['source']} | {p['no_aa']:.3f} | {p['dorn']:.3f} | "
                     f"{p['method']:.3f} (<= {t:g}x) | {ss} | "
                     f"{p['method'] / p['no_aa']:.2f} | {p['dorn'] / p['no_aa']:.2f} |")
        r = by.get(name)
        if r is None:
            lines.append(f"| `{name}` | measured here | not run | | | | | |")
            continue
        best = r.get(f"best_{int(t)}x")
        na = r.get("no_aa_error")
        d = r.get("dorn") or {}
        lines.append(f"| `{name}` | **measured here** | {f4(na)} | {_et(d or None)} | {_et(best)} | "
                     f"{f4(r.get('ss_error_at_2x'))} | {f2(_ratio((best or {}).get('error'), na))} | "
                     f"{f2(_ratio(d.get('error'), na))} |")
    return "\n".join(lines)


def reference_table(rows: Sequence[dict]) -> str:
    by = {r["name"]: r for r in rows if r.get("status") == "ok"}
    lines = ["| configuration | numbers from | Gaussian everywhere | Dorn everywhere | SS 8 spp | SS 16 spp | SS 32 spp |",
             "|" + "---|" * 7]

    def q(x):
        return f"{x[0]:.2f} @ {x[1]:g}x"

    for name, ref in REFERENCE_IMPL.items():
        lines.append(f"| `{name}` | **quoted**: reference implementation (PAPER.md) | {q(ref['gaussian'])} | "
                     f"{q(ref['dorn'])} | " + " | ".join(q(ref["ss"][n]) for n in (8, 16, 32)) + " |")
        r = by.get(name)
        if r is None:
            lines.append(f"| `{name}` | measured here | not run | | | | |")
            continue
        na = r.get("no_aa_error")

        def m(p):
            if not p or not _num(p.get("error")):
                return "-"
            return f"{_ratio(p['error'], na):.2f} @ {p['time']:.2g}x"

        ss = {p["spp"]: p for p in r.get("supersampling", [])}
        lines.append(f"| `{name}` | **measured here** | {m(r.get('gaussian'))} | {m(r.get('dorn'))} | "
                     + " | ".join(m(ss.get(n)) for n in (8, 16, 32)) + " |")
    return "\n".join(lines)


def transfer_table(trows: Sequence[dict]) -> str:
    lines = ["| shader | tuned on -> rendered on | transferred: best <= 2x | direct tuning on the target: best <= 2x "
             "| transferred / direct | transferred: best <= 4x | direct: best <= 4x | source's own best <= 2x |",
             "|" + "---|" * 8]
    for t in sorted(trows, key=lambda t: (t.get("shader", ""), t.get("from", ""), t.get("to", ""))):
        if t.get("status") != "ok":
            lines.append(f"| {t.get('shader')} | {t.get('from')} -> {t.get('to')} | failed: {t.get('message')} |" + " |" * 5)
            continue
        tr, di = t.get("transferred", {}), t.get("direct", {})
        ratio = _ratio((tr.get("2x") or {}).get("error"), (di.get("2x") or {}).get("error"))
        lines.append(f"| {t['shader']} | {t['from']} -> {t['to']} | {_et(tr.get('2x'))} | {_et(di.get('2x'))} | "
                     f"{f2(ratio)} | {_et(tr.get('4x'))} | {_et(di.get('4x'))} | {_et(t.get('source', {}).get('2x'))} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# charts
# ---------------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def errors_chart(rows: Sequence[dict], path: Path) -> Path | None:
    """Grouped bars per configuration: no AA, Dorn, best <= 1x / 2x / 4x, SS at 2x (log y)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    import numpy as np
    plt = _plt()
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
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def ratios_chart(rows: Sequence[dict], path: Path) -> Path | None:
    """Two panels: equal-error speed-up vs supersampling; equal-time error ratio vs Dorn."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return None
    import numpy as np
    plt = _plt()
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
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def transfer_chart(trows: Sequence[dict], path: Path) -> Path | None:
    ok = [t for t in trows if t.get("status") == "ok"]
    if not ok:
        return None
    import numpy as np
    plt = _plt()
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
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


def montage(pngs: Sequence[tuple[str, Path]], path: Path, columns: int = 2, width: float = 5.5) -> Path | None:
    """Existing PNGs (label, file) side by side in one figure."""
    pngs = [(lab, p) for lab, p in pngs if Path(p).exists()]
    if not pngs:
        return None
    import matplotlib.image as mpimg
    plt = _plt()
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
    fig.savefig(path)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------------------------
# the document
# ---------------------------------------------------------------------------------------
def _rel_path(target: Path, start: Path) -> str:
    return os.path.relpath(Path(target).resolve(), Path(start).resolve()).replace(os.sep, "/")


def _shown(path: Path) -> str:
    """A path as the reader should type it: relative to the repository, else absolute."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(ROOT.resolve()))
    except ValueError:
        return str(p)


def _cmd_results(results: Path) -> str:
    default = RESULTS / "experiments"
    return "" if Path(results).resolve() == default.resolve() else f" --results {_shown(results)}"


def build(results: Path = RESULTS / "experiments", docs: Path = ROOT / "docs",
          out: Path | None = None, stability: Path | None = RESULTS / "stability",
          flicker: Path | None = RESULTS / "flicker", max_montage: int = 12) -> Path:
    """Write ``out`` (default ``docs/RESULTS.md``) and its charts; returns its path."""
    docs = Path(docs)
    docs.mkdir(parents=True, exist_ok=True)
    out = Path(out) if out else docs / "RESULTS.md"
    data = load_results(results)
    meta, rows, trows = data["meta"], data["rows"], data["transfer"]
    now = _dt.datetime.now().isoformat(timespec="seconds")
    L: list[str] = []
    L.append("# Results\n")
    L.append(f"Generated by `python -m tuning report{_cmd_results(results)}` on {now} from "
             f"`{_shown(results)}`. Every number below is read from the result files (measured); "
             "numbers **quoted** from the paper or from PAPER.md are labelled as such.\n")
    settings = meta.get("settings") or (rows[0].get("settings") if rows else {})
    used = {json.dumps(r.get("settings"), sort_keys=True) for r in rows if r.get("status") == "ok"}
    if len(used) == 1:
        settings = {**settings, **json.loads(next(iter(used)))}
    if rows:
        label, mini = protocol_label(settings)
        m = meta.get("machine", {})
        L.append("## The run\n")
        if mini:
            L.append(f"> **Miniature run.** {label}. Such a run checks the pipeline end to end; its numbers are "
                     "not comparable with the paper's.\n")
        else:
            L.append(f"> Protocol: {label}.\n")
        L.append(f"- settings: image {settings.get('width')} x {settings.get('height')} px, population "
                 f"{settings.get('population')} x {settings.get('generations')} generations, ground truth "
                 f"{settings.get('gt_spp')} spp, time measure `{settings.get('time_measure')}`"
                 + (" (relative kernel op count, not wall time)" if settings.get("time_measure") == "ops" else
                    " (warm 1-spp render time / plain render time, interleaved)")
                 + f", seed {settings.get('seed')}")
        L.append(f"- machine: {m.get('cpu') or m.get('machine', '?')}, {m.get('cores', '?')} cores; "
                 f"{m.get('platform', '')}; Mitsuba {m.get('mitsuba', '?')}, Dr.Jit {m.get('drjit', '?')}")
        searched = sum((r.get("tuning") or {}).get("elapsed_s") or 0.0 for r in rows)
        based = sum((r.get("tuning") or {}).get("baselines_s") or 0.0 for r in rows)
        moved = sum(t.get("wall_s") or 0.0 for t in trows)
        L.append(f"- grid first started {meta.get('first_started') or meta.get('started', '?')}, last finished "
                 f"{meta.get('finished') or 'not finished'}; time spent: genetic search {searched / 60:.1f} min, "
                 f"baselines {based / 60:.1f} min, geometry transfers {moved / 60:.1f} min (ground truths, "
                 "images and charts not counted)")
        if len(used) > 1:
            L.append("- the configurations were tuned with different settings (an extended run): "
                     + "; ".join(f"`{u}`" for u in sorted(used)) + ". Each row's own settings are in its summary.json")
        cmds = meta.get("commands") or [meta.get("command", "python -m tuning experiments")]
        L.append("- regenerate: " + ", ".join(f"`{c}`" for c in cmds) + " (into the same folder), then "
                 f"`python -m tuning report{_cmd_results(results)}`\n")
        n_ok = sum(r.get("status") == "ok" for r in rows)
        L.append(f"{n_ok} of {len(rows)} configurations finished"
                 + (f"; failed: {', '.join(r['name'] for r in rows if r.get('status') != 'ok')}" if n_ok < len(rows) else "")
                 + ".\n")
        L.append("## Summary table\n")
        L.append("Errors: RMS over pixels and channels of clamp01(image) - clamp01(ground truth). Times: relative "
                 "to the plain (aliased) shader's 1-spp render. `best <= kx`: the tuned frontier's lowest error "
                 "among programs within k times the plain time (`-`: none that fast). Equal-error speed-up: "
                 "the supersampling sample count whose error equals the tuned `best <= 2x` (log-log "
                 "interpolation of the measured 1..64 spp curve; past 64 spp extrapolated along its last "
                 "segment, time proportional to spp), and that supersampling time divided by ours. The chosen "
                 "program is the frontier's best at <= 2x (else the fastest); its compile time is Dr.Jit "
                 f"codegen + LLVM, `cached` (under {CACHED_S:g} s) when the kernel came from Dr.Jit's on-disk "
                 "kernel cache (an earlier run compiled it).\n")
        L.append(summary_table(rows) + "\n")
        tc = timing_table(rows)
        if tc:
            L.append("Timing noise: the same program timed twice in one run -- Dorn and the adaptive Gaussian "
                     "everywhere as baselines, and again as the all-same individuals of the search's first "
                     "generation (relative time; the ratio shows how far two measurements of one program "
                     "disagree on this machine):\n")
            L.append(tc + "\n")
        L.append(f"Each row: `python -m tuning experiments ... --only <shader> --geometries <geometry> "
                 f"--parallax <parallax>` with the settings above; the tuner's own outputs (frontier.json, "
                 f"chart.png, images.png, choices/) are in `{_shown(results)}/runs/<configuration>/`.\n")
        planar = [r for r in rows if r.get("config", {}).get("geometry") == "plane"]
        L.append("## Medians over the planar configurations\n")
        n_planar = sum(r.get("status") == "ok" for r in planar)
        L.append(f"{n_planar} of the paper's {PLANAR_CONFIGS} planar configurations (7 shaders x 3 parallax "
                 "mappings) are in this run" + (" -- medians over so few are not the paper's medians." if n_planar < PLANAR_CONFIGS else ".") + "\n")
        L.append(medians_table(medians(planar)) + "\n")
        L.append("## Side by side with the paper\n")
        L.append("Rows marked **quoted** are the paper's published numbers (PAPER.md, \"Headline figures\"); "
                 "rows marked **measured here** come from this run (at its own image size and budget). The "
                 "error ratios to no AA are the more comparable columns when the protocol differs.\n")
        L.append(paper_table(rows) + "\n")
        L.append("The reference implementation of the paper, as measured by the project on a 2-core machine "
                 "(**quoted** from PAPER.md; error / no-AA error @ relative time), next to the same uniform "
                 "programs measured here:\n")
        L.append(reference_table(rows) + "\n")
        img1 = errors_chart(rows, docs / "results_errors.png")
        img2 = ratios_chart(rows, docs / "results_ratios.png")
        L.append("## Charts\n")
        for img in (img1, img2):
            if img:
                L.append(f"![{img.stem}]({_rel_path(img, out.parent)})\n")
        ok = [r for r in rows if r.get("status") == "ok"]
        charts = [(r["name"], Path(r["_folder"]) / "chart.png") for r in ok[:max_montage]]
        m1 = montage(charts, docs / "results_charts.png", columns=2)
        if m1:
            L.append("Time-error charts of the tuned configurations (the tuner's `chart.png`; supplement Fig. 7)"
                     + (f", the first {max_montage}" if len(ok) > max_montage else "") + ":\n")
            L.append(f"![time-error charts]({_rel_path(m1, out.parent)})\n")
        ims = [(r["name"], Path(r["_folder"]) / "images.png") for r in ok[:max_montage]]
        m2 = montage(ims, docs / "results_images.png", columns=1, width=9.0)
        if m2:
            L.append("Image grids (ground truth, no AA, the tuned program at <= 2x, Dorn, supersampling at "
                     "the closest time; inset: per-pixel error):\n")
            L.append(f"![image grids]({_rel_path(m2, out.parent)})\n")
        L.append("## Geometry transfer\n")
        if trows:
            L.append("The frontier tuned on one geometry, re-rendered on another, next to tuning on that "
                     "geometry directly (supplement Fig. 9). Error @ time.\n")
            L.append(transfer_table(trows) + "\n")
            t = transfer_chart(trows, docs / "results_transfer.png")
            if t:
                L.append(f"![geometry transfer]({_rel_path(t, out.parent)})\n")
        else:
            L.append("No transfer in this run (it needs one shader tuned without parallax on two geometries, "
                     "one of them plane, sphere or saddle).\n")
    else:
        L.append(f"No experiment results in `{_shown(results)}`: run `python -m tuning experiments --short` "
                 "(or a miniature: `--only bricks --geometries plane --width 48 --height 32 --population 4 "
                 "--generations 1`).\n")
    L += _stability_section(stability, docs, out)
    L += _flicker_section(flicker, docs, out)
    out.write_text("\n".join(L).rstrip() + "\n")
    return out


def _stability_section(folder: Path | None, docs: Path, out: Path) -> list[str]:
    L = ["## Where the rules fail: numerical stability\n"]
    data = _load(Path(folder) / "stability.json") if folder else None
    if not data:
        L.append("Not run: `python -m tuning.stability` writes `docs/stability_*.png` and "
                 "`results/stability/stability.json`.\n")
        return L
    from .stability import summary_markdown, table_markdown
    L.append(f"Measured {data.get('date')} on {data.get('machine')}; regenerate with `{data.get('command')}`. "
             f"Each program's smoothed mean under every rule against its float64 numerical Gaussian "
             f"convolution, sigma from 0 to 1e3; error absolute for bounded programs, relative "
             f"(/ max(|reference|, 1)) for unbounded ones, RMS over the program's test points; mc with "
             f"{data.get('mc_samples')} samples, noise from {data.get('replicas')} independent draws. A rule "
             f"*breaks* where the error passes {data.get('tolerance')}. Box and tent are compared with the "
             "Gaussian convolution too: their charts show the kernels' own mismatch, which is the floor of "
             "their error.\n")
    L.append("First sigma (in units of the program's feature size) where each rule breaks, and how:\n")
    L.append(table_markdown(data["programs"]) + "\n")
    from mi_bandlimit.smooth import BIG
    n_nan = sum(len(r.get("breakdown", {}).get("nan_sigmas", [])) for d in data["programs"]
                for r in d["rules"].values())
    n_all = sum(len(d["sigmas"]) * len(d["rules"]) for d in data["programs"])
    L.append("What the engine does at these features (mi_bandlimit/smooth.py): it returns the plain op where "
             "every operand is exact; limits sigma to half the distance to a singularity (1/x, sqrt, tan, "
             "negative and fractional powers; paper section 4.4) -- which is why every rule, by design, "
             "stops following the true convolution of a pole or of sqrt once sigma passes that distance; "
             f"clamps means into the op's range, saturates |mean| at {BIG:g} and the variance at {BIG * BIG:g} "
             "(pow(x, 50) past the saturation), and replaces a NaN mean by the plain value. Measured here: "
             f"non-finite output (or a negative variance) at {n_nan} of {n_all} (program, rule, sigma) "
             "points.\n")
    prefix = _rel_path(docs, out.parent)
    prefix = "" if prefix == "." else prefix + "/"
    L.append(summary_markdown(data["programs"], image_prefix=prefix))
    return L


def _flicker_section(folder: Path | None, docs: Path, out: Path) -> list[str]:
    L = ["## Temporal flicker\n"]
    data = _load(Path(folder) / "flicker.json") if folder else None
    if not data:
        L.append("Not run: `python -m tuning.flicker` writes `docs/flicker.png` and `results/flicker/flicker.json`.\n")
        return L
    from .flicker import table_markdown as ftable
    L.append(f"Measured {data.get('date')} on {data.get('machine')}; regenerate with `{data.get('command')}`. "
             f"{data.get('frames')} frames, time step {g2(data.get('dt'))}, {data.get('width')} x {data.get('height')} "
             f"px, ground truth {data.get('gt_spp')} spp per frame. Flicker: RMS over pixels, channels and "
             "consecutive frame pairs of the frame-to-frame difference; the ground truth's own flicker is the "
             "true motion. Excess: RMS of (method's frame difference - ground truth's frame difference), the "
             "flicker that is not motion. Error: mean over frames of the RMS error vs that frame's truth. Time: wall "
             "time of one frame's render (mi.render, not frozen: it includes tracing the texture).\n")
    L.append(ftable(data) + "\n")
    png = Path(docs) / "flicker.png"
    if png.exists():
        L.append(f"![flicker]({_rel_path(png, out.parent)})\n")
    return L


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m tuning report", description=(
        "Rebuild docs/RESULTS.md from results/. (With a folder, `python -m tuning report "
        "results/<run>` instead redraws one tuning run's frontier.json, charts and images.)"))
    ap.add_argument("--results", default=str(RESULTS / "experiments"), help="experiments folder")
    ap.add_argument("--stability", default=str(RESULTS / "stability"), help="folder of stability.json")
    ap.add_argument("--flicker", default=str(RESULTS / "flicker"), help="folder of flicker.json")
    ap.add_argument("--docs", default=str(ROOT / "docs"), help="folder for the charts")
    ap.add_argument("--out", default=None, help="the markdown file (default <docs>/RESULTS.md)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    res = Path(args.results)
    if not res.exists():
        print(f"note: {res} does not exist; the report will say so", file=sys.stderr)
    path = build(res, Path(args.docs), Path(args.out) if args.out else None, Path(args.stability), Path(args.flicker))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
