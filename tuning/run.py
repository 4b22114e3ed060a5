"""Tuning runs: search + baselines + output folder (frontier, choice files, charts, images).

The driver is written against a small fitness interface (:class:`Fitness`), which
:class:`.fitness.RenderFitness` implements by rendering; tests may inject another.

Reported times are measured again, not taken from the search: after a search every frontier
program is re-timed (``fitness.retime``: at least 5 interleaved pairs against the plain
render), and the uniform baselines and transferred programs are timed the same way; the
search's own single measurement is kept as ``search_time``. Selecting on one noisy minimum
flatters the programs that happened to be timed fast. A fitness without ``retime`` (an exact
time measure) is reported as measured.

Output folder of ``tune``::

    checkpoint.json      every evaluated program and the populations (resume from here)
    frontier.json        the Pareto-optimal programs: time (re-timed), search_time, error,
                         compile_s, ops, choices
    choices/NNN.json     one choice file per frontier program (mb.smooth(choices=...) and the
                         ``choices`` property of the ``bandlimited`` texture take it)
    chart.png            time vs error (supplement Fig. 7), chart_cost.png (ops, compile time)
    images.png           truth, no AA, frontier at ~2x time, Dorn, supersampling (paper Fig. 1)
    failures.log         candidates whose render raised or gave NaN
"""

from __future__ import annotations

import json
import logging
import math
import time as _time
from concurrent.futures import Executor
from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np

from mi_bandlimit import figures

from . import checkpoint
from .paths import COMMAND
from .search import GeneticSearch, InlineExecutor, Record, SearchConfig, SearchSpace, distinct, is_dominated

log = logging.getLogger("tuning")

SUPERSAMPLING = (2, 4, 8, 16, 32, 64)
UNIFORM_BASELINES = ("dorn", "gaussian", "box", "dorn2015")
#: uniform baselines whose rule is not a gene (the whole program takes it)
OUTSIDE_GENOME = ("dorn2015",)


class Fitness(Protocol):
    """What the driver needs from a fitness (see :class:`.fitness.RenderFitness`)."""

    def __call__(self, choices: dict) -> dict: ...          # {"time", "error", "compile_s", "ops"}
    # optional: retime(choices) -> the same, timed for a report (more interleaved pairs)
    def config(self) -> dict: ...                           # identifies the problem
    def program(self) -> Any: ...                           # the traced Program being tuned
    def baseline(self, name: str, spp: int = 1) -> dict: ...  # "plain" | "supersample"
    def truth(self) -> np.ndarray: ...
    def image(self, spec: dict) -> np.ndarray: ...          # {"plain": 1} | {"choices": ...} | {"spp": n}


class UsageError(ValueError):
    """Bad command-line input; the message says what is allowed."""


# ---------------------------------------------------------------------------------------
# baselines
# ---------------------------------------------------------------------------------------
def uniform_choices(space: SearchSpace, rule: str) -> dict:
    """The choice dict giving every approximable node ``rule`` (a gene's rule, or one of
    :data:`OUTSIDE_GENOME`: Dorn et al. 2015 as published, a baseline only)."""
    if rule in OUTSIDE_GENOME:
        c = space.to_choices(space.uniform("gaussian"))
        return {**c, "default": {**c["default"], "rule": rule}, "nodes": {}}
    return space.to_choices(space.uniform(rule))


def measure_baselines(fitness: Fitness, space: SearchSpace, executor: Executor,
                      supersampling: Sequence[int] = SUPERSAMPLING, have: dict | None = None) -> dict:
    """Plain, Dorn / Gaussian / box / Dorn 2015 everywhere, supersampling at ``supersampling``
    spp, all with the fitness's own time measure, timed as reported times are
    (:func:`reported`). ``have``: baselines measured before (a resumed run); only the missing
    ones are measured."""
    have = have or {}
    jobs: dict[str, Any] = {}
    if "plain" not in have:
        jobs["plain"] = executor.submit(fitness.baseline, "plain", 1)
    for r in UNIFORM_BASELINES:
        if r not in have:
            jobs[r] = executor.submit(reported(fitness), uniform_choices(space, r))
    if "supersample" not in have:
        ss = {n: executor.submit(fitness.baseline, "supersample", n) for n in supersampling}
    out: dict[str, Any] = dict(have)
    for name, f in jobs.items():
        out[name] = _result(f, name)
        if name in UNIFORM_BASELINES:
            out[name]["choices"] = uniform_choices(space, name)
    if "supersample" not in have:
        out["supersample"] = [{"spp": n, **_result(f, f"supersampling {n} spp")} for n, f in ss.items()]
    return out


