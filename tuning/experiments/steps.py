"""The grid's two steps: tune one configuration, transfer one tuned frontier to another geometry.

Each step ends by writing its ``summary.json`` (atomically, :func:`..checkpoint.write_json`):
the row the report tables, with what it cost and where it ran (:func:`provenance`). A step
whose summary is fresh is not run again (:mod:`.grid`).

``compact`` results (a folder kept under version control, ``--paper``): the tuner writes its
checkpoint and frontier gzipped and only the picked choice files (:func:`..run.write_outputs`);
charts and images go to the *side* folder in the ignored cache (:func:`side_folder`).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import platform
import subprocess
import time as _time
import traceback
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mi_bandlimit.timing import machine_info

from .. import checkpoint
from ..paths import RESULTS, ROOT
from ..run import UsageError
from .summary import SUMMARY_VERSION, _ok, best_under, summarize

log = logging.getLogger("tuning.experiments")

TRANSFER_VERSION = 2      # of transfer/*/summary.json (2: provenance, the target's baselines reused)


def side_folder(out: Path, cache: Path | None) -> Path:
    """Where the charts and images of the compact results in ``out`` go: under the cache
    (``results/.cache`` by default), never under version control."""
    return Path(cache or RESULTS / ".cache") / "side" / Path(out).resolve().name


def git_commit() -> str | None:
    """The checkout's commit (``+dirty`` when tracked files changed), None outside a checkout."""
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(started: str, wall_s: float) -> dict:
    """Where and when a step ran: git commit, host, CPU, core count, start, end, wall time."""
    m = machine_info()
    return {"commit": git_commit(), "host": platform.node(), "cpu": m.get("cpu"), "cores": m.get("cores"),
            "started": started, "finished": _now(), "wall_s": wall_s}


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def compile_total(records: list[dict], baselines: dict) -> float:
    """Summed compile time (Dr.Jit codegen + LLVM) of every evaluated program and baseline."""
    base = [baselines.get(k) or {} for k in baselines if k not in ("supersample", "elapsed_s")]
    base += list(baselines.get("supersample") or [])
    return (sum((r.get("info") or {}).get("compile_s") or 0.0 for r in records)
            + sum((p.get("compile_s") or 0.0) for p in base if isinstance(p, dict)))


def fitness_for(cfg: Any, settings: Any, cache: Path | None):
    from ..fitness import Problem, RenderFitness
    problem = Problem(shader=cfg.shader, geometry=cfg.geometry, parallax=cfg.parallax,
                      width=settings.width, height=settings.height, gt_spp=settings.gt_spp,
                      repeats=settings.repeats, time_measure=settings.time_measure)
    return RenderFitness(problem, cache=cache)


def release(fitness) -> None:
    """Drop the per-process render state of a finished configuration (scenes, images) so a
    grid of 63 configurations does not keep 63 sets of scenes alive."""
    states = getattr(type(fitness), "_states", None)
    if isinstance(states, dict):
        with getattr(type(fitness), "_states_lock"):
            for k in [k for k in states if k[0] == fitness.problem]:
                del states[k]


