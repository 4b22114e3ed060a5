"""Benchmark: plain vs smoothed shader evaluation on a 1-megapixel grid of inputs.

    python -m mi_bandlimit.bench [--size 1024] [--repeats 7] [--write BENCHMARKS.md]

For each shader and each rule, the grid (u, v) with a footprint sigma that
varies across it is evaluated as one Dr.Jit kernel; we report the warm median
wall time (trace + launch + execution, synchronised) and, as ratios to the plain
shader, the median over interleaved (plain, smoothed) pairs of the wall time and
of the kernel's own execution time (Dr.Jit's kernel history), so the ratios are
stable on a shared machine. Target: all-gaussian <= 4x plain.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import statistics
import time

import drjit as dr

from . import ops as o
from . import smooth
from .interpreter import history_ops
from .timing import _history_sum, machine
from .rules import RULES


def stripes(u, v):
    """Stripes with a sinusoidal warp: step(0.5, fract(u + 0.3 sin v))."""
    return o.step(0.5, o.fract(u + 0.3 * o.sin(v)))


def checker(u, v):
    """Checkerboard of period 2 from two steps."""
    s = o.step(0.5, o.fract(0.5 * u))
    t = o.step(0.5, o.fract(0.5 * v))
    return s * t + (1.0 - s) * (1.0 - t)


def sin_quadratic(u, v):
    """fract(0.2 sin(u + v) + 0.003 (3 u^2 + 2 v^2 + u v)) (the paper's sin_quadratic pattern)."""
    return o.fract(0.2 * o.sin(u + v) + 0.003 * (3.0 * u * u + 2.0 * v * v + u * v))


def rings(u, v):
    """Concentric rings with a specular-like power: pow(0.5 + 0.5 cos(|uv|), 8)."""
    r = o.sqrt(u * u + v * v)
    return o.pow(0.5 + 0.5 * o.cos(3.0 * r), 8)


SHADERS = {f.__name__: f for f in (stripes, checker, sin_quadratic, rings)}


def _grid(size: int):
    from drjit.llvm.ad import Float, UInt32
    idx = dr.arange(UInt32, size * size)
    x = Float(idx % size) / size
    y = Float(idx // size) / size
    u = 40.0 * x
    v = 40.0 * y
    # footprint grows towards the "horizon" (y -> 1), as on the paper's plane
    su = 0.01 + 0.5 * y * y
    sv = 0.02 + 0.8 * y * y
    return u, v, su, sv


def _once(fn) -> tuple[float, float, int]:
    """Wall seconds, kernel execution seconds and kernel operation count (Dr.Jit's kernel
    history) of one fn()."""
    dr.kernel_history()   # clear
    t0 = time.perf_counter()
    out = fn()
    dr.eval(out)
    dr.sync_thread()
    wall = time.perf_counter() - t0
    history = dr.kernel_history()
    return wall, _history_sum(history, "execution_time"), history_ops(history)


def _interleaved(plain, smoothed, repeats: int) -> dict:
    """``repeats`` warm (plain, smoothed) pairs: median times and median per-pair ratios."""
    for fn in (plain, smoothed):
        _once(fn)                                    # compile outside the clock
    pairs = [(_once(plain), _once(smoothed)) for _ in range(repeats)]
    med = statistics.median
    return {"plain_ms": 1e3 * med(p[0] for p, _ in pairs), "ms": 1e3 * med(q[0] for _, q in pairs),
            "ratio": med(q[0] / p[0] for p, q in pairs),
            "kernel_ratio": med(q[1] / p[1] if p[1] > 0 else float("nan") for p, q in pairs),
            "plain_ops": pairs[-1][0][2], "ops": pairs[-1][1][2]}


def run(size: int = 1024, repeats: int = 7, shaders=None, rules=RULES) -> list[dict]:
    """Measure every (shader, rule) against the plain shader, interleaved; rows with absolute
    and relative times."""
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    u, v, su, sv = _grid(size)
    dr.eval(u, v, su, sv)
    rows = []
    for name in shaders or SHADERS:
        fn = SHADERS[name]
        progs = {r: smooth(fn, rule=r, samples=8) for r in rules}
        for r in rules:
            t = _interleaved(lambda: fn(u, v), lambda: progs[r](u, v, sigma=(su, sv)), repeats)
            rows.append(dict(shader=name, rule=r, nodes=len(progs[r].program), **t))
            if r == "gaussian":
                rows[-1]["costly"] = costly_nodes(progs[r])
    return rows


def costly_nodes(program, share: float = 0.1) -> str:
    """Where a smoothed program's ops go: its nodes (or regions) of at least ``share`` of the
    per-node op total, as ``n18 add/two_phase 66%``, largest first (:meth:`node_costs`)."""
    costs = program.node_costs()
    total = sum(c[-1] for c in costs) or 1
    big = sorted((c for c in costs if c[-1] >= share * total), key=lambda c: -c[-1])
    return ", ".join(f"n{i} {op}/{rule} {100 * ops / total:.0f}%" for i, op, rule, _, ops in big)


def table(rows: list[dict]) -> str:
    lines = ["| shader | nodes | rule | plain ms | smoothed ms | time / plain | kernel time / plain "
             "| kernel ops plain / smoothed |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['shader']} | {r['nodes']} | {r['rule']} | {r['plain_ms']:.2f} | {r['ms']:.2f} "
                     f"| {r['ratio']:.2f}x | {r['kernel_ratio']:.2f}x | {r['plain_ops']} / {r['ops']} |")
    costly = [f"- {r['shader']}: {r['costly']}" for r in rows if r.get("costly")]
    if costly:
        lines += ["", "Where all-gaussian's ops go (nodes or regions with >= 10% of the per-node op count, "
                  "`SmoothedProgram.node_costs`):", *costly]
    return "\n".join(lines)


def write(path: str, section: str, body: str) -> None:
    """Replace (or append) the section titled ``section`` in the markdown file ``path``."""
    text = open(path).read() if os.path.exists(path) else "# Benchmarks\n"
    head = f"## {section}"
    parts = text.split("\n## ")
    kept = [p for p in parts[1:] if not p.startswith(section)]
    text = parts[0].rstrip() + "\n" + "".join("\n## " + p.rstrip() + "\n" for p in kept)
    text += f"\n{head}\n\n{body}\n"
    with open(path, "w") as f:
        f.write(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=1024, help="grid is size x size (default 1024: 1 Mpx)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--shaders", default=",".join(SHADERS), help="comma-separated: " + ", ".join(SHADERS))
    ap.add_argument("--threads", type=int, default=None,
                    help="Dr.Jit worker threads (default: all cores; 1 avoids thread-pool wake-up noise)")
    ap.add_argument("--write", default=None, help="record the table in this markdown file (e.g. BENCHMARKS.md)")
    args = ap.parse_args(argv)
    names = [s for s in args.shaders.split(",") if s]
    bad = [s for s in names if s not in SHADERS]
    if bad:
        ap.error(f"unknown shader(s) {bad}; allowed: {', '.join(SHADERS)}")
    threads = args.threads or os.cpu_count() or 1
    dr.set_thread_count(threads)
    rows = run(args.size, args.repeats, names)
    t = table(rows)
    print(t)
    g = [r["ratio"] for r in rows if r["rule"] == "gaussian"]
    summary = (f"all-gaussian / plain: median {statistics.median(g):.2f}x, max {max(g):.2f}x "
               f"(target <= 4x)") if g else ""
    print(summary)
    if args.write:
        body = (f"Measured {_dt.datetime.now():%Y-%m-%d %H:%M} on {machine()}, LLVM backend, "
                f"{args.size}x{args.size} inputs, {threads} Dr.Jit thread(s), warm median of {args.repeats}.\n"
                f"Command: `python -m mi_bandlimit.bench --threads {threads} --write {args.write}`\n\n{t}\n\n{summary}")
        write(args.write, "Core: plain vs smoothed evaluation (1 Mpx grid)", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
