"""The experiment grid: tune every configuration, summarise it, transfer across geometries.

::

    python -m mi_bandlimit.tuning experiments --short     # the whole grid, short tuning (10 x 5)
    python -m mi_bandlimit.tuning experiments --only bricks,checkerboard --geometries plane
    python -m mi_bandlimit.tuning experiments --short --width 48 --height 32 --population 4 --generations 1
    python -m mi_bandlimit.tuning report                  # docs/RESULTS.md from results/experiments

The grid (the paper's evaluation protocol, docs/protocol.md): the paper's 7 shaders x the 3
parallax mappings (none, ripples, spheres) on the plane -- the supplement's 21 planar
configurations -- and the 7 shaders without parallax on sphere, saddle and hyperboloid.
``--parallax`` replaces the mappings (then on every geometry).

Layout under ``--out`` (default ``results/experiments``)::

    run.json                       settings, the command, machine, start / end
    runs/<shader>-<geometry>-<parallax>/
        frontier.json, chart.png, images.png, choices/, checkpoint.json   (the tuner's outputs)
        summary.json               the configuration's row of the summary table (:mod:`.summary`)
    transfer/<shader>-<from>-to-<to>/
        frontier.json, chart.png, choices/   (``mi_bandlimit.tuning.run.transfer``)
        summary.json               the row of the geometry-transfer table

Resumable: a configuration whose ``summary.json`` was written with the same settings is
skipped; an interrupted tuning continues from its checkpoint; a run with more generations
extends a finished one. One configuration failing (e.g. a shader that cannot load) is
recorded in its ``summary.json`` and the grid goes on.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import shlex
import sys
import time as _time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

from mi_bandlimit.timing import machine_info

from .. import checkpoint
from ..paths import RESULTS
from ..run import UsageError
from .summary import SUMMARY_VERSION, _ok, best_under, summarize

log = logging.getLogger("tuning.experiments")

DEFAULT_OUT = RESULTS / "experiments"
PAPER_SHADERS = ("checkerboard", "circles", "color_circles", "bricks", "fire", "sin_quadratic", "zigzag")
PARALLAX = ("none", "ripples", "spheres")
GEOMETRIES = ("plane", "sphere", "saddle", "hyperboloid")
TRANSFER_SOURCES = ("plane", "sphere", "saddle")
TRANSFER_VERSION = 1      # of transfer/*/summary.json
#: settings a results folder keeps (what its checkpoints and ground truths depend on)
IDENTIFYING = ("width", "height", "gt_spp", "time_measure", "seed", "mc_budget")
FULL = (40, 20)
SHORT = (10, 5)


# ---------------------------------------------------------------------------------------
# configurations and settings
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, order=True)
class Config:
    """One configuration of the grid."""

    shader: str
    geometry: str
    parallax: str = "none"

    @property
    def name(self) -> str:
        return f"{self.shader}-{self.geometry}-{self.parallax}"


@dataclass(frozen=True)
class Settings:
    """How every configuration is tuned (the identifying part of a summary).

    ``population`` x ``generations``: the search budget (``--short``: 10 x 5; else 40 x 20);
    ``width`` x ``height``, ``gt_spp``, ``time_measure``: the fitness protocol
    (:class:`..fitness.Problem`); ``repeats`` only changes timing noise and ``minutes``
    only stops early, so neither identifies a result.
    """

    width: int = 240
    height: int = 160
    population: int = SHORT[0]
    generations: int = SHORT[1]
    gt_spp: int = 1024
    time_measure: str = "render"
    seed: int = 0
    mc_budget: float = 2.0
    repeats: int = 3
    minutes: float | None = None

    def key(self) -> dict:
        d = asdict(self)
        d.pop("repeats")
        d.pop("minutes")
        return d

    def check(self) -> "Settings":
        for k in ("width", "height"):
            v = getattr(self, k)
            if not isinstance(v, int) or not 4 <= v <= 4096:
                raise UsageError(f"--{k} must be an integer in 4..4096, got {v!r}")
        if self.population < 2:
            raise UsageError(f"--population must be at least 2, got {self.population}")
        if self.generations < 1:
            raise UsageError(f"--generations must be at least 1, got {self.generations}")
        if self.gt_spp < 16:
            raise UsageError(f"--gt-spp must be >= 16, got {self.gt_spp}")
        if self.time_measure not in ("render", "ops"):
            raise UsageError(f"--time-measure must be 'render' or 'ops', got {self.time_measure!r}")
        return self


def _split(text: str | None, allowed: Sequence[str], what: str) -> list[str] | None:
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"--{what} is empty; allowed: {', '.join(allowed)}")
    bad = [t for t in items if t not in allowed]
    if bad:
        raise UsageError(f"unknown {what} {', '.join(map(repr, bad))}; allowed: {', '.join(allowed)}")
    return list(dict.fromkeys(items))


def grid(only: Sequence[str] | None = None, geometries: Sequence[str] | None = None,
         parallax: Sequence[str] | None = None, available: Sequence[str] | None = None) -> list[Config]:
    """The configurations: ``only`` shaders (default the paper's 7) x ``geometries`` (default
    plane, sphere, saddle, hyperboloid; those with a scene file) with the 3 parallax
    mappings on the plane and none elsewhere, or ``parallax`` everywhere when given."""
    shaders = list(only or PAPER_SHADERS)
    geos = list(geometries or [g for g in GEOMETRIES if available is None or g in available])
    out = []
    for g in geos:
        maps = parallax or (PARALLAX if g == "plane" else ("none",))
        for p in maps:
            for s in shaders:
                out.append(Config(s, g, p))
    return out


# ---------------------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------------------
def _summary_fresh(path: Path, settings: Settings, version: int = SUMMARY_VERSION) -> dict | None:
    if not path.exists():
        return None
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if d.get("version") == version and d.get("settings") == settings.key() and d.get("status") == "ok":
        return d
    return None


def _fitness(cfg: Config, settings: Settings, cache: Path | None):
    from ..fitness import Problem, RenderFitness
    problem = Problem(shader=cfg.shader, geometry=cfg.geometry, parallax=cfg.parallax,
                      width=settings.width, height=settings.height, gt_spp=settings.gt_spp,
                      repeats=settings.repeats, time_measure=settings.time_measure)
    return RenderFitness(problem, cache=cache)


def _release(fitness) -> None:
    """Drop the per-process render state of a finished configuration (scenes, images) so a
    grid of 42 configurations does not keep 42 sets of scenes alive."""
    states = getattr(type(fitness), "_states", None)
    if isinstance(states, dict):
        with getattr(type(fitness), "_states_lock"):
            for k in [k for k in states if k[0] == fitness.problem]:
                del states[k]


def run_config(cfg: Config, settings: Settings, out: Path, cache: Path | None = None,
               progress: bool = True, images: bool = True) -> dict:
    """Tune one configuration (resuming its checkpoint) and write its ``summary.json``."""
    from .. import run as tuning_run
    from ..search import SearchConfig
    folder = out / "runs" / cfg.name
    fitness = _fitness(cfg, settings, cache)
    sc = SearchConfig(population=settings.population, generations=settings.generations, seed=settings.seed,
                      minutes=settings.minutes)
    try:
        sc.check()
    except ValueError as e:
        raise UsageError(str(e)) from None
    t0 = _time.perf_counter()
    try:
        res = tuning_run.tune(fitness, folder, sc, resume=True, progress=progress, images=images,
                              mc_budget=settings.mc_budget if settings.mc_budget > 0 else None)
    except checkpoint.CheckpointMismatch as e:
        raise UsageError(f"{e} (the grid in {out} was run with other settings: pass another --out, "
                         "or the same --width/--height/--gt-spp/--time-measure/--seed)") from None
    finally:
        _release(fitness)
    ck = checkpoint.load(folder) or {}
    row = summarize(res, cfg, settings, (ck.get("search") or {}).get("records", []))
    row["wall_s"] = _time.perf_counter() - t0
    checkpoint.write_json(folder / "summary.json", row)
    return row


def run_transfer(shader: str, src: str, dst: str, settings: Settings, out: Path, cache: Path | None = None,
                 images: bool = False) -> dict:
    """Re-render the frontier tuned on ``src`` on ``dst`` and table it next to ``dst``'s own."""
    from .. import run as tuning_run
    src_dir = out / "runs" / Config(shader, src).name
    dst_dir = out / "runs" / Config(shader, dst).name
    folder = out / "transfer" / f"{shader}-{src}-to-{dst}"
    fitness = _fitness(Config(shader, dst), settings, cache)
    t0 = _time.perf_counter()
    try:
        res = tuning_run.transfer(fitness, src_dir, folder, against=dst_dir, images=images)
    finally:
        _release(fitness)
    ok = [p for p in res["frontier"] if p.get("status") == "ok"]
    own = json.loads((dst_dir / "frontier.json").read_text())
    src_run = json.loads((src_dir / "frontier.json").read_text())
    row = {"shader": shader, "from": src, "to": dst, "status": "ok",
           "no_aa_error": (res["baselines"].get("plain") or {}).get("error"),
           "dorn": _pair(res["baselines"].get("dorn")),
           "transferred": {f"{k}x": _pair(best_under(ok, float(k))) for k in (1, 2, 4)},
           "direct": {f"{k}x": _pair(best_under(own.get("frontier", []), float(k))) for k in (1, 2, 4)},
           "source": {f"{k}x": _pair(best_under(src_run.get("frontier", []), float(k))) for k in (1, 2, 4)},
           "programs": len(res["frontier"]), "programs_ok": len(ok),
           "settings": settings.key(), "version": TRANSFER_VERSION, "wall_s": _time.perf_counter() - t0}
    checkpoint.write_json(folder / "summary.json", row)
    return row


