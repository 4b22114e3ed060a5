"""Benchmark of the tuner: wall time, evaluations and compile time of short and full tunings.

    python -m mi_bandlimit.tuning bench --shaders checkerboard circles bricks --geometry plane \\
        --parallax none [--width 480 --height 320] [--skip-full | --skip-short] [--time-all-too] \\
        [--keep FOLDER] [--write BENCHMARKS.md]

Each run is ``python -m mi_bandlimit.tuning tune`` in a fresh process with an empty Dr.Jit kernel
cache (``DRJIT_CACHE_DIR`` in a temporary folder), so compile times are cold, as on a first run.
The ground truth is rendered first and timed apart (it is cached per configuration and shared
by the runs). ``--time-all-too`` runs every configuration a second time with every candidate
timed for real (``tune --time-all``, the tuner before its cost model), to compare the two
protocols' cost and their re-timed frontiers. Per run: wall time of the command, search and
baseline time, evaluations and how each got its time (measured / equal program timed before /
cost model), the summed compile time (Dr.Jit codegen + LLVM backend, from the kernel history) of
every evaluated program and baseline, search seconds per evaluation, and the re-timed
frontier's best error at <= 1x, 2x and 4x the plain render's time (Yang & Barnes 2018, sec. 7),
and, free of timing noise, the best error of any evaluated program with at most the op count of
the all-gaussian program.
Targets at 480x320 with a 1024-spp ground truth (2 cores): full <= 10 min, short <= 90 s.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mi_bandlimit.timing import machine

from .paths import COMMAND, ROOT

#: this package's parent folder: what ``import mi_bandlimit`` needs on the path (the checkout
#: or site-packages)
_IMPORT_ROOT = Path(__import__("mi_bandlimit").__file__).resolve().parent.parent
BUDGETS = (1.0, 2.0, 4.0)     # best error at <= these relative times


def _env(cache: str) -> dict:
    env = dict(os.environ)
    env["DRJIT_CACHE_DIR"] = cache
    env["PYTHONPATH"] = str(_IMPORT_ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _size(args) -> list[str]:
    return ["--width", str(args.width), "--height", str(args.height), "--gt-spp", str(args.gt_spp)]


def ground_truth(args, shader: str, gt_cache: Path) -> float:
    code = ("from mi_bandlimit.tuning.fitness import Problem, RenderFitness; "
            f"RenderFitness(Problem({shader!r}, {args.geometry!r}, {args.parallax!r}, width={args.width}, "
            f"height={args.height}, gt_spp={args.gt_spp}), cache={str(gt_cache)!r}).truth()")
    with tempfile.TemporaryDirectory() as jc:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=_env(jc), cwd=ROOT,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t0


def summarise(folder: Path) -> dict:
    """The benchmark row of a finished tuning folder (frontier.json and checkpoint.json)."""
    res = json.loads((folder / "frontier.json").read_text())
    recs = json.loads((folder / "checkpoint.json").read_text())["search"]["records"]
    b = res["baselines"]
    base = [b[k] for k in ("plain", "dorn", "gaussian", "box")] + b["supersample"]
    compile_s = sum(r["info"].get("compile_s") or 0 for r in recs) + sum(p.get("compile_s") or 0 for p in base)
    sources = [r["info"].get("time_source", "measured") for r in recs]
    front = [p for p in res["frontier"] if p.get("time") is not None]
    best = {t: min((p["error"] for p in front if p["time"] <= t), default=None) for t in BUDGETS}
    # deterministic: the lowest error of any evaluated program with at most all-gaussian's op count
    g_ops = b["gaussian"].get("ops") or 0
    best_ops = min((r["error"] for r in recs if r["status"] == "ok" and 0 < (r["info"].get("ops") or 0) <= g_ops),
                   default=None)
    return {"search_s": res["elapsed_s"], "baselines_s": b.get("elapsed_s") or 0.0, "compile_s": compile_s,
            "search_compile_s": sum(r["info"].get("compile_s") or 0 for r in recs),
            "evaluations": len(recs), "generations": res["generations"],
            **{k: sources.count(k) for k in ("measured", "memo", "model")},
            "frontier": len(front), "retimed": sum(bool(p.get("retimed")) for p in front),
            "plain_error": b["plain"]["error"], "best": best, "best_ops": best_ops}


def tune(args, shader: str, gt_cache: Path, out: Path, short: bool, time_all: bool) -> dict:
    cmd = [sys.executable, "-m", "mi_bandlimit.tuning", "tune", "--shader", shader, "--geometry", args.geometry,
           "--parallax", args.parallax, "--out", str(out), "--cache", str(gt_cache), "--quiet", "--no-images",
           *_size(args)]
    if short:
        cmd.append("--short")
    if time_all:
        cmd.append("--time-all")
    with tempfile.TemporaryDirectory() as jc:
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=_env(jc), cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
    return {"shader": shader, "kind": "short" if short else "full",
            "protocol": "time all" if time_all else "cost model", "wall_s": wall, **summarise(out)}


def table(rows: list[dict]) -> str:
    head = ("| configuration | run | timing | wall | search | baselines | evaluations (measured / memo / model) "
            "| compile (search; all) | search s / eval | frontier (re-timed) | best error at <= 1x / 2x / 4x (/ no AA) "
            "| best error at <= all-gaussian's ops |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        best = " / ".join("-" if r["best"][t] is None else f"{r['best'][t]:.4f} ({r['best'][t] / r['plain_error']:.2f}x)"
                          for t in BUDGETS)
        per = r["search_s"] / max(1, r["evaluations"])
        lines.append(f"| {r['shader']} | {r['kind']} ({r['generations']} gen) | {r['protocol']} "
                     f"| {r['wall_s'] / 60:.1f} min | {r['search_s'] / 60:.1f} min | {r['baselines_s']:.0f} s "
                     f"| {r['evaluations']} ({r['measured']} / {r['memo']} / {r['model']}) "
                     f"| {r['search_compile_s']:.0f} s; {r['compile_s']:.0f} s | {per:.2f} s "
                     f"| {r['frontier']} ({r['retimed']}) | {best} "
                     f"| {'-' if r['best_ops'] is None else format(r['best_ops'], '.4f')} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=f"{COMMAND} bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--shaders", nargs="+", default=["bricks"])
    ap.add_argument("--geometry", default="plane")
    ap.add_argument("--parallax", default="none")
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=320)
    ap.add_argument("--gt-spp", type=int, default=1024)
    ap.add_argument("--skip-full", action="store_true", help="short tunings only")
    ap.add_argument("--skip-short", action="store_true", help="full tunings only")
    ap.add_argument("--time-all-too", action="store_true",
                    help="also run each tuning with every candidate timed (the tuner without its cost model)")
    ap.add_argument("--keep", default=None, help="keep the tuning folders under this folder")
    ap.add_argument("--write", default=None, help="append the result to this markdown file")
    ap.add_argument("--table", nargs="+", default=None, metavar="FOLDER",
                    help="only print the rows of finished tuning folders (wall = search + baselines)")
    args = ap.parse_args(argv)
    if args.table:
        rows = []
        for folder in map(Path, args.table):
            r = summarise(folder)
            cfg = json.loads((folder / "frontier.json").read_text())["config"]
            rows.append({"shader": cfg.get("shader"), "kind": folder.name, "protocol": "-",
                         "wall_s": r["search_s"] + r["baselines_s"], **r})
        print(table(rows))
        return 0
    protocols = (False, True) if args.time_all_too else (False,)
    rows, gts = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        for shader in args.shaders:
            gts[shader] = ground_truth(args, shader, root / "cache")
            print(f"{shader}: ground truth {gts[shader]:.0f} s", flush=True)
            kinds = [k for k, skip in ((True, args.skip_short), (False, args.skip_full)) if not skip]
            for short in kinds:
                for time_all in protocols:
                    name = f"{shader}-{'short' if short else 'full'}-{'all' if time_all else 'model'}"
                    rows.append(tune(args, shader, root / "cache", root / name, short, time_all))
                    print(table(rows[-1:]).splitlines()[-1], flush=True)
    t = table(rows)
    print(t)
    gt = ", ".join(f"{s} {v:.0f} s" for s, v in gts.items())
    flags = "".join(f for f, on in ((" --skip-full", args.skip_full), (" --skip-short", args.skip_short),
                                     (" --time-all-too", args.time_all_too)) if on)
    body = (f"Measured {_dt.datetime.now():%Y-%m-%d %H:%M} on {machine()} (shared), cold Dr.Jit kernel "
            f"cache per run. {args.geometry}, parallax {args.parallax}, {args.width}x{args.height}, ground truth "
            f"{args.gt_spp} spp (rendered once per shader and cached: {gt}).\n"
            f"Command: `{COMMAND} bench --shaders {' '.join(args.shaders)} --geometry {args.geometry} "
            f"--parallax {args.parallax} --width {args.width} --height {args.height}{flags}`\n\n{t}\n\n"
            "Targets at 480x320: full <= 10 min, short <= 90 s.\n")
    if args.write:
        path = Path(args.write)
        text = path.read_text() if path.exists() else "# Tuning benchmark\n"
        path.write_text(text.rstrip() + "\n\n## Tuning: " + f"{args.geometry}/{args.parallax}\n\n" + body)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
