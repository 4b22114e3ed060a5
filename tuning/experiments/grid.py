"""The experiment grid: tune every configuration, summarise it, transfer across geometries.

::

    python -m mi_bandlimit.tuning experiments --paper     # the paper's 63 configurations (hours; resumable)
    python -m mi_bandlimit.tuning experiments --short     # plane x 3 mappings + sphere, saddle, short tuning
    python -m mi_bandlimit.tuning experiments --only bricks,checkerboard --geometries plane
    python -m mi_bandlimit.tuning experiments --short --width 48 --height 32 --population 4 --generations 1
    python -m mi_bandlimit.tuning report --results tuning/paper_run    # docs/RESULTS.md

``--paper`` is the paper's protocol (docs/protocol.md): the 7 shaders x 3 parallax mappings
(none, ripples, spheres) x 3 geometries (plane, sphere and the saddle the paper calls
hyperboloid: ``saddle.xml`` is the reference implementation's "hyperboloid1", the surface
y = (z^2 - x^2)/900; ``hyperboloid.xml``, a true hyperboloid of one sheet, is not in the
paper's grid) = 63 configurations at 480 x 320 with a 1024-spp ground truth; full tuning
(population 40 x 20 generations) on the plane, short (10 x 5) on the curved geometries; the
all-gaussian error split against a 1024-sample footprint-exact reference; the geometry
transfers of the shaders without parallax. Results go to the tracked folder
``tuning/paper_run`` in compact form (below); ground truths, charts and images to the ignored
cache. Without ``--paper`` the grid is the 7 shaders x 3 mappings on the plane and the 7
shaders without parallax on the other geometries, every configuration with one budget.

Order: one shader at a time (a *group*): its configurations, then its transfers; ``run.json``
says which groups are complete, so a finished group can be committed while the run goes on
(every file is written atomically; ``*.tmp`` files are ignored by the folder's .gitignore).

Layout under ``--out``::

    run.json                       settings, commands, machine, start / end, groups done
    runs/<shader>-<geometry>-<parallax>/
        checkpoint.json[.gz], frontier.json[.gz], choices/   (the tuner's outputs)
        summary.json               the configuration's row of the report (:mod:`.summary`),
                                   with wall time, evaluations, compile time, git commit, machine
    transfer/<shader>-<from>-to-<to>/
        frontier.json[.gz], choices/, summary.json   (``mi_bandlimit.tuning.run.transfer``)

Resumable on any machine: a configuration whose ``summary.json`` was written with the same
settings is skipped (no cache needed); an interrupted tuning continues from its checkpoint
(the ground truth is rendered again where the cache is gone); a run with more generations
extends a finished one. One configuration failing is recorded in its ``summary.json`` and
the grid goes on.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import platform
import shlex
import sys
import time as _time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

from mi_bandlimit.timing import machine_info

from .. import checkpoint
from ..paths import RESULTS, ROOT
from ..run import UsageError
from .steps import git_commit, summary_fresh, transfer_step, tune_step
from .summary import SUMMARY_VERSION

log = logging.getLogger("tuning.experiments")

DEFAULT_OUT = RESULTS / "experiments"
#: the paper run's results: tracked by git (``results/`` is ignored)
PAPER_OUT = ROOT / "tuning" / "paper_run"
PAPER_SHADERS = ("checkerboard", "circles", "color_circles", "bricks", "fire", "sin_quadratic", "zigzag")
PARALLAX = ("none", "ripples", "spheres")
GEOMETRIES = ("plane", "sphere", "saddle", "hyperboloid")
#: the paper's three geometries; its "hyperboloid" is our saddle (saddle.xml)
PAPER_GEOMETRIES = ("plane", "sphere", "saddle")
TRANSFER_SOURCES = ("plane", "sphere", "saddle")
#: settings a results folder keeps (what its checkpoints and ground truths depend on)
IDENTIFYING = ("width", "height", "gt_spp", "time_measure", "seed", "mc_budget")
FULL = (40, 20)
SHORT = (10, 5)
PAPER = {"width": 480, "height": 320, "gt_spp": 1024, "reference_samples": 1024}
#: relative cost of the steps, in evaluations, for the progress bar's ETA: a tuning's
#: population x generations plus its baselines; a transfer
BASELINE_WEIGHT = 30
TRANSFER_WEIGHT = 20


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
    ``curved``: (population, generations) on the geometries other than the plane (None: the
    same); ``width`` x ``height``, ``gt_spp``, ``time_measure``: the fitness protocol
    (:class:`..fitness.Problem`); ``reference_samples``: samples of the footprint-exact
    reference of the error split (0: no split). ``repeats`` only changes timing noise,
    ``minutes`` only stops early and ``compact`` only changes the file layout, so none of them
    identifies a result.
    """

    width: int = 240
    height: int = 160
    population: int = SHORT[0]
    generations: int = SHORT[1]
    gt_spp: int = 1024
    time_measure: str = "render"
    seed: int = 0
    mc_budget: float = 2.0
    curved: tuple[int, int] | None = None
    reference_samples: int = 0
    repeats: int = 3
    minutes: float | None = None
    compact: bool = False

    def budget(self, geometry: str) -> tuple[int, int]:
        """(population, generations) of a configuration on ``geometry``."""
        if geometry != "plane" and self.curved is not None:
            return tuple(self.curved)
        return self.population, self.generations

    def key(self) -> dict:
        d = asdict(self)
        for k in ("repeats", "minutes", "compact"):
            d.pop(k)
        if d["curved"] is None:
            d.pop("curved")
        else:
            d["curved"] = list(d["curved"])
        if not d["reference_samples"]:
            d.pop("reference_samples")
        return d

    def key_for(self, cfg: Config) -> dict:
        """The settings identifying one configuration's summary: its own budget."""
        d = self.key()
        d.pop("curved", None)
        d["population"], d["generations"] = self.budget(cfg.geometry)
        return d

    def transfer_key(self, src: str, dst: str) -> dict:
        d = self.key_for(Config("", dst))
        d["source_budget"] = list(self.budget(src))
        return d

    def check(self) -> "Settings":
        for k in ("width", "height"):
            v = getattr(self, k)
            if not isinstance(v, int) or not 4 <= v <= 4096:
                raise UsageError(f"--{k} must be an integer in 4..4096, got {v!r}")
        budgets = [("", self.population, self.generations)]
        if self.curved is not None:
            budgets.append(("curved-", *self.curved))
        for prefix, pop, gens in budgets:
            if pop < 2:
                raise UsageError(f"--{prefix}population must be at least 2, got {pop}")
            if gens < 1:
                raise UsageError(f"--{prefix}generations must be at least 1, got {gens}")
        if self.gt_spp < 16:
            raise UsageError(f"--gt-spp must be >= 16, got {self.gt_spp}")
        if self.reference_samples < 0:
            raise UsageError(f"--reference-samples must be >= 0 (0: no error split), got {self.reference_samples}")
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