def reported(fitness: Fitness):
    """The fitness call behind a reported time: ``fitness.retime`` where the fitness has one
    (more interleaved timing pairs than the search uses), else ``fitness`` itself."""
    return getattr(fitness, "retime", fitness)


def retime_frontier(fitness: Fitness, search: GeneticSearch, executor: Executor) -> int:
    """Re-time every frontier program not re-timed yet; the result goes into its record's
    ``info["retimed"]`` (kept in the checkpoint). Returns how many were re-timed."""
    retime = getattr(fitness, "retime", None)
    if retime is None:
        return 0
    todo = [r for r in distinct(search.frontier()) if "retimed" not in r.info]
    futures = [executor.submit(retime, search.space.to_choices(r.genome)) for r in todo]
    for r, f in zip(todo, futures):
        res = _result(f, "re-timing of a frontier program")
        keep = ("time", "render_ms", "plain_ms", "pairs", "status", "message")
        r.info["retimed"] = {k: res[k] for k in keep if k in res}
    return len(todo)


def _result(future, what: str) -> dict:
    try:
        r = dict(future.result())
        ok = all(isinstance(r.get(k), (int, float)) and math.isfinite(r[k]) for k in ("time", "error"))
        r["status"] = "ok" if ok else "failed"
        return r
    except Exception as e:  # noqa: BLE001 -- a failed baseline is reported, the run goes on
        log.warning("baseline %s failed: %s: %s", what, type(e).__name__, e)
        return {"status": "failed", "time": None, "error": None, "message": f"{type(e).__name__}: {e}"}


# ---------------------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------------------
def _point(r: Record, space: SearchSpace) -> dict:
    """A frontier program as frontier.json lists it: ``time`` re-timed where it was
    (:func:`retime_frontier`), ``search_time`` as the search measured it."""
    again = r.info.get("retimed") or {}
    ok = again.get("status") == "ok"
    p = {"time": again["time"] if ok else r.time, "search_time": r.time, "error": r.error,
         "generation": r.generation, **{k: v for k, v in r.info.items() if k not in ("message", "retimed")},
         "choices": space.to_choices(r.genome)}
    if ok:
        p.update(retimed=True, render_ms=again.get("render_ms"), plain_ms=again.get("plain_ms"),
                 pairs=again.get("pairs"))
    return p


def with_rho_values(choices: dict, rho_values: dict | None) -> dict:
    """The choice dict with the calibrated constants of its 'sampled' nodes (``rho_value``)."""
    if not rho_values:
        return choices
    nodes = {k: dict(v) for k, v in choices.get("nodes", {}).items()}
    for nid, rho in rho_values.items():
        nodes.setdefault(nid, dict(choices.get("default", {})))["rho_value"] = rho
    return {**choices, "nodes": nodes}


