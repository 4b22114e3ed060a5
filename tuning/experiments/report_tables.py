"""The tables of docs/RESULTS.md, and the published numbers they are set against.

Every table is a function of the summary rows (:mod:`.summary`) and returns markdown. The
paper's numbers and its reference implementation's are quoted from docs/protocol.md (with
their sources there); nothing else here is typed in.
"""

from __future__ import annotations

import math
import statistics
from typing import Any, Sequence

#: The paper's published numbers (docs/protocol.md, "Published numbers"): quoted, never measured here.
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
#: The paper's reference implementation measured on a 2-core machine (docs/protocol.md):
#: error / no-AA error @ relative time.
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
#: short tuning on the curved geometries (the paper tunes its 21 planar configurations fully)
PAPER_CURVED = (10, 5)
PLANAR_CONFIGS = 21
CACHED_S = 0.01           # a compile time below this means the kernel came from Dr.Jit's cache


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
    curved = s.get("curved")
    if curved and list(curved) != list(PAPER_CURVED):
        diffs.append(f"curved geometries {curved[0]} x {curved[1]} (protocol: {PAPER_CURVED[0]} x {PAPER_CURVED[1]})")
    mini = (s.get("width", 480) * s.get("height", 320) < 240 * 160) or s.get("population", 40) < 10
    return ("; ".join(diffs) if diffs else "the paper's protocol"), mini


# ---------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------
def _speedup(ee: dict | None) -> str:
    """An equal-error speed-up with its bound mark (``>=``: better than 64 spp)."""
    if not ee or not _num(ee.get("speedup")):
        return "-"
    return f"{ee.get('mark') or ''}{ee['speedup']:.2f}x"


def summary_table(rows: Sequence[dict]) -> str:
    head = ("| configuration | no AA | dorn2015 (time) | dorn (time) | all-gaussian (time) | best <= 1x | best <= 2x "
            "| best <= 4x | equal-error speed-up vs SS: tuned <= 2x; all-gaussian | ours / dorn2015 at its time "
            "| ours / dorn at its time | chosen program: compile s, ops (plain ops) | search: evaluations, minutes |")
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        name = f"`{r.get('name')}`"
        if r.get("status") != "ok":
            lines.append(f"| {name} | failed: {r.get('message', '?')} |" + " |" * 11)
            continue
        et, et15, ch = r.get("equal_time"), r.get("equal_time_2015"), r.get("chosen")
        sp = f"{_speedup(r.get('equal_error'))}; {_speedup(r.get('gaussian_equal_error'))}"
        eq = "-" if not et or not _num(et.get("ratio")) else f"{et['ratio']:.2f}"
        eq15 = "-" if not et15 or not _num(et15.get("ratio")) else f"{et15['ratio']:.2f}"
        cs = (ch or {}).get("compile_s")
        cs = "cached" if _num(cs) and cs < CACHED_S else g2(cs, " s")
        c = "-" if not ch else f"{cs}, {ch.get('ops', '-')} ({r.get('plain_ops', '-')})"
        tu = r.get("tuning") or {}
        search = (f"{tu.get('evaluations', '-')}, {tu['elapsed_s'] / 60:.1f}" if _num(tu.get("elapsed_s"))
                  else "-")
        lines.append(f"| {name} | {f4(r.get('no_aa_error'))} | {_et(r.get('dorn2015'))} | {_et(r.get('dorn'))} | "
                     f"{_et(r.get('gaussian'))} | {_et(r.get('best_1x'))} | {_et(r.get('best_2x'))} | "
                     f"{_et(r.get('best_4x'))} | {sp} | {eq15} | {eq} | {c} | {search} |")
    return "\n".join(lines)


SS_COUNTS = (1, 2, 4, 8, 16, 32, 64)


