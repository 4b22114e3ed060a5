"""The paper's three claims and the run's three targets, checked in words from the summary rows.

Claims (Yang & Barnes 2018, abstract and sec. 7; quoted in docs/protocol.md): the method is
"frequently an order of magnitude faster than supersampling for comparable error", it
"typically has significantly less error than Dorn et al.", and the bricks figure (no AA
0.117, Dorn 0.095 at ~1x, the method 0.021 at ~2x, supersampling 0.072 at ~2x).

Targets (medians over the 21 planar configurations): equal-error speed-up over supersampling
>= 10x; best error at <= 2x time <= 0.25x no AA; our error at dorn2015's time <= 0.3x its error.
Every sentence is generated from the numbers; a verdict is only as good as the rows present.
"""

from __future__ import annotations

import statistics
from typing import Sequence

from .report_tables import PAPER_NUMBERS, PLANAR_CONFIGS, _num, _ratio, f2, f4

#: (name, what, target, direction): direction "min" means the measure must reach at least the target
TARGETS = (("speed-up", "median equal-error speed-up over supersampling (tuned best at <= 2x)", 10.0, "min"),
           ("error at 2x", "median best error at <= 2x time / no-AA error", 0.25, "max"),
           ("vs dorn2015", "median (our best error at <= dorn2015's time) / dorn2015's error", 0.3, "max"))


def _speedups(rows: Sequence[dict]) -> list[tuple[str, float, str]]:
    out = []
    for r in rows:
        ee = r.get("equal_error") or {}
        if _num(ee.get("speedup")):
            out.append((r["name"], ee["speedup"], ee.get("mark") or ""))
    return out


def _ratios(rows: Sequence[dict], get) -> list[tuple[str, float]]:
    return [(r["name"], v) for r in rows if _num(v := get(r))]


def measures(rows: Sequence[dict]) -> dict[str, list[tuple]]:
    """Per target, the (configuration, value, ...) of every planar row that has it."""
    ok = [r for r in rows if r.get("status") == "ok"]
    return {
        "speed-up": _speedups(ok),
        "error at 2x": _ratios(ok, lambda r: _ratio((r.get("best_2x") or {}).get("error"), r.get("no_aa_error"))),
        "vs dorn2015": _ratios(ok, lambda r: (r.get("equal_time_2015") or {}).get("ratio")),
    }


def _worst(vals: Sequence[tuple], direction: str, n: int = 3) -> str:
    order = sorted(vals, key=lambda v: v[1], reverse=(direction == "max"))[:n]
    return ", ".join(f"`{v[0]}` {v[1]:.2f}" for v in order)


def targets_lines(planar: Sequence[dict]) -> list[str]:
    """One line per target: the median, PASS or MISS, by how much, the worst configurations."""
    m = measures(planar)
    lines = ["| target | median | configurations | verdict | worst three |", "|---|---|---|---|---|"]
    for key, what, target, direction in TARGETS:
        vals = m[key]
        if not vals:
            lines.append(f"| {what} {'>=' if direction == 'min' else '<='} {target:g} | - | 0 of {PLANAR_CONFIGS} | "
                         "not measured | - |")
            continue
        med = statistics.median(v[1] for v in vals)
        ok = med >= target if direction == "min" else med <= target
        factor = target / med if direction == "min" else med / target
        bound = ""
        if key == "speed-up" and sum(v[2] == ">=" for v in vals) * 2 >= len(vals):
            bound = " (half or more are lower bounds: the median is one too)"
        verdict = "PASS" if ok else f"MISS by {factor:.2f}x"
        lines.append(f"| {what} {'>=' if direction == 'min' else '<='} {target:g} | {med:.2f}{bound} | "
                     f"{len(vals)} of {PLANAR_CONFIGS} | {verdict} | {_worst(vals, direction)} |")
    return lines


def claims_lines(rows: Sequence[dict], planar: Sequence[dict]) -> list[str]:
    """The paper's three claims, each with the numbers of this run and a verdict."""
    m = measures(planar)
    out = []
    sp = m["speed-up"]
    if sp:
        ten = [v for v in sp if v[1] >= 10]
        bounds = sum(v[2] == ">=" for v in ten)
        med = statistics.median(v[1] for v in sp)
        verdict = ("confirmed" if len(ten) * 2 >= len(sp) else "partly confirmed" if ten else "not confirmed")
        out.append(f"- *\"Frequently an order of magnitude faster than supersampling for comparable error\"*: "
                   f"**{verdict}** here. The tuned best program at <= 2x time is at least 10x faster than "
                   f"supersampling of equal error in {len(ten)} of {len(sp)} planar configurations"
                   + (f" ({bounds} of them lower bounds: better than 64 spp)" if bounds else "")
                   + f"; median speed-up {med:.2f}x.")
    else:
        out.append("- *\"Frequently an order of magnitude faster than supersampling\"*: not measured (no planar "
                   "configuration with a program within 2x time).")
    d = m["vs dorn2015"]
    if d:
        better = [v for v in d if v[1] < 1.0]
        half = [v for v in d if v[1] <= 0.5]
        med = statistics.median(v[1] for v in d)
        verdict = ("confirmed" if len(half) * 2 >= len(d) else "partly confirmed" if len(better) * 2 >= len(d)
                   else "not confirmed")
        out.append(f"- *\"Typically significantly less error than Dorn et al.\"* (Dorn et al. 2015 as published, "
                   f"`dorn2015`, at equal time): **{verdict}** here. Our best error within dorn2015's time is "
                   f"below its error in {len(better)} of {len(d)} planar configurations and at most half of it in "
                   f"{len(half)}; median ratio {med:.2f}.")
    else:
        out.append("- *\"Typically significantly less error than Dorn et al.\"*: not measured (no dorn2015 "
                   "baseline, or no tuned program within its time).")
    out.append(_bricks_line(rows))
    return out


