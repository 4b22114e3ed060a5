"""The scene targets of the accuracy work, checked on protocol outputs (docs/scenes.md).

    python -m mi_bandlimit.scenes.targets docs/scenes/*.json

Each file is a ``python -m mi_bandlimit.protocol ... --json FILE`` output; its scene and
mapping come from the command it records. Per file one table (shader x no AA, all-gaussian,
SS 4 / 8 / 16, rule / footprint error, the footprint-exact reference's noise, all-gaussian's
time over no AA and kernel ops) with the
verdicts of the targets that apply to it:

* ``eyelevel``: every shader's all-gaussian error <= SS 4's;
* a parallax mapping: the median over shaders of the all-gaussian error <= the median of SS 8's;
* plane (no mapping), sphere, saddle, hyperboloid, eyelevel, lit: all-gaussian <= no AA, each;
* a ``package.module:function`` shader (the grazing sinusoid): footprint error <= SS 16's.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
from typing import Sequence

NEVER_WORSE = ("plane", "sphere", "saddle", "hyperboloid", "eyelevel", "lit")


def load(path: str) -> dict:
    """A protocol JSON output as ``{"scene", "parallax", "results"}`` (scene from its argv)."""
    with open(path) as f:
        data = json.load(f)
    argv = data.get("argv", [])
    scene = argv[argv.index("--scene") + 1] if "--scene" in argv[:-1] else "plane"
    scene = os.path.basename(scene)
    scene = scene[:-4] if scene.endswith(".xml") else scene
    return {"scene": scene, "parallax": data.get("parallax", "none"), "results": data["results"],
            "jittered": "--jittered" in argv}


def values(res: dict) -> dict:
    """no AA, all-gaussian, SS n and the split of one shader's protocol result (NaN if absent)."""
    nan = float("nan")
    rows = {r["method"]: r["error"] for r in res["rows"]}
    out = {"no AA": rows.get("no AA", nan), "all-gaussian": rows.get("all-gaussian", nan),
           "SS 4": nan, "SS 8": nan, "SS 16": nan}
    out.update({f"SS {s['spp']}": s["error"] for s in res["ss"]})
    gauss = next((r for r in res["rows"] if r["method"] == "all-gaussian"), {})
    out["time"], out["ops"] = gauss.get("time", nan), gauss.get("ops", 0)    # indicative on a loaded machine
    split = res.get("split") or {}
    out["rule"] = split.get("rule_error", nan)
    out["footprint"] = split.get("footprint_error", nan)
    out["noise"] = split.get("noise", nan)        # the footprint-exact reference's Monte Carlo noise
    return out


def _num(x: float) -> str:
    return "-" if x != x else f"{x:.4f}"          # NaN: not measured in that run


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def table(run: dict) -> list[str]:
    """Markdown lines of one run: the table, its medians and every applicable verdict."""
    scene, mapping = run["scene"], run["parallax"]
    rows = [(res["shader"], values(res)) for res in run["results"]]
    checks = []
    if scene == "eyelevel":
        checks.append(("<= SS 4", lambda v: v["all-gaussian"] <= v["SS 4"]))
    if scene in NEVER_WORSE and mapping == "none":
        checks.append(("<= no AA", lambda v: v["all-gaussian"] <= v["no AA"]))
    grazing = any(":" in s for s, _ in rows)
    if grazing:
        checks.append(("footprint <= SS 16", lambda v: v["footprint"] <= v["SS 16"]))
    cols = ["no AA", "all-gaussian", "SS 4", "SS 8", "SS 16", "rule", "footprint", "noise"]
    title = (scene + ("" if mapping == "none" else f", parallax {mapping}")
             + (", 1-spp methods jittered" if run.get("jittered") else ""))
    lines = [f"**{title}**", "",
             "| " + " | ".join(["shader", "no AA", "all-gaussian (x no AA)", "SS 4", "SS 8", "SS 16", "rule error",
                                "footprint error", "reference noise", "all-gaussian time, ops"]
                               + [c for c, _ in checks]) + " |",
             "|---" * (len(cols) + 2 + len(checks)) + "|"]
    for shader, v in rows:
        cells = [f"{v['no AA']:.4f}", f"{v['all-gaussian']:.4f} ({v['all-gaussian'] / v['no AA']:.2f}x)"]
        cells += [_num(v[c]) for c in cols[2:]] + [f"{v['time']:.2f}x, {v['ops']}"]
        cells += [_verdict(ok(v)) for _, ok in checks]
        lines.append(f"| {shader} | " + " | ".join(cells) + " |")
    med = {c: statistics.median(v[c] for _, v in rows) for c in cols}
    lines.append("| **median** | " + " | ".join(_num(med[c]) for c in cols) + " |" + " |" * (len(checks) + 1))
    lines.append("")
    for name, ok in checks:
        good = [s for s, v in rows if ok(v)]
        lines.append(f"- {name}: {len(good)} of {len(rows)} PASS"
                     + (f" (MISS: {', '.join(s for s, v in rows if not ok(v))})" if len(good) < len(rows) else ""))
    if mapping != "none":
        ratio = statistics.median(v["all-gaussian"] / v["SS 8"] for _, v in rows)
        lines.append(f"- median all-gaussian {med['all-gaussian']:.4f} vs median SS 8 {med['SS 8']:.4f} "
                     f"(median ratio {ratio:.2f}x; target <=): {_verdict(med['all-gaussian'] <= med['SS 8'])}")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    paths = list(sys.argv[1:] if argv is None else argv)
    if not paths:
        print("usage: python -m mi_bandlimit.scenes.targets RUN.json [...]", file=sys.stderr)
        return 2
    for path in paths:
        print("\n".join(table(load(path))) + "\n")
    return 0


__all__ = ["NEVER_WORSE", "load", "values", "table", "main"]

if __name__ == "__main__":
    sys.exit(main())