def paper_grid(only: Sequence[str] | None = None, geometries: Sequence[str] | None = None,
               parallax: Sequence[str] | None = None) -> list[Config]:
    """The paper's grid: ``only`` shaders (default 7) x 3 mappings x 3 geometries (63)."""
    return grid(only, geometries or PAPER_GEOMETRIES, parallax or PARALLAX)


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


def groups(configs: Sequence[Config], transfer: bool = True) -> list[tuple[str, list]]:
    """The run order: per shader (in ``configs``' order) its configurations, then its transfers."""
    pairs = transfer_pairs(configs) if transfer else []
    out = []
    for s in dict.fromkeys(c.shader for c in configs):
        steps: list = [c for c in configs if c.shader == s]
        steps += [p for p in pairs if p[0] == s]
        out.append((s, steps))
    return out


def _weight(step, settings: Settings) -> int:
    if isinstance(step, Config):
        pop, gens = settings.budget(step.geometry)
        return pop * gens + BASELINE_WEIGHT
    return TRANSFER_WEIGHT


# ---------------------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------------------
def _start_meta(out: Path, settings: Settings, configs: Sequence[Config], command: str | None) -> dict:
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
    cmd = command or "python -m mi_bandlimit.tuning experiments"
    meta.update({"format": "mi_bandlimit-experiments", "version": SUMMARY_VERSION, "settings": asdict(settings),
                 "machine": machine_info(), "started": started, "finished": None,
                 "first_started": meta.get("first_started") or meta.get("started") or started,
                 "command": cmd, "commands": list(dict.fromkeys(meta.get("commands", []) + [cmd])),
                 "configs": sorted(set(meta.get("configs", [])) | {c.name for c in configs}),
                 "groups": meta.get("groups") or {},
                 # one entry per invocation: a multi-session run says where each part ran
                 "sessions": list(meta.get("sessions") or []) + [{"started": started, "finished": None,
                                                                  "host": platform.node(), "commit": git_commit()}]})
    checkpoint.write_json(meta_path, meta)
    if settings.compact:
        ignore = out / ".gitignore"
        if not ignore.exists():
            ignore.write_text("# partial writes (checkpoint.write_json renames them into place)\n*.tmp\n")
    return meta