def _pair(p: dict | None) -> dict | None:
    return {"error": p["error"], "time": p["time"]} if _ok(p) else None


def transfer_pairs(configs: Sequence[Config]) -> list[tuple[str, str, str]]:
    """(shader, from, to) for every shader tuned without parallax on a source geometry
    (plane, sphere, saddle) and on another geometry of the grid."""
    tuned = {(c.shader, c.geometry) for c in configs if c.parallax == "none"}
    shaders = list(dict.fromkeys(c.shader for c in configs))
    geos = list(dict.fromkeys(c.geometry for c in configs))
    out = []
    for s in shaders:
        for a in TRANSFER_SOURCES:
            if (s, a) not in tuned:
                continue
            for b in geos:
                if b != a and (s, b) in tuned:
                    out.append((s, a, b))
    return out


def run_grid(configs: Sequence[Config], settings: Settings, out: Path = DEFAULT_OUT,
             cache: Path | None = None, transfer: bool = True, progress: bool = True,
             images: bool = True, command: str | None = None) -> dict:
    """Run (or resume) the grid; returns {"rows": [...], "transfer": [...], "skipped": n}."""
    settings.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "run.json"
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {}
    old = meta.get("settings") or {}
    clash = [k for k in IDENTIFYING if k in old and old[k] != getattr(settings, k)]
    if clash:
        raise UsageError(f"{out} holds a grid run with other settings ("
                         + "; ".join(f"{k}: {old[k]!r} there, {getattr(settings, k)!r} now" for k in clash)
                         + "); pass another --out, or the same settings (population and generations may "
                           "change: a finished run is extended)")
    started = _dt.datetime.now().isoformat(timespec="seconds")
    meta.update({"format": "mi_bandlimit-experiments", "version": SUMMARY_VERSION, "settings": asdict(settings),
                 "machine": machine_info(), "started": started, "finished": None,
                 "first_started": meta.get("first_started") or meta.get("started") or started,
                 "command": command or "python -m mi_bandlimit.tuning experiments",
                 "commands": list(dict.fromkeys(meta.get("commands", []) + [command or "python -m mi_bandlimit.tuning experiments"])),
                 "configs": sorted(set(meta.get("configs", [])) | {c.name for c in configs})})
    checkpoint.write_json(meta_path, meta)
    rows, skipped, failed = [], 0, 0
    t_start = _time.perf_counter()
    done_times: list[float] = []
    pairs = transfer_pairs(configs) if transfer else []
    total = len(configs) + len(pairs)
    for k, cfg in enumerate(configs):
        fresh = _summary_fresh(out / "runs" / cfg.name / "summary.json", settings)
        if fresh is not None:
            rows.append(fresh)
            skipped += 1
            _say(progress, f"[{k + 1}/{total}] {cfg.name}: done already (skipped)")
            continue
        _say(progress, f"[{k + 1}/{total}] {cfg.name}: tuning {settings.population} x {settings.generations} at "
                       f"{settings.width}x{settings.height}{_eta(done_times, total - k)}")
        t0 = _time.perf_counter()
        try:
            row = run_config(cfg, settings, out, cache=cache, progress=progress, images=images)
        except UsageError:
            raise
        except Exception as e:  # noqa: BLE001 -- one configuration failing must not stop the grid
            failed += 1
            log.error("configuration %s failed: %s: %s", cfg.name, type(e).__name__, e)
            row = {"config": asdict(cfg), "name": cfg.name, "status": "failed",
                   "message": f"{type(e).__name__}: {e}", "trace": traceback.format_exc(limit=6),
                   "settings": settings.key(), "version": SUMMARY_VERSION}
            checkpoint.write_json(out / "runs" / cfg.name / "summary.json", row)
        done_times.append(_time.perf_counter() - t0)
        rows.append(row)
        _say(progress, f"[{k + 1}/{total}] {cfg.name}: {_row_line(row)}")
    trows = []
    ok_names = {r["name"] for r in rows if r.get("status") == "ok"}
    for j, (s, a, b) in enumerate(pairs):
        k = len(configs) + j
        name = f"{s}-{a}-to-{b}"
        if Config(s, a).name not in ok_names or Config(s, b).name not in ok_names:
            _say(progress, f"[{k + 1}/{total}] transfer {name}: skipped (a tuning failed)")
            continue
        fresh = _summary_fresh(out / "transfer" / name / "summary.json", settings, TRANSFER_VERSION)
        if fresh is not None:
            trows.append(fresh)
            skipped += 1
            _say(progress, f"[{k + 1}/{total}] transfer {name}: done already (skipped)")
            continue
        _say(progress, f"[{k + 1}/{total}] transfer {name}{_eta(done_times, total - k)}")
        t0 = _time.perf_counter()
        try:
            trow = run_transfer(s, a, b, settings, out, cache=cache)
        except Exception as e:  # noqa: BLE001
            failed += 1
            log.error("transfer %s failed: %s: %s", name, type(e).__name__, e)
            trow = {"shader": s, "from": a, "to": b, "status": "failed", "message": f"{type(e).__name__}: {e}",
                    "settings": settings.key(), "version": TRANSFER_VERSION}
            checkpoint.write_json(out / "transfer" / name / "summary.json", trow)
        done_times.append(_time.perf_counter() - t0)
        trows.append(trow)
    meta["finished"] = _dt.datetime.now().isoformat(timespec="seconds")
    meta["elapsed_s"] = _time.perf_counter() - t_start
    checkpoint.write_json(meta_path, meta)
    return {"rows": rows, "transfer": trows, "skipped": skipped, "failed": failed}