def write_outputs(out: Path, search: GeneticSearch, baselines: dict, config: dict,
                  program_name: str, charts_too: bool = True, compact: bool = False,
                  side: Path | None = None) -> list[dict]:
    """frontier.json, choices/*.json, failures.log (and chart*.png); returns the frontier.

    ``compact`` (a folder kept under version control): frontier.json gzipped
    (``frontier.json.gz``, :func:`.checkpoint.write_json`), choice files only for the programs
    a report picks (:func:`picked`), charts and failures.log in ``side`` (none without one)."""
    out = Path(out)
    charts = Path(side) if compact and side is not None else (None if compact else out)
    space = search.space
    front = distinct(search.frontier())
    cdir = out / "choices"
    cdir.mkdir(parents=True, exist_ok=True)
    for old in cdir.glob("*.json"):
        old.unlink()
    points = sorted((_point(r, space) for r in front), key=lambda p: (p["time"], p["error"]))
    objs = [(p["time"], p["error"]) for p in points]
    keep = {id(p) for p in picked(points)} if compact else None
    for k, p in enumerate(points):
        p["non_dominated"] = not is_dominated((p["time"], p["error"]), objs)   # after re-timing
        if keep is not None and id(p) not in keep:
            continue
        name = f"choices/{k:03d}.json"
        checkpoint.write_json(out / name, {
            "shader": program_name, "parallax": config.get("parallax"),
            "meta": {"time": p["time"], "error": p["error"], "geometry": config.get("geometry"),
                     "tuned": {k2: config.get(k2) for k2 in ("shader", "geometry", "parallax",
                                                               "width", "height")}},
            **with_rho_values(p["choices"], p.get("rho_values"))})
        p["choices_file"] = name
    failed = [r for r in search.records if r.status != "ok"]
    summary = {"config": config, "generations": search.generation, "evaluations": len(search.records),
               "failed": len(failed), "elapsed_s": search.elapsed_s, "stopped": search.stopped,
               "best_error_at_2x": min((p["error"] for p in points if p["time"] <= 2.0), default=math.inf),
               "frontier": points, "baselines": baselines}
    checkpoint.write_json(out / "frontier.json", summary, compress=compact)
    if failed and charts is not None:
        charts.mkdir(parents=True, exist_ok=True)
        with open(charts / "failures.log", "w") as f:
            for r in failed:
                f.write(json.dumps({"generation": r.generation, "message": r.info.get("message"),
                                    "choices": space.to_choices(r.genome)}) + "\n")
    if charts_too and charts is not None:
        others = [{"time": r.time, "error": r.error, **r.info} for r in search.records if r.status == "ok"]
        title = _title(config)
        figures.time_error_chart(charts / "chart.png", {"tuned frontier": points}, baselines, title=title,
                                others=others)
        figures.cost_chart(charts / "chart_cost.png", points, others, baselines, title=title)
    return points


#: the relative times at which a report picks the frontier's best program (Yang & Barnes 2018, sec. 7)
PICK_TIMES = (1.0, 2.0, 4.0)


def picked(points: Sequence[dict]) -> list[dict]:
    """The programs a report shows: the lowest-error point within each of :data:`PICK_TIMES`
    (else the fastest), without repeats."""
    out: list[dict] = []
    for t in PICK_TIMES:
        p = pick_at(points, t)
        if p is not None and all(p is not q for q in out):
            out.append(p)
    return out


def _title(config: dict) -> str:
    return (f"{config.get('shader')} on {config.get('geometry')}, parallax {config.get('parallax')}"
            f" ({config.get('width')}x{config.get('height')})")


def pick_at(points: Sequence[dict], max_time: float = 2.0) -> dict | None:
    """The lowest-error point with time <= max_time, else the fastest."""
    ok = [p for p in points if p.get("time") is not None and p.get("error") is not None]
    under = [p for p in ok if p["time"] <= max_time]
    if under:
        return min(under, key=lambda p: p["error"])
    return min(ok, key=lambda p: p["time"]) if ok else None


def write_images(out: Path, fitness: Fitness, points: Sequence[dict], baselines: dict, config: dict) -> Path | None:
    """images.png: ground truth, no AA, frontier program at ~2x time, Dorn, supersampling
    at the time closest to that program's."""
    pick = pick_at(points)
    if pick is None:
        return None
    truth = fitness.truth()
    panels = []

    def add(label, spec, res):
        if res and res.get("status", "ok") == "ok" and res.get("time") is not None:
            panels.append((f"{label}\nerror {res['error']:.4f}, time {res['time']:.2f}x", fitness.image(spec)))

    add("no antialiasing", {"plain": 1}, baselines.get("plain"))
    add("tuned frontier", {"choices": pick["choices"]}, pick)
    dorn = baselines.get("dorn")
    if dorn and dorn.get("status") == "ok":
        add("Dorn et al. everywhere", {"choices": dorn.get("choices")}, dorn)
    ss = [p for p in baselines.get("supersample", []) if p.get("status") == "ok"]
    if ss:
        s = min(ss, key=lambda p: abs(math.log(p["time"] / pick["time"])))
        add(f"supersampling {s['spp']} spp", {"spp": s["spp"]}, s)
    return figures.image_grid(Path(out) / "images.png", truth, panels, title=_title(config))


