"""One configuration's summary row: the measures docs/RESULTS.md tables, from the tuner's output.

Per configuration (:func:`summarize`): no-AA error; Dorn (ours and Dorn et al. 2015 as
published), all-gaussian and all-box, error and time; the best frontier error at <= 1x, 2x and
4x the plain shader's time; the equal-error speed-up (supersampling's time at the frontier's
best error at <= 2x, by log-log interpolation of the measured 1..64 spp curve, / ours; no
extrapolation: better than 64 spp counts 64 spp's time, a lower bound marked ``>=``,
:func:`mi_bandlimit.protocol.equal_error_speedup`); the equal-time error ratios (our best error
at <= Dorn's time / Dorn's error, for both Dorns); compile time and kernel op count of the
chosen program (the frontier's best at <= 2x).
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any, Iterable, Sequence

from mi_bandlimit.protocol import equal_error_speedup

from ..run import pick_at

SUMMARY_VERSION = 3       # of runs/*/summary.json (3: dorn2015, bounded speed-ups); an older one is recomputed


# ---------------------------------------------------------------------------------------
# one configuration's row
# ---------------------------------------------------------------------------------------
def _ok(p: dict | None) -> bool:
    return bool(p) and p.get("status", "ok") == "ok" and _finite(p.get("time")) and _finite(p.get("error"))


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def best_under(points: Iterable[dict], max_time: float) -> dict | None:
    """The lowest-error point with time <= max_time (None if none)."""
    ok = [p for p in points if _ok(p) and p["time"] <= max_time * (1 + 1e-9)]
    return min(ok, key=lambda p: (p["error"], p["time"])) if ok else None


def ss_curve(baselines: dict) -> list[dict]:
    """Supersampling as (spp, error, time) points, the plain 1-spp render first."""
    pts = []
    plain = baselines.get("plain")
    if _ok(plain):
        pts.append({"spp": 1, "error": plain["error"], "time": plain["time"]})
    pts += [{"spp": p["spp"], "error": p["error"], "time": p["time"]}
            for p in baselines.get("supersample", []) if _ok(p)]
    return sorted(pts, key=lambda p: p["spp"])


def _interp_log(x: float, x0: float, x1: float, y0: float, y1: float) -> float:
    """log-log linear interpolation (or extrapolation) of y at x."""
    if x0 == x1:
        return y0
    a = (math.log(x) - math.log(x0)) / (math.log(x1) - math.log(x0))
    return math.exp(math.log(y0) + a * (math.log(y1) - math.log(y0)))


def spp_for_error(curve: Sequence[dict], target: float) -> dict | None:
    """The supersampling sample count (real-valued) and time at which the error reaches
    ``target``: log-log interpolation between the measured points of the monotone envelope
    (running minimum of the error over increasing spp); past the last point, extrapolated along
    the last segment's slope with time proportional to spp (``extrapolated: True``). None when
    the curve does not fall (no estimate)."""
    if not curve or not _finite(target) or target <= 0:
        return None
    env, best = [], math.inf
    for p in curve:
        if p["error"] < best and p["error"] > 0 and p["time"] > 0:
            best = p["error"]
            env.append(p)
    if target >= env[0]["error"]:
        return {"spp": float(env[0]["spp"]), "time": env[0]["time"], "extrapolated": False}
    for a, b in zip(env[:-1], env[1:]):
        if b["error"] <= target:
            n = _interp_log(target, a["error"], b["error"], a["spp"], b["spp"])
            t = _interp_log(n, a["spp"], b["spp"], a["time"], b["time"])
            return {"spp": n, "time": t, "extrapolated": False}
    if len(env) < 2:
        return None
    a, b = env[-2], env[-1]
    slope = (math.log(b["error"]) - math.log(a["error"])) / (math.log(b["spp"]) - math.log(a["spp"]))
    if slope >= -1e-3:
        return None
    n = b["spp"] * (target / b["error"]) ** (1.0 / slope)
    return {"spp": n, "time": b["time"] * n / b["spp"], "extrapolated": True}


def ss_error_at_time(curve: Sequence[dict], t: float) -> float | None:
    """Supersampling's error at relative time ``t`` (log-log interpolation; None outside)."""
    pts = sorted((p for p in curve if p["time"] > 0 and p["error"] > 0), key=lambda p: p["time"])
    if not pts or not _finite(t):
        return None
    if t < pts[0]["time"] or t > pts[-1]["time"]:
        return None
    for a, b in zip(pts[:-1], pts[1:]):
        if a["time"] <= t <= b["time"]:
            return _interp_log(t, a["time"], b["time"], a["error"], b["error"])
    return pts[-1]["error"]