def run_grid(configs: Sequence[Config], settings: Settings, out: Path = DEFAULT_OUT,
             cache: Path | None = None, transfer: bool = True, progress: bool = True,
             images: bool = True, command: str | None = None) -> dict:
    """Run (or resume) the grid, one shader group at a time; returns {"rows": [...],
    "transfer": [...], "skipped": n, "failed": n}."""
    settings.check()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = _start_meta(out, settings, configs, command)
    rows, trows, skipped, failed = [], [], 0, 0
    t_start = t_pace = _time.perf_counter()     # t_pace: skipped steps' time left out
    plan = groups(configs, transfer)
    steps = [st for _, g in plan for st in g]
    bar = _bar(progress, sum(_weight(st, settings) for st in steps))
    say = _sayer(progress, bar)
    k, done_w, left_w = 0, 0, sum(_weight(st, settings) for st in steps)
    try:
        for shader, group in plan:
            for step in group:
                k += 1
                where = f"[{k}/{len(steps)}]" + _eta(_time.perf_counter() - t_pace, done_w, left_w)
                t0 = _time.perf_counter()
                if isinstance(step, Config):
                    row, was_skipped = tune_step(step, settings, out, cache, progress, images, say, where)
                    rows.append(row)
                else:
                    row, was_skipped = transfer_step(step, rows, settings, out, cache, say, where)
                    if row is not None:
                        trows.append(row)
                skipped += was_skipped
                failed += bool(row is not None and row.get("status") != "ok")
                left_w -= _weight(step, settings)
                if was_skipped:          # the ETA counts the work of this session only
                    t_pace += _time.perf_counter() - t0
                else:
                    done_w += _weight(step, settings)
                if bar is not None:
                    bar.update(_weight(step, settings))
            names = {c.name for c in group if isinstance(c, Config)}
            ok = all(r.get("status") == "ok" for r in rows if r.get("name") in names)
            missing = _group_missing(out, shader, meta["configs"], settings)
            meta["groups"][shader] = {"done": ok and not missing, "missing": missing,
                                      "finished": _dt.datetime.now().isoformat(timespec="seconds")}
            checkpoint.write_json(out / "run.json", meta)
            state = "finished with failures" if not ok else (
                f"finished this invocation's part ({len(missing)} planned configurations not run yet)"
                if missing else "done")
            say(f"group {shader} {state}: its results in {out} can be committed now")
    finally:
        if bar is not None:
            bar.close()
    meta["finished"] = _dt.datetime.now().isoformat(timespec="seconds")
    meta["elapsed_s"] = _time.perf_counter() - t_start
    meta["sessions"][-1].update(finished=meta["finished"], elapsed_s=meta["elapsed_s"])
    checkpoint.write_json(out / "run.json", meta)
    return {"rows": rows, "transfer": trows, "skipped": skipped, "failed": failed}


def _group_missing(out: Path, shader: str, planned: Sequence[str], settings: Settings) -> list[str]:
    """The planned configurations of ``shader`` (names in run.json's ``configs``, from every
    invocation) without a fresh summary: a group run with ``--parallax none`` now and its
    mappings later is done only when all of them are."""
    missing = []
    for name in planned:
        parts = name.split("-")
        if len(parts) != 3 or parts[0] != shader:
            continue
        if summary_fresh(out / "runs" / name / "summary.json", settings.key_for(Config(*parts))) is None:
            missing.append(name)
    return missing


def _eta(elapsed: float, done: int, left: int) -> str:
    """`` (ETA 2.5 h)`` from this session's pace in weighted evaluations (:func:`_weight`)."""
    if done <= 0 or elapsed <= 0:
        return ""
    s = elapsed / done * left
    return f" (ETA {s / 3600:.1f} h)" if s >= 5400 else f" (ETA {s / 60:.0f} min)"


def _bar(progress: bool, total: int):
    """The grid's progress bar (tqdm), in evaluations: its ETA weighs a full tuning more than a
    short one (:func:`_weight`)."""
    if not progress:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="eval", desc="grid", dynamic_ncols=True, position=0)


def _sayer(progress: bool, bar):
    def say(msg: str) -> None:
        if not progress:
            return
        if bar is not None:
            bar.write(msg, file=sys.stderr)
        else:
            print(msg, file=sys.stderr, flush=True)
    return say