# ---------------------------------------------------------------------------------------
# tune
# ---------------------------------------------------------------------------------------
def tune(fitness: Fitness, out: Path, search_config: SearchConfig, resume: bool = False,
         executor: Executor | None = None, progress: bool = True, images: bool = True,
         exclude_rhos: Sequence[str] = (), max_generations: int | None = None,
         samples: Sequence[int] | None = None, mc_budget: float | None = 2.0,
         compact: bool = False, side: Path | None = None) -> dict:
    """Run (or resume) one tuning; write the output folder; return frontier.json's content.

    ``compact``: ``out`` is kept under version control: checkpoint and frontier gzipped, choice
    files of the picked programs only, charts and images in ``side`` (:func:`write_outputs`).

    ``exclude_rhos``: rho rules kept out of the genome (``sampled`` genes are calibrated on the
    scene before each render, :func:`mi_bandlimit.plugins.bandlimited.calibrate_scene`);
    ``samples``: the mc sample counts (default ``mb.MC_SAMPLES``); ``mc_budget``: the most mc
    samples per gene on average (see :class:`SearchSpace`; None: unlimited); ``max_generations``: stop
    after this many more generations (the checkpoint stays resumable).

    Raises:
        checkpoint.CheckpointMismatch: ``out`` holds another configuration's checkpoint.
        UsageError: ``out`` holds this configuration's checkpoint and ``resume`` is False.
    """
    out = Path(out)
    executor = executor or InlineExecutor()
    program = fitness.program()
    from mi_bandlimit import MC_SAMPLES
    space = SearchSpace.from_program(program, samples or MC_SAMPLES, exclude_rhos=exclude_rhos,
                                     mc_budget=mc_budget)
    config = {**fitness.config(), "seed": search_config.seed, "population": search_config.population,
              "elitism": search_config.elitism, "crossover": search_config.crossover,
              "initial_crossover": search_config.initial_crossover, "tournament": search_config.tournament,
              "exclude_rhos": list(exclude_rhos), "samples": list(space.samples), "mc_budget": mc_budget,
              "genome": space.describe()}
    search = GeneticSearch(space, fitness, search_config, executor=executor, progress=progress)
    saved = checkpoint.load(out)
    baselines: dict = {}
    if saved is not None:
        checkpoint.check_config(saved["config"], config, out)
        if not resume:
            raise UsageError(f"{out} already holds a checkpoint of this configuration "
                             f"({len(saved['search']['populations'])} generation(s)); pass --resume "
                             "to continue it, or choose another --out folder")
        search.load_state(saved["search"])
        baselines = {k: v for k, v in (saved.get("baselines") or {}).items() if k != "elapsed_s"}
        elapsed = (saved.get("baselines") or {}).get("elapsed_s") or 0.0
        log.info("resuming %s after generation %d (%d evaluations)", out, search.generation, len(search.records))
    else:
        elapsed = 0.0
    out.mkdir(parents=True, exist_ok=True)
    missing = not baselines or any(k not in baselines for k in ("plain", "supersample", *UNIFORM_BASELINES))
    if missing:
        t0 = _time.perf_counter()
        baselines = measure_baselines(fitness, space, executor, have=baselines)
        baselines["elapsed_s"] = elapsed + _time.perf_counter() - t0
        checkpoint.save(out, config, search.state(), baselines, compress=compact)
    else:
        baselines["elapsed_s"] = elapsed

    def on_generation(s: GeneticSearch) -> None:
        checkpoint.save(out, config, s.state(), baselines, compress=compact)
        write_outputs(out, s, baselines, config, program.name, charts_too=False, compact=compact, side=side)

    search.on_generation = on_generation
    search.run(max_generations=max_generations)
    n = retime_frontier(fitness, search, executor)
    if n:
        log.info("re-timed %d frontier program(s)", n)
    checkpoint.save(out, config, search.state(), baselines, compress=compact)
    points = write_outputs(out, search, baselines, config, program.name, compact=compact, side=side)
    if images and (side is not None or not compact):
        write_images(side if compact else out, fitness, points, baselines, config)
    return checkpoint.read_json(out / "frontier.json")


# ---------------------------------------------------------------------------------------
# transfer and comparison
# ---------------------------------------------------------------------------------------
def load_run(folder: Path) -> dict:
    """frontier.json of a finished (or partial) run, with a clear error if missing."""
    path = Path(folder) / "frontier.json"
    if checkpoint.json_path(path) is None:
        raise UsageError(f"{folder} holds no tuning result (no frontier.json); run `{COMMAND} tune` first")
    return checkpoint.read_json(path)