def run_config(cfg: Any, settings: Any, out: Path, cache: Path | None = None,
               progress: bool = True, images: bool = True) -> dict:
    """Tune one configuration with its geometry's budget (resuming its checkpoint), measure
    the error split of all-gaussian, and write its ``summary.json``."""
    from .. import run as tuning_run
    from ..search import SearchConfig
    folder = out / "runs" / cfg.name
    side = side_folder(out, cache) / "runs" / cfg.name if settings.compact else None
    fitness = fitness_for(cfg, settings, cache)
    population, generations = settings.budget(cfg.geometry)
    sc = SearchConfig(population=population, generations=generations, seed=settings.seed,
                      minutes=settings.minutes)
    try:
        sc.check()
    except ValueError as e:
        raise UsageError(str(e)) from None
    started, t0 = _now(), _time.perf_counter()
    try:
        res = tuning_run.tune(fitness, folder, sc, resume=True, progress=progress, images=images,
                              mc_budget=settings.mc_budget if settings.mc_budget > 0 else None,
                              compact=settings.compact, side=side)
        split = None
        gauss = res["baselines"].get("gaussian") or {}
        if settings.reference_samples and gauss.get("choices"):
            try:
                split = fitness.error_split(gauss["choices"], settings.reference_samples)
            except Exception as e:  # noqa: BLE001 -- the split is a side measurement: recorded, not fatal
                log.warning("error split of %s failed: %s: %s", cfg.name, type(e).__name__, e)
                split = {"status": "failed", "message": f"{type(e).__name__}: {e}"}
    except checkpoint.CheckpointMismatch as e:
        raise UsageError(f"{e} (the grid in {out} was run with other settings: pass another --out, "
                         "or the same --width/--height/--gt-spp/--time-measure/--seed)") from None
    finally:
        release(fitness)
    ck = checkpoint.load(folder) or {}
    records = (ck.get("search") or {}).get("records", [])
    row = summarize(res, cfg, settings, records)
    row["split"] = split
    row["tuning"]["compile_s"] = compile_total(records, res.get("baselines") or {})
    row["settings"] = settings.key_for(cfg)
    row["wall_s"] = _time.perf_counter() - t0
    row["run"] = provenance(started, row["wall_s"])
    checkpoint.write_json(folder / "summary.json", row)
    return row


def run_transfer(shader: str, src: str, dst: str, settings: Any, out: Path, cache: Path | None = None,
                 images: bool = False) -> dict:
    """Re-render the frontier tuned on ``src`` on ``dst`` (reusing ``dst``'s baselines) and
    table it next to ``dst``'s own tuning."""
    from .. import run as tuning_run
    from .grid import Config
    src_dir = out / "runs" / Config(shader, src).name
    dst_dir = out / "runs" / Config(shader, dst).name
    name = f"{shader}-{src}-to-{dst}"
    folder = out / "transfer" / name
    own = tuning_run.load_run(dst_dir)
    src_run = tuning_run.load_run(src_dir)
    fitness = fitness_for(Config(shader, dst), settings, cache)
    side = side_folder(out, cache) / "transfer" / name if settings.compact else None
    started, t0 = _now(), _time.perf_counter()
    try:
        res = tuning_run.transfer(fitness, src_dir, folder, against=dst_dir, images=images,
                                  baselines=own.get("baselines"), compact=settings.compact, side=side)
    finally:
        release(fitness)
    ok = [p for p in res["frontier"] if p.get("status") == "ok"]
    row = {"shader": shader, "from": src, "to": dst, "status": "ok",
           "no_aa_error": (res["baselines"].get("plain") or {}).get("error"),
           "dorn": _pair(res["baselines"].get("dorn")),
           "transferred": {f"{k}x": _pair(best_under(ok, float(k))) for k in (1, 2, 4)},
           "direct": {f"{k}x": _pair(best_under(own.get("frontier", []), float(k))) for k in (1, 2, 4)},
           "source": {f"{k}x": _pair(best_under(src_run.get("frontier", []), float(k))) for k in (1, 2, 4)},
           "programs": len(res["frontier"]), "programs_ok": len(ok),
           "compile_s": sum(p.get("compile_s") or 0.0 for p in res["frontier"]),
           "settings": settings.transfer_key(src, dst), "version": TRANSFER_VERSION,
           "wall_s": _time.perf_counter() - t0}
    row["run"] = provenance(started, row["wall_s"])
    checkpoint.write_json(folder / "summary.json", row)
    return row


def _pair(p: dict | None) -> dict | None:
    return {"error": p["error"], "time": p["time"]} if _ok(p) else None


