"""The protocol benchmark's tables and verdicts (:mod:`mi_bandlimit.protocol` measures; this
module only formats what it measured): per shader the methods and the supersampling curve, then
the summary's verdicts against the issue's targets (:data:`TARGETS`)."""

from __future__ import annotations

import statistics

TARGETS = {"gaussian_median": 1.5, "gaussian_max": 2.0, "none_median": 1.05, "speedup_median": 10.0,
           "fire_vs_plain": 0.5, "rule_vs_ss16": 0.3}
AT_SS16 = ("checkerboard", "circles", "color_circles", "zigzag", "sin_quadratic")  # all-gaussian <= SS 16


def _speedup_text(r: dict) -> str:
    if "speedup" not in r:
        return ""
    return f"{r['speedup_mark']}{r['speedup']:.2f}x"


def shader_table(res: dict) -> list[str]:
    """Markdown lines of one shader: the methods, the supersampling curve, the error split."""
    mapping = res.get("parallax", "none")
    lines = [f"**{res['shader']}**" + ("" if mapping == "none" else f" (parallax {mapping})"), "",
             "| method | RMS error | error / no AA | time / no AA | kernel ops | equal-error speed-up |",
             "|---|---|---|---|---|---|"]
    for r in res["rows"]:
        lines.append(f"| {r['method']} | {r['error']:.4f} | {r['rel_error']:.3f}x | {r['time']:.2f}x "
                     f"| {r['ops']} | {_speedup_text(r)} |")
    if res["ss"]:
        lines += ["", "| supersampling spp | " + " | ".join(str(s["spp"]) for s in res["ss"]) + " |",
                  "|---|" + "---|" * len(res["ss"]),
                  "| RMS error | " + " | ".join(f"{s['error']:.4f}" for s in res["ss"]) + " |",
                  "| time / no AA | " + " | ".join(f"{s['time']:.2f}x" for s in res["ss"]) + " |"]
    sp = res["split"]
    if sp:
        lines += ["", f"Error split of all-gaussian: rule error {sp['rule_error']:.4f}, footprint error "
                      f"{sp['footprint_error']:.4f} (footprint-exact reference at {sp['samples']} samples, "
                      f"Monte Carlo noise <= {sp['noise']:.4f})"]
    return lines


def _row(res: dict, method: str) -> dict | None:
    return next((r for r in res["rows"] if r["method"] == method), None)


def summary_lines(results: list[dict]) -> list[str]:
    """Medians over shaders and each target's PASS/MISS with its numbers (issue targets of
    docs/protocol.md: all-gaussian <= 1.5x no AA median and <= 2x each, all-none <= 1.05x)."""
    def ratios(method):
        return {res["shader"]: r["time"] for res in results if (r := _row(res, method))}

    def verdict(ok: bool) -> str:
        return "PASS" if ok else "MISS"

    g, n = ratios("all-gaussian"), ratios("all-none")
    lines = []
    if g:
        med, worst = statistics.median(g.values()), max(g, key=g.get)
        lines.append(f"- all-gaussian / no AA time, median {med:.2f}x (target <= "
                     f"{TARGETS['gaussian_median']}x): {verdict(med <= TARGETS['gaussian_median'])}")
        lines.append(f"- all-gaussian / no AA time, largest {g[worst]:.2f}x ({worst}; target every one <= "
                     f"{TARGETS['gaussian_max']}x): {verdict(g[worst] <= TARGETS['gaussian_max'])}")
    if n:
        med = statistics.median(n.values())
        lines.append(f"- all-none / no AA time, median {med:.2f}x (target <= {TARGETS['none_median']}x): "
                     f"{verdict(med <= TARGETS['none_median'])}")
    for method in ("all-gaussian", "tuned"):
        sps = [(r["speedup"], r["speedup_mark"]) for res in results
               if (r := _row(res, method)) and "speedup" in r]
        if sps:
            med = statistics.median(v for v, _ in sps)
            marks = sum(1 for _, m in sps if m == ">=")
            lines.append(f"- {method} equal-error speed-up over supersampling, median {med:.2f}x over "
                         f"{len(sps)} shaders ({marks} of them lower bounds, better than the largest "
                         f"supersampling count; target >= {TARGETS['speedup_median']:g}x): "
                         f"{verdict(med >= TARGETS['speedup_median'])}")
    return lines + accuracy_lines(results, verdict)


def accuracy_lines(results: list[dict], verdict) -> list[str]:
    """The accuracy targets of all-gaussian at this protocol: at or below 16-spp supersampling's
    error (:data:`AT_SS16`), fire <= 0.5x no AA, rule error <= 0.3x 16-spp supersampling's error."""
    lines = []
    for res in results:
        g, ss16 = _row(res, "all-gaussian"), next((s for s in res.get("ss", []) if s["spp"] == 16), None)
        if g is None:
            continue
        name = res["shader"]
        if ss16 and name in AT_SS16:
            lines.append(f"- {name}: all-gaussian error {g['error']:.4f} vs SS 16 {ss16['error']:.4f} "
                         f"(target <=): {verdict(g['error'] <= ss16['error'])}")
        if name == "fire":
            lines.append(f"- fire: all-gaussian error {g['rel_error']:.3f}x no AA (target <= "
                         f"{TARGETS['fire_vs_plain']}x): {verdict(g['rel_error'] <= TARGETS['fire_vs_plain'])}")
        if ss16 and res.get("split"):
            rel = res["split"]["rule_error"] / ss16["error"]
            lines.append(f"- {name}: rule error {res['split']['rule_error']:.4f} = {rel:.2f}x SS 16's error "
                         f"(target <= {TARGETS['rule_vs_ss16']}x): {verdict(rel <= TARGETS['rule_vs_ss16'])}")
    return lines


def report(results: list[dict]) -> str:
    """The whole markdown body: one table per shader, then the summary."""
    lines = []
    for res in results:
        lines += shader_table(res) + [""]
    return "\n".join(lines + ["Summary:", ""] + summary_lines(results))


# ---- command ------------------------------------------------------------------------------------


__all__ = ["TARGETS", "AT_SS16", "shader_table", "summary_lines", "accuracy_lines", "report"]