def transfer(fitness: Fitness, source: Path, out: Path, against: Path | None = None,
             executor: Executor | None = None, images: bool = True, baselines: dict | None = None,
             compact: bool = False, side: Path | None = None) -> dict:
    """Re-render the frontier programs of ``source`` with ``fitness`` (another geometry);
    chart them against ``against`` (that geometry's own tuning) if given (supplement Fig. 9).

    ``baselines``: the target's baselines measured before with this fitness (the target's own
    tuning): reused, not measured again. ``compact``, ``side``: as :func:`tune`."""
    executor = executor or InlineExecutor()
    src = load_run(source)
    program = fitness.program()
    from mi_bandlimit import MC_SAMPLES
    space = SearchSpace.from_program(program, src["config"].get("samples") or MC_SAMPLES,
                                     exclude_rhos=src["config"].get("exclude_rhos", ()))
    if space.describe() != src["config"].get("genome"):
        raise UsageError(f"the program tuned in {source} ({src['config'].get('shader')}, parallax "
                         f"{src['config'].get('parallax')}) does not match this one: transfer needs the same "
                         "shader and parallax")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    baselines = measure_baselines(fitness, space, executor, have=baselines)
    futures = [executor.submit(reported(fitness), p["choices"]) for p in src["frontier"]]
    points = []
    for p, f in zip(src["frontier"], futures):
        r = _result(f, "transferred program")
        points.append({**{k: v for k, v in r.items()}, "choices": p["choices"],
                       "source": {"time": p["time"], "error": p["error"]}})
    ok = [p for p in points if p["status"] == "ok"]
    objs = [(p["time"], p["error"]) for p in ok]
    for p in ok:
        p["non_dominated"] = not is_dominated((p["time"], p["error"]), objs)
    cdir = out / "choices"
    cdir.mkdir(exist_ok=True)
    for old in cdir.glob("*.json"):
        old.unlink()
    keep = {id(p) for p in picked(ok)} if compact else None
    for k, p in enumerate(points):
        if keep is not None and id(p) not in keep:
            continue
        p["choices_file"] = f"choices/{k:03d}.json"
        checkpoint.write_json(out / p["choices_file"], {"shader": program.name, "parallax": fitness.config().get("parallax"),
                                                        "meta": {"time": p.get("time"), "error": p.get("error"),
                                                                 "transferred_from": str(source)},
                                                        **with_rho_values(p["choices"], p.get("rho_values"))})
    config = {**fitness.config(), "transferred_from": src["config"]}
    result = {"config": config, "frontier": points, "baselines": baselines}
    fronts = {f"transferred from {src['config'].get('geometry')}": ok}
    if against is not None:
        own = load_run(against)
        fronts[f"tuned on {own['config'].get('geometry')}"] = own["frontier"]
        result["against"] = {"folder": str(against), "frontier": own["frontier"]}
    checkpoint.write_json(out / "frontier.json", result, compress=compact)
    charts = Path(side) if compact and side is not None else (None if compact else out)
    if charts is not None:
        figures.time_error_chart(charts / "chart.png", fronts, baselines,
                                 title="geometry transfer: " + _title(fitness.config()))
        if images and ok:
            write_images(charts, fitness, ok, baselines, fitness.config())
    return result


def compare(runs: Sequence[Path], labels: Sequence[str] | None, out: Path) -> Path:
    """One chart with the frontiers of several runs of the same configuration (e.g. short vs
    full tuning, supplement Fig. 8); baselines from the first run."""
    data = [load_run(r) for r in runs]
    labels = list(labels or [Path(r).name for r in runs])
    if len(labels) != len(data):
        raise UsageError(f"--labels gives {len(labels)} labels for {len(data)} runs")
    keys = ("shader", "geometry", "parallax", "width", "height")
    c0 = {k: data[0]["config"].get(k) for k in keys}
    for r, d in zip(runs, data):
        c = {k: d["config"].get(k) for k in keys}
        if c != c0:
            log.warning("%s tunes %s, not %s: the chart mixes configurations", r, c, c0)
    fronts = {f"{lab} ({d['generations']} gen, {d['evaluations']} evals, {d['elapsed_s'] / 60:.1f} min)": d["frontier"]
              for lab, d in zip(labels, data)}
    return figures.time_error_chart(Path(out), fronts, data[0]["baselines"], title=_title(data[0]["config"]))