def ss_table(rows: Sequence[dict]) -> str:
    """The supersampling curve per configuration: error @ time at 1..64 spp."""
    lines = ["| configuration | " + " | ".join(f"{n} spp" for n in SS_COUNTS) + " |", "|" + "---|" * (1 + len(SS_COUNTS))]
    for r in rows:
        if r.get("status") != "ok":
            continue
        by = {p["spp"]: p for p in r.get("supersampling", [])}
        lines.append(f"| `{r['name']}` | " + " | ".join(_et(by.get(n)) for n in SS_COUNTS) + " |")
    return "\n".join(lines)


def split_table(rows: Sequence[dict]) -> str:
    """All-gaussian's error split (rule error, footprint error; docs/protocol.md), where measured."""
    lines = ["| configuration | all-gaussian error | rule error | footprint error | rule / footprint "
             "| reference noise (samples) |", "|" + "---|" * 6]
    n = 0
    for r in rows:
        sp = r.get("split") if r.get("status") == "ok" else None
        if not sp:
            continue
        n += 1
        lines.append(f"| `{r['name']}` | {f4(sp.get('error'))} | {f4(sp.get('rule_error'))} | "
                     f"{f4(sp.get('footprint_error'))} | {f2(_ratio(sp.get('rule_error'), sp.get('footprint_error')))} | "
                     f"{f4(sp.get('noise'))} ({sp.get('samples')}) |")
    return "\n".join(lines) if n else ""


def cost_table(rows: Sequence[dict]) -> str:
    """What each configuration cost and where it ran."""
    lines = ["| configuration | budget | wall (min) | search (min) | baselines (min) | evaluations | compile (s, "
             "all programs) | commit | machine |", "|" + "---|" * 9]
    for r in rows:
        if r.get("status") != "ok":
            continue
        tu, run, st = r.get("tuning") or {}, r.get("run") or {}, r.get("settings") or {}

        def minutes(x):
            return f2(x / 60 if _num(x) else None)

        commit = run.get("commit")
        machine = f"{run.get('host', '?')} ({run.get('cpu', '?')}, {run.get('cores', '?')} cores)" if run else "-"
        lines.append(f"| `{r['name']}` | {st.get('population')} x {st.get('generations')} | {minutes(r.get('wall_s'))} | "
                     f"{minutes(tu.get('elapsed_s'))} | {minutes(tu.get('baselines_s'))} | {tu.get('evaluations', '-')} | "
                     f"{g2(tu.get('compile_s'))} | {('`' + commit[:12] + ('+dirty' if commit.endswith('+dirty') else '') + '`') if commit else '-'} | "
                     f"{machine} |")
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
        "dorn2015 error": med(err(r, "dorn2015") for r in ok),
        "dorn2015 time (x plain)": med((r.get("dorn2015") or {}).get("time") for r in ok),
        "all-gaussian error": med(err(r, "gaussian") for r in ok),
        "all-gaussian time (x plain)": med((r.get("gaussian") or {}).get("time") for r in ok),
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
        "all-gaussian equal-error speed-up": med((r.get("gaussian_equal_error") or {}).get("speedup") for r in ok),
        "ours / dorn2015 at dorn2015's time": med((r.get("equal_time_2015") or {}).get("ratio") for r in ok),
        "ours / Dorn at Dorn's time": med((r.get("equal_time") or {}).get("ratio") for r in ok),
        "rule error of all-gaussian": med((r.get("split") or {}).get("rule_error") for r in ok),
        "footprint error of all-gaussian": med((r.get("split") or {}).get("footprint_error") for r in ok),
        "compile time of the chosen program (s)": med((r.get("chosen") or {}).get("compile_s") for r in ok),
        "kernel ops of the chosen program": med((r.get("chosen") or {}).get("ops") for r in ok),
    }


#: how each median is printed (errors with 4 decimals, ratios with 2, counts as integers)
_MEDIAN_FORMAT = {"no AA error": f4, "Dorn error": f4, "dorn2015 error": f4, "all-gaussian error": f4,
                  "rule error of all-gaussian": f4, "footprint error of all-gaussian": f4, "best error at <= 1x": f4, "best error at <= 2x": f4,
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
        lines.append(f"| `{name}` | **quoted**: reference implementation (docs/protocol.md) | {q(ref['gaussian'])} | "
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