# ---------------------------------------------------------------------------------------
# a step of the grid, skipped when done
# ---------------------------------------------------------------------------------------
def summary_fresh(path: Path, key: dict, version: int = SUMMARY_VERSION) -> dict | None:
    """The summary at ``path`` if it is complete and was written with the settings ``key``."""
    if not path.exists():
        return None
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if d.get("version") == version and d.get("settings") == key and d.get("status") == "ok":
        return d
    return None


def tune_step(cfg: Any, settings: Any, out: Path, cache, progress: bool, images: bool, say,
               where: str) -> tuple[dict, bool]:
    """Tune ``cfg`` unless its summary is fresh; returns (summary row, skipped)."""
    fresh = summary_fresh(out / "runs" / cfg.name / "summary.json", settings.key_for(cfg))
    if fresh is not None:
        say(f"{where} {cfg.name}: done already (skipped)")
        return fresh, True
    pop, gens = settings.budget(cfg.geometry)
    say(f"{where} {cfg.name}: tuning {pop} x {gens} at {settings.width}x{settings.height}")
    try:
        row = run_config(cfg, settings, out, cache=cache, progress=progress, images=images)
    except UsageError:
        raise
    except Exception as e:  # noqa: BLE001 -- one configuration failing must not stop the grid
        log.error("configuration %s failed: %s: %s", cfg.name, type(e).__name__, e)
        row = {"config": asdict(cfg), "name": cfg.name, "status": "failed",
               "message": f"{type(e).__name__}: {e}", "trace": traceback.format_exc(limit=6),
               "settings": settings.key_for(cfg), "version": SUMMARY_VERSION}
        checkpoint.write_json(out / "runs" / cfg.name / "summary.json", row)
    say(f"{where} {cfg.name}: {_row_line(row)}")
    return row, False


def transfer_step(pair, rows, settings: Any, out: Path, cache, say, where: str) -> tuple[dict | None, bool]:
    """Transfer ``pair`` = (shader, from, to) unless its summary is fresh or a tuning it needs
    failed; returns (summary row or None, skipped)."""
    from .grid import Config
    s, a, b = pair
    name = f"{s}-{a}-to-{b}"
    ok_names = {r["name"] for r in rows if r.get("status") == "ok"}
    if Config(s, a).name not in ok_names or Config(s, b).name not in ok_names:
        say(f"{where} transfer {name}: skipped (a tuning failed)")
        return None, False
    fresh = summary_fresh(out / "transfer" / name / "summary.json", settings.transfer_key(a, b), TRANSFER_VERSION)
    if fresh is not None:
        say(f"{where} transfer {name}: done already (skipped)")
        return fresh, True
    say(f"{where} transfer {name}")
    try:
        return run_transfer(s, a, b, settings, out, cache=cache), False
    except Exception as e:  # noqa: BLE001
        log.error("transfer %s failed: %s: %s", name, type(e).__name__, e)
        trow = {"shader": s, "from": a, "to": b, "status": "failed", "message": f"{type(e).__name__}: {e}",
                "settings": settings.transfer_key(a, b), "version": TRANSFER_VERSION}
        checkpoint.write_json(out / "transfer" / name / "summary.json", trow)
        return trow, False


def _row_line(row: dict) -> str:
    if row.get("status") != "ok":
        return f"FAILED ({row.get('message')})"
    b2 = row.get("best_2x")
    d = row.get("dorn")
    parts = [f"no AA {row['no_aa_error']:.4f}" if row.get("no_aa_error") is not None else "no AA ?"]
    if d:
        parts.append(f"Dorn {d['error']:.4f} @ {d['time']:.2f}x")
    parts.append(f"best@2x {b2['error']:.4f} @ {b2['time']:.2f}x" if b2 else "best@2x none")
    ee = row.get("equal_error")
    if ee:
        parts.append(f"SS needs {ee['ss_spp']:.1f} spp ({ee['speedup']:.1f}x slower)")
    return "; ".join(parts)