def timing_check(baselines: dict, records: Sequence[dict]) -> dict:
    """The same programs timed twice: Dorn / Gaussian everywhere as baselines and as the
    all-same individuals of the search's first generation (``records``: the checkpoint's).
    Their ratio shows the timing noise of the run."""
    out = {}
    for rule in ("dorn", "gaussian"):
        b = baselines.get(rule)
        rec = next((r for r in records if r.get("status") == "ok" and r.get("genome")
                    and all(g[0] == rule for g in r["genome"])), None)
        if _ok(b) and rec is not None and _finite(rec.get("time")):
            out[rule] = {"baseline": b["time"], "search": rec["time"], "ratio": rec["time"] / b["time"]}
    return out


def equal_error(curve: Sequence[dict], ours: dict | None) -> dict | None:
    """Supersampling's time at our error / our time (log-log interpolation, no extrapolation:
    ``mark`` ``>=`` where we beat the largest count, a lower bound; ``<=`` where 1 spp beats
    us); ``ss_spp`` the interpolated sample count (the bound's count when marked)."""
    if ours is None or not curve or not ours["error"] > 0:
        return None
    pts = [(p["error"], p["time"]) for p in curve]
    speedup, mark = equal_error_speedup(ours["error"], ours["time"], pts)
    if mark == ">=":
        spp = float(curve[-1]["spp"])
    elif mark == "<=":
        spp = float(curve[0]["spp"])
    else:
        need = spp_for_error(curve, ours["error"])
        spp = need["spp"] if need else None
    return {"target_error": ours["error"], "our_time": ours["time"], "ss_spp": spp,
            "ss_time": speedup * ours["time"], "speedup": speedup, "mark": mark}


def equal_time(front: Sequence[dict], dorn: dict | None) -> dict | None:
    """Our best error within Dorn's time / Dorn's error (None without a program that fast)."""
    if dorn is None:
        return None
    ours = best_under(front, dorn["time"])
    return None if ours is None else {
        "our_error": ours["error"], "dorn_error": dorn["error"], "dorn_time": dorn["time"],
        "ratio": ours["error"] / dorn["error"] if dorn["error"] else None}


def summarize(result: dict, config: Any, settings: Any, records: Sequence[dict] = ()) -> dict:
    """The summary row of one tuned configuration (``result``: the tuner's frontier.json;
    ``records``: the checkpoint's evaluated programs, for :func:`timing_check`)."""
    b = result.get("baselines", {})
    front = [p for p in result.get("frontier", []) if _ok(p)]
    plain = b.get("plain", {})
    dorn = b.get("dorn", {})
    row: dict[str, Any] = {"config": asdict(config), "name": config.name, "status": "ok",
                           "no_aa_error": plain.get("error") if _ok(plain) else None}
    row["dorn"] = {"error": dorn.get("error"), "time": dorn.get("time")} if _ok(dorn) else None
    for name in ("gaussian", "box", "dorn2015"):
        p = b.get(name)
        row[name] = {"error": p.get("error"), "time": p.get("time")} if _ok(p) else None
    for k in (1, 2, 4):
        p = best_under(front, float(k))
        row[f"best_{k}x"] = {"error": p["error"], "time": p["time"]} if p else None
    curve = ss_curve(b)
    row["supersampling"] = curve
    best2 = best_under(front, 2.0)
    row["equal_error"] = equal_error(curve, best2)
    row["gaussian_equal_error"] = equal_error(curve, row["gaussian"])
    row["ss_error_at_our_2x_time"] = None if best2 is None else ss_error_at_time(curve, best2["time"])
    row["ss_error_at_2x"] = ss_error_at_time(curve, 2.0)
    row["equal_time"] = equal_time(front, row["dorn"])
    row["equal_time_2015"] = equal_time(front, row["dorn2015"])
    pick = pick_at(front, 2.0)
    row["chosen"] = None if pick is None else {
        "time": pick["time"], "error": pick["error"], "compile_s": pick.get("compile_s"),
        "ops": pick.get("ops"), "choices_file": pick.get("choices_file"),
        "rules": _rule_counts(pick.get("choices", {}), result.get("config", {}).get("genome"))}
    row["plain_ops"] = plain.get("ops")
    row["timing_check"] = timing_check(b, records)
    row["tuning"] = {k: result.get(k) for k in ("generations", "evaluations", "failed", "elapsed_s", "stopped")}
    row["tuning"]["baselines_s"] = b.get("elapsed_s")
    row["frontier_size"] = len(front)
    row["settings"] = settings.key()
    row["version"] = SUMMARY_VERSION
    return row


def _rule_counts(choices: dict, genome: list | None) -> dict:
    """How many approximable nodes take each rule in a choice dict."""
    n = len(genome or [])
    nodes = choices.get("nodes", {})
    default = choices.get("default", {}).get("rule", "gaussian")
    counts: dict[str, int] = {}
    for c in nodes.values():
        counts[c.get("rule", default)] = counts.get(c.get("rule", default), 0) + 1
    rest = max(0, n - len(nodes)) if n else None
    if rest:
        counts[default] = counts.get(default, 0) + rest
    return counts