def _bricks_line(rows: Sequence[dict]) -> str:
    p = PAPER_NUMBERS["bricks-plane-none"]
    r = next((r for r in rows if r.get("name") == "bricks-plane-none" and r.get("status") == "ok"), None)
    head = (f"- *The bricks figure* (paper: no AA {p['no_aa']:.3f}, Dorn {p['dorn']:.3f} at ~1x, the method "
            f"{p['method']:.3f} at ~2x, supersampling {p['ss']:.3f} at ~2x; method / no AA "
            f"{p['method'] / p['no_aa']:.2f}, supersampling / no AA {p['ss'] / p['no_aa']:.2f})")
    if r is None:
        return head + ": `bricks-plane-none` is not in this run."
    na = r.get("no_aa_error")
    best = (r.get("best_2x") or {}).get("error")
    ss = r.get("ss_error_at_2x")
    d15 = (r.get("dorn2015") or {}).get("error")
    if not (_num(na) and _num(best)):
        return head + ": measured here, but no tuned program within 2x time."
    ordered = _num(ss) and _num(d15) and best < ss and best < d15 and d15 < na
    verdict = "confirmed" if ordered and best / na <= 2 * p["method"] / p["no_aa"] else (
        "partly confirmed" if _num(ss) and best < ss else "not confirmed")
    return (head + f": **{verdict}** here: no AA {f4(na)}, dorn2015 {f4(d15)} at "
            f"{f2((r.get('dorn2015') or {}).get('time'), 'x')}, tuned {f4(best)} at "
            f"{f2((r.get('best_2x') or {}).get('time'), 'x')}, supersampling at 2x {f4(ss)}; tuned / no AA "
            f"{f2(_ratio(best, na))}, supersampling / no AA {f2(_ratio(ss, na))}.")


def _ss_error(r: dict, spp: int):
    return next((s.get("error") for s in r.get("supersampling") or () if s.get("spp") == spp), None)


def why_lines(planar: Sequence[dict]) -> list[str]:
    """Where the targets are met and missed: the three measures and the all-gaussian program's
    rule / footprint error (relative to 16-spp supersampling's error), median per parallax mapping."""
    ok = [r for r in planar if r.get("status") == "ok"]
    if not ok:
        return []
    m = measures(ok)
    lines = ["| mapping | configurations | speed-up | best at <= 2x / no AA | ours / dorn2015 | all-gaussian error / "
             "SS 16 | its rule error / SS 16 | its footprint error / SS 16 | all-gaussian time |",
             "|---|---|---|---|---|---|---|---|---|"]
    mappings = sorted({r.get("config", {}).get("parallax", "none") for r in ok}, key=lambda p: (p != "none", p))
    for mapping in mappings:
        names = {r["name"] for r in ok if r.get("config", {}).get("parallax", "none") == mapping}
        rows = [r for r in ok if r["name"] in names]

        def med(vals):
            vals = [v for v in vals if _num(v)]
            return f2(statistics.median(vals)) if vals else "-"
        per = {k: med(v[1] for v in m[k] if v[0] in names) for k in m}
        ss16 = {r["name"]: _ss_error(r, 16) for r in rows}
        split = [(r.get("split") or {}) for r in rows]
        lines.append(f"| {mapping} | {len(rows)} | {per['speed-up']} | {per['error at 2x']} | {per['vs dorn2015']} | "
                     f"{med(_ratio((r.get('gaussian') or {}).get('error'), ss16[r['name']]) for r in rows)} | "
                     f"{med(_ratio(s.get('rule_error'), ss16[r['name']]) for r, s in zip(rows, split))} | "
                     f"{med(_ratio(s.get('footprint_error'), ss16[r['name']]) for r, s in zip(rows, split))} | "
                     f"{med((r.get('gaussian') or {}).get('time') for r in rows)}x |")
    return lines
