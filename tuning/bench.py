"""Benchmark of the tuner: wall time of short and full tuning of one configuration.

    python -m mi_bandlimit.tuning bench --shader bricks --geometry plane --parallax none \\
        [--skip-full] [--write BENCHMARKS.md]

Each step runs ``python -m mi_bandlimit.tuning tune`` in a fresh process with an empty Dr.Jit kernel cache
(``DRJIT_CACHE_DIR`` in a temporary folder), so compile times are cold, as on a first run. The
ground truth is rendered first and timed apart (it is cached per configuration and shared by
both runs). Reported per run: wall time of the command, search time, baseline time, and the
summed compile time (Dr.Jit codegen + LLVM backend, from the kernel history) of every
evaluated program and baseline. Targets: full <= 15 min, short <= 2 min.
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


def _env(cache: str) -> dict:
    env = dict(os.environ)
    env["DRJIT_CACHE_DIR"] = cache
    env["PYTHONPATH"] = str(_IMPORT_ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def ground_truth(args, gt_cache: Path) -> float:
    code = ("from mi_bandlimit.tuning.fitness import Problem, RenderFitness; "
            f"RenderFitness(Problem({args.shader!r}, {args.geometry!r}, {args.parallax!r}), "
            f"cache={str(gt_cache)!r}).truth()")
    with tempfile.TemporaryDirectory() as jc:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=_env(jc), cwd=ROOT,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t0


def tune(args, gt_cache: Path, out: Path, short: bool) -> dict:
    cmd = [sys.executable, "-m", "mi_bandlimit.tuning", "tune", "--shader", args.shader, "--geometry", args.geometry,
           "--parallax", args.parallax, "--out", str(out), "--cache", str(gt_cache), "--quiet", "--no-images"]
    if short:
        cmd.append("--short")
    with tempfile.TemporaryDirectory() as jc:
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=_env(jc), cwd=ROOT, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
    res = json.loads((out / "frontier.json").read_text())
    ck = json.loads((out / "checkpoint.json").read_text())
    recs = ck["search"]["records"]
    b = res["baselines"]
    base = [b[k] for k in ("plain", "dorn", "gaussian", "box")] + b["supersample"]
    compile_s = sum(r["info"].get("compile_s") or 0 for r in recs) + sum(p.get("compile_s") or 0 for p in base)
    plain = b["plain"]["error"]
    best = res["best_error_at_2x"]
    return {"kind": "short" if short else "full", "wall_s": wall, "search_s": res["elapsed_s"],
            "baselines_s": b.get("elapsed_s"), "compile_s": compile_s, "evaluations": len(recs),
            "generations": res["generations"], "frontier": len(res["frontier"]), "plain_error": plain,
            "best_at_2x": best, "dorn": (b["dorn"]["error"], b["dorn"]["time"]),
            "gaussian": (b["gaussian"]["error"], b["gaussian"]["time"])}


def table(rows: list[dict]) -> str:
    lines = ["| run | evaluations | wall | search | baselines | compile (summed) | frontier | best error at <= 2x (/ no AA) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        best = r["best_at_2x"]
        b = f"{best:.4f} ({best / r['plain_error']:.2f}x)" if best is not None else "-"
        lines.append(f"| {r['kind']} ({r['generations']} gen) | {r['evaluations']} | {r['wall_s'] / 60:.1f} min "
                     f"| {r['search_s'] / 60:.1f} min | {r['baselines_s']:.0f} s | {r['compile_s'] / 60:.1f} min "
                     f"| {r['frontier']} | {b} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=f"{COMMAND} bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--shader", default="bricks")
    ap.add_argument("--geometry", default="plane")
    ap.add_argument("--parallax", default="none")
    ap.add_argument("--skip-full", action="store_true")
    ap.add_argument("--write", default=None, help="append the result to this markdown file")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        gt = ground_truth(args, tmp / "cache")
        print(f"ground truth: {gt:.0f} s", flush=True)
        rows = [tune(args, tmp / "cache", tmp / "short", True)]
        print(table(rows), flush=True)
        if not args.skip_full:
            rows.append(tune(args, tmp / "cache", tmp / "full", False))
    t = table(rows)
    print(t)
    r0 = rows[0]
    body = (f"Measured {_dt.datetime.now():%Y-%m-%d %H:%M} on {machine()} "
            f"(shared), cold Dr.Jit kernel cache per run. Configuration: {args.shader} / {args.geometry} / "
            f"parallax {args.parallax}, 240x160, ground truth 1024 spp (rendered once: {gt:.0f} s, cached).\n"
            f"Command: `{COMMAND} bench --shader {args.shader} --geometry {args.geometry} "
            f"--parallax {args.parallax}`\n\n{t}\n\n"
            f"Baselines of the short run: no AA {r0['plain_error']:.4f}; Dorn everywhere {r0['dorn'][0]:.4f} "
            f"at {r0['dorn'][1]:.2f}x; Gaussian everywhere {r0['gaussian'][0]:.4f} at {r0['gaussian'][1]:.2f}x. "
            "Targets: full <= 15 min, short <= 2 min.\n")
    if args.write:
        path = Path(args.write)
        text = path.read_text() if path.exists() else "# Tuning benchmark\n"
        path.write_text(text.rstrip() + "\n\n## " + f"{args.shader}/{args.geometry}/{args.parallax}\n\n" + body)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