# ---------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m mi_bandlimit.tuning experiments",
                                 description="Tune the experiment grid and summarise it (docs/RESULTS.md via "
                                             "`python -m mi_bandlimit.tuning report`).")
    ap.add_argument("--paper", action="store_true",
                    help="the paper's run: 7 shaders x 3 mappings x plane, sphere, saddle (63) at 480x320, "
                         "1024-spp ground truth, full tuning on the plane and short on the curved geometries, "
                         "error split at 1024 reference samples, compact results in tuning/paper_run "
                         "(each option below still overrides)")
    ap.add_argument("--short", action="store_true", help=f"short tuning: population {SHORT[0]} x {SHORT[1]} "
                                                         f"generations (default: full, {FULL[0]} x {FULL[1]})")
    ap.add_argument("--only", default=None, help="comma-separated shaders (default: the paper's 7)")
    ap.add_argument("--geometries", default=None, help="comma-separated: plane, sphere, saddle, hyperboloid")
    ap.add_argument("--parallax", default=None,
                    help="comma-separated mappings on every geometry (default: none, ripples, spheres on the "
                         "plane; none elsewhere; with --paper all three everywhere)")
    ap.add_argument("--width", type=int, default=None, help="default 240 (--paper: 480)")
    ap.add_argument("--height", type=int, default=None, help="default 160 (--paper: 320)")
    ap.add_argument("--population", type=int, default=None)
    ap.add_argument("--generations", type=int, default=None)
    ap.add_argument("--curved-population", type=int, default=None,
                    help=f"population on sphere, saddle, hyperboloid (--paper: {SHORT[0]}; default: --population)")
    ap.add_argument("--curved-generations", type=int, default=None,
                    help=f"generations there (--paper: {SHORT[1]}; default: --generations)")
    ap.add_argument("--minutes", type=float, default=None, help="per configuration: stop after M minutes")
    ap.add_argument("--gt-spp", type=int, default=1024, help="ground-truth samples per pixel")
    ap.add_argument("--reference-samples", type=int, default=None,
                    help="samples of the footprint-exact reference for the all-gaussian error split "
                         "(0: none; default 0, --paper: 1024)")
    ap.add_argument("--time-measure", choices=("render", "ops"), default="render")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved timing repeats per candidate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mc-budget", type=float, default=2.0)
    ap.add_argument("--out", default=None, help="results folder (default results/experiments; --paper: "
                                                "tuning/paper_run, tracked by git)")
    ap.add_argument("--cache", default=None, help="ground-truth cache, charts and images of compact results "
                                                  "(default results/.cache)")
    ap.add_argument("--compact", action="store_true",
                    help="results for version control: checkpoints and frontiers gzipped, choice files of the "
                         "picked programs only, charts and images in the cache (implied by --paper)")
    ap.add_argument("--no-transfer", action="store_true", help="skip the geometry-transfer table")
    ap.add_argument("--no-images", action="store_true", help="skip each configuration's images.png")
    ap.add_argument("--list", action="store_true", help="print the configurations and exit")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    return ap


def settings_from(args: argparse.Namespace) -> Settings:
    """The :class:`Settings` of the command line (``--paper`` fills what is not given)."""
    paper = args.paper
    pop, gens = SHORT if args.short else FULL
    pop, gens = args.population or pop, args.generations or gens
    curved = None
    if paper or args.curved_population or args.curved_generations:
        cp, cg = SHORT if paper else (pop, gens)
        curved = (args.curved_population or cp, args.curved_generations or cg)
    ref = args.reference_samples if args.reference_samples is not None else (PAPER["reference_samples"] if paper else 0)
    return Settings(width=args.width or (PAPER["width"] if paper else 240),
                    height=args.height or (PAPER["height"] if paper else 160),
                    population=pop, generations=gens, gt_spp=args.gt_spp, time_measure=args.time_measure,
                    seed=args.seed, mc_budget=args.mc_budget, curved=curved, reference_samples=ref,
                    repeats=args.repeats, minutes=args.minutes, compact=args.compact or paper).check()


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    out = Path(args.out) if args.out else (PAPER_OUT if args.paper else DEFAULT_OUT)
    try:
        from mi_bandlimit import shaders as _sh
        only = _split(args.only, tuple(_sh.NAMES), "shader")
        from ..fitness import geometries as _geos
        avail = _geos()
        geos = _split(args.geometries, avail, "geometries")
        par = _split(args.parallax, tuple(_sh.PARALLAX), "parallax")
        settings = settings_from(args)
        configs = paper_grid(only, geos, par) if args.paper else grid(only, geos, par, available=avail)
        if args.list:
            for c in configs:
                pop, gens = settings.budget(c.geometry)
                print(f"{c.name} ({pop} x {gens})")
            for s, a, b in ([] if args.no_transfer else transfer_pairs(configs)):
                print(f"transfer {s}: {a} -> {b}")
            return 0
        command = "python -m mi_bandlimit.tuning experiments " + " ".join(shlex.quote(a) for a in argv)
        res = run_grid(configs, settings, out, cache=Path(args.cache) if args.cache else None,
                       transfer=not args.no_transfer, progress=not args.quiet, images=not args.no_images,
                       command=command.strip())
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    n_ok = sum(r.get("status") == "ok" for r in res["rows"])
    print(f"{n_ok}/{len(res['rows'])} configurations, {len(res['transfer'])} transfers "
          f"({res['skipped']} already done, {res['failed']} failed); results in {out}. "
          "Next: python -m mi_bandlimit.tuning report" + ("" if out == DEFAULT_OUT else f" --results {out}"))
    return 1 if res["failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