def _say(progress: bool, msg: str) -> None:
    if progress:
        print(msg, file=sys.stderr, flush=True)


def _eta(done: Sequence[float], remaining: int) -> str:
    if not done:
        return ""
    avg = sum(done) / len(done)
    return f" (about {avg * remaining / 60:.1f} min left)"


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


# ---------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit.tuning experiments",
                                 description="Tune the experiment grid and summarise it (docs/RESULTS.md via "
                                             "`python -m mi_bandlimit.tuning report`).")
    ap.add_argument("--short", action="store_true", help=f"short tuning: population {SHORT[0]} x {SHORT[1]} "
                                                         f"generations (default: full, {FULL[0]} x {FULL[1]})")
    ap.add_argument("--only", default=None, help="comma-separated shaders (default: the paper's 7)")
    ap.add_argument("--geometries", default=None, help="comma-separated: plane, sphere, saddle, hyperboloid")
    ap.add_argument("--parallax", default=None,
                    help="comma-separated mappings on every geometry (default: none, ripples, spheres on the "
                         "plane; none elsewhere)")
    ap.add_argument("--width", type=int, default=240)
    ap.add_argument("--height", type=int, default=160)
    ap.add_argument("--population", type=int, default=None)
    ap.add_argument("--generations", type=int, default=None)
    ap.add_argument("--minutes", type=float, default=None, help="per configuration: stop after M minutes")
    ap.add_argument("--gt-spp", type=int, default=1024, help="ground-truth samples per pixel")
    ap.add_argument("--time-measure", choices=("render", "ops"), default="render")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved timing repeats per candidate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mc-budget", type=float, default=2.0)
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="results folder (default results/experiments)")
    ap.add_argument("--cache", default=None, help="ground-truth cache (default results/.cache)")
    ap.add_argument("--no-transfer", action="store_true", help="skip the geometry-transfer table")
    ap.add_argument("--no-images", action="store_true", help="skip each configuration's images.png")
    ap.add_argument("--list", action="store_true", help="print the configurations and exit")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        from mi_bandlimit import shaders as _sh
        only = _split(args.only, tuple(_sh.NAMES), "shader")
        from ..fitness import geometries as _geos
        avail = _geos()
        geos = _split(args.geometries, avail, "geometries")
        par = _split(args.parallax, tuple(_sh.PARALLAX), "parallax")
        pop, gens = SHORT if args.short else FULL
        settings = Settings(width=args.width, height=args.height, population=args.population or pop,
                            generations=args.generations or gens, gt_spp=args.gt_spp,
                            time_measure=args.time_measure, seed=args.seed, mc_budget=args.mc_budget,
                            repeats=args.repeats, minutes=args.minutes).check()
        configs = grid(only, geos, par, available=avail)
        if args.list:
            for c in configs:
                print(c.name)
            for s, a, b in ([] if args.no_transfer else transfer_pairs(configs)):
                print(f"transfer {s}: {a} -> {b}")
            return 0
        command = "python -m mi_bandlimit.tuning experiments " + " ".join(shlex.quote(a) for a in argv)
        res = run_grid(configs, settings, Path(args.out), cache=Path(args.cache) if args.cache else None,
                       transfer=not args.no_transfer, progress=not args.quiet, images=not args.no_images,
                       command=command.strip())
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    n_ok = sum(r.get("status") == "ok" for r in res["rows"])
    print(f"{n_ok}/{len(res['rows'])} configurations, {len(res['transfer'])} transfers "
          f"({res['skipped']} already done, {res['failed']} failed); results in {args.out}. "
          "Next: python -m mi_bandlimit.tuning report" + ("" if Path(args.out) == DEFAULT_OUT else f" --results {args.out}"))
    return 1 if res["failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
